// RPC III drive and response files: the rig controller's format. Round trips through int16
// (within half a quantisation step) and float32 (exact for f32 values), header records kept.
import "_util" as util;

let fs = 512;
let drive = excite::random(#{channels: 4, fs: fs, duration: 10.5, band: [0.5, 80], rms: 2.5, seed: 7})
    .with_names(["FL", "FR", "RL", "RR"]).with_units(["mm", "mm", "mm", "mm"])
    .with_meta(#{"TEST.SPECIMEN": "front axle, build 3"});

io::write(drive, "iteration_0.drv");
let back = io::read("iteration_0.drv");
let steps = io::quantisation(drive);
let worst = (back - drive).max_abs();
for c in 0..4 {
    assert(worst[c] <= steps[c] / 2.0, `channel ${c}: error ${worst[c]} within half a step ${steps[c]}`);
}
assert(back.len == drive.len && back.fs == 512.0, "length (not a whole number of frames) and fs kept");
assert(back.names == drive.names && back.units == drive.units, "DESC and UNITS records");
assert(back.meta["TIME_TYPE"] == "DRIVE", "a .drv file is a drive");
assert(back.meta["TEST.SPECIMEN"] == "front axle, build 3", "user records are kept");
assert(back.meta["PTS_PER_FRAME"] == "1024" && back.meta["PTS_PER_GROUP"] == "2048", "default layout");

io::write(drive, "iteration_0_float.rsp", #{data_type: "float", pts_per_frame: 256, pts_per_group: 1024});
let f = io::read("iteration_0_float.rsp");
assert(util::max_diff(f, drive) < 1e-6, "float32 round trip");
assert(f.meta["DATA_TYPE"] == "FLOATING_POINT" && f.meta["TIME_TYPE"] == "RESPONSE", "float response file");
