// external_simulator.rhai — drive a campaign through an external program (rig::command): here the
// mock controller of examples/mock_controller.rs in its `once` mode, playing the virtual
// suspension rig; in the lab, a co-simulation or the controller's command-line player.
//
//   cargo build --release --examples
//   reverso run examples/external_simulator.rhai \
//       --allow-exec target/release/examples/mock_controller \
//       --set program=target/release/examples/mock_controller

let lab = rig::command(#{program: params.program,
                         args: ["once", "{drive}", "{response}", "suspension3"],
                         inputs: 3, outputs: 3, fs: 64, format: "rpc", timeout: 60});
print(`rig: ${lab}`);

// identify on the external rig, invert, iterate, report — the same as on any rig
let u = excite::random(#{channels: 3, fs: 64, duration: 32, band: [0.3, 25.6], rms: 1.0, fade: 1, seed: 1});
let y = lab.play(u);
let inv = invert::direct(ident::arx(u, y, #{order: 8, kind: "reversed_inverse"}));
let road = excite::random(#{channels: 3, fs: 64, duration: 16, band: [0.3, 19], rms: 1.0, fade: 1, seed: 2});
let desired = lab.play(road);
let h = iterate(lab, inv, desired, #{max_iter: 3, target: 3.0});
print(`η per iteration: ${h.eta()}`);
assert(h.eta()[h.best].reduce(|a, b| if a > b { a } else { b }) < 3.0, "η within 3 % on every channel");
report::write(h, "report", #{inverse: inv, identification: [u, y], title: "External simulator"});
