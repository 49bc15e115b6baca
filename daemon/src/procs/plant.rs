//! rtcd-plant: the simulated conveyor cell as a process. Integrates what the actuator reports
//! as applied, samples its sensors at the task's rate, publishes them.

use std::path::Path;
use std::sync::atomic::Ordering;

use rtcd_hal::device::{Sink, Source};
use rtcd_hal::ipc::IpcNode;
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{
    actuator_state, ActuatorReport, ConveyorSensors, SonarFrame, SONAR_CHANNELS,
    SONAR_SAMPLES_PER_CHANNEL,
};
use rtcd_sim::conveyor::ConveyorCell;
use serde::Serialize;

use crate::backend::lockstep::conveyor_sample;
use crate::config::{Config, EXIT_CONFIG, EXIT_UNAVAILABLE};
use crate::rt::setup::{setup_current_thread, RtReport};
use crate::rt::ticker::{RealTicker, Ticker};

pub const ROLE: &str = "plant-conveyor";

#[derive(Debug, Default, Serialize)]
pub struct PlantStats {
    pub samples_published: u64,
    pub reports_received: u64,
    pub report_gaps: u64,
    pub overruns: u64,
    pub final_table_x_m: f64,
    pub final_true_e_m: f64,
    /// Sonar frames published (0 without [sonar]).
    pub sonar_frames: u64,
    pub sonar_errors: u64,
}

pub fn run(config_path: &Path, stats_path: Option<&Path>) -> i32 {
    let cfg = match Config::load(config_path) {
        Ok(c) => c,
        Err(e) => {
            eprintln!("rtcd-plant: {e}");
            return EXIT_CONFIG;
        }
    };
    match run_with(&cfg, stats_path) {
        Ok(()) => 0,
        Err(e) => {
            eprintln!("rtcd-plant: {e}");
            EXIT_UNAVAILABLE
        }
    }
}

fn run_with(cfg: &Config, stats_path: Option<&Path>) -> Result<(), String> {
    let stop = super::stop_flag()?;
    let sonar = if cfg.sonar.enabled {
        let (cfg, stop) = (cfg.clone(), stop.clone());
        let (tx, rx) = std::sync::mpsc::channel();
        let h = std::thread::Builder::new()
            .name("plant-sonar".into())
            .spawn(move || sonar_array(&cfg, &stop, tx))
            .map_err(|e| format!("cannot start the sonar array: {e}"))?;
        rx.recv()
            .map_err(|_| "the sonar array ended during start-up".to_string())??;
        Some(h)
    } else {
        None
    };
    let c = &cfg.conveyor;
    let mut cell =
        ConveyorCell::new(c.plant.params()).map_err(|e| format!("conveyor.plant: {e}"))?;
    // Simulated hardware runs above the daemon and the drive: real hardware is not preempted by
    // the controller it serves.
    let mut rt = RtReport::default();
    setup_current_thread(c.task.priority.saturating_add(2).min(99), None, 0, &mut rt);
    let node = IpcNode::open(&cfg.instance, ROLE)?;
    let mut sensors = node.publisher::<ConveyorSensors>(Plant::Conveyor, Channel::Sensors)?;
    let mut reports = node.subscriber::<ActuatorReport>(Plant::Conveyor, Channel::Reports)?;
    let period_ns = c.task.period_ns();
    let dt_s = period_ns as f64 * 1e-9;
    let mut ticker = RealTicker::new(period_ns);
    let mut stats = PlantStats::default();
    let mut u_v = 0.0;
    let mut report_seq = 0;
    while !stop.load(Ordering::Relaxed) {
        let tick = ticker.wait();
        // Periods the process missed still passed for the physics.
        cell.step(u_v, dt_s * (1 + tick.skipped) as f64);
        if sensors.send(conveyor_sample(&mut cell, report_seq)).is_ok() {
            stats.samples_published += 1;
        }
        if let Ok((Some(r), read)) = reports.read_latest() {
            stats.reports_received += read.taken as u64;
            stats.report_gaps += read.gaps;
            report_seq = r.header.seq;
            u_v = if r.state == actuator_state::DRIVING {
                r.applied[0]
            } else {
                0.0
            };
        }
    }
    // Reports still queued when the stop came were delivered, not lost: take them into the count.
    if let Ok((_, read)) = reports.read_latest() {
        stats.reports_received += read.taken as u64;
        stats.report_gaps += read.gaps;
    }
    stats.overruns = ticker.overruns();
    stats.final_table_x_m = cell.truth().table_x_m;
    stats.final_true_e_m = cell.truth().e_m;
    if let Some(h) = sonar {
        let (frames, errors) = h.join().unwrap_or((0, 1));
        stats.sonar_frames = frames;
        stats.sonar_errors = errors;
    }
    super::write_stats(stats_path, &stats)
}

/// The simulated ultrasonic array: renders each ping straight into a loaned shared-memory frame
/// at the ping rate, with the configured reflectors and those of the intruder file.
fn sonar_array(
    cfg: &Config,
    stop: &std::sync::atomic::AtomicBool,
    ready: std::sync::mpsc::Sender<Result<(), String>>,
) -> (u64, u64) {
    let setup = (|| {
        let array = crate::tasks::sonar::SimulatedArray::new(&cfg.sonar)?;
        if array.frame_len() != SONAR_CHANNELS * SONAR_SAMPLES_PER_CHANNEL {
            return Err(format!(
                "sonar: the array renders {} samples, a frame holds {}",
                array.frame_len(),
                SONAR_CHANNELS * SONAR_SAMPLES_PER_CHANNEL
            ));
        }
        let node = IpcNode::open(&cfg.instance, "plant-sonar")?;
        let frames = node.publisher::<SonarFrame>(Plant::Sonar, Channel::Frames)?;
        Ok::<_, String>((array, node, frames))
    })();
    let (mut array, _node, mut frames) = match setup {
        Ok(s) => s,
        Err(e) => {
            let _ = ready.send(Err(e));
            return (0, 1);
        }
    };
    let _ = ready.send(Ok(()));
    let mut rt = RtReport::default();
    setup_current_thread(cfg.sonar.priority, None, 0, &mut rt);
    let intruder_file = cfg
        .sonar
        .intruder_file
        .as_ref()
        .map(std::path::PathBuf::from);
    let mut ticker = RealTicker::new((1e9 / cfg.sonar.ping_rate_hz) as u64);
    let (mut sent, mut errors) = (0u64, 0u64);
    let mut ping = 0u64;
    let mut last_intruders = None;
    while !stop.load(Ordering::Relaxed) {
        ticker.wait();
        if let Some(path) = &intruder_file {
            match crate::tasks::sonar::read_intruders(path) {
                Ok(list) => {
                    if last_intruders.as_ref() != Some(&list.len()) {
                        eprintln!(
                            "rtcd-plant: sonar scene: {} intruder(s) from {}",
                            list.len(),
                            path.display()
                        );
                        last_intruders = Some(list.len());
                    }
                    array.set_intruders(&list);
                }
                Err(e) => {
                    errors += 1;
                    eprintln!("rtcd-plant: {e}");
                }
            }
        }
        let mut result = Ok(());
        let sent_ok = frames.send_in_place(|f| {
            f.ping = ping;
            f.channels = SONAR_CHANNELS as u32;
            f.samples_per_channel = SONAR_SAMPLES_PER_CHANNEL as u32;
            result = array.render(ping, &mut f.samples);
        });
        match (sent_ok, result) {
            (Ok(_), Ok(())) => sent += 1,
            _ => errors += 1,
        }
        ping += 1;
    }
    (sent, errors)
}
