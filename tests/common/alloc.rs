//! The global allocator of the test binaries that count allocations (tests/core, tests/c_api;
//! include this module once per binary): each thread's allocations and bytes asked for, for the
//! tests that hold a steady step to allocating nothing (docs/ARCHITECTURE.md §8), and the
//! process's live heap bytes, for the tests that check destroyed objects free their memory.
#![allow(dead_code)]

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;
use std::sync::atomic::{AtomicIsize, Ordering};

struct Counting;
thread_local! {
    static ALLOCS: Cell<usize> = const { Cell::new(0) };
    static BYTES: Cell<usize> = const { Cell::new(0) };
}
/// Bytes allocated and not yet freed, by every thread of the process.
static LIVE: AtomicIsize = AtomicIsize::new(0);

/// One allocation (or reallocation) of `bytes` on this thread.
fn count(bytes: usize) {
    let _ = ALLOCS.try_with(|c| c.set(c.get() + 1));
    let _ = BYTES.try_with(|c| c.set(c.get() + bytes));
}

/// Allocations made on this thread so far.
pub fn allocs() -> usize {
    ALLOCS.with(|c| c.get())
}

/// (allocations, bytes) made on this thread by `f`; a reallocation counts its new size.
pub fn measure(f: impl FnOnce()) -> (usize, usize) {
    let (c0, b0) = (ALLOCS.with(Cell::get), BYTES.with(Cell::get));
    f();
    (ALLOCS.with(Cell::get) - c0, BYTES.with(Cell::get) - b0)
}

/// Heap bytes live in the whole process: meaningful only while no other test runs (a test
/// that reads it holds `capi::exclusive`).
pub fn live_bytes() -> isize {
    LIVE.load(Ordering::SeqCst)
}

unsafe impl GlobalAlloc for Counting {
    unsafe fn alloc(&self, l: Layout) -> *mut u8 {
        count(l.size());
        LIVE.fetch_add(l.size() as isize, Ordering::Relaxed);
        unsafe { System.alloc(l) }
    }
    unsafe fn alloc_zeroed(&self, l: Layout) -> *mut u8 {
        count(l.size());
        LIVE.fetch_add(l.size() as isize, Ordering::Relaxed);
        unsafe { System.alloc_zeroed(l) }
    }
    unsafe fn realloc(&self, p: *mut u8, l: Layout, n: usize) -> *mut u8 {
        count(n);
        LIVE.fetch_add(n as isize - l.size() as isize, Ordering::Relaxed);
        unsafe { System.realloc(p, l, n) }
    }
    unsafe fn dealloc(&self, p: *mut u8, l: Layout) {
        LIVE.fetch_sub(l.size() as isize, Ordering::Relaxed);
        unsafe { System.dealloc(p, l) }
    }
}
#[global_allocator]
static COUNTING: Counting = Counting;
