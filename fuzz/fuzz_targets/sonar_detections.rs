//! SonarDetections::validate on any bytes another process could leave in shared memory: what it accepts
//! keeps the promise stated in rtcd_hal::bytes::promises, and nothing panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rtcd_hal::bytes::{from_bytes, promises};
use rtcd_hal::wire::SonarDetections;

fuzz_target!(|data: &[u8]| {
    let d: SonarDetections = from_bytes(data);
    if d.validate().is_ok() {
        assert!(promises::detections(&d), "{d:?}");
    }
});
