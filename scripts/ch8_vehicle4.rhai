// Thesis sec. 8.4: the passenger-vehicle rig (case study 3) on rig::vehicle4 — two wheel and two
// boot-load actuators, arm displacements and beam strains, strongly cross-coupled. A direct
// reversed inverse of the thesis' orders (6 per wheel displacement, 9 per strain: 30 states) and
// three iterations (table 8.5: 0.8 / 0.8 / 6.9 / 3.6 % after three).

import "reverso/campaign" as campaign;

let bench = rig::vehicle4(#{noise: [0.002, 0.002, 0.1, 0.1], seed: 841});
let road = excite::random(#{channels: 4, fs: bench.fs, duration: 32, band: [0.3, 19], rms: 1.0,
                            fade: 1, seed: 842});
let desired = bench.play(road);
let r = campaign::run(bench, desired, #{
    title: "Sec. 8.4: passenger vehicle",
    identify: |u, y, s| ident::arx(u, y, #{order: [6, 6, 9, 9], kind: "reversed_inverse"}),
    iteration: #{max_iter: 3, target: 0.0},
    acceptance: #{eta: 3.0, damage: [0.8, 1.25]},
    report: "",
});
for line in r.summary { print(line); }
assert(r.inverse.model().states == 30, "30 states, as in sec. 8.4.2");
let eta = r.history.eta();
print(`table 8.5 after 3 iterations: thesis 0.8 / 0.8 / 6.9 / 3.6 %, reverso ${eta[eta.len() - 1]}`);
assert(r.accepted, "every channel within η 3 % and damage ratio 0.8–1.25");
