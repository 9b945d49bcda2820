//! The `brickseg` binary, run as a user would.

mod common;

use std::process::Command;
use std::time::Duration;

use brickseg::capture::{CaptureWriter, WriterOptions};
use brickseg::frame::Intrinsics;
use brickseg::output::protocol::{
    MAX_SERVER_BODY, Message, ResultHeader, SERVER_MAGIC, decode_message, message_len,
};
use brickseg::output::server::{Server, ServerConfig};
use common::{small_description, test_frame};

fn brickseg() -> Command {
    Command::new(env!("CARGO_BIN_EXE_brickseg"))
}

#[test]
fn a_report_into_a_closed_pipe_stops_quietly() {
    use std::os::unix::process::ExitStatusExt;
    let root = env!("CARGO_MANIFEST_DIR");
    // `brickseg capture info x | head` where head has already gone: the read end is closed
    // before the command starts, so its first line meets EPIPE.
    let (reader, writer) = std::io::pipe().unwrap();
    drop(reader);
    let out = brickseg()
        .args(["capture", "info", "--frames"])
        .arg(format!("{root}/captures/red-clean.bsc"))
        .stdout(writer)
        .stderr(std::process::Stdio::piped())
        .output()
        .unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!err.contains("panicked"), "{err}");
    assert_eq!(out.status.signal(), Some(13), "ended by SIGPIPE, as Unix tools are: {err}");
}

#[test]
fn capture_info_reports_the_header_and_the_frames() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("t.bsc");
    let desc = small_description(32, 24);
    let mut w = CaptureWriter::create(&path, &desc, WriterOptions::default()).unwrap();
    for i in 0..3 {
        w.write_frame(&test_frame(&desc, i)).unwrap();
    }
    w.finish().unwrap();
    let out = brickseg().args(["capture", "info", "--frames"]).arg(&path).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("frames      3 (index: footer)"), "{text}");
    assert!(text.contains("disparity shift 86"), "{text}");
    assert!(text.contains("counter 1002"), "{text}");
    assert!(text.contains("masks       2 of 3 frames"), "{text}");

    // A damaged footer is not "the writer did not finish" (issue 16 item 9); no footer is.
    let whole = std::fs::read(&path).unwrap();
    let index_at = brickseg::capture::IndexedReader::open(&path).unwrap().entries()[2].offset as usize;
    let info = |bytes: &[u8]| {
        std::fs::write(&path, bytes).unwrap();
        let out = brickseg().args(["capture", "info"]).arg(&path).output().unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let mut damaged = whole.clone();
    let n = damaged.len();
    damaged[n - 30] ^= 0xff; // inside the index body: its CRC fails
    let text = info(&damaged);
    assert!(
        text.contains("frames      3 (index: rebuilt by scanning (the footer index is damaged"),
        "{text}"
    );
    // Cut where the index record starts, right after the last frame record.
    let index_tag = whole.windows(4).rposition(|w| w == brickseg::capture::format::INDEX_TAG).unwrap();
    assert!(index_tag > index_at);
    let text = info(&whole[..index_tag]);
    assert!(text.contains("(the writer did not finish)"), "{text}");
    std::fs::write(&path, &whole).unwrap();

    // A damaged file: the command names the damage and fails.
    let mut bytes = std::fs::read(&path).unwrap();
    let len = bytes.len();
    bytes.truncate(len - 200);
    std::fs::write(&path, &bytes).unwrap();
    let out = brickseg().args(["capture", "info"]).arg(&path).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(!out.status.success());
    assert!(text.contains("truncated in frame 2 at byte"), "{text}");

    let out = brickseg().args(["capture", "info", "/nonexistent/x.bsc"]).output().unwrap();
    assert!(!out.status.success());
    assert!(String::from_utf8_lossy(&out.stderr).contains("opening /nonexistent/x.bsc"));
}

#[test]
fn a_client_of_a_silent_server_gives_up_naming_it() {
    // Accepts and never speaks.
    let listener = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let endpoint = listener.local_addr().unwrap().to_string();
    let hold = std::thread::spawn(move || listener.accept().map(|(s, _)| s));
    let start = std::time::Instant::now();
    let out = brickseg().args(["client", "--connect", &endpoint, "--timeout", "0.5"]).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "{err}");
    assert!(err.contains("no message from the server in 0.5 s") && err.contains(&endpoint), "{err}");
    assert!(start.elapsed() < Duration::from_secs(30), "it took {:?}", start.elapsed());
    drop(hold.join().unwrap());
    let out = brickseg().args(["client", "--connect", &endpoint, "--timeout=-1"]).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("--timeout -1"));
}

#[test]
fn a_client_whose_reader_stops_ends_quietly() {
    // `brickseg client | head -2`: the pipe closes under the client while results keep coming.
    let server = Server::start(&ServerConfig::loopback(0), 8, 4).unwrap();
    let endpoint = server.endpoint().to_string();
    let mut child = brickseg()
        .args(["client", "--connect", &endpoint])
        .stdout(std::process::Stdio::piped())
        .stderr(std::process::Stdio::piped())
        .spawn()
        .unwrap();
    let mut lines = std::io::BufReader::new(child.stdout.take().unwrap());
    let mut publisher = server.publisher();
    let header = ResultHeader {
        sequence: 0,
        device_timestamp_us: 0,
        host_timestamp_us: 0,
        latency_us: 1_000,
        flags: 0,
        dropped: 0,
        failed_models: 0,
        intrinsics: Intrinsics::pinhole(8, 4, 6.0, 6.0, 4.0, 2.0),
        depth_units_um: 100.0,
        wall_distance_mm: 181.0,
    };
    let mut first = String::new();
    std::io::BufRead::read_line(&mut lines, &mut first).unwrap();
    assert!(first.contains("hello"), "{first}");
    drop(lines);
    for seq in 0.. {
        if child.try_wait().unwrap().is_some() {
            break;
        }
        assert!(seq < 500, "the client never noticed its stdout closed");
        publisher.publish(&ResultHeader { sequence: seq, ..header }, &[1u8; 32], &[]);
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.wait_with_output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "exit {:?}: {err}", out.status.code());
    assert!(!err.contains("panicked"), "{err}");
}

#[test]
fn client_prints_and_records_results() {
    let server = Server::start(&ServerConfig::loopback(0), 8, 4).unwrap();
    let endpoint = server.endpoint().to_string();
    let dir = tempfile::tempdir().unwrap();
    let record = dir.path().join("stream.bin");
    let args = ["client", "--connect", &endpoint, "--count", "2", "--record"].map(String::from);
    let record_arg = record.clone();
    let child = std::thread::spawn(move || brickseg().args(args).arg(record_arg).output().unwrap());
    let mut publisher = server.publisher();
    let header = |sequence| ResultHeader {
        sequence,
        device_timestamp_us: 0,
        host_timestamp_us: 0,
        latency_us: 7_250,
        flags: 0,
        dropped: 0,
        failed_models: 0,
        intrinsics: Intrinsics::pinhole(8, 4, 6.0, 6.0, 4.0, 2.0),
        depth_units_um: 100.0,
        wall_distance_mm: 181.0,
    };
    let mask = [1u8; 32];
    // Publish until the client has had two results (it may connect after the first publish).
    for seq in 0.. {
        if child.is_finished() {
            break;
        }
        assert!(seq < 500, "the client never finished");
        publisher.publish(&header(seq), &mask, &[]);
        std::thread::sleep(Duration::from_millis(20));
    }
    let out = child.join().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}");
    assert!(text.contains("hello: 8x4 results"), "{text}");
    assert_eq!(text.matches("latency   7.25 ms  brick 100.0 %").count(), 2, "{text}");
    // The recording is the protocol stream: hello, then two results.
    let bytes = std::fs::read(&record).unwrap();
    let mut at = 0;
    let mut kinds = Vec::new();
    while at < bytes.len() {
        let len = message_len(&bytes[at..], SERVER_MAGIC, MAX_SERVER_BODY).unwrap().unwrap();
        kinds.push(match decode_message(&bytes[at..at + len], SERVER_MAGIC, MAX_SERVER_BODY).unwrap() {
            Message::Hello { .. } => "hello",
            Message::Result(_) => "result",
            _ => "other",
        });
        at += len;
    }
    assert_eq!(kinds, ["hello", "result", "result"]);
}

#[test]
fn import_bag_then_export_then_import_round_trips() {
    let bag = concat!(env!("CARGO_MANIFEST_DIR"), "/../shared/captures/d435_single_depth_color_640x480.bag");
    let dir = tempfile::tempdir().unwrap();
    let first = dir.path().join("bag.bsc");
    let out = brickseg().args(["capture", "import-bag", bag, "--out"]).arg(&first).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let folder = dir.path().join("frames");
    let out = brickseg()
        .args(["capture", "export", "--preview", "2"])
        .arg(&first)
        .arg("--out")
        .arg(&folder)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The preview strip: colour, depth view, mask, each 640x480 shrunk by 2.
    let preview = image::open(folder.join("frame_000000_preview.jpg")).unwrap();
    assert_eq!((preview.width(), preview.height()), (3 * 320, 240));
    for name in
        ["frame_000001_color.png", "frame_000001_depth.png", "frame_000001_depth_view.png", "capture.toml"]
    {
        assert!(folder.join(name).exists(), "{name} missing");
    }
    let second = dir.path().join("again.bsc");
    let out = brickseg().args(["capture", "import"]).arg(&folder).arg("--out").arg(&second).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let mut a = brickseg::capture::IndexedReader::open(&first).unwrap();
    let mut b = brickseg::capture::IndexedReader::open(&second).unwrap();
    assert_eq!((a.len(), b.len()), (2, 2));
    let (mut fa, mut fb) = (brickseg::frame::Frame::default(), brickseg::frame::Frame::default());
    for i in 0..2 {
        a.read_frame(i, &mut fa).unwrap();
        b.read_frame(i, &mut fb).unwrap();
        assert_eq!(fa.depth, fb.depth, "frame {i} depth");
        assert_eq!(fa.color, fb.color, "frame {i} colour");
    }
    assert_eq!(a.description().depth_intrinsics, b.description().depth_intrinsics);
    assert_eq!(a.description().depth_to_color, b.description().depth_to_color);

    // A folder that is not a capture export: a clear error naming it.
    let empty = dir.path().join("empty");
    std::fs::create_dir(&empty).unwrap();
    let out = brickseg()
        .args(["capture", "import"])
        .arg(&empty)
        .arg("--out")
        .arg(dir.path().join("x.bsc"))
        .output()
        .unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("empty"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn camera_commands_on_the_simulated_d435() {
    let out = brickseg().args(["devices", "--simulated"]).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("serial         012345678901") && text.contains("advanced mode  on"), "{text}");

    let dir = tempfile::tempdir().unwrap();
    let trace = dir.path().join("usb.txt");
    let out =
        brickseg().args(["camera", "configure", "--simulated", "--usb-trace"]).arg(&trace).output().unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("units 100 um, clamp 1000..2460, disparity shift 86"), "{text}");
    let trace = std::fs::read_to_string(&trace).unwrap();
    assert!(trace.contains("GET_DESCRIPTOR device -> ok 18: 12 01"), "{trace}");

    let capture = dir.path().join("live.bsc");
    let out =
        brickseg().args(["record", "--simulated", "--frames", "4", "--out"]).arg(&capture).output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(text.contains("recorded 4 frames"), "{text}");
    // The camera's own account: whether the USB transfers in flight kept up.
    assert!(text.contains("camera streaming") && text.contains("lost frames "), "{text}");
    let r = brickseg::capture::IndexedReader::open(&capture).unwrap();
    assert_eq!(r.len(), 4);
    assert_eq!(r.description().settings.depth_table.disparity_shift, 86);
    assert_eq!(r.description().device.serial, "012345678901");

    // The depth table of a daemon config's [camera] section is what the camera records with.
    let shipped =
        std::fs::read_to_string(concat!(env!("CARGO_MANIFEST_DIR"), "/config/brickseg.toml")).unwrap();
    let config = dir.path().join("far.toml");
    let text = shipped
        .replace(
            "\"preprocess.toml\"",
            &format!("{:?}", concat!(env!("CARGO_MANIFEST_DIR"), "/config/preprocess.toml")),
        )
        .replace(
            "\"models-depth.json\"",
            &format!("{:?}", concat!(env!("CARGO_MANIFEST_DIR"), "/config/models-depth.json")),
        )
        .replace("\"unet.onnx\"", &format!("{:?}", concat!(env!("CARGO_MANIFEST_DIR"), "/config/unet.onnx")))
        .replace(
            "\"unet-training.json\"",
            &format!("{:?}", concat!(env!("CARGO_MANIFEST_DIR"), "/config/unet-training.json")),
        )
        .replace(
            "\"../captures/red-clean.bsc\"",
            &format!("{:?}", concat!(env!("CARGO_MANIFEST_DIR"), "/captures/red-clean.bsc")),
        )
        .replace("disparity_shift = 86", "disparity_shift = 40");
    std::fs::write(&config, text).unwrap();
    let capture = dir.path().join("shift40.bsc");
    let out = brickseg()
        .args(["record", "--simulated", "--frames", "2", "--out"])
        .arg(&capture)
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    let r = brickseg::capture::IndexedReader::open(&capture).unwrap();
    assert_eq!(r.description().settings.depth_table.disparity_shift, 40);
}

#[test]
fn train_then_eval_on_the_sample_capture() {
    let dir = tempfile::tempdir().unwrap();
    let bundle = dir.path().join("models.json");
    let sample = concat!(env!("CARGO_MANIFEST_DIR"), "/captures/red-clean.bsc");
    let out = brickseg()
        .args([
            "train",
            "--capture",
            sample,
            "--per-frame",
            "400",
            "--max-rows",
            "400",
            "--seed",
            "3",
            "--unet",
            concat!(env!("CARGO_MANIFEST_DIR"), "/config/unet.onnx"),
            "--out",
        ])
        .arg(&bundle)
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    // The UNet is scored on the same held-out frame as the seven, in the same table.
    let text = String::from_utf8_lossy(&out.stdout);
    let row = text.lines().find(|l| l.trim_start().starts_with("unet ")).unwrap_or_else(|| panic!("{text}"));
    let f1: f64 = row.split_whitespace().nth(6).unwrap().parse().unwrap_or_else(|_| panic!("{row}"));
    assert!(f1 > 0.95, "{row}");
    let json = dir.path().join("table.json");
    let out = brickseg()
        .args(["eval", "--capture", sample, "--models"])
        .arg(&bundle)
        .arg("--json")
        .arg(&json)
        .arg("--unet")
        .arg(concat!(env!("CARGO_MANIFEST_DIR"), "/config/unet.onnx"))
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    for model in ["knn", "naive_bayes", "qda", "svm", "decision_tree", "random_forest", "ada_boost", "unet"] {
        assert!(text.contains(model), "{model} missing from\n{text}");
    }
    let table: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    // The eighth row: the shipped UNet on the sample capture (frames it never saw in training).
    let unet = table.as_array().unwrap().iter().find(|r| r["model"] == "unet").expect("a unet row");
    let f1 = unet["scores"]["f1"].as_f64().unwrap();
    assert!(f1 > 0.95, "UNet F1 {f1}");
    // The fusion of a bundle with depth models: both frames through the daemon's own stages
    // (raw depth, filters, alignment, plane, the eight models, cleaning, fusion).
    assert!(text.contains("fused: 2 frames through the daemon's stages"), "{text}");
    let fused = table.as_array().unwrap().iter().find(|r| r["model"] == "fused").expect("a fused row");
    let f1 = fused["scores"]["f1"].as_f64().unwrap();
    assert!(f1 > 0.95, "fused F1 {f1}");
    // The same for a synthetic scenario: its rendered frames, kept from loading, go through
    // the stages once more.
    let out = brickseg()
        .args(["eval", "--synth", "red-clean:4:2", "--models"])
        .arg(&bundle)
        .arg("--json")
        .arg(&json)
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("fused: 2 frames through the daemon's stages"), "{text}");
    let table: serde_json::Value = serde_json::from_str(&std::fs::read_to_string(&json).unwrap()).unwrap();
    let fused = table.as_array().unwrap().iter().find(|r| r["model"] == "fused").expect("a fused row");
    assert!(fused["scores"]["f1"].as_f64().unwrap() > 0.9, "{fused}");

    // A damaged bundle is refused with its name.
    std::fs::write(&bundle, b"{ not a bundle").unwrap();
    let out = brickseg().args(["eval", "--capture", sample, "--models"]).arg(&bundle).output().unwrap();
    assert!(!out.status.success());
    assert!(
        String::from_utf8_lossy(&out.stderr).contains("models.json"),
        "{}",
        String::from_utf8_lossy(&out.stderr)
    );
}

#[test]
fn bench_measures_the_daemons_pipeline_on_the_sample_capture() {
    let out = brickseg()
        .current_dir(env!("CARGO_MANIFEST_DIR"))
        .args(["bench", "--frames", "3", "--workers", "1,0", "--no-camera-rate"])
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert!(out.status.success(), "{text}\n{}", String::from_utf8_lossy(&out.stderr));
    assert!(text.contains("machine: ") && text.contains("logical CPUs"), "{text}");
    for threads in ["stage threads 1:", "stage threads one per stage:"] {
        let block = text.split(&format!("throughput, {threads}")).nth(1).unwrap_or_else(|| panic!("{text}"));
        // "<fps> fps over 3 frames, 0 dropped": lossless, so nothing is dropped.
        let fps: f64 = block.split_whitespace().next().unwrap().parse().unwrap();
        assert!(fps > 0.0, "{block}");
        assert!(block.contains("over 3 frames, 0 dropped"), "{block}");
        // One row per stage, each having timed frames. Not necessarily all three: the stages
        // run ahead of the sink, so a stage may have timed a measured frame before the bench
        // reset the histograms at the warm-up's end (it then counts later ones instead).
        for stage in ["preprocess", "classify", "unet", "fuse"] {
            let row = block
                .lines()
                .find(|l| l.trim_start().starts_with(stage))
                .unwrap_or_else(|| panic!("{block}"));
            let cols: Vec<f64> = row.split_whitespace().skip(1).map(|v| v.parse().unwrap()).collect();
            // The histogram rounds to its buckets: p50 may read a hair above the max.
            assert!(cols[2] > 0.0 && cols[0] <= cols[2] * 1.01 + 0.01 && cols[3] >= 1.0, "{row}");
        }
    }
}

/// Four sample frames (the sample capture's two, alternating): with frame 1's record damaged,
/// and undamaged but cut inside frame 3's record.
fn damaged_captures(dir: &std::path::Path) -> (std::path::PathBuf, std::path::PathBuf) {
    use brickseg::capture::IndexedReader;
    use brickseg::capture::format::RECORD_PREFIX;
    let whole = common::sample_capture_repeated(dir, 4);
    let entries = IndexedReader::open(&whole).unwrap().entries().to_vec();
    let whole = std::fs::read(&whole).unwrap();
    let mut bytes = whole.clone();
    bytes[entries[1].offset as usize + RECORD_PREFIX + 40] ^= 0x10;
    let damaged = dir.join("damaged.bsc");
    std::fs::write(&damaged, &bytes).unwrap();
    let cut = dir.join("cut.bsc");
    std::fs::write(&cut, &whole[..entries[3].offset as usize + 200]).unwrap();
    (damaged, cut)
}

/// `capture export` and `segment` step over a damaged frame to the intact ones after it and
/// say which they skipped; a file cut short exports every whole frame and then fails saying
/// where it ends, instead of exiting 0 in silence (issue 16 item 6).
#[test]
fn export_and_segment_skip_a_damaged_frame_and_report_a_cut_file() {
    let dir = tempfile::tempdir().unwrap();
    let (damaged, cut) = damaged_captures(dir.path());
    let export = |file: &std::path::Path, out: &std::path::Path| {
        brickseg().args(["capture", "export"]).arg(file).arg("--out").arg(out).output().unwrap()
    };
    let out_damaged = dir.path().join("damaged");
    let out = export(&damaged, &out_damaged);
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("exported 3 frames") && stdout.contains("skipped 1 damaged frames: [1]"),
        "{stdout}"
    );
    assert!(stderr.contains("frame 1") && stderr.contains("CRC"), "{stderr}");
    for (i, there) in [(0, true), (1, false), (2, true), (3, true)] {
        assert_eq!(out_damaged.join(format!("frame_{i:06}_color.png")).exists(), there, "frame {i}");
    }

    let out_cut = dir.path().join("cut");
    let out = export(&cut, &out_cut);
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a cut file exported in silence");
    assert!(
        stderr.contains("cut.bsc")
            && stderr.contains("ends in damage")
            && stderr.contains("truncated in frame 3"),
        "{stderr}"
    );
    assert!(out_cut.join("frame_000002_color.png").exists(), "the whole frames before the cut are exported");

    let seg = dir.path().join("segmented");
    let out = brickseg().args(["segment", "--in"]).arg(&damaged).arg("--out").arg(&seg).output().unwrap();
    let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
    assert!(out.status.success(), "{stderr}");
    assert!(
        stdout.contains("3 frames segmented") && stdout.contains("skipped 1 damaged frames: [1]"),
        "{stdout}"
    );
    for (i, there) in [(0, true), (1, false), (2, true), (3, true)] {
        assert_eq!(seg.join(format!("frame-{i:06}.fused.png")).exists(), there, "frame {i}");
    }
}

/// `record` stopped by SIGINT (Ctrl-C) or SIGTERM finishes like a recording that reached
/// `--frames`: the streams stop, the file gets its index and summary (issue 16 item 7). On the
/// way out nothing touches the camera's interfaces after they are released, and each goes back
/// to the kernel driver (item 17).
#[test]
fn record_stopped_by_a_signal_finishes_the_file_and_stops_the_camera() {
    for signal in ["-INT", "-TERM"] {
        let dir = tempfile::tempdir().unwrap();
        let (capture, trace) = (dir.path().join("stopped.bsc"), dir.path().join("usb.txt"));
        let child = brickseg()
            .args(["record", "--simulated", "--frames", "1000000", "--usb-trace"])
            .arg(&trace)
            .arg("--out")
            .arg(&capture)
            .stdout(std::process::Stdio::piped())
            .stderr(std::process::Stdio::piped())
            .spawn()
            .unwrap();
        // Some frames in the file first (the writer syncs as it goes; the header alone is small).
        let start = std::time::Instant::now();
        while std::fs::metadata(&capture).map_or(0, |m| m.len()) < 200_000 {
            assert!(start.elapsed() < Duration::from_secs(60), "no frames recorded");
            std::thread::sleep(Duration::from_millis(20));
        }
        let status = Command::new("kill").args([signal, &child.id().to_string()]).status().unwrap();
        assert!(status.success());
        let out = child.wait_with_output().unwrap();
        let (stdout, stderr) = (String::from_utf8_lossy(&out.stdout), String::from_utf8_lossy(&out.stderr));
        assert!(out.status.success(), "{signal}: {stderr}");
        assert!(stderr.contains("interrupted") && stdout.contains("recorded "), "{signal}: {stdout}{stderr}");
        let r = brickseg::capture::IndexedReader::open(&capture).unwrap();
        assert_eq!(
            *r.index_source(),
            brickseg::capture::IndexSource::Footer,
            "{signal}: finished with its index"
        );
        assert!(!r.is_empty());
        let trace = std::fs::read_to_string(&trace).unwrap();
        let released = trace.find("release interface 0").unwrap_or_else(|| panic!("{signal}: {trace}"));
        let after = &trace[released..];
        assert!(!after.contains("not claimed"), "{signal}: a transfer after the release:\n{after}");
        assert!(after.contains("attach kernel driver 0 -> ok"), "{signal}:\n{after}");
    }
}

/// `eval --geometry` scores synthetic recordings only (nothing else knows the true joints), and
/// `--geometry-from-truth` needs `--geometry`: both refused with a message, nothing scored.
#[test]
fn eval_geometry_refuses_what_has_no_true_joints() {
    let out = brickseg()
        .args([
            "eval",
            "--geometry",
            "--models",
            "config/models-depth.json",
            "--images",
            "../shared/real-photos",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--geometry scores synthetic recordings only"), "{err}");
    let out = brickseg()
        .args([
            "eval",
            "--geometry-from-truth",
            "--models",
            "config/models-depth.json",
            "--synth",
            "red-clean:1:1",
        ])
        .output()
        .unwrap();
    assert!(!out.status.success());
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(err.contains("--geometry"), "{err}");
}
