//! A schedule's events iterated side by side (`iterate_concurrently`, what `iterate_each` and
//! schedule::run do on a virtual rig): 8 road events of 2 minutes each on rig::vehicle4 (the
//! nonlinear servo-hydraulic rig, whose plays are the cost), one identified direct reversed
//! inverse (sec. 5.7.2), a zero-drive play and 3 corrections per event.
//!
//! Reference in the same run: the events one after the other on one thread (what a schedule on
//! a rig of one physical thing does); the ratio printed, and the histories checked to be the
//! same bits. Goal: the events' wall time falls with the cores (about × 2 on two), the results
//! do not move. Run: `cargo bench --bench schedule` (`REVERSO_BENCH_SCHEDULE_EVENTS`,
//! `REVERSO_BENCH_SCHEDULE_SECONDS` set the size).

use reverso::excite::{random, RandomSpec};
use reverso::ident::{arx, ArxOptions};
use reverso::invert::{direct, Source};
use reverso::iterate::{iterate_concurrently, ForkedJob, History, IterateOptions};
use reverso::model::Kind;
use reverso::rig::{presets, Rig, Transducers};
use std::time::Instant;

mod common;
use common::{peak_rss, reset_peak};

fn env(name: &str, default: usize) -> usize {
    std::env::var(name)
        .ok()
        .and_then(|v| v.parse().ok())
        .unwrap_or(default)
}

fn main() {
    let events = env("REVERSO_BENCH_SCHEDULE_EVENTS", 8);
    let seconds = env("REVERSO_BENCH_SCHEDULE_SECONDS", 120) as f64;
    let rig = presets::vehicle4()
        .unwrap()
        .with_transducers(Transducers {
            noise: vec![0.002, 0.002, 0.1, 0.1],
            quantisation: vec![],
            seed: 841,
        })
        .unwrap();
    let fs = rig.fs();
    let m = rig.inputs();
    let drives = |dur: f64, hi: f64, rms: f64, seed: u64| {
        random(&RandomSpec::flat(m, fs, dur, (0.3, hi), rms, seed, 1.0)).unwrap()
    };
    let mut bench = rig.clone();
    let u = drives(64.0, 0.4 * fs, 1.0, 83);
    let y = bench.play(&u).unwrap();
    let o = ArxOptions::least_squares(Kind::ReversedInverse, vec![6, 6, 9, 9]);
    let inv = direct(Source::Arx(&arx(&u, &y, &o).unwrap().equations())).unwrap();
    let desired: Vec<_> = (0..events)
        .map(|e| {
            let road = drives(seconds, 0.3 * fs, 0.6 + 0.1 * e as f64, 900 + e as u64);
            bench.play(&road).unwrap()
        })
        .collect();
    let data = (desired[0].data().len() * 8) as f64;
    println!(
        "schedule: {events} events of {seconds} s on vehicle4 ({} drives, {} responses at {fs} Hz), \
         zero drive + 3 corrections each; one event's record {:.1} MB",
        m,
        rig.outputs(),
        data / 1e6
    );
    let io = IterateOptions {
        max_iter: 3,
        target: 0.0,
        ..Default::default()
    };
    let jobs = || -> Vec<ForkedJob> {
        desired
            .iter()
            .enumerate()
            .map(|(e, d)| ForkedJob {
                rig: rig.fork(1000 + e as u64).unwrap(),
                desired: d.clone(),
            })
            .collect()
    };
    let run = |threads: usize| -> (f64, f64, Vec<History>) {
        reset_peak();
        let t = Instant::now();
        let h = iterate_concurrently(
            jobs(),
            &inv,
            &io,
            threads,
            &|_, _, _, _| Ok(None),
            &mut |_| {},
        );
        let secs = t.elapsed().as_secs_f64();
        let h: Vec<History> = h.into_iter().map(|h| h.unwrap()).collect();
        (secs, peak_rss() as f64 / 1e6, h)
    };
    let (t1, p1, h1) = run(1);
    println!("  reference: one after the other, one thread   {t1:>7.2} s   peak RSS {p1:>6.1} MB");
    let cores = std::thread::available_parallelism().map_or(1, |n| n.get());
    let (tn, pn, hn) = run(cores);
    println!(
        "  side by side on {cores} threads                 {tn:>7.2} s   peak RSS {pn:>6.1} MB   (× {:.2} faster)",
        t1 / tn
    );
    let same = h1.iter().zip(&hn).all(|(a, b)| {
        a.iterations.len() == b.iterations.len()
            && a.iterations.iter().zip(&b.iterations).all(|(p, q)| {
                p.eta == q.eta && p.drive.load().unwrap().data() == q.drive.load().unwrap().data()
            })
    });
    let worst = hn
        .iter()
        .map(|h| {
            h.iterations[h.best]
                .eta
                .iter()
                .fold(0.0f64, |a, b| a.max(*b))
        })
        .fold(0.0f64, f64::max);
    println!(
        "  the same bits on 1 and {cores} threads: {}; largest best η over the events {worst:.2} %",
        if same { "yes" } else { "NO" }
    );
    assert!(same, "the histories depend on the thread count");
}
