//! A run folder's traces as one MCAP file, for Foxglove Studio and PlotJuggler.
//!
//! Each cycle trace `trace-<plant>.csv` (with its rotated parts `trace-<plant>.1.csv`, ...)
//! becomes the channel `/<plant>/cycle`: one JSON message per row, every column by name, each
//! integer code beside its name (`state: 3, state_name: "SafeStop"`), described by a JSON Schema
//! that gives each field's unit. Its changes of lifecycle state, and each new fault, become
//! `foxglove.Log` messages on `/<plant>/events`. The sonar's trace becomes `/sonar/detections`.
//!
//! Message times are UTC: the start pair of `run.json` (or `summary.json`) maps the trace's
//! CLOCK_MONOTONIC stamps to the wall clock. The traces are read row by row, all plants at once
//! in time order, and written as they are read (chunked, compressed), so a trace of any length
//! costs the same memory.

mod clock;
pub mod columns;
mod parts;

use std::borrow::Cow;
use std::collections::{BTreeMap, HashMap};
use std::fmt::{self, Write as _};
use std::fs::File;
use std::io::{BufWriter, Write as _};
use std::path::{Path, PathBuf};

pub use clock::{format_rfc3339_ns, parse_rfc3339_ns, run_start, wall_ns, RunStart};
use columns::{code_name, description_of, is_integer, mode_table, unit_of};
use parts::Parts;

/// The JSON Schema of `foxglove.Log`, as Foxglove publishes it.
pub const FOXGLOVE_LOG_SCHEMA: &str = include_str!("foxglove_log.json");

/// `foxglove.Log` levels the export uses.
const INFO: u8 = 2;
const WARNING: u8 = 3;
const ERROR: u8 = 4;

/// What an export refused, in kind; `Display` gives the one line that names the file.
#[derive(Debug)]
pub enum ExportError {
    /// The run folder cannot be read.
    NoFolder {
        dir: PathBuf,
        source: std::io::Error,
    },
    /// The folder holds no `trace-<plant>.csv`.
    NoTraces { dir: PathBuf },
    /// The trace reader's error (an empty file, an unreadable header).
    Trace(crate::error::ReportError),
    /// A trace given without any of its files.
    NoParts,
    /// A file could not be read.
    Read {
        file: PathBuf,
        source: std::io::Error,
    },
    /// A row (not the last of its part) with the wrong number of fields.
    FieldCount {
        file: PathBuf,
        line: u64,
        got: usize,
        expected: usize,
    },
    /// A field that is not a number of its column's kind.
    Field {
        file: PathBuf,
        line: u64,
        column: String,
        text: String,
        integer: bool,
    },
    /// A part whose header is not the first part's.
    HeaderDiffers { file: PathBuf, first: PathBuf },
    /// A `trace-*.csv` that is neither a cycle trace nor the sonar's.
    NotATrace { file: PathBuf },
    /// Neither `run.json` nor `summary.json` gives the run's start, and none was assumed.
    NoStart { dir: PathBuf, missing: String },
    /// `run.json` or `summary.json` is not JSON.
    RunFile { file: PathBuf, reason: String },
    /// `--assume-start-utc` is not an RFC 3339 time.
    StartUtc { text: String, reason: &'static str },
    /// A row's stamp maps outside the u64 ns of UTC (1970..2554) with the run's start pair.
    TimeRange { file: PathBuf, line: u64 },
    /// The MCAP file cannot be created or moved into place.
    Create {
        file: PathBuf,
        source: std::io::Error,
    },
    /// The MCAP writer failed.
    Mcap {
        file: PathBuf,
        source: ::mcap::McapError,
    },
}

impl fmt::Display for ExportError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ExportError::NoFolder { dir, source } => {
                write!(f, "{}: not a readable folder: {source}", dir.display())
            }
            ExportError::NoTraces { dir } => write!(
                f,
                "{}: no trace-<plant>.csv in the folder (is this a run folder?)",
                dir.display()
            ),
            ExportError::Trace(e) => e.fmt(f),
            ExportError::NoParts => f.write_str("a trace without files"),
            ExportError::Read { file, source } => write!(f, "{}: {source}", file.display()),
            ExportError::FieldCount {
                file,
                line,
                got,
                expected,
            } => write!(
                f,
                "{}: line {line}: {got} fields, the header has {expected}",
                file.display()
            ),
            ExportError::Field {
                file,
                line,
                column,
                text,
                integer,
            } => write!(
                f,
                "{}: line {line}: column {column}: '{text}' is not {}",
                file.display(),
                if *integer { "an integer" } else { "a number" }
            ),
            ExportError::HeaderDiffers { file, first } => write!(
                f,
                "{}: header differs from {}'s (the parts of one trace have the same columns)",
                file.display(),
                first.display()
            ),
            ExportError::NotATrace { file } => write!(
                f,
                "{}: neither a cycle trace (wake_ns, deadline_ns) nor a sonar trace (published_ns)",
                file.display()
            ),
            ExportError::NoStart { dir, missing } => write!(
                f,
                "{}: no start of the run (start_unix_ns and start_monotonic_ns): {missing}; \
                 give --assume-start-utc <RFC 3339> to assume the first row's time",
                dir.display()
            ),
            ExportError::RunFile { file, reason } => {
                write!(f, "{}: not valid JSON: {reason}", file.display())
            }
            ExportError::StartUtc { text, reason } => {
                write!(f, "--assume-start-utc '{text}': {reason}")
            }
            ExportError::TimeRange { file, line } => write!(
                f,
                "{}: line {line}: the stamp maps outside 1970..2554 UTC with the run's start",
                file.display()
            ),
            ExportError::Create { file, source } => {
                write!(f, "{}: cannot create: {source}", file.display())
            }
            ExportError::Mcap { file, source } => {
                write!(f, "{}: writing the MCAP file: {source}", file.display())
            }
        }
    }
}

impl std::error::Error for ExportError {
    fn source(&self) -> Option<&(dyn std::error::Error + 'static)> {
        match self {
            ExportError::NoFolder { source, .. }
            | ExportError::Read { source, .. }
            | ExportError::Create { source, .. } => Some(source),
            ExportError::Mcap { source, .. } => Some(source),
            ExportError::Trace(e) => Some(e),
            _ => None,
        }
    }
}

/// What [`export`] wrote.
#[derive(Debug, Clone, PartialEq)]
pub struct Exported {
    pub file: PathBuf,
    /// Each channel's topic and message count, in channel order.
    pub channels: Vec<(String, u64)>,
    /// UTC of the first and last message, ns (None: no message).
    pub span_ns: Option<(u64, u64)>,
    /// Parts whose cut-short last line was skipped.
    pub truncated: Vec<PathBuf>,
}

impl Exported {
    /// Seconds from the first message to the last.
    pub fn seconds(&self) -> f64 {
        self.span_ns.map_or(0.0, |(a, b)| (b - a) as f64 * 1e-9)
    }
}

impl fmt::Display for Exported {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        let counts: Vec<String> = self
            .channels
            .iter()
            .map(|(t, n)| format!("{t} {n}"))
            .collect();
        write!(
            f,
            "{}: {} channels ({}), {:.3} s of data",
            self.file.display(),
            self.channels.len(),
            counts.join(", "),
            self.seconds()
        )?;
        for t in &self.truncated {
            write!(f, "; skipped the cut-short last line of {}", t.display())?;
        }
        Ok(())
    }
}

/// What a trace file holds.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Kind {
    /// The per-cycle rows of a plant's task.
    Cycle,
    /// The sonar's detections, one row per echo.
    Sonar,
}

/// The trace files of a run folder by name: `trace-<name>.csv`, then `trace-<name>.<n>.csv` by n.
fn trace_files(dir: &Path) -> Result<BTreeMap<String, Vec<PathBuf>>, ExportError> {
    let entries = std::fs::read_dir(dir).map_err(|e| ExportError::NoFolder {
        dir: dir.to_path_buf(),
        source: e,
    })?;
    let mut found: BTreeMap<String, Vec<(u32, PathBuf)>> = BTreeMap::new();
    for entry in entries {
        let entry = entry.map_err(|e| ExportError::Read {
            file: dir.to_path_buf(),
            source: e,
        })?;
        let name = entry.file_name();
        if let Some((plant, part)) = name.to_str().and_then(crate::trace::trace_part) {
            found
                .entry(plant.to_string())
                .or_default()
                .push((part, entry.path()));
        }
    }
    Ok(found
        .into_iter()
        .map(|(plant, mut parts)| {
            parts.sort();
            (plant, parts.into_iter().map(|(_, p)| p).collect())
        })
        .collect())
}

/// One trace being exported: its reader, its channels and the state its events follow.
struct Source {
    plant: String,
    kind: Kind,
    parts: Parts,
    /// The stamp column and the one used when it reads 0.
    time: (usize, usize),
    /// Each column's `"name":` and whether it holds integers.
    keys: Vec<(String, bool)>,
    /// `,"<column>_name":` of each code column.
    code_keys: HashMap<usize, String>,
    state: Option<usize>,
    stop_cause: Option<usize>,
    fault: Option<usize>,
    arm_epoch: Option<usize>,
    cycle: Option<usize>,
    channel: u16,
    events: Option<u16>,
    messages: u64,
    event_messages: u64,
    prev_state: u64,
    faults_seen: u128,
    /// The current row's stamp (None: the trace is read to its end).
    t: Option<u64>,
    json: String,
}

fn json_key(name: &str) -> String {
    format!("{}:", serde_json::Value::from(name))
}

impl Source {
    fn open(plant: &str, files: Vec<PathBuf>) -> Result<Self, ExportError> {
        let parts = Parts::open(files)?;
        let c = parts.columns();
        let kind_time = match (
            c.get("wake_ns"),
            c.get("deadline_ns"),
            c.get("published_ns"),
        ) {
            (Some(w), Some(d), _) => (Kind::Cycle, (w, d)),
            (_, _, Some(p)) => (Kind::Sonar, (p, c.get("frame_stamp_ns").unwrap_or(p))),
            _ => {
                return Err(ExportError::NotATrace {
                    file: parts.files()[0].clone(),
                })
            }
        };
        let sonar = kind_time.0 == Kind::Sonar;
        let keys = c
            .names()
            .iter()
            .map(|n| (json_key(n), is_integer(n, sonar)))
            .collect();
        let code_keys = c
            .names()
            .iter()
            .enumerate()
            .filter(|(_, n)| !sonar && code_name(plant, n, 0).is_some())
            .map(|(i, n)| (i, format!(",{}", json_key(&format!("{n}_name")))))
            .collect();
        let mut s = Self {
            plant: plant.to_string(),
            kind: kind_time.0,
            time: kind_time.1,
            keys,
            code_keys,
            state: c.get("state"),
            stop_cause: c.get("stop_cause"),
            fault: c.get("fault"),
            arm_epoch: c.get("arm_epoch"),
            cycle: c.get("cycle"),
            parts,
            channel: 0,
            events: None,
            messages: 0,
            event_messages: 0,
            prev_state: 0,
            faults_seen: 0,
            t: None,
            json: String::new(),
        };
        s.advance()?;
        Ok(s)
    }

    fn topic(&self) -> String {
        match self.kind {
            Kind::Cycle => format!("/{}/cycle", self.plant),
            Kind::Sonar => format!("/{}/detections", self.plant),
        }
    }

    fn field_err(&self, i: usize, integer: bool) -> ExportError {
        let (file, line) = self.parts.position();
        ExportError::Field {
            file: file.to_path_buf(),
            line,
            column: self.parts.columns().names()[i].clone(),
            text: self.parts.field(i).to_string(),
            integer,
        }
    }

    /// An integer field of the current row (an empty field reads 0).
    fn uint(&self, i: usize) -> Result<u64, ExportError> {
        let text = self.parts.field(i);
        if text.is_empty() {
            return Ok(0);
        }
        text.parse().map_err(|_| self.field_err(i, true))
    }

    /// Moves to the next row and reads its stamp.
    fn advance(&mut self) -> Result<(), ExportError> {
        self.t = None;
        if self.parts.next_row()? {
            let t = self.uint(self.time.0)?;
            self.t = Some(if t == 0 { self.uint(self.time.1)? } else { t });
        }
        Ok(())
    }

    /// The current row as a JSON object, into `self.json`.
    fn row_json(&mut self) -> Result<(), ExportError> {
        let mut json = std::mem::take(&mut self.json);
        json.clear();
        json.push('{');
        for (i, (key, integer)) in self.keys.iter().enumerate() {
            if i > 0 {
                json.push(',');
            }
            json.push_str(key);
            let text = self.parts.field(i);
            if text.is_empty() {
                json.push_str("null");
            } else if *integer {
                let v: i128 = text.parse().map_err(|_| self.field_err(i, true))?;
                let _ = write!(json, "{v}");
                if let Some(k) = self.code_keys.get(&i) {
                    let name = u64::try_from(v)
                        .ok()
                        .and_then(|v| code_name(&self.plant, &self.parts.columns().names()[i], v))
                        .unwrap_or_else(|| format!("{v}").into());
                    // The names are the code tables' (plain ASCII) or "<column> <code>".
                    json.push_str(k);
                    json.push('"');
                    json.push_str(&name);
                    json.push('"');
                }
            } else {
                let v: f64 = text.parse().map_err(|_| self.field_err(i, false))?;
                push_number(&mut json, v);
            }
        }
        json.push('}');
        self.json = json;
        Ok(())
    }

    /// The `foxglove.Log` lines of the current row: a change of state (with its cause when the
    /// plant stopped) and a fault not seen before, as the daemon logs them.
    fn events(&mut self) -> Result<Vec<(u8, String)>, ExportError> {
        let mut out = Vec::new();
        let code = |s: &Self, col: Option<usize>| col.map_or(Ok(0), |i| s.uint(i));
        let Some(state_col) = self.state else {
            return Ok(out);
        };
        let state = self.uint(state_col)?;
        let fault = code(self, self.fault)?;
        if state != self.prev_state {
            let name = |v: u64| code_name(&self.plant, "state", v).unwrap_or_default();
            let mut line = format!("{} -> {}", name(self.prev_state), name(state));
            let cause = code(self, self.stop_cause)?;
            let mut level = INFO;
            if cause != 0 {
                let _ = match cause {
                    1 => write!(line, ": fault: {}", self.code("fault", fault)),
                    _ => write!(line, ": {}", self.code("stop_cause", cause)),
                };
                // A requested stop is news, not a warning (as the daemon logs it).
                if cause != 5 {
                    level = WARNING;
                }
            } else if state == 2 && self.prev_state == 3 {
                let _ = write!(
                    line,
                    ": re-armed (arming epoch {})",
                    code(self, self.arm_epoch)?
                );
            }
            out.push((level, line));
            self.prev_state = state;
        }
        if fault != 0 && fault < 128 && self.faults_seen & (1 << fault) == 0 {
            self.faults_seen |= 1 << fault;
            let cycle = code(self, self.cycle)?;
            out.push((
                ERROR,
                format!("fault: {} (cycle {cycle})", self.code("fault", fault)),
            ));
        }
        Ok(out)
    }

    fn code(&self, column: &str, v: u64) -> String {
        code_name(&self.plant, column, v)
            .map(Cow::into_owned)
            .unwrap_or_default()
    }

    /// The JSON Schema of this trace's messages: each column with its unit and meaning.
    fn schema(&self) -> serde_json::Value {
        let mut props = serde_json::Map::new();
        for (i, name) in self.parts.columns().names().iter().enumerate() {
            let unit = unit_of(name);
            let integer = self.keys[i].1;
            let codes = self
                .code_keys
                .contains_key(&i)
                .then(|| codes_text(&self.plant, name))
                .flatten();
            let mut d = description_of(name).unwrap_or(name).to_string();
            if let Some(codes) = &codes {
                let _ = write!(d, ": {codes}");
            }
            if !integer {
                d.push_str(" (null when not finite)");
            }
            if let Some(u) = unit {
                let _ = write!(d, " [{u}]");
            }
            let mut p = serde_json::json!({
                "type": if integer { "integer" } else { "number" },
                "description": d,
            });
            if let Some(u) = unit {
                p["unit"] = u.into();
            }
            props.insert(name.clone(), p);
            if self.code_keys.contains_key(&i) {
                props.insert(
                    format!("{name}_name"),
                    serde_json::json!({"type": "string", "description": format!("Name of the {name} code")}),
                );
            }
        }
        let (title, what) = match self.kind {
            Kind::Cycle => ("Cycle", "One cycle of the task"),
            Kind::Sonar => ("Detection", "One detection of a ping"),
        };
        serde_json::json!({
            "title": format!("rtcd.{}.{title}", self.plant),
            "description": format!("{what} (a row of trace-{}.csv)", self.plant),
            "type": "object",
            "properties": props,
        })
    }
}

/// "0 Init, 1 Ready, ..." of a code column, for its description.
fn codes_text(plant: &str, column: &str) -> Option<String> {
    let table: Vec<(u8, &str)> = match column {
        "state" => crate::trace::STATE_NAMES
            .iter()
            .enumerate()
            .map(|(i, n)| (i as u8, *n))
            .collect(),
        "fault" => columns::FAULTS.to_vec(),
        "stop_cause" => columns::STOP_CAUSES.to_vec(),
        "mode" => mode_table(plant)?.to_vec(),
        _ => return None,
    };
    Some(
        table
            .iter()
            .map(|(c, n)| format!("{c} {n}"))
            .collect::<Vec<_>>()
            .join(", "),
    )
}

/// A finite float as a JSON number (plain notation for everyday magnitudes, else exponent), or
/// null.
fn push_number(json: &mut String, v: f64) {
    if !v.is_finite() {
        json.push_str("null");
    } else if v == 0.0 || (1e-4..1e15).contains(&v.abs()) {
        let _ = write!(json, "{v}");
    } else {
        let _ = write!(json, "{v:e}");
    }
}

/// Writes the MCAP of the run folder `run_dir` to `out` (default: `run_dir/run.mcap`); the start
/// pair comes from `run.json` or `summary.json` unless `assume_start_utc` (RFC 3339) gives the
/// UTC of the traces' first row. The file appears only when complete.
pub fn export(
    run_dir: &Path,
    out: Option<&Path>,
    assume_start_utc: Option<&str>,
) -> Result<Exported, ExportError> {
    let files = trace_files(run_dir)?;
    if files.is_empty() {
        return Err(ExportError::NoTraces {
            dir: run_dir.to_path_buf(),
        });
    }
    let start = run_start(run_dir, assume_start_utc)?;
    let mut sources = files
        .into_iter()
        .map(|(plant, parts)| Source::open(&plant, parts))
        .collect::<Result<Vec<_>, _>>()?;
    let out = out.map_or_else(|| run_dir.join("run.mcap"), Path::to_path_buf);
    let mut partial = out.clone().into_os_string();
    partial.push(".partial");
    let partial = PathBuf::from(partial);
    let file = File::create(&partial).map_err(|e| ExportError::Create {
        file: partial.clone(),
        source: e,
    })?;
    let result = write_mcap(BufWriter::new(file), &mut sources, &start, &out, &partial);
    match result {
        Ok(mut done) => {
            std::fs::rename(&partial, &out).map_err(|e| ExportError::Create {
                file: out.clone(),
                source: e,
            })?;
            done.truncated = sources
                .iter_mut()
                .flat_map(|s| std::mem::take(&mut s.parts.truncated))
                .collect();
            Ok(done)
        }
        Err(e) => {
            let _ = std::fs::remove_file(&partial);
            Err(e)
        }
    }
}

fn write_mcap(
    w: BufWriter<File>,
    sources: &mut [Source],
    start: &RunStart,
    out: &Path,
    partial: &Path,
) -> Result<Exported, ExportError> {
    let mcap_err = |e| ExportError::Mcap {
        file: partial.to_path_buf(),
        source: e,
    };
    let options = ::mcap::WriteOptions::new().library(format!(
        "rtcd-lab export {} (mcap crate)",
        env!("CARGO_PKG_VERSION")
    ));
    let mut mcap = options.create(w).map_err(mcap_err)?;
    // An assumed start puts the first row of all traces at the given UTC.
    let start_mono = start
        .monotonic_ns
        .unwrap_or_else(|| sources.iter().filter_map(|s| s.t).min().unwrap_or(0));
    let mut meta = BTreeMap::new();
    if let Some(instance) = &start.instance {
        meta.insert("instance".to_string(), instance.clone());
    }
    meta.insert("start_utc".into(), format_rfc3339_ns(start.unix_ns));
    meta.insert("start_unix_ns".into(), start.unix_ns.to_string());
    meta.insert("start_monotonic_ns".into(), start_mono.to_string());
    meta.insert("start_from".into(), start.source.clone());
    meta.insert(
        "clock".into(),
        "log_time and publish_time are UTC ns since the Unix epoch: start_unix_ns + (the row's \
         wake_ns, or deadline_ns when wake_ns is 0; published_ns for the sonar) - \
         start_monotonic_ns; the trace's stamps are CLOCK_MONOTONIC"
            .into(),
    );
    mcap.write_metadata(&::mcap::records::Metadata {
        name: "rtcd.run".into(),
        metadata: meta,
    })
    .map_err(mcap_err)?;
    let log_schema = mcap
        .add_schema("foxglove.Log", "jsonschema", FOXGLOVE_LOG_SCHEMA.as_bytes())
        .map_err(mcap_err)?;
    for s in sources.iter_mut() {
        let schema = s.schema();
        let name = schema["title"].as_str().unwrap_or_default().to_string();
        let id = mcap
            .add_schema(&name, "jsonschema", schema.to_string().as_bytes())
            .map_err(mcap_err)?;
        let files: Vec<String> = s
            .parts
            .files()
            .iter()
            .filter_map(|p| p.file_name().map(|n| n.to_string_lossy().into_owned()))
            .collect();
        let meta = BTreeMap::from([
            ("plant".to_string(), s.plant.clone()),
            ("files".to_string(), files.join(",")),
        ]);
        s.channel = mcap
            .add_channel(id, &s.topic(), "json", &meta)
            .map_err(mcap_err)?;
        if s.kind == Kind::Cycle {
            let id = mcap
                .add_channel(
                    log_schema,
                    &format!("/{}/events", s.plant),
                    "json",
                    &BTreeMap::from([("plant".to_string(), s.plant.clone())]),
                )
                .map_err(mcap_err)?;
            s.events = Some(id);
        }
    }
    let mut span: Option<(u64, u64)> = None;
    // All traces in one pass, the row with the earliest stamp first.
    while let Some(s) = sources
        .iter_mut()
        .filter(|s| s.t.is_some())
        .min_by_key(|s| s.t)
    {
        let (file, line) = s.parts.position();
        let t = wall_ns(start.unix_ns, start_mono, s.t.unwrap_or(0)).ok_or_else(|| {
            ExportError::TimeRange {
                file: file.to_path_buf(),
                line,
            }
        })?;
        let log_line = u32::try_from(line).unwrap_or(u32::MAX);
        span = Some(span.map_or((t, t), |(a, b)| (a.min(t), b.max(t))));
        s.row_json()?;
        let header = ::mcap::records::MessageHeader {
            channel_id: s.channel,
            sequence: s.messages as u32,
            log_time: t,
            publish_time: t,
        };
        mcap.write_to_known_channel(&header, s.json.as_bytes())
            .map_err(mcap_err)?;
        s.messages += 1;
        if let Some(events) = s.events {
            let lines = s.events()?;
            let file_name = match lines.is_empty() {
                true => String::new(),
                false => s
                    .parts
                    .position()
                    .0
                    .file_name()
                    .map_or_else(String::new, |n| n.to_string_lossy().into_owned()),
            };
            for (level, message) in lines {
                let m = serde_json::json!({
                    "timestamp": {"sec": t / 1_000_000_000, "nsec": t % 1_000_000_000},
                    "level": level,
                    "message": message,
                    "name": s.plant,
                    "file": file_name,
                    "line": log_line,
                });
                let header = ::mcap::records::MessageHeader {
                    channel_id: events,
                    sequence: s.event_messages as u32,
                    log_time: t,
                    publish_time: t,
                };
                mcap.write_to_known_channel(&header, m.to_string().as_bytes())
                    .map_err(mcap_err)?;
                s.event_messages += 1;
            }
        }
        s.advance()?;
    }
    mcap.finish().map_err(mcap_err)?;
    let mut w = mcap.into_inner();
    w.flush().map_err(|e| ExportError::Create {
        file: partial.to_path_buf(),
        source: e,
    })?;
    let mut counts = Vec::new();
    for s in sources.iter() {
        counts.push((s.topic(), s.messages));
        if s.kind == Kind::Cycle {
            counts.push((format!("/{}/events", s.plant), s.event_messages));
        }
    }
    Ok(Exported {
        file: out.to_path_buf(),
        channels: counts,
        span_ns: span,
        truncated: Vec::new(),
    })
}

#[cfg(test)]
mod tests;
