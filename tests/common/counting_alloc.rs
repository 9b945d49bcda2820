//! A global allocator that counts every allocation and reallocation, of the process and of each
//! thread, for the binaries that check "no allocation per frame" (tests/pipeline_alloc.rs,
//! tests/preprocess_reference.rs, tests/benches/preprocess.rs). Taken in with `#[path]`, never through `mod common`: a global
//! allocator in the shared module would count in every test binary.

#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::sync::atomic::{AtomicU64, Ordering};

struct Counting;

static ALLOCATIONS: AtomicU64 = AtomicU64::new(0);

thread_local! {
    static THREAD: std::cell::Cell<u64> = const { std::cell::Cell::new(0) };
}

/// Allocations and reallocations since the process started.
pub fn allocations() -> u64 {
    ALLOCATIONS.load(Ordering::SeqCst)
}

/// Allocations and reallocations of the calling thread since it started: what a test that
/// shares its binary with tests on other threads counts.
pub fn this_thread() -> u64 {
    THREAD.with(|c| c.get())
}

fn count() {
    ALLOCATIONS.fetch_add(1, Ordering::Relaxed);
    // A const-initialised thread-local `Cell`: reading it neither allocates nor re-enters the
    // allocator; during thread teardown it may be gone, and that allocation goes uncounted here.
    let _ = THREAD.try_with(|c| c.set(c.get() + 1));
}

// SAFETY: forwards every call to the system allocator unchanged; only counts.
unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count();
        // SAFETY: the caller upholds `alloc`'s contract, which we pass on as is.
        unsafe { System.alloc(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        // SAFETY: `ptr` came from `System.alloc` with this layout.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count();
        // SAFETY: as for `realloc`'s contract, passed on.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

#[global_allocator]
static GLOBAL: Counting = Counting;
