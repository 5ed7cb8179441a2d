//! Universal File Format dataset 58 (`.uff`, `.unv`): the "function at nodal DOF" records that
//! Simcenter Testlab, ME'scope and modal software exchange — ASCII and binary (58b).
//!
//! A file is a sequence of datasets, each between lines holding `-1` (right-justified in six
//! columns), its first line the dataset number (`58`, or `58b` with the byte order, the
//! floating-point format, the count of ASCII lines and the count of binary bytes that follow).
//! A dataset 58 has five ID lines (the first: the function's name), the DOF line (function
//! type — 1 is a time response — and the response and reference node and direction), the data
//! form (ordinate type 2/4 real single/double, 5/6 complex; point count; even or uneven
//! abscissa, its start and step), the abscissa, ordinate, denominator and z-axis
//! characteristics (the ordinate's unit label in columns 48–67), then the data: 6 single or 4
//! double values a line in ASCII, IEEE values in the stated byte order in 58b.
//!
//! **Reading into `Signals`.** Every time response (function type 1) is a channel, named by its
//! first ID line (or `node:direction` where that is empty or NONE) with its ordinate unit; they
//! must share their length and step. The step is written with six significant digits
//! (E13.5), so a rate within 1e-5 of a whole number of Hz is taken as that number. Datasets of
//! other numbers (units, nodes …) and functions of other types (FRFs, spectra) are skipped, and a
//! file with no time response says what it holds. Uneven abscissae are read as a time vector
//! and checked uniform to 1e-6 of the step.
//!
//! **Reading an FRF matrix** (`read_frf`). Every FRF (function type 4) of the file, even
//! abscissa from 0 Hz, complex or real, one per response and drive: responses and drives keyed
//! by node and direction (in the order first met), named `node:direction` — or as Reverso
//! writes them (ID line 1 `H <response>/<drive>`) where those names are consistent — all
//! sharing their lines; the rate from the last line as the Nyquist frequency, or given. A pair
//! missing or given twice is refused with the nodes.
//!
//! **Writing.** One dataset 58 per channel: function type 1, response node = channel number,
//! real double data — ASCII E20.12 (12 significant digits, a relative resolution of 5e-13), or
//! binary 58b (little-endian IEEE doubles: the samples bit for bit) —
//! the channel's name as ID line 1 and its unit as the ordinate's unit label (at most 20
//! characters), time in s on the abscissa, `reverso` as ID line 2 and `channel k of n` as ID
//! line 3 — so that a reader can tell a file cut between two datasets from one of fewer channels
//! (a file whose every dataset is so marked must hold all n, in order). An FRF matrix
//! (`write_frf`) is one dataset per
//! response and drive: function type 4, complex double data, frequency in Hz.

use super::{ReadOptions, WriteFailure};
use crate::signal::Signals;
use std::io::{Read, Write};

/// One time response read.
struct Trace {
    name: String,
    unit: String,
    step: f64,
    data: Vec<f64>,
    /// Where its dataset begins (line), for messages.
    line: usize,
}

/// The lines of the file, with the byte offset each begins at.
struct Lines<'a> {
    bytes: &'a [u8],
    at: usize,
    line: usize,
}

impl<'a> Lines<'a> {
    fn next_line(&mut self) -> Option<&'a str> {
        if self.at >= self.bytes.len() {
            return None;
        }
        let rest = &self.bytes[self.at..];
        let end = rest.iter().position(|&b| b == b'\n').unwrap_or(rest.len());
        let raw = &rest[..end];
        self.at += (end + 1).min(rest.len());
        self.line += 1;
        let raw = raw.strip_suffix(b"\r").unwrap_or(raw);
        Some(std::str::from_utf8(raw).unwrap_or(""))
    }
    fn need(&mut self, what: &str) -> Result<&'a str, String> {
        let line = self.line + 1;
        self.next_line().ok_or_else(|| {
            format!("line {line}: the file ends where {what} should be; it is truncated")
        })
    }
}

/// Field `i` (whitespace-separated) of `line` as a number.
fn field<T: std::str::FromStr>(line: &str, i: usize, what: &str, at: usize) -> Result<T, String> {
    line.split_whitespace()
        .nth(i)
        .and_then(|t| t.parse().ok())
        .ok_or_else(|| {
            format!(
                "line {at}: {what} (field {}) is missing or not a number",
                i + 1
            )
        })
}

/// Columns `a..b` of `line`, trimmed (short lines give what they have).
fn columns(line: &str, a: usize, b: usize) -> String {
    let chars: Vec<char> = line.chars().collect();
    if a >= chars.len() {
        return String::new();
    }
    chars[a..b.min(chars.len())]
        .iter()
        .collect::<String>()
        .trim()
        .to_string()
}

/// A Fortran real (`1.5E+01`, `1.5D+01`, `1.5+01` without the E).
fn real(t: &str) -> Option<f64> {
    if let Ok(v) = t.parse::<f64>() {
        return Some(v);
    }
    let t = t.replace(['D', 'd'], "E");
    if let Ok(v) = t.parse::<f64>() {
        return Some(v);
    }
    // an exponent without its letter: the last sign that follows a digit
    let pos = t
        .char_indices()
        .skip(1)
        .filter(|(_, c)| *c == '+' || *c == '-')
        .map(|(i, _)| i)
        .last()?;
    format!("{}E{}", &t[..pos], &t[pos..]).parse().ok()
}

/// One dataset 58 as read: the function's identity, its abscissa and its values.
struct Function {
    /// Function type (1 time response, 4 FRF, 12 spectrum …).
    func: u32,
    id1: String,
    /// ID lines 2 and 3 (Reverso writes `reverso` and `channel k of n`).
    id2: String,
    id3: String,
    /// The ordinate's unit label ("" for NONE).
    unit: String,
    node: i64,
    dir: i64,
    ref_node: i64,
    ref_dir: i64,
    even: bool,
    start: f64,
    step: f64,
    complex: bool,
    /// Per point: the abscissa when uneven, then the ordinate (real, or real and imaginary).
    values: Vec<f64>,
    /// Where its dataset begins (line), for messages.
    line: usize,
}

impl Function {
    /// What it is, for messages: "an FRF (function type 4) `H11`".
    fn describe(&self) -> String {
        let what = match self.func {
            1 => "a time response",
            4 => "an FRF",
            12 => "a spectrum",
            2 => "an auto spectrum",
            3 => "a cross spectrum",
            6 => "a coherence",
            9 => "a PSD",
            _ => "a function",
        };
        format!("{what} (function type {}) `{}`", self.func, self.id1)
    }
}

/// Every dataset 58 of a UFF file — the values kept of those whose function type `keep` —
/// and a description of each other dataset.
fn datasets(
    bytes: &[u8],
    keep: impl Fn(u32) -> bool,
) -> Result<(Vec<Function>, Vec<String>), String> {
    let mut l = Lines {
        bytes,
        at: 0,
        line: 0,
    };
    let mut functions = Vec::new();
    let mut others: Vec<String> = Vec::new();
    let mut opened = false;
    while let Some(line) = l.next_line() {
        if line.trim() == "-1" {
            opened = true;
            continue;
        }
        if !opened {
            if line.trim().is_empty() {
                continue;
            }
            return Err(format!(
                "line {}: `{}` where a dataset's opening `-1` should be; not a UFF file?",
                l.line,
                line.trim()
            ));
        }
        opened = false;
        let head = line.trim();
        let start = l.line;
        let number = head.split_whitespace().next().unwrap_or("");
        match number {
            "58" | "58b" => {
                let f = dataset58(&mut l, head, start)?;
                if keep(f.func) {
                    functions.push(f);
                } else {
                    others.push(f.describe());
                }
            }
            _ => {
                // another dataset: skipped to its closing -1
                others.push(format!("dataset {number}"));
                loop {
                    match l.next_line() {
                        Some(x) if x.trim() == "-1" => break,
                        Some(_) => {}
                        None => {
                            return Err(format!(
                                "line {start}: dataset {number} is not closed by `-1`; the file \
                                 is truncated"
                            ))
                        }
                    }
                }
            }
        }
    }
    Ok((functions, others))
}

/// `channel k of n` of ID line 3, as Reverso writes it.
fn channel_of(f: &Function) -> Option<(usize, usize)> {
    if f.id2 != "reverso" {
        return None;
    }
    let rest = f.id3.strip_prefix("channel ")?;
    let (k, n) = rest.split_once(" of ")?;
    Some((k.trim().parse().ok()?, n.trim().parse().ok()?))
}

/// A file Reverso wrote says in each dataset which channel of how many it is: all of them must
/// be there, in order — a copy cut between two datasets is refused, not read as fewer channels.
fn complete(functions: &[Function]) -> Result<(), String> {
    // files written one after the other into one (cat a.uff b.uff) hold several whole runs of
    // channels 1 … n; each must be whole
    let mut expect: Option<(usize, usize)> = None;
    for f in functions {
        let Some((k, n)) = channel_of(f) else {
            return Ok(());
        };
        let fits = match expect {
            Some((want, total)) if want <= total => k == want && n == total,
            _ => k == 1 && n >= 1,
        };
        if !fits {
            return Err(format!(
                "line {}: the time response `{}` says it is `{}`, but the dataset before it {}: \
                 channels are missing (the file is truncated, or its datasets were edited); \
                 copy it again",
                f.line,
                f.id1,
                f.id3,
                match expect {
                    Some((want, total)) if want <= total => {
                        format!("left channel {want} of {total} to come")
                    }
                    _ => "ended a whole set of channels".to_string(),
                }
            ));
        }
        expect = Some((k + 1, n));
    }
    match expect {
        Some((want, total)) if want <= total => {
            let last = functions.last().map_or(0, |f| f.line);
            Err(format!(
                "the file ends after channel {} of {total} (the dataset at line {last} says \
                 `{}`): it is truncated; copy it again",
                want - 1,
                functions.last().map_or("", |f| f.id3.as_str())
            ))
        }
        _ => Ok(()),
    }
}

/// Reads a UFF file of `size` bytes from `r` (module header).
pub fn read_stream(r: &mut dyn Read, size: u64, _opts: &ReadOptions) -> Result<Signals, String> {
    let bytes = super::read_whole(r, size)?;
    let (functions, others) = datasets(&bytes, |f| f == 1)?;
    let ends_whole = bytes.last() == Some(&b'\n');
    drop(bytes);
    complete(&functions)?;
    // Reverso ends every line: a file of its own without the last line break is cut short
    if !ends_whole && !functions.is_empty() && functions.iter().all(|f| channel_of(f).is_some()) {
        return Err(format!(
            "the file ends without the line break of its last line (byte {size}): it is cut \
             short; copy it again"
        ));
    }
    let traces = functions
        .into_iter()
        .map(trace_of)
        .collect::<Result<Vec<_>, _>>()?;
    signals_of(traces, &others)
}

/// The FRF matrix of a UFF file's FRFs (function type 4: one dataset per response and drive,
/// even abscissa in Hz from 0, complex or real): responses and drives keyed by their node and
/// direction, in the order first met, named as Reverso writes them (`H <response>/<drive>` in
/// ID line 1, where that names every response and drive one way) or `node:direction`. The
/// last line is taken as the Nyquist frequency (fs = 2 · f_max) unless `fs` is given, when
/// lines up to fs/2 the file does not hold are zero.
pub fn read_frf(bytes: &[u8], fs: Option<f64>) -> Result<crate::fdomain::Frf, String> {
    use crate::linalg::C64;
    let (fns, others) = datasets(bytes, |f| f == 4)?;
    let Some(first) = fns.first() else {
        return Err(format!(
            "the file holds no FRF (dataset 58, function type 4){}",
            if others.is_empty() {
                String::new()
            } else {
                format!("; it holds {}", others.join(", "))
            }
        ));
    };
    let n = first.values.len() / if first.complex { 2 } else { 1 };
    for f in &fns {
        let points = f.values.len() / if f.complex { 2 } else { 1 };
        if !f.even {
            return Err(format!(
                "line {}: the FRF `{}` has an uneven abscissa; export it at an even line spacing",
                f.line, f.id1
            ));
        }
        if points != n
            || ((f.step - first.step) / first.step).abs() > 1e-6
            || f.start != first.start
        {
            return Err(format!(
                "line {}: the FRF `{}` has {points} lines from {} Hz at {} Hz but `{}` (line {}) \
                 {n} from {} Hz at {} Hz; the FRFs of one matrix share their lines",
                f.line, f.id1, f.start, f.step, first.id1, first.line, first.start, first.step
            ));
        }
    }
    let df = first.step;
    if !(df.is_finite() && df > 0.0) || first.start.abs() > 1e-6 * df || n < 2 {
        return Err(format!(
            "line {}: the FRF `{}` runs from {} Hz at {} Hz over {n} lines; Reverso's FRFs run \
             from 0 Hz at an even spacing over at least two lines",
            first.line, first.id1, first.start, df
        ));
    }
    let nfft = match fs {
        None => 2 * (n - 1),
        Some(fs) => {
            let k = (fs / df).round();
            if (k * df - fs).abs() > 1e-6 * fs || k < 2.0 || (n as f64) > k / 2.0 + 1.0 {
                return Err(format!(
                    "fs {fs} Hz is not a whole number of the FRF's line spacing {df} Hz at \
                     least twice its {n} lines; give the rate the FRF was measured at"
                ));
            }
            k as usize
        }
    };
    let mut rsp: Vec<(i64, i64)> = Vec::new();
    let mut drv: Vec<(i64, i64)> = Vec::new();
    for f in &fns {
        if !rsp.contains(&(f.node, f.dir)) {
            rsp.push((f.node, f.dir));
        }
        if !drv.contains(&(f.ref_node, f.ref_dir)) {
            drv.push((f.ref_node, f.ref_dir));
        }
    }
    let (p, m) = (rsp.len(), drv.len());
    let nf = nfft / 2 + 1;
    crate::budget::check(
        "the FRF matrix",
        (nf as u128) * (p * m) as u128 * 16,
        &format!(
            "{nf} lines of {p} × {m}: give the rate it was measured at (fs), or raise --max-memory"
        ),
    )?;
    let mut h = vec![C64::new(0.0, 0.0); nf * p * m];
    let mut seen = vec![None::<usize>; p * m];
    // names from `H <response>/<drive>`, kept only when they name every node one way
    let mut rsp_names: Vec<Option<String>> = vec![None; p];
    let mut drv_names: Vec<Option<String>> = vec![None; m];
    let mut named = true;
    for f in &fns {
        let j = rsp.iter().position(|r| *r == (f.node, f.dir)).unwrap_or(0);
        let i = drv
            .iter()
            .position(|d| *d == (f.ref_node, f.ref_dir))
            .unwrap_or(0);
        if let Some(other) = seen[j * m + i] {
            return Err(format!(
                "line {}: the FRF `{}` repeats response {}:{} and drive {}:{} of the FRF at line \
                 {other}; a matrix holds each pair once",
                f.line, f.id1, f.node, f.dir, f.ref_node, f.ref_dir
            ));
        }
        seen[j * m + i] = Some(f.line);
        for k in 0..n {
            h[(k * p + j) * m + i] = if f.complex {
                C64::new(f.values[2 * k], f.values[2 * k + 1])
            } else {
                C64::new(f.values[k], 0.0)
            };
        }
        match f.id1.strip_prefix("H ").and_then(|r| r.split_once('/')) {
            Some((r, d)) => {
                for (slot, name) in [(&mut rsp_names[j], r), (&mut drv_names[i], d)] {
                    match slot {
                        Some(s) if s != name => named = false,
                        Some(_) => {}
                        None => *slot = Some(name.to_string()),
                    }
                }
            }
            None => named = false,
        }
    }
    if let Some(gap) = seen.iter().position(Option::is_none) {
        let ((rn, rd), (dn, dd)) = (rsp[gap / m], drv[gap % m]);
        return Err(format!(
            "the file has no FRF of response {rn}:{rd} to drive {dn}:{dd}; a matrix needs one \
             for every response and drive ({p} × {m})"
        ));
    }
    let names = |v: Vec<Option<String>>, keys: &[(i64, i64)]| -> Vec<String> {
        let named_all = named && v.iter().all(Option::is_some);
        let mut out: Vec<String> = Vec::with_capacity(keys.len());
        for (k, (node, dir)) in keys.iter().enumerate() {
            let name = match (&v[k], named_all) {
                (Some(s), true) => s.clone(),
                _ => format!("{node}:{dir}"),
            };
            out.push(name);
        }
        out
    };
    let (outputs, inputs) = (names(rsp_names, &rsp), names(drv_names, &drv));
    // the spacing has six written digits (E13.5): a rate within 1e-5 of a whole number of Hz
    // is that number
    let rate = fs.unwrap_or_else(|| {
        let f = nfft as f64 * df;
        if (f - f.round()).abs() < 1e-5 * f {
            f.round()
        } else {
            f
        }
    });
    crate::fdomain::Frf::from_lines(rate, nfft, inputs, outputs, h).map_err(|e| e.to_string())
}

/// The auto spectra and PSDs of a UFF file (function types 2 and 9; real, or complex with a
/// zero imaginary part) as one spectrum: a channel each, named by ID line 1 (or
/// `node:direction`) with its ordinate unit, all at the same lines.
pub fn read_spectrum(bytes: &[u8]) -> Result<crate::dsp::Spectrum, String> {
    let (fns, others) = datasets(bytes, |f| f == 2 || f == 9)?;
    let Some(first) = fns.first() else {
        return Err(format!(
            "the file holds no auto spectrum or PSD (dataset 58, function type 2 or 9){}",
            if others.is_empty() {
                String::new()
            } else {
                format!("; it holds {}", others.join(", "))
            }
        ));
    };
    let per = |f: &Function| if f.complex { 2 } else { 1 };
    let n = first.values.len() / per(first);
    let mut names: Vec<String> = Vec::with_capacity(fns.len());
    let mut values = Vec::with_capacity(fns.len() * n);
    for f in &fns {
        let points = f.values.len() / per(f);
        if !f.even
            || points != n
            || ((f.step - first.step) / first.step).abs() > 1e-6
            || f.start != first.start
        {
            return Err(format!(
                "line {}: the spectrum `{}` has {points} {} lines from {} Hz at {} Hz but `{}` \
                 (line {}) {n} from {} Hz at {} Hz; the channels of one spectrum share even lines",
                f.line,
                f.id1,
                if f.even { "even" } else { "uneven" },
                f.start,
                f.step,
                first.id1,
                first.line,
                first.start,
                first.step
            ));
        }
        for k in 0..n {
            let (re, im) = if f.complex {
                (f.values[2 * k], f.values[2 * k + 1])
            } else {
                (f.values[k], 0.0)
            };
            if im.abs() > 1e-9 * re.abs() + f64::MIN_POSITIVE {
                return Err(format!(
                    "line {}: the spectrum `{}` is complex at line {k} ({re} + {im}i); an auto \
                     spectrum is real",
                    f.line, f.id1
                ));
            }
            values.push(re);
        }
        let base = if f.id1.is_empty() || f.id1.eq_ignore_ascii_case("NONE") {
            format!("{}:{}", f.node, f.dir)
        } else {
            f.id1.clone()
        };
        let mut name = base.clone();
        let mut k = 2;
        while names.contains(&name) {
            name = format!("{base}_{k}");
            k += 1;
        }
        names.push(name);
    }
    if !(first.step.is_finite() && first.step > 0.0) {
        return Err(format!(
            "line {}: the spectrum `{}` has a line spacing of {} Hz",
            first.line, first.id1, first.step
        ));
    }
    Ok(crate::dsp::Spectrum {
        f: (0..n)
            .map(|k| first.start + k as f64 * first.step)
            .collect(),
        units: fns.iter().map(|f| f.unit.clone()).collect(),
        names,
        values,
        segments: 0,
    })
}

/// Dataset 58 from its first line `head` (at `start`).
fn dataset58(l: &mut Lines<'_>, head: &str, start: usize) -> Result<Function, String> {
    let binary = head.starts_with("58b");
    // 58b: byte order, float format, ASCII lines, bytes
    let (big, bytes) = if binary {
        let order: u32 = field(head, 1, "the byte order", start)?;
        let fp: u32 = field(head, 2, "the floating-point format", start)?;
        let nb: usize = field(head, 4, "the count of binary bytes", start)?;
        if fp != 2 {
            return Err(format!(
                "line {start}: floating-point format {fp}; only IEEE 754 (2) is read"
            ));
        }
        if order != 1 && order != 2 {
            return Err(format!(
                "line {start}: byte order {order}; 1 (little endian) or 2 (big endian) expected"
            ));
        }
        (order == 2, nb)
    } else {
        (false, 0)
    };
    let id1 = l.need("ID line 1")?.trim().to_string();
    let id2 = l.need("ID line 2")?.trim().to_string();
    let id3 = l.need("ID line 3")?.trim().to_string();
    for k in 4..=5 {
        l.need(&format!("ID line {k}"))?;
    }
    let dof_at = l.line + 1;
    let dof = l.need("the DOF line")?;
    let func: u32 = field(dof, 0, "the function type", dof_at)?;
    // Format(2(I5,I10),2(1X,10A1,I10,I4)): the response node in columns 37–46, its direction
    // in 47–50 (the whitespace-separated fields where a writer spaced them otherwise)
    let fixed = |a: usize, b: usize, token: usize| -> i64 {
        columns(dof, a, b)
            .parse()
            .ok()
            .or_else(|| {
                dof.split_whitespace()
                    .nth(token)
                    .and_then(|t| t.parse().ok())
            })
            .unwrap_or(0)
    };
    let (node, dir) = (fixed(41, 51, 5), fixed(51, 55, 6));
    let (ref_node, ref_dir) = (fixed(66, 76, 8), fixed(76, 80, 9));
    let form_at = l.line + 1;
    let form = l.need("the data form line")?;
    let ord: u32 = field(form, 0, "the ordinate data type", form_at)?;
    let n: usize = field(form, 1, "the number of points", form_at)?;
    let even: u32 = field(form, 2, "the abscissa spacing", form_at)?;
    let x0: f64 = form
        .split_whitespace()
        .nth(3)
        .and_then(real)
        .ok_or_else(|| format!("line {form_at}: the abscissa minimum (field 4) is missing"))?;
    let inc: f64 = form
        .split_whitespace()
        .nth(4)
        .and_then(real)
        .ok_or_else(|| format!("line {form_at}: the abscissa increment (field 5) is missing"))?;
    l.need("the abscissa characteristics")?;
    let unit = columns(l.need("the ordinate characteristics")?, 47, 67);
    l.need("the denominator characteristics")?;
    l.need("the z-axis characteristics")?;
    let complex = matches!(ord, 5 | 6);
    let width = match ord {
        2 | 5 => 4,
        4 | 6 => 8,
        _ => {
            return Err(format!(
                "line {form_at}: ordinate data type {ord}; 2, 4 (real single, double) or 5, 6 \
                 (complex) expected"
            ))
        }
    };
    // values per point: the abscissa of an uneven one, the ordinate's parts
    let per = usize::from(even == 0) + if complex { 2 } else { 1 };
    let count = n
        .checked_mul(per)
        .ok_or_else(|| format!("line {form_at}: {n} points overflow"))?;
    let values: Vec<f64> = if binary {
        // an uneven abscissa of a double-precision set is single precision (the standard's
        // layout); Reverso reads even ones, whose data are all of one width
        if even == 0 {
            return Err(format!(
                "line {form_at}: a binary dataset with an uneven abscissa; export it with an \
                 even abscissa (a uniform rate)"
            ));
        }
        let want = count
            .checked_mul(width)
            .ok_or_else(|| format!("line {form_at}: {n} points overflow"))?;
        if bytes < want || bytes > l.bytes.len() - l.at {
            return Err(format!(
                "line {start}: the binary data claim {bytes} bytes; {n} points need {want} and \
                 the file holds {} more; it is truncated or corrupt",
                l.bytes.len() - l.at
            ));
        }
        let raw = &l.bytes[l.at..l.at + want];
        l.at += bytes;
        raw.chunks_exact(width)
            .map(|c| {
                let mut b = [0u8; 8];
                b[..width].copy_from_slice(c);
                if big {
                    b[..width].reverse();
                }
                if width == 4 {
                    f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64
                } else {
                    f64::from_le_bytes(b)
                }
            })
            .collect()
    } else {
        let mut v = Vec::new();
        v.try_reserve(count.min(l.bytes.len() / 2))
            .map_err(|_| format!("line {form_at}: cannot allocate {n} points"))?;
        while v.len() < count {
            let at = l.line + 1;
            let line = l.need("the data")?;
            if line.trim() == "-1" {
                return Err(format!(
                    "line {at}: the dataset of line {start} ends after {} of its {count} values",
                    v.len()
                ));
            }
            for t in line.split_whitespace() {
                v.push(real(t).ok_or_else(|| format!("line {at}: `{t}` is not a number"))?);
            }
        }
        v.truncate(count);
        v
    };
    // the closing -1 (a binary block may run straight into it)
    loop {
        let at = l.line + 1;
        match l.next_line() {
            Some(x) if x.trim() == "-1" || x.trim_start_matches(['\0', ' ']) == "-1" => break,
            Some(x) if x.trim().is_empty() => {}
            Some(x) if binary && x.trim_end().ends_with("-1") => break,
            Some(x) => {
                return Err(format!(
                    "line {at}: `{}` after the {count} values of the dataset of line {start}; \
                     the point count and the data disagree",
                    x.trim()
                ))
            }
            None => {
                return Err(format!(
                    "the dataset of line {start} is not closed by its `-1` line: the file ends \
                     after its {count} values, cut short (a copy or a write still in progress); \
                     copy it again"
                ))
            }
        }
    }
    Ok(Function {
        func,
        id1,
        id2,
        id3,
        unit: if unit.eq_ignore_ascii_case("NONE") {
            String::new()
        } else {
            unit
        },
        node,
        dir,
        ref_node,
        ref_dir,
        even: even != 0,
        start: x0,
        step: inc,
        complex,
        values,
        line: start,
    })
}

/// A time response (function type 1) as a trace: its step from the increment or its uneven
/// abscissa (checked uniform), its name from ID line 1 or its node and direction.
fn trace_of(f: Function) -> Result<Trace, String> {
    let (start, id1) = (f.line, &f.id1);
    if f.complex {
        return Err(format!(
            "line {start}: the time response `{id1}` is complex; Reverso's signals are real"
        ));
    }
    let (step, data) = if !f.even {
        let t: Vec<f64> = f.values.iter().step_by(2).copied().collect();
        let y: Vec<f64> = f.values.iter().skip(1).step_by(2).copied().collect();
        if t.len() < 2 {
            return Err(format!(
                "line {start}: the time response `{id1}` has fewer than two points"
            ));
        }
        let dt = (t[t.len() - 1] - t[0]) / (t.len() - 1) as f64;
        if let Some(k) = t
            .windows(2)
            .position(|w| ((w[1] - w[0]) - dt).abs() > 1e-6 * dt)
        {
            return Err(format!(
                "line {start}: the time response `{id1}` is not uniformly sampled (the step at \
                 point {k} is {:e} s against the mean {dt:e} s); resample it first",
                t[k + 1] - t[k]
            ));
        }
        (dt, y)
    } else {
        (f.step, f.values)
    };
    if !(step.is_finite() && step > 0.0) {
        return Err(format!(
            "line {start}: the time step {step} of `{id1}` is not a positive number"
        ));
    }
    let name = if id1.is_empty() || id1.eq_ignore_ascii_case("NONE") {
        format!("{}:{}", f.node, f.dir)
    } else {
        id1.clone()
    };
    Ok(Trace {
        name,
        unit: f.unit,
        step,
        data,
        line: start,
    })
}

/// What a file holds besides what was asked for: every item up to six, else each kind counted
/// with its first ("64 × FRF (function type 4), the first `H 1/1`").
fn listing(others: &[String]) -> String {
    if others.len() <= 6 {
        return others.join(", ");
    }
    // an item is "<kind> `<name>`" or "dataset <n>"
    let kind = |o: &str| o.split(" `").next().unwrap_or(o).to_string();
    let mut kinds: Vec<(String, usize, String)> = Vec::new();
    for o in others {
        let k = kind(o);
        match kinds.iter_mut().find(|(x, _, _)| *x == k) {
            Some(slot) => slot.1 += 1,
            None => kinds.push((k, 1, o.clone())),
        }
    }
    kinds
        .iter()
        .map(|(k, n, first)| {
            if *n == 1 {
                first.clone()
            } else {
                let bare = k
                    .strip_prefix("an ")
                    .or_else(|| k.strip_prefix("a "))
                    .unwrap_or(k);
                let name = first.strip_prefix(k.as_str()).unwrap_or("").trim();
                format!("{n} × {bare}, the first {name}")
            }
        })
        .collect::<Vec<_>>()
        .join(", ")
}

/// The time responses as one record: the same length and step.
fn signals_of(traces: Vec<Trace>, others: &[String]) -> Result<Signals, String> {
    let Some(first) = traces.first() else {
        return Err(if others.is_empty() {
            "the file holds no dataset".into()
        } else {
            let frf = others.iter().any(|o| o.contains("(function type 4)"));
            let psd = others
                .iter()
                .any(|o| o.contains("(function type 9)") || o.contains("(function type 2)"));
            format!(
                "the file holds no time response (dataset 58, function type 1) to read as \
                 signals; it holds {}{}{}",
                listing(others),
                if frf {
                    "; read its FRF matrix with invert::frf(path)"
                } else {
                    ""
                },
                if psd {
                    "; read its spectra with io::read_spectrum(path)"
                } else {
                    ""
                }
            )
        });
    };
    let (n, step) = (first.data.len(), first.step);
    for t in &traces[1..] {
        if t.data.len() != n || ((t.step - step) / step).abs() > 1e-6 {
            return Err(format!(
                "line {}: `{}` has {} points at a step of {:e} s but `{}` (line {}) {n} at {step:e} \
                 s; the channels of one record share both — write them to separate files",
                t.line,
                t.name,
                t.data.len(),
                t.step,
                first.name,
                first.line
            ));
        }
    }
    // six significant digits of step: a rate within 1e-5 of a whole number is that number
    let fs = {
        let f = 1.0 / step;
        let r = f.round();
        if r > 0.0 && ((f - r) / f).abs() < 1e-5 {
            r
        } else {
            f
        }
    };
    let mut names: Vec<String> = Vec::with_capacity(traces.len());
    for t in &traces {
        let mut name = t.name.clone();
        let mut k = 2;
        while names.contains(&name) {
            name = format!("{}_{k}", t.name);
            k += 1;
        }
        names.push(name);
    }
    let units = traces.iter().map(|t| t.unit.clone()).collect();
    let mut data = Vec::with_capacity(n * traces.len());
    for t in traces {
        data.extend(t.data);
    }
    Signals::from_channel_major(fs, names, units, data).map_err(|e| e.to_string())
}

/// `v` as a Fortran E field of `decimals` mantissa decimals (`-1.23456789012e+03`, a signed
/// exponent of at least two digits), right-aligned in `width` columns: E20.12 is (11, 20),
/// E13.5 (5, 13).
fn fortran_e(v: f64, decimals: usize, width: usize) -> String {
    let s = format!("{v:.decimals$e}");
    let (mant, exp) = s.split_once('e').unwrap_or((&s, "0"));
    let e: i32 = exp.parse().unwrap_or(0);
    let sign = if e < 0 { '-' } else { '+' };
    format!("{:>width$}", format!("{mant}e{sign}{:02}", e.abs()))
}

/// The ten records of a dataset 58 before its data (after the `-1` and `58` lines): ID line 1
/// `id`, the DOF line (function type, response and reference node), the data form, and the
/// abscissa, ordinate, denominator and z-axis characteristics (spec data type, label, unit).
struct Head<'a> {
    id: &'a str,
    /// ID line 3 ("NONE", or `channel k of n` for a time history's channel).
    id3: String,
    func: u32,
    rsp_node: usize,
    ref_node: usize,
    ord_type: u32,
    points: usize,
    start: f64,
    step: f64,
    abscissa: (u32, &'a str, &'a str),
    ordinate: (u32, &'a str),
    denominator: (u32, &'a str),
    /// Binary 58b: the bytes of data that follow the records.
    binary: Option<usize>,
}

impl Head<'_> {
    fn text(&self) -> String {
        let label = |s: &str| {
            if s.is_empty() {
                "NONE".to_string()
            } else {
                s.to_string()
            }
        };
        let axis = |ty: u32, name: &str, unit: &str| {
            format!(
                "{ty:>10}{:>5}{:>5}{:>5} {:<20} {:<20}\n",
                0,
                0,
                0,
                name,
                label(unit)
            )
        };
        let mut t = String::from("    -1\n");
        match self.binary {
            // Format(I6,1A1,I6,I6,I12,I12,I6,I6,I12,I12): little endian, IEEE 754, 11 lines
            Some(n) => t.push_str(&format!(
                "{:>6}b{:>6}{:>6}{:>12}{:>12}{:>6}{:>6}{:>12}{:>12}\n",
                58, 1, 2, 11, n, 0, 0, 0, 0
            )),
            None => t.push_str("    58\n"),
        }
        t.push_str(&format!("{}\nreverso\n{}\nNONE\nNONE\n", self.id, self.id3));
        // Format(2(I5,I10),2(1X,10A1,I10,I4)): function type and id, version, load case; the
        // response's entity, node and direction; the reference's
        t.push_str(&format!(
            "{:>5}{:>10}{:>5}{:>10} {:>10}{:>10}{:>4} {:>10}{:>10}{:>4}\n",
            self.func, self.rsp_node, 0, 0, "NONE", self.rsp_node, 0, "NONE", self.ref_node, 0
        ));
        t.push_str(&format!(
            "{:>10}{:>10}{:>10}{}{}{}\n",
            self.ord_type,
            self.points,
            1,
            fortran_e(self.start, 5, 13),
            fortran_e(self.step, 5, 13),
            fortran_e(0.0, 5, 13)
        ));
        t.push_str(&axis(self.abscissa.0, self.abscissa.1, self.abscissa.2));
        t.push_str(&axis(self.ordinate.0, "NONE", self.ordinate.1));
        t.push_str(&axis(self.denominator.0, "NONE", self.denominator.1));
        t.push_str(&axis(0, "NONE", ""));
        t
    }
}

/// `values` four to a line in E20.12, then the closing `-1`.
fn data_lines(w: &mut dyn Write, values: impl Iterator<Item = f64>) -> Result<(), WriteFailure> {
    let mut line = String::with_capacity(84 * 64);
    let mut k = 0;
    for v in values {
        line.push_str(&fortran_e(v, 11, 20));
        k += 1;
        if k % 4 == 0 {
            line.push('\n');
            if k % 256 == 0 {
                w.write_all(line.as_bytes())?;
                line.clear();
            }
        }
    }
    if k % 4 != 0 {
        line.push('\n');
    }
    line.push_str("    -1\n");
    w.write_all(line.as_bytes())?;
    Ok(())
}

/// `values` as little-endian IEEE doubles (the binary 58b data: bit for bit), then the closing
/// `-1` on a line of its own.
fn data_binary(w: &mut dyn Write, values: impl Iterator<Item = f64>) -> Result<(), WriteFailure> {
    let mut chunk = Vec::with_capacity(1 << 16);
    for v in values {
        chunk.extend_from_slice(&v.to_le_bytes());
        if chunk.len() >= 1 << 16 {
            w.write_all(&chunk)?;
            chunk.clear();
        }
    }
    w.write_all(&chunk)?;
    w.write_all(b"\n    -1\n")?;
    Ok(())
}

/// Writes the FRF matrix `frf` as one dataset 58 per response and drive: function type 4
/// (frequency response function), response node = response number, reference node = drive
/// number, complex double data — ASCII E20.12 real and imaginary parts, or with `binary` 58b
/// little-endian doubles (bit for bit) — frequency in Hz from 0 at the FRF's line spacing; ID
/// line 1 `H <response>/<drive>` — what modal software (ME'scope, Testlab) opens as the FRF
/// matrix.
pub fn write_frf(
    frf: &crate::fdomain::Frf,
    w: &mut dyn Write,
    binary: bool,
) -> Result<(), WriteFailure> {
    let (m, p) = (frf.inputs(), frf.outputs());
    for j in 0..p {
        for i in 0..m {
            let id = format!("H {}/{}", frf.outputs[j], frf.inputs[i]);
            if id.chars().count() > 80 {
                return Err(WriteFailure::Data(format!(
                    "`{id}` is longer than the 80 characters of a UFF ID line; shorten the \
                     channel names"
                )));
            }
            let head = Head {
                id: &id,
                id3: "NONE".into(),
                func: 4,
                rsp_node: j + 1,
                ref_node: i + 1,
                ord_type: 6,
                points: frf.lines(),
                start: frf.f.first().copied().unwrap_or(0.0),
                step: frf.df(),
                abscissa: (18, "Frequency", "Hz"),
                ordinate: (0, ""),
                denominator: (0, ""),
                binary: binary.then_some(frf.lines() * 16),
            };
            w.write_all(head.text().as_bytes())?;
            let values = (0..frf.lines()).flat_map(|k| {
                let h = frf.line(k)[j * m + i];
                [h.re, h.im]
            });
            if binary {
                data_binary(w, values)?;
            } else {
                data_lines(w, values)?;
            }
        }
    }
    Ok(())
}

/// Writes a spectrum as one ASCII dataset 58 per channel: function type 9 (power spectral
/// density), real double data (E20.12) at the spectrum's lines, frequency in Hz, the channel's
/// name as ID line 1 and its density unit as the ordinate's unit label.
pub fn write_spectrum(spec: &crate::dsp::Spectrum, w: &mut dyn Write) -> Result<(), WriteFailure> {
    let n = spec.f.len();
    let step = if n > 1 { spec.f[1] - spec.f[0] } else { 0.0 };
    for (c, (name, unit)) in spec.names.iter().zip(&spec.units).enumerate() {
        if unit.chars().count() > 20 || name.chars().count() > 80 {
            return Err(WriteFailure::Data(format!(
                "channel `{name}`: a name over the 80 characters of a UFF ID line or a unit \
                 `{unit}` over the 20 of its unit label"
            )));
        }
        let head = Head {
            id: name,
            id3: "NONE".into(),
            func: 9,
            rsp_node: c + 1,
            ref_node: 0,
            ord_type: 4,
            points: n,
            start: spec.f.first().copied().unwrap_or(0.0),
            step,
            abscissa: (18, "Frequency", "Hz"),
            ordinate: (13, unit),
            denominator: (0, ""),
            binary: None,
        };
        w.write_all(head.text().as_bytes())?;
        data_lines(w, spec.values[c * n..(c + 1) * n].iter().copied())?;
    }
    Ok(())
}

/// Writes `sig` as one dataset 58 per channel (module header): ASCII, or with `binary` 58b —
/// the records, then the samples as little-endian IEEE doubles (bit for bit), then `-1`.
pub fn write(sig: &Signals, w: &mut dyn Write, binary: bool) -> Result<(), WriteFailure> {
    let dt = 1.0 / sig.fs();
    for (i, (name, unit)) in sig.names().iter().zip(sig.units()).enumerate() {
        if unit.chars().count() > 20 {
            return Err(WriteFailure::Data(format!(
                "channel `{name}`: the unit `{unit}` is longer than the 20 characters a UFF 58 \
                 unit label holds"
            )));
        }
        if name.chars().count() > 80 {
            return Err(WriteFailure::Data(format!(
                "channel `{name}`: a name longer than the 80 characters of a UFF ID line"
            )));
        }
        let head = Head {
            id: name,
            id3: format!("channel {} of {}", i + 1, sig.channels()),
            func: 1,
            rsp_node: i + 1,
            ref_node: 0,
            ord_type: 4,
            points: sig.len(),
            start: 0.0,
            step: dt,
            abscissa: (17, "Time", "s"),
            ordinate: (1, unit),
            denominator: (0, ""),
            binary: binary.then_some(sig.len() * 8),
        };
        w.write_all(head.text().as_bytes())?;
        if binary {
            data_binary(w, sig.channel(i).iter().copied())?;
        } else {
            data_lines(w, sig.channel(i).iter().copied())?;
        }
    }
    Ok(())
}
