//! FRF estimation and inversion on systems whose frequency response is known exactly.

use super::*;
use crate::dsp::WelchOptions;
use crate::excite::{random, RandomSpec};
use crate::linalg::{complex_pinv, Mat, C64};
use crate::model::StateSpace;
use crate::signal::Signals;

fn m(rows: &[&[f64]]) -> Mat {
    Mat::from_rows(&rows.iter().map(|r| r.to_vec()).collect::<Vec<_>>()).unwrap()
}

/// A well-damped 2-input, 3-output system at 100 Hz (poles of radius ≤ 0.9: its impulse
/// response dies within 0.5 s, far shorter than the 10 s segments used below).
fn plant() -> StateSpace {
    StateSpace::new(
        m(&[
            &[1.2, -0.72, 0.0, 0.0],
            &[1.0, 0.0, 0.0, 0.0],
            &[0.0, 0.0, 0.5, -0.4],
            &[0.0, 0.0, 0.5, 0.6],
        ]),
        m(&[&[1.0, 0.2], &[0.0, 0.0], &[0.3, 1.0], &[0.0, 0.5]]),
        m(&[
            &[0.5, 0.3, 0.2, 0.0],
            &[0.0, 0.4, 1.0, 0.1],
            &[0.2, 0.0, 0.0, 0.7],
        ]),
        m(&[&[0.1, 0.0], &[0.0, 0.2], &[0.05, 0.05]]),
        100.0,
    )
    .unwrap()
}

/// The exact H(e^{jω}) = C (zI − Φ)⁻¹ Γ + D (p × m, row-major).
fn exact(s: &StateSpace, f: f64) -> Vec<C64> {
    let n = s.states();
    let z = C64::from_polar(1.0, 2.0 * std::f64::consts::PI * f / s.fs());
    let mut a = vec![C64::new(0.0, 0.0); n * n];
    for i in 0..n {
        for j in 0..n {
            a[i * n + j] = C64::new(-s.phi().get(i, j), 0.0);
        }
        a[i * n + i] += z;
    }
    let (ai, _) = complex_pinv(&a, n, n, 0.0, 0.0).unwrap();
    let (p, mm) = (s.outputs(), s.inputs());
    let mut h = vec![C64::new(0.0, 0.0); p * mm];
    for j in 0..p {
        for i in 0..mm {
            let mut v = C64::new(s.d().get(j, i), 0.0);
            for a1 in 0..n {
                for b1 in 0..n {
                    v += s.c().get(j, a1) * ai[a1 * n + b1] * s.gamma().get(b1, i);
                }
            }
            h[j * mm + i] = v;
        }
    }
    h
}

fn noise(ch: usize, dur: f64, band: (f64, f64), rms: f64, seed: u64) -> Signals {
    random(&RandomSpec::flat(ch, 100.0, dur, band, rms, seed, 1.0)).unwrap()
}

fn opts(nfft: usize, e: Estimator) -> FrfOptions {
    FrfOptions {
        welch: WelchOptions {
            nfft,
            ..WelchOptions::default()
        },
        estimator: e,
    }
}

#[test]
fn every_estimator_recovers_a_known_frf_without_noise() {
    let s = plant();
    let u = noise(2, 400.0, (0.0, 50.0), 1.0, 1);
    let y = s.simulate(&u).unwrap();
    for e in [Estimator::H1, Estimator::Hv] {
        let frf = Frf::estimate(&u, &y, &opts(1000, e)).unwrap();
        assert_eq!((frf.lines(), frf.df()), (501, 0.1));
        let mut worst = 0.0f64;
        for k in (5..500).step_by(7) {
            let h = exact(&s, frf.f[k]);
            let scale = h.iter().map(|v| v.norm()).fold(0.0, f64::max);
            for (a, b) in frf.line(k).iter().zip(&h) {
                worst = worst.max((a - b).norm() / scale);
            }
        }
        // leakage of a 10 s Hann segment on responses that decay within 0.5 s: ~1e-3
        assert!(worst < 5e-3, "{e:?}: {worst}");
    }
    // noise-free: every response is fully explained by the drives
    let frf = Frf::estimate(&u, &y, &opts(1000, Estimator::H1)).unwrap();
    let mc = frf.multiple_coherence().unwrap();
    assert!(
        mc[5 * 3..495 * 3].iter().all(|g| *g > 0.999),
        "multiple coherence"
    );
    let pc = frf.partial_coherence().unwrap();
    assert!(
        pc[5 * 6..495 * 6].iter().all(|g| *g > 0.99),
        "partial coherence"
    );
    // two independent drives share each response: on average over the lines their ordinary
    // coherences add up to the multiple coherence, 1 (each line scatters by the drives' chance
    // correlation, ~1/segments)
    let oc = frf.coherence().unwrap();
    for j in 0..3 {
        let mean = (5..495)
            .map(|k| oc[(k * 3 + j) * 2] + oc[(k * 3 + j) * 2 + 1])
            .sum::<f64>()
            / 490.0;
        assert!((mean - 1.0).abs() < 0.03, "response {j}: {mean}");
    }
    assert!(frf.at(12.34).is_ok() && frf.at(60.0).is_err());
    let sv = frf.singular_values().unwrap();
    assert_eq!(sv.len(), 501 * 2);
    assert!(sv.chunks(2).all(|c| c[0] >= c[1]));
}

#[test]
fn h1_is_unbiased_under_response_noise_and_h2_under_drive_noise() {
    // SISO: response 0 of the plant driven by drive 0 only
    let s = plant();
    let u = noise(2, 400.0, (0.0, 50.0), 1.0, 2);
    let u1 = Signals::from_channels(100.0, vec![u.channel(0).to_vec(), vec![0.0; u.len()]], None)
        .unwrap();
    let y = s.simulate(&u1).unwrap();
    let y0 = Signals::from_channels(100.0, vec![y.channel(0).to_vec()], None).unwrap();
    let x0 = Signals::from_channels(100.0, vec![u.channel(0).to_vec()], None).unwrap();
    let ny = noise(1, 400.0, (0.0, 50.0), 0.5 * y0.rms()[0], 3);
    let nx = noise(1, 400.0, (0.0, 50.0), 0.5, 4);
    let gain = |frf: &Frf| -> f64 {
        // the median over the band of Re(H_est / H): 1 for an unbiased estimator (a mean of
        // magnitudes would be pulled up by the scatter where |H| is small)
        let mut r: Vec<f64> = (5..245)
            .map(|k| (frf.line(k)[0] / exact(&s, frf.f[k])[0]).re)
            .collect();
        r.sort_by(f64::total_cmp);
        r[r.len() / 2]
    };
    let o = |e| opts(500, e);
    // response noise of 50 % RMS: H1 unbiased, H2 biased upwards by 1/γ²
    let yn = y0.add(&ny).unwrap();
    let (h1, h2, hv) = (
        Frf::estimate(&x0, &yn, &o(Estimator::H1)).unwrap(),
        Frf::estimate(&x0, &yn, &o(Estimator::H2)).unwrap(),
        Frf::estimate(&x0, &yn, &o(Estimator::Hv)).unwrap(),
    );
    let (g1, g2, gv) = (gain(&h1), gain(&h2), gain(&hv));
    assert!((g1 - 1.0).abs() < 0.02, "H1 {g1}");
    assert!(g2 > 1.1, "H2 {g2}");
    assert!(gv > g1 - 0.02 && gv < g2, "Hv {gv} between {g1} and {g2}");
    // drive noise (a noisy drive transducer): H2 unbiased, H1 biased downwards
    let xn = x0.add(&nx).unwrap();
    let (h1, h2) = (
        Frf::estimate(&xn, &y0, &o(Estimator::H1)).unwrap(),
        Frf::estimate(&xn, &y0, &o(Estimator::H2)).unwrap(),
    );
    let (g1, g2) = (gain(&h1), gain(&h2));
    assert!((g2 - 1.0).abs() < 0.02, "H2 {g2}");
    assert!(g1 < 0.9, "H1 {g1}");
    // coherence of flat drive and flat response noise: γ² = |H|²Sxx / (|H|²Sxx + Snn)
    let h1 = Frf::estimate(&x0, &yn, &o(Estimator::H1)).unwrap();
    let coh = h1.coherence().unwrap();
    let sxx = 1.0 / 50.0;
    let snn = (0.5 * y0.rms()[0]).powi(2) / 50.0;
    let (mut worst, mut sum) = (0.0f64, 0.0);
    for (f, c) in h1.f.iter().zip(&coh).take(245).skip(5) {
        let g = exact(&s, *f)[0].norm_sqr() * sxx;
        let e = (c - g / (g + snn)).abs();
        worst = worst.max(e);
        sum += e;
    }
    // 199 Hann segments: each line scatters by a few hundredths, the mean error is far smaller
    assert!(
        worst < 0.15 && sum / 240.0 < 0.02,
        "{worst} {}",
        sum / 240.0
    );
}

#[test]
fn the_inverse_returns_the_drives_in_both_modes_and_by_least_squares() {
    let s = plant();
    let u = noise(2, 200.0, (0.5, 40.0), 1.0, 5);
    let y = s.simulate(&u).unwrap();
    let frf = Frf::estimate(&u, &y, &opts(1000, Estimator::H1)).unwrap();
    // a new drive, its responses, and the drives recovered from them (3 responses → 2 drives)
    let d = noise(2, 60.0, (0.5, 40.0), 1.0, 6);
    let desired = s.simulate(&d).unwrap();
    // what remains is the FRF's leakage error (~3e-3, above) carried through the inverse
    for mode in [DriveMode::Frames, DriveMode::Whole { taper: 0.0 }] {
        let inv = FrfInverse::new(
            frf.clone(),
            &InverseOptions {
                mode,
                ..Default::default()
            },
        )
        .unwrap();
        let got = inv.drives(&desired).unwrap();
        assert_eq!(got.names(), u.names());
        for c in 0..2 {
            let eta = crate::metrics::eta(d.channel(c), got.channel(c));
            assert!(eta < 0.6, "{mode:?} channel {c}: η {eta} %");
        }
    }
}

#[test]
fn regularisation_and_bad_requests() {
    let s = plant();
    let u = noise(2, 100.0, (0.0, 50.0), 1.0, 7);
    let y = s.simulate(&u).unwrap();
    let frf = Frf::estimate(&u, &y, &opts(500, Estimator::H1)).unwrap();
    let plain = FrfInverse::new(frf.clone(), &InverseOptions::default()).unwrap();
    let tik = FrfInverse::new(
        frf.clone(),
        &InverseOptions {
            lambda: 0.5,
            ..Default::default()
        },
    )
    .unwrap();
    // Tikhonov shrinks every line's inverse: ‖H⁺_λ‖ ≤ ‖H⁺‖, strictly where σ_min is small
    let norm = |v: &[C64]| v.iter().map(|x| x.norm_sqr()).sum::<f64>().sqrt();
    let pm = 6;
    let mut strictly = 0;
    for k in 1..frf.lines() {
        let (a, b) = (
            norm(&plain.hinv[k * pm..(k + 1) * pm]),
            norm(&tik.hinv[k * pm..(k + 1) * pm]),
        );
        assert!(b <= a * (1.0 + 1e-12), "line {k}");
        if b < 0.9 * a {
            strictly += 1;
        }
    }
    assert!(strictly > frf.lines() / 2, "{strictly}");
    assert!(plain.condition[10].is_finite() && plain.condition[10] >= 1.0);
    // a record shorter than one frame, and one of a few frames, are both covered
    for n in [37, 1234] {
        let d = noise(2, 40.0, (1.0, 30.0), 1.0, 8)
            .slice_samples(0, n)
            .unwrap();
        let got = plain.drives(&s.simulate(&d).unwrap()).unwrap();
        assert_eq!(got.len(), n);
        assert!(got.data().iter().all(|v| v.is_finite()));
    }
    // the DC line gives no drive by default; a band leaves out the rest too
    assert!(!plain.used[0] && plain.used[1]);
    let banded = FrfInverse::new(
        frf.clone(),
        &InverseOptions {
            band: Some((5.0, 20.0)),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(banded.used.iter().filter(|u| **u).count(), 76);
    // errors
    let e = Frf::estimate(&u, &y, &opts(500, Estimator::H2))
        .unwrap_err()
        .to_string();
    assert!(e.contains("non-square"), "{e}");
    let y1 = Signals::from_channels(100.0, vec![y.channel(0).to_vec()], None).unwrap();
    let f1 = Frf::estimate(&u, &y1, &opts(500, Estimator::H1)).unwrap();
    let e = FrfInverse::new(f1, &InverseOptions::default())
        .unwrap_err()
        .to_string();
    assert!(e.contains("cannot determine 2 drives"), "{e}");
    let e = FrfInverse::new(
        frf.clone(),
        &InverseOptions {
            band: Some((10.0, 80.0)),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("Nyquist"), "{e}");
    let e = Frf::estimate(&u, &y, &opts(1 << 20, Estimator::H1))
        .unwrap_err()
        .to_string();
    assert!(e.contains("smaller nfft"), "{e}");
    let e = plain
        .drives(&Signals::zeros(100.0, 2, 100).unwrap())
        .unwrap_err()
        .to_string();
    assert!(e.contains("reads 3 responses"), "{e}");
}

/// `lambda: "auto"` for the FRF inverse (the Wiener rule per line) on sec. 7.5's two-mass system
/// (both classical inverses unstable), identified and driven with response noise of 1–30 % of
/// the responses' RMS on the identification and on the desired records: the drives' error lands
/// near the best a sweep of one λ for all lines finds, and the median chosen λ within a factor 3
/// of that sweep's best (here noise and drive levels are alike on both channels, so λ relative
/// to the whitened H̃ is λ relative to H).
#[test]
fn the_wiener_rule_chooses_lambda_near_the_best_swept_one() {
    let s = crate::invert::tests::two_mass(100.0);
    let u = noise(2, 60.0, (0.1, 30.0), 10.0, 31);
    let y = s.simulate(&u).unwrap();
    let f = noise(2, 60.0, (0.1, 10.0), 10.0, 32);
    let desired = s.simulate(&f).unwrap();
    let add = |x: &Signals, level: f64, seed: u64| -> Signals {
        let n = noise(2, 60.0, (0.0, 50.0), 1.0, seed);
        let rms = x.rms();
        x.clone().edit_channels(|c, v| {
            for (a, b) in v.iter_mut().zip(n.channel(c)) {
                *a += level * rms[c] * b;
            }
        })
    };
    let fit = |inv: &FrfInverse, dn: &Signals| -> f64 {
        let d = inv.drives(dn).unwrap();
        (0..2)
            .map(|c| crate::metrics::eta(f.channel(c), d.channel(c)))
            .sum::<f64>()
            / 2.0
    };
    let o = |regularisation, lambda| InverseOptions {
        rcond: 0.0,
        lambda,
        regularisation,
        mode: DriveMode::Whole { taper: 1.0 },
        ..Default::default()
    };
    for level in [0.01, 0.03, 0.1, 0.3] {
        let (yn, dn) = (add(&y, level, 33), add(&desired, level, 34));
        let frf = Frf::estimate(&u, &yn, &opts(512, Estimator::H1)).unwrap();
        let (best_l, best) = (-16..=4)
            .map(|k| {
                let l = 10f64.powf(k as f64 / 4.0);
                let inv = FrfInverse::new(frf.clone(), &o(Regularisation::Given, l)).unwrap();
                (l, fit(&inv, &dn))
            })
            .min_by(|a, b| a.1.total_cmp(&b.1))
            .unwrap();
        let auto = FrfInverse::new(frf.clone(), &o(Regularisation::Wiener, 0.0)).unwrap();
        let got = fit(&auto, &dn);
        let mut chosen: Vec<f64> = (0..frf.lines())
            .filter(|&k| auto.used[k] && (0.1..=30.0).contains(&frf.f[k]))
            .map(|k| auto.lambda[k])
            .collect();
        chosen.sort_by(f64::total_cmp);
        let median = chosen[chosen.len() / 2];
        eprintln!(
            "noise {level}: swept best λ {best_l:.2e} η {best:.1} %, Wiener median λ {median:.2e} \
             η {got:.1} %"
        );
        assert!(got <= 1.25 * best, "noise {level}: {got} against {best}");
        assert!(
            median > best_l / 3.0 && median < best_l * 3.0,
            "noise {level}: median λ {median} against the swept best {best_l}"
        );
        // lines the excitation did not reach give no drive
        let top = frf.lines() - 1;
        assert!(auto.lambda[top] > 1.0, "{}", auto.lambda[top]);
    }
}

/// The FRF as a filter (`Frf::simulate`): the responses it gives for the drives it was measured
/// with are the system's to within the frames' truncation and the estimate's spread (its
/// impulse response dies within a tenth of the 10 s frames), and a wrong channel count is
/// refused.
#[test]
fn the_frf_simulates_the_responses_of_the_system_it_was_measured_on() {
    let sys = plant();
    let u = noise(2, 200.0, (0.0, 50.0), 1.0, 3);
    let y = sys.simulate(&u).unwrap();
    let frf = Frf::estimate(&u, &y, &opts(1000, Estimator::H1)).unwrap();
    let sim = frf.simulate(&u).unwrap();
    assert_eq!(sim.names(), y.names());
    // away from the ends (the first and last half frame lack their overlap partner's start)
    let (a, b) = (500, y.len() - 500);
    for c in 0..3 {
        let e = crate::metrics::eta(&y.channel(c)[a..b], &sim.channel(c)[a..b]);
        assert!(e < 1.0, "response {c}: η {e} %");
    }
    let e = frf.simulate(&y).unwrap_err().to_string();
    assert!(e.contains("2 drives"), "{e}");
}
