// Recursive identification follows a rig whose dynamics move (thesis sec. 10.2): the ageing
// specimen of the two-mass system (eq. 7.14) loses a quarter of its stiffness over twelve plays
// of random drives. A batch fit of all the data averages the old and the new specimen; RLS with
// a forgetting factor (a memory of about 10 s) ends at the specimen as it is now — as a batch
// fit of the last play alone — and its parameter trajectory shows the stiffness fall.
// Without forgetting the recursion is the batch fit itself.

let structure = #{mass: [1, 2], damping: [[25, -10], [-10, 60]],
                  stiffness: [[1100, -300], [-300, 400]], fs: 50, scale: 1000,
                  ageing: #{loss: 0.25, life: 9.0e7, b: 3, channel: 0}};
let bench = rig::mck(structure);
let u = ();
let y = ();
let last_u = ();
let last_y = ();
for k in 0..12 {
    let f = excite::random(#{channels: 2, fs: 50, duration: 40, band: [0.3, 10], rms: 12,
                             fade: 1, seed: 300 + k});
    let r = bench.play(f);
    u = if u == () { f } else { u.append(f) };
    y = if y == () { r } else { y.append(r) };
    last_u = f;
    last_y = r;
}
print(`${bench}`);
assert(bench.to_string().contains("stiffness 75.0 % of new"), "the specimen aged to the end of its life");
let o = #{order: 2, kind: "normal"};
let whole = ident::arx(u, y, o);
let now = ident::arx(last_u, last_y, o);
let first = ident::arx(u.slice(0.0, 40.0), y.slice(0.0, 40.0), o);
let tracked = ident::recursive(u, y, #{order: 2, kind: "normal", forgetting: 0.998, every: 25});
let plain = ident::recursive(u, y, #{order: 2, kind: "normal"});
print(tracked.learning);
let a = |m| m.polynomials(0).a;
print(`z1 a: new specimen ${a.call(first).sig(4)}, now ${a.call(now).sig(4)}, all data ${a.call(whole).sig(4)}, tracked ${a.call(tracked).sig(4)}`);
let gap = |p, q| { let g = 0.0; for i in 1..p.len() { g = max(g, (p[i] - q[i]).abs()); } g };
let moved = gap.call(a.call(first), a.call(now));
assert(moved > 0.01, `the specimen's dynamics moved: a changed by ${moved}`);
assert(gap.call(a.call(tracked), a.call(now)) < moved / 10, "the tracked model is the specimen as it is now");
assert(gap.call(a.call(whole), a.call(now)) > moved / 5, "a batch fit of all the data is not");
assert(gap.call(a.call(plain), a.call(whole)) < 1e-9, "without forgetting the recursion is the batch fit");
let t = tracked.trajectory;
report::plot(t.select(["z1: a1", "z1: a2"]), "trajectory.png",
             #{title: "RLS, forgetting 0.998: the a terms of z1 as the specimen loses stiffness"});
