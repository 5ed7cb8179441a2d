// A durability schedule on rig::vehicle4 (thesis ch. 1, sec. 10.2): six road events of different
// severity, one identified model, one drive iterated per event, ten block cycles — per-event η
// and damage ratios, and the whole schedule's damage against the road's. Then the same schedule
// in three shards, as three cluster jobs would run it: together they are the whole, once each.

import "reverso/schedule" as schedule;

let bench = rig::vehicle4(#{noise: [0.002, 0.002, 0.1, 0.1], seed: 841});
let kinds = [["pave", 0.6, 8], ["pothole", 1.2, 2], ["braking", 0.8, 4], ["cornering", 0.7, 6],
             ["washboard", 0.9, 3], ["kerb", 1.1, 1]];
let events = [];
for i in 0..kinds.len() {
    let k = kinds[i];
    let road = excite::random(#{channels: 4, fs: bench.fs, duration: 16, band: [0.3, 19],
                                rms: k[1], fade: 1, seed: 900 + i});
    events.push(#{name: k[0], desired: bench.play(road), repeats: k[2]});
}
let settings = #{
    blocks: 10,
    identify: |u, y, s| ident::arx(u, y, #{order: [6, 6, 9, 9], kind: "reversed_inverse"}),
    iteration: #{max_iter: 3, target: 0.0},
    acceptance: #{eta: 3.0, damage: [0.8, 1.25]},
};
let r = schedule::run(bench, events, settings);
for line in r.summary { print(line); }
assert(r.events.len() == 6 && r.accepted, "every event within η 3 % and damage 0.8–1.25");
for e in r.events {
    assert(e.eta.len() == 4 && e.damage_ratio.len() == 4, `${e.name}: η and damage per channel`);
    assert(io::sha256(e.drive) == e.sha256, `${e.name}: the manifest's hash is the drive's`);
    let drive = io::read(e.drive);
    assert(drive.names == bench.input_names && drive.len == e.history.drive(e.history.best).len);
}
for q in r.damage_ratio { assert(q >= 0.9 && q <= 1.1, `schedule damage ${q} of the road's`); }

// three shards: each event in exactly one, whatever the order of the list
let ran = [];
for k in 1..=3 {
    let s = settings;
    s.shard = [k, 3];
    s.require_acceptance = false;
    let part = schedule::run(bench, events, s);
    for e in part.events {
        assert(!ran.contains(e.name), `${e.name} ran in two shards`);
        assert(shard_of(e.name, 3) == k);
        ran.push(e.name);
    }
}
assert(ran.len() == events.len(), `the shards together ran ${ran}`);
let reversed = events;
reversed.reverse();
let s = settings;
s.shard = [2, 3];
s.require_acceptance = false;
let again = schedule::run(bench, reversed, s).events.map(|e| e.name);
again.sort();
let first = events.filter(|e| shard_of(e.name, 3) == 2).map(|e| e.name);
first.sort();
assert(again == first, "a shard's events do not depend on the order of the list");
