//! Discrete-time MIMO state-space models, the form every identified model is combined into
//! (thesis ch. 4, App. B/C): x(k+1) = Φ x(k) + Γ u(k), y(k) = C x(k) + D u(k), at a sample rate fs.
//! This module owns construction with shape checks, zero-order-hold discretisation of continuous
//! models, and simulation.

use crate::linalg::{LinalgError, Mat};
use crate::signal::{SignalError, Signals};
use std::fmt;

/// Why a model could not be built or used.
#[derive(Debug, Clone, PartialEq)]
pub enum ModelError {
    /// Matrix dimensions do not fit together.
    Shape(String),
    /// A numerical step failed.
    Linalg(LinalgError),
    /// Building the output signals failed.
    Signal(SignalError),
}

impl fmt::Display for ModelError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            ModelError::Shape(s) => f.write_str(s),
            ModelError::Linalg(e) => write!(f, "{e}"),
            ModelError::Signal(e) => write!(f, "{e}"),
        }
    }
}

impl std::error::Error for ModelError {}

impl From<LinalgError> for ModelError {
    fn from(e: LinalgError) -> Self {
        ModelError::Linalg(e)
    }
}
impl From<SignalError> for ModelError {
    fn from(e: SignalError) -> Self {
        ModelError::Signal(e)
    }
}

/// A discrete-time state-space model.
#[derive(Debug, Clone, PartialEq)]
pub struct StateSpace {
    phi: Mat,
    gamma: Mat,
    c: Mat,
    d: Mat,
    fs: f64,
}

fn check_shapes(a: &Mat, b: &Mat, c: &Mat, d: &Mat, what: &str) -> Result<(), ModelError> {
    let n = a.rows();
    if a.cols() != n {
        return Err(ModelError::Shape(format!(
            "{what} must be square, not {}×{}",
            a.rows(),
            a.cols()
        )));
    }
    if b.rows() != n {
        return Err(ModelError::Shape(format!(
            "the input matrix has {} rows but the state matrix has {n} states",
            b.rows()
        )));
    }
    if c.cols() != n {
        return Err(ModelError::Shape(format!(
            "the output matrix has {} columns but there are {n} states",
            c.cols()
        )));
    }
    if d.rows() != c.rows() || d.cols() != b.cols() {
        return Err(ModelError::Shape(format!(
            "the feed-through matrix is {}×{} but must be {}×{} (outputs × inputs)",
            d.rows(),
            d.cols(),
            c.rows(),
            b.cols()
        )));
    }
    Ok(())
}

fn check_fs(fs: f64) -> Result<(), ModelError> {
    if fs.is_finite() && fs > 0.0 {
        Ok(())
    } else {
        Err(ModelError::Shape(format!(
            "sampling frequency {fs} Hz is not a positive finite number"
        )))
    }
}

impl StateSpace {
    /// A discrete model from its matrices Φ, Γ, C, D at `fs` Hz.
    pub fn new(phi: Mat, gamma: Mat, c: Mat, d: Mat, fs: f64) -> Result<Self, ModelError> {
        check_fs(fs)?;
        check_shapes(&phi, &gamma, &c, &d, "Φ")?;
        Ok(StateSpace {
            phi,
            gamma,
            c,
            d,
            fs,
        })
    }

    /// Zero-order-hold discretisation of ẋ = A x + B u, y = C x + D u at `fs` Hz:
    /// Φ = e^{AT}, Γ = ∫₀ᵀ e^{As} ds B, both from one exponential of the augmented matrix
    /// [[A, B], [0, 0]]·T.
    pub fn c2d(a: &Mat, b: &Mat, c: &Mat, d: &Mat, fs: f64) -> Result<Self, ModelError> {
        check_fs(fs)?;
        check_shapes(a, b, c, d, "A")?;
        let n = a.rows();
        let m = b.cols();
        let t = 1.0 / fs;
        let mut aug = Mat::zeros(n + m, n + m);
        for i in 0..n {
            for j in 0..n {
                aug.set(i, j, a.get(i, j) * t);
            }
            for j in 0..m {
                aug.set(i, n + j, b.get(i, j) * t);
            }
        }
        let e = aug.expm()?;
        let mut phi = Mat::zeros(n, n);
        let mut gamma = Mat::zeros(n, m);
        for i in 0..n {
            for j in 0..n {
                phi.set(i, j, e.get(i, j));
            }
            for j in 0..m {
                gamma.set(i, j, e.get(i, n + j));
            }
        }
        StateSpace::new(phi, gamma, c.clone(), d.clone(), fs)
    }

    /// Number of states.
    pub fn states(&self) -> usize {
        self.phi.rows()
    }
    /// Number of inputs.
    pub fn inputs(&self) -> usize {
        self.gamma.cols()
    }
    /// Number of outputs.
    pub fn outputs(&self) -> usize {
        self.c.rows()
    }
    /// Sampling frequency in Hz.
    pub fn fs(&self) -> f64 {
        self.fs
    }
    /// Φ.
    pub fn phi(&self) -> &Mat {
        &self.phi
    }
    /// Γ.
    pub fn gamma(&self) -> &Mat {
        &self.gamma
    }
    /// C.
    pub fn c(&self) -> &Mat {
        &self.c
    }
    /// D.
    pub fn d(&self) -> &Mat {
        &self.d
    }

    /// Response to `u` from a zero initial state; outputs are named `y1…`.
    pub fn simulate(&self, u: &Signals) -> Result<Signals, ModelError> {
        if u.channels() != self.inputs() {
            return Err(ModelError::Shape(format!(
                "the model has {} inputs but the signal has {} channels",
                self.inputs(),
                u.channels()
            )));
        }
        if u.fs() != self.fs {
            return Err(ModelError::Shape(format!(
                "the model runs at {} Hz but the signal is sampled at {} Hz; resample first",
                self.fs,
                u.fs()
            )));
        }
        let (n, m, p, len) = (self.states(), self.inputs(), self.outputs(), u.len());
        let mut x = vec![0.0; n];
        let mut xn = vec![0.0; n];
        let mut uk = vec![0.0; m];
        let mut y = vec![0.0; p * len];
        let chans: Vec<&[f64]> = u.iter_channels().collect();
        for k in 0..len {
            for (j, c) in chans.iter().enumerate() {
                uk[j] = c[k];
            }
            for i in 0..p {
                let mut acc = 0.0;
                let cr = self.c.row(i);
                for s in 0..n {
                    acc += cr[s] * x[s];
                }
                let dr = self.d.row(i);
                for j in 0..m {
                    acc += dr[j] * uk[j];
                }
                y[i * len + k] = acc;
            }
            for (i, xi) in xn.iter_mut().enumerate() {
                let mut acc = 0.0;
                let pr = self.phi.row(i);
                for s in 0..n {
                    acc += pr[s] * x[s];
                }
                let gr = self.gamma.row(i);
                for j in 0..m {
                    acc += gr[j] * uk[j];
                }
                *xi = acc;
            }
            std::mem::swap(&mut x, &mut xn);
        }
        if let Some(pos) = y.iter().position(|v| !v.is_finite()) {
            return Err(ModelError::Shape(format!(
                "the simulation diverged (output y{} at sample {} is not finite); is the model \
                 unstable?",
                pos / len.max(1) + 1,
                pos % len.max(1)
            )));
        }
        let names = (1..=p).map(|i| format!("y{i}")).collect();
        Ok(Signals::from_channel_major(
            self.fs,
            names,
            vec![String::new(); p],
            y,
        )?)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn c2d_of_an_integrator_and_a_first_order_lag() {
        // ẋ = u: Φ = 1, Γ = T
        let one = Mat::identity(1);
        let m = StateSpace::c2d(&Mat::zeros(1, 1), &one, &one, &Mat::zeros(1, 1), 10.0).unwrap();
        assert!((m.gamma().get(0, 0) - 0.1).abs() < 1e-15);
        // ẋ = −a x + a u: Φ = e^{−aT}, Γ = 1 − e^{−aT}
        let a = 3.0;
        let am = Mat::from_rows(&[vec![-a]]).unwrap();
        let bm = Mat::from_rows(&[vec![a]]).unwrap();
        let m = StateSpace::c2d(&am, &bm, &one, &Mat::zeros(1, 1), 100.0).unwrap();
        let e = (-a / 100.0f64).exp();
        assert!((m.phi().get(0, 0) - e).abs() < 1e-14);
        assert!((m.gamma().get(0, 0) - (1.0 - e)).abs() < 1e-14);
        // the step response reaches the closed form at every sample
        let u = Signals::from_channels(100.0, vec![vec![1.0; 50]], None).unwrap();
        let y = m.simulate(&u).unwrap();
        for (k, v) in y.channel(0).iter().enumerate() {
            assert!((v - (1.0 - e.powi(k as i32))).abs() < 1e-12);
        }
    }

    #[test]
    fn shape_errors() {
        let one = Mat::identity(1);
        let e = StateSpace::new(one.clone(), Mat::zeros(2, 1), one.clone(), one.clone(), 1.0)
            .unwrap_err();
        assert!(e.to_string().contains("input matrix has 2 rows"));
        let m = StateSpace::new(one.clone(), one.clone(), one.clone(), one, 1.0).unwrap();
        let u = Signals::zeros(2.0, 1, 3).unwrap();
        assert!(m.simulate(&u).unwrap_err().to_string().contains("resample"));
    }
}
