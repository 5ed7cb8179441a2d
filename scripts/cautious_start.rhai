// The first plays on a real rig, as RPC and TWR let a test engineer make them: the linear
// solution at 25 % of its level, then 50 %, then full level, each correction learned from the
// play before (iterate's first_scale and ramp) — on the nonlinear servo-hydraulic suspension rig
// of sec. 8.3, through its drive limits. And what the limits say when a full-level linear
// solution would not fit them: the scale that would, and the first_scale to start with.

import "reverso/campaign" as campaign;
import "reverso/policies" as policies;

let bench = rig::suspension3(#{noise: [0.3, 0.3, 0.004], quantisation: [0.05, 0.05, 0.001],
                               offsets: [4.0, -2.5, 0.08], seed: 83});
let road = excite::random(#{channels: 3, fs: 64, duration: 32, band: [0.3, 19], rms: 1.0,
                            fade: 1, seed: 832});
let desired = bench.play(road);

// the campaign, cautious: 25 % → 50 % → full level, then the corrections at full level
let guarded = bench.with_limits(#{drive: #{peak: 20, rate: 2000}});
let r = campaign::run(guarded, desired, #{duration: 64, orders: [4, 6, 9],
                      iteration: #{first_scale: 0.25, max_iter: 4, target: 3.0},
                      require_acceptance: false});
for l in r.summary { print(l); }
let h = r.history;
let levels = h.levels();
print(`levels: ${levels}`);
assert(levels[0] == 0.25 && levels[1] == 0.5 && levels[2] == 1.0,
       "the linear solution at 25 %, the first correction at 50 %, then full level");
// the first play is a quarter of the full linear solution: its largest drive is a quarter of
// what the same inverse asks for the whole desired responses
let full0 = r.inverse.apply(desired);
let first = h.drive(0);
for c in 0..3 {
    let k = first.max_abs()[c] / full0.max_abs()[c];
    assert(abs(k - 0.25) < 0.02, `the first drive is 25 % of the full linear solution on channel ${c + 1} (${k})`);
}
// η at each play is against the desired responses at that play's level, and the loop ends at
// full level within the target
assert(levels[h.best] == 1.0, "the result is the full test");
let eta = h.eta();
for c in 0..3 {
    assert(eta[h.best][c] < 3.0, `η < 3 % at full level on channel ${c + 1}: ${eta[h.best][c]}`);
}
assert(r.accepted, "accepted at full level");

// limits that the full-level linear solution exceeds: refused under "abort", and the error
// offers the scale that fits and the first_scale to start with
let peak = full0.max_abs().reduce(|a, b| if a > b { a } else { b });
let tight = bench.with_limits(#{drive: #{peak: 0.6 * peak}});
let refused = iterate(tight, r.inverse, desired, #{max_iter: 2, folder: "refused"});
print(`refused: ${refused.stopped}`);
assert(refused.iterations == 0 && refused.stopped.contains("first_scale: 0.6}"),
       "the refusal names the scale that fits and the level to start at");
let started = iterate(tight, r.inverse, desired, #{first_scale: 0.6, max_iter: 0,
                                                   folder: "started"});
assert(started.iterations == 1 && started.levels() == [0.6] && started.stopped == "",
       "the cautious start the refusal offered plays within the limits");
assert(started.events.some(|e| e.contains("ended at 60.0 % of full level")),
       "a loop that ends below full level says so");
assert(!policies::accept(started, #{eta: 100}).passed, "and is not accepted");
