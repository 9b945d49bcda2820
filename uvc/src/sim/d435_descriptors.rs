//! The descriptors of a real D435, rebuilt byte by byte from its `lsusb -v`
//! (`../shared/d435-lsusb/d435_usb3_lkml_2023-02-09.txt`: D435, 8086:0b07, bcdUSB 3.20,
//! bcdDevice 50.e0, wTotalLength 3062). Every value below is the one the dump prints; where the
//! dump prints nothing (SuperSpeed companions, the class-specific interrupt endpoint descriptor)
//! the value is marked *(inferred)* with the reason.
//!
//! Frame descriptors are given as (width, height, default interval, intervals); their bit rates
//! and `dwBytesPerLine` are computed as w * h * bpp * fps and w * bpp / 8, the relation every
//! frame of the dump satisfies (checked against the dump text by `tests/lsusb_dump.rs`).
//!
//! The USB 2 variant: only the device descriptor, the configuration header and the first IAD
//! of a D435 on USB 2 were recovered (`d435_usb2_issue4042.txt`: wTotalLength 1115, 5
//! interfaces, 0xC0, 110 mA, its strings); the rest of [`config_usb2`] is the USB 3 layout at
//! high speed, *(inferred)*: 512-byte bulk packets, no SuperSpeed companions, no vendor
//! interface (the dump counts 5 interfaces), and the modes users report (no 848x480, 1280x720
//! at 6 fps only, 640x480 at 30 fps at most: `../shared/d435-protocol.md` sections 2.5 and 9;
//! librealsense lists profiles from these descriptors). It is still longer than 1115 bytes:
//! which formats and frames the real one drops beyond those is not known.

//!
//! The firmware reads its own interfaces from [`Layout`], the same tables these bytes are
//! written from, never by parsing them back (the client's parser would then check itself).

/// A GUID as it travels in a descriptor: the first three fields little-endian, the last eight
/// bytes as written.
pub type Guid = [u8; 16];

/// The wire bytes of the GUID `{d1-d2-d3-d4}`.
pub const fn guid(d1: u32, d2: u16, d3: u16, d4: [u8; 8]) -> Guid {
    let (a, b, c) = (d1.to_le_bytes(), d2.to_le_bytes(), d3.to_le_bytes());
    [a[0], a[1], a[2], a[3], b[0], b[1], c[0], c[1], d4[0], d4[1], d4[2], d4[3], d4[4], d4[5], d4[6], d4[7]]
}

/// A video format GUID for a FOURCC code: `{CODE-0000-0010-8000-00AA00389B71}` (UVC 1.5
/// Uncompressed Payload, table 2-1; `../shared/d435-protocol.md` section 2.3).
pub const fn fourcc(code: [u8; 4]) -> Guid {
    guid(u32::from_le_bytes(code), 0x0000, 0x0010, [0x80, 0x00, 0x00, 0xAA, 0x00, 0x38, 0x9B, 0x71])
}

/// Depth extension unit, `{C9606CCB-594C-4D25-AF47-CCC496435995}` (protocol document 4).
pub const DEPTH_XU_GUID: Guid =
    guid(0xC960_6CCB, 0x594C, 0x4D25, [0xAF, 0x47, 0xCC, 0xC4, 0x96, 0x43, 0x59, 0x95]);
/// Colour extension unit, `{B8EC416E-A3AC-4580-8D5C-0BEE1597E43D}` (the dump's unit 8).
pub const COLOR_XU_GUID: Guid =
    guid(0xB8EC_416E, 0xA3AC, 0x4580, [0x8D, 0x5C, 0x0B, 0xEE, 0x15, 0x97, 0xE4, 0x3D]);
/// "Z16 ", interface 1 format 1.
pub const Z16: Guid = fourcc(*b"Z16 ");
/// D16 (D3DFMT_D16 = 80), interface 1 format 2.
pub const D16: Guid = fourcc([0x50, 0, 0, 0]);
/// YUY2, interface 4 format 1.
pub const YUY2: Guid = fourcc(*b"YUY2");

/// One frame: (wWidth, wHeight, dwDefaultFrameInterval, dwFrameInterval list), 100 ns units.
pub type FrameSpec = (u16, u16, u32, &'static [u32]);

/// One format: (guidFormat, bBitsPerPixel, frames).
pub type FormatSpec = (Guid, u8, &'static [FrameSpec]);

/// VideoControl interface of the depth function (holds the depth XU and the status endpoint).
pub const DEPTH_CONTROL_INTERFACE: u8 = 0;
/// Depth extension unit id.
pub const DEPTH_XU_UNIT: u8 = 3;
/// The depth function's interrupt (status) endpoint.
pub const STATUS_ENDPOINT: u8 = 0x87;
/// VideoControl interface of the colour function.
pub const COLOR_CONTROL_INTERFACE: u8 = 3;
/// The vendor (hardware-monitor) interface and its bulk OUT and IN endpoints, USB 3 only.
pub const HWM_INTERFACE: (u8, u8, u8) = (5, 0x01, 0x81);
/// bcdUVC of both VideoControl interfaces (1.50).
pub const BCD_UVC: u16 = 0x0150;

/// A VideoStreaming interface as the firmware knows it.
#[derive(Debug, Clone, Copy)]
pub struct StreamingInterface {
    /// `bInterfaceNumber`.
    pub number: u8,
    /// The bulk IN endpoint its frames come on.
    pub endpoint: u8,
    /// The output terminal it streams from.
    pub terminal: u8,
    /// The formats and frames it offers, in descriptor order.
    pub formats: &'static [FormatSpec],
}

/// Depth (Z16, D16), IR and colour, in interface order.
pub const STREAMING: [StreamingInterface; 3] = [
    StreamingInterface { number: 1, endpoint: 0x82, terminal: 4, formats: DEPTH_FORMATS },
    StreamingInterface { number: 2, endpoint: 0x83, terminal: 5, formats: IR_FORMATS },
    StreamingInterface { number: 4, endpoint: 0x84, terminal: 9, formats: COLOR_FORMATS },
];

/// What the firmware offers on one link: which interfaces exist and which frames each format
/// lists there.
#[derive(Debug, Clone, Copy)]
pub struct Layout {
    /// SuperSpeed (USB 3) rather than high speed (USB 2).
    pub usb3: bool,
}

impl Layout {
    /// Every interface number of the configuration.
    pub fn interfaces(&self) -> impl Iterator<Item = u8> {
        self.video_interfaces().chain(self.hwm().map(|(i, _, _)| i))
    }

    /// The interfaces of class 14 (video), which the host's uvcvideo driver binds: the two
    /// VideoControl interfaces and the streaming ones.
    pub fn video_interfaces(&self) -> impl Iterator<Item = u8> {
        let mut v = [
            DEPTH_CONTROL_INTERFACE,
            COLOR_CONTROL_INTERFACE,
            STREAMING[0].number,
            STREAMING[1].number,
            STREAMING[2].number,
        ];
        v.sort_unstable();
        v.into_iter()
    }

    /// The vendor interface (interface, OUT endpoint, IN endpoint), if this link has one.
    pub fn hwm(&self) -> Option<(u8, u8, u8)> {
        self.usb3.then_some(HWM_INTERFACE)
    }

    /// The streaming interface `number`.
    pub fn streaming(&self, number: u8) -> Option<&'static StreamingInterface> {
        STREAMING.iter().find(|s| s.number == number)
    }

    /// The frames a format lists on this link, in frame-index order (index = position + 1).
    /// At USB 2 (protocol document sections 2.5 and 9, from users' reports): no 848x480,
    /// 1280x720 only at 6 fps, 640x480 at 30 fps at most.
    pub fn frames(&self, format: &FormatSpec) -> Vec<FrameSpec> {
        format.2.iter().filter_map(|&f| if self.usb3 { Some(f) } else { usb2_frame(f) }).collect()
    }
}

const I5: &[u32] = &[111111, 166666, 333333, 666666, 1666665];

/// Depth Z16 and D16 frames (interface 1, formats 1 and 2 have the same list).
pub const DEPTH_FRAMES: &[FrameSpec] = &[
    (256, 144, 33333, &[33333, 111111]),
    (424, 240, 111111, I5),
    (480, 270, 111111, I5),
    (640, 360, 111111, I5),
    (640, 480, 111111, I5),
    (848, 100, 33333, &[33333, 100000]),
    (848, 480, 111111, I5),
    (1280, 720, 333333, &[333333, 666666, 1666665]),
];

const IR_FRAMES: &[FrameSpec] = &[
    (424, 240, 111111, I5),
    (480, 270, 111111, I5),
    (640, 360, 111111, I5),
    (640, 480, 111111, I5),
    (848, 100, 33333, &[33333, 100000]),
    (848, 480, 111111, I5),
    (1280, 720, 333333, &[333333, 666666, 1666665]),
];

const Y8I_FRAMES: &[FrameSpec] = &[
    (424, 240, 111111, I5),
    (480, 270, 111111, I5),
    (640, 360, 111111, I5),
    (640, 480, 111111, I5),
    (848, 100, 33333, &[33333, 100000]),
    (848, 480, 111111, I5),
    (1280, 720, 333333, &[333333, 666666, 1666665]),
    (1280, 800, 333333, &[333333, 666666]),
];

const Y12I_FRAMES: &[FrameSpec] =
    &[(640, 400, 400000, &[400000, 666666]), (1280, 800, 400000, &[400000, 666666])];

const C4: &[u32] = &[166666, 333333, 666666, 1666665];
const SIX_FPS: &[u32] = &[1666665];

/// A frame as USB 2 offers it, or `None` (see [`Layout::frames`]).
fn usb2_frame(f: FrameSpec) -> Option<FrameSpec> {
    match (f.0, f.1) {
        (848, 480) => None,
        (1280, 720) => Some((1280, 720, SIX_FPS[0], SIX_FPS)),
        (640, 480) => Some((640, 480, f.2.max(C3[0]), C3)),
        _ => Some(f),
    }
}
const C3: &[u32] = &[333333, 666666, 1666665];

/// Colour YUY2 frames (interface 4, format 1).
pub const COLOR_FRAMES: &[FrameSpec] = &[
    (320, 180, 166666, &[166666, 333333, 1666665]),
    (320, 240, 166666, &[166666, 333333, 1666665]),
    (424, 240, 166666, C4),
    (640, 360, 166666, C4),
    (640, 480, 166666, C4),
    (848, 480, 166666, C4),
    (960, 540, 166666, C4),
    (1280, 720, 333333, C3),
    (1920, 1080, 333333, C3),
];

/// RW16 raw colour: its GUID is not a FOURCC GUID (`{52573136-661a-42a2-9065-d01814a8ef8a}`).
pub const RW16: Guid = guid(0x3631_5752, 0x1a66, 0xa242, [0x90, 0x65, 0xd0, 0x18, 0x14, 0xa8, 0xef, 0x8a]);

/// Depth interface formats: Z16 then D16 (both 16 bpp).
pub const DEPTH_FORMATS: &[FormatSpec] = &[(Z16, 16, DEPTH_FRAMES), (D16, 16, DEPTH_FRAMES)];

/// IR interface formats: L8 (`32000000`), UYVY, "Y8  ", "Y8I ", "Y12I".
pub const IR_FORMATS: &[FormatSpec] = &[
    (fourcc([0x32, 0, 0, 0]), 8, IR_FRAMES),
    (fourcc(*b"UYVY"), 16, IR_FRAMES),
    (fourcc(*b"Y8  "), 8, IR_FRAMES),
    (fourcc(*b"Y8I "), 16, Y8I_FRAMES),
    (fourcc(*b"Y12I"), 24, Y12I_FRAMES),
];

/// Colour interface formats: YUY2 then RW16.
pub const COLOR_FORMATS: &[FormatSpec] =
    &[(YUY2, 16, COLOR_FRAMES), (RW16, 16, &[(1920, 1080, 333333, &[333333])])];

fn le16(v: u16) -> [u8; 2] {
    v.to_le_bytes()
}

/// Intel's vendor id (both dumps).
pub const VENDOR_ID: u16 = 0x8086;
/// The D435's product id.
pub const PRODUCT_ID: u16 = 0x0b07;

/// The device descriptor at USB 3.2 (dump lines "Device Descriptor").
pub fn device_usb3() -> Vec<u8> {
    let mut d = vec![18, 1]; // bLength 18, bDescriptorType 1 (DEVICE)
    d.extend(le16(0x0320)); // bcdUSB 3.20
    d.extend([239, 2, 1]); // bDeviceClass 239 misc, bDeviceSubClass 2, bDeviceProtocol 1 (IAD)
    d.push(9); // bMaxPacketSize0 9 (2^9 = 512, SuperSpeed)
    d.extend(le16(VENDOR_ID));
    d.extend(le16(PRODUCT_ID));
    d.extend(le16(0x50e0)); // bcdDevice 50.e0
    d.extend([1, 2, 3, 1]); // iManufacturer 1, iProduct 2, iSerial 3, bNumConfigurations 1
    d
}

/// The device descriptor at USB 2.1 (issue #4042 dump: bcdUSB 2.10, bMaxPacketSize0 64,
/// bcdDevice 50.9d, iSerial 0).
pub fn device_usb2() -> Vec<u8> {
    let mut d = vec![18, 1];
    d.extend(le16(0x0210));
    d.extend([239, 2, 1, 64]);
    d.extend(le16(VENDOR_ID));
    d.extend(le16(PRODUCT_ID));
    d.extend(le16(0x509d));
    d.extend([1, 2, 0, 1]);
    d
}

/// The string descriptors the device answers (index, text), from the USB 3 dump. Index 3 is
/// the serial the dump shows (012345678901, probably a placeholder).
pub const STRINGS_USB3: &[(u8, &str)] = &[
    (1, "Intel(R) RealSense(TM) Depth Camera 435 "),
    (2, "Intel(R) RealSense(TM) Depth Camera 435 "),
    (3, "012345678901"),
    (5, "Intel(R) RealSense(TM) Depth Camera 435 with RGB Module Depth"),
    (6, "Intel(R) RealSense(TM) Depth Camera 435 with RGB Module RGB"),
    (8, "Intel(R) RealSense(TM) Depth Camera 435  Y"),
];

/// The strings at USB 2 (firmware 5.9.13 in the USB 2 dump): 1, 2 and 5 as that dump prints
/// them; 6 and 8 are past what it recovered and are taken to follow 5's naming *(inferred)*.
/// iSerial is 0 there, so no serial string is offered.
pub const STRINGS_USB2: &[(u8, &str)] = &[
    (1, "Intel(R) RealSense(TM) 435"),
    (2, "Intel(R) RealSense(TM) 435"),
    (5, "Intel(R) RealSense(TM) 435 with RGB Module Depth"),
    (6, "Intel(R) RealSense(TM) 435 with RGB Module RGB"),
    (8, "Intel(R) RealSense(TM) 435 Y"),
];

impl Layout {
    /// The string descriptors of this link (index, text).
    pub fn strings(&self) -> &'static [(u8, &'static str)] {
        if self.usb3 { STRINGS_USB3 } else { STRINGS_USB2 }
    }
}

struct Builder {
    usb3: bool,
    out: Vec<u8>,
}

impl Builder {
    fn iad(&mut self, first: u8, count: u8, i_function: u8) {
        // bLength 8, IAD, bFirstInterface, bInterfaceCount, class 14 video, subclass 3
        // (video interface collection), protocol 0, iFunction.
        self.out.extend([8, 11, first, count, 14, 3, 0, i_function]);
    }

    fn interface(&mut self, number: u8, num_endpoints: u8, class: u8, subclass: u8, i_interface: u8) {
        // bLength 9, INTERFACE, number, bAlternateSetting 0, bNumEndpoints, class, subclass,
        // protocol 0, iInterface.
        self.out.extend([9, 4, number, 0, num_endpoints, class, subclass, 0, i_interface]);
    }

    fn endpoint(
        &mut self,
        address: u8,
        attributes: u8,
        max_packet: u16,
        interval: u8,
        burst: u8,
        bytes_per_interval: u16,
    ) {
        let max_packet = if self.usb3 || attributes == 3 { max_packet } else { 512 };
        self.out.extend([7, 5, address, attributes]);
        self.out.extend(le16(max_packet));
        self.out.push(interval);
        if self.usb3 {
            // SuperSpeed endpoint companion: bLength 6, type 0x30, bMaxBurst (dump), bmAttributes
            // 0 and wBytesPerInterval (not printed: 0 for bulk, one packet for the interrupt
            // endpoint, inferred).
            self.out.extend([6, 0x30, burst, 0]);
            self.out.extend(le16(bytes_per_interval));
        }
    }

    fn vc_header(&mut self, total: u16, interfaces: &[u8]) {
        self.out.extend([12 + interfaces.len() as u8, 0x24, 1]);
        self.out.extend(le16(BCD_UVC));
        self.out.extend(le16(total));
        self.out.extend(48_000_000u32.to_le_bytes()); // dwClockFrequency 48 MHz
        self.out.push(interfaces.len() as u8);
        self.out.extend(interfaces);
    }

    fn camera_terminal(&mut self, id: u8, controls: [u8; 3]) {
        // bLength 18, CS_INTERFACE, INPUT_TERMINAL, id, wTerminalType 0x0201 camera,
        // bAssocTerminal 0, iTerminal 0, focal lengths 0/0/0, bControlSize 3, bmControls.
        self.out.extend([18, 0x24, 2, id]);
        self.out.extend(le16(0x0201));
        self.out.extend([0, 0, 0, 0, 0, 0, 0, 0, 3]);
        self.out.extend(controls);
    }

    fn processing_unit(&mut self, id: u8, source: u8, controls: [u8; 3]) {
        // bLength 13, PROCESSING_UNIT, id, source, wMaxMultiplier 16384, bControlSize 3,
        // bmControls, iProcessing 0, bmVideoStandards 0.
        self.out.extend([13, 0x24, 5, id, source]);
        self.out.extend(le16(16384));
        self.out.push(3);
        self.out.extend(controls);
        self.out.extend([0, 0]);
    }

    fn extension_unit(
        &mut self,
        id: u8,
        guid: Guid,
        num_controls: u8,
        source: u8,
        controls: [u8; 3],
        i_extension: u8,
    ) {
        // bLength 28 = 24 + 1 pin + 3 control bytes.
        self.out.extend([28, 0x24, 6, id]);
        self.out.extend(guid);
        self.out.extend([num_controls, 1, source, 3]);
        self.out.extend(controls);
        self.out.push(i_extension);
    }

    fn output_terminal(&mut self, id: u8, source: u8) {
        // bLength 9, OUTPUT_TERMINAL, id, wTerminalType 0x0101 USB streaming, bAssocTerminal
        // 0, bSourceID, iTerminal 0.
        self.out.extend([9, 0x24, 3, id]);
        self.out.extend(le16(0x0101));
        self.out.extend([0, source, 0]);
    }

    fn streaming(&mut self, s: &StreamingInterface) {
        let (endpoint, terminal_link, formats) = (s.endpoint, s.terminal, s.formats);
        let start = self.out.len();
        let n = formats.len() as u8;
        // VS input header: bLength 13 + n, INPUT_HEADER, bNumFormats, wTotalLength (patched
        // below), bEndpointAddress, bmInfo 0, bTerminalLink, bStillCaptureMethod 0,
        // bTriggerSupport 0, bTriggerUsage 0, bControlSize 1, bmaControls 28 (0x1C) each.
        self.out.extend([13 + n, 0x24, 1, n, 0, 0, endpoint, 0, terminal_link, 0, 0, 0, 1]);
        self.out.extend(std::iter::repeat_n(28, formats.len()));
        for (index, format) in formats.iter().enumerate() {
            let (guid, bpp, _) = format;
            let frames = Layout { usb3: self.usb3 }.frames(format);
            // FORMAT_FRAME_BASED: bLength 28, index, bNumFrameDescriptors, guid, bpp,
            // bDefaultFrameIndex 1, aspect 0/0, bmInterlaceFlags 0, bCopyProtect 0,
            // bVariableSize 0.
            self.out.extend([28, 0x24, 0x10, index as u8 + 1, frames.len() as u8]);
            self.out.extend(guid);
            self.out.extend([*bpp, 1, 0, 0, 0, 0, 0]);
            for (fi, &(w, h, default, intervals)) in frames.iter().enumerate() {
                let bits = u32::from(w) * u32::from(h) * u32::from(*bpp);
                let fps = |i: u32| 10_000_000 / i;
                let min_rate = bits * intervals.iter().map(|&i| fps(i)).min().unwrap_or(0);
                let max_rate = bits * intervals.iter().map(|&i| fps(i)).max().unwrap_or(0);
                self.out.extend([26 + 4 * intervals.len() as u8, 0x24, 0x11, fi as u8 + 1, 0]);
                self.out.extend(le16(w));
                self.out.extend(le16(h));
                self.out.extend(min_rate.to_le_bytes());
                self.out.extend(max_rate.to_le_bytes());
                self.out.extend(default.to_le_bytes());
                self.out.push(intervals.len() as u8);
                self.out.extend((u32::from(w) * u32::from(*bpp) / 8).to_le_bytes());
                for i in intervals {
                    self.out.extend(i.to_le_bytes());
                }
            }
            // COLORFORMAT: bLength 6, all three fields 0 (unspecified).
            self.out.extend([6, 0x24, 0x0D, 0, 0, 0]);
        }
        let total = (self.out.len() - start) as u16;
        self.out[start + 4..start + 6].copy_from_slice(&le16(total));
    }
}

fn config(usb3: bool) -> Vec<u8> {
    let mut b = Builder { usb3, out: Vec::with_capacity(3062) };
    // Configuration: bLength 9, CONFIGURATION, wTotalLength (patched), bNumInterfaces 6,
    // bConfigurationValue 1, iConfiguration 0, bmAttributes 0x80 (bus powered) at USB 3 and
    // 0xC0 at USB 2, bMaxPower 90 (dump: 180 mA at 2 mA units, inferred) / 55 (110 mA).
    // bNumInterfaces: 6 at USB 3; 5 at USB 2 (issue #4042), taken to be the five video
    // interfaces without the vendor one (inferred: the XU tunnel then carries HWM commands).
    let (attributes, power, interfaces) = if usb3 { (0x80, 90, 6) } else { (0xC0, 55, 5) };
    b.out.extend([9, 2, 0, 0, interfaces, 1, 0, attributes, power]);

    // Depth function: IAD 0..3, iFunction 5.
    let [depth, ir, color] = &STREAMING;
    b.iad(DEPTH_CONTROL_INTERFACE, 3, 5);
    b.interface(DEPTH_CONTROL_INTERFACE, 1, 14, 1, 5);
    b.vc_header(91, &[depth.number, ir.number]);
    b.camera_terminal(1, [0x00, 0x00, 0x20]); // bmControls 0x00200000
    b.processing_unit(2, 1, [0x00, 0x02, 0x00]); // bmControls 0x00000200: Gain
    b.extension_unit(DEPTH_XU_UNIT, DEPTH_XU_GUID, 16, 2, [0xff, 0xdd, 0x00], 6);
    b.output_terminal(depth.terminal, DEPTH_XU_UNIT);
    b.output_terminal(ir.terminal, DEPTH_XU_UNIT);
    b.endpoint(STATUS_ENDPOINT, 3, 64, 6, 0, 64); // interrupt IN, 64 bytes, bInterval 6
    // Class-specific interrupt endpoint descriptor (UVC 1.5 table 3-12): bLength 5,
    // CS_ENDPOINT, EP_INTERRUPT 3, wMaxTransferSize 64. Not printed by lsusb; its 5 bytes are
    // what the printed lengths fall short of wTotalLength 3062 by (inferred).
    b.out.extend([5, 0x25, 3, 64, 0]);

    b.interface(depth.number, 1, 14, 2, 5);
    b.streaming(depth);
    b.endpoint(depth.endpoint, 2, 1024, 0, 15, 0);

    b.interface(ir.number, 1, 14, 2, 8);
    b.streaming(ir);
    b.endpoint(ir.endpoint, 2, 1024, 0, 15, 0);

    // Colour function: IAD 3..5, iFunction 6.
    b.iad(COLOR_CONTROL_INTERFACE, 2, 6);
    b.interface(COLOR_CONTROL_INTERFACE, 0, 14, 1, 6);
    b.vc_header(81, &[color.number]);
    b.camera_terminal(6, [0x0e, 0x00, 0x00]); // AE mode, AE priority, exposure absolute
    b.processing_unit(7, 6, [0x7f, 0x17, 0x00]); // bmControls 0x0000177f
    b.extension_unit(8, COLOR_XU_GUID, 2, 7, [0x03, 0x00, 0x00], 0);
    b.output_terminal(color.terminal, 7);

    b.interface(color.number, 1, 14, 2, 6);
    b.streaming(color);
    b.endpoint(color.endpoint, 2, 1024, 0, 15, 0);

    // Vendor-specific hardware-monitor interface: class 255/0/0, bulk 0x01 OUT and 0x81 IN.
    if let Some((iface, out_ep, in_ep)) = (Layout { usb3 }).hwm() {
        b.interface(iface, 2, 255, 0, 0);
        b.endpoint(out_ep, 2, 1024, 0, 15, 0);
        b.endpoint(in_ep, 2, 1024, 0, 15, 0);
    }

    let total = b.out.len() as u16;
    b.out[2..4].copy_from_slice(&le16(total));
    b.out
}

/// The full configuration descriptor at USB 3.2 (3062 bytes, like the dump's wTotalLength).
pub fn config_usb3() -> Vec<u8> {
    config(true)
}

/// The configuration at USB 2 (inferred layout, see the module docs).
pub fn config_usb2() -> Vec<u8> {
    config(false)
}
