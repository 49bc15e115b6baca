//! rtcd-lab: experiments on rtcd's models and control laws, in lockstep, with figures and plots.

use std::io::IsTerminal;
use std::path::{Path, PathBuf};
use std::process::ExitCode;

use clap::{Parser, Subcommand};
use serde::Serialize;

mod error;
mod export;
mod series;

use error::LabError;

#[derive(Parser)]
#[command(
    name = "rtcd-lab",
    version,
    about = "rtcd's lab: lockstep runs, reproductions of the papers, reports"
)]
struct Cli {
    #[command(subcommand)]
    cmd: Cmd,
}

#[derive(Subcommand)]
enum Cmd {
    /// The daemon's conveyor task in lockstep against the simulated cell (same code as real time).
    Lockstep(rtcd_bench::cli::LockstepArgs),
    /// The conveyor's H-infinity design: generalized plant, gamma and its optimum, the controller
    /// and its poles, the closed loop on the true plant, the synthesis time.
    Hinf {
        /// The task rate the controller is discretised at, Hz.
        #[arg(long, default_value_t = 1000.0)]
        rate_hz: f64,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The SRMS arm: natural frequencies and matrices of the model.
    Srms {
        #[command(subcommand)]
        what: Srms,
    },
    /// The ultrasonic array: simulate pings into files, locate echoes in them.
    Sonar {
        #[command(subcommand)]
        what: Sonar,
    },
    /// The run report of a trace folder (or one trace file): an HTML page with PNG plots.
    Report {
        /// The daemon's trace folder (telemetry.trace_dir) or one trace-<plant>.csv.
        trace: PathBuf,
        /// Where index.html and the images go (default: the trace folder).
        #[arg(long)]
        out: Option<PathBuf>,
    },
    /// A run folder's traces as one MCAP file (Foxglove Studio, PlotJuggler): a channel of
    /// cycles and one of events per plant, in UTC, each field with its unit.
    Export(export::ExportArgs),
    /// The demo's processes at their configured rate for a long run (any length), then the
    /// sequence gaps, overruns, lost trace records and resident memory at start and end.
    Soak {
        /// How long: 90s, 10m, 1h, 1h30m (at most 24 h).
        #[arg(long, default_value = "10m", value_parser = rtcd::cli::parse_duration)]
        duration: std::time::Duration,
        /// A configuration to start from (default: the repository's config/rtcd.toml).
        #[arg(long)]
        config: Option<PathBuf>,
        /// Where the logs, traces and the report go (default: a new folder in the temp dir).
        #[arg(long)]
        dir: Option<PathBuf>,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The demo again and again with a load beside it (CPU-bound processes, or a SCHED_FIFO 95
    /// burst), one row per run: its verdict and what it rests on.
    DemoSeries {
        /// What runs beside the demo.
        #[arg(long, value_enum, default_value = "cpu")]
        load: series::Load,
        /// How many demo runs.
        #[arg(long, default_value_t = 10)]
        runs: usize,
        /// Where each run's files go (run-1, run-2, ...) and series.json.
        #[arg(long)]
        dir: Option<PathBuf>,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The load of a demo series, as a process of its own (started by demo-series).
    #[command(hide = true)]
    Load {
        /// Which load to make.
        #[arg(value_enum)]
        kind: series::Load,
        /// The CPU the load runs on.
        #[arg(long, default_value_t = 0)]
        cpu: usize,
    },
    /// Reproduce a paper's figures.
    Reproduce {
        #[command(subcommand)]
        what: Reproduce,
    },
}

#[derive(Subcommand)]
enum Srms {
    /// The twelve elastic natural frequencies, exact linearised and approximate (39), beside
    /// the paper's Table III.
    Modes {
        /// Joint angle of the pose (all joints), rad.
        #[arg(long, default_value_t = 0.4)]
        theta: f64,
        /// Multiplies the payload's mass and inertia.
        #[arg(long, default_value_t = 1.0)]
        payload_scale: f64,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// How each exact frequency at theta_n = 0.4 moves when one model assumption changes
    /// (+10 % of a mass, inertia, length or stiffness), beside the residual against Table III.
    Sensitivity {
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The closed loop linearised at rest along each Table II manoeuvre: the eigenvalue of
    /// largest real part, the paper's law and the daemon's (the drives' joint loop), continuous
    /// and sampled at 1 kHz.
    Stability {
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Table III's closed-loop roots (mu = 1, 0.99, 0) root by root beside ours, with the
    /// relative differences and the misprint checks (powers of ten, trace, determinant).
    Table3 {
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Table II's measures under the conventions the paper leaves open (rates, Euler sequence,
    /// tracked point, normalisation), each varied alone, beside the paper's (about 5 s).
    Conventions {
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// M(q) and K at q_e = 0, with the coordinate order.
    Matrices {
        /// Joint angle of the pose (all joints), rad.
        #[arg(long, default_value_t = 0.4)]
        theta: f64,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum Sonar {
    /// Render the pings of a scene file into DIR as raw ADC frames, with the true reflectors
    /// (format: the module docs of rtcd_repro::sonar).
    Simulate {
        /// The scene to simulate (e.g. config/scenes/two-targets.toml).
        #[arg(long)]
        scene: PathBuf,
        /// Folder for the output files.
        #[arg(long)]
        out: PathBuf,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Run the beam former on the frames in DIR and compare with the true reflectors.
    Locate {
        /// The folder of ADC frames `sonar simulate` wrote.
        dir: PathBuf,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
}

#[derive(Subcommand)]
enum Reproduce {
    /// Conveyor tracking: settling time and peak error against belt speed, baseline and
    /// predictive, Monte Carlo over the plant's uncertainty, the time-optimal bound, plots.
    Conveyor {
        /// Folder for the PNG plots and report.json.
        #[arg(long, default_value = "lab-out/conveyor")]
        out: PathBuf,
        /// Random plants in the +-30 % box (the 4 corners are always run).
        #[arg(long, default_value_t = 200)]
        trials: usize,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// Damaren's Table II and III: every controller case in lockstep, closed-loop eigenvalues,
    /// the digital controller, plots in the manner of Fig. 3 (about two minutes).
    Damaren {
        /// Folder for the output files.
        #[arg(long, default_value = "lab-out/damaren")]
        out: PathBuf,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
    /// The beam former: Monte Carlo over bearings and SNR for d = lambda/2, 2 lambda, 4 lambda,
    /// gross errors, RMSE beside the Cramer-Rao bound, resolution, range accuracy, plots.
    Sonar {
        /// Folder for the output files.
        #[arg(long, default_value = "lab-out/sonar")]
        out: PathBuf,
        /// Scales the number of Monte Carlo trials (1 = the full run, about a minute and a half).
        #[arg(long, default_value_t = 1.0)]
        scale: f64,
        /// Print the result as JSON.
        #[arg(long)]
        json: bool,
    },
}

/// Prints a report as text or JSON; errors are one line and exit 1.
fn emit<T: Serialize + std::fmt::Display, E: std::fmt::Display>(
    r: Result<T, E>,
    json: bool,
) -> i32 {
    match r {
        Ok(r) if json => match serde_json::to_string_pretty(&r) {
            Ok(s) => {
                println!("{s}");
                0
            }
            Err(e) => {
                eprintln!("rtcd-lab: {e}");
                1
            }
        },
        Ok(r) => {
            println!("{r}");
            0
        }
        Err(e) => {
            eprintln!("rtcd-lab: {e}");
            1
        }
    }
}

/// Progress lines on stderr (also without a terminal: long runs say what they are doing).
fn progress(json: bool) -> impl FnMut(&str) {
    let tty = std::io::stderr().is_terminal();
    move |msg: &str| {
        if !json || tty {
            eprintln!("rtcd-lab: {msg}");
        }
    }
}

fn out_dir(dir: &Path) -> Result<(), LabError> {
    std::fs::create_dir_all(dir).map_err(|source| LabError::CreateDir {
        path: dir.to_path_buf(),
        source,
    })
}

fn soak(
    duration: std::time::Duration,
    config: Option<PathBuf>,
    dir: Option<PathBuf>,
    json: bool,
) -> i32 {
    let seconds = duration.as_secs_f64();
    // The processes are the rtcd binary's subcommands: the one built beside this tool.
    let exe = match rtcd_bench::demo::bench_exe_beside_me() {
        Ok(p) => p,
        Err(e) => {
            eprintln!("rtcd-lab soak: {e}");
            return rtcd::process::EXIT_UNAVAILABLE;
        }
    };
    let opts = rtcd_bench::demo::DemoOptions {
        seconds: Some(seconds),
        json,
        config,
        world: None,
        run_dir: dir,
        exe: Some(exe),
        strict_budgets: false,
    };
    let report = match rtcd_bench::demo::collect(&opts) {
        Ok(r) => r,
        Err(e) => {
            eprintln!("rtcd-lab soak: {e}");
            return rtcd::process::EXIT_FAILURE;
        }
    };
    let v = rtcd_bench::soak::verdict(&report);
    if json {
        let out = serde_json::json!({"verdict": v, "passed": v.passed(), "run": report});
        println!("{}", serde_json::to_string_pretty(&out).unwrap_or_default());
    } else {
        rtcd_bench::demo::print_summary(&report);
        println!(
            "soak {:.0} s: {} cycles, {} overruns; gaps counted: commands {}, sensors {}, reports {}, sonar frames {}; unaccounted commands {}; trace records dropped {}, missing {}",
            v.seconds, v.cycles, v.overruns, v.command_gaps, v.sensor_gaps, v.report_gaps,
            v.sonar_frame_gaps, v.unaccounted_commands, v.trace_records_dropped, v.trace_records_missing
        );
        let growth: Vec<String> = v
            .rss_growth_kib
            .iter()
            .map(|(n, g)| format!("{n} {g:+} KiB"))
            .collect();
        println!(
            "resident memory growth (limit {} KiB): {}",
            rtcd_bench::soak::RSS_GROWTH_LIMIT_KIB,
            growth.join(", ")
        );
        if v.passed() {
            println!("soak passed");
        } else {
            for f in &v.failures {
                println!("soak FAILED: {f}");
            }
        }
    }
    if v.passed() {
        0
    } else {
        1
    }
}

fn main() -> ExitCode {
    rtcd::cli::default_sigpipe();
    let cli = Cli::parse();
    let code = match cli.cmd {
        Cmd::Lockstep(a) => a.run(),
        Cmd::Report { trace, out } => match rtcd_report::render(&trace, out.as_deref()) {
            Ok(r) => {
                println!("{} ({} images)", r.index.display(), r.images.len());
                0
            }
            Err(e) => {
                eprintln!("rtcd-lab report: {e}");
                rtcd::process::EXIT_NOINPUT
            }
        },
        Cmd::Export(a) => a.run(),
        Cmd::Soak {
            duration,
            config,
            dir,
            json,
        } => soak(duration, config, dir, json),
        Cmd::DemoSeries {
            load,
            runs,
            dir,
            json,
        } => series::series(load, runs, dir, json),
        Cmd::Load { kind, cpu } => series::run_load(kind, cpu),
        Cmd::Hinf { rate_hz, json } => emit(rtcd_repro::conveyor::hinf_design(rate_hz), json),
        Cmd::Srms { what } => match what {
            Srms::Modes {
                theta,
                payload_scale,
                json,
            } => emit(rtcd_repro::srms::modes(theta, payload_scale), json),
            Srms::Matrices { theta, json } => emit(rtcd_repro::srms::matrices(theta), json),
            Srms::Sensitivity { json } => emit(rtcd_repro::srms::mode_sensitivity(), json),
            Srms::Table3 { json } => emit(rtcd_repro::srms_table3::table3_closed_loop(), json),
            Srms::Conventions { json } => emit(
                rtcd_repro::srms_conventions::conventions_study(&mut progress(json)),
                json,
            ),
            Srms::Stability { json } => emit(
                rtcd_repro::srms_stability::stability_along_manoeuvres(),
                json,
            ),
        },
        Cmd::Sonar { what } => match what {
            Sonar::Simulate { scene, out, json } => {
                emit(rtcd_repro::sonar::simulate(&scene, &out), json)
            }
            Sonar::Locate { dir, json } => emit(rtcd_repro::sonar::locate(&dir), json),
        },
        Cmd::Reproduce { what } => match what {
            Reproduce::Damaren { out, json } => emit(
                out_dir(&out).and_then(|()| {
                    Ok(rtcd_repro::srms::reproduce_damaren(
                        &out,
                        &mut progress(json),
                    )?)
                }),
                json,
            ),
            Reproduce::Sonar { out, scale, json } => emit(
                out_dir(&out).and_then(|()| {
                    Ok(rtcd_repro::sonar::reproduce(
                        &out,
                        scale,
                        &mut progress(json),
                    )?)
                }),
                json,
            ),
            Reproduce::Conveyor { out, trials, json } => emit(
                out_dir(&out).and_then(|()| {
                    Ok(rtcd_repro::conveyor::reproduce(
                        &out,
                        trials,
                        &mut progress(json),
                    )?)
                }),
                json,
            ),
        },
    };
    rtcd::cli::exit_code(code)
}

#[cfg(test)]
mod cli_tests {
    use clap::CommandFactory;

    #[test]
    fn every_flag_has_help_and_the_command_line_is_consistent() {
        rtcd::cli::check_command_line(super::Cli::command());
    }
}
