// Thesis sec. 8.3: the minibus suspension rig (case study 2), on the virtual servo-hydraulic rig
// rig::suspension3 — two torsion-bar strains and the gearbox load, three actuators at 64 Hz.
// As in the thesis, a direct reversed inverse model is identified (orders 9, 9 and 14, sec.
// 8.3.4) from all three actuators excited at once, the linear solution is played, and the drives
// are corrected until every channel is within 3 % (table 8.3: 2.7 / 4.2 / 7.7 % for the linear
// solution, 0.8 / 4.3 / 3.6 % after one iteration).

let fs = 64;
// strain gauges and load cells with their noise, ADC steps and zero offsets
let bench = rig::suspension3(#{noise: [0.3, 0.3, 0.004], quantisation: [0.05, 0.05, 0.001],
                               offsets: [4.0, -2.5, 0.08], seed: 83});
print(`${bench}`);

// excitation: 1 mm RMS random on every actuator to 0.4 fs, 64 s
let u = excite::random(#{channels: 3, fs: fs, duration: 64, band: [0.3, 25.6], rms: 1.0,
                         fade: 1, seed: 831});
// the transducers' zero offsets are no part of the dynamics: means removed before the fit
let y = bench.play(u).detrend("mean");
let model = ident::arx(u, y, #{order: [9, 9, 14], kind: "reversed_inverse"});
print(`direct reversed inverse model fit η_u: ${model.fit} %`);
let inv = invert::direct(model);
assert(inv.is_stable(), "the directly identified reversed inverse is stable (sec. 8.6)");

// the "road": the rig's response to drives of another spectrum, so that it can be reached,
// recorded by the same transducers (sec. 8.3.3) — their offsets included, which the measured
// response to a zero drive compensates (sec. 6.4.1)
let road = excite::random(#{channels: 3, fs: fs, duration: 32, band: [0.3, 19], rms: 1.0,
                            fade: 1, seed: 832});
let desired = bench.play(road);

let h = iterate(bench, inv, desired, #{max_iter: 5, target: 3.0,
                                       limits: #{peak: 20, rate: 2000}});
let eta = h.eta();
for i in 0..h.iterations { print(`iteration ${i}: η ${eta[i]} %`); }
for e in h.events { print(`    ${e}`); }
let worst0 = eta[0].reduce(|a, b| if a > b { a } else { b });
assert(worst0 > 3.0, "one linear solution is not enough on the nonlinear rig");
for c in 0..3 {
    assert(eta[h.best][c] < 3.0, `η < 3 % on channel ${c + 1} within five iterations`);
}
report::overlay([desired, h.response(0), h.response(h.best)], "suspension3.png",
                #{title: "Sec. 8.3: desired and achieved responses",
                  labels: ["desired", "linear solution", `iteration ${h.best}`]});

// the campaign report: pictures and report.md
let md = report::write(h, "report", #{inverse: inv, model: model, identification: [u, y],
                                      title: "Sec. 8.3: suspension rig"});
print(`report: ${md}`);
