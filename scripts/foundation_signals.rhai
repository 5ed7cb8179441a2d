// Signals: construction, editing and statistics obey their identities.
import "_util" as util;

let s = signals(100, [[1, 2, 3, 4], [0.5, -0.5, 0.5, -0.5]], ["a", "b"]).with_units(["N", "mm"]);
assert(s.channels == 2 && s.len == 4 && s.fs == 100.0 && s.duration == 0.04, "shape and fs");
assert(s["b"].units == ["mm"] && s[-1].names == ["b"], "indexing by name and from the end");

// reversal is an involution; append then slice gives the parts back
assert(util::max_diff(s.reversed().reversed(), s) == 0.0, "reverse twice");
let twice = s.append(s);
assert(twice.len == 8, "append doubles the length");
assert(util::max_diff(twice.slice(0.04, 0.08), s) == 0.0, "slice returns the appended part");

// stack and select are inverse
let c = signals(100, [[9, 9, 9, 9]], ["c"]);
assert(util::max_diff(s.stack(c).select(["a", "b"]), s) == 0.0, "select undoes stack");

// arithmetic
assert(util::max_diff(s + s, 2 * s) == 0.0, "s + s == 2 s");
assert(util::max_diff((s * 3 - s) / 2, s) == 0.0, "(3s − s)/2 == s");
assert(s.rms()[1] == 0.5 && s.mean()[0] == 2.5 && s.max_abs()[0] == 4.0, "statistics");

// shape mismatches are errors with both shapes in the message
let msg = "";
try { let bad = s + c; } catch (e) { msg = `${e}`; }
assert(msg.contains("2 channels × 4 samples at 100 Hz vs 1 channel × 4 samples at 100 Hz"),
    `shape message: ${msg}`);
