// A measured FRF from another tool drives the iteration: the FRF matrix of the suspension rig
// (rig::suspension3, 64 Hz, 3 actuators, 3 responses) as a modal analysis package exports it —
// UFF 58, one function-type-4 dataset per response and drive, 12 significant digits — read
// back with invert::frf(path) and iterated on the rig. Its drives equal those of the FRF it was
// written from to the text's resolution, so the two iterations reach the same η; the road's
// PSDs go out and come back the same way (io::write / io::read_spectrum).

/// η per channel at three decimals: "4.178 / 4.298 / 9.297".
fn pct(row) {
    let s = "";
    for (v, i) in row {
        if i > 0 { s += " / "; }
        s += `${(v * 1000.0).round() / 1000.0}`;
    }
    s
}

let fs = 64;
let bench = rig::suspension3();
let u = excite::random(#{channels: 3, fs: fs, duration: 96, band: [0.2, 25.6], rms: 1.0, fade: 1,
                         seed: 941});
let y = bench.play(u);

// the lab's frequency-domain tool measures the FRF and exports it
let measured = invert::frf(u, y, #{nfft: 512, rcond: 1e-3});
io::write(measured.frf(), "suspension_frf.uff");

// Reverso reads it: three responses by three drives, 0.125 Hz lines to the Nyquist frequency
let imported = invert::frf("suspension_frf.uff", #{rcond: 1e-3});
let h = imported.frf();
print(h);
print(imported.trace[0]);
assert(h.outputs == measured.frf().outputs && h.inputs == measured.frf().inputs, "names kept");
assert(h.df == 0.125 && h.lines == 257, "0.125 Hz lines from 0 to 32 Hz");
assert(h.estimator == "imported", "an imported FRF carries no spectra");
let refused = "";
try { invert::frf("suspension_frf.uff", #{lambda: "auto"}); } catch (e) { refused = `${e}`; }
assert(refused.contains("does not carry"), "no Wiener λ without the measurement's coherence");

// the same road reproduced with either inverse
let road = excite::random(#{channels: 3, fs: fs, duration: 64, band: [0.3, 19], rms: 1.0, fade: 1,
                            seed: 942});
let desired = bench.play(road);
let hm = iterate(bench, measured, desired, #{max_iter: 2, target: 0, files: "none"});
let hi = iterate(bench, imported, desired, #{max_iter: 2, target: 0, files: "none"});
let em = hm.eta();
let ei = hi.eta();
for i in 0..3 {
    print(`iteration ${i}: measured FRF η ${pct(em[i])} %, imported FRF η ${pct(ei[i])} %`);
    for c in 0..3 {
        assert((em[i][c] - ei[i][c]).abs() < 1e-6 * em[i][c] + 1e-9, `iteration ${i}, channel ${c + 1}: the same η`);
    }
}
assert(ei[2][0] < 0.5 * ei[0][0], "the imported FRF's iteration converges");
h.plot("imported_frf.png");

// the desired responses' PSDs as an analyser exports them, and back
let psd = desired.psd(#{nfft: 512});
io::write(psd, "desired_psd.uff");
let back = io::read_spectrum("desired_psd.uff");
assert(back.names == psd.names && back.lines == psd.lines, "PSD channels and lines kept");
for c in 0..3 {
    let a = back.band_rms(0.5, 20)[c];
    let b = psd.band_rms(0.5, 20)[c];
    assert((a - b).abs() < 1e-9 * b, "band RMS to the 12 written digits");
}
report::plot(back, "desired_psd.png", #{title: "Desired responses' PSDs, read back from UFF 58"});
