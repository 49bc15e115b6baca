//! The run report: a lockstep run's trace and a sonar trace, rendered to HTML with PNG plots,
//! then loaded in headless Chromium, which must load every image. Without Chromium the page and
//! its images are still checked here, and the skip is printed with its reason.

use std::io::Read;
use std::path::Path;
use std::process::{Command, Stdio};
use std::sync::atomic::AtomicBool;
use std::sync::Arc;
use std::time::{Duration, Instant};

use rtcd::ring::ring;
use rtcd::telemetry::sonar_trace::{self, SonarRecord};

fn sonar_trace(dir: &Path) {
    let (mut tx, rx) = ring::<SonarRecord>(64);
    for ping in 0..40u64 {
        let mut r = SonarRecord::default();
        r.detections.ping = ping;
        r.detections.frame_stamp_ns = 1_000_000_000 + ping * 40_000_000;
        r.detections.header.stamp_ns = r.detections.frame_stamp_ns + 900_000;
        r.processing_ns = 850_000;
        if ping % 4 != 0 {
            r.detections.n = 1;
            r.detections.items[0].range_m = 2.0 + 0.01 * ping as f64;
            r.detections.items[0].bearing_rad = 0.3;
            r.detections.items[0].snr_db = 20.0 + ping as f64 * 0.1;
        }
        assert!(tx.push(r));
    }
    let (written, dropped) =
        sonar_trace::run(rx, &sonar_trace::path(dir), Arc::new(AtomicBool::new(true))).unwrap();
    assert_eq!((written, dropped), (40, 0));
}

fn is_png(p: &Path) -> bool {
    let mut sig = [0u8; 8];
    std::fs::File::open(p)
        .and_then(|mut f| f.read_exact(&mut sig))
        .is_ok()
        && sig == *b"\x89PNG\r\n\x1a\n"
}

#[test]
fn the_report_of_a_run_loads_every_image_in_chromium() {
    let dir = std::env::temp_dir().join(format!("rtcd-report-test-{}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    let trace = dir.join("trace");
    let st = Command::new(rtcd_tests::bench_bin())
        .args(["lockstep", "--seconds", "4", "--json", "--trace"])
        .arg(&trace)
        .stdout(Stdio::null())
        .status()
        .unwrap();
    assert!(st.success(), "rtcd-bench lockstep failed: {st}");
    sonar_trace(&trace);

    let out = dir.join("report");
    let r = match rtcd_report::render(&trace, Some(&out)) {
        Ok(r) => r,
        Err(e) if e.to_string().contains("no font for plots") => {
            eprintln!("SKIPPED: {e}");
            return;
        }
        Err(e) => panic!("{e}"),
    };
    let html = std::fs::read_to_string(&r.index).unwrap();
    assert!(r.images.len() >= 6, "{:?}", r.images);
    for img in &r.images {
        assert!(is_png(img), "{} is not a PNG", img.display());
        let name = img.file_name().unwrap().to_str().unwrap();
        assert!(
            html.contains(&format!("src=\"{name}\"")),
            "{name} not on the page"
        );
    }
    for want in [
        "conveyor_tracking.png",
        "conveyor_wakeup.png",
        "conveyor_ipc.png",
        "conveyor_overruns.png",
        "sonar_polar.png",
    ] {
        assert!(r.images.iter().any(|p| p.ends_with(want)), "no {want}");
    }

    // A broken reference must be caught by the same check, or the check proves nothing.
    let broken = out.join("broken.html");
    std::fs::write(
        &broken,
        html.replacen("src=\"sonar_polar.png\"", "src=\"missing.png\"", 1),
    )
    .unwrap();

    let Some(chromium) = ["chromium", "chromium-browser", "google-chrome"]
        .into_iter()
        .find(|c| {
            Command::new(c)
                .arg("--version")
                .output()
                .is_ok_and(|o| o.status.success())
        })
    else {
        eprintln!("SKIPPED the browser check: no chromium on PATH (apt-get install chromium); the page and its PNGs were checked");
        return;
    };
    let status_of = |page: &Path| -> String {
        let profile = dir.join(format!(
            "chromium-{}",
            page.file_stem().unwrap().to_str().unwrap()
        ));
        let mut child = Command::new(chromium)
            .args([
                "--headless",
                "--no-sandbox",
                "--disable-gpu",
                "--virtual-time-budget=10000",
                "--dump-dom",
            ])
            .arg(format!("--user-data-dir={}", profile.display()))
            .arg(format!("file://{}", page.display()))
            .stdout(Stdio::piped())
            .stderr(Stdio::null())
            .spawn()
            .unwrap();
        let deadline = Instant::now() + Duration::from_secs(90);
        while child.try_wait().unwrap().is_none() {
            if Instant::now() > deadline {
                let _ = child.kill();
                let _ = child.wait();
                panic!(
                    "chromium did not finish rendering {} in 90 s",
                    page.display()
                );
            }
            std::thread::sleep(Duration::from_millis(50));
        }
        let mut dom = String::new();
        child
            .stdout
            .take()
            .unwrap()
            .read_to_string(&mut dom)
            .unwrap();
        dom.lines()
            .find(|l| l.contains("images-status"))
            .unwrap_or_default()
            .to_string()
    };
    let n = r.images.len();
    let good = status_of(&r.index);
    assert!(
        good.contains(&format!("images loaded: {n} of {n}")),
        "{good}"
    );
    let bad = status_of(&broken);
    assert!(
        bad.contains(&format!("images loaded: {} of {n}", n - 1)),
        "{bad}"
    );
    let _ = std::fs::remove_dir_all(&dir);
}
