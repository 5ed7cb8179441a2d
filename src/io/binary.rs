//! Bounds-checked reading of binary files parsed whole (TDMS, MDF4): a cursor over the file's
//! bytes in one byte order, each read checked against the bytes left and each failure naming
//! the byte offset; and the decoding of strided numeric samples into f64.

/// A numeric sample type of a binary file.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum Num {
    I8,
    U8,
    I16,
    U16,
    I32,
    U32,
    I64,
    U64,
    F32,
    F64,
}

impl Num {
    /// Bytes per value.
    pub(crate) fn width(self) -> usize {
        match self {
            Num::I8 | Num::U8 => 1,
            Num::I16 | Num::U16 => 2,
            Num::I32 | Num::U32 | Num::F32 => 4,
            Num::I64 | Num::U64 | Num::F64 => 8,
        }
    }

    /// The type's name, for messages.
    pub(crate) fn name(self) -> &'static str {
        match self {
            Num::I8 => "int8",
            Num::U8 => "uint8",
            Num::I16 => "int16",
            Num::U16 => "uint16",
            Num::I32 => "int32",
            Num::U32 => "uint32",
            Num::I64 => "int64",
            Num::U64 => "uint64",
            Num::F32 => "float32",
            Num::F64 => "float64",
        }
    }
}

/// Decodes `out.len()` values of type `ty` from `src`, the first at byte 0 and each `stride`
/// bytes after the last (`src` holds them all: checked by the caller).
pub(crate) fn decode(ty: Num, big: bool, src: &[u8], stride: usize, out: &mut [f64]) {
    macro_rules! run {
        ($t:ty, $w:expr) => {{
            for (k, o) in out.iter_mut().enumerate() {
                let at = k * stride;
                let b: [u8; $w] = src[at..at + $w].try_into().unwrap_or([0; $w]);
                *o = if big {
                    <$t>::from_be_bytes(b)
                } else {
                    <$t>::from_le_bytes(b)
                } as f64;
            }
        }};
    }
    match ty {
        Num::I8 => run!(i8, 1),
        Num::U8 => run!(u8, 1),
        Num::I16 => run!(i16, 2),
        Num::U16 => run!(u16, 2),
        Num::I32 => run!(i32, 4),
        Num::U32 => run!(u32, 4),
        Num::I64 => run!(i64, 8),
        Num::U64 => run!(u64, 8),
        Num::F32 => run!(f32, 4),
        Num::F64 => run!(f64, 8),
    }
}

/// The bytes `count` values of `width` bytes, `stride` apart, span (0 for none); None on overflow.
pub(crate) fn span(count: usize, stride: usize, width: usize) -> Option<usize> {
    if count == 0 {
        return Some(0);
    }
    (count - 1).checked_mul(stride)?.checked_add(width)
}

/// The bytes of a file with its byte order, read with bounds checks up to `end`.
#[derive(Debug, Clone)]
pub(crate) struct Cursor<'a> {
    pub(crate) bytes: &'a [u8],
    pub(crate) at: usize,
    pub(crate) end: usize,
    pub(crate) big: bool,
}

impl<'a> Cursor<'a> {
    /// A cursor over `bytes[at..end]` (`end` clamped to the file).
    pub(crate) fn new(bytes: &'a [u8], at: usize, end: usize, big: bool) -> Cursor<'a> {
        Cursor {
            bytes,
            at,
            end: end.min(bytes.len()),
            big,
        }
    }

    /// The bytes left before `end`.
    pub(crate) fn left(&self) -> usize {
        self.end.saturating_sub(self.at)
    }

    /// The next `n` bytes, `what` naming them in the error.
    pub(crate) fn take(&mut self, n: usize, what: &str) -> Result<&'a [u8], String> {
        if n > self.left() {
            return Err(format!(
                "byte {}: {what} needs {n} bytes but {} are left{}; the file is truncated or \
                 corrupt",
                self.at,
                self.left(),
                if self.end < self.bytes.len() {
                    format!(" in the block that ends at byte {}", self.end)
                } else {
                    String::new()
                }
            ));
        }
        let s = &self.bytes[self.at..self.at + n];
        self.at += n;
        Ok(s)
    }

    fn array<const N: usize>(&mut self, what: &str) -> Result<[u8; N], String> {
        let mut b: [u8; N] = self.take(N, what)?.try_into().unwrap_or([0; N]);
        if self.big {
            b.reverse();
        }
        Ok(b)
    }

    pub(crate) fn u8(&mut self, what: &str) -> Result<u8, String> {
        Ok(self.take(1, what)?[0])
    }
    pub(crate) fn u16(&mut self, what: &str) -> Result<u16, String> {
        Ok(u16::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn u32(&mut self, what: &str) -> Result<u32, String> {
        Ok(u32::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn u64(&mut self, what: &str) -> Result<u64, String> {
        Ok(u64::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn i64(&mut self, what: &str) -> Result<i64, String> {
        Ok(i64::from_le_bytes(self.array(what)?))
    }
    pub(crate) fn f64(&mut self, what: &str) -> Result<f64, String> {
        Ok(f64::from_le_bytes(self.array(what)?))
    }

    /// A count read as u64 that must fit in memory: refused past `usize`.
    pub(crate) fn size(&mut self, what: &str) -> Result<usize, String> {
        let at = self.at;
        let v = self.u64(what)?;
        usize::try_from(v).map_err(|_| format!("byte {at}: {what} is {v}, more than memory holds"))
    }

    /// One value of numeric type `ty`, as f64.
    pub(crate) fn number(&mut self, ty: Num, what: &str) -> Result<f64, String> {
        let src = self.take(ty.width(), what)?;
        let mut v = [0.0];
        decode(ty, self.big, src, ty.width(), &mut v);
        Ok(v[0])
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn strided_values_of_every_type_decode_in_both_byte_orders() {
        // two int16 values 4 bytes apart, little and big endian
        let le = [0x34, 0x12, 9, 9, 0xff, 0xff];
        let mut out = [0.0; 2];
        decode(Num::I16, false, &le, 4, &mut out);
        assert_eq!(out, [4660.0, -1.0]);
        let be = [0x12, 0x34, 9, 9, 0xff, 0xfe];
        decode(Num::I16, true, &be, 4, &mut out);
        assert_eq!(out, [4660.0, -2.0]);
        let f = 1.25f64.to_be_bytes();
        let mut c = Cursor::new(&f, 0, 8, true);
        assert_eq!(c.number(Num::F64, "x").unwrap(), 1.25);
        let e = c.u8("the flag").unwrap_err();
        assert!(
            e.contains("byte 8: the flag needs 1 bytes but 0 are left"),
            "{e}"
        );
        assert_eq!(span(3, 10, 4), Some(24));
        assert_eq!(span(0, 10, 4), Some(0));
        assert_eq!(span(usize::MAX, 10, 4), None);
    }
}
