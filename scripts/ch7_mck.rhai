// Thesis sec. 7.4: the two-channel spring–mass–damper. A normal ARX model is identified on the
// system of eq. 7.14, inverted (its transmission zeros are stable: a forward inverse), and the
// drives are iterated on the "test rig" of eq. 7.16 until its responses match the desired ones
// (table 7.1: 26.4 / 17.0 % for the linear solution, 0.5 / 0.3 % after three iterations).

let fs = 50;
let mck_model = #{mass: [1, 2], damping: [[25, -10], [-10, 60]],
                  stiffness: [[1100, -300], [-300, 400]], fs: fs, scale: 1000};
let mck_rig = #{mass: [1.1, 1.9], damping: [[27, -12], [-12, 52]],
                stiffness: [[1000, -250], [-250, 370]], fs: fs, scale: 1000};

// identification on the model (sec. 7.4.1): random forces, normal ARX of order 2 per channel
let system = rig::mck(mck_model);
let u = excite::random(#{channels: 2, fs: fs, duration: 120, band: [0.2, 20], rms: 10, fade: 2, seed: 741});
let model = ident::arx(u, system.play(u), #{order: 2, kind: "normal"});
let inv = invert::auto(model);
for line in inv.trace { print(line); }
assert(inv.method == "forward_inverse", "sec. 7.4.2: stable transmission zeros, a forward inverse");

// desired responses from the test rig (sec. 7.4.3): forces of 0.1–6 Hz and 0.05–2 Hz
let bench = rig::mck(mck_rig);
let f1 = excite::random(#{fs: fs, duration: 60, band: [0.1, 6], rms: 10, fade: 2, seed: 743});
let f2 = excite::random(#{fs: fs, duration: 60, band: [0.05, 2], rms: 10, fade: 2, seed: 744});
let desired = bench.play(f1.stack(f2.with_names(["ch2"])));

// a drive limit well above what is needed, checked before every play
let h = iterate(bench, inv, desired, #{max_iter: 3, target: 0.0,
                                       limits: #{peak: 200, rate: 5000}});
let eta = h.eta();
for i in 0..h.iterations { print(`iteration ${i}: η ${eta[i]} %`); }
print(`table 7.1: linear solution thesis 26.4 / 17.0 %, reverso ${eta[0]}`);
print(`table 7.1: after three iterations thesis 0.5 / 0.3 %, reverso ${eta[3]}`);
for c in 0..2 {
    for i in 1..h.iterations {
        assert(eta[i][c] < eta[i - 1][c], `η falls at every iteration on channel ${c + 1}`);
    }
    assert(eta[3][c] < 0.5, `η < 0.5 % on channel ${c + 1} after three iterations (table 7.1)`);
}
// only the latest play stays in memory; the others come back from the run's journal, bit-exact,
// and agree with the iteration files (RPC III, 32-bit float) to the float's resolution
for i in 0..h.iterations {
    for w in [[h.drive(i), io::read(`iter_0${i}_drive.drv`)], [h.response(i), io::read(`iter_0${i}_response.rsp`)]] {
        let e = (w[0] - w[1]).max_abs();
        let m = w[0].max_abs();
        for c in 0..e.len() { assert(e[c] <= 1e-7 * m[c], `iteration ${i} reads back as it was played`); }
    }
}
report::overlay([desired, h.response(0), h.response(h.best)], "desired_vs_achieved.png",
                #{title: "Sec. 7.4: desired and achieved responses",
                  labels: ["desired", "linear solution", `iteration ${h.best}`]});

// an over-limit drive is refused before it reaches the rig; the loop ends with its history
// (a second bench of the same rig: limits stay on a rig once given)
let hl = iterate(rig::mck(mck_rig).with_limits(#{drive: #{peak: 5}}), inv, desired, #{files: "none"});
print(`with a 5 N drive limit: ${hl.stopped}`);
assert(hl.stopped.contains("was not played") && hl.iterations == 0,
       "a drive beyond its peak limit is never played");

// with re-identification on the latest drive and response (sec. 1.4.6, 6.4.4)
let hr = iterate(bench, inv, desired, #{max_iter: 3, target: 0.0, files: "none",
                                        reidentify: #{order: 2, kind: "normal"}});
let er = hr.eta();
for i in 0..hr.iterations { print(`with re-identification, iteration ${i}: η ${er[i]} %`); }
for e in hr.events { print(`    ${e}`); }
for c in 0..2 {
    assert(er[hr.iterations - 1][c] < 0.05, `η < 0.05 % on channel ${c + 1} with re-identification`);
}

// --- at 40 Hz, the rate of the thesis' eq. 7.18 (sec. 7.5 samples this system there): the
// same procedure, table 7.1 printed beside ours
let m40 = mck_model + #{fs: 40};
let r40 = mck_rig + #{fs: 40};
let u40 = excite::random(#{channels: 2, fs: 40, duration: 120, band: [0.2, 16], rms: 10, fade: 2, seed: 741});
let inv40 = invert::auto(ident::arx(u40, rig::mck(m40).play(u40), #{order: 2, kind: "normal"}));
let bench40 = rig::mck(r40);
let h1 = excite::random(#{fs: 40, duration: 60, band: [0.1, 6], rms: 10, fade: 2, seed: 743});
let h2 = excite::random(#{fs: 40, duration: 60, band: [0.05, 2], rms: 10, fade: 2, seed: 744});
let desired40 = bench40.play(h1.stack(h2.with_names(["ch2"])));
let h40 = iterate(bench40, inv40, desired40, #{max_iter: 3, target: 0.0, files: "none"});
let e40 = h40.eta();
let thesis71 = [[26.4, 17.0], [7.0, 4.1], [], [0.5, 0.3]];
print("table 7.1 at 40 Hz        thesis ch1 / ch2    reverso ch1 / ch2 (η %)");
let labels = ["linear solution", "iteration 1", "", "iteration 3"];
for i in [0, 1, 3] {
    print(`  ${labels[i]}: ${thesis71[i][0]} / ${thesis71[i][1]}    ${(e40[i][0] * 100.0).round() / 100.0} / ${(e40[i][1] * 100.0).round() / 100.0}`);
}
for c in 0..2 {
    assert(e40[3][c] < thesis71[3][c], `table 7.1 at 40 Hz: η below the thesis' after three iterations on channel ${c + 1}`);
}
