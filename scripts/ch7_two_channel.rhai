// Thesis sec. 7.2–7.3 (the two-channel system and its three eigenvalue variants): stability
// decides the inversion. The SISO system of eq. 7.1–7.2 and the
// two-channel system of eq. 7.7–7.8 in its three variants are inverted in state space, the poles
// of the forward and reversed inverses compared with the published ones (eq. 7.10–7.12), and
// invert::auto must choose as the thesis does: the reversed inverse, then the forward inverse,
// then neither — and fall back to the LQ servo-controller (App. D). Every stable inverse,
// applied to the model's response, must return the input.

import "_util" as util;

let fs = 100;

fn largest(poles) {
    let r = 0.0;
    for p in poles { let m = (p.re * p.re + p.im * p.im).sqrt(); if m > r { r = m; } }
    r
}

// --- sec. 7.2: SISO, A = [1 −0.5 0.2], B = [0.2 −0.1 0.4] -------------------------------------
let siso = ss([[0.5, 1.0], [-0.2, 0.0]], [[0.0], [0.36]], [[1.0, 0.0]], [[0.2]], fs);
let z = siso.zeros();
print(`sec. 7.2 zeros ${z}`);
assert((z[0].re - 0.25).abs() < 1e-4 && (z[0].im.abs() - 1.3919).abs() < 1e-4,
       "zeros 0.25 ± 1.3919i (fig. 7.1)");
let fi = invert::forward(siso);
assert(!fi.is_stable(), "the forward inverse is unstable (fig. 7.2)");
let ri = invert::reversed(siso);
assert((ri.poles()[0].re - 0.125).abs() < 1e-4 && (ri.poles()[0].im.abs() - 0.6960).abs() < 1e-4,
       "reversed inverse poles 0.125 ± 0.6960i (fig. 7.3)");
let inv = invert::auto(siso);
assert(inv.method == "reversed_inverse", "auto chooses the reversed inverse for sec. 7.2");

let u1 = excite::random(#{fs: fs, duration: 40, fade: 1, seed: 73}).append(zeros(fs, 1, 300));
let back = inv.apply(siso.simulate(u1));
let e = util::max_diff(back, u1);
print(`sec. 7.2 reversed inverse returns the input to ${e}`);
assert(e < 1e-9, "the reversed inverse returns the input");

// --- sec. 7.3: the 2 × 2 system and its variants -------------------------------------------------
fn two_by_two(g21, g32, fs) {
    let phi = [[0, -0.7, 0, -0.2], [1, 1.3, 0, 0.1], [0, 0.4, 0, -0.05], [0, -0.1, 1, 0.3]];
    let gamma = [[0.3, 0.1], [g21, -0.3], [0.1, g32], [0.3, -0.6]];
    ss(phi, gamma, [[0, 1, 0, 0], [0, 0, 0, 1]], [[0, 0], [0, 0]], fs)
}

let variants = [
    #{name: "7.3.1", g21: -0.05, g32: 0.8, ri: 0.7221, fi: 1.3850, pick: "reversed_inverse"},
    #{name: "7.3.2", g21: -0.5, g32: 0.8, ri: 1.3022, fi: 0.7680, pick: "forward_inverse"},
    #{name: "7.3.3", g21: -0.05, g32: 0.2, ri: 3.0, fi: 1.25, pick: "optimal"},
];
let u2 = excite::random(#{channels: 2, fs: fs, duration: 40, fade: 1, seed: 74})
    .append(zeros(fs, 2, 300));
for v in variants {
    let m = two_by_two(v.g21, v.g32, fs);
    let r_ri = largest(invert::reversed(m).poles());
    let r_fi = largest(invert::forward(m).poles());
    print(`sec. ${v.name}: largest |pole| reversed ${r_ri} (published ${v.ri}), forward ${r_fi} (published ${v.fi})`);
    assert((r_ri - v.ri).abs() < 2e-3 && (r_fi - v.fi).abs() < 2e-3,
           `sec. ${v.name}: inverse poles as published (eq. 7.10–7.12)`);
    let inv = invert::auto(m);
    for line in inv.trace { print(`    ${line}`); }
    assert(inv.method == v.pick, `sec. ${v.name}: auto chooses the ${v.pick}`);
    let y = m.simulate(u2);
    let back = inv.apply(y);
    if v.pick == "optimal" {
        // no stable inverse exists: one transmission zero lies outside the unit circle (1.25)
        // and one inside with its reciprocal outside (0.333 → 3). The thesis falls back to the
        // LQ servo, which tracks poorly with a non-minimum-phase zero (η well above 10 %, in
        // the trace); measured against it, the optimal drive over the record wins
        let servo = invert::auto(m, #{fallback: "lq"});
        assert(servo.method == "lq_servo" && servo.is_stable() && servo.servo().riccati_residual < 1e-10,
               `sec. ${v.name}: the thesis' servo loop is stable and its Riccati equation solved`);
        let e = metrics::eta(y, m.simulate(back));
        print(`sec. ${v.name}: the optimal drives reproduce the responses to η ${e} %`);
        assert(e[0] < 0.1 && e[1] < 0.1, `sec. ${v.name}: the optimal drives reproduce the responses`);
    } else {
        // a forward inverse reads one sample ahead: its last drive sample lies beyond the record
        let e = util::max_diff(back.slice(0.0, back.duration - 0.02), u2.slice(0.0, u2.duration - 0.02));
        assert(e < 1e-9, `sec. ${v.name}: the inverse returns the input (error ${e})`);
    }
}
