// Exact discretisation and simulation: the step response of a first-order lag
// ẋ = −a x + a u sampled with a zero-order hold is 1 − e^{−a k T} at every sample k.
let a = 5.0;
let fs = 100.0;
let lag = c2d([[-a]], [[a]], [[1.0]], [[0.0]], fs);
let bench = rig::linear(lag);
let y = bench.play(zeros(fs, 1, 200) + 1.0);
let ys = y.to_array()[0];
let worst = 0.0;
for k in 0..ys.len() {
    let exact = 1.0 - (-a * k / fs).exp();
    let err = (ys[k] - exact).abs();
    if err > worst { worst = err; }
}
assert(worst < 1e-12, `step response matches the closed form (worst error ${worst})`);

// the same seed gives the same bits; another seed another record
let spec = #{channels: 2, fs: 256, duration: 8, band: [2, 50], rms: [1.0, 2.0], seed: 99};
let u1 = excite::random(spec);
let u2 = excite::random(spec);
assert((u1 - u2).max_abs() == [0.0, 0.0], "same seed, same drive");
spec.seed = 100;
assert((u1 - excite::random(spec)).max_abs()[0] > 0.1, "other seed, other drive");
assert((u1.rms()[1] - 2.0).abs() < 1e-9, "rms met exactly");
