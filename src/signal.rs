//! `Signals`: multichannel sampled data — the one currency of Reverso.
//!
//! A `Signals` value holds `channels × len` samples of `f64`, channel-major (each channel contiguous),
//! sampled at `fs` Hz, with a name and a unit per channel. Samples, names and units live behind `Arc`,
//! so a clone is O(1) and a value can be handed to scripts, rigs and reports without copying. Every
//! constructor validates its input: finite samples, rectangular shape, a positive finite `fs`, unique
//! channel names. Operations return new values; nothing is mutated in place.

use std::fmt;
use std::sync::Arc;

/// Why a `Signals` could not be built or an operation on it failed.
#[derive(Debug, Clone, PartialEq)]
pub enum SignalError {
    /// A sample is NaN or infinite.
    NonFinite {
        /// The channel's name.
        channel: String,
        /// The sample's index, from 0.
        index: usize,
        /// The sample.
        value: f64,
    },
    /// Channels of different lengths were given.
    Ragged {
        /// The channel whose length differs.
        channel: String,
        /// Its length.
        len: usize,
        /// The length of the first channel.
        expected: usize,
    },
    /// The sampling frequency is not a positive finite number.
    BadFs(f64),
    /// Two channels share a name.
    DuplicateName(String),
    /// A channel name or index does not exist.
    NoChannel {
        /// The name or index asked for.
        what: String,
        /// The channels there are.
        available: String,
    },
    /// Two operands have different shapes.
    Shape {
        /// The operation.
        op: &'static str,
        /// The left operand's shape.
        left: String,
        /// The right operand's shape.
        right: String,
    },
    /// Something else about the arguments is wrong; the text says what.
    Invalid(String),
}

impl fmt::Display for SignalError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            SignalError::NonFinite {
                channel,
                index,
                value,
            } => write!(
                f,
                "non-finite sample {value} in channel `{channel}` at sample {index}; \
                 every sample must be a finite number"
            ),
            SignalError::Ragged {
                channel,
                len,
                expected,
            } => write!(
                f,
                "channel `{channel}` has {len} samples but the first channel has {expected}; \
                 all channels must have the same length"
            ),
            SignalError::BadFs(fs) => write!(
                f,
                "sampling frequency {fs} Hz is not valid; it must be a positive finite number"
            ),
            SignalError::DuplicateName(n) => write!(
                f,
                "channel name `{n}` is used twice; channel names must be unique"
            ),
            SignalError::NoChannel { what, available } => {
                write!(f, "no channel {what}; available: {available}")
            }
            SignalError::Shape { op, left, right } => write!(
                f,
                "cannot {op} signals of different shapes: {left} vs {right}"
            ),
            SignalError::Invalid(s) => f.write_str(s),
        }
    }
}

impl std::error::Error for SignalError {}

/// Multichannel sampled data; cheap to clone.
#[derive(Clone, PartialEq)]
pub struct Signals {
    fs: f64,
    len: usize,
    names: Arc<[String]>,
    units: Arc<[String]>,
    data: Arc<Vec<f64>>,
    meta: Arc<[(String, String)]>,
}

/// File metadata carried along with the samples: `(key, value)` records in file order (an RPC III
/// header, for example). Editing operations keep it; building new channel sets drops it.
pub type Meta = Arc<[(String, String)]>;

fn no_meta() -> Meta {
    Arc::from(Vec::new())
}

/// "One value for all channels, or one per channel": the `channels` values that `v` stands for.
/// `what` names the values ("gains", "peak limits") and `channel` what they are per ("drive
/// channel", "response"); any other count is refused with "3 gains for 2 drive channels; give
/// one, or one per drive channel". An empty `v` is refused too: callers with a default give it
/// before asking.
pub fn per_channel<T: Clone>(
    v: &[T],
    channels: usize,
    what: &str,
    channel: &str,
) -> Result<Vec<T>, String> {
    match v.len() {
        1 => Ok(vec![v[0].clone(); channels]),
        k if k == channels => Ok(v.to_vec()),
        k => Err(format!(
            "{k} {what} for {channels} {channel}s; give one, or one per {channel}"
        )),
    }
}

/// Default name of channel `i` (0-based): `ch1`, `ch2`, …
pub fn default_name(i: usize) -> String {
    format!("ch{}", i + 1)
}

fn check_fs(fs: f64) -> Result<(), SignalError> {
    if fs.is_finite() && fs > 0.0 {
        Ok(())
    } else {
        Err(SignalError::BadFs(fs))
    }
}

fn check_names(names: &[String]) -> Result<(), SignalError> {
    let mut seen = std::collections::HashSet::with_capacity(names.len());
    for n in names {
        if n.is_empty() {
            return Err(SignalError::Invalid(
                "a channel name is empty; every channel needs a name".into(),
            ));
        }
        if !seen.insert(n.as_str()) {
            return Err(SignalError::DuplicateName(n.clone()));
        }
    }
    Ok(())
}

impl Signals {
    /// Builds from channel-major samples (`data.len() == names.len() * len`). Every sample is checked.
    pub fn from_channel_major(
        fs: f64,
        names: Vec<String>,
        units: Vec<String>,
        data: Vec<f64>,
    ) -> Result<Self, SignalError> {
        check_fs(fs)?;
        let channels = names.len();
        if units.len() != channels {
            return Err(SignalError::Invalid(format!(
                "{} units given for {} channels; give one unit per channel (\"\" for none)",
                units.len(),
                channels
            )));
        }
        check_names(&names)?;
        if channels == 0 {
            if !data.is_empty() {
                return Err(SignalError::Invalid(
                    "samples given for zero channels".into(),
                ));
            }
            return Ok(Signals {
                fs,
                len: 0,
                names: names.into(),
                units: units.into(),
                data: Arc::new(data),
                meta: no_meta(),
            });
        }
        if !data.len().is_multiple_of(channels) {
            return Err(SignalError::Invalid(format!(
                "{} samples cannot be split evenly into {} channels",
                data.len(),
                channels
            )));
        }
        let len = data.len() / channels;
        if let Some(pos) = data.iter().position(|v| !v.is_finite()) {
            return Err(SignalError::NonFinite {
                channel: names[pos / len.max(1)].clone(),
                index: pos % len.max(1),
                value: data[pos],
            });
        }
        Ok(Signals {
            fs,
            len,
            names: names.into(),
            units: units.into(),
            data: Arc::new(data),
            meta: no_meta(),
        })
    }

    /// Builds from one vector per channel; names default to `ch1…`, units to "".
    pub fn from_channels(
        fs: f64,
        channels: Vec<Vec<f64>>,
        names: Option<Vec<String>>,
    ) -> Result<Self, SignalError> {
        let n = channels.len();
        let names = match names {
            Some(v) => {
                if v.len() != n {
                    return Err(SignalError::Invalid(format!(
                        "{} names given for {} channels; give one name per channel",
                        v.len(),
                        n
                    )));
                }
                v
            }
            None => (0..n).map(default_name).collect(),
        };
        let expected = channels.first().map_or(0, |c| c.len());
        for (c, name) in channels.iter().zip(&names) {
            if c.len() != expected {
                return Err(SignalError::Ragged {
                    channel: name.clone(),
                    len: c.len(),
                    expected,
                });
            }
        }
        let mut data = Vec::with_capacity(n * expected);
        for c in &channels {
            data.extend_from_slice(c);
        }
        Signals::from_channel_major(fs, names, vec![String::new(); n], data)
    }

    /// `channels × len` zeros named `ch1…`.
    pub fn zeros(fs: f64, channels: usize, len: usize) -> Result<Self, SignalError> {
        check_fs(fs)?;
        crate::budget::check(
            "the signals",
            crate::budget::samples_bytes(channels, len as u128, 1),
            &format!(
                "{} × {} do not fit; ask for fewer",
                crate::human::count(channels, "channel", "channels"),
                crate::human::count(len, "sample", "samples")
            ),
        )
        .map_err(SignalError::Invalid)?;
        Ok(Signals {
            fs,
            len,
            names: (0..channels).map(default_name).collect::<Vec<_>>().into(),
            units: vec![String::new(); channels].into(),
            data: Arc::new(vec![0.0; channels * len]),
            meta: no_meta(),
        })
    }

    /// Sampling frequency in Hz.
    pub fn fs(&self) -> f64 {
        self.fs
    }
    /// Samples per channel.
    pub fn len(&self) -> usize {
        self.len
    }
    /// True when there are no samples.
    pub fn is_empty(&self) -> bool {
        self.len == 0 || self.names.is_empty()
    }
    /// Number of channels.
    pub fn channels(&self) -> usize {
        self.names.len()
    }
    /// Duration in seconds (`len / fs`).
    pub fn duration(&self) -> f64 {
        self.len as f64 / self.fs
    }
    /// Channel names.
    pub fn names(&self) -> &[String] {
        &self.names
    }
    /// Channel units ("" where unknown).
    pub fn units(&self) -> &[String] {
        &self.units
    }
    /// All samples, channel-major.
    pub fn data(&self) -> &[f64] {
        &self.data
    }
    /// The samples of channel `i` (panics if out of range; use `index_of` to validate user input).
    pub fn channel(&self, i: usize) -> &[f64] {
        &self.data[i * self.len..(i + 1) * self.len]
    }
    /// The samples, channel-major, taken out: without a copy when no other `Signals` shares
    /// them (a record's buffer passed on to a computation that works in place).
    pub fn into_data(self) -> Vec<f64> {
        Arc::try_unwrap(self.data).unwrap_or_else(|shared| (*shared).clone())
    }
    /// Every channel edited in place by `f(channel index, samples)`: the samples are copied
    /// only when another `Signals` shares them (copy on write), so a computation that owns its
    /// record needs no second one.
    pub fn edit_channels(mut self, mut f: impl FnMut(usize, &mut [f64])) -> Self {
        let len = self.len;
        if len > 0 {
            let data = Arc::make_mut(&mut self.data);
            for (c, x) in data.chunks_mut(len).enumerate() {
                f(c, x);
            }
        }
        self
    }
    /// Iterator over channels.
    pub fn iter_channels(&self) -> impl Iterator<Item = &[f64]> {
        (0..self.channels()).map(move |i| self.channel(i))
    }
    /// `"3 channels × 1000 samples at 256 Hz"`, used in error messages.
    pub fn shape(&self) -> String {
        format!(
            "{} × {} at {} Hz",
            crate::human::count(self.channels(), "channel", "channels"),
            crate::human::count(self.len, "sample", "samples"),
            self.fs
        )
    }

    fn available(&self) -> String {
        self.names
            .iter()
            .enumerate()
            .map(|(i, n)| format!("{i}:`{n}`"))
            .collect::<Vec<_>>()
            .join(", ")
    }

    /// Index of the channel called `name`.
    pub fn index_of(&self, name: &str) -> Result<usize, SignalError> {
        self.names
            .iter()
            .position(|n| n == name)
            .ok_or_else(|| SignalError::NoChannel {
                what: format!("named `{name}`"),
                available: self.available(),
            })
    }

    /// Validates a channel index (negative counts from the end, as in Rhai arrays).
    pub fn checked_index(&self, i: i64) -> Result<usize, SignalError> {
        let n = self.channels() as i64;
        let j = if i < 0 { n + i } else { i };
        if j < 0 || j >= n {
            return Err(SignalError::NoChannel {
                what: format!("with index {i} (there are {n})"),
                available: self.available(),
            });
        }
        Ok(j as usize)
    }

    /// Same shape and metadata, new samples (checked).
    fn with_data(&self, data: Vec<f64>) -> Result<Self, SignalError> {
        Signals::from_channel_major(self.fs, self.names.to_vec(), self.units.to_vec(), data)
    }

    /// File metadata records, in file order (empty unless read from a file that has them).
    pub fn meta(&self) -> &[(String, String)] {
        &self.meta
    }

    /// Returns a copy carrying the metadata records `meta`.
    pub fn with_meta(&self, meta: Vec<(String, String)>) -> Self {
        Signals {
            meta: meta.into(),
            ..self.clone()
        }
    }

    /// Returns a copy with new channel names.
    pub fn with_names(&self, names: Vec<String>) -> Result<Self, SignalError> {
        if names.len() != self.channels() {
            return Err(SignalError::Invalid(format!(
                "{} names given for {} channels",
                names.len(),
                self.channels()
            )));
        }
        check_names(&names)?;
        Ok(Signals {
            names: names.into(),
            ..self.clone()
        })
    }

    /// Returns a copy with new channel units.
    pub fn with_units(&self, units: Vec<String>) -> Result<Self, SignalError> {
        if units.len() != self.channels() {
            return Err(SignalError::Invalid(format!(
                "{} units given for {} channels",
                units.len(),
                self.channels()
            )));
        }
        Ok(Signals {
            units: units.into(),
            ..self.clone()
        })
    }

    /// Samples `i` with `t0 ≤ i/fs < t1` (times in seconds). `t1` may equal the duration.
    pub fn slice(&self, t0: f64, t1: f64) -> Result<Self, SignalError> {
        let dur = self.duration();
        if !(t0.is_finite() && t1.is_finite()) || t0 < 0.0 || t1 > dur * (1.0 + 1e-12) || t0 >= t1 {
            return Err(SignalError::Invalid(format!(
                "slice({t0}, {t1}) is outside the record; need 0 ≤ t0 < t1 ≤ {dur} s (the duration)"
            )));
        }
        // A tolerance of 1e-9 samples so that times printed from i/fs land on sample i.
        let i0 = ((t0 * self.fs) - 1e-9).ceil().max(0.0) as usize;
        let i1 = (((t1 * self.fs) - 1e-9).ceil() as usize).min(self.len);
        self.slice_samples(i0, i1)
    }

    /// Samples `i0..i1` of every channel.
    pub fn slice_samples(&self, i0: usize, i1: usize) -> Result<Self, SignalError> {
        if i0 > i1 || i1 > self.len {
            return Err(SignalError::Invalid(format!(
                "sample range {i0}..{i1} is outside 0..{}",
                self.len
            )));
        }
        let mut data = Vec::with_capacity(self.channels() * (i1 - i0));
        for c in self.iter_channels() {
            data.extend_from_slice(&c[i0..i1]);
        }
        Ok(Signals {
            len: i1 - i0,
            data: Arc::new(data),
            ..self.clone()
        })
    }

    /// Every channel extended at both ends by `n` samples of its mirror image about its end
    /// sample, x(i) before and x(N−1−i) after: a prehistory and a future with the statistics of
    /// the record's first and last stretch (its mean above all, which a slow pole integrates),
    /// so that a recursion run over it starts (and a look-ahead ends) in a state built from the
    /// data itself. (An odd reflection, 2·x(0) − x(i), keeps the first sample's level instead —
    /// a fluctuation, which a slow pole integrates into a large error.) `n` is at most N − 1.
    pub fn reflected(&self, n: usize) -> Result<Self, SignalError> {
        if n >= self.len.max(1) {
            return Err(SignalError::Invalid(format!(
                "a reflection of {n} samples needs a record of at least {} samples, not {}",
                n + 1,
                self.len
            )));
        }
        let len = self.len + 2 * n;
        let mut data = Vec::with_capacity(self.channels() * len);
        for x in self.iter_channels() {
            data.extend((1..=n).rev().map(|i| x[i]));
            data.extend_from_slice(x);
            data.extend((1..=n).map(|i| x[self.len - 1 - i]));
        }
        Ok(Signals {
            len,
            data: Arc::new(data),
            ..self.clone()
        })
    }

    /// The channels with the given indices, in that order.
    pub fn select(&self, idx: &[usize]) -> Result<Self, SignalError> {
        let mut names = Vec::with_capacity(idx.len());
        let mut units = Vec::with_capacity(idx.len());
        let mut data = Vec::with_capacity(idx.len() * self.len);
        for &i in idx {
            if i >= self.channels() {
                return Err(SignalError::NoChannel {
                    what: format!("with index {i} (there are {})", self.channels()),
                    available: self.available(),
                });
            }
            names.push(self.names[i].clone());
            units.push(self.units[i].clone());
            data.extend_from_slice(self.channel(i));
        }
        check_names(&names)?;
        Ok(Signals {
            fs: self.fs,
            len: self.len,
            names: names.into(),
            units: units.into(),
            data: Arc::new(data),
            meta: no_meta(),
        })
    }

    fn same_fs(&self, other: &Signals, op: &'static str) -> Result<(), SignalError> {
        if self.fs != other.fs {
            return Err(SignalError::Shape {
                op,
                left: self.shape(),
                right: other.shape(),
            });
        }
        Ok(())
    }

    /// The channels of `self` followed by those of `other` (same fs and length, unique names).
    pub fn stack(&self, other: &Signals) -> Result<Self, SignalError> {
        self.same_fs(other, "stack")?;
        if self.len != other.len {
            return Err(SignalError::Shape {
                op: "stack",
                left: self.shape(),
                right: other.shape(),
            });
        }
        let names: Vec<String> = self
            .names
            .iter()
            .chain(other.names.iter())
            .cloned()
            .collect();
        check_names(&names)?;
        let units: Vec<String> = self
            .units
            .iter()
            .chain(other.units.iter())
            .cloned()
            .collect();
        let mut data = Vec::with_capacity(self.data.len() + other.data.len());
        data.extend_from_slice(&self.data);
        data.extend_from_slice(&other.data);
        Ok(Signals {
            fs: self.fs,
            len: self.len,
            names: names.into(),
            units: Arc::from(units),
            data: Arc::new(data),
            meta: no_meta(),
        })
    }

    /// `other` appended in time (same fs and the same channels by name).
    pub fn append(&self, other: &Signals) -> Result<Self, SignalError> {
        self.same_fs(other, "append")?;
        if self.names != other.names {
            return Err(SignalError::Shape {
                op: "append",
                left: format!("{} [{}]", self.shape(), self.names.join(", ")),
                right: format!("{} [{}]", other.shape(), other.names.join(", ")),
            });
        }
        let len = self.len + other.len;
        let mut data = Vec::with_capacity(self.channels() * len);
        for (a, b) in self.iter_channels().zip(other.iter_channels()) {
            data.extend_from_slice(a);
            data.extend_from_slice(b);
        }
        Ok(Signals {
            len,
            data: Arc::new(data),
            ..self.clone()
        })
    }

    /// Every channel reversed in time (the time reversal of the reversed inverse, thesis ch. 5).
    pub fn reversed(&self) -> Self {
        let mut data = Vec::with_capacity(self.data.len());
        for c in self.iter_channels() {
            data.extend(c.iter().rev());
        }
        Signals {
            data: Arc::new(data),
            ..self.clone()
        }
    }

    /// Every sample multiplied by `k`.
    pub fn scale(&self, k: f64) -> Result<Self, SignalError> {
        if !k.is_finite() {
            return Err(SignalError::Invalid(format!(
                "scale factor {k} is not finite"
            )));
        }
        self.with_data(self.data.iter().map(|v| v * k).collect())
    }

    /// Every sample plus `k`.
    pub fn offset(&self, k: f64) -> Result<Self, SignalError> {
        if !k.is_finite() {
            return Err(SignalError::Invalid(format!("offset {k} is not finite")));
        }
        self.with_data(self.data.iter().map(|v| v + k).collect())
    }

    /// Channel c plus `k[c]` (one offset per channel).
    pub fn offset_channels(&self, k: &[f64]) -> Result<Self, SignalError> {
        if k.len() != self.channels() {
            return Err(SignalError::Invalid(format!(
                "{} offsets for {} channels",
                k.len(),
                self.channels()
            )));
        }
        if let Some(v) = k.iter().find(|v| !v.is_finite()) {
            return Err(SignalError::Invalid(format!("offset {v} is not finite")));
        }
        let n = self.len.max(1);
        self.with_data(
            self.data
                .iter()
                .enumerate()
                .map(|(i, v)| v + k[i / n])
                .collect(),
        )
    }

    fn zip_with(
        &self,
        other: &Signals,
        op: &'static str,
        f: impl Fn(f64, f64) -> f64,
    ) -> Result<Self, SignalError> {
        if self.fs != other.fs || self.len != other.len || self.channels() != other.channels() {
            return Err(SignalError::Shape {
                op,
                left: self.shape(),
                right: other.shape(),
            });
        }
        self.with_data(
            self.data
                .iter()
                .zip(other.data.iter())
                .map(|(a, b)| f(*a, *b))
                .collect(),
        )
    }

    /// Sample-wise sum (shapes must match; names and units of `self` are kept).
    pub fn add(&self, other: &Signals) -> Result<Self, SignalError> {
        self.zip_with(other, "add", |a, b| a + b)
    }

    /// Sample-wise difference `self − other`.
    pub fn sub(&self, other: &Signals) -> Result<Self, SignalError> {
        self.zip_with(other, "subtract", |a, b| a - b)
    }

    /// Root mean square per channel (0 for an empty record).
    pub fn rms(&self) -> Vec<f64> {
        self.iter_channels()
            .map(|c| {
                if c.is_empty() {
                    0.0
                } else {
                    (c.iter().map(|v| v * v).sum::<f64>() / c.len() as f64).sqrt()
                }
            })
            .collect()
    }

    /// Largest absolute value per channel.
    pub fn max_abs(&self) -> Vec<f64> {
        self.iter_channels()
            .map(|c| c.iter().fold(0.0f64, |m, v| m.max(v.abs())))
            .collect()
    }

    /// Mean per channel (0 for an empty record).
    pub fn mean(&self) -> Vec<f64> {
        self.iter_channels()
            .map(|c| {
                if c.is_empty() {
                    0.0
                } else {
                    c.iter().sum::<f64>() / c.len() as f64
                }
            })
            .collect()
    }

    /// Smallest value per channel (0 for an empty record).
    pub fn min(&self) -> Vec<f64> {
        self.iter_channels()
            .map(|c| c.iter().copied().reduce(f64::min).unwrap_or(0.0))
            .collect()
    }

    /// Largest value per channel (0 for an empty record).
    pub fn max(&self) -> Vec<f64> {
        self.iter_channels()
            .map(|c| c.iter().copied().reduce(f64::max).unwrap_or(0.0))
            .collect()
    }
}

impl fmt::Debug for Signals {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        write!(f, "Signals({}: {})", self.shape(), self.names.join(", "))
    }
}

impl fmt::Display for Signals {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        fmt::Debug::fmt(self, f)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The mirror image at both ends, channel by channel, and a reflection longer than the
    /// record refused.
    #[test]
    fn a_record_reflects_at_both_ends() {
        let s = Signals::from_channels(
            10.0,
            vec![vec![1.0, 2.0, 4.0, 8.0], vec![0.0, -1.0, -2.0, -3.0]],
            None,
        )
        .unwrap();
        let r = s.reflected(2).unwrap();
        assert_eq!(r.len(), 8);
        assert_eq!(r.channel(0), &[4.0, 2.0, 1.0, 2.0, 4.0, 8.0, 4.0, 2.0]);
        assert_eq!(
            r.channel(1),
            &[-2.0, -1.0, 0.0, -1.0, -2.0, -3.0, -2.0, -1.0]
        );
        assert_eq!(s.reflected(0).unwrap().data(), s.data());
        let e = s.reflected(4).unwrap_err().to_string();
        assert!(e.contains("at least 5 samples, not 4"), "{e}");
    }

    /// A record taken out or edited by the only `Signals` that holds it keeps its buffer; one
    /// shared with another is copied, and the other keeps its samples (copy on write).
    #[test]
    fn a_record_owned_alone_is_edited_in_its_own_buffer() {
        let s = Signals::from_channel_major(
            10.0,
            vec!["a".into(), "b".into()],
            vec![String::new(); 2],
            vec![1.0, 2.0, 3.0, 4.0, 5.0, 6.0],
        )
        .unwrap();
        let at = s.data().as_ptr();
        let shared = s.clone();
        let edited = s.edit_channels(|c, x| x.iter_mut().for_each(|v| *v += 10.0 * c as f64));
        assert_eq!(edited.data(), &[1.0, 2.0, 3.0, 14.0, 15.0, 16.0]);
        assert_eq!(shared.data(), &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
        assert_ne!(edited.data().as_ptr(), at);
        assert_eq!(shared.data().as_ptr(), at);
        let again = edited.data().as_ptr();
        let edited = edited.edit_channels(|_, x| x[0] = 0.0);
        assert_eq!(edited.data().as_ptr(), again);
        assert_eq!(edited.channel(1), &[0.0, 15.0, 16.0]);
        assert_eq!(edited.names(), &["a", "b"]);
        let v = edited.into_data();
        assert_eq!(v.as_ptr(), again);
        let copied = shared.clone().into_data();
        assert_ne!(copied.as_ptr(), at);
        assert_eq!(copied, shared.data());
    }

    #[test]
    fn one_value_or_one_per_channel() {
        assert_eq!(
            per_channel(&[2.0], 3, "gains", "drive channel"),
            Ok(vec![2.0; 3])
        );
        assert_eq!(
            per_channel(&[1.0, 2.0], 2, "gains", "drive channel"),
            Ok(vec![1.0, 2.0])
        );
        for bad in [&[][..], &[1.0, 2.0][..]] {
            assert_eq!(
                per_channel(bad, 3, "gains", "drive channel"),
                Err(format!(
                    "{} gains for 3 drive channels; give one, or one per drive channel",
                    bad.len()
                ))
            );
        }
    }

    fn two() -> Signals {
        Signals::from_channels(
            10.0,
            vec![vec![1.0, 2.0, 3.0, 4.0], vec![-1.0, 0.0, 1.0, 2.0]],
            Some(vec!["a".into(), "b".into()]),
        )
        .unwrap()
    }

    #[test]
    fn non_finite_names_channel_and_sample() {
        let e = Signals::from_channels(1.0, vec![vec![0.0, 1.0], vec![2.0, f64::NAN]], None)
            .unwrap_err();
        assert!(
            matches!(e, SignalError::NonFinite { index: 1, ref channel, .. } if channel == "ch2")
        );
        assert_eq!(
            e.to_string(),
            "non-finite sample NaN in channel `ch2` at sample 1; every sample must be a finite number"
        );
    }

    #[test]
    fn validation_errors() {
        let e = Signals::from_channels(1.0, vec![vec![0.0, 1.0], vec![2.0]], None).unwrap_err();
        assert!(matches!(
            e,
            SignalError::Ragged {
                len: 1,
                expected: 2,
                ..
            }
        ));
        assert!(matches!(
            Signals::from_channels(0.0, vec![vec![0.0]], None),
            Err(SignalError::BadFs(_))
        ));
        assert!(matches!(
            Signals::from_channels(f64::INFINITY, vec![vec![0.0]], None),
            Err(SignalError::BadFs(_))
        ));
        let e = Signals::from_channels(
            1.0,
            vec![vec![0.0], vec![1.0]],
            Some(vec!["x".into(), "x".into()]),
        )
        .unwrap_err();
        assert_eq!(e, SignalError::DuplicateName("x".into()));
    }

    #[test]
    fn slicing_and_selection() {
        let s = two();
        assert_eq!(s.duration(), 0.4);
        let t = s.slice(0.1, 0.3).unwrap();
        assert_eq!(t.channel(0), &[2.0, 3.0]);
        assert_eq!(t.channel(1), &[0.0, 1.0]);
        assert_eq!(s.slice(0.0, 0.4).unwrap().len(), 4);
        assert!(s.slice(0.3, 0.1).is_err());
        assert!(s.slice(0.0, 0.5).is_err());
        let b = s.select(&[s.index_of("b").unwrap()]).unwrap();
        assert_eq!(b.names(), &["b".to_string()]);
        assert_eq!(s.checked_index(-1).unwrap(), 1);
        assert!(s.checked_index(2).is_err());
        assert!(s
            .index_of("zz")
            .unwrap_err()
            .to_string()
            .contains("0:`a`, 1:`b`"));
    }

    #[test]
    fn stack_append_reverse() {
        let s = two();
        let a = s.select(&[0]).unwrap();
        let b = s.select(&[1]).unwrap();
        assert_eq!(a.stack(&b).unwrap(), s);
        assert!(matches!(a.stack(&a), Err(SignalError::DuplicateName(_))));
        let ap = s.append(&s).unwrap();
        assert_eq!(ap.len(), 8);
        assert_eq!(ap.channel(1), &[-1.0, 0.0, 1.0, 2.0, -1.0, 0.0, 1.0, 2.0]);
        assert!(a.append(&b).is_err());
        assert_eq!(s.reversed().channel(0), &[4.0, 3.0, 2.0, 1.0]);
        assert_eq!(s.reversed().reversed(), s);
    }

    #[test]
    fn arithmetic_and_statistics() {
        let s = two();
        let d = s.add(&s).unwrap().sub(&s).unwrap();
        assert_eq!(d, s);
        assert_eq!(s.scale(2.0).unwrap().channel(0), &[2.0, 4.0, 6.0, 8.0]);
        let e = s.add(&s.select(&[0]).unwrap()).unwrap_err();
        assert_eq!(
            e.to_string(),
            "cannot add signals of different shapes: 2 channels × 4 samples at 10 Hz vs \
             1 channel × 4 samples at 10 Hz"
        );
        assert_eq!(s.mean(), vec![2.5, 0.5]);
        assert_eq!(s.max_abs(), vec![4.0, 2.0]);
        assert!((s.rms()[0] - (30.0f64 / 4.0).sqrt()).abs() < 1e-15);
        assert_eq!(s.min(), vec![1.0, -1.0]);
        assert_eq!(s.max(), vec![4.0, 2.0]);
    }

    #[test]
    fn clone_shares_samples() {
        let s = two();
        let c = s.clone();
        assert!(std::ptr::eq(s.data().as_ptr(), c.data().as_ptr()));
    }
}
