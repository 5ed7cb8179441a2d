//! reverso/campaign — the standard procedure of a drive-iteration campaign (thesis ch. 6):
//! excite → identify with an order scan → invert (fig. 5.2) → iterate → accept → report.
//!
//!     import "reverso/campaign" as campaign;
//!     let r = campaign::run(rig::suspension3(), desired, #{});
//!     print(r.summary);
//!
//! Every step is a policy the script can replace in the settings map: `excite: |rig, s| ...`
//! (→ drives), `identify`: a policy of reverso/policies by name ("scan", the default; "orders";
//! "subspace"), a named policy with its options (#{policy: "subspace", horizon: 15}) or
//! `|u, y, s| ...` (→ Model), `inversion`: a policy of reverso/policies by
//! name ("prefer_reversed", the default; "fig_5_2"; "frequency_domain", which needs no model, so
//! none is identified for it; "norm_optimal"), a named policy with the options of the invert
//! function it calls (#{policy: "frequency_domain", nfft: 2048, min_coherence: 0.8}), or
//! `|model, u, y| ...` (→ Inverse), `acceptance`: criteria for policies::accept (default #{eta: the iteration's
//! target}; e.g. #{eta: 3, damage: [0.8, 1.25]}) or `|history| ...` (→ #{passed, lines}).
//! The other settings: `duration` (s, 64), `rms` (drive RMS, 1.0), `band` ([lo, hi] Hz; default
//! 0.3 Hz … 0.4 fs), `seed` (1), `fade` (s, 1), `orders` (the scan, [2, 4, 6, 8, 10, 12]), `kind`
//! ("reversed_inverse", the case studies' choice, or "normal"), `iteration` (the options of
//! `iterate`, #{max_iter: 5, target: 3.0}; a map given is merged into it, so #{iteration:
//! #{limits: ..}} keeps the target), `require_acceptance` (true: a campaign that is not accepted
//! fails with the criteria it missed, after its report is written; false: it returns with
//! `accepted: false`), `report` (folder, "report"; "" for none), `b` (damage
//! exponent, 5), `title`, `folder` (sub-folder of the run for the iteration files and the
//! report, "" for the run folder itself; a second campaign of the script that asks for a taken
//! folder gets a numbered one of its own, named after its title).
//!
//! The rig's limits (rig.with_limits) guard every play, the excitation included; under "clip"
//! the identification uses the drive as it was played, and a best drive the limits clipped is
//! "NOT accepted (drive clipped)" unless the acceptance criteria say `clipped: true`; the summary
//! counts each iteration's clipped samples. A cautious start: #{iteration: #{first_scale: 0.25}}
//! plays the linear solution at a quarter of its level and ramps up (see iterate). A campaign
//! that stops early — an identification or inversion that fails, a limit before the first
//! play — still writes its report with what it has (the identification data, the model, the
//! step that failed).

import "reverso/policies" as policies;

/// The default settings.
fn defaults() {
    #{
        duration: 64.0,
        rms: 1.0,
        band: (),
        seed: 1,
        fade: 1.0,
        orders: [2, 4, 6, 8, 10, 12],
        kind: "reversed_inverse",
        iteration: #{max_iter: 5, target: 3.0},
        report: "report",
        b: 5.0,
        title: "Campaign",
        folder: "",
        excite: (),
        identify: "scan",
        inversion: "prefer_reversed",
        acceptance: (),
        require_acceptance: true,
    }
}

/// `given` over `defaults()`; an unknown key is an error naming the valid ones.
fn settings(given) {
    let s = defaults();
    for k in given.keys() {
        if !(k in s) {
            let valid = s.keys();
            valid.sort();
            throw `campaign: unknown setting "${k}"; the settings are ${valid}`;
        }
        // a settings map given for a map setting (iteration) is merged into the default one,
        // so #{iteration: #{limits: ..}} keeps the default target and max_iter
        if type_of(s[k]) == "map" && type_of(given[k]) == "map" {
            let merged = s[k];
            merged.mixin(given[k]);
            s[k] = merged;
        } else {
            s[k] = given[k];
        }
    }
    s
}

/// The default excitation: flat random drives on every actuator at once.
fn default_excite(rig, s) {
    let band = if s.band == () { [0.3, 0.4 * rig.fs] } else { s.band };
    excite::random(#{channels: rig.inputs, fs: rig.fs, duration: s.duration, band: band,
                     rms: s.rms, fade: s.fade, seed: s.seed})
}

/// The identification of `s` on the data: its named policy (policies::identification; "scan",
/// the default, is the order scan of sec. 6.2, then the recommended order fitted on all of it)
/// or its function.
fn identify_with(u, y, s) {
    if type_of(s.identify) == "string" || type_of(s.identify) == "map" {
        policies::identification(s.identify, u, y, s.kind, s.orders)
    } else {
        s.identify.call(u, y, s)
    }
}

/// Checks the `identify` setting before anything is played: a policy name of
/// policies::identification_names(), #{policy: name, ..options}, or a function.
fn check_identify(who, identify) {
    if type_of(identify) == "string" || type_of(identify) == "map" {
        let name = policies::policy_name(identify);
        if !policies::identification_names().contains(name) {
            throw `${who}: no identification policy "${name}"${policies::did_you_mean(name, policies::identification_names())}; the policies are ${policies::identification_names()} (nothing was played)`;
        }
    } else if type_of(identify) != "Fn" {
        throw `${who}: setting identify is a policy name (${policies::identification_names()}), #{policy: name, ..options} or |u, y, s| -> Model, not ${type_of(identify)} (nothing was played)`;
    }
}

/// `title` as a folder name: lower case, runs of other characters as one `_`.
fn folder_name(title) {
    let out = "";
    let gap = false;
    for ch in title.to_lower().chars() {
        if (ch >= 'a' && ch <= 'z') || (ch >= '0' && ch <= '9') {
            if gap && out != "" { out += "_"; }
            out += ch;
            gap = false;
        } else {
            gap = true;
        }
    }
    if out == "" { "campaign" } else { out }
}

/// Runs the standard procedure on `rig` towards the `desired` responses. Returns #{drives,
/// responses, model (the identified one; () under "frequency_domain"), inverse (its
/// `source()` is the model it was made from), history, accepted, verdict, report, summary,
/// folder}.
///
/// Before the first play it checks what can be known: the settings, the desired responses
/// against the rig (rate, channels, names), the iteration options, the limits, and its output
/// folder — its own, never one another campaign or iteration of the script has taken (`folder`
/// if free, else a numbered one named after the title).
fn run(rig, desired, given) {
    let s = settings(given);
    let opts = s.iteration;
    let folder = if "folder" in opts {
        opts.folder
    } else {
        io::claim_folder(s.folder, folder_name(s.title))
    };
    opts.folder = folder;
    preflight(rig, desired, opts);
    check_identify("campaign", s.identify);
    let named = type_of(s.inversion) == "string" || type_of(s.inversion) == "map";
    if named {
        let name = policies::policy_name(s.inversion);
        if !policies::inversion_names().contains(name) {
            throw `campaign: no inversion policy "${name}"${policies::did_you_mean(name, policies::inversion_names())}; the policies are ${policies::inversion_names()} (nothing was played)`;
        }
    }
    let report_dir = if s.report == "" {
        ""
    } else if folder == "" {
        io::claim_folder(s.report, s.report)
    } else {
        `${folder}/${s.report}`
    };
    // a campaign that stops early still writes its report with what it has: armed at each
    // step with what there is so far, written if the run ends with an error before the
    // iteration has played (the error itself keeps its place)
    let stage = |step, u, y, model| {
        if report_dir != "" {
            report::on_error(report_dir, #{title: s.title, step: step, rig: rig,
                                           identification: [u, y], model: model});
        }
    };
    stage.call("the excitation", (), (), ());
    let u = if s.excite == () { default_excite(rig, s) } else { s.excite.call(rig, s) };
    // the drive exactly as it reaches the actuators (named, and clipped under a "clip" policy)
    let u = rig.within_limits(u);
    // the transducers' zero offsets are no part of the dynamics
    let y = rig.play(u).detrend("mean");
    stage.call("the identification", u, y, ());
    // the frequency-domain policy inverts the FRF of the data: no model to identify for it
    let model_free = named && policies::policy_name(s.inversion) == "frequency_domain";
    let given = type_of(s.identify) != "string" || s.identify != "scan";
    let model = if model_free && !given { () } else { identify_with(u, y, s) };
    stage.call("the inversion", u, y, model);
    let inv = if named {
        policies::inversion(s.inversion, model, u, y)
    } else {
        s.inversion.call(model, u, y)
    };
    stage.call("the iteration", u, y, model);
    let h = iterate(rig, inv, desired, opts);
    if report_dir != "" {
        report::on_error("");
    }
    // the model the inverse was made from (norm_optimal's normal one; none for an FRF inverse)
    let used = inv.source();
    let target = if "target" in s.iteration { s.iteration.target } else { 3.0 };
    let verdict = if s.acceptance == () {
        policies::accept(h, #{eta: target})
    } else if type_of(s.acceptance) == "map" {
        policies::accept(h, s.acceptance)
    } else {
        s.acceptance.call(h)
    };
    let report = if report_dir == "" {
        ""
    } else if h.iterations == 0 {
        report::partial(report_dir, `no drive was played: ${h.stopped}`,
                        #{title: s.title, step: "the iteration's first play", rig: rig,
                          identification: [u, y], model: model})
    } else {
        let band = if type_of(s.acceptance) == "map" && "damage" in s.acceptance { s.acceptance.damage } else { () };
        let ro = #{inverse: inv, identification: [u, y], b: s.b, title: s.title,
                   verdict: verdict, rig: rig};
        if used != () { ro.model = used; }
        if "limits" in opts { ro.limits = opts.limits; }
        if band != () { ro.damage_band = band; }
        report::write(h, report_dir, ro)
    };
    let eta = h.eta();
    let shown = if used == () { "none (the frequency-domain inverse uses the FRF of the identification data)" } else { `${used}` };
    let lines = [`${s.title}: ${rig}`, `model: ${shown}`, `inversion: ${inv.formulation}`];
    let levels = h.levels();
    let clipped = h.clipped();
    for i in 0..h.iterations {
        let at = if levels[i] < 1.0 { ` at ${(100.0 * levels[i]).sig(3)} % level` } else { "" };
        let cut = if clipped[i] > 0 { `, ${clipped[i]} drive samples clipped` } else { "" };
        lines.push(`iteration ${i}${at}: η ${eta[i].sig(3)} %${cut}`);
    }
    lines += verdict.lines;
    let why_not = if verdict.lines.some(|l| l.starts_with("drive clipped") && !l.contains("accepted: clipped")) {
        " (drive clipped)"
    } else if verdict.lines.some(|l| l.starts_with("drive below full level")) {
        " (drive below full level)"
    } else {
        ""
    };
    lines.push(if verdict.passed { "accepted" } else { `NOT accepted${why_not}` });
    if !verdict.passed && s.require_acceptance {
        let failed = verdict.lines.filter(|l| l.contains(" > ") || l.contains("outside") || l.contains("stopped") || l.contains("no drive") || (l.starts_with("drive clipped") && !l.contains("accepted: clipped")) || l.starts_with("drive below full level"));
        let why = if failed.is_empty() { verdict.lines } else { failed };
        let listed = why.reduce(|a, l| if a == "" { l } else { a + "; " + l }, "");
        let where_ = if report == "" { "" } else { `; the report is ${report}` };
        let msg = `campaign "${s.title}" is NOT accepted: ${listed}${where_}. Give require_acceptance: false to keep the result and go on`;
        throw msg;
    }
    #{drives: u, responses: y, model: model, inverse: inv, history: h, accepted: verdict.passed,
      verdict: verdict.lines, report: report, summary: lines, folder: folder}
}
