//! The section of one servo plant's trace (`trace-<plant>.csv`, one row a cycle): its facts
//! (commands of the law and safe commands counted apart, SafeStops by cause, faults), its time
//! charts on one time axis (tracking errors, setpoint beside actual, every command channel,
//! sensor age, overruns; the SafeStops shaded on each), the lifecycle state band under them, and
//! the latency histograms. Every time series is an envelope and the state a bounded list of
//! runs, so the section costs the same memory for an hour as for a minute.

use std::collections::BTreeMap;
use std::path::Path;

use crate::charts::{self, Panel, Series, Shade, PLOT_WIDTH};
use crate::trace::{
    for_each_row, header, spans_of, Columns, Envelope, EnvelopePoints, LogHistogram, StateRuns,
    ACTIVE, SAFE_STOP, STATE_NAMES,
};
use crate::{Figure, ReportError, Section};

/// The column after which the plant's own signals start (see the daemon's trace writer).
const LAST_FIXED_COLUMN: &str = "stop_cause";

/// A plant signal as shown: SI names become display units (m -> mm, rad -> mrad).
fn display(name: &str) -> (String, f64) {
    if let Some(base) = name.strip_suffix("_m") {
        (format!("{base} (mm)"), 1e3)
    } else if let Some(base) = name.strip_suffix("_rad") {
        (format!("{base} (mrad)"), 1e3)
    } else {
        (name.to_string(), 1.0)
    }
}

/// SafeStop onsets labelled on the state band at most; the others are counted in its caption.
pub const LABELLED_ONSETS: usize = 12;

/// The daemon's SafeStop causes by their code in the trace's `stop_cause` column.
const STOP_CAUSES: [&str; 6] = [
    "none",
    "fault",
    "stale sensors",
    "actuator missing",
    "actuator latched (commands were late)",
    "stop requested",
];

fn cause_name(code: u8) -> String {
    STOP_CAUSES
        .get(code as usize)
        .filter(|_| code != 0)
        .map_or_else(|| format!("cause code {code}"), |n| n.to_string())
}

/// `cyclictest`: the machine's own wake-up histogram from the same run, drawn beside the daemon's.
/// `summary`: this plant's entry in summary.json's `plants`, whose counts are shown beside the
/// ones read from the trace.
pub fn section(
    plant: &str,
    file: &Path,
    out: &Path,
    cyclictest: Option<&LogHistogram>,
    summary: Option<&serde_json::Value>,
) -> Result<Section, ReportError> {
    let mut acc = Acc::new(&header(file)?, file)?;
    let (_, counts) = for_each_row(file, |r| acc.add(r))?;
    acc.finish(
        plant,
        out,
        counts.rows,
        counts.truncated_last_line,
        cyclictest,
        summary,
    )
}

/// Where a drawn value comes from: one column, or the sum of two.
#[derive(Clone, Copy)]
enum Source {
    Column(usize),
    Sum(usize, usize),
}

impl Source {
    fn value(self, r: &[f64]) -> f64 {
        match self {
            Source::Column(i) => r[i],
            Source::Sum(a, b) => r[a] + r[b],
        }
    }
}

/// One line of a time chart being collected: where its values are, its label, its scale to
/// display units, and its envelope.
struct Line {
    src: Source,
    label: String,
    scale: f64,
    env: Envelope,
}

impl Line {
    fn new(src: Source, label: impl Into<String>, scale: f64) -> Self {
        Self {
            src,
            label: label.into(),
            scale,
            env: Envelope::default(),
        }
    }
}

/// A time chart being collected: its y axis and lines (empty when the trace lacks its columns).
#[derive(Default)]
struct Chart {
    y_desc: String,
    what: String,
    lines: Vec<Line>,
}

/// The setpoint beside what follows it: the SRMS tip's path (desired and actual distance from
/// the manoeuvre's start), or the conveyor's workpiece (table_x_m + e_meas_m) and table.
fn setpoint_chart(cols: &Columns) -> Chart {
    if let (Some(d), Some(a)) = (cols.get("path_d_m"), cols.get("path_m")) {
        return Chart {
            y_desc: "distance from the start (mm)".into(),
            what: "the desired tip's distance from the manoeuvre's start (setpoint) and the actual tip's".into(),
            lines: vec![
                Line::new(Source::Column(d), "path_d_m: desired tip (setpoint)", 1e3),
                Line::new(Source::Column(a), "path_m: actual tip", 1e3),
            ],
        };
    }
    if let (Some(x), Some(e)) = (cols.get("table_x_m"), cols.get("e_meas_m")) {
        return Chart {
            y_desc: "position (mm)".into(),
            what: "the workpiece's position (table_x_m + e_meas_m, the setpoint) and the table's"
                .into(),
            lines: vec![
                Line::new(
                    Source::Sum(x, e),
                    "workpiece = table_x_m + e_meas_m (setpoint)",
                    1e3,
                ),
                Line::new(Source::Column(x), "table_x_m: table", 1e3),
            ],
        };
    }
    Chart::default()
}

/// Every command channel: the SRMS joints' torques tau_cmd_<k>_nm (k = 1, 2, ...), or the
/// conveyor's voltage u_cmd_v beside the applied u_applied_v.
fn command_chart(cols: &Columns) -> Chart {
    let mut joints: Vec<(u32, usize)> = cols
        .names()
        .iter()
        .enumerate()
        .filter_map(|(i, n)| {
            let k = n.strip_prefix("tau_cmd_")?.strip_suffix("_nm")?;
            Some((k.parse().ok()?, i))
        })
        .collect();
    joints.sort();
    if !joints.is_empty() {
        return Chart {
            y_desc: "commanded torque (N m)".into(),
            what: "each joint's commanded torque (tau_cmd_k_nm)".into(),
            lines: joints
                .iter()
                .map(|&(k, i)| Line::new(Source::Column(i), format!("joint {k}"), 1.0))
                .collect(),
        };
    }
    if let Some(u) = cols.get("u_cmd_v") {
        let mut lines = vec![Line::new(Source::Column(u), "u_cmd_v: commanded", 1.0)];
        if let Some(a) = cols.get("u_applied_v") {
            lines.push(Line::new(Source::Column(a), "u_applied_v: applied", 1.0));
        }
        return Chart {
            y_desc: "voltage (V)".into(),
            what: "the commanded voltage (u_cmd_v) and the applied one (u_applied_v)".into(),
            lines,
        };
    }
    Chart::default()
}

struct Acc {
    c: Idx,
    t0_ns: Option<f64>,
    errors: Vec<(usize, String, f64, Envelope)>,
    saturated: Option<usize>,
    sat_intervals: Vec<(f64, f64)>,
    sat_since: Option<f64>,
    setpoint: Chart,
    commands: Chart,
    age_ms: Envelope,
    states: StateRuns,
    last_state: Option<u8>,
    /// SafeStop onsets (t, stop_cause, fault) of the first [`LABELLED_ONSETS`], and all counted.
    onsets: Vec<(f64, u8, u8)>,
    safe_stops: u64,
    causes: BTreeMap<u8, u64>,
    fault_cycles: BTreeMap<u8, u64>,
    law_commands: u64,
    safe_commands: u64,
    other_commands: u64,
    wake: LogHistogram,
    compute: LogHistogram,
    sensor_age: LogHistogram,
    to_actuator: LogHistogram,
    closed_loop: LogHistogram,
    last_report_stamp: f64,
    overruns: Vec<(f64, f64, f64)>,
    bin: (f64, f64),
    cycles_overrun: u64,
    skipped_total: f64,
    last_t: f64,
}

struct Idx {
    deadline: usize,
    wake: usize,
    end: usize,
    skipped: usize,
    state: usize,
    fault: usize,
    fresh: usize,
    sensor_stamp: usize,
    cmd_seq: usize,
    report_stamp: usize,
    report_cmd_stamp: usize,
    report_sensor_stamp: usize,
    stop_cause: usize,
}

impl Acc {
    fn new(cols: &Columns, file: &Path) -> Result<Self, ReportError> {
        let c = Idx {
            deadline: cols.need("deadline_ns", file)?,
            wake: cols.need("wake_ns", file)?,
            end: cols.need("end_ns", file)?,
            skipped: cols.need("skipped", file)?,
            state: cols.need("state", file)?,
            fault: cols.need("fault", file)?,
            fresh: cols.need("sensor_fresh", file)?,
            sensor_stamp: cols.need("sensor_stamp_ns", file)?,
            cmd_seq: cols.need("cmd_seq", file)?,
            report_stamp: cols.need("report_stamp_ns", file)?,
            report_cmd_stamp: cols.need("report_cmd_stamp_ns", file)?,
            report_sensor_stamp: cols.need("report_sensor_stamp_ns", file)?,
            stop_cause: cols.need(LAST_FIXED_COLUMN, file)?,
        };
        let first_signal = c.stop_cause + 1;
        let signals: Vec<(usize, &String)> = cols.names()[first_signal..]
            .iter()
            .enumerate()
            .map(|(i, n)| (first_signal + i, n))
            .collect();
        // Tracking errors: the plant's signals named e_*; a plant without any shows its first.
        let mut errors: Vec<_> = signals
            .iter()
            .filter(|(_, n)| n.starts_with("e_"))
            .map(|&(i, n)| {
                let (label, scale) = display(n);
                (i, label, scale, Envelope::default())
            })
            .collect();
        if errors.is_empty() {
            if let Some(&(i, n)) = signals.first() {
                let (label, scale) = display(n);
                errors.push((i, label, scale, Envelope::default()));
            }
        }
        Ok(Self {
            c,
            t0_ns: None,
            errors,
            saturated: cols.get("saturated"),
            sat_intervals: Vec::new(),
            sat_since: None,
            setpoint: setpoint_chart(cols),
            commands: command_chart(cols),
            age_ms: Envelope::default(),
            states: StateRuns::default(),
            last_state: None,
            onsets: Vec::new(),
            safe_stops: 0,
            causes: BTreeMap::new(),
            fault_cycles: BTreeMap::new(),
            law_commands: 0,
            safe_commands: 0,
            other_commands: 0,
            wake: LogHistogram::default(),
            compute: LogHistogram::default(),
            sensor_age: LogHistogram::default(),
            to_actuator: LogHistogram::default(),
            closed_loop: LogHistogram::default(),
            last_report_stamp: 0.0,
            overruns: Vec::new(),
            bin: (0.0, 0.0),
            cycles_overrun: 0,
            skipped_total: 0.0,
            last_t: 0.0,
        })
    }

    fn add(&mut self, r: &[f64]) {
        let c = &self.c;
        let deadline = r[c.deadline];
        let wake = r[c.wake];
        // The time axis: seconds since the trace's first wake-up.
        if self.t0_ns.is_none() && wake.is_finite() {
            self.t0_ns = Some(wake);
        }
        let t = self.t0_ns.map_or(f64::NAN, |t0| (wake - t0) / 1e9);
        if t.is_finite() {
            self.last_t = self.last_t.max(t);
        }
        self.wake.record_us((wake - deadline) / 1e3);
        self.compute.record_us((r[c.end] - wake) / 1e3);
        let stamp = r[c.sensor_stamp];
        if stamp > 0.0 {
            // Age at use, every cycle: it grows while the sensor is silent. A log axis has no
            // room for zero, so an age below 1 us is drawn as 1 us.
            self.age_ms.push(t, ((wake - stamp) / 1e6).max(1e-3));
            if r[c.fresh] > 0.5 {
                self.sensor_age.record_us((wake - stamp) / 1e3);
            }
        }
        let rs = r[c.report_stamp];
        if rs > 0.0 && rs != self.last_report_stamp {
            self.last_report_stamp = rs;
            if r[c.report_cmd_stamp] > 0.0 {
                self.to_actuator
                    .record_us((rs - r[c.report_cmd_stamp]) / 1e3);
            }
            if r[c.report_sensor_stamp] > 0.0 {
                self.closed_loop
                    .record_us((rs - r[c.report_sensor_stamp]) / 1e3);
            }
        }

        // Lifecycle: the state's runs, SafeStop onsets and their causes, faults, commands.
        let state = code(r[c.state]);
        let cause = code(r[c.stop_cause]);
        let fault = code(r[c.fault]);
        if let Some(state) = state {
            self.states.push(t, state);
            if state == SAFE_STOP && self.last_state != Some(SAFE_STOP) {
                self.safe_stops += 1;
                if self.onsets.len() < LABELLED_ONSETS {
                    self.onsets
                        .push((t, cause.unwrap_or(0), fault.unwrap_or(0)));
                }
            }
            self.last_state = Some(state);
        }
        if let Some(cause) = cause.filter(|&k| k != 0) {
            *self.causes.entry(cause).or_default() += 1;
        }
        if let Some(fault) = fault.filter(|&k| k != 0) {
            *self.fault_cycles.entry(fault).or_default() += 1;
        }
        if r[c.cmd_seq] > 0.0 {
            match state {
                Some(ACTIVE) => self.law_commands += 1,
                Some(SAFE_STOP) => self.safe_commands += 1,
                _ => self.other_commands += 1,
            }
        }

        for (i, _, scale, env) in self.errors.iter_mut() {
            env.push(t, r[*i] * *scale);
        }
        for line in self
            .setpoint
            .lines
            .iter_mut()
            .chain(self.commands.lines.iter_mut())
        {
            line.env.push(t, line.src.value(r) * line.scale);
        }
        if let Some(si) = self.saturated {
            let sat = r[si] > 0.5;
            match (sat, self.sat_since) {
                (true, None) => self.sat_since = Some(t),
                (false, Some(s)) => {
                    self.sat_intervals.push((s, t));
                    self.sat_since = None;
                }
                _ => {}
            }
        }
        // Skipped periods per second.
        let skipped = r[c.skipped];
        if skipped > 0.0 {
            self.cycles_overrun += 1;
            self.skipped_total += skipped;
        }
        let second = t.floor();
        if second > self.bin.0 {
            self.overruns.push((self.bin.0, self.bin.1, self.bin.1));
            self.bin = (second, 0.0);
        }
        self.bin.1 += skipped.max(0.0);
    }

    fn finish(
        mut self,
        plant: &str,
        out: &Path,
        rows: u64,
        truncated: bool,
        cyclictest: Option<&LogHistogram>,
        summary: Option<&serde_json::Value>,
    ) -> Result<Section, ReportError> {
        if let Some(s) = self.sat_since.take() {
            self.sat_intervals.push((s, self.last_t));
        }
        self.overruns.push((self.bin.0, self.bin.1, self.bin.1));
        let t_range = (0.0, self.last_t.max(1e-3));
        // The state's runs as drawn: merged below one pixel of the time axis, and the SafeStop
        // intervals shaded on every time chart from the same list.
        let runs = self.states.merged(t_range.1 / PLOT_WIDTH as f64);
        let safe_spans = spans_of(&runs, SAFE_STOP);
        let safe_shade = Shade {
            label: "SafeStop (braked: safe commands)".into(),
            colour: charts::SAFE_STOP_SHADE,
            spans: &safe_spans,
        };
        let shaded = if safe_spans.is_empty() {
            ""
        } else {
            ", the SafeStops shaded red"
        };

        let mut figures = Vec::new();
        let mut facts = vec![
            format!("{rows} cycles over {:.1} s", self.last_t),
            format!(
                "{} cycles overran, {} periods skipped",
                self.cycles_overrun, self.skipped_total
            ),
        ];
        facts.extend(self.lifecycle_facts(summary));
        if truncated {
            facts.push(
                "the last line of the trace was cut short (the run was killed?) and is left out"
                    .into(),
            );
        }
        let mut add = |file: String, caption: String| figures.push(Figure { file, caption });

        // Tracking errors.
        let envs: Vec<(String, EnvelopePoints)> = self
            .errors
            .into_iter()
            .map(|(_, label, _, env)| (label, env.finish()))
            .collect();
        if !envs.is_empty() {
            let file = format!("{plant}_tracking.png");
            let panels: Vec<Panel<'_>> = envs
                .iter()
                .map(|(label, pts)| Panel::single(label, label, pts, false))
                .collect();
            let sat = &self.sat_intervals;
            let sat_s: f64 = sat.iter().map(|(a, b)| b - a).sum();
            let shades = [
                Shade {
                    label: "sensor saturated".into(),
                    colour: charts::SATURATED_SHADE,
                    spans: sat,
                },
                Shade {
                    label: safe_shade.label.clone(),
                    colour: safe_shade.colour,
                    spans: safe_shade.spans,
                },
            ];
            charts::time_series(
                &out.join(&file),
                &format!("{plant}: tracking error"),
                &panels,
                &shades,
                Some(t_range),
            )?;
            if self.saturated.is_some() {
                facts.push(format!(
                    "relative sensor saturated {} times, {sat_s:.2} s in all",
                    sat.len()
                ));
            }
            add(
                file,
                if self.saturated.is_some() {
                    format!("{plant}: the tracking errors over time (min/max per pixel), the sensor's saturation shaded orange{shaded}")
                } else {
                    format!("{plant}: the tracking errors over time (min/max per pixel){shaded}")
                },
            );
        }

        // Setpoint beside actual, and every command channel.
        for (chart, stem, title) in [
            (self.setpoint, "setpoint", "setpoint and actual"),
            (self.commands, "commands", "commands"),
        ] {
            if chart.lines.is_empty() {
                continue;
            }
            let lines: Vec<(String, EnvelopePoints)> = chart
                .lines
                .into_iter()
                .map(|l| (l.label, l.env.finish()))
                .collect();
            let file = format!("{plant}_{stem}.png");
            charts::time_series(
                &out.join(&file),
                &format!("{plant}: {title}"),
                &[Panel {
                    y_desc: chart.y_desc,
                    series: lines
                        .iter()
                        .map(|(label, points)| Series {
                            label: label.clone(),
                            points,
                        })
                        .collect(),
                    log_y: false,
                }],
                std::slice::from_ref(&safe_shade),
                Some(t_range),
            )?;
            add(
                file,
                format!(
                    "{plant}: {} over time (min/max per pixel){shaded}",
                    chart.what
                ),
            );
        }

        // Sensor age over time.
        let age = self.age_ms.finish();
        let file = format!("{plant}_sensor_age.png");
        charts::time_series(
            &out.join(&file),
            &format!("{plant}: sensor age at use"),
            &[Panel::single(
                "sensor age (ms, log)",
                "wake_ns - sensor_stamp_ns",
                &age,
                true,
            )],
            std::slice::from_ref(&safe_shade),
            Some(t_range),
        )?;
        add(
            file,
            format!("{plant}: how old the sensor sample in use was at each wake-up, over time (min/max per pixel, log){shaded}; its histogram per fresh sample is in {plant}_ipc.png"),
        );

        let file = format!("{plant}_overruns.png");
        let pts = self.overruns;
        charts::time_series(
            &out.join(&file),
            &format!("{plant}: periods skipped per second"),
            &[Panel::single(
                "skipped periods",
                "skipped periods in the second",
                &pts,
                false,
            )],
            std::slice::from_ref(&safe_shade),
            Some(t_range),
        )?;
        add(
            file,
            format!("{plant}: overruns over time (a late wake-up skips periods; it never bursts){shaded}"),
        );

        // The state band, under the time charts on their time axis.
        let file = format!("{plant}_state.png");
        let labels: Vec<(f64, String)> = self
            .onsets
            .iter()
            .map(|&(t, cause, fault)| (t, onset_label(cause, fault)))
            .collect();
        let drawn = charts::state_band(
            &out.join(&file),
            &format!("{plant}: lifecycle state"),
            t_range,
            &runs,
            &labels,
        )?;
        let unlabelled = self.safe_stops - drawn as u64;
        let onsets = match (self.safe_stops, unlabelled) {
            (0, _) => "no SafeStop".to_string(),
            (n, 0) => format!("{n} SafeStop onsets, each marked and labelled with its cause"),
            (n, k) => format!(
                "{n} SafeStop onsets marked (a short tick each, one a pixel at most); {} labelled with their cause, {k} more not labelled (see the causes counted above)",
                n - k
            ),
        };
        add(
            file,
            format!("{plant}: the lifecycle state over time ({}; stretches shorter than a pixel show their most severe state); {onsets}", STATE_NAMES.join(", ")),
        );

        let file = format!("{plant}_wakeup.png");
        let mut hists = vec![
            ("wake-up (deadline -> wake)".to_string(), &self.wake),
            ("compute (wake -> end of cycle)".to_string(), &self.compute),
        ];
        if let Some(c) = cyclictest {
            hists.push(("cyclictest wake-up, same run".to_string(), c));
        }
        charts::log_histograms(
            &out.join(&file),
            &format!("{plant}: wake-up latency and compute per cycle"),
            &hists,
        )?;
        let beside = if cyclictest.is_some() {
            ", beside cyclictest's wake-ups in the same run"
        } else {
            ""
        };
        add(
            file,
            format!("{plant}: how late the cycle woke and how long it ran, every cycle (log-log){beside}"),
        );

        let file = format!("{plant}_ipc.png");
        charts::log_histograms(
            &out.join(&file),
            &format!("{plant}: IPC latency"),
            &[
                (
                    "sensor age at use (plant -> daemon)".into(),
                    &self.sensor_age,
                ),
                (
                    "daemon publish -> actuator applied".into(),
                    &self.to_actuator,
                ),
                (
                    "closed loop (sensor stamp -> applied)".into(),
                    &self.closed_loop,
                ),
            ],
        )?;
        add(file, format!("{plant}: latency over iceoryx2, per fresh sample and per actuator report (log-log)"));
        Ok(Section {
            heading: plant.to_string(),
            facts,
            figures,
        })
    }

    /// The facts lines of the lifecycle: commands of the law and safe commands, SafeStops by
    /// cause, faults; each beside summary.json's numbers when it has them.
    fn lifecycle_facts(&self, summary: Option<&serde_json::Value>) -> Vec<String> {
        let n = |k: &str| summary.and_then(|s| s.get(k)).and_then(|v| v.as_u64());
        let mut facts = Vec::new();
        let mut commands = format!(
            "law commands {}, safe commands {}",
            self.law_commands, self.safe_commands
        );
        if self.other_commands > 0 {
            commands += &format!(
                ", {} commands published outside Active and SafeStop",
                self.other_commands
            );
        }
        if let (Some(law), Some(safe)) = (n("commands_sent"), n("safe_commands_sent")) {
            commands += &format!(" (summary.json: law commands {law}, safe commands {safe})");
        }
        facts.push(commands);

        let by_cause: Vec<String> = self
            .causes
            .iter()
            .map(|(&k, n)| format!("{} {n}", cause_name(k)))
            .collect();
        let caused: u64 = self.causes.values().sum();
        let mut stops = format!("SafeStops: {}", self.safe_stops);
        if !by_cause.is_empty() {
            stops += &format!(", by cause: {}", by_cause.join(", "));
        }
        if self.safe_stops > caused {
            stops += &format!(
                "; {} entered without a stop cause (not from Active)",
                self.safe_stops - caused
            );
        }
        if self.safe_stops > 0 {
            stops += &format!("; {:.2} s in SafeStop", self.states.seconds_in(SAFE_STOP));
        }
        if let Some(k) = n("safe_stops") {
            stops += &format!(" (summary.json: {k}");
            if let Some(list) = summary.and_then(|s| pairs(s.get("safe_stop_causes"))) {
                stops += &format!(", by cause: {list}");
            }
            stops += ")";
        }
        facts.push(stops);

        let names = fault_names(summary, &self.fault_cycles);
        if !self.fault_cycles.is_empty() {
            let list: Vec<String> = self
                .fault_cycles
                .iter()
                .map(|(k, n)| match names.get(k) {
                    Some(name) => format!("{name} (code {k}) on {n} cycles"),
                    None => format!("code {k} on {n} cycles"),
                })
                .collect();
            facts.push(format!("faults: {}", list.join(", ")));
        }
        if let Some(list) = summary.and_then(|s| pairs(s.get("faults"))) {
            facts.push(format!("summary.json faults (episodes): {list}"));
        }
        facts
    }
}

/// A trace column's value as a small code (state, cause, fault), or None when it is not one.
fn code(v: f64) -> Option<u8> {
    (v.is_finite() && (0.0..=255.0).contains(&v)).then_some(v as u8)
}

/// The label of a SafeStop onset on the state band: its cause, the fault's code for a fault.
fn onset_label(cause: u8, fault: u8) -> String {
    match (cause, fault) {
        (0, _) => "SafeStop (no stop cause)".into(),
        (1, f) if f != 0 => format!("fault (code {f})"),
        (k, _) => cause_name(k),
    }
}

/// A summary.json list of [name, n] pairs as "name n, ...", or None when it is empty or absent.
fn pairs(v: Option<&serde_json::Value>) -> Option<String> {
    let list: Vec<String> = v?
        .as_array()?
        .iter()
        .filter_map(|p| {
            let name = p.get(0)?.as_str()?;
            let n = p.get(1)?.as_u64()?;
            Some(format!("{name} {n}"))
        })
        .collect();
    (!list.is_empty()).then(|| list.join(", "))
}

/// The names of the trace's fault codes from summary.json's `faults` list. That list names the
/// faults seen, in the order of their codes, without the codes: it names the trace's codes only
/// when it holds exactly as many faults as the trace has distinct codes (then the k-th smallest
/// code is the k-th name). Otherwise no name is given and the codes are shown.
fn fault_names(
    summary: Option<&serde_json::Value>,
    codes: &BTreeMap<u8, u64>,
) -> BTreeMap<u8, String> {
    let names: Vec<&str> = summary
        .and_then(|s| s.get("faults"))
        .and_then(|f| f.as_array())
        .map(|a| {
            a.iter()
                .filter_map(|p| p.get(0).and_then(|n| n.as_str()))
                .collect()
        })
        .unwrap_or_default();
    if names.len() != codes.len() {
        return BTreeMap::new();
    }
    codes
        .keys()
        .zip(names)
        .map(|(&k, n)| (k, n.to_string()))
        .collect()
}
