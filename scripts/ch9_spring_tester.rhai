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
                    file, #{title: `Sec. 9.2: ${name}, after one iteration`,
                            labels: ["desired", "time domain", "frequency domain"]});
}
fd.frf().plot("spring_frf.png");
