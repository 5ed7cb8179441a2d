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
print(`direct reversed inverse model fit η_u: ${model.fit} % (table 8.3: 5.0 / 5.7 / 6.1 %)`);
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
print(`table 8.3 (section A): thesis 2.7 / 4.2 / 7.7 % → 0.8 / 4.3 / 3.6 %; reverso ${eta[0]} → ${eta[h.best]}`);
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

// data section "B" (sec. 8.3.6): the same model and loop on a road with a 0.06 Hz culvert heave
// (table 8.4: 3.5 / 5.2 / 20.2 % linear, 2.2 / 2.0 / 18.3 % after one iteration); sec. 9.3.4
// compares it with the frequency domain (scripts/ch9_fd_vs_td.rhai)
let heave = excite::sweep(#{fs: fs, duration: 32, f0: 0.06, f1: 0.06, amplitude: 3.0});
let slow = heave.stack(heave.with_names(["ch2"])).stack(zeros(fs, 1, heave.len).with_names(["ch3"]));
let desired_b = bench.play(road + slow);
let hb = iterate(bench, inv, desired_b, #{max_iter: 5, target: 3.0, folder: "section_b",
                                          limits: #{peak: 20, rate: 2000}});
let eb = hb.eta();
print(`section B: thesis 3.5 / 5.2 / 20.2 % → 2.2 / 2.0 / 18.3 %; reverso ${eb[0]} → ${eb[hb.best]}`);
for c in 0..3 {
    assert(eb[hb.best][c] < 3.0, `section B: η < 3 % on channel ${c + 1}`);
}
