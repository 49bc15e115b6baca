//! The report's chart kinds, each one PNG: time-series envelopes with shaded intervals, a
//! lifecycle state band on the same time axis, log-log latency histograms, and a polar scatter
//! of sonar echoes.

use std::path::Path;

use plotters::coord::ranged1d::{AsRangedCoord, ValueFormatter};
use plotters::coord::Shift;
use plotters::prelude::*;

use crate::error::ReportError;
use crate::font::ensure_font;
use crate::trace::{LogHistogram, Run, SAFE_STOP, STATE_NAMES};

/// Pixels of every chart.
pub const SIZE: (u32, u32) = (1200, 480);

/// Line colours, in order of the series.
pub const COLOURS: [RGBColor; 6] = [BLUE, RED, GREEN, MAGENTA, CYAN, BLACK];

fn err(e: impl std::error::Error + Send + Sync + 'static) -> ReportError {
    ReportError::Plot(Box::new(e))
}

fn canvas(
    path: &Path,
    size: (u32, u32),
) -> Result<DrawingArea<BitMapBackend<'_>, Shift>, ReportError> {
    ensure_font()?;
    let root = BitMapBackend::new(path, size).into_drawing_area();
    root.fill(&WHITE).map_err(err)?;
    Ok(root)
}

/// One line of a time-series chart: its label and its (t, min, max) envelope.
pub struct Series<'a> {
    pub label: String,
    pub points: &'a [(f64, f64, f64)],
}

/// One panel of a time-series chart: its y axis and its lines; `log_y` draws the y axis on a
/// log scale (values at or below zero are drawn at the axis' floor).
pub struct Panel<'a> {
    pub y_desc: String,
    pub series: Vec<Series<'a>>,
    pub log_y: bool,
}

impl<'a> Panel<'a> {
    /// A panel of one series.
    pub fn single(y_desc: &str, label: &str, points: &'a [(f64, f64, f64)], log_y: bool) -> Self {
        Panel {
            y_desc: y_desc.into(),
            series: vec![Series {
                label: label.into(),
                points,
            }],
            log_y,
        }
    }
}

/// The series' legend in the upper right corner, as every chart of the page draws it.
fn draw_legend<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
) -> Result<(), ReportError>
where
    DB::ErrorType: 'static,
{
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .position(SeriesLabelPosition::UpperRight)
        .draw()
        .map_err(err)
}

/// Intervals shaded behind every panel of a time-series chart, with their legend entry.
pub struct Shade<'a> {
    pub label: String,
    pub colour: RGBColor,
    pub spans: &'a [(f64, f64)],
}

/// The shade of the conveyor sensor's saturation.
pub const SATURATED_SHADE: RGBColor = RGBColor(255, 190, 120);
/// The shade of a plant in SafeStop (light red: braked, not diverging).
pub const SAFE_STOP_SHADE: RGBColor = RGBColor(255, 140, 140);

/// The layout every time chart and the state band share, so their time axes line up when the
/// page shows them one above the other: the margin around the plot, and the label areas.
const MARGIN: u32 = 12;
const Y_LABEL_AREA: u32 = 70;
const X_LABEL_AREA: u32 = 40;

/// The plot's width in pixels (a time chart's pixel is this fraction of its time axis).
pub const PLOT_WIDTH: u32 = SIZE.0 - 2 * MARGIN - Y_LABEL_AREA;

/// Time series as min/max envelopes (one line when a point holds one sample), one panel above
/// the other on a shared time axis, with intervals shaded behind them (the conveyor sensor's
/// saturation, the plant's SafeStops). `t_range` fixes the time axis (s) so charts of one
/// plant share it; None spans the points.
pub fn time_series(
    path: &Path,
    title: &str,
    panels: &[Panel<'_>],
    shades: &[Shade<'_>],
    t_range: Option<(f64, f64)>,
) -> Result<(), ReportError> {
    let height = 120 + 300 * panels.len().max(1) as u32;
    let root = canvas(path, (SIZE.0, height))?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(err)?;
    let (t0, t1) = t_range.unwrap_or_else(|| {
        let (mut t0, mut t1) = (f64::INFINITY, f64::NEG_INFINITY);
        for p in panels
            .iter()
            .flat_map(|p| p.series.iter())
            .flat_map(|s| s.points.iter())
        {
            t0 = t0.min(p.0);
            t1 = t1.max(p.0);
        }
        (t0, t1)
    });
    let (t0, t1) = time_axis(t0, t1);
    let areas = root.split_evenly((panels.len().max(1), 1));
    for (panel, area) in panels.iter().zip(areas.iter()) {
        let values = panel
            .series
            .iter()
            .flat_map(|s| s.points.iter())
            .flat_map(|p| [p.1, p.2])
            .filter(|v| v.is_finite() && (!panel.log_y || *v > 0.0));
        let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
        for v in values {
            lo = lo.min(v);
            hi = hi.max(v);
        }
        if panel.log_y {
            if !lo.is_finite() {
                (lo, hi) = (1.0, 10.0);
            }
            let (lo, hi) = (lo * 0.8, hi.max(lo * 1.01) * 1.25);
            draw_panel(
                area,
                (t0..t1, (lo..hi).log_scale()),
                (lo, hi),
                panel,
                shades,
            )?;
        } else {
            if !lo.is_finite() {
                (lo, hi) = (-1.0, 1.0);
            }
            let pad = ((hi - lo) * 0.05).max(1e-9);
            let (lo, hi) = (lo - pad, hi + pad);
            draw_panel(area, (t0..t1, lo..hi), (lo, hi), panel, shades)?;
        }
    }
    root.present().map_err(err)
}

/// A time axis that is finite and not empty.
fn time_axis(t0: f64, t1: f64) -> (f64, f64) {
    let (t0, t1) = if t0.is_finite() && t1.is_finite() {
        (t0, t1)
    } else {
        (0.0, 1.0)
    };
    (t0, if t1 > t0 { t1 } else { t0 + 1.0 })
}

/// One panel of [`time_series`] on the coordinates `coords` (linear or log y), whose y values
/// span `lo..hi`.
fn draw_panel<X, Y>(
    area: &DrawingArea<BitMapBackend<'_>, Shift>,
    coords: (X, Y),
    (lo, hi): (f64, f64),
    panel: &Panel<'_>,
    shades: &[Shade<'_>],
) -> Result<(), ReportError>
where
    X: AsRangedCoord<Value = f64>,
    Y: AsRangedCoord<Value = f64>,
    X::CoordDescType: ValueFormatter<f64>,
    Y::CoordDescType: ValueFormatter<f64>,
{
    let mut chart = ChartBuilder::on(area)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(coords.0, coords.1)
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("time (s)")
        .y_desc(panel.y_desc.as_str())
        .draw()
        .map_err(err)?;
    let x = chart.x_range();
    let min_w = (x.end - x.start) * 5e-4;
    for shade in shades.iter().filter(|s| !s.spans.is_empty()) {
        let fill = shade.colour.mix(0.5).filled();
        chart
            .draw_series(
                shade
                    .spans
                    .iter()
                    .map(|&(a, b)| Rectangle::new([(a, lo), (b.max(a + min_w), hi)], fill)),
            )
            .map_err(err)?
            .label(shade.label.clone())
            .legend(move |(x, y)| Rectangle::new([(x, y - 5), (x + 20, y + 5)], fill));
    }
    // On a log axis a value at or below zero sits on the floor instead of leaving the chart.
    let y = |v: f64| if panel.log_y { v.max(lo) } else { v };
    for (i, s) in panel.series.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        if s.points.iter().any(|p| p.1 != p.2) {
            // The envelope: a vertical stroke from min to max at each point.
            chart
                .draw_series(
                    s.points
                        .iter()
                        .map(|p| PathElement::new(vec![(p.0, y(p.1)), (p.0, y(p.2))], c.mix(0.5))),
                )
                .map_err(err)?;
        }
        chart
            .draw_series(LineSeries::new(
                s.points.iter().map(|p| (p.0, y(0.5 * (p.1 + p.2)))),
                c.stroke_width(1),
            ))
            .map_err(err)?
            .label(s.label.clone())
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    draw_legend(&mut chart)
}

/// The colour of a lifecycle state in the state band.
pub fn state_colour(state: u8) -> RGBColor {
    match state {
        0 => RGBColor(190, 190, 190), // Init
        1 => RGBColor(120, 170, 230), // Ready
        2 => RGBColor(90, 180, 90),   // Active
        3 => RGBColor(220, 40, 40),   // SafeStop
        4 => RGBColor(80, 80, 80),    // Shutdown
        _ => RGBColor(160, 60, 200),  // a code the report does not know
    }
}

/// Pixels of the state band.
pub const BAND_SIZE: (u32, u32) = (SIZE.0, 250);

/// The lifecycle state as a thin strip over time (the same time axis and layout as
/// [`time_series`]), each of `runs` coloured by its state, every SafeStop's start among them
/// ticked, and each of `onsets` (t, label) marked by a taller line with its label. Labels that
/// would overlap others are left out; returns how many were drawn.
pub fn state_band(
    path: &Path,
    title: &str,
    t_range: (f64, f64),
    runs: &[Run],
    onsets: &[(f64, String)],
) -> Result<usize, ReportError> {
    let root = canvas(path, BAND_SIZE)?;
    let root = root.titled(title, ("sans-serif", 22)).map_err(err)?;
    let (plot, legend) = root.split_vertically(root.dim_in_pixel().1 - 30);
    let (t0, t1) = time_axis(t_range.0, t_range.1);
    let mut chart = ChartBuilder::on(&plot)
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(t0..t1, 0.0..1.0)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .y_labels(0)
        .x_desc("time (s)")
        .y_desc("state")
        .draw()
        .map_err(err)?;
    const STRIP: f64 = 0.4;
    let px = (t1 - t0) / PLOT_WIDTH as f64;
    chart
        .draw_series(runs.iter().map(|r| {
            Rectangle::new(
                [(r.t0, 0.0), (r.t1.max(r.t0 + px), STRIP)],
                state_colour(r.state).filled(),
            )
        }))
        .map_err(err)?;
    // Every SafeStop's start among the runs drawn (at most one a pixel): a short tick.
    chart
        .draw_series(
            runs.iter()
                .enumerate()
                .filter(|&(i, r)| {
                    r.state == SAFE_STOP && (i == 0 || runs[i - 1].state != SAFE_STOP)
                })
                .map(|(_, r)| PathElement::new(vec![(r.t0, 0.0), (r.t0, STRIP + 0.08)], BLACK)),
        )
        .map_err(err)?;
    // Labels in three rows above the strip; each goes to the first row it does not overlap.
    let font = ("sans-serif", 14);
    let char_px = 8.0;
    let rows_y = [0.98, 0.80, 0.62];
    let mut row_end = [f64::NEG_INFINITY; 3];
    let mut drawn = 0;
    for (t, label) in onsets {
        // The text starts just right of its mark.
        let x = (t - t0) / px + 4.0;
        let w = label.chars().count() as f64 * char_px;
        let x_text = x.min(PLOT_WIDTH as f64 - w).max(0.0);
        let row = (0..3).find(|&k| row_end[k] + 6.0 < x_text);
        let top = match row {
            Some(k) => rows_y[k],
            None => STRIP + 0.1,
        };
        chart
            .draw_series(std::iter::once(PathElement::new(
                vec![(*t, 0.0), (*t, top - 0.02)],
                BLACK.stroke_width(2),
            )))
            .map_err(err)?;
        if let Some(k) = row {
            row_end[k] = x_text + w;
            drawn += 1;
            chart
                .draw_series(std::iter::once(Text::new(
                    label.clone(),
                    (t0 + x_text * px, rows_y[k]),
                    font,
                )))
                .map_err(err)?;
        }
    }
    // The legend: every state, and the onset mark.
    let mut x = (MARGIN + Y_LABEL_AREA) as i32;
    for (i, name) in STATE_NAMES.iter().enumerate() {
        legend
            .draw(&Rectangle::new(
                [(x, 6), (x + 16, 22)],
                state_colour(i as u8).filled(),
            ))
            .map_err(err)?;
        legend
            .draw(&Text::new(name.to_string(), (x + 22, 6), font))
            .map_err(err)?;
        x += 30 + name.len() as i32 * 9;
    }
    legend
        .draw(&PathElement::new(
            vec![(x + 8, 4), (x + 8, 24)],
            BLACK.stroke_width(2),
        ))
        .map_err(err)?;
    legend
        .draw(&Text::new(
            "SafeStop onset and its cause",
            (x + 18, 6),
            font,
        ))
        .map_err(err)?;
    root.present().map_err(err)?;
    Ok(drawn)
}

/// Latency histograms on log-log axes, overlaid, each labelled with its p50/p99/max.
pub fn log_histograms(
    path: &Path,
    title: &str,
    hists: &[(String, &LogHistogram)],
) -> Result<(), ReportError> {
    let root = canvas(path, SIZE)?;
    let mut x0 = f64::INFINITY;
    let mut x1: f64 = 0.0;
    let mut ymax: u64 = 1;
    for (_, h) in hists {
        if let Some((a, b)) = h.range_us() {
            x0 = x0.min(a);
            x1 = x1.max(b);
        }
        ymax = ymax.max(h.counts.iter().copied().max().unwrap_or(0));
    }
    if !x0.is_finite() {
        (x0, x1) = (1.0, 1000.0);
    }
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(MARGIN)
        .x_label_area_size(X_LABEL_AREA)
        .y_label_area_size(Y_LABEL_AREA)
        .build_cartesian_2d(
            (x0 * 0.8..x1 * 1.25).log_scale(),
            (FLOOR..ymax as f64 * 2.0).log_scale(),
        )
        .map_err(err)?;
    chart
        .configure_mesh()
        .x_desc("latency (us, log)")
        .y_desc("samples per bin (log)")
        .draw()
        .map_err(err)?;
    for (i, (label, h)) in hists.iter().enumerate() {
        let c = COLOURS[i % COLOURS.len()];
        // A step outline, so overlaid histograms stay readable.
        chart
            .draw_series(LineSeries::new(outline(&h.counts), c.stroke_width(2)))
            .map_err(err)?
            .label(legend(label, h))
            .legend(move |(x, y)| PathElement::new(vec![(x, y), (x + 20, y)], c.stroke_width(2)));
    }
    draw_legend(&mut chart)?;
    root.present().map_err(err)
}

/// The floor of a log-count axis: empty bins sit on it.
const FLOOR: f64 = 0.7;

/// A histogram's step outline: down to the floor only across empty bins.
fn outline(counts: &[u64]) -> Vec<(f64, f64)> {
    let mut pts = Vec::new();
    let mut open = false;
    for (k, &n) in counts.iter().enumerate() {
        let (a, b) = LogHistogram::edges_us(k);
        if n == 0 {
            if open {
                pts.push((a, FLOOR));
                open = false;
            }
            continue;
        }
        if !open {
            pts.push((a, FLOOR));
        }
        pts.push((a, n as f64));
        pts.push((b, n as f64));
        open = true;
    }
    if let Some(&(x, _)) = pts.last().filter(|_| open) {
        pts.push((x, FLOOR));
    }
    pts
}

fn legend(label: &str, h: &LogHistogram) -> String {
    format!(
        "{label}: n {}, p50 {:.0} us, p99 {:.0} us, max {:.0} us",
        h.total,
        h.quantile_us(0.5),
        h.quantile_us(0.99),
        h.max_us
    )
}

/// Echoes seen from above: range rings and bearing spokes, broadside up, each echo a dot
/// coloured by its SNR.
pub fn polar(
    path: &Path,
    title: &str,
    echoes: &[(f64, f64, f64)],
    max_range_m: f64,
) -> Result<(), ReportError> {
    let root = canvas(path, (1000, 580))?;
    let r = max_range_m.max(0.5);
    let mut chart = ChartBuilder::on(&root)
        .caption(title, ("sans-serif", 22))
        .margin(12)
        .x_label_area_size(40)
        .y_label_area_size(55)
        .build_cartesian_2d(-r * 1.05..r * 1.05, -0.05 * r..r * 1.05)
        .map_err(err)?;
    chart
        .configure_mesh()
        .disable_mesh()
        .x_desc("across (m)")
        .y_desc("along broadside (m)")
        .draw()
        .map_err(err)?;
    let grid = BLACK.mix(0.25);
    let step = nice_step(r / 5.0);
    let mut ring = step;
    while ring <= r * 1.0001 {
        let arc: Vec<(f64, f64)> = (0..=180)
            .map(|i| {
                let b = (i as f64 - 90.0).to_radians();
                (ring * b.sin(), ring * b.cos())
            })
            .collect();
        chart.draw_series(LineSeries::new(arc, grid)).map_err(err)?;
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{ring:.1} m"),
                (ring * 0.03, ring),
                ("sans-serif", 13),
            )))
            .map_err(err)?;
        ring += step;
    }
    for deg in [-90.0f64, -60.0, -30.0, 0.0, 30.0, 60.0, 90.0] {
        let b = deg.to_radians();
        chart
            .draw_series(LineSeries::new(
                vec![(0.0, 0.0), (r * b.sin(), r * b.cos())],
                grid,
            ))
            .map_err(err)?;
        chart
            .draw_series(std::iter::once(Text::new(
                format!("{deg:+.0}°"),
                (1.02 * r * b.sin(), 1.02 * r * b.cos()),
                ("sans-serif", 13),
            )))
            .map_err(err)?;
    }
    let (smin, smax) = echoes
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(a, b), e| {
            (a.min(e.2), b.max(e.2))
        });
    let span = (smax - smin).max(1e-9);
    chart
        .draw_series(echoes.iter().map(|&(range, bearing, snr)| {
            let w = ((snr - smin) / span).clamp(0.0, 1.0);
            let c = RGBColor((255.0 * w) as u8, 40, (255.0 * (1.0 - w)) as u8);
            Circle::new(
                (range * bearing.sin(), range * bearing.cos()),
                3,
                c.filled(),
            )
        }))
        .map_err(err)?;
    if echoes.is_empty() {
        chart
            .draw_series(std::iter::once(Text::new(
                "no echoes in this trace",
                (-r * 0.3, r * 0.5),
                ("sans-serif", 20),
            )))
            .map_err(err)?;
    } else {
        chart
            .draw_series(std::iter::once(Text::new(
                format!(
                    "{} echoes; colour: SNR {smin:.0} dB (blue) to {smax:.0} dB (red)",
                    echoes.len()
                ),
                (-r, -0.03 * r),
                ("sans-serif", 14),
            )))
            .map_err(err)?;
    }
    root.present().map_err(err)
}

/// 1, 2 or 5 times a power of ten, at least `x`.
fn nice_step(x: f64) -> f64 {
    let p = 10f64.powf(x.max(1e-9).log10().floor());
    [1.0, 2.0, 5.0, 10.0]
        .iter()
        .map(|m| m * p)
        .find(|s| *s >= x)
        .unwrap_or(10.0 * p)
}

#[cfg(test)]
mod tests {
    use super::nice_step;

    #[test]
    fn steps_are_round() {
        assert_eq!(nice_step(0.9), 1.0);
        assert_eq!(nice_step(1.1), 2.0);
        assert_eq!(nice_step(3.0), 5.0);
        assert!((nice_step(0.07) - 0.1).abs() < 1e-12);
    }
}
