//! reverso/policies — the choices a campaign makes, as replaceable functions.
//!
//!     import "reverso/policies" as policies;
//!     let inv = policies::fig_5_2(model, u, y);                 // inversion choice
//!     let opts = policies::reidentify(#{order: 8, kind: "reversed_inverse"}, 2, 5, 1.0);
//!     let verdict = policies::accept(history, #{eta: 3.0, damage: [0.8, 1.25]});
//!
//! Inversion policies take `(model, u, y)` — the identified model and its identification data —
//! and return an Inverse. Iteration policies return the options map of `iterate`. Acceptance
//! judges the best iteration of a history against criteria and returns #{passed, lines}.

/// Thesis fig. 5.2 / 6.4 as published: reversed inverse, forward inverse, direct inverse, LQ
/// servo — the first stable one, with its trace.
fn fig_5_2(model, u, y) {
    invert::auto(model, #{fallback: "lq"})
}

/// Prefer the reversed inverse (the thesis' case studies, sec. 8.6): the directly identified
/// reversed inverse if the model is one, else the converted reversed inverse when it is stable,
/// else invert::auto, whose fallback measures the LQ servo against the optimal drive.
fn prefer_reversed(model, u, y) {
    if model.kind == "reversed_inverse" {
        let inv = invert::direct(model);
        if inv.is_stable() { return inv; }
    } else if model.kind == "normal" {
        let inv = invert::reversed(model);
        if inv.is_stable() { return inv; }
    }
    invert::auto(model)
}

/// The frequency-domain baseline (RPC style) from the same identification data: an FRF with
/// segments of an eighth of the record (at most 4096 samples), inverted per line with SVD
/// truncation, lines below 0.5 multiple coherence left out; the model is not used.
fn frequency_domain(model, u, y) {
    let nfft = 64;
    while nfft * 16 <= u.len && nfft < 4096 { nfft *= 2; }
    invert::frf(u, y, #{nfft: nfft, min_coherence: 0.5})
}

/// Beyond the thesis: the optimal drive over the record (invert::optimal, default options; in
/// iterate norm-optimal ILC). It needs a normal model: an inverse-kind model is re-identified as
/// a normal one of the same orders on the same data.
fn norm_optimal(model, u, y) {
    let normal = if model.kind == "normal" {
        model
    } else {
        ident::arx(u, y, #{order: model.order, kind: "normal"})
    };
    invert::optimal(normal)
}

/// The inversion policy called `name`: "fig_5_2", "prefer_reversed", "frequency_domain" or
/// "norm_optimal".
fn inversion(name, model, u, y) {
    switch name {
        "fig_5_2" => fig_5_2(model, u, y),
        "prefer_reversed" => prefer_reversed(model, u, y),
        "frequency_domain" => frequency_domain(model, u, y),
        "norm_optimal" => norm_optimal(model, u, y),
        _ => throw `policies::inversion: no policy "${name}"; the policies are fig_5_2, prefer_reversed, frequency_domain, norm_optimal`
    }
}

/// Iterate with a fixed correction gain (one value or one per drive).
fn fixed_gain(gain, max_iter, target) {
    #{gain: gain, max_iter: max_iter, target: target}
}

/// Iterate with the divergence guard halving the gain when η grows — the adaptive gain: start at
/// `gain`, allow `retries` halvings.
fn adaptive_gain(gain, retries, max_iter, target) {
    #{gain: gain, retries: retries, max_iter: max_iter, target: target}
}

/// Re-identify the inverse on the latest drive and response before every `every`-th correction
/// (sec. 1.4.6, 6.4.4) with the identification options `ident` (as for ident::arx); a new model
/// is kept only when its inverse is stable and it fits the latest data better.
fn reidentify(ident, every, max_iter, target) {
    #{reidentify: ident, reidentify_every: every, max_iter: max_iter, target: target}
}

/// Judges the best iteration of `h` against `criteria`: `eta` (largest η per channel, %),
/// `rms_error` (%), `damage` ([lo, hi] band of the damage ratio, e.g. [0.8, 1.25]) with `b` (the
/// Basquin exponent, default 5). Returns #{passed, lines}, one line per channel and criterion.
fn accept(h, criteria) {
    let valid = ["eta", "rms_error", "damage", "b"];
    for k in criteria.keys() {
        if !valid.contains(k) {
            throw `policies::accept: unknown criterion "${k}"; the criteria are ${valid}`;
        }
    }
    if h.iterations == 0 {
        return #{passed: false, lines: [`no drive was played: ${h.stopped}`]};
    }
    let best = h.best;
    let lines = [];
    let passed = true;
    if h.stopped != "" {
        passed = false;
        lines.push(`stopped by a limit at ${h.stopped}`);
    }
    let names = h.desired().names;
    if "eta" in criteria {
        let eta = h.eta()[best];
        for c in 0..eta.len() {
            let ok = eta[c] <= criteria.eta;
            passed = passed && ok;
            lines.push(`${names[c]}: η ${eta[c].sig(3)} % ${if ok { "≤" } else { ">" }} ${criteria.eta} %`);
        }
    }
    if "rms_error" in criteria {
        let e = metrics::rms_error(h.desired(), h.response(best));
        for c in 0..e.len() {
            let ok = e[c] <= criteria.rms_error;
            passed = passed && ok;
            lines.push(`${names[c]}: RMS error ${e[c].sig(3)} % ${if ok { "≤" } else { ">" }} ${criteria.rms_error} %`);
        }
    }
    if "damage" in criteria {
        let b = if "b" in criteria { criteria.b } else { 5.0 };
        let lo = criteria.damage[0];
        let hi = criteria.damage[1];
        let r = metrics::damage_ratio(h.desired(), h.response(best), #{b: b});
        for c in 0..r.len() {
            let ok = r[c] >= lo && r[c] <= hi;
            passed = passed && ok;
            lines.push(`${names[c]}: damage ratio ${r[c].sig(3)} ${if ok { "within" } else { "outside" }} ${lo} … ${hi} (b = ${b})`);
        }
    }
    #{passed: passed, lines: lines}
}
