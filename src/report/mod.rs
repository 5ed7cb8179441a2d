//! PNG reports drawn with plotters: pure functions from core results to picture files, in one
//! consistent style, with the bundled DejaVu Sans font (no system fonts needed). Files are drawn
//! under a temporary name and moved into place without replacing anything.

pub mod summary;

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

fn draw_err<E: std::error::Error>(e: E) -> ReportError {
    ReportError::Invalid(format!("drawing failed: {e}"))
}

/// Time histories, one panel per channel, the series overlaid (e.g. desired and achieved), with the
/// channel name and unit on each panel. At least 1400 × 800 px.
pub fn time_history(series: &[Series<'_>], title: &str, path: &Path) -> Result<(), ReportError> {
    let first = series
        .first()
        .ok_or_else(|| ReportError::Invalid("nothing to plot: no series given".into()))?;
    let ch = first.signals.channels();
    if ch == 0 {
        return Err(ReportError::Invalid(
            "nothing to plot: the signals have no channels".into(),
        ));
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
    refuse_existing(path)?;
    register_font();
    let width = 1400u32;
    let panel = 260u32;
    let height = (80 + panel * ch as u32).max(800);
    let tmp = png_beside(path)?;
    {
        let root = BitMapBackend::new(&tmp, (width, height)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root
            .titled(title, (FAMILY, 28).into_font())
            .map_err(draw_err)?;
        let panels = root.split_evenly((ch, 1));
        let t_end = series
            .iter()
            .map(|s| s.signals.duration())
            .fold(0.0f64, f64::max)
            .max(1e-12);
        for (c, area) in panels.iter().enumerate() {
            let (mut lo, mut hi) = (f64::INFINITY, f64::NEG_INFINITY);
            let traces: Vec<Vec<(f64, f64)>> = series
                .iter()
                .map(|s| envelope(s.signals.channel(c), s.signals.fs(), 2000))
                .collect();
            for t in &traces {
                for (_, v) in t {
                    lo = lo.min(*v);
                    hi = hi.max(*v);
                }
            }
            if !lo.is_finite() {
                (lo, hi) = (-1.0, 1.0);
            }
            let pad = ((hi - lo) * 0.08).max(1e-12 * hi.abs().max(1.0));
            let (lo, hi) = if hi - lo < 1e-300 {
                (lo - 1.0, hi + 1.0)
            } else {
                (lo - pad, hi + pad)
            };
            let name = &first.signals.names()[c];
            let unit = &first.signals.units()[c];
            let ylabel = if unit.is_empty() {
                name.clone()
            } else {
                format!("{name} [{unit}]")
            };
            let mut chart = ChartBuilder::on(area)
                .margin(12)
                .x_label_area_size(48)
                .y_label_area_size(80)
                .build_cartesian_2d(0.0..t_end, lo..hi)
                .map_err(draw_err)?;
            chart
                .configure_mesh()
                .x_desc("time [s]")
                .y_desc(ylabel)
                .label_style((FAMILY, 15))
                .axis_desc_style((FAMILY, 17))
                .light_line_style(RGBColor(235, 235, 235))
                .draw()
                .map_err(draw_err)?;
            for (k, (t, s)) in traces.into_iter().zip(series).enumerate() {
                let colour = COLOURS[k % COLOURS.len()];
                let drawn = chart
                    .draw_series(LineSeries::new(t, colour.stroke_width(1)))
                    .map_err(draw_err)?;
                if series.len() > 1 {
                    drawn.label(s.label).legend(move |(x, y)| {
                        PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
                    });
                }
            }
            if series.len() > 1 {
                legend_box(&mut chart, 15)?;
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

/// The panel's grid and axis labels, its curves, and its legend.
/// An axis tick at three significant digits: "150", "0.01", "1.5e-6" (plain from 1e-3 to 1e5,
/// scientific beyond), never the float noise of a log axis ("9.999999999e-5").
fn tick(v: f64) -> String {
    if v == 0.0 || !v.is_finite() {
        return format!("{v}");
    }
    let rounded: f64 = format!("{v:.2e}").parse().unwrap_or(v);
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
    for (k, (label, pts)) in p.curves.iter().enumerate() {
        let colour = COLOURS[k % COLOURS.len()];
        let drawn = chart
            .draw_series(LineSeries::new(pts.iter().copied(), colour.stroke_width(2)))
            .map_err(|e| ReportError::Invalid(format!("drawing failed: {e}")))?;
        drawn.label(label.as_str()).legend(move |(x, y)| {
            PathElement::new(vec![(x, y), (x + 24, y)], colour.stroke_width(3))
        });
        // few points (iterations): mark each one
        if pts.len() <= 40 {
            chart
                .draw_series(pts.iter().map(|p| Circle::new(*p, 4, colour.filled())))
                .map_err(|e| ReportError::Invalid(format!("drawing failed: {e}")))?;
        }
    }
    legend_box(chart, 14)
}

/// The legend of every labelled series, in the report's one style.
fn legend_box<'a, DB: DrawingBackend + 'a, CT: CoordTranslate>(
    chart: &mut ChartContext<'a, DB, CT>,
    size: u32,
) -> Result<(), ReportError> {
    chart
        .configure_series_labels()
        .background_style(WHITE.mix(0.85))
        .border_style(BLACK)
        .label_font((FAMILY, size))
        .draw()
        .map_err(|e| ReportError::Invalid(format!("drawing failed: {e}")))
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
        for (p, area) in panels.iter().zip(&areas) {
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
            b.margin(12).x_label_area_size(48).y_label_area_size(80);
            if p.log {
                let (lo, hi) = (lo / 1.5, hi * 1.5);
                let mut chart = b
                    .build_cartesian_2d(f0..f1, (lo..hi).log_scale())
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
/// models, sec. 5.3.3). At least 1400 × 800 px; never replaces an existing file.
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
            let mut chart = ChartBuilder::on(area)
                .caption(m.label, (FAMILY, 20))
                .margin(16)
                .x_label_area_size(44)
                .y_label_area_size(60)
                .build_cartesian_2d(-r..r, -r..r)
                .map_err(draw_err)?;
            chart
                .configure_mesh()
                .x_desc("real")
                .y_desc("imaginary")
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
                .map_err(draw_err)?
                .label("unit circle")
                .legend(|(x, y)| PathElement::new(vec![(x, y), (x + 24, y)], BLACK));
            let (pc, zc) = (COLOURS[1], COLOURS[0]);
            chart
                .draw_series(
                    m.poles
                        .iter()
                        .filter(inside)
                        .map(|z| Cross::new((z.re, z.im), 7, pc.stroke_width(2))),
                )
                .map_err(draw_err)?
                .label(note(m.poles, "poles"))
                .legend(move |(x, y)| Cross::new((x + 12, y), 6, pc.stroke_width(2)));
            chart
                .draw_series(
                    m.zeros
                        .iter()
                        .filter(inside)
                        .map(|z| Circle::new((z.re, z.im), 6, zc.stroke_width(2))),
                )
                .map_err(draw_err)?
                .label(note(m.zeros, "zeros"))
                .legend(move |(x, y)| Circle::new((x + 12, y), 5, zc.stroke_width(2)));
            legend_box(&mut chart, 14)?;
        }
        root.present().map_err(draw_err)?;
    }
    place(tmp, path, None)?;
    Ok(())
}

/// A bar chart of one value per label with a dashed reference level (e.g. damage ratio 1). At
/// least 1400 × 800 px; never replaces an existing file.
pub fn bars(
    labels: &[String],
    values: &[f64],
    reference: Option<f64>,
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
        .fold(0.0f64, f64::max)
        .max(1e-12)
        * 1.15;
    let tmp = png_beside(path)?;
    {
        let root = BitMapBackend::new(&tmp, (1400, 800)).into_drawing_area();
        root.fill(&WHITE).map_err(draw_err)?;
        let root = root
            .titled(title, (FAMILY, 28).into_font())
            .map_err(draw_err)?;
        let n = labels.len();
        let mut chart = ChartBuilder::on(&root)
            .margin(20)
            .x_label_area_size(60)
            .y_label_area_size(80)
            .build_cartesian_2d((0..n.saturating_sub(1)).into_segmented(), 0.0..top)
            .map_err(draw_err)?;
        let names = labels.to_vec();
        chart
            .configure_mesh()
            .disable_x_mesh()
            .x_labels(n + 1)
            .x_label_formatter(&move |x| match x {
                SegmentValue::CenterOf(i) => names.get(*i).cloned().unwrap_or_default(),
                _ => String::new(),
            })
            .y_desc(ylabel)
            .label_style((FAMILY, 15))
            .axis_desc_style((FAMILY, 17))
            .light_line_style(RGBColor(235, 235, 235))
            .draw()
            .map_err(draw_err)?;
        chart
            .draw_series(values.iter().enumerate().map(|(i, v)| {
                let mut r = Rectangle::new(
                    [
                        (SegmentValue::Exact(i), 0.0),
                        (SegmentValue::Exact(i + 1), finite(*v)),
                    ],
                    COLOURS[0].filled(),
                );
                r.set_margin(0, 0, 30, 30);
                r
            }))
            .map_err(draw_err)?;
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
    fn ticks_read_at_three_significant_digits() {
        assert_eq!(tick(9.999999999e-5), "1e-4");
        assert_eq!(tick(1.5e-6), "1.5e-6");
        assert_eq!(tick(0.01), "0.01");
        assert_eq!(tick(150.0), "150");
        assert_eq!(tick(-0.5), "-0.5");
        assert_eq!(tick(123456.0), "1.23e5");
        assert_eq!(tick(0.0), "0");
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
