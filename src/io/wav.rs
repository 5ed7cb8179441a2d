//! WAV (RIFF/WAVE) files: any channel count; 8/16/24/32-bit integer PCM and 32-bit IEEE float.
//!
//! Headers are parsed by `hound`; sample data is decoded in bulk from the raw little-endian bytes
//! (no per-sample allocation or call), which keeps reading and writing bounded by the disk.
//!
//! **Integer scaling** (documented and reversible): an integer sample `s` of `b` bits stands for the
//! engineering value `x = s / 2^(b−1) · full_scale` (8-bit data is unsigned with offset 128 as the
//! format prescribes). `full_scale` is 1 unless the reader or writer is given another value. A writer
//! rounds `x / full_scale · 2^(b−1)` to the nearest integer and refuses values outside the
//! representable range rather than clipping them, so integer round trips are within half an LSB,
//! i.e. `full_scale / 2^b`. Float files store `x` as `f32`. WAV carries no channel names or units:
//! channels read back as `ch1…`, and `fs` must be a whole number of Hz.

use super::{ReadOptions, WavSample, WriteFailure, WriteOptions};
use crate::signal::{default_name, Signals};
use std::io::Write;

fn wav_error(e: hound::Error) -> String {
    match e {
        // the bytes are in memory: an I/O error of the decoder is the file ending too soon
        hound::Error::IoError(e) if e.kind() == std::io::ErrorKind::UnexpectedEof => {
            "the file ends inside its RIFF structure".to_string()
        }
        hound::Error::IoError(e) => format!("read failed: {}", super::os_message(&e)),
        hound::Error::FormatError(m) => format!("not a valid WAV file: {m}"),
        hound::Error::TooWide => "sample width too large for its container".to_string(),
        hound::Error::UnfinishedSample => "the data ends inside a sample frame".to_string(),
        hound::Error::Unsupported => "unsupported WAV variant".to_string(),
        hound::Error::InvalidSampleFormat => "invalid sample format".to_string(),
    }
}

/// A chunk id for messages: its four bytes as text where they are printable, else in hex.
fn chunk_id(id: &[u8]) -> String {
    if id.iter().all(|b| b.is_ascii_graphic() || *b == b' ') {
        format!("`{}`", String::from_utf8_lossy(id))
    } else {
        format!(
            "0x{}",
            id.iter().map(|b| format!("{b:02x}")).collect::<String>()
        )
    }
}

/// Where a file's RIFF structure breaks, by chunk and byte offset (said after the decoder's own
/// message, which names neither): a short or foreign header, a chunk that runs past the end of
/// the file, bytes after the last chunk, or a missing `fmt ` or `data` chunk.
pub fn where_it_breaks(file: &[u8]) -> String {
    where_it_breaks_in(file, file.len() as u64)
}

/// `where_it_breaks` from the first bytes of a file of `size` bytes (the chunks whose headers
/// lie in `prefix` are walked; the rest is judged by the size).
pub fn where_it_breaks_in(prefix: &[u8], size: u64) -> String {
    let file = prefix;
    let len = size as usize;
    if len < 12 || file.len() < 12 {
        return format!("the file has {len} bytes; a WAV file begins with a 12-byte RIFF header");
    }
    if &file[0..4] != b"RIFF" {
        return format!(
            "bytes 0–3 are {}, not `RIFF`: this is not a RIFF file",
            chunk_id(&file[0..4])
        );
    }
    if &file[8..12] != b"WAVE" {
        return format!(
            "bytes 8–11 are {}, not `WAVE`: a RIFF file of another kind",
            chunk_id(&file[8..12])
        );
    }
    let mut o = 12usize;
    let mut seen: Vec<(String, usize)> = Vec::new();
    while o + 8 <= file.len() {
        let id = &file[o..o + 4];
        let size =
            u32::from_le_bytes([file[o + 4], file[o + 5], file[o + 6], file[o + 7]]) as usize;
        let end = (o + 8).saturating_add(size);
        if end > file.len() {
            return format!(
                "chunk {} at byte offset {o} declares {size} bytes, but the file ends {} bytes \
                 into it (is it truncated?)",
                chunk_id(id),
                file.len() - (o + 8)
            );
        }
        seen.push((chunk_id(id), o));
        o = end + (size & 1);
    }
    if o < file.len() {
        return format!(
            "{} bytes at byte offset {o} after the last chunk are no chunk header",
            file.len() - o
        );
    }
    for need in ["`fmt `", "`data`"] {
        if !seen.iter().any(|(id, _)| id == need) {
            return format!("there is no {need} chunk");
        }
    }
    format!(
        "chunks: {}",
        seen.iter()
            .map(|(id, at)| format!("{id} at byte offset {at}"))
            .collect::<Vec<_>>()
            .join(", ")
    )
}

/// Reads a WAV file's bytes into engineering values.
pub fn read(file: &[u8], opts: &ReadOptions) -> Result<Signals, String> {
    read_stream(file, file.len() as u64, opts)
}

/// A reader that counts the bytes taken from it.
struct Counted<'n, R> {
    inner: R,
    n: &'n std::cell::Cell<u64>,
}

impl<R: std::io::Read> std::io::Read for Counted<'_, R> {
    fn read(&mut self, buf: &mut [u8]) -> std::io::Result<usize> {
        let n = self.inner.read(buf)?;
        self.n.set(self.n.get() + n as u64);
        Ok(n)
    }
}

/// Frames decoded per block of a streamed read.
const BLOCK_FRAMES: usize = 1 << 16;

/// Reads a WAV stream of `size` bytes into engineering values, decoding the samples block by
/// block straight into the channel-major record (the file is never held whole): the header and
/// the data chunk's size are checked against `size` before the record is allocated.
pub fn read_stream<R: std::io::Read>(
    mut r: R,
    size: u64,
    opts: &ReadOptions,
) -> Result<Signals, String> {
    use std::io::Read as _;
    let full_scale = opts.full_scale.unwrap_or(1.0);
    if !(full_scale.is_finite() && full_scale > 0.0) {
        return Err(format!(
            "full_scale {full_scale} is not a positive finite number"
        ));
    }
    // the first 64 KiB, kept to say where a broken header breaks
    let mut prefix = Vec::new();
    (&mut r)
        .take(64 << 10)
        .read_to_end(&mut prefix)
        .map_err(|e| format!("read failed: {}", super::os_message(&e)))?;
    let taken = std::cell::Cell::new(0u64);
    let mut src = Counted {
        inner: std::io::Cursor::new(&prefix[..]).chain(&mut r),
        n: &taken,
    };
    let reader = hound::WavReader::new(&mut src)
        .map_err(|e| format!("{}; {}", wav_error(e), where_it_breaks_in(&prefix, size)))?;
    let spec = reader.spec();
    let ch = spec.channels as usize;
    if ch == 0 {
        return Err("the header declares zero channels".into());
    }
    if spec.sample_rate == 0 {
        return Err("the header declares a sample rate of 0 Hz".into());
    }
    let total = reader.len() as usize;
    let frames = total / ch;
    let bits = spec.bits_per_sample;
    let float = spec.sample_format == hound::SampleFormat::Float;
    let bps = match (float, bits) {
        (true, 32) => 4usize,
        (false, 8) => 1,
        (false, 16) => 2,
        (false, 24) => 0, // container width 3 or 4: decoded by hound below
        (false, 32) => 4,
        (f, b) => {
            return Err(format!(
                "{}-bit {} samples are not supported; use 8/16/24/32-bit integer or 32-bit float",
                b,
                if f { "float" } else { "integer" }
            ))
        }
    };
    let k = full_scale / (1u64 << (bits - 1)) as f64;
    let data = if bps == 0 {
        // 24-bit samples in 3- or 4-byte containers: hound knows which, and decodes them
        let start = taken.get();
        check_data_size(start, total as u64 * 3, size)?;
        let mut data = vec![0.0f64; frames * ch];
        let mut reader = reader;
        for (i, s) in reader.samples::<i32>().enumerate().take(frames * ch) {
            let s = s.map_err(|e| format!("sample frame {}: {}", i / ch, wav_error(e)))?;
            data[(i % ch) * frames + i / ch] = s as f64 * k;
        }
        data
    } else {
        let start = taken.get();
        check_data_size(start, (total * bps) as u64, size)?;
        // allocated only now that the bytes are known to be there
        let mut data = vec![0.0f64; frames * ch];
        let frame_bytes = ch * bps;
        let mut buf = vec![0u8; BLOCK_FRAMES.min(frames.max(1)) * frame_bytes];
        let mut f0 = 0usize;
        while f0 < frames {
            let n = BLOCK_FRAMES.min(frames - f0);
            let block = &mut buf[..n * frame_bytes];
            src.read_exact(block).map_err(|e| {
                format!(
                    "the data chunk at byte offset {start} ends early, at frame {f0}: {}",
                    super::os_message(&e)
                )
            })?;
            let out = Out {
                data: &mut data,
                frames,
                f0,
            };
            match (float, bps) {
                (true, _) => deinterleave(block, ch, out, |b| f32::from_le_bytes(*b) as f64),
                (false, 1) => {
                    deinterleave(block, ch, out, |b: &[u8; 1]| (b[0] as i32 - 128) as f64 * k)
                }
                (false, 2) => deinterleave(block, ch, out, |b| i16::from_le_bytes(*b) as f64 * k),
                _ => deinterleave(block, ch, out, |b| i32::from_le_bytes(*b) as f64 * k),
            }
            f0 += n;
        }
        data
    };
    Signals::from_channel_major(
        spec.sample_rate as f64,
        (0..ch).map(default_name).collect(),
        vec![String::new(); ch],
        data,
    )
    .map_err(super::signal_error)
}

/// Refuses a data chunk at byte offset `start` that needs `want` bytes of a file of `size`.
fn check_data_size(start: u64, want: u64, size: u64) -> Result<(), String> {
    let have = size.saturating_sub(start);
    if have < want {
        return Err(format!(
            "the data chunk at byte offset {start} declares {want} bytes but the file holds only \
             {have} of them (truncated?)"
        ));
    }
    Ok(())
}

/// Where a block of frames goes: the channel-major record of `frames` frames, from frame `f0`.
struct Out<'a> {
    data: &'a mut [f64],
    frames: usize,
    f0: usize,
}

/// Decodes interleaved little-endian samples of `B` bytes straight into channel-major order.
fn deinterleave<const B: usize>(
    bytes: &[u8],
    ch: usize,
    out: Out<'_>,
    decode: impl Fn(&[u8; B]) -> f64,
) {
    let Out { data, frames, f0 } = out;
    for (f, frame) in bytes.chunks_exact(ch * B).enumerate() {
        for (c, b) in frame.chunks_exact(B).enumerate() {
            data[c * frames + f0 + f] = decode(b.try_into().expect("chunks of B bytes"));
        }
    }
}

const GUID_PCM: [u8; 16] = [
    0x01, 0x00, 0x00, 0x00, 0x00, 0x00, 0x10, 0x00, 0x80, 0x00, 0x00, 0xaa, 0x00, 0x38, 0x9b, 0x71,
];
const GUID_FLOAT: [u8; 16] = [
    0x03, 0x00, 0x00, 0x00, 0x00, 0x00, 0x10, 0x00, 0x80, 0x00, 0x00, 0xaa, 0x00, 0x38, 0x9b, 0x71,
];

/// Writes a WAV stream: plain PCM/IEEE-float headers for ≤ 2 channels of ≤ 16 bits or float,
/// WAVE_FORMAT_EXTENSIBLE otherwise (as the format prescribes for more channels or wider samples).
pub fn write(sig: &Signals, w: &mut dyn Write, opts: &WriteOptions) -> Result<(), WriteFailure> {
    let fs = sig.fs();
    if fs.fract() != 0.0 || fs > u32::MAX as f64 {
        return Err(WriteFailure::Data(format!(
            "WAV needs a whole number of Hz but fs is {fs} Hz; resample, or write CSV"
        )));
    }
    let ch = sig.channels();
    if ch == 0 || ch > u16::MAX as usize {
        return Err(WriteFailure::Data(format!(
            "WAV holds 1 to 65535 channels, not {ch}"
        )));
    }
    let (float, bits) = match opts.wav_sample {
        WavSample::Float32 => (true, 32u16),
        WavSample::Int(b) if [8, 16, 24, 32].contains(&b) => (false, b),
        WavSample::Int(b) => {
            return Err(WriteFailure::Data(format!(
                "{b}-bit integer WAV is not supported; use bits 8, 16, 24 or 32"
            )))
        }
    };
    let full_scale = opts.full_scale.unwrap_or(1.0);
    if !(full_scale.is_finite() && full_scale > 0.0) {
        return Err(WriteFailure::Data(format!(
            "full_scale {full_scale} is not a positive finite number"
        )));
    }
    let bps = (bits / 8) as usize;
    let data_bytes = sig.len() as u64 * ch as u64 * bps as u64;
    if data_bytes > (u32::MAX as u64 - 100) {
        return Err(WriteFailure::Data(format!(
            "{data_bytes} bytes of samples exceed the 4 GiB a WAV file can hold; split the record \
             or write another format"
        )));
    }
    // integer range check first, so that a refused file leaves nothing half written
    let scale = (1u64 << (bits - 1)) as f64 / full_scale;
    let (lo, hi) = (
        -((1i64 << (bits - 1)) as f64),
        ((1i64 << (bits - 1)) - 1) as f64,
    );
    if !float {
        for (c, x) in sig.iter_channels().enumerate() {
            if let Some(i) = x.iter().position(|v| {
                let q = super::quantise(v * scale) as f64;
                q < lo || q > hi
            }) {
                return Err(WriteFailure::Data(format!(
                    "channel `{}` sample {i} is {}, outside the {bits}-bit range for full_scale \
                     {full_scale}; raise full_scale (e.g. to the channel's max_abs) or write float",
                    sig.names()[c],
                    x[i]
                )));
            }
        }
    }
    let extensible = ch > 2 || (!float && bits > 16);
    let block_align = (ch * bps) as u16;
    let byte_rate = fs as u32 * block_align as u32;
    let fmt_len: u32 = if extensible {
        40
    } else if float {
        18
    } else {
        16
    };
    let fact = float && !extensible;
    let riff_len = 4 + (8 + fmt_len) + if fact { 12 } else { 0 } + 8 + data_bytes as u32;
    let mut h = Vec::with_capacity(80);
    h.extend_from_slice(b"RIFF");
    h.extend_from_slice(&riff_len.to_le_bytes());
    h.extend_from_slice(b"WAVE");
    h.extend_from_slice(b"fmt ");
    h.extend_from_slice(&fmt_len.to_le_bytes());
    let tag: u16 = if extensible {
        0xfffe
    } else if float {
        3
    } else {
        1
    };
    h.extend_from_slice(&tag.to_le_bytes());
    h.extend_from_slice(&(ch as u16).to_le_bytes());
    h.extend_from_slice(&(fs as u32).to_le_bytes());
    h.extend_from_slice(&byte_rate.to_le_bytes());
    h.extend_from_slice(&block_align.to_le_bytes());
    h.extend_from_slice(&bits.to_le_bytes());
    if extensible {
        h.extend_from_slice(&22u16.to_le_bytes());
        h.extend_from_slice(&bits.to_le_bytes()); // valid bits
        h.extend_from_slice(&0u32.to_le_bytes()); // channel mask: no speaker positions
        h.extend_from_slice(if float { &GUID_FLOAT } else { &GUID_PCM });
    } else if float {
        h.extend_from_slice(&0u16.to_le_bytes());
    }
    if fact {
        h.extend_from_slice(b"fact");
        h.extend_from_slice(&4u32.to_le_bytes());
        h.extend_from_slice(&(sig.len() as u32).to_le_bytes());
    }
    h.extend_from_slice(b"data");
    h.extend_from_slice(&(data_bytes as u32).to_le_bytes());
    w.write_all(&h)?;

    // interleave in blocks of frames so that the buffer stays small
    let chans: Vec<&[f64]> = sig.iter_channels().collect();
    let block = 4096usize;
    let mut buf: Vec<u8> = Vec::with_capacity(block * ch * bps);
    let mut i0 = 0;
    while i0 < sig.len() {
        let i1 = (i0 + block).min(sig.len());
        buf.clear();
        for i in i0..i1 {
            for c in &chans {
                let v = c[i];
                if float {
                    buf.extend_from_slice(&(v as f32).to_le_bytes());
                } else {
                    let q = super::quantise(v * scale);
                    match bps {
                        1 => buf.push((q + 128) as u8),
                        2 => buf.extend_from_slice(&(q as i16).to_le_bytes()),
                        3 => buf.extend_from_slice(&(q as i32).to_le_bytes()[..3]),
                        _ => buf.extend_from_slice(&(q as i32).to_le_bytes()),
                    }
                }
            }
        }
        w.write_all(&buf)?;
        i0 = i1;
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_broken_structure_is_named_by_chunk_and_byte_offset() {
        let e = read(b"RIFF\x10\0\0\0WAVEjunk", &ReadOptions::default()).unwrap_err();
        assert!(
            e.contains("4 bytes at byte offset 12 after the last chunk are no chunk header"),
            "{e}"
        );
        let e = read(b"hello world, not a wav", &ReadOptions::default()).unwrap_err();
        assert!(e.contains("bytes 0–3 are `hell`, not `RIFF`"), "{e}");
        let mut f = b"RIFF\x40\0\0\0WAVEfmt \x10\0\0\0".to_vec();
        f.extend([1, 0, 1, 0]);
        let e = read(&f, &ReadOptions::default()).unwrap_err();
        assert!(
            e.contains("chunk `fmt ` at byte offset 12 declares 16 bytes, but the file ends 4 bytes into it"),
            "{e}"
        );
    }

    fn sig(ch: usize, n: usize, amp: f64) -> Signals {
        let data: Vec<f64> = (0..ch * n)
            .map(|k| amp * ((k as f64) * 0.37).sin() * 0.999)
            .collect();
        Signals::from_channel_major(
            2048.0,
            (0..ch).map(default_name).collect(),
            vec![String::new(); ch],
            data,
        )
        .unwrap()
    }

    fn round(s: &Signals, sample: WavSample, full_scale: Option<f64>) -> Signals {
        let mut out = Vec::new();
        let o = WriteOptions {
            wav_sample: sample,
            full_scale,
            ..WriteOptions::default()
        };
        write(s, &mut out, &o).unwrap();
        // hound, an independent reader, agrees on the header
        let hr = hound::WavReader::new(&out[..]).unwrap();
        assert_eq!(hr.spec().channels as usize, s.channels());
        assert_eq!(hr.duration() as usize, s.len());
        read(
            &out[..],
            &ReadOptions {
                full_scale,
                ..ReadOptions::default()
            },
        )
        .unwrap()
    }

    #[test]
    fn float_round_trip_is_exact_for_f32_values() {
        let s = sig(3, 1000, 5.0);
        let s = Signals::from_channel_major(
            s.fs(),
            s.names().to_vec(),
            s.units().to_vec(),
            s.data().iter().map(|v| *v as f32 as f64).collect(),
        )
        .unwrap();
        for ch in [1, 2, 3] {
            let t = s.select(&(0..ch).collect::<Vec<_>>()).unwrap();
            assert_eq!(round(&t, WavSample::Float32, None).data(), t.data());
        }
    }

    #[test]
    fn integer_round_trips_within_half_an_lsb() {
        for bits in [8u16, 16, 24, 32] {
            for ch in [1usize, 2, 5] {
                let fsc = 7.5;
                let s = sig(ch, 777, fsc * 0.98);
                let back = round(&s, WavSample::Int(bits), Some(fsc));
                let half_lsb = fsc / (1u64 << bits) as f64;
                for (a, b) in s.data().iter().zip(back.data()) {
                    assert!(
                        (a - b).abs() <= half_lsb * (1.0 + 1e-9),
                        "bits {bits} ch {ch}: {a} vs {b}"
                    );
                }
            }
        }
    }

    #[test]
    fn out_of_range_integer_is_refused() {
        let s = sig(1, 10, 2.0);
        let mut out = Vec::new();
        let e = write(
            &s,
            &mut out,
            &WriteOptions {
                wav_sample: WavSample::Int(16),
                ..WriteOptions::default()
            },
        )
        .unwrap_err();
        match e {
            WriteFailure::Data(m) => assert!(m.contains("outside the 16-bit range"), "{m}"),
            _ => panic!(),
        }
        assert!(out.is_empty());
    }

    #[test]
    fn malformed_files_are_errors() {
        assert!(read(&b"RIFF"[..], &ReadOptions::default()).is_err());
        assert!(read(
            &b"not a wav file at all, sorry"[..],
            &ReadOptions::default()
        )
        .is_err());
        let s = sig(2, 100, 0.5);
        let mut out = Vec::new();
        write(&s, &mut out, &WriteOptions::default()).unwrap();
        out.truncate(out.len() - 9);
        let e = read(&out[..], &ReadOptions::default()).unwrap_err();
        assert!(e.contains("truncated"), "{e}");
        // 24-bit too: refused from the sizes before the record is allocated
        let mut out = Vec::new();
        let o = WriteOptions {
            wav_sample: WavSample::Int(24),
            ..WriteOptions::default()
        };
        write(&s, &mut out, &o).unwrap();
        out.truncate(out.len() - 7);
        let e = read(&out[..], &ReadOptions::default()).unwrap_err();
        assert!(
            e.contains("declares 600 bytes") && e.contains("truncated"),
            "{e}"
        );
        let frac = Signals::from_channels(100.5, vec![vec![0.0]], None).unwrap();
        assert!(write(&frac, &mut Vec::new(), &WriteOptions::default()).is_err());
    }
}
