// Beyond the thesis: the optimal drive over the whole record — min ‖W(y_d − G u)‖² +
// λ‖u‖² + μ‖Δu‖² by matrix-free conjugate gradients — against the thesis' methods:
//   1. sec. 7.5, where both classical inverses are unstable: the LQ servo-controller (App. D)
//      against the optimal drive, each then iterated (the optimal one as norm-optimal ILC);
//   2. the virtual suspension rig: the directly identified reversed inverse (sec. 8.3) against
//      the optimal drive on an identified normal model;
//   3. the same with the ILC robustness filter Q.
// Where no classical inverse is stable, invert::auto measures the LQ servo against the optimal
// drive on the desired responses and says which won and by how much.
// η per iteration is printed for each.

// 1. sec. 7.5
let plant = c2d([[0, 1, 0, 0], [-1100, -25, 300, 10], [0, 0, 0, 1], [150, 5, -200, -30]],
                [[0, 0], [1, 0], [0, 0], [0, 1]], [[1000, 0, 0, 0], [0, 0, 1000, 0]],
                [[0.1, 0.2], [0.3, 0.4]], 100);
assert(!invert::forward(plant).is_stable() && !invert::reversed(plant).is_stable(),
       "sec. 7.5: no stable classical inverse");
let bench = rig::linear(plant);
let f1 = excite::random(#{fs: 100, duration: 60, band: [0.1, 6], rms: 10, fade: 2, seed: 716});
let f2 = excite::random(#{fs: 100, duration: 60, band: [0.05, 2], rms: 10, fade: 2, seed: 717});
let desired = plant.simulate(f1.stack(f2.with_names(["ch2"])));
let results = #{};
for inv in [invert::lq(plant, #{reference: desired}),
            invert::optimal(plant, #{lambda: 1e-8, tol: 1e-8, max_cg: 3000})] {
    let h = iterate(bench, inv, desired, #{max_iter: 3, target: 0, files: "none"});
    print(`sec. 7.5, ${inv.method}: η per iteration ${h.eta()}`);
    results[inv.method] = h.eta();
}
let worst = |e| e.reduce(|a, b| if a > b { a } else { b });
assert(worst.call(results.optimal[0]) < 0.01 * worst.call(results.lq_servo[0]),
       "sec. 7.5: the optimal linear solution is far closer than the LQ servo's");
// invert::auto makes the same comparison itself when no classical inverse is stable
let chosen = invert::auto(plant, #{reference: desired});
for line in chosen.trace { if line.contains("measured") || line.contains("largest η") { print(`  auto: ${line}`); } }
assert(chosen.method == "optimal", "sec. 7.5: invert::auto measures the optimal drive as the better");

// 2. the virtual suspension rig
let s3 = rig::suspension3();
let u = excite::random(#{channels: 3, fs: 64, duration: 64, band: [0.3, 25.6], rms: 1.0, fade: 1,
                         seed: 831});
let y = s3.play(u);
let normal = ident::arx(u, y, #{order: 8, kind: "normal"});
let road = excite::random(#{channels: 3, fs: 64, duration: 32, band: [0.3, 19], rms: 1.0, fade: 1,
                            seed: 832});
let d3 = s3.play(road);
// the normal model is mixed-phase (sec. 8.6): no classical inverse of it is stable
let auto3 = invert::auto(normal, #{reference: d3});
print(`suspension3: the normal model is stable (${normal.is_stable()}); invert::auto chooses ${auto3.method}`);
for line in auto3.trace { if line.contains("measured") || line.contains("largest η") { print(`  auto: ${line}`); } }
let final = #{};
for inv in [invert::direct(ident::arx(u, y, #{order: [9, 9, 14], kind: "reversed_inverse"})),
            invert::optimal(normal, #{lambda: 1e-4, mu: 1e-4})] {
    let h = iterate(s3, inv, d3, #{max_iter: 3, target: 0, files: "none"});
    print(`suspension3, ${inv.method}: η per iteration ${h.eta()}`);
    final[inv.method] = h.eta()[h.best];
}
assert(worst.call(final.optimal) < 3.0 && worst.call(final.direct) < 3.0, "both reach 3 %");

// 3. norm-optimal ILC with a robustness filter Q (zero-phase low-pass at 22 Hz, above the road's
// 19 Hz): what the model gets wrong above it cannot be learned, nor grow
let hq = iterate(s3, invert::optimal(normal, #{lambda: 1e-4, mu: 1e-4}), d3,
                 #{max_iter: 3, target: 0, files: "none", q_filter: 22});
print(`suspension3, optimal with Q at 22 Hz: η per iteration ${hq.eta()}`);
// the price of Q: a plateau (0.7 % on the wheels, 1.0 % on the gearbox here, against 0.4 % without
// Q) — the road content near and above Q's edge, and the rig's harmonics there, are no longer
// learned; the gain is that nothing there can grow
let plateau = worst.call(hq.eta()[hq.best]);
assert(plateau > 0.5 && plateau < 1.5, `with Q the error settles near 1 %, not ${plateau} %`);
assert(plateau > worst.call(final.optimal), "Q costs accuracy: without it the error goes lower");

// 4. the standard campaign with the norm-optimal policy: excitation, order scan, a normal model
// of the scanned orders, optimal drives and ILC
import "reverso/campaign" as campaign;
let c = campaign::run(s3, d3, #{inversion: "norm_optimal", kind: "normal", duration: 64,
                                iteration: #{max_iter: 3, target: 1.0}, report: "", title: "norm-optimal"});
print(`campaign, norm_optimal: ${c.inverse.method}; η per iteration ${c.history.eta()}`);
assert(c.inverse.method == "optimal" && c.accepted, "the standard campaign runs norm-optimal ILC");
