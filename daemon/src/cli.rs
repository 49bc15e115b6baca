//! What the command-line front ends share.

/// Restores the default SIGPIPE action, so that `rtcd-lab ... | head` ends quietly instead of
/// panicking on a closed pipe (Rust ignores SIGPIPE by default). Not for the daemon itself, which
/// must never die of a reader that went away.
pub fn default_sigpipe() {
    // SAFETY: setting a signal's disposition to its default has no memory-safety conditions.
    unsafe { libc::signal(libc::SIGPIPE, libc::SIG_DFL) };
}
