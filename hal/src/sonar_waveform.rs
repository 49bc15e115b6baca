//! The ultrasonic array's transmit waveform: what the transmitter is driven with and the pulse
//! that comes back through the transducers. Defined once here, so that the simulated array
//! renders its echoes and the beam former builds its matched-filter replica from the same
//! definition (the beam former never takes the pulse from the simulator).

use std::f64::consts::PI;

/// Carrier (transducer resonance) frequency of the array.
pub const CARRIER_HZ: f64 = 40_000.0;

/// The transmitted signal.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Waveform {
    /// A `cycles`-cycle sine burst at the carrier through a resonant piezo transducer of quality
    /// factor `q` (the same transducer type receives, so the echo passes the resonance twice).
    Burst { cycles: u32, q: f64 },
    /// A linear chirp from `start_hz` to `end_hz` lasting `duration_s` (10% cosine taper) from a
    /// wideband electrostatic emitter received by wideband elements (flat response).
    Chirp {
        start_hz: f64,
        end_hz: f64,
        duration_s: f64,
    },
}

/// The array's waveform: a 16-cycle burst through Q = 20 piezo transducers.
pub const DEFAULT_WAVEFORM: Waveform = Waveform::Burst {
    cycles: 16,
    q: 20.0,
};

/// A waveform that cannot be rendered, in kind; `Display` gives the one-line text.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum WaveformError {
    /// A burst's cycle count or quality factor.
    Burst { cycles: u32, q: f64 },
    /// A chirp's frequencies or duration against the sample rate.
    Chirp,
    /// The carrier or the sample rate is not finite and positive.
    Rate,
    /// The pulse came out with no energy.
    Empty,
}

impl std::fmt::Display for WaveformError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        match self {
            WaveformError::Burst { cycles, q } => {
                write!(f, "burst of {cycles} cycles with Q {q} is out of range")
            }
            WaveformError::Chirp => f.write_str("chirp frequencies or duration out of range"),
            WaveformError::Rate => f.write_str("carrier and sample rate must be positive"),
            WaveformError::Empty => f.write_str("pulse is empty"),
        }
    }
}

impl std::error::Error for WaveformError {}

/// Second-order resonator `(w/Q) s / (s^2 + (w/Q) s + w^2)` (unit gain at resonance),
/// bilinear-transformed with prewarping at `fs`, applied in place.
pub fn resonate(x: &mut [f64], f_res_hz: f64, q: f64, fs_hz: f64) {
    let w = 2.0 * PI * f_res_hz;
    let k = w / (PI * f_res_hz / fs_hz).tan();
    let a = w / q;
    let d = k * k + a * k + w * w;
    let b0 = a * k / d;
    let a1 = (2.0 * w * w - 2.0 * k * k) / d;
    let a2 = (k * k - a * k + w * w) / d;
    let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
    for v in x.iter_mut() {
        let x0 = *v;
        let y0 = b0 * (x0 - x2) - a1 * y1 - a2 * y2;
        x2 = x1;
        x1 = x0;
        y2 = y1;
        y1 = y0;
        *v = y0;
    }
}

/// The transmit-receive pulse of `waveform` sampled at `fs_hz`, starting at the start of the
/// drive, normalised to peak 1 and cut where it has fallen below 1e-4 of the peak.
pub fn transmit_receive_pulse(
    waveform: &Waveform,
    carrier_hz: f64,
    fs_hz: f64,
) -> Result<Vec<f64>, WaveformError> {
    if !(carrier_hz.is_finite() && carrier_hz > 0.0 && fs_hz.is_finite() && fs_hz > 0.0) {
        return Err(WaveformError::Rate);
    }
    let x = match *waveform {
        Waveform::Burst { cycles, q } => {
            if cycles == 0 || cycles > 1000 || !(q.is_finite() && q > 0.5 && q < 1000.0) {
                return Err(WaveformError::Burst { cycles, q });
            }
            let drive_s = cycles as f64 / carrier_hz;
            let ring_s = 14.0 * q / (PI * carrier_hz); // 14 amplitude time constants
            let n = ((drive_s + ring_s) * fs_hz).ceil() as usize + 1;
            let mut x: Vec<f64> = (0..n)
                .map(|i| {
                    let t = i as f64 / fs_hz;
                    if t < drive_s {
                        (2.0 * PI * carrier_hz * t).sin()
                    } else {
                        0.0
                    }
                })
                .collect();
            // Through the transmitter's resonance, then the receiver's.
            resonate(&mut x, carrier_hz, q, fs_hz);
            resonate(&mut x, carrier_hz, q, fs_hz);
            x
        }
        Waveform::Chirp {
            start_hz,
            end_hz,
            duration_s,
        } => {
            let ok = start_hz > 0.0
                && end_hz > 0.0
                && end_hz < fs_hz / 2.0
                && start_hz < fs_hz / 2.0
                && duration_s > 0.0
                && duration_s < 0.01;
            if !ok {
                return Err(WaveformError::Chirp);
            }
            let n = (duration_s * fs_hz).ceil() as usize;
            let rate = (end_hz - start_hz) / duration_s;
            let taper = 0.1 * duration_s;
            (0..n)
                .map(|i| {
                    let t = i as f64 / fs_hz;
                    let w = if t < taper {
                        0.5 - 0.5 * (PI * t / taper).cos()
                    } else if t > duration_s - taper {
                        0.5 - 0.5 * (PI * (duration_s - t) / taper).cos()
                    } else {
                        1.0
                    };
                    w * (2.0 * PI * (start_hz * t + 0.5 * rate * t * t)).sin()
                })
                .collect()
        }
    };
    normalise_and_trim(x)
}

fn normalise_and_trim(mut x: Vec<f64>) -> Result<Vec<f64>, WaveformError> {
    let peak = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(peak > 0.0 && peak.is_finite()) {
        return Err(WaveformError::Empty);
    }
    x.iter_mut().for_each(|v| *v /= peak);
    let last = x.iter().rposition(|v| v.abs() > 1e-4).unwrap_or(0);
    x.truncate(last + 2);
    Ok(x)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn burst_rings_at_the_carrier_with_peak_one() {
        let fs = 4e6;
        let p = transmit_receive_pulse(&DEFAULT_WAVEFORM, CARRIER_HZ, fs).unwrap();
        let peak = p.iter().fold(0.0f64, |m, v| m.max(v.abs()));
        assert!((peak - 1.0).abs() < 1e-12);
        // Zero crossings 1 / (2 f0) apart in the ringing: 50 samples at 4 MHz.
        let crossings: Vec<usize> = p
            .windows(2)
            .enumerate()
            .filter(|(_, w)| w[0] < 0.0 && w[1] >= 0.0)
            .map(|(i, _)| i)
            .collect();
        let mid = crossings.len() / 2;
        let period = (crossings[mid + 4] - crossings[mid]) as f64 / 4.0;
        assert!((period - 100.0).abs() < 1.0, "period {period} samples");
        // The drive lasts 0.4 ms; the two resonances (Q 20) ring for about 14 time constants.
        let len_s = p.len() as f64 / fs;
        assert!(
            len_s > 0.4e-3 + 1.5e-3 && len_s < 0.4e-3 + 2.5e-3,
            "{len_s} s"
        );
    }

    #[test]
    fn bad_waveforms_are_refused() {
        let bad = Waveform::Burst { cycles: 0, q: 20.0 };
        assert_eq!(
            transmit_receive_pulse(&bad, CARRIER_HZ, 4e6).unwrap_err(),
            WaveformError::Burst { cycles: 0, q: 20.0 }
        );
        let chirp = Waveform::Chirp {
            start_hz: 30e3,
            end_hz: 3e6,
            duration_s: 1e-3,
        };
        assert_eq!(
            transmit_receive_pulse(&chirp, CARRIER_HZ, 4e6).unwrap_err(),
            WaveformError::Chirp
        );
        assert!(transmit_receive_pulse(&DEFAULT_WAVEFORM, CARRIER_HZ, f64::NAN).is_err());
    }
}
