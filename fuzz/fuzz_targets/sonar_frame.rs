//! SonarFrame::validate on any bytes another process could leave in shared memory: what it accepts
//! keeps the promise stated in rtcd_hal::bytes::promises, and nothing panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rtcd_hal::bytes::{boxed_from_bytes, promises};
use rtcd_hal::wire::SonarFrame;

fuzz_target!(|data: &[u8]| {
    let f: Box<SonarFrame> = boxed_from_bytes(data);
    if f.validate().is_ok() {
        assert!(promises::frame(&f));
    }
});
