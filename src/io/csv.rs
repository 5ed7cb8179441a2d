//! CSV files: one column per channel, one row per sample.
//!
//! Layout read (and written):
//!
//! ```text
//! # any comment lines; a `# fs: 1024` line gives the sampling frequency in Hz
//! # samples: 2                     <- optional: the row count (Reverso writes it)
//! time,front_left,front_right        <- header row: channel names (a `time`/`t` column is optional)
//! s,mm,mm                            <- optional units row (a row in which no field is a number)
//! 0,0.125,-0.5
//! 0.0009765625,0.25,-0.25
//! ```
//!
//! The sampling frequency comes from, in order: the reader's explicit `fs` option, an `# fs:` comment
//! before the header, the time column. A time column must be uniformly spaced: every step within
//! 1e-6 (relative) of the mean step; an `fs` derived from it within 1e-9 of an integer is snapped to
//! that integer. `#` lines after the header are comments. Values are written in Rust's shortest
//! round-trip form, so a written file reads back bit for bit.
//!
//! A `# samples: N` line (Reverso writes one) makes the file checkable: it must then hold exactly
//! N data rows and end with a line break, so a copy cut short anywhere, even mid-number, is
//! refused.

use super::{ReadOptions, WriteFailure, WriteOptions};
use crate::signal::Signals;
use std::io::{BufRead, BufReader, Read, Write};

/// Relative tolerance on the spacing of a time column.
pub const TIME_TOLERANCE: f64 = 1e-6;

fn is_time_name(name: &str) -> Option<f64> {
    let n = name.trim().to_ascii_lowercase();
    match n.as_str() {
        "time" | "t" | "time_s" | "time [s]" | "time (s)" | "time[s]" | "time(s)" => Some(1.0),
        "time_ms" | "time [ms]" | "time (ms)" | "time[ms]" | "time(ms)" => Some(1e-3),
        _ => None,
    }
}

fn parse_fs_comment(text: &str) -> Option<Result<f64, String>> {
    let body = text.trim_start_matches('#').trim();
    let (key, value) = body.split_once([':', '='])?;
    if !key.trim().eq_ignore_ascii_case("fs") {
        return None;
    }
    let v = value.trim().trim_end_matches("Hz").trim();
    Some(
        v.parse::<f64>()
            .ok()
            .filter(|f| f.is_finite() && *f > 0.0)
            .ok_or_else(|| {
                format!(
                    "`# fs:` line has `{}`, not a positive number of Hz",
                    value.trim()
                )
            }),
    )
}

/// Reads CSV text. Errors name the line, the channel and the sample.
pub fn read<R: Read>(r: R, opts: &ReadOptions) -> Result<Signals, String> {
    read_sized(r, opts, None)
}

/// The size of a CSV stream: its lines (newlines, and a last line without one) and bytes —
/// what bounds its data rows, for `read_sized`.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Extent {
    /// Lines, a last line without a newline included.
    pub lines: usize,
    /// Bytes.
    pub bytes: u64,
}

impl Extent {
    /// At most this many rows of `columns` fields each: no more than the lines, and no more than
    /// the bytes allow (a row takes at least one character and one separator per field).
    pub fn rows(self, columns: usize) -> usize {
        let by_bytes = self.bytes / (2 * columns.max(1) as u64) + 1;
        self.lines
            .min(usize::try_from(by_bytes).unwrap_or(usize::MAX))
    }
}

/// Counts the lines and bytes of a CSV stream (one quick pass, nothing kept).
pub fn extent<R: Read>(mut r: R) -> std::io::Result<Extent> {
    let mut buf = vec![0u8; 1 << 20];
    let (mut lines, mut bytes, mut last) = (0usize, 0u64, b'\n');
    loop {
        let n = r.read(&mut buf)?;
        if n == 0 {
            break;
        }
        lines += buf[..n].iter().filter(|&&b| b == b'\n').count();
        bytes += n as u64;
        last = buf[n - 1];
    }
    Ok(Extent {
        lines: lines + usize::from(last != b'\n'),
        bytes,
    })
}

/// `read`, knowing the stream's `extent` (of the same bytes): the record is then allocated
/// once, at its final size, and filled as the rows are parsed — no second copy of the samples
/// at any time. Without it (or when the stream holds more), the columns grow as they fill.
pub fn read_sized<R: Read>(
    r: R,
    opts: &ReadOptions,
    extent: Option<Extent>,
) -> Result<Signals, String> {
    let last = std::rc::Rc::new(std::cell::Cell::new(None));
    let r = LastByte {
        inner: r,
        last: last.clone(),
    };
    let mut br = BufReader::with_capacity(1 << 16, r);
    let Preamble {
        header: header_text,
        header_line,
        fs: fs_comment,
        samples,
    } = preamble(&mut br)?;
    let delimiter = delimiter_of(&header_text);
    let mut rdr = csv::ReaderBuilder::new()
        .buffer_capacity(1 << 16)
        .has_headers(false)
        .flexible(true)
        .comment(Some(b'#'))
        .delimiter(delimiter)
        .from_reader(std::io::Cursor::new(header_text).chain(br));
    let mut rec = csv::ByteRecord::new();
    if !rdr
        .read_byte_record(&mut rec)
        .map_err(|e| csv_error(e, header_line))?
    {
        return Err("no header row".into());
    }
    // a first row of numbers is data, not names: its channels get the default names
    let numbers = rec.iter().all(|f| number(f, delimiter).is_some());
    let (mut names, time_col) = if numbers {
        (
            (0..rec.len()).map(crate::signal::default_name).collect(),
            None,
        )
    } else {
        header(&rec, header_line)?
    };
    let ncol = names.len();
    let nchan = ncol - usize::from(time_col.is_some());
    if nchan == 0 {
        return Err(format!(
            "the header (line {header_line}) names only the time column `{}`: there is no \
             channel to read",
            names[0]
        ));
    }
    let first = numbers.then(|| rec.clone());
    let shape = Shape {
        names: &names,
        time_col,
        header_line,
        delimiter,
    };
    let rows = extent.map(|e| e.rows(ncol));
    let (cols, time, mut units) = data_rows(&mut rdr, &shape, first, rows)?;
    let len = cols.len;
    if len == 0 {
        return Err(format!(
            "no samples: the file has a header (line {header_line}){} but no data rows",
            if units.iter().any(|u| !u.is_empty()) {
                " and a units row"
            } else {
                ""
            }
        ));
    }
    // A file that says how many rows it holds (Reverso writes `# samples:`) is complete only
    // with every row and its final line break: a copy cut short, or a file still being written,
    // is refused rather than read with rows or digits missing.
    if let Some((n, at)) = samples {
        if len != n {
            return Err(format!(
                "the file holds {len} data rows but its `# samples: {n}` line (line {at}) says \
                 {n}: it is {}; copy it again, or wait for its writer to finish",
                if len < n {
                    "truncated or still being written"
                } else {
                    "longer than written (rows appended?)"
                }
            ));
        }
        if last.get() != Some(b'\n') {
            return Err(format!(
                "the last row (sample {}) ends without a line break: the file is cut short \
                 (its last number may be incomplete); copy it again, or wait for its writer to \
                 finish",
                len.saturating_sub(1)
            ));
        }
    }
    let fs = sampling_frequency(opts.fs, fs_comment, time_col, time.as_ref(), &names)?;
    let mut ch_names = Vec::with_capacity(nchan);
    let mut ch_units = Vec::with_capacity(nchan);
    for c in 0..ncol {
        if time_col.is_some_and(|(tc, _)| tc == c) {
            continue;
        }
        ch_names.push(std::mem::take(&mut names[c]));
        ch_units.push(std::mem::take(&mut units[c]));
    }
    Signals::from_channel_major(fs, ch_names, ch_units, cols.finish()).map_err(super::signal_error)
}

/// The lines before the header row — blank lines and `#` comments, of which `# fs: <Hz>` gives
/// the sampling frequency — and the header row itself: (its bytes, its line number, the fs).
fn preamble<R: Read>(br: &mut BufReader<R>) -> Result<Preamble, String> {
    let mut raw = Vec::new();
    let mut line_no = 0usize;
    let mut fs_comment = None;
    let mut samples = None;
    let header_text;
    loop {
        raw.clear();
        let n = br.read_until(b'\n', &mut raw).map_err(|e| {
            format!(
                "read failed at line {}: {}",
                line_no + 1,
                super::os_message(&e)
            )
        })?;
        if n == 0 {
            return Err("no header row: the file holds no channel names (is it empty?)".into());
        }
        line_no += 1;
        control_chars(&raw, line_no)?;
        let text = std::str::from_utf8(&raw)
            .map_err(|_| format!("line {line_no} is not valid UTF-8 text"))?;
        let t = text.trim();
        if t.is_empty() {
            continue;
        }
        if t.starts_with('#') {
            if let Some(fs) = parse_fs_comment(t) {
                fs_comment = Some(fs.map_err(|m| format!("line {line_no}: {m}"))?);
            }
            if let Some(n) = parse_samples_comment(t) {
                samples = Some((n.map_err(|m| format!("line {line_no}: {m}"))?, line_no));
            }
            continue;
        }
        header_text = raw.clone();
        break;
    }
    Ok(Preamble {
        header: header_text,
        header_line: line_no,
        fs: fs_comment,
        samples,
    })
}

/// What comes before the header row.
struct Preamble {
    /// The header row's bytes.
    header: Vec<u8>,
    /// Its line number.
    header_line: usize,
    /// The `# fs:` line's rate.
    fs: Option<f64>,
    /// The `# samples:` line's row count, and its line.
    samples: Option<(usize, usize)>,
}

/// `# samples: N`, the row count Reverso writes: `None` for any other comment.
fn parse_samples_comment(text: &str) -> Option<Result<usize, String>> {
    let body = text.trim_start_matches('#').trim();
    let (key, value) = body.split_once([':', '='])?;
    if !key.trim().eq_ignore_ascii_case("samples") {
        return None;
    }
    Some(value.trim().parse::<usize>().map_err(|_| {
        format!(
            "`# samples:` line has `{}`, not a whole number of rows",
            value.trim()
        )
    }))
}

/// A reader that remembers the last byte it gave: whether a file ended with its line break.
struct LastByte<R> {
    inner: R,
    last: std::rc::Rc<std::cell::Cell<Option<u8>>>,
}

impl<R: Read> Read for LastByte<R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        if n > 0 {
            self.last.set(Some(buf[n - 1]));
        }
        Ok(n)
    }
}

/// A NUL or another control character (other than tab, CR and LF) is no CSV text: the error names
/// the line, the column and the byte.
fn control_chars(bytes: &[u8], line: usize) -> Result<(), String> {
    match bytes
        .iter()
        .position(|&b| (b < 0x20 && !matches!(b, b'\t' | b'\r' | b'\n')) || b == 0x7f)
    {
        None => Ok(()),
        Some(i) => Err(format!(
            "line {line}, column {} holds the control character 0x{:02x}{}: this is not CSV \
             text (a binary or damaged file named .csv?)",
            i + 1,
            bytes[i],
            if bytes[i] == 0 { " (NUL)" } else { "" }
        )),
    }
}

/// The field delimiter, from the header row: `,` if it has one, else `;` (spreadsheets of
/// locales with a decimal comma), else a tab, else `,` (a single column).
fn delimiter_of(header: &[u8]) -> u8 {
    let mut quoted = false;
    let (mut comma, mut semi, mut tab) = (0, 0, 0);
    for &b in header {
        match b {
            b'"' => quoted = !quoted,
            b',' if !quoted => comma += 1,
            b';' if !quoted => semi += 1,
            b'\t' if !quoted => tab += 1,
            _ => {}
        }
    }
    if comma > 0 {
        b','
    } else if semi > 0 {
        b';'
    } else if tab > 0 {
        b'\t'
    } else {
        b','
    }
}

/// A field as a number: plain, or with a decimal comma in a `;`-separated file ("1,5").
fn number(field: &[u8], delimiter: u8) -> Option<f64> {
    let s = std::str::from_utf8(field.trim_ascii()).ok()?;
    s.parse::<f64>().ok().or_else(|| {
        (delimiter == b';' && s.matches(',').count() == 1 && !s.contains('.'))
            .then(|| s.replace(',', ".").parse::<f64>().ok())
            .flatten()
    })
}

/// "malformed CSV at line N: …" (line numbers counted from the top of the file).
fn csv_error(e: csv::Error, header_line: usize) -> String {
    let at = e
        .position()
        .map(|p| format!(" at line {}", p.line() as usize + header_line - 1))
        .unwrap_or_default();
    format!("malformed CSV{at}: {e}")
}

/// A time column: its index and the factor from its unit to seconds.
type TimeColumn = Option<(usize, f64)>;

/// The channel names of the header row, and the time column if there is one.
fn header(rec: &csv::ByteRecord, header_line: usize) -> Result<(Vec<String>, TimeColumn), String> {
    let mut names = Vec::with_capacity(rec.len());
    for (i, f) in rec.iter().enumerate() {
        let s = std::str::from_utf8(f)
            .map_err(|_| format!("header line {header_line}: column {} is not UTF-8", i + 1))?;
        names.push(s.trim().to_string());
    }
    let time_cols: Vec<(usize, f64)> = names
        .iter()
        .enumerate()
        .filter_map(|(i, n)| is_time_name(n).map(|k| (i, k)))
        .collect();
    if time_cols.len() > 1 {
        return Err(format!(
            "header line {header_line}: more than one time column ({}); keep one",
            time_cols
                .iter()
                .map(|(i, _)| format!("`{}`", names[*i]))
                .collect::<Vec<_>>()
                .join(", ")
        ));
    }
    let time_col = time_cols.first().copied();
    for (i, n) in names.iter().enumerate() {
        if n.is_empty() {
            return Err(format!(
                "header line {header_line}: column {} has no name; every column needs a channel name",
                i + 1
            ));
        }
    }
    Ok((names, time_col))
}

/// What the header said: the column names, the time column (index, unit in seconds), the header's
/// line and the field delimiter.
struct Shape<'a> {
    names: &'a [String],
    time_col: TimeColumn,
    header_line: usize,
    delimiter: u8,
}

/// The channels' samples, channel-major with a stride: channel `c`'s first `len` samples at
/// `data[c · stride ..]`. Filled row by row; `finish` closes the gaps in place.
struct Record {
    data: Vec<f64>,
    channels: usize,
    stride: usize,
    len: usize,
}

impl Record {
    fn with_rows(channels: usize, rows: usize) -> Result<Record, String> {
        let mut r = Record {
            data: Vec::new(),
            channels,
            stride: 0,
            len: 0,
        };
        r.reserve(rows.max(1))?;
        Ok(r)
    }

    /// Makes room for `rows` rows in all (the budget checked first), keeping what is there.
    fn reserve(&mut self, rows: usize) -> Result<(), String> {
        crate::budget::check(
            "reading this CSV file",
            crate::budget::samples_bytes(self.channels, rows as u128, 1),
            &format!(
                "it has {} channels of up to {rows} rows; read a shorter file or raise --max-memory",
                self.channels
            ),
        )?;
        let mut data = vec![0.0; self.channels * rows];
        for c in 0..self.channels {
            let from = &self.data[c * self.stride..c * self.stride + self.len];
            data[c * rows..c * rows + self.len].copy_from_slice(from);
        }
        self.data = data;
        self.stride = rows;
        Ok(())
    }

    /// Room for one more row.
    fn room(&mut self) -> Result<(), String> {
        if self.len == self.stride {
            self.reserve((2 * self.stride).max(1024))?;
        }
        Ok(())
    }

    /// The samples channel-major without gaps: each channel moved down to `c · len` (never
    /// onto a channel not yet moved, as `c · len ≤ c · stride`), the rest given back.
    fn finish(mut self) -> Vec<f64> {
        for c in 1..self.channels {
            self.data
                .copy_within(c * self.stride..c * self.stride + self.len, c * self.len);
        }
        self.data.truncate(self.channels * self.len);
        self.data.shrink_to_fit();
        self.data
    }
}

/// A time column's samples, summed up as they stream by: enough to check its spacing without
/// keeping it (the first and last value, and the smallest and largest step with their samples).
struct TimeSteps {
    first: f64,
    last: f64,
    n: usize,
    min: (f64, usize),
    max: (f64, usize),
}

impl TimeSteps {
    fn new() -> TimeSteps {
        TimeSteps {
            first: 0.0,
            last: 0.0,
            n: 0,
            min: (f64::INFINITY, 0),
            max: (f64::NEG_INFINITY, 0),
        }
    }

    fn push(&mut self, t: f64) {
        if self.n == 0 {
            self.first = t;
        } else {
            let step = t - self.last;
            if step < self.min.0 {
                self.min = (step, self.n);
            }
            if step > self.max.0 {
                self.max = (step, self.n);
            }
        }
        self.last = t;
        self.n += 1;
    }
}

/// The data rows: the channels' samples, the time column's steps, and the units of an optional
/// units row (the first row, if none of its fields is a number).
type Rows = (Record, Option<TimeSteps>, Vec<String>);

fn data_rows<R: Read>(
    rdr: &mut csv::Reader<R>,
    shape: &Shape<'_>,
    first_row: Option<csv::ByteRecord>,
    rows: Option<usize>,
) -> Result<Rows, String> {
    let Shape {
        names,
        time_col,
        header_line,
        delimiter,
    } = *shape;
    let ncol = names.len();
    let tc = time_col.map(|(c, _)| c);
    let mut rec = csv::ByteRecord::new();
    let line_of = |rec: &csv::ByteRecord| {
        rec.position()
            .map_or(0, |p| p.line() as usize + header_line - 1)
    };
    let nchan = ncol - usize::from(tc.is_some());
    let mut out = Record::with_rows(nchan, rows.unwrap_or(1024))?;
    let mut time = tc.map(|_| TimeSteps::new());
    let mut units: Vec<String> = vec![String::new(); ncol];
    // a header row of numbers is the first data row (there are no names, so no units row)
    let mut first = first_row.is_none();
    let mut pending = first_row;
    loop {
        let line = match pending.take() {
            Some(r) => {
                rec = r;
                header_line
            }
            None => {
                if !rdr
                    .read_byte_record(&mut rec)
                    .map_err(|e| csv_error(e, header_line))?
                {
                    break;
                }
                line_of(&rec)
            }
        };
        if rec.len() == 1 && rec.get(0).is_some_and(|f| f.trim_ascii().is_empty()) {
            continue; // blank line
        }
        if rec.len() != ncol {
            // a damaged or binary line says so before its fields are counted
            control_chars(rec.as_slice(), line)?;
            return Err(format!(
                "line {line} has {} fields but the header (line {header_line}) has {ncol}",
                rec.len()
            ));
        }
        if first {
            first = false;
            let numeric = rec.iter().any(|f| number(f, delimiter).is_some());
            if !numeric {
                control_chars(rec.as_slice(), line)?;
                for (u, f) in units.iter_mut().zip(rec.iter()) {
                    let text = String::from_utf8_lossy(f.trim_ascii());
                    *u = if text == "-" {
                        String::new()
                    } else {
                        text.to_string()
                    };
                }
                continue;
            }
        }
        out.room()?;
        let mut ch = 0;
        for (c, f) in rec.iter().enumerate() {
            let Some(v) = number(f, delimiter) else {
                control_chars(rec.as_slice(), line)?;
                return Err(format!(
                    "line {line}, column {} (`{}`): `{}` is not a number",
                    c + 1,
                    names[c],
                    String::from_utf8_lossy(f)
                ));
            };
            if !v.is_finite() {
                return Err(format!(
                    "non-finite value `{}` in channel `{}` at line {line} (sample {}); \
                     every sample must be a finite number",
                    String::from_utf8_lossy(f),
                    names[c],
                    out.len
                ));
            }
            if Some(c) == tc {
                if let Some(t) = time.as_mut() {
                    t.push(v);
                }
            } else {
                out.data[ch * out.stride + out.len] = v;
                ch += 1;
            }
        }
        out.len += 1;
    }
    Ok((out, time, units))
}

/// The sampling frequency: the `fs` option, else the `# fs:` line and the time column (which
/// must agree when both are given).
fn sampling_frequency(
    given: Option<f64>,
    fs_comment: Option<f64>,
    time_col: TimeColumn,
    time: Option<&TimeSteps>,
    names: &[String],
) -> Result<f64, String> {
    Ok(match (given, fs_comment, time_col.zip(time)) {
        (Some(fs), _, _) => fs,
        (None, fs_c, Some(((tc, k), t))) => {
            let from_time = time_fs(t, k, &names[tc])?;
            match (fs_c, from_time) {
                (Some(fs), Some(ft)) => {
                    if ((fs - ft) / fs).abs() > TIME_TOLERANCE {
                        return Err(format!(
                            "the `# fs: {fs}` line disagrees with the time column, which gives {ft} Hz"
                        ));
                    }
                    fs
                }
                (Some(fs), None) => fs,
                (None, Some(ft)) => ft,
                (None, None) => {
                    return Err(
                        "the time column has fewer than two samples, so it gives no sampling \
                         frequency; add a `# fs: <Hz>` line"
                            .into(),
                    )
                }
            }
        }
        (None, Some(fs), None) => fs,
        (None, None, None) => {
            return Err(
                "no sampling frequency: add a `time` column, a `# fs: <Hz>` comment line before \
                 the header, or give the `fs` option when reading"
                    .into(),
            )
        }
    })
}

/// Sampling frequency from a time column (`scale` converts its unit to seconds), after checking
/// that it is uniformly spaced: its smallest and largest step both within `TIME_TOLERANCE` of
/// the mean step. `None` when there are fewer than two samples.
fn time_fs(t: &TimeSteps, scale: f64, name: &str) -> Result<Option<f64>, String> {
    if t.n < 2 {
        return Ok(None);
    }
    let mean = (t.last - t.first) / (t.n - 1) as f64;
    if mean <= 0.0 {
        return Err(format!(
            "time column `{name}` does not increase (from {} to {})",
            t.first, t.last
        ));
    }
    let off = |(step, _): (f64, usize)| ((step - mean) / mean).abs() > TIME_TOLERANCE;
    // of the two extremes that are off, the one earlier in the file
    let mut bad: Vec<(f64, usize)> = [t.min, t.max].into_iter().filter(|s| off(*s)).collect();
    bad.sort_by_key(|s| s.1);
    if let Some(&(step, i)) = bad.first() {
        return Err(format!(
            "time column `{name}` is not uniformly spaced: the step before sample {i} is {} s, \
             the mean step is {} s (tolerance {TIME_TOLERANCE} relative); resample the data \
             or give the sampling frequency with a `# fs:` line",
            crate::human::sig(step * scale, 7),
            crate::human::sig(mean * scale, 7)
        ));
    }
    Ok(Some(super::snap_fs(1.0 / (mean * scale))))
}

fn needs_quotes(s: &str) -> bool {
    s.starts_with('#')
        || s.starts_with(' ')
        || s.ends_with(' ')
        || s.contains([',', '"', '\n', '\r'])
}

fn field(s: &str) -> String {
    if needs_quotes(s) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}

/// Appends `v` in shortest round-trip form, in exponent notation for very large or small values.
pub fn push_f64(out: &mut String, v: f64) {
    use std::fmt::Write as _;
    let a = v.abs();
    if a != 0.0 && !(1e-5..1e16).contains(&a) {
        let _ = write!(out, "{v:e}");
    } else {
        let _ = write!(out, "{v}");
    }
}

/// Writes CSV text: `# fs:` line, header, units row when any unit is set, one row per sample.
pub fn write(sig: &Signals, w: &mut dyn Write, opts: &WriteOptions) -> Result<(), WriteFailure> {
    if opts.time_column {
        if let Some(n) = sig.names().iter().find(|n| is_time_name(n).is_some()) {
            return Err(WriteFailure::Data(format!(
                "channel `{n}` would be read back as the time column; rename it or write with \
                 #{{time: false}}"
            )));
        }
    }
    let mut line = String::with_capacity(64 + 24 * (sig.channels() + 1));
    line.push_str("# fs: ");
    push_f64(&mut line, sig.fs());
    line.push('\n');
    // the row count, so that a reader can tell a complete file from one cut short
    line.push_str(&format!("# samples: {}\n", sig.len()));
    let mut head: Vec<String> = Vec::new();
    if opts.time_column {
        head.push("time".into());
    }
    head.extend(sig.names().iter().map(|n| field(n)));
    line.push_str(&head.join(","));
    line.push('\n');
    if sig.units().iter().any(|u| !u.is_empty()) {
        let mut u: Vec<String> = Vec::new();
        if opts.time_column {
            u.push("s".into());
        }
        // An empty unit is written as `-`; a units row must hold no number.
        u.extend(sig.units().iter().map(|x| {
            if x.is_empty() || x.parse::<f64>().is_ok() {
                "-".to_string()
            } else {
                field(x)
            }
        }));
        line.push_str(&u.join(","));
        line.push('\n');
    }
    w.write_all(line.as_bytes())?;
    let chans: Vec<&[f64]> = sig.iter_channels().collect();
    // a long text file takes seconds (about 10 M values a second): progress per 64 Ki rows
    let (len, told) = (sig.len(), sig.len() * (chans.len() + 1) >= LONG_WRITE);
    for i in 0..len {
        if told && i % PROGRESS_ROWS == 0 {
            crate::progress::tell("CSV write (rows)", i, len);
        }
        line.clear();
        if opts.time_column {
            push_f64(&mut line, i as f64 / sig.fs());
        }
        for (k, c) in chans.iter().enumerate() {
            if k > 0 || opts.time_column {
                line.push(',');
            }
            push_f64(&mut line, c[i]);
        }
        line.push('\n');
        w.write_all(line.as_bytes())?;
    }
    if told {
        crate::progress::tell("CSV write (rows)", len, len);
    }
    Ok(())
}

/// Writes a spectrum as CSV text: a `# spectrum:` comment with the segment count, a header of
/// `frequency` and the channel names, a units row (`Hz` and the density units, e.g. `µε²/Hz`),
/// one row per frequency line, values in shortest round-trip form.
pub fn write_spectrum(spec: &crate::dsp::Spectrum, w: &mut dyn Write) -> Result<(), WriteFailure> {
    let nf = spec.f.len();
    let ch = spec.names.len();
    if spec.values.len() != ch * nf || spec.units.len() != ch {
        return Err(WriteFailure::Data(format!(
            "the spectrum holds {} values for {ch} channels × {nf} lines",
            spec.values.len()
        )));
    }
    let mut line = String::with_capacity(64 + 24 * (ch + 1));
    line.push_str(&format!(
        "# spectrum: Welch power spectral density, {} averaged segments\n",
        spec.segments
    ));
    let mut head = vec!["frequency".to_string()];
    head.extend(spec.names.iter().map(|n| field(n)));
    line.push_str(&head.join(","));
    line.push('\n');
    let mut units = vec!["Hz".to_string()];
    units.extend(spec.units.iter().map(|u| {
        if u.is_empty() || u.parse::<f64>().is_ok() {
            "-".to_string()
        } else {
            field(u)
        }
    }));
    line.push_str(&units.join(","));
    line.push('\n');
    w.write_all(line.as_bytes())?;
    for k in 0..nf {
        line.clear();
        push_f64(&mut line, spec.f[k]);
        for c in 0..ch {
            line.push(',');
            push_f64(&mut line, spec.values[c * nf + k]);
        }
        line.push('\n');
        w.write_all(line.as_bytes())?;
    }
    Ok(())
}

/// Values from which a CSV write tells its progress.
const LONG_WRITE: usize = 4_000_000;
/// Rows between two progress reports of a long CSV write.
const PROGRESS_ROWS: usize = 1 << 16;

#[cfg(test)]
mod tests {
    use super::*;

    fn rd(text: &str) -> Result<Signals, String> {
        read(text.as_bytes(), &ReadOptions::default())
    }

    #[test]
    fn long_writes_tell_their_progress_and_short_ones_do_not() {
        let seen = std::rc::Rc::new(std::cell::RefCell::new(Vec::new()));
        let to = seen.clone();
        let _g = crate::progress::install(std::rc::Rc::new(move |w: &str, d, t| {
            to.borrow_mut().push((w.to_string(), d, t))
        }));
        let short = Signals::from_channels(10.0, vec![vec![1.0; 100]], None).unwrap();
        write(&short, &mut std::io::sink(), &WriteOptions::default()).unwrap();
        assert!(seen.borrow().is_empty());
        // 2 channels and the time column: 4e6 values from 1 333 334 rows
        let rows = 1_333_334;
        let long = Signals::from_channels(10.0, vec![vec![0.5; rows]; 2], None).unwrap();
        write(&long, &mut std::io::sink(), &WriteOptions::default()).unwrap();
        let seen = seen.borrow();
        assert_eq!(seen.len(), rows.div_ceil(PROGRESS_ROWS) + 1);
        assert_eq!(seen[0], ("CSV write (rows)".to_string(), 0, rows));
        assert_eq!(seen.last().map(|x| (x.1, x.2)), Some((rows, rows)));
    }

    #[test]
    fn what_is_not_plain_comma_separated_text_is_read_right_or_refused() {
        // `;` with decimal commas (a spreadsheet of a decimal-comma locale), and tabs
        let s = rd("# fs: 2\nleft;right\nmm;N\n1,5;-2\n3;4,25\n").unwrap();
        assert_eq!(s.names(), &["left", "right"]);
        assert_eq!(s.units(), &["mm", "N"]);
        assert_eq!(s.channel(0), &[1.5, 3.0]);
        assert_eq!(s.channel(1), &[-2.0, 4.25]);
        let s = rd("time\tx\ty\n0\t1\t2\n0.5\t3\t4\n").unwrap();
        assert_eq!((s.fs(), s.channel(1)), (2.0, &[2.0, 4.0][..]));
        // a first row of numbers is data with the default names, not a header
        let s = read(
            "1,2\n3,4\n".as_bytes(),
            &ReadOptions {
                fs: Some(10.0),
                ..Default::default()
            },
        )
        .unwrap();
        assert_eq!(s.names(), &["ch1", "ch2"]);
        assert_eq!(s.channel(0), &[1.0, 3.0]);
        // NUL bytes are no units row, and no header
        let e = rd("# fs: 1\na,b\n\0\0\0,\0\0\n1,2\n").unwrap_err();
        assert!(
            e.contains("line 3, column 1 holds the control character 0x00 (NUL)"),
            "{e}"
        );
        // a NUL line among the data, of any field count
        for text in [
            "# fs: 1\na,b\n1,2\n\0\0\0\0\n",
            "# fs: 1\na,b\n1,2\n3,\x07\n",
        ] {
            let e = rd(text).unwrap_err();
            assert!(
                e.starts_with("line 4, column ") && e.contains("control character"),
                "{e}"
            );
        }
        let e = rd("\0\0\0\0\n").unwrap_err();
        assert!(
            e.contains("line 1, column 1 holds the control character 0x00"),
            "{e}"
        );
        // no channel, no sample
        let e = rd("time\n0\n0.1\n").unwrap_err();
        assert!(e.contains("names only the time column `time`"), "{e}");
        let e = rd("# fs: 1\na,b\nmm,N\n").unwrap_err();
        assert!(
            e.contains("no samples") && e.contains("and a units row"),
            "{e}"
        );
    }

    #[test]
    fn reads_time_units_and_comments() {
        let s = rd(
            "# from a logger\n# fs: 4\ntime,a,b\ns,mm,N\n0,1,2\n0.25,3,4\n# mid comment\n0.5,5,6\n",
        )
        .unwrap();
        assert_eq!(s.fs(), 4.0);
        assert_eq!(s.names(), &["a", "b"]);
        assert_eq!(s.units(), &["mm", "N"]);
        assert_eq!(s.channel(1), &[2.0, 4.0, 6.0]);
    }

    #[test]
    fn fs_from_time_column_snaps_to_integer() {
        let s = rd("t,x\n0,1\n0.001,2\n0.002,3\n").unwrap();
        assert_eq!(s.fs(), 1000.0);
        let s = rd("time_ms,x\n0,1\n2,2\n4,3\n").unwrap();
        assert_eq!(s.fs(), 500.0);
    }

    #[test]
    fn errors_name_line_channel_and_sample() {
        assert_eq!(
            rd("# fs: 10\na,b\n1,2\n3,NaN\n").unwrap_err(),
            "non-finite value `NaN` in channel `b` at line 4 (sample 1); every sample must be a finite number"
        );
        assert_eq!(
            rd("# fs: 10\na,b\n1,2\n3\n").unwrap_err(),
            "line 4 has 1 fields but the header (line 2) has 2"
        );
        assert_eq!(
            rd("# fs: 10\na,b\n1,2\n3,x1\n").unwrap_err(),
            "line 4, column 2 (`b`): `x1` is not a number"
        );
        assert!(rd("a,b\n1,2\n")
            .unwrap_err()
            .starts_with("no sampling frequency"));
        assert!(rd("time,a\n0,1\n0.1,1\n0.3,1\n")
            .unwrap_err()
            .contains("not uniformly spaced"));
        assert!(rd("").unwrap_err().starts_with("no header row"));
        assert!(rd("# fs: abc\na\n1\n")
            .unwrap_err()
            .contains("not a positive number"));
        assert!(rd("# fs: 5\na,a\n1,2\n")
            .unwrap_err()
            .contains("used twice"));
    }

    #[test]
    fn the_record_is_the_same_whatever_the_rows_expected_and_is_sized_once() {
        // 3 channels and a time column, 3000 rows, comments and a blank line among them
        let mut text = String::from("# fs: 100\ntime,a,b,c\ns,mm,N,-\n");
        for i in 0..3000 {
            if i == 1500 {
                text.push_str("# halfway\n\n");
            }
            text.push_str(&format!(
                "{},{},{},{}\n",
                i as f64 / 100.0,
                i,
                -(i as f64),
                i % 7
            ));
        }
        let e = extent(text.as_bytes()).unwrap();
        assert_eq!(e.lines, 3000 + 3 + 2);
        assert_eq!(e.bytes, text.len() as u64);
        let o = ReadOptions::default();
        let grown = read(text.as_bytes(), &o).unwrap();
        assert_eq!(grown.shape(), "3 channels × 3000 samples at 100 Hz");
        assert_eq!(grown.channel(1)[2999], -2999.0);
        assert_eq!(grown.channel(2)[13], 6.0);
        assert_eq!(grown.data().len(), 9000);
        for ext in [
            e,
            Extent {
                lines: 10,
                bytes: e.bytes,
            },
            Extent { lines: 1, bytes: 4 },
        ] {
            let s = read_sized(text.as_bytes(), &o, Some(ext)).unwrap();
            assert_eq!(s.data(), grown.data(), "{ext:?}");
            assert_eq!(s.units(), grown.units());
        }
        // the rows expected: no more than the lines, nor than the bytes hold rows of the fields
        let blank = Extent {
            lines: 1_000_000,
            bytes: 1_000_000,
        };
        assert_eq!(blank.rows(64), 1_000_000 / 128 + 1);
        assert_eq!(blank.rows(1), 500_001);
        assert_eq!(
            Extent {
                lines: 12,
                bytes: 1 << 40
            }
            .rows(4),
            12
        );
        // a last line without a newline is a line
        assert_eq!(extent(&b"a\n1\n2"[..]).unwrap().lines, 3);
        assert_eq!(extent(&b""[..]).unwrap().lines, 0);
    }

    #[test]
    fn a_time_column_is_checked_as_it_streams_by() {
        // the step that is off is named by its sample, the first of two that are off first
        let e = rd("time,a\n0,1\n0.1,1\n0.2,1\n0.35,1\n0.4,1\n").unwrap_err();
        assert!(
            e.contains("the step before sample 3 is 0.1500000 s, the mean step is 0.1000000 s"),
            "{e}"
        );
        let e = rd("time,a\n0,1\n0.02,1\n0.2,1\n0.3,1\n0.4,1\n").unwrap_err();
        assert!(
            e.contains("the step before sample 1 is 0.02000000 s"),
            "{e}"
        );
        assert!(rd("time,a\n1,1\n0,1\n")
            .unwrap_err()
            .contains("does not increase"));
        // one sample gives no fs; a step within the tolerance is uniform
        assert!(rd("time,a\n0,1\n")
            .unwrap_err()
            .contains("fewer than two samples"));
        assert_eq!(
            rd("time,a\n0,1\n0.0010000001,2\n0.002,3\n").unwrap().fs(),
            1000.0
        );
    }

    #[test]
    fn round_trip_is_bit_exact() {
        let vals: Vec<f64> = (0..200)
            .map(|i| ((i as f64) * 0.7311).sin() * 10f64.powi(i % 40 - 20))
            .collect();
        let s = Signals::from_channel_major(
            1024.0,
            vec!["left, front".into(), "b\"q".into()],
            vec!["mm".into(), String::new()],
            vals.iter().chain(vals.iter().rev()).copied().collect(),
        )
        .unwrap();
        let mut out = Vec::new();
        write(&s, &mut out, &WriteOptions::default()).unwrap();
        let back = read(&out[..], &ReadOptions::default()).unwrap();
        assert_eq!(back.data(), s.data());
        assert_eq!(back.names(), s.names());
        assert_eq!(back.units(), s.units());
        assert_eq!(back.fs(), 1024.0);
        // a non-integer fs survives through the `# fs:` line
        let s2 = s.with_units(vec![String::new(); 2]).unwrap();
        let s2 = Signals::from_channel_major(
            1000.0 / 3.0,
            s2.names().to_vec(),
            s2.units().to_vec(),
            s2.data().to_vec(),
        )
        .unwrap();
        let mut out = Vec::new();
        write(&s2, &mut out, &WriteOptions::default()).unwrap();
        let back = read(&out[..], &ReadOptions::default()).unwrap();
        assert_eq!(back.fs(), 1000.0 / 3.0);
        assert_eq!(back.data(), s2.data());
    }
}
