// first_campaign.rhai — excite a virtual rig and look at what it does
let fs = 256;
let model = c2d([[0, 1], [-4.0e4, -8.0]], [[0], [1]], [[1000, 0]], [[0]], fs);  // 1 kg on a spring, mm out
let bench = rig::linear(model);

let drive = excite::random(#{channels: 1, fs: fs, duration: 16, band: [1, 60], rms: 20, seed: 1});
let response = bench.play(drive).with_names(["disp"]).with_units(["mm"]);

io::write(response, "response.csv");              // into this run's folder
report::plot(response, "response.png", #{title: "Response"});
print(`response RMS ${response.rms()[0]} mm`);
check(response.rms()[0] > 0.0, "the rig responds");
