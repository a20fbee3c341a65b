//! The counting allocator counts what the armed thread does, and only that.

#![allow(clippy::unwrap_used)]

use tdcim_alloc_count::{CountingAllocator, Counts, measure};

#[global_allocator]
static ALLOCATOR: CountingAllocator = CountingAllocator;

#[test]
fn counts_allocations_and_deallocations_of_the_armed_thread_only() {
    let (length, counts) = measure(|| {
        let mut values = std::hint::black_box(Vec::with_capacity(1));
        values.extend_from_slice(&[1u8]);
        values.extend_from_slice(&[2u8]); // grows: one realloc
        let length = values.len();
        drop(values);
        length
    });
    assert_eq!(length, 2);
    assert_eq!(
        counts,
        Counts {
            allocations: 2,
            deallocations: 1
        }
    );
    let kept = Box::new(3u8);
    let ((), counts) = measure(|| drop(kept));
    assert_eq!(
        counts,
        Counts {
            allocations: 0,
            deallocations: 1
        }
    );
    // Another thread allocating while this one is armed is not counted.
    let barrier = std::sync::Arc::new(std::sync::Barrier::new(2));
    let other = {
        let barrier = std::sync::Arc::clone(&barrier);
        std::thread::spawn(move || {
            barrier.wait();
            for length in 0..1000 {
                drop(std::hint::black_box(vec![0u8; length + 1]));
            }
            barrier.wait();
        })
    };
    let ((), counts) = measure(|| {
        barrier.wait();
        barrier.wait();
    });
    other.join().unwrap();
    assert_eq!(counts, Counts::ZERO);
    let ((), counts) = measure(|| ());
    assert_eq!(counts, Counts::ZERO);
}
