// A durability schedule on rig::vehicle4 (thesis ch. 1, sec. 10.2): six road events of different
// severity, one identified model, one drive iterated per event, ten block cycles — per-event η
// and damage ratios, and the whole schedule's damage against the road's. The events iterate side
// by side, and the result is the same bits on one thread as on two. Then the same schedule in
// three shards, as three cluster jobs would run it (each on a rig of its own): together they are
// the whole, once each, and every event's drive is the one the whole schedule gave it.

import "reverso/schedule" as schedule;

// the rig as a job starts it: the same transducers, the same noise
let fresh = || rig::vehicle4(#{noise: [0.002, 0.002, 0.1, 0.1], seed: 841});
let bench = fresh.call();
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
let r = schedule::run(fresh.call(), events, settings);
for line in r.summary { print(line); }
assert(r.events.len() == 6 && r.accepted, "every event within η 3 % and damage 0.8–1.25");
for e in r.events {
    assert(e.eta.len() == 4 && e.damage_ratio.len() == 4, `${e.name}: η and damage per channel`);
    assert(io::sha256(e.drive) == e.sha256, `${e.name}: the manifest's hash is the drive's`);
    let drive = io::read(e.drive);
    assert(drive.names == bench.input_names && drive.len == e.history.drive(e.history.best).len);
}
for q in r.damage_ratio { assert(q >= 0.9 && q <= 1.1, `schedule damage ${q} of the road's`); }

// the events iterate side by side on copies of the rig, each with noise of its own: one thread
// gives the same bits as two (the drive files' samples; their headers hold the time of writing)
fn same_drive(a, b) {
    (io::read(a.drive) - io::read(b.drive)).max_abs().all(|v| v == 0.0) && a.eta == b.eta
}
let one = settings;
one.threads = 1;
one.folder = "schedule_one_thread";
let r1 = schedule::run(fresh.call(), events, one);
for i in 0..r.events.len() {
    assert(same_drive(r1.events[i], r.events[i]),
           `${r.events[i].name}: the same drive and η on one thread as on ${if r.settings.threads == () { "all cores" } else { r.settings.threads }}`);
}
let two = settings;
two.threads = 2;
two.folder = "schedule_two_threads";
let r2 = schedule::run(fresh.call(), events, two);
for i in 0..r.events.len() {
    assert(same_drive(r2.events[i], r1.events[i]), `${r.events[i].name}: two threads as one`);
}

// three shards: each event in exactly one, whatever the order of the list
let ran = [];
for k in 1..=3 {
    let s = settings;
    s.shard = [k, 3];
    s.require_acceptance = false;
    let part = schedule::run(fresh.call(), events, s);
    for e in part.events {
        assert(!ran.contains(e.name), `${e.name} ran in two shards`);
        assert(shard_of(e.name, 3) == k);
        ran.push(e.name);
        let whole = r.events.filter(|w| w.name == e.name)[0];
        assert(same_drive(e, whole),
               `${e.name}: the same drive in shard ${k} as in the whole schedule`);
    }
}
assert(ran.len() == events.len(), `the shards together ran ${ran}`);
let reversed = events;
reversed.reverse();
let s = settings;
s.shard = [2, 3];
s.require_acceptance = false;
let again = schedule::run(fresh.call(), reversed, s).events.map(|e| e.name);
again.sort();
let first = events.filter(|e| shard_of(e.name, 3) == 2).map(|e| e.name);
first.sort();
assert(again == first, "a shard's events do not depend on the order of the list");
