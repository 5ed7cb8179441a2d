//! Numbers for people: the precision every human-facing place prints (reports, summaries, the
//! terminal, `x.sig(n)` in scripts) — files and run.json keep full precision.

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

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn counts_agree_with_their_nouns() {
        assert_eq!(count(1, "actuator", "actuators"), "1 actuator");
        assert_eq!(count(3, "actuator", "actuators"), "3 actuators");
        assert_eq!(count(0, "sample", "samples"), "0 samples");
    }
}
