import "reverso/campaign" as campaign;
import "reverso/policies" as policies;

let bench = rig::suspension3(#{noise: [0.3, 0.3, 0.004], offsets: [4.0, -2.5, 0.08], seed: 7});
let road = excite::random(#{channels: 3, fs: 64, duration: 32, band: [0.3, 19], rms: 1.0,
                            fade: 1, seed: 8});
let desired = bench.play(road);

let r = campaign::run(bench, desired, #{
    title: "Suspension rig, section A",
    duration: 32,
    identify: |u, y, s| ident::arx(u, y, #{order: [9, 9, 14], kind: "reversed_inverse"}),
    inversion: "prefer_reversed",
    iteration: policies::adaptive_gain(1.0, 3, 5, 2.0),
    acceptance: #{eta: 3.0, damage: [0.8, 1.25]},
    folder: "section_a",
});

for line in r.summary { print(line); }
assert(r.accepted, "section A is replicated");
