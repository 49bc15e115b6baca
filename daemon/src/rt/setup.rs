//! Start-up real-time set-up with a `warn` or `strict` policy.

use crate::config::RtPolicy;
use thread_priority::{
    set_thread_priority_and_policy, thread_native_id, RealtimeThreadSchedulePolicy, ThreadPriority,
    ThreadPriorityValue, ThreadSchedulePolicy,
};

/// One setting and whether it took effect.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Outcome {
    pub what: String,
    /// None when it took effect; the reason otherwise.
    pub failure: Option<String>,
}

/// Under `rt.policy = "strict"`: the part of the real-time set-up that did not take effect.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct StrictRefusal {
    pub what: String,
    pub why: String,
}

impl std::fmt::Display for StrictRefusal {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        write!(
            f,
            "rt.policy = \"strict\": {} failed: {}",
            self.what, self.why
        )
    }
}

impl std::error::Error for StrictRefusal {}

/// What the set-up of the process or of one thread achieved.
#[derive(Debug, Clone, Default, PartialEq, Eq)]
pub struct RtReport {
    pub outcomes: Vec<Outcome>,
}

impl RtReport {
    fn push(&mut self, what: String, result: Result<(), String>) {
        self.outcomes.push(Outcome {
            what,
            failure: result.err(),
        });
    }

    pub fn all_ok(&self) -> bool {
        self.outcomes.iter().all(|o| o.failure.is_none())
    }

    /// Applies the policy: under `strict` the first failure is an error (one line).
    pub fn enforce(&self, policy: RtPolicy) -> Result<(), StrictRefusal> {
        if policy == RtPolicy::Strict {
            if let Some(o) = self.outcomes.iter().find(|o| o.failure.is_some()) {
                return Err(StrictRefusal {
                    what: o.what.clone(),
                    why: o.failure.clone().unwrap_or_default(),
                });
            }
        }
        Ok(())
    }

    /// Logs each outcome (warn for failures) through tracing.
    pub fn log(&self) {
        for o in &self.outcomes {
            match &o.failure {
                None => tracing::info!("real-time: {} took effect", o.what),
                Some(why) => tracing::warn!("real-time: {} did not take effect: {why}", o.what),
            }
        }
    }
}

/// Below this RLIMIT_MEMLOCK an unprivileged process does not lock: with MCL_FUTURE every later
/// mapping counts against the limit, and iceoryx2's segments, the threads' stacks and the trace
/// writer's buffers would start failing once it is reached.
const MIN_MEMLOCK_BYTES: u64 = 256 << 20;

/// Why mlockall must not be tried under this RLIMIT_MEMLOCK (None: go ahead). A process with
/// CAP_IPC_LOCK (root, or a unit's AmbientCapabilities=CAP_IPC_LOCK) is not bound by the limit.
pub fn memlock_refusal(has_ipc_lock: bool, limit_bytes: Option<u64>) -> Option<String> {
    match limit_bytes {
        Some(l) if !has_ipc_lock && l < MIN_MEMLOCK_BYTES => Some(format!(
            "RLIMIT_MEMLOCK is {} KiB: locking all future memory would make later allocations fail (set LimitMEMLOCK=infinity or grant CAP_IPC_LOCK)",
            l / 1024
        )),
        _ => None,
    }
}

/// mlockall(MCL_CURRENT | MCL_FUTURE) for the whole process: no page fault on the cycle path.
/// Refused (and reported) when RLIMIT_MEMLOCK is too small for it to be safe.
pub fn lock_memory(report: &mut RtReport) {
    let mut lim = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    // SAFETY: getrlimit writes the struct we pass.
    let rc = unsafe { libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut lim) };
    let limit = (lim.rlim_cur != libc::RLIM_INFINITY).then_some(lim.rlim_cur);
    let has_ipc_lock = effective_capability(CAP_IPC_LOCK);
    if let Some(why) = (rc == 0)
        .then(|| memlock_refusal(has_ipc_lock, limit))
        .flatten()
    {
        report.push("mlockall(MCL_CURRENT|MCL_FUTURE)".into(), Err(why));
        return;
    }
    // SAFETY: mlockall has no memory-safety preconditions.
    let rc = unsafe { libc::mlockall(libc::MCL_CURRENT | libc::MCL_FUTURE) };
    let result = if rc == 0 {
        Ok(())
    } else {
        Err(format!(
            "{} (needs CAP_IPC_LOCK or a large LimitMEMLOCK)",
            std::io::Error::last_os_error()
        ))
    };
    report.push("mlockall(MCL_CURRENT|MCL_FUTURE)".into(), result);
}

/// linux/capability.h.
pub const CAP_IPC_LOCK: u32 = 14;
pub const CAP_SYS_NICE: u32 = 23;

/// Whether the process holds capability `cap` in its effective set (`CapEff` of
/// /proc/self/status).
fn effective_capability(cap: u32) -> bool {
    std::fs::read_to_string("/proc/self/status")
        .ok()
        .and_then(|s| parse_cap_eff(&s))
        .is_some_and(|mask| mask >> cap & 1 == 1)
}

/// The effective capabilities of a /proc/PID/status text ("CapEff:\t000001fffeffffff").
pub fn parse_cap_eff(status: &str) -> Option<u64> {
    status
        .lines()
        .find_map(|l| l.strip_prefix("CapEff:"))
        .and_then(|v| u64::from_str_radix(v.trim(), 16).ok())
}

/// Puts the calling thread under SCHED_FIFO at `priority`, pins it to `cpu`, and touches
/// `prefault_stack_kib` of its stack.
pub fn setup_current_thread(
    priority: u8,
    cpu: Option<usize>,
    prefault_stack_kib: u32,
    report: &mut RtReport,
) {
    let fifo = ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
    let result = ThreadPriorityValue::try_from(priority)
        .map_err(|e| format!("priority {priority}: {e}"))
        .and_then(|p| {
            set_thread_priority_and_policy(
                thread_native_id(),
                ThreadPriority::Crossplatform(p),
                fifo,
            )
            .map_err(|e| format!("{e:?} (needs CAP_SYS_NICE or LimitRTPRIO)"))
        });
    report.push(format!("SCHED_FIFO priority {priority}"), result);
    report.push("timer slack 1 ns".into(), set_timer_slack_ns(1));
    if let Some(cpu) = cpu {
        report.push(format!("affinity to CPU {cpu}"), pin_to_cpu(cpu));
    }
    if prefault_stack_kib > 0 {
        prefault_stack(prefault_stack_kib as usize * 1024);
        report.push(format!("stack pre-fault {prefault_stack_kib} KiB"), Ok(()));
    }
}

/// The calling thread's timer slack (PR_SET_TIMERSLACK). Under SCHED_FIFO the kernel uses none;
/// a thread left at normal priority (SCHED_FIFO refused) would otherwise wake up to 50 us after
/// its deadline by the default slack.
pub fn set_timer_slack_ns(ns: u64) -> Result<(), String> {
    // SAFETY: PR_SET_TIMERSLACK takes one integer argument and changes only the calling thread.
    let rc = unsafe { libc::prctl(libc::PR_SET_TIMERSLACK, ns as libc::c_ulong, 0, 0, 0) };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// The calling thread's timer slack, ns.
pub fn timer_slack_ns() -> u64 {
    // SAFETY: PR_GET_TIMERSLACK takes no argument and returns the slack.
    unsafe { libc::prctl(libc::PR_GET_TIMERSLACK, 0, 0, 0, 0) as u64 }
}

/// sched_setaffinity of the calling thread to one CPU.
pub fn pin_to_cpu(cpu: usize) -> Result<(), String> {
    if cpu >= libc::CPU_SETSIZE as usize {
        return Err(format!("CPU {cpu} is beyond CPU_SETSIZE"));
    }
    // SAFETY: a zeroed cpu_set_t is the empty set; CPU_SET writes within it (cpu checked above);
    // sched_setaffinity(0, ..) applies to the calling thread.
    let rc = unsafe {
        let mut set: libc::cpu_set_t = core::mem::zeroed();
        libc::CPU_SET(cpu, &mut set);
        libc::sched_setaffinity(0, core::mem::size_of::<libc::cpu_set_t>(), &set)
    };
    if rc == 0 {
        Ok(())
    } else {
        Err(std::io::Error::last_os_error().to_string())
    }
}

/// Touches `bytes` of stack below the caller so those pages are mapped (and, after mlockall,
/// locked) before the first cycle.
#[inline(never)]
pub fn prefault_stack(bytes: usize) {
    const CHUNK: usize = 16 * 1024;
    fn touch(remaining: usize) {
        let mut buf = [0u8; CHUNK];
        // Volatile so the compiler keeps the writes; one per page is enough.
        for i in (0..CHUNK).step_by(4096) {
            // SAFETY: i < CHUNK, inside buf.
            unsafe { core::ptr::write_volatile(buf.as_mut_ptr().add(i), 1) };
        }
        if remaining > CHUNK {
            touch(remaining - CHUNK);
        }
        core::hint::black_box(&buf);
    }
    touch(bytes);
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strict_refuses_on_any_failure_and_warn_goes_on() {
        let mut r = RtReport::default();
        r.push("a".into(), Ok(()));
        assert!(r.enforce(RtPolicy::Strict).is_ok());
        r.push("SCHED_FIFO priority 80".into(), Err("EPERM".into()));
        assert!(!r.all_ok());
        assert!(r.enforce(RtPolicy::Warn).is_ok());
        let e = r.enforce(RtPolicy::Strict).unwrap_err().to_string();
        assert!(e.contains("SCHED_FIFO") && e.contains("EPERM"), "{e}");
    }

    #[test]
    fn mlockall_is_not_tried_under_a_small_memlock_limit() {
        let why = memlock_refusal(false, Some(8 << 20)).unwrap();
        assert!(
            why.contains("8192 KiB") && why.contains("LimitMEMLOCK"),
            "{why}"
        );
        assert_eq!(memlock_refusal(false, None), None);
        assert_eq!(memlock_refusal(false, Some(1 << 30)), None);
        // CAP_IPC_LOCK (root, or the unit's ambient capability) is not bound by the limit.
        assert_eq!(memlock_refusal(true, Some(8 << 20)), None);
    }

    #[test]
    fn the_effective_capabilities_are_read_from_proc_status() {
        let status = "Name:\trtcd\nCapInh:\t0000000000000000\nCapEff:\t0000000000804000\n";
        let mask = parse_cap_eff(status).unwrap();
        assert_eq!(mask >> CAP_IPC_LOCK & 1, 1);
        assert_eq!(mask >> CAP_SYS_NICE & 1, 1);
        assert_eq!(mask & 1, 0);
        assert_eq!(parse_cap_eff("Name:\tx\n"), None);
    }

    #[test]
    fn a_real_time_thread_has_no_timer_slack() {
        std::thread::spawn(|| {
            let default = timer_slack_ns();
            let mut r = RtReport::default();
            setup_current_thread(10, None, 0, &mut r);
            assert!(
                r.outcomes
                    .iter()
                    .any(|o| o.what == "timer slack 1 ns" && o.failure.is_none()),
                "{r:?}"
            );
            // A SCHED_FIFO thread reads 0 (the kernel gives real-time tasks none); one left at
            // normal priority reads the 1 ns set, not the default 50 us.
            assert!(
                timer_slack_ns() <= 1,
                "{} ns (the default was {default} ns)",
                timer_slack_ns()
            );
        })
        .join()
        .unwrap();
    }

    #[test]
    fn pinning_to_a_cpu_that_does_not_exist_fails() {
        assert!(pin_to_cpu(100_000).is_err());
        // CPU 0 exists everywhere; pinning a helper thread there must work without privileges.
        std::thread::spawn(|| assert_eq!(pin_to_cpu(0), Ok(())))
            .join()
            .unwrap();
    }

    #[test]
    fn fifo_takes_effect_when_privileged_and_reports_why_when_not() {
        std::thread::spawn(|| {
            let mut r = RtReport::default();
            setup_current_thread(10, None, 64, &mut r);
            let fifo = &r.outcomes[0];
            let policy = thread_priority::unix::thread_schedule_policy().unwrap();
            let is_fifo =
                policy == ThreadSchedulePolicy::Realtime(RealtimeThreadSchedulePolicy::Fifo);
            // Whatever the privileges, the report must tell the truth.
            assert_eq!(fifo.failure.is_none(), is_fifo, "{r:?}");
            if !is_fifo {
                println!("skip: SCHED_FIFO not permitted here: {:?}", fifo.failure);
            }
        })
        .join()
        .unwrap();
    }
}
