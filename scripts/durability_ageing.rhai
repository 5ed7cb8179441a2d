// The ageing specimen (thesis sec. 10.2, "Adaptive control for fatigue testing"): a schedule of
// three events iterated on a new specimen of the two-mass system (eq. 7.14), then played for its
// eight block cycles while the specimen loses a quarter of its stiffness to the damage it takes.
// Without adaptation the responses drift far past the acceptance bound; with it (a play whose η
// passes 3 % corrects its drive from that very play, re-identifies the rig as it is now and
// corrects the other events by what the new model predicts) every play stays within 5 %.
import "reverso/schedule" as schedule;

let structure = #{mass: [1, 2], damping: [[25, -10], [-10, 60]],
                  stiffness: [[1100, -300], [-300, 400]], fs: 50, scale: 1000};
let new_rig = rig::mck(structure);
let events = [];
let kinds = [["pave", 0.5, 6], ["pothole", 1.0, 2], ["braking", 0.8, 3]];
for i in 0..kinds.len() {
    let k = kinds[i];
    let f = excite::random(#{channels: 2, fs: 50, duration: 40, band: [0.3, 8], rms: 10 * k[1],
                             fade: 1, seed: 40 + i});
    events.push(#{name: k[0], desired: new_rig.play(f), repeats: k[2]});
}
// the specimen loses 25 % of its stiffness over about the test's damage on z1
let blocks = 8;
let road = 0.0;
for e in events { road += e.repeats * blocks * metrics::damage(e.desired, #{b: 3})[0]; }
fn specimen(structure, life) {
    let s = structure;
    s.ageing = #{loss: 0.25, life: life, b: 3, channel: 0};
    rig::mck(s)
}
let settings = #{blocks: blocks, iteration: #{max_iter: 3, target: 1.0}, duration: 120, rms: 10,
                 band: [0.2, 20], kind: "normal", orders: [2], inversion: "fig_5_2",
                 acceptance: #{eta: 5.0}, require_acceptance: false, b: 3};
let plain = specimen(structure, road);
let r1 = schedule::run(plain, events, settings);
let t1 = schedule::play(plain, r1, #{adapt: false, folder: "plain"});
for l in t1.summary { print(`without adaptation: ${l}`); }
print(`${plain}`);
let adaptive = specimen(structure, road);
let r2 = schedule::run(adaptive, events, settings);
let t2 = schedule::play(adaptive, r2, #{adapt: #{eta: 3.0, reidentify: true}, folder: "adaptive"});
for l in t2.summary { print(`with adaptation: ${l}`); }
print(`${adaptive}`);
report::trend([t1.largest_eta, t2.largest_eta], "drift.png",
              #{labels: ["without adaptation", "adaptive (drive updated above 3 %)"],
                ylabel: "largest η of the play [%]", bound: 5.0, bound_label: "acceptance 5 %",
                title: "An ageing specimen over 8 block cycles: η per play against the 5 % bound"});
assert(t1.plays.len() == 88 && t2.plays.len() == 88, "6 + 2 + 3 plays in each of 8 blocks");
assert(plain.to_string().contains("stiffness 75.0 % of new"), "the specimen aged to the end of its life");
let last = t1.largest_eta[t1.largest_eta.len() - 1];
assert(last > 10.0, `without adaptation the responses drift: η ${last} % at the last play`);
assert(t1.updates.is_empty());
for q in t2.largest_eta { assert(q <= 5.0, `with adaptation every play within 5 %: ${q}`); }
assert(!t2.updates.is_empty() && t2.updates.all(|u| io::read(u.drive).names == adaptive.input_names));
// the reports say it too: the drift overloaded the specimen without adaptation
let plain_md = io::read_text(t1.report);
let adaptive_md = io::read_text(t2.report);
assert(plain_md.contains("no adaptation") && !plain_md.contains("## Drive updates"));
assert(adaptive_md.contains("## Drive updates") && adaptive_md.contains("pave_update_02.drv"));
assert(adaptive_md.contains("![the largest η of every play](eta.png)"));
