// Thesis sec. 7.5 (table 7.2): the two-mass spring–damper with a direct transmission, whose
// forward and reversed inverses are both unstable (eq. 7.18), driven by the linear quadratic
// optimal servo-controller of App. D with two safeguarded off-line corrections.

// --- sec. 7.5: the two-mass spring–damper with a direct transmission, LQ servo-controller -------
// eq. 7.13–7.15 with M, C, K of eq. 7.14 and D of eq. 7.17, discretised at 100 Hz
let fs5 = 100;
let a5 = [[0, 1, 0, 0], [-1100, -25, 300, 10], [0, 0, 0, 1], [150, 5, -200, -30]];
let b5 = [[0, 0], [1, 0], [0, 0], [0, 1]];
let plant = c2d(a5, b5, [[1000, 0, 0, 0], [0, 0, 1000, 0]], [[0.1, 0.2], [0.3, 0.4]], fs5);
assert(!invert::forward(plant).is_stable() && !invert::reversed(plant).is_stable(),
       "sec. 7.5: both inverses are unstable (eq. 7.18)");
// desired responses as in sec. 7.4.3: forces of 0.1–6 Hz and 0.05–2 Hz
let f1 = excite::random(#{fs: fs5, duration: 60, band: [0.1, 6], rms: 10, fade: 2, seed: 716});
let f2 = excite::random(#{fs: fs5, duration: 60, band: [0.05, 2], rms: 10, fade: 2, seed: 717});
let desired = plant.simulate(f1.stack(f2.with_names(["ch2"])));
let servo = invert::lq(plant, #{reference: desired});
let s = servo.servo();
let fmt = |v| `${(v * 100.0).round() / 100.0}`;
let pair = |v| `${fmt.call(v[0])} / ${fmt.call(v[1])}`;
print(`sec. 7.5: loop delays ${pair.call(s.delays)} samples, Riccati residual ${if s.riccati_residual < 1e-12 { "< 1e-12" } else { `${s.riccati_residual}` }}`);
let out = servo.servo_drives(desired);
print(`sec. 7.5: η per stage (LQ drives, correction 1, correction 2) ${out.eta.map(|e| pair.call(e))} %`);
print(`table 7.2: thesis ≤ 1.5 % per channel after two corrections; reverso ${pair.call(out.eta[2])} %`);
assert(s.riccati_residual < 1e-10, "sec. 7.5: the Riccati equation D.52 is solved");
for c in 0..2 {
    assert(out.eta[2][c] <= 1.5, `sec. 7.5: η ≤ 1.5 % on channel ${c + 1} after two corrections (table 7.2)`);
}
// the thesis' fig. 6.4 falls back to the servo-controller; reverso's auto measures it against
// the optimal drive on the desired responses and keeps the better (see scripts/beyond_optimal)
let thesis = invert::auto(plant, #{fallback: "lq", reference: desired});
assert(thesis.method == "lq_servo", "sec. 7.5: with the thesis' fallback, auto gives the LQ servo-controller");
let auto5 = invert::auto(plant, #{reference: desired});
for line in auto5.trace { if line.contains("measured") || line.contains("largest η") { print(`    ${line}`); } }
assert(auto5.method == "optimal", "sec. 7.5: measured on the desired responses, the optimal drive beats the servo");

// --- at the thesis' own rate: the eigenvalues of eq. 7.18 are those of the system sampled at
// 40 Hz (the sections above use 100 Hz); there they agree to the printed digits, and table 7.2
// is printed beside ours
let plant40 = c2d(a5, b5, [[1000, 0, 0, 0], [0, 0, 1000, 0]], [[0.1, 0.2], [0.3, 0.4]], 40);
let near = |got, want| {
    // every printed eigenvalue (re, im) is matched by one of ours to 1e-3
    want.all(|w| got.some(|g| (g.re - w[0]).abs() < 1e-3 && (g.im - w[1]).abs() < 1e-3))
};
let ri40 = invert::reversed(plant40).poles();
let fi40 = invert::forward(plant40).poles();
assert(near.call(ri40, [[-1.828, 0.0], [0.506, 0.872], [0.506, -0.872], [0.130, 0.0]]),
       `eq. 7.18: eig(Φ_ri) at 40 Hz is [−1.828, 0.506 ± 0.872i, 0.130], not ${ri40}`);
assert(near.call(fi40, [[7.680, 0.0], [0.498, 0.858], [0.498, -0.858], [-0.547, 0.0]]),
       `eq. 7.18: eig(Φ_fi) at 40 Hz is [7.680, 0.498 ± 0.858i, −0.547], not ${fi40}`);
print("eq. 7.18 at 40 Hz: both inverses' eigenvalues as printed");
let g1 = excite::random(#{fs: 40, duration: 60, band: [0.1, 6], rms: 10, fade: 2, seed: 716});
let g2 = excite::random(#{fs: 40, duration: 60, band: [0.05, 2], rms: 10, fade: 2, seed: 717});
let desired40 = plant40.simulate(g1.stack(g2.with_names(["ch2"])));
// sec. 7.5 follows sec. 7.4's procedure: a normal ARX model identified on pseudo-random forces of
// 0.2–6 Hz and combined into state space (App. C), whose state is then weighted as App. D's source
// (Ogata 1987) does, Q = I and R = I; reverso's default weights, Q = CᵀC and R = ρ·s·I, do not
// depend on the state's basis
let ex = excite::random(#{channels: 2, fs: 40, duration: 120, band: [0.2, 6], rms: 10, fade: 2, seed: 751});
let arx40 = ident::arx(ex, plant40.simulate(ex), #{order: 2, kind: "normal", nk: 0});
let eye = |k, v| { let m = []; for i in 0..k { let r = []; for j in 0..k { r.push(if i == j { v } else { 0.0 }); } m.push(r); } m };
let ogata = #{reference: desired40, q: eye.call(arx40.states, 1.0), r: eye.call(2, 1.0)};
let runs = [
    ["thesis: whole delays, u + T(e)", arx40, ogata + #{fractional: false, correction: "thesis"}],
    ["fractional delays, minimal residual", arx40, ogata],
    ["default weights, both refinements", plant40, #{reference: desired40}],
];
let thesis72 = [[9.4, 14.6], [1.3, 3.4], [0.5, 1.1]];
let stage = ["LQ optimal input   ", "input correction 1 ", "input correction 2 "];
let results = [];
for run in runs {
    let inv = invert::lq(run[1], run[2]);
    let out = inv.servo_drives(desired40);
    results.push(out.eta);
    print(`table 7.2 at 40 Hz, ${run[0]} (loop delays ${pair.call(inv.servo().delays)} samples):`);
    print("                       thesis ch1 / ch2    reverso ch1 / ch2 (η %)");
    for i in 0..3 {
        print(`  ${stage[i]}   ${thesis72[i][0]} / ${thesis72[i][1]}          ${fmt.call(out.eta[i][0])} / ${fmt.call(out.eta[i][1])}`);
    }
}
// as printed, the thesis' weights nearly reproduce table 7.2 (its first correction beaten, the LQ
// drive's channel 1 and the second correction's channel 1 not); with the delay interpolated and
// the corrections combined by least squares every entry is matched to the printed digit or beaten
for i in 0..3 {
    for c in 0..2 {
        assert((results[1][i][c] * 10.0).round() / 10.0 <= thesis72[i][c],
               `table 7.2 at 40 Hz: ${stage[i]}on channel ${c + 1}: ${results[1][i][c]} % is above the thesis' ${thesis72[i][c]} %`);
        assert(results[1][i][c] <= results[0][i][c] * 1.01, "the refinements never lose to the printed procedure");
    }
}
