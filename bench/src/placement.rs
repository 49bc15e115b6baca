//! Where the bench's processes run: the simulated hardware on the bench's CPUs, the daemon's
//! real-time tasks on a CPU of their own ([`crate::config::Placement`]), and the record of where
//! each process and thread was allowed to run, for the report.

use std::os::unix::process::CommandExt;
use std::process::Command;

use serde::Serialize;

use crate::config::Cpus;

/// Restricts the process `cmd` starts to `cpus` (sched_setaffinity between fork and exec).
pub fn restrict(cmd: &mut Command, cpus: &[usize]) {
    let cpus: Vec<usize> = cpus.to_vec();
    // SAFETY: the closure runs in the child between fork and exec and calls only
    // sched_setaffinity (async-signal-safe) on a cpu_set_t built on its own stack.
    unsafe {
        cmd.pre_exec(move || {
            let mut set: libc::cpu_set_t = core::mem::zeroed();
            for &c in &cpus {
                if c < libc::CPU_SETSIZE as usize {
                    libc::CPU_SET(c, &mut set);
                }
            }
            if libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set) != 0 {
                return Err(std::io::Error::last_os_error());
            }
            Ok(())
        });
    }
}

/// One thread of a process: its name, the CPUs it may run on, the CPU it last ran on.
#[derive(Debug, Clone, PartialEq, Eq, Serialize)]
pub struct ThreadPlace {
    pub name: String,
    pub allowed: String,
    pub last_cpu: Option<u32>,
}

/// The CPUs a process or thread may run on, from its `status` text ("Cpus_allowed_list:\t0-1").
pub fn parse_allowed(status: &str) -> Option<String> {
    status
        .lines()
        .find_map(|l| l.strip_prefix("Cpus_allowed_list:"))
        .map(|v| v.trim().to_string())
}

/// The CPU a thread last ran on, from its `stat` text (field 39, counted after the name, which
/// may hold spaces and parentheses).
pub fn parse_last_cpu(stat: &str) -> Option<u32> {
    let after_name = &stat[stat.rfind(')')? + 1..];
    // Fields after the name start at field 3 (state): field 39 is the 37th of them.
    after_name.split_whitespace().nth(36)?.parse().ok()
}

/// Where each thread of process `pid` may run and last ran; empty once it has exited.
pub fn threads(pid: u32) -> Vec<ThreadPlace> {
    let Ok(dir) = std::fs::read_dir(format!("/proc/{pid}/task")) else {
        return Vec::new();
    };
    let mut out: Vec<ThreadPlace> = dir
        .flatten()
        .filter_map(|e| {
            let p = e.path();
            let name = std::fs::read_to_string(p.join("comm")).ok()?;
            let status = std::fs::read_to_string(p.join("status")).ok()?;
            let stat = std::fs::read_to_string(p.join("stat")).unwrap_or_default();
            Some(ThreadPlace {
                name: name.trim().to_string(),
                allowed: parse_allowed(&status)?,
                last_cpu: parse_last_cpu(&stat),
            })
        })
        .collect();
    out.sort_by(|a, b| a.name.cmp(&b.name));
    out
}

/// The CPUs process `pid` may run on.
pub fn allowed(pid: u32) -> Option<String> {
    parse_allowed(&std::fs::read_to_string(format!("/proc/{pid}/status")).ok()?)
}

/// The rtcd.toml keys of the daemon's tasks that `cfg` leaves unpinned (to be pinned to the
/// daemon's CPU).
pub fn unpinned_tasks(cfg: &rtcd::config::Config) -> Vec<&'static str> {
    [
        ("conveyor.task.cpu", cfg.conveyor.task.cpu),
        ("srms.task.cpu", cfg.srms.task.cpu),
        ("sonar.cpu", cfg.sonar.cpu),
    ]
    .into_iter()
    .filter(|(_, cpu)| cpu.is_none())
    .map(|(key, _)| key)
    .collect()
}

/// One line saying where everything runs, for the demo's summary.
pub fn describe(cpus: &Cpus, pinned_tasks: &[&str]) -> String {
    let list = |v: &[usize]| {
        v.iter()
            .map(|c| c.to_string())
            .collect::<Vec<_>>()
            .join(",")
    };
    format!(
        "the daemon's tasks{} on CPU {}, the plant and the drives on CPU {}",
        if pinned_tasks.is_empty() {
            " (pinned by rtcd.toml)".to_string()
        } else {
            String::new()
        },
        cpus.daemon,
        list(&cpus.bench)
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn reads_the_allowed_cpus_and_the_last_cpu() {
        assert_eq!(
            parse_allowed("Name:\tx\nCpus_allowed:\t3\nCpus_allowed_list:\t0-1\n").as_deref(),
            Some("0-1")
        );
        assert_eq!(parse_allowed("Name:\tx\n"), None);
        // A name with a space and a parenthesis; the 39th field is 1.
        let mut stat = String::from("4242 (rtcd (srms) x) S");
        for i in 4..=38 {
            stat.push_str(&format!(" {i}"));
        }
        stat.push_str(" 1 0 0");
        assert_eq!(parse_last_cpu(&stat), Some(1));
        assert_eq!(parse_last_cpu("garbage"), None);
    }

    #[test]
    fn a_restricted_child_runs_only_where_it_was_put() {
        let mut c = Command::new("sh");
        c.args(["-c", "grep Cpus_allowed_list /proc/self/status"]);
        restrict(&mut c, &[0]);
        let out = c.output().unwrap();
        assert!(out.status.success());
        assert_eq!(
            parse_allowed(&String::from_utf8_lossy(&out.stdout)).as_deref(),
            Some("0")
        );
        // This process' own threads are listed with where they may run.
        let mine = threads(std::process::id());
        assert!(
            !mine.is_empty() && mine.iter().all(|t| !t.allowed.is_empty()),
            "{mine:?}"
        );
    }

    #[test]
    fn only_unpinned_tasks_are_pinned() {
        let all = rtcd::config::Config::parse(rtcd::config::EXAMPLE).unwrap();
        assert_eq!(
            unpinned_tasks(&all),
            vec!["conveyor.task.cpu", "srms.task.cpu", "sonar.cpu"]
        );
        let mut cfg = all.clone();
        cfg.srms.task.cpu = Some(0);
        assert_eq!(unpinned_tasks(&cfg), vec!["conveyor.task.cpu", "sonar.cpu"]);
    }
}
