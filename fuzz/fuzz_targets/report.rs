//! ActuatorReport::validate on any bytes another process could leave in shared memory: what it accepts
//! keeps the promise stated in rtcd_hal::bytes::promises, and nothing panics.
#![no_main]

use libfuzzer_sys::fuzz_target;
use rtcd_hal::bytes::{from_bytes, promises};
use rtcd_hal::wire::ActuatorReport;

fuzz_target!(|data: &[u8]| {
    let group = data.first().map_or(1, |b| (*b >> 4) as u32 % 10);
    let r: ActuatorReport = from_bytes(data);
    if r.validate(group).is_ok() {
        assert!(promises::report(&r, group), "{r:?}");
    }
});
