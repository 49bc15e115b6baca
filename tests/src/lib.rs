//! A harness for rtcd's multi-process tests: find (or build) the binaries, start processes with
//! their output in files, wait for log lines with a deadline, and never leave a child behind.
//!
//! Every wait has a deadline, and a [`Child`] that goes out of scope is killed and reaped
//! (iceoryx2 sees an unreaped zombie as alive, so reaping matters for dead-node tests).

use std::path::{Path, PathBuf};
use std::process::{Command, ExitStatus, Stdio};
use std::sync::OnceLock;
use std::time::{Duration, Instant};

/// A binary of this build, next to the test executable's `deps` folder: brought up to date with
/// `cargo build -p <package> --bin <name>` once per test process, since `cargo test` builds a
/// package's binaries only for that package's own tests, and one left from an older tree would
/// be tested in its place.
fn built_bin(package: &str, name: &str) -> PathBuf {
    cargo_build(package, "--bin", name).join(name)
}

/// Any binary of the workspace, brought up to date as the daemon's is.
pub fn built_bin_of(package: &str, name: &str) -> PathBuf {
    built_bin(package, name)
}

/// An example program of a package, brought up to date as [`built_bin`] does binaries.
pub fn built_example(package: &str, name: &str) -> PathBuf {
    cargo_build(package, "--example", name)
        .join("examples")
        .join(name)
}

/// Builds one target of `package` in this test's profile; returns the profile's folder.
fn cargo_build(package: &str, kind: &str, name: &str) -> PathBuf {
    let exe = std::env::current_exe().expect("test executable path");
    let profile_dir = exe
        .parent()
        .and_then(|d| d.parent())
        .expect("target/<profile>")
        .to_path_buf();
    let cargo = std::env::var("CARGO").unwrap_or_else(|_| "cargo".into());
    let mut cmd = Command::new(cargo);
    cmd.args(["build", "-q", "-p", package, kind, name]);
    if profile_dir.file_name().is_some_and(|n| n == "release") {
        cmd.arg("--release");
    }
    let st = cmd.status().expect("running cargo build");
    assert!(
        st.success(),
        "cargo build -p {package} {kind} {name} failed"
    );
    profile_dir
}

/// The daemon's binary, `rtcd`.
pub fn rtcd_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| built_bin("rtcd", "rtcd"))
}

/// The bench's binary, `rtcd-bench`: the simulated plant and drives, the demo, lockstep.
pub fn bench_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| built_bin("rtcd-bench", "rtcd-bench"))
}

/// The lab's binary, `rtcd-lab`: lockstep runs, reports, the MCAP export.
pub fn lab_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| built_bin("rtcd-tools", "rtcd-lab"))
}

/// The bridge's binary, `rtcd-bridge`: rtcd's services to and from Zenoh.
pub fn bridge_bin() -> &'static Path {
    static BIN: OnceLock<PathBuf> = OnceLock::new();
    BIN.get_or_init(|| built_bin("rtcd-bridge", "rtcd-bridge"))
}

/// A scratch folder with a configuration of its own instance.
pub struct Bench {
    pub dir: PathBuf,
    /// The daemon's configuration (rtcd.toml).
    pub config: PathBuf,
    /// The simulated world's (bench.toml).
    pub world: PathBuf,
    pub instance: String,
}

impl Bench {
    /// `extra` is appended to the repository's example configuration (with its own instance and
    /// trace folder); keys given in `extra` must not repeat tables the example already opens, so
    /// pass whole `[table]` sections that the example lacks or use `set`.
    pub fn new(name: &str) -> Self {
        let instance = format!("t{}-{name}", std::process::id());
        let dir = std::env::temp_dir().join(format!("rtcd-test-{instance}"));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let config = dir.join("rtcd.toml");
        let world = dir.join("bench.toml");
        let b = Self {
            dir,
            config,
            world,
            instance,
        };
        b.write_config(&[]);
        b
    }

    /// Writes the example configurations, the daemon's with this bench's instance and trace
    /// folder, and the given `(table, key, value)` overrides (values in TOML syntax). A table
    /// path that starts with `world.` is the simulated world's (bench.toml): `world.conveyor.faults`.
    pub fn write_config(&self, set: &[(&str, &str, &str)]) {
        let mut table = rtcd::config::retarget(
            rtcd::config::EXAMPLE,
            &self.instance,
            &self.dir.join("trace"),
        )
        .unwrap();
        let mut world: toml::Table = rtcd_bench::config::EXAMPLE.parse().unwrap();
        for (path, key, value) in set {
            let (mut t, path) = match path.strip_prefix("world.") {
                Some(rest) => (&mut world, rest),
                None => (&mut table, *path),
            };
            for part in path.split('.') {
                t = t
                    .entry(part.to_string())
                    .or_insert_with(|| toml::Value::Table(Default::default()))
                    .as_table_mut()
                    .unwrap();
            }
            let v: toml::Table = format!("v = {value}").parse().unwrap();
            t.insert(key.to_string(), v["v"].clone());
        }
        std::fs::write(&self.config, toml::to_string(&table).unwrap()).unwrap();
        std::fs::write(&self.world, toml::to_string(&world).unwrap()).unwrap();
    }

    /// Starts `rtcd <args..>` (`run`: the daemon) or `rtcd-bench <args..>` (any other command:
    /// the simulated plant and drives) with this bench's configuration; output goes to
    /// `<name>.log`.
    pub fn start(&self, name: &str, args: &[&str]) -> Child {
        let daemon = args.first() == Some(&"run");
        let mut cmd = Command::new(if daemon { rtcd_bin() } else { bench_bin() });
        cmd.args(args)
            .args(["--config", self.config.to_str().unwrap()]);
        if args.first() == Some(&"plant") {
            cmd.args(["--world", self.world.to_str().unwrap()]);
        }
        cmd.env("RUST_LOG", "info");
        self.spawn(name, cmd)
    }

    /// Starts `cmd` (a process of another language, say) with its output in `<name>.log`.
    pub fn spawn(&self, name: &str, mut cmd: Command) -> Child {
        let log = self.dir.join(format!("{name}.log"));
        let f = std::fs::File::create(&log).unwrap();
        let child = cmd
            .stdin(Stdio::null())
            .stdout(f.try_clone().unwrap())
            .stderr(f)
            .spawn()
            .unwrap_or_else(|e| panic!("starting {:?}: {e}", cmd.get_program()));
        Child {
            child: Some(child),
            log,
        }
    }

    pub fn start_daemon(&self) -> Child {
        self.start("daemon", &["run"])
    }

    pub fn start_plant(&self) -> Child {
        let stats = self.dir.join("plant.json");
        self.start("plant", &["plant", "--stats", stats.to_str().unwrap()])
    }

    pub fn start_actuator(&self) -> Child {
        let stats = self.dir.join("actuator.json");
        self.start(
            "actuator",
            &["actuator", "--stats", stats.to_str().unwrap()],
        )
    }

    /// The SRMS arm's drive process (`actuator-srms.log`, stats in `actuator-srms.json`).
    pub fn start_srms_actuator(&self) -> Child {
        let stats = self.dir.join("actuator-srms.json");
        self.start(
            "actuator-srms",
            &[
                "actuator",
                "--plant",
                "srms",
                "--stats",
                stats.to_str().unwrap(),
            ],
        )
    }

    /// The folder of the daemon's newest run (under `trace/`, as `telemetry.trace_dir`).
    pub fn run_dir(&self) -> PathBuf {
        let parent = self.dir.join("trace");
        rtcd::telemetry::run_dir::latest(&parent, &self.instance)
            .unwrap_or_else(|| panic!("no run of {} in {}", self.instance, parent.display()))
    }

    /// A JSON file of the daemon's newest run (`summary.json`, `run.json`).
    pub fn run_json(&self, file: &str) -> serde_json::Value {
        let p = self.run_dir().join(file);
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        serde_json::from_str(&text).unwrap()
    }

    /// One plant's entry of the daemon's `summary.json`.
    pub fn plant_summary(&self, plant: &str) -> serde_json::Value {
        let s = self.run_json("summary.json");
        s["plants"]
            .as_array()
            .and_then(|ps| ps.iter().find(|p| p["plant"] == plant))
            .cloned()
            .unwrap_or_else(|| panic!("no plant {plant:?} in summary.json: {s}"))
    }

    pub fn json(&self, file: &str) -> serde_json::Value {
        let p = self.dir.join(file);
        let text = std::fs::read_to_string(&p).unwrap_or_else(|e| panic!("{}: {e}", p.display()));
        serde_json::from_str(&text).unwrap()
    }
}

impl Drop for Bench {
    fn drop(&mut self) {
        if !std::thread::panicking() {
            let _ = std::fs::remove_dir_all(&self.dir);
        }
    }
}

/// A child process that is killed and reaped when dropped.
pub struct Child {
    child: Option<std::process::Child>,
    pub log: PathBuf,
}

impl Child {
    pub fn pid(&self) -> i32 {
        self.child.as_ref().unwrap().id() as i32
    }

    pub fn signal(&self, sig: i32) {
        // SAFETY: our own unreaped child.
        unsafe { libc::kill(self.pid(), sig) };
    }

    pub fn log_text(&self) -> String {
        std::fs::read_to_string(&self.log).unwrap_or_default()
    }

    /// Waits until the log contains `needle`; panics with the log after `limit`.
    pub fn wait_for_log(&mut self, needle: &str, limit: Duration) {
        let t = Instant::now();
        loop {
            if self.log_text().contains(needle) {
                return;
            }
            if let Some(st) = self.try_status() {
                panic!(
                    "process exited ({st}) before logging {needle:?}:\n{}",
                    self.log_text()
                );
            }
            assert!(
                t.elapsed() < limit,
                "no {needle:?} within {limit:?}; log:\n{}",
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(5));
        }
    }

    pub fn try_status(&mut self) -> Option<ExitStatus> {
        self.child.as_mut().unwrap().try_wait().ok().flatten()
    }

    /// Waits for the exit (and reaps); panics after `limit`. Returns the status and the time.
    pub fn wait_exit(&mut self, limit: Duration) -> (ExitStatus, Duration) {
        let t = Instant::now();
        loop {
            if let Some(st) = self.try_status() {
                return (st, t.elapsed());
            }
            assert!(
                t.elapsed() < limit,
                "no exit within {limit:?}; log:\n{}",
                self.log_text()
            );
            std::thread::sleep(Duration::from_millis(1));
        }
    }

    /// SIGKILL and reap.
    pub fn kill(&mut self) {
        if let Some(c) = self.child.as_mut() {
            let _ = c.kill();
            let _ = c.wait();
        }
    }
}

impl Drop for Child {
    fn drop(&mut self) {
        self.kill();
    }
}

/// Waits on one more subscriber of a service for the first sample that satisfies `want` (a
/// report, a command), or panics after `limit` naming what it waited for.
pub fn wait_for<T: rtcd_hal::wire::Stamped>(
    sub: &mut rtcd_hal::ipc::IpcSubscriber<T>,
    limit: Duration,
    what: &str,
    mut want: impl FnMut(&T) -> bool,
) -> T {
    let t = Instant::now();
    loop {
        while let Some(v) = sub.receive_one().unwrap() {
            if want(&v) {
                return v;
            }
        }
        assert!(t.elapsed() < limit, "nothing {what} within {limit:?}");
        let _ = sub.wait(Duration::from_millis(5));
    }
}
