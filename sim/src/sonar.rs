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
//! * for every reflecting [`Surface`] (the ground under the array, walls) the same echo along
//!   the image-source paths: out via the surface, back via the surface, or both, each bounce
//!   scaling the amplitude by the surface's reflection coefficient, with the spreading,
//!   absorption and directivity of the path's own length and directions (first-order images on
//!   each leg; two bounces on one leg are not rendered);
//! * ambient noise: white Gaussian noise through a resonator at `ambient_noise_centre_hz` of
//!   quality `ambient_noise_q` (the acoustic background as the resonant receiver passes it),
//!   of RMS `ambient_noise_rms_lsb`, independent per channel;
//! * white Gaussian noise, then rounding to 12 bits with clipping at -2048 / +2047.
//!
//! Reflectors and the array lie in one horizontal plane, `z = 0`, with `z` up; a ground surface
//! `h` below the array is the plane `z = -h`.
//!
//! The air: its true temperature drifts over a run, `temperature_c + temperature_drift_c
//! sin(2 pi t / temperature_drift_period_s)` at `t = ping / ping_rate_hz`, in steps of
//! [`AIR_STEP_C`], and the echoes of a ping are rendered with the speed of sound and the
//! absorption of that temperature ([`rtcd_hal::air`]). The array's temperature sensor reports it
//! with a calibration error drawn once, uniform in `+-temperature_sensor_accuracy_c`, plus a
//! reading noise of RMS `temperature_sensor_noise_c`; [`SonarSim::render`] returns both, the
//! measured one to go out with the frame.
//!
//! The transmit waveform and its transmit-receive pulse are [`rtcd_hal::sonar_waveform`]'s, the
//! definition the beam former builds its replica from.
//!
//! The array mismatch and the sensor's calibration error are drawn once from the seed in
//! [`SonarSim::new`]; the noise of ping `k` from `(seed, k)`, so a ping renders the same whatever
//! was rendered before it.
//!
//! The noise-free part of a frame (crosstalk and echoes) depends on the scene and the air
//! temperature alone: it is rendered when either changes and kept; each ping draws fresh noise on
//! top of it, from a vectorised generator (`NoiseLanes`) because a frame takes 233 600 Gaussian
//! draws.
//!
//! Pure code: no threads, no I/O, no clocks; [`SonarSim::render`] writes into the caller's
//! buffer (channel-major `[channel][sample]`) and allocates nothing (a scene of more than 32
//! reflectors excepted).

use crate::SimError;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rand_distr::StandardNormal;
pub use rtcd_hal::air::{air_absorption_db_per_m, speed_of_sound_m_per_s};
pub use rtcd_hal::sonar_waveform::{Waveform as Excitation, CARRIER_HZ, DEFAULT_WAVEFORM};
use std::f64::consts::PI;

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

/// The true air temperature's step, C: a ping's air is the drift rounded to it, a function of
/// the ping alone. A hundredth of a degree is a fifth of the temperature sensor's reading noise
/// (0.05 C RMS) and a fiftieth of its calibration class; it moves a 3 m echo by 0.3 us (53 um of
/// range) on every channel alike, and it lets the noise-free frame be rendered once for many
/// pings (the drift's fastest is a step in 12 pings at the default 2 C over 600 s).
pub const AIR_STEP_C: f64 = 0.01;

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

/// A plane that reflects sound: the ground under the array or a wall.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Surface {
    /// A point of the plane (m; array centre at the origin, x along the array, y broadside,
    /// z up).
    pub point_m: [f64; 3],
    /// The plane's unit normal, pointing into the room.
    pub normal: [f64; 3],
    /// Amplitude reflection coefficient of one bounce (0..=1): 1 a hard, smooth surface.
    pub reflection: f64,
}

impl Surface {
    /// The ground `depth_m` below the array.
    pub fn ground(depth_m: f64, reflection: f64) -> Self {
        Surface {
            point_m: [0.0, 0.0, -depth_m],
            normal: [0.0, 0.0, 1.0],
            reflection,
        }
    }

    /// A wall parallel to the broadside direction at `x = x_m` (a side wall), facing the array.
    pub fn side_wall(x_m: f64, reflection: f64) -> Self {
        Surface {
            point_m: [x_m, 0.0, 0.0],
            normal: [-x_m.signum(), 0.0, 0.0],
            reflection,
        }
    }

    /// A wall facing the array across broadside at `y = y_m` (behind the reflectors).
    pub fn back_wall(y_m: f64, reflection: f64) -> Self {
        Surface {
            point_m: [0.0, y_m, 0.0],
            normal: [0.0, -1.0, 0.0],
            reflection,
        }
    }

    /// Signed distance of `p` from the plane, positive on the room side.
    pub fn height_of(&self, p: [f64; 3]) -> f64 {
        dot(sub(p, self.point_m), self.normal)
    }

    /// The mirror image of `p` in the plane.
    pub fn image_of(&self, p: [f64; 3]) -> [f64; 3] {
        let h = self.height_of(p);
        [
            p[0] - 2.0 * h * self.normal[0],
            p[1] - 2.0 * h * self.normal[1],
            p[2] - 2.0 * h * self.normal[2],
        ]
    }

    /// Where the specular path from `a` to `b` meets the plane (both on the room side).
    pub fn reflection_point(&self, a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
        let bi = self.image_of(b);
        let (ha, hb) = (self.height_of(a), self.height_of(b));
        let f = ha / (ha + hb);
        [
            a[0] + f * (bi[0] - a[0]),
            a[1] + f * (bi[1] - a[1]),
            a[2] + f * (bi[2] - a[2]),
        ]
    }
}

fn sub(a: [f64; 3], b: [f64; 3]) -> [f64; 3] {
    [a[0] - b[0], a[1] - b[1], a[2] - b[2]]
}
fn dot(a: [f64; 3], b: [f64; 3]) -> f64 {
    a[0] * b[0] + a[1] * b[1] + a[2] * b[2]
}
fn norm(a: [f64; 3]) -> f64 {
    dot(a, a).sqrt()
}
/// Angle of direction `d` off the broadside axis (+y), rad.
fn off_axis_rad(d: [f64; 3]) -> f64 {
    (d[1] / norm(d).max(1e-300)).clamp(-1.0, 1.0).acos()
}

/// Most surfaces a simulated room may have.
pub const MAX_SURFACES: usize = 6;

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
    /// Reflecting planes (ground, walls); none: free field.
    pub surfaces: Vec<Surface>,
    /// RMS of the band-limited ambient noise at the ADC input, LSB (0: none).
    pub ambient_noise_rms_lsb: f64,
    /// Centre and quality factor of the ambient noise's band.
    pub ambient_noise_centre_hz: f64,
    pub ambient_noise_q: f64,
    /// Amplitude of the true air temperature's drift about `temperature_c`, C.
    pub temperature_drift_c: f64,
    /// Period of that drift, s.
    pub temperature_drift_period_s: f64,
    /// Pings per second (the drift's clock).
    pub ping_rate_hz: f64,
    /// The temperature sensor's calibration error is drawn uniform in +- this, C.
    pub temperature_sensor_accuracy_c: f64,
    /// RMS of the temperature sensor's reading noise, C.
    pub temperature_sensor_noise_c: f64,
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

    /// Speed of sound at the nominal (mean) temperature.
    pub fn speed_of_sound_m_per_s(&self) -> f64 {
        speed_of_sound_m_per_s(self.temperature_c)
    }

    /// True air temperature at ping `ping`, C: the drift in steps of [`AIR_STEP_C`].
    pub fn air_temperature_c(&self, ping: u64) -> f64 {
        if self.temperature_drift_c == 0.0 {
            return self.temperature_c;
        }
        let t_s = ping as f64 / self.ping_rate_hz;
        let drift_c =
            self.temperature_drift_c * (2.0 * PI * t_s / self.temperature_drift_period_s).sin();
        self.temperature_c + (drift_c / AIR_STEP_C).round() * AIR_STEP_C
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
            excitation: DEFAULT_WAVEFORM,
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
            surfaces: Vec::new(),
            ambient_noise_rms_lsb: 0.0,
            ambient_noise_centre_hz: CARRIER_HZ,
            ambient_noise_q: 5.0,
            temperature_drift_c: 2.0,
            temperature_drift_period_s: 600.0,
            ping_rate_hz: PING_RATE_HZ,
            temperature_sensor_accuracy_c: 0.5,
            temperature_sensor_noise_c: 0.05,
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
    /// The true air temperature the ping was rendered with, C.
    pub air_temperature_c: f64,
    /// What the array's temperature sensor reported for the ping, C.
    pub measured_air_temperature_c: f64,
}

/// One propagation path of a reflector's echo to one element.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct EchoPath {
    /// Transmitter to reflector to element, s (without the channel's phase mismatch).
    pub delay_s: f64,
    /// Peak amplitude, LSB (before the ADC).
    pub amplitude_lsb: f64,
    /// Path length, m.
    pub length_m: f64,
    /// Bounces on surfaces (0: the direct echo).
    pub bounces: u32,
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
    /// The air the echoes are rendered in: its temperature, speed of sound, absorption.
    air_temperature_c: f64,
    c_m_per_s: f64,
    absorption_db_per_m: f64,
    /// The temperature sensor's calibration error, C (drawn once).
    sensor_bias_c: f64,
    /// The noise-free frame (channel-major, LSB) of the reflectors in `clean_for`, in `f32`
    /// (1e-4 LSB at full scale, far below the noise).
    clean: Vec<f32>,
    /// The reflectors `clean` holds (none yet while `clean_valid` is false), with room for
    /// [`SCENE_CAPACITY`] of them so that a scene change allocates nothing.
    clean_for: Vec<Reflector>,
    clean_valid: bool,
    /// One channel's noise-free signal in `f64` while it is summed.
    scratch: Vec<f64>,
    /// The ambient noise's band and its input scale (output RMS per unit white input).
    ambient: Option<(Resonator, f32)>,
    /// The frame before quantisation when there is ambient noise (empty otherwise).
    ambient_frame: Vec<f32>,
    /// White draws warming the ambient resonator up before each channel.
    ambient_warm: Vec<f32>,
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

    /// One output of every lane; with `AVX2` from [`next_avx2`], the same bits in one register.
    #[inline(always)]
    fn next<const AVX2: bool>(&mut self) -> [u32; LANES] {
        #[cfg(target_arch = "x86_64")]
        if AVX2 {
            // SAFETY: `AVX2` is true only below `noisy_frame_avx2`, which runs where the CPU has
            // AVX2.
            return unsafe { next_avx2(&mut self.s) };
        }
        self.next_portable()
    }

    /// [`NoiseLanes::next`] lane by lane.
    #[inline(always)]
    fn next_portable(&mut self) -> [u32; LANES] {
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
    fn fill_normal<const AVX2: bool>(&mut self, z: &mut [f32; NOISE_BLOCK]) {
        for pair in z.chunks_exact_mut(2 * LANES) {
            let a = self.next::<AVX2>();
            let b = self.next::<AVX2>();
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

/// xoshiro128++'s step for the eight lanes at once (AVX2 has no vector rotate: two shifts and
/// an or). Compiled lane by lane the state went through scalar registers and the stack, the
/// largest part of a noisy frame.
#[cfg(target_arch = "x86_64")]
#[target_feature(enable = "avx2")]
#[inline]
unsafe fn next_avx2(s: &mut [[u32; LANES]; 4]) -> [u32; LANES] {
    use std::arch::x86_64::*;
    // SAFETY: each row of `s` is eight u32, one unaligned 256-bit load or store.
    let p = |w: usize| s[w].as_ptr() as *const __m256i;
    let (s0, s1, s2, s3) = (
        _mm256_loadu_si256(p(0)),
        _mm256_loadu_si256(p(1)),
        _mm256_loadu_si256(p(2)),
        _mm256_loadu_si256(p(3)),
    );
    let sum = _mm256_add_epi32(s0, s3);
    let rotated = _mm256_or_si256(_mm256_slli_epi32::<7>(sum), _mm256_srli_epi32::<25>(sum));
    let out = _mm256_add_epi32(rotated, s0);
    let t = _mm256_slli_epi32::<9>(s1);
    let s2 = _mm256_xor_si256(s2, s0);
    let s3 = _mm256_xor_si256(s3, s1);
    let s1 = _mm256_xor_si256(s1, s2);
    let s0 = _mm256_xor_si256(s0, s3);
    let s2 = _mm256_xor_si256(s2, t);
    let s3 = _mm256_or_si256(_mm256_slli_epi32::<11>(s3), _mm256_srli_epi32::<21>(s3));
    for (w, v) in [s0, s1, s2, s3].into_iter().enumerate() {
        _mm256_storeu_si256(s[w].as_mut_ptr() as *mut __m256i, v);
    }
    let mut o = [0u32; LANES];
    _mm256_storeu_si256(o.as_mut_ptr() as *mut __m256i, out);
    o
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
    let series = 1.0
        + t2 * (1.0 / 3.0
            + t2 * (1.0 / 5.0 + t2 * (1.0 / 7.0 + t2 * (1.0 / 9.0 + t2 * (1.0 / 11.0)))));
    e as f32 * std::f32::consts::LN_2 + 2.0 * t * series
}

/// `sin` and `cos` of `frac * pi / 2` for `frac` in [0, 1): about the quarter's middle, Taylor
/// series to the ninth power (error below 1e-8), then rotated by pi / 4.
#[inline(always)]
fn sin_cos_quarter(frac: f32) -> (f32, f32) {
    let x = (frac - 0.5) * std::f32::consts::FRAC_PI_2;
    let x2 = x * x;
    // The series' coefficients as products with their reciprocals: a vector division costs
    // about five multiplications, and there were eight of them a pair of draws.
    let s = x
        * (1.0
            - x2 * (1.0 / 6.0)
                * (1.0
                    - x2 * (1.0 / 20.0) * (1.0 - x2 * (1.0 / 42.0) * (1.0 - x2 * (1.0 / 72.0)))));
    let c = 1.0
        - x2 * 0.5
            * (1.0 - x2 * (1.0 / 12.0) * (1.0 - x2 * (1.0 / 30.0) * (1.0 - x2 * (1.0 / 56.0))));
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
    noisy_frame_lanes::<false>(clean, sigma, rng, out)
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
    noisy_frame_lanes::<true>(clean, sigma, rng, out)
}

#[inline(always)]
fn noisy_frame_lanes<const AVX2: bool>(
    clean: &[f32],
    sigma: f32,
    rng: &mut NoiseLanes,
    out: &mut [i16],
) -> usize {
    let mut clipped = 0;
    let mut z = [0f32; NOISE_BLOCK];
    for (o, v) in out.chunks_mut(NOISE_BLOCK).zip(clean.chunks(NOISE_BLOCK)) {
        rng.fill_normal::<AVX2>(&mut z);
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

/// The transmit-receive pulse of `excitation` sampled at `fs_hz` ([`rtcd_hal::sonar_waveform`]'s
/// definition), peak 1, starting at the start of the drive.
pub fn transmit_receive_pulse(
    excitation: &Excitation,
    carrier_hz: f64,
    fs_hz: f64,
) -> Result<Vec<f64>, SimError> {
    rtcd_hal::sonar_waveform::transmit_receive_pulse(excitation, carrier_hz, fs_hz)
        .map_err(|e| SimError::SonarExcitation(e.to_string()))
}

/// Second-order resonator `(w/Q) s / (s^2 + (w/Q) s + w^2)` as a direct-form biquad (unit gain
/// at resonance, bilinear with prewarping): the ambient noise's band.
#[derive(Debug, Clone, Copy)]
struct Resonator {
    b0: f64,
    a1: f64,
    a2: f64,
}

impl Resonator {
    fn new(f_res_hz: f64, q: f64, fs_hz: f64) -> Self {
        let w = 2.0 * PI * f_res_hz;
        let k = w / (PI * f_res_hz / fs_hz).tan();
        let a = w / q;
        let d = k * k + a * k + w * w;
        Resonator {
            b0: a * k / d,
            a1: (2.0 * w * w - 2.0 * k * k) / d,
            a2: (k * k - a * k + w * w) / d,
        }
    }

    /// Filters `x` in place from rest, after `warm_up` samples of `warm` (so that the output is
    /// stationary from its first sample).
    fn run(&self, warm: &[f32], x: &mut [f32]) {
        let (mut x1, mut x2, mut y1, mut y2) = (0.0f64, 0.0f64, 0.0f64, 0.0f64);
        let mut step = |x0: f64| {
            let y0 = self.b0 * (x0 - x2) - self.a1 * y1 - self.a2 * y2;
            x2 = x1;
            x1 = x0;
            y2 = y1;
            y1 = y0;
            y0
        };
        for v in warm {
            step(*v as f64);
        }
        for v in x.iter_mut() {
            *v = step(*v as f64) as f32;
        }
    }

    /// Sum of the squared impulse response: the output variance for unit white input.
    fn noise_gain(&self) -> f64 {
        let mut h = vec![0f32; 1 << 16];
        h[0] = 1.0;
        self.run(&[], &mut h);
        h.iter().map(|v| (*v as f64).powi(2)).sum()
    }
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
        let drift_ok = config.temperature_drift_c.is_finite()
            && config.temperature_drift_c >= 0.0
            && finite_positive(config.temperature_drift_period_s)
            && finite_positive(config.ping_rate_hz);
        let air_ok =
            rtcd_hal::air::air_temperature_ok(config.temperature_c - config.temperature_drift_c)
                && rtcd_hal::air::air_temperature_ok(
                    config.temperature_c + config.temperature_drift_c,
                )
                && (0.0..=100.0).contains(&config.relative_humidity_pct)
                && config.pressure_pa > 50_000.0
                && config.pressure_pa < 120_000.0;
        if !(air_ok && drift_ok) {
            return Err(SimError::SonarConfig(
                "temperature (with its drift), humidity, pressure or ping rate out of range".into(),
            ));
        }
        let nonneg = [
            config.element_radius_m,
            config.transmitter_radius_m,
            config.gain_mismatch_rms,
            config.phase_mismatch_rms_rad,
            config.noise_rms_lsb,
            config.crosstalk_peak_lsb,
            config.ambient_noise_rms_lsb,
            config.temperature_sensor_accuracy_c,
            config.temperature_sensor_noise_c,
        ];
        if nonneg.iter().any(|v| !(v.is_finite() && *v >= 0.0)) || config.gain_mismatch_rms > 0.5 {
            return Err(SimError::SonarConfig(
                "radii, mismatch, noise, crosstalk and sensor errors must be finite, >= 0 (gain mismatch <= 0.5)"
                    .into(),
            ));
        }
        if config.temperature_sensor_accuracy_c > 10.0 || config.temperature_sensor_noise_c > 10.0 {
            return Err(SimError::SonarConfig(
                "temperature sensor errors must be at most 10 C".into(),
            ));
        }
        if config.surfaces.len() > MAX_SURFACES {
            return Err(SimError::SonarConfig(format!(
                "{} surfaces, at most {MAX_SURFACES}",
                config.surfaces.len()
            )));
        }
        for (i, sf) in config.surfaces.iter().enumerate() {
            let n = norm(sf.normal);
            let ok = sf.point_m.iter().chain(&sf.normal).all(|v| v.is_finite())
                && (n - 1.0).abs() < 1e-6
                && (0.0..=1.0).contains(&sf.reflection)
                && sf.height_of([0.0; 3]) > 0.01;
            if !ok {
                return Err(SimError::SonarConfig(format!(
                    "surface {i}: needs a unit normal towards the array, the array at least 1 cm in front, reflection in 0..=1"
                )));
            }
        }
        let ambient = if config.ambient_noise_rms_lsb > 0.0 {
            let ok = finite_positive(config.ambient_noise_centre_hz)
                && config.ambient_noise_centre_hz < 0.45 * config.sample_rate_hz
                && config.ambient_noise_q.is_finite()
                && (0.5..=200.0).contains(&config.ambient_noise_q);
            if !ok {
                return Err(SimError::SonarConfig(
                    "ambient noise centre must be below 0.45 sample rate and its Q in 0.5..=200"
                        .into(),
                ));
            }
            let res = Resonator::new(
                config.ambient_noise_centre_hz,
                config.ambient_noise_q,
                config.sample_rate_hz,
            );
            let scale = config.ambient_noise_rms_lsb / res.noise_gain().sqrt();
            Some((res, scale as f32))
        } else {
            None
        };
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
        // Drawn after the array's mismatch, so that the mismatch of a seed is what it was.
        let sensor_bias_c =
            config.temperature_sensor_accuracy_c * (2.0 * rng.random::<f64>() - 1.0);
        let air_temperature_c = config.temperature_c;
        let c_m_per_s = speed_of_sound_m_per_s(air_temperature_c);
        let absorption_db_per_m = config.absorption_db_per_m();
        let ns = config.samples_per_channel;
        let clean = vec![0.0; n * ns];
        let scratch = vec![0.0; ns];
        let (ambient_frame, ambient_warm) = if ambient.is_some() {
            (vec![0.0; n * ns], vec![0.0; AMBIENT_WARM_UP])
        } else {
            (Vec::new(), Vec::new())
        };
        Ok(SonarSim {
            config,
            positions_m,
            gains,
            phase_delays_s,
            crosstalk_gains,
            pulse_fine,
            pulse_energy,
            air_temperature_c,
            c_m_per_s,
            absorption_db_per_m,
            sensor_bias_c,
            clean,
            clean_for: Vec::with_capacity(SCENE_CAPACITY),
            clean_valid: false,
            scratch,
            ambient,
            ambient_frame,
            ambient_warm,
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
    /// The temperature sensor's calibration error drawn for this array, C.
    pub fn temperature_sensor_bias_c(&self) -> f64 {
        self.sensor_bias_c
    }
    /// The air temperature the echo model currently uses (that of the last rendered ping), C.
    pub fn air_temperature_c(&self) -> f64 {
        self.air_temperature_c
    }

    /// What the temperature sensor reports at ping `ping` for a true temperature `true_c`:
    /// the calibration error plus a reading noise drawn from `(seed, ping)`.
    pub fn measured_air_temperature_c(&self, ping: u64, true_c: f64) -> f64 {
        let mut rng = ChaCha8Rng::seed_from_u64(
            self.config.seed ^ ping.wrapping_mul(0xD1B5_4A32_D192_ED03) ^ 0x7E3F,
        );
        let z: f64 = rng.sample(StandardNormal);
        true_c + self.sensor_bias_c + self.config.temperature_sensor_noise_c * z
    }

    fn reflector_point(reflector: &Reflector) -> [f64; 3] {
        [
            reflector.range_m * reflector.bearing_rad.sin(),
            reflector.range_m * reflector.bearing_rad.cos(),
            0.0,
        ]
    }

    /// Every path of `reflector`'s echo to `channel` in the current air: the direct one first,
    /// then out or back (or both) by way of each surface, by their image sources.
    pub fn for_each_echo_path(
        &self,
        reflector: &Reflector,
        channel: usize,
        mut f: impl FnMut(EchoPath),
    ) {
        let p = Self::reflector_point(reflector);
        let x = self.positions_m.get(channel).copied().unwrap_or(0.0);
        let tx = [0.0; 3];
        let rx = [x, 0.0, 0.0];
        let k = 2.0 * PI * self.config.carrier_hz / self.c_m_per_s;
        let g = self.gains.get(channel).copied().unwrap_or(1.0);
        let legs = self.config.surfaces.len() + 1;
        for out in 0..legs {
            // Leg out: the transmitter sees the reflector, or its image in surface `out - 1`.
            let (seen_out, rho_out) = match self.leg_image(out, p) {
                Some(v) => v,
                None => continue,
            };
            let d_out = sub(seen_out, tx);
            let len_out = norm(d_out);
            let d_tx = piston_directivity(k, self.config.transmitter_radius_m, off_axis_rad(d_out));
            for back in 0..legs {
                let (seen_back, rho_back) = match self.leg_image(back, p) {
                    Some(v) => v,
                    None => continue,
                };
                let d_back = sub(seen_back, rx);
                let len_back = norm(d_back);
                let d_rx =
                    piston_directivity(k, self.config.element_radius_m, off_axis_rad(d_back));
                let length_m = len_out + len_back;
                let spread = 1.0 / (len_out * len_back).max(1e-6);
                let absorb = 10f64.powf(-self.absorption_db_per_m * length_m / 20.0);
                f(EchoPath {
                    delay_s: length_m / self.c_m_per_s,
                    amplitude_lsb: reflector.strength
                        * g
                        * d_tx
                        * d_rx
                        * spread
                        * absorb
                        * rho_out
                        * rho_back,
                    length_m,
                    bounces: (out > 0) as u32 + (back > 0) as u32,
                });
            }
        }
    }

    /// For leg index `i` (0 direct, `s + 1` by way of surface `s`): where the array sees the
    /// reflector at `p` along that leg, and the leg's reflection coefficient; None when the
    /// reflector is behind the surface.
    fn leg_image(&self, i: usize, p: [f64; 3]) -> Option<([f64; 3], f64)> {
        if i == 0 {
            return Some((p, 1.0));
        }
        let sf = &self.config.surfaces[i - 1];
        if sf.height_of(p) <= 0.0 || sf.reflection == 0.0 {
            return None;
        }
        Some((sf.image_of(p), sf.reflection))
    }

    /// The paths of [`Self::for_each_echo_path`] as a list (allocates: for tests and analysis).
    pub fn echo_paths(&self, reflector: &Reflector, channel: usize) -> Vec<EchoPath> {
        let mut v = Vec::new();
        self.for_each_echo_path(reflector, channel, |p| v.push(p));
        v
    }

    /// Echo delay of `reflector` at `channel` along the direct path (transmitter to reflector to
    /// element), seconds, without the channel's phase mismatch.
    pub fn echo_delay_s(&self, reflector: &Reflector, channel: usize) -> f64 {
        let p = Self::reflector_point(reflector);
        let x = self.positions_m.get(channel).copied().unwrap_or(0.0);
        (reflector.range_m + norm(sub(p, [x, 0.0, 0.0]))) / self.c_m_per_s
    }

    /// Peak amplitude (LSB, before the ADC) of the direct echo of `reflector` at `channel`.
    pub fn echo_amplitude_lsb(&self, reflector: &Reflector, channel: usize) -> f64 {
        let mut a = 0.0;
        let mut first = true;
        self.for_each_echo_path(reflector, channel, |p| {
            if first {
                a = p.amplitude_lsb;
                first = false;
            }
        });
        a
    }

    /// Mean over channels of the direct echo's energy `sum_k s_n[k]^2` (LSB^2) of one reflector.
    pub fn mean_echo_energy_lsb2(&self, reflector: &Reflector) -> f64 {
        let n = self.channels();
        (0..n)
            .map(|ch| self.echo_amplitude_lsb(reflector, ch).powi(2))
            .sum::<f64>()
            / n as f64
            * self.pulse_energy
    }

    /// Renders ping `ping` of `scene` into `out` (channel-major, `frame_len()` samples), in the
    /// air of that ping; the stats carry its true and its measured temperature.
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
        let air_c = self.config.air_temperature_c(ping);
        if !self.clean_valid
            || self.clean_for != scene.reflectors
            || air_c != self.air_temperature_c
        {
            self.set_air(air_c);
            self.render_clean(scene);
        }
        let mut rng =
            NoiseLanes::new(self.config.seed ^ ping.wrapping_mul(0x9E37_79B9_7F4A_7C15) ^ 0x5EED);
        let sigma = self.config.noise_rms_lsb as f32;
        let clipped = match self.ambient {
            None => noisy_frame(&self.clean, sigma, &mut rng, out),
            Some((res, scale)) => {
                // Band-limited noise from its own stream, on top of the noise-free frame.
                let mut amb = NoiseLanes::new(
                    self.config.seed ^ ping.wrapping_mul(0xC2B2_AE3D_27D4_EB4F) ^ 0xA3B1,
                );
                let ns = self.config.samples_per_channel;
                let mut frame = std::mem::take(&mut self.ambient_frame);
                let mut warm = std::mem::take(&mut self.ambient_warm);
                for (dst, clean) in frame.chunks_exact_mut(ns).zip(self.clean.chunks_exact(ns)) {
                    fill_normal_slice(&mut amb, &mut warm);
                    fill_normal_slice(&mut amb, dst);
                    res.run(&warm, dst);
                    for (d, c) in dst.iter_mut().zip(clean) {
                        *d = *c + scale * *d;
                    }
                }
                let clipped = noisy_frame(&frame, sigma, &mut rng, out);
                self.ambient_frame = frame;
                self.ambient_warm = warm;
                clipped
            }
        };
        Ok(RenderStats {
            clipped_samples: clipped,
            air_temperature_c: air_c,
            measured_air_temperature_c: self.measured_air_temperature_c(ping, air_c),
        })
    }

    /// The echo model's air: speed of sound and absorption at `temperature_c`.
    fn set_air(&mut self, temperature_c: f64) {
        self.air_temperature_c = temperature_c;
        self.c_m_per_s = speed_of_sound_m_per_s(temperature_c);
        self.absorption_db_per_m = air_absorption_db_per_m(
            self.config.carrier_hz,
            temperature_c,
            self.config.relative_humidity_pct,
            self.config.pressure_pa,
        );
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
                let phase = self.phase_delays_s[ch];
                self.for_each_echo_path(r, ch, |p| {
                    add_pulse(
                        &self.pulse_fine,
                        self.config.sample_rate_hz,
                        &mut buf,
                        p.delay_s + phase,
                        p.amplitude_lsb,
                        fine_fs,
                    );
                });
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

    /// Adds `amplitude * pulse(t - delay)` to `buf`.
    fn add_pulse(&self, buf: &mut [f64], delay_s: f64, amplitude: f64, fine_fs: f64) {
        add_pulse(
            &self.pulse_fine,
            self.config.sample_rate_hz,
            buf,
            delay_s,
            amplitude,
            fine_fs,
        );
    }
}

/// White draws before each channel's ambient noise, to bring its resonator to steady state
/// (30 time constants of a Q = 200 resonance at 40 kHz would be more; the default Q of 5 needs
/// about 40 samples).
const AMBIENT_WARM_UP: usize = 2048;

/// Fills `x` with standard normal draws from `rng`.
fn fill_normal_slice(rng: &mut NoiseLanes, x: &mut [f32]) {
    let mut z = [0f32; NOISE_BLOCK];
    for chunk in x.chunks_mut(NOISE_BLOCK) {
        rng.fill_normal::<false>(&mut z);
        chunk.copy_from_slice(&z[..chunk.len()]);
    }
}

/// Adds `amplitude * pulse(t - delay)` to `buf` (`pulse_fine` at `fine_fs`, `buf` at `fs`; linear
/// interpolation of the fine pulse).
fn add_pulse(
    pulse_fine: &[f64],
    fs: f64,
    buf: &mut [f64],
    delay_s: f64,
    amplitude: f64,
    fine_fs: f64,
) {
    let len = pulse_fine.len();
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
        *v += amplitude * (pulse_fine[i] * (1.0 - f) + pulse_fine[i + 1] * f);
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

    fn still_air() -> SonarConfig {
        SonarConfig {
            temperature_drift_c: 0.0,
            ..quiet()
        }
    }

    /// The image-source length of every bounced path equals the length of the geometric path
    /// through its reflection point, and that point lies on the surface with equal angles.
    #[test]
    fn image_source_paths_are_the_geometric_reflection_paths() {
        let ground = Surface::ground(0.3, 0.5);
        let wall = Surface::side_wall(-1.2, 0.8);
        let sim = SonarSim::new(SonarConfig {
            surfaces: vec![ground, wall],
            ..still_air()
        })
        .unwrap();
        let r = Reflector {
            range_m: 2.0,
            bearing_rad: 20f64.to_radians(),
            strength: 1000.0,
        };
        let p = SonarSim::reflector_point(&r);
        let ch = 3;
        let e = [sim.element_positions_m()[ch], 0.0, 0.0];
        let t = [0.0; 3];
        let leg = |sf: Option<&Surface>, a: [f64; 3], b: [f64; 3]| match sf {
            None => norm(sub(b, a)),
            Some(sf) => {
                let q = sf.reflection_point(a, b);
                assert!(
                    sf.height_of(q).abs() < 1e-12,
                    "reflection point off the plane"
                );
                // Equal angles: the incoming and outgoing rays make the same angle with the normal.
                let (ia, ib) = (sub(a, q), sub(b, q));
                let ca = dot(ia, sf.normal) / norm(ia);
                let cb = dot(ib, sf.normal) / norm(ib);
                assert!((ca - cb).abs() < 1e-12, "angles {ca} vs {cb}");
                norm(sub(q, a)) + norm(sub(b, q))
            }
        };
        let surfaces = [None, Some(&ground), Some(&wall)];
        let paths = sim.echo_paths(&r, ch);
        assert_eq!(paths.len(), 9);
        let c = speed_of_sound_m_per_s(20.0);
        for (i, path) in paths.iter().enumerate() {
            let (o, b) = (surfaces[i / 3], surfaces[i % 3]);
            let want = leg(o, t, p) + leg(b, p, e);
            assert!(
                (path.length_m - want).abs() < 1e-12,
                "path {i}: {} vs {want}",
                path.length_m
            );
            assert!((path.delay_s - want / c).abs() < 1e-15);
            assert_eq!(path.bounces, o.is_some() as u32 + b.is_some() as u32);
        }
        // One bounce on the ground scales by its reflection coefficient and a little more
        // spreading, absorption and directivity loss; two bounces by its square.
        let (d, g1, g2) = (
            paths[0].amplitude_lsb,
            paths[1].amplitude_lsb,
            paths[4].amplitude_lsb,
        );
        assert!(g1 < 0.5 * d && g1 > 0.4 * d, "one bounce {g1} of {d}");
        assert!(g2 < 0.25 * d && g2 > 0.15 * d, "two bounces {g2} of {d}");
    }

    /// A ground bounce arrives as late as the geometry says: the echo of an on-axis reflector
    /// at range r over ground h below the array comes back once directly (2r) and twice at
    /// `r + sqrt(r^2 + 4 h^2)` (out or back by the ground), which the rendered frame shows.
    #[test]
    fn ground_bounce_arrives_at_its_geometric_delay() {
        let (r, h) = (1.5, 0.25);
        // A wideband chirp: its correlation peak is a few samples wide, so the single bounces
        // stand apart from the double bounce (twice as late) and the delay is read directly.
        let mk = |surfaces| {
            SonarSim::new(SonarConfig {
                surfaces,
                excitation: Excitation::Chirp {
                    start_hz: 30e3,
                    end_hz: 50e3,
                    duration_s: 1e-3,
                },
                element_radius_m: 0.0,
                transmitter_radius_m: 0.0,
                ..still_air()
            })
            .unwrap()
        };
        let refl = Reflector {
            range_m: r,
            bearing_rad: 0.0,
            strength: 3000.0,
        };
        let scene = Scene {
            reflectors: vec![refl],
        };
        let mut free = mk(Vec::new());
        let mut over = mk(vec![Surface::ground(h, 0.7)]);
        let mut f_free = vec![0i16; free.frame_len()];
        let mut f_over = vec![0i16; over.frame_len()];
        free.render(&scene, 0, &mut f_free).unwrap();
        over.render(&scene, 0, &mut f_over).unwrap();
        let ns = free.samples_per_channel();
        // Centre-most element: its own delays.
        let ch = 7;
        let x = free.element_positions_m()[ch];
        let back_direct = (r * r + x * x).sqrt();
        let back_bounce = (r * r + x * x + 4.0 * h * h).sqrt();
        let out_bounce = (r * r + 4.0 * h * h).sqrt();
        let c = speed_of_sound_m_per_s(20.0);
        let fs = SAMPLE_RATE_HZ;
        // The difference of the two frames is the bounced echoes alone: the direct echo again,
        // later by the extra path (the two single bounces have nearly one length at this
        // element; the double bounce comes twice as late and weaker). The cross-correlation's
        // peak, interpolated, gives the delay.
        let direct: Vec<f64> = f_free[ch * ns..(ch + 1) * ns]
            .iter()
            .map(|v| *v as f64)
            .collect();
        let diff: Vec<f64> = (0..ns)
            .map(|k| (f_over[ch * ns + k] - f_free[ch * ns + k]) as f64)
            .collect();
        let xcorr = |a: &[f64], b: &[f64], lag: usize| -> f64 {
            a[..ns - lag]
                .iter()
                .zip(&b[lag..])
                .map(|(a, b)| a * b)
                .sum()
        };
        let peak = |a: &[f64], b: &[f64], range: std::ops::Range<usize>| -> f64 {
            let best = range
                .max_by(|i, j| xcorr(a, b, *i).total_cmp(&xcorr(a, b, *j)))
                .unwrap();
            let (ym, y0, yp) = (
                xcorr(a, b, best - 1),
                xcorr(a, b, best),
                xcorr(a, b, best + 1),
            );
            best as f64 + 0.5 * (ym - yp) / (ym - 2.0 * y0 + yp)
        };
        let want_s =
            0.5 * ((r + back_bounce) + (out_bounce + back_direct)) / c - (r + back_direct) / c;
        let want = want_s * fs;
        let got = peak(&direct, &diff, 40..200);
        assert!(
            (got - want).abs() < 0.3,
            "bounce {got} samples after the direct echo, geometry says {want}"
        );
        // The extra path is what h says: sqrt(r^2 + 4 h^2) - r on one leg.
        assert!((want_s * c - ((r * r + 4.0 * h * h).sqrt() - r)).abs() < 1e-4);
        // And the bounce is what the image-source list predicts at that element.
        let paths = over.echo_paths(&refl, ch);
        let earliest_bounce = paths
            .iter()
            .filter(|p| p.bounces > 0)
            .map(|p| p.delay_s)
            .fold(f64::MAX, f64::min);
        let first = (r + back_bounce).min(out_bounce + back_direct) / c;
        assert!((earliest_bounce - first).abs() < 1e-12);
    }

    /// Ambient noise has the configured RMS and the resonator's spectrum: flat noise through a
    /// band at the centre frequency of width f0 / Q, measured by averaged periodograms at the
    /// centre, at the band edges (half power) and an octave away.
    #[test]
    fn ambient_noise_has_its_rms_and_band() {
        let (f0, q, rms) = (40_000.0, 5.0, 6.0);
        let mut sim = SonarSim::new(SonarConfig {
            ambient_noise_rms_lsb: rms,
            ambient_noise_centre_hz: f0,
            ambient_noise_q: q,
            ..still_air()
        })
        .unwrap();
        let mut f = vec![0i16; sim.frame_len()];
        sim.render(&Scene::default(), 0, &mut f).unwrap();
        let ns = sim.samples_per_channel();
        let var = f.iter().map(|v| (*v as f64).powi(2)).sum::<f64>() / f.len() as f64;
        let want = rms * rms + 1.0 / 12.0;
        assert!(
            (var / want - 1.0).abs() < 0.05,
            "variance {var}, want {want}"
        );
        // Goertzel power at f, averaged over 1024-sample Hann segments of every channel.
        let fs = SAMPLE_RATE_HZ;
        let power = |freq: f64| {
            let seg = 1024;
            let w = 2.0 * PI * freq / fs;
            let mut acc = 0.0;
            let mut count = 0;
            for ch in 0..sim.channels() {
                for s in (0..ns - seg).step_by(seg) {
                    let (mut re, mut im) = (0.0, 0.0);
                    for j in 0..seg {
                        let hann = 0.5 - 0.5 * (2.0 * PI * j as f64 / seg as f64).cos();
                        let v = f[ch * ns + s + j] as f64 * hann;
                        re += v * (w * j as f64).cos();
                        im -= v * (w * j as f64).sin();
                    }
                    acc += re * re + im * im;
                    count += 1;
                }
            }
            acc / count as f64
        };
        let p0 = power(f0);
        // Band edges of a resonator: f0 (sqrt(1 + 1/(4 Q^2)) +- 1/(2 Q)).
        let root = (1.0 + 1.0 / (4.0 * q * q)).sqrt();
        for edge in [f0 * (root - 0.5 / q), f0 * (root + 0.5 / q)] {
            let r = power(edge) / p0;
            assert!(
                (r - 0.5).abs() < 0.1,
                "{edge} Hz: {r} of the centre's power"
            );
        }
        let far = power(2.0 * f0) / p0;
        // |H(2 f0)|^2 = 1 / (1 + Q^2 (2 - 1/2)^2) = 0.0175 for Q = 5 (plus the white floor).
        assert!(far < 0.03, "an octave up: {far}");
        assert!(far > 0.005, "an octave up: {far}");
    }

    /// The true air temperature drifts as configured and the frames follow it; the sensor's
    /// error stays within its accuracy plus a few reading sigmas.
    #[test]
    fn air_temperature_drifts_and_is_measured_within_the_sensor_class() {
        let cfg = SonarConfig {
            temperature_drift_c: 3.0,
            temperature_drift_period_s: 40.0,
            ..quiet()
        };
        let mut sim = SonarSim::new(cfg.clone()).unwrap();
        let mut f = vec![0i16; sim.frame_len()];
        let r = Reflector {
            range_m: 3.0,
            bearing_rad: 0.0,
            strength: 3000.0,
        };
        let scene = Scene {
            reflectors: vec![r],
        };
        let quarter = (10.0 * cfg.ping_rate_hz) as u64; // a quarter period: the drift's peak
        let mut onsets = Vec::new();
        for ping in [0, quarter, 3 * quarter] {
            let st = sim.render(&scene, ping, &mut f).unwrap();
            let want = 20.0 + 3.0 * (2.0 * PI * ping as f64 / (40.0 * cfg.ping_rate_hz)).sin();
            assert!((st.air_temperature_c - want).abs() < AIR_STEP_C);
            let err = st.measured_air_temperature_c - st.air_temperature_c;
            assert!(err.abs() <= 0.5 + 4.0 * 0.05, "sensor error {err}");
            assert!((err - sim.temperature_sensor_bias_c()).abs() < 4.0 * 0.05);
            let ns = sim.samples_per_channel();
            onsets.push(f[7 * ns..8 * ns].iter().position(|v| *v != 0).unwrap());
        }
        // Warm air is faster: the 23 C echo comes first, the 17 C one last, by what the speed
        // of sound says (6 m path at 500 kHz: about 31 samples between 17 and 23 C).
        assert!(onsets[1] < onsets[0] && onsets[0] < onsets[2], "{onsets:?}");
        let path = 2.0 * 3.0;
        let want = path / speed_of_sound_m_per_s(17.0) - path / speed_of_sound_m_per_s(23.0);
        let got = (onsets[2] - onsets[1]) as f64 / SAMPLE_RATE_HZ;
        assert!((got - want).abs() < 2.0 / SAMPLE_RATE_HZ, "{got} vs {want}");
        // Another seed draws another calibration error; none exceeds the class.
        let biases: Vec<f64> = (0..50)
            .map(|seed| {
                SonarSim::new(SonarConfig {
                    seed,
                    ..cfg.clone()
                })
                .unwrap()
                .temperature_sensor_bias_c()
            })
            .collect();
        assert!(biases.iter().all(|b| b.abs() <= 0.5));
        assert!(biases.iter().any(|b| *b > 0.3) && biases.iter().any(|b| *b < -0.3));
    }

    #[test]
    fn the_air_drifts_in_steps_of_a_hundredth_of_a_degree() {
        let cfg = SonarConfig::default();
        let mut steps = 0;
        let mut last = cfg.air_temperature_c(0);
        for ping in 0..20_000u64 {
            let t_s = ping as f64 / cfg.ping_rate_hz;
            let smooth = cfg.temperature_c
                + cfg.temperature_drift_c * (2.0 * PI * t_s / cfg.temperature_drift_period_s).sin();
            let air = cfg.air_temperature_c(ping);
            assert!(
                (air - smooth).abs() <= AIR_STEP_C / 2.0 + 1e-12,
                "ping {ping}"
            );
            let on_grid = (air - cfg.temperature_c) / AIR_STEP_C;
            assert!(
                (on_grid - on_grid.round()).abs() < 1e-9,
                "ping {ping}: {air}"
            );
            steps += (air != last) as usize;
            last = air;
        }
        // 800 s of the default drift (2 C over 600 s) travels 4/3 * 4 * 2 C = 10.7 C: about
        // 1,070 steps of 0.01 C.
        assert!((1000..1100).contains(&steps), "{steps} steps");
    }

    #[test]
    fn bad_surfaces_and_air_are_one_line_errors() {
        let e = SonarSim::new(SonarConfig {
            surfaces: vec![Surface::ground(0.3, 1.5)],
            ..SonarConfig::default()
        })
        .unwrap_err()
        .to_string();
        assert!(e.contains("surface 0") && !e.contains('\n'), "{e}");
        assert!(SonarSim::new(SonarConfig {
            surfaces: vec![Surface::ground(-0.3, 0.5)],
            ..SonarConfig::default()
        })
        .is_err());
        assert!(SonarSim::new(SonarConfig {
            temperature_drift_c: 50.0,
            ..SonarConfig::default()
        })
        .is_err());
        assert!(SonarSim::new(SonarConfig {
            ambient_noise_rms_lsb: 1.0,
            ambient_noise_q: 0.0,
            ..SonarConfig::default()
        })
        .is_err());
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

    /// The AVX2 frame is the portable one to the bit: the same generator, the same float
    /// operations (no fused multiply-add), so frames do not depend on the CPU.
    #[cfg(target_arch = "x86_64")]
    #[test]
    fn the_avx2_noisy_frame_is_the_portable_one_to_the_bit() {
        assert!(
            std::arch::is_x86_feature_detected!("avx2"),
            "this test needs a CPU with AVX2 (the project's machines have it)"
        );
        // Not a multiple of the block, some samples at the rails.
        let clean: Vec<f32> = (0..10_007)
            .map(|i| (i as f32 * 0.37).sin() * 4200.0)
            .collect();
        let (mut a, mut b) = (vec![0i16; clean.len()], vec![0i16; clean.len()]);
        // SAFETY: the CPU has AVX2 (asserted above).
        let clipped_a = unsafe { noisy_frame_avx2(&clean, 5.0, &mut NoiseLanes::new(42), &mut a) };
        let clipped_b = noisy_frame_lanes::<false>(&clean, 5.0, &mut NoiseLanes::new(42), &mut b);
        assert!(clipped_a > 0 && a.iter().any(|v| *v != 0));
        assert_eq!((clipped_a, &a), (clipped_b, &b));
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
