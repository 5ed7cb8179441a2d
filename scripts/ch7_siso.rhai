// Thesis sec. 7.2: the single-input single-output system A = [1 −0.5 0.2], B = [0.2 −0.1 0.4]
// (eq. 7.1–7.2), identified from noise-free simulated data as a normal model and directly as the
// forward inverse (eq. 7.3–7.4) and the reversed inverse (eq. 7.5–7.6). Published values are
// compared to the identified ones; the reversed inverse must reproduce the input.

let fs = 100;
// the system in observable canonical state-space form: Φ = [[−a1, 1], [−a2, 0]],
// Γ = [b1 − a1 b0, b2 − a2 b0], C = [1 0], D = b0
let system = ss([[0.5, 1.0], [-0.2, 0.0]], [[0.0], [0.36]], [[1.0, 0.0]], [[0.2]], fs);

// random excitation that starts and ends at rest, then 2 s of rest so the response dies away
let u = excite::random(#{fs: fs, duration: 60, fade: 1, seed: 72}).append(zeros(fs, 1, 200));
let y = system.simulate(u);

let published = #{
    normal: #{a: [1.0, -0.5, 0.2], b: [0.2, -0.1, 0.4]},
    forward_inverse: #{a: [1.0, -0.5, 2.0], b: [5.0, -2.5, 1.0]},
    reversed_inverse: #{a: [1.0, -0.25, 0.5], b: [0.5, -1.25, 2.5]},
};

fn worst(x, y) {
    let w = 0.0;
    for i in 0..x.len() { let d = (x[i] - y[i]).abs(); if d > w { w = d; } }
    w
}

print("kind               published A / B                 identified A / B                          max error");
for kind in ["normal", "forward_inverse", "reversed_inverse"] {
    let m = ident::arx(u, y, #{order: 2, kind: kind});
    let p = m.polynomials(0);
    let want = published[kind];
    let err = worst(p.a, want.a).max(worst(p.b[0], want.b));
    print(`${kind}    ${want.a} / ${want.b}    ${p.a} / ${p.b[0]}    ${err}`);
    assert(err < 1e-8, `${kind}: identified polynomials match the thesis within 1e-8 (error ${err})`);
}

// the forward inverse is unstable (poles 0.25 ± 1.39i, fig. 7.2); the reversed inverse is stable
// and, simulated backwards from the responses, gives the input back
let fi = ident::arx(u, y, #{order: 2, kind: "forward_inverse"});
assert(fi.fit[0] > 1e300, "the forward inverse cannot be simulated (unstable)");
let ri = ident::arx(u, y, #{order: 2, kind: "reversed_inverse"});
let drive = ri.simulate(y);
let eta = 100.0 * (drive - u).max_abs()[0] / u.max_abs()[0];
print(`reversed inverse reproduces the input: peak error ${eta} % of the peak input`);
assert(eta < 1e-6, "reversed inverse reproduces the input");
