//! Beam former for the airborne ultrasonic array (spec `shared/specs/sonar.md`).
//!
//! Finds each echo's range, bearing, strength and quality figures from one ping of an `N`-channel
//! frame (`i16`, channel-major `[channel][sample]`), with elements 2 lambda or more apart and no
//! grating-lobe errors. Pure code: [`Beamformer::new`] plans the FFTs and allocates all scratch;
//! [`Beamformer::process`] allocates nothing (its error path formats a message).
//!
//! # Processing
//!
//! 1. **Baseband.** Each channel is mixed with `exp(-j w0 t)` (t from the start of the frame) and
//!    low-pass filtered by a Hann-windowed sinc, decimated by `D` (25 for the burst: 20 kHz
//!    complex; less for the chirp). The image at `2 f0` and the noise that would alias into the
//!    signal band are suppressed by more than 40 dB.
//! 2. **Matched filter** (rustfft): correlation with the baseband transmit-receive pulse, scaled so
//!    a single echo of peak amplitude `A` at delay `tau` gives `c_n(t) = A R(t - tau_n)
//!    exp(-j w0 tau_n)` with `R(0) = 1`.
//! 3. **Detection.** `S(t) = sum_n |c_n(t)|^2` against a noise floor from its median (a Gamma(N)
//!    variable under noise); local maxima above `detection_threshold` times the floor are echo
//!    candidates, strongest first, outside the blind zone where the transmit crosstalk rings.
//! 4. **Estimation** at each candidate: the near-field focused beam
//!    `B(r, u) = sum_n c_n(tau_n(r, u)) exp(j w0 tau_n(r, u))`, `u = sin(bearing)`,
//!    `tau_n = (r + |p(r, u) - x_n|) / c` exactly, searched on a grid in `u` and refined by golden
//!    section in `u` and `r`. Several echoes at one range are separated by successive
//!    cancellation with re-estimation (RELAX): the fitted echo is subtracted from the matched
//!    filter outputs, the next is sought in the residual, and each is re-fitted with the others
//!    removed. Echoes are subtracted from the data as they are found, so one reflector gives one
//!    detection.
//!
//! # Choice of method (numbers from `rtcd-lab reproduce sonar`, N = 16, 16-cycle burst, Q 20)
//!
//! With `d = 2 lambda` the carrier phase repeats every `lambda / d = 0.5` in `u`: conventional
//! (narrowband) delay and sum, [`Method::NarrowbandDas`], has 2 to 3 nearly equal grating lobes in
//! -60..60 degrees; only the near-field focusing separates them a little, so it picks a wrong one
//! in 19% of trials at 10 dB and still 4% at 20 dB. The
//! ambiguity is resolved by the envelope, whose arrival times differ by up to `L sin(theta) / c`
//! across the aperture `L` (375 us at the first grating lobe for 2 lambda, against a pulse of
//! about 1 ms with the ringing), so a grating lobe loses 1 to 2 dB against the true bearing.
//! Two ways of using it were measured on the same frames:
//!
//! * [`Method::EnvelopePhase`]: bearing from the envelope alone (incoherent beam
//!   `sum_n |c_n(tau_n)|`), then the carrier-phase peak in the lobe around it;
//! * [`Method::WidebandDas`]: the maximum of the coherent beam over all `u`, envelope and phase
//!   together: the maximum-likelihood estimate for one echo in white noise.
//!
//! Measured on the same frames (`cargo test --release -p rtcd-repro sonar::full_run -- --ignored`,
//! bearings uniform in -60..60 deg, ranges 1-4 m, a new seeded array per trial with 5% gain and
//! 1 deg phase mismatch; SNR per element post matched filter, E/N0; gross = more than 3 deg off or
//! missed):
//!
//! | d        | method        | gross 5 dB | gross 10 dB  | gross 20 dB  | RMSE/CRB 20 dB |
//! |----------|---------------|------------|--------------|--------------|----------------|
//! | 2 lambda | NarrowbandDas | 39.5%      | 18.6% (800)  | 3.9% (800)   | 1.45           |
//! | 2 lambda | EnvelopePhase | 12.0%      | 0.12% (800)  | 0 (800)      | 1.00           |
//! | 2 lambda | WidebandDas   | 4.0%       | 0 (800)      | 0 (800)      | 1.00           |
//! | 4 lambda | NarrowbandDas | 49.5%      | 23.0%        | 3.5%         | 2.90           |
//! | 4 lambda | EnvelopePhase | 35.5%      | 8.0%         | 3.0%         | 0.95           |
//! | 4 lambda | WidebandDas   | 20.0%      | 0            | 0            | 1.01           |
//!
//! (200 trials a cell unless marked.) The envelope alone is a poor coarse estimate: its beam is
//! as wide as the whole field of view (the echo, about 1 ms with the ringing, outlasts the
//! aperture's whole delay spread, 0.65 ms at 60 deg for 2 lambda), so the two-step method fails when noise moves its maximum by half a grating
//! period, which at 4 lambda is only 0.125 in `u`. The joint (ML) beam uses the same envelope
//! information without a hard decision and has no gross errors from 10 dB on at 2 and 4 lambda:
//! **[`Method::WidebandDas`] is the default.** Its RMSE meets the CRB (1.00 at 20 dB) up to
//! about 25 dB, where the 1 deg phase mismatch starts to dominate (1.33 x CRB at 30 dB); range
//! RMSE 0.9 mm at 20 dB. Two equal echoes at one range and 1.5 lambda/(N d) apart are resolved
//! in 96.5% of trials (92.5% when exactly in phase), 35% at 0.5 lambda/(N d). Detection needs
//! about 0 dB per element (12 dB coherent array SNR): below 0 dB most echoes are missed.
//!
//! The default burst cannot use a wider band: a Q = 20 transducer passes about 2 kHz. A vernier
//! geometry (two spacings) is supported by the same code since the beam is evaluated from
//! element positions; a 30-50 kHz chirp ([`Waveform::Chirp`]) resolves the ambiguity from the
//! envelope with a much wider margin (range resolution c / 2B = 8.6 mm instead of about 10 cm)
//! but needs a wideband electrostatic emitter. Neither was put through the Monte Carlo.
//!
//! The air: the replica is the transmit waveform of [`rtcd_hal::sonar_waveform`] (the one the
//! array transmits), never a pulse taken from a simulator; the speed of sound and the absorption
//! come from each frame's measured air temperature ([`Beamformer::process`]), since 5 C off the
//! assumed air costs 10 x the Cramer-Rao bound in bearing at 20 dB (`rtcd-lab reproduce sonar`:
//! 0.23 deg assumed, 0.032 deg = 1.41 x CRB on a +-0.5 C sensor). Multipath: each cluster's
//! strongest echo is fitted together with its paths over a plane parallel to the array's axis
//! (the ground), whose distance is unknown and searched; that fit decides the cluster's grating
//! lobe and removes the bounced paths from the data; what is left of bounces and their aliases
//! is dropped by the rule in [`Beamformer::process`] (see `docs/results.md` for the clean-ping
//! figures at -6 and 0 dB).
//!
//! Limits: the blind zone (`min_range_m`, default 0.5 m) covers the transmit crosstalk; several
//! echoes at one range can still lock together onto a grating lobe (tested against by shifting
//! the fitted set by whole grating periods and keeping the least residual); strength assumes the
//! reflector on the beam's axis model (piston directivity, spherical spreading, absorption).

use rtcd_hal::air::{air_absorption_db_per_m, air_temperature_ok, speed_of_sound_m_per_s};
use rtcd_hal::sonar_waveform::{
    transmit_receive_pulse, Waveform, WaveformError, CARRIER_HZ, DEFAULT_WAVEFORM,
};
use rustfft::num_complex::Complex32;
use rustfft::{Fft, FftPlanner};
use std::f64::consts::PI;
use std::sync::Arc;

/// Most detections one ping reports.
pub const MAX_DETECTIONS: usize = 16;
/// Most elements the beam former accepts.
pub const MAX_ELEMENTS: usize = 64;
/// A detection this much weaker (dB) than one it overlaps within the multipath window is taken
/// for what the fit of that echo and its bounces left behind.
const MULTIPATH_RESIDUE_DB: f64 = 10.0;
/// Most echo candidates examined per ping.
const MAX_CANDIDATES: usize = 48;
/// The paths of an echo over a plane parallel to the array's axis (the ground, a ceiling), as
/// the extra lengths of its two legs in units of the one-leg extra path `e` of the image: direct,
/// out by the plane and back directly, out directly and back by the plane, by the plane both ways.
const BOUNCE_LEGS: [(f64, f64); 4] = [(0.0, 0.0), (1.0, 0.0), (0.0, 1.0), (1.0, 1.0)];
/// Most paths the bounce model fits at once: an echo's four and up to eight other echoes of its
/// cluster.
const MAX_PATHS: usize = 12;
/// Step of the search over the bounce's one-leg extra path, m (about a third of the extra path
/// over which the burst's correlation falls to half).
const BOUNCE_STEP_M: f64 = 0.03;
/// Diagonal loading of the bounce model's Gram matrix, relative: at small extra paths its
/// components are nearly one and the same.
const BOUNCE_LOADING: f64 = 0.02;
/// Least share of the echo's energy a fitted bounce must add to stand.
const BOUNCE_MIN_GAIN: f64 = 0.03;

/// How the bearing ambiguity is resolved.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Method {
    /// Carrier phase only at the echo's peak (conventional delay and sum): ambiguous for d > lambda/2.
    NarrowbandDas,
    /// Envelope arrival times for the coarse bearing, carrier phase for the fine one.
    EnvelopePhase,
    /// Coherent near-field beam with envelope alignment, maximised over all bearings (ML).
    WidebandDas,
}

/// The transmit-receive pulse the matched filter is built from.
#[derive(Debug, Clone, PartialEq)]
pub enum Pulse {
    /// The array's transmit waveform through its transducers, built from the one definition in
    /// [`rtcd_hal::sonar_waveform`] (the waveform the array transmits).
    Transmitted(Waveform),
    /// A measured pulse at the ADC rate, starting at the start of the drive.
    Measured(Vec<f64>),
}

/// Beam-former configuration. SI units.
#[derive(Debug, Clone, PartialEq)]
pub struct BeamformerConfig {
    /// Receiver positions on the array axis, transmitter at 0.
    pub element_positions_m: Vec<f64>,
    pub carrier_hz: f64,
    pub sample_rate_hz: f64,
    pub samples_per_channel: usize,
    /// The air temperature the search grid is laid out for, C; each frame's measured
    /// temperature sets the speed of sound and absorption [`Beamformer::process`] uses.
    pub nominal_air_temperature_c: f64,
    /// Humidity and pressure assumed for the absorption (strength estimate only).
    pub relative_humidity_pct: f64,
    pub pressure_pa: f64,
    pub pulse: Pulse,
    /// Piston radii for the directivity correction of the strength (0: omnidirectional).
    pub element_radius_m: f64,
    pub transmitter_radius_m: f64,
    pub method: Method,
    /// Blind zone (transmit crosstalk) and the far end of the search.
    pub min_range_m: f64,
    pub max_range_m: f64,
    /// Bearings searched: |bearing| <= this.
    pub max_bearing_rad: f64,
    /// Candidate threshold: `S(t)` over its noise-only mean.
    pub detection_threshold: f64,
    /// A fitted echo is reported when its coherent array SNR `|B|^2 / (N sigma^2)` reaches this.
    pub min_array_snr_db: f64,
    /// Echoes fitted at one range are kept within this many dB of the strongest one.
    pub max_dynamic_range_db: f64,
    /// Echoes fitted per candidate range (1 disables the multi-echo fit).
    pub max_echoes_per_range: usize,
    /// How far behind an echo its bounces off a horizontal surface (ground, ceiling) and their
    /// grating-lobe aliases are looked for and dropped, m (0: none dropped). See
    /// [`Beamformer::process`].
    pub multipath_window_m: f64,
}

impl Default for BeamformerConfig {
    /// 16 elements 2 lambda apart at 20 C, 16-cycle burst with Q 20, 500 kHz, 14,600 samples.
    fn default() -> Self {
        let lambda = speed_of_sound_m_per_s(20.0) / CARRIER_HZ;
        BeamformerConfig {
            element_positions_m: (0..16).map(|i| (i as f64 - 7.5) * 2.0 * lambda).collect(),
            carrier_hz: CARRIER_HZ,
            sample_rate_hz: 500_000.0,
            samples_per_channel: 14_600,
            nominal_air_temperature_c: 20.0,
            relative_humidity_pct: 50.0,
            pressure_pa: 101_325.0,
            pulse: Pulse::Transmitted(DEFAULT_WAVEFORM),
            element_radius_m: 0.003,
            transmitter_radius_m: 0.005,
            method: Method::WidebandDas,
            min_range_m: 0.5,
            max_range_m: 4.9,
            max_bearing_rad: 75f64.to_radians(),
            detection_threshold: 2.5,
            min_array_snr_db: 12.0,
            max_dynamic_range_db: 20.0,
            max_echoes_per_range: 3,
            multipath_window_m: 0.35,
        }
    }
}

/// One echo.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Detection {
    /// From the transmitter (array centre).
    pub range_m: f64,
    /// From broadside, positive towards +x.
    pub bearing_rad: f64,
    /// Echo amplitude (LSB) the reflector would give on axis at 1 m out and back, no absorption.
    pub strength: f64,
    /// Estimated post-matched-filter SNR per element (E / N0), dB.
    pub snr_db: f64,
    /// Cramer-Rao standard deviation of the bearing at that SNR (a quality figure).
    pub bearing_std_rad: f64,
    /// Coherent beam power at the bearing over the best rival lobe (grating or side lobe), dB:
    /// the margin of the ambiguity decision.
    pub ambiguity_margin_db: f64,
}

/// Fixed-capacity list of the detections of one ping (no heap).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Detections {
    len: usize,
    items: [Detection; MAX_DETECTIONS],
    /// Per detection: the extra path of the ground bounce fitted with it (m, 0: none), for the
    /// multipath rule.
    bounce_path_m: [f64; MAX_DETECTIONS],
    /// RMS noise of one matched-filter output (LSB of echo amplitude).
    pub noise_rms: f64,
    /// More echoes were found than fit.
    pub overflowed: bool,
}

impl Default for Detections {
    fn default() -> Self {
        Detections {
            len: 0,
            items: [Detection::default(); MAX_DETECTIONS],
            bounce_path_m: [0.0; MAX_DETECTIONS],
            noise_rms: 0.0,
            overflowed: false,
        }
    }
}

impl Detections {
    pub fn new() -> Self {
        Self::default()
    }
    pub fn as_slice(&self) -> &[Detection] {
        &self.items[..self.len]
    }
    pub fn len(&self) -> usize {
        self.len
    }
    pub fn is_empty(&self) -> bool {
        self.len == 0
    }
    pub fn clear(&mut self) {
        self.len = 0;
        self.noise_rms = 0.0;
        self.overflowed = false;
    }
    /// Keeps the detections whose `keep` entry is true, in order.
    fn retain(&mut self, keep: &[bool; MAX_DETECTIONS]) {
        let mut w = 0;
        for (r, k) in keep.iter().enumerate().take(self.len) {
            if *k {
                self.items[w] = self.items[r];
                self.bounce_path_m[w] = self.bounce_path_m[r];
                w += 1;
            }
        }
        self.len = w;
    }

    fn push(&mut self, d: Detection, bounce_path_m: f64) {
        if self.len < MAX_DETECTIONS {
            self.items[self.len] = d;
            self.bounce_path_m[self.len] = bounce_path_m;
            self.len += 1;
        } else {
            self.overflowed = true;
        }
    }
}

/// Bessel J1 by its power series.
fn bessel_j1(x: f64) -> f64 {
    let h = x / 2.0;
    let mut term = h;
    let mut sum = term;
    for k in 1..60 {
        let kf = k as f64;
        term *= -h * h / (kf * (kf + 1.0));
        sum += term;
        if term.abs() < 1e-17 * sum.abs().max(1e-300) {
            break;
        }
    }
    sum
}

fn piston(k: f64, a: f64, angle: f64) -> f64 {
    let x = k * a * angle.sin();
    if x.abs() < 1e-9 {
        1.0
    } else {
        2.0 * bessel_j1(x) / x
    }
}

/// What the beam former refused, in kind; `Display` gives the one-line text. Built without
/// allocating, as `process` runs in the cycle.
#[derive(Debug, Clone, PartialEq)]
pub enum BeamformerError {
    /// A measured pulse that is too short, too long or not finite.
    MeasuredPulse,
    /// The transmit waveform cannot be rendered (its one-line reason).
    Waveform(WaveformError),
    /// The element count or positions.
    Elements { n: usize },
    /// The carrier against the sample rate.
    Carrier,
    /// The samples per channel of a frame.
    SamplesPerChannel { samples: usize },
    /// An air temperature (nominal or a frame's measurement) that is not finite or outside
    /// the models' range, or a humidity or pressure out of range.
    Air { temperature_c: f64 },
    /// The range and bearing limits, the thresholds or the radii.
    Limits,
    /// An aperture under a quarter wavelength.
    Aperture,
    /// A frame whose length is not elements x samples per channel.
    FrameSize {
        got: usize,
        elements: usize,
        samples_per_channel: usize,
    },
    /// A search window of fewer than 8 lags.
    SearchWindow,
    /// Beam pattern buffers whose lengths differ from the grid's.
    PatternBuffers,
    /// A beam pattern range or grid outside the configured limits.
    PatternRange,
}

impl std::fmt::Display for BeamformerError {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        use BeamformerError as E;
        f.write_str("beamformer: ")?;
        match self {
            E::MeasuredPulse => f.write_str("measured pulse must have 4 to 100000 finite samples"),
            E::Waveform(e) => write!(f, "transmit waveform: {e}"),
            E::Elements { n } => write!(
                f,
                "{n} elements; need 2 to {MAX_ELEMENTS} finite positions within 1 m"
            ),
            E::Carrier => f.write_str("need carrier > 0 and sample rate > 2.5 carrier"),
            E::SamplesPerChannel { samples } => {
                write!(f, "{samples} samples per channel is out of range")
            }
            E::Air { temperature_c } => write!(
                f,
                "air temperature {temperature_c} C (or humidity, pressure) out of range"
            ),
            E::Limits => {
                f.write_str("range limits, bearing limit, thresholds or radii out of range")
            }
            E::Aperture => f.write_str("aperture under a quarter wavelength"),
            E::FrameSize {
                got,
                elements,
                samples_per_channel,
            } => write!(
                f,
                "frame has {got} samples, expected {elements} x {samples_per_channel}"
            ),
            E::SearchWindow => f.write_str("search window too short"),
            E::PatternBuffers => f.write_str("pattern buffers must match the grid"),
            E::PatternRange => f.write_str("pattern range or grid out of range"),
        }
    }
}

impl std::error::Error for BeamformerError {}

/// The replica pulse at `fs_hz`: the transmitted waveform's transmit-receive pulse computed 8
/// times oversampled and taken at the ADC rate (as the array's echoes are rendered), or the
/// measured one.
fn model_pulse(pulse: &Pulse, f0: f64, fs_hz: f64) -> Result<Vec<f64>, BeamformerError> {
    const FINE: usize = 8;
    match pulse {
        Pulse::Measured(p) => {
            if p.len() < 4 || p.len() > 100_000 || p.iter().any(|v| !v.is_finite()) {
                return Err(BeamformerError::MeasuredPulse);
            }
            Ok(p.clone())
        }
        Pulse::Transmitted(w) => {
            let fine = transmit_receive_pulse(w, f0, fs_hz * FINE as f64)
                .map_err(BeamformerError::Waveform)?;
            Ok(fine.iter().step_by(FINE).copied().collect())
        }
    }
}

/// Catmull-Rom interpolation of `x` at fractional index `p` (0 outside).
#[inline]
fn interp(x: &[Complex32], p: f64) -> Complex32 {
    // p >= 1 here, so truncation is the floor (without the library call `floor` is on targets
    // without a rounding instruction).
    if !(p >= 1.0 && p < x.len().saturating_sub(2) as f64) {
        return Complex32::new(0.0, 0.0);
    }
    let i = p as usize;
    let t = (p - i as f64) as f32;
    let (p0, p1, p2, p3) = (x[i - 1], x[i], x[i + 1], x[i + 2]);
    let t2 = t * t;
    let t3 = t2 * t;
    let w0 = -0.5 * t3 + t2 - 0.5 * t;
    let w1 = 1.5 * t3 - 2.5 * t2 + 1.0;
    let w2 = -1.5 * t3 + 2.0 * t2 + 0.5 * t;
    let w3 = 0.5 * t3 - 0.5 * t2;
    p0 * w0 + p1 * w1 + p2 * w2 + p3 * w3
}

/// One fitted echo inside the estimator.
#[derive(Debug, Clone, Copy, Default)]
struct Echo {
    range_m: f64,
    u: f64,
    /// Complex amplitude: `c_n(tau_n) exp(j w0 tau_n)` averaged over the elements.
    amp: (f64, f64),
    power: f64,
    margin_db: f64,
    /// Extra path (m, one leg) of a ground bounce fitted with this echo, 0 when none stands out
    /// of the noise (see [`Beamformer::fit_bounce`]).
    bounce_path_m: f64,
}

/// The beam former with its FFT plans and scratch.
pub struct Beamformer {
    cfg: BeamformerConfig,
    n: usize,
    x: Vec<f64>,
    decim: usize,
    half_taps: usize,
    kern_re: Vec<f32>,
    kern_im: Vec<f32>,
    rot: Vec<Complex32>,
    /// Baseband samples per channel.
    m: usize,
    nfft: usize,
    fft: Arc<dyn Fft<f32>>,
    ifft: Arc<dyn Fft<f32>>,
    fft_scratch: Vec<Complex32>,
    fft_buf: Vec<Complex32>,
    tmpl_conj: Vec<Complex32>,
    /// Template offset (lags) and length.
    m0: usize,
    tmpl_len: usize,
    /// Autocorrelation of the template, lags -tmpl_len..=tmpl_len, R(0) = 1.
    acf: Vec<Complex32>,
    xbuf: Vec<f32>,
    /// Matched-filter outputs, channel-major, m per channel.
    mf: Vec<Complex32>,
    stat: Vec<f32>,
    sort_buf: Vec<f32>,
    cand: Vec<usize>,
    tau_buf: Vec<f64>,
    w_buf: Vec<f64>,
    /// The ground-bounce model's delays (baseband lags) and carrier phasors, component-major.
    bounce_tau: Vec<f64>,
    bounce_phase: Vec<(f64, f64)>,
    grid_pow: Vec<f64>,
    grid_env: Vec<f64>,
    u_step: f64,
    u_max: f64,
    k_rad_per_m: f64,
    bb_rate_hz: f64,
    sum_x2: f64,
    lobe_width_u: f64,
    /// lambda / mean gap: the grating-lobe period in u.
    grating_period_u: f64,
    /// lambda / aperture: the main lobe's null-to-peak width in u.
    beamwidth_u: f64,
    /// Range offsets (baseband lags) at which the coarse grid is evaluated (several for short
    /// pulses).
    r_offset_lags: [f64; 5],
    r_offset_count: usize,
    /// Delay spread across the aperture at the widest bearing, baseband lags.
    spread_lags: usize,
    noise_var: f64,
    aperture_m: f64,
    mean_gap_m: f64,
    /// The air of the frame being processed: its measured temperature and what follows from it.
    air_temperature_c: f64,
    c_m_per_s: f64,
    absorption_db_per_m: f64,
}

impl std::fmt::Debug for Beamformer {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        f.debug_struct("Beamformer")
            .field("config", &self.cfg)
            .field("nfft", &self.nfft)
            .finish()
    }
}

fn cmul(a: (f64, f64), b: (f64, f64)) -> (f64, f64) {
    (a.0 * b.0 - a.1 * b.1, a.0 * b.1 + a.1 * b.0)
}

impl Beamformer {
    /// Checks the configuration, plans the FFTs and allocates every buffer `process` uses.
    pub fn new(config: BeamformerConfig) -> Result<Self, BeamformerError> {
        let cfg = config;
        let n = cfg.element_positions_m.len();
        if !(2..=MAX_ELEMENTS).contains(&n)
            || cfg
                .element_positions_m
                .iter()
                .any(|v| !v.is_finite() || v.abs() > 1.0)
        {
            return Err(BeamformerError::Elements { n });
        }
        let fs = cfg.sample_rate_hz;
        let f0 = cfg.carrier_hz;
        if !(f0 > 0.0 && fs > 2.5 * f0 && fs.is_finite()) {
            return Err(BeamformerError::Carrier);
        }
        if !(1000..=1 << 20).contains(&cfg.samples_per_channel) {
            return Err(BeamformerError::SamplesPerChannel {
                samples: cfg.samples_per_channel,
            });
        }
        let t_nom = cfg.nominal_air_temperature_c;
        let air_ok = air_temperature_ok(t_nom)
            && (0.0..=100.0).contains(&cfg.relative_humidity_pct)
            && cfg.pressure_pa > 50_000.0
            && cfg.pressure_pa < 120_000.0;
        if !air_ok {
            return Err(BeamformerError::Air {
                temperature_c: t_nom,
            });
        }
        let c = speed_of_sound_m_per_s(t_nom);
        let limits_ok = cfg.min_range_m >= 0.0
            && cfg.max_range_m > cfg.min_range_m
            && cfg.max_range_m < 100.0
            && cfg.max_bearing_rad > 0.0
            && cfg.max_bearing_rad < 1.5
            && cfg.detection_threshold > 1.0
            && cfg.detection_threshold.is_finite()
            && cfg.min_array_snr_db.is_finite()
            && cfg.max_dynamic_range_db > 0.0
            && (1..=8).contains(&cfg.max_echoes_per_range)
            && (0.0..2.0).contains(&cfg.multipath_window_m)
            && cfg.element_radius_m >= 0.0
            && cfg.transmitter_radius_m >= 0.0;
        if !limits_ok {
            return Err(BeamformerError::Limits);
        }
        // Front end: decimation and low-pass for the pulse's band.
        let half_band_hz = match cfg.pulse {
            Pulse::Transmitted(Waveform::Chirp {
                start_hz, end_hz, ..
            }) => (start_hz - f0).abs().max((end_hz - f0).abs()) + 2000.0,
            _ => 3000.0,
        };
        let decim = ((fs / (2.6 * half_band_hz)).floor() as usize).clamp(1, 25);
        let bb = fs / decim as f64;
        let transition = (bb - 2.0 * half_band_hz).max(0.2 * bb);
        let half_taps = ((3.3 * fs / transition) / 2.0).ceil() as usize;
        let taps = 2 * half_taps + 1;
        let fc = 0.5 * (half_band_hz + (bb - half_band_hz));
        let w0 = 2.0 * PI * f0 / fs;
        let mut h: Vec<f64> = (0..taps)
            .map(|j| {
                let t = j as f64 - half_taps as f64;
                let sinc = if t == 0.0 {
                    2.0 * fc / fs
                } else {
                    (2.0 * PI * fc / fs * t).sin() / (PI * t)
                };
                let win = 0.5 + 0.5 * (PI * t / (half_taps as f64 + 1.0)).cos();
                sinc * win
            })
            .collect();
        let hs: f64 = h.iter().sum();
        h.iter_mut().for_each(|v| *v /= hs);
        // Kernels padded with zeros to a multiple of 8 taps (vectorised dot products).
        let padded = taps.div_ceil(8) * 8;
        let kern = |f: fn(f64) -> f64| -> Vec<f32> {
            (0..padded)
                .map(|j| {
                    if j < taps {
                        (h[j] * f(-w0 * (j as f64 - half_taps as f64))) as f32
                    } else {
                        0.0
                    }
                })
                .collect()
        };
        let kern_re = kern(f64::cos);
        let kern_im = kern(f64::sin);
        let m = cfg.samples_per_channel / decim;
        let rot: Vec<Complex32> = (0..m)
            .map(|i| {
                let ph = (-(w0) * (i * decim) as f64).rem_euclid(2.0 * PI);
                Complex32::new(ph.cos() as f32, ph.sin() as f32)
            })
            .collect();
        // Template: the pulse through the same front end, from lag -m0.
        let pulse = model_pulse(&cfg.pulse, f0, fs)?;
        let m0 = half_taps / decim + 2;
        let raw_len = m0 + (pulse.len() + half_taps) / decim + 2;
        let mut tmpl: Vec<(f64, f64)> = (0..raw_len)
            .map(|k| {
                let centre = (k as isize - m0 as isize) * decim as isize;
                let (mut re, mut im) = (0.0, 0.0);
                for (j, hv) in h.iter().enumerate() {
                    let idx = centre + j as isize - half_taps as isize;
                    if idx >= 0 && (idx as usize) < pulse.len() {
                        let ph = -w0 * idx as f64;
                        re += pulse[idx as usize] * hv * ph.cos();
                        im += pulse[idx as usize] * hv * ph.sin();
                    }
                }
                (re, im)
            })
            .collect();
        let tpeak = tmpl.iter().fold(0.0f64, |a, v| a.max(v.0.hypot(v.1)));
        let last = tmpl
            .iter()
            .rposition(|v| v.0.hypot(v.1) > 1e-3 * tpeak)
            .unwrap_or(0);
        tmpl.truncate(last + 1);
        let tmpl_len = tmpl.len();
        let energy: f64 = tmpl.iter().map(|v| v.0 * v.0 + v.1 * v.1).sum();
        let nfft = (m + tmpl_len + 4).next_power_of_two();
        let mut planner = FftPlanner::<f32>::new();
        let fft = planner.plan_fft_forward(nfft);
        let ifft = planner.plan_fft_inverse(nfft);
        let scratch_len = fft
            .get_inplace_scratch_len()
            .max(ifft.get_inplace_scratch_len());
        let mut tbuf: Vec<Complex32> = vec![Complex32::new(0.0, 0.0); nfft];
        for (d, v) in tbuf.iter_mut().zip(tmpl.iter()) {
            *d = Complex32::new(v.0 as f32, v.1 as f32);
        }
        let mut scratch = vec![Complex32::new(0.0, 0.0); scratch_len];
        fft.process_with_scratch(&mut tbuf, &mut scratch);
        let scale = 1.0 / (energy * nfft as f64);
        let tmpl_conj: Vec<Complex32> = tbuf.iter().map(|v| v.conj() * scale as f32).collect();
        let acf: Vec<Complex32> = (0..2 * tmpl_len + 1)
            .map(|s| {
                let lag = s as isize - tmpl_len as isize;
                let (mut re, mut im) = (0.0, 0.0);
                for k in 0..tmpl_len as isize {
                    let j = k + lag;
                    if j >= 0 && (j as usize) < tmpl_len {
                        let a = tmpl[j as usize];
                        let b = tmpl[k as usize];
                        re += a.0 * b.0 + a.1 * b.1;
                        im += a.1 * b.0 - a.0 * b.1;
                    }
                }
                Complex32::new((re / energy) as f32, (im / energy) as f32)
            })
            .collect();
        let x = cfg.element_positions_m.clone();
        let mean_x = x.iter().sum::<f64>() / n as f64;
        let sum_x2: f64 = x.iter().map(|v| (v - mean_x).powi(2)).sum();
        let aperture =
            x.iter().fold(f64::MIN, |a, v| a.max(*v)) - x.iter().fold(f64::MAX, |a, v| a.min(*v));
        let lambda = c / f0;
        if aperture < 0.25 * lambda {
            return Err(BeamformerError::Aperture);
        }
        let u_step = lambda / (4.0 * aperture);
        // Half width of the matched-filter main lobe (lags where |R| > 0.7): a pulse short against
        // the aperture's delay spread needs the coarse grid at several ranges.
        let hw = (0..tmpl_len)
            .find(|s| acf[tmpl_len + s].norm() < 0.7)
            .unwrap_or(tmpl_len) as f64;
        let (r_offset_lags, r_offset_count) = if hw < 3.0 {
            ([-hw, -0.5 * hw, 0.0, 0.5 * hw, hw], 5)
        } else {
            ([0.0; 5], 1)
        };
        let u_max = cfg.max_bearing_rad.sin();
        let grid_len = (2.0 * u_max / u_step).ceil() as usize + 1;
        let mean_gap = aperture / (n as f64 - 1.0);
        let mut bf = Beamformer {
            n,
            x,
            decim,
            half_taps,
            kern_re,
            kern_im,
            rot,
            m,
            nfft,
            fft,
            ifft,
            fft_scratch: scratch,
            fft_buf: vec![Complex32::new(0.0, 0.0); nfft],
            tmpl_conj,
            m0,
            tmpl_len,
            acf,
            xbuf: vec![0.0; cfg.samples_per_channel + 2 * half_taps + decim + 16],
            mf: vec![Complex32::new(0.0, 0.0); n * m],
            stat: vec![0.0; m],
            sort_buf: vec![0.0; m],
            cand: Vec::with_capacity(MAX_CANDIDATES),
            tau_buf: vec![0.0; n],
            w_buf: vec![0.0; n],
            bounce_tau: vec![0.0; MAX_PATHS * n],
            bounce_phase: vec![(0.0, 0.0); MAX_PATHS * n],
            grid_pow: vec![0.0; grid_len],
            grid_env: vec![0.0; grid_len],
            u_step,
            u_max,
            k_rad_per_m: 0.0,
            bb_rate_hz: bb,
            sum_x2,
            lobe_width_u: 0.0,
            beamwidth_u: 0.0,
            grating_period_u: 0.0,
            r_offset_lags,
            r_offset_count,
            spread_lags: 0,
            noise_var: 0.0,
            aperture_m: aperture,
            mean_gap_m: mean_gap,
            air_temperature_c: f64::NAN,
            c_m_per_s: c,
            absorption_db_per_m: 0.0,
            cfg,
        };
        bf.set_air(t_nom)?;
        Ok(bf)
    }

    /// The air of the next frames: speed of sound, absorption and every figure that scales with
    /// the wavelength, from the measured air temperature. Scalars only: allocates nothing.
    pub fn set_air(&mut self, air_temperature_c: f64) -> Result<(), BeamformerError> {
        if !air_temperature_ok(air_temperature_c) {
            return Err(BeamformerError::Air {
                temperature_c: air_temperature_c,
            });
        }
        if air_temperature_c == self.air_temperature_c {
            return Ok(());
        }
        let c = speed_of_sound_m_per_s(air_temperature_c);
        let f0 = self.cfg.carrier_hz;
        let lambda = c / f0;
        self.air_temperature_c = air_temperature_c;
        self.c_m_per_s = c;
        self.absorption_db_per_m = air_absorption_db_per_m(
            f0,
            air_temperature_c,
            self.cfg.relative_humidity_pct,
            self.cfg.pressure_pa,
        );
        self.k_rad_per_m = 2.0 * PI * f0 / c;
        self.beamwidth_u = lambda / self.aperture_m;
        self.grating_period_u = lambda / self.mean_gap_m;
        self.lobe_width_u = (0.75 * lambda / self.mean_gap_m)
            .min(3.0 * lambda / self.aperture_m)
            .max(2.0 * lambda / self.aperture_m);
        self.spread_lags = (self.aperture_m * self.u_max / c * self.bb_rate_hz).ceil() as usize + 1;
        Ok(())
    }

    /// The speed of sound of the current air, m/s.
    pub fn speed_of_sound_m_per_s(&self) -> f64 {
        self.c_m_per_s
    }

    pub fn config(&self) -> &BeamformerConfig {
        &self.cfg
    }

    /// Samples a frame must have: channels x samples per channel.
    pub fn frame_len(&self) -> usize {
        self.n * self.cfg.samples_per_channel
    }

    /// Baseband rate after decimation.
    pub fn baseband_rate_hz(&self) -> f64 {
        self.bb_rate_hz
    }

    /// Processes one ping in air of the measured temperature `air_temperature_c`: fills `out`
    /// with its echoes, strongest first within each range.
    ///
    /// Multipath: an echo that also comes back by a horizontal surface below or above the line
    /// array (the ground) arrives again 2 to 15 cm later in range: out by the surface and back
    /// directly at the echo's own bearing, back by the surface from the surface's image of the
    /// reflector, at `sin(bearing') = sin(bearing) r / (r + 2 behind)` (that image sits out of the
    /// array's plane, so the line array sees it at a smaller cone angle), and twice by it further
    /// behind, between the two. Those arrivals overlap the direct echo's pulse and the fit of
    /// the mixture can also land on a grating lobe of them. So a detection `behind` 1 cm to
    /// `multipath_window_m` behind another whose `sin(bearing)` lies between the two predicted
    /// cones (within 0.75 beamwidth) is taken for its bounce and dropped, whatever its strength,
    /// and a weaker detection up to that far behind (or 3 cm in front) within 2 beamwidths of a
    /// whole number of grating periods from that span, for an ambiguity alias, and one more
    /// than 10 dB weaker there anywhere, for what the fit of the mixture left over. A real reflector in that thin cone a few cm behind
    /// another is dropped with the bounces: the one in front still stands for both.
    ///
    /// Before that rule, the strongest echo of each cluster is fitted with its bounced paths
    /// (the image-source geometry, the plane's distance searched out to twice
    /// `multipath_window_m` of extra path): at 0 dB the bounces lengthen
    /// the echo's envelope, the fit of one pulse can then land on a grating lobe, and the fit with
    /// the bounce decides the lobe instead. A bounce that stands (it explains more than a
    /// reportable echo would and its paths look like one) is subtracted with the echo, and its
    /// fitted extra path widens the rule's cone (out to the image's) and lets it look up to half
    /// that path in front, where the fit of the mixture leaves the echo.
    pub fn process(
        &mut self,
        frame: &[i16],
        air_temperature_c: f64,
        out: &mut Detections,
    ) -> Result<(), BeamformerError> {
        out.clear();
        self.set_air(air_temperature_c)?;
        self.front_end(frame)?;
        out.noise_rms = self.noise_var.sqrt();
        let nvar = self.noise_var.max(1e-30);
        let thr = (self.cfg.detection_threshold * self.n as f64 * nvar) as f32;
        let (lo, hi) = self.search_lags();
        // Candidates: local maxima of S over a guard of a quarter template.
        let guard = (self.tmpl_len / 6).max(2);
        self.cand.clear();
        for l in lo..hi {
            let s = self.stat[l];
            if s < thr {
                continue;
            }
            let a = l.saturating_sub(guard).max(lo);
            let b = (l + guard + 1).min(hi);
            if self.stat[a..b].iter().all(|v| *v <= s) && (a..l).all(|i| self.stat[i] < s) {
                if self.cand.len() == MAX_CANDIDATES {
                    break;
                }
                self.cand.push(l);
            }
        }
        let stat = std::mem::take(&mut self.stat);
        self.cand
            .sort_unstable_by(|a, b| stat[*b].total_cmp(&stat[*a]));
        self.stat = stat;
        let mut echoes = [Echo::default(); 8];
        for ci in 0..self.cand.len() {
            let l0 = self.cand[ci];
            // Re-check on the residual: earlier echoes have been subtracted.
            let s: f64 = (0..self.n)
                .map(|ch| self.mf[ch * self.m + l0].norm_sqr() as f64)
                .sum();
            if s < thr as f64 {
                continue;
            }
            let r0 = self.centroid_lag(l0) / self.bb_rate_hz * self.c_m_per_s / 2.0;
            // A candidate far weaker than a detection within the multipath window of it is what
            // that detection's fit left over: the multipath rule drops it whatever its bearing,
            // so its own bounce is not sought.
            let snr_db = 10.0 * (s / (self.n as f64 * nvar)).log10();
            let window = self.cfg.multipath_window_m;
            let residue = out.as_slice().iter().any(|d| {
                (r0 - d.range_m).abs() <= window && snr_db < d.snr_db - MULTIPATH_RESIDUE_DB
            });
            let count = self.fit_range(r0, l0, thr as f64, !residue, &mut echoes);
            for e in echoes.iter().take(count) {
                let det = self.to_detection(e);
                let dup = out.as_slice().iter().any(|d| {
                    (d.range_m - det.range_m).abs() < 0.03
                        && (d.bearing_rad.sin() - det.bearing_rad.sin()).abs()
                            < 0.5 * self.beamwidth_u
                });
                if !dup {
                    out.push(det, e.bounce_path_m);
                }
            }
        }
        if self.cfg.multipath_window_m > 0.0 {
            self.drop_multipath(out);
        }
        Ok(())
    }

    /// Drops the detections that are bounces, or aliases of bounces, of another one in front
    /// (the rule in [`Self::process`]'s docs). Allocates nothing.
    fn drop_multipath(&self, out: &mut Detections) {
        let mut keep = [true; MAX_DETECTIONS];
        let d = out.as_slice();
        let tol = 0.75 * self.beamwidth_u;
        // An alias's fit is pulled by the echo it overlaps: a wider window around the lobe.
        let alias_tol = 2.0 * self.beamwidth_u;
        let period = self.grating_period_u;
        for (i, b) in d.iter().enumerate() {
            let ub = b.bearing_rad.sin();
            for (j, f) in d.iter().enumerate() {
                if i == j || !keep[j] {
                    continue;
                }
                let behind = b.range_m - f.range_m;
                // The fit of an echo mixed with its bounce lands up to half the bounce's extra
                // path behind the echo: its aliases and residues may then sit in front of it.
                let fitted = out.bounce_path_m[j];
                if behind > self.cfg.multipath_window_m || behind < -0.03 - 0.5 * fitted {
                    continue;
                }
                // The span of cones the bounces of `f` arrive from, at `b`'s range, or out to
                // the bounce fitted with `f` (overlapping arrivals bias the ranges fitted to
                // them, so `b` may seem nearer than its bounce is).
                let uf = f.bearing_rad.sin();
                let reach = (2.0 * behind.max(0.0)).max(fitted);
                let u_image = uf * f.range_m / (f.range_m + reach);
                let (lo, hi) = (uf.min(u_image) - tol, uf.max(u_image) + tol);
                let near = behind >= 0.01 || (fitted > 0.0 && behind >= -0.03);
                let bounce = near && (lo..=hi).contains(&ub);
                // Far weaker and overlapping: what the fit of the mixture left over.
                let residue = b.snr_db < f.snr_db - MULTIPATH_RESIDUE_DB;
                let alias = b.snr_db < f.snr_db
                    && [-3.0f64, -2.0, -1.0, 1.0, 2.0, 3.0].iter().any(|m| {
                        let ua = ub - m * period;
                        ua >= lo - alias_tol + tol && ua <= hi + alias_tol - tol
                    });
                if bounce || alias || residue {
                    keep[i] = false;
                    break;
                }
            }
        }
        out.retain(&keep);
    }

    fn search_lags(&self) -> (usize, usize) {
        let to_lag = |r: f64| (2.0 * r / self.c_m_per_s * self.bb_rate_hz) as usize;
        let lo = to_lag(self.cfg.min_range_m).max(2);
        let hi = to_lag(self.cfg.max_range_m).min(self.m.saturating_sub(2));
        (lo, hi.max(lo))
    }

    /// Baseband, matched filter, detection statistic and noise floor.
    fn front_end(&mut self, frame: &[i16]) -> Result<(), BeamformerError> {
        let ns = self.cfg.samples_per_channel;
        if frame.len() != self.n * ns {
            return Err(BeamformerError::FrameSize {
                got: frame.len(),
                elements: self.n,
                samples_per_channel: ns,
            });
        }
        let h = self.half_taps;
        for ch in 0..self.n {
            let src = &frame[ch * ns..(ch + 1) * ns];
            for (d, s) in self.xbuf[h..h + ns].iter_mut().zip(src) {
                *d = *s as f32;
            }
            Decimator {
                x: &self.xbuf,
                re: &self.kern_re,
                im: &self.kern_im,
                rot: &self.rot,
                decim: self.decim,
            }
            .run(&mut self.fft_buf[..self.m]);
            for v in self.fft_buf[self.m..].iter_mut() {
                *v = Complex32::new(0.0, 0.0);
            }
            self.fft
                .process_with_scratch(&mut self.fft_buf, &mut self.fft_scratch);
            for (v, t) in self.fft_buf.iter_mut().zip(&self.tmpl_conj) {
                *v *= *t;
            }
            self.ifft
                .process_with_scratch(&mut self.fft_buf, &mut self.fft_scratch);
            // Lag l of the correlation is at index (l - m0) mod nfft: the last m0 entries, then
            // the first m - m0.
            let dst = &mut self.mf[ch * self.m..(ch + 1) * self.m];
            let (wrapped, direct) = dst.split_at_mut(self.m0);
            wrapped.copy_from_slice(&self.fft_buf[self.nfft - self.m0..]);
            direct.copy_from_slice(&self.fft_buf[..self.m - self.m0]);
        }
        for l in 0..self.m {
            self.stat[l] = (0..self.n)
                .map(|ch| self.mf[ch * self.m + l].norm_sqr())
                .sum();
        }
        let (lo, hi) = self.search_lags();
        let len = hi - lo;
        if len < 8 {
            return Err(BeamformerError::SearchWindow);
        }
        self.sort_buf[..len].copy_from_slice(&self.stat[lo..hi]);
        let (_, med, _) =
            self.sort_buf[..len].select_nth_unstable_by(len / 2, |a, b| a.total_cmp(b));
        self.noise_var = *med as f64 / (self.n as f64 - 1.0 / 3.0);
        Ok(())
    }

    /// Exact two-way delays for (r, u) at each element, in baseband samples, into `tau_buf`.
    #[inline]
    fn delays(&mut self, r: f64, u: f64) {
        let c = self.c_m_per_s;
        let k = self.bb_rate_hz / c;
        for (t, x) in self.tau_buf.iter_mut().zip(&self.x) {
            let back = (r * r - 2.0 * r * x * u + x * x).sqrt();
            *t = (r + back) * k;
        }
    }

    /// Coherent beam `B(r, u)` (complex, averaged over elements) and the envelope beam.
    fn beam(&mut self, r: f64, u: f64) -> ((f64, f64), f64) {
        self.delays(r, u);
        let w_per_sample = 2.0 * PI * self.cfg.carrier_hz / self.bb_rate_hz;
        let (mut re, mut im, mut env) = (0.0f64, 0.0f64, 0.0f64);
        for ch in 0..self.n {
            let p = self.tau_buf[ch];
            let z = interp(&self.mf[ch * self.m..(ch + 1) * self.m], p);
            let (s, co) = fast_sin_cos(w_per_sample * p);
            let (zr, zi) = (z.re as f64, z.im as f64);
            re += zr * co - zi * s;
            im += zr * s + zi * co;
            env += (zr * zr + zi * zi).sqrt();
        }
        let nf = self.n as f64;
        ((re / nf, im / nf), env / nf)
    }

    /// Narrowband beam: the snapshot at lag `l0` phased for (r, u).
    fn beam_narrow(&mut self, r: f64, u: f64, l0: usize) -> (f64, f64) {
        self.delays(r, u);
        let w_per_sample = 2.0 * PI * self.cfg.carrier_hz / self.bb_rate_hz;
        let (mut re, mut im) = (0.0f64, 0.0f64);
        for ch in 0..self.n {
            let z = self.mf[ch * self.m + l0.min(self.m - 1)];
            let (s, co) = fast_sin_cos(w_per_sample * self.tau_buf[ch]);
            let (zr, zi) = (z.re as f64, z.im as f64);
            re += zr * co - zi * s;
            im += zr * s + zi * co;
        }
        let nf = self.n as f64;
        (re / nf, im / nf)
    }

    fn pow_at(&mut self, r: f64, u: f64, narrow: Option<usize>) -> f64 {
        match narrow {
            Some(l0) => {
                let b = self.beam_narrow(r, u, l0);
                b.0 * b.0 + b.1 * b.1
            }
            None => {
                let b = self.beam(r, u).0;
                b.0 * b.0 + b.1 * b.1
            }
        }
    }

    /// Golden-section maximisation of `f` on [a, b].
    fn golden(
        &mut self,
        mut a: f64,
        mut b: f64,
        iters: usize,
        f: impl Fn(&mut Self, f64) -> f64,
    ) -> f64 {
        let g = 0.618_033_988_749_895;
        let mut x1 = b - g * (b - a);
        let mut x2 = a + g * (b - a);
        let mut f1 = f(self, x1);
        let mut f2 = f(self, x2);
        for _ in 0..iters {
            if f1 < f2 {
                a = x1;
                x1 = x2;
                f1 = f2;
                x2 = a + g * (b - a);
                f2 = f(self, x2);
            } else {
                b = x2;
                x2 = x1;
                f2 = f1;
                x1 = b - g * (b - a);
                f1 = f(self, x1);
            }
        }
        0.5 * (a + b)
    }

    /// Fits one echo near range `r0` on the current residual.
    fn fit_one(&mut self, r0: f64, l0: usize, start: Option<(f64, f64)>) -> Echo {
        let narrow = if self.cfg.method == Method::NarrowbandDas {
            Some(l0)
        } else {
            None
        };
        let step = self.u_step;
        let (mut r, mut u) = match start {
            Some(s) => s,
            None => {
                let len = self.grid_pow.len();
                let mut r_best = r0;
                let mut p_best = -1.0;
                for oi in 0..self.r_offset_count {
                    let rr = r0 + self.r_offset_lags[oi] * self.c_m_per_s / (2.0 * self.bb_rate_hz);
                    let mut pmax = 0.0f64;
                    for i in 0..len {
                        let u = -self.u_max + i as f64 * step;
                        let (p, e) = match narrow {
                            Some(l) => {
                                let b = self.beam_narrow(rr, u, l);
                                (b.0 * b.0 + b.1 * b.1, 0.0)
                            }
                            None => {
                                let (b, e) = self.beam(rr, u);
                                (b.0 * b.0 + b.1 * b.1, e)
                            }
                        };
                        pmax = pmax.max(p);
                        if oi == 0 {
                            self.grid_pow[i] = p;
                            self.grid_env[i] = e;
                        } else {
                            self.grid_pow[i] = self.grid_pow[i].max(p);
                            self.grid_env[i] = self.grid_env[i].max(e);
                        }
                    }
                    if pmax > p_best {
                        p_best = pmax;
                        r_best = rr;
                    }
                }
                let best: (f64, usize) = if self.cfg.method == Method::EnvelopePhase {
                    let ie = argmax(&self.grid_env);
                    let uc = -self.u_max + ie as f64 * step;
                    let half = 0.5 * self.grating_period_u;
                    let mut bi = ie;
                    for i in 0..len {
                        let ui = -self.u_max + i as f64 * step;
                        if (ui - uc).abs() <= half && self.grid_pow[i] > self.grid_pow[bi] {
                            bi = i;
                        }
                    }
                    (-self.u_max + bi as f64 * step, bi)
                } else {
                    best_interpolated_peak(&self.grid_pow, -self.u_max, step)
                };
                (r_best, best.0)
            }
        };
        let span = if start.is_some() { 0.5 * step } else { step };
        u = self.golden(u - span, u + span, 14, |s, uu| s.pow_at(r, uu, narrow));
        let dr =
            2.5 / self.bb_rate_hz * self.c_m_per_s / 2.0 * if start.is_some() { 0.5 } else { 1.0 };
        r = self.golden(r - dr, r + dr, 14, |s, rr| s.pow_at(rr, u, None));
        u = self.golden(u - 0.25 * step, u + 0.25 * step, 10, |s, uu| {
            s.pow_at(r, uu, narrow)
        });
        let (amp, _) = self.beam(r, u);
        let power = amp.0 * amp.0 + amp.1 * amp.1;
        let pw = self.pow_at(r, u, narrow);
        // Ambiguity margin from the grid (first fit only).
        let mut rival = 0.0f64;
        if start.is_none() {
            for (i, p) in self.grid_pow.iter().enumerate() {
                let ui = -self.u_max + i as f64 * step;
                if (ui - u).abs() >= self.lobe_width_u {
                    rival = rival.max(*p);
                }
            }
        }
        let margin_db = if rival > 0.0 {
            10.0 * (pw / rival).log10()
        } else {
            99.0
        };
        Echo {
            range_m: r,
            u: u.clamp(-0.999_999, 0.999_999),
            amp,
            power,
            margin_db,
            bounce_path_m: 0.0,
        }
    }

    /// Adds `sign` times the modelled matched-filter response of `e` to the residual.
    fn apply(&mut self, e: &Echo, sign: f32) {
        self.delays(e.range_m, e.u);
        let w_per_sample = 2.0 * PI * self.cfg.carrier_hz / self.bb_rate_hz;
        let tl = self.tmpl_len as f64;
        // Relative amplitude per element: receive directivity and the return path's spreading.
        let k = self.k_rad_per_m;
        let (rx, ry) = (e.range_m * e.u, e.range_m * (1.0 - e.u * e.u).sqrt());
        let mut wsum = 0.0;
        for (w, x) in self.w_buf.iter_mut().zip(&self.x) {
            let back = ((rx - x) * (rx - x) + ry * ry).sqrt();
            *w = piston(k, self.cfg.element_radius_m, (rx - x).atan2(ry)) / back;
            wsum += *w;
        }
        let wnorm = self.n as f64 / wsum;
        for ch in 0..self.n {
            let p = self.tau_buf[ch];
            let (s, co) = fast_sin_cos(-w_per_sample * p);
            let (re, im) = cmul(
                e.amp,
                (co * self.w_buf[ch] * wnorm, s * self.w_buf[ch] * wnorm),
            );
            let a = Complex32::new(re as f32, im as f32) * sign;
            let lo = (p - tl).ceil().max(0.0) as usize;
            let hi = ((p + tl).floor() as usize).min(self.m - 1);
            let row = &mut self.mf[ch * self.m..(ch + 1) * self.m];
            for (l, v) in row.iter_mut().enumerate().take(hi + 1).skip(lo) {
                let q = l as f64 - p + tl;
                *v += a * interp(&self.acf, q);
            }
        }
    }

    /// Successive cancellation with re-fitting at one candidate range; returns the echo count.
    /// Centroid of `S` over the region around `l0` where it exceeds half its peak; for short
    /// pulses (S a comb of the elements' arrivals) of `S` minus its noise mean over the
    /// aperture's delay spread.
    fn centroid_lag(&self, l0: usize) -> f64 {
        if self.r_offset_count > 1 {
            let spread = self.spread_lags;
            let floor = self.noise_var * self.n as f64;
            let (a, b) = (l0.saturating_sub(spread), (l0 + spread + 1).min(self.m));
            let (mut sw, mut sl) = (0.0f64, 0.0f64);
            for l in a..b {
                let w = (self.stat[l] as f64 - 2.0 * floor).max(0.0);
                sw += w;
                sl += w * l as f64;
            }
            return if sw > 0.0 { sl / sw } else { l0 as f64 };
        }
        let half = 0.5 * self.stat[l0];
        let (mut a, mut b) = (l0, l0);
        while a > 0 && self.stat[a - 1] > half && l0 - a < self.tmpl_len {
            a -= 1;
        }
        while b + 1 < self.m && self.stat[b + 1] > half && b - l0 < self.tmpl_len {
            b += 1;
        }
        let (mut sw, mut sl) = (0.0f64, 0.0f64);
        for l in a..=b {
            let w = (self.stat[l] - half) as f64;
            sw += w;
            sl += w * l as f64;
        }
        if sw > 0.0 {
            sl / sw
        } else {
            l0 as f64
        }
    }

    /// Largest `S` of the residual within a quarter template of `l0`.
    fn residual_stat(&self, l0: usize) -> f64 {
        let g = (self.tmpl_len / 4).max(2);
        let (a, b) = (l0.saturating_sub(g), (l0 + g + 1).min(self.m));
        (a..b)
            .map(|l| {
                (0..self.n)
                    .map(|ch| self.mf[ch * self.m + l].norm_sqr() as f64)
                    .sum::<f64>()
            })
            .fold(0.0, f64::max)
    }

    fn fit_range(
        &mut self,
        r0: f64,
        l0: usize,
        thr: f64,
        with_bounce: bool,
        echoes: &mut [Echo; 8],
    ) -> usize {
        let nvar = self.noise_var.max(1e-30);
        let min_pow = 10f64.powf(self.cfg.min_array_snr_db / 10.0) * nvar / self.n as f64;
        let mut count = 0;
        let max = self.cfg.max_echoes_per_range.min(8);
        while count < max {
            let e = self.fit_one(r0, l0, None);
            let strongest = echoes[..count].iter().fold(e.power, |a, x| a.max(x.power));
            if e.power < min_pow
                || e.power < strongest * 10f64.powf(-self.cfg.max_dynamic_range_db / 10.0)
            {
                break;
            }
            self.apply(&e, -1.0);
            echoes[count] = e;
            count += 1;
            if count < max && self.residual_stat(l0) < thr {
                break;
            }
            if count > 1 {
                for _ in 0..2 {
                    for slot in echoes.iter_mut().take(count) {
                        let old = *slot;
                        self.apply(&old, 1.0);
                        // Global re-fit with the other echoes removed (RELAX).
                        let new = self.fit_one(r0, l0, None);
                        self.apply(&new, -1.0);
                        *slot = new;
                    }
                }
            }
        }
        if count > 1 {
            self.resolve_cluster_lobe(l0, count, echoes);
        }
        if count > 0 && with_bounce && self.cfg.multipath_window_m > 0.0 {
            count = self.resolve_bounce_lobe(l0, count, echoes);
        }
        count
    }

    /// Energy of the data explained by an echo at `(r, u)` and its paths over a plane parallel
    /// to the array's axis whose image lies `e` further out on one leg ([`BOUNCE_LEGS`]; `e = 0`:
    /// the echo alone), together with the single echoes `others` (`(r, u)` each: the rest of its
    /// cluster), each path with its own complex amplitude (least squares). The image of the
    /// reflector keeps its coordinate along the array, `r u`, so the path back by the plane
    /// arrives at the elements from `r + e` and a cone `r u / (r + e)`, exactly. In matched-filter
    /// terms: `b^H G^-1 b` with `b_k` the beam of path `k` and `G` the paths' cross
    /// correlations over the elements. Scratch only: allocates nothing.
    fn bounce_score(&mut self, r: f64, u: f64, e: f64, others: &[(f64, f64)]) -> f64 {
        self.bounce_solve(r, u, e, others, None)
    }

    /// [`Self::bounce_score`], and the paths' least-squares amplitudes (beam units x N) into
    /// `amps` when given: the echo's paths first, then `others`. Leaves the paths' delays and
    /// phasors in the scratch.
    fn bounce_solve(
        &mut self,
        r: f64,
        u: f64,
        e: f64,
        others: &[(f64, f64)],
        amps: Option<&mut [(f64, f64); MAX_PATHS]>,
    ) -> f64 {
        let n = self.n;
        let own = if e > 0.0 { BOUNCE_LEGS.len() } else { 1 };
        let nc = (own + others.len()).min(MAX_PATHS);
        let k = self.bb_rate_hz / self.c_m_per_s;
        let w_per_sample = 2.0 * PI * self.cfg.carrier_hz / self.bb_rate_hz;
        let mut b = [(0.0f64, 0.0f64); MAX_PATHS];
        for (c, bc) in b.iter_mut().enumerate().take(nc) {
            // Out-leg length, back-leg range and coordinate along the array of path `c`.
            let (r_out, r_back, along) = if c < own {
                let (out_legs, back_legs) = BOUNCE_LEGS[c];
                (r + out_legs * e, r + back_legs * e, r * u)
            } else {
                let (ro, uo) = others[c - own];
                (ro, ro, ro * uo)
            };
            let (mut re, mut im) = (0.0, 0.0);
            for ch in 0..n {
                let x = self.x[ch];
                let back = (r_back * r_back - 2.0 * along * x + x * x).sqrt();
                let p = (r_out + back) * k;
                let (s, co) = fast_sin_cos(w_per_sample * p);
                self.bounce_tau[c * n + ch] = p;
                self.bounce_phase[c * n + ch] = (co, s);
                let z = interp(&self.mf[ch * self.m..(ch + 1) * self.m], p);
                let (zr, zi) = (z.re as f64, z.im as f64);
                re += zr * co - zi * s;
                im += zr * s + zi * co;
            }
            *bc = (re, im);
        }
        // Cholesky factor of the loaded Gram matrix, then `|L^-1 b|^2`.
        let tl = self.tmpl_len as f64;
        let mut l = [[(0.0f64, 0.0f64); MAX_PATHS]; MAX_PATHS];
        for i in 0..nc {
            for j in 0..=i {
                let mut g = if i == j {
                    (n as f64 * (1.0 + BOUNCE_LOADING), 0.0)
                } else {
                    let (mut re, mut im) = (0.0, 0.0);
                    for ch in 0..n {
                        let d = self.bounce_tau[i * n + ch] - self.bounce_tau[j * n + ch];
                        let r_d = interp(&self.acf, d + tl);
                        let pi = self.bounce_phase[i * n + ch];
                        let pj = self.bounce_phase[j * n + ch];
                        // R(tau_i - tau_j) exp(j w0 (tau_i - tau_j)).
                        let ph = cmul(pi, (pj.0, -pj.1));
                        let v = cmul((r_d.re as f64, r_d.im as f64), ph);
                        re += v.0;
                        im += v.1;
                    }
                    (re, im)
                };
                let (li, lj) = (l[i], l[j]);
                for (a, c) in li.iter().zip(lj.iter()).take(j) {
                    let t = cmul(*a, (c.0, -c.1));
                    g = (g.0 - t.0, g.1 - t.1);
                }
                if i == j {
                    if g.0 <= 1e-9 * n as f64 {
                        return bounce_explained(&l, &b, i, amps);
                    }
                    l[i][i] = (g.0.sqrt(), 0.0);
                } else {
                    l[i][j] = (g.0 / l[j][j].0, g.1 / l[j][j].0);
                }
            }
        }
        bounce_explained(&l, &b, nc, amps)
    }

    /// Subtracts the paths of the echo at `(r, u)` over the plane `e` further out (least-squares
    /// amplitudes, fitted together with `others`, which stay) from the matched-filter outputs.
    fn remove_bounce(&mut self, r: f64, u: f64, e: f64, others: &[(f64, f64)]) {
        let mut amps = [(0.0f64, 0.0f64); MAX_PATHS];
        self.bounce_solve(r, u, e, others, Some(&mut amps));
        let n = self.n;
        let tl = self.tmpl_len as f64;
        for (c, amp) in amps.iter().enumerate().take(BOUNCE_LEGS.len()) {
            for ch in 0..n {
                let p = self.bounce_tau[c * n + ch];
                let ph = self.bounce_phase[c * n + ch];
                let (re, im) = cmul(*amp, (ph.0, -ph.1));
                let a = Complex32::new(re as f32, im as f32);
                let lo = (p - tl).ceil().max(0.0) as usize;
                let hi = ((p + tl).floor() as usize).min(self.m - 1);
                let row = &mut self.mf[ch * self.m..(ch + 1) * self.m];
                for (l, v) in row.iter_mut().enumerate().take(hi + 1).skip(lo) {
                    *v -= a * interp(&self.acf, l as f64 - p + tl);
                }
            }
        }
    }

    /// The ground-bounce hypothesis for an echo at `(r, u)` on a grid of the one-leg extra path
    /// `e` up to twice the multipath window: (explained energy, `e`, explained by the echo alone).
    fn coarse_bounce(&mut self, r: f64, u: f64, others: &[(f64, f64)]) -> (f64, f64, f64) {
        let alone = self.bounce_score(r, u, 0.0, others);
        let e_max = 2.0 * self.cfg.multipath_window_m;
        let mut best = (alone, BOUNCE_STEP_M);
        let mut e = BOUNCE_STEP_M;
        while e <= e_max + 1e-9 {
            let j = self.bounce_score(r, u, e, others);
            if j > best.0 {
                best = (j, e);
            }
            e += BOUNCE_STEP_M;
        }
        (best.0, best.1, alone)
    }

    /// [`Self::coarse_bounce`]'s hypothesis refined in `r`, `u` and `e`: (explained energy, `r`,
    /// `u`, whether the bounce stands (below), `e`).
    fn refine_bounce(
        &mut self,
        r: f64,
        u: f64,
        e0: f64,
        alone: f64,
        others: &[(f64, f64)],
    ) -> (f64, f64, f64, bool, f64) {
        let e_max = 2.0 * self.cfg.multipath_window_m;
        let dr = 1.5 / self.bb_rate_hz * self.c_m_per_s / 2.0;
        let r = self.golden(r - dr, r + dr, 6, |s, rr| s.bounce_score(rr, u, e0, others));
        let step = self.u_step;
        let u = self.golden(u - 0.25 * step, u + 0.25 * step, 6, |s, uu| {
            s.bounce_score(r, uu, e0, others)
        });
        let e = self.golden(
            (e0 - BOUNCE_STEP_M).max(0.25 * BOUNCE_STEP_M),
            (e0 + BOUNCE_STEP_M).min(e_max),
            6,
            |s, ee| s.bounce_score(r, u, ee, others),
        );
        let mut amps = [(0.0f64, 0.0f64); MAX_PATHS];
        let j = self.bounce_solve(r, u, e, others, Some(&mut amps));
        let alone = alone.max(self.bounce_score(r, u, 0.0, others));
        // A bounce stands when it explains what a reportable echo would and 3 % of the echo's
        // energy, and its paths look like one: the two single bounces (one reflection
        // each, nearly one length) within a factor 3 of each other and none above 1.5 times the
        // direct path (a passive surface and a longer path, with room for the fit's noise). A
        // second reflector beside the first has no delayed copy on the first one's bearing.
        let min_gain = (10f64.powf(self.cfg.min_array_snr_db / 10.0) * self.noise_var.max(1e-30))
            .max(BOUNCE_MIN_GAIN * alone);
        let mag = |a: (f64, f64)| a.0.hypot(a.1);
        let (a0, a1, a2) = (mag(amps[0]), mag(amps[1]), mag(amps[2]));
        let paired = a1 <= 3.0 * a2 && a2 <= 3.0 * a1;
        let passive = a1.max(a2).max(mag(amps[3])) <= 1.5 * a0;
        (
            j.max(alone),
            r,
            u,
            j - alone > min_gain && paired && passive,
            e,
        )
    }

    /// The grating-lobe decision of a cluster made with its ground bounce: an echo and its
    /// bounces (delayed copies on nearly its bearing) make a longer envelope than one pulse,
    /// which blunts the envelope's alignment across the aperture that tells the true bearing
    /// from a grating lobe; the fit of one pulse then lands on a lobe. The strongest echo and its
    /// bounce are fitted together at its bearing and at each grating lobe within 6 dB of it, and
    /// the cluster moves, all together, to the bearing whose fit explains most. Records the
    /// fitted bounce on the strongest echo for the multipath rule.
    fn resolve_bounce_lobe(&mut self, l0: usize, count: usize, echoes: &mut [Echo; 8]) -> usize {
        let mut p = 0;
        for (i, e) in echoes.iter().enumerate().take(count) {
            if e.power > echoes[p].power {
                p = i;
            }
        }
        for e in echoes.iter().take(count) {
            self.apply(e, 1.0);
        }
        let prim = echoes[p];
        // The rest of the cluster, moved by `shift` with the strongest echo (where it fits).
        let u_max = self.u_max;
        let others_for = |shift: f64, buf: &mut [(f64, f64); 8]| -> usize {
            let mut k = 0;
            for (i, e) in echoes.iter().enumerate().take(count) {
                if i != p {
                    let u = if (e.u + shift).abs() <= u_max {
                        e.u + shift
                    } else {
                        e.u
                    };
                    buf[k] = (e.range_m, u);
                    k += 1;
                }
            }
            k
        };
        // Hypotheses: the echo's bearing and each grating lobe within 6 dB of it, each with the
        // rest of the cluster moved along, first on the coarse grid of extra paths; the ones
        // within 1 dB of the best are refined and compared.
        let mut hyp = [(0.0f64, 0.0f64, 0.0f64, 0.0f64, 0.0f64); 5];
        let mut nh = 0;
        let period = self.grating_period_u;
        let step = self.u_step;
        let r = prim.range_m;
        let mut others = [(0.0f64, 0.0f64); 8];
        for m in [0.0f64, -2.0, -1.0, 1.0, 2.0] {
            let mut u = prim.u + m * period;
            if u.abs() > self.u_max {
                continue;
            }
            if m != 0.0 {
                u = self.golden(u - 0.5 * step, u + 0.5 * step, 10, |s, v| {
                    s.pow_at(r, v, None)
                });
                if self.pow_at(r, u, None) < 0.25 * prim.power {
                    continue;
                }
            }
            let (j, e, alone) = self.coarse_bounce(r, u, &[]);
            hyp[nh] = (j, m, u, e, alone);
            nh += 1;
        }
        let top = hyp[..nh].iter().fold(0.0f64, |a, h| a.max(h.0));
        let mut j0 = 0.0;
        let mut best = (0.0f64, 0.0f64, 0.0f64, r, prim.u, 0.0f64);
        for h in hyp.iter().take(nh) {
            if h.1 != 0.0 && h.0 < 0.8 * top {
                continue;
            }
            let (j, rb, ub, stands, e) = self.refine_bounce(r, h.2, h.3, h.4, &[]);
            if h.1 == 0.0 {
                j0 = j;
            }
            if j > best.0 {
                best = (j, h.1, if stands { e } else { 0.0 }, rb, ub, h.3);
            }
        }
        // With more echoes in the cluster, the bounce must also stand beside them (two
        // reflectors side by side at one range fit an echo and a bounce between them about as
        // well as they fit themselves), and a move to a lobe must explain more with the rest of
        // the cluster moved along than the cluster left in place.
        if best.2 > 0.0 && count > 1 {
            let k = others_for(best.1 * period, &mut others);
            let (j_move, _, _, stands, _) =
                self.refine_bounce(best.3, best.4, best.5, 0.0, &others[..k]);
            let moved_better = best.1 == 0.0 || {
                let k = others_for(0.0, &mut others);
                let (_, e_stay, alone) = self.coarse_bounce(r, prim.u, &others[..k]);
                let (j_stay, ..) = self.refine_bounce(r, prim.u, e_stay, alone, &others[..k]);
                j_move > j_stay
            };
            if !(stands && moved_better) {
                best.2 = 0.0;
            }
        }
        let (e_best, r_best, u_best) = (best.2, best.3, best.4);
        // Hypotheses are compared by what the echo and its paths explain; unless the winner's
        // bounce stands the cluster is left as fitted: its lobe was decided by the envelope of
        // one pulse ([`Self::fit_one`], [`Self::resolve_cluster_lobe`]).
        if e_best == 0.0 {
            for e in echoes.iter().take(count) {
                self.apply(e, -1.0);
            }
            return count;
        }
        let margin_db = if best.1 == 0.0 {
            prim.margin_db
        } else {
            10.0 * (best.0 / j0.max(1e-30)).log10()
        };
        // The strongest echo at the chosen bearing: it and all its paths leave the data
        // together, so no later candidate finds them again.
        let (amp, _) = self.beam(r_best, u_best);
        let k = others_for(best.1 * period, &mut others);
        self.remove_bounce(r_best, u_best, e_best, &others[..k]);
        let first = Echo {
            range_m: r_best,
            u: u_best.clamp(-0.999_999, 0.999_999),
            amp,
            power: amp.0 * amp.0 + amp.1 * amp.1,
            margin_db,
            bounce_path_m: e_best,
        };
        // The others, moved with it, re-fitted on what is left and kept if they still stand.
        let nvar = self.noise_var.max(1e-30);
        let min_pow = (10f64.powf(self.cfg.min_array_snr_db / 10.0) * nvar / self.n as f64)
            .max(first.power * 10f64.powf(-self.cfg.max_dynamic_range_db / 10.0));
        let shift = best.1 * period;
        let mut kept = [Echo::default(); 8];
        kept[0] = first;
        let mut k = 1;
        for (i, slot) in echoes.iter().enumerate().take(count) {
            if i == p {
                continue;
            }
            let u = if (slot.u + shift).abs() <= self.u_max {
                slot.u + shift
            } else {
                slot.u
            };
            let mut e = self.fit_one(slot.range_m, l0, Some((slot.range_m, u)));
            if e.power < min_pow {
                continue;
            }
            e.margin_db = slot.margin_db;
            self.apply(&e, -1.0);
            kept[k] = e;
            k += 1;
        }
        echoes[..k].copy_from_slice(&kept[..k]);
        k
    }

    /// Residual energy of all channels over the lags a cluster at `l0` can touch.
    fn residual_energy(&self, l0: usize) -> f64 {
        let w = self.tmpl_len + self.spread_lags;
        let (a, b) = (l0.saturating_sub(w), (l0 + w + 1).min(self.m));
        (0..self.n)
            .map(|ch| {
                self.mf[ch * self.m + a..ch * self.m + b]
                    .iter()
                    .map(|v| v.norm_sqr() as f64)
                    .sum::<f64>()
            })
            .sum()
    }

    /// Several echoes fitted at one range can lock, all together, onto a grating lobe (their
    /// carrier phases fit there as well as at the truth). Try the whole set shifted by whole
    /// grating periods and keep the hypothesis that leaves the least residual energy: the
    /// envelope decides, as it does for one echo.
    fn resolve_cluster_lobe(&mut self, l0: usize, count: usize, echoes: &mut [Echo; 8]) {
        let period = self.grating_period_u;
        if period >= 2.0 * self.u_max {
            return;
        }
        let mut best_energy = self.residual_energy(l0);
        let mut trial = [Echo::default(); 8];
        for m in [-2.0f64, -1.0, 1.0, 2.0] {
            let shift = m * period;
            if echoes[..count]
                .iter()
                .any(|e| (e.u + shift).abs() > self.u_max)
            {
                continue;
            }
            for e in echoes.iter().take(count) {
                self.apply(e, 1.0);
            }
            for j in 0..count {
                let start = (echoes[j].range_m, echoes[j].u + shift);
                let mut e = self.fit_one(start.0, l0, Some(start));
                e.margin_db = echoes[j].margin_db;
                self.apply(&e, -1.0);
                trial[j] = e;
            }
            // The same re-fitting the incumbent had, so the comparison is fair.
            for _ in 0..2 {
                for slot in trial.iter_mut().take(count) {
                    let old = *slot;
                    self.apply(&old, 1.0);
                    let mut e = self.fit_one(old.range_m, l0, Some((old.range_m, old.u)));
                    e.margin_db = old.margin_db;
                    self.apply(&e, -1.0);
                    *slot = e;
                }
            }
            let energy = self.residual_energy(l0);
            if energy < best_energy {
                best_energy = energy;
                echoes[..count].copy_from_slice(&trial[..count]);
            } else {
                for e in trial.iter().take(count) {
                    self.apply(e, 1.0);
                }
                for e in echoes.iter().take(count) {
                    self.apply(e, -1.0);
                }
            }
        }
        // Then each echo alone, the others held.
        for slot in echoes.iter_mut().take(count) {
            for m in [-2.0f64, -1.0, 1.0, 2.0] {
                let u = slot.u + m * period;
                if u.abs() > self.u_max {
                    continue;
                }
                let old = *slot;
                self.apply(&old, 1.0);
                let mut e = self.fit_one(old.range_m, l0, Some((old.range_m, u)));
                e.margin_db = old.margin_db;
                self.apply(&e, -1.0);
                let energy = self.residual_energy(l0);
                if energy < best_energy {
                    best_energy = energy;
                    *slot = e;
                } else {
                    self.apply(&e, 1.0);
                    self.apply(&old, -1.0);
                }
            }
        }
    }

    fn to_detection(&self, e: &Echo) -> Detection {
        let nvar = self.noise_var.max(1e-30);
        let nf = self.n as f64;
        // |B|^2 = |a|^2 + sigma^2 / N on average: remove the noise bias.
        let sig = (e.power - nvar / nf).max(1e-3 * nvar / nf);
        let snr = sig / nvar;
        let theta = e.u.asin();
        let k = self.k_rad_per_m;
        let var_u = 1.0 / (2.0 * snr * k * k * self.sum_x2);
        let d = piston(k, self.cfg.transmitter_radius_m, theta)
            * piston(k, self.cfg.element_radius_m, theta);
        let path = 2.0 * e.range_m;
        let strength =
            sig.sqrt() * e.range_m * e.range_m * 10f64.powf(self.absorption_db_per_m * path / 20.0)
                / d.abs().max(1e-3);
        Detection {
            range_m: e.range_m,
            bearing_rad: theta,
            strength,
            snr_db: 10.0 * snr.log10(),
            bearing_std_rad: var_u.sqrt() / theta.cos().max(1e-3),
            ambiguity_margin_db: e.margin_db,
        }
    }

    /// Beam patterns at `range_m` for plots: normalised powers of the narrowband (phase-only,
    /// snapshot at the echo peak), envelope and coherent wideband beams at each `sin(bearing)` in
    /// `u_grid`. Runs the front end on `frame` (no detection).
    #[allow(clippy::too_many_arguments)]
    pub fn beam_patterns(
        &mut self,
        frame: &[i16],
        air_temperature_c: f64,
        range_m: f64,
        u_grid: &[f64],
        narrowband: &mut [f64],
        envelope: &mut [f64],
        wideband: &mut [f64],
    ) -> Result<(), BeamformerError> {
        if narrowband.len() != u_grid.len()
            || envelope.len() != u_grid.len()
            || wideband.len() != u_grid.len()
        {
            return Err(BeamformerError::PatternBuffers);
        }
        if !(range_m > 0.0 && range_m < self.cfg.max_range_m)
            || u_grid.iter().any(|u| u.is_nan() || u.abs() >= 1.0)
        {
            return Err(BeamformerError::PatternRange);
        }
        self.set_air(air_temperature_c)?;
        self.front_end(frame)?;
        // Snapshot lag: the peak of S near the range.
        let l_nom = (2.0 * range_m / self.c_m_per_s * self.bb_rate_hz) as usize;
        let a = l_nom.saturating_sub(self.tmpl_len / 4);
        let b = (l_nom + self.tmpl_len / 4).min(self.m - 1);
        let l0 = (a..=b)
            .max_by(|i, j| self.stat[*i].total_cmp(&self.stat[*j]))
            .unwrap_or(l_nom);
        for (i, u) in u_grid.iter().enumerate() {
            let nb = self.beam_narrow(range_m, *u, l0);
            narrowband[i] = nb.0 * nb.0 + nb.1 * nb.1;
            let (wb, env) = self.beam(range_m, *u);
            wideband[i] = wb.0 * wb.0 + wb.1 * wb.1;
            envelope[i] = env * env;
        }
        for v in [narrowband, envelope, wideband] {
            let mx = v.iter().fold(0.0f64, |a, x| a.max(*x));
            if mx > 0.0 {
                v.iter_mut().for_each(|x| *x /= mx);
            }
        }
        Ok(())
    }
}

/// The front end's low-pass, decimation and mixing to baseband of one channel: `out[i] = rot[i]
/// sum_j x[i decim + j] (re_j + i im_j)`.
struct Decimator<'a> {
    x: &'a [f32],
    re: &'a [f32],
    im: &'a [f32],
    rot: &'a [Complex32],
    decim: usize,
}

impl Decimator<'_> {
    /// With AVX where the CPU has it: the same 8-lane sums in one register each (no fused
    /// multiply-add), so the same bits as without.
    fn run(&self, out: &mut [Complex32]) {
        #[cfg(target_arch = "x86_64")]
        if std::arch::is_x86_feature_detected!("avx") {
            // SAFETY: the CPU has AVX (checked above), all `run_avx` requires.
            unsafe { self.run_avx(out) };
            return;
        }
        self.run_lanes(out);
    }

    #[cfg(target_arch = "x86_64")]
    #[target_feature(enable = "avx")]
    unsafe fn run_avx(&self, out: &mut [Complex32]) {
        self.run_lanes(out);
    }

    #[inline(always)]
    fn run_lanes(&self, out: &mut [Complex32]) {
        let taps = self.re.len();
        for (i, (o, r)) in out.iter_mut().zip(self.rot).enumerate() {
            let seg = &self.x[i * self.decim..i * self.decim + taps];
            let (re, im) = dot2(seg, self.re, self.im);
            *o = *r * Complex32::new(re, im);
        }
    }
}

/// Two dot products of `x` with `a` and `b` (lengths multiples of 8), in 8 lanes.
#[inline(always)]
fn dot2(x: &[f32], a: &[f32], b: &[f32]) -> (f32, f32) {
    let mut ar = [0f32; 8];
    let mut ai = [0f32; 8];
    for ((xc, rc), ic) in x
        .chunks_exact(8)
        .zip(a.chunks_exact(8))
        .zip(b.chunks_exact(8))
    {
        for j in 0..8 {
            ar[j] += xc[j] * rc[j];
            ai[j] += xc[j] * ic[j];
        }
    }
    (ar.iter().sum(), ai.iter().sum())
}

/// sin and cos of `x` (any size) to about 1e-9: reduction to [-pi/4, pi/4] and Taylor series.
#[inline]
fn fast_sin_cos(x: f64) -> (f64, f64) {
    let q = round_half_away(x * (2.0 / PI));
    let r = x - q * (PI / 2.0);
    let r2 = r * r;
    let s = r
        * (1.0
            + r2 * (-1.0 / 6.0
                + r2 * (1.0 / 120.0
                    + r2 * (-1.0 / 5040.0 + r2 * (1.0 / 362_880.0 - r2 / 39_916_800.0)))));
    let c = 1.0
        + r2 * (-0.5
            + r2 * (1.0 / 24.0 + r2 * (-1.0 / 720.0 + r2 * (1.0 / 40_320.0 - r2 / 3_628_800.0))));
    match (q as i64).rem_euclid(4) {
        0 => (s, c),
        1 => (c, -s),
        2 => (-s, -c),
        _ => (-c, s),
    }
}

/// `x.round()` (half away from zero) for |x| < 2^52, branch-free and without the library call
/// `round` is on targets without a rounding instruction: the truncation is exact, and so is
/// the fraction left.
#[inline]
fn round_half_away(x: f64) -> f64 {
    let t = x as i64 as f64;
    let f = x - t;
    t + (f >= 0.5) as i64 as f64 - (f <= -0.5) as i64 as f64
}

/// `|L^-1 b|^2` over the first `nc` components of a Cholesky factor `L`; with `amps`, also the
/// least-squares amplitudes `L^-H L^-1 b` (0 beyond `nc`).
fn bounce_explained(
    l: &[[(f64, f64); MAX_PATHS]; MAX_PATHS],
    b: &[(f64, f64); MAX_PATHS],
    nc: usize,
    amps: Option<&mut [(f64, f64); MAX_PATHS]>,
) -> f64 {
    let mut y = [(0.0f64, 0.0f64); MAX_PATHS];
    let mut sum = 0.0;
    for i in 0..nc {
        let mut v = b[i];
        for q in 0..i {
            let t = cmul(l[i][q], y[q]);
            v = (v.0 - t.0, v.1 - t.1);
        }
        y[i] = (v.0 / l[i][i].0, v.1 / l[i][i].0);
        sum += y[i].0 * y[i].0 + y[i].1 * y[i].1;
    }
    if let Some(a) = amps {
        *a = [(0.0, 0.0); MAX_PATHS];
        for i in (0..nc).rev() {
            let mut v = y[i];
            for q in i + 1..nc {
                let t = cmul((l[q][i].0, -l[q][i].1), a[q]);
                v = (v.0 - t.0, v.1 - t.1);
            }
            a[i] = (v.0 / l[i][i].0, v.1 / l[i][i].0);
        }
    }
    sum
}

/// The grid's local maximum with the highest parabola-interpolated peak (in dB): (u, index).
fn best_interpolated_peak(p: &[f64], u0: f64, step: f64) -> (f64, usize) {
    let mut best = (u0 + argmax(p) as f64 * step, argmax(p), f64::MIN);
    let db = |v: f64| 10.0 * v.max(1e-30).log10();
    for i in 1..p.len().saturating_sub(1) {
        if p[i] >= p[i - 1] && p[i] > p[i + 1] {
            let (a, b, c) = (db(p[i - 1]), db(p[i]), db(p[i + 1]));
            let den = a - 2.0 * b + c;
            let off = if den < 0.0 {
                (0.5 * (a - c) / den).clamp(-0.5, 0.5)
            } else {
                0.0
            };
            let peak = b - 0.25 * (a - c) * off;
            if peak > best.2 {
                best = (u0 + (i as f64 + off) * step, i, peak);
            }
        }
    }
    (best.0, best.1)
}

fn argmax(v: &[f64]) -> usize {
    let mut bi = 0;
    for (i, x) in v.iter().enumerate() {
        if *x > v[bi] {
            bi = i;
        }
    }
    bi
}

#[cfg(test)]
mod tests {
    use super::*;
    use rtcd_sim::sonar::{Reflector, Scene, SonarConfig, SonarSim};

    #[test]
    fn fast_sin_cos_is_libms_to_a_billionth_in_every_quadrant() {
        let quarter = PI / 2.0;
        let edges = (-12..=12).flat_map(|k| {
            let e = k as f64 * quarter / 2.0;
            [e, e - 1e-12, e + 1e-12]
        });
        let spread = (0..20_000).map(|i| (i as f64 - 10_000.0) * 0.0037);
        for x in edges.chain(spread).chain([0.0, 1e3, -2.5e3]) {
            let (s, c) = fast_sin_cos(x);
            let (s_ref, c_ref) = x.sin_cos();
            assert!(
                (s - s_ref).abs() < 1e-9 && (c - c_ref).abs() < 1e-9,
                "x = {x}: ({s}, {c}) vs ({s_ref}, {c_ref})"
            );
        }
    }

    fn bf_for(sim: &SonarSim, method: Method) -> Beamformer {
        let s = sim.config();
        Beamformer::new(BeamformerConfig {
            element_positions_m: sim.element_positions_m().to_vec(),
            carrier_hz: s.carrier_hz,
            sample_rate_hz: s.sample_rate_hz,
            samples_per_channel: s.samples_per_channel,
            pulse: Pulse::Transmitted(s.excitation),
            element_radius_m: s.element_radius_m,
            transmitter_radius_m: s.transmitter_radius_m,
            method,
            ..BeamformerConfig::default()
        })
        .unwrap()
    }

    /// Strength giving per-element post-matched-filter SNR `snr_db` (E / N0).
    fn strength_for(sim: &SonarSim, range_m: f64, bearing_rad: f64, snr_db: f64) -> f64 {
        let e1 = sim.mean_echo_energy_lsb2(&Reflector {
            range_m,
            bearing_rad,
            strength: 1.0,
        });
        let s2 = sim.config().noise_rms_lsb.powi(2) + 1.0 / 12.0;
        (10f64.powf(snr_db / 10.0) * 2.0 * s2 / e1).sqrt()
    }

    /// Renders one echo; returns the measured air temperature of the ping.
    fn one_echo(
        sim: &mut SonarSim,
        frame: &mut [i16],
        r: f64,
        th: f64,
        snr_db: f64,
        ping: u64,
    ) -> f64 {
        let st = strength_for(sim, r, th, snr_db);
        sim.render(
            &Scene {
                reflectors: vec![Reflector {
                    range_m: r,
                    bearing_rad: th,
                    strength: st,
                }],
            },
            ping,
            frame,
        )
        .unwrap()
        .measured_air_temperature_c
    }

    /// The detection nearest in bearing to `th`, if any.
    fn nearest(out: &Detections, th: f64) -> Option<Detection> {
        out.as_slice().iter().copied().min_by(|a, b| {
            (a.bearing_rad - th)
                .abs()
                .total_cmp(&(b.bearing_rad - th).abs())
        })
    }

    #[test]
    fn single_target_at_two_lambda_including_aliased_bearings() {
        let mut sim = SonarSim::new(SonarConfig::uniform(16, 2.0)).unwrap();
        let mut frame = vec![0i16; sim.frame_len()];
        let mut out = Detections::new();
        let mut bf = bf_for(&sim, BeamformerConfig::default().method);
        let mut das = bf_for(&sim, Method::NarrowbandDas);
        let mut das_wrong = 0;
        let bearings = [-55.0f64, -40.0, -28.0, -12.0, 0.0, 12.0, 28.0, 40.0, 55.0];
        for (i, deg) in bearings.iter().enumerate() {
            let r = 1.1 + 0.3 * i as f64;
            let th = deg.to_radians();
            let t_c = one_echo(&mut sim, &mut frame, r, th, 25.0, i as u64);
            bf.process(&frame, t_c, &mut out).unwrap();
            assert_eq!(out.len(), 1, "{deg} deg: {:?}", out.as_slice());
            let d = out.as_slice()[0];
            assert!(
                (d.bearing_rad - th).abs().to_degrees() < 0.1,
                "{deg} deg: got {}",
                d.bearing_rad.to_degrees()
            );
            assert!(
                (d.range_m - r).abs() < 0.005,
                "{deg} deg: range {} vs {r}",
                d.range_m
            );
            assert!((d.snr_db - 25.0).abs() < 2.0, "snr {}", d.snr_db);
            // Conventional (carrier-phase) delay and sum: a grating lobe within 1.5 dB of the peak.
            let grid: Vec<f64> = (0..=960).map(|i| -0.96 + 0.002 * i as f64).collect();
            let (mut nb, mut env, mut wb) = (
                vec![0.0; grid.len()],
                vec![0.0; grid.len()],
                vec![0.0; grid.len()],
            );
            das.beam_patterns(&frame, t_c, r, &grid, &mut nb, &mut env, &mut wb)
                .unwrap();
            let rival = |p: &[f64]| {
                grid.iter()
                    .zip(p)
                    .filter(|(u, _)| (*u - th.sin()).abs() > 0.3)
                    .map(|(_, v)| *v)
                    .fold(0.0, f64::max)
            };
            if rival(&nb) > 10f64.powf(-0.15) {
                das_wrong += 1;
            }
            assert!(
                rival(&wb) < 0.99,
                "{deg} deg: wideband rival lobe {}",
                rival(&wb)
            );
        }
        // Conventional delay and sum must show the ambiguity the method resolves.
        assert!(
            das_wrong >= 6,
            "narrowband DAS ambiguous in only {das_wrong} of {}",
            bearings.len()
        );
    }

    #[test]
    fn monte_carlo_has_no_gross_errors_and_rmse_is_near_the_crb() {
        use rand::{Rng, SeedableRng};
        let mut rng = rand_chacha::ChaCha8Rng::seed_from_u64(11);
        let mut frame = vec![0i16; 16 * 14_600];
        let mut out = Detections::new();
        let (mut sq_err, mut sq_crb, mut gross, trials) = (0.0, 0.0, 0, 40);
        for t in 0..trials {
            // An exact temperature sensor: the bound is the beam former's alone.
            let mut sim = SonarSim::new(SonarConfig {
                seed: 100 + t,
                temperature_sensor_accuracy_c: 0.0,
                temperature_sensor_noise_c: 0.0,
                ..SonarConfig::uniform(16, 2.0)
            })
            .unwrap();
            let mut bf = bf_for(&sim, BeamformerConfig::default().method);
            let th = rng.random_range(-60f64..60.0).to_radians();
            let r = rng.random_range(1.0..4.0);
            let t_c = one_echo(&mut sim, &mut frame, r, th, 20.0, t);
            bf.process(&frame, t_c, &mut out).unwrap();
            let Some(d) = nearest(&out, th) else {
                gross += 1;
                continue;
            };
            if (d.bearing_rad - th).abs().to_degrees() > 3.0 {
                gross += 1;
                continue;
            }
            sq_err += (d.bearing_rad - th).powi(2);
            // CRB at the true SNR of this trial (per element, E / N0).
            let s2 = sim.config().noise_rms_lsb.powi(2) + 1.0 / 12.0;
            let snr = sim.mean_echo_energy_lsb2(&Reflector {
                range_m: r,
                bearing_rad: th,
                strength: strength_for(&sim, r, th, 20.0),
            }) / (2.0 * s2);
            let k = 2.0 * PI / sim.config().wavelength_m();
            let x = sim.element_positions_m();
            let mean = x.iter().sum::<f64>() / x.len() as f64;
            let sx2: f64 = x.iter().map(|v| (v - mean).powi(2)).sum();
            sq_crb += 1.0 / (2.0 * snr * k * k * sx2) / th.cos().powi(2);
        }
        assert_eq!(gross, 0, "gross errors at 20 dB");
        let ratio = (sq_err / sq_crb).sqrt();
        assert!(ratio > 0.7 && ratio < 1.6, "RMSE / CRB = {ratio}");
    }

    #[test]
    fn two_equal_echoes_at_one_range_are_resolved_at_one_and_a_half_beamwidths() {
        let mut sim = SonarSim::new(SonarConfig::uniform(16, 2.0)).unwrap();
        let lambda = sim.config().wavelength_m();
        let mut frame = vec![0i16; sim.frame_len()];
        let mut out = Detections::new();
        let mut bf = bf_for(&sim, BeamformerConfig::default().method);
        let du = 1.5 / (16.0 * 2.0);
        let mut resolved = 0;
        for (i, uc) in [-0.4f64, -0.1, 0.15, 0.35].iter().enumerate() {
            let (u1, u2) = (uc - du / 2.0, uc + du / 2.0);
            let r = 1.8 + 0.2 * i as f64;
            let st = strength_for(&sim, r, uc.asin(), 20.0);
            let scene = Scene {
                reflectors: vec![
                    Reflector {
                        range_m: r,
                        bearing_rad: u1.asin(),
                        strength: st,
                    },
                    Reflector {
                        range_m: r + lambda * [0.15, 0.3, 0.6, 0.8][i],
                        bearing_rad: u2.asin(),
                        strength: st,
                    },
                ],
            };
            let t_c = sim
                .render(&scene, i as u64, &mut frame)
                .unwrap()
                .measured_air_temperature_c;
            bf.process(&frame, t_c, &mut out).unwrap();
            let ok = |u: f64| {
                out.as_slice().iter().any(|d| {
                    (d.bearing_rad.sin() - u).abs() < du / 2.0 && (d.range_m - r).abs() < 0.05
                })
            };
            if ok(u1) && ok(u2) {
                resolved += 1;
            }
        }
        assert_eq!(resolved, 4, "resolved {resolved} of 4");
    }

    #[test]
    fn noise_only_frame_gives_no_detections() {
        let mut sim = SonarSim::new(SonarConfig::default()).unwrap();
        let mut frame = vec![0i16; sim.frame_len()];
        let mut out = Detections::new();
        let mut bf = bf_for(&sim, BeamformerConfig::default().method);
        for ping in 0..5 {
            let t_c = sim
                .render(&Scene::default(), ping, &mut frame)
                .unwrap()
                .measured_air_temperature_c;
            bf.process(&frame, t_c, &mut out).unwrap();
            assert!(out.is_empty(), "false alarms: {:?}", out.as_slice());
            let want = sim.config().noise_rms_lsb;
            // Matched-filter noise is the ADC noise scaled by the filter: just check it is sane.
            assert!(
                out.noise_rms > 0.01 * want && out.noise_rms < want,
                "noise {}",
                out.noise_rms
            );
        }
    }

    #[test]
    fn chirp_at_four_lambda() {
        let chirp = Waveform::Chirp {
            start_hz: 30e3,
            end_hz: 50e3,
            duration_s: 1e-3,
        };
        let cfg = SonarConfig {
            excitation: rtcd_sim::sonar::Excitation::Chirp {
                start_hz: 30e3,
                end_hz: 50e3,
                duration_s: 1e-3,
            },
            element_radius_m: 0.0,
            transmitter_radius_m: 0.0,
            ..SonarConfig::uniform(16, 4.0)
        };
        let mut sim = SonarSim::new(cfg).unwrap();
        let mut frame = vec![0i16; sim.frame_len()];
        let mut out = Detections::new();
        let mut bcfg = bf_for(&sim, Method::WidebandDas).config().clone();
        assert_eq!(bcfg.pulse, Pulse::Transmitted(chirp));
        bcfg.element_radius_m = 0.0;
        bcfg.transmitter_radius_m = 0.0;
        let mut bf = Beamformer::new(bcfg).unwrap();
        for (i, deg) in [-47.0f64, 8.0, 33.0].iter().enumerate() {
            let (r, th) = (1.5 + 0.7 * i as f64, deg.to_radians());
            let t_c = one_echo(&mut sim, &mut frame, r, th, 20.0, i as u64);
            bf.process(&frame, t_c, &mut out).unwrap();
            let d = nearest(&out, th).expect("a detection");
            assert!(
                (d.bearing_rad - th).abs().to_degrees() < 0.1,
                "{deg}: {}",
                d.bearing_rad.to_degrees()
            );
            assert!(
                (d.range_m - r).abs() < 0.005,
                "{deg}: range {} vs {r}",
                d.range_m
            );
        }
    }

    /// A reflector over a reflecting ground whose first bounce comes `behind_m` behind.
    fn over_ground(seed: u64, r: f64, behind_m: f64, reflection: f64) -> SonarSim {
        let depth_m = (behind_m * (r + behind_m)).sqrt();
        SonarSim::new(SonarConfig {
            seed,
            surfaces: vec![rtcd_sim::sonar::Surface::ground(depth_m, reflection)],
            ..SonarConfig::uniform(16, 2.0)
        })
        .unwrap()
    }

    /// With a ground bounce at about the direct echo's strength (two single bounces of 0.5 each)
    /// a few cm behind, no detection strays more than 3 deg from the target; without the
    /// multipath rule the same frames give ghosts.
    #[test]
    fn ground_bounce_gives_no_ghosts() {
        let cases = [
            (-52.0f64, 1.6, 0.03),
            (-27.0, 2.2, 0.12),
            (3.0, 3.1, 0.07),
            (21.0, 1.3, 0.05),
            (44.0, 2.7, 0.10),
            (57.0, 1.9, 0.14),
        ];
        let mut out = Detections::new();
        let mut ghosts_without = 0;
        for (i, (deg, r, behind)) in cases.iter().enumerate() {
            let mut sim = over_ground(40 + i as u64, *r, *behind, 0.5);
            let mut frame = vec![0i16; sim.frame_len()];
            let th = deg.to_radians();
            let t_c = one_echo(&mut sim, &mut frame, *r, th, 20.0, i as u64);
            let mut bf = bf_for(&sim, Method::WidebandDas);
            bf.process(&frame, t_c, &mut out).unwrap();
            let off = |d: &Detection| (d.bearing_rad - th).abs().to_degrees();
            assert!(
                out.as_slice().iter().all(|d| off(d) <= 3.0),
                "{deg} deg, {behind} m behind: {:?}",
                out.as_slice()
            );
            assert!(
                out.as_slice()
                    .iter()
                    .any(|d| off(d) <= 3.0 && (d.range_m - r).abs() < 0.1),
                "{deg} deg: target missed"
            );
            let mut cfg = bf.config().clone();
            cfg.multipath_window_m = 0.0;
            let mut plain = Beamformer::new(cfg).unwrap();
            plain.process(&frame, t_c, &mut out).unwrap();
            ghosts_without += out.as_slice().iter().any(|d| off(d) > 3.0) as usize;
        }
        assert!(ghosts_without >= 1, "the frames must hold ghosts to drop");
    }

    /// The ground-bounce model finds the bounce's extra path: over a ground placed for a bounce
    /// 8 cm behind (one leg 16 cm longer) at about the direct echo's strength, the echo with
    /// its paths explains far more of the data than the echo alone, at the target's bearing.
    #[test]
    fn the_bounce_model_finds_the_extra_path_of_a_ground_bounce() {
        let (r, behind, th) = (2.2, 0.08, 35f64.to_radians());
        let mut sim = over_ground(5, r, behind, 0.5);
        let mut frame = vec![0i16; sim.frame_len()];
        let t_c = one_echo(&mut sim, &mut frame, r, th, 30.0, 0);
        let mut bf = bf_for(&sim, Method::WidebandDas);
        bf.set_air(t_c).unwrap();
        bf.front_end(&frame).unwrap();
        let (_, e0, alone) = bf.coarse_bounce(r, th.sin(), &[]);
        let (j, _, u, stands, e) = bf.refine_bounce(r, th.sin(), e0, alone, &[]);
        assert!(
            stands && (e - 2.0 * behind).abs() < 0.03,
            "extra path {e} m"
        );
        assert!(j > 1.15 * alone, "explained {j} against {alone} alone");
        assert!(
            (u.asin() - th).abs().to_degrees() < 0.2,
            "{}",
            u.asin().to_degrees()
        );
        // Without a ground no bounce stands out of the noise.
        let mut sim = SonarSim::new(SonarConfig {
            seed: 5,
            ..SonarConfig::uniform(16, 2.0)
        })
        .unwrap();
        let t_c = one_echo(&mut sim, &mut frame, r, th, 30.0, 0);
        bf.set_air(t_c).unwrap();
        bf.front_end(&frame).unwrap();
        let (_, e0, alone) = bf.coarse_bounce(r, th.sin(), &[]);
        assert!(!bf.refine_bounce(r, th.sin(), e0, alone, &[]).3);
    }

    /// At 10 dB with a ground bounce as strong as the direct echo, the fit of the echo alone
    /// lands on a grating lobe (30 deg off) in some of these pings; fitted with its bounce, it
    /// does not, and no detection strays more than 3 deg.
    #[test]
    fn zero_db_bounce_does_not_pull_the_fit_onto_a_grating_lobe() {
        let cases = [
            (31.4f64, 2.46, 0.106),
            (-11.6, 2.04, 0.107),
            (12.1, 2.16, 0.076),
            (28.1, 2.25, 0.094),
            (-43.4, 1.98, 0.051),
            (46.6, 3.95, 0.110),
            (-19.1, 2.63, 0.098),
            (6.5, 1.84, 0.102),
        ];
        let mut out = Detections::new();
        let mut bad = Vec::new();
        for (i, (deg, r, behind)) in cases.iter().enumerate() {
            for seed in 0..3u64 {
                let mut sim = over_ground(60 + 10 * i as u64 + seed, *r, *behind, 0.5);
                let mut frame = vec![0i16; sim.frame_len()];
                let th = deg.to_radians();
                let t_c = one_echo(&mut sim, &mut frame, *r, th, 10.0, seed);
                let mut bf = bf_for(&sim, Method::WidebandDas);
                bf.process(&frame, t_c, &mut out).unwrap();
                let off = |d: &Detection| (d.bearing_rad - th).abs().to_degrees();
                let ghost = out.as_slice().iter().any(|d| off(d) > 3.0);
                let hit = out
                    .as_slice()
                    .iter()
                    .any(|d| off(d) <= 3.0 && (d.range_m - r).abs() < 0.1);
                if ghost || !hit {
                    bad.push((*deg, seed, out.as_slice().to_vec()));
                }
            }
        }
        assert!(bad.len() <= 1, "{} bad of 24: {bad:?}", bad.len());
    }

    /// The beam former focuses with the speed of sound of the temperature it is given: in air
    /// at 25 C a reflector at 50 deg is found on its bearing with the measured 25 C and about
    /// (c25 / c20 - 1) tan(50 deg) = 0.6 deg off with the 20 C it was built for.
    #[test]
    fn speed_of_sound_follows_the_measured_temperature() {
        let mut sim = SonarSim::new(SonarConfig {
            temperature_c: 25.0,
            temperature_drift_c: 0.0,
            temperature_sensor_accuracy_c: 0.0,
            temperature_sensor_noise_c: 0.0,
            ..SonarConfig::uniform(16, 2.0)
        })
        .unwrap();
        let mut frame = vec![0i16; sim.frame_len()];
        let th = 50f64.to_radians();
        let t_c = one_echo(&mut sim, &mut frame, 2.0, th, 30.0, 0);
        assert_eq!(t_c, 25.0);
        let mut bf = bf_for(&sim, Method::WidebandDas);
        let mut out = Detections::new();
        bf.process(&frame, t_c, &mut out).unwrap();
        let good = nearest(&out, th).unwrap();
        assert!((good.bearing_rad - th).abs().to_degrees() < 0.1, "{good:?}");
        bf.process(&frame, 20.0, &mut out).unwrap();
        let bad = nearest(&out, th).unwrap();
        let err = (bad.bearing_rad - th).abs().to_degrees();
        assert!(err > 0.4 && err < 0.9, "assumed 20 C: {err} deg off");
    }

    #[test]
    fn bad_input_is_an_error() {
        let mut bf = Beamformer::new(BeamformerConfig::default()).unwrap();
        let mut out = Detections::new();
        assert_eq!(
            bf.process(&[0i16; 100], 20.0, &mut out)
                .unwrap_err()
                .to_string(),
            format!(
                "beamformer: frame has 100 samples, expected 16 x {}",
                BeamformerConfig::default().samples_per_channel
            )
        );
        assert_eq!(
            Beamformer::new(BeamformerConfig {
                element_positions_m: vec![0.0],
                ..BeamformerConfig::default()
            })
            .unwrap_err()
            .to_string(),
            "beamformer: 1 elements; need 2 to 64 finite positions within 1 m"
        );
        assert!(Beamformer::new(BeamformerConfig {
            sample_rate_hz: f64::NAN,
            ..BeamformerConfig::default()
        })
        .is_err());
        assert!(Beamformer::new(BeamformerConfig {
            max_echoes_per_range: 0,
            ..BeamformerConfig::default()
        })
        .is_err());
        let frame = vec![0i16; bf.frame_len()];
        assert_eq!(
            bf.process(&frame, f64::NAN, &mut out)
                .unwrap_err()
                .to_string(),
            "beamformer: air temperature NaN C (or humidity, pressure) out of range"
        );
        assert!(Beamformer::new(BeamformerConfig {
            pulse: Pulse::Transmitted(Waveform::Burst { cycles: 0, q: 20.0 }),
            ..BeamformerConfig::default()
        })
        .unwrap_err()
        .to_string()
        .starts_with("beamformer: transmit waveform: burst of 0 cycles"));
    }
}
