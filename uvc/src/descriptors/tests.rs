//! Descriptor parsers on bytes of the real D435 (`../shared/d435-lsusb/d435_usb3_lkml_2023-02-09.txt`).
//! The literal arrays are typed from the dump, field by field; `config_usb3()` is the whole
//! configuration rebuilt by the simulator from the same dump, and must contain them verbatim.

use super::*;
use crate::sim::d435_descriptors::{config_usb2, config_usb3, device_usb2, device_usb3};

/// Device descriptor, dump lines 38-52.
const DEVICE: [u8; 18] = [
    18, // bLength
    1,  // bDescriptorType DEVICE
    0x20, 0x03, // bcdUSB 3.20
    239,  // bDeviceClass Miscellaneous
    2,    // bDeviceSubClass
    1,    // bDeviceProtocol Interface Association
    9,    // bMaxPacketSize0 9 (2^9 = 512)
    0x86, 0x80, // idVendor 0x8086
    0x07, 0x0b, // idProduct 0x0b07
    0xe0, 0x50, // bcdDevice 50.e0
    1,    // iManufacturer
    2,    // iProduct
    3,    // iSerial
    1,    // bNumConfigurations
];

/// Depth extension unit, dump "EXTENSION_UNIT" under interface 0.
const DEPTH_XU: [u8; 28] = [
    28, 0x24, 0x06, // bLength 28, CS_INTERFACE, EXTENSION_UNIT
    3,    // bUnitID 3
    // guidExtensionCode {cb6c60c9-4c59-254d-af47-ccc496435995}, wire order
    0xcb, 0x6c, 0x60, 0xc9, 0x4c, 0x59, 0x25, 0x4d, 0xaf, 0x47, 0xcc, 0xc4, 0x96, 0x43, 0x59, 0x95,
    16, // bNumControl 16
    1,  // bNrPins 1
    2,  // baSourceID(0) 2
    3,  // bControlSize 3
    0xff, 0xdd, 0x00, // bmControls
    6,    // iExtension 6
];

/// Depth processing unit: ID 2, source 1, wMaxMultiplier 16384, bmControls 0x00000200 (Gain).
const DEPTH_PU: [u8; 13] = [13, 0x24, 0x05, 2, 1, 0x00, 0x40, 3, 0x00, 0x02, 0x00, 0, 0];

/// Depth camera terminal: ID 1, type 0x0201, focal lengths 0, bControlSize 3, bmControls 0x00200000.
const DEPTH_IT: [u8; 18] = [18, 0x24, 0x02, 1, 0x01, 0x02, 0, 0, 0, 0, 0, 0, 0, 0, 3, 0x00, 0x00, 0x20];

/// VC header of interface 0: bcdUVC 1.50, wTotalLength 91, 48 MHz, interfaces 1 and 2.
const DEPTH_VC_HEADER: [u8; 14] = [14, 0x24, 0x01, 0x50, 0x01, 91, 0, 0x00, 0x6c, 0xdc, 0x02, 2, 1, 2];

/// Output terminal 4 (depth): type 0x0101 USB streaming, source 3.
const DEPTH_OT: [u8; 9] = [9, 0x24, 0x03, 4, 0x01, 0x01, 0, 3, 0];

/// VS input header of interface 1: 2 formats, wTotalLength 755, EP 130 = 0x82, terminal link 4,
/// bControlSize 1, bmaControls 28, 28.
const DEPTH_VS_HEADER: [u8; 15] = [15, 0x24, 0x01, 2, 0xf3, 0x02, 0x82, 0, 4, 0, 0, 0, 1, 28, 28];

/// FORMAT_FRAME_BASED 1 of interface 1: Z16, 8 frames, 16 bpp, default frame 1.
const Z16_FORMAT: [u8; 28] = [
    28, 0x24, 0x10, 1, 8, // bLength, CS_INTERFACE, FORMAT_FRAME_BASED, bFormatIndex 1, 8 frames
    0x5a, 0x31, 0x36, 0x20, 0x00, 0x00, 0x10, 0x00, 0x80, 0x00, 0x00, 0xaa, 0x00, 0x38, 0x9b,
    0x71, // "Z16 "
    16, 1, 0, 0, 0x00, 0,
    0, // bpp 16, default frame 1, aspect 0/0, interlace 0, copy protect 0, variable size 0
];

/// FRAME_FRAME_BASED 7 of format 1: 848x480, bit rates 39075840..586137600, default 111111,
/// 5 intervals, 1696 bytes per line.
const Z16_848X480: [u8; 46] = [
    46, 0x24, 0x11, 7, 0x00, // bLength 46, FRAME_FRAME_BASED, bFrameIndex 7, bmCapabilities 0
    0x50, 0x03, 0xe0, 0x01, // wWidth 848, wHeight 480
    0x00, 0x40, 0x54, 0x02, // dwMinBitRate 39075840
    0x00, 0xc0, 0xef, 0x22, // dwMaxBitRate 586137600
    0x07, 0xb2, 0x01, 0x00, // dwDefaultFrameInterval 111111
    5,    // bFrameIntervalType 5
    0xa0, 0x06, 0x00, 0x00, // dwBytesPerLine 1696
    0x07, 0xb2, 0x01, 0x00, // 111111 (90 fps)
    0x0a, 0x8b, 0x02, 0x00, // 166666 (60 fps)
    0x15, 0x16, 0x05, 0x00, // 333333 (30 fps)
    0x2a, 0x2c, 0x0a, 0x00, // 666666 (15 fps)
    0x69, 0x6e, 0x19, 0x00, // 1666665 (6 fps)
];

fn find(hay: &[u8], needle: &[u8]) -> Option<usize> {
    hay.windows(needle.len()).position(|w| w == needle)
}

#[test]
fn device_descriptor_matches_dump() {
    let d = DeviceDescriptor::parse(&DEVICE).unwrap();
    assert_eq!(d.bcd_usb, 0x0320);
    assert_eq!((d.device_class, d.device_subclass, d.device_protocol), (239, 2, 1));
    assert_eq!(d.max_packet_size0, 9);
    assert_eq!((d.vendor_id, d.product_id), (0x8086, 0x0b07));
    assert_eq!(d.bcd_device, 0x50e0);
    assert_eq!(d.firmware_hint(), (5, 14, 0));
    assert_eq!((d.i_manufacturer, d.i_product, d.i_serial, d.num_configurations), (1, 2, 3, 1));
    assert_eq!(device_usb3(), DEVICE.to_vec());
    assert_eq!(Link::detect(&d, Speed::Unknown), Link::Usb3);
}

#[test]
fn usb2_link_is_detected_and_explained() {
    let d = DeviceDescriptor::parse(&device_usb2()).unwrap();
    assert_eq!(d.bcd_usb, 0x0210);
    assert_eq!(d.max_packet_size0, 64);
    assert_eq!(d.firmware_hint(), (5, 9, 13)); // issue #4042: firmware 05.09.13.00
    assert_eq!(Link::detect(&d, Speed::Unknown), Link::Usb2);
    assert_eq!(Link::detect(&d, Speed::High), Link::Usb2);
    // The host's word wins over the descriptor.
    let d3 = DeviceDescriptor::parse(&DEVICE).unwrap();
    assert_eq!(Link::detect(&d3, Speed::High), Link::Usb2);
    assert!(Link::Usb2.describe().contains("848x480"));
    // And the USB 2 configuration indeed has no 848x480 depth frame.
    let c = Configuration::parse(&config_usb2()).unwrap();
    assert_eq!(c.header.num_interfaces, 5);
    let (_, vs) = c.video_streams().find(|(i, _)| i.number() == 1).unwrap();
    assert!(vs.format(&Guid::Z16).unwrap().frame(848, 480).is_none());
    assert!(c.hwm_bulk_interface().is_none());
}

#[test]
fn device_descriptor_mutations_rejected() {
    let mut bad = DEVICE;
    bad[0] = 17;
    assert!(matches!(
        DeviceDescriptor::parse(&bad).unwrap_err().problem,
        ParseProblem::BadLength { field: "bLength", .. }
    ));
    let mut bad = DEVICE;
    bad[1] = 2;
    assert!(matches!(DeviceDescriptor::parse(&bad).unwrap_err().problem, ParseProblem::BadType { .. }));
    let mut bad = DEVICE;
    bad[17] = 0;
    assert_eq!(DeviceDescriptor::parse(&bad).unwrap_err().offset, 17);
    assert!(matches!(
        DeviceDescriptor::parse(&DEVICE[..17]).unwrap_err().problem,
        ParseProblem::Truncated { .. }
    ));
}

#[test]
fn extension_unit_matches_dump() {
    let xu = ExtensionUnit::parse(&DEPTH_XU).unwrap();
    assert_eq!(xu.id, 3);
    assert_eq!(xu.guid, Guid::DEPTH_XU);
    assert_eq!(xu.guid.to_string(), "C9606CCB-594C-4D25-AF47-CCC496435995");
    assert_eq!(xu.num_controls, 16);
    assert_eq!(xu.sources, vec![2]);
    assert_eq!(xu.controls, vec![0xff, 0xdd, 0x00]);
    assert_eq!(xu.i_extension, 6);
    // Selectors 1 (HWMONITOR), 2, 3, 4, 9 are advertised; 0xff 0xdd = bits 0-7, 8, 10-12, 14, 15.
    for sel in [1, 2, 3, 4, 7, 9, 11] {
        assert!(xu.has_control(sel), "selector {sel}");
    }
    assert!(!xu.has_control(10) && !xu.has_control(14) && !xu.has_control(17));
}

#[test]
fn extension_unit_mutations_rejected() {
    let mut bad = DEPTH_XU;
    bad[0] = 27; // bLength one short of 24 + 1 + 3
    let e = ExtensionUnit::parse(&bad).unwrap_err();
    assert!(matches!(e.problem, ParseProblem::BadLength { field: "bLength", .. }), "{e}");
    let mut bad = DEPTH_XU;
    bad[23] = 4; // bControlSize 4: runs past bLength
    assert!(ExtensionUnit::parse(&bad).is_err());
    let mut bad = DEPTH_XU;
    bad[20] = 3; // bNumControls fewer than the 14 bits set
    assert_eq!(ExtensionUnit::parse(&bad).unwrap_err().offset, 20);
    assert!(matches!(
        ExtensionUnit::parse(&DEPTH_XU[..20]).unwrap_err().problem,
        ParseProblem::Truncated { .. }
    ));
}

#[test]
fn units_and_terminals_match_dump() {
    let pu = ProcessingUnit::parse(&DEPTH_PU).unwrap();
    assert_eq!((pu.id, pu.source_id, pu.max_multiplier), (2, 1, 16384));
    assert!(pu.has_gain());
    assert_eq!(pu.video_standards, Some(0));
    let it = InputTerminal::parse(&DEPTH_IT).unwrap();
    assert_eq!((it.id, it.terminal_type), (1, 0x0201));
    assert_eq!(it.focal_lengths, Some((0, 0, 0)));
    assert_eq!(it.controls, vec![0x00, 0x00, 0x20]);
    let ot = OutputTerminal::parse(&DEPTH_OT).unwrap();
    assert_eq!((ot.id, ot.terminal_type, ot.source_id), (4, 0x0101, 3));
    let h = VcHeader::parse(&DEPTH_VC_HEADER).unwrap();
    assert_eq!((h.bcd_uvc, h.total_length, h.clock_frequency), (0x0150, 91, 48_000_000));
    assert_eq!(h.interfaces, vec![1, 2]);

    let mut bad = DEPTH_PU;
    bad[0] = 14;
    assert!(ProcessingUnit::parse(&bad).is_err());
    let mut bad = DEPTH_IT;
    bad[14] = 2; // bControlSize disagrees with bLength
    assert!(InputTerminal::parse(&bad).is_err());
    let mut bad = DEPTH_OT;
    bad[3] = 0; // terminal id 0 is reserved
    assert!(OutputTerminal::parse(&bad).is_err());
    let mut bad = DEPTH_VC_HEADER;
    bad[11] = 3; // bInCollection 3 but only 2 interface bytes
    assert!(VcHeader::parse(&bad).is_err());
    let mut bad = DEPTH_VC_HEADER;
    bad[4] = 0x02; // bcdUVC 2.50
    assert!(VcHeader::parse(&bad).is_err());
}

#[test]
fn vs_header_format_and_frame_match_dump() {
    let h = VsInputHeader::parse(&DEPTH_VS_HEADER).unwrap();
    assert_eq!((h.num_formats, h.total_length, h.endpoint_address, h.terminal_link), (2, 755, 0x82, 4));
    assert_eq!(h.controls, vec![vec![28], vec![28]]);
    let f = Frame::parse_at(&Z16_848X480, 0, FormatKind::FrameBased).unwrap();
    assert_eq!((f.index, f.width, f.height), (7, 848, 480));
    assert_eq!((f.min_bit_rate, f.max_bit_rate), (39_075_840, 586_137_600));
    assert_eq!(f.default_interval, 111_111);
    assert_eq!(f.bytes_per_line, Some(1696));
    assert_eq!(f.intervals, FrameIntervals::Discrete(vec![111_111, 166_666, 333_333, 666_666, 1_666_665]));
    assert_eq!(f.interval_for_fps(90), Some(111_111));
    assert_eq!(f.interval_for_fps(60), Some(166_666));
    assert_eq!(f.interval_for_fps(30), Some(333_333));
    assert_eq!(f.interval_for_fps(45), None);
    assert_eq!(f.fps_list(), vec![90, 60, 30, 15, 6]);

    let mut bad = Z16_848X480;
    bad[21] = 6; // six intervals announced, five present
    assert!(Frame::parse_at(&bad, 0, FormatKind::FrameBased).is_err());
    let mut bad = Z16_848X480;
    bad[26..30].copy_from_slice(&[0; 4]); // a zero interval
    assert_eq!(Frame::parse_at(&bad, 0, FormatKind::FrameBased).unwrap_err().offset, 26);
    let mut bad = DEPTH_VS_HEADER;
    bad[3] = 3; // three formats but two control bytes
    assert!(VsInputHeader::parse(&bad).is_err());
    let mut bad = DEPTH_VS_HEADER;
    bad[6] = 0x02; // an OUT endpoint
    assert!(VsInputHeader::parse(&bad).is_err());
}

#[test]
fn rebuilt_configuration_contains_the_literal_descriptors() {
    let c = config_usb3();
    let xu = find(&c, &DEPTH_XU).expect("XU bytes");
    let pu = find(&c, &DEPTH_PU).expect("PU bytes");
    let it = find(&c, &DEPTH_IT).expect("IT bytes");
    let h = find(&c, &DEPTH_VC_HEADER).expect("VC header bytes");
    assert!(h < it && it < pu && pu < xu);
    let vs = find(&c, &DEPTH_VS_HEADER).expect("VS header bytes");
    let z16 = find(&c, &Z16_FORMAT).expect("Z16 format bytes");
    let f7 = find(&c, &Z16_848X480).expect("848x480 frame bytes");
    assert!(vs < z16 && z16 < f7);
    assert_eq!(find(&c, &DEPTH_OT).map(|o| o > xu), Some(true));
}

#[test]
fn whole_d435_configuration_parses_like_the_dump() {
    let bytes = config_usb3();
    assert_eq!(bytes.len(), 3062, "wTotalLength of the dump");
    let c = Configuration::parse(&bytes).unwrap();
    assert_eq!(c.header.total_length, 3062);
    assert_eq!((c.header.num_interfaces, c.header.configuration_value, c.header.attributes), (6, 1, 0x80));
    assert_eq!(c.associations.len(), 2);
    assert_eq!(
        (c.associations[0].first_interface, c.associations[0].interface_count, c.associations[0].i_function),
        (0, 3, 5)
    );
    assert_eq!(
        (c.associations[1].first_interface, c.associations[1].interface_count, c.associations[1].i_function),
        (3, 2, 6)
    );
    let numbers: Vec<u8> = c.interfaces.iter().map(Interface::number).collect();
    assert_eq!(numbers, vec![0, 1, 2, 3, 4, 5]);

    // Depth VC: header lists 1 and 2, chain IT 1 -> PU 2 -> XU 3 -> OT 4, OT 5.
    let (i0, vc) = c.control_for_stream(1).unwrap();
    assert_eq!(i0.number(), 0);
    assert_eq!(vc.header.interfaces, vec![1, 2]);
    assert_eq!(vc.units.iter().map(VcUnit::id).collect::<Vec<_>>(), vec![1, 2, 3, 4, 5]);
    assert_eq!(vc.processing_unit().unwrap().id, 2);
    let (xi, xu) = c.find_extension_unit(&Guid::DEPTH_XU).unwrap();
    assert_eq!((xi.number(), xu.id), (0, 3));
    let ep = &i0.endpoints[0];
    assert_eq!(
        (
            ep.descriptor.address,
            ep.descriptor.transfer_type(),
            ep.descriptor.max_packet_size,
            ep.descriptor.interval
        ),
        (0x87, TransferType::Interrupt, 64, 6)
    );
    assert_eq!(ep.companion.as_ref().unwrap().max_burst, 0);
    assert_eq!(ep.class_specific.len(), 1);

    // Colour VC: interface 3, no endpoint, PU 7, XU 8 with the colour GUID, OT 9.
    let (i3, cvc) = c.control_for_stream(4).unwrap();
    assert_eq!(i3.number(), 3);
    assert!(i3.endpoints.is_empty());
    assert_eq!(cvc.header.total_length, 81);
    assert_eq!(cvc.processing_unit().unwrap().controls, vec![0x7f, 0x17, 0x00]);
    assert_eq!(cvc.extension_unit(&Guid::COLOR_XU).unwrap().id, 8);
    assert_eq!(cvc.output_terminal(9).unwrap().source_id, 7);

    // Depth VS: Z16 is format 1, 848x480 is its frame 7; D16 format 2 has the same frames.
    let streams: Vec<_> = c.video_streams().collect();
    assert_eq!(streams.len(), 3);
    let (i1, depth) = streams[0];
    assert_eq!(i1.number(), 1);
    assert_eq!(
        (depth.header.endpoint_address, depth.header.terminal_link, depth.header.total_length),
        (0x82, 4, 755)
    );
    let z16 = depth.format(&Guid::Z16).unwrap();
    assert_eq!((z16.index, z16.bits_per_pixel, z16.frames.len()), (1, 16, 8));
    assert_eq!(z16.frame(848, 480).unwrap().index, 7);
    assert_eq!(z16.frame_bytes(z16.frame(848, 480).unwrap()), 848 * 480 * 2);
    assert_eq!(z16.color_matching, Some((0, 0, 0)));
    assert_eq!(depth.format(&Guid::D16).unwrap().index, 2);
    let e = i1.endpoint(TransferType::Bulk, true).unwrap();
    assert_eq!((e.address, e.max_packet_size), (0x82, 1024));
    assert_eq!(i1.endpoints[0].companion.as_ref().unwrap().max_burst, 15);

    // IR VS: 5 formats, wTotalLength 1498, EP 0x83, terminal 5.
    let (_, ir) = streams[1];
    assert_eq!(
        (ir.formats.len(), ir.header.total_length, ir.header.endpoint_address, ir.header.terminal_link),
        (5, 1498, 0x83, 5)
    );
    assert_eq!(ir.formats[3].guid.as_fourcc(), Some(*b"Y8I "));
    assert_eq!(ir.formats[3].frames.len(), 8);

    // Colour VS: YUY2 format 1 with 9 frames, 640x480 at 60/30/15/6; RW16 not a FOURCC GUID.
    let (i4, color) = streams[2];
    assert_eq!((i4.number(), color.header.endpoint_address, color.header.total_length), (4, 0x84, 475));
    let yuy2 = color.format(&Guid::YUY2).unwrap();
    assert_eq!((yuy2.index, yuy2.frames.len()), (1, 9));
    assert_eq!(yuy2.frame(640, 480).unwrap().fps_list(), vec![60, 30, 15, 6]);
    assert_eq!(color.formats[1].guid.as_fourcc(), None);

    // Vendor interface 5: HWM bulk pipe.
    assert_eq!(c.hwm_bulk_interface(), Some((5, 0x01, 0x81)));
}

fn offset_of(bytes: &[u8], needle: &[u8]) -> usize {
    find(bytes, needle).unwrap()
}

#[test]
fn configuration_mutations_rejected() {
    let good = config_usb3();
    let check = |mutate: &dyn Fn(&mut Vec<u8>), what: &str| {
        let mut b = good.clone();
        mutate(&mut b);
        let e = Configuration::parse(&b).expect_err(what);
        assert!(!e.to_string().is_empty());
        e
    };
    // wTotalLength disagrees with the buffer.
    check(&|b| b[2] = b[2].wrapping_add(1), "wTotalLength");
    // Truncated: every prefix of the configuration fails.
    for cut in [1, 8, 9, 100, 1000, 3061] {
        assert!(Configuration::parse(&good[..cut]).is_err(), "cut at {cut}");
    }
    // bNumInterfaces.
    check(&|b| b[4] = 7, "bNumInterfaces");
    // A zero bLength somewhere in the middle.
    let xu = offset_of(&good, &DEPTH_XU);
    let e = check(&|b| b[xu] = 0, "bLength 0");
    assert_eq!(e.offset, xu);
    // VC header wTotalLength.
    let h = offset_of(&good, &DEPTH_VC_HEADER);
    let e = check(&|b| b[h + 5] = 90, "VC wTotalLength");
    assert_eq!(e.offset, h + 5);
    // VS header wTotalLength and bNumFormats.
    let vs = offset_of(&good, &DEPTH_VS_HEADER);
    check(&|b| b[vs + 4] = 0xf4, "VS wTotalLength");
    // bNumFrameDescriptors of Z16.
    let z = offset_of(&good, &Z16_FORMAT);
    let e = check(&|b| b[z + 4] = 7, "bNumFrameDescriptors");
    assert_eq!(e.offset, z + 4);
    // bFrameIndex out of order.
    let f7 = offset_of(&good, &Z16_848X480);
    check(&|b| b[f7 + 3] = 9, "bFrameIndex");
    // bNumEndpoints of interface 1.
    let i1 = offset_of(&good, &[9, 4, 1, 0, 1, 14, 2, 0, 5]);
    check(&|b| b[i1 + 4] = 2, "bNumEndpoints");
    // bmAttributes bit 7 cleared.
    check(&|b| b[7] = 0x00, "bmAttributes");
}
