//! Cross-check: the simulator's D435 descriptors, parsed by the crate's parsers, against the
//! text of the real `lsusb -v` dump (`../shared/d435-lsusb/d435_usb3_lkml_2023-02-09.txt`), read
//! at run time. Every descriptor lsusb prints must appear in the same order with the same
//! bLength/type/subtype, and every format and frame field must match.

use uvc::Connector;
use uvc::descriptors::{Configuration, FrameIntervals, split_descriptors};
use uvc::sim::d435_descriptors::config_usb3;

const DUMP: &str =
    concat!(env!("CARGO_MANIFEST_DIR"), "/../../shared/d435-lsusb/d435_usb3_lkml_2023-02-09.txt");

/// One printed descriptor: its fields as (name, first value token).
type Printed = Vec<(String, String)>;

fn printed_descriptors(text: &str) -> Vec<Printed> {
    let mut out: Vec<Printed> = Vec::new();
    let mut in_config = false;
    for line in text.lines().filter(|l| !l.starts_with('#')) {
        let t = line.trim();
        if t.starts_with("Configuration Descriptor:") {
            in_config = true;
        }
        if t.starts_with("Binary Object Store") {
            in_config = false;
        }
        if !in_config {
            continue;
        }
        if t.ends_with("Descriptor:") || t == "Interface Association:" {
            out.push(Vec::new());
            continue;
        }
        let mut parts = t.split_whitespace();
        if let (Some(k), Some(v), Some(cur)) = (parts.next(), parts.next(), out.last_mut()) {
            // "dwFrameInterval( 0)  33333" splits as "dwFrameInterval(", "0)", "33333".
            if k.ends_with('(') {
                let v2 = parts.next().unwrap_or_default();
                cur.push((format!("{k}{v}"), v2.to_string()));
            } else {
                cur.push((k.to_string(), v.to_string()));
            }
        }
    }
    out
}

fn field<'a>(d: &'a Printed, name: &str) -> &'a str {
    d.iter().find(|(k, _)| k == name).map(|(_, v)| v.as_str()).unwrap_or_else(|| panic!("no {name} in {d:?}"))
}

fn num(d: &Printed, name: &str) -> u64 {
    let v = field(d, name);
    if let Some(h) = v.strip_prefix("0x") {
        u64::from_str_radix(h, 16).unwrap()
    } else {
        v.parse().unwrap_or_else(|_| panic!("{name} = {v}"))
    }
}

#[test]
fn descriptor_sequence_matches_lsusb_text() {
    let text = std::fs::read_to_string(DUMP).expect("the shared D435 dump");
    let printed = printed_descriptors(&text);
    let bytes = config_usb3();
    // lsusb folds SuperSpeed companions (0x30) into the endpoint and does not print the
    // class-specific endpoint descriptor (0x25).
    let ours: Vec<&[u8]> = split_descriptors(&bytes, 0)
        .unwrap()
        .into_iter()
        .map(|(_, d)| d)
        .filter(|d| d[1] != 0x30 && d[1] != 0x25)
        .collect();
    assert_eq!(ours.len(), printed.len(), "descriptor count");
    for (i, (d, p)) in ours.iter().zip(&printed).enumerate() {
        assert_eq!(u64::from(d[0]), num(p, "bLength"), "descriptor {i} bLength");
        assert_eq!(u64::from(d[1]), num(p, "bDescriptorType"), "descriptor {i} bDescriptorType");
        if d[1] == 0x24 {
            assert_eq!(u64::from(d[2]), num(p, "bDescriptorSubtype"), "descriptor {i} subtype");
        }
        if d[1] == 5 {
            assert_eq!(u64::from(d[2]), num(p, "bEndpointAddress"), "descriptor {i} endpoint");
            assert_eq!(u64::from(u16::from_le_bytes([d[4], d[5]])), num(p, "wMaxPacketSize"));
        }
    }
}

#[test]
fn formats_and_frames_match_lsusb_text() {
    let text = std::fs::read_to_string(DUMP).expect("the shared D435 dump");
    let printed = printed_descriptors(&text);
    let formats: Vec<&Printed> =
        printed.iter().filter(|p| p.iter().any(|(k, _)| k == "guidFormat")).collect();
    let frames: Vec<&Printed> = printed.iter().filter(|p| p.iter().any(|(k, _)| k == "wWidth")).collect();
    let config = Configuration::parse(&config_usb3()).unwrap();
    let ours_formats: Vec<_> = config.video_streams().flat_map(|(_, vs)| vs.formats.iter()).collect();
    assert_eq!(ours_formats.len(), formats.len());
    let mut fi = 0;
    for (f, p) in ours_formats.iter().zip(&formats) {
        let hex: String = f.guid.0.iter().map(|b| format!("{b:02x}")).collect();
        let printed_hex: String = field(p, "guidFormat").chars().filter(char::is_ascii_hexdigit).collect();
        assert_eq!(hex, printed_hex, "format {} GUID", f.index);
        assert_eq!(u64::from(f.index), num(p, "bFormatIndex"));
        assert_eq!(f.frames.len() as u64, num(p, "bNumFrameDescriptors"));
        assert_eq!(u64::from(f.bits_per_pixel), num(p, "bBitsPerPixel"));
        assert_eq!(u64::from(f.default_frame_index), num(p, "bDefaultFrameIndex"));
        for fr in &f.frames {
            let p = frames[fi];
            fi += 1;
            assert_eq!(u64::from(fr.index), num(p, "bFrameIndex"));
            assert_eq!((u64::from(fr.width), u64::from(fr.height)), (num(p, "wWidth"), num(p, "wHeight")));
            assert_eq!(u64::from(fr.min_bit_rate), num(p, "dwMinBitRate"), "{}x{}", fr.width, fr.height);
            assert_eq!(u64::from(fr.max_bit_rate), num(p, "dwMaxBitRate"), "{}x{}", fr.width, fr.height);
            assert_eq!(u64::from(fr.default_interval), num(p, "dwDefaultFrameInterval"));
            assert_eq!(fr.bytes_per_line.map(u64::from), Some(num(p, "dwBytesPerLine")));
            let FrameIntervals::Discrete(list) = &fr.intervals else { panic!("continuous") };
            assert_eq!(list.len() as u64, num(p, "bFrameIntervalType"));
            for (k, iv) in list.iter().enumerate() {
                assert_eq!(u64::from(*iv), num(p, &format!("dwFrameInterval({k})")));
            }
        }
    }
    assert_eq!(fi, frames.len());
}

#[test]
fn usb2_device_descriptor_matches_issue_4042_dump() {
    let text = std::fs::read_to_string(concat!(
        env!("CARGO_MANIFEST_DIR"),
        "/../../shared/d435-lsusb/d435_usb2_issue4042.txt"
    ))
    .expect("the shared USB 2 dump");
    let value = |name: &str| -> String {
        text.lines()
            .filter(|l| !l.starts_with('#'))
            .find_map(|l| {
                let mut p = l.split_whitespace();
                (p.next() == Some(name)).then(|| p.next().unwrap_or_default().to_string())
            })
            .unwrap_or_else(|| panic!("{name}"))
    };
    let d = uvc::descriptors::DeviceDescriptor::parse(&uvc::sim::d435_descriptors::device_usb2()).unwrap();
    assert_eq!(format!("{}.{:02x}", d.bcd_usb >> 8, d.bcd_usb & 0xFF), value("bcdUSB"));
    assert_eq!(d.max_packet_size0.to_string(), value("bMaxPacketSize0"));
    assert_eq!(format!("{:#06x}", d.product_id), value("idProduct"));
    assert_eq!(format!("{:02x}.{:02x}", d.bcd_device >> 8, d.bcd_device & 0xFF), value("bcdDevice"));
    assert_eq!(d.i_serial.to_string(), value("iSerial"));
    let c = uvc::descriptors::Configuration::parse(&uvc::sim::d435_descriptors::config_usb2()).unwrap();
    assert_eq!(c.header.num_interfaces.to_string(), value("bNumInterfaces"));
    assert_eq!(format!("{:#04x}", c.header.attributes), value("bmAttributes"));
    assert_eq!(uvc::descriptors::Link::detect(&d, uvc::Speed::Unknown), uvc::descriptors::Link::Usb2);
    // The strings the dump prints beside their indices (iManufacturer, iProduct, the depth
    // function's iFunction) are the ones the simulated camera answers at USB 2.
    let string = |name: &str| -> (u8, String) {
        let line = text.lines().find(|l| l.split_whitespace().next() == Some(name)).unwrap();
        let mut p = line.split_whitespace().skip(1);
        let index = p.next().unwrap().parse().unwrap();
        (index, p.collect::<Vec<_>>().join(" "))
    };
    let sim = uvc::sim::SimD435::new(uvc::sim::SimOptions {
        link: uvc::descriptors::Link::Usb2,
        ..Default::default()
    });
    let t = sim.connector().open().unwrap();
    for name in ["iManufacturer", "iProduct", "iFunction"] {
        let (index, want) = string(name);
        assert_eq!(t.read_string(index).unwrap(), want, "{name}");
    }
}

/// The simulated firmware answers from its own table of interfaces, formats and frames
/// (`d435_descriptors::Layout`), not by parsing its descriptors. Both must say the same: the
/// client's parser reading the bytes finds exactly what the firmware's table holds, on both
/// links.
#[test]
fn the_firmware_layout_is_what_its_descriptors_say() {
    use uvc::descriptors::{Configuration, FrameIntervals, Guid, TransferType};
    use uvc::sim::d435_descriptors::{self as d, Layout};
    for usb3 in [true, false] {
        let bytes = if usb3 { d::config_usb3() } else { d::config_usb2() };
        let c = Configuration::parse(&bytes).unwrap();
        let layout = Layout { usb3 };
        let numbers: Vec<u8> = c.interfaces.iter().map(|i| i.number()).collect();
        assert_eq!(numbers, layout.interfaces().collect::<Vec<_>>(), "usb3 {usb3}");
        let video: Vec<u8> =
            c.interfaces.iter().filter(|i| i.descriptor.class == 14).map(|i| i.number()).collect();
        assert_eq!(video, layout.video_interfaces().collect::<Vec<_>>());
        assert_eq!(c.hwm_bulk_interface(), layout.hwm());
        let (xu_iface, xu) = c.find_extension_unit(&Guid(d::DEPTH_XU_GUID)).unwrap();
        assert_eq!((xu_iface.number(), xu.id), (d::DEPTH_CONTROL_INTERFACE, d::DEPTH_XU_UNIT));
        assert_eq!(Guid(d::DEPTH_XU_GUID), Guid::DEPTH_XU);
        let status = xu_iface.endpoint(TransferType::Interrupt, true).unwrap();
        assert_eq!(status.address, d::STATUS_ENDPOINT);
        for (iface, vc) in c.video_controls() {
            assert_eq!(vc.header.bcd_uvc, d::BCD_UVC, "interface {}", iface.number());
        }
        assert_eq!(c.video_streams().count(), d::STREAMING.len());
        for (iface, vs) in c.video_streams() {
            let spec = layout.streaming(iface.number()).unwrap();
            assert_eq!(vs.header.endpoint_address, spec.endpoint);
            assert_eq!(vs.formats.len(), spec.formats.len());
            for (k, (f, fs)) in vs.formats.iter().zip(spec.formats).enumerate() {
                assert_eq!((f.index as usize, f.guid, f.bits_per_pixel), (k + 1, Guid(fs.0), fs.1));
                let frames = layout.frames(fs);
                assert_eq!(f.frames.len(), frames.len(), "interface {} format {}", iface.number(), k + 1);
                for (j, (fr, &(w, h, default, intervals))) in f.frames.iter().zip(&frames).enumerate() {
                    assert_eq!(
                        (fr.index as usize, fr.width, fr.height, fr.default_interval),
                        (j + 1, w, h, default)
                    );
                    assert_eq!(fr.intervals, FrameIntervals::Discrete(intervals.to_vec()));
                }
            }
        }
    }
}

/// What users report of a D435 on USB 2 (protocol document sections 2.5 and 9): no 848x480,
/// 1280x720 at 6 fps only, 640x480 at 30 fps at most.
#[test]
fn usb2_offers_the_modes_users_report() {
    use uvc::sim::d435_descriptors::{self as d, Layout};
    let usb2 = Layout { usb3: false };
    for s in &d::STREAMING {
        for f in s.formats {
            for (w, h, default, intervals) in usb2.frames(f) {
                assert_ne!((w, h), (848, 480), "interface {}", s.number);
                assert!(intervals.contains(&default));
                let fastest = intervals.iter().min().unwrap();
                if (w, h) == (1280, 720) {
                    assert_eq!(intervals, &[1_666_665], "1280x720 on interface {}", s.number);
                }
                if (w, h) == (640, 480) {
                    assert!(*fastest >= 333_333, "640x480 faster than 30 fps on interface {}", s.number);
                }
            }
        }
    }
    let z16 = &d::DEPTH_FORMATS[0];
    assert!(Layout { usb3: true }.frames(z16).iter().any(|f| (f.0, f.1) == (848, 480)));
}
