//! reverso/schedule — a durability test's schedule (thesis ch. 1 and sec. 10.2): many road events
//! on one rig model, a drive iterated for each, strung into block cycles that stand for the
//! vehicle's life.
//!
//!     import "reverso/schedule" as schedule;
//!     let events = [#{name: "pave", desired: pave, repeats: 20},
//!                   #{name: "pothole", desired: "pothole.rsp", repeats: 4}];
//!     let r = schedule::run(rig::vehicle4(), events, #{blocks: 10});
//!     for line in r.summary { print(line); }
//!
//! An event is #{name, desired, repeats}: a name of letters, digits, `_` and `-` (unique: it
//! names the event's files and picks its shard), the desired responses (Signals, or a file to
//! read), and its repeats per block (default 1). Settings: `blocks` (block cycles the schedule
//! plays, 1), `model` (a Model to invert instead of identifying one), the identification
//! settings of reverso/campaign (`duration`, `rms`, `band`, `seed`, `fade`, `orders`, `kind`,
//! `excite`, `identify`), `inversion` (a policy of reverso/policies by name or with options, as
//! for campaign::run; default "prefer_reversed"), `iteration` (iterate's options, merged into
//! #{max_iter: 5, target: 3.0}), `acceptance` (criteria for policies::accept per event; default
//! #{eta: the target}), `b` (Basquin exponent of the damage figures, 5), `damage_band` (the band
//! the schedule's damage ratio per channel must lie in, [0.8, 1.25]), `shard` ([k, n]: only the
//! events with shard_of(name, n) == k — run n jobs with k = 1 … n and `reverso merge` their
//! folders), `threads` (events iterated at once on a virtual rig; default the machine's cores),
//! `require_acceptance` (true: a schedule not accepted fails after its files are written),
//! `folder` (sub-folder of the run, "schedule"), `title`.
//!
//! Before the first play every event is read and checked against the rig (preflight). The rig is
//! identified once (or `model` is used) and every event iterated on the same inverse
//! (iterate_each): on a virtual rig side by side, each on a copy of the rig whose noise its name
//! picks, so that the results are the same bits whatever `threads`, and an event gives the same
//! drive in a shard as in the whole schedule; on `rig::files` / `rig::command` (and an ageing
//! specimen, which remembers its plays) one after the other. Written under the folder: per event `<name>/` (its iteration files) and
//! `<name>.drv` (its best drive, RPC III, the actuators' names), `schedule.json` (the manifest:
//! the events in order with repeats, durations, drive files and their SHA-256, η and pseudo-damage
//! per channel) and `schedule.md` (the events' table, and the schedule's damage against the
//! road's with repeats and blocks counted).

import "reverso/campaign" as campaign;
import "reverso/policies" as policies;

/// The default settings.
fn defaults() {
    #{
        blocks: 1,
        model: (),
        duration: 64.0,
        rms: 1.0,
        band: (),
        seed: 1,
        fade: 1.0,
        orders: [2, 4, 6, 8, 10, 12],
        kind: "reversed_inverse",
        excite: (),
        identify: "scan",
        inversion: "prefer_reversed",
        iteration: #{max_iter: 5, target: 3.0},
        acceptance: (),
        b: 5.0,
        damage_band: [0.8, 1.25],
        shard: (),
        threads: (),
        require_acceptance: true,
        folder: "schedule",
        title: "Schedule",
    }
}

/// `given` over `defaults()` (a map setting merged into the default map); an unknown key is an
/// error naming the valid ones.
fn settings(given) {
    let s = defaults();
    for k in given.keys() {
        if !(k in s) {
            let valid = s.keys();
            valid.sort();
            throw `schedule: unknown setting "${k}"${policies::did_you_mean(k, valid)}; the settings are ${valid}`;
        }
        if type_of(s[k]) == "map" && type_of(given[k]) == "map" {
            let merged = s[k];
            merged.mixin(given[k]);
            s[k] = merged;
        } else {
            s[k] = given[k];
        }
    }
    if type_of(s.blocks) != "i64" || s.blocks < 1 {
        throw `schedule: blocks must be a whole number of block cycles, at least 1, not ${s.blocks}`;
    }
    if s.shard != () {
        if type_of(s.shard) != "array" || s.shard.len() != 2 || type_of(s.shard[0]) != "i64"
            || type_of(s.shard[1]) != "i64" || s.shard[1] < 1 || s.shard[0] < 1 || s.shard[0] > s.shard[1] {
            throw `schedule: shard must be [k, n] with 1 ≤ k ≤ n (this job's share of n), not ${s.shard}`;
        }
    }
    s
}

/// `a/b`, or `b` when `a` is "".
fn join(a, b) {
    if a == "" { b } else { `${a}/${b}` }
}

/// The events checked and read: #{name, desired (Signals), repeats, source}; an error names the
/// event and what to fix. Nothing has been played.
fn events_of(events) {
    if type_of(events) != "array" || events.is_empty() {
        throw "schedule: the events are a non-empty array of #{name, desired, repeats}";
    }
    let valid = ["name", "desired", "repeats"];
    let out = [];
    let seen = [];
    for i in 0..events.len() {
        let e = events[i];
        if type_of(e) != "map" {
            throw `schedule: event ${i} is ${type_of(e)}, not #{name, desired, repeats}`;
        }
        for k in e.keys() {
            if !valid.contains(k) {
                throw `schedule: event ${i} has the unknown key "${k}"${policies::did_you_mean(k, valid)}; an event's keys are ${valid}`;
            }
        }
        if !("name" in e) || type_of(e.name) != "string" || e.name == "" {
            throw `schedule: event ${i} needs a name (a string of letters, digits, _ and -)`;
        }
        for ch in e.name.chars() {
            let ok = (ch >= 'a' && ch <= 'z') || (ch >= 'A' && ch <= 'Z') || (ch >= '0' && ch <= '9') || ch == '_' || ch == '-';
            if !ok {
                throw `schedule: event name "${e.name}" holds '${ch}'; names are letters, digits, _ and - (they name the event's files)`;
            }
        }
        if seen.contains(e.name) {
            throw `schedule: two events are named "${e.name}"; names must be unique (they name the files and pick the shard)`;
        }
        seen.push(e.name);
        if !("desired" in e) {
            throw `schedule: event "${e.name}" has no desired responses (Signals, or a file to read)`;
        }
        let repeats = if "repeats" in e { e.repeats } else { 1 };
        if type_of(repeats) != "i64" || repeats < 1 {
            throw `schedule: event "${e.name}" repeats ${repeats} times; give a whole number, at least 1`;
        }
        out.push(#{name: e.name, desired: e.desired, repeats: repeats,
                   source: if type_of(e.desired) == "string" { e.desired } else { "" }});
    }
    out
}

/// Runs the schedule (module header). Returns #{events (per event #{name, repeats, accepted,
/// eta, damage_ratio, drive, history}), damage_ratio (per channel: the schedule's pseudo-damage
/// over the road's), accepted, folder, manifest, report, summary, inverse, settings} — what
/// schedule::play plays.
fn run(rig, events, given) {
    let s = settings(given);
    let all = events_of(events);
    let mine = if s.shard == () { all } else { all.filter(|e| shard_of(e.name, s.shard[1]) == s.shard[0]) };
    let opts = s.iteration;
    let folder = io::claim_folder(s.folder, "schedule");
    // every event read and checked against the rig before anything is played
    for i in 0..mine.len() {
        if type_of(mine[i].desired) == "string" {
            mine[i].desired = io::read(mine[i].desired);
        }
        let po = opts;
        po.folder = join(folder, mine[i].name);
        preflight(rig, mine[i].desired, po);
    }
    if s.model == () {
        campaign::check_identify("schedule", s.identify);
    }
    let named = type_of(s.inversion) == "string" || type_of(s.inversion) == "map";
    if named {
        let name = policies::policy_name(s.inversion);
        if !policies::inversion_names().contains(name) {
            throw `schedule: no inversion policy "${name}"${policies::did_you_mean(name, policies::inversion_names())}; the policies are ${policies::inversion_names()} (nothing was played)`;
        }
    }
    let lines = [`${s.title}: ${rig}`];
    let results = [];
    let inv = ();
    if !mine.is_empty() {
        // one model and one inverse for every event
        let u = ();
        let y = ();
        let model = s.model;
        let model_free = named && policies::policy_name(s.inversion) == "frequency_domain";
        if model == () || model_free {
            let cs = #{duration: s.duration, rms: s.rms, band: s.band, seed: s.seed, fade: s.fade,
                       orders: s.orders, kind: s.kind, identify: s.identify};
            u = rig.within_limits(if s.excite == () { campaign::default_excite(rig, cs) } else { s.excite.call(rig, cs) });
            y = rig.play(u).detrend("mean");
            if !model_free && model == () {
                model = campaign::identify_with(u, y, cs);
            }
        }
        inv = if named { policies::inversion(s.inversion, model, u, y) } else { s.inversion.call(model, u, y) };
        let used = inv.source();
        let shown = if used == () { "none (frequency-domain inverse)" } else { used.to_string() };
        lines.push(`model: ${shown}`);
        lines.push(`inversion: ${inv.formulation}`);
        let target = if "target" in s.iteration { s.iteration.target } else { 3.0 };
        let criteria = if s.acceptance == () { #{eta: target} } else { s.acceptance };
        // every event iterated on the one inverse: side by side on a virtual rig (each on a
        // copy of its own, its noise picked by its name), one after the other on a real one
        let jobs = [];
        for e in mine {
            jobs.push(#{name: e.name, desired: e.desired, folder: join(folder, e.name)});
        }
        let eo = opts;
        if s.threads != () { eo.threads = s.threads; }
        let histories = iterate_each(rig, inv, jobs, eo);
        for i in 0..mine.len() {
            let e = mine[i];
            let h = histories[i];
            let verdict = policies::accept(h, criteria);
            let best = h.best;
            let played = h.iterations > 0;
            let drive_file = "";
            let sha = "";
            let eta = [];
            let dd = metrics::damage(e.desired, #{b: s.b});
            let da = [];
            if played {
                let drive = h.drive(best).with_names(rig.input_names).with_units(rig.input_units);
                drive_file = join(folder, `${e.name}.drv`);
                io::write(drive, drive_file);
                sha = io::sha256(drive_file);
                eta = h.eta()[best];
                da = metrics::damage(h.response(best), #{b: s.b});
            }
            let ratio = [];
            for c in 0..dd.len() {
                ratio.push(if !played { 0.0 } else if dd[c] > 0.0 { da[c] / dd[c] } else { 1.0 });
            }
            results.push(#{name: e.name, repeats: e.repeats, accepted: verdict.passed,
                           verdict: verdict.lines, eta: eta, damage_ratio: ratio,
                           damage_desired: dd, damage_achieved: da, drive: drive_file,
                           sha256: sha, file: if played { e.name + ".drv" } else { "" },
                           duration: e.desired.len / e.desired.fs,
                           source: e.source, history: h});
            let worst = if eta.is_empty() { "no play" } else { `η ≤ ${eta.reduce(|a, v| if v > a { v } else { a }, 0.0).sig(3)} %` };
            lines.push(`${e.name} ×${e.repeats}: ${worst}, damage ratio ${ratio.sig(3)}${if verdict.passed { "" } else { " — NOT accepted" }}`);
        }
    }
    let whole = totals(results, s, rig.output_names);
    for l in whole.lines { lines.push(l); }
    let accepted = whole.passed && results.all(|r| r.accepted);
    lines.push(if accepted { "schedule accepted" } else { "schedule NOT accepted" });
    let manifest = write_manifest(`${rig}`, rig.output_names, rig.input_names, all, results, whole, s, folder);
    let report = write_report(`${rig}`, rig.output_names, results, whole, s, folder, accepted);
    if !accepted && s.require_acceptance {
        let failed = results.filter(|r| !r.accepted).map(|r| r.name);
        let why = if failed.is_empty() { "the schedule's damage is outside its band" } else { `events ${failed} missed their acceptance` };
        throw `schedule "${s.title}" is NOT accepted: ${why}; see ${report}. Give require_acceptance: false to keep the result and go on`;
    }
    #{events: results, damage_ratio: whole.ratio, accepted: accepted, folder: folder,
      manifest: manifest, report: report, summary: lines, inverse: inv, settings: s}
}

/// Per channel: the road's pseudo-damage (every event's desired responses, repeats and blocks
/// counted), the schedule's (the responses of the drives), their ratio, and whether it lies in
/// the damage band.
fn totals(results, s, names) {
    let road = [];
    let played = [];
    for r in results {
        for c in 0..r.damage_desired.len() {
            if road.len() <= c { road.push(0.0); played.push(0.0); }
            road[c] += r.repeats * s.blocks * r.damage_desired[c];
            if !r.damage_achieved.is_empty() {
                played[c] += r.repeats * s.blocks * r.damage_achieved[c];
            }
        }
    }
    let ratio = [];
    let lines = [];
    let passed = true;
    let lo = s.damage_band[0];
    let hi = s.damage_band[1];
    for c in 0..road.len() {
        let q = if road[c] > 0.0 { played[c] / road[c] } else { 1.0 };
        ratio.push(q);
        let ok = q >= lo && q <= hi;
        passed = passed && ok;
        lines.push(`schedule damage, ${names[c]}: ${q.sig(3)} of the road's ${if ok { "within" } else { "outside" }} ${lo} … ${hi} (b = ${s.b})`);
    }
    #{road: road, played: played, ratio: ratio, passed: passed, lines: lines}
}

/// The folder of a file's path ("" for a bare name).
fn dir_of(path) {
    let at = -1;
    let i = 0;
    for ch in path.chars() {
        if ch == '/' { at = i; }
        i += 1;
    }
    if at < 0 { "" } else { path.sub_string(0, at) }
}

/// Merges the manifests (`schedule.json` files) of the shards of one schedule — the jobs of
/// `shard: [k, n]` for k = 1 … n — into one: every shard once, every event run in exactly one
/// shard and its drive file unchanged since (its SHA-256 checked), then the schedule's damage
/// against the road's over all of them. Writes `schedule.json` and `schedule.md` under
/// `folder` (default "schedule") of this run; returns #{events, damage_ratio, accepted, folder,
/// manifest, report, summary}. Settings: `folder`, `title`, `require_acceptance` (true).
fn merge(files, given) {
    let o = #{folder: "schedule", title: (), require_acceptance: true};
    for k in given.keys() {
        if !(k in o) {
            throw `schedule::merge: unknown setting "${k}"; the settings are ${o.keys()}`;
        }
        o[k] = given[k];
    }
    if type_of(files) != "array" || files.is_empty() {
        throw "schedule::merge: give the shards' schedule.json files (reverso merge finds them in run folders)";
    }
    // an earlier merge's manifest (in the same folders) is no shard
    let parts = files.map(|f| #{file: f, m: io::read_json(f)}).filter(|p| !("merged" in p.m));
    if parts.is_empty() {
        throw "schedule::merge: the manifests given are merges already; give the shards' own";
    }
    let first = parts[0].m;
    let names = first.events.map(|e| e.name);
    let n = first.shard[1];
    let seen = [];
    for p in parts {
        for key in ["title", "rig", "responses", "drives", "blocks", "b", "damage_band"] {
            if p.m[key] != first[key] {
                throw `schedule::merge: ${p.file} is of another schedule: its ${key} is ${p.m[key]}, not ${first[key]} as in ${parts[0].file}`;
            }
        }
        if p.m.shard[1] != n || p.m.events.map(|e| e.name) != names {
            throw `schedule::merge: ${p.file} splits another list of events (${p.m.events.len()} events in ${p.m.shard[1]} shards; ${parts[0].file}: ${names.len()} in ${n})`;
        }
        if seen.contains(p.m.shard[0]) {
            throw `schedule::merge: shard ${p.m.shard[0]} of ${n} is given twice (${p.file}); give each shard's manifest once`;
        }
        seen.push(p.m.shard[0]);
    }
    let missing = [];
    for k in 1..=n { if !seen.contains(k) { missing.push(k); } }
    if !missing.is_empty() {
        throw `schedule::merge: shards ${missing} of ${n} are missing; merge the manifests of every job`;
    }
    let results = [];
    for i in 0..names.len() {
        let ran = parts.filter(|p| p.m.events[i].ran);
        if ran.len() != 1 {
            throw `schedule::merge: event "${names[i]}" ran in ${ran.len()} shards, not one`;
        }
        let e = ran[0].m.events[i];
        let drive = if e.file == "" { "" } else { join(dir_of(ran[0].file), e.file) };
        if drive != "" && io::sha256(drive) != e.sha256 {
            throw `schedule::merge: the drive of "${e.name}", ${drive}, changed after its shard wrote it (SHA-256 differs from the manifest's); rerun that shard`;
        }
        results.push(#{name: e.name, repeats: e.repeats, accepted: e.accepted, eta: e.eta,
                       damage_ratio: e.damage_ratio, damage_desired: e.damage_desired,
                       damage_achieved: e.damage_achieved, drive: drive, sha256: e.sha256, file: "",
                       duration: e.duration, source: e.source});
    }
    let s = #{title: if o.title == () { first.title } else { o.title }, blocks: first.blocks,
              b: first.b, damage_band: first.damage_band, shard: (), merged: files.len()};
    let whole = totals(results, s, first.responses);
    let accepted = whole.passed && results.all(|r| r.accepted);
    let folder = io::claim_folder(o.folder, "schedule");
    let events = names.map(|name| #{name: name, repeats: results.filter(|r| r.name == name)[0].repeats});
    let manifest = write_manifest(first.rig, first.responses, first.drives, events, results, whole, s, folder);
    let report = write_report(first.rig, first.responses, results, whole, s, folder, accepted);
    let lines = [`${s.title}: ${n} shard${if n == 1 { "" } else { "s" }} merged, ${results.len()} events`];
    for r in results {
        lines.push(`${r.name} ×${r.repeats}: damage ratio ${r.damage_ratio.sig(3)}${if r.accepted { "" } else { " — NOT accepted" }}`);
    }
    for l in whole.lines { lines.push(l); }
    lines.push(if accepted { "schedule accepted" } else { "schedule NOT accepted" });
    if !accepted && o.require_acceptance {
        throw `schedule "${s.title}" is NOT accepted; see ${report}`;
    }
    #{events: results, damage_ratio: whole.ratio, accepted: accepted, folder: folder,
      manifest: manifest, report: report, summary: lines}
}

/// schedule.json: the events in schedule order (those of other shards listed with their shard),
/// what each played, and the totals.
fn write_manifest(rig, responses, drives, all, results, whole, s, folder) {
    let list = [];
    let done = #{};
    for r in results { done[r.name] = r; }
    let n = if s.shard == () { 1 } else { s.shard[1] };
    for e in all {
        let m = #{name: e.name, repeats: e.repeats, shard: shard_of(e.name, n)};
        if e.name in done {
            let r = done[e.name];
            m.ran = true;
            m.duration = r.duration;
            m.source = r.source;
            m.drive = r.drive;
            m.file = r.file;
            m.sha256 = r.sha256;
            m.accepted = r.accepted;
            m.eta = r.eta;
            m.damage_ratio = r.damage_ratio;
            m.damage_desired = r.damage_desired;
            m.damage_achieved = r.damage_achieved;
        } else {
            m.ran = false;
        }
        list.push(m);
    }
    let manifest = #{title: s.title, rig: rig, responses: responses,
                     drives: drives, blocks: s.blocks, b: s.b,
                     damage_band: s.damage_band, shard: if s.shard == () { [1, 1] } else { s.shard },
                     events: list, damage_road: whole.road, damage_schedule: whole.played,
                     damage_ratio: whole.ratio};
    if "merged" in s { manifest.merged = s.merged; }
    io::write_json(manifest, join(folder, "schedule.json"))
}

/// schedule.md: the events' table and the schedule's damage against the road's.
fn write_report(rig, names, results, whole, s, folder, accepted) {
    let nl = "\n";
    let md = `# ${s.title}${nl}${nl}${rig}; ${s.blocks} block cycle${if s.blocks == 1 { "" } else { "s" }}`;
    if s.shard != () { md += `; shard ${s.shard[0]} of ${s.shard[1]}`; }
    md += `; pseudo-damage with b = ${s.b}.${nl}${nl}`;
    md += "| event | repeats | duration [s] | largest η [%] | damage ratio per channel | accepted |\n";
    md += "|---|---:|---:|---:|---|---|\n";
    for r in results {
        let worst = if r.eta.is_empty() { "—" } else { r.eta.reduce(|a, v| if v > a { v } else { a }, 0.0).sig(3) };
        md += `| ${r.name} | ${r.repeats} | ${r.duration.sig(3)} | ${worst} | ${r.damage_ratio.sig(3)} | ${if r.accepted { "yes" } else { "**no**" }} |${nl}`;
    }
    md += "\n## The schedule against the road\n\n";
    md += "| response | road damage | schedule damage | ratio | band |\n|---|---:|---:|---:|---|\n";
    for c in 0..whole.ratio.len() {
        let ok = whole.ratio[c] >= s.damage_band[0] && whole.ratio[c] <= s.damage_band[1];
        md += `| ${names[c]} | ${whole.road[c].sig(3)} | ${whole.played[c].sig(3)} | ${whole.ratio[c].sig(3)} | ${if ok { "within" } else { "**outside**" }} ${s.damage_band[0]} … ${s.damage_band[1]} |${nl}`;
    }
    let picture = report::bars(whole.ratio, join(folder, "damage.png"),
                               #{labels: names, ylabel: `schedule damage / road damage (b = ${s.b})`,
                                 reference: 1.0, band: s.damage_band,
                                 title: `${s.title}: the schedule's damage against the road's`});
    md += `${nl}![the schedule's damage against the road's](damage.png)${nl}`;
    // every event's damage ratio per response, in the same band
    let labels = [];
    let values = [];
    for r in results {
        for c in 0..r.damage_ratio.len() {
            labels.push(`${r.name}: ${names[c]}`);
            values.push(r.damage_ratio[c]);
        }
    }
    if !values.is_empty() {
        report::bars(values, join(folder, "damage_events.png"),
                     #{labels: labels, ylabel: `damage ratio of the event (b = ${s.b})`,
                       reference: 1.0, band: s.damage_band,
                       title: `${s.title}: every event's damage ratio per response`});
        md += `${nl}![every event's damage ratio per response](damage_events.png)${nl}`;
    }
    md += `${nl}${if accepted { "The schedule is accepted." } else { "The schedule is **not** accepted." }}${nl}`;
    io::write_text(md, join(folder, "schedule.md"))
}

/// Plays a schedule that schedule::run made — the durability test itself: `blocks` block
/// cycles (default: the schedule's) of every event's drive, `repeats` times each, watching
/// every play's responses against the event's desired ones (η per channel, %, and the damage
/// ratio). With `adapt` (default #{eta: 3.0, gain: 1.0, reidentify: false}; false for none),
/// when a play's largest η passes `adapt.eta` the event's drive is corrected from that play
/// (thesis sec. 10.2: u ← u + gain · G⁻¹(d − y), the play already made is the measurement, no
/// extra rig time); with `reidentify: true` a model is first identified again from that play
/// (the schedule's identification settings) and inverted, and every other event's drive is
/// corrected too, by the response the new model predicts for it — a specimen whose stiffness
/// falls keeps all its loads, not only those of the event that showed the drift. Every play is journaled (resume); every updated drive is written as
/// `<folder>/<event>_update_NN.drv` and listed. Writes `<folder>/test.json` (every play: block,
/// event, repeat, η, damage ratio, updated), `<folder>/eta.png` (the largest η of every play
/// over the test) and `<folder>/test.md` (per event its η at the first play, the largest and
/// the last, and its updates; the damage given to the specimen against the road's per
/// response; every update) and returns #{plays, updates, largest_eta (per play), picture,
/// report, summary}. Settings: `blocks`, `adapt`, `b` (the schedule's), `folder` ("test").
fn play(rig, sched, given) {
    let o = #{blocks: sched.settings.blocks, adapt: #{eta: 3.0, gain: 1.0, reidentify: false},
              b: sched.settings.b, folder: "test"};
    for k in given.keys() {
        if !(k in o) {
            throw `schedule::play: unknown setting "${k}"${policies::did_you_mean(k, o.keys())}; the settings are ${o.keys()}`;
        }
        if k == "adapt" && type_of(given.adapt) == "map" {
            for a in given.adapt.keys() {
                if !(a in o.adapt) {
                    throw `schedule::play: unknown adapt setting "${a}"; they are ${o.adapt.keys()}`;
                }
                o.adapt[a] = given.adapt[a];
            }
        } else {
            o[k] = given[k];
        }
    }
    let adapt = type_of(o.adapt) == "map";
    let folder = io::claim_folder(o.folder, "test");
    let drives = #{};
    let desired = #{};
    for e in sched.events {
        if e.drive == "" {
            throw `schedule::play: event "${e.name}" has no drive (its iteration played nothing); run the schedule again`;
        }
        drives[e.name] = io::read(e.drive);
        desired[e.name] = e.history.desired();
    }
    let inv = sched.inverse;
    let plays = [];
    let updates = [];
    let largest = [];
    let n = 0;
    for block in 1..=o.blocks {
        for e in sched.events {
            for rep in 1..=e.repeats {
                let u = drives[e.name];
                let y = rig.play(u);
                n += 1;
                let d = desired[e.name];
                let eta = metrics::eta(d, y);
                let dr = metrics::damage_ratio(d, y, #{b: o.b});
                let worst = eta.reduce(|a, v| if v > a { v } else { a }, 0.0);
                largest.push(worst);
                let updated = false;
                if adapt && worst > o.adapt.eta {
                    // the event played: corrected from its own play
                    let fixed = [[e.name, u + inv.apply(d - y) * o.adapt.gain]];
                    if o.adapt.reidentify {
                        // the rig as it is now, from this play: every other event's drive
                        // corrected by what the new model predicts it gives
                        let cs = sched.settings;
                        let model = campaign::identify_with(u, y, cs);
                        let named = type_of(cs.inversion) == "string" || type_of(cs.inversion) == "map";
                        inv = if named { policies::inversion(cs.inversion, model, u, y) } else { cs.inversion.call(model, u, y) };
                        let m = inv.source();
                        if m != () {
                            for other in sched.events {
                                if other.name != e.name {
                                    let uo = drives[other.name];
                                    let yo = m.simulate(uo);
                                    fixed.push([other.name, uo + inv.apply(desired[other.name] - yo) * o.adapt.gain]);
                                }
                            }
                        }
                    }
                    for f in fixed {
                        let k = updates.len() + 1;
                        let file = join(folder, `${f[0]}_update_${if k < 10 { "0" } else { "" }}${k}.drv`);
                        io::write(f[1].with_names(rig.input_names).with_units(rig.input_units), file);
                        drives[f[0]] = f[1];
                        updates.push(#{play: n, block: block, event: f[0], eta: worst, drive: file,
                                       predicted: f[0] != e.name});
                    }
                    updated = true;
                }
                plays.push(#{play: n, block: block, event: e.name, repeat: rep, eta: eta,
                             damage_ratio: dr, updated: updated});
            }
        }
    }
    io::write_json(#{plays: plays, updates: updates, blocks: o.blocks, adapt: o.adapt},
                   join(folder, "test.json"));
    let po = #{labels: ["largest η of the play"], ylabel: "largest η [%]",
               title: `${sched.settings.title}: ${o.blocks} block cycles, ${if adapt { "adaptive" } else { "no adaptation" }}`};
    if adapt {
        po.bound = o.adapt.eta;
        po.bound_label = `drives updated above ${o.adapt.eta} %`;
    }
    let picture = report::trend([largest], join(folder, "eta.png"), po);
    let top = largest.reduce(|a, v| if v > a { v } else { a }, 0.0);
    let report = write_test_report(rig, sched, o, adapt, plays, updates, folder);
    let lines = [`${n} plays of ${sched.events.len()} events in ${o.blocks} block cycle${if o.blocks == 1 { "" } else { "s" }}: largest η ${top.sig(3)} %, last ${largest[largest.len() - 1].sig(3)} %`,
                 if adapt { `${updates.len()} drive update${if updates.len() == 1 { "" } else { "s" }} (η above ${o.adapt.eta} %)` } else { "no adaptation" }];
    #{plays: plays, updates: updates, largest_eta: largest, folder: folder, picture: picture,
      report: report, summary: lines}
}

/// The largest value of an array of numbers (0 for none).
fn largest_of(values) {
    values.reduce(|a, v| if v > a { v } else { a }, 0.0)
}

/// test.md: what the durability test played — per event its plays, its η at the first play,
/// the largest and the last, its drive updates; the damage the specimen was given against the
/// road's per response (every play's damage ratio times the event's road damage, summed); every
/// drive update; and eta.png.
fn write_test_report(rig, sched, o, adapt, plays, updates, folder) {
    let nl = "\n";
    let names = rig.output_names;
    let md = `# ${sched.settings.title}: the durability test${nl}${nl}${rig}; ${plays.len()} plays of ${sched.events.len()} events in ${o.blocks} block cycle${if o.blocks == 1 { "" } else { "s" }}; `;
    md += if adapt {
        `drives updated when a play's largest η passes ${o.adapt.eta} % (gain ${o.adapt.gain}${if o.adapt.reidentify { ", the rig re-identified from that play" } else { "" }}).${nl}${nl}`
    } else {
        `no adaptation (the drives of the schedule throughout).${nl}${nl}`
    };
    md += "| event | plays | largest η, first play [%] | largest η over the test [%] | largest η, last play [%] | drive updates |\n";
    md += "|---|---:|---:|---:|---:|---:|\n";
    let road = [];
    let given = [];
    for c in 0..names.len() { road.push(0.0); given.push(0.0); }
    for e in sched.events {
        let mine = plays.filter(|p| p.event == e.name);
        let worst = mine.map(|p| largest_of(p.eta));
        let n_updates = updates.filter(|u| u.event == e.name).len();
        md += `| ${e.name} | ${mine.len()} | ${worst[0].sig(3)} | ${largest_of(worst).sig(3)} | ${worst[worst.len() - 1].sig(3)} | ${n_updates} |${nl}`;
        for p in mine {
            for c in 0..names.len() {
                road[c] += e.damage_desired[c];
                given[c] += p.damage_ratio[c] * e.damage_desired[c];
            }
        }
    }
    md += `${nl}## The damage given to the specimen against the road's${nl}${nl}`;
    md += `Every play's pseudo-damage (b = ${o.b}) summed over the test, against the road's for the same plays.${nl}${nl}`;
    md += "| response | road damage | damage given | ratio |\n|---|---:|---:|---:|\n";
    for c in 0..names.len() {
        let q = if road[c] > 0.0 { given[c] / road[c] } else { 1.0 };
        md += `| ${names[c]} | ${road[c].sig(3)} | ${given[c].sig(3)} | ${q.sig(3)} |${nl}`;
    }
    if !updates.is_empty() {
        md += `${nl}## Drive updates${nl}${nl}`;
        md += `Each play whose largest η passed ${o.adapt.eta} % and the drives it updated: its own event's from the play itself${if o.adapt.reidentify { ", the others' from what the model re-identified from it predicts" } else { "" }}.${nl}${nl}`;
        md += `| play | block | event played | its largest η [%] | drives updated |${nl}|---:|---:|---|---:|---|${nl}`;
        let at = 0;
        while at < updates.len() {
            let u = updates[at];
            let files = [];
            let event = "";
            while at < updates.len() && updates[at].play == u.play {
                let f = updates[at].drive;
                files.push(f.sub_string(folder.len() + 1, f.len() - folder.len() - 1));
                if !updates[at].predicted { event = updates[at].event; }
                at += 1;
            }
            md += `| ${u.play} | ${u.block} | ${event} | ${u.eta.sig(3)} | ${files.reduce(|a, f| if a == "" { f } else { a + ", " + f }, "")} |${nl}`;
        }
    }
    md += `${nl}![the largest η of every play](eta.png)${nl}`;
    io::write_text(md, join(folder, "test.md"))
}
