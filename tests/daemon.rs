//! The daemon (`brickseg run`) as systemd would run it: config check, results on a socket,
//! the fail-safe output while no classifier is wired in, and a prompt stop on SIGTERM.

mod common;
#[path = "common/golden.rs"]
mod golden;

use std::path::{Path, PathBuf};
use std::process::{Command, Stdio};
use std::time::{Duration, Instant};

use brickseg::config::{Config, ConfigError};
use brickseg::output::client::ResultClient;
use brickseg::output::protocol::{FLAG_DEGRADED, Message};
use brickseg::output::server::Endpoint;

const ROOT: &str = env!("CARGO_MANIFEST_DIR");

fn brickseg() -> Command {
    Command::new(env!("CARGO_BIN_EXE_brickseg"))
}

/// A config like the shipped one, with the source and endpoint replaced.
fn write_config(dir: &Path, endpoint: &str, extra: &str) -> PathBuf {
    let shipped = std::fs::read_to_string(format!("{ROOT}/config/brickseg.toml")).unwrap();
    let text = shipped
        .replace("\"../captures/red-clean.bsc\"", &format!("{:?}", format!("{ROOT}/captures/red-clean.bsc")))
        .replace("\"preprocess.toml\"", &format!("{:?}", format!("{ROOT}/config/preprocess.toml")))
        .replace("\"models-depth.json\"", &format!("{:?}", format!("{ROOT}/config/models-depth.json")))
        .replace("\"unet.onnx\"", &format!("{:?}", format!("{ROOT}/config/unet.onnx")))
        .replace("\"unet-training.json\"", &format!("{:?}", format!("{ROOT}/config/unet-training.json")))
        .replace("\"127.0.0.1:7878\"", &format!("{endpoint:?}"))
        .replace("health_interval_s = 5.0", "health_interval_s = 0.5")
        + extra;
    let path = dir.join("brickseg.toml");
    std::fs::write(&path, text).unwrap();
    path
}

#[test]
fn the_shipped_config_is_valid() {
    let config = Config::load(Path::new(&format!("{ROOT}/config/brickseg.toml"))).unwrap();
    assert_eq!(config.threshold, 76.0);
    assert_eq!(config.unet.as_ref().and_then(|u| u.fusion_share), Some(0.4));
    assert_eq!(config.pipeline.queue_capacity, 2);
    let out = brickseg()
        .args(["run", "--check-config", "--config"])
        .arg(format!("{ROOT}/config/brickseg.toml"))
        .output()
        .unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    assert!(String::from_utf8_lossy(&out.stdout).contains(": OK"));
}

#[test]
fn bad_configs_name_the_key() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        ("[bogus]\nx = 1\n", "unknown field"),
        ("[adaptive]\nclusters = 7\n", "adaptive.clusters"),
        ("[adaptive]\nfusion_share = 1.0\n", "adaptive.fusion_share"),
        ("[adaptive]\nmin_bed_share = nan\n", "adaptive.min_bed_share"),
        ("[adaptive]\nclusterz = 3\n", "unknown field"),
        ("[adaptive]\n", ""), // the adaptive vote with its defaults
        ("", ""),             // the valid baseline
    ];
    for (extra, want) in cases {
        let path = write_config(dir.path(), "127.0.0.1:0", extra);
        match Config::load(&path) {
            Ok(_) => assert!(want.is_empty(), "{extra:?} was accepted"),
            Err(e) => assert!(!want.is_empty() && e.to_string().contains(want), "{extra:?}: {e}"),
        }
    }
    let edits = [
        ("threshold = 76.0", "threshold = 300.0", "fusion.threshold"),
        ("kind = \"capture\"", "kind = \"webcam\"", "source.kind"),
        ("queue_capacity = 2", "queue_capacity = 0", "pipeline.queue_capacity"),
        ("speed = 1.0", "speed = -2.0", "source.speed"),
        ("fps = 30 ", "fps = 25 ", "camera.fps"),
        ("fps = 30 ", "fps = 90 ", "camera.color_fps to 30 or 60"),
        ("# color_fps = 30 ", "color_fps = 90 ", "camera.color_fps"),
        ("usb_transfers = 2 ", "usb_transfers = 0 ", "camera.usb_transfers"),
        ("usb_transfers = 2 ", "usb_transfers = 9 ", "camera.usb_transfers"),
        ("disparity_shift = 86", "disparity_shift = -5", "camera.depth"),
        ("kernel_size = 5", "kernel_size = 4", "postprocess"),
        ("\"127.0.0.1:0\"", "\"nowhere\"", "output.endpoint"),
        ("red-clean.bsc", "missing.bsc", "source.path"),
        ("unet.onnx", "missing.onnx", "unet.model"),
        ("threads = 1 ", "threads = 0 ", "unet.threads"),
        ("fusion_share = 0.4 ", "fusion_share = 1.0 ", "unet.fusion_share"),
        ("fusion_share = 0.4 ", "fusion_share = -0.2 ", "unet.fusion_share"),
        ("fusion_share = 0.4 ", "fusion_share = nan ", "unet.fusion_share"),
        ("max_mortar_share = 0.5 ", "max_mortar_share = 1.5 ", "fusion.plausibility.max_mortar_share"),
        ("min_mortar_share = 0.02 ", "min_mortar_share = 0.7 ", "fusion.plausibility.min_mortar_share"),
        ("joint_span = 0.5 ", "joint_span = -1.0 ", "fusion.plausibility.joint_span"),
        ("uncertain_band = 40", "uncertain_band = 400", "uncertain_band"),
        ("safety_margin_mm = 0.5 ", "safety_margin_mm = 28.0 ", "fusion.safety_margin_mm"),
        ("safety_margin_mm = 0.5 ", "safety_margin_mm = -0.5 ", "fusion.safety_margin_mm"),
        ("safety_margin_mm = 0.5 ", "safety_margin_mm = nan ", "fusion.safety_margin_mm"),
        ("score_temperature = 1.0 ", "score_temperature = 0.0 ", "fusion.score_temperature"),
        ("score_temperature = 1.0 ", "score_temperature = -1.0 ", "fusion.score_temperature"),
        ("score_temperature = 1.0 ", "score_temperature = inf ", "fusion.score_temperature"),
    ];
    for (from, to, key) in edits {
        let path = write_config(dir.path(), "127.0.0.1:0", "");
        let text = std::fs::read_to_string(&path).unwrap();
        assert!(text.contains(from), "{from}");
        std::fs::write(&path, text.replacen(from, to, 1)).unwrap();
        let err = Config::load(&path).err().unwrap_or_else(|| panic!("{to} was accepted"));
        assert!(matches!(err, ConfigError::Invalid { .. } | ConfigError::Parse { .. }), "{err}");
        assert!(err.to_string().contains(key), "{to}: {err}");
        // The same through the command systemd runs before start.
        let out = brickseg().args(["run", "--check-config", "--config"]).arg(&path).output().unwrap();
        assert!(!out.status.success(), "{to}");
        assert!(
            String::from_utf8_lossy(&out.stderr).contains(key),
            "{to}: {}",
            String::from_utf8_lossy(&out.stderr)
        );
    }
}

#[test]
fn a_corrupt_or_mismatched_unet_stops_the_daemon_at_start_up() {
    let dir = tempfile::tempdir().unwrap();
    let cases = [
        (
            "truncated",
            std::fs::read(format!("{ROOT}/config/unet.onnx")).unwrap()[..5000].to_vec(),
            "not a usable ONNX model",
        ),
        (
            "4-channel",
            std::fs::read(format!("{ROOT}/tests/fixtures/unet-wrong-input.onnx")).unwrap(),
            "input is",
        ),
    ];
    for (what, bytes, want) in cases {
        let model = dir.path().join(format!("{what}.onnx"));
        std::fs::write(&model, bytes).unwrap();
        let path = write_config(dir.path(), "127.0.0.1:0", "");
        let text = std::fs::read_to_string(&path).unwrap();
        let text = text.replace(
            &format!("{:?}", format!("{ROOT}/config/unet.onnx")),
            &format!("{:?}", model.display().to_string()),
        );
        std::fs::write(&path, text).unwrap();
        let out = brickseg().args(["run", "--check-config", "--config"]).arg(&path).output().unwrap();
        let err = String::from_utf8_lossy(&out.stderr);
        assert!(!out.status.success(), "{what} was accepted");
        assert!(err.contains(want) && err.contains(&model.display().to_string()), "{what}: {err}");
    }
}

/// Starts the daemon on `config`, reads `n` results from `socket`, stops it with SIGTERM and
/// returns the results and the daemon's log.
fn run_and_receive(
    config: &Path,
    socket: &Path,
    n: usize,
) -> (Vec<brickseg::output::protocol::ResultMessage>, String) {
    let mut child = brickseg().args(["run", "--config"]).arg(config).stderr(Stdio::piped()).spawn().unwrap();
    wait_for_socket(&mut child, socket);
    let mut client = ResultClient::connect(&Endpoint::Unix(socket.to_path_buf()), 0).unwrap();
    assert_eq!(client.next_message().unwrap(), Message::Hello { width: 848, height: 480 });
    let mut results = Vec::new();
    while results.len() < n {
        match client.next_message().unwrap() {
            Message::Result(r) => results.push(*r),
            other => panic!("{other:?}"),
        }
    }
    // Let one health line go out, then stop the daemon as systemd does.
    std::thread::sleep(Duration::from_millis(700));
    let status = Command::new("kill").args(["-TERM", &child.id().to_string()]).status().unwrap();
    assert!(status.success());
    let stopped = Instant::now();
    let out = child.wait_with_output().unwrap();
    let waited = stopped.elapsed();
    let log = String::from_utf8_lossy(&out.stderr).into_owned();
    assert!(out.status.success(), "{log}");
    assert!(log.contains("stop requested"), "{log}");
    assert!(log.contains("health: fps in"), "{log}");
    // A liveness bound, generous for a loaded CI machine: the unit allows 3 s and the daemon
    // needs one 50 ms tick plus one frame per stage.
    assert!(waited < Duration::from_secs(5), "took {waited:?} to stop");
    assert!(!socket.exists(), "the socket file is removed on exit");
    // "Finishing the frames in flight" means it (issue 16 item 9): the last health line,
    // written after the stop, has none left in flight.
    let last = log.lines().rfind(|l| l.contains("health: fps in")).unwrap();
    assert!(last.contains("in flight 0/"), "{last}");
    (results, log)
}

#[test]
fn no_camera_on_the_bus_is_a_clear_start_up_error() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "127.0.0.1:0", "");
    let text =
        std::fs::read_to_string(&config).unwrap().replacen("kind = \"capture\"", "kind = \"camera\"", 1);
    std::fs::write(&config, text).unwrap();
    // This machine has no D435 (CI has no USB at all): the config check says so and fails.
    let out = brickseg().args(["run", "--check-config", "--config"]).arg(&config).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(err.contains("no RealSense D435") || err.contains("libusb"), "{err}");
}

#[test]
fn results_reach_a_client_and_sigterm_stops_promptly() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("results.sock");
    let config = write_config(dir.path(), &format!("unix://{}", socket.display()), "");
    let (results, log) = run_and_receive(&config, &socket, 3);
    assert!(log.contains("classifiers loaded") && log.contains("ada_boost, unet"), "{log}");
    // The sample capture loops over its two frames: sequence k is frame k % 2.
    let mut reader =
        brickseg::capture::IndexedReader::open(Path::new(&format!("{ROOT}/captures/red-clean.bsc"))).unwrap();
    let mut truth = Vec::new();
    for i in 0..2 {
        let mut f = brickseg::frame::Frame::default();
        reader.read_frame(i, &mut f).unwrap();
        truth.push(f.mask.unwrap());
    }
    for pair in results.windows(2) {
        assert!(pair[1].header.sequence > pair[0].header.sequence);
    }
    for r in &results {
        assert_eq!(r.header.flags & FLAG_DEGRADED, 0, "all models ran");
        assert!(
            r.header.wall_distance_mm > 150.0 && r.header.wall_distance_mm < 220.0,
            "{}",
            r.header.wall_distance_mm
        );
        assert_eq!(r.header.intrinsics.width, 848);
        let gt = &truth[(r.header.sequence % 2) as usize];
        let (mut right, mut scored, mut brick_as_mortar) = (0usize, 0usize, 0usize);
        for (&m, &t) in r.mask.iter().zip(gt) {
            if t == 255 {
                continue;
            }
            scored += 1;
            right += usize::from(m == t);
            brick_as_mortar += usize::from(t == 1 && m == 0);
        }
        let accuracy = right as f64 / scored as f64;
        assert!(accuracy > 0.95, "frame {}: accuracy {accuracy}", r.header.sequence);
        assert!(
            (brick_as_mortar as f64) / (scored as f64) < 0.02,
            "brick called mortar on frame {}",
            r.header.sequence
        );
    }
}

/// Takes the bundle and the UNet out of `config`.
fn without_classifiers(config: &Path) {
    let text = std::fs::read_to_string(config).unwrap();
    let classifier_line = |l: &str| {
        ["models =", "[unet]", "model =", "training_log =", "threads =", "fusion_share ="]
            .iter()
            .any(|k| l.starts_with(k))
    };
    let without: String = text.lines().filter(|l| !classifier_line(l)).map(|l| format!("{l}\n")).collect();
    std::fs::write(config, without).unwrap();
}

#[test]
fn without_models_the_output_is_the_all_brick_fail_safe() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("failsafe.sock");
    let config = write_config(dir.path(), &format!("unix://{}", socket.display()), "");
    without_classifiers(&config);
    let (results, log) = run_and_receive(&config, &socket, 2);
    assert!(log.contains("no model bundle configured"), "{log}");
    for r in &results {
        assert_ne!(r.header.flags & FLAG_DEGRADED, 0);
        assert!(r.mask.iter().all(|&m| m == 1));
    }
}

#[test]
fn the_simulated_camera_streams_through_the_daemon() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("sim.sock");
    let config = write_config(dir.path(), &format!("unix://{}", socket.display()), "");
    let text =
        std::fs::read_to_string(&config).unwrap().replacen("kind = \"capture\"", "kind = \"simulated\"", 1);
    std::fs::write(&config, text).unwrap();
    let (results, log) = run_and_receive(&config, &socket, 3);
    assert!(log.contains("Started(StreamProfile"), "{log}");
    // The health line carries the camera's state and the temperatures the simulated firmware
    // reports while streaming (XU control 0x09).
    assert!(log.contains("camera streaming, projector 38 C, ASIC 41 C, reconnects 0"), "{log}");
    for r in &results {
        // The simulated wall stands at 180 mm.
        assert!((170.0..190.0).contains(&r.header.wall_distance_mm), "{}", r.header.wall_distance_mm);
        assert_eq!(r.header.depth_units_um, 100.0);
    }
}

#[test]
fn run_simulated_traces_every_usb_transfer_and_refuses_a_trace_without_a_camera() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "127.0.0.1:0", "");
    let trace = dir.path().join("usb.trace");
    let out = brickseg()
        .args(["run", "--simulated", "--frames", "3", "--usb-trace"])
        .arg(&trace)
        .arg("--config")
        .arg(&config)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    let text = std::fs::read_to_string(&trace).unwrap();
    // The depth table written (SET_CUR on the depth XU), then both streams' transfers in flight.
    assert!(text.contains("control OUT bmRequestType 0x21 bRequest 0x01"), "{text}");
    for ep in ["0x82", "0x84"] {
        assert!(text.contains(&format!("bulk IN {ep} queue of 2 x")), "{ep}: {text}");
        assert!(text.contains(&format!("bulk IN {ep} queued (")), "{ep}: {text}");
    }

    // The config replays a capture: a USB trace would stay empty, so it is refused.
    let out =
        brickseg().args(["run", "--usb-trace"]).arg(&trace).arg("--config").arg(&config).output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success());
    assert!(log.contains("--usb-trace needs a camera") && log.contains("capture"), "{log}");
}

#[test]
fn json_logs_are_one_object_a_line() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "127.0.0.1:0", "");
    let text =
        std::fs::read_to_string(&config).unwrap().replacen("pacing = \"recorded\"", "pacing = \"fast\"", 1);
    std::fs::write(&config, text).unwrap();
    let out = brickseg()
        .args(["--log-format", "json", "run", "--frames", "4", "--config"])
        .arg(&config)
        .output()
        .unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    let lines: Vec<&str> = log.lines().collect();
    assert!(lines.iter().any(|l| l.contains("health: fps in") && l.contains("queues [")), "{log}");
    for line in lines {
        assert!(
            line.starts_with('{') && line.ends_with('}') && line.contains("\"level\""),
            "not a JSON log line: {line}"
        );
    }
}

#[test]
fn sighup_reloads_what_it_can_and_rejects_a_bad_config() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("hup.sock");
    let config = write_config(dir.path(), &format!("unix://{}", socket.display()), "");
    let mut child = brickseg().args(["run", "--config"]).arg(&config).stderr(Stdio::piped()).spawn().unwrap();
    wait_for_socket(&mut child, &socket);
    let signal = |sig: &str| {
        assert!(Command::new("kill").args([sig, &child.id().to_string()]).status().unwrap().success());
        // The supervising loop looks at signals every 50 ms.
        std::thread::sleep(Duration::from_millis(400));
    };
    let good = std::fs::read_to_string(&config).unwrap();
    std::fs::write(
        &config,
        good.replace("threshold = 76.0", "threshold = 80.0")
            .replace("health_interval_s = 0.5", "health_interval_s = 0.2"),
    )
    .unwrap();
    signal("-HUP");
    std::fs::write(&config, format!("{good}\n[bogus]\nx = 1\n")).unwrap();
    signal("-HUP");
    signal("-TERM");
    let out = child.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("need a restart") && log.contains("fusion.threshold"), "{log}");
    assert!(log.contains("health_interval_s=0.2"), "{log}");
    assert!(log.contains("does not validate; nothing changed") && log.contains("bogus"), "{log}");
}

/// SIGHUP with a new bundle: loaded beside the running one and swapped in between two frames,
/// the client staying connected and losing nothing; every frame before the swap is what
/// offline `segment` gives with the old bundle, every one from it what it gives with the new
/// one (the preprocess stage's temporal state runs on). A bundle that does not load first:
/// the running one stays and says why.
#[test]
fn sighup_swaps_in_a_new_bundle_between_two_frames_and_keeps_the_old_one_when_the_new_is_bad() {
    let dir = tempfile::tempdir().unwrap();
    let capture = common::sample_capture_repeated(dir.path(), 30);
    let socket = dir.path().join("swap.sock");
    let config = replay_config(dir.path(), &socket, &capture);
    let old_config = dir.path().join("old.toml");
    std::fs::copy(&config, &old_config).unwrap();
    let text = std::fs::read_to_string(&config).unwrap();
    let depth_bundle = format!("{:?}", format!("{ROOT}/config/models-depth.json"));
    assert!(text.contains(&depth_bundle));
    let with_models = |path: &str| text.replace(&depth_bundle, &format!("{path:?}"));
    let bad = dir.path().join("bad.json");
    std::fs::write(&bad, "{ not a bundle").unwrap();
    let new_config = dir.path().join("new.toml");
    std::fs::write(&new_config, with_models(&format!("{ROOT}/config/models-color.json"))).unwrap();

    let mut child = brickseg().args(["run", "--config"]).arg(&config).stderr(Stdio::piped()).spawn().unwrap();
    wait_for_socket(&mut child, &socket);
    let mut client = ResultClient::connect(&Endpoint::Unix(socket.clone()), 0).unwrap();
    let mut results = receive(&mut client, 29, 3);
    let hup = || {
        assert!(Command::new("kill").args(["-HUP", &child.id().to_string()]).status().unwrap().success());
        std::thread::sleep(Duration::from_millis(400));
    };
    std::fs::write(&config, with_models(&bad.display().to_string())).unwrap();
    hup();
    std::fs::copy(&new_config, &config).unwrap();
    hup();
    results.extend(receive(&mut client, 29, 1000));
    let out = child.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("did not load; the running ones stay") && log.contains("bad.json"), "{log}");
    let from: u64 = log
        .split("from_frame=")
        .nth(1)
        .and_then(|rest| rest.split(|c: char| !c.is_ascii_digit()).next())
        .and_then(|n| n.parse().ok())
        .unwrap_or_else(|| panic!("no swap in the log: {log}"));
    assert!((4..29).contains(&from), "the swap came mid-replay: from {from}");
    let seqs: Vec<u64> = results.iter().map(|r| r.header.sequence).collect();
    assert_eq!(seqs, (seqs[0]..30).collect::<Vec<_>>(), "the client stayed connected and lost nothing");

    let offline = |config: &Path, out: &str| -> PathBuf {
        let seg = dir.path().join(out);
        let o = brickseg()
            .args(["segment", "--config"])
            .arg(config)
            .arg("--in")
            .arg(&capture)
            .arg("--out")
            .arg(&seg)
            .output()
            .unwrap();
        assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        seg
    };
    let (old, new) = (offline(&old_config, "old"), offline(&new_config, "new"));
    let mask = |seg: &Path, seq: u64| -> Vec<u8> {
        let png = seg.join(format!("frame-{seq:06}.fused.png"));
        let m = image::open(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display())).to_luma8();
        m.into_raw().into_iter().map(|v| u8::from(v != 0)).collect()
    };
    let mut differ = 0;
    for r in &results {
        let seq = r.header.sequence;
        let want = mask(if seq < from { &old } else { &new }, seq);
        assert!(
            r.mask == want,
            "frame {seq} (swap from {from}) is not the {} bundle's",
            if seq < from { "old" } else { "new" }
        );
        differ += usize::from(seq >= from && mask(&old, seq) != want);
    }
    assert!(differ > 0, "the two bundles give the same masks: the test tells nothing");
}

/// A capture of `frames` frames cycling through the sample capture's two, 100 ms apart, so a
/// client has time to connect before the first result and a replay takes about a second.
/// The config for replaying `capture` once, at the recorded rate, never dropping.
fn replay_config(dir: &Path, socket: &Path, capture: &Path) -> PathBuf {
    let config = write_config(dir, &format!("unix://{}", socket.display()), "");
    let text = std::fs::read_to_string(&config)
        .unwrap()
        .replace(
            &format!("{:?}", format!("{ROOT}/captures/red-clean.bsc")),
            &format!("{:?}", capture.display().to_string()),
        )
        .replacen("looping = true", "looping = false", 1)
        .replacen("lossless = false", "lossless = true", 1);
    std::fs::write(&config, text).unwrap();
    config
}

fn wait_for_socket(child: &mut std::process::Child, socket: &Path) {
    let start = Instant::now();
    while !socket.exists() {
        if start.elapsed() > Duration::from_secs(60) {
            let _ = child.kill();
            let _ = child.wait();
            panic!("the daemon never opened its socket");
        }
        std::thread::sleep(Duration::from_millis(5));
    }
}

/// Results until the one with sequence `last` (inclusive), or `n` of them.
fn receive(client: &mut ResultClient, last: u64, n: usize) -> Vec<brickseg::output::protocol::ResultMessage> {
    let mut out = Vec::new();
    while out.len() < n {
        match client.next_message().unwrap() {
            Message::Result(r) => {
                let done = r.header.sequence == last;
                out.push(*r);
                if done {
                    break;
                }
            }
            Message::Hello { .. } => {}
            other => panic!("{other:?}"),
        }
    }
    out
}

#[test]
fn clients_receive_the_masks_offline_segment_gives_and_a_client_can_reconnect() {
    let dir = tempfile::tempdir().unwrap();
    let capture = common::sample_capture_repeated(dir.path(), 10);
    let socket = dir.path().join("replay.sock");
    let config = replay_config(dir.path(), &socket, &capture);
    let mut child = brickseg().args(["run", "--config"]).arg(&config).stderr(Stdio::piped()).spawn().unwrap();
    wait_for_socket(&mut child, &socket);
    let endpoint = Endpoint::Unix(socket.clone());
    // The first client takes three results and hangs up; a second one connects and stays.
    let mut first = ResultClient::connect(&endpoint, 0).unwrap();
    let early = receive(&mut first, 9, 3);
    drop(first);
    let mut second = ResultClient::connect(&endpoint, 0).unwrap();
    let late = receive(&mut second, 9, 100);
    let out = child.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "the replay ends cleanly: {log}");
    assert_eq!(early.len(), 3, "{log}");
    assert_eq!(late.last().unwrap().header.sequence, 9, "the reconnected client saw the last frame");
    for run in [&early, &late] {
        let seqs: Vec<u64> = run.iter().map(|r| r.header.sequence).collect();
        assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "a connected client loses no frame: {seqs:?}");
    }

    // The same capture through `brickseg segment` with the same config.
    let seg = dir.path().join("segment");
    let status = brickseg()
        .args(["segment", "--config"])
        .arg(&config)
        .arg("--in")
        .arg(&capture)
        .arg("--out")
        .arg(&seg)
        .output()
        .unwrap();
    assert!(status.status.success(), "{}", String::from_utf8_lossy(&status.stderr));
    for r in early.iter().chain(&late) {
        let png = seg.join(format!("frame-{:06}.fused.png", r.header.sequence));
        let offline = image::open(&png).unwrap_or_else(|e| panic!("{}: {e}", png.display())).to_luma8();
        let offline: Vec<u8> = offline.into_raw().into_iter().map(|v| u8::from(v != 0)).collect();
        assert_eq!(r.mask.len(), offline.len());
        assert!(r.mask == offline, "frame {}: the client's mask differs from segment's", r.header.sequence);
    }
}

/// A result message with what differs from run to run zeroed: the host arrival time and the
/// latency (body bytes 16..28) and so the CRC. The rest is what the pipeline decided.
fn without_run_times(raw: &[u8]) -> Vec<u8> {
    use brickseg::output::protocol::MESSAGE_HEADER;
    let mut m = raw.to_vec();
    m[MESSAGE_HEADER + 16..MESSAGE_HEADER + 28].fill(0);
    let crc = m.len() - 4;
    m[crc..].fill(0);
    m
}

#[test]
fn golden_a_replay_sends_the_committed_result_bytes() {
    // Ten frames replayed through the daemon with the shipped config, every result message
    // compared byte for byte with tests/golden/replay.results.bin (run times zeroed). The client
    // may connect after the first frames went out: each message it gets is compared with the
    // golden one of its sequence number, and it must get the last.
    use brickseg::output::protocol::{MAX_SERVER_BODY, SERVER_MAGIC, message_len};
    let dir = tempfile::tempdir().unwrap();
    let capture = common::sample_capture_repeated(dir.path(), 10);
    let socket = dir.path().join("golden.sock");
    let config = replay_config(dir.path(), &socket, &capture);
    let mut child = brickseg().args(["run", "--config"]).arg(&config).stderr(Stdio::piped()).spawn().unwrap();
    wait_for_socket(&mut child, &socket);
    let mut client = ResultClient::connect(&Endpoint::Unix(socket.clone()), 0).unwrap();
    let mut got: Vec<(u64, Vec<u8>)> = Vec::new();
    let hello = match client.next_message().unwrap() {
        Message::Hello { .. } => client.last_raw().to_vec(),
        other => panic!("the server speaks first with a hello, not {other:?}"),
    };
    loop {
        match client.next_message().unwrap() {
            Message::Result(r) => {
                got.push((r.header.sequence, without_run_times(client.last_raw())));
                if r.header.sequence == 9 {
                    break;
                }
            }
            other => panic!("{other:?}"),
        }
    }
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));

    let mut made = hello.clone();
    if golden::blessing() {
        assert_eq!(got.len(), 10, "blessing needs every frame's message: run it again");
        for (_, m) in &got {
            made.extend_from_slice(m);
        }
    }
    let want = golden::expected("replay.results.bin", &made);
    let mut messages = Vec::new();
    let mut at = 0;
    while at < want.len() {
        let len = message_len(&want[at..], SERVER_MAGIC, MAX_SERVER_BODY).unwrap().expect("a whole message");
        messages.push(&want[at..at + len]);
        at += len;
    }
    assert_eq!(messages.len(), 11, "the golden replay: a hello and ten results");
    assert_eq!(messages[0], &hello[..], "the hello");
    assert!(!got.is_empty());
    for (sequence, m) in &got {
        assert!(
            messages[1 + *sequence as usize] == &m[..],
            "the result of frame {sequence} differs from tests/golden/replay.results.bin"
        );
    }
}

#[test]
fn a_capture_that_ends_mid_frame_delivers_every_whole_frame_then_says_where() {
    let dir = tempfile::tempdir().unwrap();
    let whole = common::sample_capture_repeated(dir.path(), 6);
    // Cut the file inside the last frame's record (the footer index goes with it).
    let offsets = {
        let r = brickseg::capture::IndexedReader::open(&whole).unwrap();
        (r.len(), r.entries()[5].offset)
    };
    assert_eq!(offsets.0, 6);
    let bytes = std::fs::read(&whole).unwrap();
    let cut = dir.path().join("cut.bsc");
    std::fs::write(&cut, &bytes[..offsets.1 as usize + 100]).unwrap();
    let socket = dir.path().join("cut.sock");
    let config = replay_config(dir.path(), &socket, &cut);
    let mut child = brickseg().args(["run", "--config"]).arg(&config).stderr(Stdio::piped()).spawn().unwrap();
    wait_for_socket(&mut child, &socket);
    let mut client = ResultClient::connect(&Endpoint::Unix(socket.clone()), 0).unwrap();
    let results = receive(&mut client, 4, 100);
    let out = child.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    let seqs: Vec<u64> = results.iter().map(|r| r.header.sequence).collect();
    assert_eq!(*seqs.last().unwrap(), 4, "every whole frame went out: {seqs:?}\n{log}");
    assert!(seqs.windows(2).all(|w| w[1] == w[0] + 1), "{seqs:?}");
    assert!(!out.status.success(), "a truncated capture is an error: {log}");
    assert!(log.contains("truncated") && log.contains("frame 5"), "the error says where: {log}");
}

#[test]
fn a_second_daemon_on_a_live_socket_refuses_to_start_and_the_first_keeps_serving() {
    let dir = tempfile::tempdir().unwrap();
    let socket = dir.path().join("one.sock");
    // The sample capture replays in a loop (the config's `looping`): the first daemon runs on.
    let config = write_config(dir.path(), &format!("unix://{}", socket.display()), "");
    let mut first = brickseg().args(["run", "--config"]).arg(&config).stderr(Stdio::piped()).spawn().unwrap();
    wait_for_socket(&mut first, &socket);
    // Bounded, so that a second daemon that did start would end and fail the test, not hang it.
    let second = brickseg().args(["run", "--frames", "5", "--config"]).arg(&config).output().unwrap();
    let err = String::from_utf8_lossy(&second.stderr).into_owned();
    // The first still serves on its socket.
    let served = ResultClient::connect(&Endpoint::Unix(socket.clone()), 0)
        .and_then(|mut c| c.next_message())
        .map(|m| matches!(m, Message::Hello { .. }));
    let _ = Command::new("kill").args(["-TERM", &first.id().to_string()]).status();
    let first_out = first.wait_with_output().unwrap();
    assert!(!second.status.success(), "the second daemon started: {err}");
    assert!(err.contains("one.sock") && err.contains("another running"), "{err}");
    assert!(matches!(served, Ok(true)), "the first daemon stopped serving: {served:?}");
    assert!(first_out.status.success(), "{}", String::from_utf8_lossy(&first_out.stderr));
    assert!(!socket.exists(), "the first daemon's socket is removed when it stops");
}

/// `--check-config` tries the endpoint as the server would (issue 16 item 8): what would make
/// `run` fail after systemd's ExecStartPre= passed fails the check itself.
#[test]
fn the_config_check_tries_the_endpoint() {
    let dir = tempfile::tempdir().unwrap();
    let check = |endpoint: &str| {
        let config = write_config(dir.path(), endpoint, "");
        let out = brickseg().args(["run", "--check-config", "--config"]).arg(&config).output().unwrap();
        (out.status.success(), String::from_utf8_lossy(&out.stderr).into_owned())
    };
    // A TCP port another program holds.
    let held = std::net::TcpListener::bind("127.0.0.1:0").unwrap();
    let addr = held.local_addr().unwrap();
    let (ok, err) = check(&addr.to_string());
    assert!(!ok && err.contains("output.endpoint") && err.contains(&addr.to_string()), "{err}");
    drop(held);
    let (ok, err) = check(&addr.to_string());
    assert!(ok, "a free port: {err}");
    // A socket in a folder that does not exist.
    let missing = dir.path().join("no-such-folder/results.sock");
    let (ok, err) = check(&format!("unix://{}", missing.display()));
    assert!(!ok && err.contains("does not exist") && err.contains("no-such-folder"), "{err}");
    // A live socket (another server's) and a path that is no socket at all.
    let live = dir.path().join("live.sock");
    let _listener = std::os::unix::net::UnixListener::bind(&live).unwrap();
    let (ok, err) = check(&format!("unix://{}", live.display()));
    assert!(!ok && err.contains("live socket"), "{err}");
    let file = dir.path().join("file.sock");
    std::fs::write(&file, b"not a socket").unwrap();
    let (ok, err) = check(&format!("unix://{}", file.display()));
    assert!(!ok && err.contains("is not a socket"), "{err}");
    // A free socket path passes, and the check leaves nothing behind.
    let free = dir.path().join("free.sock");
    let (ok, err) = check(&format!("unix://{}", free.display()));
    assert!(ok, "{err}");
    assert!(!free.exists(), "the check removes the socket it bound");
}

/// A relative `unix://` path is taken from the config's folder, like every other path in it
/// (issue 16 item 8), not from the daemon's working directory.
#[test]
fn a_relative_socket_path_is_taken_from_the_config_folder() {
    let dir = tempfile::tempdir().unwrap();
    let config = write_config(dir.path(), "unix://rel.sock", "");
    let loaded = Config::load(&config).unwrap();
    assert_eq!(loaded.output.endpoint, Endpoint::Unix(dir.path().join("rel.sock")));
    // The daemon started elsewhere still makes its socket beside the config.
    let elsewhere = tempfile::tempdir().unwrap();
    let mut child = brickseg()
        .args(["run", "--frames", "20", "--config"])
        .arg(&config)
        .current_dir(elsewhere.path())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    wait_for_socket(&mut child, &dir.path().join("rel.sock"));
    assert!(!elsewhere.path().join("rel.sock").exists());
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
}

/// A looping daemon on a capture cut mid-frame keeps sending (over the whole frames, warning
/// once), instead of exiting 1 after one pass into a systemd restart loop; a capture with no
/// readable frame fails the config check (issue 16 item 4).
#[test]
fn a_looping_daemon_goes_on_over_a_cut_capture_and_refuses_an_empty_one() {
    let dir = tempfile::tempdir().unwrap();
    let whole = common::sample_capture_repeated(dir.path(), 4);
    let bytes = std::fs::read(&whole).unwrap();
    let entries = brickseg::capture::IndexedReader::open(&whole).unwrap().entries().to_vec();
    let cut = dir.path().join("cut.bsc");
    std::fs::write(&cut, &bytes[..entries[3].offset as usize + 100]).unwrap();
    let socket = dir.path().join("loop.sock");
    let config = replay_config(dir.path(), &socket, &cut);
    let text = std::fs::read_to_string(&config).unwrap().replacen("looping = false", "looping = true", 1);
    std::fs::write(&config, text).unwrap();
    let mut child = brickseg().args(["run", "--config"]).arg(&config).stderr(Stdio::piped()).spawn().unwrap();
    wait_for_socket(&mut child, &socket);
    let mut client = ResultClient::connect(&Endpoint::Unix(socket.clone()), 0).unwrap();
    // Three passes over the three whole frames.
    let results = receive(&mut client, 8, 100);
    let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
    let out = child.wait_with_output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert_eq!(results.last().map(|r| r.header.sequence), Some(8), "{log}");
    assert!(out.status.success(), "{log}");
    assert_eq!(log.matches("the capture ends in damage").count(), 1, "{log}");

    let empty = dir.path().join("empty.bsc");
    std::fs::write(&empty, &bytes[..entries[0].offset as usize + 10]).unwrap();
    let config = replay_config(dir.path(), &socket, &empty);
    let out = brickseg().args(["run", "--check-config", "--config"]).arg(&config).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a capture with no frame passed the check");
    assert!(err.contains("empty.bsc") && err.contains("no readable frame"), "{err}");
}

/// A capture too small for the UNet fails the config check (issue 16 item 3: a 1x1 capture
/// used to pass it and then send nothing).
#[test]
fn a_capture_too_small_for_the_models_fails_the_config_check() {
    use brickseg::capture::{CaptureWriter, WriterOptions};
    let dir = tempfile::tempdir().unwrap();
    let desc = common::small_description(1, 1);
    let tiny = dir.path().join("tiny.bsc");
    let mut w = CaptureWriter::create(&tiny, &desc, WriterOptions::default()).unwrap();
    w.write_frame(&common::test_frame(&desc, 0)).unwrap();
    w.finish().unwrap();
    let config = replay_config(dir.path(), &dir.path().join("tiny.sock"), &tiny);
    let out = brickseg().args(["run", "--check-config", "--config"]).arg(&config).output().unwrap();
    let err = String::from_utf8_lossy(&out.stderr);
    assert!(!out.status.success(), "a 1x1 capture passed the check: {err}");
    assert!(err.contains("UNet") && err.contains("1x1"), "{err}");
}

/// What systemd hears (issue 16 item 21): READY=1 once frames are out, WATCHDOG=1 at least
/// every half of WATCHDOG_USEC, RELOADING=1 then READY=1 on SIGHUP, STOPPING=1 on SIGTERM.
#[test]
fn systemd_hears_ready_watchdog_reload_and_stop() {
    use std::os::unix::net::UnixDatagram;
    let dir = tempfile::tempdir().unwrap();
    let notify_path = dir.path().join("notify.sock");
    let notify = UnixDatagram::bind(&notify_path).unwrap();
    notify.set_read_timeout(Some(Duration::from_millis(100))).unwrap();
    let socket = dir.path().join("results.sock");
    let config = write_config(dir.path(), &format!("unix://{}", socket.display()), "");
    // Without the classifiers the frames come out at the camera's rate on a loaded machine too.
    without_classifiers(&config);
    let watchdog = Duration::from_secs(1);
    let child = brickseg()
        .args(["run", "--config"])
        .arg(&config)
        .env("NOTIFY_SOCKET", &notify_path)
        .env("WATCHDOG_USEC", watchdog.as_micros().to_string())
        .stderr(Stdio::piped())
        .spawn()
        .unwrap();
    let pid = child.id().to_string();
    // Every datagram with its arrival time, read on a thread of its own.
    let heard: std::sync::Arc<std::sync::Mutex<Vec<(Instant, String)>>> = Default::default();
    let listening = std::sync::Arc::new(std::sync::atomic::AtomicBool::new(true));
    let reader = {
        let (heard, listening) = (heard.clone(), listening.clone());
        std::thread::spawn(move || {
            let mut buf = [0u8; 512];
            while listening.load(std::sync::atomic::Ordering::SeqCst) {
                if let Ok(n) = notify.recv(&mut buf) {
                    let text = String::from_utf8_lossy(&buf[..n]).into_owned();
                    heard.lock().unwrap().push((Instant::now(), text));
                }
            }
        })
    };
    // The index of the first datagram after `from` that holds the line `want`.
    let wait_for = |want: &str, from: usize, within: Duration| {
        let start = Instant::now();
        while start.elapsed() < within {
            let h = heard.lock().unwrap();
            let found = h[from.min(h.len())..].iter().position(|(_, t)| t.lines().any(|l| l == want));
            drop(h);
            if let Some(i) = found {
                return from + i;
            }
            std::thread::sleep(Duration::from_millis(10));
        }
        let _ = Command::new("kill").args(["-KILL", &pid]).status();
        panic!("no {want} within {within:?}; heard {:?}", heard.lock().unwrap());
    };
    let ready = wait_for("READY=1", 0, Duration::from_secs(60));
    // Frames are coming out: the pings follow, each within half the watchdog interval.
    std::thread::sleep(Duration::from_millis(2500));
    let sighup = Instant::now();
    assert!(Command::new("kill").args(["-HUP", &pid]).status().unwrap().success());
    let reloading = wait_for("RELOADING=1", ready, Duration::from_secs(10));
    let ready_again = wait_for("READY=1", reloading, Duration::from_secs(10));
    assert!(Command::new("kill").args(["-TERM", &pid]).status().unwrap().success());
    let stopping = wait_for("STOPPING=1", ready_again, Duration::from_secs(10));
    let out = child.wait_with_output().unwrap();
    assert!(out.status.success(), "{}", String::from_utf8_lossy(&out.stderr));
    listening.store(false, std::sync::atomic::Ordering::SeqCst);
    reader.join().unwrap();
    let heard = heard.lock().unwrap().clone();

    let pings: Vec<Instant> = heard[ready..reloading]
        .iter()
        .filter(|(_, t)| t.lines().any(|l| l == "WATCHDOG=1"))
        .map(|h| h.0)
        .collect();
    let before_hup: Vec<&Instant> = pings.iter().filter(|&&t| t < sighup).collect();
    assert!(before_hup.len() >= 4, "{} pings in 2.5 s: {heard:?}", before_hup.len());
    let gaps: Vec<Duration> = before_hup.windows(2).map(|w| *w[1] - *w[0]).collect();
    let mut sorted = gaps.clone();
    sorted.sort();
    // The median gap is the daemon's own period (at most half the interval); the longest
    // stays inside the interval, so a loaded machine never trips the watchdog.
    assert!(sorted[sorted.len() / 2] <= watchdog / 2, "ping gaps {gaps:?}");
    assert!(*sorted.last().unwrap() < watchdog, "ping gaps {gaps:?}");
    assert!(heard[reloading].1.contains("MONOTONIC_USEC="), "{:?}", heard[reloading].1);
    assert!(reloading < ready_again && ready_again < stopping);
}

/// The shipped unit file passes `systemd-analyze verify` without a warning (issue 16 item 21),
/// with its commands pointed at the binary under test (the unit names the installed path).
/// CI installs systemd's tools (.ci/run); elsewhere the test says it could not run.
#[test]
fn the_unit_file_passes_systemd_analyze_verify() {
    let unit = std::fs::read_to_string(format!("{ROOT}/config/brickseg.service")).unwrap();
    assert!(unit.contains("/usr/local/bin/brickseg run"));
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("brickseg.service");
    std::fs::write(&path, unit.replace("/usr/local/bin/brickseg", env!("CARGO_BIN_EXE_brickseg"))).unwrap();
    let out = match Command::new("systemd-analyze").arg("verify").arg(&path).output() {
        Ok(out) => out,
        Err(e) if std::env::var("CI").as_deref() != Ok("true") => {
            eprintln!("systemd-analyze could not run ({e}): the unit file was not checked");
            return;
        }
        Err(e) => panic!("systemd-analyze: {e} (.ci/run installs Debian's systemd package)"),
    };
    let stderr = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success() && stderr.trim().is_empty(), "{stderr}");
    // And it does catch a mistake.
    std::fs::write(&path, unit.replace("TimeoutStopSec=", "TimeoutStopSecs=")).unwrap();
    let out = Command::new("systemd-analyze").arg("verify").arg(&path).output().unwrap();
    assert!(String::from_utf8_lossy(&out.stderr).contains("TimeoutStopSecs"));
}

/// `[camera.depth] preset_json` (issue 16 item 18b): a relative path is taken from the config's
/// folder and the file is read at load, so a bad key fails the config check naming the key;
/// the simulated camera then gets it written.
#[test]
fn a_preset_json_in_the_config_is_read_and_checked() {
    let dir = tempfile::tempdir().unwrap();
    let fixture =
        std::fs::read_to_string(format!("{ROOT}/uvc/tests/fixtures/viewer-high-accuracy.json")).unwrap();
    std::fs::write(dir.path().join("camera.json"), &fixture).unwrap();
    let config = write_config(dir.path(), "127.0.0.1:0", "");
    let text = std::fs::read_to_string(&config).unwrap().replacen(
        "# preset_json = \"camera.json\"",
        "preset_json = \"camera.json\"",
        1,
    );
    std::fs::write(&config, &text).unwrap();
    let loaded = Config::load(&config).unwrap();
    let json = loaded.camera.depth.viewer_json.as_ref().expect("the JSON is read at load");
    assert_eq!(json.not_applied.len(), 14);
    assert_eq!(loaded.camera.depth.preset_json.as_deref(), Some(dir.path().join("camera.json").as_path()));
    // Written to the simulated camera by the config check, which opens the source.
    let out =
        brickseg().args(["run", "--check-config", "--simulated", "--config"]).arg(&config).output().unwrap();
    let log = String::from_utf8_lossy(&out.stderr);
    assert!(out.status.success(), "{log}");
    assert!(log.contains("advanced-mode JSON written") && log.contains("depth table written"), "{log}");
    // A misspelt key fails the check, naming the file and the key.
    std::fs::write(dir.path().join("camera.json"), fixture.replace("param-lambdaad", "param-lambda-ad"))
        .unwrap();
    let err = Config::load(&config).unwrap_err().to_string();
    assert!(err.contains("camera.depth.preset_json") && err.contains("param-lambda-ad"), "{err}");
    let out = brickseg().args(["run", "--check-config", "--config"]).arg(&config).output().unwrap();
    assert!(!out.status.success() && String::from_utf8_lossy(&out.stderr).contains("param-lambda-ad"));
}

/// `run --simulated --simulated-fault SPEC` (issue 16 item 20): the daemon goes through each
/// camera fault, recovers, and keeps sending results; the log shows the fault and the recovery.
#[test]
fn the_daemon_recovers_from_each_simulated_camera_fault() {
    let cases = [
        ("stall:depth", "Stall { kind: Depth }"),
        ("short:color", "frame dropped"),
        ("err:depth", "frame dropped"),
        ("timeout:depth", "WatchdogClearHalt"),
        ("wedged:depth", "WatchdogReopen"),
        ("drop:depth:5", "frames lost before the host"),
        ("disconnect", "Reconnected"),
        ("status:0101000200", "camera status packet"),
    ];
    for (spec, recovery) in cases {
        let dir = tempfile::tempdir().unwrap();
        let socket = dir.path().join("fault.sock");
        let config = write_config(dir.path(), &format!("unix://{}", socket.display()), "");
        // Without the classifiers: the frames come out at the camera's rate on a loaded machine.
        without_classifiers(&config);
        let mut child = brickseg()
            .args(["run", "--simulated", "--simulated-fault", &format!("{spec}@1"), "--config"])
            .arg(&config)
            .stderr(Stdio::piped())
            .spawn()
            .unwrap();
        wait_for_socket(&mut child, &socket);
        let mut client = ResultClient::connect(&Endpoint::Unix(socket.clone()), 0).unwrap();
        // Four seconds of results: the fault comes one second after the camera opened.
        let start = Instant::now();
        let mut arrivals = Vec::new();
        while start.elapsed() < Duration::from_secs(4) {
            if let Message::Result(r) = client.next_message().unwrap() {
                arrivals.push((start.elapsed(), r.header.sequence));
            }
        }
        let _ = Command::new("kill").args(["-TERM", &child.id().to_string()]).status();
        let out = child.wait_with_output().unwrap();
        let log = String::from_utf8_lossy(&out.stderr);
        assert!(out.status.success(), "{spec}: {log}");
        assert!(log.contains(&format!("simulated fault injected spec={spec}@1")), "{spec}: {log}");
        assert!(log.contains(recovery), "{spec}: no {recovery:?} in\n{log}");
        // Still sending at the end, well after the fault and its recovery.
        let late = arrivals.iter().filter(|(t, _)| *t > Duration::from_millis(2500)).count();
        assert!(late >= 5, "{spec}: {late} results in the last 1.5 s\n{log}");
        assert!(arrivals.windows(2).all(|w| w[1].1 > w[0].1), "{spec}: sequences go up");
    }
}
