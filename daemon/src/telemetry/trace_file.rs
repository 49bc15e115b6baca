//! One plant's trace as a sequence of parts: `trace-<plant>.csv`, then `trace-<plant>.1.csv`,
//! `trace-<plant>.2.csv`, ... each with the header, a new part once the current one holds
//! `rotate_bytes`; when the parts together pass `keep_bytes`, the oldest part is removed, so
//! that a run of any length holds a bounded amount of disk.

use std::fs::File;
use std::io::{BufWriter, Write};
use std::path::{Path, PathBuf};

/// The path of part `part` of `plant`'s trace in `dir` (part 0 is `trace-<plant>.csv`).
pub fn part_path(dir: &Path, plant: &str, part: u32) -> PathBuf {
    if part == 0 {
        dir.join(format!("trace-{plant}.csv"))
    } else {
        dir.join(format!("trace-{plant}.{part}.csv"))
    }
}

/// How big a trace's parts may grow.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct TraceLimits {
    /// A new part starts once the current one holds this many bytes.
    pub rotate_bytes: u64,
    /// The oldest parts are removed while the parts together hold more than this.
    pub keep_bytes: u64,
}

impl TraceLimits {
    pub const UNBOUNDED: Self = Self {
        rotate_bytes: u64::MAX,
        keep_bytes: u64::MAX,
    };
}

/// A `Write` that counts the bytes through it.
struct Counting<W> {
    inner: W,
    bytes: u64,
}

impl<W: Write> Write for Counting<W> {
    fn write(&mut self, buf: &[u8]) -> std::io::Result<usize> {
        let n = self.inner.write(buf)?;
        self.bytes += n as u64;
        Ok(n)
    }

    fn flush(&mut self) -> std::io::Result<()> {
        self.inner.flush()
    }
}

/// What a rotation did, for the writer's log.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct Rotated {
    pub new_part: PathBuf,
    pub removed: Vec<PathBuf>,
}

/// The trace of one plant, written part by part.
pub struct TraceFile {
    dir: PathBuf,
    plant: String,
    header: String,
    limits: TraceLimits,
    part: u32,
    out: Counting<BufWriter<File>>,
    /// The parts on disk, oldest first, with their sizes (the current one last, size so far).
    parts: Vec<(u32, u64)>,
}

use super::TraceError;

impl TraceFile {
    pub fn create(
        dir: &Path,
        plant: &str,
        header: String,
        limits: TraceLimits,
    ) -> Result<Self, TraceError> {
        let out = Self::open(dir, plant, 0, &header)?;
        Ok(Self {
            dir: dir.to_path_buf(),
            plant: plant.to_string(),
            header,
            limits,
            part: 0,
            out,
            parts: vec![(0, 0)],
        })
    }

    fn open(
        dir: &Path,
        plant: &str,
        part: u32,
        header: &str,
    ) -> Result<Counting<BufWriter<File>>, TraceError> {
        let p = part_path(dir, plant, part);
        let f = File::create(&p).map_err(TraceError::at(&p, "cannot create trace"))?;
        let mut out = Counting {
            inner: BufWriter::with_capacity(1 << 20, f),
            bytes: 0,
        };
        writeln!(out, "{header}").map_err(TraceError::at(&p, "cannot write"))?;
        Ok(out)
    }

    /// The file rows go to now.
    pub fn current_path(&self) -> PathBuf {
        part_path(&self.dir, &self.plant, self.part)
    }

    /// The first part's path (the trace's name).
    pub fn first_path(&self) -> PathBuf {
        part_path(&self.dir, &self.plant, 0)
    }

    pub fn writer(&mut self) -> &mut impl Write {
        &mut self.out
    }

    /// Hands the buffered rows to the kernel; starts a new part when the current one is full.
    pub fn flush(&mut self) -> Result<Option<Rotated>, TraceError> {
        self.out
            .flush()
            .map_err(TraceError::at(&self.current_path(), "trace flush failed"))?;
        if let Some(last) = self.parts.last_mut() {
            last.1 = self.out.bytes;
        }
        if self.out.bytes < self.limits.rotate_bytes {
            return Ok(None);
        }
        self.part += 1;
        self.out = Self::open(&self.dir, &self.plant, self.part, &self.header)?;
        self.parts.push((self.part, 0));
        let mut removed = Vec::new();
        while self.parts.len() > 1
            && self.parts.iter().map(|p| p.1).sum::<u64>() > self.limits.keep_bytes
        {
            let (old, _) = self.parts.remove(0);
            let p = part_path(&self.dir, &self.plant, old);
            std::fs::remove_file(&p).map_err(TraceError::at(&p, "cannot remove"))?;
            removed.push(p);
        }
        Ok(Some(Rotated {
            new_part: self.current_path(),
            removed,
        }))
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn parts_rotate_at_their_size_and_the_oldest_go_past_the_budget() {
        let dir = std::env::temp_dir().join(format!("rtcd-tracefile-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&dir);
        std::fs::create_dir_all(&dir).unwrap();
        let limits = TraceLimits {
            rotate_bytes: 100,
            keep_bytes: 250,
        };
        let mut t = TraceFile::create(&dir, "conveyor", "a,b".into(), limits).unwrap();
        let mut rotations = Vec::new();
        for i in 0..60 {
            // 10 bytes a row: "NNNNN,MMM\n".
            writeln!(t.writer(), "{i:05},{i:03}").unwrap();
            if i % 5 == 4 {
                if let Some(r) = t.flush().unwrap() {
                    rotations.push(r);
                }
            }
        }
        t.flush().unwrap();
        // Each part: header (4 bytes) + 10 rows = 104 bytes: a new part every 10 rows.
        assert_eq!(rotations.len(), 6);
        assert_eq!(rotations[0].new_part, part_path(&dir, "conveyor", 1));
        assert!(rotations[0].removed.is_empty());
        // 104-byte parts in a 250-byte budget: two full parts and the new one's start stay.
        assert_eq!(rotations[5].removed, [part_path(&dir, "conveyor", 3)]);
        for p in 0..=3 {
            assert!(!part_path(&dir, "conveyor", p).exists());
        }
        for p in 4..=6 {
            let text = std::fs::read_to_string(part_path(&dir, "conveyor", p)).unwrap();
            assert!(text.starts_with("a,b\n"), "{text}");
        }
        let last = std::fs::read_to_string(part_path(&dir, "conveyor", 5)).unwrap();
        assert_eq!(last.lines().last().unwrap(), "00059,059");
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn unbounded_traces_stay_in_one_file() {
        let dir = std::env::temp_dir().join(format!("rtcd-tracefile1-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let mut t = TraceFile::create(&dir, "srms", "x".into(), TraceLimits::UNBOUNDED).unwrap();
        for _ in 0..1000 {
            writeln!(t.writer(), "1").unwrap();
            assert_eq!(t.flush().unwrap(), None);
        }
        assert_eq!(t.current_path(), dir.join("trace-srms.csv"));
        std::fs::remove_dir_all(&dir).unwrap();
    }
}
