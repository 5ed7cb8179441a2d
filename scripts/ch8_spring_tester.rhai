// Thesis sec. 8.2: the high-speed spring tester (case study 1) on rig::spring_tester at 256 Hz —
// an impulsive single cycle and a continuous run of twenty, 4 s (1024 points) of identification
// data, a direct reversed inverse (table 8.1: 10.0 % linear, 3.1 % after one iteration, 1.8 %
// after four; table 8.2: 9.7 % and 3.4 %).

import "reverso/campaign" as campaign;

// no transducer noise: η of a record that is zero most of the time is dominated by any noise
// floor (Σ|e| over 8 s against Σ|d| over a few 40 ms pulses)
let bench = rig::spring_tester();
let cases = [
    ["single cycle", excite::pulse(#{fs: 256, duration: 8, start: 2, width: 0.04, amplitude: 1.5}), 4, "10.0 → 3.1 → … 1.8 %"],
    ["continuous", excite::pulse(#{fs: 256, duration: 8, start: 1, width: 0.04, amplitude: 1.5,
                                   count: 20, period: 0.25}), 1, "9.7 → 3.4 %"],
];
for item in cases {
    let desired = bench.play(item[1]);
    let r = campaign::run(bench, desired, #{
        title: `Sec. 8.2: spring tester, ${item[0]}`,
        duration: 4, band: [0.25, 100], rms: 0.8, fade: 0.1, seed: 822,
        identify: |u, y, s| ident::arx(u, y, #{order: 12, kind: "reversed_inverse"}),
        iteration: #{max_iter: item[2], target: 0.0},
        acceptance: #{eta: 3.0},
        report: "",
        folder: if item[0] == "single cycle" { "single" } else { "continuous" },
    });
    for line in r.summary { print(line); }
    let eta = r.history.eta();
    print(`${item[0]}: thesis ${item[3]}; reverso ${eta.map(|e| e[0])}`);
    assert(eta[0][0] > 3.0, "the linear solution alone is not enough");
    assert(r.accepted, `${item[0]}: η within 3 %`);
}
