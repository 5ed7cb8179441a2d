//! The thesis' published values (ch. 7) and round trips.

use super::*;
use crate::linalg::Mat;
use crate::model::analysis::spectral_radius;
use crate::model::arx::{Equation, Lagged};

fn m(rows: &[&[f64]]) -> Mat {
    Mat::from_rows(&rows.iter().map(|r| r.to_vec()).collect::<Vec<_>>()).unwrap()
}

fn close_c(z: &[Cplx], want: &[(f64, f64)], tol: f64) {
    assert_eq!(z.len(), want.len(), "{z:?} vs {want:?}");
    for (a, b) in z.iter().zip(want) {
        assert!(
            (a.re - b.0).abs() < tol && (a.im - b.1).abs() < tol,
            "{}\nvs {want:?}",
            format_poles(z)
        );
    }
}

fn close(a: &[f64], b: &[f64], tol: f64) {
    assert_eq!(a.len(), b.len(), "{a:?} vs {b:?}");
    for (x, y) in a.iter().zip(b) {
        assert!((x - y).abs() < tol, "{a:?} vs {b:?}");
    }
}

/// Sec. 7.2: A = [1, −0.5, 0.2], B = [0.2, −0.1, 0.4].
fn siso() -> ArxSet {
    ArxSet {
        kind: Kind::Normal,
        fs: 100.0,
        inputs: vec!["u".into()],
        outputs: vec!["y".into()],
        eqs: vec![Equation {
            a: vec![1.0, -0.5, 0.2],
            b: vec![Lagged {
                first: 0,
                coef: vec![0.2, -0.1, 0.4],
            }],
            c: vec![Lagged::default()],
        }],
    }
}

/// Sec. 7.3, eq. 7.7–7.8, with Γ(2,1) and Γ(3,2) as given.
fn two_by_two(g21: f64, g32: f64) -> StateSpace {
    StateSpace::new(
        m(&[
            &[0.0, -0.7, 0.0, -0.20],
            &[1.0, 1.3, 0.0, 0.10],
            &[0.0, 0.4, 0.0, -0.05],
            &[0.0, -0.1, 1.0, 0.30],
        ]),
        m(&[&[0.30, 0.1], &[g21, -0.3], &[0.10, g32], &[0.30, -0.6]]),
        m(&[&[0.0, 1.0, 0.0, 0.0], &[0.0, 0.0, 0.0, 1.0]]),
        m(&[&[0.0, 0.0], &[0.0, 0.0]]),
        100.0,
    )
    .unwrap()
}

/// Random drives faded in and out, followed by rest, so that both directions of time start and
/// end at rest.
fn drive(ch: usize, n: usize, seed: u64) -> Signals {
    crate::ident::tests::drive(ch, n, seed)
        .append(&Signals::zeros(100.0, ch, 300).unwrap())
        .unwrap()
}

fn max_err(a: &Signals, b: &Signals, skip_end: usize) -> f64 {
    let n = a.len() - skip_end;
    (0..a.channels())
        .flat_map(|c| (0..n).map(move |k| (c, k)))
        .map(|(c, k)| (a.channel(c)[k] - b.channel(c)[k]).abs())
        .fold(0.0, f64::max)
}

#[test]
fn sec_7_2_arx_level_inverse_parameters() {
    let fi = arx::forward_inverse(&siso()).unwrap();
    close(&fi.eqs[0].a, &[1.0, -0.5, 2.0], 1e-12); // eq. 7.3
    assert_eq!(fi.eqs[0].b[0].first, 0);
    close(&fi.eqs[0].b[0].coef, &[5.0, -2.5, 1.0], 1e-12); // eq. 7.4
    let ri = arx::reversed_inverse(&siso()).unwrap();
    close(&ri.eqs[0].a, &[1.0, -0.25, 0.5], 1e-12); // eq. 7.5
    assert_eq!(ri.eqs[0].b[0].first, 0);
    close(&ri.eqs[0].b[0].coef, &[0.5, -1.25, 2.5], 1e-12); // eq. 7.6
}

#[test]
fn sec_7_2_poles_and_zeros_of_both_inverses_at_both_levels() {
    let set = siso();
    let fwd = forward(Source::Arx(&set), Level::Arx).unwrap();
    close_c(fwd.poles(), &[(0.25, 1.3919), (0.25, -1.3919)], 1e-4);
    close_c(
        &fwd.state_space().unwrap().zeros().unwrap(),
        &[(0.25, 0.3708), (0.25, -0.3708)],
        1e-4,
    );
    assert!(!fwd.is_stable());
    // identical through state space (sec. 5.5)
    let fwd_ss = forward(Source::Arx(&set), Level::StateSpace).unwrap();
    close_c(fwd_ss.poles(), &[(0.25, 1.3919), (0.25, -1.3919)], 1e-4);
    // the reversed inverse: poles 0.125 ± 0.6960i, zeros 1.25 ± 1.8540i (fig. 7.3)
    for form in [ReversedForm::Arx, ReversedForm::Independent] {
        let rev = reversed(Source::Arx(&set), form).unwrap();
        close_c(rev.poles(), &[(0.125, 0.6960), (0.125, -0.6960)], 1e-4);
        close_c(
            &rev.state_space().unwrap().zeros().unwrap(),
            &[(1.25, 1.8540), (1.25, -1.8540)],
            1e-4,
        );
        assert!(rev.is_stable());
    }
    // relative order 0: the dependent form exists as well and has the same poles
    let dep = reversed(Source::Arx(&set), ReversedForm::Dependent).unwrap();
    close_c(dep.poles(), &[(0.125, 0.6960), (0.125, -0.6960)], 1e-4);
    // auto: the forward inverse is refused for its zeros, the reversed chosen
    let inv = auto(&[Source::Arx(&set)]).unwrap();
    assert_eq!(inv.method(), Method::ReversedInverse);
    let trace = inv.trace().join("\n");
    assert!(trace.contains("outside the unit circle"), "{trace}");
    assert!(trace.contains("chose the reversed inverse"), "{trace}");
}

#[test]
fn sec_7_2_reversed_inverse_reproduces_the_input() {
    let set = siso();
    let u = drive(1, 3000, 5).with_names(vec!["u".into()]).unwrap();
    let y = set.simulate(&u, None).unwrap();
    for form in [
        ReversedForm::Arx,
        ReversedForm::Independent,
        ReversedForm::Dependent,
    ] {
        let inv = reversed(Source::Arx(&set), form).unwrap();
        let back = inv.apply(&y, None).unwrap();
        assert_eq!(back.names(), u.names());
        let e = max_err(&back, &u, 0);
        assert!(e < 1e-9, "{form:?}: {e}");
    }
    // an unstable inverse is refused with the reason
    let fwd = forward(Source::Arx(&set), Level::Arx).unwrap();
    let e = fwd.apply(&y, None).unwrap_err();
    let InvertError::Unstable { largest_pole, .. } = e else {
        panic!("{e:?}")
    };
    // the zeros of B = 0.2 − 0.1 q⁻¹ + 0.4 q⁻²: |z|² = 0.4 / 0.2 = 2, so |z| = √2
    assert!((largest_pole - 2f64.sqrt()).abs() < 1e-9, "{largest_pole}");
}

#[test]
fn sec_7_3_poles_of_the_inverses_of_the_three_variants() {
    // (Γ(2,1), Γ(3,2)), eig(Φ_ri), eig(Φ_fi), the method auto picks — eq. 7.10–7.12
    type Case = (f64, f64, Vec<(f64, f64)>, Vec<(f64, f64)>, Method);
    let cases: [Case; 3] = [
        (
            -0.05,
            0.8,
            vec![(0.478, 0.541), (0.478, -0.541), (0.0, 0.0), (0.0, 0.0)],
            vec![(0.917, 1.038), (0.917, -1.038), (0.0, 0.0), (0.0, 0.0)],
            Method::ReversedInverse,
        ),
        (
            -0.5,
            0.8,
            vec![(1.261, 0.325), (1.261, -0.325), (0.0, 0.0), (0.0, 0.0)],
            vec![(0.7436, 0.1919), (0.7436, -0.1919), (0.0, 0.0), (0.0, 0.0)],
            Method::ForwardInverse,
        ),
        (
            -0.05,
            0.2,
            vec![(3.0, 0.0), (0.8, 0.0), (0.0, 0.0), (0.0, 0.0)],
            vec![(1.25, 0.0), (1.0 / 3.0, 0.0), (0.0, 0.0), (0.0, 0.0)],
            Method::Optimal,
        ),
    ];
    for (g21, g32, ri, fi, pick) in cases {
        let sys = two_by_two(g21, g32);
        let rev = reversed(Source::StateSpace(&sys), ReversedForm::Independent).unwrap();
        close_c(rev.poles(), &ri, 1e-3);
        let fwd = forward(Source::StateSpace(&sys), Level::StateSpace).unwrap();
        close_c(fwd.poles(), &fi, 1e-3);
        // the transmission zeros are the forward inverse's non-zero poles
        close_c(&sys.zeros().unwrap(), &fi[..2], 1e-3);
        let inv = auto(&[Source::StateSpace(&sys)]).unwrap();
        assert_eq!(inv.method(), pick, "{:?}", inv.trace());
        if pick == Method::Optimal {
            // sec. 7.3.3: both inverses unstable, with the deciding poles and zeros traced; the
            // thesis' LQ servo (measured too) tracks this non-minimum-phase pair poorly
            let trace = inv.trace().join("\n");
            assert!(trace.contains("largest |λ| = 3)"), "{trace}");
            assert!(trace.contains("largest |z| = 1.25"), "{trace}");
            assert!(trace.contains("no stable inverse"), "{trace}");
            assert!(trace.contains("LQ servo η"), "{trace}");
            let thesis = AutoOptions {
                fallback: Fallback::Lq,
                ..Default::default()
            };
            let lq = auto_with(&[Source::StateSpace(&sys)], &thesis).unwrap();
            assert_eq!(lq.method(), Method::LqServo);
        }
    }
    // eq. 7.9: the normal model's poles
    close_c(
        &two_by_two(-0.05, 0.8).poles().unwrap(),
        &[
            (0.722, 0.505),
            (0.722, -0.505),
            (0.078, 0.377),
            (0.078, -0.377),
        ],
        1e-3,
    );
}

#[test]
fn sec_7_3_stable_inverses_return_the_input() {
    let u = drive(2, 4000, 11);
    // stable reversed inverse (variant 1) and stable forward inverse (variant 2)
    for (g21, method) in [
        (-0.05, Method::ReversedInverse),
        (-0.5, Method::ForwardInverse),
    ] {
        let sys = two_by_two(g21, 0.8);
        let y = sys.simulate(&u).unwrap();
        let inv = auto(&[Source::StateSpace(&sys)]).unwrap();
        assert_eq!(inv.method(), method);
        let back = inv.apply(&y, None).unwrap();
        // the forward inverse reads one sample ahead (relative order 1): its last drive sample
        // needs a response from beyond the record
        let e = max_err(&back, &u, 1);
        assert!(e < 1e-9, "{method:?}: {e}");
        // an offset recorded with a zero drive is removed first (sec. 6.4.1)
        let zero =
            Signals::from_channels(100.0, vec![vec![0.3; 50], vec![-1.5; 50]], None).unwrap();
        let shifted = y
            .add(
                &Signals::from_channels(100.0, vec![vec![0.3; y.len()], vec![-1.5; y.len()]], None)
                    .unwrap(),
            )
            .unwrap();
        let back = inv.apply(&shifted, Some(&zero)).unwrap();
        assert!(max_err(&back, &u, 1) < 1e-9);
    }
}

#[test]
fn direct_identification_of_the_reversed_inverse_gives_the_same_poles() {
    use crate::ident::arx as identify;
    use crate::ident::tests::opts;
    let sys = two_by_two(-0.05, 0.8);
    let u = drive(2, 6000, 3)
        .with_names(vec!["u1".into(), "u2".into()])
        .unwrap();
    let y = sys.simulate(&u).unwrap();
    let ri = identify(&u, &y, &opts(Kind::ReversedInverse, 2)).unwrap();
    let set = ri.equations();
    let inv = direct(Source::Arx(&set)).unwrap();
    assert_eq!(inv.method(), Method::Direct);
    let p = inv.poles();
    // eq. 7.10: identical pole positions
    close_c(
        p,
        &[(0.478, 0.541), (0.478, -0.541), (0.0, 0.0), (0.0, 0.0)],
        1e-3,
    );
    assert!(inv.is_stable());
    let back = inv.apply(&y, None).unwrap();
    assert!(max_err(&back, &u, 0) < 1e-9, "{}", max_err(&back, &u, 0));
    // auto takes the direct one first
    let normal = identify(&u, &y, &opts(Kind::Normal, 2)).unwrap();
    let ns = normal.equations();
    let inv = auto(&[Source::Arx(&set), Source::Arx(&ns)]).unwrap();
    assert_eq!(inv.method(), Method::Direct);
    assert!(inv.trace()[0].starts_with("candidate 1: reversed inverse ARX model"));
    // and refuses a normal model for direct use
    assert!(direct(Source::StateSpace(&sys))
        .unwrap_err()
        .to_string()
        .contains("normal"));
}

#[test]
fn non_square_systems_get_a_least_squares_forward_inverse() {
    // three responses of two drives: the 2 × 2 system of variant 2 plus the sum of its outputs
    let base = two_by_two(-0.5, 0.8);
    let c = m(&[
        &[0.0, 1.0, 0.0, 0.0],
        &[0.0, 0.0, 0.0, 1.0],
        &[0.0, 1.0, 0.0, 1.0],
    ]);
    let sys = StateSpace::new(
        base.phi().clone(),
        base.gamma().clone(),
        c,
        Mat::zeros(3, 2),
        100.0,
    )
    .unwrap();
    let u = drive(2, 2000, 4);
    let y = sys.simulate(&u).unwrap();
    let inv = auto(&[Source::StateSpace(&sys)]).unwrap();
    assert_eq!(inv.method(), Method::ForwardInverse);
    let back = inv.apply(&y, None).unwrap();
    assert!(max_err(&back, &u, 1) < 1e-9);
    assert_eq!(inv.responses().len(), 3);
    assert_eq!(inv.drives().len(), 2);
}

#[test]
fn delays_differing_between_channels_are_inverted_at_arx_level() {
    // y1(k) = 0.5 y1(k−1) + u1(k−2) + 0.3 u2(k−2); y2(k) = −0.2 y2(k−1) + 0.4 u1(k−1) + u2(k−1):
    // the thesis' forward inverse needs equal delays (sec. 5.4.1); here each channel reads ahead
    // by its own delay
    let l = |first: i64, c: &[f64]| Lagged {
        first,
        coef: c.to_vec(),
    };
    let set = ArxSet {
        kind: Kind::Normal,
        fs: 100.0,
        inputs: vec!["u1".into(), "u2".into()],
        outputs: vec!["y1".into(), "y2".into()],
        eqs: vec![
            Equation {
                a: vec![1.0, -0.5],
                b: vec![l(2, &[1.0]), l(2, &[0.3])],
                c: vec![Lagged::default(), l(1, &[0.0])],
            },
            Equation {
                a: vec![1.0, 0.2],
                b: vec![l(1, &[0.4]), l(1, &[1.0])],
                c: vec![l(1, &[0.0]), Lagged::default()],
            },
        ],
    };
    let u = drive(2, 2000, 8)
        .with_names(vec!["u1".into(), "u2".into()])
        .unwrap();
    let y = set.simulate(&u, None).unwrap();
    let fwd = forward(Source::Arx(&set), Level::Arx).unwrap();
    assert!(fwd.is_stable(), "{:?}", fwd.trace());
    let back = fwd.apply(&y, None).unwrap();
    assert!(max_err(&back, &u, 2) < 1e-9, "{}", max_err(&back, &u, 2));
    // the state-space forward inverse must refuse: h_1 has rank 1 (only channel 2 responds)
    let e = forward(Source::Arx(&set), Level::StateSpace)
        .unwrap_err()
        .to_string();
    assert!(e.contains("different relative orders"), "{e}");
    // the reversed inverse at ARX level works with unequal delays too
    let rev = reversed(Source::Arx(&set), ReversedForm::Arx).unwrap();
    assert!(rev.is_stable(), "{:?}", rev.trace());
    let back = rev.apply(&y, None).unwrap();
    assert!(max_err(&back, &u, 0) < 1e-9, "{}", max_err(&back, &u, 0));
}

/// Sec. 7.4–7.5: the two-mass spring–damper of eq. 7.13–7.15 (M, C, K of eq. 7.14) at `fs`,
/// with the direct transmission D of eq. 7.17.
pub(crate) fn two_mass(fs: f64) -> StateSpace {
    let (m1, m2) = (1.0, 2.0);
    let (c1c2, c2, c2c3) = (25.0, 10.0, 60.0);
    let (k1k2, k2, k2k3) = (1100.0, 300.0, 400.0);
    let a = m(&[
        &[0.0, 1.0, 0.0, 0.0],
        &[-k1k2 / m1, -c1c2 / m1, k2 / m1, c2 / m1],
        &[0.0, 0.0, 0.0, 1.0],
        &[k2 / m2, c2 / m2, -k2k3 / m2, -c2c3 / m2],
    ]);
    let b = m(&[&[0.0, 0.0], &[1.0, 0.0], &[0.0, 0.0], &[0.0, 1.0]]);
    let c = m(&[&[1000.0, 0.0, 0.0, 0.0], &[0.0, 0.0, 1000.0, 0.0]]);
    let d = m(&[&[0.1, 0.2], &[0.3, 0.4]]);
    StateSpace::c2d(&a, &b, &c, &d, fs).unwrap()
}

/// Forces like those of sec. 7.4.3: 0.1–6 Hz on channel 1, 0.05–2 Hz on channel 2, faded.
pub(crate) fn forces(fs: f64, duration: f64) -> Signals {
    let one = |band: (f64, f64), seed: u64| {
        crate::excite::random(&crate::excite::RandomSpec {
            channels: 1,
            fs,
            duration,
            band,
            rms: vec![10.0],
            psd: crate::excite::Psd::Flat,
            seed,
            fade: 2.0,
        })
        .unwrap()
    };
    let second = one((0.05, 2.0), 717)
        .with_names(vec!["ch2".into()])
        .unwrap();
    one((0.1, 6.0), 716).stack(&second).unwrap()
}

#[test]
fn sec_7_5_lq_servo_when_both_inverses_are_unstable() {
    let fs = 100.0;
    let sys = two_mass(fs);
    // eq. 7.18: both inverses unstable (published at the thesis' own sample rate: 7.680 and
    // −1.828; here at 100 Hz)
    let fi = forward(Source::StateSpace(&sys), Level::StateSpace).unwrap();
    let ri = reversed(Source::StateSpace(&sys), ReversedForm::Independent).unwrap();
    assert!(!fi.is_stable() && !ri.is_stable());
    assert!(spectral_radius(fi.poles()) > 2.0 && spectral_radius(ri.poles()) > 2.0);
    // with the thesis' fallback, invert::auto gives the servo-controller and says why
    let desired = sys.simulate(&forces(fs, 60.0)).unwrap();
    let thesis = AutoOptions {
        fallback: Fallback::Lq,
        ..Default::default()
    };
    let auto_inv = auto_with(&[Source::StateSpace(&sys)], &thesis).unwrap();
    assert_eq!(auto_inv.method(), Method::LqServo);
    let trace = auto_inv.trace().join("\n");
    assert!(trace.contains("no stable inverse"), "{trace}");
    assert!(trace.contains("relative residual"), "{trace}");
    // by default both fallbacks are measured on the desired responses: the optimal drive,
    // which sees the whole record, reproduces them far better than the servo (table 7.2's
    // 0.9/0.7 % before corrections against < 0.01 %)
    let measured = auto_with(
        &[Source::StateSpace(&sys)],
        &AutoOptions {
            reference: Some(desired.clone()),
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(measured.method(), Method::Optimal);
    let trace = measured.trace().join("\n");
    assert!(
        trace.contains("measured on the reference") && trace.contains("LQ servo η"),
        "{trace}"
    );
    let y = sys
        .simulate(&measured.apply(&desired, None).unwrap())
        .unwrap();
    for c in 0..2 {
        assert!(crate::metrics::eta(desired.channel(c), y.channel(c)) < 0.01);
    }
    // with no reference, a model-generated test record decides the same way
    assert_eq!(
        auto(&[Source::StateSpace(&sys)]).unwrap().method(),
        Method::Optimal
    );
    // and "optimal" skips the servo design altogether
    let only = auto_with(
        &[Source::StateSpace(&sys)],
        &AutoOptions {
            fallback: Fallback::Optimal,
            ..Default::default()
        },
    )
    .unwrap();
    assert_eq!(only.method(), Method::Optimal);
    assert!(!only.trace().join("\n").contains("Riccati"));
    // a reference that is not the model's responses is refused, saying what it should be
    let e = auto_with(
        &[Source::StateSpace(&sys)],
        &AutoOptions {
            reference: Some(desired.select(&[0]).unwrap()),
            ..Default::default()
        },
    )
    .unwrap_err()
    .to_string();
    assert!(e.contains("1 channels") && e.contains("2 responses"), "{e}");
    // table 7.2: η after the LQ drives and two corrections, against the model
    let o = lq::LqOptions {
        reference: Some(desired.clone()),
        ..Default::default()
    };
    let inv = lq::lq(Source::StateSpace(&sys), &o).unwrap();
    let Realisation::Servo(servo) = inv.realisation() else {
        panic!("not a servo route")
    };
    let (drive, history) = servo.drives(&desired).unwrap();
    assert_eq!(history.len(), 3);
    for (stage, etas) in history.iter().enumerate() {
        eprintln!("stage {stage}: η {etas:?}");
    }
    assert!(history[0].iter().all(|&e| e > 3.0), "{history:?}");
    assert!(history[2].iter().all(|&e| e <= 1.5), "{history:?}");
    assert!(history[1][0] < history[0][0] && history[2][0] < history[1][0]);
    // apply gives the same drives
    let again = inv.apply(&desired, None).unwrap();
    assert_eq!(again.channel(0), drive.channel(0));
    // the delay estimate does not depend on the record length (sec. 5.8.4)
    let delays: Vec<Vec<f64>> = [30.0, 60.0, 120.0]
        .iter()
        .map(|&d| {
            let r = sys.simulate(&forces(fs, d)).unwrap();
            let o = lq::LqOptions {
                reference: Some(r),
                ..Default::default()
            };
            match lq::lq(Source::StateSpace(&sys), &o).unwrap().realisation() {
                Realisation::Servo(s) => s.delays().to_vec(),
                _ => unreachable!(),
            }
        })
        .collect();
    for d in &delays {
        for (a, b) in d.iter().zip(&delays[0]) {
            assert!((a - b).abs() < 0.05, "{delays:?}");
        }
    }
    assert!(
        delays[0].iter().all(|&d| (1.0..=5.0).contains(&d)),
        "{delays:?}"
    );
    // a target stops the corrections early
    let o = lq::LqOptions {
        reference: Some(desired.clone()),
        corrections: 10,
        target: Some(2.0),
        ..Default::default()
    };
    let inv = lq::lq(Source::StateSpace(&sys), &o).unwrap();
    let Realisation::Servo(s) = inv.realisation() else {
        panic!("the LQ inverse is realised as a servo-controller")
    };
    // delays are capped: a huge one is refused with the limit, not cast or overflowed
    for delays in [
        vec![f64::MAX, 1.0],
        vec![1.0, lq::MAX_DELAY as f64 + 1.0],
        vec![f64::NAN, 1.0],
        vec![-0.5, 1.0],
    ] {
        let o = lq::LqOptions {
            delays: Some(delays),
            ..Default::default()
        };
        let e = lq::lq(Source::StateSpace(&sys), &o)
            .unwrap_err()
            .to_string();
        assert!(e.contains("at most 10000 are searched or accepted"), "{e}");
    }
    let (_, h) = s.drives(&desired).unwrap();
    assert!(
        h.len() < 11 && h.last().unwrap().iter().all(|&e| e <= 2.0),
        "{h:?}"
    );
}

/// Table 7.2 at the thesis' own 40 Hz (where eq. 7.18's eigenvalues are the printed ones): the
/// loop's delay interpolated between samples halves the LQ drives' error, and corrections
/// combined by least squares beat the printed law u + T(e) at every channel.
#[test]
fn table_7_2_fractional_delays_and_minimal_residual_corrections() {
    let fs = 40.0;
    let sys = two_mass(fs);
    let desired = sys.simulate(&forces(fs, 60.0)).unwrap();
    let run = |fractional: bool, correction: lq::Correction| {
        let o = lq::LqOptions {
            reference: Some(desired.clone()),
            fractional,
            correction,
            ..Default::default()
        };
        let inv = lq::lq(Source::StateSpace(&sys), &o).unwrap();
        let Realisation::Servo(s) = inv.realisation() else {
            panic!("not a servo route")
        };
        let (u, h) = s.drives(&desired).unwrap();
        // the history is the model's response to the drives returned
        let y = sys.simulate(&u).unwrap();
        for c in 0..2 {
            let e = crate::metrics::eta(desired.channel(c), y.channel(c));
            assert!(
                (e - h.last().unwrap()[c]).abs() < 1e-9 * e.max(1.0),
                "{e} vs {h:?}"
            );
        }
        (s.delays().to_vec(), h)
    };
    let (whole, printed) = run(false, lq::Correction::Thesis);
    let (frac, refined) = run(true, lq::Correction::MinimalResidual);
    eprintln!("whole delays {whole:?}: {printed:?}\nfractional {frac:?}: {refined:?}");
    assert!(whole.iter().all(|d| d.fract() == 0.0), "{whole:?}");
    assert!(frac.iter().any(|d| d.fract() != 0.0), "{frac:?}");
    for (w, f) in whole.iter().zip(&frac) {
        assert!(
            (w - f).abs() <= 0.5,
            "the interpolated minimum stays within half a sample"
        );
    }
    assert_eq!((printed.len(), refined.len()), (3, 3));
    for c in 0..2 {
        // measured: 19.3 / 7.6 % against 9.2 / 4.8 % for the LQ drives
        assert!(
            refined[0][c] < 0.7 * printed[0][c],
            "{printed:?} {refined:?}"
        );
        // measured: 0.82 / 0.83 % against 0.61 / 0.53 % after two corrections
        assert!(
            refined[2][c] < 0.8 * printed[2][c],
            "{printed:?} {refined:?}"
        );
        // the minimal residual never lets an entry grow
        assert!(refined[1][c] < refined[0][c] && refined[2][c] < refined[1][c]);
    }
}

#[test]
fn the_interpolated_minimum_is_the_parabolas_vertex() {
    // (d − 3.3)² + 2 sampled at 0…6: the vertex is found exactly
    let c: Vec<f64> = (0..7).map(|d| (d as f64 - 3.3).powi(2) + 2.0).collect();
    assert!((lq::interpolated_minimum(&c, 3) - 3.3).abs() < 1e-12);
    // at the curve's ends, or where it is flat, the whole sample stands
    assert_eq!(lq::interpolated_minimum(&c, 0), 0.0);
    assert_eq!(lq::interpolated_minimum(&c, 6), 6.0);
    assert_eq!(lq::interpolated_minimum(&[1.0, 1.0, 1.0], 1), 1.0);
}

/// Load reconstruction from a record cut out of a longer one, with an offset (issue: a measured
/// structure's forces at η 13.2 % from rest): a normal model whose zero at 0.995 is its
/// inverse's slow pole. From rest, the inverse's state starts at zero where the record's
/// prehistory had built it up (≈ 200 × the responses' mean), and the pole stretches that into
/// a transient over hundreds of samples; from the data (the record's mirror image over the
/// settling time) the state starts near where the prehistory left it. η at least halved, for
/// the forward inverse (the start is the record's start) and for the reversed inverse of a
/// model whose zero lies outside (the start, in model time, is the record's end). A state
/// estimated from known drives, or given, reconstructs them exactly.
#[test]
fn a_start_from_the_data_removes_the_slow_poles_start_up_transient() {
    use crate::excite::{random, RandomSpec};
    use crate::metrics::eta;
    let fs = 100.0;
    // a static preload beside the dynamic force (a vehicle's weight on a wheel spindle)
    let force = random(&RandomSpec::flat(1, fs, 240.0, (0.5, 5.0), 1.0, 8, 0.0))
        .unwrap()
        .offset(20.0)
        .unwrap();
    let truth = force.slice_samples(12_000, 24_000).unwrap();
    for (zero, reversed_form) in [(0.995, false), (1.0 / 0.995, true)] {
        // x+ = 0.5 x + u, y = c x + u: the zero is 0.5 − c
        let g = StateSpace::new(
            m(&[&[0.5]]),
            m(&[&[1.0]]),
            m(&[&[0.5 - zero]]),
            m(&[&[1.0]]),
            fs,
        )
        .unwrap();
        let rec = g
            .simulate(&force)
            .unwrap()
            .slice_samples(12_000, 24_000)
            .unwrap();
        let inv = if reversed_form {
            reversed(Source::StateSpace(&g), ReversedForm::Auto).unwrap()
        } else {
            forward(Source::StateSpace(&g), Level::StateSpace).unwrap()
        };
        assert!(inv.is_stable(), "{:?}", inv.poles());
        let rest = eta(truth.channel(0), inv.apply(&rec, None).unwrap().channel(0));
        let data = inv.apply_from(&rec, None, &InitialState::Data).unwrap();
        assert_eq!(data.len(), rec.len());
        let data = eta(truth.channel(0), data.channel(0));
        assert!(
            data < 0.5 * rest,
            "zero {zero}: η {data:.3} % from the data, {rest:.3} % from rest"
        );
        // estimated from the drives themselves (checking an inverse on a record whose drives
        // are known): the least-squares state over the first stretch is the prehistory's, and
        // the reconstruction is exact to rounding
        let est = inv
            .apply_from(&rec, None, &InitialState::Estimate(truth.clone()))
            .unwrap();
        assert!(
            max_err(&est, &truth, 0) < 1e-8,
            "{}",
            max_err(&est, &truth, 0)
        );
        // and the model's own response, estimated against the record
        let x = g.estimate_x0(&truth, &rec, 2000).unwrap();
        let y = g.simulate_from(&truth, Some(&x)).unwrap();
        assert!(max_err(&y, &rec, 0) < 1e-9, "{}", max_err(&y, &rec, 0));
        // given the state the prehistory built (the forward inverse's state is the model's,
        // eq. 5.22–5.23), the reconstruction is exact
        if !reversed_form {
            let x = force.channel(0)[..12_000]
                .iter()
                .fold(0.0, |x, u| 0.5 * x + u);
            let exact = inv
                .apply_from(&rec, None, &InitialState::Given(vec![x]))
                .unwrap();
            assert!(
                max_err(&exact, &truth, 0) < 1e-9,
                "{}",
                max_err(&exact, &truth, 0)
            );
            println!("zero {zero}: η {data:.3} % from the data, {rest:.3} % from rest, exact from the state");
        } else {
            println!("zero {zero}: η {data:.3} % from the data, {rest:.3} % from rest");
        }
    }
}

/// Sec. 7.5's system at `fs` and a normal ARX model of order 2 identified on 200 s of random
/// forces (0 to Nyquist, 10 N RMS), its responses with white noise at `noise` × their RMS.
fn identified_two_mass(fs: f64, noise: f64) -> (StateSpace, ArxSet) {
    use crate::excite::{random, RandomSpec};
    let sys = two_mass(fs);
    let u = random(&RandomSpec::flat(
        2,
        fs,
        200.0,
        (0.0, 0.5 * fs),
        10.0,
        4,
        0.0,
    ))
    .unwrap()
    .with_names(vec!["u1".into(), "u2".into()])
    .unwrap();
    let mut y = sys.simulate(&u).unwrap();
    if noise > 0.0 {
        let white = random(&RandomSpec::flat(
            2,
            fs,
            200.0,
            (0.0, 0.5 * fs),
            1.0,
            99,
            0.0,
        ))
        .unwrap();
        let rms = y.rms();
        y = y.edit_channels(|c, x| {
            x.iter_mut()
                .zip(white.channel(c))
                .for_each(|(v, e)| *v += noise * rms[c] * e)
        });
    }
    let set = crate::ident::arx(&u, &y, &crate::ident::tests::opts(Kind::Normal, 2))
        .unwrap()
        .equations();
    (sys, set)
}

/// Sec. 7.5's system at the thesis' 40 Hz, an ARX model identified on random forces with 1 %
/// measurement noise, desired responses from four realisations of sec. 7.4.3's forces: every
/// stage of the LQ route lowers Σ ηᵢ² on the model (by construction — a combination that would
/// raise it is halved towards the current drives, up to three times, else the corrections stop;
/// the least squares minimise Σ‖eᵢ‖²/‖dᵢ‖², which can fall while the L1 ratio η grows), with
/// the default weights and with a tight loop (effort 0.01, where the per-channel η of the
/// least-squares step grew: 1.42 → 1.47 %); with the thesis' weights Q = I, R = I two
/// corrections beat table 7.2 (0.5 / 1.1 %) on every realisation (0.42–0.48 / 0.64–0.68 %
/// measured); the default weights reach 0.59–0.63 / 0.50–0.54 %.
#[test]
fn lq_corrections_never_raise_eta_on_the_model() {
    use crate::excite::{random, RandomSpec};
    let fs = 40.0;
    let (sys, set) = identified_two_mass(fs, 0.01);
    for seeds in [(716u64, 717u64), (1, 2), (3, 4), (5, 6)] {
        let one = |band: (f64, f64), seed: u64| {
            random(&RandomSpec {
                channels: 1,
                fs,
                duration: 60.0,
                band,
                rms: vec![10.0],
                psd: crate::excite::Psd::Flat,
                seed,
                fade: 2.0,
            })
            .unwrap()
        };
        let f = one((0.1, 6.0), seeds.0)
            .stack(
                &one((0.05, 2.0), seeds.1)
                    .with_names(vec!["ch2".into()])
                    .unwrap(),
            )
            .unwrap();
        let desired = sys.simulate(&f).unwrap();
        for (what, q, r, effort) in [
            ("default", None, None, 1.0),
            ("tight", None, None, 0.01),
            (
                "thesis",
                Some(Mat::identity(4)),
                Some(Mat::identity(2)),
                1.0,
            ),
        ] {
            let o = lq::LqOptions {
                reference: Some(desired.clone()),
                q,
                r,
                effort,
                ..Default::default()
            };
            let inv = lq::lq(Source::Arx(&set), &o).unwrap();
            let Realisation::Servo(s) = inv.realisation() else {
                panic!("not a servo route")
            };
            let (_, h) = s.drives(&desired).unwrap();
            let sq = |e: &[f64]| e.iter().map(|v| v * v).sum::<f64>();
            assert!(h.len() >= 2, "{seeds:?} {what}: {h:?}");
            for w in h.windows(2) {
                assert!(sq(&w[1]) < sq(&w[0]), "{seeds:?} {what}: {h:?}");
            }
            let last = h.last().unwrap();
            match what {
                "thesis" => assert!(
                    h.len() == 3 && last[0] <= 0.5 && last[1] <= 1.1,
                    "{seeds:?}: {h:?}"
                ),
                "default" => assert!(last[0] <= 0.7 && last[1] <= 0.6, "{seeds:?}: {h:?}"),
                _ => {}
            }
        }
    }
}

/// `iterate` with the LQ servo route on a rig the model fits (sec. 7.5's system at 40 Hz, an
/// ARX model identified on random forces): η ≤ 0.1 % within five corrections (0.62 / 0.53 % →
/// 0.074 / 0.080 % after one, measured), with and without the correction band, and no
/// correction is held back by the proportion check (with max_step 10 it was: every LQ
/// correction is 15–200 × η there, and the loop crawled to 0.07 % in eight).
#[test]
fn iterate_with_the_lq_servo_converges_on_a_rig_the_model_fits() {
    use crate::iterate::{iterate, CorrectionBand, IterateOptions};
    let fs = 40.0;
    let (sys, set) = identified_two_mass(fs, 0.0);
    let desired = sys.simulate(&forces(fs, 60.0)).unwrap();
    let o = lq::LqOptions {
        reference: Some(desired.clone()),
        ..Default::default()
    };
    let inv = lq::lq(Source::Arx(&set), &o).unwrap();
    let mut rig = crate::rig::LinearRig::new(sys.clone());
    for band in [CorrectionBand::Auto, CorrectionBand::None] {
        let h = iterate(
            &mut rig,
            &inv,
            &desired,
            &IterateOptions {
                max_iter: 5,
                target: 0.1,
                band,
                ..Default::default()
            },
            &mut |_, _, _| Ok(None),
        )
        .unwrap();
        let etas: Vec<&Vec<f64>> = h.iterations.iter().map(|i| &i.eta).collect();
        assert!(
            h.iterations.len() <= 6 && h.iterations.last().unwrap().eta.iter().all(|e| *e <= 0.1),
            "{band:?}: {etas:?}"
        );
        assert!(
            !h.events.iter().any(|e| e.contains("out of proportion")),
            "{:?}",
            h.events
        );
    }
}
