//! Two hosts on one machine: two network namespaces joined by a veth pair, each with its own
//! iceoryx2 instance (its own root path and prefix, so no shared memory crosses). Host A runs the
//! daemon, the conveyor's drive and a bridge; host B the simulated plant and a bridge. The
//! conveyor tracks through the bridges; a monitor on B sees the daemon's status; the link is cut
//! mid-run (the daemon SafeStops on stale sensors and re-arms once it is back); a process on B
//! that publishes commands onto Zenoh reaches nothing on A, since no route takes them in.
//! Timing is printed, never asserted.

use std::path::{Path, PathBuf};
use std::process::Command;
use std::time::{Duration, Instant};

use rtcd_tests::{bench_bin, bridge_bin, built_example, rtcd_bin, Bench, Child};

const START: Duration = Duration::from_secs(30);

/// The two namespaces, their veth pair and addresses; removed when dropped.
struct TwoHosts {
    a: String,
    b: String,
    veth_a: String,
    addr_a: String,
}

fn ip(args: &[&str]) -> Result<(), String> {
    let out = Command::new("ip")
        .args(args)
        .output()
        .map_err(|e| format!("ip: {e}"))?;
    if out.status.success() {
        Ok(())
    } else {
        Err(format!(
            "ip {}: {}",
            args.join(" "),
            String::from_utf8_lossy(&out.stderr).trim()
        ))
    }
}

impl TwoHosts {
    fn new() -> Result<Self, String> {
        let id = std::process::id() % 100_000;
        let h = Self {
            a: format!("rtcd-a-{id}"),
            b: format!("rtcd-b-{id}"),
            veth_a: format!("rta{id}"),
            addr_a: "10.199.0.1".into(),
        };
        let veth_b = format!("rtb{id}");
        ip(&["netns", "add", &h.a])?;
        ip(&["netns", "add", &h.b])?;
        ip(&[
            "link", "add", &h.veth_a, "netns", &h.a, "type", "veth", "peer", "name", &veth_b,
            "netns", &h.b,
        ])?;
        for (ns, dev, addr) in [
            (&h.a, &h.veth_a, "10.199.0.1/24"),
            (&h.b, &veth_b, "10.199.0.2/24"),
        ] {
            ip(&["-n", ns, "addr", "add", addr, "dev", dev])?;
            ip(&["-n", ns, "link", "set", dev, "up"])?;
            ip(&["-n", ns, "link", "set", "lo", "up"])?;
        }
        Ok(h)
    }

    fn endpoint_a(&self) -> String {
        format!("tcp/{}:7447", self.addr_a)
    }

    /// `program args..` in namespace `ns`, with that host's iceoryx2 configuration.
    fn command(&self, ns: &str, iox: &Path, program: &Path, args: &[&str]) -> Command {
        let mut c = Command::new("ip");
        c.args(["netns", "exec", ns])
            .arg(program)
            .args(args)
            .env("RTCD_ICEORYX2_CONFIG", iox)
            .env("RUST_LOG", "info");
        c
    }

    fn link(&self, up: bool) {
        ip(&[
            "-n",
            &self.a,
            "link",
            "set",
            &self.veth_a,
            if up { "up" } else { "down" },
        ])
        .unwrap();
    }

    /// The TCP sockets listening in namespace `ns`, as `ss -ltnp` prints them.
    fn listening(&self, ns: &str) -> String {
        let out = Command::new("ip")
            .args(["netns", "exec", ns, "ss", "-ltnpH"])
            .output()
            .expect("ss");
        String::from_utf8_lossy(&out.stdout).into_owned()
    }
}

impl Drop for TwoHosts {
    fn drop(&mut self) {
        let _ = ip(&["netns", "del", &self.a]);
        let _ = ip(&["netns", "del", &self.b]);
    }
}

/// One host's iceoryx2 configuration: its own folder and shared-memory prefix.
fn iceoryx2_config(dir: &Path, host: &str) -> (PathBuf, String) {
    let root = dir.join(format!("iox-{host}"));
    std::fs::create_dir_all(&root).unwrap();
    let prefix = format!("rtcd{host}{}_", std::process::id() % 100_000);
    let path = dir.join(format!("iceoryx2-{host}.toml"));
    std::fs::write(
        &path,
        format!(
            "[global]\nroot-path = \"{}/\"\nprefix = \"{prefix}\"\n",
            root.display()
        ),
    )
    .unwrap();
    (path, prefix)
}

fn remove_shm(prefix: &str) {
    if let Ok(entries) = std::fs::read_dir("/dev/shm") {
        for e in entries.flatten() {
            if e.file_name().to_string_lossy().starts_with(prefix) {
                let _ = std::fs::remove_file(e.path());
            }
        }
    }
}

fn count(log: &str, needle: &str) -> usize {
    log.matches(needle).count()
}

/// Waits, polling every `poll`, until `child`'s log holds one more `needle` than `before` did;
/// panics with the log after `limit`.
fn wait_for_another(child: &Child, before: &str, needle: &str, limit: Duration, poll: Duration) {
    let t = Instant::now();
    while count(&child.log_text(), needle) <= count(before, needle) {
        assert!(
            t.elapsed() < limit,
            "no further {needle:?} within {limit:?}:\n{}",
            child.log_text()
        );
        std::thread::sleep(poll);
    }
}

#[test]
fn the_conveyor_tracks_through_the_bridge_survives_a_link_cut_and_refuses_unrouted_commands() {
    // SAFETY: geteuid has no preconditions.
    if unsafe { libc::geteuid() } != 0 {
        println!("skip: network namespaces need root");
        return;
    }
    if Command::new("ip").arg("-V").output().is_err() {
        println!("skip: no ip (iproute2)");
        return;
    }
    let hosts = TwoHosts::new().expect("two network namespaces");
    let b = Bench::new("2hosts");
    // The conveyor alone: the sonar's frames stay on their own host. At 1 kHz with the freshness
    // budget of 2 periods, a bridged sample late by 2 ms SafeStops the loop; the budget here
    // leaves room for the two hops' tails on this machine (the rate the link sustains is
    // printed by the test from the run's own figures).
    b.write_config(&[
        ("sonar", "enabled", "false"),
        ("conveyor.task", "stale_after_periods", "20"),
        ("conveyor.actuator", "freshness_periods", "20"),
    ]);
    let (iox_a, prefix_a) = iceoryx2_config(&b.dir, "A");
    let (iox_b, prefix_b) = iceoryx2_config(&b.dir, "B");
    let endpoint = hosts.endpoint_a();
    let bridge_a = b.dir.join("bridge-a.toml");
    std::fs::write(
        &bridge_a,
        format!(
            "instance = \"{inst}\"\nprogress_s = 2.0\n[zenoh]\nlisten = [\"{endpoint}\"]\n\
             [[route]]\nservice = \"conveyor/sensors\"\ndirection = \"from_zenoh\"\n\
             [[route]]\nservice = \"conveyor/reports\"\ndirection = \"to_zenoh\"\n\
             [status]\ndaemon_config = \"{cfg}\"\n",
            inst = b.instance,
            cfg = b.config.display()
        ),
    )
    .unwrap();
    let bridge_b = b.dir.join("bridge-b.toml");
    std::fs::write(
        &bridge_b,
        format!(
            "instance = \"{inst}\"\nprogress_s = 2.0\n[zenoh]\nconnect = [\"{endpoint}\"]\n\
             [[route]]\nservice = \"conveyor/sensors\"\ndirection = \"to_zenoh\"\n\
             [[route]]\nservice = \"conveyor/reports\"\ndirection = \"from_zenoh\"\n",
            inst = b.instance
        ),
    )
    .unwrap();
    let cfg = b.config.to_str().unwrap();
    let stats = |name: &str| b.dir.join(name).to_str().unwrap().to_string();
    let (rtcd, bench, bridge) = (rtcd_bin(), bench_bin(), bridge_bin());
    let put = built_example("rtcd-bridge", "zenoh_put");

    // Host A: the drive, the bridge, the daemon. Host B: the bridge, the plant.
    let a_stats = stats("actuator.json");
    let mut actuator = b.spawn(
        "actuator",
        hosts.command(
            &hosts.a,
            &iox_a,
            bench,
            &["actuator", "--config", cfg, "--stats", &a_stats],
        ),
    );
    let ba_stats = stats("bridge-a.json");
    let mut br_a = b.spawn(
        "bridge-a",
        hosts.command(
            &hosts.a,
            &iox_a,
            bridge,
            &[
                "run",
                "--config",
                bridge_a.to_str().unwrap(),
                "--stats",
                &ba_stats,
            ],
        ),
    );
    br_a.wait_for_log("rtcd-bridge up", START);
    let bb_stats = stats("bridge-b.json");
    let mut br_b = b.spawn(
        "bridge-b",
        hosts.command(
            &hosts.b,
            &iox_b,
            bridge,
            &[
                "run",
                "--config",
                bridge_b.to_str().unwrap(),
                "--stats",
                &bb_stats,
            ],
        ),
    );
    br_b.wait_for_log("rtcd-bridge up", START);
    let p_stats = stats("plant.json");
    let world = b.world.to_str().unwrap();
    let mut plant = b.spawn(
        "plant",
        hosts.command(
            &hosts.b,
            &iox_b,
            bench,
            &[
                "plant", "--config", cfg, "--world", world, "--stats", &p_stats,
            ],
        ),
    );
    let mut daemon = b.spawn(
        "daemon",
        hosts.command(&hosts.a, &iox_a, rtcd, &["run", "--config", cfg]),
    );
    daemon.wait_for_log("conveyor: Ready -> Active", START);

    // No shared memory crosses: each host's services are under its own prefix, none under
    // iceoryx2's default.
    let shm: Vec<String> = std::fs::read_dir("/dev/shm")
        .unwrap()
        .flatten()
        .map(|e| e.file_name().to_string_lossy().into_owned())
        .collect();
    assert!(shm.iter().any(|f| f.starts_with(&prefix_a)), "{shm:?}");
    assert!(shm.iter().any(|f| f.starts_with(&prefix_b)), "{shm:?}");

    // The bridges listen only where configured: A on its one endpoint, B nowhere.
    let listen_a = hosts.listening(&hosts.a);
    let listen_b = hosts.listening(&hosts.b);
    println!("listening on A:\n{listen_a}listening on B:\n{listen_b}");
    assert!(
        listen_a.contains("10.199.0.1:7447") && listen_a.contains("rtcd-bridge"),
        "{listen_a}"
    );
    assert_eq!(count(&listen_a, "rtcd-bridge"), 1, "{listen_a}");
    assert!(!listen_b.contains("rtcd-bridge"), "{listen_b}");

    // Two workpieces through the bridged loop.
    std::thread::sleep(Duration::from_secs(7));

    // The monitor on host B sees the daemon's every plant.
    let out = hosts
        .command(
            &hosts.b,
            &iox_b,
            bridge,
            &[
                "monitor",
                "--connect",
                &endpoint,
                "--instance",
                &b.instance,
                "--once",
                "--json",
            ],
        )
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    println!("monitor on B: {text}");
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text} {}",
        String::from_utf8_lossy(&out.stderr)
    );
    let seen: serde_json::Value = serde_json::from_str(text.trim()).unwrap();
    let plants = seen["status"]["plants"].as_array().unwrap();
    assert_eq!(plants.len(), 1, "{seen}");
    assert_eq!(plants[0]["plant"], "conveyor");
    assert_eq!(plants[0]["state"], "Active", "{seen}");

    // A process on B publishing commands: the command key is not routed into A, so nothing on
    // A subscribes to it; the sensor key, routed into A, is (the check can tell them apart).
    let key = |channel: &str| format!("rtcd/{}/conveyor/{channel}", b.instance);
    let rogue = |k: &str, n: &str| {
        let out = hosts
            .command(&hosts.b, &iox_b, &put, &[&endpoint, k, n])
            .output()
            .unwrap();
        String::from_utf8_lossy(&out.stdout).into_owned()
    };
    let commands = rogue(&key("commands"), "200");
    assert!(
        commands.contains("matching: false") && commands.contains("put: 200"),
        "{commands}"
    );
    let sensors = rogue(&key("sensors"), "0");
    assert!(sensors.contains("matching: true"), "{sensors}");

    // The link cut: A's daemon SafeStops on stale sensors, and re-arms once the link is back.
    let before = daemon.log_text();
    let cut = Instant::now();
    hosts.link(false);
    let stop_line = "conveyor: Active -> SafeStop: stale sensors";
    wait_for_another(
        &daemon,
        &before,
        stop_line,
        Duration::from_secs(5),
        Duration::from_millis(1),
    );
    let stopped_after = cut.elapsed();
    std::thread::sleep(Duration::from_secs(2).saturating_sub(cut.elapsed()));
    let back = Instant::now();
    hosts.link(true);
    let rearm = "conveyor: SafeStop -> Active: re-armed";
    wait_for_another(
        &daemon,
        &before,
        rearm,
        Duration::from_secs(20),
        Duration::from_millis(5),
    );
    let rearmed_after = back.elapsed();
    println!(
        "link cut: SafeStop {:.1} ms after the cut (stale after 20 periods = 20 ms, plus the log's path); re-armed {:.2} s after the link came back",
        stopped_after.as_secs_f64() * 1e3,
        rearmed_after.as_secs_f64()
    );
    // Another workpiece after the re-arm.
    std::thread::sleep(Duration::from_secs(4));

    daemon.signal(libc::SIGTERM);
    assert_eq!(
        daemon.wait_exit(Duration::from_secs(10)).0.code(),
        Some(0),
        "{}",
        daemon.log_text()
    );
    for c in [&mut plant, &mut actuator, &mut br_b, &mut br_a] {
        c.signal(libc::SIGTERM);
        assert_eq!(
            c.wait_exit(Duration::from_secs(10)).0.code(),
            Some(0),
            "{}",
            c.log_text()
        );
    }

    let p = b.plant_summary("conveyor");
    println!(
        "conveyor through the bridge: sensor age {}, closed loop {}, tracks {}, SafeStops {} {}",
        p["sensor_age"], p["closed_loop"], p["tracks"], p["safe_stops"], p["safe_stop_causes"]
    );
    let settled = p["tracks"]
        .as_array()
        .unwrap()
        .iter()
        .filter(|t| t["settling_s"].as_f64().is_some())
        .count();
    assert!(settled >= 3, "workpieces settled through the bridge: {p}");
    let causes = p["safe_stop_causes"].to_string();
    assert!(causes.contains("stale sensors"), "{causes}");
    let act = b.json("actuator.json");
    assert_eq!(
        act["clamps"].as_u64(),
        Some(0),
        "a command beyond the limits reached the drive: {act}"
    );
    for (name, file) in [("A", "bridge-a.json"), ("B", "bridge-b.json")] {
        let f = b.json(file);
        println!("bridge {name}: {f}");
        for r in f["routes"].as_array().unwrap() {
            assert!(r["forwarded"].as_u64().unwrap() > 1000, "{r}");
            for k in ["refused_type_name", "refused_size", "refused_attachment"] {
                assert_eq!(r[k].as_u64(), Some(0), "{r}");
            }
        }
    }

    // The bridged path's latency beside the local one and Zenoh's own, on the same link: a
    // short run that shows the measurement works (the figures are printed, never asserted).
    let lat = format!("{}-lat", b.instance);
    let lat_a = b.dir.join("bridge-lat-a.toml");
    std::fs::write(
        &lat_a,
        format!(
            "instance = \"{lat}\"\n[zenoh]\nlisten = [\"tcp/{}:7449\"]\n\
             [[route]]\nservice = \"conveyor/commands\"\ndirection = \"to_zenoh\"\n\
             [[route]]\nservice = \"conveyor/reports\"\ndirection = \"from_zenoh\"\n",
            hosts.addr_a
        ),
    )
    .unwrap();
    let lat_b = b.dir.join("bridge-lat-b.toml");
    std::fs::write(
        &lat_b,
        format!(
            "instance = \"{lat}\"\n[zenoh]\nconnect = [\"tcp/{}:7449\"]\n\
             [[route]]\nservice = \"conveyor/commands\"\ndirection = \"from_zenoh\"\n\
             [[route]]\nservice = \"conveyor/reports\"\ndirection = \"to_zenoh\"\n",
            hosts.addr_a
        ),
    )
    .unwrap();
    let latency = rtcd_tests::built_bin_of("rtcd-tools", "rtcd-latency");
    let ping_endpoint = format!("tcp/{}:7448", hosts.addr_a);
    let mut lbr_a = b.spawn(
        "bridge-lat-a",
        hosts.command(
            &hosts.a,
            &iox_a,
            bridge,
            &["run", "--config", lat_a.to_str().unwrap()],
        ),
    );
    lbr_a.wait_for_log("rtcd-bridge up", START);
    let mut lbr_b = b.spawn(
        "bridge-lat-b",
        hosts.command(
            &hosts.b,
            &iox_b,
            bridge,
            &["run", "--config", lat_b.to_str().unwrap()],
        ),
    );
    lbr_b.wait_for_log("rtcd-bridge up", START);
    let mut echo = b.spawn(
        "echo",
        hosts.command(
            &hosts.b,
            &iox_b,
            &latency,
            &[
                "bridge-echo",
                "--instance",
                &lat,
                "--connect",
                &ping_endpoint,
            ],
        ),
    );
    echo.wait_for_log("ready", START);
    let out = hosts
        .command(
            &hosts.a,
            &iox_a,
            &latency,
            &[
                "bridge",
                "--instance",
                &lat,
                "--listen",
                &ping_endpoint,
                "--samples",
                "300",
                "--json",
            ],
        )
        .output()
        .unwrap();
    let text = String::from_utf8_lossy(&out.stdout);
    assert_eq!(
        out.status.code(),
        Some(0),
        "{text}{}",
        String::from_utf8_lossy(&out.stderr)
    );
    let r: serde_json::Value = serde_json::from_str(&text).unwrap();
    println!("rtcd-latency bridge: {r}");
    let results = r["results"].as_array().unwrap();
    assert_eq!(results.len(), 3, "{r}");
    for t in results {
        assert_eq!(t["round_trip"]["count"].as_u64(), Some(300), "{t}");
        assert!(t["round_trip"]["p50_us"].as_f64().unwrap() > 0.0, "{t}");
    }
    assert_eq!(r["ratios"].as_array().unwrap().len(), 2, "{r}");
    for c in [&mut echo, &mut lbr_b, &mut lbr_a] {
        c.signal(libc::SIGTERM);
        assert_eq!(
            c.wait_exit(Duration::from_secs(10)).0.code(),
            Some(0),
            "{}",
            c.log_text()
        );
    }
    drop(hosts);
    remove_shm(&prefix_a);
    remove_shm(&prefix_b);
}
