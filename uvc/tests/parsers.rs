//! The pure parsers on annotated bytes, with one-field mutations that must be rejected.

use uvc::advanced::{DepthControl, DepthTable, Group, Preset};
use uvc::calib::{self, CoefficientsTable, RgbTable};
use uvc::depth_config::DepthConfig;
use uvc::hwm::{self, Command, Gvd, HwmStatus};
use uvc::payload::{self, FrameError, HeaderSpec, PayloadHeader};
use uvc::probe::{self, ProbeCommit};
use uvc::stream::{Pairer, StreamKind, VideoFrame, ts_diff};
use uvc::xu::Temperatures;
use uvc::{ErrorKind, ParseProblem};

#[test]
fn gvd_request_framing() {
    // ../shared/d435-protocol.md 4.1: GVD = 14 00 AB CD 10 00 00 00 + 16 zero bytes.
    let b = Command::new(hwm::opcode::GVD, [0; 4]).encode().unwrap();
    let mut want = vec![0x14, 0x00, 0xAB, 0xCD, 0x10, 0x00, 0x00, 0x00];
    want.extend([0u8; 16]);
    assert_eq!(b, want);
    // With data: size = 20 + n.
    let c = Command { opcode: hwm::opcode::SET_ADV, params: [9, 0, 0, 0], data: vec![1, 2, 3, 4, 5] };
    let b = c.encode().unwrap();
    assert_eq!(&b[..2], &[25, 0]);
    assert_eq!(&b[8..12], &[9, 0, 0, 0]);
    assert_eq!(Command::parse(&b).unwrap(), c);
    // Padded to 1024 as the XU tunnel sends it: still parses.
    let mut padded = b.clone();
    padded.resize(1024, 0);
    assert_eq!(Command::parse(&padded).unwrap(), c);
}

#[test]
fn hwm_request_mutations_rejected() {
    let b = Command { opcode: 0x2B, params: [9, 0, 0, 0], data: vec![0; 20] }.encode().unwrap();
    let mut bad = b.clone();
    bad[2] = 0xAC; // magic
    assert!(matches!(
        Command::parse(&bad).unwrap_err().problem,
        ParseProblem::BadType { field: "magic", .. }
    ));
    let mut bad = b.clone();
    bad[0] = 45; // size one more than present
    assert!(matches!(Command::parse(&bad).unwrap_err().problem, ParseProblem::Truncated { .. }));
    let mut bad = b.clone();
    bad[0..2].copy_from_slice(&1021u16.to_le_bytes()); // past the 1024-byte buffer
    assert!(matches!(Command::parse(&bad).unwrap_err().problem, ParseProblem::BadLength { .. }));
    assert!(Command::parse(&b[..23]).is_err());
    let too_long = Command { opcode: 0x2B, params: [0; 4], data: vec![0; hwm::MAX_DATA + 1] };
    assert_eq!(too_long.encode().unwrap_err().kind(), ErrorKind::InvalidArgument);
    assert!(Command { opcode: 0x2B, params: [0; 4], data: vec![0; hwm::MAX_DATA] }.encode().is_ok());
}

#[test]
fn hwm_reply_status_decoding() {
    let ok = hwm::encode_reply(Ok(0x10), &[1, 2, 3]);
    assert_eq!(hwm::parse_reply(0x10, &ok).unwrap(), &[1, 2, 3]);
    for (code, status) in [
        (-1, HwmStatus::WrongCommand),
        (-6, HwmStatus::WrongParameter),
        (-19, HwmStatus::WrongCrc),
        (-29, HwmStatus::ValueOutOfRange),
        (-41, HwmStatus::ResourceBusy),
        (-64, HwmStatus::Unknown),
        (-99, HwmStatus::Other(-99)),
    ] {
        let r = (code as u32).to_le_bytes();
        let e = hwm::parse_reply(0x10, &r).unwrap_err();
        assert_eq!(e.kind(), ErrorKind::Device(status));
        assert_eq!(e.raw(), Some(code.into()));
        assert_eq!(HwmStatus::from_code(code).code(), code);
    }
    assert_eq!(hwm::parse_reply(0x10, &[0x10, 0, 0]).unwrap_err().kind(), ErrorKind::Protocol);
    // A positive word that is not the opcode: neither echo nor status.
    assert_eq!(hwm::parse_reply(0x10, &0x15u32.to_le_bytes()).unwrap_err().kind(), ErrorKind::Protocol);
}

#[test]
fn xu_reply_length_word() {
    let mut buf = vec![0u8; 1024];
    buf[..4].copy_from_slice(&0x10u32.to_le_bytes());
    buf[1020..].copy_from_slice(&6u32.to_le_bytes());
    assert_eq!(hwm::xu_reply(&buf).unwrap().len(), 10);
    buf[1020..].copy_from_slice(&1017u32.to_le_bytes()); // would overlap the length word
    assert!(hwm::xu_reply(&buf).is_err());
    assert!(hwm::xu_reply(&buf[..1023]).is_err());
}

fn gvd_bytes() -> Vec<u8> {
    let mut g = vec![0u8; 256];
    g[2] = 5;
    g[12..16].copy_from_slice(&[10, 0, 17, 5]); // build-first: 5.17.0.10
    g[25] = 1;
    g[48..54].copy_from_slice(&[0x82, 0x31, 0x22, 0x07, 0x12, 0x34]);
    g[64..70].copy_from_slice(&[0xab, 0xcd, 0xef, 0x01, 0x23, 0x45]);
    g
}

#[test]
fn gvd_fields() {
    let g = Gvd::parse(&gvd_bytes()).unwrap();
    assert_eq!(g.firmware.to_string(), "5.17.0.10");
    assert!(g.firmware >= hwm::MIN_FIRMWARE_D435);
    assert_eq!(g.serial, "823122071234");
    assert_eq!(g.asic_serial, "abcdef012345");
    assert!(g.camera_locked);
    assert_eq!(g.gvd_version, 5);
    assert!(matches!(Gvd::parse(&gvd_bytes()[..69]).unwrap_err().problem, ParseProblem::Truncated { .. }));
    let mut bad = gvd_bytes();
    bad[15] = 0;
    assert_eq!(Gvd::parse(&bad).unwrap_err().offset, 15);
}

#[test]
fn gvd_ir_filter_tells_a_d435f_from_a_d435_and_the_d435i_has_its_own_minimum() {
    use uvc::device::{min_firmware, model_for};
    use uvc::product;
    let mut g = gvd_bytes();
    assert_eq!(Gvd::parse(&g).unwrap().ir_filter, Some(false));
    g[164] = 1;
    let d435f = Gvd::parse(&g).unwrap();
    assert_eq!(d435f.ir_filter, Some(true));
    assert_eq!(model_for(product::D435, &d435f), Some("Intel RealSense D435f"));
    assert_eq!(model_for(product::D435I, &d435f), Some("Intel RealSense D435i"));
    // Before GVD version 4 the byte means nothing; a short reply has no flag.
    g[2] = 3;
    let old = Gvd::parse(&g).unwrap();
    assert_eq!(old.ir_filter, None);
    assert_eq!(model_for(product::D435, &old), Some("Intel RealSense D435"));
    g[2] = 5;
    assert_eq!(Gvd::parse(&g[..164]).unwrap().ir_filter, None);
    assert_eq!(min_firmware(product::D435I).to_string(), "5.12.7.100");
    assert_eq!(min_firmware(product::D435).to_string(), "5.8.15.0");
    // 5.12.6 is new enough for a D435, not for a D435i.
    let mut g = gvd_bytes();
    g[12..16].copy_from_slice(&[0, 6, 12, 5]);
    let fw = Gvd::parse(&g).unwrap().firmware;
    assert!(fw >= min_firmware(product::D435) && fw < min_firmware(product::D435I));
}

#[test]
fn temperatures() {
    assert_eq!(
        Temperatures::parse(&[1, 1, 38, 0xF6]).unwrap(),
        Temperatures { projector_c: Some(38), asic_c: Some(-10) }
    );
    assert_eq!(Temperatures::parse(&[0, 1, 38, 41]).unwrap().projector_c, None);
    assert!(Temperatures::parse(&[1, 1, 38]).is_err());
    assert!(Temperatures::parse(&[1, 1, 38, 41, 0]).is_err());
}

#[test]
fn calibration_tables_crc_and_layout() {
    let raw = uvc::sim::coefficients_table();
    assert_eq!(raw.len(), calib::COEFFICIENTS_LEN);
    let t = CoefficientsTable::parse(&raw).unwrap();
    assert_eq!(t.header.version, 0x0203);
    assert_eq!(t.header.table_type, 25);
    assert_eq!(t.header.table_size as usize, raw.len() - 16);
    assert_eq!(t.header.crc32, crc32fast::hash(&raw[16..]));
    // 848x100 uses the 848x480 entry with ppy - 190; unknown sizes scale 1920x1080.
    let a = t.depth_intrinsics(848, 480);
    let b = t.depth_intrinsics(848, 100);
    assert_eq!((b.fx, b.ppy), (a.fx, a.ppy - 190.0));
    let full = t.depth_intrinsics(1920, 1080);
    let odd = t.depth_intrinsics(960, 720);
    assert!((odd.fx - full.fx * 0.5).abs() < 1e-3 && (odd.fy - full.fy * (720.0 / 1080.0)).abs() < 1e-3);

    // Any body byte flipped: CRC mismatch at the CRC field.
    for off in [16, 160, 300, 575] {
        let mut bad = raw.clone();
        bad[off] ^= 0x01;
        let e = CoefficientsTable::parse(&bad).unwrap_err();
        assert!(matches!(e.problem, ParseProblem::BadCrc { .. }), "{e}");
        assert_eq!(e.offset, 12);
    }
    // table_size larger than the reply.
    let mut bad = raw.clone();
    bad[4..8].copy_from_slice(&600u32.to_le_bytes());
    assert!(matches!(
        CoefficientsTable::parse(&bad).unwrap_err().problem,
        ParseProblem::BadLength { field: "table_size", .. }
    ));
    // Truncated (CRC recomputed so only the length is wrong).
    let short = calib::seal_table(0x0203, 25, &raw[16..500]);
    assert!(matches!(CoefficientsTable::parse(&short).unwrap_err().problem, ParseProblem::Truncated { .. }));
    assert!(CoefficientsTable::parse(&raw[..15]).is_err());

    let rgb = uvc::sim::rgb_table();
    let r = RgbTable::parse(&rgb).unwrap();
    assert_eq!(r.calib_size, (1920, 1080));
    let mut bad = rgb.clone();
    bad[200] ^= 0x80;
    assert!(matches!(RgbTable::parse(&bad).unwrap_err().problem, ParseProblem::BadCrc { .. }));
}

fn spec() -> HeaderSpec {
    HeaderSpec {
        fid: true,
        err: false,
        pts: 123_456,
        stc: 123_456,
        sof: 123,
        frame_counter: 42,
        exposure_us: 8500,
        frame_interval_us: 11_111,
        size: (848, 480, 90),
        depth: true,
    }
}

#[test]
fn capture_stats_marks_the_hardware_timestamp_with_flag_bit_11() {
    // A Capture Stats block written out byte by byte, not by the encoder: id 3, size 80,
    // flags, hw_timestamp, then zeros (librealsense src/metadata.h: md_capture_stats, and
    // md_capture_stat_attributes::hw_timestamp_attribute = 1 << 11).
    let block = |flags: u32| {
        let mut b = Vec::new();
        for v in [3u32, 80, flags, 987_654] {
            b.extend(v.to_le_bytes());
        }
        b.resize(80, 0);
        b
    };
    let md = payload::parse_metadata(&block(1 << 11), 0).unwrap();
    assert_eq!(md.hw_timestamp, Some(987_654));
    // Bit 0 is the exposure time's flag: it says nothing about the timestamp.
    let md = payload::parse_metadata(&block(1), 0).unwrap();
    assert_eq!(md.hw_timestamp, None);
    let md = payload::parse_metadata(&block(0x7ff), 0).unwrap();
    assert_eq!(md.hw_timestamp, None);
}

#[test]
fn a_metadata_block_shorter_than_its_layout_is_counted_and_the_rest_still_read() {
    // Block sizes change with firmware: a Depth Control block of 48 bytes (the parser knows 56
    // and 60) and a 12-byte Capture Stats, between two whole blocks, written byte by byte.
    let block = |id: u32, size: u32, words: &[u32]| {
        let mut b = Vec::new();
        for v in [id, size].iter().chain(words) {
            b.extend(v.to_le_bytes());
        }
        b.resize(size as usize, 0);
        b
    };
    let mut blob = Vec::new();
    // Capture Timing: version 1, flags frame counter (bit 0), counter 42.
    blob.extend(block(0x8000_0001, 40, &[1, 1, 42]));
    // Depth Control, short: version, flags gain|exposure|laser, values that must not be read.
    blob.extend(block(0x8000_0000, 48, &[1, 0b111, 16, 8500, 150]));
    blob.extend(block(0x0000_0003, 12, &[1 << 11]));
    // Configuration: version 1, flags width|height|fps (bits 4..6), then 848x480 at 90.
    let mut config = block(0x8000_0002, 40, &[1, 0b111 << 4]);
    config[24..30].copy_from_slice(&[0x50, 0x03, 0xe0, 0x01, 90, 0]);
    blob.extend(config);
    let md = payload::parse_metadata(&blob, 0).unwrap();
    assert_eq!(md.short_blocks, 2);
    assert_eq!(md.frame_counter, Some(42));
    assert_eq!((md.gain, md.laser_power, md.hw_timestamp), (None, None, None));
    assert_eq!(md.configuration, Some((848, 480, 90)));
    // A size running past the blob is still an error.
    let mut cut = blob.clone();
    cut.truncate(blob.len() - 4);
    assert!(payload::parse_metadata(&cut, 0).is_err());
}

#[test]
fn payload_header_and_metadata() {
    let mut b = Vec::new();
    payload::encode_header(&spec(), &mut b);
    assert_eq!(b.len(), 12 + 40 + 80 + 60 + 40, "librealsense's depth layout (section 2.7)");
    assert_eq!(b[0] as usize, b.len());
    b.extend(vec![7u8; 100]);
    let p = payload::validate(&b, 100).unwrap();
    assert_eq!(p.header.pts, Some(123_456));
    assert_eq!(p.header.scr, Some((123_456, 123)));
    assert_eq!(p.metadata.frame_counter, Some(42));
    assert_eq!(p.metadata.sensor_timestamp_offset, Some(4250));
    assert_eq!(p.metadata.exposure_us, Some(8500));
    assert_eq!(p.metadata.laser_power, Some(150));
    assert_eq!(p.metadata.configuration, Some((848, 480, 90)));
    assert_eq!(p.metadata.hw_timestamp, Some(123_456));
    assert_eq!(p.pixels, &[7u8; 100][..]);

    // Wrong length, ERR bit.
    assert!(matches!(payload::validate(&b[..b.len() - 1], 100), Err(FrameError::WrongLength { .. })));
    assert!(matches!(payload::validate(&b, 99), Err(FrameError::WrongLength { .. })));
    let mut e = b.clone();
    e[1] |= payload::info::ERR;
    assert_eq!(payload::validate(&e, 100), Err(FrameError::ErrBit));
    // bHeaderLength shorter than PTS + SCR need.
    let mut h = b.clone();
    h[0] = 11;
    assert!(matches!(
        PayloadHeader::parse(&h).unwrap_err().problem,
        ParseProblem::BadLength { field: "bHeaderLength", .. }
    ));
    // A metadata block whose size runs past the header.
    let mut m = b.clone();
    m[16..20].copy_from_slice(&300u32.to_le_bytes());
    assert!(matches!(payload::validate(&m, 100), Err(FrameError::Header(_))));
    // A Capture Timing block shorter than its layout.
    let mut m = b.clone();
    m[16..20].copy_from_slice(&20u32.to_le_bytes());
    assert!(payload::validate(&m, 100).is_err());
    // Only the 2-byte minimum header: no PTS, no metadata.
    let p = payload::validate(&[2, 0x80, 9, 9], 2).unwrap();
    assert_eq!((p.header.pts, p.metadata.frame_counter, p.pixels), (None, None, &[9u8, 9][..]));
    assert!(PayloadHeader::parse(&[1]).is_err());
}

#[test]
fn colour_header_uses_the_rgb_block() {
    let mut b = Vec::new();
    payload::encode_header(&HeaderSpec { depth: false, ..spec() }, &mut b);
    assert_eq!(b.len(), 12 + 40 + 80 + 72 + 40);
    let p = payload::validate(&b, 0).unwrap();
    assert_eq!(p.metadata.laser_power, None);
    assert_eq!(p.metadata.frame_counter, Some(42));
}

#[test]
fn probe_commit_block_lengths() {
    assert_eq!(probe::block_len(0x0100), 26);
    assert_eq!(probe::block_len(0x0110), 34);
    assert_eq!(probe::block_len(0x0150), 48);
    let p = ProbeCommit {
        hint: 1,
        format_index: 1,
        frame_index: 7,
        frame_interval: 111_111,
        max_video_frame_size: 814_080,
        max_payload_transfer_size: 814_335,
        clock_frequency: 48_000_000,
        bit_depth_luma: 16,
        layout_per_stream: 0x0102_0304_0506_0708,
        ..Default::default()
    };
    let b = p.encode(48);
    assert_eq!(&b[..8], &[1, 0, 1, 7, 0x07, 0xb2, 0x01, 0x00]);
    assert_eq!(&b[18..22], &814_080u32.to_le_bytes());
    assert_eq!(ProbeCommit::parse(&b).unwrap(), p);
    let short = ProbeCommit::parse(&p.encode(26)).unwrap();
    assert_eq!((short.frame_interval, short.clock_frequency), (111_111, 0));
    assert_eq!(ProbeCommit::parse(&p.encode(34)).unwrap().clock_frequency, 48_000_000);
    assert!(ProbeCommit::parse(&b[..47]).is_err());
    assert!(ProbeCommit::parse(&[0u8; 30]).is_err());
}

#[test]
fn advanced_group_layouts() {
    assert_eq!(DepthTable::SIZE, 20);
    assert_eq!(DepthControl::SIZE, 40);
    assert_eq!(uvc::advanced::ColorCorrection::SIZE, 48);
    assert_eq!(uvc::advanced::Census::SIZE, 8);
    let t = DepthTable {
        depth_units: 100,
        depth_clamp_min: 1000,
        depth_clamp_max: 2460,
        disparity_mode: 0,
        disparity_shift: 86,
    };
    let b = t.encode();
    assert_eq!(b, [100, 0, 0, 0, 0xe8, 0x03, 0, 0, 0x9c, 0x09, 0, 0, 0, 0, 0, 0, 86, 0, 0, 0]);
    assert_eq!(DepthTable::decode(&b).unwrap(), t);
    assert!(DepthTable::decode(&b[..19]).is_err());
    // Longer replies are accepted (librealsense: at least sizeof the struct).
    let mut longer = b.clone();
    longer.extend([0xFF; 8]);
    assert_eq!(DepthTable::decode(&longer).unwrap(), t);
    for p in [Preset::Default, Preset::HighAccuracy] {
        assert!(!p.groups().is_empty());
    }
}

#[test]
fn depth_config_from_toml() {
    let c = DepthConfig::from_toml("depth_units_um = 100\nclamp_min = 1000\nclamp_max = 2460\ndisparity_shift = 86\npreset = \"high_accuracy\"\n").unwrap();
    assert_eq!(c, DepthConfig { preset: Some(Preset::HighAccuracy), ..DepthConfig::default() });
    assert_eq!(c.clamp_mm(), (100.0, 246.0));
    let base = "depth_units_um = 100\nclamp_min = 1000\nclamp_max = 2460\ndisparity_shift = 86\n";
    assert!(DepthConfig::from_toml(&format!("{base}laser = 3\n")).is_err(), "unknown field");
    assert!(DepthConfig::from_toml("depth_units_um = 100\n").is_err(), "missing fields");
    for (field, value) in [
        ("depth_units_um", "0"),
        ("depth_units_um", "20000"),
        ("clamp_max", "900"),
        ("clamp_min", "-1"),
        ("clamp_max", "70000"),
        ("disparity_shift", "-2"),
    ] {
        let text: String = base
            .lines()
            .map(|l| if l.starts_with(field) { format!("{field} = {value}\n") } else { format!("{l}\n") })
            .collect();
        let e = DepthConfig::from_toml(&text).unwrap_err();
        assert!(e.to_string().contains(field), "{field}={value}: {e}");
    }
}

fn frame(kind: StreamKind, pts: u32) -> VideoFrame {
    VideoFrame {
        kind,
        width: 1,
        height: 1,
        pts_us: pts,
        metadata: Default::default(),
        data: uvc::pool::FrameBuf::owned(Vec::new()),
        arrived: std::time::Instant::now(),
    }
}

#[test]
fn pairing_by_timestamp() {
    let mut p = Pairer::new(5_000);
    assert!(p.push(frame(StreamKind::Depth, 0)).is_none());
    assert!(p.push(frame(StreamKind::Depth, 11_111)).is_none());
    let (d, c) = p.push(frame(StreamKind::Color, 12_000)).unwrap();
    assert_eq!((d.pts_us, c.pts_us), (11_111, 12_000));
    assert_eq!(p.discarded, 1, "depth at 0 can no longer pair");
    // Too far apart: no pair.
    assert!(p.push(frame(StreamKind::Color, 40_000)).is_none());
    assert!(p.push(frame(StreamKind::Depth, 22_222)).is_none());
    // Across the u32 wrap.
    let mut p = Pairer::new(5_000);
    p.push(frame(StreamKind::Depth, u32::MAX - 1000));
    let (d, _) = p.push(frame(StreamKind::Color, 2000)).unwrap();
    assert_eq!(d.pts_us, u32::MAX - 1000);
    assert_eq!(ts_diff(2000, u32::MAX - 1000), 3001);
}

#[test]
fn status_packets_and_their_one_field_mutations() {
    use uvc::status::{ControlAttribute, StatusPacket};
    // A value change of control 2 (laser power) on unit 3 (the depth XU), value 150 as u16.
    let control = [0x01, 0x03, 0x00, 0x02, 0x00, 0x96, 0x00];
    let p = StatusPacket::parse(&control).unwrap();
    assert_eq!(
        p,
        StatusPacket::Control {
            originator: 3,
            selector: 2,
            attribute: ControlAttribute::Value,
            value: vec![0x96, 0]
        }
    );
    assert_eq!(p.encode(), control);
    assert_eq!(p.to_string(), "control 2 of unit 3: Value changed to [96, 00]");
    // Stream error 1 on interface 1; a button press on interface 4.
    assert_eq!(
        StatusPacket::parse(&[0x02, 0x01, 0x01]).unwrap(),
        StatusPacket::StreamError { interface: 1, code: 1, value: vec![] }
    );
    assert_eq!(
        StatusPacket::parse(&[0x02, 0x04, 0x00, 0x01]).unwrap(),
        StatusPacket::Button { interface: 4, pressed: Some(true) }
    );
    // Reserved high nibble of bStatusType is ignored.
    assert!(StatusPacket::parse(&[0x11, 0x03, 0x00, 0x02, 0x00]).is_ok());

    let problem = |b: &[u8]| StatusPacket::parse(b).unwrap_err().problem;
    let mut bad = control;
    bad[0] = 0x03;
    assert!(matches!(problem(&bad), ParseProblem::BadType { field: "bStatusType", .. }));
    let mut bad = control;
    bad[1] = 0;
    assert!(matches!(problem(&bad), ParseProblem::BadValue { field: "bOriginator", .. }));
    let mut bad = control;
    bad[2] = 1;
    assert!(matches!(problem(&bad), ParseProblem::BadValue { field: "bEvent", .. }));
    let mut bad = control;
    bad[4] = 5;
    let e = StatusPacket::parse(&bad).unwrap_err();
    assert!(matches!(e.problem, ParseProblem::BadValue { field: "bAttribute", .. }));
    assert_eq!(e.offset, 4, "the error says where");
    assert!(matches!(problem(&control[..4]), ParseProblem::Truncated { .. }));
    assert!(matches!(problem(&[0x02, 0x04]), ParseProblem::Truncated { .. }));
    assert!(matches!(problem(&[0x02, 0x04, 0x00, 0x07]), ParseProblem::BadValue { field: "bValue", .. }));
}

/// The client's framing against the document's byte layout (`shared/d435-protocol.md` 4.1,
/// 4.2), not against the simulator's, which has its own (`uvc::sim::wire`; issue 16 item 19).
#[test]
fn the_client_frames_hwm_commands_as_the_protocol_document_lays_them_out() {
    use uvc::hwm::{Command, HwmStatus, opcode, parse_reply};
    let gvd = Command::new(opcode::GVD, [0; 4]).encode().unwrap();
    let documented = [0x14, 0x00, 0xAB, 0xCD, 0x10, 0, 0, 0];
    assert_eq!(&gvd[..8], &documented);
    assert!(gvd[8..24].iter().all(|&b| b == 0) && gvd[24..].iter().all(|&b| b == 0));
    let set = Command { opcode: opcode::SET_ADV, params: [9, 0, 0, 0], data: (1..=20u8).collect() };
    let bytes = set.encode().unwrap();
    assert_eq!(&bytes[..12], &[0x28, 0x00, 0xAB, 0xCD, 0x2B, 0, 0, 0, 9, 0, 0, 0]);
    assert_eq!(&bytes[24..44], &(1..=20u8).collect::<Vec<_>>()[..]);
    // Replies: the opcode echoed then the payload; a negative code in its place is the error.
    assert_eq!(parse_reply(0x10, &[0x10, 0, 0, 0, 7, 8]).unwrap(), &[7, 8]);
    let e = parse_reply(0x2C, &(-27i32).to_le_bytes()).unwrap_err();
    assert_eq!(e.kind(), uvc::ErrorKind::Device(HwmStatus::CommandIsLocked));
    // The simulated firmware's codes are the document's, as the client reads them.
    for (code, st) in [
        (uvc::sim::wire::status::WRONG_COMMAND, HwmStatus::WrongCommand),
        (uvc::sim::wire::status::WRONG_PARAMETER, HwmStatus::WrongParameter),
        (uvc::sim::wire::status::HW_NOT_READY, HwmStatus::HwNotReady),
        (uvc::sim::wire::status::ILLEGAL_SIZE, HwmStatus::IllegalSize),
        (uvc::sim::wire::status::COMMAND_IS_LOCKED, HwmStatus::CommandIsLocked),
        (uvc::sim::wire::status::CALIBRATION_WRONG_TABLE_ID, HwmStatus::CalibrationWrongTableId),
        (uvc::sim::wire::status::VALUE_OUT_OF_RANGE, HwmStatus::ValueOutOfRange),
    ] {
        assert_eq!(HwmStatus::from_code(code), st, "{code}");
    }
}

/// Extension-unit selectors and UVC requests: the client's and the simulated firmware's, each
/// against the protocol document's table (section 3; UVC 1.5 table A-8), not against each other.
#[test]
fn extension_unit_selectors_and_requests_are_the_documented_ones() {
    use uvc::sim::wire::{req, sel};
    let documented_selectors = [0x01u8, 0x02, 0x03, 0x04, 0x09, 0x0B];
    let client = [
        uvc::xu::HWMONITOR,
        uvc::xu::EMITTER_ENABLED,
        uvc::xu::EXPOSURE,
        uvc::xu::LASER_POWER,
        uvc::xu::TEMPERATURES,
        uvc::xu::AUTO_EXPOSURE,
    ];
    let firmware = [
        sel::HWMONITOR,
        sel::EMITTER_ENABLED,
        sel::EXPOSURE,
        sel::LASER_POWER,
        sel::TEMPERATURES,
        sel::AUTO_EXPOSURE,
    ];
    assert_eq!(client, documented_selectors);
    assert_eq!(firmware, documented_selectors);
    let documented_requests = [0x01u8, 0x81, 0x82, 0x83, 0x84, 0x87];
    let client = [
        uvc::xu::SET_CUR,
        uvc::xu::GET_CUR,
        uvc::xu::GET_MIN,
        uvc::xu::GET_MAX,
        uvc::xu::GET_RES,
        uvc::xu::GET_DEF,
    ];
    let firmware = [req::SET_CUR, req::GET_CUR, req::GET_MIN, req::GET_MAX, req::GET_RES, req::GET_DEF];
    assert_eq!(client, documented_requests);
    assert_eq!(firmware, documented_requests);
}
