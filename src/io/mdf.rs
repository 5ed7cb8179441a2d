//! ASAM MDF version 4 files (`.mf4`: automotive data loggers and measurement software — CANape,
//! IPEmotion, imc, HBM, Vector; ASAM MDF 4.1/4.2, "Measurement Data Format").
//!
//! A file is a tree of blocks, each a 24-byte header (`##` and two letters, its length, its
//! link count), its links (absolute file offsets, 0 for none) and its data. The identification
//! block at byte 0 (`MDF     `, or `UnFinMF ` for a file its writer did not finish) gives the
//! version; the header block `##HD` at byte 64 the start time, a comment and the first data
//! group. Each data group `##DG` holds its records in one data block — `##DT` raw, `##DZ`
//! zlib-deflated (or transposed, then deflated), or a list `##DL` of them under an optional
//! header list `##HL` — and one or more channel groups `##CG`: a record layout (record id,
//! cycle count, data and invalidation bytes) and its channels `##CN` (type: fixed length,
//! master, virtual master …; sync type; data type; byte and bit offset; bit count), each with a
//! name `##TX`, a unit and a conversion `##CC`. A data group with a record id size above 0 is
//! unsorted: records of its channel groups follow each other, each led by its id.
//!
//! **Reading into `Signals`.** One channel group (`group`: its acquisition name or its number
//! from 0 in file order; or the file's only group with data channels) gives the channels
//! (`channels`, or every numeric one, in file order), converted to physical values by their
//! conversions — identity, linear, rational, value-to-value tables with and without
//! interpolation, range-to-value tables — with their units (the channel's, else the
//! conversion's). Integers of any bit count and offset, signed or not, little or big endian,
//! and 32/64-bit floats are read. fs comes from the option `fs` or the group's time master
//! channel (its conversion applied), checked uniform to 1e-6 of its step; a master of angle or
//! distance needs `fs`. Channels of text, byte arrays, structures, arrays and conversions to
//! text are skipped and listed in the header, with the start time, the file's comment and the
//! group's name. Samples the logger flagged invalid are kept as recorded and counted in the
//! header. Every link and count is checked against the file before it is followed or
//! allocated; algebraic (formula) conversions and column-oriented (4.2 `##DV`) data are refused
//! with what to do.
//!
//! No crate is used: the MDF4 crates for Rust read a fraction of the standard (no unsorted
//! groups, no transposed compression, or no conversions), and a reader that checks every link
//! against the file is what a lab's recorded data need.

use super::binary::{decode, span, Cursor, Num};
use super::ReadOptions;
use crate::signal::Signals;
use std::borrow::Cow;
use std::io::Read;

/// A block: where it is, its id, its links and its data.
struct Block<'a> {
    at: usize,
    id: [u8; 2],
    links: Vec<u64>,
    data: &'a [u8],
}

impl Block<'_> {
    fn link(&self, i: usize) -> u64 {
        self.links.get(i).copied().unwrap_or(0)
    }
    fn cursor(&self) -> Cursor<'_> {
        Cursor::new(self.data, 0, self.data.len(), false)
    }
    fn name(&self) -> String {
        String::from_utf8_lossy(&self.id).into_owned()
    }
}

/// The block at `link`, which must be one of `ids` (`what` names it for messages).
fn block<'a>(
    bytes: &'a [u8],
    link: u64,
    ids: &[&[u8; 2]],
    what: &str,
) -> Result<Block<'a>, String> {
    let at = usize::try_from(link)
        .ok()
        .filter(|&a| a.checked_add(24).is_some_and(|e| e <= bytes.len()))
        .ok_or_else(|| {
            format!(
                "{what} is linked at byte {link}, past the end of the file ({} bytes); the file \
                 is truncated or corrupt",
                bytes.len()
            )
        })?;
    let mut c = Cursor::new(bytes, at, bytes.len(), false);
    let head = c.take(4, "a block id")?;
    let id = [head[2], head[3]];
    if &head[..2] != b"##" || !ids.iter().any(|i| **i == id) {
        return Err(format!(
            "byte {at}: {what} should be a {} block but the bytes there read {:?}; the file is \
             corrupt",
            ids.iter()
                .map(|i| format!("##{}", String::from_utf8_lossy(&i[..])))
                .collect::<Vec<_>>()
                .join(" or "),
            String::from_utf8_lossy(head)
        ));
    }
    c.take(4, "a block's reserved bytes")?;
    let len = c.size("a block length")?;
    let nlinks = c.size("a link count")?;
    let end = at
        .checked_add(len)
        .filter(|&e| e <= bytes.len() && len >= 24)
        .ok_or_else(|| {
            format!(
                "byte {at}: the ##{} block claims {len} bytes but the file has {} from there; \
                 the file is truncated or corrupt",
                String::from_utf8_lossy(&id),
                bytes.len() - at
            )
        })?;
    if nlinks > (len - 24) / 8 {
        return Err(format!(
            "byte {at}: the ##{} block claims {nlinks} links but has room for {}; the file is \
             corrupt",
            String::from_utf8_lossy(&id),
            (len - 24) / 8
        ));
    }
    let mut links = Vec::with_capacity(nlinks);
    for _ in 0..nlinks {
        links.push(c.u64("a link")?);
    }
    Ok(Block {
        at,
        id,
        links,
        data: &bytes[c.at..end],
    })
}

/// The text of a `##TX` or `##MD` block (an MD block's XML reduced to its `<TX>` text, or its
/// text without tags); "" for no link.
fn text(bytes: &[u8], link: u64, what: &str) -> Result<String, String> {
    if link == 0 {
        return Ok(String::new());
    }
    let b = block(bytes, link, &[b"TX", b"MD"], what)?;
    let end = b.data.iter().position(|&c| c == 0).unwrap_or(b.data.len());
    let s = String::from_utf8_lossy(&b.data[..end]).into_owned();
    if &b.id == b"TX" {
        return Ok(s);
    }
    let inner = match (s.find("<TX>"), s.find("</TX>")) {
        (Some(a), Some(e)) if e > a => s[a + 4..e].to_string(),
        _ => {
            let mut out = String::new();
            let mut tag = false;
            for ch in s.chars() {
                match ch {
                    '<' => tag = true,
                    '>' => tag = false,
                    _ if !tag => out.push(ch),
                    _ => {}
                }
            }
            out
        }
    };
    Ok(inner
        .replace("&lt;", "<")
        .replace("&gt;", ">")
        .replace("&quot;", "\"")
        .replace("&apos;", "'")
        .replace("&amp;", "&")
        .trim()
        .to_string())
}

/// A conversion from raw to physical values.
#[derive(Debug, Clone, PartialEq)]
enum Conversion {
    Identity,
    Linear {
        offset: f64,
        factor: f64,
    },
    Rational([f64; 6]),
    /// Keys ascending with their values; interpolated or the nearest key's.
    Table {
        keys: Vec<f64>,
        values: Vec<f64>,
        interpolate: bool,
    },
    /// (lower, upper, value) ranges and the default value.
    Ranges {
        ranges: Vec<[f64; 3]>,
        default: f64,
    },
    /// A conversion to text, or one this reader does not apply: why.
    NotNumeric(String),
}

impl Conversion {
    fn apply(&self, x: f64, integer: bool) -> f64 {
        match self {
            Conversion::Identity | Conversion::NotNumeric(_) => x,
            Conversion::Linear { offset, factor } => offset + factor * x,
            Conversion::Rational(p) => {
                (p[0] * x * x + p[1] * x + p[2]) / (p[3] * x * x + p[4] * x + p[5])
            }
            Conversion::Table {
                keys,
                values,
                interpolate,
            } => {
                let n = keys.len();
                if x <= keys[0] {
                    return values[0];
                }
                if x >= keys[n - 1] {
                    return values[n - 1];
                }
                // the last key at or below x
                let i = keys.partition_point(|&k| k <= x) - 1;
                let (k0, k1) = (keys[i], keys[i + 1]);
                if *interpolate {
                    values[i] + (values[i + 1] - values[i]) * (x - k0) / (k1 - k0)
                } else if x - k0 <= k1 - x {
                    values[i]
                } else {
                    values[i + 1]
                }
            }
            Conversion::Ranges { ranges, default } => ranges
                .iter()
                .find(|r| x >= r[0] && if integer { x <= r[1] } else { x < r[1] })
                .map_or(*default, |r| r[2]),
        }
    }
}

/// The conversion at `link` (identity for none) and its unit.
fn conversion(bytes: &[u8], link: u64, channel: &str) -> Result<(Conversion, String), String> {
    if link == 0 {
        return Ok((Conversion::Identity, String::new()));
    }
    let b = block(
        bytes,
        link,
        &[b"CC"],
        &format!("the conversion of `{channel}`"),
    )?;
    let unit = text(bytes, b.link(1), "a conversion's unit")?;
    let mut c = b.cursor();
    let ty = c.u8("a conversion type")?;
    c.take(3, "a conversion's precision and flags")?;
    c.u16("a conversion's reference count")?;
    let nval = c.u16("a conversion's value count")? as usize;
    c.take(16, "a conversion's physical range")?;
    if nval > c.left() / 8 {
        return Err(format!(
            "byte {}: the conversion of `{channel}` claims {nval} values but holds {}; the file \
             is corrupt",
            b.at,
            c.left() / 8
        ));
    }
    let mut v = Vec::with_capacity(nval);
    for _ in 0..nval {
        v.push(c.f64("a conversion value")?);
    }
    let short = |need: usize| -> Result<(), String> {
        if nval < need {
            Err(format!(
                "byte {}: the conversion of `{channel}` (type {ty}) has {nval} values where it \
                 needs {need}; the file is corrupt",
                b.at
            ))
        } else {
            Ok(())
        }
    };
    let conv = match ty {
        0 => Conversion::Identity,
        1 => {
            short(2)?;
            Conversion::Linear {
                offset: v[0],
                factor: v[1],
            }
        }
        2 => {
            short(6)?;
            Conversion::Rational([v[0], v[1], v[2], v[3], v[4], v[5]])
        }
        3 => Conversion::NotNumeric(
            "an algebraic (formula) conversion, which this reader does not evaluate".into(),
        ),
        4 | 5 => {
            short(2)?;
            let n = nval / 2;
            let keys: Vec<f64> = (0..n).map(|i| v[2 * i]).collect();
            if keys
                .windows(2)
                .any(|w| w[0].partial_cmp(&w[1]).is_none_or(|o| o.is_gt()))
            {
                return Err(format!(
                    "byte {}: the value table of `{channel}` has keys out of order; the file is \
                     corrupt",
                    b.at
                ));
            }
            Conversion::Table {
                keys,
                values: (0..n).map(|i| v[2 * i + 1]).collect(),
                interpolate: ty == 4,
            }
        }
        6 => {
            short(1)?;
            let n = (nval - 1) / 3;
            Conversion::Ranges {
                ranges: (0..n)
                    .map(|i| [v[3 * i], v[3 * i + 1], v[3 * i + 2]])
                    .collect(),
                default: v[nval - 1],
            }
        }
        7..=11 => Conversion::NotNumeric("a conversion to text".into()),
        _ => Conversion::NotNumeric(format!(
            "conversion type {ty}, which MDF 4.2 does not define"
        )),
    };
    Ok((conv, unit))
}

/// A channel of a channel group.
#[derive(Debug, Clone)]
struct Channel {
    name: String,
    unit: String,
    /// 0 fixed length, 1 VLSD, 2 master, 3 virtual master, 4 sync, 5 MLSD, 6 virtual data.
    kind: u8,
    sync: u8,
    data_type: u8,
    bit_offset: u8,
    byte_offset: usize,
    bits: usize,
    /// The invalidation bit's position, when the channel uses one.
    invalid_bit: Option<usize>,
    conversion: Conversion,
    /// Why it cannot be read as numbers, when it cannot.
    not_numeric: Option<String>,
}

/// A channel group: its layout and channels.
#[derive(Debug, Clone)]
struct Group {
    name: String,
    comment: String,
    record_id: u64,
    cycles: u64,
    data_bytes: usize,
    invalid_bytes: usize,
    vlsd: bool,
    channels: Vec<Channel>,
    /// Its data group: the data block link and the record id size.
    data: u64,
    id_size: usize,
    /// The channel groups of the same data group (for unsorted records): (record id, record
    /// length, VLSD).
    siblings: Vec<(u64, usize, bool)>,
}

/// The most blocks of one chain followed (a corrupt file could link a chain into a loop).
fn chain_limit(bytes: &[u8]) -> usize {
    bytes.len() / 24 + 1
}

/// The channels of the chain starting at `link`.
fn channels(bytes: &[u8], mut link: u64, group: &str) -> Result<Vec<Channel>, String> {
    let mut out = Vec::new();
    let mut n = 0;
    while link != 0 {
        n += 1;
        if n > chain_limit(bytes) {
            return Err(format!(
                "the channels of group {group} link into a loop; the file is corrupt"
            ));
        }
        let b = block(
            bytes,
            link,
            &[b"CN"],
            &format!("a channel of group {group}"),
        )?;
        let name = text(bytes, b.link(2), "a channel name")?;
        let mut c = b.cursor();
        let kind = c.u8("a channel type")?;
        let sync = c.u8("a sync type")?;
        let data_type = c.u8("a data type")?;
        let bit_offset = c.u8("a bit offset")?;
        let byte_offset = c.u32("a byte offset")? as usize;
        let bits = c.u32("a bit count")? as usize;
        let flags = c.u32("channel flags")?;
        let inval = c.u32("an invalidation bit position")? as usize;
        let (conv, conv_unit) = conversion(bytes, b.link(4), &name)?;
        let unit = text(bytes, b.link(6), "a channel unit")?;
        let unit = if unit.is_empty() { conv_unit } else { unit };
        let not_numeric = if b.link(1) != 0 {
            Some("a structure or array".to_string())
        } else if !matches!(kind, 0 | 2 | 3) {
            Some(
                match kind {
                    1 => "variable-length data",
                    4 => "a synchronisation channel",
                    5 => "a maximum-length data channel",
                    6 => "a virtual data channel",
                    _ => "a channel type MDF 4.2 does not define",
                }
                .to_string(),
            )
        } else if data_type > 5 {
            Some(
                match data_type {
                    6..=9 => "text",
                    10 => "a byte array",
                    11 | 12 => "MIME data",
                    13 | 14 => "a CANopen date or time",
                    15 | 16 => "complex numbers",
                    _ => "a data type MDF 4.2 does not define",
                }
                .to_string(),
            )
        } else if kind != 3
            && (bits == 0
                || bits > 64
                || (data_type >= 4 && bits != 32 && bits != 64)
                || (data_type >= 4 && bit_offset != 0))
        {
            Some(format!(
                "{bits}-bit {}",
                if data_type >= 4 { "floats" } else { "integers" }
            ))
        } else if let Conversion::NotNumeric(why) = &conv {
            Some(why.clone())
        } else {
            None
        };
        out.push(Channel {
            name,
            unit,
            kind,
            sync,
            data_type,
            bit_offset,
            byte_offset,
            bits,
            invalid_bit: (flags & 0b10 != 0).then_some(inval),
            conversion: conv,
            not_numeric,
        });
        link = b.link(0);
    }
    Ok(out)
}

/// Every channel group of the file, in file order.
fn groups(bytes: &[u8], hd: &Block<'_>) -> Result<Vec<Group>, String> {
    let mut out = Vec::new();
    let mut dg_link = hd.link(0);
    let mut n = 0;
    while dg_link != 0 {
        n += 1;
        if n > chain_limit(bytes) {
            return Err("the data groups link into a loop; the file is corrupt".into());
        }
        let dg = block(bytes, dg_link, &[b"DG"], &format!("data group {n}"))?;
        let id_size = dg.cursor().u8("a record id size")? as usize;
        if ![0, 1, 2, 4, 8].contains(&id_size) {
            return Err(format!(
                "byte {}: data group {n} has record ids of {id_size} bytes; MDF allows 0, 1, \
                 2, 4 or 8; the file is corrupt",
                dg.at
            ));
        }
        let first = out.len();
        let mut cg_link = dg.link(1);
        let mut m = 0;
        while cg_link != 0 {
            m += 1;
            if m > chain_limit(bytes) {
                return Err(format!(
                    "the channel groups of data group {n} link into a loop; the file is corrupt"
                ));
            }
            let label = out.len().to_string();
            let cg = block(bytes, cg_link, &[b"CG"], &format!("channel group {label}"))?;
            let mut c = cg.cursor();
            let record_id = c.u64("a record id")?;
            let cycles = c.u64("a cycle count")?;
            let flags = c.u16("channel group flags")?;
            c.take(6, "a path separator")?;
            let data_bytes = c.u32("a record's data bytes")? as usize;
            let invalid_bytes = c.u32("a record's invalidation bytes")? as usize;
            let name = text(bytes, cg.link(2), "a channel group's name")?;
            let comment = text(bytes, cg.link(5), "a channel group's comment")?;
            out.push(Group {
                name,
                comment,
                record_id,
                cycles,
                data_bytes,
                invalid_bytes,
                vlsd: flags & 1 != 0,
                channels: channels(bytes, cg.link(1), &label)?,
                data: dg.link(2),
                id_size,
                siblings: Vec::new(),
            });
            cg_link = cg.link(0);
        }
        let siblings: Vec<(u64, usize, bool)> = out[first..]
            .iter()
            .map(|g| (g.record_id, g.data_bytes + g.invalid_bytes, g.vlsd))
            .collect();
        for g in &mut out[first..] {
            g.siblings = siblings.clone();
        }
        dg_link = dg.link(0);
    }
    Ok(out)
}

/// The blocks a data group may link as its data, those a header list may (a data list), and
/// those a data list may (data blocks): each level is the next one's, so no chain of links can
/// lead back up.
const DATA_TOP: &[&[u8; 2]] = &[b"DT", b"DZ", b"DL", b"HL", b"DV"];
const DATA_UNDER_HL: &[&[u8; 2]] = &[b"DL"];
const DATA_UNDER_DL: &[&[u8; 2]] = &[b"DT", b"DZ"];

/// The bytes a data block holds (its `##DL`/`##HL` lists followed, `##DZ` inflated), the block
/// being one of `ids`; of a list, no more blocks than hold `limit` bytes.
fn data_stream<'a>(
    bytes: &'a [u8],
    link: u64,
    limit: usize,
    ids: &[&[u8; 2]],
) -> Result<Cow<'a, [u8]>, String> {
    if link == 0 {
        return Ok(Cow::Borrowed(&[]));
    }
    let b = block(bytes, link, ids, "a data block")?;
    match &b.id {
        b"DT" => Ok(Cow::Borrowed(b.data)),
        b"DZ" => inflate(&b).map(Cow::Owned),
        b"HL" => data_stream(bytes, b.link(0), limit, DATA_UNDER_HL),
        b"DL" => {
            let mut out: Vec<u8> = Vec::new();
            let mut dl = b;
            let mut n = 0;
            loop {
                n += 1;
                if n > chain_limit(bytes) {
                    return Err("a data list links into a loop; the file is corrupt".into());
                }
                let mut c = dl.cursor();
                c.u8("data list flags")?;
                c.take(3, "reserved bytes")?;
                let count = c.u32("a data list count")? as usize;
                for i in 0..count.min(dl.links.len().saturating_sub(1)) {
                    if out.len() >= limit {
                        break;
                    }
                    let part =
                        data_stream(bytes, dl.link(i + 1), limit - out.len(), DATA_UNDER_DL)?;
                    // what lies past the records the groups claim is not needed
                    let part = &part[..part.len().min(limit - out.len())];
                    // the records gathered so far beside the file they come from
                    crate::budget::check(
                        "gathering this channel group's records",
                        (bytes.len() + out.len() + part.len()) as u128,
                        "read a smaller file or raise --max-memory",
                    )?;
                    out.try_reserve(part.len())
                        .map_err(|_| format!("cannot allocate {} bytes", part.len()))?;
                    out.extend_from_slice(part);
                }
                if dl.link(0) == 0 || out.len() >= limit {
                    break;
                }
                dl = block(bytes, dl.link(0), &[b"DL"], "the next data list")?;
            }
            Ok(Cow::Owned(out))
        }
        _ => Err(format!(
            "byte {}: the data are in a ##{} block (MDF 4.2 column storage), which this reader \
             does not read; save the file as MDF 4.1 (row storage) with the logger's software",
            b.at,
            b.name()
        )),
    }
}

/// The bytes of a `##DZ` block: inflated, and transposed back when stored transposed.
fn inflate(b: &Block<'_>) -> Result<Vec<u8>, String> {
    let mut c = b.cursor();
    c.take(2, "a DZ block's original type")?;
    let zip = c.u8("a DZ block's zip type")?;
    c.u8("a reserved byte")?;
    let columns = c.u32("a DZ block's zip parameter")? as usize;
    let org = c.size("a DZ block's original length")?;
    let n = c.size("a DZ block's compressed length")?;
    let z = c.take(n, "a DZ block's compressed data")?;
    crate::budget::check(
        "inflating a compressed MDF4 block",
        org as u128,
        "read a smaller file or raise --max-memory",
    )
    .map_err(|m| format!("byte {}: {m}", b.at))?;
    let mut out = Vec::new();
    out.try_reserve_exact(org)
        .map_err(|_| format!("byte {}: cannot allocate {org} bytes", b.at))?;
    flate2::read::ZlibDecoder::new(z)
        .take(org as u64)
        .read_to_end(&mut out)
        .map_err(|e| {
            format!(
                "byte {}: a compressed block does not inflate ({e}); the file is corrupt",
                b.at
            )
        })?;
    if out.len() != org {
        return Err(format!(
            "byte {}: a compressed block inflates to {} bytes but says {org}; the file is \
             truncated or corrupt",
            b.at,
            out.len()
        ));
    }
    match zip {
        0 => Ok(out),
        1 if columns > 0 => {
            // stored column by column: `rows` records of `columns` bytes, the rest as it was
            let rows = org / columns;
            let mut t = vec![0u8; org];
            for r in 0..rows {
                for col in 0..columns {
                    t[r * columns + col] = out[col * rows + r];
                }
            }
            t[rows * columns..].copy_from_slice(&out[rows * columns..]);
            Ok(t)
        }
        _ => Err(format!(
            "byte {}: a compressed block uses zip type {zip} (parameter {columns}); MDF 4 \
             defines deflate (0) and transposed deflate (1); the file is corrupt",
            b.at
        )),
    }
}

/// The records of group `g` (record ids removed) from its data group's stream.
fn records<'a>(g: &Group, stream: Cow<'a, [u8]>) -> Result<(Cow<'a, [u8]>, usize), String> {
    let rec = g.data_bytes + g.invalid_bytes;
    if rec == 0 {
        return Err(format!(
            "channel group `{}` has records of 0 bytes; the file is corrupt",
            g.name
        ));
    }
    if g.id_size == 0 {
        let n = stream.len() / rec;
        return Ok((stream, n));
    }
    // unsorted: records of every group of the data group, each led by its id
    let mut out = Vec::new();
    let mut at = 0;
    while at < stream.len() {
        let mut c = Cursor::new(&stream, at, stream.len(), false);
        let id = match g.id_size {
            1 => u64::from(c.u8("a record id")?),
            2 => u64::from(c.u16("a record id")?),
            4 => u64::from(c.u32("a record id")?),
            _ => c.u64("a record id")?,
        };
        let Some(&(_, len, vlsd)) = g.siblings.iter().find(|s| s.0 == id) else {
            return Err(format!(
                "byte {at} of the data: a record of id {id}, which no channel group of this \
                 data group has; the file is corrupt"
            ));
        };
        let len = if vlsd {
            c.u32("a variable-length record's length")? as usize
        } else {
            len
        };
        let body = c.take(len, "a record")?;
        if id == g.record_id && !vlsd {
            out.extend_from_slice(body);
        }
        at = c.at;
    }
    let n = out.len() / rec;
    Ok((Cow::Owned(out), n))
}

/// The raw values of channel `ch` from `n` records of `rec` bytes, into `out`.
fn raw_values(ch: &Channel, recs: &[u8], rec: usize, out: &mut [f64]) -> Result<(), String> {
    let n = out.len();
    if ch.kind == 3 {
        for (k, o) in out.iter_mut().enumerate() {
            *o = k as f64;
        }
        return Ok(());
    }
    let nbytes = (ch.bit_offset as usize + ch.bits).div_ceil(8);
    if ch.byte_offset + nbytes > rec {
        return Err(format!(
            "channel `{}` lies at bytes {}…{} of records of {rec} bytes; the file is corrupt",
            ch.name,
            ch.byte_offset,
            ch.byte_offset + nbytes
        ));
    }
    if span(n, rec, nbytes).is_none_or(|s| ch.byte_offset + s > recs.len()) {
        return Err(format!(
            "channel `{}`: its {n} records run past the data; the file is corrupt",
            ch.name
        ));
    }
    let src = &recs[ch.byte_offset..];
    let big = ch.data_type % 2 == 1;
    let signed = ch.data_type == 2 || ch.data_type == 3;
    let aligned = ch.bit_offset == 0 && matches!(ch.bits, 8 | 16 | 32 | 64);
    if ch.data_type >= 4 {
        let ty = if ch.bits == 32 { Num::F32 } else { Num::F64 };
        decode(ty, big, src, rec, out);
    } else if aligned {
        let ty = match (ch.bits, signed) {
            (8, false) => Num::U8,
            (8, true) => Num::I8,
            (16, false) => Num::U16,
            (16, true) => Num::I16,
            (32, false) => Num::U32,
            (32, true) => Num::I32,
            (64, false) => Num::U64,
            _ => Num::I64,
        };
        decode(ty, big, src, rec, out);
    } else {
        // any bit count at any bit offset: the bytes as one integer, shifted and masked
        let mask = if ch.bits == 64 {
            u64::MAX
        } else {
            (1u64 << ch.bits) - 1
        };
        for (k, o) in out.iter_mut().enumerate() {
            let b = &src[k * rec..k * rec + nbytes];
            let mut v: u128 = 0;
            if big {
                for &x in b {
                    v = (v << 8) | u128::from(x);
                }
            } else {
                for &x in b.iter().rev() {
                    v = (v << 8) | u128::from(x);
                }
            }
            let u = ((v >> ch.bit_offset) as u64) & mask;
            *o = if signed && ch.bits < 64 && u >> (ch.bits - 1) & 1 == 1 {
                (u as i64 - (1i64 << ch.bits)) as f64
            } else if signed {
                u as i64 as f64
            } else {
                u as f64
            };
        }
    }
    Ok(())
}

/// How many of `n` records flag channel `ch` invalid.
fn invalid_count(ch: &Channel, g: &Group, recs: &[u8], n: usize) -> usize {
    let Some(bit) = ch.invalid_bit else {
        return 0;
    };
    let (byte, shift) = (g.data_bytes + bit / 8, bit % 8);
    if bit / 8 >= g.invalid_bytes {
        return 0;
    }
    let rec = g.data_bytes + g.invalid_bytes;
    (0..n)
        .filter(|k| {
            recs.get(k * rec + byte)
                .is_some_and(|b| b >> shift & 1 == 1)
        })
        .count()
}

/// Whether a channel group has records of numeric data channels.
fn has_data(g: &Group) -> bool {
    !g.vlsd
        && g.cycles > 0
        && g.channels
            .iter()
            .any(|c| c.kind != 2 && c.kind != 3 && c.not_numeric.is_none())
}

/// The identification block's checks: whether the writer left the file unfinished.
fn identify(bytes: &[u8]) -> Result<bool, String> {
    if bytes.len() < 64 {
        return Err(format!(
            "the file has {} bytes, fewer than the 64 of an MDF identification block; this is \
             not an MDF file",
            bytes.len()
        ));
    }
    let unfinished = &bytes[0..8] == b"UnFinMF ";
    if &bytes[0..8] != b"MDF     " && !unfinished {
        return Err(format!(
            "byte 0: the file starts with {:?}, not `MDF     `; this is not an MDF file",
            String::from_utf8_lossy(&bytes[0..8])
        ));
    }
    let version = u16::from_le_bytes([bytes[28], bytes[29]]);
    if !(400..500).contains(&version) {
        return Err(format!(
            "byte 28: the file is MDF version {}.{:02}; this reader reads MDF 4 — convert the \
             file to MDF 4 with the logger's software first",
            version / 100,
            version % 100
        ));
    }
    Ok(unfinished)
}

/// The channel groups of an MDF4 file: (acquisition name, one line about it, whether it has
/// numeric data).
pub(crate) fn group_summaries(bytes: &[u8]) -> Result<Vec<(String, String, bool)>, String> {
    identify(bytes)?;
    let hd = block(bytes, 64, &[b"HD"], "the header block")?;
    Ok(groups(bytes, &hd)?
        .iter()
        .enumerate()
        .map(|(k, g)| (g.name.clone(), summary(k, g), has_data(g)))
        .collect())
}

/// One line about a group, for listings.
fn summary(k: usize, g: &Group) -> String {
    let data = g
        .channels
        .iter()
        .filter(|c| c.kind != 2 && c.kind != 3 && c.not_numeric.is_none())
        .count();
    format!(
        "{k} `{}` ({} data channel{}, {} records)",
        g.name,
        data,
        if data == 1 { "" } else { "s" },
        g.cycles
    )
}

/// Reads an MDF4 file of `size` bytes from `r` into signals (module header).
pub fn read_stream(r: &mut dyn Read, size: u64, opts: &ReadOptions) -> Result<Signals, String> {
    let bytes = super::read_whole(r, size)?;
    let unfinished = identify(&bytes)?;
    let hd = block(&bytes, 64, &[b"HD"], "the header block")?;
    let mut meta: Vec<(String, String)> = Vec::new();
    {
        let mut c = hd.cursor();
        let ns = c.u64("the start time")?;
        let tz = c.take(2, "a time zone")?;
        let dst = c.take(2, "a daylight saving offset")?;
        let flags = c.u8("time flags")?;
        // with offsets valid (bit 1) the stored time is local: UTC is it less both offsets
        let offset = if flags & 2 != 0 {
            i64::from(i16::from_le_bytes([tz[0], tz[1]]))
                + i64::from(i16::from_le_bytes([dst[0], dst[1]]))
        } else {
            0
        };
        let secs = (ns / 1_000_000_000) as i64 - offset * 60;
        let (days, s) = (secs.div_euclid(86_400), secs.rem_euclid(86_400));
        let (y, m, d) = super::civil_from_days(days);
        meta.push((
            "start".into(),
            format!(
                "{y:04}-{m:02}-{d:02}T{:02}:{:02}:{:02}.{:06}Z",
                s / 3600,
                s / 60 % 60,
                s % 60,
                ns % 1_000_000_000 / 1000
            ),
        ));
        let comment = text(&bytes, hd.link(5), "the file's comment")?;
        if !comment.is_empty() {
            meta.push(("comment".into(), comment));
        }
    }
    if unfinished {
        meta.push((
            "note".into(),
            "the writer did not finish the file (`UnFinMF`); the records its data blocks hold \
             are read"
                .into(),
        ));
    }
    let groups = groups(&bytes, &hd)?;
    let listing = || {
        groups
            .iter()
            .enumerate()
            .map(|(k, g)| summary(k, g))
            .collect::<Vec<_>>()
            .join(", ")
    };
    let gi = super::choose_group(
        &groups.iter().map(|g| g.name.clone()).collect::<Vec<_>>(),
        &groups.iter().map(has_data).collect::<Vec<_>>(),
        opts.group.as_deref(),
        "channel group",
        &listing(),
    )?;
    let g = &groups[gi];
    if g.vlsd {
        return Err(format!(
            "channel group {gi} holds variable-length data (the samples of another group's \
             text or byte channels), not signals; choose another: {}",
            listing()
        ));
    }
    let rec = g.data_bytes + g.invalid_bytes;
    // the records the group's cycle count claims, which its data must hold
    let claimed = usize::try_from(g.cycles)
        .ok()
        .and_then(|c| c.checked_mul(rec.max(1)))
        .ok_or_else(|| format!("channel group {gi} claims {} records, too many", g.cycles))?;
    let limit = if g.id_size == 0 && !unfinished {
        claimed
    } else {
        // unsorted, the other groups' records share the stream; unfinished, the cycle count
        // may be stale
        bytes.len().saturating_mul(64).max(claimed)
    };
    let stream = data_stream(&bytes, g.data, limit, DATA_TOP)?;
    let (recs, available) = records(g, stream)?;
    // records copied out of the file (from a data list, inflated, sorted): the file is no
    // longer needed, and its memory is given back before the samples take theirs
    let (owned, range) = match recs {
        Cow::Owned(v) => (Some(v), 0..0),
        Cow::Borrowed(s) => {
            let start = s.as_ptr() as usize - bytes.as_ptr() as usize;
            (None, start..start + s.len())
        }
    };
    let file = if owned.is_some() {
        drop(bytes);
        None
    } else {
        Some(bytes)
    };
    let recs: &[u8] = match (&owned, &file) {
        (Some(v), _) => v,
        (None, Some(b)) => &b[range],
        _ => &[],
    };
    let n = match usize::try_from(g.cycles) {
        Ok(c) if c <= available => c,
        _ if unfinished => available,
        _ => {
            return Err(format!(
                "channel group {gi} `{}` claims {} records but its data hold {available}; the \
                 file is truncated (copy it again from the logger)",
                g.name, g.cycles
            ))
        }
    };
    let group_label = if g.name.is_empty() {
        format!("channel group {gi}")
    } else {
        format!("channel group `{}`", g.name)
    };
    let master = g.channels.iter().find(|c| c.kind == 2 || c.kind == 3);
    let mut skipped = Vec::new();
    let data_channels: Vec<&Channel> = g
        .channels
        .iter()
        .filter(|c| c.kind != 2 && c.kind != 3)
        .collect();
    let chosen: Vec<&Channel> = match &opts.channels {
        Some(want) => {
            let names: Vec<String> = data_channels.iter().map(|c| c.name.clone()).collect();
            let idx = super::pick_channels(&names, want, &group_label)?;
            let mut out = Vec::new();
            for k in idx {
                let c = data_channels[k];
                if let Some(why) = &c.not_numeric {
                    return Err(format!(
                        "channel `{}` of {group_label} holds {why}, not numbers; leave it out \
                         of `channels`",
                        c.name
                    ));
                }
                out.push(c);
            }
            out
        }
        None => data_channels
            .iter()
            .filter(|c| {
                if let Some(why) = &c.not_numeric {
                    skipped.push(format!("`{}` ({why})", c.name));
                    false
                } else {
                    true
                }
            })
            .copied()
            .collect(),
    };
    if chosen.is_empty() {
        return Err(format!("{group_label} holds no numeric data channel"));
    }
    let fs = match (opts.fs, master) {
        (Some(fs), _) => fs,
        (None, Some(m)) if m.sync == 1 => {
            if let Some(why) = &m.not_numeric {
                return Err(format!(
                    "the time channel `{}` of {group_label} holds {why}; give the rate \
                     (#{{fs: ...}} in io::read, --fs on the command line)",
                    m.name
                ));
            }
            let mut t = vec![0.0; n];
            raw_values(m, recs, rec, &mut t)?;
            let integer = m.data_type < 4;
            for v in &mut t {
                *v = m.conversion.apply(*v, integer);
            }
            super::fs_of_time(
                &t,
                &format!("the time channel `{}` of {group_label}", m.name),
            )?
        }
        (None, Some(m)) => {
            return Err(format!(
                "the master channel `{}` of {group_label} is {}, not time; give the rate per \
                 second (#{{fs: ...}} in io::read, --fs on the command line)",
                m.name,
                match m.sync {
                    2 => "an angle",
                    3 => "a distance",
                    4 => "an index",
                    _ => "not synchronised to anything",
                }
            ))
        }
        (None, None) => {
            return Err(format!(
                "{group_label} has no time channel; give the rate (#{{fs: ...}} in io::read, \
                 --fs on the command line)"
            ))
        }
    };
    let total = n
        .checked_mul(chosen.len())
        .ok_or_else(|| "too many samples".to_string())?;
    // the samples beside the records (and the file, when the records lie in it)
    crate::budget::check(
        "decoding this channel group's samples",
        total as u128 * 8 + file.as_ref().map_or(recs.len(), |b| b.len()) as u128,
        "read fewer channels (#{channels: [...]}, --channels) or raise --max-memory",
    )?;
    let mut data = Vec::new();
    data.try_reserve_exact(total)
        .map_err(|_| format!("cannot allocate {total} samples"))?;
    data.resize(total, 0.0);
    // a tile of records at a time, every channel of it, while it is in cache
    const TILE: usize = 4096;
    for t0 in (0..n).step_by(TILE) {
        let t1 = (t0 + TILE).min(n);
        for (k, ch) in chosen.iter().enumerate() {
            raw_values(
                ch,
                &recs[t0 * rec..],
                rec,
                &mut data[k * n + t0..k * n + t1],
            )?;
        }
    }
    let mut invalid = Vec::new();
    for (k, ch) in chosen.iter().enumerate() {
        let out = &mut data[k * n..(k + 1) * n];
        let integer = ch.data_type < 4;
        if ch.conversion != Conversion::Identity {
            for v in out.iter_mut() {
                *v = ch.conversion.apply(*v, integer);
            }
        }
        if let Some(bad) = out.iter().position(|v| !v.is_finite()) {
            return Err(format!(
                "channel `{}` of {group_label}: sample {bad} is {} (a NaN or infinity, raw or \
                 after its conversion); cut the record before it or fill the gap",
                ch.name, out[bad]
            ));
        }
        let bad = invalid_count(ch, g, recs, n);
        if bad > 0 {
            invalid.push(format!("`{}`: {bad}", ch.name));
        }
    }
    // names made unique within the group (a logger may repeat one)
    let mut names: Vec<String> = Vec::with_capacity(chosen.len());
    for c in &chosen {
        let mut name = c.name.clone();
        let mut k = 2;
        while names.contains(&name) || name.is_empty() {
            name = format!("{}_{k}", c.name);
            k += 1;
        }
        names.push(name);
    }
    let units = chosen.iter().map(|c| c.unit.clone()).collect();
    meta.push((
        "group".into(),
        format!("{gi} {}", g.name).trim().to_string(),
    ));
    if !g.comment.is_empty() {
        meta.push(("group comment".into(), g.comment.clone()));
    }
    if !skipped.is_empty() {
        meta.push((
            "skipped".into(),
            format!("not numbers: {}", skipped.join(", ")),
        ));
    }
    if !invalid.is_empty() {
        meta.push((
            "invalid".into(),
            format!(
                "samples the logger flagged invalid, kept as recorded: {}",
                invalid.join(", ")
            ),
        ));
    }
    drop(owned);
    drop(file);
    let sig = Signals::from_channel_major(fs, names, units, data).map_err(|e| e.to_string())?;
    Ok(sig.with_meta(meta))
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tables_take_the_nearest_key_or_interpolate_and_ranges_their_value() {
        let t = |interpolate| Conversion::Table {
            keys: vec![0.0, 200.0, 400.0],
            values: vec![0.0, 50.0, 100.0],
            interpolate,
        };
        // the nearest key, the lower one midway; clamped at the ends
        let near: Vec<f64> = [-5.0, 100.0, 110.0, 390.0, 999.0]
            .iter()
            .map(|&x| t(false).apply(x, true))
            .collect();
        assert_eq!(near, [0.0, 0.0, 50.0, 100.0, 100.0]);
        assert_eq!(t(true).apply(10.0, true), 2.5);
        assert_eq!(t(true).apply(300.0, true), 75.0);
        let r = Conversion::Ranges {
            ranges: vec![[0.0, 99.0, 1.0], [100.0, 249.0, 2.0]],
            default: -1.0,
        };
        // integer raw values: upper bounds included; float ones: excluded
        let int: Vec<f64> = [0.0, 99.0, 100.0, 249.0, 250.0]
            .iter()
            .map(|&x| r.apply(x, true))
            .collect();
        assert_eq!(int, [1.0, 1.0, 2.0, 2.0, -1.0]);
        assert_eq!(r.apply(99.0, false), -1.0);
        assert_eq!(r.apply(98.5, false), 1.0);
        let q = Conversion::Rational([0.0, 0.5, -40.0, 0.0, 0.0, 1.0]);
        assert_eq!(q.apply(100.0, true), 10.0);
    }

    fn channel(data_type: u8, bit_offset: u8, byte_offset: usize, bits: usize) -> Channel {
        Channel {
            name: "x".into(),
            unit: String::new(),
            kind: 0,
            sync: 0,
            data_type,
            bit_offset,
            byte_offset,
            bits,
            invalid_bit: None,
            conversion: Conversion::Identity,
            not_numeric: None,
        }
    }

    #[test]
    fn integers_of_any_bit_count_and_offset_decode() {
        // two 3-byte records; a 12-bit signed value at bit 4 of byte 0 (little endian)
        let v0: u32 = 0xABC << 4; // -1348 as 12-bit two's complement
        let v1: u32 = 0x123 << 4;
        let mut recs = Vec::new();
        recs.extend_from_slice(&v0.to_le_bytes()[..3]);
        recs.extend_from_slice(&v1.to_le_bytes()[..3]);
        let mut out = [0.0; 2];
        raw_values(&channel(2, 4, 0, 12), &recs, 3, &mut out).unwrap();
        assert_eq!(out, [(0xABC as f64) - 4096.0, 0x123 as f64]);
        raw_values(&channel(0, 4, 0, 12), &recs, 3, &mut out).unwrap();
        assert_eq!(out, [0xABC as f64, 0x123 as f64]);
        // big endian 16-bit at byte 1
        let recs = [0u8, 0x12, 0x34, 0, 0xFF, 0xFE];
        raw_values(&channel(3, 0, 1, 16), &recs, 3, &mut out).unwrap();
        assert_eq!(out, [4660.0, -2.0]);
        // a channel outside its record is refused
        assert!(raw_values(&channel(0, 0, 2, 16), &recs, 3, &mut out)
            .unwrap_err()
            .contains("corrupt"));
    }
}
