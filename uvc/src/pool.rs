//! A fixed pool of frame buffers, so a streaming reader allocates nothing per frame at steady
//! state: the reader copies each validated frame into a buffer taken from its pool and hands it
//! on; the buffer goes back to the pool when the consumer drops the frame.
//!
//! Sized like librealsense's per-stream frame heap (10 buffers, `small_heap<backend_frame,10>`,
//! `../shared/d435-protocol.md` section 1.5). When the consumer holds every buffer, the next frame
//! is dropped (and reported) instead of growing memory: for a real-time robot, a stale frame is
//! worth less than bounded latency.

use std::fmt;
use std::ops::Deref;
use std::sync::atomic::{AtomicU64, Ordering};
use std::sync::{Arc, Mutex};

/// Buffers per stream (librealsense: 10).
pub const DEFAULT_BUFFERS: usize = 10;

/// A pool of equal-sized byte buffers.
pub struct FramePool {
    free: Mutex<Vec<Vec<u8>>>,
    buffers: usize,
    size: usize,
    exhausted: AtomicU64,
}

impl FramePool {
    /// `buffers` buffers of `size` bytes, allocated now.
    pub fn new(buffers: usize, size: usize) -> Arc<FramePool> {
        Arc::new(FramePool {
            free: Mutex::new((0..buffers).map(|_| vec![0u8; size]).collect()),
            buffers,
            size,
            exhausted: AtomicU64::new(0),
        })
    }

    /// Copy `data` (at most the buffer size) into a free buffer; `None` when every buffer is in
    /// use or `data` is too long.
    pub fn fill(self: &Arc<Self>, data: &[u8]) -> Option<FrameBuf> {
        if data.len() > self.size {
            return None;
        }
        let Some(mut buf) = self.free.lock().unwrap_or_else(|p| p.into_inner()).pop() else {
            self.exhausted.fetch_add(1, Ordering::Relaxed);
            return None;
        };
        buf.clear();
        buf.extend_from_slice(data);
        Some(FrameBuf { buf, pool: Some(self.clone()) })
    }

    /// Buffers free now.
    pub fn free(&self) -> usize {
        self.free.lock().unwrap_or_else(|p| p.into_inner()).len()
    }

    /// Buffers handed out and not yet returned.
    pub fn in_use(&self) -> usize {
        self.buffers - self.free()
    }

    /// Times a frame found no free buffer.
    pub fn exhausted(&self) -> u64 {
        self.exhausted.load(Ordering::Relaxed)
    }
}

/// A frame's bytes, on loan from a [`FramePool`] (or owned, for frames built elsewhere).
pub struct FrameBuf {
    buf: Vec<u8>,
    pool: Option<Arc<FramePool>>,
}

impl FrameBuf {
    /// A buffer that belongs to no pool (tests, replays).
    pub fn owned(data: Vec<u8>) -> FrameBuf {
        FrameBuf { buf: data, pool: None }
    }
}

impl Deref for FrameBuf {
    type Target = [u8];
    fn deref(&self) -> &[u8] {
        &self.buf
    }
}

impl Drop for FrameBuf {
    fn drop(&mut self) {
        if let Some(pool) = self.pool.take() {
            let buf = std::mem::take(&mut self.buf);
            pool.free.lock().unwrap_or_else(|p| p.into_inner()).push(buf);
        }
    }
}

impl Clone for FrameBuf {
    /// A clone is an owned copy: it never takes a second buffer from the pool.
    fn clone(&self) -> Self {
        FrameBuf::owned(self.buf.clone())
    }
}

impl PartialEq for FrameBuf {
    fn eq(&self, other: &Self) -> bool {
        self.buf == other.buf
    }
}

impl fmt::Debug for FrameBuf {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "FrameBuf({} bytes{})", self.buf.len(), if self.pool.is_some() { ", pooled" } else { "" })
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn buffers_return_to_the_pool_and_are_reused() {
        let pool = FramePool::new(2, 8);
        let a = pool.fill(&[1, 2, 3]).unwrap();
        let b = pool.fill(&[4; 8]).unwrap();
        assert_eq!((pool.free(), pool.in_use()), (0, 2));
        assert!(pool.fill(&[5]).is_none(), "exhausted");
        assert_eq!(pool.exhausted(), 1);
        assert_eq!(&*a, &[1, 2, 3]);
        let ptr = b.as_ptr();
        drop(b);
        assert_eq!(pool.free(), 1);
        let c = pool.fill(&[9, 9]).unwrap();
        assert_eq!(c.as_ptr(), ptr, "the same allocation comes back");
        assert_eq!(&*c, &[9, 9]);
        let owned = c.clone();
        assert_eq!(pool.in_use(), 2, "a clone takes no pool buffer");
        drop((a, c));
        assert_eq!(pool.free(), 2);
        assert_eq!(&*owned, &[9, 9]);
        assert!(pool.fill(&[0; 9]).is_none(), "longer than a buffer");
    }
}
