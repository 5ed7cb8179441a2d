//! Script API of the laboratory: state-space models (`ss`, `c2d`), rigs (`rig::`) and pictures
//! (`report::`).

use super::api::Api;
use super::fail;
use super::options::{rows_of_numbers, type_of, Opts};
use super::session::Session;
use super::signals_api::{err, num, strings};
use super::RhaiResultOf;
use crate::ident::subspace::SubspaceModel;
use crate::ident::ArxModel;
use crate::linalg::Mat;
use crate::model::StateSpace;
use crate::report::{time_history_with, Series, TimeLayout};
use crate::rig::LinearRig;
use crate::signal::Signals;
use rhai::{Array, Dynamic, Map};
use std::rc::Rc;
use std::sync::Arc;

/// The forms a model can take. It lives behind the `Arc` of `Model`, once per model, so the
/// sizes of its variants do not matter.
#[allow(clippy::large_enum_variant)]
pub enum ModelForm {
    /// A discrete state-space model.
    StateSpace(StateSpace),
    /// Identified MISO ARX polynomials per output channel.
    Arx(ArxModel),
    /// A state-space model identified by `ident::subspace`, with what its identification saw.
    Subspace(SubspaceModel),
}

/// A model as scripts see it (O(1) clone).
#[derive(Clone)]
pub struct Model(pub Arc<ModelForm>);

impl Model {
    /// A state-space model.
    pub fn ss(m: StateSpace) -> Self {
        Model(Arc::new(ModelForm::StateSpace(m)))
    }
    /// An ARX model.
    pub fn arx(m: ArxModel) -> Self {
        Model(Arc::new(ModelForm::Arx(m)))
    }
    /// A subspace-identified model.
    pub fn subspace(m: SubspaceModel) -> Self {
        Model(Arc::new(ModelForm::Subspace(m)))
    }
    fn inputs(&self) -> usize {
        match &*self.0 {
            ModelForm::StateSpace(m) | ModelForm::Subspace(SubspaceModel { model: m, .. }) => {
                m.inputs()
            }
            ModelForm::Arx(m) => m.n_inputs(),
        }
    }
    /// Number of model outputs.
    pub(super) fn outputs(&self) -> usize {
        match &*self.0 {
            ModelForm::StateSpace(m) | ModelForm::Subspace(SubspaceModel { model: m, .. }) => {
                m.outputs()
            }
            ModelForm::Arx(m) => m.n_outputs(),
        }
    }
    fn fs(&self) -> f64 {
        match &*self.0 {
            ModelForm::StateSpace(m) | ModelForm::Subspace(SubspaceModel { model: m, .. }) => {
                m.fs()
            }
            ModelForm::Arx(m) => m.fs,
        }
    }
    /// Normal, forward inverse or reversed inverse.
    pub(super) fn kind(&self) -> crate::model::Kind {
        match &*self.0 {
            ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }) => {
                s.kind()
            }
            ModelForm::Arx(a) => a.kind,
        }
    }
    pub(super) fn describe(&self) -> String {
        match &*self.0 {
            ModelForm::StateSpace(m) => format!(
                "Model(state space: {} inputs, {} outputs, {} states at {} Hz)",
                m.inputs(),
                m.outputs(),
                m.states(),
                m.fs()
            ),
            ModelForm::Subspace(m) => format!(
                "Model({} subspace ({}): {} → {}, {} states at {} Hz)",
                m.model.kind().name(),
                m.options.weighting.name().to_uppercase(),
                m.model.input_names().join(", "),
                m.model.output_names().join(", "),
                m.model.states(),
                m.model.fs()
            ),
            ModelForm::Arx(m) => format!(
                "Model({} ARX: {} → {}, orders {:?} at {} Hz)",
                m.kind.name(),
                m.inputs.join(", "),
                m.outputs.join(", "),
                m.order,
                m.fs
            ),
        }
    }
}

/// A rig as scripts see it: a shared handle, since a rig is stateful.
#[derive(Clone)]
pub struct RigHandle(pub crate::rig::SharedRig);

/// A matrix given as an array of rows.
pub(super) fn matrix(v: &Dynamic, func: &str, what: &str) -> RhaiResultOf<Mat> {
    let rows = rows_of_numbers(v, func, what)?;
    err(&format!("{func}: {what}"), Mat::from_rows(&rows))
}

/// The `labels` option of a picture of `n` series (`what`: "series", "spectra"), one per series,
/// or `default` numbered from 1.
fn labels_of(
    o: &Opts,
    func: &str,
    n: usize,
    what: &str,
    default: &str,
) -> RhaiResultOf<Vec<String>> {
    let labels = match o.get("labels") {
        Some(v) => match v.read_lock::<Array>() {
            Some(a) => strings(&a, func, "option `labels`")?,
            None => {
                return fail(format!(
                    "{func}: option `labels` must be an array of strings"
                ))
            }
        },
        None => (1..=n).map(|i| format!("{default} {i}")).collect(),
    };
    if labels.len() != n {
        return fail(format!("{func}: {} labels for {n} {what}", labels.len()));
    }
    Ok(labels)
}

fn plot(s: &Session, sigs: &[Signals], path: &str, o: Opts, func: &str) -> RhaiResultOf<String> {
    let title = o.string("title", &[])?.unwrap_or_default();
    let labels = labels_of(&o, func, sigs.len(), "series", "series")?;
    let real = png_path(s, path, func)?;
    let series: Vec<Series> = sigs
        .iter()
        .zip(&labels)
        .map(|(sig, label)| Series {
            label,
            signals: sig,
        })
        .collect();
    let layout = TimeLayout {
        t0: o.f64_in("t0", -1e12, 1e12)?.unwrap_or(0.0),
        error: sigs.len() > 1 && o.bool("error")?.unwrap_or(true),
        bounds: &[],
        shaded: &[],
    };
    err(func, time_history_with(&series, &title, &real, &layout))?;
    Ok(record_png(s, path, &real))
}

/// `report::trend`: the series as rows of numbers, labelled.
fn trend(s: &Session, v: Array, path: &str, o: Opts) -> RhaiResultOf<String> {
    const F: &str = "report::trend";
    let rows = super::options::rows_of_numbers(&Dynamic::from_array(v), F, "series")?;
    let labels = labels_of(&o, F, rows.len(), "series", "series")?;
    let series: Vec<(String, Vec<f64>)> = labels.into_iter().zip(rows).collect();
    let title = o.string("title", &[])?.unwrap_or_default();
    let xlabel = o.string("xlabel", &[])?.unwrap_or_else(|| "play".into());
    let ylabel = o.string("ylabel", &[])?.unwrap_or_else(|| "value".into());
    let bound = o.positive("bound")?.unwrap_or(f64::NAN);
    let bound_label = o.string("bound_label", &[])?.unwrap_or_default();
    let real = png_path(s, path, F)?;
    let t = crate::report::Trend {
        series: &series,
        xlabel: &xlabel,
        ylabel: &ylabel,
        bound,
        bound_label: &bound_label,
    };
    err(F, crate::report::trend(&t, &title, &real))?;
    Ok(record_png(s, path, &real))
}

/// Where a script's PNG goes: inside the run folder (or a granted one), ending in .png.
pub(super) fn png_path(s: &Session, path: &str, func: &str) -> RhaiResultOf<std::path::PathBuf> {
    let real = match s.resolve_write(path) {
        Ok(p) => p,
        Err(m) => return fail(format!("{func}: {m}")),
    };
    if real.extension().and_then(|e| e.to_str()) != Some("png") {
        return fail(format!("{func}: `{path}` must end in .png"));
    }
    Ok(real)
}

/// Records a drawn PNG in the run's manifest; returns its path.
pub(super) fn record_png(s: &Session, path: &str, real: &std::path::Path) -> String {
    let bytes = std::fs::read(real).unwrap_or_default();
    s.record_write(
        path,
        real,
        &crate::io::FileDigest {
            sha256: crate::io::sha256_hex(&bytes),
            bytes: bytes.len() as u64,
        },
    );
    real.display().to_string()
}

pub fn register(api: &mut Api, session: &Rc<Session>) {
    api.engine()
        .register_type_with_name::<Model>("Model")
        .register_fn("to_string", |m: &mut Model| m.describe())
        .register_type_with_name::<RigHandle>("Rig")
        .register_fn("to_string", |r: &mut RigHandle| r.0.borrow().describe());

    api.doc(
        "function",
        "ss(phi, gamma, c, d, fs) -> Model",
        "A discrete state-space model x(k+1) = Φx(k) + Γu(k), y(k) = Cx(k) + Du(k) at fs Hz, \
         matrices given as arrays of rows.",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 10);
assert(m.states == 1 && m.inputs == 1 && m.outputs == 1);"#,
    )
    .global(
        "ss",
        |phi: Dynamic, gamma: Dynamic, c: Dynamic, d: Dynamic, fs: Dynamic| {
            let fs = num(&fs, "ss", "fs")?;
            let m = StateSpace::new(
                matrix(&phi, "ss", "phi")?,
                matrix(&gamma, "ss", "gamma")?,
                matrix(&c, "ss", "c")?,
                matrix(&d, "ss", "d")?,
                fs,
            );
            err("ss", m).map(Model::ss)
        },
    );
    api.doc(
        "function",
        "c2d(a, b, c, d, fs) -> Model",
        "Zero-order-hold discretisation at fs Hz of the continuous model ẋ = Ax + Bu, y = Cx + Du \
         (Φ = e^{AT}, Γ = ∫e^{As}ds·B).",
        r#"// a 1 kg mass on a 1 kN/m spring with 2 Ns/m damping, force in, displacement out
let m = c2d([[0, 1], [-1000, -2]], [[0], [1]], [[1, 0]], [[0]], 200);
assert(m.states == 2 && m.fs == 200.0);"#,
    )
    .global(
        "c2d",
        |a: Dynamic, b: Dynamic, c: Dynamic, d: Dynamic, fs: Dynamic| {
            let fs = num(&fs, "c2d", "fs")?;
            let m = StateSpace::c2d(
                &matrix(&a, "c2d", "a")?,
                &matrix(&b, "c2d", "b")?,
                &matrix(&c, "c2d", "c")?,
                &matrix(&d, "c2d", "d")?,
                fs,
            );
            err("c2d", m).map(Model::ss)
        },
    );
    api.doc(
        "property",
        "model.inputs -> int",
        "Number of model inputs.",
        r#"assert(ss([[0]], [[1, 1]], [[1]], [[0, 0]], 1).inputs == 2);"#,
    )
    .getter("inputs", |m: &mut Model| m.inputs() as i64);
    api.doc(
        "property",
        "model.outputs -> int",
        "Number of model outputs.",
        r#"assert(ss([[0]], [[1]], [[1], [2]], [[0], [0]], 1).outputs == 2);"#,
    )
    .getter("outputs", |m: &mut Model| m.outputs() as i64);
    api.doc(
        "property",
        "model.states -> int",
        "Number of states of a state-space model; for an identified ARX model, of its \
         combination into state space (App. B / C: per channel, its largest lag).",
        r#"assert(ss([[0]], [[1]], [[1]], [[0]], 1).states == 1);"#,
    )
    .getter("states", |m: &mut Model| match &*m.0 {
        ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }) => {
            Ok(s.states() as i64)
        }
        ModelForm::Arx(a) => {
            err("model.states", a.equations().to_state_space()).map(|(s, _)| s.states() as i64)
        }
    });
    api.doc(
        "property",
        "model.fs -> float",
        "Sampling frequency in Hz.",
        r#"assert(ss([[0]], [[1]], [[1]], [[0]], 50).fs == 50.0);"#,
    )
    .getter("fs", |m: &mut Model| m.fs());
    api.doc(
        "method",
        "model.simulate(u: Signals) -> Signals",
        "The model's response to `u` from rest. For an inverse model `u` is the responses and \
         the result the drives that produce them (a reversed inverse runs backwards in time).",
        r#"let m = ss([[0.5]], [[1.0]], [[1.0]], [[0.0]], 10);
let y = m.simulate(signals(10, [[1, 0, 0, 0]]));
assert(y.to_array()[0] == [0.0, 1.0, 0.5, 0.25]);"#,
    )
    .global("simulate", |m: &mut Model, u: Signals| {
        crate::progress::labelled("model.simulate", || match &*m.0 {
            ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }) => {
                err("simulate", s.simulate(&u))
            }
            ModelForm::Arx(a) => err("simulate", a.simulate(&u)),
        })
    });

    let session_l = session.clone();
    api.doc(
        "function",
        "rig::linear(model: Model) -> Rig",
        "A virtual rig that plays drives through an exact discrete linear model, from rest each \
         time: a state-space model, or a normal identified ARX model, which is played as its \
         difference equations (cost ∝ parameters × samples; the same responses as its App. B / C \
         state-space form, about 3× faster at 16 × 16 of order 10).",
        r#"let r = rig::linear(ss([[0.0]], [[1.0]], [[2.0]], [[0.0]], 10));
assert(r.inputs == 1 && r.outputs == 1);"#,
    )
    .module_fn(
        "rig",
        "linear",
        move |m: Model| -> RhaiResultOf<RigHandle> {
            let rig = linear_rig(&m)?;
            Ok(RigHandle(session_l.new_rig(Box::new(rig))))
        },
    );
    api.doc(
        "property",
        "rig.inputs -> int",
        "Number of drive channels.",
        r#"assert(rig::linear(ss([[0]], [[1]], [[1]], [[0]], 1)).inputs == 1);"#,
    )
    .getter("inputs", |r: &mut RigHandle| r.0.borrow().inputs() as i64);
    api.doc(
        "property",
        "rig.outputs -> int",
        "Number of response channels.",
        r#"assert(rig::linear(ss([[0]], [[1]], [[1]], [[0]], 1)).outputs == 1);"#,
    )
    .getter("outputs", |r: &mut RigHandle| r.0.borrow().outputs() as i64);
    api.doc(
        "property",
        "rig.fs -> float",
        "The rig's sampling frequency in Hz.",
        r#"assert(rig::linear(ss([[0]], [[1]], [[1]], [[0]], 64)).fs == 64.0);"#,
    )
    .getter("fs", |r: &mut RigHandle| r.0.borrow().fs());
    let s = session.clone();
    api.doc(
        "method",
        "rig.play(drive: Signals) -> Signals",
        "Plays `drive` on the rig and returns the measured response. The drive is named after \
         the rig's actuators and checked by the rig's limits (rig.with_limits): under \
         \"abort\" a drive beyond a limit is an error and is never played; under \"clip\" what \
         the limits changed is printed.",
        r#"// an integrator with gain 2: x(k+1) = x(k) + u(k), y = 2 x
let r = rig::linear(ss([[1.0]], [[1.0]], [[2.0]], [[0.0]], 10));
let y = r.play(signals(10, [[1, 1, 1]]));
assert(y.to_array()[0] == [0.0, 2.0, 4.0]);"#,
    )
    .global("play", move |r: &mut RigHandle, drive: Signals| {
        super::limits_api::play(r, &drive, &|line| s.output("rig", line))
    });

    api.doc(
        "function",
        "report::plot(sig: Signals, path: string [, #{title}]) -> string",
        "Draws every channel's time history, one panel per channel, into a PNG in the run folder \
         (at least 1400 × 800 px); returns its full path.",
        r#"let s = excite::random(#{channels: 2, fs: 100, duration: 4, seed: 3});
report::plot(s, "drives.png", #{title: "Identification drives"});"#,
    );
    let s = session.clone();
    api.module_fn("report", "plot", move |sig: Signals, p: &str| {
        plot(&s, &[sig], p, Opts::empty("report::plot"), "report::plot")
    });
    let s = session.clone();
    api.module_fn("report", "plot", move |sig: Signals, p: &str, o: Map| {
        let o = Opts::new("report::plot", o, &["title"])?;
        plot(&s, &[sig], p, o, "report::plot")
    });
    api.doc(
        "function",
        "report::plot(spec: Spectrum, path: string [, #{title}]) -> string",
        "Draws a spectrum (sig.psd()) over frequency, one log-scale panel per channel with its \
         density unit (e.g. µε²/Hz), DC left out, into a PNG in the run folder; returns its full \
         path. Overlay several with report::overlay([p1, p2], path, #{labels}).",
        r#"let s = excite::random(#{channels: 2, fs: 100, duration: 20, band: [1, 30], seed: 3});
report::plot(s.psd(#{nfft: 512}), "psd.png", #{title: "Drive PSD"});
report::overlay([s.psd(#{nfft: 512}), (s * 0.5).psd(#{nfft: 512})], "psds.png",
                #{labels: ["full", "half"]});"#,
    );
    let s = session.clone();
    api.module_fn(
        "report",
        "plot",
        move |spec: crate::script::dsp_api::SpectrumHandle, p: &str| {
            plot_spectra(&s, &[spec], p, Opts::empty("report::plot"), "report::plot")
        },
    );
    let s = session.clone();
    api.module_fn(
        "report",
        "plot",
        move |spec: crate::script::dsp_api::SpectrumHandle, p: &str, o: Map| {
            let o = Opts::new("report::plot", o, &["title"])?;
            plot_spectra(&s, &[spec], p, o, "report::plot")
        },
    );
    api.doc(
        "function",
        "report::overlay(series: [Signals], path: string [, #{title, labels, error, t0}]) -> string",
        "Draws several signals with the same channels overlaid (e.g. desired and achieved), one \
         panel per channel, the first as a light band the others lie on, with a legend from \
         `labels` above the panels and, unless `error: false`, the differences first − each \
         in their own panel under every channel; `t0` (s) is the time of the first sample (a \
         slice keeps its place on the record's time axis). Returns the PNG's full path.",
        r#"let a = excite::random(#{channels: 1, fs: 100, duration: 10, seed: 3});
report::overlay([a, a * 0.98], "overlay.png", #{labels: ["desired", "achieved"]});
report::overlay([a.slice(4, 6), (a * 0.98).slice(4, 6)], "zoom.png",
                #{labels: ["desired", "achieved"], t0: 4, title: "4–6 s"});"#,
    );
    let s = session.clone();
    api.module_fn("report", "overlay", move |v: Array, p: &str, o: Map| {
        let o = Opts::new("report::overlay", o, &["title", "labels", "error", "t0"])?;
        match overlaid(&v)? {
            Overlaid::Signals(sigs) => plot(&s, &sigs, p, o, "report::overlay"),
            Overlaid::Spectra(specs) => {
                for k in ["error", "t0"] {
                    if o.get(k).is_some() {
                        return fail(format!(
                            "report::overlay: option `{k}` is for time histories, not spectra"
                        ));
                    }
                }
                plot_spectra(&s, &specs, p, o, "report::overlay")
            }
        }
    });
    let s = session.clone();
    api.module_fn("report", "overlay", move |v: Array, p: &str| {
        let o = Opts::empty("report::overlay");
        match overlaid(&v)? {
            Overlaid::Signals(sigs) => plot(&s, &sigs, p, o, "report::overlay"),
            Overlaid::Spectra(specs) => plot_spectra(&s, &specs, p, o, "report::overlay"),
        }
    });
    api.doc(
        "function",
        "report::trend(series: [[float]], path: string [, #{labels, title, xlabel, ylabel, bound, bound_label}]) -> string",
        "Draws values against a count — η per play of a durability test, with and without \
         adaptation: one line per series over 1, 2, … (points marked up to 60), `bound` dashed \
         (an acceptance limit, its legend `bound_label`), the axes labelled `xlabel` (default \"play\") and `ylabel` \
         (default \"value\"), a legend from `labels`. Returns the PNG's full path.",
        r#"report::trend([[1.0, 1.5, 2.5, 4.0], [1.0, 1.2, 1.1, 1.3]], "drift.png",
              #{labels: ["without adaptation", "with"], ylabel: "largest η [%]", bound: 3,
                bound_label: "acceptance 3 %"});"#,
    );
    let s = session.clone();
    api.module_fn("report", "trend", move |v: Array, p: &str, o: Map| {
        let o = Opts::new(
            "report::trend",
            o,
            &[
                "labels",
                "title",
                "xlabel",
                "ylabel",
                "bound",
                "bound_label",
            ],
        )?;
        trend(&s, v, p, o)
    });
    let s = session.clone();
    api.module_fn("report", "trend", move |v: Array, p: &str| {
        trend(&s, v, p, Opts::empty("report::trend"))
    });
    api.doc(
        "function",
        "report::bars(values: [float], path: string, #{labels, title, ylabel, reference, band}) -> string",
        "A bar chart of one value per label (a schedule's damage ratio per response): \
         `reference` dashed (e.g. 1), `band` [lo, hi] shaded behind the bars, a bar outside it \
         in the warning colour, every value written above its bar. Returns the PNG's full path.",
        r#"report::bars([0.97, 1.02, 1.31], "damage.png", #{labels: ["left", "right", "gearbox"],
              ylabel: "damage ratio", reference: 1.0, band: [0.8, 1.25]});"#,
    );
    let s = session.clone();
    api.module_fn("report", "bars", move |v: Array, p: &str, o: Map| {
        const F: &str = "report::bars";
        let o = Opts::new(F, o, &["labels", "title", "ylabel", "reference", "band"])?;
        let values = numbers_of(&v, F)?;
        let labels = labels_of(&o, F, values.len(), "values", "value")?;
        let band = match o.numbers("band")? {
            None => None,
            Some(b) if b.len() == 2 && b[0] < b[1] => Some((b[0], b[1])),
            Some(b) => return fail(format!("{F}: option `band` must be [lo, hi], not {b:?}")),
        };
        let title = o.string("title", &[])?.unwrap_or_default();
        let ylabel = o.string("ylabel", &[])?.unwrap_or_else(|| "value".into());
        let reference = o.f64_in("reference", -1e300, 1e300)?;
        let real = png_path(&s, p, F)?;
        err(
            F,
            crate::report::bars(&labels, &values, reference, band, &title, &ylabel, &real),
        )?;
        Ok(record_png(&s, p, &real))
    });
    api.doc(
        "function",
        "report::singular_values(model: Model, path: string [, #{title}]) -> string",
        "The canonical correlations of a model from ident::subspace as bars, one per possible \
         state, the states the model took in colour and the rest in grey: a clear step down \
         after the last coloured bar is a well-determined state dimension, a slow decline one \
         the data leave open (then compare a few `states` on validation data). Returns the \
         PNG's full path.",
        r#"let u = excite::random(#{channels: 2, fs: 100, duration: 60, band: [0, 50], fade: 1, seed: 6});
let y = c2d([[0, 1, 0, 0], [-400, -4, 100, 0], [0, 0, 0, 1], [100, 0, -900, -6]],
            [[0, 0], [400, 0], [0, 0], [0, 900]], [[1, 0, 0, 0], [0, 0, 1, 0]], [[0, 0], [0, 0]], 100).simulate(u);
report::singular_values(ident::subspace(u, y + 0.01 * excite::random(#{channels: 2, fs: 100, duration: 60, seed: 7}),
                                        #{kind: "normal"}), "states.png");"#,
    );
    let s = session.clone();
    let sv = move |m: Model, p: &str, o: Map| -> RhaiResultOf<String> {
        const F: &str = "report::singular_values";
        let o = Opts::new(F, o, &["title"])?;
        let ModelForm::Subspace(sm) = &*m.0 else {
            return fail(format!(
                "{F}: the model is not from ident::subspace; only a subspace model has \
                 singular values to show"
            ));
        };
        let title = o.string("title", &[])?.unwrap_or_else(|| {
            format!(
                "Canonical correlations: {} states of at most {} (horizon {} / {})",
                sm.states(),
                sm.max_states,
                sm.options.past,
                sm.options.future
            )
        });
        let shown = (sm.max_states + 1).min(sm.correlations.len()).max(1);
        let values = sm.correlations[..shown].to_vec();
        let labels: Vec<String> = (1..=shown).map(|i| i.to_string()).collect();
        let real = png_path(&s, p, F)?;
        let kept = format!("the model's {} states", sm.states());
        err(
            F,
            crate::report::bars_kept(
                &labels,
                &values,
                (sm.states(), &kept, "not kept"),
                &title,
                "canonical correlation",
                &real,
            ),
        )?;
        Ok(record_png(&s, p, &real))
    };
    let sv2 = sv.clone();
    api.module_fn("report", "singular_values", move |m: Model, p: &str| {
        sv(m, p, Map::new())
    });
    api.module_fn(
        "report",
        "singular_values",
        move |m: Model, p: &str, o: Map| sv2(m, p, o),
    );
}

/// The numbers of a values array (an INT widens), or an error naming the first that is not one.
fn numbers_of(v: &Array, func: &str) -> RhaiResultOf<Vec<f64>> {
    let mut out = Vec::with_capacity(v.len());
    for (i, x) in v.iter().enumerate() {
        match super::options::as_f64(x) {
            Some(f) => out.push(f),
            None => return fail(format!("{func}: value {i} is {}, not a number", type_of(x))),
        }
    }
    Ok(out)
}

/// Spectra drawn one panel per channel over frequency, each labelled curve one spectrum.
fn plot_spectra(
    s: &Session,
    specs: &[crate::script::dsp_api::SpectrumHandle],
    path: &str,
    o: Opts,
    func: &str,
) -> RhaiResultOf<String> {
    let title = o
        .string("title", &[])?
        .unwrap_or_else(|| "Power spectral densities".into());
    let labels = if specs.len() == 1 && o.get("labels").is_none() {
        vec!["PSD".to_string()]
    } else {
        labels_of(&o, func, specs.len(), "spectra", "spectrum")?
    };
    let real = png_path(s, path, func)?;
    let pairs: Vec<(&str, &crate::dsp::Spectrum)> = labels
        .iter()
        .zip(specs)
        .map(|(l, h)| (l.as_str(), &*h.0))
        .collect();
    let panels = err(func, crate::report::spectrum_panels(&pairs))?;
    err(
        func,
        crate::report::curves(&panels, &title, "frequency [Hz]", &real),
    )?;
    Ok(record_png(s, path, &real))
}

/// An overlay's series: all Signals, or all Spectra.
enum Overlaid {
    Signals(Vec<Signals>),
    Spectra(Vec<crate::script::dsp_api::SpectrumHandle>),
}

fn overlaid(v: &Array) -> RhaiResultOf<Overlaid> {
    use crate::script::dsp_api::SpectrumHandle;
    if v.first().is_some_and(|x| x.is::<SpectrumHandle>()) {
        return v
            .iter()
            .enumerate()
            .map(|(i, x)| match x.clone().try_cast::<SpectrumHandle>() {
                Some(s) => Ok(s),
                None => fail(format!(
                    "report::overlay: series[{i}] must be a Spectrum like series[0], not {}",
                    type_of(x)
                )),
            })
            .collect::<RhaiResultOf<Vec<_>>>()
            .map(Overlaid::Spectra);
    }
    signals_of(v).map(Overlaid::Signals)
}

fn signals_of(v: &Array) -> RhaiResultOf<Vec<Signals>> {
    v.iter()
        .enumerate()
        .map(|(i, x)| match x.clone().try_cast::<Signals>() {
            Some(s) => Ok(s),
            None => fail(format!(
                "report::overlay: series[{i}] must be Signals, not {}",
                type_of(x)
            )),
        })
        .collect()
}

/// The virtual rig of `rig::linear`: a state-space model as it is, an identified ARX model as
/// its difference equations (the structured form: parameters × N per play, not states² × N).
pub(crate) fn linear_rig(m: &Model) -> RhaiResultOf<LinearRig> {
    let kind = m.kind();
    if kind.is_inverse() {
        return fail(format!(
            "rig::linear: a {} model maps responses to drives; a rig needs a normal model (ident::arx(u, y, #{{kind: \"normal\"}}))",
            kind.name().replace('_', " ")
        ));
    }
    Ok(match &*m.0 {
        ModelForm::StateSpace(s) | ModelForm::Subspace(SubspaceModel { model: s, .. }) => {
            LinearRig::new(s.clone())
        }
        ModelForm::Arx(a) => err("rig::linear", LinearRig::from_arx(a.equations()))?,
    })
}
