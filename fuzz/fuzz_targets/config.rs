//! The config parser on any text: a value or a one-line error naming what is wrong, never a
//! panic (libFuzzer reports a panic as a crash).
#![no_main]

use libfuzzer_sys::fuzz_target;

fuzz_target!(|data: &[u8]| {
    let Ok(text) = std::str::from_utf8(data) else {
        return;
    };
    match rtcd::config::Config::parse(text) {
        Ok(cfg) => {
            assert!(cfg.conveyor.task.rate_hz.is_finite() && cfg.conveyor.task.rate_hz > 0.0)
        }
        Err(e) => assert!(!e.is_empty() && !e.contains('\n'), "not one line: {e:?}"),
    }
});
