//! Test-only counting allocator, the one every zero-allocation test uses: it forwards to the
//! system allocator and, on threads that armed it, counts allocations (`alloc`,
//! `alloc_zeroed`, `realloc`) and deallocations (`dealloc`). Other threads (the test harness,
//! a plant stub) are never counted.
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOCATOR: tdcim_alloc_count::CountingAllocator = tdcim_alloc_count::CountingAllocator;
//!
//! let (result, counts) = tdcim_alloc_count::measure(|| code_under_test());
//! assert_eq!(counts, tdcim_alloc_count::Counts::ZERO);
//! ```

use std::alloc::{GlobalAlloc, Layout, System};
use std::cell::Cell;

/// Calls into the allocator made by one armed thread.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct Counts {
    /// `alloc`, `alloc_zeroed` and `realloc` calls.
    pub allocations: u64,
    /// `dealloc` calls.
    pub deallocations: u64,
}

impl Counts {
    /// No call at all.
    pub const ZERO: Counts = Counts {
        allocations: 0,
        deallocations: 0,
    };

    /// Both kinds together.
    pub fn total(self) -> u64 {
        self.allocations + self.deallocations
    }
}

thread_local! {
    static ARMED: Cell<bool> = const { Cell::new(false) };
    static ALLOCATIONS: Cell<u64> = const { Cell::new(0) };
    static DEALLOCATIONS: Cell<u64> = const { Cell::new(0) };
}

fn count(counter: &'static std::thread::LocalKey<Cell<u64>>) {
    // `try_with`: a thread's locals may be gone while it frees its last memory.
    if ARMED.try_with(Cell::get).unwrap_or(false) {
        let _ = counter.try_with(|n| n.set(n.get() + 1));
    }
}

/// Counts, on armed threads, every call it forwards to [`System`]. Install it with
/// `#[global_allocator]` in the test binary.
pub struct CountingAllocator;

// SAFETY: every method forwards to `System` with the caller's arguments unchanged, so
// `System`'s guarantees carry over; the counters are const-initialised thread-local `Cell`s,
// which neither allocate nor re-enter the allocator.
unsafe impl GlobalAlloc for CountingAllocator {
    unsafe fn alloc(&self, layout: Layout) -> *mut u8 {
        count(&ALLOCATIONS);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc(layout) }
    }
    unsafe fn alloc_zeroed(&self, layout: Layout) -> *mut u8 {
        count(&ALLOCATIONS);
        // SAFETY: same contract as the caller's.
        unsafe { System.alloc_zeroed(layout) }
    }
    unsafe fn dealloc(&self, ptr: *mut u8, layout: Layout) {
        count(&DEALLOCATIONS);
        // SAFETY: same contract as the caller's.
        unsafe { System.dealloc(ptr, layout) }
    }
    unsafe fn realloc(&self, ptr: *mut u8, layout: Layout, new_size: usize) -> *mut u8 {
        count(&ALLOCATIONS);
        // SAFETY: same contract as the caller's.
        unsafe { System.realloc(ptr, layout, new_size) }
    }
}

/// Runs `f` on this thread with counting armed and returns its result and the calls it made.
/// Build everything that may allocate before, and drop it after.
pub fn measure<R>(f: impl FnOnce() -> R) -> (R, Counts) {
    let before = read();
    ARMED.with(|armed| armed.set(true));
    let result = f();
    ARMED.with(|armed| armed.set(false));
    let after = read();
    (
        result,
        Counts {
            allocations: after.allocations - before.allocations,
            deallocations: after.deallocations - before.deallocations,
        },
    )
}

fn read() -> Counts {
    Counts {
        allocations: ALLOCATIONS.with(Cell::get),
        deallocations: DEALLOCATIONS.with(Cell::get),
    }
}
