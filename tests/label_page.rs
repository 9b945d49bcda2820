//! `brickseg label` in a real browser: headless Chromium (Debian's `chromium` and
//! `chromium-driver`, which `.ci/run` installs) driven through WebDriver. Strokes and polygons
//! are real pointer events, shortcuts real key presses; what is checked is the mask PNG the
//! page saved, read back with brickseg's own mask reader.
//!
//! Without a browser the test says so and passes, except under CI (`CI=true`), where a missing
//! browser is a failure: the gate must run it.

use std::io::{BufRead, BufReader};
use std::net::TcpListener;
use std::path::{Path, PathBuf};
use std::process::{Child, Command, Stdio};
use std::time::{Duration, Instant};

use brickseg::capture::images::{read_mask_png, write_mask_png, write_rgb_png};
use serde_json::{Value, json};

const BRICK: u8 = 1;
const MORTAR: u8 = 0;
const IGNORE: u8 = 255;
/// The first photo's size: a view of a CC0 brick scan (`synth-photos`).
const W: u32 = 424;
const H: u32 = 240;

fn tool(env: &str, default: &str) -> Option<PathBuf> {
    let p = std::env::var_os(env).map_or_else(|| PathBuf::from(default), PathBuf::from);
    p.is_file().then_some(p)
}

/// A child process killed when the test ends, however it ends.
struct Killed(Child);

impl Drop for Killed {
    fn drop(&mut self) {
        let _ = self.0.kill();
        let _ = self.0.wait();
    }
}

fn free_port() -> u16 {
    TcpListener::bind("127.0.0.1:0").unwrap().local_addr().unwrap().port()
}

fn wait_for<T>(what: &str, timeout: Duration, mut f: impl FnMut() -> Option<T>) -> T {
    let start = Instant::now();
    loop {
        if let Some(v) = f() {
            return v;
        }
        assert!(start.elapsed() < timeout, "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(50));
    }
}

/// A WebDriver session of chromedriver.
struct Browser {
    base: String,
    session: String,
    _driver: Killed,
    _profile: tempfile::TempDir,
}

impl Browser {
    fn start(chromium: &Path, chromedriver: &Path) -> Browser {
        let port = free_port();
        let driver = Killed(
            Command::new(chromedriver)
                .arg(format!("--port={port}"))
                .stdout(Stdio::null())
                .stderr(Stdio::null())
                .spawn()
                .expect("chromedriver starts"),
        );
        let base = format!("http://127.0.0.1:{port}");
        wait_for("chromedriver", Duration::from_secs(20), || {
            let v: Value = ureq::get(&format!("{base}/status")).call().ok()?.into_json().ok()?;
            v["value"]["ready"].as_bool().filter(|&r| r)
        });
        let profile = tempfile::tempdir().unwrap();
        // As root in CI: no sandbox; and no background traffic, which this machine's closed
        // network refuses.
        let args = [
            "--headless",
            "--no-sandbox",
            "--disable-gpu",
            "--disable-dev-shm-usage",
            "--disable-quic",
            "--no-first-run",
            "--disable-background-networking",
            "--disable-component-update",
            "--disable-sync",
            "--window-size=1000,760",
            &format!("--user-data-dir={}", profile.path().display()),
        ];
        let caps = json!({"capabilities": {"alwaysMatch": {
            "browserName": "chrome",
            "goog:chromeOptions": {"binary": chromium.display().to_string(), "args": args},
        }}});
        let v: Value = match ureq::post(&format!("{base}/session")).send_json(caps) {
            Ok(r) => r.into_json().unwrap(),
            Err(ureq::Error::Status(code, r)) => panic!("new session: {code} {}", r.into_string().unwrap()),
            Err(e) => panic!("new session: {e}"),
        };
        let session = v["value"]["sessionId"].as_str().expect("a session id").to_string();
        Browser { base, session, _driver: driver, _profile: profile }
    }

    fn cmd(&self, method: &str, path: &str, body: Value) -> Value {
        let mut url = format!("{}/session/{}", self.base, self.session);
        if !path.is_empty() {
            url = format!("{url}/{path}");
        }
        let r = match method {
            "GET" => ureq::get(&url).call(),
            "DELETE" => ureq::delete(&url).call(),
            _ => ureq::post(&url).send_json(body),
        };
        match r {
            Ok(r) => r.into_json::<Value>().unwrap()["value"].clone(),
            Err(ureq::Error::Status(code, r)) => {
                panic!("{method} {path}: {code} {}", r.into_string().unwrap())
            }
            Err(e) => panic!("{method} {path}: {e}"),
        }
    }

    fn go(&self, url: &str) {
        self.cmd("POST", "url", json!({ "url": url }));
        wait_for("the page to load its frame", Duration::from_secs(30), || {
            self.js("return !!(window.labeller && window.labeller.ready)").as_bool().filter(|&r| r)
        });
    }

    fn js(&self, script: &str) -> Value {
        self.cmd("POST", "execute/sync", json!({ "script": script, "args": [] }))
    }

    /// Where photo pixel (x, y)'s centre is in the viewport.
    fn at(&self, x: u32, y: u32) -> (i64, i64) {
        let v = self.js(&format!("return window.labeller.toClient({} + 0.5, {} + 0.5)", x, y));
        (v[0].as_f64().unwrap().round() as i64, v[1].as_f64().unwrap().round() as i64)
    }

    fn pointer(&self, actions: Vec<Value>) {
        self.cmd(
            "POST",
            "actions",
            json!({"actions": [{"type": "pointer", "id": "mouse", "parameters": {"pointerType": "mouse"}, "actions": actions}]}),
        );
    }

    /// A left-button stroke through photo pixels.
    fn stroke(&self, points: &[(u32, u32)]) {
        let mut a = Vec::new();
        for (i, &(x, y)) in points.iter().enumerate() {
            let (cx, cy) = self.at(x, y);
            a.push(json!({"type": "pointerMove", "x": cx, "y": cy, "origin": "viewport", "duration": 50}));
            if i == 0 {
                a.push(json!({"type": "pointerDown", "button": 0}));
            }
        }
        a.push(json!({"type": "pointerUp", "button": 0}));
        self.pointer(a);
    }

    fn click(&self, x: u32, y: u32) {
        let (cx, cy) = self.at(x, y);
        self.pointer(vec![
            json!({"type": "pointerMove", "x": cx, "y": cy, "origin": "viewport"}),
            json!({"type": "pointerDown", "button": 0}),
            json!({"type": "pointerUp", "button": 0}),
        ]);
    }

    /// Presses keys one after another; `(modifier, key)` holds the modifier around the key.
    fn keys(&self, keys: &[(&str, &str)]) {
        let mut a = Vec::new();
        for &(m, k) in keys {
            if !m.is_empty() {
                a.push(json!({"type": "keyDown", "value": m}));
            }
            a.push(json!({"type": "keyDown", "value": k}));
            a.push(json!({"type": "keyUp", "value": k}));
            if !m.is_empty() {
                a.push(json!({"type": "keyUp", "value": m}));
            }
        }
        self.cmd("POST", "actions", json!({"actions": [{"type": "key", "id": "keyboard", "actions": a}]}));
    }

    fn key(&self, k: &str) {
        self.keys(&[("", k)]);
    }

    fn status(&self) -> (String, String) {
        let v = self.js("return window.labeller.status()");
        (v["kind"].as_str().unwrap().to_string(), v["text"].as_str().unwrap().to_string())
    }

    /// Presses `s` and waits for the page to say how the save went.
    fn save(&self) -> (String, String) {
        self.js("document.getElementById('status').dataset.kind = 'waiting'");
        self.key("s");
        wait_for("the save's answer", Duration::from_secs(20), || {
            let (kind, text) = self.status();
            (kind == "ok" || kind == "error").then_some((kind, text))
        })
    }
}

const CTRL: &str = "\u{E009}";
const ENTER: &str = "\u{E007}";

fn photo(dir: &Path, name: &str, w: u32, h: u32) {
    let mut rgb = Vec::with_capacity((w * h * 3) as usize);
    for y in 0..h {
        for x in 0..w {
            let joint = y % 16 < 3 || (x + (y / 16) * 20) % 40 < 3;
            rgb.extend_from_slice(if joint { &[200, 200, 190] } else { &[150, 60, 45] });
        }
    }
    write_rgb_png(&dir.join(format!("{name}.png")), &rgb, w, h).unwrap();
}

fn mask(dir: &Path, name: &str) -> (u32, u32, Vec<u8>) {
    read_mask_png(&dir.join(format!("{name}.mask.png"))).unwrap()
}

fn px(m: &(u32, u32, Vec<u8>), x: u32, y: u32) -> u8 {
    m.2[(y * m.0 + x) as usize]
}

#[test]
fn a_person_labels_photos_in_a_real_browser() {
    let (Some(chromium), Some(chromedriver)) = (
        tool("BRICKSEG_CHROMIUM", "/usr/bin/chromium"),
        tool("BRICKSEG_CHROMEDRIVER", "/usr/bin/chromedriver"),
    ) else {
        assert!(
            std::env::var("CI").as_deref() != Ok("true"),
            "CI must run the browser test: install Debian's chromium and chromium-driver (.ci/run does)"
        );
        eprintln!(
            "skipped: no /usr/bin/chromium and /usr/bin/chromedriver (apt install chromium chromium-driver)"
        );
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let d = dir.path();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    // A wall the shipped colour bundle reads (both classes), for the prediction overlay.
    let views = tempfile::tempdir().unwrap();
    let status = Command::new(env!("CARGO_BIN_EXE_brickseg"))
        .current_dir(root)
        .args(["synth-photos", "--textures", "../shared/textures", "--only", "acg_Bricks101"])
        .args(["--per-texture", "1", "--seed", "1", "--out"])
        .arg(views.path())
        .status()
        .unwrap();
    assert!(status.success());
    std::fs::copy(views.path().join("acg_Bricks101-000.png"), d.join("a.png")).unwrap();
    photo(d, "b", 40, 30);
    photo(d, "c", 32, 32);
    photo(d, "d", 20, 20);
    // b has a mask of another size; c has a folder where its mask would go.
    write_mask_png(&d.join("b.mask.png"), &[MORTAR; 100], 10, 10).unwrap();
    std::fs::create_dir(d.join("c.mask.png")).unwrap();

    let mut server = Command::new(env!("CARGO_BIN_EXE_brickseg"))
        .current_dir(root)
        .args(["label", "--listen", "127.0.0.1:0", "--models", "config/models-color.json", "--in"])
        .arg(d)
        .stdout(Stdio::piped())
        .spawn()
        .expect("brickseg label starts");
    let stdout = server.stdout.take().unwrap();
    let _server = Killed(server);
    let mut line = String::new();
    BufReader::new(stdout).read_line(&mut line).unwrap();
    let url = line
        .split_whitespace()
        .find(|w| w.starts_with("http://"))
        .unwrap_or_else(|| panic!("no URL in {line:?}"));
    let url = url.to_string();

    let b = Browser::start(&chromium, &chromedriver);
    b.go(&url);
    assert_eq!(b.js("return window.labeller.index"), json!(0));

    // A mortar stroke (mortar is the starting class; 2 chooses it again) along row 8.
    b.key("2");
    b.stroke(&[(4, 8), (30, 8), (58, 8)]);
    let (kind, text) = b.save();
    assert_eq!(kind, "ok", "{text}");
    let m = mask(d, "a");
    assert_eq!((m.0, m.1), (W, H));
    for x in [6, 20, 45, 56] {
        assert_eq!(px(&m, x, 8), MORTAR, "stroke pixel ({x}, 8)");
    }
    assert_eq!(px(&m, 20, 30), IGNORE, "far from the stroke");
    assert_eq!(px(&m, 20, 14), IGNORE, "beyond the brush radius");

    // A brick polygon closed with Enter; then a stroke undone with Ctrl+Z, redone, undone again.
    b.keys(&[("", "1"), ("", "g")]);
    for (x, y) in [(10, 24), (40, 24), (40, 40), (10, 40)] {
        b.click(x, y);
    }
    b.key(ENTER);
    b.keys(&[("", "b"), ("", "2")]);
    b.stroke(&[(50, 30), (50, 44)]);
    assert_eq!(b.js(&format!("return window.labeller.labels()[{}]", 36 * W + 50)), json!(0));
    b.keys(&[(CTRL, "z")]);
    assert_eq!(b.js(&format!("return window.labeller.labels()[{}]", 36 * W + 50)), json!(128));
    b.keys(&[(CTRL, "y")]);
    assert_eq!(b.js(&format!("return window.labeller.labels()[{}]", 36 * W + 50)), json!(0));
    b.keys(&[(CTRL, "z")]);
    let (kind, text) = b.save();
    assert_eq!(kind, "ok", "{text}");
    let m = mask(d, "a");
    assert_eq!(px(&m, 20, 30), BRICK, "inside the polygon");
    assert_eq!(px(&m, 39, 39), BRICK, "inside the polygon's corner");
    assert_eq!(px(&m, 45, 30), IGNORE, "outside the polygon");
    assert_eq!(px(&m, 50, 36), IGNORE, "the undone stroke");
    assert_eq!(px(&m, 20, 8), MORTAR, "the first stroke is kept");

    // Zoomed in and panned (right-drag), a stroke still lands on the pixels under it.
    let before = b.at(0, 0);
    b.keys(&[("", "+"), ("", "+")]);
    let (x0, y0) = b.at(212, 120);
    b.pointer(vec![
        json!({"type": "pointerMove", "x": x0, "y": y0, "origin": "viewport"}),
        json!({"type": "pointerDown", "button": 2}),
        json!({"type": "pointerMove", "x": x0 - 120, "y": y0 - 80, "origin": "viewport", "duration": 100}),
        json!({"type": "pointerUp", "button": 2}),
    ]);
    let after = b.at(0, 0);
    assert_ne!(before, after, "zoom and pan move the photo");
    let (nx, ny) = b.at(212, 120);
    assert!((nx - (x0 - 120)).abs() <= 2 && (ny - (y0 - 80)).abs() <= 2, "the pan follows the pointer");
    b.stroke(&[(212, 120), (214, 120)]);
    let labels = b.js("return window.labeller.labels()");
    assert_eq!(labels[(120 * W + 213) as usize], json!(0), "stroke after zoom and pan");
    assert_eq!(labels[(110 * W + 213) as usize], json!(128), "only there");
    assert_eq!(labels[(30 * W + 20) as usize], json!(255), "the polygon is untouched");
    b.key("0");

    // The prediction overlay, accepted as the labels: the saved mask is the bundle's mask.
    b.key("o");
    b.key("a");
    wait_for("the prediction to be taken", Duration::from_secs(60), || {
        b.status().1.contains("the prediction is now the labels").then_some(())
    });
    let (kind, text) = b.save();
    assert_eq!(kind, "ok", "{text}");
    let predicted: Vec<u8> = ureq::get(&format!("{url}api/frames/0/prediction"))
        .call()
        .map(|r| {
            let mut v = Vec::new();
            std::io::Read::read_to_end(&mut r.into_reader(), &mut v).unwrap();
            v
        })
        .expect("a prediction");
    let m = mask(d, "a");
    let want: Vec<u8> = predicted.iter().map(|&v| if v == 0 { MORTAR } else { BRICK }).collect();
    assert_eq!(m.2, want, "the accepted prediction is what was saved");
    assert!(want.contains(&MORTAR) && want.contains(&BRICK), "the bundle finds both on the drawn wall");
    b.keys(&[(CTRL, "z")]);
    assert_eq!(
        b.js(&format!("return window.labeller.labels()[{}]", 30 * W + 20)),
        json!(255),
        "undo takes it back"
    );
    let (kind, text) = b.save();
    assert_eq!(kind, "ok", "{text}");

    // Two tabs on one frame: the second save is refused and the first one's labels kept.
    let first_tab = b.cmd("GET", "window", json!({}));
    let second_tab = b.cmd("POST", "window/new", json!({"type": "tab"}))["handle"].clone();
    b.cmd("POST", "window", json!({ "handle": second_tab }));
    b.go(&format!("{url}?frame=0"));
    b.cmd("POST", "window", json!({ "handle": first_tab }));
    b.stroke(&[(4, 46), (60, 46)]);
    let (kind, text) = b.save();
    assert_eq!(kind, "ok", "{text}");
    let saved_by_first = mask(d, "a");
    assert_eq!(px(&saved_by_first, 30, 46), MORTAR);
    b.cmd("POST", "window", json!({ "handle": second_tab }));
    b.keys(&[("", "1")]);
    b.stroke(&[(30, 2), (30, 20)]);
    let (kind, text) = b.save();
    assert_eq!(kind, "error", "{text}");
    assert!(text.contains("another tab") && text.contains("stay in this tab"), "{text}");
    assert_eq!(mask(d, "a"), saved_by_first, "the refused save changed nothing");
    b.cmd("DELETE", "window", json!({}));
    b.cmd("POST", "window", json!({ "handle": first_tab }));

    // Next frame: its mask is the wrong size, which the page says; a save moves it aside.
    b.key("n");
    wait_for("frame b", Duration::from_secs(20), || {
        (b.js("return window.labeller.ready && window.labeller.index") == json!(1)).then_some(())
    });
    let (kind, text) = b.status();
    assert_eq!(kind, "error", "{text}");
    assert!(text.contains("10x10") && text.contains("40x30"), "{text}");
    b.stroke(&[(2, 2), (20, 2)]);
    let (kind, text) = b.save();
    assert_eq!(kind, "ok", "{text}");
    assert!(text.contains("b.mask.png.rejected"), "{text}");
    let m = mask(d, "b");
    assert_eq!((m.0, m.1, px(&m, 10, 2), px(&m, 10, 20)), (40, 30, MORTAR, IGNORE));
    assert_eq!(read_mask_png(&d.join("b.mask.png.rejected")).unwrap().0, 10, "the old file kept aside");

    // Last frame: a folder where its mask goes. The save fails, saying so, and nothing is lost.
    b.key("n");
    wait_for("frame c", Duration::from_secs(20), || {
        (b.js("return window.labeller.ready && window.labeller.index") == json!(2)).then_some(())
    });
    b.stroke(&[(2, 2), (20, 2)]);
    let (kind, text) = b.save();
    assert_eq!(kind, "error", "{text}");
    assert!(text.contains("cannot save") && text.contains("c.mask.png"), "{text}");
    assert!(d.join("c.mask.png").is_dir());
    assert_eq!(b.js("return window.labeller.dirty()"), json!(true), "the labels stay in the tab");
    // Back to frame b: its saved labels and the edits of this tab are still there.
    b.key("p");
    wait_for("frame b again", Duration::from_secs(20), || {
        (b.js("return window.labeller.ready && window.labeller.index") == json!(1)).then_some(())
    });
    assert_eq!(b.js("return window.labeller.labels()[2 * 40 + 10]"), json!(0));

    // A photo deleted while the page runs: opening it says so, and the page goes on.
    std::fs::remove_file(d.join("d.png")).unwrap();
    b.keys(&[("", "n"), ("", "n")]);
    let text = wait_for("the missing photo's message", Duration::from_secs(20), || {
        let (kind, text) = b.status();
        (kind == "error" && text.contains("did not load")).then_some(text)
    });
    assert!(text.starts_with("d: "), "{text}");
    b.key("p");
    wait_for("frame c again", Duration::from_secs(20), || {
        (b.js("return window.labeller.ready && window.labeller.index") == json!(2)).then_some(())
    });
    b.cmd("DELETE", "", json!({}));
}

fn get_bytes(url: &str) -> Vec<u8> {
    let r = ureq::get(url).call().unwrap_or_else(|e| panic!("GET {url}: {e}"));
    let mut v = Vec::new();
    std::io::Read::read_to_end(&mut r.into_reader(), &mut v).unwrap();
    v
}

/// A capture's frame exported for labelling, with the labels proposed from its depth accepted
/// as the starting point and saved.
#[test]
fn a_capture_frame_starts_from_the_depth_proposal() {
    let (Some(chromium), Some(chromedriver)) = (
        tool("BRICKSEG_CHROMIUM", "/usr/bin/chromium"),
        tool("BRICKSEG_CHROMEDRIVER", "/usr/bin/chromedriver"),
    ) else {
        assert!(std::env::var("CI").as_deref() != Ok("true"), "CI must run the browser test");
        eprintln!("skipped: no /usr/bin/chromium and /usr/bin/chromedriver");
        return;
    };
    let dir = tempfile::tempdir().unwrap();
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    let mut server = Command::new(env!("CARGO_BIN_EXE_brickseg"))
        .current_dir(root)
        .args(["label", "--listen", "127.0.0.1:0", "--no-prediction", "--every", "1", "--frames", "2"])
        .args(["--in", "captures/red-clean.bsc", "--out"])
        .arg(dir.path())
        .stdout(Stdio::piped())
        .spawn()
        .expect("brickseg label starts");
    let stdout = server.stdout.take().unwrap();
    let _server = Killed(server);
    let mut lines = BufReader::new(stdout).lines();
    let url = loop {
        let line = lines.next().expect("brickseg label prints its address").unwrap();
        if let Some(u) = line.split_whitespace().find(|w| w.starts_with("http://")) {
            break u.to_string();
        }
    };
    assert!(dir.path().join("frame-000000.png").is_file() && dir.path().join("frame-000001.png").is_file());
    // Requests the page never makes are refused, saying why, and nothing is written.
    let refused = |r: Result<ureq::Response, ureq::Error>| match r {
        Err(ureq::Error::Status(code, resp)) => (code, resp.into_string().unwrap()),
        other => panic!("not refused: {:?}", other.map(|r| r.status())),
    };
    let put = |url: &str| ureq::put(url).set("Content-Type", "application/octet-stream");
    let (code, text) = refused(put(&format!("{url}api/frames/1/label")).send_bytes(&[128u8; 16]));
    assert!(code == 400 && text.contains("X-Label-Base"), "{code} {text}");
    let (code, text) = refused(
        put(&format!("{url}api/frames/1/label")).set("X-Label-Base", "none").send_bytes(&[128u8; 16]),
    );
    assert!(code == 400 && text.contains("16 bytes") && text.contains("848x480"), "{code} {text}");
    let (code, text) = refused(ureq::get(&format!("{url}api/frames/7/photo")).call());
    assert!(code == 404 && text.contains("no frame 7"), "{code} {text}");
    let (code, _) = refused(ureq::get(&format!("{url}api/frames/1/prediction")).call());
    assert_eq!(code, 404, "started with --no-prediction");
    assert!(!dir.path().join("frame-000001.mask.png").exists());
    let proposal = get_bytes(&format!("{url}api/frames/1/proposal"));
    let count = |v: u8| proposal.iter().filter(|&&p| p == v).count();
    assert_eq!(proposal.len(), 848 * 480);
    assert!(count(0) > 1000 && count(255) > 100_000 && count(128) > 1000, "a real proposal");

    let b = Browser::start(&chromium, &chromedriver);
    b.go(&format!("{url}?frame=1"));
    b.key("d");
    b.key("f");
    wait_for("the proposal to be taken", Duration::from_secs(30), || {
        b.status().1.contains("the depth proposal is now the labels").then_some(())
    });
    let (kind, text) = b.save();
    assert_eq!(kind, "ok", "{text}");
    let m = read_mask_png(&dir.path().join("frame-000001.mask.png")).unwrap();
    let want: Vec<u8> = proposal.iter().map(|&v| brickseg::pixel::png_value_to_mask(v).unwrap()).collect();
    assert_eq!(m.2, want);
    b.cmd("DELETE", "", json!({}));
}
