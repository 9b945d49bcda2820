//! Property tests: every parser survives arbitrary and mutated bytes (an `Err`, never a panic),
//! and every codec round-trips. The fuzz targets in `uvc/tests/fuzz` explore the same parsers
//! further; these run in the normal suite.

use proptest::prelude::*;
use uvc::advanced::{DepthTable, Group};
use uvc::calib::{CoefficientsTable, RgbTable};
use uvc::descriptors::{Configuration, DeviceDescriptor, ExtensionUnit, VsInputHeader};
use uvc::hwm::{self, Command, Gvd};
use uvc::payload::{self, HeaderSpec};
use uvc::probe::ProbeCommit;
use uvc::sim::d435_descriptors::config_usb3;

fn config() -> &'static [u8] {
    static C: std::sync::OnceLock<Vec<u8>> = std::sync::OnceLock::new();
    C.get_or_init(config_usb3)
}

proptest! {
    #![proptest_config(ProptestConfig { cases: 256, .. ProptestConfig::default() })]

    #[test]
    fn configuration_survives_mutation(pos in 0usize..3062, value: u8, cut in 0usize..3063) {
        let mut b = config().to_vec();
        b[pos] = value;
        let _ = Configuration::parse(&b);
        let _ = Configuration::parse(&b[..cut]);
    }

    #[test]
    fn configuration_mutation_of_a_length_is_caught(pos in 0usize..3062, delta in 1u8..=255) {
        // Changing any bLength byte must either be rejected or (if it still parses) change
        // the structure; it must never parse to the same thing silently.
        let good = Configuration::parse(config()).unwrap();
        let offsets: Vec<usize> = uvc::descriptors::split_descriptors(config(), 0).unwrap().into_iter().map(|(o, _)| o).collect();
        let off = offsets[pos % offsets.len()];
        let mut b = config().to_vec();
        b[off] = b[off].wrapping_add(delta);
        match Configuration::parse(&b) {
            Err(_) => {}
            Ok(c) => prop_assert_ne!(c, good),
        }
    }

    #[test]
    fn small_parsers_survive_random_bytes(b in proptest::collection::vec(any::<u8>(), 0..128)) {
        let _ = DeviceDescriptor::parse(&b);
        let _ = ExtensionUnit::parse(&b);
        let _ = VsInputHeader::parse(&b);
        let _ = Command::parse(&b);
        let _ = hwm::parse_reply(0x10, &b);
        let _ = Gvd::parse(&b);
        let _ = ProbeCommit::parse(&b);
        let _ = payload::PayloadHeader::parse(&b);
        let _ = payload::parse_metadata(&b, 0);
        let _ = payload::validate(&b, b.len() / 2);
        let _ = DepthTable::decode(&b);
    }

    #[test]
    fn calibration_survives_mutation(pos in 0usize..576, value: u8) {
        let mut c = uvc::sim::coefficients_table();
        c[pos] = value;
        let _ = CoefficientsTable::parse(&c);
        let mut r = uvc::sim::rgb_table();
        r[pos % 256] = value;
        let _ = RgbTable::parse(&r);
    }

    #[test]
    fn payload_header_survives_mutation(pos in 0usize..232, value: u8, frame in 0usize..64) {
        let mut b = Vec::new();
        payload::encode_header(&HeaderSpec { fid: false, err: false, pts: 1, stc: 1, sof: 1, frame_counter: 1, exposure_us: 1, frame_interval_us: 1, size: (1, 1, 1), depth: true }, &mut b);
        b.extend(vec![0u8; frame]);
        b[pos] = value;
        let _ = payload::validate(&b, frame);
    }

    #[test]
    fn hwm_command_round_trips(opcode: u32, params: [u32; 4], data in proptest::collection::vec(any::<u8>(), 0..=hwm::MAX_DATA)) {
        let c = Command { opcode, params, data };
        prop_assert_eq!(Command::parse(&c.encode().unwrap()).unwrap(), c);
    }

    #[test]
    fn probe_round_trips(hint: u16, fmt: u8, frm: u8, interval: u32, size: u32, clock: u32, layout: u64) {
        let p = ProbeCommit { hint, format_index: fmt, frame_index: frm, frame_interval: interval, max_video_frame_size: size, clock_frequency: clock, layout_per_stream: layout, ..Default::default() };
        prop_assert_eq!(ProbeCommit::parse(&p.encode(48)).unwrap(), p);
    }

    #[test]
    fn depth_table_round_trips(u: u32, a: i32, b: i32, m: u32, s: i32) {
        let t = DepthTable { depth_units: u, depth_clamp_min: a, depth_clamp_max: b, disparity_mode: m, disparity_shift: s };
        prop_assert_eq!(DepthTable::decode(&t.encode()).unwrap(), t);
    }

    #[test]
    fn status_packets_survive_any_bytes_and_round_trip(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
        if let Ok(p) = uvc::status::StatusPacket::parse(&bytes) {
            // What parses re-encodes to a packet that parses the same (the reserved high
            // nibble of bStatusType is not kept).
            prop_assert_eq!(uvc::status::StatusPacket::parse(&p.encode()).unwrap(), p);
        }
    }
}
