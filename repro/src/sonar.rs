//! Ultrasonic ADC array: scene simulation, location and its Monte Carlo against the spec's targets.
//!
//! * [`simulate`] renders the pings of a scene file into a directory;
//! * [`locate`] runs the beam former on such a directory and compares with the truth;
//! * [`reproduce`] runs the Monte Carlo over bearing, SNR and spacing and draws the plots.
//!
//! # Scene file (TOML, or JSON when the name ends in `.json`)
//!
//! ```toml
//! pings = 4            # default 1
//! seed = 7             # default 1: array mismatch and noise
//! [array]              # every key optional; defaults shown
//! channels = 16
//! spacing_wavelengths = 2.0
//! geometry = "uniform"             # or "vernier": gaps alternate spacing, second_spacing
//! second_spacing_wavelengths = 2.5
//! excitation = "burst"             # or "chirp" (30-50 kHz, 1 ms)
//! noise_rms_lsb = 4.0
//! temperature_c = 20.0
//! relative_humidity_pct = 50.0
//! gain_mismatch_rms = 0.05
//! phase_mismatch_deg = 1.0
//! temperature_drift_c = 0.0       # amplitude of the true temperature's drift (period 600 s)
//! temperature_sensor_accuracy_c = 0.5   # the sensor's calibration error, uniform in +-
//! temperature_sensor_noise_c = 0.05     # RMS of its reading noise
//! ground_depth_m = 0.3             # a reflecting ground this far below the array (none if absent)
//! ground_reflection = 0.5          # its amplitude reflection coefficient
//! ambient_noise_rms_lsb = 0.0      # band-limited ambient noise (centre 40 kHz, Q 5)
//! [[reflectors]]
//! range_m = 2.0
//! bearing_deg = 15.0   # from broadside, positive towards the last element
//! strength = 100.0     # echo amplitude (LSB) on axis at 1 m out and back, before absorption
//! ```
//!
//! # Raw format written by `simulate` (read by `locate`)
//!
//! * `sonar_frames.i16`: the pings one after another; each ping is `channels` blocks of
//!   `samples_per_channel` samples (channel-major, the daemon's shared-memory layout); every
//!   sample a little-endian `i16` holding the signed 12-bit ADC code (-2048..=2047), sampled at
//!   `sample_rate_hz` from the start of the transmit burst.
//! * `sonar_meta.json`: `format` = `"rtcd-sonar-raw/1"`, `pings`, `channels`,
//!   `samples_per_channel`, `sample_rate_hz`, `carrier_hz`, `speed_of_sound_m_per_s`,
//!   `absorption_db_per_m` (both at the nominal temperature), `element_positions_m`
//!   (transmitter at 0), `seed`, the `array` section as used, `reflectors`: the true list
//!   (`range_m`, `bearing_deg`, `strength`), the same for every ping, and per ping
//!   `air_temperatures_c` (what the sensor measured: what `locate` gives the beam former) and
//!   `true_air_temperatures_c`.
//!
//! # SNR
//!
//! SNR is the per-element post-matched-filter energy-to-noise ratio `E / N0 = sum_k s[k]^2 /
//! (2 sigma^2)` of the echo as received (after spreading, absorption and directivity), with
//! `sigma^2` the ADC noise plus 1/12 LSB^2 of quantisation. With it the phase of one element's
//! matched-filter output has variance `1 / (2 SNR)` and the spec's bound
//! `var(psi) >= 6 / (SNR N (N^2 - 1))` holds as written.

use crate::error::{ArrayError, ReproError};
use plotters::prelude::*;
use rand::{Rng, SeedableRng};
use rand_chacha::ChaCha8Rng;
use rtcd_control::beamformer::{
    Beamformer, BeamformerConfig, Detection, Detections, Method, Pulse,
};
use rtcd_sim::sonar::{Excitation, Geometry, Reflector, Scene, SonarConfig, SonarSim, Surface};
use serde::{Deserialize, Serialize};
use std::f64::consts::PI;
use std::fmt;
use std::path::{Path, PathBuf};
use std::time::Instant;

/// File names in a simulate directory.
pub const FRAMES_FILE: &str = "sonar_frames.i16";
pub const META_FILE: &str = "sonar_meta.json";
pub const FORMAT: &str = "rtcd-sonar-raw/2";

/// The `[array]` section of a scene file.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default, deny_unknown_fields)]
pub struct ArraySpec {
    pub channels: usize,
    pub spacing_wavelengths: f64,
    pub geometry: String,
    pub second_spacing_wavelengths: f64,
    pub excitation: String,
    pub noise_rms_lsb: f64,
    pub temperature_c: f64,
    pub relative_humidity_pct: f64,
    pub gain_mismatch_rms: f64,
    pub phase_mismatch_deg: f64,
    pub temperature_drift_c: f64,
    pub temperature_sensor_accuracy_c: f64,
    pub temperature_sensor_noise_c: f64,
    #[serde(skip_serializing_if = "Option::is_none")]
    pub ground_depth_m: Option<f64>,
    pub ground_reflection: f64,
    pub ambient_noise_rms_lsb: f64,
}

impl Default for ArraySpec {
    fn default() -> Self {
        ArraySpec {
            channels: 16,
            spacing_wavelengths: 2.0,
            geometry: "uniform".into(),
            second_spacing_wavelengths: 2.5,
            excitation: "burst".into(),
            noise_rms_lsb: 4.0,
            temperature_c: 20.0,
            relative_humidity_pct: 50.0,
            gain_mismatch_rms: 0.05,
            phase_mismatch_deg: 1.0,
            temperature_drift_c: 0.0,
            temperature_sensor_accuracy_c: 0.5,
            temperature_sensor_noise_c: 0.05,
            ground_depth_m: None,
            ground_reflection: 0.5,
            ambient_noise_rms_lsb: 0.0,
        }
    }
}

/// A reflector as written in scene and meta files.
#[derive(Debug, Clone, Copy, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields)]
pub struct ReflectorSpec {
    pub range_m: f64,
    pub bearing_deg: f64,
    pub strength: f64,
}

#[derive(Debug, Clone, Deserialize)]
#[serde(deny_unknown_fields)]
struct SceneFile {
    #[serde(default = "one")]
    pings: u64,
    #[serde(default = "one")]
    seed: u64,
    #[serde(default)]
    array: ArraySpec,
    #[serde(default)]
    reflectors: Vec<ReflectorSpec>,
}

fn one() -> u64 {
    1
}

#[derive(Debug, Clone, Serialize, Deserialize)]
struct Meta {
    format: String,
    pings: u64,
    channels: usize,
    samples_per_channel: usize,
    sample_rate_hz: f64,
    carrier_hz: f64,
    speed_of_sound_m_per_s: f64,
    absorption_db_per_m: f64,
    element_positions_m: Vec<f64>,
    seed: u64,
    array: ArraySpec,
    reflectors: Vec<ReflectorSpec>,
    air_temperatures_c: Vec<f64>,
    true_air_temperatures_c: Vec<f64>,
}

/// The simulator configuration an array section describes.
pub fn sonar_config(spec: &ArraySpec, seed: u64) -> Result<SonarConfig, ReproError> {
    let mut c = SonarConfig {
        seed,
        ..SonarConfig::default()
    };
    c.temperature_c = spec.temperature_c;
    c.relative_humidity_pct = spec.relative_humidity_pct;
    let lambda = c.wavelength_m();
    if !(spec.spacing_wavelengths > 0.1 && spec.spacing_wavelengths < 20.0) {
        return Err(ArrayError::Spacing {
            wavelengths: spec.spacing_wavelengths,
        }
        .into());
    }
    c.geometry = match spec.geometry.as_str() {
        "uniform" => Geometry::Uniform {
            count: spec.channels,
            spacing_m: spec.spacing_wavelengths * lambda,
        },
        "vernier" => Geometry::Vernier {
            count: spec.channels,
            spacing_a_m: spec.spacing_wavelengths * lambda,
            spacing_b_m: spec.second_spacing_wavelengths * lambda,
        },
        g => return Err(ArrayError::Geometry { name: g.to_owned() }.into()),
    };
    c.excitation = match spec.excitation.as_str() {
        "burst" => Excitation::Burst {
            cycles: 16,
            q: 20.0,
        },
        "chirp" => Excitation::Chirp {
            start_hz: 30e3,
            end_hz: 50e3,
            duration_s: 1e-3,
        },
        e => return Err(ArrayError::Excitation { name: e.to_owned() }.into()),
    };
    // Elements must fit between their neighbours.
    let min_gap = spec.spacing_wavelengths.min(if spec.geometry == "vernier" {
        spec.second_spacing_wavelengths
    } else {
        f64::MAX
    }) * lambda;
    c.element_radius_m = c.element_radius_m.min(0.45 * min_gap);
    c.noise_rms_lsb = spec.noise_rms_lsb;
    c.gain_mismatch_rms = spec.gain_mismatch_rms;
    c.phase_mismatch_rms_rad = spec.phase_mismatch_deg.to_radians();
    c.temperature_drift_c = spec.temperature_drift_c;
    c.temperature_sensor_accuracy_c = spec.temperature_sensor_accuracy_c;
    c.temperature_sensor_noise_c = spec.temperature_sensor_noise_c;
    c.ambient_noise_rms_lsb = spec.ambient_noise_rms_lsb;
    if let Some(depth_m) = spec.ground_depth_m {
        c.surfaces = vec![Surface::ground(depth_m, spec.ground_reflection)];
    }
    Ok(c)
}

/// The beam-former configuration for the array a simulator configuration describes: its
/// element positions, the transmit waveform it is driven with (the replica is built from the
/// shared definition, never taken from the simulator), its sample rate, element sizes and
/// humidity; default method and thresholds. The speed of sound comes per frame from the
/// measured air temperature.
pub fn beamformer_config(sim: &SonarConfig) -> Result<BeamformerConfig, ReproError> {
    let positions = sim.geometry.positions_m()?;
    Ok(BeamformerConfig {
        element_positions_m: positions,
        carrier_hz: sim.carrier_hz,
        sample_rate_hz: sim.sample_rate_hz,
        samples_per_channel: sim.samples_per_channel,
        relative_humidity_pct: sim.relative_humidity_pct,
        pressure_pa: sim.pressure_pa,
        pulse: Pulse::Transmitted(sim.excitation),
        element_radius_m: sim.element_radius_m,
        transmitter_radius_m: sim.transmitter_radius_m,
        max_range_m: (sim.max_range_m() - 0.1).max(1.0),
        ..BeamformerConfig::default()
    })
}

fn to_reflector(r: &ReflectorSpec) -> Reflector {
    Reflector {
        range_m: r.range_m,
        bearing_rad: r.bearing_deg.to_radians(),
        strength: r.strength,
    }
}

/// What `simulate` wrote.
#[derive(Debug, Clone, Serialize)]
pub struct SimulateReport {
    pub frames_file: PathBuf,
    pub meta_file: PathBuf,
    pub pings: u64,
    pub channels: usize,
    pub samples_per_channel: usize,
    pub bytes: u64,
    pub reflectors: Vec<ReflectorSpec>,
    pub clipped_samples: usize,
}

impl fmt::Display for SimulateReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "sonar simulate: {} pings x {} channels x {} samples ({} bytes)",
            self.pings, self.channels, self.samples_per_channel, self.bytes
        )?;
        writeln!(f, "  frames: {}", self.frames_file.display())?;
        writeln!(f, "  meta:   {}", self.meta_file.display())?;
        writeln!(f, "  clipped samples: {}", self.clipped_samples)?;
        for r in &self.reflectors {
            writeln!(
                f,
                "  reflector: range {:.3} m, bearing {:+.2} deg, strength {:.1}",
                r.range_m, r.bearing_deg, r.strength
            )?;
        }
        Ok(())
    }
}

/// Renders the pings of `scene_file` into `out_dir` in the raw format of the module docs.
pub fn simulate(scene_file: &Path, out_dir: &Path) -> Result<SimulateReport, ReproError> {
    let text = std::fs::read_to_string(scene_file).map_err(ReproError::read(scene_file))?;
    let scene: SceneFile = if scene_file.extension().is_some_and(|e| e == "json") {
        serde_json::from_str(&text).map_err(parse_error(scene_file))?
    } else {
        toml::from_str(&text).map_err(parse_error(scene_file))?
    };
    if scene.pings == 0 || scene.pings > 10_000 {
        return Err(ReproError::Pings {
            path: scene_file.to_path_buf(),
        });
    }
    let cfg = sonar_config(&scene.array, scene.seed)?;
    let mut sim = SonarSim::new(cfg)?;
    let sc = Scene {
        reflectors: scene.reflectors.iter().map(to_reflector).collect(),
    };
    std::fs::create_dir_all(out_dir).map_err(ReproError::create(out_dir))?;
    let mut frame = vec![0i16; sim.frame_len()];
    let mut bytes = Vec::with_capacity(frame.len() * 2 * scene.pings as usize);
    let mut clipped = 0;
    let mut air_temperatures_c = Vec::new();
    let mut true_air_temperatures_c = Vec::new();
    for p in 0..scene.pings {
        let st = sim.render(&sc, p, &mut frame)?;
        clipped += st.clipped_samples;
        air_temperatures_c.push(st.measured_air_temperature_c);
        true_air_temperatures_c.push(st.air_temperature_c);
        for v in &frame {
            bytes.extend_from_slice(&v.to_le_bytes());
        }
    }
    let frames_file = out_dir.join(FRAMES_FILE);
    let meta_file = out_dir.join(META_FILE);
    std::fs::write(&frames_file, &bytes).map_err(ReproError::write(&frames_file))?;
    let c = sim.config();
    let meta = Meta {
        format: FORMAT.into(),
        pings: scene.pings,
        channels: sim.channels(),
        samples_per_channel: sim.samples_per_channel(),
        sample_rate_hz: c.sample_rate_hz,
        carrier_hz: c.carrier_hz,
        speed_of_sound_m_per_s: c.speed_of_sound_m_per_s(),
        absorption_db_per_m: c.absorption_db_per_m(),
        element_positions_m: sim.element_positions_m().to_vec(),
        seed: scene.seed,
        array: scene.array.clone(),
        reflectors: scene.reflectors.clone(),
        air_temperatures_c,
        true_air_temperatures_c,
    };
    let json = serde_json::to_string_pretty(&meta).map_err(ReproError::Serialize)?;
    std::fs::write(&meta_file, json).map_err(ReproError::write(&meta_file))?;
    Ok(SimulateReport {
        frames_file,
        meta_file,
        pings: scene.pings,
        channels: meta.channels,
        samples_per_channel: meta.samples_per_channel,
        bytes: bytes.len() as u64,
        reflectors: scene.reflectors,
        clipped_samples: clipped,
    })
}

fn one_line(s: &str) -> String {
    s.split_whitespace().collect::<Vec<_>>().join(" ")
}

/// A scene's or the metadata's parser error, on one line after the file's name.
fn parse_error<E: fmt::Display>(path: &Path) -> impl FnOnce(E) -> ReproError + '_ {
    move |e| ReproError::Parse {
        path: path.to_path_buf(),
        message: one_line(&e.to_string()),
    }
}

/// A detection as reported.
#[derive(Debug, Clone, Copy, Serialize)]
pub struct DetectionRow {
    pub range_m: f64,
    pub bearing_deg: f64,
    pub strength: f64,
    pub snr_db: f64,
    pub bearing_std_deg: f64,
    pub ambiguity_margin_db: f64,
}

impl From<&Detection> for DetectionRow {
    fn from(d: &Detection) -> Self {
        DetectionRow {
            range_m: d.range_m,
            bearing_deg: d.bearing_rad.to_degrees(),
            strength: d.strength,
            snr_db: d.snr_db,
            bearing_std_deg: d.bearing_std_rad.to_degrees(),
            ambiguity_margin_db: d.ambiguity_margin_db,
        }
    }
}

/// One ping's detections.
#[derive(Debug, Clone, Serialize)]
pub struct PingDetections {
    pub ping: u64,
    pub detections: Vec<DetectionRow>,
}

/// A true reflector against the nearest detection, over all pings.
#[derive(Debug, Clone, Serialize)]
pub struct TruthMatch {
    pub truth: ReflectorSpec,
    /// Pings with a detection within 10 cm and 3 deg.
    pub found_in_pings: u64,
    pub range_rms_error_m: f64,
    pub bearing_rms_error_deg: f64,
}

/// What `locate` found.
#[derive(Debug, Clone, Serialize)]
pub struct LocateReport {
    pub dir: PathBuf,
    pub method: String,
    pub pings: Vec<PingDetections>,
    pub truth: Vec<TruthMatch>,
    pub mean_process_ms: f64,
}

impl fmt::Display for LocateReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "sonar locate {} ({}, {:.2} ms per ping)",
            self.dir.display(),
            self.method,
            self.mean_process_ms
        )?;
        for p in &self.pings {
            writeln!(f, "  ping {}: {} detections", p.ping, p.detections.len())?;
            for d in &p.detections {
                writeln!(
                    f,
                    "    range {:.4} m  bearing {:+8.3} deg (std {:.3})  strength {:8.1}  snr {:5.1} dB  margin {:4.1} dB",
                    d.range_m, d.bearing_deg, d.bearing_std_deg, d.strength, d.snr_db, d.ambiguity_margin_db
                )?;
            }
        }
        for t in &self.truth {
            writeln!(
                f,
                "  truth range {:.3} m bearing {:+.2} deg: found in {}/{} pings, range rms {:.2} mm, bearing rms {:.3} deg",
                t.truth.range_m,
                t.truth.bearing_deg,
                t.found_in_pings,
                self.pings.len(),
                t.range_rms_error_m * 1e3,
                t.bearing_rms_error_deg
            )?;
        }
        Ok(())
    }
}

/// Runs the beam former on the frames `simulate` wrote into `dir`.
pub fn locate(dir: &Path) -> Result<LocateReport, ReproError> {
    let meta_path = dir.join(META_FILE);
    let text = std::fs::read_to_string(&meta_path).map_err(ReproError::read(&meta_path))?;
    let meta: Meta = serde_json::from_str(&text).map_err(parse_error(&meta_path))?;
    if meta.format != FORMAT {
        return Err(ReproError::Format {
            path: meta_path,
            got: meta.format,
            expected: FORMAT,
        });
    }
    let scfg = sonar_config(&meta.array, meta.seed)?;
    let mut bcfg = beamformer_config(&scfg)?;
    bcfg.element_positions_m = meta.element_positions_m.clone();
    bcfg.samples_per_channel = meta.samples_per_channel;
    bcfg.sample_rate_hz = meta.sample_rate_hz;
    let method = format!("{:?}", bcfg.method);
    let mut bf = Beamformer::new(bcfg)?;
    let frames_path = dir.join(FRAMES_FILE);
    let raw = std::fs::read(&frames_path).map_err(ReproError::read(&frames_path))?;
    let frame_len = meta.channels * meta.samples_per_channel;
    if meta.channels != meta.element_positions_m.len()
        || raw.len() != 2 * frame_len * meta.pings as usize
        || meta.air_temperatures_c.len() != meta.pings as usize
    {
        return Err(ReproError::FramesSize {
            path: frames_path,
            bytes: raw.len(),
            pings: meta.pings,
            channels: meta.channels,
            samples_per_channel: meta.samples_per_channel,
        });
    }
    let mut frame = vec![0i16; frame_len];
    let mut out = Detections::new();
    let mut pings = Vec::new();
    let mut secs = 0.0;
    let mut stats: Vec<(u64, f64, f64)> = vec![(0, 0.0, 0.0); meta.reflectors.len()];
    for p in 0..meta.pings as usize {
        let bytes = &raw[2 * frame_len * p..2 * frame_len * (p + 1)];
        for (v, b) in frame.iter_mut().zip(bytes.chunks_exact(2)) {
            *v = i16::from_le_bytes([b[0], b[1]]);
        }
        let t = Instant::now();
        bf.process(&frame, meta.air_temperatures_c[p], &mut out)?;
        secs += t.elapsed().as_secs_f64();
        for (t, s) in meta.reflectors.iter().zip(stats.iter_mut()) {
            let best = out
                .as_slice()
                .iter()
                .filter(|d| (d.range_m - t.range_m).abs() < 0.1)
                .min_by(|a, b| {
                    (a.bearing_rad.to_degrees() - t.bearing_deg)
                        .abs()
                        .total_cmp(&(b.bearing_rad.to_degrees() - t.bearing_deg).abs())
                });
            if let Some(d) = best {
                if (d.bearing_rad.to_degrees() - t.bearing_deg).abs() < 3.0 {
                    s.0 += 1;
                    s.1 += (d.range_m - t.range_m).powi(2);
                    s.2 += (d.bearing_rad.to_degrees() - t.bearing_deg).powi(2);
                }
            }
        }
        pings.push(PingDetections {
            ping: p as u64,
            detections: out.as_slice().iter().map(DetectionRow::from).collect(),
        });
    }
    let truth = meta
        .reflectors
        .iter()
        .zip(stats)
        .map(|(t, s)| TruthMatch {
            truth: *t,
            found_in_pings: s.0,
            range_rms_error_m: if s.0 > 0 {
                (s.1 / s.0 as f64).sqrt()
            } else {
                f64::NAN
            },
            bearing_rms_error_deg: if s.0 > 0 {
                (s.2 / s.0 as f64).sqrt()
            } else {
                f64::NAN
            },
        })
        .collect();
    Ok(LocateReport {
        dir: dir.to_path_buf(),
        method,
        mean_process_ms: 1e3 * secs / meta.pings.max(1) as f64,
        pings,
        truth,
    })
}

// ---------------------------------------------------------------------------------------------
// Monte Carlo

/// One (spacing, method, SNR) cell of the bearing Monte Carlo.
#[derive(Debug, Clone, Serialize)]
pub struct BearingCell {
    pub spacing_wavelengths: f64,
    pub method: String,
    pub snr_db: f64,
    pub trials: usize,
    /// Trials with no detection within 10 cm of the true range.
    pub missed: usize,
    /// Trials missed or more than 3 deg off, over all trials.
    pub gross_error_rate: f64,
    /// RMSE of the bearing over the trials without gross error.
    pub rmse_deg: f64,
    /// Root of the mean Cramer-Rao variance over the same trials.
    pub crb_deg: f64,
    pub rmse_over_crb: f64,
    pub range_rmse_mm: f64,
    /// Upper 95% confidence bound of the gross-error rate (Clopper-Pearson for 0 errors: 3/n).
    pub gross_error_upper95: f64,
}

/// Two-echo resolution at one separation.
#[derive(Debug, Clone, Serialize)]
pub struct ResolutionCell {
    /// Separation in units of lambda / (N d) (in sin(bearing)).
    pub separation_beamwidths: f64,
    pub trials: usize,
    pub resolved_fraction: f64,
}

/// A target of the spec beside what was measured.
#[derive(Debug, Clone, Serialize)]
pub struct TargetRow {
    pub name: String,
    pub target: String,
    pub measured: String,
    pub met: bool,
}

/// The Monte Carlo report.
#[derive(Debug, Clone, Serialize)]
pub struct SonarReport {
    pub default_method: String,
    pub bearing: Vec<BearingCell>,
    pub resolution: Vec<ResolutionCell>,
    /// Resolution at 1.5 beamwidths with the two echoes exactly in phase (worst case).
    pub resolution_in_phase_1p5: ResolutionCell,
    /// The ground-bounce Monte Carlo (multipath), per bounce level and SNR.
    pub ground_bounce: Vec<crate::sonar_channel::BounceCell>,
    /// Bearing accuracy in air 15..25 C: assumed 20 C, then measured.
    pub air: Vec<crate::sonar_channel::AirCell>,
    /// Extended targets (segments of several highlights), along and across the line of sight.
    pub extended: Vec<crate::sonar_targets::ExtendedCell>,
    pub targets: Vec<TargetRow>,
    pub mean_process_ms: f64,
    pub plots: Vec<PathBuf>,
    pub notes: Vec<String>,
}

impl fmt::Display for SonarReport {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "sonar reproduction; default method {}",
            self.default_method
        )?;
        writeln!(f, "bearing Monte Carlo: bearings uniform in -60..60 deg, ranges 1..4 m, N = 16, 16-cycle burst Q 20")?;
        writeln!(f, "  d/lambda  method          SNR dB  trials  miss  gross%  (95% up)  RMSE deg   CRB deg  RMSE/CRB  range mm")?;
        for c in &self.bearing {
            writeln!(
                f,
                "  {:8.1}  {:<14}  {:6.1}  {:6}  {:4}  {:6.2}  ({:6.2})  {:8.4}  {:8.4}  {:8.2}  {:8.2}",
                c.spacing_wavelengths,
                c.method,
                c.snr_db,
                c.trials,
                c.missed,
                100.0 * c.gross_error_rate,
                100.0 * c.gross_error_upper95,
                c.rmse_deg,
                c.crb_deg,
                c.rmse_over_crb,
                c.range_rmse_mm
            )?;
        }
        writeln!(
            f,
            "two equal echoes at one range (d = 2 lambda, 20 dB each, random relative phase):"
        )?;
        for r in &self.resolution {
            writeln!(
                f,
                "  separation {:4.2} lambda/(N d): resolved {:5.1}% of {}",
                r.separation_beamwidths,
                100.0 * r.resolved_fraction,
                r.trials
            )?;
        }
        let r = &self.resolution_in_phase_1p5;
        writeln!(
            f,
            "  in phase, 1.50 lambda/(N d): resolved {:5.1}% of {}",
            100.0 * r.resolved_fraction,
            r.trials
        )?;
        writeln!(f, "ground bounce (d = 2 lambda, bearings -60..60 deg, ranges 1..4 m, first bounce 2-15 cm behind at the level shown, double bounce after it):")?;
        writeln!(
            f,
            "  bounce dB  SNR dB  pings  ghost pings  missed  ghost or missed %  RMSE deg"
        )?;
        for c in &self.ground_bounce {
            writeln!(
                f,
                "  {:9.1}  {:6.1}  {:5}  {:11}  {:6}  {:17.2}  {:8.4}",
                c.level_db,
                c.snr_db,
                c.trials,
                c.ghost_pings,
                c.missed_pings,
                100.0 * c.bad_rate(),
                c.rmse_deg
            )?;
        }
        writeln!(
            f,
            "air 15..25 C (drifting 1 C over 60 s), d = 2 lambda, one reflector:"
        )?;
        writeln!(
            f,
            "  temperature      SNR dB  trials  gross  RMSE deg   CRB deg  RMSE/CRB"
        )?;
        for c in &self.air {
            writeln!(
                f,
                "  {:<15}  {:6.1}  {:6}  {:5}  {:8.4}  {:8.4}  {:8.2}",
                c.temperature_source,
                c.snr_db,
                c.trials,
                c.gross,
                c.rmse_deg,
                c.crb_deg,
                c.rmse_over_crb
            )?;
        }
        writeln!(f, "extended targets (d = 2 lambda, free field, bearings -60..60 deg, ranges 1..4 m, {} highlights with Rayleigh speckle, the expected echo energy a point's at the SNR):", self.extended.first().map_or(0, |c| c.highlights))?;
        writeln!(
            f,
            "  length m  lying   SNR dB  pings  ghost pings  missed  ghost or missed %  on target  centre RMSE deg"
        )?;
        for c in &self.extended {
            writeln!(
                f,
                "  {:8.2}  {:<6}  {:6.1}  {:5}  {:11}  {:6}  {:17.2}  {:9.2}  {:15.3}",
                c.length_m,
                c.orientation,
                c.snr_db,
                c.trials,
                c.ghost_pings,
                c.missed_pings,
                100.0 * c.bad_pings as f64 / c.trials.max(1) as f64,
                c.detections_on_target,
                c.centre_rmse_deg
            )?;
        }
        writeln!(
            f,
            "mean processing time per ping (this run, wall clock): {:.2} ms",
            self.mean_process_ms
        )?;
        writeln!(f, "targets (shared/specs/sonar.md) beside measured:")?;
        for t in &self.targets {
            writeln!(
                f,
                "  [{}] {}: target {}, measured {}",
                if t.met { "met" } else { "NOT met" },
                t.name,
                t.target,
                t.measured
            )?;
        }
        for n in &self.notes {
            writeln!(f, "note: {n}")?;
        }
        for p in &self.plots {
            writeln!(f, "plot: {}", p.display())?;
        }
        Ok(())
    }
}

const METHODS: [Method; 3] = [
    Method::NarrowbandDas,
    Method::EnvelopePhase,
    Method::WidebandDas,
];
const SNRS_DB: [f64; 9] = [-10.0, -5.0, 0.0, 5.0, 10.0, 15.0, 20.0, 25.0, 30.0];
const SPACINGS: [f64; 3] = [0.5, 2.0, 4.0];

/// Strength giving per-element SNR `snr_db` (E / N0) for this reflector on this array.
pub(crate) fn strength_for(sim: &SonarSim, range_m: f64, bearing_rad: f64, snr_db: f64) -> f64 {
    let e1 = sim.mean_echo_energy_lsb2(&Reflector {
        range_m,
        bearing_rad,
        strength: 1.0,
    });
    let s2 = sim.config().noise_rms_lsb.powi(2) + 1.0 / 12.0;
    (10f64.powf(snr_db / 10.0) * 2.0 * s2 / e1).sqrt()
}

/// Cramer-Rao variance of the bearing (rad^2) at per-element SNR `snr` (linear).
pub(crate) fn crb_var_rad2(positions: &[f64], lambda: f64, snr: f64, bearing_rad: f64) -> f64 {
    let mean = positions.iter().sum::<f64>() / positions.len() as f64;
    let sx2: f64 = positions.iter().map(|v| (v - mean).powi(2)).sum();
    let k = 2.0 * PI / lambda;
    1.0 / (2.0 * snr * k * k * sx2) / bearing_rad.cos().powi(2)
}

#[derive(Default, Clone)]
struct Acc {
    trials: usize,
    missed: usize,
    gross: usize,
    sq: f64,
    crb: f64,
    good: usize,
    range_sq: f64,
}

/// The Monte Carlo's array at `spacing_wavelengths`: still air at 20 C and an exact temperature
/// sensor, so that the bearing rows measure the beam former alone (the air's rows set their own).
pub(crate) fn array_config(spacing_wavelengths: f64, seed: u64) -> Result<SonarConfig, ReproError> {
    sonar_config(
        &ArraySpec {
            spacing_wavelengths,
            temperature_sensor_accuracy_c: 0.0,
            temperature_sensor_noise_c: 0.0,
            ..ArraySpec::default()
        },
        seed,
    )
}

/// The Monte Carlo against the spec's targets; `trials_scale` scales every trial count (1.0: the full run).
pub fn reproduce(
    out_dir: &Path,
    trials_scale: f64,
    progress: &mut dyn FnMut(&str),
) -> Result<SonarReport, ReproError> {
    if !(trials_scale > 0.0 && trials_scale <= 100.0) {
        return Err(ReproError::TrialsScale { trials_scale });
    }
    std::fs::create_dir_all(out_dir).map_err(ReproError::create(out_dir))?;
    let trials_for = |base: f64| ((base * trials_scale).round() as usize).max(4);
    let mut rng = ChaCha8Rng::seed_from_u64(2026);
    let default_method = BeamformerConfig::default().method;
    let mut cells = Vec::new();
    let mut proc_secs = 0.0;
    let mut proc_count = 0usize;
    let mut frame = vec![0i16; 16 * rtcd_sim::sonar::SAMPLES_PER_CHANNEL];
    let mut out = Detections::new();
    for &d in &SPACINGS {
        let base_cfg = array_config(d, 0)?;
        let bcfg = beamformer_config(&base_cfg)?;
        let mut bfs: Vec<Beamformer> = METHODS
            .iter()
            .map(|m| {
                Beamformer::new(BeamformerConfig {
                    method: *m,
                    ..bcfg.clone()
                })
            })
            .collect::<Result<_, _>>()?;
        let lambda = base_cfg.wavelength_m();
        for &snr_db in &SNRS_DB {
            // More trials where the gross-error target is judged.
            let base = if d == 2.0 && (10.0..=20.0).contains(&snr_db) {
                800.0
            } else {
                200.0
            };
            let n_trials = trials_for(base);
            let mut acc = vec![Acc::default(); METHODS.len()];
            for t in 0..n_trials {
                let seed: u64 = rng.random();
                let mut sim = SonarSim::new(array_config(d, seed)?)?;
                let th = rng.random_range(-60f64..=60.0).to_radians();
                let r = rng.random_range(1.0..4.0);
                let st = strength_for(&sim, r, th, snr_db);
                let air_c = sim
                    .render(
                        &Scene {
                            reflectors: vec![Reflector {
                                range_m: r,
                                bearing_rad: th,
                                strength: st,
                            }],
                        },
                        t as u64,
                        &mut frame,
                    )?
                    .measured_air_temperature_c;
                let snr = 10f64.powf(snr_db / 10.0);
                let crb = crb_var_rad2(sim.element_positions_m(), lambda, snr, th);
                for (bf, a) in bfs.iter_mut().zip(acc.iter_mut()) {
                    let t0 = Instant::now();
                    bf.process(&frame, air_c, &mut out)?;
                    proc_secs += t0.elapsed().as_secs_f64();
                    proc_count += 1;
                    a.trials += 1;
                    let best = out
                        .as_slice()
                        .iter()
                        .filter(|x| (x.range_m - r).abs() < 0.1)
                        .min_by(|a, b| {
                            (a.bearing_rad - th)
                                .abs()
                                .total_cmp(&(b.bearing_rad - th).abs())
                        });
                    // The reported bearing is the strongest detection near the range.
                    let first = out.as_slice().iter().find(|x| (x.range_m - r).abs() < 0.1);
                    match (first, best) {
                        (Some(f), Some(_)) => {
                            let err = f.bearing_rad - th;
                            if err.abs().to_degrees() > 3.0 {
                                a.gross += 1;
                            } else {
                                a.sq += err * err;
                                a.crb += crb;
                                a.good += 1;
                                a.range_sq += (f.range_m - r).powi(2);
                            }
                        }
                        _ => {
                            a.missed += 1;
                            a.gross += 1;
                        }
                    }
                }
            }
            for (m, a) in METHODS.iter().zip(&acc) {
                let rmse = if a.good > 0 {
                    (a.sq / a.good as f64).sqrt().to_degrees()
                } else {
                    f64::NAN
                };
                let crb = if a.good > 0 {
                    (a.crb / a.good as f64).sqrt().to_degrees()
                } else {
                    f64::NAN
                };
                let rate = a.gross as f64 / a.trials as f64;
                cells.push(BearingCell {
                    spacing_wavelengths: d,
                    method: format!("{m:?}"),
                    snr_db,
                    trials: a.trials,
                    missed: a.missed,
                    gross_error_rate: rate,
                    rmse_deg: rmse,
                    crb_deg: crb,
                    rmse_over_crb: rmse / crb,
                    range_rmse_mm: if a.good > 0 {
                        1e3 * (a.range_sq / a.good as f64).sqrt()
                    } else {
                        f64::NAN
                    },
                    gross_error_upper95: upper95(a.gross, a.trials),
                });
            }
            progress(&format!(
                "sonar: d = {d} lambda, SNR {snr_db:+} dB: {n_trials} trials"
            ));
        }
    }
    // Two-echo resolution at d = 2 lambda, default method.
    let seps = [0.5, 0.75, 1.0, 1.25, 1.5, 2.0, 3.0];
    let mut resolution = Vec::new();
    let n_res = trials_for(200.0);
    let bcfg = beamformer_config(&array_config(2.0, 0)?)?;
    let mut bf = Beamformer::new(bcfg)?;
    for &sep in &seps {
        let f = resolution_trials(&mut bf, sep, n_res, false, &mut rng, &mut frame, &mut out)?;
        resolution.push(ResolutionCell {
            separation_beamwidths: sep,
            trials: n_res,
            resolved_fraction: f,
        });
        progress(&format!(
            "sonar: resolution at {sep} beamwidths: {:.1}%",
            100.0 * f
        ));
    }
    let f_in = resolution_trials(&mut bf, 1.5, n_res, true, &mut rng, &mut frame, &mut out)?;
    let resolution_in_phase_1p5 = ResolutionCell {
        separation_beamwidths: 1.5,
        trials: n_res,
        resolved_fraction: f_in,
    };

    // The channel: ground bounce and the air's temperature.
    let levels = [-6.0, 0.0];
    let ground_bounce = crate::sonar_channel::ground_bounce(
        &levels,
        &[10.0, 15.0, 20.0, 25.0, 30.0],
        trials_for(200.0),
        rng.random(),
        progress,
    )?;
    progress("sonar: air 15..25 C");
    let air =
        crate::sonar_channel::air_temperature(5.0, 20.0, trials_for(800.0), rng.random())?.to_vec();
    progress("sonar: extended targets");
    let extended = crate::sonar_targets::extended_targets(
        &[0.1, 0.3, 0.6],
        &[10.0, 20.0],
        9,
        trials_for(100.0),
        rng.random(),
        progress,
    )?;

    // Targets.
    let dm = format!("{default_method:?}");
    let cell = |d: f64, snr: f64| {
        cells
            .iter()
            .find(|c| c.spacing_wavelengths == d && c.snr_db == snr && c.method == dm)
    };
    let mut targets = Vec::new();
    let (g_n, g_k, g_worst) = cells
        .iter()
        .filter(|c| c.spacing_wavelengths == 2.0 && c.snr_db >= 10.0 && c.method == dm)
        .fold((0usize, 0usize, 0.0f64), |a, c| {
            (
                a.0 + c.trials,
                a.1 + (c.gross_error_rate * c.trials as f64).round() as usize,
                a.2.max(c.gross_error_rate),
            )
        });
    targets.push(TargetRow {
        name: "gross errors, N = 16, d = 2 lambda, SNR >= 10 dB".into(),
        target: "< 0.5%".into(),
        measured: format!(
            "{g_k} of {g_n} trials pooled over 10..30 dB ({:.3}%, 95% upper bound {:.3}%), worst cell {:.2}%",
            100.0 * g_k as f64 / g_n.max(1) as f64,
            100.0 * upper95(g_k, g_n),
            100.0 * g_worst
        ),
        met: g_worst < 0.005,
    });
    if let Some(c) = cell(2.0, 20.0) {
        targets.push(TargetRow {
            name: "bearing RMSE at 20 dB, d = 2 lambda".into(),
            target: "<= 1.5 x CRB".into(),
            measured: format!(
                "{:.4} deg = {:.2} x CRB ({:.4} deg)",
                c.rmse_deg, c.rmse_over_crb, c.crb_deg
            ),
            met: c.rmse_over_crb <= 1.5,
        });
        targets.push(TargetRow {
            name: "range RMSE at 20 dB, d = 2 lambda".into(),
            target: "< 5 mm".into(),
            measured: format!("{:.2} mm", c.range_rmse_mm),
            met: c.range_rmse_mm < 5.0,
        });
    }
    if let Some(r) = resolution.iter().find(|r| r.separation_beamwidths == 1.5) {
        targets.push(TargetRow {
            name: "two equal echoes at one range, 1.5 lambda/(N d)".into(),
            target: ">= 90% resolved".into(),
            measured: format!(
                "{:.1}% (random phase), {:.1}% (in phase)",
                100.0 * r.resolved_fraction,
                100.0 * f_in
            ),
            met: r.resolved_fraction >= 0.9,
        });
    }
    for level in levels {
        let (k, n, up) = crate::sonar_channel::pooled(&ground_bounce, level);
        let worst = ground_bounce
            .iter()
            .filter(|c| c.level_db == level)
            .fold(0.0f64, |a, c| a.max(c.bad_rate()));
        targets.push(TargetRow {
            name: format!(
                "multipath: ground bounce at {level:+} dB, 2-15 cm behind, SNR >= 10 dB"
            ),
            target: "no detection > 3 deg from the true bearing (and the target found) in >= 99% of pings, every SNR cell".into(),
            measured: format!(
                "{:.2}% of {n} pings clean pooled over 10..30 dB ({k} ghost or missed, 95% upper bound {:.2}%), worst cell {:.2}% ghost or missed",
                100.0 * (1.0 - k as f64 / n.max(1) as f64),
                100.0 * up,
                100.0 * worst
            ),
            met: worst <= 0.01,
        });
    }
    if let [assumed, measured] = air.as_slice() {
        targets.push(TargetRow {
            name: "bearing RMSE at 20 dB in air 15..25 C, beam former assuming 20 C (as before)"
                .into(),
            target: "<= 1.5 x CRB".into(),
            measured: format!(
                "{:.4} deg = {:.2} x CRB ({:.4} deg)",
                assumed.rmse_deg, assumed.rmse_over_crb, assumed.crb_deg
            ),
            met: assumed.rmse_over_crb <= 1.5,
        });
        targets.push(TargetRow {
            name: "bearing RMSE at 20 dB in air 15..25 C, beam former on the measured temperature (+-0.5 C sensor)".into(),
            target: "<= 1.5 x CRB".into(),
            measured: format!(
                "{:.4} deg = {:.2} x CRB ({:.4} deg)",
                measured.rmse_deg, measured.rmse_over_crb, measured.crb_deg
            ),
            met: measured.rmse_over_crb <= 1.5,
        });
    }
    let mean_process_ms = 1e3 * proc_secs / proc_count.max(1) as f64;
    targets.push(TargetRow {
        name: "16 x 14,600 frame on one core".into(),
        target: "<= 2 ms (criterion: cargo bench -p rtcd-control --bench beamformer)".into(),
        measured: format!("{mean_process_ms:.2} ms mean wall clock over this run's frames (see the bench for the figure)"),
        met: mean_process_ms <= 2.0,
    });
    progress("sonar: plots");
    let plots = vec![
        plot_beam_patterns(out_dir)?,
        plot_rmse(out_dir, &cells, &dm)?,
        plot_gross(out_dir, &cells)?,
        plot_resolution(out_dir, &resolution)?,
        plot_scene(out_dir)?,
    ];
    let notes = vec![
        "SNR is per element, post matched filter, E/N0 = sum s^2 / (2 sigma^2); CRB = 1/(2 SNR k^2 sum (x - mean x)^2) / cos^2(theta), the spec's 6/(SNR N (N^2-1)) for a uniform line".into(),
        "each trial draws a new array (gain mismatch 5% rms, phase mismatch 1 deg rms, seeded), so the RMSE includes the uncalibrated mismatch".into(),
        "gross error: strongest detection within 10 cm of the true range more than 3 deg off, or no detection there (misses counted as gross)".into(),
        "element radius 3 mm (2 mm at d = lambda/2 so the elements fit); transmitter radius 5 mm; blind zone 0.5 m".into(),
        "the bearing, resolution and range rows run in still air at 20 C with an exact temperature sensor: they measure the beam former alone; the air rows draw the air 15..25 C per trial".into(),
        "extended target: a segment of 9 equally spaced highlights lying along the line of sight (spread in range) or across it (spread in bearing by its length over its range); clean: a detection within its bearing span +-3 deg and range span +-10 cm, none more than 3 deg outside the bearing span; centre RMSE: the strongest such detection's bearing from the segment's centre".into(),
        "ground bounce: the bounce level is the two single-bounce paths' summed amplitude over the direct echo's at the centre element; the path back by the ground arrives from a smaller cone angle (up to 7 deg off at 60 deg), so a detection of it counts as a ghost".into(),
        "temperature sensor: calibration error uniform in +-0.5 C per array plus 0.05 C rms reading noise; a bearing error of about (dT / 2 (273.15 + T)) tan(theta) follows from it, 0.023 deg rms over -60..60 deg, beside a CRB of about 0.024 deg at 20 dB: the sensor class alone puts the RMSE near 1.4 x CRB".into(),
    ];
    Ok(SonarReport {
        default_method: dm,
        bearing: cells,
        resolution,
        resolution_in_phase_1p5,
        ground_bounce,
        air,
        extended,
        targets,
        mean_process_ms,
        plots,
        notes,
    })
}

pub(crate) fn upper95(k: usize, n: usize) -> f64 {
    if n == 0 {
        return 1.0;
    }
    if k == 0 {
        return (3.0 / n as f64).min(1.0);
    }
    let p = k as f64 / n as f64;
    (p + 1.96 * (p * (1.0 - p) / n as f64).sqrt() + 1.0 / n as f64).min(1.0)
}

#[allow(clippy::too_many_arguments)]
fn resolution_trials(
    bf: &mut Beamformer,
    sep: f64,
    trials: usize,
    in_phase: bool,
    rng: &mut ChaCha8Rng,
    frame: &mut [i16],
    out: &mut Detections,
) -> Result<f64, ReproError> {
    let n = 16.0;
    let du = sep / (n * 2.0);
    let mut ok = 0;
    for t in 0..trials {
        let seed: u64 = rng.random();
        let mut sim = SonarSim::new(array_config(2.0, seed)?)?;
        let lambda = sim.config().wavelength_m();
        let uc = rng.random_range(-0.5..0.5);
        let r = rng.random_range(1.2..3.5);
        let (u1, u2) = (uc - du / 2.0, uc + du / 2.0);
        let st = strength_for(&sim, r, f64::asin(uc), 20.0);
        let dr = if in_phase {
            0.0
        } else {
            rng.random_range(0.0..0.5) * lambda
        };
        let scene = Scene {
            reflectors: vec![
                Reflector {
                    range_m: r,
                    bearing_rad: u1.asin(),
                    strength: st,
                },
                Reflector {
                    range_m: r + dr,
                    bearing_rad: u2.asin(),
                    strength: st,
                },
            ],
        };
        let air_c = sim
            .render(&scene, t as u64, frame)?
            .measured_air_temperature_c;
        bf.process(frame, air_c, out)?;
        let found = |u: f64| {
            out.as_slice()
                .iter()
                .any(|d| (d.bearing_rad.sin() - u).abs() < du / 2.0 && (d.range_m - r).abs() < 0.05)
        };
        if found(u1) && found(u2) {
            ok += 1;
        }
    }
    Ok(ok as f64 / trials as f64)
}

fn pe(e: impl std::error::Error + Send + Sync + 'static) -> ReproError {
    ReproError::plot(e)
}

fn plot_beam_patterns(out_dir: &Path) -> Result<PathBuf, ReproError> {
    crate::plot::ensure_font()?;
    let cfg = array_config(2.0, 5)?;
    let mut sim = SonarSim::new(cfg.clone())?;
    let (r, th) = (2.5, 25f64.to_radians());
    let st = strength_for(&sim, r, th, 20.0);
    let mut frame = vec![0i16; sim.frame_len()];
    let air_c = sim
        .render(
            &Scene {
                reflectors: vec![Reflector {
                    range_m: r,
                    bearing_rad: th,
                    strength: st,
                }],
            },
            0,
            &mut frame,
        )?
        .measured_air_temperature_c;
    let mut bf = Beamformer::new(beamformer_config(&cfg)?)?;
    let degs: Vec<f64> = (0..=1600).map(|i| -80.0 + 0.1 * i as f64).collect();
    let u: Vec<f64> = degs.iter().map(|d| d.to_radians().sin()).collect();
    let (mut nb, mut env, mut wb) = (vec![0.0; u.len()], vec![0.0; u.len()], vec![0.0; u.len()]);
    bf.beam_patterns(&frame, air_c, r, &u, &mut nb, &mut env, &mut wb)?;
    let path = out_dir.join("sonar_beam_pattern.png");
    let target = path.clone();
    let root = BitMapBackend::new(&target, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Beam pattern, N = 16, d = 2 lambda, echo at 25 deg, 2.5 m, 20 dB",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(-80f64..80f64, -30f64..1f64)
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("bearing (deg)")
        .y_desc("power (dB)")
        .draw()
        .map_err(pe)?;
    let db = |v: f64| (10.0 * v.max(1e-6).log10()).max(-30.0);
    let series: [(&str, &Vec<f64>, RGBColor); 3] = [
        (
            "narrowband DAS (carrier phase only): grating lobes",
            &nb,
            RED,
        ),
        ("envelope only (coarse, unambiguous)", &env, GREEN),
        (
            "wideband coherent DAS (envelope + phase): resolved",
            &wb,
            BLUE,
        ),
    ];
    for (name, v, col) in series {
        chart
            .draw_series(LineSeries::new(
                degs.iter().zip(v.iter()).map(|(d, p)| (*d, db(*p))),
                col.stroke_width(2),
            ))
            .map_err(pe)?
            .label(name)
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::LowerLeft)
        .draw()
        .map_err(pe)?;
    root.present().map_err(pe)?;
    Ok(path)
}

fn plot_rmse(out_dir: &Path, cells: &[BearingCell], method: &str) -> Result<PathBuf, ReproError> {
    crate::plot::ensure_font()?;
    let path = out_dir.join("sonar_rmse_crb.png");
    let target = path.clone();
    let root = BitMapBackend::new(&target, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            format!("Bearing RMSE (no gross errors) and CRB vs SNR, {method}"),
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-11f64..31f64, (1e-3f64..30f64).log_scale())
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("per-element post-MF SNR E/N0 (dB)")
        .y_desc("bearing error (deg)")
        .draw()
        .map_err(pe)?;
    let colours = [RED, BLUE, GREEN];
    for (d, col) in SPACINGS.iter().zip(colours) {
        let pts: Vec<(f64, f64, f64)> = cells
            .iter()
            .filter(|c| {
                c.spacing_wavelengths == *d
                    && c.method == method
                    && c.rmse_deg.is_finite()
                    && c.rmse_deg > 0.0
            })
            .map(|c| (c.snr_db, c.rmse_deg, c.crb_deg))
            .collect();
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.1)),
                col.stroke_width(2),
            ))
            .map_err(pe)?
            .label(format!("RMSE d = {d} lambda"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2)));
        chart
            .draw_series(pts.iter().map(|p| Circle::new((p.0, p.1), 4, col.filled())))
            .map_err(pe)?;
        chart
            .draw_series(LineSeries::new(
                pts.iter().map(|p| (p.0, p.2)),
                col.mix(0.6).stroke_width(1),
            ))
            .map_err(pe)?
            .label(format!("CRB d = {d} lambda"))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], col.mix(0.6)));
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(pe)?;
    root.present().map_err(pe)?;
    Ok(path)
}

fn plot_gross(out_dir: &Path, cells: &[BearingCell]) -> Result<PathBuf, ReproError> {
    crate::plot::ensure_font()?;
    let path = out_dir.join("sonar_gross_errors.png");
    let target = path.clone();
    let root = BitMapBackend::new(&target, (1000, 600)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Gross-error rate (> 3 deg or missed) vs SNR",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(-11f64..31f64, 0f64..100f64)
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("per-element post-MF SNR E/N0 (dB)")
        .y_desc("gross errors (%)")
        .draw()
        .map_err(pe)?;
    let colours = [
        RED,
        BLUE,
        GREEN,
        MAGENTA,
        CYAN,
        BLACK,
        RGBColor(255, 140, 0),
        RGBColor(128, 0, 128),
        RGBColor(120, 120, 120),
    ];
    let mut i = 0;
    for d in SPACINGS {
        for m in METHODS {
            let name = format!("{m:?}");
            let pts: Vec<(f64, f64)> = cells
                .iter()
                .filter(|c| c.spacing_wavelengths == d && c.method == name)
                .map(|c| (c.snr_db, 100.0 * c.gross_error_rate))
                .collect();
            let col = colours[i % colours.len()];
            i += 1;
            chart
                .draw_series(LineSeries::new(pts, col.stroke_width(2)))
                .map_err(pe)?
                .label(format!("{name}, d = {d} lambda"))
                .legend(move |(x, y)| {
                    PathElement::new(vec![(x, y), (x + 20, y)], col.stroke_width(2))
                });
        }
    }
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(pe)?;
    root.present().map_err(pe)?;
    Ok(path)
}

fn plot_resolution(out_dir: &Path, res: &[ResolutionCell]) -> Result<PathBuf, ReproError> {
    crate::plot::ensure_font()?;
    let path = out_dir.join("sonar_resolution.png");
    let target = path.clone();
    let root = BitMapBackend::new(&target, (800, 500)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Two equal echoes at one range, d = 2 lambda, 20 dB",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(60)
        .build_cartesian_2d(0f64..3.2f64, 0f64..100f64)
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("separation in sin(bearing), units of lambda/(N d)")
        .y_desc("resolved (%)")
        .draw()
        .map_err(pe)?;
    let pts: Vec<(f64, f64)> = res
        .iter()
        .map(|r| (r.separation_beamwidths, 100.0 * r.resolved_fraction))
        .collect();
    chart
        .draw_series(LineSeries::new(pts.clone(), BLUE.stroke_width(2)))
        .map_err(pe)?;
    chart
        .draw_series(pts.iter().map(|p| Circle::new(*p, 4, BLUE.filled())))
        .map_err(pe)?;
    chart
        .draw_series(LineSeries::new(vec![(0.0, 90.0), (3.2, 90.0)], RED))
        .map_err(pe)?;
    root.present().map_err(pe)?;
    Ok(path)
}

fn plot_scene(out_dir: &Path) -> Result<PathBuf, ReproError> {
    crate::plot::ensure_font()?;
    let cfg = array_config(2.0, 9)?;
    let mut sim = SonarSim::new(cfg.clone())?;
    let truth = [
        (0.9, -48.0, 40.0),
        (1.6, -20.0, 80.0),
        (2.2, 5.0, 120.0),
        (2.2, 8.0, 120.0),
        (3.1, 31.0, 400.0),
        (4.2, 55.0, 2500.0),
    ];
    let scene = Scene {
        reflectors: truth
            .iter()
            .map(|t| Reflector {
                range_m: t.0,
                bearing_rad: f64::to_radians(t.1),
                strength: t.2,
            })
            .collect(),
    };
    let mut frame = vec![0i16; sim.frame_len()];
    let air_c = sim
        .render(&scene, 0, &mut frame)?
        .measured_air_temperature_c;
    let mut bf = Beamformer::new(beamformer_config(&cfg)?)?;
    let mut out = Detections::new();
    bf.process(&frame, air_c, &mut out)?;
    let path = out_dir.join("sonar_scene_polar.png");
    let target = path.clone();
    let root = BitMapBackend::new(&target, (900, 700)).into_drawing_area();
    root.fill(&WHITE).map_err(pe)?;
    let mut chart = ChartBuilder::on(&root)
        .caption(
            "Scene (polar view): truth (circles) and detections (crosses), d = 2 lambda",
            ("sans-serif", 20),
        )
        .margin(10)
        .x_label_area_size(40)
        .y_label_area_size(50)
        .build_cartesian_2d(-5f64..5f64, 0f64..5.2f64)
        .map_err(pe)?;
    chart
        .configure_mesh()
        .x_desc("x (m)")
        .y_desc("y (m)")
        .draw()
        .map_err(pe)?;
    for ring in 1..=5 {
        let rr = ring as f64;
        chart
            .draw_series(LineSeries::new(
                (0..=180)
                    .map(|i| f64::to_radians(-90.0 + i as f64))
                    .map(|a| (rr * a.sin(), rr * a.cos())),
                BLACK.mix(0.2),
            ))
            .map_err(pe)?;
    }
    for a in [-60.0f64, -30.0, 0.0, 30.0, 60.0] {
        let a = a.to_radians();
        chart
            .draw_series(LineSeries::new(
                vec![(0.0, 0.0), (5.0 * a.sin(), 5.0 * a.cos())],
                BLACK.mix(0.2),
            ))
            .map_err(pe)?;
    }
    chart
        .draw_series(truth.iter().map(|t| {
            Circle::new(
                (
                    t.0 * f64::to_radians(t.1).sin(),
                    t.0 * f64::to_radians(t.1).cos(),
                ),
                7,
                BLUE.stroke_width(2),
            )
        }))
        .map_err(pe)?
        .label("truth")
        .legend(|(x, y)| Circle::new((x + 10, y), 5, BLUE.stroke_width(2)));
    chart
        .draw_series(out.as_slice().iter().map(|d| {
            Cross::new(
                (
                    d.range_m * d.bearing_rad.sin(),
                    d.range_m * d.bearing_rad.cos(),
                ),
                6,
                RED.stroke_width(2),
            )
        }))
        .map_err(pe)?
        .label("detections")
        .legend(|(x, y)| Cross::new((x + 10, y), 5, RED.stroke_width(2)));
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .draw()
        .map_err(pe)?;
    root.present().map_err(pe)?;
    Ok(path)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn tmp(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("rtcd-sonar-test-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        std::fs::create_dir_all(&d).unwrap();
        d
    }

    #[test]
    fn simulate_then_locate_round_trip() {
        let d = tmp("roundtrip");
        let scene = d.join("scene.toml");
        std::fs::write(
            &scene,
            "pings = 2\nseed = 3\n[array]\nspacing_wavelengths = 2.0\n[[reflectors]]\nrange_m = 2.0\nbearing_deg = 21.0\nstrength = 300.0\n[[reflectors]]\nrange_m = 3.2\nbearing_deg = -37.0\nstrength = 900.0\n",
        )
        .unwrap();
        let s = simulate(&scene, &d.join("out")).unwrap();
        assert_eq!(s.bytes, 2 * 2 * 16 * 14_600);
        assert!(!s.to_string().is_empty());
        let l = locate(&d.join("out")).unwrap();
        assert_eq!(l.pings.len(), 2);
        for t in &l.truth {
            assert_eq!(t.found_in_pings, 2, "{t:?}");
            assert!(
                t.range_rms_error_m < 0.005 && t.bearing_rms_error_deg < 0.2,
                "{t:?}"
            );
        }
        assert!(l.to_string().contains("truth"));
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn bad_inputs_are_one_line_errors() {
        let d = tmp("bad");
        let scene = d.join("scene.json");
        std::fs::write(
            &scene,
            r#"{"array": {"geometry": "spiral"}, "reflectors": []}"#,
        )
        .unwrap();
        let e = simulate(&scene, &d.join("out")).unwrap_err().to_string();
        assert!(e.contains("spiral") && !e.contains('\n'), "{e}");
        std::fs::write(&scene, r#"{"reflectors": [{"range_m": 1.0}]}"#).unwrap();
        let e = simulate(&scene, &d.join("out")).unwrap_err().to_string();
        assert!(!e.contains('\n'), "{e}");
        assert!(locate(&d.join("nothing")).is_err());
        assert!(reproduce(&d, 0.0, &mut |_| {}).is_err());
        let _ = std::fs::remove_dir_all(&d);
    }

    #[test]
    fn crb_matches_the_spec_formula_for_a_uniform_line() {
        let lambda = 0.008575;
        let d = 2.0 * lambda;
        let x: Vec<f64> = (0..16).map(|i| (i as f64 - 7.5) * d).collect();
        let snr = 100.0;
        let var = crb_var_rad2(&x, lambda, snr, 0.0);
        // var(psi) = 6 / (SNR N (N^2 - 1)), psi = 2 pi d sin(theta) / lambda.
        let var_psi = 6.0 / (snr * 16.0 * 255.0);
        let want = var_psi / (2.0 * PI * d / lambda).powi(2);
        assert!((var / want - 1.0).abs() < 1e-9, "{var} vs {want}");
    }
}

#[cfg(test)]
mod full_run {
    /// The full Monte Carlo (minutes in release):
    /// `RTCD_SONAR_SCALE=1 cargo test --release -p rtcd-repro sonar::tests::full_reproduction -- --ignored --nocapture`
    #[test]
    #[ignore]
    fn full_reproduction() {
        let scale: f64 = std::env::var("RTCD_SONAR_SCALE")
            .ok()
            .and_then(|s| s.parse().ok())
            .unwrap_or(1.0);
        let dir =
            std::env::var("RTCD_SONAR_OUT").unwrap_or_else(|_| "/tmp/rtcd-sonar-repro".into());
        let report =
            super::reproduce(std::path::Path::new(&dir), scale, &mut |s| eprintln!("{s}")).unwrap();
        println!("{report}");
        std::fs::write(
            std::path::Path::new(&dir).join("sonar_report.json"),
            serde_json::to_string_pretty(&report).unwrap(),
        )
        .unwrap();
    }
}
