//! A [`Transport`] wrapper that writes every transfer to a log: the setup packet or endpoint,
//! the data in hex, the result. This is what `--usb-trace FILE` writes, and what you want when
//! debugging on the robot: a failing configure sequence can be read byte by byte next to
//! `../shared/d435-protocol.md`.
//!
//! One line per operation, for example
//! `12.345678 control OUT bmRequestType 0x21 bRequest 0x01 wValue 0x0100 wIndex 0x0300 len 1024 -> ok 1024: 14 00 ab cd ...`.
//! Bulk IN payloads are cut after [`MAX_HEX`] bytes (a depth frame is 814 KB).

use std::io::Write;
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

use crate::error::Result;
use crate::transport::{BulkInQueue, Setup, Speed, Transport};

/// Bytes of data printed per transfer.
pub const MAX_HEX: usize = 64;

/// Logs every call to the inner transport.
pub struct TraceTransport<T> {
    inner: T,
    log: TraceLog,
}

/// The trace file and the clock its lines count from, shared with the bulk queues.
#[derive(Clone)]
struct TraceLog {
    out: Arc<Mutex<Box<dyn Write + Send>>>,
    start: Instant,
}

fn hex(data: &[u8]) -> String {
    let mut s: String = data.iter().take(MAX_HEX).map(|b| format!("{b:02x} ")).collect();
    if data.len() > MAX_HEX {
        s.push_str(&format!("... ({} bytes)", data.len()));
    }
    s.trim_end().to_string()
}

impl<T: Transport> TraceTransport<T> {
    /// Wrap `inner`, writing to `out`.
    pub fn new(inner: T, out: Box<dyn Write + Send>) -> Self {
        TraceTransport { inner, log: TraceLog { out: Arc::new(Mutex::new(out)), start: Instant::now() } }
    }

    fn line<R>(&self, what: String, result: &Result<R>, data: Option<&[u8]>) {
        self.log.line(what, result, data)
    }
}

impl TraceLog {
    fn line<R>(&self, what: String, result: &Result<R>, data: Option<&[u8]>) {
        let t = self.start.elapsed().as_secs_f64();
        let outcome = match (result, data) {
            (Ok(_), Some(d)) => format!("ok {}: {}", d.len(), hex(d)),
            (Ok(_), None) => "ok".to_string(),
            (Err(e), _) => format!("error: {e}"),
        };
        let mut out = self.out.lock().unwrap_or_else(|p| p.into_inner());
        // A failing trace write must not break the camera; it is reported once per line. Each
        // line is flushed: the trace matters most when a command fails and the process exits
        // at once, and a buffered writer would lose the lines that say why.
        if writeln!(out, "{t:.6} {what} -> {outcome}").and_then(|()| out.flush()).is_err() {
            tracing::warn!("USB trace write failed");
        }
    }
}

/// Logs every completion of the inner queue.
struct TraceQueue {
    inner: Box<dyn BulkInQueue>,
    endpoint: u8,
    log: TraceLog,
}

impl BulkInQueue for TraceQueue {
    fn next(&mut self, timeout: Duration) -> Result<&[u8]> {
        let what = format!("bulk IN {:#04x} queued ({} in flight)", self.endpoint, self.inner.in_flight());
        let r = self.inner.next(timeout);
        let data = r.as_ref().ok().map(|d| &d[..]);
        self.log.line(what, &r, data);
        r
    }

    fn in_flight(&self) -> usize {
        self.inner.in_flight()
    }

    fn depth(&self) -> usize {
        self.inner.depth()
    }
}

impl<T: Transport> Transport for TraceTransport<T> {
    fn device_descriptor(&self) -> Result<Vec<u8>> {
        let r = self.inner.device_descriptor();
        self.line("GET_DESCRIPTOR device".into(), &r, r.as_ref().ok().map(|v| v.as_slice()));
        r
    }

    fn config_descriptor(&self) -> Result<Vec<u8>> {
        let r = self.inner.config_descriptor();
        self.line("GET_DESCRIPTOR configuration".into(), &r, r.as_ref().ok().map(|v| v.as_slice()));
        r
    }

    fn read_string(&self, index: u8) -> Result<String> {
        let r = self.inner.read_string(index);
        self.line(format!("GET_DESCRIPTOR string {index}"), &r, r.as_ref().ok().map(|s| s.as_bytes()));
        r
    }

    fn speed(&self) -> Speed {
        self.inner.speed()
    }

    fn control_in(&self, setup: Setup, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        let r = self.inner.control_in(setup, buf, timeout);
        let n = *r.as_ref().unwrap_or(&0);
        self.line(format!("control IN {setup} len {}", buf.len()), &r, Some(&buf[..n.min(buf.len())]));
        r
    }

    fn control_out(&self, setup: Setup, data: &[u8], timeout: Duration) -> Result<usize> {
        let r = self.inner.control_out(setup, data, timeout);
        self.line(format!("control OUT {setup} len {}", data.len()), &r, Some(data));
        r
    }

    fn bulk_in(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        let r = self.inner.bulk_in(endpoint, buf, timeout);
        let n = *r.as_ref().unwrap_or(&0);
        self.line(format!("bulk IN {endpoint:#04x} len {}", buf.len()), &r, Some(&buf[..n.min(buf.len())]));
        r
    }

    fn interrupt_in(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        let r = self.inner.interrupt_in(endpoint, buf, timeout);
        // A status endpoint mostly times out: those are not worth a line each.
        if !matches!(&r, Err(e) if e.kind() == crate::ErrorKind::Timeout) {
            let n = *r.as_ref().unwrap_or(&0);
            self.line(
                format!("interrupt IN {endpoint:#04x} len {}", buf.len()),
                &r,
                Some(&buf[..n.min(buf.len())]),
            );
        }
        r
    }

    fn bulk_in_queue(&self, endpoint: u8, size: usize, depth: usize) -> Result<Box<dyn BulkInQueue>> {
        let r = self.inner.bulk_in_queue(endpoint, size, depth);
        self.line(format!("bulk IN {endpoint:#04x} queue of {depth} x {size} bytes"), &r, None);
        let inner = r?;
        Ok(Box::new(TraceQueue { inner, endpoint, log: self.log.clone() }))
    }

    fn bulk_out(&self, endpoint: u8, data: &[u8], timeout: Duration) -> Result<usize> {
        let r = self.inner.bulk_out(endpoint, data, timeout);
        self.line(format!("bulk OUT {endpoint:#04x}"), &r, Some(data));
        r
    }

    fn claim_interface(&self, interface: u8) -> Result<()> {
        let r = self.inner.claim_interface(interface);
        self.line(format!("claim interface {interface}"), &r, None);
        r
    }

    fn release_interface(&self, interface: u8) -> Result<()> {
        let r = self.inner.release_interface(interface);
        self.line(format!("release interface {interface}"), &r, None);
        r
    }

    fn detach_kernel_driver(&self, interface: u8) -> Result<bool> {
        let r = self.inner.detach_kernel_driver(interface);
        let what = match r {
            Ok(false) => format!("detach kernel driver {interface} (none attached)"),
            _ => format!("detach kernel driver {interface}"),
        };
        self.line(what, &r, None);
        r
    }

    fn attach_kernel_driver(&self, interface: u8) -> Result<()> {
        let r = self.inner.attach_kernel_driver(interface);
        self.line(format!("attach kernel driver {interface}"), &r, None);
        r
    }

    fn clear_halt(&self, endpoint: u8) -> Result<()> {
        let r = self.inner.clear_halt(endpoint);
        self.line(format!("clear halt {endpoint:#04x}"), &r, None);
        r
    }

    fn reset(&self) -> Result<()> {
        let r = self.inner.reset();
        self.line("reset".into(), &r, None);
        r
    }
}

impl Transport for Box<dyn Transport> {
    fn device_descriptor(&self) -> Result<Vec<u8>> {
        (**self).device_descriptor()
    }
    fn config_descriptor(&self) -> Result<Vec<u8>> {
        (**self).config_descriptor()
    }
    fn read_string(&self, index: u8) -> Result<String> {
        (**self).read_string(index)
    }
    fn speed(&self) -> Speed {
        (**self).speed()
    }
    fn control_in(&self, setup: Setup, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        (**self).control_in(setup, buf, timeout)
    }
    fn control_out(&self, setup: Setup, data: &[u8], timeout: Duration) -> Result<usize> {
        (**self).control_out(setup, data, timeout)
    }
    fn bulk_in(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        (**self).bulk_in(endpoint, buf, timeout)
    }
    fn interrupt_in(&self, endpoint: u8, buf: &mut [u8], timeout: Duration) -> Result<usize> {
        (**self).interrupt_in(endpoint, buf, timeout)
    }
    fn bulk_in_queue(&self, endpoint: u8, size: usize, depth: usize) -> Result<Box<dyn BulkInQueue>> {
        (**self).bulk_in_queue(endpoint, size, depth)
    }
    fn bulk_out(&self, endpoint: u8, data: &[u8], timeout: Duration) -> Result<usize> {
        (**self).bulk_out(endpoint, data, timeout)
    }
    fn claim_interface(&self, interface: u8) -> Result<()> {
        (**self).claim_interface(interface)
    }
    fn release_interface(&self, interface: u8) -> Result<()> {
        (**self).release_interface(interface)
    }
    fn detach_kernel_driver(&self, interface: u8) -> Result<bool> {
        (**self).detach_kernel_driver(interface)
    }
    fn attach_kernel_driver(&self, interface: u8) -> Result<()> {
        (**self).attach_kernel_driver(interface)
    }
    fn clear_halt(&self, endpoint: u8) -> Result<()> {
        (**self).clear_halt(endpoint)
    }
    fn reset(&self) -> Result<()> {
        (**self).reset()
    }
}
