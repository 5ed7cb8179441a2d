//! The campaign report: every picture a durability engineer looks at after a drive iteration,
//! and a `report.md` that tabulates η per channel per iteration, the accuracy and damage metrics
//! of the best iteration, the model and the inversion choice with its trace, and links every
//! picture. Nothing already in the folder is replaced.

use super::{
    bars, curves, frequency_plot, pole_zero, time_history, time_history_with, PoleZero,
    ReportError, Series, TimeLayout,
};
use crate::dsp::psd;
use crate::invert::{Inverse, Realisation};
use crate::iterate::History;
use crate::linalg::Cplx;
use crate::metrics;
use crate::rig::limits::Limits;
use crate::signal::Signals;
use std::fmt::Write as _;
use std::path::{Path, PathBuf};

/// The identified model as the report shows it.
pub struct ModelSummary {
    /// One line: kind, channels, orders, states.
    pub description: String,
    /// Its poles.
    pub poles: Vec<Cplx>,
    /// Its transmission zeros.
    pub zeros: Vec<Cplx>,
}

/// What goes into a report.
pub struct ReportInput<'a> {
    /// Title of the pictures and the page.
    pub title: &'a str,
    /// The iteration.
    pub history: &'a History,
    /// The inverse that drove it.
    pub inverse: Option<&'a Inverse>,
    /// The model it was made from.
    pub model: Option<ModelSummary>,
    /// The identification drives and responses.
    pub identification: Option<(&'a Signals, &'a Signals)>,
    /// Basquin exponent of the damage ratios.
    pub b: f64,
    /// The damage ratios' acceptance band (shaded on the bars).
    pub damage_band: Option<(f64, f64)>,
    /// The acceptance verdict: passed, and the lines saying why.
    pub verdict: Option<(bool, Vec<String>)>,
    /// Every set of drive limits that guarded the plays (the rig's, the iteration's): the
    /// tightest of each is drawn on the final drive and tabulated against it.
    pub drive_limits: Vec<Limits>,
}

/// The files written.
#[derive(Debug, Clone, PartialEq)]
pub struct Written {
    /// Every PNG, in the order report.md shows them.
    pub pictures: Vec<PathBuf>,
    /// report.md.
    pub markdown: PathBuf,
}

fn sub(a: &Signals, b: &Signals) -> Result<Signals, ReportError> {
    a.sub(b).map_err(ReportError::from)
}

/// The sample of the largest error relative to each channel's desired RMS.
fn largest_error(desired: &Signals, err: &Signals) -> usize {
    let mut best = (0usize, -1.0f64);
    for (d, e) in desired.iter_channels().zip(err.iter_channels()) {
        let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len().max(1) as f64)
            .sqrt()
            .max(1e-300);
        for (i, v) in e.iter().enumerate() {
            if v.abs() / rms > best.1 {
                best = (i, v.abs() / rms);
            }
        }
    }
    best.0
}

/// The channel whose error at sample `at`, relative to its desired RMS, is the largest.
fn largest_error_channel(desired: &Signals, err: &Signals, at: usize) -> usize {
    let mut best = (0usize, -1.0f64);
    for (c, (d, e)) in desired.iter_channels().zip(err.iter_channels()).enumerate() {
        let rms = (d.iter().map(|v| v * v).sum::<f64>() / d.len().max(1) as f64).sqrt();
        let r = e.get(at).map_or(0.0, |v| v.abs()) / rms.max(1e-300);
        if r > best.1 {
            best = (c, r);
        }
    }
    best.0
}

/// A time in seconds to the hundredth.
fn secs(v: f64) -> String {
    format!("{v:.2}")
}

/// A number for people: three significant digits (`super::sig3`).
fn fmt(v: f64) -> String {
    super::sig3(v)
}

/// `dir/report.md`, after checking that `dir` exists and holds no report yet.
fn report_md(dir: &Path) -> Result<PathBuf, ReportError> {
    if !dir.is_dir() {
        return Err(ReportError::Invalid(format!(
            "the report folder `{}` does not exist; create it first",
            dir.display()
        )));
    }
    let md_path = dir.join("report.md");
    super::refuse_existing(&md_path)?;
    Ok(md_path)
}

/// Draws every picture into `dir` (which must exist) and writes `dir/report.md`.
pub fn write(input: &ReportInput<'_>, dir: &Path) -> Result<Written, ReportError> {
    let md_path = report_md(dir)?;
    let h = input.history;
    let (Some(best), Some(achieved)) = (h.iterations.get(h.best), h.best_response()) else {
        return Err(ReportError::Invalid(format!(
            "no drive was played, so there is nothing to report ({})",
            h.stopped
                .as_deref()
                .unwrap_or("the iteration stopped before its first play")
        )));
    };
    let mut p = Pictures {
        input,
        dir,
        achieved,
        // (an O(1) stand-in: achieved − desired is made once the drive is drawn)
        error: achieved.clone(),
        best_label: format!("achieved (iteration {})", h.best),
        list: Vec::new(),
    };
    // progress per picture, told once the report has taken a second (ten at lab size)
    type Drawn = (Vec<f64>, Vec<DriveUse>, Vec<f64>);
    let ratios = crate::progress::labelled("report", || -> Result<Drawn, ReportError> {
        const STEPS: usize = 10;
        let step = |k| crate::progress::step(k, STEPS);
        // the drive first: it is read back from its file, and at lab size one more record
        // beside desired, achieved and their error would be a fourth in memory at once
        let usage = p.drive()?;
        let drive_picture = p.list.pop();
        p.error = sub(achieved, &h.desired)?;
        step(1);
        p.overlay()?;
        p.zoom()?;
        step(2);
        p.convergence()?;
        step(3);
        let outside = p.psd()?;
        step(4);
        p.poles()?;
        step(5);
        p.model_fit()?;
        step(6);
        let ratios = p.damage()?;
        step(7);
        // shown after the damage ratios
        p.list.extend(drive_picture);
        step(8);
        p.frf()?;
        step(9);
        p.identification()?;
        step(STEPS);
        Ok((ratios, usage, outside))
    })?;
    let (ratios, usage, outside) = ratios;
    let md = markdown(input, best, achieved, &ratios, &usage, &outside, &p.list);
    crate::io::write_atomic(&md_path, None, |w| Ok(w.write_all(md.as_bytes())?))?;
    Ok(Written {
        pictures: p.list.into_iter().map(|(_, p)| p).collect(),
        markdown: md_path,
    })
}

/// What the report of a campaign that stopped before its iteration played shows: the step that
/// failed and why, the rig, the identification data and the model, when there are.
pub struct PartialInput<'a> {
    /// Title of the pictures and the page.
    pub title: &'a str,
    /// The rig's one-line description.
    pub rig: &'a str,
    /// The step that failed ("the identification").
    pub step: &'a str,
    /// Its error, or why nothing was played.
    pub why: &'a str,
    /// The identified model, if the campaign got that far.
    pub model: Option<ModelSummary>,
    /// The identification drives and responses, if they were played.
    pub identification: Option<(&'a Signals, &'a Signals)>,
}

/// The report of a campaign that stopped early (`PartialInput`): `dir/report.md` with the step
/// that failed and its message, and the pictures of what there is — the identification drives
/// and responses, the model's poles and zeros. Nothing already in the folder is replaced.
pub fn write_partial(input: &PartialInput<'_>, dir: &Path) -> Result<Written, ReportError> {
    let md_path = report_md(dir)?;
    let title = input.title;
    let mut pictures: Vec<(String, PathBuf)> = Vec::new();
    if let Some((u, y)) = input.identification {
        identification_pictures(title, dir, u, y, &mut pictures)?;
    }
    if let Some(m) = &input.model {
        let p = dir.join("poles.png");
        pole_zero(
            &[PoleZero {
                label: "model",
                poles: &m.poles,
                zeros: &m.zeros,
            }],
            &format!("{title}: poles and zeros of the model"),
            &p,
        )?;
        pictures.push(("Poles (×) and zeros (○) of the model".into(), p));
    }
    let mut md = String::new();
    let _ = writeln!(md, "# {title}\n");
    let _ = writeln!(
        md,
        "**Stopped at {}**, before a drive of the iteration was played: {}\n",
        input.step,
        input.why.trim()
    );
    let _ = writeln!(md, "Rig: {}\n", input.rig);
    if let Some((u, _)) = input.identification {
        let _ = writeln!(
            md,
            "The identification played {} drives of {} s at {} Hz.\n",
            u.channels(),
            fmt(u.duration()),
            fmt(u.fs())
        );
    }
    if let Some(m) = &input.model {
        let _ = writeln!(md, "## Model\n\n{}\n", m.description);
    }
    if !pictures.is_empty() {
        picture_section(&mut md, &pictures);
    }
    crate::io::write_atomic(&md_path, None, |w| Ok(w.write_all(md.as_bytes())?))?;
    Ok(Written {
        pictures: pictures.into_iter().map(|(_, p)| p).collect(),
        markdown: md_path,
    })
}

/// How much of its limits one actuator's final drive uses.
struct DriveUse {
    name: String,
    unit: String,
    /// (value, limit): peak |x|, RMS, peak |dx/dt| per second.
    peak: (f64, Option<f64>),
    rms: (f64, Option<f64>),
    rate: (f64, Option<f64>),
}

/// Per-channel limit values (`None` where the channel has none).
fn limit_values(v: &Option<Vec<f64>>, channels: usize) -> Vec<Option<f64>> {
    match v
        .as_ref()
        .and_then(|v| crate::signal::per_channel(v, channels, "limits", "channel").ok())
    {
        Some(v) => v
            .into_iter()
            .map(|x| Some(x).filter(|x| x.is_finite()))
            .collect(),
        None => vec![None; channels],
    }
}

/// The final drive's peak, RMS and rate per actuator beside the limits.
fn drive_use(drive: &Signals, limits: Option<&Limits>) -> Vec<DriveUse> {
    let ch = drive.channels();
    let none = Limits::default();
    let l = limits.unwrap_or(&none);
    let (peak, rms, rate) = (
        limit_values(&l.peak, ch),
        limit_values(&l.rms, ch),
        limit_values(&l.rate, ch),
    );
    drive
        .iter_channels()
        .enumerate()
        .map(|(c, x)| {
            let p = x.iter().fold(0.0f64, |a, v| a.max(v.abs()));
            let r = (x.iter().map(|v| v * v).sum::<f64>() / x.len().max(1) as f64).sqrt();
            let d = x.windows(2).fold(0.0f64, |a, w| a.max((w[1] - w[0]).abs())) * drive.fs();
            DriveUse {
                name: drive.names()[c].clone(),
                unit: drive.units()[c].clone(),
                peak: (p, peak[c]),
                rms: (r, rms[c]),
                rate: (d, rate[c]),
            }
        })
        .collect()
}

/// The pictures of one report, one function each, drawn into `dir` and listed with their
/// captions in `list`.
struct Pictures<'a> {
    input: &'a ReportInput<'a>,
    dir: &'a Path,
    /// The best iteration's response.
    achieved: &'a Signals,
    /// achieved − desired.
    error: Signals,
    best_label: String,
    list: Vec<(String, PathBuf)>,
}

/// Everything a picture is drawn from, borrowed at once (and the list it adds itself to).
struct Parts<'p> {
    input: &'p ReportInput<'p>,
    h: &'p History,
    desired: &'p Signals,
    title: &'p str,
    dir: &'p Path,
    achieved: &'p Signals,
    error: &'p Signals,
    best_label: &'p str,
    pictures: &'p mut Vec<(String, PathBuf)>,
}

impl Pictures<'_> {
    fn parts(&mut self) -> Parts<'_> {
        let input = self.input;
        Parts {
            input,
            h: input.history,
            desired: &input.history.desired,
            title: input.title,
            dir: self.dir,
            achieved: self.achieved,
            error: &self.error,
            best_label: &self.best_label,
            pictures: &mut self.list,
        }
    }

    /// The whole record: desired and achieved responses with the error.
    fn overlay(&mut self) -> Result<(), ReportError> {
        let Parts {
            desired,
            title,
            dir,
            achieved,
            best_label,
            pictures,
            ..
        } = self.parts();
        let p = dir.join("desired_vs_achieved.png");
        time_history_with(
            &[
                Series {
                    label: "desired",
                    signals: desired,
                },
                Series {
                    label: best_label,
                    signals: achieved,
                },
            ],
            &format!("{title}: desired and achieved responses"),
            &p,
            &TimeLayout {
                t0: 0.0,
                error: true,
                bounds: &[],
                shaded: &[],
            },
        )?;
        pictures.push((
            "Desired and achieved responses, the error under each on its own scale".into(),
            p,
        ));
        Ok(())
    }

    /// A zoom around the largest error (one second each side).
    fn zoom(&mut self) -> Result<(), ReportError> {
        let Parts {
            desired,
            title,
            dir,
            achieved,
            error,
            best_label,
            pictures,
            ..
        } = self.parts();
        let at = largest_error(desired, error);
        let half = ((desired.fs() * 1.0).round() as usize).clamp(32, desired.len().max(1));
        let (i0, i1) = (at.saturating_sub(half), (at + half).min(desired.len()));
        if i1 > i0 + 1 {
            let cut = |s: &Signals| s.slice_samples(i0, i1).map_err(ReportError::from);
            let (d, a) = (cut(desired)?, cut(achieved)?);
            let p = dir.join("largest_error_zoom.png");
            let (t0, t1, at_t) = (
                i0 as f64 / desired.fs(),
                i1 as f64 / desired.fs(),
                at as f64 / desired.fs(),
            );
            let worst = largest_error_channel(desired, error, at);
            time_history_with(
                &[
                    Series {
                        label: "desired",
                        signals: &d,
                    },
                    Series {
                        label: best_label,
                        signals: &a,
                    },
                ],
                &format!(
                    "{title}: around the largest error, {} at {} s",
                    desired.names()[worst],
                    secs(at_t)
                ),
                &p,
                &TimeLayout {
                    t0,
                    error: true,
                    bounds: &[],
                    shaded: &[],
                },
            )?;
            pictures.push((
                format!(
                    "Zoom around the largest error ({} at {} s; {} … {} s)",
                    desired.names()[worst],
                    secs(at_t),
                    secs(t0),
                    secs(t1)
                ),
                p,
            ));
        }
        Ok(())
    }

    /// η per channel against iteration.
    fn convergence(&mut self) -> Result<(), ReportError> {
        let Parts {
            h,
            desired,
            title,
            dir,
            pictures,
            ..
        } = self.parts();
        let p = dir.join("convergence.png");
        let eta: Vec<Vec<f64>> = h.iterations.iter().map(|it| it.eta.clone()).collect();
        let from: Vec<Option<usize>> = h.iterations.iter().map(|it| it.from).collect();
        let levels: Vec<f64> = h.iterations.iter().map(|it| it.level).collect();
        super::convergence(
            &super::Convergence {
                names: desired.names(),
                eta: &eta,
                from: &from,
                target: h.target,
                best: h.best,
                levels: &levels,
            },
            &format!("{title}: convergence"),
            &p,
        )?;
        pictures.push((
            "η per channel against iteration (log scale; the best iteration ringed, the target \
             dashed, a step back of the guard drawn from the iteration it returned to)"
                .into(),
            p,
        ));
        Ok(())
    }

    /// The PSDs of desired and achieved responses (Welch, Hann, up to 1024 lines). Returns,
    /// per response channel, the achieved response's power outside the correction band over
    /// the desired responses' there (`out_of_band`; empty without a band or a PSD).
    fn psd(&mut self) -> Result<Vec<f64>, ReportError> {
        let Parts {
            h,
            desired,
            title,
            dir,
            achieved,
            best_label,
            pictures,
            ..
        } = self.parts();
        let mut ratios = Vec::new();
        if let Some(o) = metrics::report_welch(desired.len()) {
            let (pd, pa) = (
                psd(desired, &o).map_err(ReportError::Invalid)?,
                psd(achieved, &o).map_err(ReportError::Invalid)?,
            );
            if let Some(band) = h.band {
                ratios = metrics::out_of_band_spectra(&pd, &pa, band);
            }
            let panels = super::spectrum_panels(&[("desired", &pd), (best_label, &pa)])?;
            let p = dir.join("psd.png");
            curves(
                &panels,
                &format!("{title}: power spectral densities"),
                "frequency [Hz]",
                &p,
            )?;
            pictures.push(("PSD of desired and achieved responses".into(), p));
        }
        Ok(ratios)
    }

    /// The pole–zero maps of the model and the inverse.
    fn poles(&mut self) -> Result<(), ReportError> {
        let Parts {
            input,
            title,
            dir,
            pictures,
            ..
        } = self.parts();
        let mut maps = Vec::new();
        if let Some(m) = &input.model {
            maps.push(PoleZero {
                label: "model",
                poles: &m.poles,
                zeros: &m.zeros,
            });
        }
        if let Some(inv) = input.inverse {
            if !inv.poles().is_empty() {
                maps.push(PoleZero {
                    label: "inverse",
                    poles: inv.poles(),
                    zeros: &[],
                });
            }
        }
        if !maps.is_empty() {
            let p = dir.join("poles.png");
            pole_zero(&maps, &format!("{title}: poles and zeros"), &p)?;
            pictures.push(("Poles (×) and zeros (○) with the unit circle".into(), p));
        }
        Ok(())
    }

    /// The model fit: actual and predicted drives of the identification data (as fig. 8.5).
    fn model_fit(&mut self) -> Result<(), ReportError> {
        let Parts {
            input,
            h,
            title,
            dir,
            pictures,
            ..
        } = self.parts();
        if let (Some(inv), Some((u, y))) = (input.inverse, input.identification) {
            // the zero-drive response, read back when the loop let it go
            let zero = h.zero_response().map_err(|e| {
                ReportError::Invalid(format!("the model fit needs the zero-drive response: {e}"))
            })?;
            if let Ok(pred) = inv.apply(y, zero.as_ref()) {
                if pred.channels() == u.channels() && pred.len() == u.len() {
                    let p = dir.join("model_fit.png");
                    let fit = metrics::eta_per_channel(u, &pred).unwrap_or_default();
                    time_history(
                        &[
                            Series {
                                label: "actual drive",
                                signals: u,
                            },
                            Series {
                                label: "predicted by the inverse",
                                signals: &pred,
                            },
                        ],
                        &format!(
                            "{title}: model fit, η_u {}",
                            fit.iter()
                                .map(|v| format!("{v:.2} %"))
                                .collect::<Vec<_>>()
                                .join(", ")
                        ),
                        &p,
                    )?;
                    pictures.push((
                        "Model fit: actual and predicted identification drives (as fig. 8.5)"
                            .into(),
                        p,
                    ));
                }
            }
        }
        Ok(())
    }

    /// The damage ratios achieved / desired per channel (Basquin exponent b); returns them.
    fn damage(&mut self) -> Result<Vec<f64>, ReportError> {
        let Parts {
            input,
            desired,
            title,
            dir,
            achieved,
            pictures,
            ..
        } = self.parts();
        let mut ratios = Vec::with_capacity(desired.channels());
        for (d, a) in desired.iter_channels().zip(achieved.iter_channels()) {
            ratios.push(metrics::damage_ratio(d, a, input.b)?);
        }
        let p = dir.join("damage_ratio.png");
        bars(
            desired.names(),
            &ratios,
            Some(1.0),
            input.damage_band,
            &format!("{title}: damage ratio achieved / desired (b = {})", input.b),
            "damage ratio",
            &p,
        )?;
        pictures.push((format!("Damage ratios, Basquin b = {}", input.b), p));
        Ok(ratios)
    }

    /// The best iteration's drive per actuator against the rig's peak limits; returns how much
    /// of each limit it uses.
    fn drive(&mut self) -> Result<Vec<DriveUse>, ReportError> {
        let Parts {
            input,
            h,
            title,
            dir,
            pictures,
            ..
        } = self.parts();
        let drive = h
            .drive(h.best)
            .map_err(|e| ReportError::Invalid(format!("the best drive cannot be read: {e}")))?;
        let limits = input.drive_limits.iter().fold(None::<Limits>, |acc, l| {
            Some(match acc {
                None => l.clone(),
                Some(a) => a.and(l, drive.channels()),
            })
        });
        let usage = drive_use(&drive, limits.as_ref());
        let bounds: Vec<f64> = usage.iter().map(|u| u.peak.1.unwrap_or(f64::NAN)).collect();
        let p = dir.join("final_drive.png");
        let limited = bounds.iter().any(|b| b.is_finite());
        time_history_with(
            &[Series {
                label: "drive",
                signals: &drive,
            }],
            &format!(
                "{title}: the drive of iteration {}{}",
                h.best,
                if limited {
                    " against its peak limits"
                } else {
                    ""
                }
            ),
            &p,
            &TimeLayout {
                t0: 0.0,
                error: false,
                bounds: &bounds,
                shaded: &[],
            },
        )?;
        pictures.push((
            format!(
                "The drive of iteration {} per actuator{}",
                h.best,
                if limited {
                    " with the peak limits dashed (its use of every limit is tabulated above)"
                } else {
                    " (the rig has no drive limits)"
                }
            ),
            p,
        ));
        Ok(usage)
    }

    /// The FRF and its coherence, when the inverse is the frequency-domain one.
    fn frf(&mut self) -> Result<(), ReportError> {
        let Parts {
            input,
            title,
            dir,
            pictures,
            ..
        } = self.parts();
        if let Some(Realisation::Frf(f)) = input.inverse.map(|i| i.realisation()) {
            let p = dir.join("frf.png");
            let frf = &f.frf;
            frequency_plot(
                &super::frf_panels(frf)?,
                &if frf.has_spectra() {
                    format!(
                        "{title}: FRF of the identification data ({}, Δf {} Hz, {})",
                        frf.estimator.name().to_uppercase(),
                        fmt(frf.df()),
                        crate::human::count(frf.segments, "segment", "segments")
                    )
                } else {
                    format!("{title}: FRF read from a file (Δf {} Hz)", fmt(frf.df()))
                },
                &p,
            )?;
            pictures.push((
                "FRF magnitude per response and drive, and the multiple coherence (the \
                 frequency-domain inverse's model; lines below its coherence threshold give no \
                 drive)"
                    .into(),
                p,
            ));
        }
        Ok(())
    }

    /// The identification drives and responses.
    fn identification(&mut self) -> Result<(), ReportError> {
        let Parts {
            input,
            title,
            dir,
            pictures,
            ..
        } = self.parts();
        if let Some((u, y)) = input.identification {
            identification_pictures(title, dir, u, y, pictures)?;
        }
        Ok(())
    }
}

/// The identification drives `u` and responses `y`, a picture each in `dir`, listed in
/// `pictures`.
fn identification_pictures(
    title: &str,
    dir: &Path,
    u: &Signals,
    y: &Signals,
    pictures: &mut Vec<(String, PathBuf)>,
) -> Result<(), ReportError> {
    for (s, name, what) in [
        (u, "identification_drives.png", "drives"),
        (y, "identification_responses.png", "responses"),
    ] {
        let p = dir.join(name);
        time_history(
            &[Series {
                label: what,
                signals: s,
            }],
            &format!("{title}: identification {what}"),
            &p,
        )?;
        pictures.push((format!("Identification {what}"), p));
    }
    Ok(())
}

/// The `## Pictures` section of a report.md: each picture under its caption.
fn picture_section(md: &mut String, pictures: &[(String, PathBuf)]) {
    let _ = writeln!(md, "\n## Pictures\n");
    for (caption, p) in pictures {
        let name = p.file_name().and_then(|n| n.to_str()).unwrap_or_default();
        let _ = writeln!(md, "### {caption}\n\n![{caption}]({name})\n");
    }
}

/// report.md: the η table of every iteration, the best iteration's metrics, the model, the
/// inversion's trace, the events and the pictures with their captions.
fn markdown(
    input: &ReportInput<'_>,
    best: &crate::iterate::Iteration,
    achieved: &Signals,
    ratios: &[f64],
    usage: &[DriveUse],
    outside: &[f64],
    pictures: &[(String, PathBuf)],
) -> String {
    let h = input.history;
    let (desired, title) = (&h.desired, input.title);
    let iters = h.iterations.len();
    let mut md = String::new();
    let _ = writeln!(md, "# {title}\n");
    let _ = writeln!(
        md,
        "{} plays (iteration 0 is the linear solution); the best is iteration {}.\n",
        iters, h.best
    );
    if let Some(why) = &h.stopped {
        let _ = writeln!(md, "**Stopped by a limit** at {why}.\n");
    }
    if let Some((passed, lines)) = &input.verdict {
        let _ = writeln!(
            md,
            "## Verdict: {}\n",
            if *passed {
                "accepted"
            } else {
                "**NOT accepted**"
            }
        );
        for l in lines {
            let _ = writeln!(md, "- {l}");
        }
        let _ = writeln!(md);
    }
    let flagged: Vec<usize> = (0..outside.len())
        .filter(|c| outside[*c] > metrics::OUT_OF_BAND_RATIO)
        .collect();
    if let (false, Some((lo, hi))) = (flagged.is_empty(), h.band) {
        let _ = writeln!(
            md,
            "**Response outside the desired band** ({} – {} Hz), more than {} × the desired \
             responses' power there — clipping, a rate limit or an excited resonance puts it \
             into the specimen:\n",
            fmt(lo),
            fmt(hi),
            fmt(metrics::OUT_OF_BAND_RATIO)
        );
        for c in flagged {
            let _ = writeln!(
                md,
                "- ⚠ `{}`: {} × the desired power outside the band",
                desired.names()[c],
                fmt(outside[c])
            );
        }
        let _ = writeln!(md);
    }
    if best.level < 1.0 {
        let _ = writeln!(
            md,
            "**The best drive was played at {} % of full level**: it is not the full test.\n",
            fmt(100.0 * best.level)
        );
    }
    if best.clipped > 0 {
        let _ = writeln!(
            md,
            "**The best drive was clipped**: the limits changed {} of its samples.\n",
            best.clipped
        );
    }
    if h.target > 0.0 {
        let worst = best.eta.iter().fold(0.0f64, |a, v| a.max(*v));
        let _ = writeln!(
            md,
            "Target η {} %: the best iteration's largest η is {} % ({}).\n",
            fmt(h.target),
            fmt(worst),
            if worst <= h.target { "met" } else { "not met" }
        );
    }
    let _ = writeln!(md, "## η per channel per iteration (%)\n");
    let _ = writeln!(
        md,
        "| iteration | {} | level % | clipped samples |",
        desired.names().join(" | ")
    );
    let _ = writeln!(md, "|---|{}---|---|", "---|".repeat(desired.channels()));
    for (i, it) in h.iterations.iter().enumerate() {
        let mark = if i == h.best { " (best)" } else { "" };
        let _ = writeln!(
            md,
            "| {i}{mark} | {} | {} | {} |",
            it.eta
                .iter()
                .map(|v| fmt(*v))
                .collect::<Vec<_>>()
                .join(" | "),
            fmt(100.0 * it.level),
            it.clipped
        );
    }
    let rms = metrics::rms_error(desired, achieved).unwrap_or_default();
    let peak = metrics::peak_error(desired, achieved).unwrap_or_default();
    let corr = metrics::correlation(desired, achieved).unwrap_or_default();
    let _ = writeln!(md, "\n## The best iteration\n");
    let _ = writeln!(
        md,
        "| channel | η % | RMS error % | peak error % | correlation | damage ratio (b = {}) |",
        input.b
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|");
    for (c, n) in desired.names().iter().enumerate() {
        let _ = writeln!(
            md,
            "| {n} | {} | {} | {} | {} | {} |",
            fmt(best.eta[c]),
            fmt(rms.get(c).copied().unwrap_or(f64::NAN)),
            fmt(peak.get(c).copied().unwrap_or(f64::NAN)),
            fmt(corr.get(c).copied().unwrap_or(f64::NAN)),
            fmt(ratios[c])
        );
    }
    drive_table(
        &mut md,
        usage,
        input.drive_limits.iter().any(|l| !l.is_empty()),
    );
    if let Some(m) = &input.model {
        let _ = writeln!(md, "\n## Model\n\n{}\n", m.description);
    }
    if let Some(inv) = input.inverse {
        let _ = writeln!(md, "\n## Inversion\n\n{}\n", inv.formulation());
        for line in inv.trace() {
            let _ = writeln!(md, "- {line}");
        }
    }
    if !h.events.is_empty() {
        let _ = writeln!(md, "\n## Events\n");
        for e in &h.events {
            let _ = writeln!(md, "- {e}");
        }
    }
    picture_section(&mut md, pictures);
    md
}

/// The final drive against the limits: value, limit and the share used, per actuator.
fn drive_table(md: &mut String, usage: &[DriveUse], limited: bool) {
    let _ = writeln!(
        md,
        "\n## The drive against the limits\n\n{}\n",
        if limited {
            "The best iteration's drive per actuator and the share of each limit it uses."
        } else {
            "The best iteration's drive per actuator (the rig has no drive limits: set them with \
             rig.with_limits)."
        }
    );
    let _ = writeln!(
        md,
        "| actuator | peak | peak limit | RMS | RMS limit | rate | rate limit |"
    );
    let _ = writeln!(md, "|---|---|---|---|---|---|---|");
    let cell = |(v, l): (f64, Option<f64>), unit: &str| -> (String, String) {
        let u = if unit.is_empty() {
            String::new()
        } else {
            format!(" {unit}")
        };
        match l {
            Some(l) if l > 0.0 => (
                format!("{}{u}", fmt(v)),
                format!("{}{u} ({} % used)", fmt(l), fmt(100.0 * v / l)),
            ),
            _ => (format!("{}{u}", fmt(v)), "—".into()),
        }
    };
    for d in usage {
        let (p, pl) = cell(d.peak, &d.unit);
        let (r, rl) = cell(d.rms, &d.unit);
        let per_s = if d.unit.is_empty() {
            "/s".to_string()
        } else {
            format!("{}/s", d.unit)
        };
        let (t, tl) = cell(d.rate, &per_s);
        let _ = writeln!(md, "| {} | {p} | {pl} | {r} | {rl} | {t} | {tl} |", d.name);
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::excite::{random, RandomSpec};
    use crate::invert::{forward, Level, Source};
    use crate::iterate::{iterate, IterateOptions};
    use crate::linalg::Mat;
    use crate::model::StateSpace;
    use crate::report::tests::decode;
    use crate::rig::LinearRig;

    #[test]
    fn every_picture_decodes_is_large_enough_not_blank_and_linked() {
        let m = |r: &[&[f64]]| {
            Mat::from_rows(&r.iter().map(|x| x.to_vec()).collect::<Vec<_>>()).unwrap()
        };
        let sys = StateSpace::new(
            m(&[&[0.5, 0.2], &[-0.1, 0.3]]),
            m(&[&[1.0, 0.0], &[0.0, 1.0]]),
            m(&[&[1.0, 0.0], &[0.0, 1.0]]),
            m(&[&[1.0, 0.1], &[0.0, 1.0]]),
            100.0,
        )
        .unwrap();
        let u = random(&RandomSpec::flat(2, 100.0, 30.0, (0.5, 30.0), 1.0, 3, 1.0)).unwrap();
        let y = sys.simulate(&u).unwrap();
        let inv = forward(Source::StateSpace(&sys), Level::StateSpace).unwrap();
        // a rig 5 % off the model, so that there is something to iterate
        let mut rig_sys = StateSpace::new(
            m(&[&[0.5, 0.2], &[-0.1, 0.3]]),
            m(&[&[1.05, 0.0], &[0.0, 1.0]]),
            m(&[&[1.0, 0.0], &[0.0, 1.0]]),
            m(&[&[1.05, 0.1], &[0.0, 1.0]]),
            100.0,
        )
        .unwrap();
        rig_sys = rig_sys
            .with_names(sys.input_names().to_vec(), sys.output_names().to_vec())
            .unwrap();
        let mut rig = LinearRig::new(rig_sys);
        let o = IterateOptions {
            max_iter: 2,
            target: 0.0,
            ..Default::default()
        };
        let h = iterate(&mut rig, &inv, &y, &o, &mut |_, _, _| Ok(None)).unwrap();
        let dir = tempfile::tempdir().unwrap();
        let input = ReportInput {
            title: "test campaign",
            history: &h,
            inverse: Some(&inv),
            model: Some(ModelSummary {
                description: "state space, 2 states".into(),
                poles: sys.poles().unwrap(),
                zeros: sys.zeros().unwrap(),
            }),
            identification: Some((&u, &y)),
            b: 5.0,
            damage_band: Some((0.8, 1.25)),
            verdict: Some((false, vec!["a: η 3.21 % > 3 %".into()])),
            drive_limits: vec![
                Limits {
                    peak: Some(vec![5.0]),
                    rms: Some(vec![4.0, 2.0]),
                    ..Default::default()
                },
                Limits {
                    peak: Some(vec![6.0, 4.5]),
                    ..Default::default()
                },
            ],
        };
        let w = write(&input, dir.path()).unwrap();
        assert_eq!(w.pictures.len(), 10, "{:?}", w.pictures);
        let md = std::fs::read_to_string(&w.markdown).unwrap();
        for p in &w.pictures {
            let (wd, ht, var) = decode(p);
            assert!(wd >= 1200 && ht >= 800, "{}: {wd}×{ht}", p.display());
            assert!(
                var > 50.0,
                "{} looks blank: grey variance {var}",
                p.display()
            );
            let name = p.file_name().unwrap().to_str().unwrap();
            assert!(
                md.contains(&format!("]({name})")),
                "report.md does not link {name}"
            );
        }
        // every PNG in the folder is linked, and report.md has the η table of every iteration
        for e in std::fs::read_dir(dir.path()).unwrap() {
            let name = e.unwrap().file_name().into_string().unwrap();
            if name.ends_with(".png") {
                assert!(md.contains(&format!("]({name})")), "{name} is not linked");
            }
        }
        assert!(md.contains("| 0 |") && md.contains("| 2") && md.contains("damage ratio"));
        // the verdict comes first, and numbers read at three significant digits
        assert!(
            md.contains("## Verdict: **NOT accepted**\n\n- a: η 3.21 % > 3 %"),
            "{md}"
        );
        let table = md.split("## η per channel").nth(1).unwrap();
        for row in table
            .lines()
            .filter(|l| l.starts_with("| ") && l.as_bytes()[2].is_ascii_digit())
        {
            for cell in row.split('|').skip(2).filter(|c| !c.trim().is_empty()) {
                assert!(cell.trim().chars().count() <= 9, "{row}");
            }
        }
        // nothing is replaced
        assert!(write(&input, dir.path())
            .unwrap_err()
            .to_string()
            .contains("already exists"));
    }
}
