// Thesis ch. 9: the time- and the frequency-domain method side by side on the same rigs, data
// and iteration loop — sec. 9.2 (impulses on the spring tester) and sec. 9.3 (a 0.06 Hz
// component on the suspension rig). η_time < η_freq is asserted on the affected channels; both
// overlays and both FRFs are drawn.

// Thesis sec. 9.2: the high-speed spring tester (rig::spring_tester, 256 Hz) driven by the time-
// and the frequency-domain method from the same 4 s (1024 points) of identification data. The
// desired responses are impulsive spring displacements, a single cycle and twenty cycles, in
// 8 s records (2048 points: the two FFT frames of 1024 the frequency domain needs, sec. 9.2.2).
// The FRF's 0.25 Hz lines cannot hold a short one-sided pulse: its drives leave offsets and
// steps frame by frame (sec. 9.2.4); the reversed inverse reproduces the shape.

let fs = 256;
let bench = rig::spring_tester();
let u = excite::random(#{fs: fs, duration: 4, band: [0.25, 100], rms: 0.8, fade: 0.1, seed: 921});
let y = bench.play(u);

let td = invert::direct(ident::arx(u, y, #{order: 12, kind: "reversed_inverse"}));
let fd = invert::frf(u, y, #{nfft: 1024});
print(td.formulation);
print(fd.formulation);

let cases = [
    ["single cycle", excite::pulse(#{fs: fs, duration: 8, start: 2, width: 0.04, amplitude: 1.5})],
    ["continuous, 20 cycles", excite::pulse(#{fs: fs, duration: 8, start: 1, width: 0.04,
                                              amplitude: 1.5, count: 20, period: 0.25})],
];
for item in cases {
    let name = item[0];
    let desired = bench.play(item[1]);
    let ht = iterate(bench, td, desired, #{max_iter: 1, target: 0, files: "none"});
    let hf = iterate(bench, fd, desired, #{max_iter: 1, target: 0, files: "none"});
    let et = ht.eta();
    let ef = hf.eta();
    print(`${name}: time domain η ${et[0][0]} % → ${et[1][0]} %, frequency domain η ${ef[0][0]} % → ${ef[1][0]} %`);
    for i in 0..2 {
        assert(et[i][0] < ef[i][0], `${name}, iteration ${i}: the time domain reproduces the shape better`);
    }
    let file = if name == "single cycle" { "spring_single.png" } else { "spring_continuous.png" };
    report::overlay([desired.slice(0.5, 3.5), ht.response(1).slice(0.5, 3.5), hf.response(1).slice(0.5, 3.5)],
                    file, #{title: `Sec. 9.2: ${name}, after one iteration`, t0: 0.5,
                            labels: ["desired", "time domain", "frequency domain"]});
}
fd.frf().plot("spring_frf.png");

// Thesis sec. 9.3: the suspension rig (rig::suspension3, 64 Hz) with data section "B", whose
// 0.06 Hz component (a culvert) lies below the FRF's first line at 0.125 Hz (nfft 512). The time
// domain model is identified on 32 s (sec. 8.3.4), the FRF on 96 s (sec. 9.3.2). The frequency
// domain drives leave offsets and steps on the torsion-bar strains; the time domain is not
// affected by the slow trend (sec. 9.3.4, table 9.1 against table 8.4).

let fs = 64;
let bench = rig::suspension3();
let u = excite::random(#{channels: 3, fs: fs, duration: 96, band: [0.05, 25.6], rms: 1.0, fade: 1,
                         seed: 931});
let y = bench.play(u);
let td = invert::direct(ident::arx(u.slice(0, 32), y.slice(0, 32),
                                   #{order: [9, 9, 14], kind: "reversed_inverse"}));
let fd = invert::frf(u, y, #{nfft: 512, min_coherence: 0.8});
print(fd.formulation);
assert(fd.frf().df == 0.125, "nfft 512 at 64 Hz: 0.125 Hz lines");

// the road, and a 0.06 Hz heave of ±3 mm on both wishbones
let road = excite::random(#{channels: 3, fs: fs, duration: 64, band: [0.3, 19], rms: 1.0, fade: 1,
                            seed: 932});
let heave = excite::sweep(#{fs: fs, duration: 64, f0: 0.06, f1: 0.06, amplitude: 3.0});
let slow = heave.stack(heave.with_names(["ch2"])).stack(zeros(fs, 1, heave.len).with_names(["ch3"]));
let desired = bench.play(road + slow);

let ht = iterate(bench, td, desired, #{max_iter: 1, target: 0, files: "none"});
let hf = iterate(bench, fd, desired, #{max_iter: 1, target: 0, files: "none"});
let et = ht.eta();
let ef = hf.eta();
for i in 0..2 {
    print(`iteration ${i}: time domain η ${et[i]} %, frequency domain η ${ef[i]} %`);
}
for c in 0..2 {
    for i in 0..2 {
        assert(et[i][c] < ef[i][c], `torsion bar ${c + 1}, iteration ${i}: η_time < η_freq`);
    }
}
report::overlay([desired, ht.response(1), hf.response(1)], "suspension_section_b.png",
                #{title: "Sec. 9.3.4: data section B after one iteration",
                  labels: ["desired", "time domain", "frequency domain"]});
fd.frf().plot("suspension_frf.png");
