//! Airborne ultrasonic receiving array and its ADC (spec: `shared/specs/sonar.md`).
//!
//! One transmitter at the origin, `N` receivers on the x axis (positions from [`Geometry`]),
//! reflectors in the half plane in front of the array: bearing `theta` from broadside, positive
//! towards +x, so a reflector at range `r` sits at `(r sin theta, r cos theta)`.
//!
//! Per ping and per channel the frame holds, in ADC counts (LSB, signed 12-bit in an `i16`):
//!
//! * transmit crosstalk near t = 0 (the drive pulse coupled into every channel);
//! * for every reflector the echo `A_n p(t - tau_n)` where `p` is the transmit-receive pulse (the
//!   excitation through the transmitter's and the receiver's transducer responses, peak 1),
//!   `tau_n = (r + |reflector - element_n|) / c` exactly (near field), and
//!   `A_n = strength g_n D_tx(theta) D_rx(theta_n) / (r r_n) 10^(-alpha (r + r_n) / 20)` with
//!   `r`, `r_n` in metres (so `strength` is the echo amplitude in LSB a reflector on axis would
//!   give at 1 m, without absorption), `g_n` the channel's gain mismatch, `D` the piston
//!   directivity `2 J1(k a sin x) / (k a sin x)` and `alpha` the ISO 9613-1 absorption at the
//!   carrier; the channel's phase mismatch is a delay `phi_n / omega_0`;
//! * white Gaussian noise, then rounding to 12 bits with clipping at -2048 / +2047.
//!
//! The array mismatch is drawn once from the seed in [`SonarSim::new`]; the noise of ping `k`
//! from `(seed, k)`, so a ping renders the same whatever was rendered before it.
//!
//! The noise-free part of a frame (crosstalk and echoes) depends on the scene alone: it is
//! rendered once per distinct scene and kept; each ping draws fresh noise on top of it, from a
//! vectorised generator (`NoiseLanes`) because a frame takes 233 600 Gaussian draws.
//!
//! Pure code: no threads, no I/O, no clocks; [`SonarSim::render`] writes into the caller's
//! buffer (channel-major `[channel][sample]`) and allocates nothing (a scene of more than 32
//! reflectors excepted).

use crate::SimError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
use std::f64::consts::PI;

/// Carrier (transducer resonance) frequency.
pub const CARRIER_HZ: f64 = 40_000.0;
/// ADC sample rate per channel.
pub const SAMPLE_RATE_HZ: f64 = 500_000.0;
/// Samples per channel per ping: 29.2 ms, a round trip to 5 m at 20 C.
pub const SAMPLES_PER_CHANNEL: usize = 14_600;
/// Default number of receiving elements.
pub const DEFAULT_CHANNELS: usize = 16;
/// Samples in a default frame (all channels).
pub const FRAME_SAMPLES: usize = SAMPLES_PER_CHANNEL * DEFAULT_CHANNELS;
/// ADC resolution.
pub const ADC_BITS: u32 = 12;
/// Largest ADC code.
pub const ADC_MAX: i16 = 2047;
/// Smallest ADC code.
pub const ADC_MIN: i16 = -2048;
/// Most channels a simulated array may have.
pub const MAX_CHANNELS: usize = 64;
/// Default ping rate.
pub const PING_RATE_HZ: f64 = 25.0;

/// Speed of sound in air, `331.3 sqrt(1 + T / 273.15)` m/s.
pub fn speed_of_sound_m_per_s(temperature_c: f64) -> f64 {
    331.3 * (1.0 + temperature_c / 273.15).sqrt()
}

/// Pure-tone atmospheric absorption coefficient of ISO 9613-1:1993 (equations 3 to 5 and
/// Annex B for the water-vapour concentration), in dB per metre.
pub fn air_absorption_db_per_m(
    frequency_hz: f64,
    temperature_c: f64,
    relative_humidity_pct: f64,
    pressure_pa: f64,
) -> f64 {
    let t = temperature_c + 273.15;
    let t0 = 293.15; // reference temperature
    let t01 = 273.16; // triple-point isotherm
    let pr = 101_325.0; // reference pressure
    let pa = pressure_pa / pr;
    let c = -6.8346 * (t01 / t).powf(1.261) + 4.6151;
    let psat = 10f64.powf(c);
    let h = relative_humidity_pct * psat / pa; // molar concentration of water vapour, %
    let fro = pa * (24.0 + 4.04e4 * h * (0.02 + h) / (0.391 + h));
    let frn = pa
        * (t / t0).powf(-0.5)
        * (9.0 + 280.0 * h * (-4.170 * ((t / t0).powf(-1.0 / 3.0) - 1.0)).exp());
    let f2 = frequency_hz * frequency_hz;
    8.686
        * f2
        * (1.84e-11 / pa * (t / t0).sqrt()
            + (t / t0).powf(-2.5)
                * (0.01275 * (-2239.1 / t).exp() / (fro + f2 / fro)
                    + 0.1068 * (-3352.0 / t).exp() / (frn + f2 / frn)))
}

/// Bessel function of the first kind, order 1 (power series; |x| <= 20 is plenty here).
pub fn bessel_j1(x: f64) -> f64 {
    let h = x / 2.0;
    let h2 = h * h;
    let mut term = h;
    let mut sum = term;
    for k in 1..60 {
        let kf = k as f64;
        term *= -h2 / (kf * (kf + 1.0));
        sum += term;
        if term.abs() < 1e-17 * sum.abs().max(1e-300) {
            break;
        }
    }
    sum
}

/// Far-field directivity of a baffled circular piston of radius `radius_m` at wavenumber `k`,
/// angle `angle_rad` off its axis: `2 J1(k a sin x) / (k a sin x)` (1 on axis; 1 everywhere for
/// radius 0).
pub fn piston_directivity(k_per_m: f64, radius_m: f64, angle_rad: f64) -> f64 {
    let x = k_per_m * radius_m * angle_rad.sin();
    if x.abs() < 1e-9 {
        1.0
    } else {
        2.0 * bessel_j1(x) / x
    }
}

/// Receiver positions on the array axis.
#[derive(Debug, Clone, PartialEq)]
pub enum Geometry {
    /// `count` elements `spacing_m` apart, centred on the transmitter.
    Uniform { count: usize, spacing_m: f64 },
    /// Vernier layout: gaps alternate `spacing_a_m`, `spacing_b_m`, ... centred on the transmitter.
    Vernier {
        count: usize,
        spacing_a_m: f64,
        spacing_b_m: f64,
    },
    /// Explicit positions along the axis (m, transmitter at 0).
    Positions(Vec<f64>),
}

impl Geometry {
    /// The element positions in metres, or a one-line error.
    pub fn positions_m(&self) -> Result<Vec<f64>, SimError> {
        let p = match self {
            Geometry::Uniform { count, spacing_m } => {
                if !(spacing_m.is_finite() && *spacing_m > 0.0) {
                    return Err(SimError::SonarGeometry(format!(
                        "spacing {spacing_m} m must be positive"
                    )));
                }
                let mid = (*count as f64 - 1.0) / 2.0;
                (0..*count)
                    .map(|i| (i as f64 - mid) * spacing_m)
                    .collect::<Vec<_>>()
            }
            Geometry::Vernier {
                count,
                spacing_a_m,
                spacing_b_m,
            } => {
                if !(spacing_a_m.is_finite()
                    && *spacing_a_m > 0.0
                    && spacing_b_m.is_finite()
                    && *spacing_b_m > 0.0)
                {
                    return Err(SimError::SonarGeometry(
                        "vernier spacings must be positive".into(),
                    ));
                }
                let mut x = vec![0.0; *count];
                for i in 1..*count {
                    x[i] = x[i - 1]
                        + if i % 2 == 1 {
                            *spacing_a_m
                        } else {
                            *spacing_b_m
                        };
                }
                let mid =
                    (x.first().copied().unwrap_or(0.0) + x.last().copied().unwrap_or(0.0)) / 2.0;
                x.iter().map(|v| v - mid).collect()
            }
            Geometry::Positions(p) => p.clone(),
        };
        if p.len() < 2 || p.len() > MAX_CHANNELS {
            return Err(SimError::SonarGeometry(format!(
                "{} elements, need 2 to {MAX_CHANNELS}",
                p.len()
            )));
        }
        if p.iter().any(|v| !v.is_finite() || v.abs() > 1.0) {
            return Err(SimError::SonarGeometry(
                "element positions must be finite and within 1 m".into(),
            ));
        }
        Ok(p)
    }
}

/// The transmitted signal.
#[derive(Debug, Clone, PartialEq)]
pub enum Excitation {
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

/// Array, transducers, channel and ADC. SI units; ADC quantities in LSB.
#[derive(Debug, Clone, PartialEq)]
pub struct SonarConfig {
    pub geometry: Geometry,
    pub excitation: Excitation,
    /// Carrier frequency (the piezo resonance and the beam former's reference).
    pub carrier_hz: f64,
    pub sample_rate_hz: f64,
    pub samples_per_channel: usize,
    pub temperature_c: f64,
    pub relative_humidity_pct: f64,
    pub pressure_pa: f64,
    /// Receiver piston radius (directivity); 0 for omnidirectional elements.
    pub element_radius_m: f64,
    /// Transmitter piston radius.
    pub transmitter_radius_m: f64,
    /// RMS of the per-channel relative gain error (0.05 = 5%).
    pub gain_mismatch_rms: f64,
    /// RMS of the per-channel phase error at the carrier.
    pub phase_mismatch_rms_rad: f64,
    /// RMS of the white noise at the ADC input, LSB.
    pub noise_rms_lsb: f64,
    /// Peak of the transmit crosstalk at t = 0, LSB (per-channel coupling varies +-20%).
    pub crosstalk_peak_lsb: f64,
    pub seed: u64,
}

impl SonarConfig {
    /// Default array with `count` elements spaced `spacing_wavelengths` carrier wavelengths.
    pub fn uniform(count: usize, spacing_wavelengths: f64) -> Self {
        let mut c = SonarConfig::default();
        c.geometry = Geometry::Uniform {
            count,
            spacing_m: spacing_wavelengths * c.wavelength_m(),
        };
        c
    }

    pub fn speed_of_sound_m_per_s(&self) -> f64 {
        speed_of_sound_m_per_s(self.temperature_c)
    }

    pub fn wavelength_m(&self) -> f64 {
        self.speed_of_sound_m_per_s() / self.carrier_hz
    }

    /// ISO 9613-1 absorption at the carrier, dB/m.
    pub fn absorption_db_per_m(&self) -> f64 {
        air_absorption_db_per_m(
            self.carrier_hz,
            self.temperature_c,
            self.relative_humidity_pct,
            self.pressure_pa,
        )
    }

    /// Longest range whose echo starts inside the frame.
    pub fn max_range_m(&self) -> f64 {
        self.samples_per_channel as f64 / self.sample_rate_hz * self.speed_of_sound_m_per_s() / 2.0
    }
}

impl Default for SonarConfig {
    fn default() -> Self {
        let lambda = speed_of_sound_m_per_s(20.0) / CARRIER_HZ;
        SonarConfig {
            geometry: Geometry::Uniform {
                count: DEFAULT_CHANNELS,
                spacing_m: 2.0 * lambda,
            },
            excitation: Excitation::Burst {
                cycles: 16,
                q: 20.0,
            },
            carrier_hz: CARRIER_HZ,
            sample_rate_hz: SAMPLE_RATE_HZ,
            samples_per_channel: SAMPLES_PER_CHANNEL,
            temperature_c: 20.0,
            relative_humidity_pct: 50.0,
            pressure_pa: 101_325.0,
            element_radius_m: 0.003,
            transmitter_radius_m: 0.005,
            gain_mismatch_rms: 0.05,
            phase_mismatch_rms_rad: 1f64.to_radians(),
            noise_rms_lsb: 4.0,
            crosstalk_peak_lsb: 1500.0,
            seed: 1,
        }
    }
}

/// A point reflector seen from the transmitter.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Reflector {
    pub range_m: f64,
    /// From broadside, positive towards +x.
    pub bearing_rad: f64,
    /// Echo amplitude (LSB) on axis at 1 m out and 1 m back, before absorption.
    pub strength: f64,
}

/// The reflectors of one ping.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Scene {
    pub reflectors: Vec<Reflector>,
}

/// What a render produced besides the samples.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct RenderStats {
    /// Samples that hit a rail.
    pub clipped_samples: usize,
}

/// Oversampling of the stored pulse relative to the ADC rate (delay interpolation).
const FINE: usize = 8;

/// A rendered array with its drawn mismatch and preallocated scratch.
#[derive(Debug, Clone)]
pub struct SonarSim {
    config: SonarConfig,
    positions_m: Vec<f64>,
    gains: Vec<f64>,
    phase_delays_s: Vec<f64>,
    crosstalk_gains: Vec<f64>,
    /// Transmit-receive pulse at `FINE * sample_rate`, peak 1, starting at t = 0.
    pulse_fine: Vec<f64>,
    /// Sum of squares of the pulse at the ADC rate (energy of a unit echo, LSB^2).
    pulse_energy: f64,
    c_m_per_s: f64,
    absorption_db_per_m: f64,
    /// The noise-free frame (channel-major, LSB) of the reflectors in `clean_for`, in `f32`
    /// (1e-4 LSB at full scale, far below the noise).
    clean: Vec<f32>,
    /// The reflectors `clean` holds (none yet while `clean_valid` is false), with room for
    /// [`SCENE_CAPACITY`] of them so that a scene change allocates nothing.
    clean_for: Vec<Reflector>,
    clean_valid: bool,
    /// One channel's noise-free signal in `f64` while it is summed.
    scratch: Vec<f64>,
}

/// Reflectors a scene may have before a change of scene allocates.
const SCENE_CAPACITY: usize = 32;
/// Gaussian draws per block of [`NoiseLanes::fill_normal`].
const NOISE_BLOCK: usize = 256;
/// Independent generators side by side (one SIMD register of 32-bit lanes on AVX2).
const LANES: usize = 8;

/// The sonar's noise: eight xoshiro128++ generators (Blackman and Vigna) side by side, their
/// states filled from a 64-bit seed by SplitMix64, turned into standard normal draws by the
/// Box-Muller transform in `f32`. Branch-free, so the compiler vectorises it: a draw costs a
/// fraction of a nanosecond. The radius `sqrt(-2 ln u1)` is taken from a uniform with 31 bits
/// (tails to 6.6 sigma); `ln`, `sin` and `cos` are polynomials good to the `f32` rounding.
#[derive(Debug, Clone)]
struct NoiseLanes {
    s: [[u32; LANES]; 4],
}

impl NoiseLanes {
    fn new(seed: u64) -> Self {
        let mut x = seed;
        let mut next = || {
            x = x.wrapping_add(0x9E37_79B9_7F4A_7C15);
            let mut z = x;
            z = (z ^ (z >> 30)).wrapping_mul(0xBF58_476D_1CE4_E5B9);
            z = (z ^ (z >> 27)).wrapping_mul(0x94D0_49BB_1331_11EB);
            z ^ (z >> 31)
        };
        // Lane by lane, two SplitMix64 outputs give its four words (the last odd: never all zero).
        let lanes: [[u32; 4]; LANES] = std::array::from_fn(|_| {
            let (a, b) = (next(), next());
            [a as u32, (a >> 32) as u32, b as u32, (b >> 32) as u32 | 1]
        });
        NoiseLanes {
            s: std::array::from_fn(|w| std::array::from_fn(|l| lanes[l][w])),
        }
    }

    /// One output of every lane.
    #[inline(always)]
    fn next(&mut self) -> [u32; LANES] {
        let [s0, s1, s2, s3] = &mut self.s;
        let mut out = [0u32; LANES];
        for l in 0..LANES {
            out[l] = s0[l].wrapping_add(s3[l]).rotate_left(7).wrapping_add(s0[l]);
            let t = s1[l] << 9;
            s2[l] ^= s0[l];
            s3[l] ^= s1[l];
            s1[l] ^= s2[l];
            s0[l] ^= s3[l];
            s2[l] ^= t;
            s3[l] = s3[l].rotate_left(11);
        }
        out
    }

    /// Fills `z` with independent standard normal draws.
    #[inline(always)]
    fn fill_normal(&mut self, z: &mut [f32; NOISE_BLOCK]) {
        for pair in z.chunks_exact_mut(2 * LANES) {
            let a = self.next();
            let b = self.next();
            let (z0, z1) = pair.split_at_mut(LANES);
            for l in 0..LANES {
                // u1 in (0, 1]: the radius; b's top two bits the quadrant, the rest the angle.
                let u1 = ((a[l] >> 1) as i32 as f32 + 0.5) * (1.0 / 2_147_483_648.0);
                let r = (-2.0 * ln_f32(u1)).max(0.0).sqrt();
                let quadrant = b[l] >> 30;
                let frac = (b[l] & 0x3FFF_FFFF) as i32 as f32 * (1.0 / 1_073_741_824.0);
                let (s, c) = sin_cos_quarter(frac);
                let odd = (quadrant & 1) as f32;
                let sign = 1.0 - (quadrant >> 1) as f32 * 2.0;
                // Rotation by quadrant * pi / 2: (c, s), (-s, c), (-c, -s), (s, -c).
                z0[l] = sign * (c * (1.0 - odd) - s * odd) * r;
                z1[l] = sign * (s * (1.0 - odd) + c * odd) * r;
            }
        }
    }
}

/// Natural logarithm of a positive normal `f32`: exponent and mantissa in [sqrt(1/2), sqrt(2)),
/// `ln m = 2 atanh((m - 1) / (m + 1))` by its series to t^11 (error below 1e-9).
#[inline(always)]
fn ln_f32(x: f32) -> f32 {
    let bits = x.to_bits();
    let mut e = ((bits >> 23) & 0xFF) as i32 - 127;
    let mut m = f32::from_bits((bits & 0x007F_FFFF) | 0x3F80_0000);
    let big = (m > std::f32::consts::SQRT_2) as i32;
    m *= 1.0 - 0.5 * big as f32;
    e += big;
    let t = (m - 1.0) / (m + 1.0);
    let t2 = t * t;
    let series =
        1.0 + t2 * (1.0 / 3.0 + t2 * (1.0 / 5.0 + t2 * (1.0 / 7.0 + t2 * (1.0 / 9.0 + t2 / 11.0))));
    e as f32 * std::f32::consts::LN_2 + 2.0 * t * series
}

/// `sin` and `cos` of `frac * pi / 2` for `frac` in [0, 1): about the quarter's middle, Taylor
/// series to the ninth power (error below 1e-8), then rotated by pi / 4.
#[inline(always)]
fn sin_cos_quarter(frac: f32) -> (f32, f32) {
    let x = (frac - 0.5) * std::f32::consts::FRAC_PI_2;
    let x2 = x * x;
    let s = x * (1.0 - x2 / 6.0 * (1.0 - x2 / 20.0 * (1.0 - x2 / 42.0 * (1.0 - x2 / 72.0))));
    let c = 1.0 - x2 / 2.0 * (1.0 - x2 / 12.0 * (1.0 - x2 / 30.0 * (1.0 - x2 / 56.0)));
    let h = std::f32::consts::FRAC_1_SQRT_2;
    ((s + c) * h, (c - s) * h)
}

/// `out = quantise(clean + sigma z)` with fresh normal draws `z` from `rng`; the number of samples
/// that hit a rail. With AVX2 where the CPU has it (no fused multiply-add: the same bits).
fn noisy_frame(clean: &[f32], sigma: f32, rng: &mut NoiseLanes, out: &mut [i16]) -> usize {
    #[cfg(target_arch = "x86_64")]
    if std::arch::is_x86_feature_detected!("avx2") {
        // SAFETY: the CPU has AVX2 (checked above), all this function requires.
        return unsafe { noisy_frame_avx2(clean, sigma, rng, out) };
    }
    noisy_frame_lanes(clean, sigma, rng, out)
}

/// [`noisy_frame`] compiled for AVX2.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
unsafe fn noisy_frame_avx2(
    clean: &[f32],
    sigma: f32,
    rng: &mut NoiseLanes,
    out: &mut [i16],
) -> usize {
    noisy_frame_lanes(clean, sigma, rng, out)
}

#[inline(always)]
fn noisy_frame_lanes(clean: &[f32], sigma: f32, rng: &mut NoiseLanes, out: &mut [i16]) -> usize {
    let mut clipped = 0;
    let mut z = [0f32; NOISE_BLOCK];
    for (o, v) in out.chunks_mut(NOISE_BLOCK).zip(clean.chunks(NOISE_BLOCK)) {
        rng.fill_normal(&mut z);
        for ((o, v), z) in o.iter_mut().zip(v).zip(&z) {
            // Rounded half away from zero, clipped to the rails; branch-free, since the noise
            // makes every branch on the value unpredictable. `max` and `min` map NaN to a rail.
            #[allow(clippy::manual_clamp)]
            let c = (v + sigma * z).max(-4096.0).min(4096.0);
            // SAFETY: |c| + 0.5 is finite and within 4096.5, well inside i32.
            let t: i32 = unsafe { (c.abs() + 0.5).to_int_unchecked() };
            let q = if c < 0.0 { -t } else { t };
            let k = q.clamp(ADC_MIN as i32, ADC_MAX as i32);
            clipped += (k != q) as usize;
            *o = k as i16;
        }
    }
    clipped
}

/// Second-order resonator `(w/Q) s / (s^2 + (w/Q) s + w^2)` (unit gain at resonance),
/// bilinear-transformed with prewarping at `fs`, applied in place.
fn resonate(x: &mut [f64], f_res_hz: f64, q: f64, fs_hz: f64) {
    let w = 2.0 * PI * f_res_hz;
    let k = w / (PI * f_res_hz / fs_hz).tan();
    let a = w / q;
    let d = k * k + a * k + w * w;
    let b0 = a * k / d;
    let b2 = -b0;
    let a1 = (2.0 * w * w - 2.0 * k * k) / d;
    let a2 = (k * k - a * k + w * w) / d;
    let (mut x1, mut x2, mut y1, mut y2) = (0.0, 0.0, 0.0, 0.0);
    for v in x.iter_mut() {
        let x0 = *v;
        let y0 = b0 * x0 + b2 * x2 - a1 * y1 - a2 * y2;
        x2 = x1;
        x1 = x0;
        y2 = y1;
        y1 = y0;
        *v = y0;
    }
}

/// The transmit-receive pulse sampled at `fs_hz`, starting at the start of the drive, normalised
/// to peak 1 and cut where its envelope has fallen below 1e-4 of the peak.
pub fn transmit_receive_pulse(
    excitation: &Excitation,
    carrier_hz: f64,
    fs_hz: f64,
) -> Result<Vec<f64>, SimError> {
    match *excitation {
        Excitation::Burst { cycles, q } => {
            if cycles == 0 || cycles > 1000 || !(q.is_finite() && q > 0.5 && q < 1000.0) {
                return Err(SimError::SonarExcitation(format!(
                    "burst of {cycles} cycles with Q {q} is out of range"
                )));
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
            resonate(&mut x, carrier_hz, q, fs_hz);
            resonate(&mut x, carrier_hz, q, fs_hz);
            normalise_and_trim(x)
        }
        Excitation::Chirp {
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
                return Err(SimError::SonarExcitation(
                    "chirp frequencies or duration out of range".into(),
                ));
            }
            let n = (duration_s * fs_hz).ceil() as usize;
            let rate = (end_hz - start_hz) / duration_s;
            let taper = 0.1 * duration_s;
            let x = (0..n)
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
                .collect();
            normalise_and_trim(x)
        }
    }
}

fn normalise_and_trim(mut x: Vec<f64>) -> Result<Vec<f64>, SimError> {
    let peak = x.iter().fold(0.0f64, |m, v| m.max(v.abs()));
    if !(peak > 0.0 && peak.is_finite()) {
        return Err(SimError::SonarExcitation("pulse is empty".into()));
    }
    x.iter_mut().for_each(|v| *v /= peak);
    let last = x.iter().rposition(|v| v.abs() > 1e-4).unwrap_or(0);
    x.truncate(last + 2);
    Ok(x)
}

fn finite_positive(v: f64) -> bool {
    v.is_finite() && v > 0.0
}

impl SonarSim {
    /// Checks the configuration, draws the array mismatch from the seed and preallocates.
    pub fn new(config: SonarConfig) -> Result<Self, SimError> {
        let positions_m = config.geometry.positions_m()?;
        if !finite_positive(config.carrier_hz)
            || !finite_positive(config.sample_rate_hz)
            || config.carrier_hz * 2.5 > config.sample_rate_hz
        {
            return Err(SimError::SonarConfig(
                "need carrier > 0 and sample rate > 2.5 carrier".into(),
            ));
        }
        if config.samples_per_channel < 1000 || config.samples_per_channel > 1 << 20 {
            return Err(SimError::SonarConfig(format!(
                "{} samples per channel is out of range",
                config.samples_per_channel
            )));
        }
        let air_ok = config.temperature_c > -50.0
            && config.temperature_c < 60.0
            && (0.0..=100.0).contains(&config.relative_humidity_pct)
            && config.pressure_pa > 50_000.0
            && config.pressure_pa < 120_000.0;
        if !air_ok {
            return Err(SimError::SonarConfig(
                "temperature, humidity or pressure out of range".into(),
            ));
        }
        let nonneg = [
            config.element_radius_m,
            config.transmitter_radius_m,
            config.gain_mismatch_rms,
            config.phase_mismatch_rms_rad,
            config.noise_rms_lsb,
            config.crosstalk_peak_lsb,
        ];
        if nonneg.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || config.gain_mismatch_rms > 0.5 {
            return Err(SimError::SonarConfig(
                "radii, mismatch, noise and crosstalk must be finite, >= 0 (gain mismatch <= 0.5)"
                    .into(),
            ));
        }
        let pulse_fine = transmit_receive_pulse(
            &config.excitation,
            config.carrier_hz,
            config.sample_rate_hz * FINE as f64,
        )?;
        let pulse_energy: f64 = pulse_fine.iter().step_by(FINE).map(|v| v * v).sum();
        let mut rng = ChaCha8Rng::seed_from_u64(config.seed);
        let n = positions_m.len();
        let w0 = 2.0 * PI * config.carrier_hz;
        let mut gains = Vec::with_capacity(n);
        let mut phase_delays_s = Vec::with_capacity(n);
        let mut crosstalk_gains = Vec::with_capacity(n);
        for _ in 0..n {
            let g: f64 = rng.sample(StandardNormal);
            let p: f64 = rng.sample(StandardNormal);
            let x: f64 = rng.random_range(0.8..1.2);
            gains.push((1.0 + config.gain_mismatch_rms * g).max(0.05));
            phase_delays_s.push(config.phase_mismatch_rms_rad * p / w0);
            crosstalk_gains.push(x);
        }
        let c_m_per_s = config.speed_of_sound_m_per_s();
        let absorption_db_per_m = config.absorption_db_per_m();
        let clean = vec![0.0; n * config.samples_per_channel];
        let scratch = vec![0.0; config.samples_per_channel];
        Ok(SonarSim {
            config,
            positions_m,
            gains,
            phase_delays_s,
            crosstalk_gains,
            pulse_fine,
            pulse_energy,
            c_m_per_s,
            absorption_db_per_m,
            clean,
            clean_for: Vec::with_capacity(SCENE_CAPACITY),
            clean_valid: false,
            scratch,
        })
    }

    pub fn config(&self) -> &SonarConfig {
        &self.config
    }
    pub fn channels(&self) -> usize {
        self.positions_m.len()
    }
    pub fn samples_per_channel(&self) -> usize {
        self.config.samples_per_channel
    }
    /// `channels * samples_per_channel`: the length `render` needs.
    pub fn frame_len(&self) -> usize {
        self.channels() * self.config.samples_per_channel
    }
    pub fn element_positions_m(&self) -> &[f64] {
        &self.positions_m
    }
    /// The drawn per-channel gains (1 = nominal).
    pub fn channel_gains(&self) -> &[f64] {
        &self.gains
    }
    /// The transmit-receive pulse at the ADC rate (peak 1), as a calibration would measure it.
    pub fn pulse(&self) -> Vec<f64> {
        self.pulse_fine.iter().step_by(FINE).copied().collect()
    }

    /// Echo delay of `reflector` at `channel` (transmitter to reflector to element), seconds,
    /// without the channel's phase mismatch.
    pub fn echo_delay_s(&self, reflector: &Reflector, channel: usize) -> f64 {
        let (rx, ry) = (
            reflector.range_m * reflector.bearing_rad.sin(),
            reflector.range_m * reflector.bearing_rad.cos(),
        );
        let x = self.positions_m.get(channel).copied().unwrap_or(0.0);
        let back = ((rx - x) * (rx - x) + ry * ry).sqrt();
        (reflector.range_m + back) / self.c_m_per_s
    }

    /// Peak echo amplitude (LSB, before the ADC) of `reflector` at `channel`.
    pub fn echo_amplitude_lsb(&self, reflector: &Reflector, channel: usize) -> f64 {
        let (rx, ry) = (
            reflector.range_m * reflector.bearing_rad.sin(),
            reflector.range_m * reflector.bearing_rad.cos(),
        );
        let x = self.positions_m.get(channel).copied().unwrap_or(0.0);
        let back = ((rx - x) * (rx - x) + ry * ry).sqrt();
        let k = 2.0 * PI * self.config.carrier_hz / self.c_m_per_s;
        let arrival = (rx - x).atan2(ry);
        let d_tx = piston_directivity(k, self.config.transmitter_radius_m, reflector.bearing_rad);
        let d_rx = piston_directivity(k, self.config.element_radius_m, arrival);
        let spread = 1.0 / (reflector.range_m * back).max(1e-6);
        let absorb = 10f64.powf(-self.absorption_db_per_m * (reflector.range_m + back) / 20.0);
        reflector.strength
            * self.gains.get(channel).copied().unwrap_or(1.0)
            * d_tx
            * d_rx
            * spread
            * absorb
    }

    /// Mean over channels of the echo energy `sum_k s_n[k]^2` (LSB^2) of one reflector.
    pub fn mean_echo_energy_lsb2(&self, reflector: &Reflector) -> f64 {
        let n = self.channels();
        (0..n)
            .map(|ch| self.echo_amplitude_lsb(reflector, ch).powi(2))
            .sum::<f64>()
            / n as f64
            * self.pulse_energy
    }

    /// Renders ping `ping` of `scene` into `out` (channel-major, `frame_len()` samples).
    pub fn render(
        &mut self,
        scene: &Scene,
        ping: u64,
        out: &mut [i16],
    ) -> Result<RenderStats, SimError> {
        if out.len() != self.frame_len() {
            return Err(SimError::FrameSize {
                got: out.len(),
                expected: self.frame_len(),
            });
        }
        for r in &scene.reflectors {
            let ok = r.range_m.is_finite()
                && r.range_m > 0.01
                && r.range_m < 100.0
                && r.bearing_rad.is_finite()
                && r.bearing_rad.abs() < PI / 2.0
                && r.strength.is_finite();
            if !ok {
                return Err(SimError::ReflectorOutOfRange(*r));
            }
        }
        if !self.clean_valid || self.clean_for != scene.reflectors {
            self.render_clean(scene);
        }
        let mut rng =
            NoiseLanes::new(self.config.seed ^ ping.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5EED);
        let sigma = self.config.noise_rms_lsb as f32;
        let clipped = noisy_frame(&self.clean, sigma, &mut rng, out);
        Ok(RenderStats {
            clipped_samples: clipped,
        })
    }

    /// The noise-free frame of `scene` (crosstalk and echoes, LSB) into `clean`.
    fn render_clean(&mut self, scene: &Scene) {
        let ns = self.config.samples_per_channel;
        let fine_fs = self.config.sample_rate_hz * FINE as f64;
        let mut buf = std::mem::take(&mut self.scratch);
        let mut clean = std::mem::take(&mut self.clean);
        for (ch, dst) in clean.chunks_exact_mut(ns).enumerate() {
            buf.iter_mut().for_each(|v| *v = 0.0);
            let xt = self.config.crosstalk_peak_lsb * self.crosstalk_gains[ch];
            if xt > 0.0 {
                self.add_pulse(&mut buf, 0.0, xt, fine_fs);
            }
            for r in &scene.reflectors {
                let tau = self.echo_delay_s(r, ch) + self.phase_delays_s[ch];
                let a = self.echo_amplitude_lsb(r, ch);
                self.add_pulse(&mut buf, tau, a, fine_fs);
            }
            for (d, v) in dst.iter_mut().zip(&buf) {
                *d = *v as f32;
            }
        }
        self.clean = clean;
        self.scratch = buf;
        self.clean_for.clear();
        self.clean_for.extend_from_slice(&scene.reflectors);
        self.clean_valid = true;
    }

    /// Adds `amplitude * pulse(t - delay)` to `buf` (linear interpolation of the fine pulse).
    fn add_pulse(&self, buf: &mut [f64], delay_s: f64, amplitude: f64, fine_fs: f64) {
        let fs = self.config.sample_rate_hz;
        let len = self.pulse_fine.len();
        let first = (delay_s * fs).ceil().max(0.0) as usize;
        let last = (((delay_s + len as f64 / fine_fs) * fs).floor() as usize).min(buf.len());
        for (k, v) in buf.iter_mut().enumerate().take(last).skip(first) {
            let pos = (k as f64 / fs - delay_s) * fine_fs;
            if pos < 0.0 {
                continue;
            }
            let i = pos.floor() as usize;
            if i + 1 >= len {
                break;
            }
            let f = pos - i as f64;
            *v += amplitude * (self.pulse_fine[i] * (1.0 - f) + self.pulse_fine[i + 1] * f);
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn quiet() -> SonarConfig {
        SonarConfig {
            noise_rms_lsb: 0.0,
            crosstalk_peak_lsb: 0.0,
            gain_mismatch_rms: 0.0,
            phase_mismatch_rms_rad: 0.0,
            ..SonarConfig::default()
        }
    }

    #[test]
    fn echo_delay_matches_hand_geometry() {
        // Element 0 of 16 at 2 lambda: x = -7.5 * 2 * 343.2146/40000 = -0.128705 m; reflector at
        // 2 m, 30 deg: (1.0, 1.732051); back path sqrt(1.128705^2 + 1.732051^2) = 2.067360 m.
        let sim = SonarSim::new(quiet()).unwrap();
        let c = speed_of_sound_m_per_s(20.0);
        assert!((c - 343.2146).abs() < 1e-3, "c = {c}");
        let x0 = sim.element_positions_m()[0];
        assert!((x0 + 7.5 * 2.0 * c / 40_000.0).abs() < 1e-12);
        let r = Reflector {
            range_m: 2.0,
            bearing_rad: 30f64.to_radians(),
            strength: 1.0,
        };
        let hand_back = ((1.0 - x0).powi(2) + 3f64.sqrt().powi(2)).sqrt();
        assert!((hand_back - 2.067360).abs() < 2e-6, "back {hand_back}");
        let tau = sim.echo_delay_s(&r, 0);
        assert!((tau - (2.0 + 2.067360) / c).abs() < 1e-8, "tau {tau}");
        // The last element is closer to the reflector.
        assert!(sim.echo_delay_s(&r, 15) < tau);
    }

    #[test]
    fn absorption_matches_iso_9613_reference_values() {
        // ISO 9613-2 Table 2 (computed from ISO 9613-1 at exact mid-band frequencies), dB/km:
        // 20 C, 70% RH and 10 C, 70% RH.
        let bands = [
            1000.0,
            1000.0 * 10f64.powf(0.3),
            1000.0 * 10f64.powf(0.6),
            1000.0 * 10f64.powf(0.9),
        ];
        let rows = [
            (20.0, [5.0, 9.0, 22.9, 76.6]),
            (10.0, [3.7, 9.7, 32.8, 117.0]),
        ];
        for (t, vals) in rows {
            for (f, want) in bands.iter().zip(vals) {
                let got = air_absorption_db_per_m(*f, t, 70.0, 101_325.0) * 1000.0;
                assert!(
                    (got - want).abs() <= 0.06 + 0.005 * want,
                    "{t} C {f} Hz: {got} dB/km vs {want}"
                );
            }
        }
        let a40 = air_absorption_db_per_m(40_000.0, 20.0, 50.0, 101_325.0);
        assert!((a40 - 1.32).abs() < 0.03, "40 kHz: {a40} dB/m");
    }

    #[test]
    fn render_is_reproducible_from_the_seed() {
        let scene = Scene {
            reflectors: vec![Reflector {
                range_m: 1.5,
                bearing_rad: 0.3,
                strength: 3000.0,
            }],
        };
        let mut a = SonarSim::new(SonarConfig::default()).unwrap();
        let mut b = SonarSim::new(SonarConfig::default()).unwrap();
        let mut fa = vec![0i16; a.frame_len()];
        let mut fb = vec![0i16; b.frame_len()];
        a.render(&scene, 7, &mut fa).unwrap();
        b.render(&scene, 3, &mut fb).unwrap();
        assert_ne!(fa, fb, "different pings must differ");
        b.render(&scene, 7, &mut fb).unwrap();
        assert_eq!(fa, fb);
        let mut c = SonarSim::new(SonarConfig {
            seed: 2,
            ..SonarConfig::default()
        })
        .unwrap();
        c.render(&scene, 7, &mut fb).unwrap();
        assert_ne!(fa, fb, "different seeds must differ");
    }

    /// The noise-free part is kept per scene: a scene rendered after another gives the frame a
    /// fresh simulator gives, and a changed scene a different frame.
    #[test]
    fn clean_signal_follows_the_scene() {
        let a = Scene {
            reflectors: vec![Reflector {
                range_m: 1.5,
                bearing_rad: 0.3,
                strength: 3000.0,
            }],
        };
        let mut b = a.clone();
        b.reflectors.push(Reflector {
            range_m: 2.5,
            bearing_rad: -0.2,
            strength: 2000.0,
        });
        let fresh = |scene: &Scene| {
            let mut sim = SonarSim::new(SonarConfig::default()).unwrap();
            let mut f = vec![0i16; sim.frame_len()];
            sim.render(scene, 5, &mut f).unwrap();
            f
        };
        let mut sim = SonarSim::new(SonarConfig::default()).unwrap();
        let mut f = vec![0i16; sim.frame_len()];
        for scene in [&a, &b, &a, &Scene::default(), &b] {
            sim.render(scene, 5, &mut f).unwrap();
            assert!(f == fresh(scene), "{} reflectors", scene.reflectors.len());
        }
        assert!(fresh(&a) != fresh(&b));
    }

    /// The ADC noise is white Gaussian of the configured RMS: moments, tails and correlations
    /// of noise-only frames (rounded to LSB: variance sigma^2 + 1/12).
    #[test]
    fn noise_is_white_gaussian_of_the_configured_rms() {
        let sigma = 4.0;
        let mut sim = SonarSim::new(SonarConfig {
            crosstalk_peak_lsb: 0.0,
            noise_rms_lsb: sigma,
            ..SonarConfig::default()
        })
        .unwrap();
        let mut f = vec![0i16; sim.frame_len()];
        let mut x = Vec::new();
        for ping in 0..4 {
            sim.render(&Scene::default(), ping, &mut f).unwrap();
            x.extend(f.iter().map(|v| *v as f64));
        }
        let n = x.len() as f64;
        let mean = x.iter().sum::<f64>() / n;
        let var = x.iter().map(|v| (v - mean).powi(2)).sum::<f64>() / n;
        let kurt = x.iter().map(|v| (v - mean).powi(4)).sum::<f64>() / n / (var * var);
        let want_var = sigma * sigma + 1.0 / 12.0;
        assert!(mean.abs() < 0.02, "mean {mean}");
        assert!(
            (var / want_var - 1.0).abs() < 0.01,
            "variance {var}, want {want_var}"
        );
        assert!((kurt - 3.0).abs() < 0.03, "kurtosis {kurt}");
        // |x| >= 16 LSB: |z| >= 3.875, probability 1.07e-4 (about 100 of 934 400 samples).
        let tail = x.iter().filter(|v| v.abs() >= 16.0).count() as f64;
        let want = 1.066e-4 * n;
        assert!(
            (tail - want).abs() < 4.0 * want.sqrt(),
            "{tail} beyond 3.9 sigma, want {want:.0}"
        );
        for lag in [1, 2, 8, 16, 256] {
            let c = x.windows(lag + 1).map(|w| w[0] * w[lag]).sum::<f64>() / (n * var);
            assert!(c.abs() < 5.0 / n.sqrt(), "correlation {c} at lag {lag}");
        }
    }

    #[test]
    fn noise_transcendentals_are_good_to_f32_rounding() {
        for k in 1..=2000 {
            let u = (k as f32 / 2000.0).powi(7);
            let want = (u as f64).ln();
            let got = ln_f32(u) as f64;
            assert!(
                (got - want).abs() <= 3e-7 * want.abs().max(1.0),
                "ln {u}: {got} vs {want}"
            );
            let frac = k as f32 / 2001.0;
            let (s, c) = sin_cos_quarter(frac);
            let a = frac as f64 * std::f64::consts::FRAC_PI_2;
            assert!((s as f64 - a.sin()).abs() < 3e-7, "sin {a}");
            assert!((c as f64 - a.cos()).abs() < 3e-7, "cos {a}");
        }
        assert_eq!(ln_f32(1.0), 0.0);
    }

    #[test]
    fn echo_lands_at_its_delay_with_its_amplitude() {
        let mut sim = SonarSim::new(quiet()).unwrap();
        let r = Reflector {
            range_m: 1.0,
            bearing_rad: 0.0,
            strength: 1500.0,
        };
        let mut f = vec![0i16; sim.frame_len()];
        sim.render(
            &Scene {
                reflectors: vec![r],
            },
            0,
            &mut f,
        )
        .unwrap();
        let ns = sim.samples_per_channel();
        let pulse = sim.pulse();
        for ch in [0, 8] {
            let chan = &f[ch * ns..(ch + 1) * ns];
            let tau = sim.echo_delay_s(&r, ch) * SAMPLE_RATE_HZ;
            let a = sim.echo_amplitude_lsb(&r, ch);
            assert!(a > 100.0);
            let mut worst = 0.0f64;
            for (k, v) in chan
                .iter()
                .enumerate()
                .skip(tau.ceil() as usize)
                .take(pulse.len() - 2)
            {
                let pos = k as f64 - tau;
                let i = pos.floor() as usize;
                let fr = pos - i as f64;
                let want = a * (pulse[i] * (1.0 - fr) + pulse[i + 1] * fr);
                worst = worst.max((*v as f64 - want).abs());
            }
            // Linear interpolation at 12.5 samples a cycle is good to about 3%.
            assert!(
                worst < 0.04 * a + 1.0,
                "ch {ch}: worst deviation {worst} LSB of {a}"
            );
            let before = &chan[..tau.floor() as usize];
            assert!(
                before.iter().all(|v| *v == 0),
                "ch {ch}: signal before the echo"
            );
        }
    }

    #[test]
    fn clipping_and_crosstalk() {
        let mut sim = SonarSim::new(SonarConfig {
            crosstalk_peak_lsb: 5000.0,
            noise_rms_lsb: 0.0,
            ..SonarConfig::default()
        })
        .unwrap();
        let mut f = vec![0i16; sim.frame_len()];
        let stats = sim.render(&Scene::default(), 0, &mut f).unwrap();
        assert!(stats.clipped_samples > 0);
        assert!(f.iter().all(|v| (ADC_MIN..=ADC_MAX).contains(v)));
        assert!(
            f[..1000].iter().any(|v| *v == ADC_MAX || *v == ADC_MIN),
            "crosstalk must clip"
        );
        assert!(
            f[3000..SAMPLES_PER_CHANNEL].iter().all(|v| *v == 0),
            "crosstalk must die out"
        );
    }

    #[test]
    fn bad_input_is_an_error() {
        assert!(SonarSim::new(SonarConfig {
            geometry: Geometry::Uniform {
                count: 1,
                spacing_m: 0.01
            },
            ..SonarConfig::default()
        })
        .is_err());
        assert!(SonarSim::new(SonarConfig {
            noise_rms_lsb: f64::NAN,
            ..SonarConfig::default()
        })
        .is_err());
        let mut sim = SonarSim::new(SonarConfig::default()).unwrap();
        let mut short = vec![0i16; 10];
        assert!(sim.render(&Scene::default(), 0, &mut short).is_err());
        let mut f = vec![0i16; sim.frame_len()];
        let bad = Scene {
            reflectors: vec![Reflector {
                range_m: -1.0,
                bearing_rad: 0.0,
                strength: 1.0,
            }],
        };
        assert!(sim.render(&bad, 0, &mut f).is_err());
    }

    #[test]
    fn directivity_and_vernier() {
        let k = 2.0 * PI / 0.008575;
        assert!((piston_directivity(k, 0.003, 0.0) - 1.0).abs() < 1e-12);
        let d60 = piston_directivity(k, 0.003, 60f64.to_radians());
        assert!(d60 > 0.4 && d60 < 0.8, "{d60}");
        assert!((bessel_j1(1.0) - 0.440_050_585_744_933_5).abs() < 1e-12);
        let p = Geometry::Vernier {
            count: 4,
            spacing_a_m: 0.02,
            spacing_b_m: 0.03,
        }
        .positions_m()
        .unwrap();
        assert!((p[1] - p[0] - 0.02).abs() < 1e-12 && (p[2] - p[1] - 0.03).abs() < 1e-12);
        assert!((p[0] + p[3]).abs() < 1e-12);
    }
}
