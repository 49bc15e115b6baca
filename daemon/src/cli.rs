//! What the command-line front ends share: logging to stderr, exit codes for
//! `std::process::ExitCode`, and SIGPIPE.

/// Logs to stderr at `RUST_LOG`'s level (info by default), coloured only on a terminal.
pub fn init_logging() {
    tracing_subscriber::fmt()
        .with_env_filter(
            tracing_subscriber::EnvFilter::try_from_default_env()
                .unwrap_or_else(|_| tracing_subscriber::EnvFilter::new("info")),
        )
        .with_writer(std::io::stderr)
        .with_ansi(std::io::IsTerminal::is_terminal(&std::io::stderr()))
        .with_target(false)
        .init();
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
