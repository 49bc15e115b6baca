//! Wire messages from raw bytes, as shared memory written by another process holds them: the
//! entry point the fuzz targets and the property tests drive, so that every `validate` is shown
//! to refuse what it must and never panic on whatever bytes arrive.

use crate::wire::{
    ActuatorCommand, ActuatorReport, ConveyorSensors, SonarDetections, SonarFrame, SrmsSensors,
    ZeroValid,
};

/// A message for which every bit pattern is a valid Rust value (integers and floats only, no
/// `bool`, no enums, no references): the bytes another process left in shared memory can be
/// read as one, and only its `validate` decides whether to use it.
///
/// # Safety
/// Implement only for `#[repr(C)]` types made of integers, floats and arrays of them, with no
/// padding (an explicit `_pad` field where alignment would leave a gap; `layouts_are_fixed` in
/// wire.rs pins each size to the sum of its fields): every byte of a value is initialised, so a
/// value may also be read as its bytes ([`as_bytes`]).
pub unsafe trait AnyBits: ZeroValid + Copy {}

// SAFETY: each is #[repr(C)] of u64/u32/i64/i16/f64 fields and arrays of them (see wire.rs).
unsafe impl ZeroValid for ConveyorSensors {}
unsafe impl ZeroValid for ActuatorCommand {}
unsafe impl ZeroValid for ActuatorReport {}
unsafe impl ZeroValid for SonarDetections {}
unsafe impl ZeroValid for SrmsSensors {}
unsafe impl AnyBits for SrmsSensors {}
unsafe impl AnyBits for ConveyorSensors {}
unsafe impl AnyBits for ActuatorCommand {}
unsafe impl AnyBits for ActuatorReport {}
unsafe impl AnyBits for SonarDetections {}
unsafe impl AnyBits for SonarFrame {}

/// The message the first `size_of::<T>()` bytes spell (missing bytes are zero). Any input
/// gives a value; whether it is usable is for the type's `validate` to say.
pub fn from_bytes<T: AnyBits>(bytes: &[u8]) -> T {
    let mut v = core::mem::MaybeUninit::<T>::zeroed();
    let n = bytes.len().min(core::mem::size_of::<T>());
    // SAFETY: `v` is size_of::<T>() bytes, all zero (a valid T by ZeroValid); we overwrite its
    // first n bytes, and every bit pattern is a valid T (AnyBits).
    unsafe {
        core::ptr::copy_nonoverlapping(bytes.as_ptr(), v.as_mut_ptr().cast::<u8>(), n);
        v.assume_init()
    }
}

/// The bytes of a message, as another process or host receives them.
pub fn as_bytes<T: AnyBits>(value: &T) -> &[u8] {
    // SAFETY: a T is size_of::<T>() initialised bytes with no padding (AnyBits), borrowed for
    // as long as `value`.
    unsafe {
        core::slice::from_raw_parts((value as *const T).cast::<u8>(), core::mem::size_of::<T>())
    }
}

/// Overwrites `value` with the message the first `size_of::<T>()` bytes spell, in place (for a
/// loaned slot too large for the stack); bytes beyond `bytes.len()` are left as they were.
pub fn copy_from_bytes<T: AnyBits>(value: &mut T, bytes: &[u8]) {
    let n = bytes.len().min(core::mem::size_of::<T>());
    // SAFETY: at most size_of::<T>() bytes are written into `value`, and any bit pattern is a
    // valid T (AnyBits).
    unsafe {
        core::ptr::copy_nonoverlapping(bytes.as_ptr(), (value as *mut T).cast::<u8>(), n);
    }
}

/// Like [`from_bytes`] for a message too large for the stack (a sonar frame): into a box.
pub fn boxed_from_bytes<T: AnyBits>(bytes: &[u8]) -> Box<T> {
    let layout = std::alloc::Layout::new::<T>();
    // SAFETY: T is not zero-sized (every wire type has a header); zeroed memory is a valid T
    // (ZeroValid); the copy stays within size_of::<T>() and any bits are a valid T (AnyBits).
    unsafe {
        let p = std::alloc::alloc_zeroed(layout).cast::<T>();
        if p.is_null() {
            std::alloc::handle_alloc_error(layout);
        }
        let n = bytes.len().min(core::mem::size_of::<T>());
        core::ptr::copy_nonoverlapping(bytes.as_ptr(), p.cast::<u8>(), n);
        Box::from_raw(p)
    }
}

/// What each `validate` promises of a message it accepts, stated once for the property tests
/// and the fuzz targets: each returns whether the promise holds for `v`.
pub mod promises {
    use crate::wire::{
        command_mode, ActuatorCommand, ActuatorReport, ConveyorSensors, SonarDetections,
        SonarFrame, SrmsSensors, MAX_CHANNELS, MAX_DETECTIONS, SONAR_CHANNELS, SONAR_FRAME_SAMPLES,
    };

    pub fn command(c: &ActuatorCommand, group: u32) -> bool {
        c.header.seq != 0
            && c.n_channels <= group.min(MAX_CHANNELS as u32)
            && (c.mode == command_mode::SAFE || c.mode == command_mode::DRIVE)
            && c.values[..c.n_channels as usize]
                .iter()
                .all(|v| v.is_finite())
    }

    pub fn report(r: &ActuatorReport, group: u32) -> bool {
        r.header.seq != 0
            && r.n_channels <= group.min(MAX_CHANNELS as u32)
            && r.applied[..r.n_channels as usize]
                .iter()
                .all(|v| v.is_finite())
    }

    pub fn sensors(s: &ConveyorSensors) -> bool {
        s.header.seq != 0 && s.rel_e_m.is_finite()
    }

    pub fn srms_sensors(s: &SrmsSensors) -> bool {
        s.header.seq != 0
            && s.theta_rad
                .iter()
                .chain(&s.theta_dot_rad_s)
                .chain(&s.ee_pose_m_rad)
                .chain(&s.ee_rate_m_s_rad_s)
                .chain(&s.elastic_m_rad)
                .all(|v| v.is_finite())
    }

    pub fn detections(d: &SonarDetections) -> bool {
        d.header.seq != 0
            && d.n as usize <= MAX_DETECTIONS
            && d.as_slice().iter().all(|e| {
                [
                    e.range_m,
                    e.bearing_rad,
                    e.strength,
                    e.snr_db,
                    e.bearing_std_rad,
                ]
                .iter()
                .all(|v| v.is_finite())
                    && e.range_m >= 0.0
                    && e.bearing_rad.abs() <= core::f64::consts::FRAC_PI_2
            })
    }

    pub fn frame(f: &SonarFrame) -> bool {
        f.header.seq != 0
            && f.air_temperature_c.is_finite()
            && f.air_temperature_c > crate::air::MIN_AIR_TEMPERATURE_C
            && f.air_temperature_c < crate::air::MAX_AIR_TEMPERATURE_C
            && f.channels as usize <= SONAR_CHANNELS
            && f.channels as usize * f.samples_per_channel as usize <= SONAR_FRAME_SAMPLES
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::wire::{command_mode, MAX_DETECTIONS, SONAR_FRAME_SAMPLES};
    use proptest::prelude::*;

    fn bytes_of<T: AnyBits>(v: &T) -> Vec<u8> {
        as_bytes(v).to_vec()
    }

    #[test]
    fn bytes_round_trip_and_short_input_is_zero_filled() {
        let mut c = ActuatorCommand {
            mode: command_mode::DRIVE,
            n_channels: 2,
            ..Default::default()
        };
        c.header.seq = 9;
        c.values[1] = -3.5;
        let back: ActuatorCommand = from_bytes(&bytes_of(&c));
        assert_eq!(back, c);
        let short: ActuatorCommand = from_bytes(&bytes_of(&c)[..16]);
        assert_eq!(short.header.seq, 9);
        assert_eq!(short.mode, 0);
        let mut into = ActuatorCommand::default();
        copy_from_bytes(&mut into, &bytes_of(&c));
        assert_eq!(into, c);
        into.mode = 7;
        copy_from_bytes(&mut into, &bytes_of(&c)[..16]);
        assert_eq!(
            (into.header.seq, into.mode),
            (9, 7),
            "only the bytes given are written"
        );
        let f: Box<SonarFrame> = boxed_from_bytes(&[1, 0, 0, 0]);
        assert_eq!(f.header.seq, 1);
        assert_eq!(f.samples[SONAR_FRAME_SAMPLES - 1], 0);
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(2000))]

        #[test]
        fn a_valid_command_keeps_its_promise(
            bytes in proptest::collection::vec(any::<u8>(), 0..160),
            group in 0u32..10,
        ) {
            let mut c: ActuatorCommand = from_bytes(&bytes);
            // Random bytes almost never spell a known mode or a small count: fold them so that
            // both sides of every check are reached.
            c.mode %= 3;
            c.n_channels %= 10;
            if c.validate(group).is_ok() {
                prop_assert!(promises::command(&c, group), "{c:?}");
            }
        }

        #[test]
        fn a_valid_sensor_sample_keeps_its_promise(bytes in proptest::collection::vec(any::<u8>(), 0..80)) {
            let s: ConveyorSensors = from_bytes(&bytes);
            if s.validate().is_ok() {
                prop_assert!(promises::sensors(&s), "{s:?}");
            }
        }

        #[test]
        fn a_valid_srms_sample_keeps_its_promise(
            bytes in proptest::collection::vec(any::<u8>(), 0..400),
            poison in proptest::option::of((0usize..36, prop_oneof![Just(f64::NAN), Just(f64::INFINITY), Just(f64::NEG_INFINITY)])),
        ) {
            let mut s: SrmsSensors = from_bytes(&bytes);
            // Random bytes are mostly finite: poison one value so that both sides are reached.
            if let Some((i, v)) = poison {
                let all = s.theta_rad.iter_mut()
                    .chain(s.theta_dot_rad_s.iter_mut())
                    .chain(s.ee_pose_m_rad.iter_mut())
                    .chain(s.ee_rate_m_s_rad_s.iter_mut())
                    .chain(s.elastic_m_rad.iter_mut());
                if let Some(slot) = all.into_iter().nth(i) {
                    *slot = v;
                }
            }
            if s.validate().is_ok() {
                prop_assert!(promises::srms_sensors(&s), "{s:?}");
            }
        }

        #[test]
        fn a_valid_report_keeps_its_promise(
            bytes in proptest::collection::vec(any::<u8>(), 0..200),
            group in 0u32..10,
        ) {
            let mut r: ActuatorReport = from_bytes(&bytes);
            r.n_channels %= 10;
            if r.validate(group).is_ok() {
                prop_assert!(promises::report(&r, group), "{r:?}");
            }
        }

        #[test]
        fn valid_detections_keep_their_promise(
            bytes in proptest::collection::vec(any::<u8>(), 0..700),
            n in 0u32..20,
            echoes in proptest::collection::vec((
                prop_oneof![-1.0f64..10.0, proptest::num::f64::ANY],
                prop_oneof![-2.0f64..2.0, proptest::num::f64::ANY],
                prop_oneof![0.0f64..1.0, proptest::num::f64::ANY],
            ), MAX_DETECTIONS),
        ) {
            let mut d: SonarDetections = from_bytes(&bytes);
            d.n = n;
            for (item, (range_m, bearing_rad, other)) in d.items.iter_mut().zip(echoes) {
                item.range_m = range_m;
                item.bearing_rad = bearing_rad;
                item.snr_db = other;
            }
            if d.validate().is_ok() {
                prop_assert!(promises::detections(&d), "{d:?}");
            }
        }

        #[test]
        fn a_valid_frame_keeps_its_promise(
            head in proptest::collection::vec(any::<u8>(), 0..48),
            channels in 0u32..20,
            samples in prop_oneof![0u32..20_000, any::<u32>()],
        ) {
            let mut f: Box<SonarFrame> = boxed_from_bytes(&head);
            f.channels = channels;
            f.samples_per_channel = samples;
            if f.validate().is_ok() {
                prop_assert!(promises::frame(&f));
            }
        }
    }

    #[test]
    fn each_promise_can_fail() {
        // The promises are checks, not tautologies: a refused message breaks its own.
        let mut c = ActuatorCommand {
            n_channels: 1,
            mode: command_mode::DRIVE,
            ..Default::default()
        };
        c.header.seq = 1;
        c.values[0] = f64::NAN;
        assert!(c.validate(1).is_err() && !promises::command(&c, 1));
        let mut d = SonarDetections {
            n: 1,
            ..Default::default()
        };
        d.header.seq = 1;
        d.items[0].bearing_rad = 2.0;
        assert!(d.validate().is_err() && !promises::detections(&d));
        let mut f: Box<SonarFrame> = boxed_from_bytes(&[1]);
        f.channels = 16;
        f.samples_per_channel = 14_601;
        assert!(f.validate().is_err() && !promises::frame(&f));
        f.samples_per_channel = 100;
        f.air_temperature_c = f64::NAN;
        assert!(f.validate().is_err() && !promises::frame(&f));
        f.air_temperature_c = 21.5;
        assert!(f.validate().is_ok() && promises::frame(&f));
        let mut s = ConveyorSensors::default();
        s.header.seq = 3;
        s.rel_e_m = f64::INFINITY;
        assert!(s.validate().is_err() && !promises::sensors(&s));
        let mut r = ActuatorReport {
            n_channels: 9,
            ..Default::default()
        };
        r.header.seq = 1;
        assert!(r.validate(8).is_err() && !promises::report(&r, 8));
    }
}
