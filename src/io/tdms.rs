//! NI TDMS files (LabVIEW, DIAdem, NI-DAQmx logging): the segments, their metadata and raw data
//! (National Instruments, "TDMS File Format Internal Structure", file versions 4712 and 4713).
//!
//! A file is a chain of segments. Each opens with a 28-byte lead-in: the tag `TDSm`, the table
//! of contents (a bit mask, always little-endian: metadata, new object list, raw data,
//! interleaved, big-endian, DAQmx), the version, the offset of the next segment and of the raw
//! data, both counted from the end of the lead-in (the next-segment offset all ones when the
//! writer stopped before closing the segment — a crashed acquisition; the segment then runs to
//! the end of the file). The metadata lists objects by path (`/`, `/'group'`,
//! `/'group'/'channel'`, quotes doubled inside names), each with its raw-data index (type,
//! count; "none" or "as in the last segment") and its properties. An object list carries over
//! from segment to segment unless the new-object-list bit is set; a segment without metadata
//! repeats the last one's layout. The raw data are whole chunks, each the active channels'
//! values in list order — one channel after another, or value by value when interleaved.
//!
//! **Reading into `Signals`.** One group (`group`, or the file's only group with numeric
//! channels) gives the channels (`channels`, or every numeric one, in file order) with their
//! names and `unit_string`; NI linear and polynomial scales (`NI_Scaling_Status` "unscaled",
//! `NI_Scale[n]_…`, chained by their input source) are applied, as NI's readers do. fs comes
//! from the option `fs`, the channels' `wf_increment` (which must agree) or a time channel of
//! the group (named `time` or `t`, or of timestamp type) checked uniform. String, boolean-free
//! complex and timestamp channels are skipped and listed in the header. Root and group
//! properties go into the header. Every count is checked against the bytes that hold it before
//! anything is allocated; DAQmx raw data (scaler-described) are refused with what to do.
//!
//! No crate is used: the TDMS crates for Rust read raw bytes only or little-endian files only,
//! and a reader that checks every count against the file is what a lab's recorded data need.

use super::binary::{decode, span, Cursor, Num};
use super::ReadOptions;
use crate::signal::Signals;
use std::io::Read;

const TOC_META: u32 = 1 << 1;
const TOC_NEW_LIST: u32 = 1 << 2;
const TOC_RAW: u32 = 1 << 3;
const TOC_INTERLEAVED: u32 = 1 << 5;
const TOC_BIG: u32 = 1 << 6;
const TOC_DAQMX: u32 = 1 << 7;

const NO_DATA: u32 = 0xFFFF_FFFF;
const SAME_AS_BEFORE: u32 = 0;
const DAQMX_FORMAT: u32 = 0x6912_0000;
const DAQMX_DIGITAL: u32 = 0x6913_0000;

const TY_STRING: u32 = 0x20;
const TY_BOOL: u32 = 0x21;
const TY_TIMESTAMP: u32 = 0x44;

/// A raw data type: the numeric sample type, or None for the others (which are skipped).
fn numeric(ty: u32) -> Option<Num> {
    Some(match ty {
        1 => Num::I8,
        2 => Num::I16,
        3 => Num::I32,
        4 => Num::I64,
        5 => Num::U8,
        6 => Num::U16,
        7 => Num::U32,
        8 => Num::U64,
        9 | 0x19 => Num::F32,
        10 | 0x1A => Num::F64,
        TY_BOOL => Num::U8,
        _ => return None,
    })
}

/// Bytes per value of fixed-width type `ty` (strings have none); None for a type this reader
/// does not know.
fn width(ty: u32) -> Option<usize> {
    match ty {
        0 => Some(0),
        TY_TIMESTAMP => Some(16),
        0x08_000C => Some(8),
        0x10_000D => Some(16),
        _ => numeric(ty).map(Num::width),
    }
}

/// The name of data type `ty`, for messages.
fn type_name(ty: u32) -> String {
    match ty {
        TY_STRING => "strings".into(),
        TY_BOOL => "booleans".into(),
        TY_TIMESTAMP => "timestamps".into(),
        0x08_000C | 0x10_000D => "complex numbers".into(),
        0x0B => "extended floats".into(),
        _ => numeric(ty).map_or_else(|| format!("data type 0x{ty:x}"), |n| n.name().into()),
    }
}

/// A property value.
#[derive(Debug, Clone, PartialEq)]
enum Prop {
    Number(f64),
    Text(String),
    /// Seconds since 1904-01-01 00:00 UTC and positive fractions of 2⁻⁶⁴ s.
    Time(i64, u64),
    Complex,
}

impl Prop {
    fn number(&self) -> Option<f64> {
        match self {
            Prop::Number(v) => Some(*v),
            Prop::Text(t) => t.trim().parse().ok(),
            _ => None,
        }
    }
    fn text(&self) -> String {
        match self {
            Prop::Number(v) => crate::human::sig(*v, 12),
            Prop::Text(t) => t.clone(),
            Prop::Time(s, f) => timestamp(*s, *f),
            Prop::Complex => "(complex)".into(),
        }
    }
}

/// A TDMS timestamp as ISO 8601 UTC, to the microsecond.
fn timestamp(secs: i64, frac: u64) -> String {
    // 1904-01-01 is 24107 days before 1970-01-01
    let unix = secs.saturating_sub(24_107 * 86_400);
    let (days, s) = (unix.div_euclid(86_400), unix.rem_euclid(86_400));
    let (y, m, d) = super::civil_from_days(days);
    let micros = ((frac as f64) / 2f64.powi(64) * 1e6).floor() as u64;
    format!(
        "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{micros:06}Z",
        s / 3600,
        s / 60 % 60,
        s % 60
    )
}

/// A raw-data index: type, values per chunk, bytes per chunk.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Index {
    ty: u32,
    count: usize,
    bytes: usize,
}

/// Where one segment holds a channel's values: `chunks` chunks `chunk` bytes apart, in each
/// `count` values `step` bytes apart from byte `at` on.
#[derive(Debug, Clone, Copy)]
struct Run {
    at: usize,
    chunks: usize,
    chunk: usize,
    count: usize,
    step: usize,
    big: bool,
}

/// An object of the file (the root, a group or a channel).
#[derive(Debug, Default)]
struct Object {
    path: String,
    props: Vec<(String, Prop)>,
    /// The raw-data index of the last segment that gave one.
    index: Option<Index>,
    /// The data type of its raw data (the first index's).
    ty: Option<u32>,
    runs: Vec<Run>,
    values: usize,
}

impl Object {
    fn prop(&self, name: &str) -> Option<&Prop> {
        self.props.iter().find(|(k, _)| k == name).map(|(_, v)| v)
    }
    fn set(&mut self, name: String, v: Prop) {
        match self.props.iter_mut().find(|(k, _)| *k == name) {
            Some(slot) => slot.1 = v,
            None => self.props.push((name, v)),
        }
    }
}

/// The parts of an object path: none for the root, the group, or the group and the channel.
fn path_parts(path: &str) -> Result<Vec<String>, String> {
    if path == "/" {
        return Ok(Vec::new());
    }
    let mut parts = Vec::new();
    let mut rest = path;
    while !rest.is_empty() {
        let Some(r) = rest.strip_prefix("/'") else {
            return Err(format!(
                "object path `{path}` is not of the form /'group'/'channel'"
            ));
        };
        let mut name = String::new();
        let mut chars = r.char_indices().peekable();
        let mut end = None;
        while let Some((i, c)) = chars.next() {
            if c == '\'' {
                if chars.peek().is_some_and(|(_, c2)| *c2 == '\'') {
                    chars.next();
                    name.push('\'');
                } else {
                    end = Some(i + 1);
                    break;
                }
            } else {
                name.push(c);
            }
        }
        let Some(end) = end else {
            return Err(format!("object path `{path}` has an unclosed quote"));
        };
        parts.push(name);
        rest = &r[end..];
    }
    if parts.len() > 2 {
        return Err(format!(
            "object path `{path}` is nested deeper than group and channel"
        ));
    }
    Ok(parts)
}

/// A length-prefixed UTF-8 string.
fn string(c: &mut Cursor<'_>, what: &str) -> Result<String, String> {
    let n = c.u32(&format!("the length of {what}"))? as usize;
    let b = c.take(n, what)?;
    Ok(String::from_utf8_lossy(b).into_owned())
}

/// A property's value of type `ty`.
fn prop_value(c: &mut Cursor<'_>, ty: u32, name: &str) -> Result<Prop, String> {
    let what = format!("the value of property `{name}`");
    Ok(match ty {
        TY_STRING => Prop::Text(string(c, &what)?),
        TY_TIMESTAMP => {
            let frac = c.u64(&what)?;
            let secs = c.i64(&what)?;
            Prop::Time(secs, frac)
        }
        0x08_000C | 0x10_000D => {
            c.take(width(ty).unwrap_or(16), &what)?;
            Prop::Complex
        }
        _ => match numeric(ty) {
            Some(n) => Prop::Number(c.number(n, &what)?),
            None => {
                return Err(format!(
                    "byte {}: property `{name}` has data type 0x{ty:x}, which TDMS does not \
                     define; the file is corrupt",
                    c.at
                ))
            }
        },
    })
}

/// The parsed file: its objects, in the order of first appearance.
struct File {
    objects: Vec<Object>,
    /// Notes for the header (a segment cut short).
    notes: Vec<String>,
}

/// Parses every segment of `bytes`: the objects, their properties and where their values lie.
fn parse(bytes: &[u8]) -> Result<File, String> {
    let mut objects: Vec<Object> = Vec::new();
    let mut by_path: std::collections::HashMap<String, usize> = Default::default();
    // the active object list: object and its index in this segment (None: no data)
    let mut active: Vec<(usize, Option<Index>)> = Vec::new();
    let mut notes = Vec::new();
    let mut pos = 0usize;
    let mut segment = 0usize;
    while pos < bytes.len() {
        segment += 1;
        let mut c = Cursor::new(bytes, pos, bytes.len(), false);
        let tag = c.take(4, "a segment's tag").map_err(|e| {
            format!("{e} (segment {segment} starts at byte {pos} but the file ends there)")
        })?;
        if tag != b"TDSm" {
            if tag == b"TDSh" {
                return Err(
                    "this is a TDMS index file (.tdms_index); read the .tdms file beside it".into(),
                );
            }
            return Err(format!(
                "byte {pos}: segment {segment} does not start with `TDSm` (found {:?}); {}",
                String::from_utf8_lossy(tag),
                if segment == 1 {
                    "this is not a TDMS file"
                } else {
                    "the file is corrupt past this point (the last segment's offsets are wrong)"
                }
            ));
        }
        let toc = c.u32("the table of contents")?;
        let big = toc & TOC_BIG != 0;
        c.big = big;
        let version = c.u32("the version")?;
        if version != 4712 && version != 4713 {
            return Err(format!(
                "byte {}: segment {segment} has version {version}; TDMS files are 4712 or 4713 \
                 (the file is corrupt, or of a format this reader does not know)",
                pos + 8
            ));
        }
        let next = c.u64("the next segment's offset")?;
        let raw_offset = c.u64("the raw data offset")?;
        let start = pos + 28;
        let crashed = next == u64::MAX;
        let end = if crashed {
            bytes.len()
        } else {
            match usize::try_from(next)
                .ok()
                .and_then(|n| start.checked_add(n))
            {
                Some(e) if e <= bytes.len() => e,
                _ => {
                    return Err(format!(
                        "byte {}: segment {segment} says it ends at byte {} but the file has {} \
                         bytes; the file is truncated (copy it again from the acquisition \
                         system)",
                        pos + 12,
                        u128::from(next) + start as u128,
                        bytes.len()
                    ))
                }
            }
        };
        let raw_start = match usize::try_from(raw_offset)
            .ok()
            .and_then(|n| start.checked_add(n))
        {
            Some(r) if r <= end => r,
            _ => {
                return Err(format!(
                    "byte {}: segment {segment}'s raw data offset {raw_offset} lies past the \
                     segment's end (byte {end}); the file is corrupt",
                    pos + 20
                ))
            }
        };
        if toc & TOC_META != 0 {
            let mut m = Cursor::new(bytes, start, raw_start, big);
            if toc & TOC_NEW_LIST != 0 {
                active.clear();
            }
            let n = m.u32("the number of objects")? as usize;
            // each object takes at least 12 bytes (path length, index, property count)
            if n > m.left() / 12 {
                return Err(format!(
                    "byte {start}: segment {segment} lists {n} objects but its metadata has \
                     room for {} at most; the file is corrupt",
                    m.left() / 12
                ));
            }
            for _ in 0..n {
                let at = m.at;
                let path = string(&mut m, "an object path")?;
                path_parts(&path).map_err(|e| format!("byte {at}: {e}"))?;
                let id = *by_path.entry(path.clone()).or_insert_with(|| {
                    objects.push(Object {
                        path: path.clone(),
                        ..Object::default()
                    });
                    objects.len() - 1
                });
                let at = m.at;
                let head = m.u32("a raw data index")?;
                let index = match head {
                    NO_DATA => None,
                    SAME_AS_BEFORE => Some(objects[id].index.ok_or_else(|| {
                        format!(
                            "byte {at}: `{path}` reuses its last raw data index but no segment \
                             gave one; the file is corrupt"
                        )
                    })?),
                    DAQMX_FORMAT | DAQMX_DIGITAL => {
                        return Err(format!(
                            "byte {at}: `{path}` holds DAQmx raw data (written by NI-DAQmx \
                             logging), whose scalers this reader does not apply; save the file \
                             from LabVIEW or DIAdem as a plain TDMS file (scaled data), or \
                             export it as CSV"
                        ))
                    }
                    _ => {
                        let ty = m.u32("a raw data type")?;
                        let dim = m.u32("an array dimension")?;
                        if dim != 1 {
                            return Err(format!(
                                "byte {at}: `{path}` has raw data of dimension {dim}; TDMS \
                                 defines only 1; the file is corrupt"
                            ));
                        }
                        let count = m.size("a value count")?;
                        let bytes_per = if ty == TY_STRING {
                            m.size("a string data size")?
                        } else {
                            let w = width(ty).ok_or_else(|| {
                                format!(
                                    "byte {at}: `{path}` has raw data of {}, which this \
                                     reader cannot size; the file is corrupt or of a newer \
                                     format",
                                    type_name(ty)
                                )
                            })?;
                            count.checked_mul(w).ok_or_else(|| {
                                format!("byte {at}: `{path}` claims {count} values, too many")
                            })?
                        };
                        Some(Index {
                            ty,
                            count,
                            bytes: bytes_per,
                        })
                    }
                };
                if let Some(ix) = index {
                    let o = &mut objects[id];
                    if o.ty.is_some_and(|t| t != ix.ty) {
                        return Err(format!(
                            "byte {at}: `{path}` changes its data type from {} to {} in segment \
                             {segment}; the file is corrupt",
                            type_name(o.ty.unwrap_or(0)),
                            type_name(ix.ty)
                        ));
                    }
                    o.ty = Some(ix.ty);
                    o.index = Some(ix);
                }
                match active.iter_mut().find(|(o, _)| *o == id) {
                    Some(slot) => slot.1 = index,
                    None => active.push((id, index)),
                }
                let np = m.u32("a property count")? as usize;
                if np > m.left() / 12 {
                    return Err(format!(
                        "byte {}: `{path}` claims {np} properties but the metadata has room \
                         for {} at most; the file is corrupt",
                        m.at - 4,
                        m.left() / 12
                    ));
                }
                for _ in 0..np {
                    let name = string(&mut m, "a property name")?;
                    let ty = m.u32("a property type")?;
                    let v = prop_value(&mut m, ty, &name)?;
                    objects[id].set(name, v);
                }
            }
        }
        if toc & TOC_RAW != 0 && raw_start < end {
            if toc & TOC_DAQMX != 0 {
                return Err(format!(
                    "byte {pos}: segment {segment} holds DAQmx raw data (written by NI-DAQmx \
                     logging), whose scalers this reader does not apply; save the file from \
                     LabVIEW or DIAdem as a plain TDMS file (scaled data), or export it as CSV"
                ));
            }
            let interleaved = toc & TOC_INTERLEAVED != 0;
            let with_data: Vec<(usize, Index)> = active
                .iter()
                .filter_map(|&(o, ix)| ix.filter(|i| i.count > 0).map(|i| (o, i)))
                .collect();
            if interleaved {
                if let Some((o, _)) = with_data.iter().find(|(_, i)| i.ty == TY_STRING) {
                    return Err(format!(
                        "byte {pos}: segment {segment} is interleaved but `{}` holds strings, \
                         which cannot be; the file is corrupt",
                        objects[*o].path
                    ));
                }
                if let Some(w) = with_data.windows(2).find(|w| w[0].1.count != w[1].1.count) {
                    return Err(format!(
                        "byte {pos}: segment {segment} is interleaved but `{}` has {} values a \
                         chunk and `{}` {}; the file is corrupt",
                        objects[w[0].0].path, w[0].1.count, objects[w[1].0].path, w[1].1.count
                    ));
                }
            }
            let chunk = with_data
                .iter()
                .try_fold(0usize, |a, (_, i)| a.checked_add(i.bytes))
                .ok_or_else(|| format!("byte {pos}: segment {segment}'s chunk size overflows"))?;
            let raw = end - raw_start;
            if chunk == 0 {
                return Err(format!(
                    "byte {raw_start}: segment {segment} has {raw} bytes of raw data but no \
                     channel with values; the file is corrupt"
                ));
            }
            let chunks = raw / chunk;
            let rest = raw % chunk;
            if rest != 0 {
                if crashed {
                    notes.push(format!(
                        "segment {segment} (byte {pos}) was not closed by its writer; its \
                         last {rest} bytes (a partial chunk) are left out"
                    ));
                } else {
                    return Err(format!(
                        "byte {raw_start}: segment {segment} has {raw} bytes of raw data, not a \
                         whole number of {chunk}-byte chunks; the file is corrupt"
                    ));
                }
            } else if crashed {
                notes.push(format!(
                    "segment {segment} (byte {pos}) was not closed by its writer (a crashed \
                     acquisition?); its {chunks} whole chunks are read"
                ));
            }
            let record: usize = with_data
                .iter()
                .map(|(_, i)| width(i.ty).unwrap_or(0))
                .sum();
            let mut offset = 0usize;
            for &(o, ix) in &with_data {
                let w = width(ix.ty).unwrap_or(0);
                // interleaved, a channel's values are a record apart; else side by side
                let run = Run {
                    at: raw_start + offset,
                    chunks,
                    chunk,
                    count: ix.count,
                    step: if interleaved { record } else { w },
                    big,
                };
                offset += if interleaved { w } else { ix.bytes };
                let obj = &mut objects[o];
                obj.values = ix
                    .count
                    .checked_mul(chunks)
                    .and_then(|v| v.checked_add(obj.values))
                    .ok_or_else(|| format!("`{}` claims too many values", obj.path))?;
                obj.runs.push(run);
            }
        }
        pos = end;
        if crashed {
            break;
        }
    }
    Ok(File { objects, notes })
}

/// A group of the file: its object and its channels' objects.
struct Group {
    name: String,
    object: Option<usize>,
    channels: Vec<(String, usize)>,
}

fn groups_of(f: &File) -> Vec<Group> {
    let mut groups: Vec<Group> = Vec::new();
    for (i, o) in f.objects.iter().enumerate() {
        let Ok(parts) = path_parts(&o.path) else {
            continue;
        };
        let g = match parts.first() {
            Some(g) => g.clone(),
            None => continue,
        };
        let k = match groups.iter().position(|x| x.name == g) {
            Some(k) => k,
            None => {
                groups.push(Group {
                    name: g,
                    object: None,
                    channels: Vec::new(),
                });
                groups.len() - 1
            }
        };
        match parts.get(1) {
            None => groups[k].object = Some(i),
            Some(c) => groups[k].channels.push((c.clone(), i)),
        }
    }
    groups
}

/// The step of a channel's `wf_increment`.
fn increment(o: &Object) -> Option<f64> {
    o.prop("wf_increment")
        .and_then(Prop::number)
        .filter(|v| v.is_finite() && *v > 0.0)
}

/// One line about a group: its numeric channels, their length and rate.
fn summary(f: &File, g: &Group) -> String {
    let num: Vec<&Object> = g
        .channels
        .iter()
        .map(|&(_, i)| &f.objects[i])
        .filter(|o| o.ty.and_then(numeric).is_some())
        .collect();
    let len = num.iter().map(|o| o.values).max().unwrap_or(0);
    let rate = num
        .iter()
        .find_map(|o| increment(o))
        .map_or(String::new(), |s| {
            format!(" at {} Hz", crate::human::sig3(super::snap_fs(1.0 / s)))
        });
    format!(
        "`{}` ({} numeric channel{}, {len} samples{rate})",
        g.name,
        num.len(),
        if num.len() == 1 { "" } else { "s" }
    )
}

/// The final NI scale of a channel applied to raw value `x` (`NI_Scale[k]`, its input source
/// another scale or the raw data), or an error naming an unsupported scale.
fn scaling(o: &Object, name: &str) -> Result<Option<Vec<Scale>>, String> {
    let unscaled = o
        .prop("NI_Scaling_Status")
        .is_some_and(|p| p.text().eq_ignore_ascii_case("unscaled"));
    let count = o
        .prop("NI_Number_Of_Scales")
        .and_then(Prop::number)
        .unwrap_or(0.0);
    if !unscaled || count < 1.0 {
        return Ok(None);
    }
    let mut chain = Vec::new();
    let mut k = count as i64 - 1;
    // follow the input sources from the last scale back to the raw data
    for _ in 0..16 {
        let key = |s: &str| format!("NI_Scale[{k}]_{s}");
        let kind = o
            .prop(&key("Scale_Type"))
            .map(Prop::text)
            .unwrap_or_default();
        let num = |s: &str| o.prop(&key(s)).and_then(Prop::number);
        let (scale, source) = match kind.as_str() {
            "Linear" => (
                Scale::Polynomial(vec![
                    num("Linear_Y_Intercept").unwrap_or(0.0),
                    num("Linear_Slope").unwrap_or(1.0),
                ]),
                num("Linear_Input_Source"),
            ),
            "Polynomial" => {
                let n = num("Polynomial_Coefficients_Size").unwrap_or(0.0).max(0.0) as usize;
                let c: Option<Vec<f64>> = (0..n.min(64))
                    .map(|i| num(&format!("Polynomial_Coefficients[{i}]")))
                    .collect();
                let c = c.ok_or_else(|| {
                    format!(
                        "channel `{name}`: its polynomial scale {k} lacks coefficients; the \
                         file is corrupt"
                    )
                })?;
                (Scale::Polynomial(c), num("Polynomial_Input_Source"))
            }
            other => {
                return Err(format!(
                    "channel `{name}` is stored unscaled with an NI scale of type `{other}`, \
                     which this reader does not apply (it applies Linear and Polynomial); save \
                     the file from LabVIEW or DIAdem with scaled data"
                ))
            }
        };
        chain.push(scale);
        match source {
            Some(s) if (0.0..4294967295.0).contains(&s) && (s as i64) < k => k = s as i64,
            _ => {
                chain.reverse();
                return Ok(Some(chain));
            }
        }
    }
    Err(format!(
        "channel `{name}`: its NI scales refer to each other in a loop; the file is corrupt"
    ))
}

/// An NI scale: a polynomial c0 + c1 x + c2 x² + … (a linear scale is one of degree 1).
#[derive(Debug, Clone, PartialEq)]
enum Scale {
    Polynomial(Vec<f64>),
}

impl Scale {
    fn apply(&self, x: f64) -> f64 {
        match self {
            Scale::Polynomial(c) => c.iter().rev().fold(0.0, |acc, &a| acc * x + a),
        }
    }
}

/// Decodes every value of `o` into `out` (its length is `o.values`).
fn values_of(bytes: &[u8], o: &Object, ty: Num, out: &mut [f64]) -> Result<(), String> {
    let mut k = 0usize;
    for r in &o.runs {
        for c in 0..r.chunks {
            let at = r.at + c * r.chunk;
            let need = span(r.count, r.step, ty.width()).unwrap_or(usize::MAX);
            let src = bytes.get(at..).filter(|s| s.len() >= need).ok_or_else(|| {
                format!(
                    "byte {at}: `{}`'s values run past the end of the file; the file is \
                         corrupt",
                    o.path
                )
            })?;
            decode(ty, r.big, src, r.step, &mut out[k..k + r.count]);
            k += r.count;
        }
    }
    Ok(())
}

/// The groups of a TDMS file: (name, one line about it, whether it has numeric channels).
pub(crate) fn group_summaries(bytes: &[u8]) -> Result<Vec<(String, String, bool)>, String> {
    let file = parse(bytes)?;
    Ok(groups_of(&file)
        .iter()
        .enumerate()
        .map(|(k, g)| {
            let numeric = g
                .channels
                .iter()
                .any(|&(_, i)| file.objects[i].ty.and_then(numeric).is_some());
            (
                g.name.clone(),
                format!("{k} {}", summary(&file, g)),
                numeric,
            )
        })
        .collect())
}

/// Reads a TDMS file of `size` bytes from `r` into signals (module header).
pub fn read_stream(r: &mut dyn Read, size: u64, opts: &ReadOptions) -> Result<Signals, String> {
    let bytes = super::read_whole(r, size)?;
    let file = parse(&bytes)?;
    let groups = groups_of(&file);
    let numeric_channels = |g: &Group| {
        g.channels
            .iter()
            .filter(|&&(_, i)| file.objects[i].ty.and_then(numeric).is_some())
            .count()
    };
    let listing = || {
        groups
            .iter()
            .map(|g| summary(&file, g))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let gi = super::choose_group(
        &groups.iter().map(|g| g.name.clone()).collect::<Vec<_>>(),
        &groups
            .iter()
            .map(|g| numeric_channels(g) > 0)
            .collect::<Vec<_>>(),
        opts.group.as_deref(),
        "group",
        &listing(),
    )?;
    let g = &groups[gi];
    let obj = |i: usize| &file.objects[i];
    let is_time = |i: usize| obj(i).ty == Some(TY_TIMESTAMP);
    let time_named = |name: &str| ["time", "t"].contains(&name.to_ascii_lowercase().as_str());
    let mut skipped = Vec::new();
    let chosen: Vec<(String, usize)> = match &opts.channels {
        Some(want) => {
            let names: Vec<String> = g.channels.iter().map(|(n, _)| n.clone()).collect();
            let idx = super::pick_channels(&names, want, &format!("group `{}`", g.name))?;
            let mut out = Vec::new();
            for k in idx {
                let (n, i) = &g.channels[k];
                if obj(*i).ty.and_then(numeric).is_none() {
                    return Err(format!(
                        "channel `{n}` of group `{}` holds {}, not numbers; leave it out of \
                         `channels`",
                        g.name,
                        obj(*i).ty.map_or("no data".into(), type_name)
                    ));
                }
                out.push((n.clone(), *i));
            }
            out
        }
        None => g
            .channels
            .iter()
            .filter(|(n, i)| {
                let keep = obj(*i).ty.and_then(numeric).is_some() && obj(*i).values > 0;
                if !keep && !is_time(*i) {
                    skipped.push(format!(
                        "`{n}` ({})",
                        obj(*i).ty.map_or("no data".into(), type_name)
                    ));
                }
                keep
            })
            .cloned()
            .collect(),
    };
    // a time channel beside the data (not among the chosen when it is the only way to fs)
    let time_channel = g
        .channels
        .iter()
        .find(|(n, i)| is_time(*i) || (time_named(n) && obj(*i).ty.and_then(numeric).is_some()))
        .cloned();
    let mut chosen = chosen;
    let increments: Vec<Option<f64>> = chosen.iter().map(|&(_, i)| increment(obj(i))).collect();
    let fs = if let Some(fs) = opts.fs {
        fs
    } else if let Some(first) = increments.iter().flatten().next() {
        for ((n, _), inc) in chosen.iter().zip(&increments) {
            match inc {
                Some(v) if ((v - first) / first).abs() <= 1e-9 => {}
                _ if time_channel.as_ref().is_some_and(|(t, _)| t == n) => {}
                _ => {
                    return Err(format!(
                        "channel `{n}` of group `{}` has {}, the others a step of {first:e} s; \
                         read the channels of one rate with #{{channels: [...]}} in io::read \
                         (--channels on the command line)",
                        g.name,
                        inc.map_or("no wf_increment".to_string(), |v| format!(
                            "a step (wf_increment) of {v:e} s"
                        ))
                    ))
                }
            }
        }
        super::snap_fs(1.0 / first)
    } else if let Some((tn, ti)) = time_channel.clone() {
        let o = obj(ti);
        let mut t = vec![0.0; o.values];
        if o.ty == Some(TY_TIMESTAMP) {
            timestamps_of(&bytes, o, &mut t)?;
        } else {
            values_of(
                &bytes,
                o,
                o.ty.and_then(numeric).unwrap_or(Num::F64),
                &mut t,
            )?;
        }
        super::fs_of_time(&t, &format!("time channel `{tn}`"))?
    } else {
        return Err(format!(
            "group `{}` gives no sampling rate: no wf_increment on its channels and no time \
             channel; give the rate (#{{fs: ...}} in io::read, --fs on the command line)",
            g.name
        ));
    };
    if opts.channels.is_none() && increments.iter().all(Option::is_none) {
        if let Some((tn, _)) = &time_channel {
            chosen.retain(|(n, _)| n != tn);
        }
    }
    if chosen.is_empty() {
        return Err(format!(
            "group `{}` holds no numeric channel with values besides its time channel",
            g.name
        ));
    }
    let n = obj(chosen[0].1).values;
    if let Some((other, i)) = chosen.iter().find(|&&(_, i)| obj(i).values != n) {
        return Err(format!(
            "channel `{other}` of group `{}` has {} samples but `{}` has {n}; the channels of \
             one record share a length — read them apart with #{{channels: [...]}} in io::read \
             (--channels on the command line)",
            g.name,
            obj(*i).values,
            chosen[0].0
        ));
    }
    // the samples beside the file they are decoded from
    crate::budget::check(
        "decoding this file's samples",
        (n as u128) * (chosen.len() as u128) * 8 + bytes.len() as u128,
        "read fewer channels (#{channels: [...]}, --channels) or raise --max-memory",
    )?;
    let mut data = Vec::new();
    data.try_reserve_exact(n * chosen.len())
        .map_err(|_| format!("cannot allocate {} samples", n * chosen.len()))?;
    data.resize(n * chosen.len(), 0.0);
    let mut units = Vec::with_capacity(chosen.len());
    for (k, (name, i)) in chosen.iter().enumerate() {
        let o = obj(*i);
        let ty = o.ty.and_then(numeric).unwrap_or(Num::F64);
        let out = &mut data[k * n..(k + 1) * n];
        values_of(&bytes, o, ty, out)?;
        if let Some(chain) = scaling(o, name)? {
            for v in out.iter_mut() {
                *v = chain.iter().fold(*v, |x, s| s.apply(x));
            }
        }
        if let Some(bad) = out.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "channel `{name}` of group `{}`: sample {bad} is {} (a NaN or infinity); \
                 the acquisition lost data there — cut the record before it or fill the gap",
                g.name, out[bad]
            ));
        }
        units.push(o.prop("unit_string").map(Prop::text).unwrap_or_default());
    }
    let names = chosen.into_iter().map(|(n, _)| n).collect();
    let mut meta: Vec<(String, String)> = Vec::new();
    if let Some(root) = file.objects.iter().find(|o| o.path == "/") {
        for (k, v) in &root.props {
            meta.push((k.clone(), v.text()));
        }
    }
    meta.push(("group".into(), g.name.clone()));
    if let Some(go) = g.object {
        for (k, v) in &file.objects[go].props {
            meta.push((format!("group {k}"), v.text()));
        }
    }
    if !skipped.is_empty() {
        meta.push((
            "skipped".into(),
            format!("not numbers: {}", skipped.join(", ")),
        ));
    }
    for note in &file.notes {
        meta.push(("note".into(), note.clone()));
    }
    drop(bytes);
    let sig = Signals::from_channel_major(fs, names, units, data).map_err(|e| e.to_string())?;
    Ok(sig.with_meta(meta))
}

/// The values of a timestamp channel as seconds from its first value.
fn timestamps_of(bytes: &[u8], o: &Object, out: &mut [f64]) -> Result<(), String> {
    let mut k = 0;
    let mut first = None;
    for r in &o.runs {
        for c in 0..r.chunks {
            for v in 0..r.count {
                let at = r.at + c * r.chunk + v * r.step;
                let mut cur = Cursor::new(bytes, at, bytes.len(), r.big);
                let frac = cur.u64("a timestamp")?;
                let secs = cur.i64("a timestamp")?;
                // seconds from the first value, whole and fractional parts apart (an absolute
                // time in f64 would keep only microseconds)
                let (s0, f0) = *first.get_or_insert((secs, frac));
                out[k] = secs.wrapping_sub(s0) as f64
                    + (i128::from(frac) - i128::from(f0)) as f64 / 2f64.powi(64);
                k += 1;
            }
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn object_paths_split_with_doubled_quotes() {
        assert_eq!(path_parts("/").unwrap(), Vec::<String>::new());
        assert_eq!(path_parts("/'Road'").unwrap(), ["Road"]);
        assert_eq!(
            path_parts("/'Road'/'it''s ok'").unwrap(),
            ["Road", "it's ok"]
        );
        assert!(path_parts("/'a").unwrap_err().contains("unclosed"));
        assert!(path_parts("Road").is_err());
        assert!(path_parts("/'a'/'b'/'c'").unwrap_err().contains("deeper"));
    }

    #[test]
    fn timestamps_are_utc_from_1904() {
        // 1904-01-01 + 24107 days = 1970-01-01
        assert_eq!(timestamp(24_107 * 86_400, 0), "1970-01-01T00:00:00.000000Z");
        assert_eq!(
            timestamp(24_107 * 86_400 + 3661, 1u64 << 63),
            "1970-01-01T01:01:01.500000Z"
        );
    }

    #[test]
    fn scales_are_polynomials_in_the_raw_value() {
        let lin = Scale::Polynomial(vec![0.5, 2.5e-3]);
        assert_eq!(lin.apply(200.0), 1.0);
        let quad = Scale::Polynomial(vec![1.0, 0.0, 2.0]);
        assert_eq!(quad.apply(3.0), 19.0);
    }
}
