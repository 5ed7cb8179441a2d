// schedule.rhai — a durability schedule: three road events on one rig model, ten block cycles;
// run as n cluster jobs with `shard: [params.k, n]`, then `reverso merge` their run folders
import "reverso/schedule" as schedule;

let bench = rig::suspension3();
let events = [];
for e in [["pave", 0.4, 20, 11], ["pothole", 1.0, 2, 12], ["braking", 0.7, 5, 13]] {
    let road = excite::random(#{channels: 3, fs: bench.fs, duration: 16, band: [0.5, 20],
                                rms: e[1], fade: 1, seed: e[3]});
    events.push(#{name: e[0], desired: bench.play(road), repeats: e[2]});
}
let r = schedule::run(bench, events, #{blocks: 10, acceptance: #{eta: 5.0, damage: [0.8, 1.25]}});
for line in r.summary { print(line); }
