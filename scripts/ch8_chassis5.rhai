// Thesis sec. 8.5: the pick-up chassis rig (case study 4) on rig::chassis5 — five actuators, five
// strain channels. A direct reversed inverse of 34 states in all and three iterations (table 8.6:
// 1.8 / 0.8 / 2.1 / 3.1 / 8.6 % after three).

import "reverso/campaign" as campaign;

let bench = rig::chassis5(#{noise: [0.3, 0.3, 0.2, 0.2, 0.3], seed: 851});
let road = excite::random(#{channels: 5, fs: bench.fs, duration: 32, band: [0.3, 19], rms: 1.0,
                            fade: 1, seed: 852});
let desired = bench.play(road);
let r = campaign::run(bench, desired, #{
    title: "Sec. 8.5: vehicle chassis",
    identify: |u, y, s| ident::arx(u, y, #{order: [6, 6, 7, 7, 8], kind: "reversed_inverse"}),
    iteration: #{max_iter: 3, target: 0.0},
    acceptance: #{eta: 3.0, damage: [0.8, 1.25]},
    report: "",
});
for line in r.summary { print(line); }
assert(r.inverse.model().states == 34, "34 states, as in sec. 8.5.2");
let eta = r.history.eta();
print(`table 8.6 after 3 iterations: thesis 1.8 / 0.8 / 2.1 / 3.1 / 8.6 %, reverso ${eta[eta.len() - 1]}`);
assert(r.accepted, "every channel within η 3 % and damage ratio 0.8–1.25");
