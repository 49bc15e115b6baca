//! What the command-line front ends share: logging (to journald under systemd, plain lines on
//! stderr otherwise), exit codes for `std::process::ExitCode`, and SIGPIPE.

use std::sync::atomic::{AtomicBool, Ordering};

use tracing_subscriber::layer::SubscriberExt;
use tracing_subscriber::util::SubscriberInitExt;

/// Logs at `RUST_LOG`'s filter (`info` by default; e.g. `RUST_LOG=rtcd=debug,warn`).
///
/// Started by systemd with stderr connected to the journal, it writes to journald directly:
/// each line with its priority (error 3, warning 4, info 6) and its fields as journal fields
/// (`PLANT`, `STATE`, `CAUSE`, `CYCLE`, ...), so `journalctl -u rtcd -p warning` or
/// `journalctl PLANT=srms` select them. Anywhere else: plain lines on stderr, coloured only
/// on a terminal.
pub fn init_logging() {
    let filter = tracing_subscriber::EnvFilter::try_from_default_env()
        .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info"));
    let journald = stderr_is_journal()
        .then(|| tracing_journald::layer().ok())
        .flatten()
        .map(|l| {
            let syslog_id = l.syslog_identifier().to_string();
            l.with_field_prefix(None)
                .with_syslog_identifier(syslog_id)
                .with_priority_mappings(tracing_journald::PriorityMappings {
                    info: tracing_journald::Priority::Informational,
                    debug: tracing_journald::Priority::Debug,
                    ..tracing_journald::PriorityMappings::new()
                })
        });
    let registry = tracing_subscriber::registry().with(filter);
    TO_JOURNAL.store(journald.is_some(), Ordering::Relaxed);
    match journald {
        Some(j) => registry.with(j).init(),
        None => registry
            .with(
                tracing_subscriber::fmt::layer()
                    .with_writer(std::io::stderr)
                    .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
                    .with_target(false),
            )
            .init(),
    }
}

static TO_JOURNAL: AtomicBool = AtomicBool::new(false);

/// A reason the process cannot go on, said once: to the journal at priority err under
/// systemd, else as one plain line `<program>: <reason>` on stderr.
pub fn fatal(program: &str, reason: &dyn std::fmt::Display) {
    if TO_JOURNAL.load(Ordering::Relaxed) {
        tracing::error!("{reason}");
    } else {
        eprintln!("{program}: {reason}");
    }
}

/// Whether stderr is the journal stream systemd connected (`JOURNAL_STREAM` names its device
/// and inode, as systemd.exec(5) says to check).
fn stderr_is_journal() -> bool {
    let Some(v) = std::env::var_os("JOURNAL_STREAM") else {
        return false;
    };
    let mut st = std::mem::MaybeUninit::<libc::stat>::uninit();
    // SAFETY: fstat writes a stat into the buffer given; it is read only when fstat succeeded.
    let st = unsafe {
        if libc::fstat(2, st.as_mut_ptr()) != 0 {
            return false;
        }
        st.assume_init()
    };
    v.to_str() == Some(&format!("{}:{}", st.st_dev, st.st_ino))
}

/// Prints clap's message for bad arguments (or the help asked for) and gives the exit code:
/// EX_USAGE for an error, 0 for `--help` and `--version`.
pub fn usage_error(e: clap::Error) -> std::process::ExitCode {
    let _ = e.print();
    exit_code(if e.use_stderr() {
        crate::process::EXIT_USAGE
    } else {
        0
    })
}

/// A duration on the command line, in one style for every rtcd tool: `90s`, `10m`, `1h30m`,
/// `500ms` (humantime's units), or a bare number of seconds (`2.5`). Zero, negative and
/// non-finite durations are refused.
pub fn parse_duration(text: &str) -> Result<std::time::Duration, String> {
    let t = text.trim();
    let bad = |why: &str| format!("duration '{text}': {why} (use e.g. 90s, 10m, 1h30m, 500ms)");
    let d = match t.parse::<f64>() {
        Ok(s) if s.is_finite() && s > 0.0 && s <= 1e9 => std::time::Duration::from_secs_f64(s),
        Ok(_) => return Err(bad("must be above 0")),
        Err(_) => humantime::parse_duration(t).map_err(|e| bad(&e.to_string()))?,
    };
    if d.is_zero() {
        return Err(bad("must be above 0"));
    }
    Ok(d)
}

/// The arguments of `cmd` and its subcommands that have no help text, as `command arg`; the
/// tools' tests hold this empty, so that `--help` explains every flag.
pub fn undocumented_args(cmd: &clap::Command) -> Vec<String> {
    let mut missing: Vec<String> = cmd
        .get_arguments()
        .filter(|a| !matches!(a.get_id().as_str(), "help" | "version"))
        .filter(|a| a.get_help().is_none() && a.get_long_help().is_none())
        .map(|a| format!("{} {}", cmd.get_name(), a.get_id()))
        .collect();
    for sub in cmd.get_subcommands() {
        missing.extend(undocumented_args(sub));
    }
    missing
}

/// What every tool's test asks of its command line: clap's own consistency checks, help text
/// on every argument, and `--version`. Panics with what is wrong.
pub fn check_command_line(cmd: clap::Command) {
    cmd.clone().debug_assert();
    assert_eq!(
        undocumented_args(&cmd),
        Vec::<String>::new(),
        "arguments without help"
    );
    assert!(
        cmd.get_version().is_some(),
        "{}: no --version",
        cmd.get_name()
    );
}

/// An exit code for `std::process::ExitCode`.
pub fn exit_code(code: i32) -> std::process::ExitCode {
    std::process::ExitCode::from(code.clamp(0, 255) as u8)
}

/// Restores the default SIGPIPE action, so that `rtcd-lab ... | head` ends quietly instead of
/// panicking on a closed pipe (Rust ignores SIGPIPE by default). Not for the daemon itself, which
/// must never die of a reader that went away.
pub fn default_sigpipe() {
    // SAFETY: setting a signal's disposition to its default has no memory-safety conditions.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
}

/// rtcd-bench's commands: the simulated world and the tools around it live beside the daemon.
pub const BENCH_COMMANDS: [&str; 6] = [
    "demo",
    "lockstep",
    "cycle-cost",
    "check-machine",
    "plant",
    "actuator",
];

/// One line pointing a command of rtcd-bench's, given to rtcd, where it lives.
pub fn bench_pointer(cmd: &str) -> Option<String> {
    BENCH_COMMANDS.contains(&cmd).then(|| {
        format!(
            "rtcd: '{cmd}' is rtcd-bench's, not the daemon's: cargo run --release -p rtcd-bench -- {cmd} (installed: rtcd-bench {cmd})"
        )
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use std::time::Duration;

    #[test]
    fn durations_take_units_or_seconds_and_refuse_nonsense() {
        assert_eq!(parse_duration("90"), Ok(Duration::from_secs(90)));
        assert_eq!(parse_duration("2.5"), Ok(Duration::from_millis(2500)));
        assert_eq!(parse_duration("10m"), Ok(Duration::from_secs(600)));
        assert_eq!(parse_duration("1h30m"), Ok(Duration::from_secs(5400)));
        assert_eq!(parse_duration("500ms"), Ok(Duration::from_millis(500)));
        for bad in ["", "h", "10x", "-5", "0s", "0", "nan", "1e12"] {
            let e = parse_duration(bad).unwrap_err();
            assert!(e.contains("duration") && !e.contains('\n'), "{bad}: {e}");
        }
    }
}
