//! SrmsSensors::validate on any bytes another process could leave in shared memory: what it
//! accepts keeps the promise stated in rtcd_hal::bytes::promises, and nothing panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rtcd_hal::bytes::{from_bytes, promises};
use rtcd_hal::wire::SrmsSensors;

fuzz_target!(|data: &[u8]| {
    let s: SrmsSensors = from_bytes(data);
    if s.validate().is_ok() {
        assert!(promises::srms_sensors(&s), "{s:?}");
    }
});
