// Reverso demo campaign: identification-style excitation of a virtual two-actuator rig.
//
// The rig is a two-mass structure (two force actuators, two displacement transducers) whose
// continuous model is discretised exactly (zero-order hold) at the campaign's sample rate. The
// campaign drives it with band-limited random noise, records the responses, writes them as CSV and
// WAV, and draws the drives and responses. It grows with the method: identification, inversion
// and iteration come next.

let fs = 256;            // Hz
let duration = 32;       // s

// Two masses (kg), springs to ground and between them (N/m), Rayleigh damping.
let m1 = 1.0; let m2 = 1.0;
let k1 = 20000.0; let k2 = 10000.0;
let alpha = 0.5; let beta = 0.002;     // C = alpha M + beta K
let k11 = k1 + k2; let k12 = -k2; let k22 = k2;
let a = [
    [0.0, 0.0, 1.0, 0.0],
    [0.0, 0.0, 0.0, 1.0],
    [-k11 / m1, -k12 / m1, -(alpha * m1 + beta * k11) / m1, -(beta * k12) / m1],
    [-k12 / m2, -k22 / m2, -(beta * k12) / m2, -(alpha * m2 + beta * k22) / m2],
];
let b = [[0.0, 0.0], [0.0, 0.0], [1.0 / m1, 0.0], [0.0, 1.0 / m2]];
let c = [[1000.0, 0.0, 0.0, 0.0], [0.0, 1000.0, 0.0, 0.0]];   // displacements in mm
let d = [[0.0, 0.0], [0.0, 0.0]];
let model = c2d(a, b, c, d, fs);
let bench = rig::linear(model);
print(`rig: ${bench}`);

// Identification excitation: flat PSD from 0.5 to 40 Hz, 50 N RMS per actuator, 1 s fades.
let drive = excite::random(#{
    channels: 2, fs: fs, duration: duration, band: [0.5, 40], rms: 50, seed: 20261214, fade: 1
}).with_names(["force_front", "force_rear"]).with_units(["N", "N"]);

let response = bench.play(drive).with_names(["disp_front", "disp_rear"]).with_units(["mm", "mm"]);

io::write(drive, "drive.csv");
io::write(response, "response.csv");
io::write(drive.stack(response), "record.wav");

fn pad(text, width) {
    let s = `${text}`;
    while s.len() < width { s += " "; }
    s
}
fn round3(x) { (x * 1000.0).round() / 1000.0 }

print("");
print(pad("channel", 14) + pad("unit", 6) + pad("rms", 10) + "peak");
for sig in [drive, response] {
    let rms = sig.rms();
    let peak = sig.max_abs();
    for i in 0..sig.channels {
        print(pad(sig.names[i], 14) + pad(sig.units[i], 6) + pad(round3(rms[i]), 10) + round3(peak[i]));
    }
}

report::plot(drive, "drives.png", #{title: "Identification drives (band-limited random, 0.5–40 Hz)"});
report::plot(response, "responses.png", #{title: "Measured responses of the virtual rig"});
report::plot(response.slice(10, 12), "response_zoom.png", #{title: "Measured responses, 10–12 s"});

// The virtual rig is deterministic: replaying the same drive reproduces the response exactly.
let again = bench.play(drive).with_names(response.names).with_units(response.units);
assert((again - response).max_abs()[0] == 0.0, "replay reproduces the recorded response");
assert(response.rms()[0] > 0.0 && response.rms()[1] > 0.0, "both transducers respond");
