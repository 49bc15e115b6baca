//! What the kernel, /proc and /sys say about this machine's fitness for real-time work.
//!
//! Each fact is a small pure parser over a file's text (tested on literal samples) and a thin
//! reader around it. A file that does not exist or cannot be read is "not exposed" (`None`),
//! never an error: virtual machines and containers hide much of /sys.

use serde::Serialize;
use std::path::Path;
use std::process::{Command, Stdio};

/// The kernel's preemption model and whether it is PREEMPT_RT.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct KernelInfo {
    /// `uname -r`.
    pub release: String,
    /// `uname -v` (the build's flags: SMP, PREEMPT_DYNAMIC, PREEMPT_RT ...).
    pub version: String,
    /// "PREEMPT_RT", "PREEMPT_DYNAMIC", "PREEMPT" or "none" (voluntary or server).
    pub preempt_model: String,
    pub preempt_rt: bool,
}

/// The real-time relevant parameters of the kernel's command line.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct Cmdline {
    pub isolcpus: Option<String>,
    pub nohz_full: Option<String>,
    pub rcu_nocbs: Option<String>,
    pub irqaffinity: Option<String>,
    /// `preempt=` (none, voluntary, full) of a PREEMPT_DYNAMIC kernel.
    pub preempt: Option<String>,
    pub nosmt: bool,
}

impl Cmdline {
    /// The CPUs isolcpus= isolates (its flags such as `domain` or `managed_irq` left out).
    pub fn isolated_cpus(&self) -> Vec<usize> {
        self.isolcpus
            .as_deref()
            .map(|v| {
                let list: Vec<&str> = v
                    .split(',')
                    .filter(|t| t.starts_with(|c: char| c.is_ascii_digit()))
                    .collect();
                parse_cpu_list(&list.join(","))
            })
            .unwrap_or_default()
    }
}

/// RT throttling: real-time tasks may use `runtime_us` of every `period_us` (-1: no limit).
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct RtThrottle {
    pub runtime_us: Option<i64>,
    pub period_us: Option<i64>,
}

impl RtThrottle {
    /// Whether throttling limits real-time tasks (None: not exposed).
    pub fn on(&self) -> Option<bool> {
        let runtime = self.runtime_us?;
        if runtime < 0 {
            return Some(false);
        }
        Some(self.period_us.is_none_or(|p| runtime < p))
    }
}

/// One CPU's frequency governor.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct CpuGovernor {
    pub cpu: usize,
    pub governor: String,
}

/// One idle state of CPU 0.
#[derive(Debug, Clone, Serialize, PartialEq, Eq)]
pub struct IdleState {
    pub name: String,
    /// Exit latency, us.
    pub latency_us: Option<u64>,
    pub disabled: Option<bool>,
}

/// The IRQs and which CPUs they may interrupt.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct IrqAffinity {
    /// IRQs whose smp_affinity_list was readable.
    pub irqs: usize,
    /// Those that may interrupt every online CPU.
    pub all_cpus: usize,
    /// Those that may interrupt a CPU the tasks may run on.
    pub on_task_cpus: usize,
}

/// Whether this is a virtual machine or a container, and how that was found out.
#[derive(Debug, Clone, Default, Serialize, PartialEq, Eq)]
pub struct Virtualisation {
    /// systemd-detect-virt was found and answered.
    pub detect_virt: bool,
    /// `systemd-detect-virt --vm` (kvm, vmware, ...), None for none.
    pub vm: Option<String>,
    /// `systemd-detect-virt --container` (docker, lxc, ...), None for none.
    pub container: Option<String>,
    /// /sys/class/dmi/id/sys_vendor.
    pub sys_vendor: Option<String>,
    /// The 'hypervisor' flag of /proc/cpuinfo.
    pub hypervisor_flag: Option<bool>,
}

impl Virtualisation {
    /// systemd-detect-virt's word when it is installed; the DMI vendor or the CPU flag otherwise.
    pub fn is_vm(&self) -> bool {
        if self.detect_virt {
            return self.vm.is_some();
        }
        self.hypervisor_flag == Some(true) || self.sys_vendor.as_deref().is_some_and(vendor_is_vm)
    }

    /// "kvm virtual machine, in a docker container", "bare metal", ...
    pub fn describe(&self) -> String {
        let machine = match (&self.vm, self.is_vm()) {
            (Some(vm), _) => format!("{vm} virtual machine"),
            (None, true) => match &self.sys_vendor {
                Some(v) if vendor_is_vm(v) => format!("virtual machine ({v})"),
                _ => "virtual machine (hypervisor cpu flag)".into(),
            },
            (None, false) if !self.detect_virt && self.hypervisor_flag.is_none() => {
                "not exposed".into()
            }
            (None, false) => "bare metal".into(),
        };
        match &self.container {
            Some(c) => format!("{machine}, in a {c} container"),
            None => machine,
        }
    }
}

/// DMI vendors of the common hypervisors.
fn vendor_is_vm(vendor: &str) -> bool {
    const VENDORS: [&str; 9] = [
        "QEMU",
        "VMware",
        "innotek",
        "Xen",
        "Amazon EC2",
        "Google",
        "Parallels",
        "Bochs",
        "BHYVE",
    ];
    VENDORS.iter().any(|v| vendor.contains(v))
}

/// This process's resource limits for real-time work.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct Limits {
    /// RLIMIT_RTPRIO (soft); None: unlimited.
    pub rtprio: Option<u64>,
    /// RLIMIT_MEMLOCK (soft), bytes; None: unlimited.
    pub memlock_bytes: Option<u64>,
    pub euid: u32,
    /// CAP_SYS_NICE (SCHED_FIFO whatever RLIMIT_RTPRIO says), from /proc/self/status.
    pub cap_sys_nice: Option<bool>,
    /// CAP_IPC_LOCK (mlockall whatever RLIMIT_MEMLOCK says).
    pub cap_ipc_lock: Option<bool>,
}

/// Everything read about the machine. `steal_pct` is filled in after the measurement.
#[derive(Debug, Clone, Default, Serialize, PartialEq)]
pub struct KernelFacts {
    pub cpus_online: Vec<usize>,
    pub kernel: KernelInfo,
    /// None: /proc/cmdline not exposed.
    pub cmdline: Option<Cmdline>,
    pub rt_throttle: RtThrottle,
    /// Empty: cpufreq not exposed (usual on virtual machines).
    pub governors: Vec<CpuGovernor>,
    /// /sys/devices/system/cpu/cpuidle/current_driver.
    pub idle_driver: Option<String>,
    /// CPU 0's idle states; empty: not exposed.
    pub idle_states: Vec<IdleState>,
    pub smt_active: Option<bool>,
    /// Share of steal in the CPU time that passed during the measurement, %.
    pub steal_pct: Option<f64>,
    pub irq: Option<IrqAffinity>,
    pub virtualisation: Virtualisation,
    pub limits: Limits,
}

// ---- pure parsers -------------------------------------------------------------------------

/// The preemption model named in `uname -v`.
pub fn preempt_model(uname_v: &str) -> &'static str {
    let words: Vec<&str> = uname_v.split_whitespace().collect();
    if words.contains(&"PREEMPT_RT") {
        "PREEMPT_RT"
    } else if words.contains(&"PREEMPT_DYNAMIC") {
        "PREEMPT_DYNAMIC"
    } else if words.contains(&"PREEMPT") {
        "PREEMPT"
    } else {
        "none"
    }
}

/// PREEMPT_RT: /sys/kernel/realtime holds 1, or `uname -v` says so.
pub fn is_preempt_rt(sys_kernel_realtime: Option<&str>, uname_v: &str) -> bool {
    sys_kernel_realtime.is_some_and(|t| t.trim() == "1") || preempt_model(uname_v) == "PREEMPT_RT"
}

/// /proc/cmdline. Words after a lone `--` are the init's arguments, not the kernel's.
pub fn parse_cmdline(text: &str) -> Cmdline {
    let mut c = Cmdline::default();
    for word in text.split_whitespace() {
        if word == "--" {
            break;
        }
        let (key, value) = match word.split_once('=') {
            Some((k, v)) => (k, Some(v.to_string())),
            None => (word, None),
        };
        match key {
            "isolcpus" => c.isolcpus = value,
            "nohz_full" => c.nohz_full = value,
            "rcu_nocbs" => c.rcu_nocbs = value,
            "irqaffinity" => c.irqaffinity = value,
            "preempt" => c.preempt = value,
            "nosmt" => c.nosmt = true,
            _ => {}
        }
    }
    c
}

/// A kernel CPU list ("0-3,8,10-11"); malformed parts are left out.
pub fn parse_cpu_list(text: &str) -> Vec<usize> {
    let mut cpus = Vec::new();
    for part in text
        .trim()
        .split(',')
        .map(str::trim)
        .filter(|p| !p.is_empty())
    {
        match part.split_once('-') {
            Some((a, b)) => {
                if let (Ok(a), Ok(b)) = (a.parse::<usize>(), b.parse::<usize>()) {
                    if a <= b && b - a < 4096 {
                        cpus.extend(a..=b);
                    }
                }
            }
            None => {
                if let Ok(c) = part.parse() {
                    cpus.push(c);
                }
            }
        }
    }
    cpus.sort_unstable();
    cpus.dedup();
    cpus
}

/// A CPU list written back compactly: [0, 1, 2, 5] -> "0-2,5".
pub fn format_cpu_list(cpus: &[usize]) -> String {
    let mut out: Vec<String> = Vec::new();
    let mut i = 0;
    while i < cpus.len() {
        let mut j = i;
        while j + 1 < cpus.len() && cpus[j + 1] == cpus[j] + 1 {
            j += 1;
        }
        out.push(if i == j {
            cpus[i].to_string()
        } else {
            format!("{}-{}", cpus[i], cpus[j])
        });
        i = j + 1;
    }
    out.join(",")
}

/// sched_rt_runtime_us and sched_rt_period_us.
pub fn parse_rt_throttle(runtime_us: Option<&str>, period_us: Option<&str>) -> RtThrottle {
    RtThrottle {
        runtime_us: runtime_us.and_then(|t| t.trim().parse().ok()),
        period_us: period_us.and_then(|t| t.trim().parse().ok()),
    }
}

/// /sys/devices/system/cpu/smt/active: "1" or "0".
pub fn parse_smt_active(text: Option<&str>) -> Option<bool> {
    match text?.trim() {
        "1" => Some(true),
        "0" => Some(false),
        _ => None,
    }
}

/// One idle state from its `name`, `latency` and `disable` files.
pub fn parse_idle_state(name: &str, latency: Option<&str>, disable: Option<&str>) -> IdleState {
    IdleState {
        name: name.trim().to_string(),
        latency_us: latency.and_then(|t| t.trim().parse().ok()),
        disabled: disable
            .and_then(|t| t.trim().parse::<u8>().ok())
            .map(|v| v != 0),
    }
}

/// The aggregate `cpu` line of /proc/stat, in USER_HZ ticks.
#[derive(Debug, Clone, Copy, Default, Serialize, PartialEq, Eq)]
pub struct CpuTimes {
    /// user + nice + system + idle + iowait + irq + softirq + steal (guest time is already in
    /// user and nice).
    pub total: u64,
    pub steal: u64,
}

/// The `cpu ` line of /proc/stat's text.
pub fn parse_cpu_times(proc_stat: &str) -> Option<CpuTimes> {
    let line = proc_stat.lines().find(|l| l.starts_with("cpu "))?;
    let v: Vec<u64> = line
        .split_whitespace()
        .skip(1)
        .map(|f| f.parse().ok())
        .collect::<Option<Vec<u64>>>()?;
    if v.len() < 4 {
        return None;
    }
    let steal = v.get(7).copied().unwrap_or(0);
    Some(CpuTimes {
        total: v.iter().take(8).sum(),
        steal,
    })
}

/// Steal's share of the CPU time between two samples, %. None if no time passed.
pub fn steal_share_pct(before: &CpuTimes, after: &CpuTimes) -> Option<f64> {
    let total = after.total.checked_sub(before.total)?;
    let steal = after.steal.checked_sub(before.steal)?;
    (total > 0).then(|| steal as f64 / total as f64 * 100.0)
}

/// Counts the IRQs by where their smp_affinity_list lets them land.
pub fn summarise_irqs(affinities: &[&str], online: &[usize], task_cpus: &[usize]) -> IrqAffinity {
    let mut s = IrqAffinity::default();
    for a in affinities {
        let cpus = parse_cpu_list(a);
        if cpus.is_empty() {
            continue;
        }
        s.irqs += 1;
        if online.iter().all(|c| cpus.contains(c)) {
            s.all_cpus += 1;
        }
        if task_cpus.iter().any(|c| cpus.contains(c)) {
            s.on_task_cpus += 1;
        }
    }
    s
}

/// Whether a 'flags' line of /proc/cpuinfo names 'hypervisor'.
pub fn parse_hypervisor_flag(cpuinfo: &str) -> Option<bool> {
    let flags = cpuinfo
        .lines()
        .find(|l| l.starts_with("flags") || l.starts_with("Features"))?;
    Some(
        flags
            .split_once(':')
            .is_some_and(|(_, f)| f.split_whitespace().any(|w| w == "hypervisor")),
    )
}

pub use rtcd::rt::setup::parse_cap_eff;
use rtcd::rt::setup::{CAP_IPC_LOCK, CAP_SYS_NICE};

/// systemd-detect-virt's answer: "none" (or nothing) is no virtualisation.
pub fn parse_detect_virt(stdout: &str) -> Option<String> {
    let w = stdout.trim();
    (!w.is_empty() && w != "none").then(|| w.to_string())
}

// ---- readers ------------------------------------------------------------------------------

fn read(path: impl AsRef<Path>) -> Option<String> {
    std::fs::read_to_string(path).ok()
}

/// The numbered entries `prefix<N>` of a folder, sorted by N.
fn numbered(dir: &str, prefix: &str) -> Vec<(usize, std::path::PathBuf)> {
    let mut v: Vec<(usize, std::path::PathBuf)> = std::fs::read_dir(dir)
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            let n = name.strip_prefix(prefix)?.parse().ok()?;
            Some((n, e.path()))
        })
        .collect();
    v.sort_by_key(|(n, _)| *n);
    v
}

fn uname() -> (String, String) {
    // SAFETY: a zeroed utsname is valid; uname fills it with NUL-terminated strings.
    let mut u: libc::utsname = unsafe { core::mem::zeroed() };
    if unsafe { libc::uname(&mut u) } != 0 {
        return (String::new(), String::new());
    }
    let field = |f: &[libc::c_char]| -> String {
        let bytes: Vec<u8> = f
            .iter()
            .take_while(|&&c| c != 0)
            .map(|&c| c as u8)
            .collect();
        String::from_utf8_lossy(&bytes).into_owned()
    };
    (field(&u.release), field(&u.version))
}

pub fn read_kernel_info() -> KernelInfo {
    let (release, version) = uname();
    let rt_flag = read("/sys/kernel/realtime");
    KernelInfo {
        preempt_model: if rt_flag.as_deref().is_some_and(|t| t.trim() == "1") {
            "PREEMPT_RT".into()
        } else {
            preempt_model(&version).into()
        },
        preempt_rt: is_preempt_rt(rt_flag.as_deref(), &version),
        release,
        version,
    }
}

/// The online CPUs (sysconf's count when /sys does not say).
pub fn read_online_cpus() -> Vec<usize> {
    let listed = read("/sys/devices/system/cpu/online")
        .map(|t| parse_cpu_list(&t))
        .unwrap_or_default();
    if !listed.is_empty() {
        return listed;
    }
    // SAFETY: sysconf has no memory effects.
    let n = unsafe { libc::sysconf(libc::_SC_NPROCESSORS_ONLN) };
    (0..n.max(1) as usize).collect()
}

pub fn read_cpu_times() -> Option<CpuTimes> {
    parse_cpu_times(&read("/proc/stat")?)
}

fn read_governors() -> Vec<CpuGovernor> {
    numbered("/sys/devices/system/cpu", "cpu")
        .into_iter()
        .filter_map(|(cpu, dir)| {
            let g = read(dir.join("cpufreq/scaling_governor"))?;
            Some(CpuGovernor {
                cpu,
                governor: g.trim().to_string(),
            })
        })
        .collect()
}

fn read_idle_states() -> Vec<IdleState> {
    numbered("/sys/devices/system/cpu/cpu0/cpuidle", "state")
        .into_iter()
        .filter_map(|(_, dir)| {
            let name = read(dir.join("name"))?;
            Some(parse_idle_state(
                &name,
                read(dir.join("latency")).as_deref(),
                read(dir.join("disable")).as_deref(),
            ))
        })
        .collect()
}

fn read_irqs(online: &[usize], task_cpus: &[usize]) -> Option<IrqAffinity> {
    let texts: Vec<String> = numbered("/proc/irq", "")
        .into_iter()
        .filter_map(|(_, dir)| read(dir.join("smp_affinity_list")))
        .collect();
    if texts.is_empty() {
        return None;
    }
    let refs: Vec<&str> = texts.iter().map(String::as_str).collect();
    Some(summarise_irqs(&refs, online, task_cpus))
}

/// One systemd-detect-virt question; None when the tool is not there.
fn detect_virt(flag: &str) -> Option<Option<String>> {
    let out = Command::new("systemd-detect-virt")
        .arg(flag)
        .stdin(Stdio::null())
        .stderr(Stdio::null())
        .output()
        .ok()?;
    Some(parse_detect_virt(&String::from_utf8_lossy(&out.stdout)))
}

fn read_virtualisation() -> Virtualisation {
    let vm = detect_virt("--vm");
    let container = detect_virt("--container");
    Virtualisation {
        detect_virt: vm.is_some(),
        vm: vm.flatten(),
        container: container.flatten(),
        sys_vendor: read("/sys/class/dmi/id/sys_vendor")
            .map(|v| v.trim().to_string())
            .filter(|v| !v.is_empty()),
        hypervisor_flag: read("/proc/cpuinfo").and_then(|t| parse_hypervisor_flag(&t)),
    }
}

/// A getrlimit result's soft limit; None for RLIM_INFINITY or a failed call.
fn soft_limit(rc: libc::c_int, lim: &libc::rlimit) -> Option<u64> {
    (rc == 0 && lim.rlim_cur != libc::RLIM_INFINITY).then_some(lim.rlim_cur)
}

pub fn read_limits() -> Limits {
    let caps = read("/proc/self/status").and_then(|t| parse_cap_eff(&t));
    let zero = libc::rlimit {
        rlim_cur: 0,
        rlim_max: 0,
    };
    let (mut rtprio, mut memlock) = (zero, zero);
    // SAFETY: getrlimit writes the structs we pass.
    let (rc_rtprio, rc_memlock) = unsafe {
        (
            libc::getrlimit(libc::RLIMIT_RTPRIO, &mut rtprio),
            libc::getrlimit(libc::RLIMIT_MEMLOCK, &mut memlock),
        )
    };
    Limits {
        rtprio: soft_limit(rc_rtprio, &rtprio),
        memlock_bytes: soft_limit(rc_memlock, &memlock),
        // SAFETY: geteuid has no preconditions.
        euid: unsafe { libc::geteuid() },
        cap_sys_nice: caps.map(|c| c & (1 << CAP_SYS_NICE) != 0),
        cap_ipc_lock: caps.map(|c| c & (1 << CAP_IPC_LOCK) != 0),
    }
}

/// Everything but the steal time, which needs two samples across the measurement.
/// `task_cpus`: the CPUs the measured tasks may run on.
pub fn read_facts(task_cpus: &[usize]) -> KernelFacts {
    let online = read_online_cpus();
    let task_cpus = if task_cpus.is_empty() {
        online.clone()
    } else {
        task_cpus.to_vec()
    };
    KernelFacts {
        kernel: read_kernel_info(),
        cmdline: read("/proc/cmdline").map(|t| parse_cmdline(&t)),
        rt_throttle: parse_rt_throttle(
            read("/proc/sys/kernel/sched_rt_runtime_us").as_deref(),
            read("/proc/sys/kernel/sched_rt_period_us").as_deref(),
        ),
        governors: read_governors(),
        idle_driver: read("/sys/devices/system/cpu/cpuidle/current_driver")
            .map(|t| t.trim().to_string()),
        idle_states: read_idle_states(),
        smt_active: parse_smt_active(read("/sys/devices/system/cpu/smt/active").as_deref()),
        steal_pct: None,
        irq: read_irqs(&online, &task_cpus),
        virtualisation: read_virtualisation(),
        limits: read_limits(),
        cpus_online: online,
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preempt_rt_and_stock_kernels_are_told_apart() {
        let rt = "#1 SMP PREEMPT_RT Debian 6.1.76-1 (2024-02-01)";
        let stock = "#1 SMP PREEMPT_DYNAMIC Debian 6.1.76-1 (2024-02-01)";
        assert_eq!(preempt_model(rt), "PREEMPT_RT");
        assert!(is_preempt_rt(None, rt));
        assert_eq!(preempt_model(stock), "PREEMPT_DYNAMIC");
        assert!(!is_preempt_rt(None, stock));
        // /sys/kernel/realtime alone is enough, and 0 is not RT.
        assert!(is_preempt_rt(Some("1\n"), stock));
        assert!(!is_preempt_rt(Some("0\n"), stock));
        assert_eq!(preempt_model("#1 SMP PREEMPT Tue Jan 1"), "PREEMPT");
        assert_eq!(preempt_model("#1 SMP Tue Jan 1"), "none");
    }

    #[test]
    fn cmdline_with_and_without_isolation() {
        let iso = parse_cmdline(
            "BOOT_IMAGE=/vmlinuz-6.1.0-rt root=UUID=x ro quiet isolcpus=managed_irq,domain,2-3 nohz_full=2-3 rcu_nocbs=2-3 nosmt\n",
        );
        assert_eq!(iso.isolcpus.as_deref(), Some("managed_irq,domain,2-3"));
        assert_eq!(iso.isolated_cpus(), vec![2, 3]);
        assert_eq!(iso.nohz_full.as_deref(), Some("2-3"));
        assert_eq!(iso.rcu_nocbs.as_deref(), Some("2-3"));
        assert!(iso.nosmt);
        assert_eq!(parse_cmdline("isolcpus=1,3").isolated_cpus(), vec![1, 3]);

        let plain = parse_cmdline(
            "BOOT_IMAGE=/vmlinuz root=/dev/sda1 ro quiet splash preempt=full -- isolcpus=1\n",
        );
        assert_eq!(plain.isolcpus, None, "after -- the words are the init's");
        assert!(plain.isolated_cpus().is_empty());
        assert_eq!(plain.nohz_full, None);
        assert_eq!(plain.preempt.as_deref(), Some("full"));
        assert!(!plain.nosmt);
    }

    #[test]
    fn cpu_lists_both_ways() {
        assert_eq!(parse_cpu_list("0-3,8,10-11\n"), vec![0, 1, 2, 3, 8, 10, 11]);
        assert_eq!(parse_cpu_list(""), Vec::<usize>::new());
        assert_eq!(parse_cpu_list("1,x,3-2,5"), vec![1, 5]);
        assert_eq!(format_cpu_list(&[0, 1, 2, 5, 7, 8]), "0-2,5,7-8");
        assert_eq!(format_cpu_list(&[]), "");
    }

    #[test]
    fn rt_throttling_on_and_off() {
        let on = parse_rt_throttle(Some("950000\n"), Some("1000000\n"));
        assert_eq!(on.runtime_us, Some(950_000));
        assert_eq!(on.on(), Some(true));
        assert_eq!(
            parse_rt_throttle(Some("-1\n"), Some("1000000\n")).on(),
            Some(false)
        );
        assert_eq!(
            parse_rt_throttle(Some("1000000"), Some("1000000")).on(),
            Some(false)
        );
        assert_eq!(parse_rt_throttle(None, None).on(), None);
    }

    #[test]
    fn steal_share_from_two_proc_stat_samples() {
        let a = "cpu  100 0 50 800 10 0 5 35 0 0\ncpu0 50 0 25 400 5 0 2 17 0 0\nintr 1\n";
        let b = "cpu  200 0 100 1500 20 0 10 170 7 0\ncpu0 1 1 1 1\n";
        let ta = parse_cpu_times(a).unwrap();
        assert_eq!(
            ta,
            CpuTimes {
                total: 1000,
                steal: 35
            }
        );
        let tb = parse_cpu_times(b).unwrap();
        assert_eq!(tb.total, 2000, "guest time is not counted twice");
        // 135 ticks of steal in 1000.
        let s = steal_share_pct(&ta, &tb).unwrap();
        assert!((s - 13.5).abs() < 1e-9, "{s}");
        assert_eq!(steal_share_pct(&ta, &ta), None);
        // An old kernel without the steal column.
        assert_eq!(parse_cpu_times("cpu 1 2 3 4\n").unwrap().steal, 0);
        assert_eq!(parse_cpu_times("intr 5\n"), None);
    }

    #[test]
    fn smt_idle_states_and_irqs() {
        assert_eq!(parse_smt_active(Some("1\n")), Some(true));
        assert_eq!(parse_smt_active(Some("0\n")), Some(false));
        assert_eq!(parse_smt_active(None), None);
        let s = parse_idle_state("C6\n", Some("133\n"), Some("0\n"));
        assert_eq!(s.name, "C6");
        assert_eq!(s.latency_us, Some(133));
        assert_eq!(s.disabled, Some(false));
        let irq = summarise_irqs(&["0-3\n", "0\n", "2-3", "", "0-1,3"], &[0, 1, 2, 3], &[3]);
        assert_eq!(irq.irqs, 4);
        assert_eq!(irq.all_cpus, 1);
        assert_eq!(irq.on_task_cpus, 3);
    }

    #[test]
    fn virtualisation_and_capabilities() {
        let info = "processor\t: 0\nflags\t\t: fpu vme de pse hypervisor lahf_lm\n";
        assert_eq!(parse_hypervisor_flag(info), Some(true));
        assert_eq!(parse_hypervisor_flag("flags\t: fpu vme\n"), Some(false));
        assert_eq!(parse_hypervisor_flag("processor : 0\n"), None);
        assert_eq!(parse_detect_virt("kvm\n").as_deref(), Some("kvm"));
        assert_eq!(parse_detect_virt("none\n"), None);
        let v = Virtualisation {
            detect_virt: true,
            vm: Some("kvm".into()),
            container: Some("docker".into()),
            ..Default::default()
        };
        assert!(v.is_vm());
        assert_eq!(v.describe(), "kvm virtual machine, in a docker container");
        let bare = Virtualisation {
            detect_virt: false,
            sys_vendor: Some("Dell Inc.".into()),
            hypervisor_flag: Some(false),
            ..Default::default()
        };
        assert!(!bare.is_vm());
        assert_eq!(bare.describe(), "bare metal");
        let qemu = Virtualisation {
            sys_vendor: Some("QEMU".into()),
            ..Default::default()
        };
        assert!(qemu.is_vm());
        let caps = parse_cap_eff("Name:\tx\nCapEff:\t000001fffeffffff\n").unwrap();
        assert!(caps & (1 << CAP_SYS_NICE) != 0 && caps & (1 << CAP_IPC_LOCK) != 0);
        assert_eq!(parse_cap_eff("CapEff:\t0000000000000000\n"), Some(0));
    }
}
