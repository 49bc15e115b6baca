//! A preallocated single-producer single-consumer ring of `Copy` values.
//!
//! The producer (a real-time cycle) never allocates, never locks and never waits: a push into a
//! full ring drops the value and counts it. The consumer (a non-RT thread) drains it. Used for the
//! telemetry records and for handing reloaded parameters to a running task.

use core::cell::UnsafeCell;
use core::mem::MaybeUninit;
use std::sync::atomic::{AtomicU64, AtomicUsize, Ordering};
use std::sync::Arc;

struct Shared<T> {
    buf: Box<[UnsafeCell<MaybeUninit<T>>]>,
    mask: usize,
    /// Next slot to write (only the producer stores it).
    head: AtomicUsize,
    /// Next slot to read (only the consumer stores it).
    tail: AtomicUsize,
    dropped: AtomicU64,
    pushed: AtomicU64,
}

// SAFETY: slots are handed between exactly one producer and one consumer through the
// acquire/release pair on head and tail; T: Copy + Send has no drop glue to race on.
unsafe impl<T: Copy + Send> Sync for Shared<T> {}

/// The writing end.
pub struct Producer<T: Copy + Send> {
    shared: Arc<Shared<T>>,
}

/// The reading end.
pub struct Consumer<T: Copy + Send> {
    shared: Arc<Shared<T>>,
}

/// A ring of at least `capacity` slots (rounded up to a power of two, at least 2).
pub fn ring<T: Copy + Send>(capacity: usize) -> (Producer<T>, Consumer<T>) {
    let n = capacity.max(2).next_power_of_two();
    let buf = (0..n)
        .map(|_| UnsafeCell::new(MaybeUninit::uninit()))
        .collect::<Vec<_>>()
        .into_boxed_slice();
    let shared = Arc::new(Shared {
        buf,
        mask: n - 1,
        head: AtomicUsize::new(0),
        tail: AtomicUsize::new(0),
        dropped: AtomicU64::new(0),
        pushed: AtomicU64::new(0),
    });
    (
        Producer {
            shared: shared.clone(),
        },
        Consumer { shared },
    )
}

impl<T: Copy + Send> Producer<T> {
    /// Pushes a value; false (and counted as dropped) when the ring is full. Wait-free.
    pub fn push(&mut self, value: T) -> bool {
        let s = &*self.shared;
        let head = s.head.load(Ordering::Relaxed);
        let tail = s.tail.load(Ordering::Acquire);
        if head.wrapping_sub(tail) > s.mask {
            s.dropped.fetch_add(1, Ordering::Relaxed);
            return false;
        }
        // SAFETY: the slot at head is not visible to the consumer until head is released below,
        // and the consumer has released it (tail passed it) or never held it.
        unsafe { (*s.buf[head & s.mask].get()).write(value) };
        s.head.store(head.wrapping_add(1), Ordering::Release);
        s.pushed.fetch_add(1, Ordering::Relaxed);
        true
    }

    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Values pushed and not yet taken.
    pub fn pending(&self) -> usize {
        let s = &*self.shared;
        s.head
            .load(Ordering::Relaxed)
            .wrapping_sub(s.tail.load(Ordering::Acquire))
    }
}

impl<T: Copy + Send> Consumer<T> {
    /// Takes the oldest value, if any. Wait-free.
    pub fn pop(&mut self) -> Option<T> {
        let s = &*self.shared;
        let tail = s.tail.load(Ordering::Relaxed);
        let head = s.head.load(Ordering::Acquire);
        if tail == head {
            return None;
        }
        // SAFETY: head was released after the slot at tail was written.
        let value = unsafe { (*s.buf[tail & s.mask].get()).assume_init_read() };
        s.tail.store(tail.wrapping_add(1), Ordering::Release);
        Some(value)
    }

    /// Values the producer could not push because the ring was full.
    pub fn dropped(&self) -> u64 {
        self.shared.dropped.load(Ordering::Relaxed)
    }

    /// Values pushed successfully so far.
    pub fn pushed(&self) -> u64 {
        self.shared.pushed.load(Ordering::Relaxed)
    }

    pub fn capacity(&self) -> usize {
        self.shared.mask + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn fifo_order_and_full_ring_drops_and_counts() {
        let (mut p, mut c) = ring::<u64>(4);
        assert_eq!(c.capacity(), 4);
        for i in 0..4 {
            assert!(p.push(i));
        }
        assert!(!p.push(99));
        assert_eq!(p.dropped(), 1);
        assert_eq!(
            (0..4).map(|_| c.pop().unwrap()).collect::<Vec<_>>(),
            [0, 1, 2, 3]
        );
        assert_eq!(c.pop(), None);
        assert!(p.push(5));
        assert_eq!(c.pop(), Some(5));
        assert_eq!(c.pushed(), 5);
    }

    #[test]
    fn across_threads_nothing_is_lost_or_duplicated_without_being_counted() {
        let (mut p, mut c) = ring::<u64>(64);
        let n = 200_000u64;
        let producer = std::thread::spawn(move || {
            for i in 0..n {
                p.push(i);
            }
            p
        });
        let mut last = None;
        let mut got = 0u64;
        loop {
            if let Some(v) = c.pop() {
                if let Some(l) = last {
                    assert!(v > l, "out of order: {v} after {l}");
                }
                last = Some(v);
                got += 1;
            } else if producer.is_finished() {
                while let Some(v) = c.pop() {
                    assert!(Some(v) > last);
                    last = Some(v);
                    got += 1;
                }
                break;
            }
        }
        let p = producer.join().unwrap();
        assert_eq!(got + p.dropped(), n);
    }
}
