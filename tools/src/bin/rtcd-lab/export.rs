//! `rtcd-lab export --mcap RUN_DIR`: a run folder's traces as one MCAP file
//! ([`rtcd_report::mcap`]), with the exit codes of the other subcommands.

use std::path::{Path, PathBuf};

use rtcd_report::mcap::ExportError;

use rtcd::process::EXIT_NOINPUT;

/// The arguments of `rtcd-lab export`.
#[derive(Debug, clap::Args)]
pub struct ExportArgs {
    /// Write the run folder's traces as MCAP (the one format there is now).
    #[arg(long, required = true)]
    pub mcap: bool,
    /// The run folder: trace-<plant>.csv (and rotated parts), run.json or summary.json.
    pub run_dir: PathBuf,
    /// The MCAP file to write (default: RUN_DIR/run.mcap).
    #[arg(long)]
    pub out: Option<PathBuf>,
    /// The UTC of the traces' first row, RFC 3339 (2026-12-18T10:30:00Z), for a folder whose
    /// run.json and summary.json do not give the run's start.
    #[arg(long)]
    pub assume_start_utc: Option<String>,
}

/// The exit code of a refused export.
fn exit_code(e: &ExportError) -> i32 {
    match e {
        ExportError::StartUtc { .. } => rtcd::process::EXIT_USAGE,
        ExportError::Create { .. } | ExportError::Mcap { .. } => rtcd::process::EXIT_CANTCREAT,
        _ => EXIT_NOINPUT,
    }
}

impl ExportArgs {
    pub fn run(&self) -> i32 {
        let out = self.out.as_deref().map(Path::to_path_buf);
        match rtcd_report::mcap::export(
            &self.run_dir,
            out.as_deref(),
            self.assume_start_utc.as_deref(),
        ) {
            Ok(done) => {
                println!("{done}");
                rtcd::process::EXIT_OK
            }
            Err(e) => {
                eprintln!("rtcd-lab export: {e}");
                exit_code(&e)
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use rtcd::lifecycle::{State, StopCause};
    use rtcd::safety::Fault;
    use rtcd::telemetry::summary::{conveyor_mode, srms_mode};
    use rtcd_report::mcap::columns::{
        description_of, CONVEYOR_MODES, CYCLE_COLUMNS, FAULTS, SRMS_MODES, STOP_CAUSES,
    };
    use rtcd_report::trace::STATE_NAMES;

    #[test]
    fn the_export_s_code_names_are_the_daemon_s() {
        for code in 0..=u8::MAX {
            let daemon = State::from_u8(code).map(State::as_str);
            assert_eq!(
                STATE_NAMES.get(code as usize).copied(),
                daemon,
                "state {code}"
            );
        }
        let causes: Vec<(u8, &str)> = std::iter::once(StopCause::None)
            .chain(StopCause::ALL)
            .map(|c| (c as u8, c.as_str()))
            .collect();
        assert_eq!(causes, STOP_CAUSES);
        let faults: Vec<(u8, &str)> = std::iter::once(Fault::None)
            .chain(Fault::ALL)
            .map(|f| (f as u8, f.as_str()))
            .collect();
        assert_eq!(faults, FAULTS);
        assert_eq!(
            CONVEYOR_MODES.map(|(c, _)| c),
            [
                conveyor_mode::WAITING,
                conveyor_mode::TRACKING,
                conveyor_mode::RETURNING,
                conveyor_mode::PROTECTIVE_STOP
            ]
        );
        assert_eq!(
            SRMS_MODES.map(|(c, _)| c),
            [
                srms_mode::WAITING,
                srms_mode::MANOEUVRE,
                srms_mode::HOLDING,
                srms_mode::PROTECTIVE_STOP,
                srms_mode::RESUMING
            ]
        );
    }

    #[test]
    fn the_export_describes_every_column_the_daemon_writes() {
        let fixed: Vec<&str> = CYCLE_COLUMNS.iter().map(|(n, _)| *n).collect();
        assert_eq!(rtcd::telemetry::writer::header(&[]), fixed.join(","));
        let signals = rtcd::tasks::conveyor::SIGNAL_NAMES
            .iter()
            .chain(rtcd::tasks::srms::SIGNAL_NAMES);
        for name in signals {
            assert!(description_of(name).is_some(), "{name} is not described");
        }
        let sonar = rtcd::telemetry::sonar_trace::HEADER;
        for name in sonar.split(',') {
            assert!(description_of(name).is_some(), "{name} is not described");
        }
    }
}
