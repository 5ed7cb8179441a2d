//! PNG reports drawn with plotters: pure functions from core results to picture files, in one
//! consistent style, with the bundled DejaVu Sans font (no system fonts needed). Files are drawn
//! under a temporary name and moved into place without replacing anything.

pub mod summary;

pub use crate::human::{sig, sig3};

use crate::io::place;
use crate::signal::Signals;
use plotters::prelude::*;
use std::path::Path;
use std::sync::Once;

const FONT: &[u8] = include_bytes!("DejaVuSans.ttf");
const FAMILY: &str = "sans-serif";

/// Palette for overlaid series (colour-blind-safe order).
const COLOURS: [RGBColor; 6] = [
    RGBColor(0, 90, 181),
    RGBColor(220, 50, 32),
    RGBColor(0, 150, 90),
    RGBColor(230, 159, 0),
    RGBColor(120, 60, 160),
    RGBColor(90, 90, 90),
];

/// A drawing failure.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum ReportError {
    /// What was wrong and, where it can be said, how to fix it.
    #[error("{0}")]
    Invalid(String),
    /// A file could not be read or written.
    #[error(transparent)]
    Io(#[from] crate::io::IoError),
    /// A metric could not be computed.
    #[error(transparent)]
    Metrics(#[from] crate::metrics::MetricsError),
    /// Building or combining signals failed.
    #[error(transparent)]
    Signal(#[from] crate::signal::SignalError),
}

/// Recorded data and earlier pictures are never replaced.
/// The temporary PNG a picture is drawn into before `place` moves it to `path` (removed if drawing
/// fails).
fn png_beside(path: &Path) -> Result<tempfile::TempPath, ReportError> {
    crate::io::temp_beside(path, true)
        .map(|f| f.into_temp_path())
        .map_err(|e| {
            ReportError::Invalid(format!(
                "`{}`: cannot create a temporary file beside it: {}",
                path.display(),
                crate::io::os_message(&e)
            ))
        })
}

fn refuse_existing(path: &Path) -> Result<(), ReportError> {
    if path.exists() {
        return Err(ReportError::Invalid(format!(
            "`{}` {}",
            path.display(),
            crate::io::EXISTS
        )));
    }
    Ok(())
}

fn register_font() {
    static ONCE: Once = Once::new();
    ONCE.call_once(|| {
        // The bundled font is known to be valid; a failure would only lose the text.
        let _ = plotters::style::register_font(FAMILY, FontStyle::Normal, FONT);
    });
}

/// One labelled series of a time-history plot.
#[derive(Clone, Copy)]
pub struct Series<'a> {
    /// Legend text.
    pub label: &'a str,
    /// The data; every series of a plot must have the same channel count.
    pub signals: &'a Signals,
}

/// Reduces a channel to at most `2·buckets` points that keep every bucket's minimum and maximum,
/// so that a long record draws fast and no peak is lost.
pub fn envelope(x: &[f64], fs: f64, buckets: usize) -> Vec<(f64, f64)> {
    if x.len() <= 2 * buckets || buckets == 0 {
        return x
            .iter()
            .enumerate()
            .map(|(i, v)| (i as f64 / fs, *v))
            .collect();
    }
    let mut out = Vec::with_capacity(2 * buckets);
    let per = x.len() as f64 / buckets as f64;
    for b in 0..buckets {
        let i0 = (b as f64 * per) as usize;
        let i1 = (((b + 1) as f64 * per) as usize).min(x.len()).max(i0 + 1);
        let (mut imin, mut imax) = (i0, i0);
        for i in i0..i1 {
            if x[i] < x[imin] {
                imin = i;
            }
            if x[i] > x[imax] {
                imax = i;
            }
        }
        let (a, b) = if imin <= imax {
            (imin, imax)
        } else {
            (imax, imin)
        };
        out.push((a as f64 / fs, x[a]));
        if b != a {
            out.push((b as f64 / fs, x[b]));
        }
    }
    out
}

/// The reference series as a filled band: for each of `columns` pixel columns over the record,
/// the minimum and maximum of the piecewise-linear trace within the column, widened by `pad`
/// (data units) on both sides — a wide line without the spikes a wide polyline's mitre joins
/// make on a dense trace. Upper edge left to right, then the lower edge back.
pub fn band(x: &[f64], fs: f64, columns: usize, pad: f64) -> Vec<(f64, f64)> {
    let n = x.len();
    if n == 0 || columns == 0 {
        return Vec::new();
    }
    let dur = (n.max(2) - 1) as f64 / fs;
    let at = |t: f64| -> f64 {
        let p = (t * fs).clamp(0.0, (n - 1) as f64);
        let i = (p.floor() as usize).min(n - 1);
        let f = p - i as f64;
        if i + 1 < n {
            x[i] * (1.0 - f) + x[i + 1] * f
        } else {
            x[i]
        }
    };
    let mut upper = Vec::with_capacity(columns);
    let mut lower = Vec::with_capacity(columns);
    for j in 0..columns {
        let (t0, t1) = (
            dur * j as f64 / columns as f64,
            dur * (j + 1) as f64 / columns as f64,
        );
        let (mut lo, mut hi) = (at(t0).min(at(t1)), at(t0).max(at(t1)));
        let (k0, k1) = (
            (t0 * fs).ceil() as usize,
            ((t1 * fs).floor() as usize).min(n - 1),
        );
        for v in x.iter().take(k1 + 1).skip(k0) {
            lo = lo.min(*v);
            hi = hi.max(*v);
        }
        let tm = 0.5 * (t0 + t1);
        upper.push((tm, hi + pad));
        lower.push((tm, lo - pad));
    }
    upper.extend(lower.into_iter().rev());
    upper
}

fn draw_err<E: std::error::Error>(e: E) -> ReportError {
    ReportError::Invalid(format!("drawing failed: {e}"))
}

/// How a time-history picture is laid out.
#[derive(Debug, Clone, Copy, Default, PartialEq)]
pub struct TimeLayout<'a> {
    /// Time of the first sample, s: a zoom keeps the record's own time axis.
    pub t0: f64,
    /// Under each channel, a panel of the differences `series[0] − series[k]` for every later
    /// series, on their own scale (an error a hundredth of the signal is a flat line on the
    /// signal's).
    pub error: bool,
    /// Per channel a bound drawn dashed at ± its value (a drive's peak limit) and kept inside
    /// the panel's range; empty, or a value that is not finite and positive, for none.
    pub bounds: &'a [f64],
    /// Stretches, from t0 to t1 s, shaded grey on every panel (what an edit removed).
    pub shaded: &'a [(f64, f64)],
}

/// The colour of limits drawn on a picture (dark red).
const LIMIT: RGBColor = RGBColor(170, 0, 0);

/// The most channels one time-history picture shows (beyond, select channels).
pub const MAX_PANELS: usize = 64;

/// The look of series `k` of `n`: the first (the reference, e.g. desired) a wide light band that
/// stays visible under the others, later ones narrower and darker, so every series shows where
/// they agree.
fn series_style(k: usize, n: usize) -> ShapeStyle {
    const OVER: [RGBColor; 5] = [
        RGBColor(200, 30, 30),
        RGBColor(20, 20, 20),
        RGBColor(0, 140, 70),
        RGBColor(230, 140, 0),
        RGBColor(120, 60, 160),
    ];
    if k == 0 {
        // alone, a series is a plain dark line; under others a light band
        return if n > 1 {
            REFERENCE.stroke_width(6)
        } else {
            RGBColor(25, 75, 150).stroke_width(1)
        };
    }
    let width = if n > 2 && k == 1 { 3 } else { 1 };
    OVER[(k - 1) % OVER.len()].stroke_width(width)
}

/// The reference series' colour (light blue).
const REFERENCE: RGBColor = RGBColor(140, 180, 225);

/// A legend strip above the panels: a sample of each series' line and its label, outside the
/// data.
fn legend_strip<DB: DrawingBackend>(
    area: &DrawingArea<DB, plotters::coord::Shift>,
    entries: &[(String, ShapeStyle)],
) -> Result<(), ReportError> {
    let font: TextStyle = (FAMILY, 17).into_font().into();
    let mut x = 90i32;
    for (label, style) in entries {
        area.draw(&PathElement::new(vec![(x, 18), (x + 36, 18)], *style))
            .map_err(draw_err)?;
        area.draw(&Text::new(label.clone(), (x + 44, 9), font.clone()))
            .map_err(draw_err)?;
        let w = area
            .estimate_text_size(label, &font)
            .map_or(8 * label.chars().count() as u32, |s| s.0);
        x += 44 + w as i32 + 36;
    }
    Ok(())
}

/// The y range of `traces` padded by 8 %, never empty.
fn padded_range<'a>(traces: impl Iterator<Item = &'a Vec<(f64, f64)>>) -> (f64, f64) {
    let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
    for t in traces {
        for (_, v) in t {
            if v.is_finite() {
                lo = lo.min(*v);
                hi = hi.max(*v);
            }
        }
    }
    if !lo.is_finite() {
        return (-1.0, 1.0);
    }
    if hi - lo < 1e-300 {
        let d = if lo.abs() > 0.0 { 0.1 * lo.abs() } else { 1.0 };
        return (lo - d, hi + d);
    }
    let pad = (hi - lo) * 0.08;
    (lo - pad, hi + pad)
}

/// Time histories, one panel per channel, the series overlaid (e.g. desired and achieved), with the
/// channel name and unit on each panel. At least 1400 × 800 px.
pub fn time_history(series: &[Series<'_>], title: &str, path: &Path) -> Result<(), ReportError> {
    time_history_with(series, title, path, &TimeLayout::default())
}

/// `time_history` laid out by `layout`: the series drawn so that every one stays visible where
/// they agree (`series_style`), the legend in a strip above the panels, one time label under
/// the last panel, ticks at three significant digits, every trace reduced to the minimum and
/// maximum of each pixel column (no peak lost); with `layout.error`, each channel's
/// differences in their own panel. At most `MAX_PANELS` channels.
pub fn time_history_with(
    series: &[Series<'_>],
    title: &str,
    path: &Path,
    layout: &TimeLayout,
) -> Result<(), ReportError> {
    let first = series
        .first()
        .ok_or_else(|| ReportError::Invalid("nothing to plot: no series given".into()))?;
    let ch = first.signals.channels();
    if ch == 0 {
        return Err(ReportError::Invalid(
            "nothing to plot: the signals have no channels".into(),
        ));
    }
    if ch > MAX_PANELS {
        return Err(ReportError::Invalid(format!(
            "{ch} channels do not fit one picture (at most {MAX_PANELS} panels); select the \
             channels to show, e.g. sig.select([0, 1, 2])"
        )));
    }
    for s in series {
        if s.signals.channels() != ch {
            return Err(ReportError::Invalid(format!(
                "series `{}` has {} channels but `{}` has {ch}; overlaid series need the same channels",
                s.label,
                s.signals.channels(),
                first.label
            )));
        }
    }
    let error = layout.error && series.len() > 1;
    refuse_existing(path)?;
    register_font();
    let width = 1400u32;
    // panels shrink with the channel count, down to 150 px (signal and error together)
    let (top, bottom) = (84i32, 50i32);
    let panel = ((16_000 / ch as u32).clamp(150, if error { 330 } else { 260 }) as i32)
        .max((800 - top - bottom) / ch as i32);
    let height = ((top + bottom + panel * ch as i32) as u32).max(800);
    let plot_w = (width - 110) as usize;
    let tmp = png_beside(path)?;
    {
        let root = BitMapBackend::new(&tmp, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root
            .titled(title, (FAMILY, 28).into_font())
            .map_err(draw_err)?;
        let (strip, rest) = root.split_vertically(top - 44);
        let n = series.len();
        let bounded = layout.bounds.iter().any(|b| b.is_finite() && *b > 0.0);
        if n > 1 || bounded {
            let mut entries: Vec<(String, ShapeStyle)> = series
                .iter()
                .enumerate()
                .map(|(k, s)| (s.label.to_string(), series_style(k, n)))
                .collect();
            if error && n == 2 {
                entries.push((
                    format!("error: {} − {}", first.label, series[1].label),
                    RGBColor(90, 90, 90).stroke_width(1),
                ));
            }
            if bounded {
                entries.push(("± peak limit".into(), LIMIT.stroke_width(2)));
            }
            legend_strip(&strip, &entries)?;
        }
        let t_end = series
            .iter()
            .map(|s| s.signals.duration())
            .fold(0.0f64, f64::max)
            .max(1e-12);
        let x_range = layout.t0..layout.t0 + t_end;
        let shift = |t: Vec<(f64, f64)>| -> Vec<(f64, f64)> {
            t.into_iter().map(|(x, y)| (x + layout.t0, y)).collect()
        };
        let (panels, _) = rest.split_vertically(panel * ch as i32 + bottom);
        let rows = panels.split_evenly((ch, 1));
        for (c, area) in rows.iter().enumerate() {
            let last = c + 1 == ch;
            let traces: Vec<Vec<(f64, f64)>> = series
                .iter()
                .map(|s| shift(envelope(s.signals.channel(c), s.signals.fs(), plot_w / 2)))
                .collect();
            let name = &first.signals.names()[c];
            let unit = &first.signals.units()[c];
            let ylabel = if unit.is_empty() {
                name.clone()
            } else {
                format!("{name} [{unit}]")
            };
            let (sig_area, err_area) = if error {
                let (a, b) = area.split_vertically(panel * 62 / 100);
                (a, Some(b))
            } else {
                (area.clone(), None)
            };
            let x_area = |is_last: bool| if is_last { 44 } else { 26 };
            let bound = layout
                .bounds
                .get(c)
                .copied()
                .filter(|b| b.is_finite() && *b > 0.0);
            let (lo, hi) = match bound {
                // the limit and the data both in view
                Some(b) => {
                    let edge = vec![(0.0, -b), (0.0, b)];
                    padded_range(traces.iter().chain(std::iter::once(&edge)))
                }
                None => padded_range(traces.iter()),
            };
            let mut chart = ChartBuilder::on(&sig_area)
                .margin_left(12)
                .margin_right(16)
                .margin_top(6)
                .x_label_area_size(x_area(last && !error))
                .y_label_area_size(80)
                .build_cartesian_2d(x_range.clone(), lo..hi)
                .map_err(draw_err)?;
            for &(t0, t1) in layout.shaded {
                chart
                    .draw_series(std::iter::once(Rectangle::new(
                        [(t0 + layout.t0, lo), (t1 + layout.t0, hi)],
                        RGBColor(228, 228, 228).filled(),
                    )))
                    .map_err(draw_err)?;
            }
            let digits = digits_for(lo, hi);
            let y_tick = move |v: &f64| tick_to(*v, digits);
            let mut mesh = chart.configure_mesh();
            mesh.y_desc(ylabel)
                .x_label_formatter(&|v| tick(*v))
                .y_label_formatter(&y_tick)
                .label_style((FAMILY, 14))
                .axis_desc_style((FAMILY, 16))
                .light_line_style(RGBColor(235, 235, 235));
            if last && !error {
                mesh.x_desc("time [s]");
            }
            mesh.draw().map_err(draw_err)?;
            let px = (hi - lo) / (panel as f64 * if error { 0.62 } else { 1.0 } - 40.0).max(20.0);
            for (k, t) in traces.iter().enumerate() {
                let style = series_style(k, n);
                let s = &series[k].signals;
                // a dense trace (many samples to a pixel column) is drawn as what a line would
                // cover: the band of its per-column extremes — solid where a polyline hatches,
                // and a PNG that compresses (a 1-hour record is a few MB, not tens)
                let dense = s.len() > 4 * plot_w;
                if style.stroke_width > 1 || dense {
                    // a band of the trace's per-column extremes, half the width each side
                    let poly = shift(band(
                        s.channel(c),
                        s.fs(),
                        plot_w,
                        px * style.stroke_width as f64 / 2.0,
                    ));
                    chart
                        .draw_series(std::iter::once(Polygon::new(poly, style.color.filled())))
                        .map_err(draw_err)?;
                } else {
                    chart
                        .draw_series(LineSeries::new(t.iter().copied(), style))
                        .map_err(draw_err)?;
                }
            }
            if let Some(b) = bound {
                for level in [-b, b] {
                    chart
                        .draw_series(DashedLineSeries::new(
                            vec![(x_range.start, level), (x_range.end, level)],
                            10,
                            6,
                            LIMIT.stroke_width(2),
                        ))
                        .map_err(draw_err)?;
                }
            }
            if let Some(ea) = err_area {
                let diffs: Vec<Vec<f64>> = (1..n)
                    .map(|k| {
                        let (a, b) = (first.signals.channel(c), series[k].signals.channel(c));
                        a.iter().zip(b).map(|(x, y)| x - y).collect()
                    })
                    .collect();
                let errs: Vec<Vec<(f64, f64)>> = diffs
                    .iter()
                    .map(|d| shift(envelope(d, first.signals.fs(), plot_w / 2)))
                    .collect();
                let (lo, hi) = padded_range(errs.iter());
                let mut chart = ChartBuilder::on(&ea)
                    .margin_left(12)
                    .margin_right(16)
                    .margin_bottom(8)
                    .x_label_area_size(x_area(last))
                    .y_label_area_size(80)
                    .build_cartesian_2d(x_range.clone(), lo..hi)
                    .map_err(draw_err)?;
                let mut mesh = chart.configure_mesh();
                let what = if n == 2 {
                    "error".to_string()
                } else {
                    format!("{} − each", first.label)
                };
                mesh.y_desc(if unit.is_empty() {
                    what
                } else {
                    format!("{what} [{unit}]")
                })
                .x_label_formatter(&|v| tick(*v))
                .y_label_formatter(&|v| tick(*v))
                .y_labels(5)
                .label_style((FAMILY, 13))
                .axis_desc_style((FAMILY, 15))
                .light_line_style(RGBColor(235, 235, 235));
                if last {
                    mesh.x_desc("time [s]");
                }
                mesh.draw().map_err(draw_err)?;
                let px = (hi - lo) / (panel as f64 * 0.38 - 40.0).max(20.0);
                for (k, (t, d)) in errs.into_iter().zip(diffs).enumerate() {
                    let style = if n == 2 {
                        RGBColor(90, 90, 90).stroke_width(1)
                    } else {
                        series_style(k + 1, n).color.stroke_width(1)
                    };
                    if d.len() > 4 * plot_w {
                        let poly = shift(band(&d, first.signals.fs(), plot_w, px / 2.0));
                        chart
                            .draw_series(std::iter::once(Polygon::new(poly, style.color.filled())))
                            .map_err(draw_err)?;
                    } else {
                        chart
                            .draw_series(LineSeries::new(t, style))
                            .map_err(draw_err)?;
                    }
                }
            }
        }
        root.present().map_err(draw_err)?;
    }
    place(tmp, path, None)?;
    Ok(())
}

/// One panel of a frequency plot: curves over frequency, on a log or linear y axis.
pub struct FreqPanel {
    /// Y axis label.
    pub ylabel: String,
    /// Logarithmic y axis (magnitudes); linear otherwise (coherence).
    pub log: bool,
    /// Labelled curves of (f, value).
    pub curves: Vec<(String, Vec<(f64, f64)>)>,
}

/// The panels of a spectrum picture: one per channel (its name and density unit on the axis,
/// log scale), one curve per labelled spectrum, DC and non-positive densities left out. The
/// spectra must have the same channels and lines.
pub fn spectrum_panels(
    spectra: &[(&str, &crate::dsp::Spectrum)],
) -> Result<Vec<FreqPanel>, ReportError> {
    let Some((first_label, first)) = spectra.first() else {
        return Err(ReportError::Invalid(
            "nothing to plot: no spectrum given".into(),
        ));
    };
    for (l, s) in spectra {
        if s.names.len() != first.names.len() || s.f.len() != first.f.len() {
            return Err(ReportError::Invalid(format!(
                "spectrum `{l}` has {} channels and {} lines but `{first_label}` has {} and {}; \
                 overlaid spectra need the same channels and nfft",
                s.names.len(),
                s.f.len(),
                first.names.len(),
                first.f.len()
            )));
        }
    }
    if first.names.len() > MAX_PANELS {
        return Err(ReportError::Invalid(format!(
            "{} channels do not fit one picture (at most {MAX_PANELS} panels); select the \
             channels before the PSD, e.g. sig.select([0, 1, 2]).psd()",
            first.names.len()
        )));
    }
    Ok((0..first.names.len())
        .map(|c| FreqPanel {
            ylabel: format!("{} [{}]", first.names[c], first.units[c]),
            log: true,
            curves: spectra
                .iter()
                .map(|(l, s)| {
                    (
                        l.to_string(),
                        s.f.iter()
                            .zip(s.channel(c))
                            .skip(1)
                            .map(|(f, v)| (*f, *v))
                            .filter(|(_, v)| *v > 0.0)
                            .collect(),
                    )
                })
                .collect(),
        })
        .collect())
}

/// The panels of an FRF picture: |H| per response, one curve from each drive (DC left out),
/// and the multiple coherence of every response in the last panel.
pub fn frf_panels(frf: &crate::fdomain::Frf) -> Result<Vec<FreqPanel>, ReportError> {
    let (m, p) = (frf.inputs(), frf.outputs());
    let lines = 1..frf.lines();
    let mut panels: Vec<FreqPanel> = (0..p)
        .map(|j| FreqPanel {
            ylabel: format!("|H| {}", frf.outputs[j]),
            log: true,
            curves: (0..m)
                .map(|i| {
                    (
                        format!("from {}", frf.inputs[i]),
                        lines
                            .clone()
                            .map(|k| (frf.f[k], frf.line(k)[j * m + i].norm()))
                            .collect(),
                    )
                })
                .collect(),
        })
        .collect();
    // an FRF read from a file has no spectra, so no coherence to draw
    if frf.has_spectra() {
        let mc = frf
            .multiple_coherence()
            .map_err(|e| ReportError::Invalid(e.to_string()))?;
        panels.push(FreqPanel {
            ylabel: "multiple coherence".into(),
            log: false,
            curves: (0..p)
                .map(|j| {
                    (
                        frf.outputs[j].clone(),
                        lines.clone().map(|k| (frf.f[k], mc[k * p + j])).collect(),
                    )
                })
                .collect(),
        });
    }
    Ok(panels)
}

/// The panel's grid and axis labels, its curves, and its legend.
/// An axis tick at three significant digits: "150", "0.01", "1.5e-6" (plain from 1e-3 to 1e5,
/// scientific beyond), never the float noise of a log axis ("9.999999999e-5").
fn tick(v: f64) -> String {
    tick_to(v, 3)
}

/// The significant digits that tell apart the ticks of an axis from `lo` to `hi` (about ten
/// ticks): 3, or more where the range is narrow against its values (0.6115 … 0.6150 needs 5).
fn digits_for(lo: f64, hi: f64) -> usize {
    let step = (hi - lo).abs() / 10.0;
    let mag = lo.abs().max(hi.abs());
    if !(step > 0.0 && mag.is_finite()) {
        return 3;
    }
    ((mag / step).log10().ceil() as i64 + 1).clamp(3, 9) as usize
}

/// `v` at `digits` significant digits, in plain form from 1e-3 to 1e5.
fn tick_to(v: f64, digits: usize) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let rounded: f64 = format!("{v:.*e}", digits.max(1) - 1).parse().unwrap_or(v);
    if (1e-3..1e5).contains(&rounded.abs()) {
        format!("{rounded}")
    } else {
        format!("{rounded:e}")
    }
}

fn draw_curves<
    'a,
    DB: DrawingBackend + 'a,
    Y: Ranged<ValueType = f64> + plotters::coord::ranged1d::ValueFormatter<f64>,
>(
    chart: &mut ChartContext<'a, DB, Cartesian2d<plotters::coord::types::RangedCoordf64, Y>>,
    p: &FreqPanel,
    xlabel: &str,
) -> Result<(), ReportError> {
    // iterations are whole numbers: one tick each, no fractions between them
    let whole = xlabel == "iteration";
    let span = p
        .curves
        .iter()
        .flat_map(|(_, pts)| pts.iter().map(|q| q.0))
        .fold(0.0f64, f64::max);
    chart
        .configure_mesh()
        .x_desc(xlabel)
        .x_labels(if whole { span as usize + 1 } else { 10 })
        .x_label_formatter(&|v| {
            if !whole {
                tick(*v)
            } else if v.fract() == 0.0 {
                format!("{v:.0}")
            } else {
                String::new()
            }
        })
        .y_desc(p.ylabel.as_str())
        .y_label_formatter(&|v| tick(*v))
        .label_style((FAMILY, 15))
        .axis_desc_style((FAMILY, 17))
        .light_line_style(RGBColor(235, 235, 235))
        .draw()
        .map_err(|e| ReportError::Invalid(format!("drawing failed: {e}")))?;
    let n = p.curves.len();
    for (k, (_, pts)) in p.curves.iter().enumerate() {
        let style = curve_style(k, n);
        let colour = style.color;
        chart
            .draw_series(LineSeries::new(pts.iter().copied(), style))
            .map_err(|e| ReportError::Invalid(format!("drawing failed: {e}")))?;
        // few points (iterations): mark each one
        if pts.len() <= 40 {
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 4, colour.filled())))
                .map_err(|e| ReportError::Invalid(format!("drawing failed: {e}")))?;
        }
    }
    Ok(())
}

/// The look of curve `k` of `n` over frequency: with two or three curves (desired and
/// achieved), the first wide and light under narrower dark ones, as `series_style`; otherwise
/// the palette at one width.
fn curve_style(k: usize, n: usize) -> ShapeStyle {
    if (2..=3).contains(&n) {
        let s = series_style(k, n);
        // a spectrum's corners are gentle: a wide polyline draws without spikes up to 4 px
        ShapeStyle {
            stroke_width: s.stroke_width.min(4),
            ..s
        }
    } else {
        COLOURS[k % COLOURS.len()].stroke_width(2)
    }
}

/// A plot over frequency, one panel under the other (FRF magnitudes, coherences). At least
/// 1400 × 800 px; never replaces an existing file.
pub fn frequency_plot(panels: &[FreqPanel], title: &str, path: &Path) -> Result<(), ReportError> {
    curves(panels, title, "frequency [Hz]", path)
}

/// Curves over any x (`xlabel`), one panel under the other. At least 1400 × 800 px; never
/// replaces an existing file.
pub fn curves(
    panels: &[FreqPanel],
    title: &str,
    xlabel: &str,
    path: &Path,
) -> Result<(), ReportError> {
    if panels.is_empty() || panels.iter().all(|p| p.curves.is_empty()) {
        return Err(ReportError::Invalid(
            "nothing to plot: no curves given".into(),
        ));
    }
    refuse_existing(path)?;
    register_font();
    let width = 1400u32;
    let height = (80 + 300 * panels.len() as u32).max(800);
    let tmp = png_beside(path)?;
    {
        let root = BitMapBackend::new(&tmp, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root
            .titled(title, (FAMILY, 28).into_font())
            .map_err(draw_err)?;
        let areas = root.split_evenly((panels.len(), 1));
        let count = panels.len();
        for (i, (p, area)) in panels.iter().zip(&areas).enumerate() {
            let xlabel = if i + 1 == count { xlabel } else { "" };
            let (strip, area) = area.split_vertically(30);
            let entries: Vec<(String, ShapeStyle)> = p
                .curves
                .iter()
                .enumerate()
                .map(|(k, (label, _))| (label.clone(), curve_style(k, p.curves.len())))
                .collect();
            if entries.len() <= 12 {
                legend_strip(&strip, &entries)?;
            }
            let area = &area;
            let pts = p.curves.iter().flat_map(|c| c.1.iter());
            let (mut f0, mut f1, mut lo, mut hi) = (
                f64::INFINITY,
                f64::NEG_INFINITY,
                f64::INFINITY,
                f64::NEG_INFINITY,
            );
            for (f, v) in pts {
                f0 = f0.min(*f);
                f1 = f1.max(*f);
                if v.is_finite() && (!p.log || *v > 0.0) {
                    lo = lo.min(*v);
                    hi = hi.max(*v);
                }
            }
            if !(f0.is_finite() && f1 > f0) {
                (f0, f1) = (0.0, 1.0);
            }
            if !(lo.is_finite() && hi > lo) {
                (lo, hi) = if p.log { (1e-3, 1.0) } else { (0.0, 1.0) };
            }
            let mut b = ChartBuilder::on(area);
            b.margin(12)
                .x_label_area_size(if xlabel.is_empty() { 28 } else { 48 })
                .y_label_area_size(80);
            if p.log {
                let (lo, hi) = (lo / 1.5, hi * 1.5);
                // labelled ticks within the data on every panel (plotters' own log keys can
                // leave a decade unlabelled and crowd another)
                let mut chart = b
                    .build_cartesian_2d(
                        f0..f1,
                        Keyed {
                            inner: LogCoord::<f64>::from((lo..hi).log_scale()),
                            keys: log_ticks(lo, hi),
                            light: false,
                        },
                    )
                    .map_err(draw_err)?;
                draw_curves(&mut chart, p, xlabel)?;
            } else {
                let pad = (hi - lo) * 0.05;
                let mut chart = b
                    .build_cartesian_2d(f0..f1, (lo - pad)..(hi + pad))
                    .map_err(draw_err)?;
                draw_curves(&mut chart, p, xlabel)?;
            }
        }
        root.present().map_err(draw_err)?;
    }
    place(tmp, path, None)?;
    Ok(())
}

/// Ticks for a log axis over [lo, hi]: 1-2-5 per decade, or 1…9 where that leaves fewer than
/// three inside — always some labelled ticks within the data; over more than four decades the
/// powers of ten only (every second, third … beyond eight, so that at most about eight show).
pub fn log_ticks(lo: f64, hi: f64) -> Vec<f64> {
    if !(lo > 0.0 && hi > lo && lo.is_finite() && hi.is_finite()) {
        return Vec::new();
    }
    let (d0, d1) = (lo.log10().floor() as i32, hi.log10().ceil() as i32);
    if d1 - d0 > 4 {
        let every = ((d1 - d0) as usize).div_ceil(8).max(1);
        return (d0..=d1)
            .filter(|d| d.rem_euclid(every as i32) == 0)
            .map(|d| {
                format!("{:.0e}", 10f64.powi(d))
                    .parse::<f64>()
                    .unwrap_or(0.0)
            })
            .filter(|v| *v >= lo && *v <= hi)
            .collect();
    }
    let pick = |mantissas: &[f64]| -> Vec<f64> {
        (d0..=d1)
            .flat_map(|d| mantissas.iter().map(move |m| m * 10f64.powi(d)))
            .map(|v| format!("{v:.3e}").parse::<f64>().unwrap_or(v))
            .filter(|v| *v >= lo && *v <= hi)
            .collect()
    };
    let coarse = pick(&[1.0, 2.0, 5.0]);
    if coarse.len() >= 3 {
        coarse
    } else {
        pick(&[1.0, 1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0, 8.0, 9.0])
    }
}

/// An axis whose labelled (bold) ticks are exactly `keys`; the light grid is the inner axis'
/// own (`light: false`: none).
struct Keyed<R: Ranged<ValueType = f64>> {
    inner: R,
    keys: Vec<f64>,
    light: bool,
}

impl<R: Ranged<ValueType = f64>> Ranged for Keyed<R> {
    type FormatOption = plotters::coord::ranged1d::DefaultFormatting;
    type ValueType = f64;
    fn map(&self, v: &f64, limit: (i32, i32)) -> i32 {
        self.inner.map(v, limit)
    }
    fn key_points<H: plotters::coord::ranged1d::KeyPointHint>(&self, hint: H) -> Vec<f64> {
        if hint.weight().allow_light_points() {
            if self.light {
                self.inner.key_points(hint)
            } else {
                Vec::new()
            }
        } else {
            self.keys.clone()
        }
    }
    fn range(&self) -> std::ops::Range<f64> {
        self.inner.range()
    }
    fn axis_pixel_range(&self, limit: (i32, i32)) -> std::ops::Range<i32> {
        self.inner.axis_pixel_range(limit)
    }
}

/// What a convergence picture shows.
pub struct Convergence<'a> {
    /// Channel names.
    pub names: &'a [String],
    /// η per iteration per channel, %.
    pub eta: &'a [Vec<f64>],
    /// The iteration each one corrected (None for the linear solution).
    pub from: &'a [Option<usize>],
    /// The target η, % (drawn when positive).
    pub target: f64,
    /// The best iteration (marked).
    pub best: usize,
    /// The level each iteration was played at (1 full; below 1 a cautious start's plays,
    /// labelled with their level under the iteration number); empty: all at full level.
    pub levels: &'a [f64],
}

/// η per channel against iteration on a log axis: integer iteration ticks, labelled log ticks
/// within the data (`log_ticks`), the target as a dashed line, each iteration joined to the one
/// it corrected (a step back of the divergence guard shows as a branch from the earlier
/// iteration, the discarded one drawn hollow), the best iteration ringed, the legend above the
/// plot. At least 1400 × 800 px; never replaces an existing file.
pub fn convergence(c: &Convergence<'_>, title: &str, path: &Path) -> Result<(), ReportError> {
    let n = c.eta.len();
    if n == 0 || c.names.is_empty() {
        return Err(ReportError::Invalid(
            "nothing to plot: no iteration was played".into(),
        ));
    }
    refuse_existing(path)?;
    register_font();
    let floor = 1e-9;
    let (mut lo, mut hi) = (f64::INFINITY, 0.0f64);
    for e in c.eta.iter().flatten() {
        if e.is_finite() {
            lo = lo.min(e.max(floor));
            hi = hi.max(e.max(floor));
        }
    }
    if c.target > 0.0 {
        lo = lo.min(c.target);
        hi = hi.max(c.target);
    }
    if !(lo.is_finite() && hi >= lo) {
        (lo, hi) = (0.1, 10.0);
    }
    let (lo, hi) = (lo / 1.4, hi * 1.4);
    let ticks = log_ticks(lo, hi);
    // iterations that a later one did not continue from because the guard went back past them
    let discarded: Vec<bool> = (0..n)
        .map(|i| (i + 1..n).any(|j| c.from[j].is_some_and(|f| f < i)) && i != c.best)
        .collect();
    let tmp = png_beside(path)?;
    {
        let root = BitMapBackend::new(&tmp, (1400, 800)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root
            .titled(title, (FAMILY, 28).into_font())
            .map_err(draw_err)?;
        let (strip, rest) = root.split_vertically(44);
        let mut entries: Vec<(String, ShapeStyle)> = c
            .names
            .iter()
            .enumerate()
            .map(|(k, name)| (name.clone(), COLOURS[k % COLOURS.len()].stroke_width(3)))
            .collect();
        if c.target > 0.0 {
            entries.push((
                format!("target {} %", tick(c.target)),
                BLACK.stroke_width(1),
            ));
        }
        if c.names.len() <= 12 {
            legend_strip(&strip, &entries)?;
        }
        let x_keys: Vec<f64> = (0..n).map(|i| i as f64).collect();
        let mut chart = ChartBuilder::on(&rest)
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(
                Keyed {
                    inner: plotters::coord::types::RangedCoordf64::from(-0.3..(n as f64 - 0.7)),
                    keys: x_keys,
                    light: false,
                },
                Keyed {
                    inner: LogCoord::<f64>::from((lo..hi).log_scale()),
                    keys: ticks,
                    light: true,
                },
            )
            .map_err(draw_err)?;
        let level_of = |v: f64| {
            c.levels
                .get(v.round().max(0.0) as usize)
                .copied()
                .unwrap_or(1.0)
        };
        let ramped = c.levels.iter().any(|l| *l < 1.0);
        chart
            .configure_mesh()
            .x_desc(if ramped {
                "iteration (the level of the plays below full level in brackets)"
            } else {
                "iteration"
            })
            .y_desc("η [%]")
            .x_label_formatter(&|v| {
                let l = level_of(*v);
                if l < 1.0 {
                    format!("{v:.0} ({} %)", tick(100.0 * l))
                } else {
                    format!("{v:.0}")
                }
            })
            .y_label_formatter(&|v| tick_to(*v, digits_for(lo, hi)))
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 17))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(draw_err)?;
        if c.target > 0.0 {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(-0.3, c.target), (n as f64 - 0.7, c.target)],
                    10,
                    6,
                    BLACK.stroke_width(1),
                ))
                .map_err(draw_err)?;
        }
        for (k, _) in c.names.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let at = |i: usize| {
                (
                    i as f64,
                    c.eta[i].get(k).copied().unwrap_or(f64::NAN).max(floor),
                )
            };
            for j in 1..n {
                let f = c.from[j].unwrap_or(j - 1);
                chart
                    .draw_series(LineSeries::new([at(f), at(j)], colour.stroke_width(2)))
                    .map_err(draw_err)?;
            }
            for (i, &gone) in discarded.iter().enumerate() {
                let style = if gone {
                    colour.stroke_width(2)
                } else {
                    colour.filled()
                };
                chart
                    .draw_series(std::iter::once(Circle::new(at(i), 5, style)))
                    .map_err(draw_err)?;
            }
            chart
                .draw_series(std::iter::once(Circle::new(
                    at(c.best),
                    10,
                    colour.stroke_width(1),
                )))
                .map_err(draw_err)?;
        }
        root.present().map_err(draw_err)?;
    }
    place(tmp, path, None)?;
    Ok(())
}

/// Values against a count — η per play over a durability test, with and without adaptation:
/// one line per series over 1, 2, … (points marked when there are at most 60), a bound drawn
/// dashed, a linear y axis from 0, the legend above the plot. 1400 × 800 px; never replaces an
/// existing file.
pub struct Trend<'a> {
    /// Labelled series, each a value per count.
    pub series: &'a [(String, Vec<f64>)],
    /// The x axis' label ("play").
    pub xlabel: &'a str,
    /// The y axis' label ("largest η [%]").
    pub ylabel: &'a str,
    /// A bound drawn dashed (an acceptance limit), when finite and positive.
    pub bound: f64,
    /// The bound's legend entry ("" for "bound" and its value).
    pub bound_label: &'a str,
}

/// Draws a `Trend` (see there).
pub fn trend(t: &Trend<'_>, title: &str, path: &Path) -> Result<(), ReportError> {
    let n = t.series.iter().map(|(_, v)| v.len()).max().unwrap_or(0);
    if n == 0 {
        return Err(ReportError::Invalid(
            "nothing to plot: the series are empty".into(),
        ));
    }
    if t.series.len() > 12 {
        return Err(ReportError::Invalid(format!(
            "{} series do not read in one picture; give at most 12",
            t.series.len()
        )));
    }
    refuse_existing(path)?;
    register_font();
    let bounded = t.bound.is_finite() && t.bound > 0.0;
    let mut hi = t
        .series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::max);
    if bounded {
        hi = hi.max(t.bound);
    }
    let lo = t
        .series
        .iter()
        .flat_map(|(_, v)| v.iter().copied())
        .filter(|v| v.is_finite())
        .fold(0.0f64, f64::min);
    let hi = if hi - lo > 0.0 {
        hi + 0.08 * (hi - lo)
    } else {
        lo + 1.0
    };
    let tmp = png_beside(path)?;
    {
        let root = BitMapBackend::new(&tmp, (1400, 800)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root
            .titled(title, (FAMILY, 28).into_font())
            .map_err(draw_err)?;
        let (strip, rest) = root.split_vertically(44);
        let mut entries: Vec<(String, ShapeStyle)> = t
            .series
            .iter()
            .enumerate()
            .map(|(k, (label, _))| (label.clone(), COLOURS[k % COLOURS.len()].stroke_width(3)))
            .collect();
        if bounded {
            let label = if t.bound_label.is_empty() {
                format!("bound {}", tick(t.bound))
            } else {
                t.bound_label.to_string()
            };
            entries.push((label, LIMIT.stroke_width(2)));
        }
        legend_strip(&strip, &entries)?;
        let x = 0.5..(n as f64 + 0.5);
        let mut chart = ChartBuilder::on(&rest)
            .margin(16)
            .x_label_area_size(48)
            .y_label_area_size(80)
            .build_cartesian_2d(x.clone(), lo..hi)
            .map_err(draw_err)?;
        chart
            .configure_mesh()
            .x_desc(t.xlabel)
            .y_desc(t.ylabel)
            .x_label_formatter(&|v| format!("{v:.0}"))
            .y_label_formatter(&|v| tick_to(*v, digits_for(lo, hi)))
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 17))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(draw_err)?;
        if bounded {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(x.start, t.bound), (x.end, t.bound)],
                    10,
                    6,
                    LIMIT.stroke_width(2),
                ))
                .map_err(draw_err)?;
        }
        for (k, (_, v)) in t.series.iter().enumerate() {
            let colour = COLOURS[k % COLOURS.len()];
            let pts: Vec<(f64, f64)> = v
                .iter()
                .enumerate()
                .filter(|(_, y)| y.is_finite())
                .map(|(i, y)| ((i + 1) as f64, *y))
                .collect();
            chart
                .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
                .map_err(draw_err)?;
            if n <= 60 {
                chart
                    .draw_series(pts.iter().map(|p| Circle::new(*p, 4, colour.filled())))
                    .map_err(draw_err)?;
            }
        }
        root.present().map_err(draw_err)?;
    }
    place(tmp, path, None)?;
    Ok(())
}

/// One model's poles and zeros for a pole–zero map.
pub struct PoleZero<'a> {
    /// Panel title.
    pub label: &'a str,
    /// Poles (drawn ×).
    pub poles: &'a [crate::linalg::Cplx],
    /// Zeros (drawn ○).
    pub zeros: &'a [crate::linalg::Cplx],
}

/// Pole–zero maps side by side, each with the unit circle (stability boundary of discrete
/// models, sec. 5.3.3) on equal scales, the counts in the caption (no legend over the map). At least 1400 × 800 px; never replaces an existing file.
pub fn pole_zero(maps: &[PoleZero<'_>], title: &str, path: &Path) -> Result<(), ReportError> {
    if maps.is_empty() {
        return Err(ReportError::Invalid(
            "nothing to plot: no models given".into(),
        ));
    }
    refuse_existing(path)?;
    register_font();
    let tmp = png_beside(path)?;
    {
        let width = (700 * maps.len() as u32).max(1400);
        let root = BitMapBackend::new(&tmp, (width, 800)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root
            .titled(title, (FAMILY, 28).into_font())
            .map_err(draw_err)?;
        let areas = root.split_evenly((1, maps.len()));
        for (m, area) in maps.iter().zip(&areas) {
            let r = m
                .poles
                .iter()
                .chain(m.zeros)
                .map(|z| z.re.abs().max(z.im.abs()))
                .filter(|v| v.is_finite())
                .fold(1.0f64, f64::max)
                .min(3.0)
                * 1.15;
            let inside = |z: &&crate::linalg::Cplx| z.re.abs() <= r && z.im.abs() <= r;
            let beyond = |v: &[crate::linalg::Cplx]| v.iter().filter(|z| !inside(z)).count();
            let note = |v: &[crate::linalg::Cplx], what: &str| match beyond(v) {
                0 => format!("{} {what}", v.len()),
                k => format!("{} {what} ({k} beyond the view)", v.len()),
            };
            // equal scales on both axes (the unit circle a circle): the plotting area made
            // square by narrowing the panel
            let (w, h) = area.dim_in_pixel();
            let (w, h) = (w as i32, h as i32);
            // plotting area = panel − label areas (60 left, 44 below) − margins (2 × 16) − caption
            let (plot_w, plot_h) = (w - 60 - 32, h - 44 - 32 - 34);
            let (sx, sy) = if plot_w > plot_h {
                ((plot_w - plot_h) / 2, 0)
            } else {
                (0, (plot_h - plot_w) / 2)
            };
            let area = area.margin(sy, sy, sx, sx);
            let caption = format!(
                "{}: {}, {}",
                m.label,
                note(m.poles, "poles ×"),
                note(m.zeros, "zeros ○")
            );
            let mut chart = ChartBuilder::on(&area)
                .caption(caption, (FAMILY, 18))
                .margin(16)
                .x_label_area_size(44)
                .y_label_area_size(60)
                .build_cartesian_2d(-r..r, -r..r)
                .map_err(draw_err)?;
            chart
                .configure_mesh()
                .x_desc("real")
                .y_desc("imaginary")
                .x_label_formatter(&|v| tick(if v.abs() < 1e-9 { 0.0 } else { *v }))
                .y_label_formatter(&|v| tick(if v.abs() < 1e-9 { 0.0 } else { *v }))
                .label_style((FAMILY, 15))
                .axis_desc_style((FAMILY, 17))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(draw_err)?;
            let circle: Vec<(f64, f64)> = (0..=360)
                .map(|i| {
                    let t = (i as f64).to_radians();
                    (t.cos(), t.sin())
                })
                .collect();
            chart
                .draw_series(LineSeries::new(circle, BLACK.stroke_width(1)))
                .map_err(draw_err)?;
            let (pc, zc) = (COLOURS[1], COLOURS[0]);
            chart
                .draw_series(
                    m.poles
                        .iter()
                        .filter(inside)
                        .map(|z| Cross::new((z.re, z.im), 7, pc.stroke_width(2))),
                )
                .map_err(draw_err)?;
            chart
                .draw_series(
                    m.zeros
                        .iter()
                        .filter(inside)
                        .map(|z| Circle::new((z.re, z.im), 6, zc.stroke_width(2))),
                )
                .map_err(draw_err)?;
        }
        root.present().map_err(draw_err)?;
    }
    place(tmp, path, None)?;
    Ok(())
}

/// A bar chart of one value per label with a dashed reference level (e.g. damage ratio 1), an
/// optional acceptance band shaded behind the bars (bars outside it drawn in the warning colour)
/// and every bar's value written above it. At least 1400 × 800 px; never replaces an existing
/// file.
pub fn bars(
    labels: &[String],
    values: &[f64],
    reference: Option<f64>,
    band: Option<(f64, f64)>,
    title: &str,
    ylabel: &str,
    path: &Path,
) -> Result<(), ReportError> {
    bars_drawn(labels, values, reference, band, None, title, ylabel, path)
}

/// `bars` of which the first `kept` are what was kept (e.g. a model's states among its
/// singular values): those in the main colour, the rest in grey, the legend saying which.
pub fn bars_kept(
    labels: &[String],
    values: &[f64],
    kept: (usize, &str, &str),
    title: &str,
    ylabel: &str,
    path: &Path,
) -> Result<(), ReportError> {
    bars_drawn(labels, values, None, None, Some(kept), title, ylabel, path)
}

#[allow(clippy::too_many_arguments)]
fn bars_drawn(
    labels: &[String],
    values: &[f64],
    reference: Option<f64>,
    band: Option<(f64, f64)>,
    kept: Option<(usize, &str, &str)>,
    title: &str,
    ylabel: &str,
    path: &Path,
) -> Result<(), ReportError> {
    if labels.is_empty() || labels.len() != values.len() {
        return Err(ReportError::Invalid(format!(
            "{} labels for {} values",
            labels.len(),
            values.len()
        )));
    }
    refuse_existing(path)?;
    register_font();
    let finite = |v: f64| if v.is_finite() { v } else { 0.0 };
    let top = values
        .iter()
        .map(|v| finite(*v))
        .chain(reference)
        .chain(band.map(|b| b.1))
        .fold(0.0f64, f64::max)
        .max(1e-12)
        * 1.18;
    let n = labels.len();
    // many bars: narrower, labels turned, values left out past 40
    // kept bars carry their value inside: wider slots
    let per_bar = if kept.is_some() { 64 } else { 40 };
    let width = (1400u32).max(per_bar * n as u32).min(8000);
    let tmp = png_beside(path)?;
    {
        let root = BitMapBackend::new(&tmp, (width, 800)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        // the whole picture, in pixels: turned labels are drawn on it under their bars
        let canvas = root.clone();
        let root = root
            .titled(title, (FAMILY, 28).into_font())
            .map_err(draw_err)?;
        let (strip, rest) = root.split_vertically(40);
        let mut entries = Vec::new();
        if let Some(r) = reference {
            entries.push((format!("reference {}", tick(r)), COLOURS[1].stroke_width(2)));
        }
        if let Some((lo, hi)) = band {
            entries.push((
                format!("acceptance {} … {}", tick(lo), tick(hi)),
                RGBColor(200, 235, 200).stroke_width(12),
            ));
            entries.push(("outside".into(), COLOURS[3].stroke_width(12)));
        }
        const GREY: RGBColor = RGBColor(190, 190, 190);
        if let Some((_, kept_label, rest_label)) = kept {
            entries.push((kept_label.to_string(), COLOURS[0].stroke_width(12)));
            entries.push((rest_label.to_string(), GREY.stroke_width(12)));
        }
        legend_strip(&strip, &entries)?;
        let long = labels.iter().map(|l| l.chars().count()).max().unwrap_or(0);
        let turned = n > 8 && long > 8;
        let mut chart = ChartBuilder::on(&rest)
            .margin(20)
            // turned labels need their length in height (about 8 px a character at 14 px)
            .x_label_area_size(if turned {
                (24 + 8 * long as u32).clamp(80, 320)
            } else {
                60
            })
            .y_label_area_size(80)
            .build_cartesian_2d((0..n.saturating_sub(1)).into_segmented(), 0.0..top)
            .map_err(draw_err)?;
        if let Some((lo, hi)) = band {
            chart
                .draw_series(std::iter::once(Rectangle::new(
                    [
                        (SegmentValue::Exact(0), lo),
                        (SegmentValue::Exact(n), hi.min(top)),
                    ],
                    RGBColor(200, 235, 200).filled(),
                )))
                .map_err(draw_err)?;
        }
        // turned labels are drawn by hand below (the mesh centres its labels on the tick, so a
        // turned one would run up into the plot)
        let names: Vec<String> = if turned {
            vec![String::new(); n]
        } else {
            labels.to_vec()
        };
        let label_style = TextStyle::from((FAMILY, 15).into_font());
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n + 1)
            .x_label_formatter(&move |x| match x {
                SegmentValue::CenterOf(i) => names.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            // both axes' labels first, then the x labels' own style (turned): the later call wins
            .label_style((FAMILY, 15))
            .x_label_style(label_style)
            .y_label_formatter(&|v| tick(*v))
            .y_desc(ylabel)
            .axis_desc_style((FAMILY, 17))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(draw_err)?;
        let outside = |v: f64| band.is_some_and(|(lo, hi)| !(lo..=hi).contains(&v));
        // a gap of 35 % of each bar's slot keeps the bars apart and the band visible
        let slot = (width as f64 - 140.0) / n as f64;
        let gap = (slot * 0.175).round() as u32;
        chart
            .draw_series(values.iter().enumerate().map(|(i, v)| {
                let colour = if kept.is_some_and(|(k, _, _)| i >= k) {
                    GREY
                } else if outside(*v) {
                    COLOURS[3]
                } else {
                    COLOURS[0]
                };
                let mut r = Rectangle::new(
                    [
                        (SegmentValue::Exact(i), 0.0),
                        (SegmentValue::Exact(i + 1), finite(*v)),
                    ],
                    colour.filled(),
                );
                r.set_margin(0, 0, gap, gap);
                r
            }))
            .map_err(draw_err)?;
        if let Some((lo, hi)) = band {
            // the band's edges stay visible across the bars
            for edge in [lo, hi] {
                chart
                    .draw_series(LineSeries::new(
                        vec![
                            (SegmentValue::Exact(0), edge),
                            (SegmentValue::Exact(n), edge),
                        ],
                        RGBColor(60, 160, 60).stroke_width(1),
                    ))
                    .map_err(draw_err)?;
            }
        }
        if let Some(r) = reference {
            chart
                .draw_series(DashedLineSeries::new(
                    vec![(SegmentValue::Exact(0), r), (SegmentValue::Exact(n), r)],
                    8,
                    6,
                    COLOURS[1].stroke_width(2),
                ))
                .map_err(draw_err)?;
        }
        if n <= 40 {
            use plotters::style::text_anchor::{HPos, Pos, VPos};
            // the value inside the top of a tall bar (white), above a short one
            let inside: TextStyle = TextStyle::from((FAMILY, 16).into_font())
                .color(&WHITE)
                .pos(Pos::new(HPos::Center, VPos::Top));
            let above: TextStyle =
                TextStyle::from((FAMILY, 16).into_font()).pos(Pos::new(HPos::Center, VPos::Bottom));
            chart
                .draw_series(values.iter().enumerate().map(|(i, v)| {
                    let text = if v.is_finite() && kept.is_some() {
                        format!("{v:.2}")
                    } else if v.is_finite() {
                        sig3(*v)
                    } else {
                        "–".into()
                    };
                    let y = finite(*v);
                    if y > 0.12 * top {
                        // dark on a grey (not kept) bar, white on a coloured one
                        let style = if kept.is_some_and(|(k, _, _)| i >= k) {
                            inside.color(&BLACK)
                        } else {
                            inside.clone()
                        };
                        Text::new(text, (SegmentValue::CenterOf(i), y - 0.015 * top), style)
                    } else {
                        Text::new(
                            text,
                            (SegmentValue::CenterOf(i), y + 0.01 * top),
                            above.clone(),
                        )
                    }
                }))
                .map_err(draw_err)?;
        }
        if turned {
            // each label turned to run down from under its bar's centre
            let style =
                TextStyle::from((FAMILY, 14).into_font()).transform(FontTransform::Rotate90);
            for (i, l) in labels.iter().enumerate() {
                let (x, y) = chart.backend_coord(&(SegmentValue::CenterOf(i), 0.0));
                canvas
                    .draw(&Text::new(l.clone(), (x + 7, y + 10), style.clone()))
                    .map_err(draw_err)?;
            }
        }
        root.present().map_err(draw_err)?;
    }
    place(tmp, path, None)?;
    Ok(())
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Decodes a PNG: its size and the variance of its grey levels.
    pub(crate) fn decode(p: &Path) -> (u32, u32, f64) {
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        let px = info.color_type.samples();
        let data = &buf[..info.buffer_size()];
        let grey: Vec<f64> = data
            .chunks(px)
            .map(|c| c.iter().take(3).map(|v| *v as f64).sum::<f64>() / 3.0)
            .collect();
        let mean = grey.iter().sum::<f64>() / grey.len() as f64;
        let var = grey.iter().map(|g| (g - mean).powi(2)).sum::<f64>() / grey.len() as f64;
        (info.width, info.height, var)
    }

    #[test]
    fn ticks_read_at_three_significant_digits_or_as_many_as_the_axis_needs() {
        assert_eq!(digits_for(0.6115, 0.615), 5);
        assert_eq!(digits_for(0.0, 1.0), 3);
        assert_eq!(digits_for(-2.0, 2.0), 3);
        assert_eq!(tick_to(0.6115, digits_for(0.6115, 0.615)), "0.6115");
        assert_eq!(tick_to(0.6115, 3), "0.612");
        assert_eq!(tick(9.999999999e-5), "1e-4");
        assert_eq!(tick(1.5e-6), "1.5e-6");
        assert_eq!(tick(0.01), "0.01");
        assert_eq!(tick(150.0), "150");
        assert_eq!(tick(-0.5), "-0.5");
        assert_eq!(tick(123456.0), "1.23e5");
        assert_eq!(tick(0.0), "0");
    }

    /// Pixels of exactly `colour` in a decoded PNG.
    pub(crate) fn count_colour(p: &Path, colour: RGBColor) -> usize {
        let dec = png::Decoder::new(std::io::BufReader::new(std::fs::File::open(p).unwrap()));
        let mut r = dec.read_info().unwrap();
        let mut buf = vec![0; r.output_buffer_size()];
        let info = r.next_frame(&mut buf).unwrap();
        let px = info.color_type.samples();
        buf[..info.buffer_size()]
            .chunks(px)
            .filter(|c| c[0] == colour.0 && c[1] == colour.1 && c[2] == colour.2)
            .count()
    }

    #[test]
    fn the_desired_stays_visible_where_the_achieved_agrees_with_it() {
        let d = tempfile::tempdir().unwrap();
        let a = Signals::from_channels(
            100.0,
            vec![(0..3000).map(|i| (i as f64 * 0.07).sin() * 50.0).collect()],
            None,
        )
        .unwrap();
        let b = a.clone();
        for (name, error) in [("plain.png", false), ("error.png", true)] {
            let p = d.path().join(name);
            time_history_with(
                &[
                    Series {
                        label: "desired",
                        signals: &a,
                    },
                    Series {
                        label: "achieved",
                        signals: &b,
                    },
                ],
                "identical",
                &p,
                &TimeLayout {
                    t0: 0.0,
                    error,
                    bounds: &[],
                    shaded: &[],
                },
            )
            .unwrap();
            // the achieved line lies exactly on the desired one: the desired's band still shows
            // on both sides of it along the whole record (thousands of pixels; the legend's
            // sample alone is 216, and a desired drawn as a line under the achieved one showed
            // nothing else)
            let visible = count_colour(&p, REFERENCE);
            assert!(
                visible > 3000,
                "{name}: {visible} pixels of the desired colour"
            );
        }
        // a zoom keeps the record's time axis, and too many channels are refused with the fix
        let many = Signals::zeros(100.0, MAX_PANELS + 1, 10).unwrap();
        let e = time_history(
            &[Series {
                label: "x",
                signals: &many,
            }],
            "t",
            &d.path().join("many.png"),
        )
        .unwrap_err()
        .to_string();
        assert!(e.contains("select the channels"), "{e}");
    }

    #[test]
    fn a_long_record_is_drawn_as_the_band_a_line_would_cover() {
        // 2e5 samples of noise on 1290 pixel columns: the trace's extremes per column, filled
        let d = tempfile::tempdir().unwrap();
        let mut lcg = 12345u64;
        let x: Vec<f64> = (0..200_000)
            .map(|_| {
                lcg = lcg
                    .wrapping_mul(6364136223846793005)
                    .wrapping_add(1442695040888963407);
                (lcg >> 11) as f64 / (1u64 << 53) as f64 - 0.5
            })
            .collect();
        let s = Signals::from_channels(100.0, vec![x], None).unwrap();
        let p = d.path().join("long.png");
        time_history(
            &[Series {
                label: "x",
                signals: &s,
            }],
            "long",
            &p,
        )
        .unwrap();
        // solid in the series' colour over most of the panel (a polyline hatches: its pixels are
        // mostly blends), and a small file
        let solid = count_colour(&p, RGBColor(25, 75, 150));
        assert!(solid > 400_000, "{solid} pixels");
        let bytes = std::fs::metadata(&p).unwrap().len();
        assert!(bytes < 200_000, "{bytes} bytes");
    }

    #[test]
    fn a_trend_draws_every_series_and_its_bound() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("t.png");
        let series = vec![
            (
                "without".to_string(),
                (0..88).map(|i| i as f64 * 0.35).collect(),
            ),
            (
                "with".to_string(),
                (0..88).map(|i| 1.0 + (i % 9) as f64 * 0.3).collect(),
            ),
        ];
        let t = Trend {
            series: &series,
            xlabel: "play",
            ylabel: "largest η [%]",
            bound: 5.0,
            bound_label: "acceptance 5 %",
        };
        trend(&t, "drift", &p).unwrap();
        for colour in [COLOURS[0], COLOURS[1], LIMIT] {
            assert!(count_colour(&p, colour) > 200, "{colour:?}");
        }
        // never over a file, never an empty picture
        assert!(trend(&t, "drift", &p).is_err());
        let none: Vec<(String, Vec<f64>)> = vec![("x".into(), Vec::new())];
        let e = Trend { series: &none, ..t };
        assert!(trend(&e, "", &d.path().join("e.png")).is_err());
    }

    #[test]
    fn log_ticks_always_label_the_data_range() {
        // vehicle4's η 1.5…7.6 %: 1-2-5 gives 2 and 5, too few, so 1…9 fill in
        assert_eq!(log_ticks(1.5, 7.6), vec![1.5, 2.0, 3.0, 4.0, 5.0, 6.0, 7.0]);
        assert_eq!(
            log_ticks(0.3, 80.0),
            vec![0.5, 1.0, 2.0, 5.0, 10.0, 20.0, 50.0]
        );
        assert!(log_ticks(0.0, 1.0).is_empty());
        // a PSD over ten decades: powers of ten, every second one, all inside
        assert_eq!(log_ticks(3e-9, 2e2), vec![1e-8, 1e-6, 1e-4, 1e-2, 1.0, 1e2]);
        assert_eq!(log_ticks(2e-5, 3e-1), vec![1e-4, 1e-3, 1e-2, 1e-1]);
    }

    #[test]
    fn numbers_read_at_significant_digits() {
        assert_eq!(sig3(0.7148377827889717), "0.715");
        assert_eq!(sig3(0.0000000000016237614281431027), "1.62e-12");
        assert_eq!(sig3(2.0), "2.00");
        assert_eq!(sig3(250.0), "250");
        assert_eq!(sig3(100000.0), "1.00e5");
        assert_eq!(sig3(-5.849), "-5.85");
        assert_eq!(sig(0.99987, 4), "0.9999");
        assert_eq!(sig3(f64::INFINITY), "∞");
    }

    #[test]
    fn a_convergence_picture_with_a_step_back() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("c.png");
        let names = vec!["a".to_string(), "b".to_string()];
        let eta = vec![
            vec![7.6, 5.0],
            vec![3.0, 2.0],
            vec![4.0, 2.6],
            vec![1.5, 1.2],
        ];
        let from = vec![None, Some(0), Some(1), Some(1)];
        convergence(
            &Convergence {
                names: &names,
                eta: &eta,
                from: &from,
                target: 2.0,
                best: 3,
                levels: &[0.25, 0.5, 1.0, 1.0],
            },
            "c",
            &p,
        )
        .unwrap();
        let (w, h, var) = decode(&p);
        assert_eq!((w, h), (1400, 800));
        assert!(var > 50.0);
        assert!(convergence(
            &Convergence {
                names: &names,
                eta: &[],
                from: &[],
                target: 0.0,
                best: 0,
                levels: &[],
            },
            "c",
            &d.path().join("e.png")
        )
        .is_err());
    }

    #[test]
    fn envelope_keeps_extremes() {
        let x: Vec<f64> = (0..100_000).map(|i| ((i as f64) * 0.01).sin()).collect();
        let mut y = x.clone();
        y[54_321] = 7.0;
        let e = envelope(&y, 1000.0, 500);
        assert!(e.len() <= 1000);
        assert!(e.iter().any(|p| p.1 == 7.0));
        assert_eq!(envelope(&x[..10], 1.0, 500).len(), 10);
    }

    #[test]
    fn draws_a_png_that_is_not_blank() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("plot.png");
        let a = Signals::from_channels(
            100.0,
            vec![
                (0..500).map(|i| (i as f64 * 0.1).sin()).collect(),
                (0..500).map(|i| (i as f64 * 0.05).cos()).collect(),
            ],
            None,
        )
        .unwrap();
        let b = a.scale(0.5).unwrap();
        time_history(
            &[
                Series {
                    label: "desired",
                    signals: &a,
                },
                Series {
                    label: "achieved",
                    signals: &b,
                },
            ],
            "test",
            &p,
        )
        .unwrap();
        let (w, h, var) = decode(&p);
        assert_eq!((w, h), (1400, 800));
        // white paper with black text and coloured lines: a blank picture has variance 0, one
        // with only a frame and axis text well under 50
        assert!(var > 50.0, "the plot looks blank: grey variance {var}");
        // no second write over it
        assert!(time_history(
            &[Series {
                label: "a",
                signals: &a
            }],
            "t",
            &p
        )
        .is_err());
        assert_eq!(std::fs::read_dir(d.path()).unwrap().count(), 1);
    }
}
