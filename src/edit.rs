//! Road-data editing: what a measured record needs before it becomes the desired responses of a
//! rig test (thesis ch. 1 and sec. 10.2, the practice of durability labs).
//!
//! - **Spikes** (`find_spikes`, `despike`): a run of at most `width` samples that jumps away from
//!   its neighbours and straight back. The rule: with d the sample-to-sample differences of a
//!   channel and σ their robust scale (1.4826 × the median absolute deviation of d), a spike
//!   starts where a jump `|x[i] − x[i−1]|` exceeds `threshold` · σ, and ends at the first j ≤ i +
//!   `width` where a jump of the opposite sign, of more than `threshold` · σ too, brings the
//!   signal back to within half the first jump of `x[i−1]`. A step that stays is a real event, not
//!   a spike. Repair: a straight line from `x[i−1]` to `x[j]`.
//! - **Drop-outs** (`find_dropouts`, `fill_dropouts`): at least `min_samples` identical samples in
//!   a row inside the record (a measured channel never repeats a value exactly that often; a lost
//!   sensor or telemetry frame does). Runs that touch the record's start or end are zero padding,
//!   not drop-outs. Repair: a straight line between the samples either side.
//! - **Offset and drift** (`zero`, `remove_drift`): each channel's mean over a quiet stretch
//!   subtracted; a least-squares polynomial in time (Legendre basis, order ≤ 5) subtracted.
//! - **Fatigue-sensitive editing** (`fatigue_sensitive`, `Plan`): the stretches that carry little
//!   fatigue damage on every channel together are removed, keeping at least `keep` of every
//!   channel's rainflow pseudo-damage (for every Basquin exponent asked) and its largest peak and
//!   valley; the stretches kept are joined by raised-cosine cross-fades of removed material, so
//!   that no join steps more than the channel's own largest step. The `Plan` (what was kept and
//!   how it was joined) applies the same cut to other records of the same time base — the drives
//!   of an iterated event — so that the edit is time-correlated across everything.

use crate::metrics::fatigue;
use crate::signal::Signals;

/// An edit that cannot be made as asked.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum EditError {
    /// What was wrong and how to fix it.
    #[error("{0}")]
    Invalid(String),
}

fn invalid<T>(m: impl Into<String>) -> Result<T, EditError> {
    Err(EditError::Invalid(m.into()))
}

fn signal_error(e: crate::signal::SignalError) -> EditError {
    EditError::Invalid(e.to_string())
}

/// A stretch of one channel that was found (and, by the repairing functions, repaired).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Stretch {
    /// The channel.
    pub channel: usize,
    /// Its first sample.
    pub start: usize,
    /// Its length in samples.
    pub samples: usize,
}

/// How spikes are found.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct SpikeOptions {
    /// A jump counts when it exceeds this many robust standard deviations of the channel's
    /// sample-to-sample differences (default 8).
    pub threshold: f64,
    /// The longest spike, samples (default 3).
    pub width: usize,
}

impl Default for SpikeOptions {
    fn default() -> Self {
        SpikeOptions {
            threshold: 8.0,
            width: 3,
        }
    }
}

/// The median of `v` (reordered in place); 0 for none.
fn median(v: &mut [f64]) -> f64 {
    if v.is_empty() {
        return 0.0;
    }
    let mid = v.len() / 2;
    let (_, m, _) = v.select_nth_unstable_by(mid, f64::total_cmp);
    *m
}

/// The robust scale of a channel's sample-to-sample differences: 1.4826 × their median absolute
/// deviation, or (when more than half the differences are equal, as on a coarsely quantised
/// channel) 1.2533 × their mean absolute deviation; 0 for a constant channel.
fn difference_scale(x: &[f64]) -> f64 {
    let mut d: Vec<f64> = x.windows(2).map(|w| w[1] - w[0]).collect();
    let med = median(&mut d);
    let mut dev: Vec<f64> = d.iter().map(|v| (v - med).abs()).collect();
    let mad = median(&mut dev);
    if mad > 0.0 {
        return 1.4826 * mad;
    }
    let mean = dev.iter().sum::<f64>() / dev.len().max(1) as f64;
    1.2533 * mean
}

fn check_spike_options(o: &SpikeOptions) -> Result<(), EditError> {
    if !(o.threshold.is_finite() && o.threshold >= 2.0) {
        return invalid(format!(
            "threshold {} must be a number of at least 2 (robust standard deviations of the \
             sample-to-sample differences; 8 is a safe start)",
            o.threshold
        ));
    }
    if o.width == 0 || o.width > 1000 {
        return invalid(format!(
            "width {} must be 1 … 1000 samples (the longest spike)",
            o.width
        ));
    }
    Ok(())
}

/// The spikes of every channel, by the rule of the module's header.
pub fn find_spikes(sig: &Signals, o: &SpikeOptions) -> Result<Vec<Stretch>, EditError> {
    check_spike_options(o)?;
    let mut out = Vec::new();
    for (c, x) in sig.iter_channels().enumerate() {
        let sigma = difference_scale(x);
        if sigma == 0.0 {
            continue;
        }
        let big = o.threshold * sigma;
        let n = x.len();
        let mut i = 1;
        while i < n {
            let up = x[i] - x[i - 1];
            if up.abs() <= big {
                i += 1;
                continue;
            }
            // the first jump back, of the other sign, to near the level before
            let end = (i + o.width).min(n - 1);
            let back = (i + 1..=end).find(|&j| {
                let down = x[j] - x[j - 1];
                down.abs() > big
                    && down.signum() != up.signum()
                    && (x[j] - x[i - 1]).abs() <= 0.5 * up.abs()
            });
            match back {
                Some(j) => {
                    out.push(Stretch {
                        channel: c,
                        start: i,
                        samples: j - i,
                    });
                    i = j + 1;
                }
                None => i += 1,
            }
        }
    }
    Ok(out)
}

/// A straight line over `x[s.start .. s.start + s.samples]` from the sample before to the
/// sample after.
fn bridge(x: &mut [f64], start: usize, samples: usize) {
    let (a, b) = (x[start - 1], x[start + samples]);
    let n = (samples + 1) as f64;
    for k in 0..samples {
        x[start + k] = a + (b - a) * (k + 1) as f64 / n;
    }
}

/// `sig` with every stretch bridged by a straight line.
fn repaired(sig: &Signals, found: &[Stretch]) -> Signals {
    sig.clone().edit_channels(|c, x| {
        for s in found.iter().filter(|s| s.channel == c) {
            bridge(x, s.start, s.samples);
        }
    })
}

/// The spikes of every channel repaired (straight lines), with what was found.
pub fn despike(sig: &Signals, o: &SpikeOptions) -> Result<(Signals, Vec<Stretch>), EditError> {
    let found = find_spikes(sig, o)?;
    Ok((repaired(sig, &found), found))
}

/// Runs of at least `min_samples` identical samples inside the record (not touching its start
/// or end), per channel.
pub fn find_dropouts(sig: &Signals, min_samples: usize) -> Result<Vec<Stretch>, EditError> {
    if min_samples < 2 {
        return invalid(format!(
            "min_samples {min_samples} must be at least 2 (identical samples in a row)"
        ));
    }
    let mut out = Vec::new();
    for (c, x) in sig.iter_channels().enumerate() {
        let n = x.len();
        let mut i = 0;
        while i < n {
            let mut j = i + 1;
            while j < n && x[j] == x[i] {
                j += 1;
            }
            if j - i >= min_samples && i > 0 && j < n {
                out.push(Stretch {
                    channel: c,
                    start: i,
                    samples: j - i,
                });
            }
            i = j;
        }
    }
    Ok(out)
}

/// The drop-outs of every channel bridged by straight lines, with what was found.
pub fn fill_dropouts(
    sig: &Signals,
    min_samples: usize,
) -> Result<(Signals, Vec<Stretch>), EditError> {
    let found = find_dropouts(sig, min_samples)?;
    Ok((repaired(sig, &found), found))
}

/// Each channel less its mean over samples `[i0, i1)` (a quiet stretch: the zero of the record).
pub fn zero(sig: &Signals, i0: usize, i1: usize) -> Result<Signals, EditError> {
    if i0 >= i1 || i1 > sig.len() {
        return invalid(format!(
            "the quiet stretch, samples {i0} … {i1}, must be a non-empty part of the record's {} \
             samples",
            sig.len()
        ));
    }
    let means: Vec<f64> = sig
        .iter_channels()
        .map(|x| x[i0..i1].iter().sum::<f64>() / (i1 - i0) as f64)
        .collect();
    Ok(sig.clone().edit_channels(|c, x| {
        for v in x.iter_mut() {
            *v -= means[c];
        }
    }))
}

/// The most polynomial order `remove_drift` fits.
pub const MAX_DRIFT_ORDER: usize = 5;

/// Each channel less its least-squares polynomial of `order` in time (0: the mean, 1: a linear
/// drift …), fitted in the Legendre basis over the record mapped to [−1, 1] (well conditioned at
/// any length).
pub fn remove_drift(sig: &Signals, order: usize) -> Result<Signals, EditError> {
    if order > MAX_DRIFT_ORDER {
        return invalid(format!(
            "order {order}: at most {MAX_DRIFT_ORDER} (a slow drift; faster content is a \
             high-pass filter's work: sig.highpass(fc))"
        ));
    }
    let n = sig.len();
    if n <= order {
        return invalid(format!(
            "{n} samples cannot determine a polynomial of order {order}"
        ));
    }
    let p = order + 1;
    // Legendre polynomials at every sample, by the three-term recurrence
    let basis = |t: f64, out: &mut [f64]| {
        out[0] = 1.0;
        if p > 1 {
            out[1] = t;
        }
        for k in 2..p {
            let kf = k as f64;
            out[k] = ((2.0 * kf - 1.0) * t * out[k - 1] - (kf - 1.0) * out[k - 2]) / kf;
        }
    };
    let t_of = |i: usize| {
        if n == 1 {
            0.0
        } else {
            2.0 * i as f64 / (n - 1) as f64 - 1.0
        }
    };
    // normal equations P'P a = P'x for every channel at once
    let mut ptp = vec![0.0; p * p];
    let mut row = vec![0.0; p];
    for i in 0..n {
        basis(t_of(i), &mut row);
        for a in 0..p {
            for b in 0..p {
                ptp[a * p + b] += row[a] * row[b];
            }
        }
    }
    let mut m = crate::linalg::Mat::zeros(p, p);
    for a in 0..p {
        for b in 0..p {
            m.set(a, b, ptp[a * p + b]);
        }
    }
    let mut coef = Vec::with_capacity(sig.channels());
    for x in sig.iter_channels() {
        let mut rhs = vec![0.0; p];
        for (i, v) in x.iter().enumerate() {
            basis(t_of(i), &mut row);
            for a in 0..p {
                rhs[a] += row[a] * v;
            }
        }
        let mut r = crate::linalg::Mat::zeros(p, 1);
        for (a, v) in rhs.iter().enumerate() {
            r.set(a, 0, *v);
        }
        // the Legendre normal matrix is near diagonal and positive definite for n > order
        let a = crate::linalg::solve_spd(&m, &r).ok_or_else(|| {
            EditError::Invalid(format!(
                "the drift fit of order {order} over {n} samples is singular"
            ))
        })?;
        coef.push((0..p).map(|k| a.get(k, 0)).collect::<Vec<f64>>());
    }
    Ok(sig.clone().edit_channels(|c, x| {
        let mut row = vec![0.0; p];
        for (i, v) in x.iter_mut().enumerate() {
            basis(t_of(i), &mut row);
            *v -= row.iter().zip(&coef[c]).map(|(r, a)| r * a).sum::<f64>();
        }
    }))
}

/// How `fatigue_sensitive` edits.
#[derive(Debug, Clone, PartialEq)]
pub struct FatigueOptions {
    /// The least share of every channel's pseudo-damage kept, for every exponent (0 … 1;
    /// default 0.95).
    pub keep: f64,
    /// Basquin exponents (default `[5]`).
    pub b: Vec<f64>,
    /// The length of the windows kept or removed whole, s (default 0.5).
    pub window: f64,
    /// The shortest cross-fade at a join, s (default: a tenth of the window); lengthened at a
    /// join that would otherwise step more than the channel's own largest step.
    pub taper: f64,
    /// Keep every channel's largest peak and deepest valley (default true).
    pub peaks: bool,
}

impl Default for FatigueOptions {
    fn default() -> Self {
        FatigueOptions {
            keep: 0.95,
            b: vec![5.0],
            window: 0.5,
            taper: 0.05,
            peaks: true,
        }
    }
}

/// What an edit kept of a record and how it joined the pieces: it applies the same cut to any
/// record of the same sampling frequency and length (`apply`).
#[derive(Debug, Clone, PartialEq)]
pub struct Plan {
    /// Sampling frequency of the records it applies to, Hz.
    pub fs: f64,
    /// Their length, samples.
    pub len: usize,
    /// The stretches kept, samples `[start, end)`, in order, disjoint.
    pub segments: Vec<(usize, usize)>,
    /// Per join (between segment k and k + 1), the cross-fade's length in samples.
    pub tapers: Vec<usize>,
}

impl Plan {
    /// The length of an edited record, samples.
    pub fn output_len(&self) -> usize {
        self.segments.iter().map(|(a, b)| b - a).sum::<usize>() + self.tapers.iter().sum::<usize>()
    }

    /// Edited length over original length.
    pub fn time_ratio(&self) -> f64 {
        self.output_len() as f64 / self.len.max(1) as f64
    }

    /// One channel edited: the segments in order, each join a raised-cosine cross-fade over
    /// `taper` samples from the removed material after the segment before
    /// (`x[end .. end + taper]`, weight falling 1 → 0) into that before the segment after
    /// (`x[start − taper .. start]`, weight rising 0 → 1).
    fn cut(&self, x: &[f64], out: &mut Vec<f64>) {
        for (k, &(a, b)) in self.segments.iter().enumerate() {
            if k > 0 {
                let t = self.tapers[k - 1];
                let (end, start) = (self.segments[k - 1].1, a);
                for i in 0..t {
                    let w = 0.5 - 0.5 * (std::f64::consts::PI * (i as f64 + 0.5) / t as f64).cos();
                    out.push((1.0 - w) * x[end + i] + w * x[start - t + i]);
                }
            }
            out.extend_from_slice(&x[a..b]);
        }
    }

    /// `sig` cut as planned (every channel alike).
    pub fn apply(&self, sig: &Signals) -> Result<Signals, EditError> {
        if sig.len() != self.len || sig.fs() != self.fs {
            return invalid(format!(
                "the plan was made for {} samples at {} Hz, but the record has {} samples at {} \
                 Hz; apply it to records of the same time base as the one it was made from",
                self.len,
                self.fs,
                sig.len(),
                sig.fs()
            ));
        }
        let n = self.output_len();
        let mut data = Vec::with_capacity(n * sig.channels());
        for x in sig.iter_channels() {
            self.cut(x, &mut data);
        }
        Signals::from_channel_major(sig.fs(), sig.names().to_vec(), sig.units().to_vec(), data)
            .map(|s| s.with_meta(sig.meta().to_vec()))
            .map_err(signal_error)
    }
}

/// The result of `fatigue_sensitive`.
#[derive(Debug, Clone, PartialEq)]
pub struct FatigueEdit {
    /// The edited record.
    pub signals: Signals,
    /// What was kept and how it was joined.
    pub plan: Plan,
    /// Per channel and exponent, the edited record's pseudo-damage over the original's
    /// (rainflow counted on both).
    pub kept: Vec<Vec<f64>>,
}

/// Per channel and exponent, the rainflow pseudo-damage of each window (each cycle's damage
/// halved between the windows of its two turning points) and the channel's total.
fn window_damage(x: &[f64], bs: &[f64], w: usize, windows: usize) -> Vec<(Vec<f64>, f64)> {
    let mut per: Vec<(Vec<f64>, f64)> = bs.iter().map(|_| (vec![0.0; windows], 0.0)).collect();
    fatigue::rainflow_at(x, |c, i, j| {
        for (k, b) in bs.iter().enumerate() {
            let d = c.count * c.range.powf(*b);
            per[k].0[i / w] += 0.5 * d;
            per[k].0[j / w] += 0.5 * d;
            per[k].1 += d;
        }
    });
    per
}

/// The largest `|x[i + 1] − x[i]|`.
fn largest_step(x: &[f64]) -> f64 {
    x.windows(2)
        .map(|p| (p[1] - p[0]).abs())
        .fold(0.0, f64::max)
}

/// Whether a cross-fade of `t` samples from after `end` into before `start` steps no more than
/// `limit[c]` on any channel (the steps into it and out of it included).
fn smooth_join(sig: &Signals, end: usize, start: usize, t: usize, limit: &[f64]) -> bool {
    sig.iter_channels().zip(limit).all(|(x, &lim)| {
        let mut prev = x[end - 1];
        for i in 0..t {
            let w = 0.5 - 0.5 * (std::f64::consts::PI * (i as f64 + 0.5) / t as f64).cos();
            let y = (1.0 - w) * x[end + i] + w * x[start - t + i];
            if (y - prev).abs() > lim {
                return false;
            }
            prev = y;
        }
        (x[start] - prev).abs() <= lim
    })
}

fn check_fatigue_options(sig: &Signals, o: &FatigueOptions) -> Result<(usize, usize), EditError> {
    if !(o.keep > 0.0 && o.keep <= 1.0) {
        return invalid(format!(
            "keep {} must lie in (0, 1]: the least share of every channel's damage kept (0.95 \
             keeps 95 %)",
            o.keep
        ));
    }
    if o.b.is_empty() || o.b.iter().any(|b| !(b.is_finite() && *b > 0.0)) {
        return invalid(format!(
            "every Basquin exponent b must be positive, not {:?} (3 for welds, 5 a common \
             default, up to 12 for notched parts)",
            o.b
        ));
    }
    let fs = sig.fs();
    let w = (o.window * fs).round();
    if !(o.window.is_finite() && w >= 8.0) {
        return invalid(format!(
            "window {} s is {} samples at {fs} Hz; give at least 8 samples",
            o.window, w
        ));
    }
    let t = (o.taper * fs).round();
    if !(o.taper.is_finite() && t >= 2.0 && t <= w) {
        return invalid(format!(
            "taper {} s is {t} samples at {fs} Hz; it must be 2 samples to one window ({w} \
             samples)",
            o.taper
        ));
    }
    if sig.len() < 2 * w as usize {
        return invalid(format!(
            "the record's {} samples are fewer than two windows of {w}; use a shorter window",
            sig.len()
        ));
    }
    Ok((w as usize, t as usize))
}

/// Fatigue-sensitive editing (module header): the windows of `o.window` seconds that carry the
/// least damage on every channel are removed while every channel keeps at least `o.keep` of its
/// pseudo-damage for every exponent, as counted on the edited record itself.
///
/// 1. Each window's damage per channel and exponent: every rainflow cycle's damage, halved
///    between the windows of its two turning points.
/// 2. The windows ranked by their largest share of any channel's damage, kept from the top until
///    every channel and exponent holds `keep` (and the windows of every channel's largest peak
///    and deepest valley, with `peaks`); a removed stretch shorter than two tapers is kept.
/// 3. The stretches kept joined by cross-fades of at least `o.taper` (doubled at a join where a
///    channel would step more than its own largest step; a stretch too short to fade across is
///    kept instead).
/// 4. The edited record counted again; while a channel holds less than `keep`, the removed
///    windows with most of its damage are put back.
pub fn fatigue_sensitive(sig: &Signals, o: &FatigueOptions) -> Result<FatigueEdit, EditError> {
    crate::progress::labelled("fatigue-sensitive editing (channels counted)", || {
        edit_by_damage(sig, o)
    })
}

fn edit_by_damage(sig: &Signals, o: &FatigueOptions) -> Result<FatigueEdit, EditError> {
    let (w, taper) = check_fatigue_options(sig, o)?;
    let ch = sig.channels();
    let n = sig.len();
    let windows = n.div_ceil(w);
    // per channel, per exponent: the windows' damage and the total
    let damage: Vec<Vec<(Vec<f64>, f64)>> = sig
        .iter_channels()
        .enumerate()
        .map(|(c, x)| {
            crate::progress::step(c, 2 * ch);
            window_damage(x, &o.b, w, windows)
        })
        .collect();
    let limits: Vec<f64> = sig.iter_channels().map(largest_step).collect();
    // each window's largest share of any channel's damage, for any exponent
    let shares = |win: usize| -> f64 {
        damage
            .iter()
            .flatten()
            .filter(|(_, total)| *total > 0.0)
            .map(|(per, total)| per[win] / total)
            .fold(0.0, f64::max)
    };
    let mut order: Vec<(f64, usize)> = (0..windows).map(|k| (shares(k), k)).collect();
    order.sort_by(|a, b| b.0.total_cmp(&a.0).then(a.1.cmp(&b.1)));
    let mut keep = vec![false; windows];
    if o.peaks {
        for x in sig.iter_channels() {
            let (mut imin, mut imax) = (0, 0);
            for (i, v) in x.iter().enumerate() {
                if *v < x[imin] {
                    imin = i;
                }
                if *v > x[imax] {
                    imax = i;
                }
            }
            keep[imin / w] = true;
            keep[imax / w] = true;
        }
    }
    // the share each channel and exponent holds, window by window as they are kept
    let counted: Vec<&(Vec<f64>, f64)> = damage.iter().flatten().filter(|d| d.1 > 0.0).collect();
    let mut held: Vec<f64> = counted
        .iter()
        .map(|(per, total)| {
            per.iter()
                .zip(&keep)
                .filter(|(_, k)| **k)
                .map(|(d, _)| d)
                .sum::<f64>()
                / total
        })
        .collect();
    for &(_, k) in &order {
        if held.iter().all(|h| *h >= o.keep) {
            break;
        }
        if !keep[k] {
            keep[k] = true;
            for (h, (per, total)) in held.iter_mut().zip(&counted) {
                *h += per[k] / total;
            }
        }
    }
    for round in 0.. {
        let plan = plan_of(sig, &keep, w, taper, &limits);
        let edited = plan.apply(sig)?;
        let kept: Vec<Vec<f64>> = sig
            .iter_channels()
            .zip(edited.iter_channels())
            .zip(&damage)
            .enumerate()
            .map(|(c, ((_, y), d))| {
                crate::progress::step(ch + c, 2 * ch);
                let cycles = fatigue::rainflow(y);
                o.b.iter()
                    .zip(d)
                    .map(|(b, (_, total))| {
                        if *total > 0.0 {
                            fatigue::damage(&cycles, *b) / total
                        } else {
                            1.0
                        }
                    })
                    .collect()
            })
            .collect();
        // the channel and exponent furthest below `keep`, if any
        let worst = kept
            .iter()
            .enumerate()
            .flat_map(|(c, v)| v.iter().enumerate().map(move |(k, s)| (*s, c, k)))
            .filter(|(s, _, _)| *s < o.keep)
            .min_by(|a, b| a.0.total_cmp(&b.0));
        let Some((share, c, k)) = worst else {
            crate::progress::step(2 * ch, 2 * ch);
            return Ok(FatigueEdit {
                signals: edited,
                plan,
                kept,
            });
        };
        if round >= 64 || keep.iter().all(|k| *k) {
            // nothing left to put back (or no progress): the whole record is the edit
            let all = vec![true; windows];
            let plan = plan_of(sig, &all, w, taper, &limits);
            return Ok(FatigueEdit {
                signals: plan.apply(sig)?,
                plan,
                kept: vec![vec![1.0; o.b.len()]; sig.channels()],
            });
        }
        // put back the removed windows with most of that channel's damage, until their share
        // covers twice what is missing
        let (per, total) = &damage[c][k];
        let mut back: Vec<usize> = (0..windows).filter(|q| !keep[*q]).collect();
        back.sort_by(|a, b| per[*b].total_cmp(&per[*a]).then(a.cmp(b)));
        let mut added = 0.0;
        for q in back {
            keep[q] = true;
            added += per[q] / total;
            if added >= 2.0 * (o.keep - share) {
                break;
            }
        }
    }
    unreachable!("the loop returns")
}

/// The plan of kept windows `keep` (of `w` samples): gaps too short to fade across kept, every
/// join faded over the shortest taper from `taper` up (doubling) that steps no more than
/// `limits` on any channel, or the gap kept when none fits.
fn plan_of(sig: &Signals, keep: &[bool], w: usize, taper: usize, limits: &[f64]) -> Plan {
    let n = sig.len();
    let mut keep = keep.to_vec();
    loop {
        // runs of kept windows, in samples
        let mut segments: Vec<(usize, usize)> = Vec::new();
        let mut k = 0;
        while k < keep.len() {
            if keep[k] {
                let a = k * w;
                while k < keep.len() && keep[k] {
                    k += 1;
                }
                segments.push((a, (k * w).min(n)));
            } else {
                k += 1;
            }
        }
        if segments.is_empty() {
            // nothing carries damage (a constant record): keep it whole
            return Plan {
                fs: sig.fs(),
                len: n,
                segments: vec![(0, n)],
                tapers: Vec::new(),
            };
        }
        let mut tapers = Vec::with_capacity(segments.len() - 1);
        let mut closed = None;
        for j in 1..segments.len() {
            let (end, start) = (segments[j - 1].1, segments[j].0);
            let gap = start - end;
            let mut t = taper;
            let fits = loop {
                if 2 * t > gap {
                    break None;
                }
                if smooth_join(sig, end, start, t, limits) {
                    break Some(t);
                }
                t *= 2;
            };
            match fits {
                Some(t) => tapers.push(t),
                None => {
                    closed = Some((end, start));
                    break;
                }
            }
        }
        match closed {
            None => {
                return Plan {
                    fs: sig.fs(),
                    len: n,
                    segments,
                    tapers,
                }
            }
            // the gap cannot be faded across: keep it, and plan again
            Some((end, start)) => {
                for k in &mut keep[end / w..start.div_ceil(w)] {
                    *k = true;
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn one(x: Vec<f64>) -> Signals {
        Signals::from_channels(100.0, vec![x], None).unwrap()
    }

    /// A smooth two-channel record with a noise floor.
    fn smooth(n: usize) -> Signals {
        let a: Vec<f64> = (0..n)
            .map(|i| (i as f64 * 0.05).sin() + 0.001 * ((i * 7919 % 101) as f64 - 50.0))
            .collect();
        let b: Vec<f64> = (0..n).map(|i| (i as f64 * 0.031).cos() * 2.0).collect();
        Signals::from_channels(100.0, vec![a, b], None).unwrap()
    }

    #[test]
    fn spikes_are_found_where_they_are_and_repaired_by_straight_lines() {
        let clean = smooth(2000);
        let mut x = clean.channel(0).to_vec();
        x[500] += 5.0; // one sample
        x[900] -= 3.0; // three samples
        x[901] -= 3.2;
        x[902] -= 2.9;
        let mut y = clean.channel(1).to_vec();
        // a step that stays is no spike
        for v in y.iter_mut().skip(1500) {
            *v += 4.0;
        }
        let s = Signals::from_channels(100.0, vec![x, y], None).unwrap();
        let found = find_spikes(&s, &SpikeOptions::default()).unwrap();
        assert_eq!(
            found,
            vec![
                Stretch {
                    channel: 0,
                    start: 500,
                    samples: 1
                },
                Stretch {
                    channel: 0,
                    start: 900,
                    samples: 3
                },
            ]
        );
        let (fixed, _) = despike(&s, &SpikeOptions::default()).unwrap();
        // a straight line between the neighbours departs from the clean signal by no more than
        // the clean signal moves over the bridge: at most (samples + 1) of its largest steps
        let step = largest_step(clean.channel(0));
        for (i, bridged) in [(500, 1), (900, 3), (901, 3), (902, 3)] {
            let e = (fixed.channel(0)[i] - clean.channel(0)[i]).abs();
            assert!(e <= (bridged + 1) as f64 * step, "{i}: {e} vs step {step}");
        }
        assert_eq!(fixed.channel(1), s.channel(1));
        // too narrow a width finds only the one-sample spike
        let o = SpikeOptions {
            width: 2,
            ..SpikeOptions::default()
        };
        assert_eq!(find_spikes(&s, &o).unwrap().len(), 1);
        assert!(find_spikes(
            &s,
            &SpikeOptions {
                threshold: 1.0,
                width: 3
            }
        )
        .is_err());
    }

    #[test]
    fn dropouts_are_flat_runs_inside_the_record() {
        let mut x: Vec<f64> = (0..300).map(|i| (i as f64 * 0.1).sin()).collect();
        for v in x.iter_mut().take(20) {
            *v = 0.0; // zero padding at the start: not a drop-out
        }
        for v in x.iter_mut().skip(100).take(30) {
            *v = 0.0;
        }
        let s = one(x.clone());
        let found = find_dropouts(&s, 16).unwrap();
        assert_eq!(
            found,
            vec![Stretch {
                channel: 0,
                start: 100,
                samples: 30
            }]
        );
        let (fixed, _) = fill_dropouts(&s, 16).unwrap();
        let (a, b) = (x[99], x[130]);
        for k in 0..30 {
            let want = a + (b - a) * (k + 1) as f64 / 31.0;
            assert!((fixed.channel(0)[100 + k] - want).abs() < 1e-12);
        }
        assert!(find_dropouts(&s, 31).unwrap().is_empty());
    }

    #[test]
    fn offsets_and_polynomial_drift_are_removed_exactly() {
        let n = 5000;
        let wave: Vec<f64> = (0..n).map(|i| (i as f64 * 0.37).sin()).collect();
        let t = |i: usize| i as f64 / n as f64;
        let drifted: Vec<f64> = (0..n)
            .map(|i| wave[i] + 3.0 - 2.0 * t(i) + 0.5 * t(i) * t(i))
            .collect();
        let s = one(drifted);
        let fixed = remove_drift(&s, 2).unwrap();
        // the fit is linear and takes a quadratic out exactly: the drifted wave and the wave
        // itself leave the same residual (to rounding)
        let alone = remove_drift(&one(wave.clone()), 2).unwrap();
        let e: f64 = fixed
            .channel(0)
            .iter()
            .zip(alone.channel(0))
            .map(|(a, b)| (a - b).abs())
            .fold(0.0, f64::max);
        assert!(e < 1e-9, "{e}");
        // and the residual is orthogonal to the polynomials: its mean is zero
        let mean = fixed.channel(0).iter().sum::<f64>() / n as f64;
        assert!(mean.abs() < 1e-12, "{mean}");
        let z = zero(&one(vec![2.0, 2.0, 2.0, 5.0]), 0, 3).unwrap();
        assert_eq!(z.channel(0), &[0.0, 0.0, 0.0, 3.0]);
        assert!(remove_drift(&s, 6).is_err());
        assert!(zero(&s, 10, 10).is_err());
    }

    /// Two channels: bursts of large cycles between long quiet stretches of small ones.
    fn bursts() -> Signals {
        let fs = 100.0;
        let n = 6000;
        let burst = |i: usize| (i / 1000) % 2 == 1 && i % 1000 < 300;
        let a: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                let big = if burst(i) { 3.0 } else { 0.05 };
                big * (2.0 * std::f64::consts::PI * 2.0 * t).sin()
            })
            .collect();
        let b: Vec<f64> = (0..n)
            .map(|i| {
                let t = i as f64 / fs;
                let big = if burst(i + 200) { 2.0 } else { 0.1 };
                big * (2.0 * std::f64::consts::PI * 3.1 * t).cos()
            })
            .collect();
        Signals::from_channels(fs, vec![a, b], None).unwrap()
    }

    #[test]
    fn fatigue_sensitive_editing_keeps_the_damage_and_joins_without_steps() {
        let s = bursts();
        let o = FatigueOptions {
            keep: 0.95,
            b: vec![3.0, 5.0],
            window: 0.5,
            taper: 0.05,
            peaks: true,
        };
        let e = fatigue_sensitive(&s, &o).unwrap();
        // much of the quiet time went, and what was asked stayed, counted again here
        assert!(e.plan.time_ratio() < 0.7, "{}", e.plan.time_ratio());
        for c in 0..2 {
            for (k, b) in o.b.iter().enumerate() {
                let before = fatigue::damage(&fatigue::rainflow(s.channel(c)), *b);
                let after = fatigue::damage(&fatigue::rainflow(e.signals.channel(c)), *b);
                assert!(
                    after / before >= 0.95,
                    "channel {c} b {b}: {}",
                    after / before
                );
                assert!((e.kept[c][k] - after / before).abs() < 1e-12);
            }
            // peaks kept
            assert_eq!(e.signals.max()[c], s.max()[c]);
            assert_eq!(e.signals.min()[c], s.min()[c]);
            // no step anywhere larger than the channel's own largest step
            assert!(
                largest_step(e.signals.channel(c)) <= largest_step(s.channel(c)) * (1.0 + 1e-12)
            );
        }
        assert_eq!(e.signals.len(), e.plan.output_len());
        // the plan cuts another record of the same time base alike
        let again = e.plan.apply(&s).unwrap();
        assert_eq!(again.data(), e.signals.data());
        let other = Signals::zeros(100.0, 1, 10).unwrap();
        assert!(e.plan.apply(&other).is_err());
        // keeping everything changes nothing
        let all = fatigue_sensitive(
            &s,
            &FatigueOptions {
                keep: 1.0,
                ..o.clone()
            },
        )
        .unwrap();
        assert!(all.kept.iter().flatten().all(|k| *k >= 1.0 - 1e-9));
    }
}
