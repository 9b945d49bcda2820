//! Pure parsers for the USB descriptors the D435 sends: `fn(&[u8]) -> Result<_, ParseError>`,
//! no I/O, tested on bytes rebuilt field by field from a real D435's `lsusb -v`
//! (`../shared/d435-lsusb/d435_usb3_lkml_2023-02-09.txt`).
//!
//! Standard descriptors follow USB 3.2 chapter 9 (device 9.6.1, configuration 9.6.3, interface
//! association 9.6.4, interface 9.6.5, endpoint 9.6.6, SuperSpeed endpoint companion 9.6.7); the
//! video class ones are in [`uvc`] (UVC 1.5, section 3). Nothing here hard-codes an interface
//! number, unit id, format or frame index: librealsense's own notes say indices differ per
//! firmware (`../shared/d435-protocol.md` section 1.2), so callers look things up by role (GUID,
//! subclass, endpoint type).
//!
//! Every length field is checked against the bytes actually present and against the structure
//! it describes; a mismatch is a [`ParseError`] naming the descriptor and its byte offset.

pub mod uvc;

use crate::error::{ParseError, ParseProblem, Reader};

pub use self::uvc::{
    ExtensionUnit, Format, FormatKind, Frame, FrameIntervals, Guid, InputTerminal, OutputTerminal,
    ProcessingUnit, VcHeader, VcUnit, VideoControl, VideoStreaming, VsInputHeader,
};

/// `bDescriptorType` values (USB 3.2 table 9-6; UVC 1.5 table A-4 for the class-specific ones).
pub mod descriptor_type {
    /// Device descriptor.
    pub const DEVICE: u8 = 1;
    /// Configuration descriptor.
    pub const CONFIGURATION: u8 = 2;
    /// String descriptor.
    pub const STRING: u8 = 3;
    /// Interface descriptor.
    pub const INTERFACE: u8 = 4;
    /// Endpoint descriptor.
    pub const ENDPOINT: u8 = 5;
    /// Interface association descriptor.
    pub const INTERFACE_ASSOCIATION: u8 = 11;
    /// Binary device object store.
    pub const BOS: u8 = 15;
    /// Class-specific interface descriptor (UVC `CS_INTERFACE`).
    pub const CS_INTERFACE: u8 = 0x24;
    /// Class-specific endpoint descriptor (UVC `CS_ENDPOINT`).
    pub const CS_ENDPOINT: u8 = 0x25;
    /// SuperSpeed endpoint companion.
    pub const SS_ENDPOINT_COMPANION: u8 = 0x30;
}

/// Interface class codes used here (usb.org class codes).
pub mod class {
    /// Video (UVC).
    pub const VIDEO: u8 = 0x0E;
    /// Vendor specific: the D435's hardware-monitor bulk interface.
    pub const VENDOR: u8 = 0xFF;
    /// UVC subclass: VideoControl.
    pub const SC_VIDEOCONTROL: u8 = 0x01;
    /// UVC subclass: VideoStreaming.
    pub const SC_VIDEOSTREAMING: u8 = 0x02;
}

fn check_header(r: &Reader<'_>, len: usize, exact: bool, ty: u8) -> Result<(), ParseError> {
    r.need(2)?;
    let b_length = r.u8(0)? as usize;
    let ok = if exact { b_length == len } else { b_length >= len };
    if !ok {
        return Err(r.err(
            0,
            ParseProblem::BadLength {
                field: "bLength",
                value: b_length,
                expected: if exact { format!("{len}") } else { format!(">= {len}") },
            },
        ));
    }
    r.need(b_length)?;
    let b_type = r.u8(1)?;
    if b_type != ty {
        return Err(r.err(
            1,
            ParseProblem::BadType {
                field: "bDescriptorType",
                value: b_type.into(),
                expected: format!("{ty}"),
            },
        ));
    }
    Ok(())
}

/// The device descriptor (USB 3.2 section 9.6.1), 18 bytes.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct DeviceDescriptor {
    /// `bcdUSB`: 0x0320 for the D435 on a USB 3 link, 0x0210 on USB 2 (issue #4042 dump).
    pub bcd_usb: u16,
    /// `bDeviceClass` (239 = miscellaneous, with IADs).
    pub device_class: u8,
    /// `bDeviceSubClass`.
    pub device_subclass: u8,
    /// `bDeviceProtocol`.
    pub device_protocol: u8,
    /// `bMaxPacketSize0`: an exponent (2^9 = 512) at SuperSpeed, a byte count below.
    pub max_packet_size0: u8,
    /// `idVendor`.
    pub vendor_id: u16,
    /// `idProduct`.
    pub product_id: u16,
    /// `bcdDevice`: on D4xx it encodes the firmware, see [`DeviceDescriptor::firmware_hint`].
    pub bcd_device: u16,
    /// `iManufacturer`.
    pub i_manufacturer: u8,
    /// `iProduct`.
    pub i_product: u8,
    /// `iSerialNumber`.
    pub i_serial: u8,
    /// `bNumConfigurations`.
    pub num_configurations: u8,
}

impl DeviceDescriptor {
    /// Descriptor length.
    pub const LEN: usize = 18;

    /// Parse a device descriptor.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "device descriptor", 0);
        check_header(&r, Self::LEN, true, descriptor_type::DEVICE)?;
        if buf.len() != Self::LEN {
            return Err(r.err(
                0,
                ParseProblem::BadLength { field: "buffer", value: buf.len(), expected: "18".into() },
            ));
        }
        let d = DeviceDescriptor {
            bcd_usb: r.u16(2)?,
            device_class: r.u8(4)?,
            device_subclass: r.u8(5)?,
            device_protocol: r.u8(6)?,
            max_packet_size0: r.u8(7)?,
            vendor_id: r.u16(8)?,
            product_id: r.u16(10)?,
            bcd_device: r.u16(12)?,
            i_manufacturer: r.u8(14)?,
            i_product: r.u8(15)?,
            i_serial: r.u8(16)?,
            num_configurations: r.u8(17)?,
        };
        if d.num_configurations == 0 {
            return Err(r.err(
                17,
                ParseProblem::BadValue {
                    field: "bNumConfigurations",
                    value: 0,
                    reason: "a device has at least one configuration",
                },
            ));
        }
        Ok(d)
    }

    /// The firmware version `bcdDevice` suggests, as (major, minor, patch): on D4xx the nibbles
    /// read 5 . 0x09 . 0xd for firmware 5.9.13 (issue #4042: `bcdDevice 50.9d` with firmware
    /// 05.09.13.00; `../shared/d435-lsusb/README.md`). A hint only: the hardware monitor's GVD
    /// reply is the authority (see [`crate::hwm::Gvd`]).
    pub fn firmware_hint(&self) -> (u8, u8, u8) {
        let b = self.bcd_device;
        ((b >> 12) as u8, ((b >> 4) & 0xFF) as u8, (b & 0xF) as u8)
    }
}

/// What the USB link a D4xx enumerated on means for streaming.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Link {
    /// USB 3 (SuperSpeed): every profile, including 848x480 Z16 at 90 fps.
    Usb3,
    /// USB 2 (high speed): the camera offers a reduced profile list.
    Usb2,
}

impl Link {
    /// Decide the link from what the host reports and, failing that, from the descriptor
    /// (`bcdUSB` below 3.00 or a `bMaxPacketSize0` that is a byte count rather than the
    /// SuperSpeed exponent 9).
    pub fn detect(device: &DeviceDescriptor, speed: Speed) -> Link {
        match speed {
            Speed::Super => Link::Usb3,
            Speed::High | Speed::Full | Speed::Low => Link::Usb2,
            Speed::Unknown => {
                if device.bcd_usb >= 0x0300 && device.max_packet_size0 == 9 {
                    Link::Usb3
                } else {
                    Link::Usb2
                }
            }
        }
    }

    /// What the link means for brickseg, in a sentence for logs and `brickseg devices`.
    pub fn describe(self) -> &'static str {
        match self {
            Link::Usb3 => "USB 3 link: all depth profiles available, including 848x480 Z16 at 30/60/90 fps",
            // d435-protocol.md sections 2.5 and 9: on USB 2 the 848x480 depth profile is not
            // offered at all, 1280x720 only at 6 fps, 640x480 at up to 30 fps (issues #4962,
            // #3958, #8735); usually a USB 2 cable, a loose or reversed connector, or a hub.
            Link::Usb2 => {
                "USB 2 link: the D435 does not offer 848x480 depth here (640x480 at up to 30 fps, \
                 1280x720 at 6 fps only); check the cable, connector orientation and port (must be USB 3)"
            }
        }
    }
}

/// The configuration descriptor's own 9 bytes (USB 3.2 section 9.6.3).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct ConfigHeader {
    /// `wTotalLength`: this descriptor and everything under it.
    pub total_length: u16,
    /// `bNumInterfaces`.
    pub num_interfaces: u8,
    /// `bConfigurationValue`.
    pub configuration_value: u8,
    /// `iConfiguration`.
    pub i_configuration: u8,
    /// `bmAttributes` (bit 6 self powered, bit 5 remote wake-up; bit 7 must be 1).
    pub attributes: u8,
    /// `bMaxPower`, raw: units of 8 mA at SuperSpeed, 2 mA below.
    pub max_power_raw: u8,
}

/// An interface association descriptor (USB 3.2 section 9.6.4): groups a video function's
/// VideoControl interface with its VideoStreaming interfaces.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InterfaceAssociation {
    /// `bFirstInterface`.
    pub first_interface: u8,
    /// `bInterfaceCount`.
    pub interface_count: u8,
    /// `bFunctionClass`.
    pub function_class: u8,
    /// `bFunctionSubClass`.
    pub function_subclass: u8,
    /// `bFunctionProtocol`.
    pub function_protocol: u8,
    /// `iFunction`.
    pub i_function: u8,
}

impl InterfaceAssociation {
    /// Descriptor length.
    pub const LEN: usize = 8;

    /// Parse an IAD.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        Self::parse_at(buf, 0)
    }

    fn parse_at(buf: &[u8], base: usize) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "interface association descriptor", base);
        check_header(&r, Self::LEN, true, descriptor_type::INTERFACE_ASSOCIATION)?;
        let iad = InterfaceAssociation {
            first_interface: r.u8(2)?,
            interface_count: r.u8(3)?,
            function_class: r.u8(4)?,
            function_subclass: r.u8(5)?,
            function_protocol: r.u8(6)?,
            i_function: r.u8(7)?,
        };
        if iad.interface_count == 0 {
            return Err(r.err(
                3,
                ParseProblem::BadValue {
                    field: "bInterfaceCount",
                    value: 0,
                    reason: "an association groups at least one interface",
                },
            ));
        }
        Ok(iad)
    }
}

/// An interface descriptor (USB 3.2 section 9.6.5).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct InterfaceDescriptor {
    /// `bInterfaceNumber`.
    pub number: u8,
    /// `bAlternateSetting`.
    pub alternate_setting: u8,
    /// `bNumEndpoints` (not counting endpoint 0).
    pub num_endpoints: u8,
    /// `bInterfaceClass`.
    pub class: u8,
    /// `bInterfaceSubClass`.
    pub subclass: u8,
    /// `bInterfaceProtocol`.
    pub protocol: u8,
    /// `iInterface`.
    pub i_interface: u8,
}

impl InterfaceDescriptor {
    /// Descriptor length.
    pub const LEN: usize = 9;

    /// Parse an interface descriptor.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        Self::parse_at(buf, 0)
    }

    fn parse_at(buf: &[u8], base: usize) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "interface descriptor", base);
        check_header(&r, Self::LEN, true, descriptor_type::INTERFACE)?;
        Ok(InterfaceDescriptor {
            number: r.u8(2)?,
            alternate_setting: r.u8(3)?,
            num_endpoints: r.u8(4)?,
            class: r.u8(5)?,
            subclass: r.u8(6)?,
            protocol: r.u8(7)?,
            i_interface: r.u8(8)?,
        })
    }
}

/// Endpoint transfer type (`bmAttributes` bits 1..0).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum TransferType {
    /// Control.
    Control,
    /// Isochronous.
    Isochronous,
    /// Bulk: every D4xx streaming endpoint (`../shared/d435-protocol.md` section 1.3).
    Bulk,
    /// Interrupt: the VideoControl status endpoint.
    Interrupt,
}

/// An endpoint descriptor (USB 3.2 section 9.6.6).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct EndpointDescriptor {
    /// `bEndpointAddress`: bit 7 = IN.
    pub address: u8,
    /// `bmAttributes`.
    pub attributes: u8,
    /// `wMaxPacketSize` (bits 10..0 the size; bits 12..11 extra transactions at high speed).
    pub max_packet_size: u16,
    /// `bInterval`.
    pub interval: u8,
}

impl EndpointDescriptor {
    /// Descriptor length (9 for audio-class endpoints, which the D435 has none of, is accepted).
    pub const LEN: usize = 7;

    /// Parse an endpoint descriptor.
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        Self::parse_at(buf, 0)
    }

    fn parse_at(buf: &[u8], base: usize) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "endpoint descriptor", base);
        check_header(&r, Self::LEN, false, descriptor_type::ENDPOINT)?;
        let len = r.u8(0)? as usize;
        if len != 7 && len != 9 {
            return Err(r.err(
                0,
                ParseProblem::BadLength { field: "bLength", value: len, expected: "7 (or 9)".into() },
            ));
        }
        let address = r.u8(2)?;
        if address & 0x70 != 0 || address & 0x0F == 0 {
            return Err(r.err(
                2,
                ParseProblem::BadValue {
                    field: "bEndpointAddress",
                    value: address.into(),
                    reason: "reserved bits set or endpoint 0",
                },
            ));
        }
        Ok(EndpointDescriptor {
            address,
            attributes: r.u8(3)?,
            max_packet_size: r.u16(4)?,
            interval: r.u8(6)?,
        })
    }

    /// True for an IN (device-to-host) endpoint.
    pub fn is_in(&self) -> bool {
        self.address & 0x80 != 0
    }

    /// The transfer type.
    pub fn transfer_type(&self) -> TransferType {
        match self.attributes & 0x03 {
            0 => TransferType::Control,
            1 => TransferType::Isochronous,
            2 => TransferType::Bulk,
            _ => TransferType::Interrupt,
        }
    }
}

/// The SuperSpeed endpoint companion (USB 3.2 section 9.6.7), 6 bytes after each endpoint on a
/// USB 3 link (lsusb prints only its `bMaxBurst`).
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct SsEndpointCompanion {
    /// `bMaxBurst`: packets per burst minus one (15 on the D435's bulk endpoints).
    pub max_burst: u8,
    /// `bmAttributes`.
    pub attributes: u8,
    /// `wBytesPerInterval` (periodic endpoints only).
    pub bytes_per_interval: u16,
}

impl SsEndpointCompanion {
    /// Descriptor length.
    pub const LEN: usize = 6;

    fn parse_at(buf: &[u8], base: usize) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "SuperSpeed endpoint companion", base);
        check_header(&r, Self::LEN, true, descriptor_type::SS_ENDPOINT_COMPANION)?;
        let max_burst = r.u8(2)?;
        if max_burst > 15 {
            return Err(r.err(
                2,
                ParseProblem::BadValue { field: "bMaxBurst", value: max_burst.into(), reason: "at most 15" },
            ));
        }
        Ok(SsEndpointCompanion { max_burst, attributes: r.u8(3)?, bytes_per_interval: r.u16(4)? })
    }
}

/// An endpoint with what follows it.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Endpoint {
    /// The endpoint descriptor.
    pub descriptor: EndpointDescriptor,
    /// Its SuperSpeed companion, present on USB 3 links.
    pub companion: Option<SsEndpointCompanion>,
    /// Class-specific endpoint descriptors (UVC: the 5-byte interrupt endpoint descriptor).
    pub class_specific: Vec<Vec<u8>>,
}

/// What an interface's class-specific descriptors say.
#[derive(Debug, Clone, PartialEq)]
pub enum InterfaceKind {
    /// UVC VideoControl (subclass 1).
    VideoControl(VideoControl),
    /// UVC VideoStreaming (subclass 2).
    VideoStreaming(VideoStreaming),
    /// Anything else (vendor interface, HID); its non-endpoint descriptors kept raw.
    Other(Vec<Vec<u8>>),
}

/// One alternate setting of an interface with its class descriptors and endpoints.
#[derive(Debug, Clone, PartialEq)]
pub struct Interface {
    /// The interface descriptor.
    pub descriptor: InterfaceDescriptor,
    /// The class-specific content.
    pub kind: InterfaceKind,
    /// The endpoints, in descriptor order.
    pub endpoints: Vec<Endpoint>,
}

impl Interface {
    /// The interface number.
    pub fn number(&self) -> u8 {
        self.descriptor.number
    }

    /// The first endpoint of the given type and direction.
    pub fn endpoint(&self, ty: TransferType, is_in: bool) -> Option<&EndpointDescriptor> {
        self.endpoints.iter().map(|e| &e.descriptor).find(|e| e.transfer_type() == ty && e.is_in() == is_in)
    }
}

/// A whole configuration: header, IADs and interfaces.
#[derive(Debug, Clone, PartialEq)]
pub struct Configuration {
    /// The configuration descriptor itself.
    pub header: ConfigHeader,
    /// Interface associations in order.
    pub associations: Vec<InterfaceAssociation>,
    /// Interfaces (every alternate setting) in order.
    pub interfaces: Vec<Interface>,
}

/// Split a descriptor run into `(offset, bytes)` pieces, checking every `bLength`.
pub fn split_descriptors(buf: &[u8], base: usize) -> Result<Vec<(usize, &[u8])>, ParseError> {
    let mut out = Vec::new();
    let mut off = 0;
    while off < buf.len() {
        let rest = &buf[off..];
        if rest.len() < 2 {
            return Err(ParseError::truncated("descriptor header", base + off, 2, rest.len()));
        }
        let len = rest[0] as usize;
        if len < 2 {
            return Err(ParseError::new(
                "descriptor",
                base + off,
                ParseProblem::BadLength { field: "bLength", value: len, expected: ">= 2".into() },
            ));
        }
        if len > rest.len() {
            return Err(ParseError::truncated("descriptor", base + off, len, rest.len()));
        }
        out.push((base + off, &rest[..len]));
        off += len;
    }
    Ok(out)
}

struct PendingInterface<'a> {
    descriptor: InterfaceDescriptor,
    offset: usize,
    class_descs: Vec<(usize, &'a [u8])>,
    other: Vec<Vec<u8>>,
    endpoints: Vec<Endpoint>,
}

impl PendingInterface<'_> {
    fn finish(self) -> Result<Interface, ParseError> {
        let d = &self.descriptor;
        if self.endpoints.len() != d.num_endpoints as usize {
            return Err(ParseError::new(
                "interface descriptor",
                self.offset + 4,
                ParseProblem::BadLength {
                    field: "bNumEndpoints",
                    value: d.num_endpoints as usize,
                    expected: format!("{} (endpoints present)", self.endpoints.len()),
                },
            ));
        }
        let kind = match (d.class, d.subclass) {
            (class::VIDEO, class::SC_VIDEOCONTROL) => {
                InterfaceKind::VideoControl(uvc::parse_video_control(&self.class_descs, self.offset)?)
            }
            (class::VIDEO, class::SC_VIDEOSTREAMING) => {
                InterfaceKind::VideoStreaming(uvc::parse_video_streaming(&self.class_descs, self.offset)?)
            }
            _ => {
                let mut other = self.other;
                other.extend(self.class_descs.iter().map(|(_, b)| b.to_vec()));
                InterfaceKind::Other(other)
            }
        };
        Ok(Interface { descriptor: self.descriptor, kind, endpoints: self.endpoints })
    }
}

impl Configuration {
    /// Parse a complete configuration descriptor (`wTotalLength` bytes, as `GET_DESCRIPTOR`
    /// returns it and `Transport::config_descriptor` hands it over).
    pub fn parse(buf: &[u8]) -> Result<Self, ParseError> {
        let r = Reader::new(buf, "configuration descriptor", 0);
        check_header(&r, 9, true, descriptor_type::CONFIGURATION)?;
        let header = ConfigHeader {
            total_length: r.u16(2)?,
            num_interfaces: r.u8(4)?,
            configuration_value: r.u8(5)?,
            i_configuration: r.u8(6)?,
            attributes: r.u8(7)?,
            max_power_raw: r.u8(8)?,
        };
        if header.total_length as usize != buf.len() {
            return Err(r.err(
                2,
                ParseProblem::BadLength {
                    field: "wTotalLength",
                    value: header.total_length as usize,
                    expected: format!("{} (bytes present)", buf.len()),
                },
            ));
        }
        if header.attributes & 0x80 == 0 {
            return Err(r.err(
                7,
                ParseProblem::BadValue {
                    field: "bmAttributes",
                    value: header.attributes.into(),
                    reason: "bit 7 is reserved and must be 1",
                },
            ));
        }
        let mut associations = Vec::new();
        let mut interfaces = Vec::new();
        let mut current: Option<PendingInterface<'_>> = None;
        for (off, d) in split_descriptors(&buf[9..], 9)? {
            match d[1] {
                descriptor_type::INTERFACE_ASSOCIATION => {
                    if let Some(p) = current.take() {
                        interfaces.push(p.finish()?);
                    }
                    associations.push(InterfaceAssociation::parse_at(d, off)?);
                }
                descriptor_type::INTERFACE => {
                    if let Some(p) = current.take() {
                        interfaces.push(p.finish()?);
                    }
                    let descriptor = InterfaceDescriptor::parse_at(d, off)?;
                    current = Some(PendingInterface {
                        descriptor,
                        offset: off,
                        class_descs: Vec::new(),
                        other: Vec::new(),
                        endpoints: Vec::new(),
                    });
                }
                descriptor_type::ENDPOINT => {
                    let p = current.as_mut().ok_or_else(|| {
                        ParseError::new(
                            "endpoint descriptor",
                            off,
                            ParseProblem::Missing { what: "an interface before it".into() },
                        )
                    })?;
                    p.endpoints.push(Endpoint {
                        descriptor: EndpointDescriptor::parse_at(d, off)?,
                        companion: None,
                        class_specific: Vec::new(),
                    });
                }
                descriptor_type::SS_ENDPOINT_COMPANION => {
                    let ep = current.as_mut().and_then(|p| p.endpoints.last_mut()).ok_or_else(|| {
                        ParseError::new(
                            "SuperSpeed endpoint companion",
                            off,
                            ParseProblem::Missing { what: "an endpoint before it".into() },
                        )
                    })?;
                    if ep.companion.is_some() {
                        return Err(ParseError::new(
                            "SuperSpeed endpoint companion",
                            off,
                            ParseProblem::BadValue {
                                field: "bDescriptorType",
                                value: 0x30,
                                reason: "second companion for one endpoint",
                            },
                        ));
                    }
                    ep.companion = Some(SsEndpointCompanion::parse_at(d, off)?);
                }
                descriptor_type::CS_ENDPOINT => {
                    let ep = current.as_mut().and_then(|p| p.endpoints.last_mut()).ok_or_else(|| {
                        ParseError::new(
                            "class-specific endpoint descriptor",
                            off,
                            ParseProblem::Missing { what: "an endpoint before it".into() },
                        )
                    })?;
                    ep.class_specific.push(d.to_vec());
                }
                descriptor_type::CS_INTERFACE => {
                    let p = current.as_mut().ok_or_else(|| {
                        ParseError::new(
                            "class-specific interface descriptor",
                            off,
                            ParseProblem::Missing { what: "an interface before it".into() },
                        )
                    })?;
                    if !p.endpoints.is_empty() && p.descriptor.class == class::VIDEO {
                        return Err(ParseError::new(
                            "class-specific interface descriptor",
                            off,
                            ParseProblem::BadValue {
                                field: "bDescriptorType",
                                value: 0x24,
                                reason: "UVC class descriptors must precede the interface's endpoints",
                            },
                        ));
                    }
                    p.class_descs.push((off, d));
                }
                descriptor_type::DEVICE | descriptor_type::CONFIGURATION => {
                    return Err(ParseError::new(
                        "descriptor",
                        off,
                        ParseProblem::BadType {
                            field: "bDescriptorType",
                            value: d[1].into(),
                            expected: "no device/configuration descriptor inside a configuration".into(),
                        },
                    ));
                }
                _ => {
                    if let Some(p) = current.as_mut() {
                        p.other.push(d.to_vec());
                    }
                }
            }
        }
        if let Some(p) = current.take() {
            interfaces.push(p.finish()?);
        }
        let mut numbers: Vec<u8> = interfaces.iter().map(|i| i.descriptor.number).collect();
        numbers.sort_unstable();
        numbers.dedup();
        if numbers.len() != header.num_interfaces as usize {
            return Err(r.err(
                4,
                ParseProblem::BadLength {
                    field: "bNumInterfaces",
                    value: header.num_interfaces as usize,
                    expected: format!("{} (distinct interfaces present)", numbers.len()),
                },
            ));
        }
        for (i, iad) in associations.iter().enumerate() {
            let last = iad.first_interface as usize + iad.interface_count as usize;
            if !(iad.first_interface as usize..last).all(|n| numbers.contains(&(n as u8))) {
                return Err(ParseError::new(
                    "interface association descriptor",
                    0,
                    ParseProblem::Missing {
                        what: format!("interfaces {}..{} of association {i}", iad.first_interface, last),
                    },
                ));
            }
        }
        Ok(Configuration { header, associations, interfaces })
    }

    /// Alternate setting 0 of interface `number`.
    pub fn interface(&self, number: u8) -> Option<&Interface> {
        self.interfaces.iter().find(|i| i.descriptor.number == number && i.descriptor.alternate_setting == 0)
    }

    /// Every VideoControl interface with its parsed class descriptors.
    pub fn video_controls(&self) -> impl Iterator<Item = (&Interface, &VideoControl)> {
        self.interfaces.iter().filter_map(|i| match &i.kind {
            InterfaceKind::VideoControl(vc) => Some((i, vc)),
            _ => None,
        })
    }

    /// Every VideoStreaming interface with its parsed class descriptors.
    pub fn video_streams(&self) -> impl Iterator<Item = (&Interface, &VideoStreaming)> {
        self.interfaces.iter().filter_map(|i| match &i.kind {
            InterfaceKind::VideoStreaming(vs) => Some((i, vs)),
            _ => None,
        })
    }

    /// The VideoControl interface holding the extension unit with `guid`, and that unit.
    pub fn find_extension_unit(&self, guid: &Guid) -> Option<(&Interface, &ExtensionUnit)> {
        self.video_controls().find_map(|(i, vc)| vc.extension_unit(guid).map(|xu| (i, xu)))
    }

    /// The VideoControl interface whose header lists streaming interface `vs`.
    pub fn control_for_stream(&self, vs: u8) -> Option<(&Interface, &VideoControl)> {
        self.video_controls().find(|(_, vc)| vc.header.interfaces.contains(&vs))
    }

    /// The vendor-specific interface with a bulk OUT and a bulk IN endpoint: the D435's
    /// hardware-monitor pipe (interface 5 on the D435 dump; librealsense finds it by class 0xFF,
    /// `../shared/d435-protocol.md` section 3.1).
    pub fn hwm_bulk_interface(&self) -> Option<(u8, u8, u8)> {
        self.interfaces.iter().filter(|i| i.descriptor.class == class::VENDOR).find_map(|i| {
            let out = i.endpoint(TransferType::Bulk, false)?;
            let inp = i.endpoint(TransferType::Bulk, true)?;
            Some((i.number(), out.address, inp.address))
        })
    }
}

#[cfg(test)]
mod tests;

/// The link speed the device enumerated at.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Hash)]
pub enum Speed {
    /// USB 1.x low speed (1.5 Mbit/s).
    Low,
    /// USB 1.x full speed (12 Mbit/s).
    Full,
    /// USB 2 high speed (480 Mbit/s): the D435 then offers no 848x480 depth.
    High,
    /// USB 3 SuperSpeed (5 Gbit/s) or faster.
    Super,
    /// The platform could not tell.
    Unknown,
}
