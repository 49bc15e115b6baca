//! rtcd-plant: the simulated conveyor cell as a process. Integrates what the actuator reports
//! as applied, samples its sensors at the task's rate, publishes them.

use std::path::Path;
use std::sync::atomic::Ordering;

use rtcd_hal::device::{Sink, Source};
use rtcd_hal::ipc::IpcNode;
use rtcd_hal::services::{Channel, Plant};
use rtcd_hal::wire::{actuator_state, ActuatorReport, ConveyorSensors};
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
    stats.overruns = ticker.overruns();
    stats.final_table_x_m = cell.truth().table_x_m;
    stats.final_true_e_m = cell.truth().e_m;
    super::write_stats(stats_path, &stats)
}
