// Reverso demo campaign: the standard procedure (reverso/campaign) on the virtual suspension rig
// of thesis case study 2 (sec. 8.3) — three servo-hydraulic actuators at 64 Hz, two torsion-bar
// strains and the gearbox load measured through noisy, offset transducers.
//
//   excite all actuators at once → identify a direct reversed inverse with an order scan →
//   invert (prefer the reversed inverse, else fig. 5.2) → iterate towards the road responses →
//   accept (η ≤ 3 % and damage ratio 0.8–1.25 on every channel) → report (PNGs and report.md)

import "reverso/campaign" as campaign;

let bench = rig::suspension3(#{noise: [0.3, 0.3, 0.004], quantisation: [0.05, 0.05, 0.001],
                               offsets: [4.0, -2.5, 0.08], seed: 20261214});

// The "road": what the vehicle's transducers recorded in service. Here it is the rig's own
// response to drives of a road-like spectrum, so that it can be reached.
let road_drives = excite::random(#{channels: 3, fs: bench.fs, duration: 32, band: [0.3, 19],
                                   rms: 1.0, fade: 1, seed: 832});
let desired = bench.play(road_drives);

let r = campaign::run(bench, desired, #{
    title: "Demo: suspension rig (thesis sec. 8.3)",
    duration: 64,                       // s of identification data
    orders: [4, 6, 8, 10, 12],          // the order scan
    iteration: #{max_iter: 5, target: 3.0, limits: #{peak: 20, rate: 2000}},
    acceptance: #{eta: 3.0, damage: [0.8, 1.25]},
});
for line in r.summary { print(line); }

// the published figures of table 8.3 beside ours
let eta = r.history.eta();
print("");
print("η (%)              strain_left  strain_right  gearbox_load");
print(`thesis, linear       2.7          4.2           7.7`);
print(`reverso, linear      ${(eta[0][0] * 10).round() / 10}          ${(eta[0][1] * 10).round() / 10}           ${(eta[0][2] * 10).round() / 10}`);
print(`thesis, iteration 1  0.8          4.3           3.6`);
if r.history.iterations > 1 {
    print(`reverso, iteration 1 ${(eta[1][0] * 10).round() / 10}          ${(eta[1][1] * 10).round() / 10}           ${(eta[1][2] * 10).round() / 10}`);
}
print(`report: ${r.report}`);
assert(r.accepted, "the demo campaign meets its acceptance criteria");
