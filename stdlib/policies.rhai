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
    fig_5_2(model, u, y, #{})
}

/// fig_5_2 with the options of invert::auto (`fallback` "lq" unless given, `reference`).
fn fig_5_2(model, u, y, o) {
    let ao = #{fallback: "lq"};
    ao.mixin(o);
    invert::auto(model, ao)
}

/// Prefer the reversed inverse (the thesis' case studies, sec. 8.6): the directly identified
/// reversed inverse if the model is one, else the converted reversed inverse when it is stable,
/// else invert::auto, whose fallback measures the LQ servo against the optimal drive.
fn prefer_reversed(model, u, y) {
    prefer_reversed(model, u, y, #{})
}

/// prefer_reversed with the options of invert::auto for its fallback (`fallback`, `reference`).
fn prefer_reversed(model, u, y, o) {
    if model.kind == "reversed_inverse" {
        let inv = invert::direct(model);
        if inv.is_stable() { return inv; }
    } else if model.kind == "normal" {
        let inv = invert::reversed(model);
        if inv.is_stable() { return inv; }
    }
    invert::auto(model, o)
}

/// The frequency-domain baseline (RPC style) from the same identification data: an FRF with
/// segments of an eighth of the record (at most 4096 samples), inverted per line with SVD
/// truncation, lines below 0.5 multiple coherence left out; the model is not used (the campaign
/// identifies none for it).
fn frequency_domain(model, u, y) {
    frequency_domain(model, u, y, #{})
}

/// frequency_domain with the options of invert::frf over its defaults (e.g. #{nfft: 2048,
/// min_coherence: 0.8, band: [1, 40]}).
fn frequency_domain(model, u, y, o) {
    let nfft = 64;
    while nfft * 16 <= u.len && nfft < 4096 { nfft *= 2; }
    let fo = #{nfft: nfft, min_coherence: 0.5};
    fo.mixin(o);
    invert::frf(u, y, fo)
}

/// Beyond the thesis: the optimal drive over the record (invert::optimal, default options; in
/// iterate norm-optimal ILC). It needs a normal model: an inverse-kind model is re-identified as
/// a normal one on the same data (ARX: of the same orders; subspace: with the same horizon and
/// weighting, its states chosen anew).
fn norm_optimal(model, u, y) {
    norm_optimal(model, u, y, #{})
}

/// norm_optimal with the options of invert::optimal (e.g. #{lambda: 1e-4, mu: 0.1}).
fn norm_optimal(model, u, y, o) {
    let normal = if model.kind == "normal" {
        model
    } else if model.form == "subspace" {
        let s = model.subspace;
        ident::subspace(u, y, #{kind: "normal", horizon: s.horizon, weighting: s.weighting})
    } else {
        ident::arx(u, y, #{order: model.order, kind: "normal"})
    };
    invert::optimal(normal, o)
}

/// The identification policies by name: "scan" (the order scan of sec. 6.2 over `orders`,
/// then ARX of the recommended order), "orders" (ident::arx with `order: "auto"`: per channel
/// by order-recursive least squares up to the largest of `orders`), "subspace" (one
/// state-space model by ident::subspace, its states from the canonical correlations).
fn identification_names() {
    ["scan", "orders", "subspace"]
}

/// The identification policy `spec` — a name of identification_names() or #{policy: name,
/// ..options} with the options of the function it calls (e.g. #{policy: "subspace", horizon:
/// 15}) — on drives `u` and responses `y`, for a model of `kind` with ARX orders up to those
/// in `orders`.
fn identification(spec, u, y, kind, orders) {
    let name = policy_name(spec);
    let o = policy_options(spec);
    switch name {
        "scan" => {
            let so = #{orders: orders, kind: kind};
            so.mixin(o);
            let rows = ident::scan(u, y, so);
            let best = rows.filter(|r| r.recommended);
            let order = if best.is_empty() { so.orders[so.orders.len() - 1] } else { best[0].order };
            ident::arx(u, y, #{order: order, kind: so.kind})
        }
        "orders" => {
            let ao = #{order: "auto", kind: kind, max_order: orders[orders.len() - 1]};
            ao.mixin(o);
            ident::arx(u, y, ao)
        }
        "subspace" => {
            let so = #{kind: kind};
            so.mixin(o);
            ident::subspace(u, y, so)
        }
        _ => throw `policies::identification: no policy "${name}"${did_you_mean(name, identification_names())}; the policies are ${identification_names()}`
    }
}

/// The inversion policies by name.
fn inversion_names() {
    ["fig_5_2", "prefer_reversed", "frequency_domain", "norm_optimal"]
}

/// The inversion policy `spec`: its name ("fig_5_2", "prefer_reversed", "frequency_domain",
/// "norm_optimal"), or #{policy: name, ..options} with the options of the invert function it
/// calls, e.g. #{policy: "frequency_domain", nfft: 2048, min_coherence: 0.8}.
fn inversion(spec, model, u, y) {
    let name = policy_name(spec);
    let o = policy_options(spec);
    switch name {
        "fig_5_2" => fig_5_2(model, u, y, o),
        "prefer_reversed" => prefer_reversed(model, u, y, o),
        "frequency_domain" => frequency_domain(model, u, y, o),
        "norm_optimal" => norm_optimal(model, u, y, o),
        _ => throw `policies::inversion: no policy "${name}"${did_you_mean(name, inversion_names())}; the policies are ${inversion_names()}`
    }
}

/// The name of a policy given as a name or #{policy: name, ..options}.
fn policy_name(spec) {
    if type_of(spec) == "string" {
        spec
    } else if type_of(spec) == "map" && "policy" in spec {
        spec.policy
    } else {
        throw `policies: a named policy is a name or #{policy: name, ..options}, not ${spec}`;
    }
}

/// The options of a policy given as a name (none) or #{policy: name, ..options}.
fn policy_options(spec) {
    if type_of(spec) == "map" {
        let o = spec;
        o.remove("policy");
        o
    } else {
        #{}
    }
}

/// " (did you mean \"x\"?)" for the name in `names` nearest to `name`, or "".
fn did_you_mean(name, names) {
    let near = nearest(name, names);
    if near == () { "" } else { ` (did you mean "${near}"?)` }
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
/// Basquin exponent, default 5), `clipped` (true to accept a best drive the limits clipped;
/// default false: "NOT accepted (drive clipped)"). A best drive below full level (a cautious
/// start the loop did not finish) is never accepted. A response whose power outside the
/// correction band is more than `out_of_band` (default 10) times the desired's there is flagged
/// with a line of its own (history.out_of_band); the flag does not fail the verdict. Returns
/// #{passed, lines}, one line per channel and criterion.
fn accept(h, criteria) {
    let valid = ["eta", "rms_error", "damage", "b", "clipped", "out_of_band"];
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
    let level = h.levels()[best];
    if level < 1.0 {
        passed = false;
        lines.push(`drive below full level: the best drive was played at ${(100.0 * level).sig(3)} % of the test`);
    }
    let clipped = h.clipped()[best];
    if clipped > 0 {
        let allowed = "clipped" in criteria && criteria.clipped;
        passed = passed && allowed;
        lines.push(`drive clipped: the limits changed ${clipped} samples of the best drive${if allowed { " (accepted: clipped true)" } else { "" }}`);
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
    let flag = if "out_of_band" in criteria { criteria.out_of_band } else { 10.0 };
    let outside = h.out_of_band();
    for c in 0..outside.len() {
        if outside[c] > flag {
            lines.push(`${names[c]}: flagged — ${outside[c].sig(3)} × the desired power beyond the correction band (above ${flag} ×: clipping, a rate limit or an excited resonance)`);
        }
    }
    #{passed: passed, lines: lines}
}
