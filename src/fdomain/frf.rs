//! FRF matrix estimation (thesis sec. 1.2, ch. 9; the RPC / ITFC identification): from the
//! identification drives u (m channels) and responses y (p channels), Welch spectra of all m + p
//! channels in one pass (each channel transformed once per segment), then per frequency line
//!
//! - H1 = G_yx G_xx⁻¹ (unbiased under response noise),
//! - H2 = G_yy G_xy⁻¹ (unbiased under drive noise; square systems only),
//! - Hv, per response the total-least-squares estimate from the eigenvector of the smallest
//!   eigenvalue of [[G_xx, G_xyj], [G_yjx, G_yjyj]] (between H1 and H2 under noise on both),
//!
//! with G_xx = E[X Xᴴ], G_yx = E[Y Xᴴ], G_yy = E[Y Yᴴ]; ordinary, multiple and partial coherence;
//! and the singular values (condition number) of H per line.

use super::FdomainError;
use crate::dsp::{spectral_matrix, WelchOptions};
use crate::linalg::{complex_pinv, hermitian_min_eigen, C64};
use crate::signal::Signals;

/// The FRF estimator.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum Estimator {
    /// G_yx G_xx⁻¹.
    #[default]
    H1,
    /// G_yy G_xy⁻¹.
    H2,
    /// Total least squares per response.
    Hv,
    /// Read from a file (`Frf::from_lines`): H only, estimated elsewhere, without the spectra.
    Imported,
}

impl Estimator {
    /// Its script name.
    pub fn name(self) -> &'static str {
        match self {
            Estimator::H1 => "h1",
            Estimator::H2 => "h2",
            Estimator::Hv => "hv",
            Estimator::Imported => "imported",
        }
    }
}

/// Options of an FRF estimate.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct FrfOptions {
    /// Segments, overlap, window and trend removal.
    pub welch: WelchOptions,
    /// The estimator.
    pub estimator: Estimator,
}

/// An estimated FRF matrix with the spectra it came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Frf {
    /// Sampling frequency, Hz.
    pub fs: f64,
    /// Segment length.
    pub nfft: usize,
    /// Line frequencies, Hz (k · fs / nfft).
    pub f: Vec<f64>,
    /// Drive names (m).
    pub inputs: Vec<String>,
    /// Response names (p).
    pub outputs: Vec<String>,
    /// H per line, row-major p × m: `h[(k · p + j) · m + i]`.
    pub h: Vec<C64>,
    /// The spectral matrix of [u; y] per line, S_ab = E[conj(Z_a) Z_b]: `s[(k · n + a) · n + b]`.
    s: Vec<C64>,
    /// Segments averaged.
    pub segments: usize,
    /// How H was estimated.
    pub estimator: Estimator,
}

impl Frf {
    /// Estimates the FRF matrix from drives `u` and responses `y`.
    pub fn estimate(u: &Signals, y: &Signals, o: &FrfOptions) -> Result<Frf, FdomainError> {
        let (m, p) = (u.channels(), y.channels());
        if m == 0 || p == 0 {
            return Err(FdomainError::Invalid(
                "an FRF needs at least one drive and one response channel".into(),
            ));
        }
        if u.fs() != y.fs() || u.len() != y.len() {
            return Err(FdomainError::Invalid(format!(
                "drives and responses must have the same fs and length: {} vs {}",
                u.shape(),
                y.shape()
            )));
        }
        if o.estimator == Estimator::H2 && p != m {
            return Err(FdomainError::Invalid(format!(
                "H2 needs as many responses as drives ({p} responses, {m} drives); use \
                 estimator \"h1\" or \"hv\" for a non-square FRF"
            )));
        }
        // the spectral matrix, its line-major copy and H: refused before any is made
        let n = m + p;
        crate::dsp::spectrum::check_spectra((3 * n * n + p * m).div_ceil(2), 16, n, &o.welch)
            .map_err(FdomainError::Invalid)?;
        let cs = spectral_matrix(&[u, y], &o.welch).map_err(FdomainError::Invalid)?;
        let n = m + p;
        let nf = cs.f.len();
        // per line, from the pair-major layout to line-major n × n blocks
        let mut s = vec![C64::new(0.0, 0.0); nf * n * n];
        for a in 0..n {
            for b in 0..n {
                for (k, v) in cs.pair(a, b).iter().enumerate() {
                    s[(k * n + a) * n + b] = *v;
                }
            }
        }
        let mut frf = Frf {
            fs: u.fs(),
            nfft: o.welch.nfft,
            f: cs.f,
            inputs: u.names().to_vec(),
            outputs: y.names().to_vec(),
            h: vec![C64::new(0.0, 0.0); nf * p * m],
            s,
            segments: cs.segments,
            estimator: o.estimator,
        };
        for k in 0..nf {
            let hk = frf.line_estimate(k)?;
            frf.h[k * p * m..(k + 1) * p * m].copy_from_slice(&hk);
        }
        Ok(frf)
    }

    /// An FRF matrix measured elsewhere (read from a file): H at the lines k · fs / nfft,
    /// k = 0 … nfft/2, row-major p × m per line, without the spectra it was estimated from —
    /// so without coherence, and inverted only with a given λ or rcond.
    pub fn from_lines(
        fs: f64,
        nfft: usize,
        inputs: Vec<String>,
        outputs: Vec<String>,
        h: Vec<C64>,
    ) -> Result<Frf, FdomainError> {
        let (m, p) = (inputs.len(), outputs.len());
        let nf = nfft / 2 + 1;
        if m == 0 || p == 0 || nfft < 2 || !(fs.is_finite() && fs > 0.0) {
            return Err(FdomainError::Invalid(format!(
                "an FRF needs a drive, a response, nfft ≥ 2 and a positive fs ({p} responses, \
                 {m} drives, nfft {nfft}, fs {fs})"
            )));
        }
        if h.len() != nf * p * m {
            return Err(FdomainError::Invalid(format!(
                "{} FRF values for {nf} lines of {p} × {m}",
                h.len()
            )));
        }
        if let Some(bad) = h
            .iter()
            .position(|c| !(c.re.is_finite() && c.im.is_finite()))
        {
            return Err(FdomainError::Invalid(format!(
                "the FRF value of line {} is not finite",
                bad / (p * m)
            )));
        }
        Ok(Frf {
            fs,
            nfft,
            f: (0..nf).map(|k| k as f64 * fs / nfft as f64).collect(),
            inputs,
            outputs,
            h,
            s: Vec::new(),
            segments: 0,
            estimator: Estimator::Imported,
        })
    }

    /// Where H came from, for titles and traces: "H1, 15 segments" or "read from a file".
    pub fn provenance(&self) -> String {
        if self.has_spectra() {
            format!(
                "{}, {}",
                self.estimator.name().to_uppercase(),
                crate::human::count(self.segments, "segment", "segments")
            )
        } else {
            "read from a file".into()
        }
    }

    /// Whether the spectra H was estimated from are at hand (not for an FRF read from a file).
    pub fn has_spectra(&self) -> bool {
        !self.s.is_empty()
    }

    /// Refuses `what` for an FRF without its spectra.
    fn need_spectra(&self, what: &str) -> Result<(), FdomainError> {
        if self.has_spectra() {
            return Ok(());
        }
        Err(FdomainError::Invalid(format!(
            "{what} needs the spectra the FRF was estimated from, and this FRF was read from a \
             file without them; estimate the FRF from drives and responses (invert::frf(u, y)) \
             or do without it"
        )))
    }

    /// Number of drives.
    pub fn inputs(&self) -> usize {
        self.inputs.len()
    }
    /// Number of responses.
    pub fn outputs(&self) -> usize {
        self.outputs.len()
    }
    /// Number of lines.
    pub fn lines(&self) -> usize {
        self.f.len()
    }
    /// The responses this FRF gives for drives `u` (m channels at its fs): every frame of
    /// `nfft` samples (periodic Hann, 50 % overlap, Σ w = 1) transformed, multiplied by H line
    /// by line and added back — the FRF as a filter (thesis sec. 10.2's simulation of a
    /// frequency-domain model). Impulse responses longer than a frame are cut.
    pub fn simulate(&self, u: &Signals) -> Result<Signals, FdomainError> {
        let (m, p) = (self.inputs(), self.outputs());
        if u.channels() != m {
            return Err(FdomainError::Invalid(format!(
                "the FRF has {m} drives but the signals have {} channels",
                u.channels()
            )));
        }
        if (u.fs() - self.fs).abs() > 1e-9 * self.fs {
            return Err(FdomainError::Invalid(format!(
                "the drives are at {} Hz but the FRF was measured at {} Hz",
                u.fs(),
                self.fs
            )));
        }
        let used = vec![true; self.lines()];
        let data = super::inverse::LineFilter {
            lines: &self.h,
            used: &used,
            outs: p,
            ins: m,
            nfft: self.nfft,
        }
        .frames(u);
        Signals::from_channel_major(u.fs(), self.outputs.clone(), vec![String::new(); p], data)
            .map_err(FdomainError::from)
    }

    /// Line spacing, Hz.
    pub fn df(&self) -> f64 {
        self.fs / self.nfft as f64
    }
    /// H at line k (p × m, row-major).
    pub fn line(&self, k: usize) -> &[C64] {
        let pm = self.outputs() * self.inputs();
        &self.h[k * pm..(k + 1) * pm]
    }

    fn sv(&self, k: usize, a: usize, b: usize) -> C64 {
        let n = self.inputs() + self.outputs();
        self.s[(k * n + a) * n + b]
    }
    /// `G_xx[a][b] = E[X_a conj(X_b)]`.
    fn gxx(&self, k: usize, a: usize, b: usize) -> C64 {
        self.sv(k, b, a)
    }
    /// `G_yx[j][i] = E[Y_j conj(X_i)]`.
    fn gyx(&self, k: usize, j: usize, i: usize) -> C64 {
        self.sv(k, i, self.inputs() + j)
    }
    /// `G_yy[j][l] = E[Y_j conj(Y_l)]`.
    fn gyy(&self, k: usize, j: usize, l: usize) -> C64 {
        let m = self.inputs();
        self.sv(k, m + l, m + j)
    }

    fn gxx_pinv(&self, k: usize) -> Result<Vec<C64>, FdomainError> {
        let m = self.inputs();
        let g: Vec<C64> = (0..m * m).map(|x| self.gxx(k, x / m, x % m)).collect();
        Ok(complex_pinv(&g, m, m, 1e-12, 0.0)?.0)
    }

    fn line_estimate(&self, k: usize) -> Result<Vec<C64>, FdomainError> {
        let (m, p) = (self.inputs(), self.outputs());
        let zero = C64::new(0.0, 0.0);
        let mut h = vec![zero; p * m];
        match self.estimator {
            Estimator::H1 => {
                let gi = self.gxx_pinv(k)?;
                for j in 0..p {
                    for i in 0..m {
                        h[j * m + i] = (0..m).map(|l| self.gyx(k, j, l) * gi[l * m + i]).sum();
                    }
                }
            }
            Estimator::H2 => {
                // G_xy[i][j] = E[X_i conj(Y_j)] = conj(G_yx[j][i])
                let gxy: Vec<C64> = (0..m * p)
                    .map(|x| self.gyx(k, x % p, x / p).conj())
                    .collect();
                let gi = complex_pinv(&gxy, m, p, 1e-12, 0.0)?.0;
                for j in 0..p {
                    for i in 0..m {
                        h[j * m + i] = (0..p).map(|l| self.gyy(k, j, l) * gi[l * m + i]).sum();
                    }
                }
            }
            Estimator::Imported => return Ok(self.line(k).to_vec()),
            Estimator::Hv => {
                let n = m + 1;
                for j in 0..p {
                    let mut g = vec![zero; n * n];
                    for a in 0..m {
                        for b in 0..m {
                            g[a * n + b] = self.gxx(k, a, b);
                        }
                        g[a * n + m] = self.gyx(k, j, a).conj();
                        g[m * n + a] = self.gyx(k, j, a);
                    }
                    g[m * n + m] = self.gyy(k, j, j);
                    let (_, v) = hermitian_min_eigen(&g, n)?;
                    if v[m].norm() > 0.0 {
                        for i in 0..m {
                            h[j * m + i] = -(v[i] / v[m]).conj();
                        }
                    }
                }
            }
        }
        Ok(h)
    }

    /// Ordinary coherence γ²_ji = |G_yx ji|² / (G_xx ii · G_yy jj) per line, `[k][j][i]`.
    pub fn coherence(&self) -> Result<Vec<f64>, FdomainError> {
        self.need_spectra("the coherence")?;
        let (m, p) = (self.inputs(), self.outputs());
        let mut out = Vec::with_capacity(self.lines() * p * m);
        for k in 0..self.lines() {
            for j in 0..p {
                for i in 0..m {
                    let den = self.gxx(k, i, i).re * self.gyy(k, j, j).re;
                    out.push(ratio(self.gyx(k, j, i).norm_sqr(), den));
                }
            }
        }
        Ok(out)
    }

    /// Multiple coherence of each response with all drives, γ²_j = G_yx Gxx⁻¹ G_xy / G_yy, per
    /// line `[k][j]`.
    pub fn multiple_coherence(&self) -> Result<Vec<f64>, FdomainError> {
        self.need_spectra("the multiple coherence")?;
        let (m, p) = (self.inputs(), self.outputs());
        let mut out = Vec::with_capacity(self.lines() * p);
        for k in 0..self.lines() {
            let gi = self.gxx_pinv(k)?;
            for j in 0..p {
                let mut num = C64::new(0.0, 0.0);
                for a in 0..m {
                    for b in 0..m {
                        num += self.gyx(k, j, a) * gi[a * m + b] * self.gyx(k, j, b).conj();
                    }
                }
                out.push(ratio(num.re, self.gyy(k, j, j).re));
            }
        }
        Ok(out)
    }

    /// Partial coherence of response j with drive i, the other drives' contributions removed
    /// (conditioned spectra, Bendat & Piersol): with r the other drives,
    /// G_iy·r = G_iy − G_ir G_rr⁻¹ G_ry (and likewise G_ii·r, G_yy·r), γ² = |G_iy·r|² / (G_ii·r
    /// G_yy·r); per line `[k][j][i]`. With one drive it is the ordinary coherence.
    pub fn partial_coherence(&self) -> Result<Vec<f64>, FdomainError> {
        self.need_spectra("the partial coherence")?;
        let (m, p) = (self.inputs(), self.outputs());
        let mut out = Vec::with_capacity(self.lines() * p * m);
        for k in 0..self.lines() {
            for j in 0..p {
                // G(a, b) = E[A conj(B)] over a, b ∈ drives ∪ {y}, y at index m
                let g = |a: usize, b: usize| -> C64 {
                    match (a == m, b == m) {
                        (false, false) => self.gxx(k, a, b),
                        (false, true) => self.gyx(k, j, a).conj(),
                        (true, false) => self.gyx(k, j, b),
                        (true, true) => self.gyy(k, j, j),
                    }
                };
                for i in 0..m {
                    let r: Vec<usize> = (0..m).filter(|&x| x != i).collect();
                    let nr = r.len();
                    let grr: Vec<C64> = (0..nr * nr).map(|x| g(r[x / nr], r[x % nr])).collect();
                    let gi = if nr > 0 {
                        complex_pinv(&grr, nr, nr, 1e-12, 0.0)?.0
                    } else {
                        Vec::new()
                    };
                    let cond = |a: usize, b: usize| -> C64 {
                        let mut v = g(a, b);
                        for (x, &ra) in r.iter().enumerate() {
                            for (y, &rb) in r.iter().enumerate() {
                                v -= g(a, ra) * gi[x * nr + y] * g(rb, b);
                            }
                        }
                        v
                    };
                    let (iy, ii, yy) = (cond(i, m), cond(i, i), cond(m, m));
                    out.push(if ii.re > 0.0 && yy.re > 0.0 {
                        ratio(iy.norm_sqr(), ii.re * yy.re)
                    } else {
                        0.0
                    });
                }
            }
        }
        Ok(out)
    }

    /// Per line, the response power the drives do not explain — the noise spectrum of the fit,
    /// (1 − γ²_j) G_yy,j with γ²_j the multiple coherence of response j (Bendat & Piersol) —
    /// `[k][j]`, and the drive power G_aa `[k][a]`, both one-sided densities.
    pub fn noise_and_drive_power(&self) -> Result<(Vec<f64>, Vec<f64>), FdomainError> {
        self.need_spectra("the Wiener λ (lambda \"auto\", from the noise the coherence shows)")?;
        let (m, p) = (self.inputs(), self.outputs());
        let coh = self.multiple_coherence()?;
        let mut noise = Vec::with_capacity(self.lines() * p);
        let mut drive = Vec::with_capacity(self.lines() * m);
        for k in 0..self.lines() {
            for j in 0..p {
                noise.push((1.0 - coh[k * p + j]).max(0.0) * self.gyy(k, j, j).re.max(0.0));
            }
            for a in 0..m {
                drive.push(self.gxx(k, a, a).re.max(0.0));
            }
        }
        Ok((noise, drive))
    }

    /// The power density of response j at line k, G_yy,j (0 for an FRF without its spectra).
    pub fn response_power(&self, k: usize, j: usize) -> f64 {
        if !self.has_spectra() {
            return 0.0;
        }
        self.gyy(k, j, j).re.max(0.0)
    }

    /// Singular values of H per line, descending, `[k][s]` (min(p, m) per line).
    pub fn singular_values(&self) -> Result<Vec<f64>, FdomainError> {
        let (m, p) = (self.inputs(), self.outputs());
        let mut out = Vec::with_capacity(self.lines() * p.min(m));
        for k in 0..self.lines() {
            let (_, s) = complex_pinv(self.line(k), p, m, 0.0, 0.0)?;
            out.extend(s);
        }
        Ok(out)
    }

    /// H at `f` Hz, linearly interpolated between the neighbouring lines (p × m, row-major).
    pub fn at(&self, f: f64) -> Result<Vec<C64>, FdomainError> {
        let nyq = self.fs / 2.0;
        if !(f.is_finite() && (0.0..=nyq).contains(&f)) {
            return Err(FdomainError::Invalid(format!(
                "frequency {f} Hz lies outside 0 … {nyq} Hz (the Nyquist frequency)"
            )));
        }
        let x = f / self.df();
        let k0 = (x.floor() as usize).min(self.lines() - 1);
        let k1 = (k0 + 1).min(self.lines() - 1);
        let t = x - k0 as f64;
        Ok(self
            .line(k0)
            .iter()
            .zip(self.line(k1))
            .map(|(a, b)| a * (1.0 - t) + b * t)
            .collect())
    }
}

fn ratio(num: f64, den: f64) -> f64 {
    if den > 0.0 {
        (num / den).clamp(0.0, 1.0)
    } else {
        0.0
    }
}
