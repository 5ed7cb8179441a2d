// optimal_ilc.rhai — drives for a rig with no stable inverse, within the actuators' limits
let fs = 100;
// thesis sec. 7.5: a two-mass rig whose forward and reversed inverses are both unstable
let a = [[0, 1, 0, 0], [-1100, -25, 300, 10], [0, 0, 0, 1], [150, 5, -200, -30]];
let b = [[0, 0], [1, 0], [0, 0], [0, 1]];
let model = c2d(a, b, [[1000, 0, 0, 0], [0, 0, 1000, 0]], [[0.1, 0.2], [0.3, 0.4]], fs);
// the rig is 10 % stiffer than the model believes
let stiff = [[0, 1, 0, 0], [-1210, -25, 330, 10], [0, 0, 0, 1], [165, 5, -220, -30]];
let bench = rig::linear(c2d(stiff, b, [[1000, 0, 0, 0], [0, 0, 1000, 0]], [[0.1, 0.2], [0.3, 0.4]], fs));

let loads = excite::random(#{channels: 2, fs: fs, duration: 60, band: [0.1, 5], rms: 10, fade: 2, seed: 21});
let desired = model.simulate(loads);

// the drive over the whole record: min ‖W(y_d − G u)‖² + λ‖u‖², |u| ≤ 30 on both actuators
let inv = invert::optimal(model, #{lambda: 1e-6, bounds: [-30, 30]});
let first = inv.optimal_drives(desired);
print(`solved in ${first.iterations} products to a projected gradient of ${first.residual}`);

// norm-optimal ILC on the rig, with a robustness filter Q above the desired band
let h = iterate(bench, inv, desired, #{max_iter: 4, target: 0.5, q_filter: 10, files: "none"});
print(`η per iteration: ${h.eta()}`);
for e in h.events { print(e); }
check(h.result().max_abs()[0] <= 30.0 && h.result().max_abs()[1] <= 30.0, "the drives keep to ±30");
check(h.eta()[h.best][0] < 1.0 && h.eta()[h.best][1] < 1.0, "ILC reaches 1 % on the stiffer rig");
