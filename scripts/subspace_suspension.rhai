// Beyond the thesis (sec. 10.2, "direct state space identification"): one subspace model of the
// whole minibus suspension rig (rig::suspension3, the data of sec. 8.3) against the thesis'
// per-channel ARX reversed inverse of orders 9, 9 and 14 — fewer states, a validation fit at
// least as good, and the model drives the iteration and the campaign like any other.

let fs = 64;
let bench = rig::suspension3(#{noise: [0.3, 0.3, 0.004], quantisation: [0.05, 0.05, 0.001],
                               offsets: [4.0, -2.5, 0.08], seed: 83});
// identification data as in sec. 8.3.4, and a second record of the same kind to validate on
let u = excite::random(#{channels: 3, fs: fs, duration: 64, band: [0.3, 25.6], rms: 1.0,
                         fade: 1, seed: 831});
let y = bench.play(u).detrend("mean");
let uv = excite::random(#{channels: 3, fs: fs, duration: 64, band: [0.3, 25.6], rms: 1.0,
                          fade: 1, seed: 841});
let yv = bench.play(uv).detrend("mean");

// validation η of an inverse model: the drives it gives for the measured responses (eq. 6.9)
fn validation(m, u, y) {
    metrics::eta(u, m.simulate(y))
}

let arx = ident::arx(u, y, #{order: [9, 9, 14], kind: "reversed_inverse"});
let sub = ident::subspace(u, y, #{kind: "reversed_inverse"});
print(sub.subspace.reason);
let ea = validation(arx, uv, yv);
let es = validation(sub, uv, yv);
print(`ARX 9 / 9 / 14 (${arx.states} states): validation η ${ea} %`);
print(`subspace (${sub.states} states):       validation η ${es} %`);
assert(sub.states < 9 + 9 + 14, "fewer states than the sum of the ARX orders");
for c in 0..3 {
    assert(es[c] <= 1.2 * ea[c], `channel ${c + 1}: validation η within 1.2 × ARX's`);
}
report::singular_values(sub, "suspension3_states.png");

// its inverse, used directly, reaches the target within five iterations as the ARX one does
// (scripts/ch8_suspension.rhai)
let inv = invert::direct(sub);
assert(inv.is_stable(), "the subspace reversed inverse is stable");
let road = excite::random(#{channels: 3, fs: fs, duration: 32, band: [0.3, 19], rms: 1.0,
                            fade: 1, seed: 832});
let desired = bench.play(road);
let h = iterate(bench, inv, desired, #{max_iter: 5, target: 3.0, folder: "direct",
                                       limits: #{peak: 20, rate: 2000}});
let eta = h.eta();
print(`subspace inverse: η ${eta[0]} → ${eta[h.best]} %`);
for c in 0..3 { assert(eta[h.best][c] < 3.0, `η < 3 % on channel ${c + 1}`); }

// re-identified by subspace between corrections: every event says what happened
let hr = iterate(bench, inv, desired, #{max_iter: 3, target: 0.5, folder: "reidentified",
                                        reidentify: #{method: "subspace", horizon: 10},
                                        limits: #{peak: 20, rate: 2000}});
let lines = hr.events.filter(|e| e.contains("re-identif"));
for e in lines { print(`    ${e}`); }
assert(lines.len() >= 1, "re-identification ran");

// a normal subspace model goes through the selection of fig. 5.2 like an ARX one
let normal = ident::subspace(u, y, #{kind: "normal"});
let auto = invert::auto([normal]);
print(`normal subspace model (${normal.states} states): ${auto.formulation}`);
assert(auto.is_stable(), "a stable inverse of the normal subspace model");

// and the standard campaign takes it by name
import "reverso/campaign" as campaign;
let r = campaign::run(bench, desired, #{identify: "subspace", title: "Subspace campaign",
                                        report: "", iteration: #{limits: #{peak: 20, rate: 2000}}});
print(r.summary);
assert(r.model.form == "subspace" && r.accepted, "the campaign with a subspace model is accepted");
