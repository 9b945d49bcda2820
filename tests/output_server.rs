//! The result server with real sockets on loopback: several clients, a stuck client that must
//! not stall anyone, a client that sends garbage, and the Unix-socket endpoint.

mod common;

use std::net::TcpStream;
use std::sync::atomic::Ordering;
use std::time::{Duration, Instant};

use brickseg::frame::Intrinsics;
use brickseg::output::client::{ClientError, ResultClient};
use brickseg::output::protocol::*;
use brickseg::output::server::{Endpoint, Server, ServerConfig};

const W: u32 = 64;
const H: u32 = 48;

fn header(sequence: u64) -> ResultHeader {
    ResultHeader {
        sequence,
        device_timestamp_us: sequence * 33_333,
        host_timestamp_us: 0,
        latency_us: 9_000,
        flags: 0,
        dropped: 0,
        failed_models: 0,
        intrinsics: Intrinsics::pinhole(W, H, 45.0, 45.0, 32.0, 24.0),
        depth_units_um: 100.0,
        wall_distance_mm: 180.0,
    }
}

fn mask(sequence: u64) -> Vec<u8> {
    (0..W * H).map(|p| u8::from((p as u64 + sequence) % 9 > 1)).collect()
}

/// Waits (bounded) until `cond` holds; the bound only keeps a broken build from hanging.
fn wait_for(what: &str, mut cond: impl FnMut() -> bool) {
    let start = Instant::now();
    while !cond() {
        assert!(start.elapsed() < Duration::from_secs(10), "timed out waiting for {what}");
        std::thread::sleep(Duration::from_millis(5));
    }
}

fn expect_result(client: &mut ResultClient) -> ResultMessage {
    match client.next_message().unwrap() {
        Message::Result(r) => *r,
        other => panic!("expected a result, got {other:?}"),
    }
}

#[test]
fn two_clients_get_every_frame_and_options_are_per_client() {
    let server = Server::start(&ServerConfig::loopback(0), W, H).unwrap();
    let mut plain = ResultClient::connect(server.endpoint(), 0).unwrap();
    let mut rich = ResultClient::connect(server.endpoint(), SUB_CONFIDENCE).unwrap();
    for c in [&mut plain, &mut rich] {
        assert_eq!(c.next_message().unwrap(), Message::Hello { width: W, height: H });
    }
    wait_for("two clients", || server.stats().accepted.load(Ordering::SeqCst) == 2);
    // The subscribe message travels on its own; give the server a moment to read it.
    std::thread::sleep(Duration::from_millis(50));
    let mut publisher = server.publisher();
    let confidence = vec![200u8; (W * H) as usize];
    // In lockstep: each result is read by both clients before the next is published. Publishing
    // never blocks and drops what the fan-out thread has no room for (a_stuck_client_loses_frames_alone
    // covers that); paced by a clock instead, a loaded machine let the fan-out thread fall behind.
    for seq in 0..20 {
        assert!(publisher.publish(&header(seq), &mask(seq), &confidence), "frame {seq}");
        let a = expect_result(&mut plain);
        let b = expect_result(&mut rich);
        assert_eq!((a.header.sequence, b.header.sequence), (seq, seq));
        assert_eq!(a.mask, mask(seq));
        assert_eq!(b.mask, mask(seq));
        assert_eq!(a.confidence, None);
        assert_eq!(b.confidence.as_deref(), Some(&confidence[..]));
    }
    server.shutdown();
    assert!(matches!(plain.next_message(), Err(ClientError::Closed | ClientError::Io(_))));
}

#[test]
fn a_stuck_client_loses_frames_alone() {
    let mut config = ServerConfig::loopback(0);
    config.write_timeout = Duration::from_millis(300);
    let server = Server::start(&config, W, H).unwrap();
    let Endpoint::Tcp(addr) = server.endpoint().clone() else { unreachable!() };
    // Connects, never reads: its socket buffers fill, then its queue.
    let stuck = TcpStream::connect(addr).unwrap();
    let mut live = ResultClient::connect(server.endpoint(), 0).unwrap();
    assert!(matches!(live.next_message().unwrap(), Message::Hello { .. }));
    wait_for("two clients", || server.stats().accepted.load(Ordering::SeqCst) == 2);
    let mut publisher = server.publisher();
    // Full-size, incompressible masks (51 KB a message bit-packed), so the stuck socket's
    // kernel buffers (a few MB on loopback) fill within the run.
    let frames = 400u64;
    let (fw, fh) = (848u32, 480u32);
    let mut state = 12345u32;
    let noisy: Vec<u8> = (0..fw * fh)
        .map(|_| {
            state = state.wrapping_mul(1_103_515_245).wrapping_add(12345);
            (state >> 16) as u8 & 1
        })
        .collect();
    let big = |seq| ResultHeader {
        intrinsics: Intrinsics::pinhole(fw, fh, 600.0, 600.0, 424.0, 240.0),
        ..header(seq)
    };
    let (seen_tx, seen_rx) = crossbeam_channel::unbounded();
    let reader = std::thread::spawn(move || {
        while let Ok(msg) = live.next_message() {
            if let Message::Result(r) = msg {
                let _ = seen_tx.send(r.header.sequence);
            }
        }
    });
    for seq in 0..frames {
        publisher.publish(&big(seq), &noisy, &[]);
        std::thread::sleep(Duration::from_micros(500));
    }
    // The live client keeps receiving: it gets the frame published after the burst (repeated
    // until it arrives, since any single frame may be dropped on a starved machine).
    let mut received = Vec::new();
    wait_for("the live client to get the final frame", || {
        publisher.publish(&big(frames), &noisy, &[]);
        std::thread::sleep(Duration::from_millis(10));
        received.extend(seen_rx.try_iter());
        received.contains(&frames)
    });
    assert!(received.len() as u64 > frames / 10, "the live client got only {} frames", received.len());
    // The stuck client was dropped frames (or disconnected by the write timeout), never the
    // live one, and publishing never blocked on it.
    wait_for("drops or a disconnect for the stuck client", || {
        server.stats().client_drops.load(Ordering::Relaxed) > 0
            || server.stats().disconnected.load(Ordering::Relaxed) > 0
    });
    drop(stuck);
    server.shutdown();
    reader.join().unwrap();
}

#[test]
fn a_client_sending_garbage_is_disconnected() {
    let server = Server::start(&ServerConfig::loopback(0), W, H).unwrap();
    let mut bad = ResultClient::connect(server.endpoint(), 0).unwrap();
    assert!(matches!(bad.next_message().unwrap(), Message::Hello { .. }));
    bad.send_raw(b"GET / HTTP/1.1\r\nHost: robot\r\n\r\n").unwrap();
    wait_for("the protocol error", || server.stats().protocol_errors.load(Ordering::Relaxed) == 1);
    assert!(matches!(bad.next_message(), Err(ClientError::Closed | ClientError::Io(_))));
    // The server goes on serving others.
    let mut good = ResultClient::connect(server.endpoint(), 0).unwrap();
    assert!(matches!(good.next_message().unwrap(), Message::Hello { .. }));
}

#[test]
fn unix_socket_endpoint() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("brickseg.sock");
    let mut config = ServerConfig::loopback(0);
    config.endpoint = Endpoint::Unix(path.clone());
    let server = Server::start(&config, W, H).unwrap();
    let mut client = ResultClient::connect(&Endpoint::Unix(path.clone()), 0).unwrap();
    assert!(matches!(client.next_message().unwrap(), Message::Hello { .. }));
    wait_for("the client", || server.stats().accepted.load(Ordering::SeqCst) == 1);
    let mut publisher = server.publisher();
    assert!(publisher.publish(&header(7), &mask(7), &[]));
    let r = expect_result(&mut client);
    assert_eq!(r.header.sequence, 7);
    let raw = client.last_raw().to_vec();
    assert_eq!(decode_message(&raw, SERVER_MAGIC, MAX_SERVER_BODY).unwrap(), Message::Result(Box::new(r)));
    server.shutdown();
    assert!(!path.exists(), "the socket file is removed at shutdown");
}

#[test]
fn a_second_server_refuses_a_live_socket_and_each_unlinks_only_its_own() {
    let dir = tempfile::tempdir().unwrap();
    let path = dir.path().join("brickseg.sock");
    let mut config = ServerConfig::loopback(0);
    config.endpoint = Endpoint::Unix(path.clone());
    let first = Server::start(&config, W, H).unwrap();
    // The path answers a connect: a second server must not take it over.
    let err = Server::start(&config, W, H).err().expect("a second server on a live socket");
    assert_eq!(err.kind(), std::io::ErrorKind::AddrInUse, "{err}");
    assert!(
        err.to_string().contains("brickseg.sock") && err.to_string().contains("another running"),
        "{err}"
    );
    let mut client = ResultClient::connect(&Endpoint::Unix(path.clone()), 0).unwrap();
    assert!(matches!(client.next_message().unwrap(), Message::Hello { .. }), "the first still serves");
    drop(client);
    // Someone removes the first server's socket file and a second server binds the path: when
    // the first stops, the second's socket stays.
    std::fs::remove_file(&path).unwrap();
    let second = Server::start(&config, W, H).unwrap();
    first.shutdown();
    assert!(path.exists(), "the first server unlinked a socket that was not its own");
    let mut client = ResultClient::connect(&Endpoint::Unix(path.clone()), 0).unwrap();
    assert!(matches!(client.next_message().unwrap(), Message::Hello { .. }), "the second serves");
    drop(client);
    second.shutdown();
    assert!(!path.exists(), "its own socket is removed at shutdown");
    // A stale socket file (its server gone without removing it) is taken over.
    drop(std::os::unix::net::UnixListener::bind(&path).unwrap());
    assert!(path.exists());
    let third = Server::start(&config, W, H).unwrap();
    let mut client = ResultClient::connect(&Endpoint::Unix(path.clone()), 0).unwrap();
    assert!(matches!(client.next_message().unwrap(), Message::Hello { .. }));
    drop(client);
    third.shutdown();
}

/// Clients beyond `max_clients` are refused, counted, and logged once, not once each: a
/// controller reconnecting in a loop must not fill the journal (issue 16 item 9).
#[test]
fn refused_clients_are_counted_and_logged_once() {
    let log = common::capture_logs();
    let config = ServerConfig { max_clients: 1, ..ServerConfig::loopback(0) };
    let server = Server::start(&config, W, H).unwrap();
    let mut first = ResultClient::connect(server.endpoint(), 0).unwrap();
    assert_eq!(first.next_message().unwrap(), Message::Hello { width: W, height: H });
    wait_for("the first client", || server.stats().clients.load(Ordering::SeqCst) == 1);
    let Endpoint::Tcp(addr) = server.endpoint().clone() else { panic!("loopback is TCP") };
    for _ in 0..30 {
        let mut c = TcpStream::connect(addr).unwrap();
        // Refused: the server closes the connection without a hello.
        let mut buf = [0u8; 16];
        c.set_read_timeout(Some(Duration::from_secs(10))).unwrap();
        assert_eq!(std::io::Read::read(&mut c, &mut buf).unwrap_or(0), 0);
    }
    wait_for("30 refusals", || server.stats().refused.load(Ordering::SeqCst) == 30);
    let text = log.text();
    assert_eq!(text.lines().filter(|l| l.contains("refusing a client")).count(), 1, "{text}");
    // The one connected still gets its results.
    assert!(server.publisher().publish(&header(1), &mask(1), &[0; (W * H) as usize]));
    assert_eq!(expect_result(&mut first).header.sequence, 1);
    server.shutdown();
}
