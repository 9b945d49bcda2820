//! [`BulkInQueue`] on libusb's asynchronous API, for the real camera.
//!
//! rusb 0.9 has only synchronous transfers, which leave nothing submitted while the reader
//! handles a frame. This queue keeps `depth` transfers submitted on one endpoint through
//! `rusb::ffi` (libusb1-sys, the libusb that rusb links) and reaps them in order.
//!
//! How it works:
//! - each slot owns its buffer and a completion flag; the flag's address is the transfer's
//!   `user_data`, and the completion callback only stores 1 into it;
//! - `next` waits for the oldest slot with `libusb_handle_events_timeout_completed` on that
//!   flag. Any thread may run the callback (the other stream's reader, or a control transfer
//!   waiting in libusb): libusb wakes the waiters when a callback ran, and the flag is atomic;
//! - a timeout leaves the transfers submitted. Any failed completion cancels every other
//!   transfer, waits for their callbacks, and reports the error; the next call submits all
//!   again;
//! - drop cancels what is submitted and waits for every callback before freeing a transfer or
//!   a buffer. If libusb never calls back (it always does, with `CANCELLED` or `NO_DEVICE`, but
//!   a hung host controller is not ours to trust), the transfers and buffers are leaked rather
//!   than freed under the kernel's feet.
//!
//! Not run on hardware yet: there is no camera on the development machines. `tests/hardware.rs`
//! (feature `hardware`) streams through this queue on a real D435.

use std::collections::VecDeque;
use std::os::raw::{c_int, c_uint, c_void};
use std::ptr::NonNull;
use std::sync::Arc;
use std::sync::atomic::{AtomicI32, Ordering};
use std::time::{Duration, Instant};

use rusb::UsbContext;
use rusb::constants::{
    LIBUSB_ERROR_BUSY, LIBUSB_ERROR_INTERRUPTED, LIBUSB_ERROR_INVALID_PARAM, LIBUSB_ERROR_IO,
    LIBUSB_ERROR_NO_DEVICE, LIBUSB_ERROR_NO_MEM, LIBUSB_ERROR_NOT_FOUND, LIBUSB_ERROR_NOT_SUPPORTED,
    LIBUSB_ERROR_OVERFLOW, LIBUSB_ERROR_PIPE, LIBUSB_ERROR_TIMEOUT, LIBUSB_TRANSFER_CANCELLED,
    LIBUSB_TRANSFER_COMPLETED, LIBUSB_TRANSFER_ERROR, LIBUSB_TRANSFER_NO_DEVICE, LIBUSB_TRANSFER_OVERFLOW,
    LIBUSB_TRANSFER_STALL, LIBUSB_TRANSFER_TIMED_OUT,
};
use rusb::ffi;

use crate::error::{Error, ErrorKind, Result};
use crate::transport::{self, BulkInQueue};

/// How long drop and error recovery wait for cancelled transfers to call back.
const CANCEL_WAIT: Duration = Duration::from_secs(2);

/// Our error kind for a libusb error number (`enum libusb_error`).
pub fn error_kind(code: c_int) -> ErrorKind {
    match code {
        LIBUSB_ERROR_INVALID_PARAM => ErrorKind::InvalidArgument,
        rusb::constants::LIBUSB_ERROR_ACCESS => ErrorKind::Access,
        LIBUSB_ERROR_NO_DEVICE => ErrorKind::Disconnected,
        LIBUSB_ERROR_NOT_FOUND => ErrorKind::NotFound,
        LIBUSB_ERROR_BUSY => ErrorKind::Busy,
        LIBUSB_ERROR_TIMEOUT => ErrorKind::Timeout,
        LIBUSB_ERROR_OVERFLOW => ErrorKind::Overflow,
        LIBUSB_ERROR_PIPE => ErrorKind::Stall,
        LIBUSB_ERROR_NOT_SUPPORTED => ErrorKind::Unsupported,
        LIBUSB_ERROR_IO | LIBUSB_ERROR_INTERRUPTED | LIBUSB_ERROR_NO_MEM => ErrorKind::Io,
        _ => ErrorKind::Io,
    }
}

/// A failed transfer's status (`enum libusb_transfer_status`) as an error, with the libusb
/// error number a synchronous transfer would have returned for it.
pub fn status_error(status: c_int, endpoint: u8) -> Error {
    let (kind, raw, what) = match status {
        LIBUSB_TRANSFER_ERROR => (ErrorKind::Io, LIBUSB_ERROR_IO, "transfer error"),
        LIBUSB_TRANSFER_TIMED_OUT => (ErrorKind::Timeout, LIBUSB_ERROR_TIMEOUT, "timed out"),
        LIBUSB_TRANSFER_CANCELLED => (ErrorKind::Io, LIBUSB_ERROR_INTERRUPTED, "cancelled"),
        LIBUSB_TRANSFER_STALL => (ErrorKind::Stall, LIBUSB_ERROR_PIPE, "endpoint stalled"),
        LIBUSB_TRANSFER_NO_DEVICE => (ErrorKind::Disconnected, LIBUSB_ERROR_NO_DEVICE, "device gone"),
        LIBUSB_TRANSFER_OVERFLOW => {
            (ErrorKind::Overflow, LIBUSB_ERROR_OVERFLOW, "device sent more than asked")
        }
        _ => (ErrorKind::Io, LIBUSB_ERROR_IO, "unknown transfer status"),
    };
    Error::new(kind, format!("bulk IN {endpoint:#04x} (queued): {what} (status {status})"))
        .with_raw(raw.into())
}

fn call_error(code: c_int, what: &str) -> Error {
    Error::new(error_kind(code), format!("{what}: libusb error {code}")).with_raw(code.into())
}

/// A failed `libusb_submit_transfer`, with what to do about the one a robot will meet.
pub fn submit_error(code: c_int, endpoint: u8) -> Error {
    let mut what = format!("submit bulk IN {endpoint:#04x}");
    if code == LIBUSB_ERROR_NO_MEM {
        // usbfs caps what all transfers together may pin (16 MB by default).
        what.push_str(
            " (out of usbfs memory: lower [camera] usb_transfers or raise usbcore.usbfs_memory_mb)",
        );
    }
    call_error(code, &what)
}

extern "system" fn on_complete(transfer: *mut ffi::libusb_transfer) {
    // SAFETY: `user_data` is the address of the slot's `AtomicI32`, which outlives every
    // submission of this transfer (slots are freed only after their callback ran).
    unsafe {
        let done = (*transfer).user_data as *const AtomicI32;
        (*done).store(1, Ordering::Release);
    }
}

struct Slot {
    transfer: NonNull<ffi::libusb_transfer>,
    buffer: Box<[u8]>,
    /// 0 while submitted, 1 once the callback ran. Boxed: its address is the transfer's
    /// `user_data` and must not move.
    done: Box<AtomicI32>,
    submitted: bool,
}

/// See the module docs.
pub struct LibusbQueue {
    handle: Arc<rusb::DeviceHandle<rusb::Context>>,
    endpoint: u8,
    slots: Vec<Slot>,
    /// Submitted slots, oldest first.
    order: VecDeque<usize>,
    /// The slot whose bytes the last `next` returned.
    lent: Option<usize>,
    /// Slots whose memory libusb may still write to (never freed).
    leaked: bool,
}

// SAFETY: the raw transfers are only touched by the thread that owns the queue (`next`, drop)
// and by libusb's callback, which writes only the atomic flag.
unsafe impl Send for LibusbQueue {}

impl LibusbQueue {
    /// Allocate `depth` transfers of `size` bytes on `endpoint` and submit them all.
    pub fn open(
        handle: Arc<rusb::DeviceHandle<rusb::Context>>,
        endpoint: u8,
        size: usize,
        depth: usize,
    ) -> Result<Self> {
        transport::check_queue(endpoint, size, depth)?;
        let length = c_int::try_from(size)
            .map_err(|_| Error::new(ErrorKind::InvalidArgument, format!("bulk transfer of {size} bytes")))?;
        let mut q = LibusbQueue {
            handle,
            endpoint,
            slots: Vec::new(),
            order: VecDeque::new(),
            lent: None,
            leaked: false,
        };
        for _ in 0..depth {
            // SAFETY: plain allocation; a null return is checked.
            let raw = unsafe { ffi::libusb_alloc_transfer(0) };
            let transfer = NonNull::new(raw)
                .ok_or_else(|| Error::new(ErrorKind::Io, "libusb_alloc_transfer failed (out of memory)"))?;
            let mut slot = Slot {
                transfer,
                buffer: vec![0u8; size].into_boxed_slice(),
                done: Box::new(AtomicI32::new(1)),
                submitted: false,
            };
            // SAFETY: the transfer was just allocated; the buffer and flag live in the slot,
            // which the queue keeps until the transfer is freed.
            unsafe {
                ffi::libusb_fill_bulk_transfer(
                    transfer.as_ptr(),
                    q.handle.as_raw(),
                    endpoint,
                    slot.buffer.as_mut_ptr(),
                    length,
                    on_complete,
                    slot.done.as_ptr() as *mut c_void,
                    // No libusb timeout: a transfer waits for its frame; `next` has its own.
                    0 as c_uint,
                );
            }
            q.slots.push(slot);
        }
        for i in 0..depth {
            q.submit(i)?;
        }
        Ok(q)
    }

    fn submit(&mut self, i: usize) -> Result<()> {
        let slot = &mut self.slots[i];
        slot.done.store(0, Ordering::Release);
        // SAFETY: the transfer is filled and not submitted (its callback ran, or it is new).
        let rc = unsafe { ffi::libusb_submit_transfer(slot.transfer.as_ptr()) };
        if rc != 0 {
            slot.done.store(1, Ordering::Release);
            return Err(submit_error(rc, self.endpoint));
        }
        slot.submitted = true;
        self.order.push_back(i);
        Ok(())
    }

    /// Handle libusb events until `flag` is set or `deadline` passes; true when set.
    fn wait(&self, flag: &AtomicI32, deadline: Instant) -> Result<bool> {
        let ctx = self.handle.context().as_raw();
        while flag.load(Ordering::Acquire) == 0 {
            let left = deadline.saturating_duration_since(Instant::now());
            if left.is_zero() {
                return Ok(false);
            }
            let tv = libc::timeval {
                tv_sec: left.as_secs() as libc::time_t,
                tv_usec: left.subsec_micros() as libc::suseconds_t,
            };
            // SAFETY: the context outlives the handle we hold; `flag` is a live c_int-sized
            // atomic that libusb only reads.
            let rc = unsafe { ffi::libusb_handle_events_timeout_completed(ctx, &tv, flag.as_ptr()) };
            if rc != 0 && rc != LIBUSB_ERROR_INTERRUPTED && rc != LIBUSB_ERROR_TIMEOUT {
                return Err(call_error(rc, "libusb_handle_events"));
            }
        }
        Ok(true)
    }

    /// Cancel every submitted transfer and wait for their callbacks.
    fn cancel_all(&mut self) {
        for &i in &self.order {
            // SAFETY: submitted transfer; cancelling one that already completed answers
            // NOT_FOUND, which is fine.
            unsafe {
                ffi::libusb_cancel_transfer(self.slots[i].transfer.as_ptr());
            }
        }
        let deadline = Instant::now() + CANCEL_WAIT;
        let order: Vec<usize> = self.order.drain(..).collect();
        for i in order {
            match self.wait(&self.slots[i].done, deadline) {
                Ok(true) => self.slots[i].submitted = false,
                _ => {
                    tracing::error!(
                        endpoint = self.endpoint,
                        "a cancelled bulk transfer did not call back: its memory is leaked"
                    );
                    self.leaked = true;
                }
            }
        }
    }
}

impl BulkInQueue for LibusbQueue {
    fn next(&mut self, timeout: Duration) -> Result<&[u8]> {
        if self.leaked {
            return Err(Error::new(
                ErrorKind::Io,
                format!("bulk IN {:#04x}: queue unusable after a lost cancel", self.endpoint),
            ));
        }
        if let Some(i) = self.lent.take()
            && let Err(e) = self.submit(i)
        {
            // Not left out of the rotation: everything is cancelled and submitted afresh at
            // the next call.
            self.cancel_all();
            return Err(e);
        }
        if self.order.is_empty() {
            // Everything was cancelled by an error: start again.
            for i in 0..self.slots.len() {
                if let Err(e) = self.submit(i) {
                    self.cancel_all();
                    return Err(e);
                }
            }
        }
        let i = *self.order.front().expect("submitted transfers");
        let deadline = Instant::now() + timeout;
        let done = match self.wait(&self.slots[i].done, deadline) {
            Ok(done) => done,
            Err(e) => {
                self.cancel_all();
                return Err(e);
            }
        };
        if !done {
            return Err(Error::new(ErrorKind::Timeout, format!("bulk IN {:#04x} (queued)", self.endpoint))
                .with_raw(LIBUSB_ERROR_TIMEOUT.into()));
        }
        self.order.pop_front();
        self.slots[i].submitted = false;
        // SAFETY: the callback ran, so libusb is done with the transfer until we resubmit it.
        let (status, actual) = unsafe {
            let t = self.slots[i].transfer.as_ptr();
            ((*t).status, (*t).actual_length)
        };
        if status != LIBUSB_TRANSFER_COMPLETED {
            self.cancel_all();
            return Err(status_error(status, self.endpoint));
        }
        self.lent = Some(i);
        let n = usize::try_from(actual).unwrap_or(0).min(self.slots[i].buffer.len());
        Ok(&self.slots[i].buffer[..n])
    }

    fn in_flight(&self) -> usize {
        self.order.len()
    }

    fn depth(&self) -> usize {
        self.slots.len()
    }
}

impl Drop for LibusbQueue {
    fn drop(&mut self) {
        self.cancel_all();
        if self.leaked {
            for slot in std::mem::take(&mut self.slots) {
                std::mem::forget(slot.buffer);
                std::mem::forget(slot.done);
            }
            return;
        }
        for slot in &self.slots {
            // SAFETY: no slot is submitted any more (every callback ran).
            unsafe { ffi::libusb_free_transfer(slot.transfer.as_ptr()) };
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn failed_completions_map_to_the_kinds_the_reader_acts_on() {
        let kind = |status| status_error(status, 0x82).kind();
        assert_eq!(kind(LIBUSB_TRANSFER_STALL), ErrorKind::Stall, "the reader clears the halt");
        assert_eq!(kind(LIBUSB_TRANSFER_NO_DEVICE), ErrorKind::Disconnected, "the supervisor reconnects");
        assert_eq!(kind(LIBUSB_TRANSFER_OVERFLOW), ErrorKind::Overflow);
        assert_eq!(kind(LIBUSB_TRANSFER_TIMED_OUT), ErrorKind::Timeout);
        assert_eq!(kind(LIBUSB_TRANSFER_ERROR), ErrorKind::Io);
        assert_eq!(kind(77), ErrorKind::Io);
        let e = status_error(LIBUSB_TRANSFER_STALL, 0x82);
        assert_eq!(e.raw(), Some(i64::from(LIBUSB_ERROR_PIPE)), "the code a synchronous read returns");
        assert!(e.to_string().contains("0x82") && e.to_string().contains("stalled"), "{e}");
    }

    #[test]
    fn a_submit_out_of_usbfs_memory_says_what_to_change() {
        let e = submit_error(LIBUSB_ERROR_NO_MEM, 0x82);
        assert_eq!((e.kind(), e.raw()), (ErrorKind::Io, Some(-11)));
        assert!(e.to_string().contains("usb_transfers") && e.to_string().contains("usbfs_memory_mb"), "{e}");
        let e = submit_error(LIBUSB_ERROR_NO_DEVICE, 0x84);
        assert_eq!(e.kind(), ErrorKind::Disconnected);
        assert!(e.to_string().contains("0x84") && !e.to_string().contains("usbfs"), "{e}");
    }

    #[test]
    fn libusb_error_numbers_map_like_rusb_errors() {
        assert_eq!(error_kind(LIBUSB_ERROR_NO_DEVICE), ErrorKind::Disconnected);
        assert_eq!(error_kind(LIBUSB_ERROR_PIPE), ErrorKind::Stall);
        assert_eq!(error_kind(LIBUSB_ERROR_BUSY), ErrorKind::Busy);
        assert_eq!(error_kind(LIBUSB_ERROR_TIMEOUT), ErrorKind::Timeout);
        assert_eq!(error_kind(-99), ErrorKind::Io);
        let e = crate::transport::rusb::map_error(rusb::Error::NoDevice, "submit");
        assert_eq!((e.kind(), e.raw()), (ErrorKind::Disconnected, Some(-4)));
        let e = crate::transport::rusb::map_error(rusb::Error::BadDescriptor, "open");
        assert_eq!(e.kind(), ErrorKind::Protocol);
    }
}
