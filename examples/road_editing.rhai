// road_editing.rhai — a road record made ready for the rig: spikes and drop-outs repaired, then
// the stretches that carry little fatigue damage removed
let quiet = excite::random(#{channels: 2, fs: 256, duration: 40, band: [0.5, 30], rms: 0.1, seed: 7});
let rough = excite::random(#{channels: 2, fs: 256, duration: 20, band: [0.5, 30], rms: 1.0, seed: 8});
let road = quiet.append(rough).append(quiet * 0.5);
let clean = edit::dropouts(edit::despike(road).signals).signals;
let e = edit::fatigue_sensitive(clean, #{keep: 0.95, b: [3, 5], window: 0.5});
print(`${e.plan}: damage kept ${e.kept.sig(3)} (b = 3, 5 per channel)`);
assert(e.time_ratio < 0.5);
e.plan.plot(clean, "road_edit.png");
io::write(e.signals, "road_edited.csv");
