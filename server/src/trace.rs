//! Traces at rest and on the wire: compact channel-major blocks of little-endian f64 in
//! SQLite, CSV rows, and the peak-preserving min/max reduction.

use std::fmt::Write as _;
use std::ops::Range;

use sim_core::{CHANNEL_COUNT, CHANNELS, TraceRow};

/// Samples per stored block: large enough that a 40 s trace is ten rows, small enough
/// that streaming one block at a time keeps memory constant.
pub const CHUNK_SAMPLES: usize = 4096;

/// One stored block of consecutive samples.
pub struct EncodedChunk {
    pub first_s: f64,
    pub last_s: f64,
    pub samples: usize,
    pub data: Vec<u8>,
}

/// Builds a trace's stored blocks sample by sample, so that a run holds its trace once,
/// already in the stored form.
#[derive(Default)]
pub struct TraceBlocks {
    done: Vec<EncodedChunk>,
    block: Vec<TraceRow>,
}

impl TraceBlocks {
    pub fn push(&mut self, row: &TraceRow) {
        if self.block.capacity() == 0 {
            self.block.reserve_exact(CHUNK_SAMPLES);
        }
        self.block.push(*row);
        if self.block.len() == CHUNK_SAMPLES {
            self.seal();
        }
    }

    /// Every block, the last one possibly short.
    pub fn finish(mut self) -> Vec<EncodedChunk> {
        self.seal();
        self.done
    }

    /// Encodes the open block channel after channel.
    fn seal(&mut self) {
        let (Some(first), Some(last)) = (self.block.first(), self.block.last()) else {
            return;
        };
        let mut data = Vec::with_capacity(self.block.len() * CHANNEL_COUNT * 8);
        for channel in 0..CHANNEL_COUNT {
            for row in &self.block {
                data.extend_from_slice(&row[channel].to_le_bytes());
            }
        }
        self.done.push(EncodedChunk {
            first_s: first[0],
            last_s: last[0],
            samples: self.block.len(),
            data,
        });
        self.block.clear();
    }
}

/// A stored block, read back.
pub struct Chunk {
    samples: usize,
    data: Vec<u8>,
}

impl Chunk {
    /// `None` if the blob does not hold `samples` values for every channel.
    pub fn new(samples: usize, data: Vec<u8>) -> Option<Chunk> {
        (data.len() == samples * CHANNEL_COUNT * 8).then_some(Chunk { samples, data })
    }

    pub fn samples(&self) -> usize {
        self.samples
    }

    pub fn value(&self, channel: usize, sample: usize) -> f64 {
        let at = (channel * self.samples + sample) * 8;
        f64::from_le_bytes(self.data[at..at + 8].try_into().expect("8 bytes"))
    }

    /// One channel's values over a range of samples.
    pub fn column(&self, channel: usize, samples: Range<usize>) -> impl Iterator<Item = f64> + '_ {
        let start = (channel * self.samples + samples.start) * 8;
        let end = (channel * self.samples + samples.end) * 8;
        self.data[start..end]
            .chunks_exact(8)
            .map(|bytes| f64::from_le_bytes(bytes.try_into().expect("8 bytes")))
    }

    /// The samples whose time lies in the selection's range (time only grows).
    pub fn samples_within(&self, selection: &Selection) -> Range<usize> {
        let time: Vec<f64> = self.column(0, 0..self.samples).collect();
        let first = time.partition_point(|&t| t < selection.from_s);
        let end = time.partition_point(|&t| t <= selection.to_s);
        first..end.max(first)
    }

    /// Appends the CSV rows of `samples` of this block, the selected channels only.
    pub fn csv_rows(&self, selection: &Selection, samples: Range<usize>, out: &mut String) {
        for sample in samples {
            csv_row(
                selection.channels.iter().map(|&c| self.value(c, sample)),
                out,
            );
        }
    }
}

impl From<EncodedChunk> for Chunk {
    fn from(encoded: EncodedChunk) -> Self {
        Chunk {
            samples: encoded.samples,
            data: encoded.data,
        }
    }
}

/// Which channels a client asked for and over which time range.
#[derive(Debug, Clone)]
pub struct Selection {
    /// Channel indices in MODEL.md §7 order; `time_s` (0) always first.
    pub channels: Vec<usize>,
    pub from_s: f64,
    pub to_s: f64,
}

impl Selection {
    /// Every channel, every sample.
    pub fn everything() -> Selection {
        Selection {
            channels: (0..CHANNEL_COUNT).collect(),
            from_s: f64::MIN,
            to_s: f64::MAX,
        }
    }

    pub fn names(&self) -> impl Iterator<Item = &'static str> + '_ {
        self.channels.iter().map(|&c| CHANNELS[c].name)
    }
}

/// The CSV header line of the selected channels.
pub fn csv_header(selection: &Selection, out: &mut String) {
    let names: Vec<&str> = selection.names().collect();
    out.push_str(&names.join(","));
    out.push('\n');
}

/// One CSV row, each value as `{}` prints it: the shortest text that reads back as the
/// same f64, so the CSV and the JSON carry identical numbers.
pub fn csv_row(values: impl Iterator<Item = f64>, out: &mut String) {
    let mut buffer = ryu::Buffer::new();
    for (i, value) in values.enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_number(value, &mut buffer, out);
    }
    out.push('\n');
}

/// Writes `value` exactly as `{}` does, with Ryu where that is safe. In [1e-5, 1e6) Ryu
/// finds the same shortest digits as `{}` and spells them alike but for a trailing `.0`
/// (`numbers_are_written_exactly_as_display_writes_them` checks this); beyond that range
/// the two can differ in the 17th digit, so those values, rare in a trace, are left to
/// `{}`.
fn push_number(value: f64, buffer: &mut ryu::Buffer, out: &mut String) {
    let magnitude = value.abs();
    if magnitude == 0.0 || (1e-5..1e6).contains(&magnitude) {
        let text = buffer.format_finite(value);
        out.push_str(text.strip_suffix(".0").unwrap_or(text));
    } else {
        write!(out, "{value}").expect("writing to a String");
    }
}

/// Reduces columns (the first is time) to at most `max_points` samples, keeping each
/// channel's extremes: every bucket of consecutive samples yields its minimum and its
/// maximum in the order they occur, stamped with the bucket's first and last time.
pub fn min_max_reduce(columns: &[Vec<f64>], max_points: usize) -> Vec<Vec<f64>> {
    let n = columns.first().map_or(0, Vec::len);
    if n <= max_points || max_points < 2 {
        return columns.to_vec();
    }
    let buckets = max_points / 2;
    let bounds = |k: usize| (k * n / buckets, (k + 1) * n / buckets);
    columns
        .iter()
        .enumerate()
        .map(|(c, column)| {
            let mut reduced = Vec::with_capacity(buckets * 2);
            for k in 0..buckets {
                let (start, end) = bounds(k);
                let bucket = &column[start..end];
                if c == 0 {
                    reduced.extend([bucket[0], bucket[bucket.len() - 1]]);
                    continue;
                }
                let (mut lo, mut hi) = (0, 0);
                for (i, &v) in bucket.iter().enumerate() {
                    if v < bucket[lo] {
                        lo = i;
                    }
                    if v > bucket[hi] {
                        hi = i;
                    }
                }
                let (first, second) = if lo <= hi { (lo, hi) } else { (hi, lo) };
                reduced.extend([bucket[first], bucket[second]]);
            }
            reduced
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_two_sample_spike_survives_reduction_to_1000_points() {
        let n = 40_001;
        let time: Vec<f64> = (0..n).map(|i| i as f64 * 1e-3).collect();
        let mut signal = vec![400.0; n];
        signal[23_456] = 450.0;
        signal[23_457] = 450.0;
        signal[30_000] = 350.0;
        let reduced = min_max_reduce(&[time, signal], 1000);
        assert_eq!(reduced[0].len(), 1000);
        assert!(reduced[1].contains(&450.0));
        assert!(reduced[1].contains(&350.0));
        assert!(reduced[0].windows(2).all(|w| w[0] <= w[1]));
    }

    #[test]
    fn numbers_are_written_exactly_as_display_writes_them() {
        let mut buffer = ryu::Buffer::new();
        let mut check = |value: f64| {
            let mut fast = String::new();
            push_number(value, &mut buffer, &mut fast);
            assert_eq!(fast, format!("{value}"), "bits {:#x}", value.to_bits());
        };
        for special in [
            0.0, -0.0, 1.0, -1.0, 400.0, 1e-5, 9.99e-6, 1e15, 1e16, 1e300, 5e-324,
        ] {
            check(special);
        }
        for special in [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN_POSITIVE,
        ] {
            check(special);
        }
        // A deterministic xorshift over raw bit patterns and over values of trace size.
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        for _ in 0..300_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            check(f64::from_bits(state));
            // Every decade of the fast range, with full 52-bit mantissas and both signs.
            let decade = (state >> 53) % 11;
            let mantissa = f64::from_bits((state & ((1 << 52) - 1)) | (1023 << 52));
            let sign = if state & 1 == 1 { -1.0 } else { 1.0 };
            check(sign * mantissa * 10f64.powi(decade as i32 - 5));
        }
    }

    #[test]
    fn short_columns_are_returned_whole() {
        let columns = vec![vec![0.0, 1.0, 2.0], vec![5.0, 6.0, 7.0]];
        assert_eq!(min_max_reduce(&columns, 10), columns);
    }

    #[test]
    fn blocks_round_trip() {
        let rows: Vec<TraceRow> = (0..5000)
            .map(|i| std::array::from_fn(|c| i as f64 + c as f64 / 100.0))
            .collect();
        let mut blocks = TraceBlocks::default();
        rows.iter().for_each(|row| blocks.push(row));
        let chunks = blocks.finish();
        assert_eq!(chunks.len(), 2);
        assert_eq!(chunks[1].samples, 5000 - CHUNK_SAMPLES);
        let second = Chunk::new(chunks[1].samples, chunks[1].data.clone()).unwrap();
        assert_eq!(second.value(3, 10), rows[CHUNK_SAMPLES + 10][3]);
        assert_eq!(chunks[1].first_s, rows[CHUNK_SAMPLES][0]);
        assert_eq!(chunks[1].last_s, rows[4999][0]);
        let window = Selection {
            channels: vec![0, 3],
            from_s: 4100.0,
            to_s: 4110.5,
        };
        let samples = second.samples_within(&window);
        assert_eq!(samples, 4100 - CHUNK_SAMPLES..4111 - CHUNK_SAMPLES);
        let column: Vec<f64> = second.column(3, samples).collect();
        assert_eq!(column.first(), Some(&rows[4100][3]));
        assert_eq!(column.len(), 11);
    }
}
