//! The counting allocator itself: it must see allocations, per thread.

use controller::alloc_count::{CountingAllocator, count_allocations, thread_allocations};

#[global_allocator]
static ALLOC: CountingAllocator = CountingAllocator;

#[test]
fn counts_this_threads_allocations_only() {
    let (n, v) = count_allocations(|| vec![1u8; 1000]);
    assert_eq!(n, 1);
    assert_eq!(v.len(), 1000);
    let (n, _) = count_allocations(|| {
        let mut s = 0u64;
        for i in 0..1000 {
            s += i;
        }
        s
    });
    assert_eq!(n, 0);
    // Another thread's allocations land on its own counter, not ours.
    let before = thread_allocations();
    let theirs = std::thread::spawn(|| count_allocations(|| vec![0u8; 64]).0)
        .join()
        .unwrap();
    assert_eq!(theirs, 1);
    assert!(thread_allocations() >= before);
}
