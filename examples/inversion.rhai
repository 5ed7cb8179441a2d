// inversion.rhai — identify a rig, invert the model, compute the drive for a desired response
let fs = 200;
let bench = rig::linear(c2d([[0, 1], [-3.0e4, -6.0]], [[0], [1]], [[1000, 0]], [[0]], fs));

let u = excite::random(#{fs: fs, duration: 60, band: [1, 80], rms: 10, fade: 1, seed: 11});
let model = ident::arx(u, bench.play(u), #{order: 2, kind: "normal"});
let inv = invert::auto(model);          // fig. 5.2: forward inverse if the zeros are stable,
for line in inv.trace { print(line); }  // else the reversed inverse; the trace says why

let desired = excite::random(#{fs: fs, duration: 20, band: [2, 40], rms: 1, fade: 1, seed: 12});
let drive = inv.apply(desired);         // the linear solution, aligned in time with `desired`
let achieved = bench.play(drive);
let err = (achieved - desired).rms()[0] / desired.rms()[0];
print(`linear solution: RMS error ${100 * err} % of the desired RMS`);
check(err < 0.01, "the linear solution reproduces the desired response");
