//! Golden values: the bits of excitation, identification, inversion and iteration for fixed seeds
//! are pinned as SHA-256 hashes, so a change of dependency, compiler or code that moves any result
//! by one bit is seen here — the promise "the same script and inputs give the same bits".
//!
//! Excitation uses only ChaCha20 and rustfft's scalar planner: its bits are the same on every
//! machine, and its hashes are pinned unconditionally. The virtual rig (its matrices are built
//! with faer's products), identification, inversion and iteration run faer's dense kernels,
//! which choose their instruction set at run time (AVX-512, AVX2 + FMA or none): their bits are
//! the same for any number of threads and on every machine of one instruction set. They are
//! pinned for each x86-64 set: AVX-512 (measured natively), AVX2 + FMA (under valgrind, which
//! hides AVX-512 from the CPU's feature bits: `valgrind --tool=none target/release/deps/golden-*
//! --nocapture`) — the same bits as AVX-512 for every result here — and the baseline without
//! either (under `qemu-x86_64 -cpu qemu64`, whose SSE2 arithmetic is IEEE-exact), where the
//! rig, the identification and what follows differ in their last bits (no fused multiply-add).
//! aarch64 has no pinned values yet (no aarch64 toolchain on the machines that pinned these):
//! there the test checks that 1 and 2 threads agree, and prints the hashes to pin.
//!
//! Regenerate after an intended change with `cargo test --release --test golden -- --nocapture`
//! (and the two emulated runs above) and copy the printed hashes.

use reverso::excite::{multisine, random, MultisineSpec, Psd, RandomSpec};
use reverso::ident::{arx, ArxOptions, Kind};
use reverso::invert::{auto, Source};
use reverso::iterate::{iterate, IterateOptions};
use reverso::rig::{presets, Rig};
use reverso::signal::Signals;
use sha2::{Digest, Sha256};

/// SHA-256 of a record's rate, names and samples (little-endian f64 bits), hex.
fn hash_signals(s: &Signals) -> String {
    let mut h = Sha256::new();
    h.update(s.fs().to_le_bytes());
    for (c, name) in s.names().iter().enumerate() {
        h.update(name.as_bytes());
        h.update([0]);
        for v in s.channel(c) {
            h.update(v.to_le_bytes());
        }
    }
    hex(&h.finalize())
}

fn hash_values(v: impl IntoIterator<Item = f64>) -> String {
    let mut h = Sha256::new();
    for x in v {
        h.update(x.to_le_bytes());
    }
    hex(&h.finalize())
}

fn hex(b: &[u8]) -> String {
    b.iter().map(|x| format!("{x:02x}")).collect()
}

/// The instruction set faer's kernels choose on this CPU (its own test, in the same order).
fn instruction_set() -> &'static str {
    #[cfg(target_arch = "x86_64")]
    {
        if std::arch::is_x86_feature_detected!("avx512f") {
            return "x86_64 avx512f";
        }
        if std::arch::is_x86_feature_detected!("avx2") && std::arch::is_x86_feature_detected!("fma")
        {
            return "x86_64 avx2+fma";
        }
        "x86_64 baseline"
    }
    #[cfg(not(target_arch = "x86_64"))]
    {
        std::env::consts::ARCH
    }
}

/// Every hash of the chain, by name, in order.
fn chain() -> Vec<(&'static str, String)> {
    let mut out = Vec::new();
    let mut rig = presets::suspension3().unwrap();
    let fs = rig.fs();
    // excitation: band-limited random (one ChaCha20 stream per channel) and a multisine
    let u = random(&RandomSpec::flat(
        rig.inputs(),
        fs,
        64.0,
        (0.3, 0.4 * fs),
        1.0,
        83,
        1.0,
    ))
    .unwrap();
    out.push(("excite::random", hash_signals(&u)));
    let ms = multisine(&MultisineSpec {
        channels: 2,
        fs,
        period: 4.0,
        periods: 2,
        band: (1.0, 0.3 * fs),
        rms: vec![1.0],
        psd: Psd::Flat,
        seed: 5,
        schroeder: false,
    })
    .unwrap();
    out.push(("excite::multisine", hash_signals(&ms)));
    // the virtual rig (sec. 8.3's suspension rig, with its valve and oil dynamics)
    let y = rig.play(&u).unwrap();
    out.push(("rig::play", hash_signals(&y)));
    // identification: a direct reversed inverse of the thesis' orders (sec. 8.3.4), LS
    let model = arx(
        &u,
        &y,
        &ArxOptions::least_squares(Kind::ReversedInverse, vec![9, 9, 14]),
    )
    .unwrap();
    let set = model.equations();
    let coefs = set.eqs.iter().flat_map(|e| {
        e.a.iter()
            .copied()
            .chain(e.b.iter().flat_map(|l| l.coef.iter().copied()))
            .chain(e.c.iter().flat_map(|l| l.coef.iter().copied()))
    });
    out.push(("ident::arx", hash_values(coefs.collect::<Vec<_>>())));
    // inversion: the automatic choice among the stable formulations, applied to a desired record
    let inv = auto(&[Source::Arx(&set)]).unwrap();
    let desired = rig
        .play(
            &random(&RandomSpec::flat(
                rig.inputs(),
                fs,
                32.0,
                (0.3, 0.3 * fs),
                1.0,
                84,
                1.0,
            ))
            .unwrap(),
        )
        .unwrap();
    let linear = inv.apply(&desired, None).unwrap();
    out.push(("invert::apply", hash_signals(&linear)));
    // iteration: three corrections
    let h = iterate(
        &mut rig,
        &inv,
        &desired,
        &IterateOptions {
            max_iter: 3,
            target: 0.0,
            ..Default::default()
        },
        &mut |_, _, _| Ok(None),
    )
    .unwrap();
    out.push((
        "iterate::eta",
        hash_values(h.iterations.iter().flat_map(|i| i.eta.clone())),
    ));
    out.push((
        "iterate::result",
        hash_signals(&h.result().unwrap().unwrap()),
    ));
    out
}

/// Pinned hashes of the machine-independent part.
const EVERYWHERE: &[(&str, &str)] = &[
    (
        "excite::random",
        "b04619106cb913406257e9d1a84c331d8f978f7d32825cade03af0490c1cb5af",
    ),
    (
        "excite::multisine",
        "087e731585d45fa31c8dcda87dc442652f3d2fd7ee1b11453bef3a64187aee06",
    ),
];

/// AVX-512 and AVX2 + FMA give the same bits for every result of the chain.
const FMA: &[(&str, &str)] = &[
    (
        "rig::play",
        "d24805865d72da56cd45bd42cca1401ed30858634e424a0d06688ec00d8a045f",
    ),
    (
        "ident::arx",
        "5f6df15cb9d8910f914d27040f05aaed0a013f96e082c194260b3b5c9369fffd",
    ),
    (
        "invert::apply",
        "32c3200c59847c52f1fc3d86a6daa18f11b717e3e10027e0d0de7ecd524a9677",
    ),
    (
        "iterate::eta",
        "93edc4ee25c623eba0bfbd9cdd6e711b0ba63583bb41e9b1900563d9d1424d50",
    ),
    (
        "iterate::result",
        "d096432e3602e1c8bd67d537d853d03d1f6e3113f9946161cfcc3c32d3982aba",
    ),
];

/// Pinned hashes of the rest, per instruction set.
const PER_SET: &[(&str, &[(&str, &str)])] = &[
    ("x86_64 avx512f", FMA),
    ("x86_64 avx2+fma", FMA),
    (
        "x86_64 baseline",
        &[
            (
                "rig::play",
                "49ec844dc802eea76d971deb12fda5cc1b48330e7d8be6cc63bfbe2fc7e97a59",
            ),
            (
                "ident::arx",
                "bc929727f01d877dd818008fe0bfa0fd1814e887645cd86a8367715bd918dacf",
            ),
            (
                "invert::apply",
                "01689c1cc450a3de56aec9a48429e0c44abf020be81761b3fe887bba36842f32",
            ),
            (
                "iterate::eta",
                "4c17ac37164a3fe92f0976b6803a39b4f15238c18d39f0be9f7b15e89f457f1b",
            ),
            (
                "iterate::result",
                "26911a41e79ec9f593ea3c4b428ea386743ee48e28957db5b0de185549ea6eb5",
            ),
        ],
    ),
];

#[test]
fn results_are_pinned_bit_for_bit_and_do_not_depend_on_the_number_of_threads() {
    // one thread, then two at once
    let alone = chain();
    let pair: Vec<Vec<(&str, String)>> = std::thread::scope(|s| {
        let a = s.spawn(chain);
        let b = s.spawn(chain);
        vec![a.join().unwrap(), b.join().unwrap()]
    });
    for other in &pair {
        assert_eq!(&alone, other, "a result depends on the threads around it");
    }
    let set = instruction_set();
    eprintln!("instruction set: {set}");
    for (name, hash) in &alone {
        eprintln!("    (\"{name}\", \"{hash}\"),");
    }
    let got = |name: &str| alone.iter().find(|(n, _)| *n == name).unwrap().1.clone();
    for (name, want) in EVERYWHERE {
        assert_eq!(
            got(name),
            *want,
            "{name} moved: its bits are meant to be the same everywhere"
        );
    }
    match PER_SET.iter().find(|(s, _)| *s == set) {
        Some((_, pinned)) => {
            assert_eq!(pinned.len(), alone.len() - EVERYWHERE.len());
            for (name, want) in pinned.iter() {
                assert_eq!(got(name), *want, "{name} moved on {set}");
            }
        }
        None => eprintln!("no pinned hashes for {set}: only the thread check ran for the rest"),
    }
}
