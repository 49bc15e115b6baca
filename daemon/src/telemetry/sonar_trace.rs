//! The sonar task's trace: each ping's detections, drained off the sonar thread into
//! `trace-sonar.csv` by a writer thread (the sonar task itself never touches a file).
//!
//! One row per detection; a ping without echoes leaves one row with `k = -1` and empty fields,
//! so that the per-ping timing is complete.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};
use std::sync::atomic::{AtomicBool, Ordering};
use std::sync::Arc;
use std::time::Duration;

use rtcd_hal::wire::SonarDetections;

use super::TraceError;
use crate::ring::Consumer;

/// What one ping leaves behind: the published detections and when they were made.
#[derive(Debug, Clone, Copy, Default)]
pub struct SonarRecord {
    pub detections: SonarDetections,
    /// Beam former time for this ping, ns.
    pub processing_ns: u64,
}

/// Columns of `trace-sonar.csv`, in order.
pub const HEADER: &str = "ping,frame_stamp_ns,published_ns,processing_ns,n,k,range_m,bearing_rad,\
strength,snr_db,bearing_std_rad";

pub fn write_rows(out: &mut impl Write, r: &SonarRecord) -> std::io::Result<()> {
    let d = &r.detections;
    let lead = format!(
        "{},{},{},{},{}",
        d.ping, d.frame_stamp_ns, d.header.stamp_ns, r.processing_ns, d.n
    );
    let n = (d.n as usize).min(d.items.len());
    if n == 0 {
        return writeln!(out, "{lead},-1,,,,,");
    }
    for (k, e) in d.items[..n].iter().enumerate() {
        writeln!(
            out,
            "{lead},{k},{:e},{:e},{:e},{:e},{:e}",
            e.range_m, e.bearing_rad, e.strength, e.snr_db, e.bearing_std_rad
        )?;
    }
    Ok(())
}

/// `dir/trace-sonar.csv`.
pub fn path(dir: &Path) -> PathBuf {
    super::writer::trace_path(dir, rtcd_hal::services::Plant::Sonar.as_str())
}

/// Drains `consumer` into `path` until `done` is set and the ring is empty. Returns the pings
/// written and the pings the ring dropped.
pub fn run(
    mut consumer: Consumer<SonarRecord>,
    path: &Path,
    done: Arc<AtomicBool>,
) -> Result<(u64, u64), TraceError> {
    let f = File::create(path).map_err(TraceError::at(path, "cannot create"))?;
    let mut out = BufWriter::with_capacity(1 << 16, f);
    let werr = TraceError::at(path, "cannot write");
    writeln!(out, "{HEADER}").map_err(&werr)?;
    let mut written = 0u64;
    loop {
        let finishing = done.load(Ordering::Acquire);
        let mut any = false;
        while let Some(r) = consumer.pop() {
            any = true;
            write_rows(&mut out, &r).map_err(&werr)?;
            written += 1;
        }
        if finishing && !any {
            break;
        }
        if !any {
            std::thread::sleep(Duration::from_millis(20));
        }
    }
    out.flush().map_err(&werr)?;
    Ok((written, consumer.dropped()))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ring::ring;
    use rtcd_hal::wire::SonarDetection;

    #[test]
    fn a_row_per_detection_and_one_for_an_empty_ping() {
        let dir = std::env::temp_dir().join(format!("rtcd-sonar-trace-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let p = path(&dir);
        let (mut tx, rx) = ring::<SonarRecord>(8);
        let mut two = SonarRecord::default();
        two.detections.ping = 1;
        two.detections.n = 2;
        two.detections.items[0] = SonarDetection {
            range_m: 1.5,
            bearing_rad: -0.25,
            strength: 1.0,
            snr_db: 20.0,
            bearing_std_rad: 1e-3,
        };
        two.detections.items[1].range_m = 2.5;
        let mut none = SonarRecord::default();
        none.detections.ping = 2;
        assert!(tx.push(two));
        assert!(tx.push(none));
        let (written, dropped) = run(rx, &p, Arc::new(AtomicBool::new(true))).unwrap();
        assert_eq!((written, dropped), (2, 0));
        let text = std::fs::read_to_string(&p).unwrap();
        let lines: Vec<&str> = text.lines().collect();
        assert_eq!(lines.len(), 4, "{text}");
        let cols = HEADER.split(',').count();
        assert!(lines.iter().all(|l| l.split(',').count() == cols), "{text}");
        assert!(lines[1].starts_with("1,") && lines[1].contains(",0,1.5e0,-2.5e-1,"));
        assert!(lines[3].starts_with("2,") && lines[3].contains(",-1,"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
