//! CLOCK_MONOTONIC in nanoseconds: the time base of every stamp on the wire.

/// Nanoseconds since an arbitrary start, from CLOCK_MONOTONIC; comparable across processes on one
/// machine. Does not allocate, lock or block.
pub fn monotonic_ns() -> u64 {
    let mut ts = libc::timespec {
        tv_sec: 0,
        tv_nsec: 0,
    };
    // SAFETY: `ts` is a valid, writable timespec; CLOCK_MONOTONIC always exists on Linux.
    unsafe { libc::clock_gettime(libc::CLOCK_MONOTONIC, &mut ts) };
    ts.tv_sec as u64 * 1_000_000_000 + ts.tv_nsec as u64
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn monotonic_never_goes_back() {
        let mut last = monotonic_ns();
        for _ in 0..10_000 {
            let now = monotonic_ns();
            assert!(now >= last, "clock went back from {last} to {now}");
            last = now;
        }
        assert!(last > 0);
    }
}
