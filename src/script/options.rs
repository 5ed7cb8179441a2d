//! The options-map helper every script function with a trailing `#{...}` uses: integers widen to
//! floats, unknown keys are rejected with the list of valid keys, types and ranges are checked, and
//! every message names the function and the key.

use super::fail;
use super::RhaiResultOf;
use rhai::{Dynamic, Map};

/// A validated options map for the function `func`.
pub struct Opts {
    func: &'static str,
    map: Map,
}

/// A number from an INT or FLOAT.
pub fn as_f64(v: &Dynamic) -> Option<f64> {
    if let Ok(f) = v.as_float() {
        Some(f)
    } else {
        v.as_int().ok().map(|i| i as f64)
    }
}

/// An integer from an INT, or a FLOAT with no fractional part.
pub fn as_int(v: &Dynamic) -> Option<i64> {
    if let Ok(i) = v.as_int() {
        Some(i)
    } else {
        v.as_float()
            .ok()
            .filter(|f| f.fract() == 0.0 && f.abs() < 9e15)
            .map(|f| f as i64)
    }
}

/// An array of arrays of numbers (rows of a matrix, channels of samples); messages name
/// `what[i][j]`.
pub fn rows_of_numbers(v: &Dynamic, func: &str, what: &str) -> RhaiResultOf<Vec<Vec<f64>>> {
    let Some(rows) = v.read_lock::<rhai::Array>() else {
        return fail(format!(
            "{func}: {what} must be an array of arrays of numbers, not {}",
            type_of(v)
        ));
    };
    let mut out = Vec::with_capacity(rows.len());
    for (i, r) in rows.iter().enumerate() {
        let Some(r) = r.read_lock::<rhai::Array>() else {
            return fail(format!(
                "{func}: {what}[{i}] must be an array of numbers, not {}",
                type_of(r)
            ));
        };
        let mut row = Vec::with_capacity(r.len());
        for (j, x) in r.iter().enumerate() {
            match as_f64(x) {
                Some(f) => row.push(f),
                None => {
                    return fail(format!(
                        "{func}: {what}[{i}][{j}] must be a number, not {}",
                        type_of(x)
                    ))
                }
            }
        }
        out.push(row);
    }
    Ok(out)
}

/// The Rhai type name of a value, for messages.
pub fn type_of(v: &Dynamic) -> &'static str {
    if v.is_int() {
        "an integer"
    } else if v.is_float() {
        // a NaN or an infinity is called what it is, never "not a number … a number"
        match v.as_float() {
            Ok(x) if x.is_nan() => "NaN",
            Ok(x) if x.is_infinite() => "an infinity",
            _ => "a number",
        }
    } else if v.is_string() {
        "a string"
    } else if v.is_bool() {
        "a bool"
    } else if v.is_array() {
        "an array"
    } else if v.is_map() {
        "a map"
    } else if v.is_unit() {
        "()"
    } else {
        "a value of another type"
    }
}

impl Opts {
    /// Checks the keys of `map` against `valid`.
    pub fn new(func: &'static str, map: Map, valid: &[&str]) -> RhaiResultOf<Opts> {
        for k in map.keys() {
            if !valid.contains(&k.as_str()) {
                return fail(format!(
                    "{func}: unknown option `{k}`{}; valid: {}",
                    crate::human::did_you_mean(k, valid.iter().copied()),
                    valid.join(", ")
                ));
            }
        }
        Ok(Opts { func, map })
    }

    /// An empty options map (for the overload without options).
    pub fn empty(func: &'static str) -> Opts {
        Opts {
            func,
            map: Map::new(),
        }
    }

    /// The raw value of `key`, if given.
    pub fn get(&self, key: &str) -> Option<&Dynamic> {
        self.map.get(key)
    }

    fn wrong<T>(&self, key: &str, want: &str, v: &Dynamic) -> RhaiResultOf<T> {
        fail(format!(
            "{}: option `{key}` must be {want}, not {}",
            self.func,
            type_of(v)
        ))
    }

    /// A number (INT or FLOAT) in `[lo, hi]`.
    pub fn f64_in(&self, key: &str, lo: f64, hi: f64) -> RhaiResultOf<Option<f64>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) => match as_f64(v) {
                Some(f) if f.is_finite() && f >= lo && f <= hi => Ok(Some(f)),
                Some(f) => fail(format!(
                    "{}: option `{key}` is {f}, outside its range {}",
                    self.func,
                    range_text(lo, hi)
                )),
                None => self.wrong(key, "a number", v),
            },
        }
    }

    /// A positive finite number.
    pub fn positive(&self, key: &str) -> RhaiResultOf<Option<f64>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) => match as_f64(v) {
                Some(f) if f.is_finite() && f > 0.0 => Ok(Some(f)),
                Some(f) => fail(format!(
                    "{}: option `{key}` is {f}; it must be a positive number",
                    self.func
                )),
                None => self.wrong(key, "a number", v),
            },
        }
    }

    /// An integer in `[lo, hi]` (a FLOAT with no fractional part is accepted).
    pub fn int_in(&self, key: &str, lo: i64, hi: i64) -> RhaiResultOf<Option<i64>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) => match as_int(v) {
                Some(i) if i >= lo && i <= hi => Ok(Some(i)),
                Some(i) => fail(format!(
                    "{}: option `{key}` is {i}, outside its range {lo}..={hi}",
                    self.func
                )),
                None => self.wrong(key, "an integer", v),
            },
        }
    }

    /// For an option that is a number or the word "auto": `Some(true)` for "auto" (any other
    /// word is an error listing it), `Some(false)` for anything else given, `None` when absent.
    pub fn is_auto(&self, key: &str) -> RhaiResultOf<Option<bool>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) if v.is_string() => self.string(key, &["auto"]).map(|_| Some(true)),
            Some(_) => Ok(Some(false)),
        }
    }

    /// A string, which must be one of `choices` when that is not empty.
    pub fn string(&self, key: &str, choices: &[&str]) -> RhaiResultOf<Option<String>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) => match v.clone().into_string() {
                Ok(s) if choices.is_empty() || choices.contains(&s.as_str()) => Ok(Some(s)),
                Ok(s) => fail(format!(
                    "{}: option `{key}` is \"{s}\"; valid: {}",
                    self.func,
                    choices
                        .iter()
                        .map(|c| format!("\"{c}\""))
                        .collect::<Vec<_>>()
                        .join(", ")
                )),
                Err(_) => self.wrong(key, "a string", v),
            },
        }
    }

    /// A bool.
    pub fn bool(&self, key: &str) -> RhaiResultOf<Option<bool>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) => match v.as_bool() {
                Ok(b) => Ok(Some(b)),
                Err(_) => self.wrong(key, "true or false", v),
            },
        }
    }

    /// A string or an array of strings (names: of channels, of labels).
    pub fn strings(&self, key: &str) -> RhaiResultOf<Option<Vec<String>>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) if v.is_string() => Ok(Some(vec![v.clone().into_string().unwrap_or_default()])),
            Some(v) => match v.read_lock::<rhai::Array>() {
                Some(a) => {
                    super::signals_api::strings(&a, self.func, &format!("option `{key}`")).map(Some)
                }
                None => self.wrong(key, "a string or an array of strings", v),
            },
        }
    }

    /// A name (a string) or a number counted from 0 (an integer), as text.
    pub fn name_or_number(&self, key: &str) -> RhaiResultOf<Option<String>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) if v.is_string() => Ok(v.clone().into_string().ok()),
            Some(v) => match as_int(v) {
                Some(i) if i >= 0 => Ok(Some(i.to_string())),
                _ => self.wrong(key, "a name or a number from 0", v),
            },
        }
    }

    /// An array of numbers.
    pub fn numbers(&self, key: &str) -> RhaiResultOf<Option<Vec<f64>>> {
        match self.map.get(key) {
            None => Ok(None),
            Some(v) => {
                let Some(arr) = v.read_lock::<rhai::Array>() else {
                    return self.wrong(key, "an array of numbers", v);
                };
                let mut out = Vec::with_capacity(arr.len());
                for (i, x) in arr.iter().enumerate() {
                    match as_f64(x) {
                        Some(f) if f.is_finite() => out.push(f),
                        _ => {
                            return fail(format!(
                                "{}: option `{key}`[{i}] must be a finite number, not {}",
                                self.func,
                                type_of(x)
                            ))
                        }
                    }
                }
                Ok(Some(out))
            }
        }
    }

    /// A number (one value for every channel) or an array of numbers (one per channel).
    pub fn one_or_many(&self, key: &str) -> RhaiResultOf<Option<Vec<f64>>> {
        match self.map.get(key) {
            Some(v) if !v.is_array() => match as_f64(v) {
                Some(f) if f.is_finite() => Ok(Some(vec![f])),
                _ => self.wrong(key, "a number or an array of numbers", v),
            },
            _ => self.numbers(key),
        }
    }

    /// An initial state `key`: "zero", "data", "estimate" (with the measured outputs as option
    /// `measured`) or an array of numbers (one per state).
    pub fn initial_state(&self, key: &str) -> RhaiResultOf<crate::model::InitialState> {
        use crate::model::InitialState;
        match self.map.get(key) {
            None => Ok(InitialState::Zero),
            Some(v) if v.is_string() => {
                match self.string(key, &["zero", "data", "estimate"])?.as_deref() {
                    Some("data") => Ok(InitialState::Data),
                    Some("estimate") => match self.map.get("measured") {
                        Some(m) => match m.clone().try_cast::<crate::signal::Signals>() {
                            Some(s) => Ok(InitialState::Estimate(s)),
                            None => self.wrong("measured", "Signals", m),
                        },
                        None => fail(format!(
                            "{}: `{key}: \"estimate\"` fits the initial state to the measured \
                             outputs; give them as option `measured` (Signals)",
                            self.func
                        )),
                    },
                    _ => Ok(InitialState::Zero),
                }
            }
            Some(v) if v.is_array() => {
                Ok(InitialState::Given(self.numbers(key)?.unwrap_or_default()))
            }
            Some(v) => self.wrong(
                key,
                "\"zero\", \"data\", \"estimate\" or an array of numbers",
                v,
            ),
        }
    }

    /// The function name, for messages.
    pub fn func(&self) -> &'static str {
        self.func
    }
}

fn range_text(lo: f64, hi: f64) -> String {
    match (lo == f64::NEG_INFINITY, hi == f64::INFINITY) {
        (true, true) => "any finite number".into(),
        (false, true) => format!("≥ {lo}"),
        (true, false) => format!("≤ {hi}"),
        (false, false) => format!("{lo}..={hi}"),
    }
}
