//! The section of one servo plant's trace (`trace-<plant>.csv`, one row a cycle).

use std::path::Path;

use crate::charts::{self, Panel, Series, Shade};
use crate::trace::{for_each_row, header, Envelope, EnvelopePoints, LogHistogram};
use crate::{Figure, Section};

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

/// `cyclictest`: the machine's own wake-up histogram from the same run, drawn beside the daemon's.
pub fn section(
    plant: &str,
    file: &Path,
    out: &Path,
    cyclictest: Option<&LogHistogram>,
) -> Result<Section, String> {
    let mut acc = Acc::new(&header(file)?, file)?;
    let (_, counts) = for_each_row(file, |r| acc.add(r))?;
    acc.finish(
        plant,
        out,
        counts.rows,
        counts.truncated_last_line,
        cyclictest,
    )
}

struct Acc {
    c: Idx,
    t0_ns: Option<f64>,
    errors: Vec<(usize, String, f64, Envelope)>,
    saturated: Option<usize>,
    sat_intervals: Vec<(f64, f64)>,
    sat_since: Option<f64>,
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
    fresh: usize,
    sensor_stamp: usize,
    report_stamp: usize,
    report_cmd_stamp: usize,
    report_sensor_stamp: usize,
}

impl Acc {
    fn new(cols: &crate::trace::Columns, file: &Path) -> Result<Self, String> {
        let c = Idx {
            deadline: cols.need("deadline_ns", file)?,
            wake: cols.need("wake_ns", file)?,
            end: cols.need("end_ns", file)?,
            skipped: cols.need("skipped", file)?,
            fresh: cols.need("sensor_fresh", file)?,
            sensor_stamp: cols.need("sensor_stamp_ns", file)?,
            report_stamp: cols.need("report_stamp_ns", file)?,
            report_cmd_stamp: cols.need("report_cmd_stamp_ns", file)?,
            report_sensor_stamp: cols.need("report_sensor_stamp_ns", file)?,
        };
        let first_signal = cols.need(LAST_FIXED_COLUMN, file)? + 1;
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
        let t0 = *self.t0_ns.get_or_insert(deadline);
        let t = (deadline - t0) / 1e9;
        self.last_t = t;
        let wake = r[c.wake];
        self.wake.record_us((wake - deadline) / 1e3);
        self.compute.record_us((r[c.end] - wake) / 1e3);
        if r[c.fresh] > 0.5 && r[c.sensor_stamp] > 0.0 {
            self.sensor_age.record_us((wake - r[c.sensor_stamp]) / 1e3);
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
        for (i, _, scale, env) in self.errors.iter_mut() {
            env.push(t, r[*i] * *scale);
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
    ) -> Result<Section, String> {
        if let Some(s) = self.sat_since.take() {
            self.sat_intervals.push((s, self.last_t));
        }
        self.overruns.push((self.bin.0, self.bin.1, self.bin.1));
        let mut figures = Vec::new();
        let mut facts = vec![
            format!("{rows} cycles over {:.1} s", self.last_t),
            format!(
                "{} cycles overran, {} periods skipped",
                self.cycles_overrun, self.skipped_total
            ),
        ];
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
                .map(|(label, pts)| Panel {
                    y_desc: label.clone(),
                    series: vec![Series {
                        label: label.clone(),
                        points: pts,
                    }],
                    log_y: false,
                })
                .collect();
            let sat = &self.sat_intervals;
            let sat_s: f64 = sat.iter().map(|(a, b)| b - a).sum();
            charts::time_series(
                &out.join(&file),
                &format!("{plant}: tracking error"),
                &panels,
                &[Shade {
                    label: "sensor saturated".into(),
                    colour: charts::SATURATED_SHADE,
                    spans: sat,
                }],
                None,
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
                    format!("{plant}: the tracking errors over time (min/max per pixel), the sensor's saturation shaded")
                } else {
                    format!("{plant}: the tracking errors over time (min/max per pixel)")
                },
            );
        }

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

        let file = format!("{plant}_overruns.png");
        let pts = self.overruns;
        charts::time_series(
            &out.join(&file),
            &format!("{plant}: periods skipped per second"),
            &[Panel {
                y_desc: "skipped periods".into(),
                series: vec![Series {
                    label: "skipped periods in the second".into(),
                    points: &pts,
                }],
                log_y: false,
            }],
            &[],
            None,
        )?;
        add(
            file,
            format!("{plant}: overruns over time (a late wake-up skips periods; it never bursts)"),
        );
        Ok(Section {
            heading: plant.to_string(),
            facts,
            figures,
        })
    }
}
