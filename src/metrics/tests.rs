//! Published values (ASTM E1049-85) and identities.

use super::*;
use crate::excite::{random, RandomSpec};

fn sig(x: Vec<f64>) -> Signals {
    Signals::from_channels(100.0, vec![x], None).unwrap()
}

/// ASTM E1049-85 fig. 6 / table 4: the history −2, 1, −3, 5, −1, 3, −4, 4, −2.
#[test]
fn rainflow_reproduces_the_astm_e1049_worked_example() {
    let x = [-2.0, 1.0, -3.0, 5.0, -1.0, 3.0, -4.0, 4.0, -2.0];
    let cycles = rainflow(&x);
    let mut by_range: Vec<(f64, f64)> = Vec::new();
    for c in &cycles {
        match by_range.iter_mut().find(|(r, _)| *r == c.range) {
            Some(e) => e.1 += c.count,
            None => by_range.push((c.range, c.count)),
        }
    }
    by_range.sort_by(|a, b| a.0.total_cmp(&b.0));
    // table 4: range 3 → 0.5, 4 → 1.5, 6 → 0.5, 8 → 1.0, 9 → 0.5
    assert_eq!(
        by_range,
        vec![(3.0, 0.5), (4.0, 1.5), (6.0, 0.5), (8.0, 1.0), (9.0, 0.5)]
    );
    // the full cycle of range 4 (E–F: −1 → 3) has mean 1; C–D / G–H of range 8 …
    assert!(cycles
        .iter()
        .any(|c| c.range == 4.0 && c.count == 1.0 && c.mean == 1.0));
    assert_eq!(cycles.iter().map(|c| c.count).sum::<f64>(), 4.0);
}

#[test]
fn periods_of_a_sine_are_cycles_of_twice_the_amplitude() {
    let (a, n, per) = (2.5, 10, 64);
    // starting at a crest: exactly n cycles of range 2A
    let x: Vec<f64> = (0..=n * per)
        .map(|i| a * (2.0 * std::f64::consts::PI * i as f64 / per as f64).cos())
        .collect();
    let c = rainflow(&x);
    let full: f64 = c
        .iter()
        .filter(|c| (c.range - 2.0 * a).abs() < 1e-9)
        .map(|c| c.count)
        .sum();
    assert_eq!(full, n as f64);
    assert!(c
        .iter()
        .all(|c| (c.range - 2.0 * a).abs() < 1e-9 && c.mean.abs() < 1e-9));
    // starting at zero: n − ½ cycles of 2A and the two half ranges of A at the ends
    let x: Vec<f64> = (0..=n * per)
        .map(|i| a * (2.0 * std::f64::consts::PI * i as f64 / per as f64).sin())
        .collect();
    let c = rainflow(&x);
    let count = |r: f64| -> f64 {
        c.iter()
            .filter(|c| (c.range - r).abs() < 1e-9)
            .map(|c| c.count)
            .sum()
    };
    assert_eq!((count(2.0 * a), count(a)), (n as f64 - 0.5, 1.0));
    // reversals collapse plateaus and monotone runs
    assert_eq!(
        fatigue::reversals(&[0.0, 1.0, 1.0, 2.0, 2.0, 1.0, -1.0, -1.0, 3.0]),
        vec![0.0, 2.0, -1.0, 3.0]
    );
}

#[test]
fn damage_ratios_are_one_for_the_same_signal_and_scale_with_the_exponent() {
    let u = random(&RandomSpec::flat(1, 256.0, 60.0, (0.5, 40.0), 1.0, 12, 1.0)).unwrap();
    let x = u.channel(0);
    let scaled: Vec<f64> = x.iter().map(|v| 1.1 * v).collect();
    for b in [3.0, 5.0, 8.0] {
        assert_eq!(damage_ratio(x, x, b).unwrap(), 1.0);
        let r = damage_ratio(x, &scaled, b).unwrap();
        assert!((r - 1.1f64.powf(b)).abs() < 1e-9 * r, "b {b}: {r}");
    }
    assert!(damage_ratio(x, x, 0.0)
        .unwrap_err()
        .to_string()
        .contains("positive"));
    // the range–mean matrix holds every count
    let c = rainflow(x);
    let m = range_mean_matrix(&c, 16).unwrap();
    let total: f64 = m.counts.iter().sum();
    assert!((total - c.iter().map(|c| c.count).sum::<f64>()).abs() < 1e-9);
    assert_eq!((m.range_edges.len(), m.mean_edges.len()), (17, 17));
}

#[test]
fn metrics_of_known_errors() {
    let d = sig((0..1000).map(|i| (i as f64 * 0.05).sin()).collect());
    let same = eta_per_channel(&d, &d).unwrap();
    assert_eq!(same, vec![0.0]);
    let a = d.scale(1.1).unwrap();
    assert!((eta_per_channel(&d, &a).unwrap()[0] - 10.0).abs() < 1e-9);
    assert!((rms_error(&d, &a).unwrap()[0] - 10.0).abs() < 1e-9);
    assert!((peak_error(&d, &a).unwrap()[0] - 10.0).abs() < 1e-9);
    assert!((correlation(&d, &a).unwrap()[0] - 1.0).abs() < 1e-12);
    assert!((correlation(&d, &d.scale(-1.0).unwrap()).unwrap()[0] + 1.0).abs() < 1e-12);
    // a 10 % amplitude error is 20·log10(1.1) = 0.828 dB in every line
    let o = WelchOptions {
        nfft: 256,
        ..WelchOptions::default()
    };
    let e = psd_error(&d, &a, (0.5, 40.0), &o).unwrap()[0];
    assert!((e - 20.0 * 1.1f64.log10()).abs() < 1e-9, "{e}");
    assert!(psd_error(&d, &a, (60.0, 70.0), &o).is_err());
    // level crossings: a sine of 0.05 rad/sample crosses 0.5 upwards once per period
    let lc = level_crossings(&d, &[0.5, 2.0]);
    assert_eq!(lc, vec![vec![8, 0]]);
    let short = sig(vec![0.0; 10]);
    assert!(rms_error(&d, &short)
        .unwrap_err()
        .to_string()
        .contains("same shape"));
}
