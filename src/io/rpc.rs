//! MTS RPC III time-history files (`.rsp`, `.drv`, `.tim`, `.rpc`): the drive and response format
//! of rig controllers and durability tools.
//!
//! Layout. The header is `NUM_HEADER_BLOCKS` blocks of 512 bytes, each holding four 128-byte records
//! of a 32-byte keyword and a 96-byte value, NUL padded. The first three records are `FORMAT`,
//! `NUM_HEADER_BLOCKS` and `NUM_PARAMS` (the number of records in use); the others follow in any
//! order and the records after `NUM_PARAMS` are zero-filled. Data starts at
//! `NUM_HEADER_BLOCKS · 512` and is stored group by group: a group holds `PTS_PER_GROUP` points of
//! channel 1, then of channel 2, …; the last group is padded to full size. The record length is
//! `FRAMES · PTS_PER_FRAME` points, half a frame less when `HALF_FRAMES` is 1. Samples are int16
//! (`DATA_TYPE SHORT_INTEGER`, the default when the key is absent; engineering value = integer ×
//! `SCALE.CHAN_n`) or IEEE float32 (`FLOATING_POINT`), little-endian for `FORMAT BINARY` and
//! `BINARY_IEEE_LITTLE_END`, big-endian for `BINARY_IEEE_BIG_END`. `DELTA_T` is the sample interval;
//! `DESC.CHAN_n` and `UNITS.CHAN_n` name the channels.
//!
//! Reading is defensive: every size is checked against the file before anything is allocated, and
//! every error names the key or the byte offset. A header whose bytes are swapped in pairs (a file
//! moved through a 16-bit big-endian system) is recognised and swapped back, data included.
//!
//! Writing follows the layout byte for byte. Lengths that are not a whole number of frames are
//! padded with zeros to the frame, as RPC tools do, and the true length is kept in the record
//! `REVERSO.SAMPLES`, which this reader honours (other readers see the padded record).

use super::{ReadOptions, WriteFailure, WriteOptions};
use crate::signal::Signals;
use std::io::Write;

/// Bytes in a header block.
pub const BLOCK: usize = 512;
/// Bytes in a header record.
pub const RECORD: usize = 128;
/// Bytes of a record's keyword.
pub const KEY_LEN: usize = 32;
/// Bytes of a record's value.
pub const VALUE_LEN: usize = 96;
/// The integer full scale MTS writes by default.
pub const DEFAULT_INT_FULL_SCALE: i64 = 32752;

/// Sample encoding of an RPC III file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum RpcData {
    /// int16 × per-channel scale.
    ShortInteger,
    /// IEEE float32.
    FloatingPoint,
}

/// What the RPC writer is asked to do.
#[derive(Debug, Clone, PartialEq)]
pub struct RpcOptions {
    /// Sample encoding (default int16).
    pub data: RpcData,
    /// `TIME_TYPE` (default from the extension: DRIVE for `.drv`, RESPONSE otherwise).
    pub time_type: Option<String>,
    /// Points per frame (default 1024).
    pub pts_per_frame: usize,
    /// Points per group (default 2048; a multiple of the frame).
    pub pts_per_group: usize,
    /// `INT_FULL_SCALE` (default 32752).
    pub int_full_scale: i64,
    /// `DATE` record (default: now, UTC, as `dd-Mon-yyyy hh:mm:ss`).
    pub date: Option<String>,
}

impl Default for RpcOptions {
    fn default() -> Self {
        RpcOptions {
            data: RpcData::ShortInteger,
            time_type: None,
            pts_per_frame: 1024,
            pts_per_group: 2048,
            int_full_scale: DEFAULT_INT_FULL_SCALE,
            date: None,
        }
    }
}

/// Decodes a fixed-width, NUL-padded text field: bytes as Latin-1 (no byte is invalid), trimmed,
/// with one pair of surrounding quotes removed.
fn text(field: &[u8]) -> String {
    let end = field.iter().position(|b| *b == 0).unwrap_or(field.len());
    let s: String = field[..end].iter().map(|&b| b as char).collect();
    let t = s.trim();
    let t = if t.len() >= 2
        && ((t.starts_with('\'') && t.ends_with('\'')) || (t.starts_with('"') && t.ends_with('"')))
    {
        &t[1..t.len() - 1]
    } else {
        t
    };
    t.trim().to_string()
}

/// A header record as read: keyword, value and the byte offset of the record.
struct Rec {
    key: String,
    value: String,
    offset: usize,
}

struct Header {
    recs: Vec<Rec>,
}

impl Header {
    fn find(&self, key: &str) -> Option<&Rec> {
        self.recs.iter().find(|r| r.key.eq_ignore_ascii_case(key))
    }

    fn required(&self, key: &str) -> Result<&Rec, String> {
        self.find(key).ok_or_else(|| {
            format!("the header has no `{key}` record, which RPC III time histories must have")
        })
    }

    fn int(rec: &Rec, lo: i64, hi: i64) -> Result<i64, String> {
        let v: i64 = rec
            .value
            .parse::<i64>()
            .or_else(|_| {
                rec.value
                    .parse::<f64>()
                    .ok()
                    .filter(|f| f.fract() == 0.0 && f.abs() < 9e15)
                    .map(|f| f as i64)
                    .ok_or(())
            })
            .map_err(|_| {
                format!(
                    "header record `{}` (byte offset {}) has the value `{}`, not an integer",
                    rec.key, rec.offset, rec.value
                )
            })?;
        if v < lo || v > hi {
            return Err(format!(
                "header record `{}` (byte offset {}) is {v}, outside the sensible range {lo}..={hi}",
                rec.key, rec.offset
            ));
        }
        Ok(v)
    }

    fn req_int(&self, key: &str, lo: i64, hi: i64) -> Result<i64, String> {
        Header::int(self.required(key)?, lo, hi)
    }

    fn opt_int(&self, key: &str, default: i64, lo: i64, hi: i64) -> Result<i64, String> {
        match self.find(key) {
            Some(r) => Header::int(r, lo, hi),
            None => Ok(default),
        }
    }

    fn float(rec: &Rec) -> Result<f64, String> {
        rec.value
            .parse::<f64>()
            .ok()
            .filter(|f| f.is_finite())
            .ok_or_else(|| {
                format!(
                    "header record `{}` (byte offset {}) has the value `{}`, not a number",
                    rec.key, rec.offset, rec.value
                )
            })
    }
}

fn swap_pairs(bytes: &mut [u8]) {
    for p in bytes.chunks_exact_mut(2) {
        p.swap(0, 1);
    }
}

/// Reads an RPC III file's bytes.
pub fn read(file: &[u8], opts: &ReadOptions) -> Result<Signals, String> {
    read_stream(file, file.len() as u64, opts)
}

/// Reads an RPC III stream of `size` bytes: the header first, checked against `size`, then the
/// samples piece by piece straight into the channel-major record (the file is never held whole).
pub fn read_stream<R: std::io::Read>(
    mut r: R,
    size: u64,
    _opts: &ReadOptions,
) -> Result<Signals, String> {
    let file_len = usize::try_from(size)
        .map_err(|_| format!("{size} bytes are more than this machine can address"))?;
    if file_len < 3 * RECORD {
        return Err(format!(
            "{file_len} bytes are too few for an RPC III header (the first three records alone \
             take {})",
            3 * RECORD
        ));
    }
    let mut head = vec![0u8; 3 * RECORD];
    fill(&mut r, &mut head, 0, "the header")?;
    let first = text(&head[..KEY_LEN]);
    let swapped = if first == "FORMAT" {
        false
    } else {
        let mut key = head[..KEY_LEN].to_vec();
        swap_pairs(&mut key);
        if text(&key) != "FORMAT" {
            return Err(format!(
                "not an RPC III file: the first header record (byte offset 0) is `{first}`, not \
                 FORMAT"
            ));
        }
        true
    };
    if swapped {
        swap_pairs(&mut head);
    }
    let nblocks = header_blocks(&head, file_len)?;
    // the header is at most the file (checked by header_blocks)
    head.resize(nblocks * BLOCK, 0);
    fill(&mut r, &mut head[3 * RECORD..], 3 * RECORD, "the header")?;
    if swapped {
        swap_pairs(&mut head[3 * RECORD..]);
    }
    let h = header(&head, nblocks)?;
    let l = Layout::of(&h, nblocks, file_len)?;
    let (scales, names, units) = channel_labels(&h, l.channels, l.data)?;
    let out = decode(&mut r, &l, &scales, swapped)?;
    let fs = super::snap_fs(1.0 / l.dt);
    let mut meta: Vec<(String, String)> = h.recs.into_iter().map(|r| (r.key, r.value)).collect();
    if swapped {
        meta.push(("REVERSO.BYTE_SWAPPED".into(), "1".into()));
    }
    Signals::from_channel_major(fs, names, units, out)
        .map(|s| s.with_meta(meta))
        .map_err(super::signal_error)
}

/// Reads exactly `buf.len()` bytes, which begin at byte offset `at` of the file, or says where
/// the file ended.
fn fill<R: std::io::Read>(r: &mut R, buf: &mut [u8], at: usize, what: &str) -> Result<(), String> {
    r.read_exact(buf).map_err(|e| {
        format!(
            "{what} ends early: {} bytes from byte offset {at} could not be read ({}); is the \
             file truncated, or was it changed while it was read?",
            buf.len(),
            super::os_message(&e)
        )
    })
}

/// The number of header blocks, from the first three records (in native byte order), after
/// checking that they are FORMAT, NUM_HEADER_BLOCKS, NUM_PARAMS and that the header fits the file.
fn header_blocks(first: &[u8], file_len: usize) -> Result<usize, String> {
    for (i, want) in ["FORMAT", "NUM_HEADER_BLOCKS", "NUM_PARAMS"]
        .iter()
        .enumerate()
    {
        let r = rec_at(first, i);
        if r.key != *want {
            return Err(format!(
                "header record {} (byte offset {}) is `{}`; RPC III files begin with FORMAT, \
                 NUM_HEADER_BLOCKS, NUM_PARAMS",
                i + 1,
                r.offset,
                r.key
            ));
        }
    }
    let max_blocks = (file_len / BLOCK).max(1) as i64;
    let nblocks = Header::int(&rec_at(first, 1), 1, max_blocks)
        .map_err(|e| format!("{e} (the file holds {file_len} bytes; is it truncated?)"))?;
    Ok(nblocks as usize)
}

/// Header record `i` of the header bytes `head`.
fn rec_at(head: &[u8], i: usize) -> Rec {
    let o = i * RECORD;
    Rec {
        key: text(&head[o..o + KEY_LEN]),
        value: text(&head[o + KEY_LEN..o + RECORD]),
        offset: o,
    }
}

/// The header records of the `nblocks` header blocks `head` (in native byte order; the first
/// three records already checked by `header_blocks`).
fn header(head: &[u8], nblocks: usize) -> Result<Header, String> {
    let nparams = Header::int(&rec_at(head, 2), 3, (nblocks * BLOCK / RECORD) as i64)
        .map_err(|e| format!("{e}: NUM_PARAMS counts the records in NUM_HEADER_BLOCKS × 4 slots"))?
        as usize;
    let mut recs: Vec<Rec> = Vec::with_capacity(nparams);
    for i in 0..nparams {
        let r = rec_at(head, i);
        if r.key.is_empty() {
            continue;
        }
        // a record said twice must say the same: which of two CHANNELS or SCALEs is meant
        // cannot be guessed
        if let Some(first) = recs.iter().find(|q| q.key.eq_ignore_ascii_case(&r.key)) {
            if first.value != r.value {
                return Err(format!(
                    "header record `{}` is given twice with different values: `{}` at byte \
                     offset {} and `{}` at byte offset {}; a header must say it once — correct \
                     the file with the tool that wrote it",
                    r.key, first.value, first.offset, r.value, r.offset
                ));
            }
            continue;
        }
        recs.push(r);
    }
    Ok(Header { recs })
}

/// Where the samples are and how they are stored, from the header (every count checked against
/// the file's size before anything is allocated).
struct Layout {
    big: bool,
    data: RpcData,
    bps: usize,
    channels: usize,
    ppf: usize,
    ppg: usize,
    fpg: usize,
    groups: usize,
    last_frames: usize,
    pad_last: bool,
    data_start: usize,
    /// Samples per channel kept.
    len: usize,
    dt: f64,
}

impl Layout {
    fn of(h: &Header, nblocks: usize, file_len: usize) -> Result<Layout, String> {
        let format = h.required("FORMAT")?.value.to_ascii_uppercase();
        let big = match format.as_str() {
            "BINARY" | "BINARY_IEEE_LITTLE_END" => false,
            "BINARY_IEEE_BIG_END" => true,
            "ASCII" => {
                return Err(
                    "FORMAT ASCII RPC III files are not supported; convert them to \
                            BINARY_IEEE_LITTLE_END with the tool that wrote them"
                        .into(),
                )
            }
            other => {
                return Err(format!(
                    "FORMAT `{other}` (byte offset 0) is not an RPC III format; expected BINARY, \
                     BINARY_IEEE_LITTLE_END or BINARY_IEEE_BIG_END"
                ))
            }
        };
        if let Some(ft) = h.find("FILE_TYPE") {
            if !ft.value.eq_ignore_ascii_case("TIME_HISTORY") {
                return Err(format!(
                    "FILE_TYPE is `{}` (byte offset {}); only TIME_HISTORY files hold time histories",
                    ft.value, ft.offset
                ));
            }
        }
        let data = match h.find("DATA_TYPE").map(|r| r.value.to_ascii_uppercase()) {
            None => RpcData::ShortInteger,
            Some(v) if v == "SHORT_INTEGER" => RpcData::ShortInteger,
            Some(v) if v == "FLOATING_POINT" => RpcData::FloatingPoint,
            Some(v) => {
                let r = h.find("DATA_TYPE").map_or(0, |r| r.offset);
                return Err(format!(
                    "DATA_TYPE `{v}` (byte offset {r}) is not supported; expected SHORT_INTEGER or \
                     FLOATING_POINT"
                ));
            }
        };
        let bps = match data {
            RpcData::ShortInteger => 2usize,
            RpcData::FloatingPoint => 4,
        };
        let channels = h.req_int("CHANNELS", 1, 65_535)? as usize;
        let ppf = h.req_int("PTS_PER_FRAME", 1, 1 << 24)? as usize;
        let ppg = h.req_int("PTS_PER_GROUP", 1, 1 << 26)? as usize;
        if !ppg.is_multiple_of(ppf) {
            return Err(format!(
                "PTS_PER_GROUP {ppg} is not a whole number of frames of PTS_PER_FRAME {ppf}"
            ));
        }
        let data_start = nblocks * BLOCK;
        let avail = file_len.saturating_sub(data_start);
        // FRAMES may not exceed what the file could hold even if it were one channel of packed data
        let frames_cap = (avail / (bps * ppf).max(1)) as i64;
        let frames_rec = h.required("FRAMES")?;
        let frames = Header::int(frames_rec, 0, i64::MAX)? as usize;
        if frames as i64 > frames_cap {
            return Err(format!(
                "FRAMES {frames} (byte offset {}) × PTS_PER_FRAME {ppf} points cannot fit in the {avail} \
                 data bytes after byte offset {data_start} (truncated file, or wrong FRAMES)",
                frames_rec.offset
            ));
        }
        let half = h.opt_int("HALF_FRAMES", 0, 0, 1)? as usize;
        let dt = Header::float(h.required("DELTA_T")?)?;
        if dt <= 0.0 {
            return Err(format!("DELTA_T {dt} s is not positive"));
        }
        let fpg = ppg / ppf;
        let groups = frames.div_ceil(fpg);
        let padded = groups
            .checked_mul(ppg)
            .and_then(|x| x.checked_mul(channels))
            .and_then(|x| x.checked_mul(bps))
            .ok_or("CHANNELS × FRAMES × PTS_PER_FRAME overflows")?;
        // Some writers do not pad the last group: accept exactly that layout too.
        let last_frames = frames - groups.saturating_sub(1) * fpg;
        let unpadded = if groups == 0 {
            0
        } else {
            padded - (fpg - last_frames) * ppf * channels * bps
        };
        // The file must end where its header says: a padded last group (what MTS and Reverso
        // write) or, from writers that do not pad, a last group of its real frames. Anything else
        // is a file cut short (a copy or a controller's write still in progress) or one with bytes
        // after the record, and its samples cannot be trusted: refused with the byte counts.
        let pad_last = if avail == padded {
            true
        } else if groups > 0 && avail == unpadded {
            false
        } else {
            let expect = if unpadded == padded {
                format!("{padded} bytes")
            } else {
                format!("{padded} bytes (the last group padded) or {unpadded} (not padded)")
            };
            let end = data_start + padded.min(unpadded);
            let how = if avail < unpadded {
                format!(
                    "the file is {} bytes short: truncated, or still being written (wait for the                      writer to finish, or copy the file again)",
                    unpadded - avail
                )
            } else {
                format!(
                    "{} bytes follow the record's end at byte offset {end}: CHANNELS/FRAMES do not                      match the file, or something was appended to it",
                    avail - if avail > padded { padded } else { unpadded }
                )
            };
            return Err(format!(
                "the data section from byte offset {data_start} holds {avail} bytes but CHANNELS \
                 {channels} × FRAMES {frames} × PTS_PER_FRAME {ppf} of {bps}-byte samples in \
                 groups of PTS_PER_GROUP {ppg} need {expect}; {how}"
            ));
        };
        let mut len = frames * ppf;
        if half == 1 {
            len = len.saturating_sub(ppf / 2);
        }
        if let Some(r) = h.find("REVERSO.SAMPLES") {
            let n = Header::int(r, 0, len as i64)? as usize;
            len = n;
        }
        Ok(Layout {
            big,
            data,
            bps,
            channels,
            ppf,
            ppg,
            fpg,
            groups,
            last_frames,
            pad_last,
            data_start,
            len,
            dt,
        })
    }
}

/// Per channel: the integer scale (1 for floats), a unique name and the unit.
type Labels = (Vec<f64>, Vec<String>, Vec<String>);

fn channel_labels(h: &Header, channels: usize, data: RpcData) -> Result<Labels, String> {
    let mut scales = Vec::with_capacity(channels);
    let mut names = Vec::with_capacity(channels);
    let mut units = Vec::with_capacity(channels);
    for c in 0..channels {
        scales.push(match h.find(&format!("SCALE.CHAN_{}", c + 1)) {
            Some(r) if data == RpcData::ShortInteger => {
                let v = Header::float(r)?;
                if v <= 0.0 {
                    return Err(format!(
                        "header record `{}` (byte offset {}) is {}: a channel's scale (its \
                         engineering value per integer step) must be a positive number",
                        r.key, r.offset, r.value
                    ));
                }
                v
            }
            _ => 1.0,
        });
        let name = h
            .find(&format!("DESC.CHAN_{}", c + 1))
            .map(|r| r.value.clone())
            .filter(|v| !v.is_empty())
            .unwrap_or_else(|| crate::signal::default_name(c));
        // channel names must be unique; labs do reuse descriptions
        let mut unique = name.clone();
        let mut k = 2;
        while names.contains(&unique) {
            unique = format!("{name} ({k})");
            k += 1;
        }
        names.push(unique);
        units.push(
            h.find(&format!("UNITS.CHAN_{}", c + 1))
                .map(|r| r.value.clone())
                .unwrap_or_default(),
        );
    }
    Ok((scales, names, units))
}

/// Bytes decoded per piece of a streamed read (a multiple of every sample size).
const PIECE: usize = 1 << 16;

/// The samples, channel-major, group by group (the last group padded or not, as found), read
/// from `r` (positioned at the data section) piece by piece into the record.
fn decode<R: std::io::Read>(
    r: &mut R,
    l: &Layout,
    scales: &[f64],
    swapped: bool,
) -> Result<Vec<f64>, String> {
    let Layout {
        big,
        data,
        bps,
        channels,
        ppf,
        ppg,
        fpg,
        groups,
        last_frames,
        pad_last,
        data_start,
        len,
        ..
    } = *l;
    // allocated only now that the header's sizes are known to fit the file
    let mut out = vec![0.0f64; channels * len];
    let mut buf = vec![0u8; PIECE];
    let mut at = data_start;
    for g in 0..groups {
        let frames_in = if g + 1 == groups && !pad_last {
            last_frames
        } else {
            fpg
        };
        let pts = frames_in * ppf;
        let first = g * ppg;
        // points of this group that are part of the record (the rest is padding)
        let take = len.saturating_sub(first).min(pts);
        for (c, &k) in scales.iter().enumerate().take(channels) {
            let base = c * len + first.min(len);
            let mut done = 0;
            while done < pts {
                let n = (PIECE / bps).min(pts - done);
                let piece = &mut buf[..n * bps];
                fill(
                    r,
                    piece,
                    at,
                    &format!("the data section (group {}, channel {})", g + 1, c + 1),
                )?;
                if swapped {
                    swap_pairs(piece);
                }
                let keep = take.saturating_sub(done).min(n);
                let dst = &mut out[base + done..base + done + keep];
                let src = &piece[..keep * bps];
                match (data, big) {
                    (RpcData::ShortInteger, false) => {
                        for (d, b) in dst.iter_mut().zip(src.chunks_exact(2)) {
                            *d = i16::from_le_bytes([b[0], b[1]]) as f64 * k;
                        }
                    }
                    (RpcData::ShortInteger, true) => {
                        for (d, b) in dst.iter_mut().zip(src.chunks_exact(2)) {
                            *d = i16::from_be_bytes([b[0], b[1]]) as f64 * k;
                        }
                    }
                    (RpcData::FloatingPoint, false) => {
                        for (d, b) in dst.iter_mut().zip(src.chunks_exact(4)) {
                            *d = f32::from_le_bytes([b[0], b[1], b[2], b[3]]) as f64;
                        }
                    }
                    (RpcData::FloatingPoint, true) => {
                        for (d, b) in dst.iter_mut().zip(src.chunks_exact(4)) {
                            *d = f32::from_be_bytes([b[0], b[1], b[2], b[3]]) as f64;
                        }
                    }
                }
                done += n;
                at += n * bps;
            }
        }
    }
    Ok(out)
}

/// Keys the writer always produces itself; a signal's metadata records with these keys (or
/// matching the per-channel patterns) are not copied.
fn regenerated(key: &str) -> bool {
    const FIXED: &[&str] = &[
        "FORMAT",
        "NUM_HEADER_BLOCKS",
        "NUM_PARAMS",
        "FILE_TYPE",
        "TIME_TYPE",
        "DELTA_T",
        "CHANNELS",
        "DATE",
        "OPERATION",
        "PTS_PER_FRAME",
        "PTS_PER_GROUP",
        "FRAMES",
        "DATA_TYPE",
        "HALF_FRAMES",
        "INT_FULL_SCALE",
        "REPEATS",
        "BYPASS_FILTER",
        "PARTITIONS",
        "REVERSO.SAMPLES",
        "REVERSO.BYTE_SWAPPED",
    ];
    let k = key.to_ascii_uppercase();
    FIXED.contains(&k.as_str())
        || k.starts_with("PART.")
        || [
            "DESC.CHAN_",
            "UNITS.CHAN_",
            "SCALE.CHAN_",
            "LOWER_LIMIT.CHAN_",
            "UPPER_LIMIT.CHAN_",
        ]
        .iter()
        .any(|p| k.starts_with(p))
}

/// The int16 quantisation step (`SCALE.CHAN_n`) the writer uses for each channel: max |x| divided
/// by the integer full scale (1 for an all-zero channel). Round trips are within half of it.
pub fn quantisation_steps(sig: &Signals, int_full_scale: i64) -> Vec<f64> {
    sig.max_abs()
        .into_iter()
        .map(|m| {
            if m > 0.0 {
                m / int_full_scale as f64
            } else {
                1.0
            }
        })
        .collect()
}

fn record(key: &str, value: &str) -> Result<[u8; RECORD], WriteFailure> {
    if key.len() > KEY_LEN || !key.is_ascii() {
        return Err(WriteFailure::Data(format!(
            "RPC III header keyword `{key}` must be ASCII of at most {KEY_LEN} bytes"
        )));
    }
    let v: Vec<u8> = value
        .chars()
        .map(|c| if (c as u32) < 256 { c as u8 } else { b'?' })
        .collect();
    if v.len() > VALUE_LEN {
        return Err(WriteFailure::Data(format!(
            "RPC III header value of `{key}` is {} bytes; at most {VALUE_LEN} fit (`{value}`)",
            v.len()
        )));
    }
    let mut r = [0u8; RECORD];
    r[..key.len()].copy_from_slice(key.as_bytes());
    r[KEY_LEN..KEY_LEN + v.len()].copy_from_slice(&v);
    Ok(r)
}

fn num(v: f64) -> String {
    let mut s = String::new();
    super::csv::push_f64(&mut s, v);
    s
}

/// `dd-Mon-yyyy hh:mm:ss` (UTC) of now — or of `SOURCE_DATE_EPOCH` (seconds since 1970) when
/// that is set, so that the same script gives the same bytes — the form RPC tools write in
/// `DATE`.
pub fn rpc_date_now() -> String {
    const MON: [&str; 12] = [
        "Jan", "Feb", "Mar", "Apr", "May", "Jun", "Jul", "Aug", "Sep", "Oct", "Nov", "Dec",
    ];
    // the reproducible-builds convention: a given SOURCE_DATE_EPOCH is the date of every file
    let secs = std::env::var("SOURCE_DATE_EPOCH")
        .ok()
        .and_then(|v| v.trim().parse::<i64>().ok())
        .unwrap_or_else(|| {
            std::time::SystemTime::now()
                .duration_since(std::time::UNIX_EPOCH)
                .map(|d| d.as_secs() as i64)
                .unwrap_or(0)
        });
    let (y, m, d) = super::civil_from_days(secs.div_euclid(86_400));
    let r = secs.rem_euclid(86_400);
    format!(
        "{d:02}-{}-{y:04} {:02}:{:02}:{:02}",
        MON[(m - 1) as usize],
        r / 3600,
        (r / 60) % 60,
        r % 60
    )
}

/// Writes an RPC III time history (little-endian IEEE), laid out as the module header describes.
pub fn write(
    sig: &Signals,
    w: &mut dyn Write,
    opts: &WriteOptions,
    default_time_type: &str,
) -> Result<(), WriteFailure> {
    let o = &opts.rpc;
    let ch = sig.channels();
    if ch == 0 {
        return Err(WriteFailure::Data(
            "an RPC III file needs at least one channel".into(),
        ));
    }
    if o.pts_per_frame == 0
        || o.pts_per_group == 0
        || !o.pts_per_group.is_multiple_of(o.pts_per_frame)
    {
        return Err(WriteFailure::Data(format!(
            "pts_per_group {} must be a positive multiple of pts_per_frame {}",
            o.pts_per_group, o.pts_per_frame
        )));
    }
    if !(1..=32767).contains(&o.int_full_scale) {
        return Err(WriteFailure::Data(format!(
            "INT_FULL_SCALE {} must lie in 1..=32767",
            o.int_full_scale
        )));
    }
    let ppf = o.pts_per_frame;
    let fpg = o.pts_per_group / ppf;
    let len = sig.len();
    let frames = len.div_ceil(ppf);
    let groups = frames.div_ceil(fpg);
    let int = o.data == RpcData::ShortInteger;
    let scales = if int {
        quantisation_steps(sig, o.int_full_scale)
    } else {
        vec![1.0; ch]
    };
    let time_type = o
        .time_type
        .clone()
        .unwrap_or_else(|| default_time_type.to_string());
    let mut recs: Vec<(String, String)> = vec![
        ("FORMAT".into(), "BINARY_IEEE_LITTLE_END".into()),
        ("NUM_HEADER_BLOCKS".into(), String::new()),
        ("NUM_PARAMS".into(), String::new()),
        ("FILE_TYPE".into(), "TIME_HISTORY".into()),
        ("TIME_TYPE".into(), time_type),
        ("DELTA_T".into(), num(1.0 / sig.fs())),
        ("CHANNELS".into(), ch.to_string()),
        ("DATE".into(), o.date.clone().unwrap_or_else(rpc_date_now)),
        ("OPERATION".into(), "REVERSO".into()),
        ("PTS_PER_FRAME".into(), ppf.to_string()),
        ("PTS_PER_GROUP".into(), o.pts_per_group.to_string()),
        ("FRAMES".into(), frames.to_string()),
        (
            "DATA_TYPE".into(),
            if int {
                "SHORT_INTEGER"
            } else {
                "FLOATING_POINT"
            }
            .into(),
        ),
        ("HALF_FRAMES".into(), "0".into()),
        ("REPEATS".into(), "1".into()),
        ("BYPASS_FILTER".into(), "0".into()),
        ("INT_FULL_SCALE".into(), o.int_full_scale.to_string()),
        ("PARTITIONS".into(), "1".into()),
        ("PART.CHAN_1".into(), "1".into()),
        ("PART.NCHAN_1".into(), ch.to_string()),
    ];
    if len != frames * ppf {
        recs.push(("REVERSO.SAMPLES".into(), len.to_string()));
    }
    let maxes = sig.max_abs();
    for c in 0..ch {
        let n = c + 1;
        recs.push((format!("DESC.CHAN_{n}"), sig.names()[c].clone()));
        recs.push((format!("UNITS.CHAN_{n}"), sig.units()[c].clone()));
        recs.push((format!("SCALE.CHAN_{n}"), num(scales[c])));
        recs.push((format!("LOWER_LIMIT.CHAN_{n}"), num(-maxes[c])));
        recs.push((format!("UPPER_LIMIT.CHAN_{n}"), num(maxes[c])));
    }
    for (k, v) in sig.meta() {
        if !regenerated(k) {
            recs.push((k.clone(), v.clone()));
        }
    }
    let nparams = recs.len();
    let nblocks = nparams.div_ceil(BLOCK / RECORD);
    recs[1].1 = nblocks.to_string();
    recs[2].1 = nparams.to_string();
    let mut header = Vec::with_capacity(nblocks * BLOCK);
    for (k, v) in &recs {
        header.extend_from_slice(&record(k, v)?);
    }
    header.resize(nblocks * BLOCK, 0);
    w.write_all(&header)?;

    let ppg = o.pts_per_group;
    let bps = if int { 2 } else { 4 };
    let mut buf: Vec<u8> = vec![0; ppg * bps];
    let fsc = o.int_full_scale;
    for g in 0..groups {
        let first = g * ppg;
        for (c, x) in sig.iter_channels().enumerate() {
            let end = (first + ppg).min(len);
            let part = if first < len { &x[first..end] } else { &[][..] };
            if int {
                let k = 1.0 / scales[c];
                let lim = fsc as f64;
                for (o, v) in buf.chunks_exact_mut(2).zip(part) {
                    // clamp first, in floating point, so the loop stays branch-free
                    let y = (v * k).clamp(-lim, lim);
                    let q = (y + 0.5f64.copysign(y)) as i32 as i16;
                    o.copy_from_slice(&q.to_le_bytes());
                }
            } else {
                for (o, v) in buf.chunks_exact_mut(4).zip(part) {
                    o.copy_from_slice(&(*v as f32).to_le_bytes());
                }
            }
            buf[part.len() * bps..].fill(0); // the last group is padded to full size
            w.write_all(&buf)?;
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::WriteOptions;

    fn rec(k: &str, v: &str) -> Vec<u8> {
        let mut r = vec![0u8; RECORD];
        r[..k.len()].copy_from_slice(k.as_bytes());
        r[KEY_LEN..KEY_LEN + v.len()].copy_from_slice(v.as_bytes());
        r
    }

    /// A file built byte by byte from the specification, as another tool would write it: no
    /// DATA_TYPE (so SHORT_INTEGER), no INT_FULL_SCALE, a vendor record, records out of order, an
    /// over-allocated header (5 blocks for 13 records, which need 4) and a padded last group.
    fn foreign_file() -> Vec<u8> {
        let mut f = Vec::new();
        f.extend(rec("FORMAT", "BINARY"));
        f.extend(rec("NUM_HEADER_BLOCKS", "5"));
        f.extend(rec("NUM_PARAMS", "13"));
        f.extend(rec("CHANNELS", "2"));
        f.extend(rec("VENDOR.SPECIFIC_THING", "yes"));
        f.extend(rec("DELTA_T", "0.001953125"));
        f.extend(rec("PTS_PER_GROUP", "4"));
        f.extend(rec("PTS_PER_FRAME", "2"));
        f.extend(rec("FRAMES", "3"));
        f.extend(rec("DESC.CHAN_1", "'Front left'"));
        f.extend(rec("UNITS.CHAN_1", "mm"));
        f.extend(rec("DESC.CHAN_2", "Strain"));
        f.extend(rec("SCALE.CHAN_2", "0.5"));
        f.resize(5 * BLOCK, 0);
        // group 1: ch1 points 0..4, ch2 points 0..4; group 2: ch1 4..6 + pad, ch2 4..6 + pad
        let ch1: [i16; 8] = [1, 2, 3, 4, 5, 6, 0, 0];
        let ch2: [i16; 8] = [-2, -4, -6, -8, -10, -12, 0, 0];
        for g in 0..2 {
            for ch in [&ch1, &ch2] {
                for v in &ch[g * 4..g * 4 + 4] {
                    f.extend(v.to_le_bytes());
                }
            }
        }
        f
    }

    #[test]
    fn reads_a_file_built_from_the_specification() {
        let s = read(&foreign_file(), &ReadOptions::default()).unwrap();
        assert_eq!(s.fs(), 512.0);
        assert_eq!(s.names(), &["Front left", "Strain"]);
        assert_eq!(s.units(), &["mm", ""]);
        assert_eq!(s.len(), 6);
        assert_eq!(s.channel(0), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_eq!(s.channel(1), &[-1.0, -2.0, -3.0, -4.0, -5.0, -6.0]);
        assert!(s
            .meta()
            .iter()
            .any(|(k, v)| k == "VENDOR.SPECIFIC_THING" && v == "yes"));
        assert_eq!(s.meta()[0], ("FORMAT".to_string(), "BINARY".to_string()));
    }

    #[test]
    fn unpadded_last_group_and_big_endian_and_swapped_headers() {
        // the same file without the padding of the last group
        let mut f = foreign_file();
        let start = 5 * BLOCK + 16; // after group 1
        let g2: Vec<u8> = [5i16, 6, -10, -12]
            .iter()
            .flat_map(|v| v.to_le_bytes())
            .collect();
        f.truncate(start);
        f.extend(g2);
        let s = read(&f, &ReadOptions::default()).unwrap();
        assert_eq!(s.channel(1), &[-1.0, -2.0, -3.0, -4.0, -5.0, -6.0]);
        // big endian float
        let mut b2 = Vec::new();
        b2.extend(rec("FORMAT", "BINARY_IEEE_BIG_END"));
        b2.extend(rec("NUM_HEADER_BLOCKS", "3"));
        b2.extend(rec("NUM_PARAMS", "9"));
        b2.extend(rec("CHANNELS", "1"));
        b2.extend(rec("DELTA_T", "0.01"));
        b2.extend(rec("PTS_PER_FRAME", "4"));
        b2.extend(rec("PTS_PER_GROUP", "4"));
        b2.extend(rec("FRAMES", "1"));
        b2.extend(rec("DATA_TYPE", "FLOATING_POINT"));
        b2.resize(3 * BLOCK, 0);
        for v in [1.5f32, -2.25, 3.0, 4.0] {
            b2.extend(v.to_be_bytes());
        }
        let s = read(&b2, &ReadOptions::default()).unwrap();
        assert_eq!(s.channel(0), &[1.5, -2.25, 3.0, 4.0]);
        assert_eq!(s.fs(), 100.0);
        // a whole file swapped in byte pairs reads the same
        let mut sw = foreign_file();
        swap_pairs(&mut sw);
        let s = read(&sw, &ReadOptions::default()).unwrap();
        // int16 data swapped in pairs becomes big-endian int16 read little-endian… and back
        assert_eq!(s.channel(0), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert!(s.meta().iter().any(|(k, _)| k == "REVERSO.BYTE_SWAPPED"));
    }

    #[test]
    fn conflicting_records_and_scales_that_are_no_scale_are_refused() {
        // SCALE.CHAN_2 (record 13, byte offset 12 × 128) of 0 and of −0.5
        for bad in ["0", "-0.5"] {
            let mut f = foreign_file();
            let o = 12 * RECORD + KEY_LEN;
            f[o..o + 4].fill(0);
            f[o..o + bad.len()].copy_from_slice(bad.as_bytes());
            let e = read(&f, &ReadOptions::default()).unwrap_err();
            assert!(
                e.contains("`SCALE.CHAN_2` (byte offset 1536)") && e.contains("positive number"),
                "{e}"
            );
        }
        // a second CHANNELS that disagrees (in the free slots of the over-allocated header)
        let mut f = foreign_file();
        let o = 3 * RECORD;
        let np = 2 * RECORD + KEY_LEN;
        f[np..np + 2].copy_from_slice(b"14");
        f[13 * RECORD..14 * RECORD].copy_from_slice(&rec("CHANNELS", "3"));
        let e = read(&f, &ReadOptions::default()).unwrap_err();
        assert!(
            e.contains("`CHANNELS` is given twice with different values: `2` at byte offset")
                && e.contains(&format!("{o}"))
                && e.contains("`3` at byte offset 1664"),
            "{e}"
        );
        // the same value twice is no conflict
        f[13 * RECORD..14 * RECORD].copy_from_slice(&rec("CHANNELS", "2"));
        assert!(read(&f, &ReadOptions::default()).is_ok());
    }

    #[test]
    fn errors_name_keys_and_offsets() {
        let e = |f: &[u8]| read(f, &ReadOptions::default()).unwrap_err();
        assert!(e(b"short").contains("too few"));
        assert!(e(&vec![b'x'; 600]).contains("not an RPC III file"));
        let f = foreign_file();
        // truncated data
        let msg = e(&f[..5 * BLOCK + 10]);
        assert!(msg.contains("FRAMES") || msg.contains("truncated"), "{msg}");
        // FRAMES inconsistent
        let mut g = f.clone();
        g[8 * RECORD + KEY_LEN..8 * RECORD + KEY_LEN + 3].copy_from_slice(b"999");
        let msg = e(&g);
        assert!(
            msg.contains("FRAMES 999") && msg.contains("byte offset 1024"),
            "{msg}"
        );
        // non-numeric value
        let mut g = f.clone();
        g[3 * RECORD + KEY_LEN] = b'x';
        let msg = e(&g);
        assert!(
            msg.contains("`CHANNELS` (byte offset 384) has the value `x`, not an integer"),
            "{msg}"
        );
        // missing mandatory key
        let mut g = f.clone();
        g[5 * RECORD..5 * RECORD + KEY_LEN].copy_from_slice(&[b'Z'; KEY_LEN]);
        assert!(e(&g).contains("no `DELTA_T` record"));
        // absurd header block count
        let mut g = f.clone();
        g[RECORD + KEY_LEN..RECORD + KEY_LEN + 6].copy_from_slice(b"999999");
        assert!(e(&g).contains("NUM_HEADER_BLOCKS"));
        // ASCII
        let mut g = f.clone();
        g[KEY_LEN..KEY_LEN + 6].copy_from_slice(b"ASCII\0");
        assert!(e(&g).contains("not supported"));
    }

    fn sig(ch: usize, n: usize) -> Signals {
        let data: Vec<f64> = (0..ch * n)
            .map(|k| ((k as f64) * 0.173).sin() * (1.0 + (k / n) as f64))
            .collect();
        Signals::from_channel_major(
            256.0,
            (0..ch).map(|c| format!("chan {c}")).collect(),
            (0..ch).map(|_| "N".to_string()).collect(),
            data,
        )
        .unwrap()
    }

    fn round(s: &Signals, data: RpcData) -> (Vec<u8>, Signals) {
        let mut out = Vec::new();
        let o = WriteOptions {
            rpc: RpcOptions {
                data,
                date: Some("14-Dec-2026 00:00:00".into()),
                ..RpcOptions::default()
            },
            ..WriteOptions::default()
        };
        write(s, &mut out, &o, "RESPONSE").unwrap();
        let back = read(&out, &ReadOptions::default()).unwrap();
        (out, back)
    }

    #[test]
    fn round_trips_for_many_shapes() {
        for ch in [1usize, 2, 5, 24, 128] {
            for n in [1usize, 1000, 1024, 2048, 2049, 5000] {
                let s = sig(ch, n);
                let (bytes, back) = round(&s, RpcData::ShortInteger);
                assert_eq!(back.len(), n);
                assert_eq!(back.names(), s.names());
                assert_eq!(back.units(), s.units());
                assert_eq!(back.fs(), 256.0);
                let steps = quantisation_steps(&s, DEFAULT_INT_FULL_SCALE);
                for (c, step) in steps.iter().enumerate() {
                    for (a, b) in s.channel(c).iter().zip(back.channel(c)) {
                        assert!((a - b).abs() <= step * 0.5 * (1.0 + 1e-12));
                    }
                }
                // the layout: header blocks, then whole padded groups
                let nparams = 20 + 5 * ch + usize::from(n % 1024 != 0);
                let hdr = nparams.div_ceil(4) * BLOCK;
                let groups = n.div_ceil(1024).div_ceil(2);
                assert_eq!(bytes.len(), hdr + groups * 2048 * ch * 2, "ch {ch} n {n}");
                let (_, backf) = round(&s, RpcData::FloatingPoint);
                for (a, b) in s.data().iter().zip(backf.data()) {
                    assert_eq!(*b, *a as f32 as f64);
                }
            }
        }
    }

    #[test]
    fn zero_frames_is_an_empty_record() {
        let mut f = foreign_file();
        f[8 * RECORD + KEY_LEN] = b'0';
        let s = read(&f[..5 * BLOCK], &ReadOptions::default()).unwrap();
        assert_eq!((s.channels(), s.len()), (2, 0));
    }

    #[test]
    fn half_frames_shorten_the_record() {
        let mut f = foreign_file();
        // one more record inside NUM_PARAMS: HALF_FRAMES 1
        f[2 * RECORD + KEY_LEN..2 * RECORD + KEY_LEN + 2].copy_from_slice(b"14");
        f[13 * RECORD..14 * RECORD].copy_from_slice(&rec("HALF_FRAMES", "1"));
        let s = read(&f, &ReadOptions::default()).unwrap();
        assert_eq!(s.channel(0), &[1.0, 2.0, 3.0, 4.0, 5.0]);
    }

    #[test]
    fn header_records_follow_the_layout() {
        let s = sig(2, 3000).with_meta(vec![
            ("FRAMES".into(), "1".into()),       // stale: regenerated
            ("TEST.LAB".into(), "Bay 3".into()), // user record: kept
        ]);
        let (bytes, back) = round(&s, RpcData::ShortInteger);
        assert_eq!(&bytes[..6], b"FORMAT");
        assert_eq!(&bytes[KEY_LEN..KEY_LEN + 22], b"BINARY_IEEE_LITTLE_END");
        assert!(bytes[KEY_LEN + 22..RECORD].iter().all(|b| *b == 0));
        assert_eq!(text(&bytes[RECORD..RECORD + KEY_LEN]), "NUM_HEADER_BLOCKS");
        let meta = back.meta();
        let get = |k: &str| meta.iter().find(|(kk, _)| kk == k).map(|(_, v)| v.as_str());
        assert_eq!(get("FRAMES"), Some("3"));
        assert_eq!(get("TEST.LAB"), Some("Bay 3"));
        assert_eq!(get("TIME_TYPE"), Some("RESPONSE"));
        assert_eq!(get("DATE"), Some("14-Dec-2026 00:00:00"));
        assert_eq!(get("REVERSO.SAMPLES"), Some("3000"));
        let np: usize = get("NUM_PARAMS").unwrap().parse().unwrap();
        let nb: usize = get("NUM_HEADER_BLOCKS").unwrap().parse().unwrap();
        assert_eq!(nb, np.div_ceil(4));
        // records after NUM_PARAMS are zero-filled up to the block end
        assert!(bytes[np * RECORD..nb * BLOCK].iter().all(|b| *b == 0));
        // the second group starts with channel 1's points 2048..
        let scale: f64 = get("SCALE.CHAN_1").unwrap().parse().unwrap();
        let at = nb * BLOCK + 2 * 2048 * 2;
        let v = i16::from_le_bytes([bytes[at], bytes[at + 1]]) as f64 * scale;
        assert!((v - s.channel(0)[2048]).abs() <= scale / 2.0);
    }
}
