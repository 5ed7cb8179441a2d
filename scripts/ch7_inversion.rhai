// Thesis sec. 7.2–7.3: stability decides the inversion. The SISO system of eq. 7.1–7.2 and the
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
    #{name: "7.3.3", g21: -0.05, g32: 0.2, ri: 3.0, fi: 1.25, pick: "lq_servo"},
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
    if v.pick == "lq_servo" {
        // no stable inverse exists: one transmission zero lies outside the unit circle (1.25)
        // and one inside with its reciprocal outside (0.333 → 3). The servo is designed and its
        // loop is stable, but with a non-minimum-phase zero it tracks poorly (η well above
        // 10 %); sec. 7.5 below is the thesis' servo case
        assert(inv.is_stable() && inv.servo().riccati_residual < 1e-10,
               `sec. ${v.name}: the servo loop is stable and its Riccati equation solved`);
    } else {
        // a forward inverse reads one sample ahead: its last drive sample lies beyond the record
        let e = util::max_diff(back.slice(0.0, back.duration - 0.02), u2.slice(0.0, u2.duration - 0.02));
        assert(e < 1e-9, `sec. ${v.name}: the inverse returns the input (error ${e})`);
    }
}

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
print(`sec. 7.5: loop delays ${s.delays} samples, Riccati residual ${s.riccati_residual}`);
let out = servo.servo_drives(desired);
print(`sec. 7.5: η per stage (LQ drives, correction 1, correction 2) ${out.eta}`);
assert(s.riccati_residual < 1e-10, "sec. 7.5: the Riccati equation D.52 is solved");
for c in 0..2 {
    assert(out.eta[2][c] <= 1.5, `sec. 7.5: η ≤ 1.5 % on channel ${c + 1} after two corrections (table 7.2)`);
}
let auto5 = invert::auto(plant);
assert(auto5.method == "lq_servo", "sec. 7.5: invert::auto falls back to the LQ servo-controller");
