//! Engineering units: what a channel's unit string means, so that a desired response in N is not
//! played against a rig that measures kN (a load 1000 × too large) and µε is not taken for mε.
//!
//! A unit is a product of powers of atoms — `m`, `N`, `Pa`, `V`, `A`, `s`, `Hz`, `rad`, `ε` with
//! any SI prefix (p n µ u m c k M G; `µ` also as Greek `μ` or `u`), and `in`, `ft`, `lbf`, `kgf`,
//! `bar`, `mbar`, `psi`, `g` (standard gravity, 9.80665 m/s²), `deg`/`°`, `strain`, `percent`
//! (`%`) — joined by `·`, `*`, `.` or a space, with at most one `/`, exponents as `²`, `³`, `^2`
//! or `^-1`: `mm`, `kN`, `m/s²`, `m/s^2`, `N·m`, `MPa`, `N/mm²`, `µε`, `mV/V`. Each parses to a
//! dimension (powers of length, force, time, voltage, current, angle and strain) and the factor
//! to the SI unit of that dimension; two units are compatible when their dimensions agree, and a
//! value in one is `factor_a / factor_b` of the other. A unit outside this system is unknown:
//! it equals only the same text.

/// Base dimensions, in the order of `Dimension`'s exponents.
const BASES: [&str; 7] = ["m", "N", "s", "V", "A", "rad", "ε"];

/// Powers of the base dimensions (length, force, time, voltage, current, angle, strain).
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub struct Dimension(pub [i8; 7]);

impl Dimension {
    fn times(self, other: Dimension, power: i8) -> Dimension {
        let mut d = self.0;
        for (x, y) in d.iter_mut().zip(other.0) {
            *x += y * power;
        }
        Dimension(d)
    }

    /// The dimension in base units ("N/m²", "m/s²", "1" for none).
    pub fn describe(self) -> String {
        let mut num = Vec::new();
        let mut den = Vec::new();
        for (b, p) in BASES.iter().zip(self.0) {
            let t = |p: i8| {
                if p == 1 {
                    b.to_string()
                } else {
                    format!("{b}^{p}")
                }
            };
            match p {
                0 => {}
                p if p > 0 => num.push(t(p)),
                p => den.push(t(-p)),
            }
        }
        let n = if num.is_empty() {
            "1".to_string()
        } else {
            num.join("·")
        };
        if den.is_empty() {
            n
        } else {
            format!("{n}/{}", den.join("·"))
        }
    }
}

/// A parsed unit: its dimension and the factor to the SI unit of that dimension.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Unit {
    /// What it measures.
    pub dimension: Dimension,
    /// Value in SI = value in this unit × `factor`.
    pub factor: f64,
}

fn dim(i: usize) -> Dimension {
    let mut d = [0i8; 7];
    d[i] = 1;
    Dimension(d)
}

/// Atoms that take SI prefixes, and their dimension.
fn prefixable(atom: &str) -> Option<Unit> {
    let d = match atom {
        "m" => dim(0),
        "N" => dim(1),
        "s" => dim(2),
        "V" => dim(3),
        "A" => dim(4),
        "rad" => dim(5),
        "ε" | "strain" => dim(6),
        "Pa" => dim(1).times(dim(0), -2),
        "Hz" => dim(2).times(dim(2), -2),
        _ => return None,
    };
    Some(Unit {
        dimension: d,
        factor: 1.0,
    })
}

/// Atoms that take no prefix.
fn plain(atom: &str) -> Option<Unit> {
    let u = |d: Dimension, factor: f64| {
        Some(Unit {
            dimension: d,
            factor,
        })
    };
    match atom {
        "in" | "inch" => u(dim(0), 0.0254),
        "ft" => u(dim(0), 0.3048),
        "lbf" => u(dim(1), 4.448_221_615_260_5),
        "kgf" => u(dim(1), 9.806_65),
        "bar" => u(dim(1).times(dim(0), -2), 1e5),
        "mbar" => u(dim(1).times(dim(0), -2), 100.0),
        "psi" => u(dim(1).times(dim(0), -2), 6_894.757_293_168_361),
        "g" | "gn" | "g0" => u(dim(0).times(dim(2), -2), 9.806_65),
        "deg" | "°" => u(dim(5), std::f64::consts::PI / 180.0),
        "min" => u(dim(2), 60.0),
        "h" => u(dim(2), 3600.0),
        "%" | "percent" => u(Dimension::default(), 0.01),
        "1" => u(Dimension::default(), 1.0),
        "ue" | "uε" | "µε" | "με" | "microstrain" => u(dim(6), 1e-6),
        _ => None,
    }
}

fn prefix(c: char) -> Option<f64> {
    Some(match c {
        'p' => 1e-12,
        'n' => 1e-9,
        'µ' | 'μ' | 'u' => 1e-6,
        'm' => 1e-3,
        'c' => 1e-2,
        'k' => 1e3,
        'M' => 1e6,
        'G' => 1e9,
        _ => return None,
    })
}

/// One atom, with its prefix: `mm`, `kN`, `µε`, `in`.
fn atom(text: &str) -> Option<Unit> {
    if let Some(u) = plain(text).or_else(|| prefixable(text)) {
        return Some(u);
    }
    let mut chars = text.chars();
    let p = prefix(chars.next()?)?;
    let rest = chars.as_str();
    prefixable(rest).map(|u| Unit {
        dimension: u.dimension,
        factor: u.factor * p,
    })
}

/// A factor with its exponent: `s²`, `m^2`, `s^-1`, `mm³`.
fn power(text: &str) -> Option<(Unit, i8)> {
    let (base, exp) = if let Some((b, e)) = text.split_once('^') {
        (b, e.trim().parse::<i8>().ok()?)
    } else {
        let sup: String = text
            .chars()
            .rev()
            .take_while(|c| "⁻¹²³⁴".contains(*c))
            .collect::<Vec<_>>()
            .into_iter()
            .rev()
            .collect();
        if sup.is_empty() {
            (text, 1)
        } else {
            let mut e: i8 = 0;
            let mut neg = false;
            for c in sup.chars() {
                match c {
                    '⁻' => neg = true,
                    '¹' => e = e * 10 + 1,
                    '²' => e = e * 10 + 2,
                    '³' => e = e * 10 + 3,
                    '⁴' => e = e * 10 + 4,
                    _ => return None,
                }
            }
            (&text[..text.len() - sup.len()], if neg { -e } else { e })
        }
    };
    atom(base).map(|u| (u, exp))
}

/// Several factors: `N·m`, `kN m`, `mV*V`; `Nm` and `kNm` read as N·m and kN·m.
fn product(text: &str) -> Option<Unit> {
    let mut u = Unit {
        dimension: Dimension::default(),
        factor: 1.0,
    };
    let parts: Vec<&str> = text
        .split(['·', '*', ' ', '⋅'])
        .flat_map(|p| {
            // `.` joins factors only between letters (`N.m`), never inside a number
            p.split('.')
        })
        .filter(|p| !p.is_empty())
        .collect();
    if parts.is_empty() {
        return None;
    }
    for p in parts {
        let (f, e) = match power(p) {
            Some(x) => x,
            None => match p {
                "Nm" => (atom("N")?.mul_atom(atom("m")?, 1)?, 1),
                "kNm" => (atom("kN")?.mul_atom(atom("m")?, 1)?, 1),
                _ => return None,
            },
        };
        u = Unit {
            dimension: u.dimension.times(f.dimension, e),
            factor: u.factor * f.factor.powi(e as i32),
        };
    }
    Some(u)
}

impl Unit {
    fn mul_atom(self, other: Unit, power: i8) -> Option<Unit> {
        Some(Unit {
            dimension: self.dimension.times(other.dimension, power),
            factor: self.factor * other.factor.powi(power as i32),
        })
    }
}

/// The unit a text names, or None when it is not in this system (or empty).
pub fn parse(text: &str) -> Option<Unit> {
    let t = text.trim();
    // a bracketed unit, as CSV headers write them: "[mm]"
    let t = t
        .strip_prefix('[')
        .and_then(|x| x.strip_suffix(']'))
        .unwrap_or(t)
        .trim();
    if t.is_empty() {
        return None;
    }
    match t.split_once('/') {
        None => product(t),
        Some((num, den)) => {
            if den.contains('/') {
                return None;
            }
            let n = if num.trim() == "1" {
                Unit {
                    dimension: Dimension::default(),
                    factor: 1.0,
                }
            } else {
                product(num.trim())?
            };
            let d = product(den.trim())?;
            n.mul_atom(d, -1)
        }
    }
}

/// How values in unit `from` become values in unit `to`.
#[derive(Debug, Clone, PartialEq)]
pub enum Conversion {
    /// The same unit (or no unit on one side, or both): nothing to do.
    Same,
    /// Compatible units: multiply by the factor.
    Scale(f64),
    /// Units of different dimensions (N against mm): never converted.
    Incompatible(String),
    /// A unit outside the system, different from the other's text: cannot be checked.
    Unknown(String),
}

/// What turns a value in `from` into one in `to`. An empty unit on either side is not checked
/// (nothing says what it is).
pub fn conversion(from: &str, to: &str) -> Conversion {
    let (a, b) = (from.trim(), to.trim());
    if a.is_empty() || b.is_empty() || a == b {
        return Conversion::Same;
    }
    match (parse(a), parse(b)) {
        (Some(x), Some(y)) => {
            if x.dimension != y.dimension {
                Conversion::Incompatible(format!(
                    "`{a}` ({}) and `{b}` ({}) measure different things",
                    x.dimension.describe(),
                    y.dimension.describe()
                ))
            } else {
                let k = x.factor / y.factor;
                // within rounding of the factors: the same unit spelled apart (µε, ue)
                if (k - 1.0).abs() < 1e-12 {
                    Conversion::Same
                } else {
                    Conversion::Scale(k)
                }
            }
        }
        (None, _) => Conversion::Unknown(a.to_string()),
        (_, None) => Conversion::Unknown(b.to_string()),
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn k(a: &str, b: &str) -> f64 {
        match conversion(a, b) {
            Conversion::Scale(k) => k,
            Conversion::Same => 1.0,
            other => panic!("{a} → {b}: {other:?}"),
        }
    }

    fn close(a: f64, b: f64) -> bool {
        (a - b).abs() <= 1e-12 * b.abs()
    }

    #[test]
    fn compatible_units_convert_by_their_factors() {
        assert!(close(k("N", "kN"), 1e-3));
        assert!(close(k("kN", "N"), 1e3));
        assert!(close(k("lbf", "N"), 4.448_221_615_260_5));
        assert!(close(k("in", "mm"), 25.4));
        assert!(close(k("m", "mm"), 1000.0));
        assert!(close(k("g", "m/s²"), 9.806_65));
        assert!(close(k("m/s^2", "g"), 1.0 / 9.806_65));
        assert!(close(k("m s^-2", "m/s²"), 1.0));
        assert!(close(k("µε", "mε"), 1e-3));
        assert!(close(k("ue", "µε"), 1.0));
        assert!(close(k("με", "ε"), 1e-6));
        assert!(close(k("bar", "MPa"), 0.1));
        assert!(close(k("psi", "kPa"), 6.894_757_293_168_361));
        assert!(close(k("N/mm²", "MPa"), 1.0));
        assert!(close(k("mV", "V"), 1e-3));
        assert!(close(k("kN·m", "N m"), 1e3));
        assert!(close(k("Nm", "N·m"), 1.0));
        assert!(close(k("deg", "rad"), std::f64::consts::PI / 180.0));
        assert!(close(k("[mm]", "m"), 1e-3));
    }

    #[test]
    fn different_dimensions_and_unknown_units_are_told_apart() {
        assert!(matches!(conversion("N", "mm"), Conversion::Incompatible(_)));
        assert!(matches!(
            conversion("µε", "kN"),
            Conversion::Incompatible(_)
        ));
        assert!(matches!(conversion("g", "N"), Conversion::Incompatible(_)));
        match conversion("mm/s", "mm") {
            Conversion::Incompatible(m) => assert!(m.contains("m/s") && m.contains("`mm`"), "{m}"),
            other => panic!("{other:?}"),
        }
        assert_eq!(
            conversion("counts", "N"),
            Conversion::Unknown("counts".into())
        );
        assert_eq!(
            conversion("N", "furlong"),
            Conversion::Unknown("furlong".into())
        );
        // the same text, or no unit on one side, is not checked
        assert_eq!(conversion("counts", "counts"), Conversion::Same);
        assert_eq!(conversion("", "kN"), Conversion::Same);
        assert_eq!(conversion("mm", ""), Conversion::Same);
        assert!(parse("m//s").is_none() && parse("").is_none() && parse("xN").is_none());
    }
}
