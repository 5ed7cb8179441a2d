// File round trips inside the run folder: CSV exact, WAV float exact for f32 values, 16-bit WAV
// within half an LSB of full scale.
import "_util" as util;

let fs = 512;
let u = excite::random(#{channels: 3, fs: fs, duration: 4, band: [1, 100], rms: 0.2, seed: 42})
    .with_names(["x", "y", "z"]).with_units(["g", "g", "g"]);

io::write(u, "u.csv");
let back = io::read("u.csv");
assert(util::max_diff(back, u) == 0.0, "CSV round trip is bit exact");
assert(back.names == u.names && back.units == u.units && back.fs == u.fs, "CSV keeps names, units, fs");

io::write(u, "u16.wav", #{format: "int", bits: 16, full_scale: 1.0});
let w16 = io::read("u16.wav");
let half_lsb = 1.0 / 65536.0;
assert(util::max_diff(w16, u.with_names(w16.names)) <= half_lsb, "16-bit WAV within half an LSB");
assert(w16.fs == 512.0 && w16.channels == 3, "WAV keeps fs and channel count");

io::write(u, "uf.wav");
let wf = io::read("uf.wav");
assert(util::max_diff(wf, u.with_names(wf.names)) < 1e-7, "float WAV within f32 rounding");

// recorded data is never overwritten
let refused = false;
try { io::write(u, "u.csv"); } catch (e) { refused = `${e}`.contains("never overwritten"); }
assert(refused, "a second write to u.csv is refused");
