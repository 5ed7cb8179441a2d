//! Numbers and names for people: the precision every human-facing place prints (reports,
//! summaries, the terminal, `x.sig(n)` in scripts) — files and run.json keep full precision —
//! and the nearest known name to a misspelt one ("did you mean").

/// A value at three significant digits for people: "0.982", "12.3", "1.23e5" (plain from 1e-3
/// to 1e5, scientific beyond).
pub fn sig3(v: f64) -> String {
    sig(v, 3)
}

/// A value at `digits` significant digits for people (plain from 1e-3 to 1e5, scientific
/// beyond, trailing zeros kept so the precision shows: "1.50").
pub fn sig(v: f64, digits: usize) -> String {
    if !v.is_finite() {
        return if v.is_nan() {
            "NaN".into()
        } else if v > 0.0 {
            "∞".into()
        } else {
            "−∞".into()
        };
    }
    let digits = digits.clamp(1, 17);
    if v == 0.0 {
        return "0".into();
    }
    let rounded: f64 = format!("{v:.*e}", digits - 1).parse().unwrap_or(v);
    let a = rounded.abs();
    if (1e-3..1e5).contains(&a) {
        let exp = a.log10().floor() as i32;
        let decimals = (digits as i32 - 1 - exp).max(0) as usize;
        format!("{rounded:.decimals$}")
    } else {
        format!("{rounded:.*e}", digits - 1)
    }
}

/// `n` and the noun in the right number: "1 actuator", "3 actuators", "0 samples".
pub fn count(n: usize, one: &str, many: &str) -> String {
    format!("{n} {}", if n == 1 { one } else { many })
}

/// The edit distance of `a` and `b` (insertions, deletions, substitutions and swaps of
/// neighbours count one each: optimal string alignment), case-insensitive.
pub fn edit_distance(a: &str, b: &str) -> usize {
    let a: Vec<char> = a.to_lowercase().chars().collect();
    let b: Vec<char> = b.to_lowercase().chars().collect();
    let w = b.len() + 1;
    let mut d = vec![0usize; (a.len() + 1) * w];
    for (j, v) in d.iter_mut().take(w).enumerate() {
        *v = j;
    }
    for i in 1..=a.len() {
        d[i * w] = i;
        for j in 1..=b.len() {
            let cost = usize::from(a[i - 1] != b[j - 1]);
            let mut v = (d[(i - 1) * w + j] + 1)
                .min(d[i * w + j - 1] + 1)
                .min(d[(i - 1) * w + j - 1] + cost);
            if i > 1 && j > 1 && a[i - 1] == b[j - 2] && a[i - 2] == b[j - 1] {
                v = v.min(d[(i - 2) * w + j - 2] + 1);
            }
            d[i * w + j] = v;
        }
    }
    d[a.len() * w + b.len()]
}

/// The name among `names` nearest to `name` — within a third of its length in edits (at least
/// one, at most three), or the one name that starts with it — for "did you mean" in messages;
/// None when nothing is near enough or `name` is itself one of them.
pub fn nearest<'a>(name: &str, names: impl IntoIterator<Item = &'a str>) -> Option<&'a str> {
    let limit = (name.chars().count() / 3).clamp(1, 3);
    let mut best: Option<(usize, &'a str)> = None;
    let mut prefixed: Vec<&'a str> = Vec::new();
    for n in names {
        if n == name {
            return None;
        }
        if name.len() >= 3 && n.starts_with(name) {
            prefixed.push(n);
        }
        let d = edit_distance(name, n);
        if d <= limit && best.is_none_or(|(bd, _)| d < bd) {
            best = Some((d, n));
        }
    }
    best.map(|(_, n)| n).or(match prefixed.as_slice() {
        [one] => Some(*one),
        _ => None,
    })
}

/// " (did you mean `x`?)" for the nearest of `names` to `name` (`nearest`), or "".
pub fn did_you_mean<'a>(name: &str, names: impl IntoIterator<Item = &'a str>) -> String {
    nearest(name, names).map_or(String::new(), |n| format!(" (did you mean `{n}`?)"))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_nearest_name_is_offered_only_when_it_is_near() {
        let api = ["randm", "random", "multisine", "sweep", "read", "write"];
        assert_eq!(edit_distance("random", "randm"), 1);
        assert_eq!(edit_distance("ab", "ba"), 1);
        assert_eq!(edit_distance("kitten", "sitting"), 3);
        assert_eq!(nearest("randon", api), Some("random"));
        assert_eq!(nearest("multisin", api), Some("multisine"));
        assert_eq!(nearest("Sweep", api), Some("sweep"));
        assert_eq!(nearest("multi", api), Some("multisine"));
        assert_eq!(nearest("fft", api), None);
        assert_eq!(nearest("random", api), None);
        assert_eq!(did_you_mean("wirte", api), " (did you mean `write`?)");
        assert_eq!(did_you_mean("zzzzzz", api), "");
    }

    #[test]
    fn counts_agree_with_their_nouns() {
        assert_eq!(count(1, "actuator", "actuators"), "1 actuator");
        assert_eq!(count(3, "actuator", "actuators"), "3 actuators");
        assert_eq!(count(0, "sample", "samples"), "0 samples");
    }
}
