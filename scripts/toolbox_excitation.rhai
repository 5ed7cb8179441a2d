// Excitation and the signal toolbox as a test engineer uses them: a shaped random drive checked
// against its target PSD, a drift removed, a filter's −3 dB point, a resampled tone.
import "reverso/checks" as checks;

let fs = 1024;
// road-like shape: rising to 5 Hz, flat to 40 Hz, falling 12 dB/octave to 200 Hz
let shape = [[1, 0.01], [5, 1.0], [40, 1.0], [80, 0.0625], [200, 0.0016]];
let u = excite::random(#{channels: 2, fs: fs, duration: 256, band: [1, 200], psd: shape,
                         rms: [3.0, 1.5], fade: 2, seed: 20261214});
checks::near_rel(u.rms()[0], 3.0, 1e-9, "front RMS");
checks::near_rel(u.rms()[1], 1.5, 1e-9, "rear RMS");

// the estimated PSD: flat region level and the 12 dB/octave slope
let p = u.psd(#{nfft: 2048});
let flat = p.at(20)[0];
checks::near_rel(p.at(10)[0] / flat, 1.0, 0.26, "flat 5–40 Hz (within ±1 dB)");
let octave = 10.0 * (p.at(80)[0] / p.at(160)[0]).log();
checks::between(octave, 11.0, 13.0, "slope 80→160 Hz in dB per octave");
checks::near_rel(p.band_rms(0, 512)[0], 3.0, 0.01, "Parseval: PSD integral");

// drift removal and the zero-phase filter's cut-off
let drifting = u + excite::sweep(#{channels: 2, fs: fs, duration: 256, f0: 0.01, f1: 0.02, amplitude: 10});
let cleaned = drifting.highpass(0.5, #{order: 4});
checks::near_rel(cleaned.band_rms(1, 200)[0], u.band_rms(1, 200)[0], 0.02, "high-pass keeps the band");
check(cleaned.band_rms(0, 0.1)[0] < 0.05, "high-pass removes the drift");

let tone = excite::sweep(#{fs: fs, duration: 8, f0: 50, f1: 50.000001, amplitude: 1});
let at_cut = tone.lowpass(50).slice(2, 6).rms()[0] / tone.slice(2, 6).rms()[0];
checks::near(20.0 * at_cut.log(), -3.0103, 0.05, "low-pass result at its cut-off (dB)");

// resampling keeps a tone's amplitude and frequency
let r = tone.resample(400);
checks::near(r.fs, 400.0, 0, "new rate");
checks::near_rel(r.slice(2, 6).rms()[0], tone.slice(2, 6).rms()[0], 0.005, "tone amplitude after resampling");
let rp = r.psd(#{nfft: 400, window: "flattop"});
check(rp.at(50)[0] > 1000.0 * rp.at(100)[0], "tone stays at 50 Hz");
