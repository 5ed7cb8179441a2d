//! MATLAB MAT-files of level 5 — the v5, v6 and v7 formats (v7's zlib-compressed elements
//! included); not v7.3, which is HDF5, and not level 4 (MathWorks, "MAT-File Format", 2019).
//!
//! A file is a 128-byte header (text, subsystem offset, version 0x0100, the endian mark `IM`)
//! and data elements, each an 8-byte tag (type, byte count) or a small element (count ≤ 4 in the
//! tag's upper half, data in its lower 4 bytes), padded to 8 bytes. A variable is a miMATRIX
//! element: array flags (class), dimensions, name, then its parts — real and imaginary data of
//! any numeric type for a numeric array, UTF-8/16 or 8/16-bit codes for a char array, one
//! miMATRIX per cell of a cell array, field names and one miMATRIX per field of a struct.
//!
//! **Reading into `Signals`.** The variable (`variable`, or the file's one numeric matrix or
//! struct with a `data` field) gives the samples: a numeric matrix of N rows × C columns is C
//! channels of N samples (a vector one channel), any numeric type converted to f64; a struct's
//! `data` field likewise, with its `fs`, `names` and `units` fields (cell arrays of strings or a
//! char matrix) and, without `fs`, a `time` (or `t`) vector. The sampling frequency comes from
//! the option `fs`, the struct's `fs`, its time vector, a scalar variable `fs` of the file or a
//! time vector `t` / `time` of the file beside the data — a time vector checked uniform to 1e-6
//! of its step. Complex, sparse, logical-only, object and empty data are refused with what was
//! found. Every count is checked against the bytes that hold it before anything is allocated.
//!
//! **Writing.** One struct `signals` with fields `data` (N × C double), `fs`, `names` and
//! `units` (1 × C cell arrays of char) — what the reader reads back, and what `load` gives a
//! MATLAB user as `signals.data` — uncompressed, little-endian.

use super::{ReadOptions, WriteFailure};
use crate::signal::Signals;
use std::io::{Read, Write};

// data types (MAT-File Format, table 1-1)
const MI_INT8: u32 = 1;
const MI_UINT8: u32 = 2;
const MI_INT16: u32 = 3;
const MI_UINT16: u32 = 4;
const MI_INT32: u32 = 5;
const MI_UINT32: u32 = 6;
const MI_SINGLE: u32 = 7;
const MI_DOUBLE: u32 = 9;
const MI_INT64: u32 = 12;
const MI_UINT64: u32 = 13;
const MI_MATRIX: u32 = 14;
const MI_COMPRESSED: u32 = 15;
const MI_UTF8: u32 = 16;
const MI_UTF16: u32 = 17;
const MI_UTF32: u32 = 18;

// array classes (table 1-3)
const MX_CELL: u8 = 1;
const MX_STRUCT: u8 = 2;
const MX_CHAR: u8 = 4;

/// The name of array class `c`.
fn class_name(c: u8) -> &'static str {
    match c {
        1 => "cell array",
        2 => "struct",
        3 => "object",
        4 => "char array",
        5 => "sparse matrix",
        6 => "double",
        7 => "single",
        8 => "int8",
        9 => "uint8",
        10 => "int16",
        11 => "uint16",
        12 => "int32",
        13 => "uint32",
        14 => "int64",
        15 => "uint64",
        16 => "function handle",
        17 => "opaque object",
        _ => "unknown class",
    }
}

/// A parsed array.
#[derive(Debug, Clone, PartialEq)]
enum Value {
    /// Real numeric data, column-major, of class `class`.
    Numeric {
        class: u8,
        dims: Vec<usize>,
        re: Vec<f64>,
        logical: bool,
    },
    /// A char array: its rows.
    Char { dims: Vec<usize>, rows: Vec<String> },
    /// A cell array, column-major.
    Cell { dims: Vec<usize>, items: Vec<Value> },
    /// A struct array: per element, its fields' values in `fields` order.
    Struct {
        dims: Vec<usize>,
        fields: Vec<String>,
        items: Vec<Vec<Value>>,
    },
    /// Something a signal cannot be made of (complex, sparse, object …), with what it is.
    Other { what: String },
}

impl Value {
    fn describe(&self) -> String {
        let dims = |d: &[usize]| {
            d.iter()
                .map(|x| x.to_string())
                .collect::<Vec<_>>()
                .join("×")
        };
        match self {
            Value::Numeric {
                class,
                dims: d,
                logical,
                ..
            } => format!(
                "{} {}",
                dims(d),
                if *logical {
                    "logical"
                } else {
                    class_name(*class)
                }
            ),
            Value::Char { dims: d, .. } => format!("{} char", dims(d)),
            Value::Cell { dims: d, .. } => format!("{} cell", dims(d)),
            Value::Struct { dims: d, .. } => format!("{} struct", dims(d)),
            Value::Other { what } => what.clone(),
        }
    }

    /// The value of field `name` of a 1 × 1 struct.
    fn field(&self, name: &str) -> Option<&Value> {
        match self {
            Value::Struct { fields, items, .. } if items.len() == 1 => fields
                .iter()
                .position(|f| f.eq_ignore_ascii_case(name))
                .map(|i| &items[0][i]),
            _ => None,
        }
    }

    /// The strings of a cell array of char arrays, or the rows of a char matrix.
    fn strings(&self) -> Option<Vec<String>> {
        match self {
            Value::Char { rows, .. } => {
                Some(rows.iter().map(|r| r.trim_end().to_string()).collect())
            }
            Value::Cell { items, .. } => items
                .iter()
                .map(|v| match v {
                    Value::Char { rows, .. } if rows.len() <= 1 => {
                        Some(rows.first().cloned().unwrap_or_default())
                    }
                    _ => None,
                })
                .collect(),
            _ => None,
        }
    }

    /// A real scalar.
    fn scalar(&self) -> Option<f64> {
        match self {
            Value::Numeric { re, .. } if re.len() == 1 => Some(re[0]),
            _ => None,
        }
    }

    /// A real vector (one row or one column).
    fn vector(&self) -> Option<&[f64]> {
        match self {
            Value::Numeric { dims, re, .. }
                if dims.len() == 2 && (dims[0] == 1 || dims[1] == 1) =>
            {
                Some(re)
            }
            _ => None,
        }
    }
}

/// The bytes of a file (or of an inflated element) with the file's byte order, read with
/// bounds checks; `base` is where `bytes` start in the file (for messages).
struct Cursor<'a> {
    bytes: &'a [u8],
    at: usize,
    big: bool,
    base: usize,
    /// Where the element being parsed lies, for messages ("in compressed element at byte …").
    within: &'a str,
}

impl<'a> Cursor<'a> {
    fn place(&self) -> String {
        format!("byte {}{}", self.base + self.at, self.within)
    }
    fn fail<T>(&self, what: impl std::fmt::Display) -> Result<T, String> {
        Err(format!("{}: {what}", self.place()))
    }
    fn take(&mut self, n: usize) -> Result<&'a [u8], String> {
        if n > self.bytes.len() - self.at {
            return self.fail(format!(
                "{n} bytes are needed but the {} end after {}; the file is truncated or \
                 corrupt",
                if self.within.is_empty() {
                    "file"
                } else {
                    "element"
                },
                self.bytes.len() - self.at
            ));
        }
        let s = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }
    fn u32(&mut self) -> Result<u32, String> {
        let b: [u8; 4] = self.take(4)?.try_into().map_err(|_| String::new())?;
        Ok(if self.big {
            u32::from_be_bytes(b)
        } else {
            u32::from_le_bytes(b)
        })
    }
    fn done(&self) -> bool {
        self.at >= self.bytes.len()
    }

    /// A cursor over `data`, an element's data that this cursor returned.
    fn inner(&self, data: &'a [u8]) -> Cursor<'a> {
        let start = data.as_ptr() as usize - self.bytes.as_ptr() as usize;
        Cursor {
            bytes: data,
            at: 0,
            big: self.big,
            base: self.base + start,
            within: self.within,
        }
    }

    /// The next element's tag: (type, byte count, its data).
    fn element(&mut self) -> Result<(u32, &'a [u8]), String> {
        let first = self.u32()?;
        if first >> 16 != 0 {
            // a small element: count in the upper half, data in the next 4 bytes
            let (ty, n) = (first & 0xffff, (first >> 16) as usize);
            let data = self.take(4)?;
            if n > 4 {
                return self.fail(format!(
                    "a small data element claims {n} bytes; at most 4 fit"
                ));
            }
            return Ok((ty, &data[..n]));
        }
        let n = self.u32()? as usize;
        let data = self.take(n)?;
        // padding to 8 bytes (not after a compressed element, whose count is exact)
        if first != MI_COMPRESSED {
            let pad = (8 - n % 8) % 8;
            let pad = pad.min(self.bytes.len() - self.at);
            self.at += pad;
        }
        Ok((first, data))
    }
}

/// Bytes per value of numeric data type `ty`.
fn width(ty: u32) -> Option<usize> {
    match ty {
        MI_INT8 | MI_UINT8 | MI_UTF8 => Some(1),
        MI_INT16 | MI_UINT16 | MI_UTF16 => Some(2),
        MI_INT32 | MI_UINT32 | MI_SINGLE | MI_UTF32 => Some(4),
        MI_DOUBLE | MI_INT64 | MI_UINT64 => Some(8),
        _ => None,
    }
}

/// The values of numeric data `data` of type `ty`, as f64.
fn numbers(ty: u32, data: &[u8], big: bool) -> Option<Vec<f64>> {
    let w = width(ty)?;
    let get = |c: &[u8]| -> f64 {
        let mut b = [0u8; 8];
        b[..w].copy_from_slice(c);
        if big {
            b[..w].reverse();
        }
        match ty {
            MI_INT8 => b[0] as i8 as f64,
            MI_UINT8 | MI_UTF8 => b[0] as f64,
            MI_INT16 => i16::from_le_bytes([b[0], b[1]]) as f64,
            MI_UINT16 | MI_UTF16 => u16::from_le_bytes([b[0], b[1]]) as f64,
            MI_INT32 => i32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            MI_UINT32 | MI_UTF32 => u32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            MI_SINGLE => f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64,
            MI_DOUBLE => f64::from_le_bytes(b),
            MI_INT64 => i64::from_le_bytes(b) as f64,
            _ => u64::from_le_bytes(b) as f64,
        }
    };
    Some(data.chunks_exact(w).map(get).collect())
}

/// The most nested levels of cells and structs read (a corrupt file could nest without end).
const MAX_DEPTH: usize = 32;

/// Parses the data of a miMATRIX element: (name, value).
fn matrix(c: &mut Cursor<'_>, depth: usize) -> Result<(String, Value), String> {
    if depth > MAX_DEPTH {
        return c.fail(format!(
            "cells and structs nest deeper than {MAX_DEPTH} levels"
        ));
    }
    if c.done() {
        // an empty miMATRIX: MATLAB writes one for an empty cell or field
        return Ok((
            String::new(),
            Value::Numeric {
                class: 6,
                dims: vec![0, 0],
                re: Vec::new(),
                logical: false,
            },
        ));
    }
    let (ty, flags) = c.element()?;
    if ty != MI_UINT32 || flags.len() != 8 {
        return c.fail("an array's flags (8 bytes of miUINT32) are missing");
    }
    let f0 = if c.big {
        u32::from_be_bytes([flags[0], flags[1], flags[2], flags[3]])
    } else {
        u32::from_le_bytes([flags[0], flags[1], flags[2], flags[3]])
    };
    let class = (f0 & 0xff) as u8;
    let complex = f0 & 0x0800 != 0;
    let logical = f0 & 0x0200 != 0;
    let (ty, dd) = c.element()?;
    if ty != MI_INT32 || dd.is_empty() || dd.len() % 4 != 0 {
        return c.fail("an array's dimensions (miINT32) are missing");
    }
    let mut dims = Vec::new();
    for v in numbers(MI_INT32, dd, c.big).unwrap_or_default() {
        if v < 0.0 {
            return c.fail(format!("a dimension is negative ({v})"));
        }
        dims.push(v as usize);
    }
    let count = dims
        .iter()
        .try_fold(1usize, |a, &d| a.checked_mul(d))
        .ok_or_else(|| format!("{}: the dimensions {dims:?} overflow", c.place()))?;
    let (ty, nm) = c.element()?;
    if ty != MI_INT8 && ty != MI_UTF8 {
        return c.fail("an array's name (miINT8) is missing");
    }
    let name = String::from_utf8_lossy(nm)
        .trim_end_matches('\0')
        .to_string();
    let dims_text = dims
        .iter()
        .map(|d| d.to_string())
        .collect::<Vec<_>>()
        .join("×");
    let value = match class {
        MX_CELL => {
            let mut items = Vec::new();
            for _ in 0..count {
                let (ty, data) = c.element()?;
                if ty != MI_MATRIX {
                    return c.fail("a cell of a cell array is not an array");
                }
                items.push(matrix(&mut c.inner(data), depth + 1)?.1);
            }
            Value::Cell { dims, items }
        }
        MX_STRUCT => {
            let (ty, len) = c.element()?;
            let len = numbers(ty, len, c.big)
                .and_then(|v| v.first().copied())
                .filter(|l| (1.0..=4096.0).contains(l))
                .ok_or_else(|| format!("{}: a struct's field name length is missing", c.place()))?
                as usize;
            let (_, names) = c.element()?;
            if names.len() % len != 0 {
                return c.fail("a struct's field names do not fill their length");
            }
            let fields: Vec<String> = names
                .chunks(len)
                .map(|n| {
                    String::from_utf8_lossy(n)
                        .trim_end_matches('\0')
                        .to_string()
                })
                .collect();
            let mut items = Vec::new();
            // a struct without fields holds nothing however many elements it claims
            let elements = if fields.is_empty() { 0 } else { count };
            for _ in 0..elements {
                let mut one = Vec::with_capacity(fields.len());
                for _ in &fields {
                    let (ty, data) = c.element()?;
                    if ty != MI_MATRIX {
                        return c.fail("a struct's field is not an array");
                    }
                    one.push(matrix(&mut c.inner(data), depth + 1)?.1);
                }
                items.push(one);
            }
            Value::Struct {
                dims,
                fields,
                items,
            }
        }
        MX_CHAR => {
            let (ty, data) = c.element()?;
            let codes: Vec<u32> = match ty {
                MI_UTF8 => String::from_utf8_lossy(data)
                    .chars()
                    .map(|ch| ch as u32)
                    .collect(),
                MI_UTF16 | MI_UINT16 | MI_INT16 => {
                    let units: Vec<u16> = numbers(MI_UINT16, data, c.big)
                        .unwrap_or_default()
                        .into_iter()
                        .map(|v| v as u16)
                        .collect();
                    if units.len() == count {
                        // one code unit per char (MATLAB's chars are UTF-16 code units)
                        units.iter().map(|&u| u as u32).collect()
                    } else {
                        String::from_utf16_lossy(&units)
                            .chars()
                            .map(|ch| ch as u32)
                            .collect()
                    }
                }
                _ => numbers(ty, data, c.big)
                    .unwrap_or_default()
                    .into_iter()
                    .map(|v| v as u32)
                    .collect(),
            };
            let (r, cols) = (
                dims.first().copied().unwrap_or(0),
                dims.get(1).copied().unwrap_or(0),
            );
            if dims.len() == 2 && r == 1 && codes.len() != count {
                // one row whose chars are not one code unit each (UTF-8 beyond the BMP)
                Value::Char {
                    dims,
                    rows: vec![codes
                        .iter()
                        .map(|&u| char::from_u32(u).unwrap_or('\u{fffd}'))
                        .collect()],
                }
            } else if codes.len() != count || dims.len() != 2 {
                Value::Other {
                    what: format!("{dims_text} char array of {} chars", codes.len()),
                }
            } else {
                // column-major: row i is codes[i], codes[i + r], …
                let rows = (0..r)
                    .map(|i| {
                        (0..cols)
                            .map(|j| char::from_u32(codes[i + j * r]).unwrap_or('\u{fffd}'))
                            .collect::<String>()
                    })
                    .collect();
                Value::Char { dims, rows }
            }
        }
        6..=15 => {
            let (ty, data) = c.element()?;
            // the values as f64 beside the bytes that hold them (the file, or an inflated
            // element): an int8 array takes 8 × its bytes
            let values = (data.len() / width(ty).unwrap_or(8).max(1)) as u128 * 8;
            if let Err(m) = crate::budget::check(
                &format!("decoding the values of `{name}`"),
                values + c.bytes.len() as u128,
                "read a smaller file or raise --max-memory",
            ) {
                return c.fail(m);
            }
            let Some(re) = numbers(ty, data, c.big) else {
                return c.fail(format!(
                    "the {} array `{name}` holds data of type {ty}, which is not numeric",
                    class_name(class)
                ));
            };
            if re.len() != count {
                return c.fail(format!(
                    "the {dims_text} array `{name}` holds {} values, not {count}",
                    re.len()
                ));
            }
            if complex {
                Value::Other {
                    what: format!("{dims_text} complex {}", class_name(class)),
                }
            } else {
                Value::Numeric {
                    class,
                    dims,
                    re,
                    logical,
                }
            }
        }
        other => Value::Other {
            what: format!("{dims_text} {}", class_name(other)),
        },
    };
    Ok((name, value))
}

/// The variables of a MAT-file, in file order.
fn variables(bytes: &[u8]) -> Result<Vec<(String, Value)>, String> {
    if bytes.len() < 128 {
        return Err(format!(
            "{} bytes are no MAT-file (its header alone takes 128)",
            bytes.len()
        ));
    }
    let text = String::from_utf8_lossy(&bytes[..116]);
    let mark = &bytes[126..128];
    let big = match mark {
        b"IM" => false,
        b"MI" => true,
        _ => {
            return Err(if bytes[..4].contains(&0) {
                "this is not a level-5 MAT-file (no `IM` mark at byte 126): a MATLAB v4 file? \
                 Save it again with save(..., '-v7')"
                    .into()
            } else {
                "no `IM` mark at byte 126: not a MAT-file".into()
            })
        }
    };
    let version = if big {
        u16::from_be_bytes([bytes[124], bytes[125]])
    } else {
        u16::from_le_bytes([bytes[124], bytes[125]])
    };
    if version == 0x0200 || text.contains("MATLAB 7.3") {
        return Err(
            "this is a MATLAB v7.3 MAT-file (HDF5), which Reverso does not read; save it with \
             save(..., '-v7') in MATLAB (or scipy.io.savemat) and read that"
                .into(),
        );
    }
    if version != 0x0100 {
        return Err(format!(
            "byte 124: MAT-file version {version:#06x}; only level 5 (0x0100) is read"
        ));
    }
    let mut c = Cursor {
        bytes,
        at: 128,
        big,
        base: 0,
        within: "",
    };
    let mut out = Vec::new();
    while !c.done() {
        let start = c.at;
        let (ty, data) = c.element()?;
        match ty {
            MI_MATRIX => out.push(matrix(&mut c.inner(data), 0)?),
            MI_COMPRESSED => {
                let inflated = inflate(data, start, big)?;
                let within =
                    format!(" of the element inflated from the compressed one at byte {start}");
                let mut ic = Cursor {
                    bytes: &inflated,
                    at: 0,
                    big,
                    base: 0,
                    within: &within,
                };
                let (ity, idata) = ic.element()?;
                if ity != MI_MATRIX {
                    continue;
                }
                out.push(matrix(&mut ic.inner(idata), 0)?);
            }
            // anything else at the top (subsystem data, padding) holds no variable
            _ => {}
        }
    }
    Ok(out)
}

/// The zlib stream of a compressed element, inflated: its first 8 bytes (the inner tag) say how
/// many follow, checked against the memory budget (as samples, up to 8 bytes each) before they
/// are allocated; a stream that inflates to fewer is refused.
fn inflate(data: &[u8], at: usize, big: bool) -> Result<Vec<u8>, String> {
    let corrupt = |e: std::io::Error| {
        format!("byte {at}: the compressed element does not inflate ({e}); the file is corrupt")
    };
    let mut z = flate2::read::ZlibDecoder::new(data);
    let mut tag = [0u8; 8];
    z.read_exact(&mut tag).map_err(corrupt)?;
    let b = [tag[4], tag[5], tag[6], tag[7]];
    let n = u64::from(if big {
        u32::from_be_bytes(b)
    } else {
        u32::from_le_bytes(b)
    });
    crate::budget::check(
        "inflating a compressed MAT-file element",
        u128::from(n) * 8,
        "read a smaller file or raise --max-memory",
    )
    .map_err(|m| format!("byte {at}: {m}"))?;
    let mut out = Vec::new();
    out.try_reserve_exact(8 + n as usize)
        .map_err(|_| format!("byte {at}: cannot allocate {n} bytes for a compressed element"))?;
    out.extend_from_slice(&tag);
    (&mut z).take(n).read_to_end(&mut out).map_err(corrupt)?;
    if (out.len() as u64) < 8 + n {
        return Err(format!(
            "byte {at}: the compressed element inflates to {} bytes but its tag claims {}; the \
             file is truncated or corrupt",
            out.len() - 8,
            n
        ));
    }
    Ok(out)
}

/// The shape of `v` as channels (samples, channels): a vector is one channel, an N × C matrix
/// C channels of N.
fn channels_of(v: &Value, name: &str) -> Result<(usize, usize), String> {
    match v {
        Value::Numeric { dims, re, .. } if dims.len() == 2 && !re.is_empty() => {
            let (r, c) = (dims[0], dims[1]);
            // column-major: channel j is re[j·r .. (j+1)·r]
            Ok(if r == 1 || c == 1 {
                (re.len(), 1)
            } else {
                (r, c)
            })
        }
        Value::Numeric { dims, re, .. } if re.is_empty() => Err(format!(
            "variable `{name}` is empty ({})",
            dims.iter()
                .map(|d| d.to_string())
                .collect::<Vec<_>>()
                .join("×")
        )),
        other => Err(format!(
            "variable `{name}` is a {}; signals are a real numeric matrix (rows: samples, \
             columns: channels) or a struct with a `data` field",
            other.describe()
        )),
    }
}

/// The samples of numeric `v` (or of a struct's `data` field), taken out of it (no copy).
fn take_samples(v: &mut Value) -> Vec<f64> {
    match v {
        Value::Numeric { re, .. } => std::mem::take(re),
        Value::Struct { fields, items, .. } if items.len() == 1 => fields
            .iter()
            .position(|f| f.eq_ignore_ascii_case("data"))
            .map_or_else(Vec::new, |i| take_samples(&mut items[0][i])),
        _ => Vec::new(),
    }
}

/// Reads a MAT-file of `size` bytes from `r` into signals (module header).
pub fn read_stream(r: &mut dyn Read, size: u64, opts: &ReadOptions) -> Result<Signals, String> {
    let bytes = super::read_whole(r, size)?;
    let mut vars = variables(&bytes)?;
    drop(bytes);
    let listing = || {
        vars.iter()
            .map(|(n, v)| format!("`{n}` ({})", v.describe()))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let aux = |n: &str| ["fs", "t", "time"].contains(&n.to_ascii_lowercase().as_str());
    let idx = match &opts.variable {
        Some(want) => vars.iter().position(|(n, _)| n == want).ok_or_else(|| {
            format!(
                "no variable `{want}` in the file; it holds {}",
                if vars.is_empty() {
                    "none".to_string()
                } else {
                    listing()
                }
            )
        })?,
        None => {
            let candidates: Vec<usize> = (0..vars.len())
                .filter(|&i| {
                    let (n, v) = (&vars[i].0, &vars[i].1);
                    !aux(n)
                        && match v {
                            Value::Numeric { re, .. } => re.len() > 1,
                            Value::Struct { .. } => v.field("data").is_some(),
                            _ => false,
                        }
                })
                .collect();
            match candidates.as_slice() {
                [one] => *one,
                [] => {
                    return Err(format!(
                        "no numeric matrix or struct with a `data` field in the file; it holds {}",
                        if vars.is_empty() {
                            "no variables".to_string()
                        } else {
                            listing()
                        }
                    ))
                }
                many => {
                    return Err(format!(
                        "the file holds {} variables that could be signals ({}); name one \
                         (#{{variable: \"{}\"}} in io::read, --variable on the command line)",
                        many.len(),
                        listing(),
                        vars[many[0]].0
                    ))
                }
            }
        }
    };
    let (name, value) = (&vars[idx].0, &vars[idx].1);
    let top = |n: &str| {
        vars.iter()
            .find(|(v, _)| v.eq_ignore_ascii_case(n))
            .map(|(_, v)| v)
    };
    let (data, fields) = match value {
        Value::Struct { .. } => match value.field("data") {
            Some(d) => (d, Some(value)),
            None => {
                return Err(format!(
                    "struct `{name}` has no `data` field; its fields are {}",
                    match value {
                        Value::Struct { fields, .. } => fields.join(", "),
                        _ => String::new(),
                    }
                ))
            }
        },
        v => (v, None),
    };
    let (n, c) = channels_of(data, name)?;
    let field = |f: &str| fields.and_then(|s| s.field(f));
    let time_of = |v: &Value, what: &str| -> Result<Option<f64>, String> {
        match v.vector() {
            Some(t) if t.len() == n => super::fs_of_time(t, what).map(Some),
            Some(t) => Err(format!(
                "{what} has {} samples but the data {n}; give the rate (#{{fs: ...}} in io::read, --fs on the command line)",
                t.len()
            )),
            None => Ok(None),
        }
    };
    let fs = match opts.fs {
        Some(f) => f,
        None => {
            let from_struct = match field("fs").and_then(Value::scalar) {
                Some(f) => Some(f),
                None => match field("time").or_else(|| field("t")) {
                    Some(t) => time_of(t, &format!("the time vector of struct `{name}`"))?,
                    None => None,
                },
            };
            let from_file = || -> Result<Option<f64>, String> {
                if let Some(f) = top("fs").and_then(Value::scalar) {
                    return Ok(Some(f));
                }
                match top("t").or_else(|| top("time")) {
                    Some(t) => time_of(t, "the file's time vector"),
                    None => Ok(None),
                }
            };
            match from_struct {
                Some(f) => f,
                None => from_file()?.ok_or_else(|| {
                    format!(
                        "variable `{name}` carries no sampling frequency (no `fs` or time vector \
                         in the file); give the rate (#{{fs: ...}} in io::read, --fs on the command line)"
                    )
                })?,
            }
        }
    };
    let names = match field("names").and_then(Value::strings) {
        Some(v) if v.len() == c => v,
        Some(v) => {
            return Err(format!(
                "struct `{name}` names {} channels but its data have {c}",
                v.len()
            ))
        }
        None if c == 1 => vec![name.clone()],
        None => (1..=c).map(|i| format!("{name}{i}")).collect(),
    };
    let units = match field("units").and_then(Value::strings) {
        Some(v) if v.len() == c => v,
        _ => vec![String::new(); c],
    };
    let name = name.clone();
    let samples = take_samples(&mut vars[idx].1);
    drop(vars);
    Signals::from_channel_major(fs, names, units, samples)
        .map_err(|e| format!("variable `{name}` ({n} samples × {c} channels): {e}"))
}

/// An element's tag and data, padded to 8 bytes.
fn put(out: &mut Vec<u8>, ty: u32, data: &[u8]) {
    out.extend_from_slice(&ty.to_le_bytes());
    out.extend_from_slice(&(data.len() as u32).to_le_bytes());
    out.extend_from_slice(data);
    out.resize(out.len() + (8 - data.len() % 8) % 8, 0);
}

/// The start of a miMATRIX element whose parts after the name take `body` bytes: its tag,
/// flags of `class`, dimensions and `name`.
fn array_head(class: u8, dims: &[usize], name: &str, body: usize) -> Result<Vec<u8>, WriteFailure> {
    let mut inner = Vec::with_capacity(64);
    let mut flags = [0u8; 8];
    flags[0] = class;
    put(&mut inner, MI_UINT32, &flags);
    let mut d = Vec::new();
    for &x in dims {
        let x = i32::try_from(x).map_err(|_| {
            WriteFailure::Data(format!(
                "a dimension of {x} does not fit a MAT-file (at most 2³¹ − 1)"
            ))
        })?;
        d.extend_from_slice(&x.to_le_bytes());
    }
    put(&mut inner, MI_INT32, &d);
    put(&mut inner, MI_INT8, name.as_bytes());
    let total = u32::try_from(inner.len() + body).map_err(|_| {
        WriteFailure::Data(
            "the data take more than 4 GiB, the most a level-5 MAT-file element holds; write \
             fewer samples per file (or RPC III)"
                .into(),
        )
    })?;
    let mut out = Vec::with_capacity(inner.len() + 8);
    out.extend_from_slice(&MI_MATRIX.to_le_bytes());
    out.extend_from_slice(&total.to_le_bytes());
    out.extend(inner);
    Ok(out)
}

/// A miMATRIX element: flags of `class`, dimensions, `name`, then `body`.
fn array(class: u8, dims: &[usize], name: &str, body: &[u8]) -> Result<Vec<u8>, WriteFailure> {
    let mut out = array_head(class, dims, name, body.len())?;
    out.extend_from_slice(body);
    Ok(out)
}

/// A 1 × C cell array of char rows.
fn cell_of(strings: &[String]) -> Result<Vec<u8>, WriteFailure> {
    let mut body = Vec::new();
    for s in strings {
        // UTF-8 text, one column per char (what scipy and MATLAB read back, µ included)
        let mut b = Vec::new();
        put(&mut b, MI_UTF8, s.as_bytes());
        body.extend(array(MX_CHAR, &[1, s.encode_utf16().count()], "", &b)?);
    }
    array(MX_CELL, &[1, strings.len()], "", &body)
}

/// Writes `sig` as the struct `signals` (module header). The samples are streamed to `w` as
/// they are encoded, never copied whole.
pub fn write(sig: &Signals, w: &mut dyn Write) -> Result<(), WriteFailure> {
    let mut header = format!(
        "MATLAB 5.0 MAT-file, Platform: reverso, Created by: reverso {}",
        env!("CARGO_PKG_VERSION")
    )
    .into_bytes();
    header.resize(116, b' ');
    header.extend_from_slice(&[0u8; 8]);
    header.extend_from_slice(&0x0100u16.to_le_bytes());
    header.extend_from_slice(b"IM");
    w.write_all(&header)?;
    // the fields before and after the samples, built small
    let mut before = Vec::new();
    // the field name length: a small element
    const LEN: usize = 8;
    before.extend_from_slice(&(MI_INT32 | (4 << 16)).to_le_bytes());
    before.extend_from_slice(&(LEN as u32).to_le_bytes());
    let mut names = Vec::new();
    for f in ["data", "fs", "names", "units"] {
        let mut b = f.as_bytes().to_vec();
        b.resize(LEN, 0);
        names.extend(b);
    }
    put(&mut before, MI_INT8, &names);
    // data: N × C double, column-major = the channels one after the other (8-byte values need
    // no padding)
    let bytes = sig.data().len() * 8;
    let samples_tag = {
        let n = u32::try_from(bytes).map_err(|_| {
            WriteFailure::Data(
                "the samples take more than 4 GiB, the most a level-5 MAT-file element holds; \
                 write fewer samples per file (or RPC III)"
                    .into(),
            )
        })?;
        let mut t = MI_DOUBLE.to_le_bytes().to_vec();
        t.extend_from_slice(&n.to_le_bytes());
        t
    };
    let data_head = array_head(6, &[sig.len(), sig.channels()], "", 8 + bytes)?;
    let mut after = Vec::new();
    let mut f = Vec::new();
    put(&mut f, MI_DOUBLE, &sig.fs().to_le_bytes());
    after.extend(array(6, &[1, 1], "", &f)?);
    after.extend(cell_of(sig.names())?);
    after.extend(cell_of(sig.units())?);
    let body = before.len() + data_head.len() + samples_tag.len() + bytes + after.len();
    w.write_all(&array_head(MX_STRUCT, &[1, 1], "signals", body)?)?;
    w.write_all(&before)?;
    w.write_all(&data_head)?;
    w.write_all(&samples_tag)?;
    let mut chunk = Vec::with_capacity(1 << 16);
    for block in sig.data().chunks(8192) {
        chunk.clear();
        for v in block {
            chunk.extend_from_slice(&v.to_le_bytes());
        }
        w.write_all(&chunk)?;
    }
    w.write_all(&after)?;
    Ok(())
}
