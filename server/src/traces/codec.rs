//! Traces at rest: blocks of consecutive samples, channel-major, each channel compressed
//! on its own with pco, and a uniform time column not stored at all (BENCHMARKS.md,
//! "Traces at rest"). The plain encoding, little-endian f64, is kept beside it: blocks
//! written before the compressed one read as they always did, and the tests hold one
//! encoding to the other to the bit.

use std::ops::Range;
use std::sync::OnceLock;

use sim_core::{CHANNEL_COUNT, TraceRow};

use super::selection::Selection;

/// Samples per stored block: large enough that a 40 s trace is ten rows, small enough
/// that streaming one block at a time keeps memory constant.
pub const BLOCK_SAMPLES: usize = 4096;

/// pco's compression level: 6 stores 0.6 % more than its default 8 and encodes 4.5 times
/// faster (4.4 against 20 ms a block on b737-mission; BENCHMARKS.md).
const PCO_LEVEL: usize = 6;

/// How a block's data is stored (the `encoding` column of `trace_blocks`).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Encoding {
    /// For every channel in order, `samples` little-endian f64 (the plain version).
    Raw = 0,
    /// A time header, then every stored channel as a `u32` length and a pco stream.
    Pco = 1,
}

impl Encoding {
    pub fn from_code(code: i64) -> Option<Encoding> {
        match code {
            0 => Some(Encoding::Raw),
            1 => Some(Encoding::Pco),
            _ => None,
        }
    }
}

/// The first byte of a pco block: the time column is stored like any other channel, or
/// is the run's clock — `samples` instants `(first + i·every) × step_s`, computed as
/// sim-core computes its time (a whole number of steps times the step) — and not stored.
const TIME_STORED: u8 = 0;
const TIME_CLOCK: u8 = 1;
/// The clock's header: the tag, `step_s` (f64), `first` and `every` (u64 steps).
const CLOCK_HEADER: usize = 1 + 3 * 8;

/// A run's uniform clock: sample `i` of a block is at `(first + i·every) × step_s`.
#[derive(Debug, Clone, Copy, PartialEq)]
struct Clock {
    step_s: f64,
    first: u64,
    every: u64,
}

impl Clock {
    /// The one way a clock's time is computed, on write (to check it) and on read.
    fn time(&self, sample: usize) -> f64 {
        (self.first + sample as u64 * self.every) as f64 * self.step_s
    }

    /// The clock of `time` if it is one, every instant reproduced to the bit.
    fn of(time: &[f64], step_s: f64) -> Option<Clock> {
        if !(step_s.is_finite() && step_s > 0.0) {
            return None;
        }
        let steps = |t: f64| {
            let n = (t / step_s).round();
            (n >= 0.0 && n < 2f64.powi(53)).then_some(n as u64)
        };
        let first = steps(*time.first()?)?;
        let every = match time.get(1) {
            Some(&t) => steps(t)?.checked_sub(first)?,
            None => 0,
        };
        let clock = Clock {
            step_s,
            first,
            every,
        };
        let last = first.checked_add(every.checked_mul(time.len() as u64)?)?;
        (last < 1 << 53
            && time
                .iter()
                .enumerate()
                .all(|(i, t)| clock.time(i).to_bits() == t.to_bits()))
        .then_some(clock)
    }
}

/// One block as it is stored.
pub struct TraceBlock {
    pub first_s: f64,
    pub last_s: f64,
    pub samples: usize,
    pub encoding: Encoding,
    pub data: Vec<u8>,
}

/// Builds a trace's blocks sample by sample, so that a run holds its trace once, already
/// in the stored form.
#[derive(Default)]
pub struct BlockWriter {
    done: Vec<TraceBlock>,
    open: Vec<TraceRow>,
    /// The run's integration step, s: a block whose time is a whole number of steps at a
    /// constant interval stores no time column. Without it the time column is stored.
    step_s: Option<f64>,
}

impl BlockWriter {
    /// A writer for a run whose samples are at whole multiples of `step_s`.
    pub fn with_step(step_s: f64) -> BlockWriter {
        BlockWriter {
            step_s: Some(step_s),
            ..BlockWriter::default()
        }
    }

    pub fn push(&mut self, row: &TraceRow) {
        if self.open.capacity() == 0 {
            self.open.reserve_exact(BLOCK_SAMPLES);
        }
        self.open.push(*row);
        if self.open.len() == BLOCK_SAMPLES {
            self.seal();
        }
    }

    /// Every block, the last one possibly short.
    pub fn finish(mut self) -> Vec<TraceBlock> {
        self.seal();
        self.done
    }

    /// Encodes the open block channel after channel.
    fn seal(&mut self) {
        let (Some(first), Some(last)) = (self.open.first(), self.open.last()) else {
            return;
        };
        let (first_s, last_s) = (first[0], last[0]);
        let columns = columns(&self.open);
        self.done.push(TraceBlock {
            first_s,
            last_s,
            samples: self.open.len(),
            encoding: Encoding::Pco,
            data: encode_pco(&columns, self.step_s),
        });
        self.open.clear();
    }
}

/// A block's rows as channel-major columns.
fn columns(rows: &[TraceRow]) -> Vec<Vec<f64>> {
    (0..CHANNEL_COUNT)
        .map(|channel| rows.iter().map(|row| row[channel]).collect())
        .collect()
}

/// The plain encoding of a block's columns.
pub fn encode_raw(columns: &[Vec<f64>]) -> Vec<u8> {
    columns
        .iter()
        .flat_map(|column| column.iter().flat_map(|v| v.to_le_bytes()))
        .collect()
}

/// The pco encoding of a block's columns (channel 0 the time): the time as a clock if
/// `step_s` makes one of it to the bit, else stored; then each stored channel.
pub fn encode_pco(columns: &[Vec<f64>], step_s: Option<f64>) -> Vec<u8> {
    let clock = step_s.and_then(|step_s| Clock::of(&columns[0], step_s));
    let mut data = Vec::new();
    let stored = match clock {
        Some(clock) => {
            data.push(TIME_CLOCK);
            data.extend_from_slice(&clock.step_s.to_le_bytes());
            data.extend_from_slice(&clock.first.to_le_bytes());
            data.extend_from_slice(&clock.every.to_le_bytes());
            &columns[1..]
        }
        None => {
            data.push(TIME_STORED);
            columns
        }
    };
    for column in stored {
        let packed = pco::standalone::simpler_compress(column, PCO_LEVEL)
            .expect("pco compresses any f64 column");
        data.extend_from_slice(&(packed.len() as u32).to_le_bytes());
        data.extend_from_slice(&packed);
    }
    data
}

/// Where one channel of a stored block comes from.
enum Source {
    /// Bytes `[at..at + 8·samples]` of the data, little-endian f64.
    Raw(usize),
    /// A pco stream in the data.
    Pco(Range<usize>),
    Clock(Clock),
}

/// A stored block, read back. Each channel is decoded once, when it is first read, into
/// a column: a stream that reads one channel of every block decodes only that channel.
pub struct Block {
    samples: usize,
    data: Vec<u8>,
    sources: Vec<Source>,
    columns: Vec<OnceLock<Vec<f64>>>,
}

impl Block {
    /// `None` if the blob does not hold `samples` values for every channel in
    /// `encoding`'s layout.
    pub fn new(samples: usize, encoding: Encoding, data: Vec<u8>) -> Option<Block> {
        let sources = match encoding {
            Encoding::Raw => (data.len() == samples * CHANNEL_COUNT * 8).then(|| {
                (0..CHANNEL_COUNT)
                    .map(|channel| Source::Raw(channel * samples * 8))
                    .collect()
            })?,
            Encoding::Pco => pco_sources(samples, &data)?,
        };
        Some(Block {
            samples,
            data,
            sources,
            columns: (0..CHANNEL_COUNT).map(|_| OnceLock::new()).collect(),
        })
    }

    pub fn samples(&self) -> usize {
        self.samples
    }

    /// Channel `channel`'s values, decoded on first use.
    fn decoded(&self, channel: usize) -> &[f64] {
        self.columns[channel].get_or_init(|| match &self.sources[channel] {
            Source::Raw(at) => self.data[*at..*at + self.samples * 8]
                .chunks_exact(8)
                .map(|bytes| f64::from_le_bytes(bytes.try_into().expect("8 bytes")))
                .collect(),
            Source::Clock(clock) => (0..self.samples).map(|i| clock.time(i)).collect(),
            Source::Pco(range) => {
                let values: Vec<f64> =
                    pco::standalone::simple_decompress(&self.data[range.clone()])
                        .unwrap_or_default();
                // Only a blob edited by hand fails here: its structure was checked.
                assert_eq!(
                    values.len(),
                    self.samples,
                    "a corrupt trace block: channel {channel} does not decode"
                );
                values
            }
        })
    }

    pub fn value(&self, channel: usize, sample: usize) -> f64 {
        self.decoded(channel)[sample]
    }

    /// One channel's values over a range of samples.
    pub fn column(&self, channel: usize, samples: Range<usize>) -> impl Iterator<Item = f64> + '_ {
        self.decoded(channel)[samples].iter().copied()
    }

    /// The samples whose time lies in the selection's range (time only grows).
    pub fn samples_within(&self, selection: &Selection) -> Range<usize> {
        let time = self.decoded(0);
        let first = time.partition_point(|&t| t < selection.from_s);
        let end = time.partition_point(|&t| t <= selection.to_s);
        first..end.max(first)
    }

    /// Appends the CSV rows of `samples` of this block, the selected channels only.
    pub fn csv_rows(&self, selection: &Selection, samples: Range<usize>, out: &mut String) {
        let columns: Vec<&[f64]> = selection
            .channels
            .iter()
            .map(|&c| self.decoded(c))
            .collect();
        for sample in samples {
            super::csv::row(columns.iter().map(|column| column[sample]), out);
        }
    }
}

/// The channels of a pco block's data, `None` unless its header and lengths fit exactly.
fn pco_sources(samples: usize, data: &[u8]) -> Option<Vec<Source>> {
    let mut sources = Vec::with_capacity(CHANNEL_COUNT);
    let mut at = match *data.first()? {
        TIME_STORED => 1,
        TIME_CLOCK => {
            let word =
                |i: usize| -> Option<[u8; 8]> { data.get(1 + 8 * i..9 + 8 * i)?.try_into().ok() };
            sources.push(Source::Clock(Clock {
                step_s: f64::from_le_bytes(word(0)?),
                first: u64::from_le_bytes(word(1)?),
                every: u64::from_le_bytes(word(2)?),
            }));
            CLOCK_HEADER
        }
        _ => return None,
    };
    while sources.len() < CHANNEL_COUNT {
        let length = u32::from_le_bytes(data.get(at..at + 4)?.try_into().ok()?) as usize;
        let range = at + 4..at + 4 + length;
        data.get(range.clone())?;
        at = range.end;
        sources.push(Source::Pco(range));
    }
    (at == data.len() && samples > 0).then_some(sources)
}

impl From<TraceBlock> for Block {
    fn from(stored: TraceBlock) -> Self {
        Block::new(stored.samples, stored.encoding, stored.data)
            .expect("a block just encoded reads back")
    }
}

#[cfg(test)]
mod tests {
    use proptest::prelude::*;

    use super::*;

    fn rows_of(columns: &[Vec<f64>]) -> Vec<TraceRow> {
        (0..columns[0].len())
            .map(|i| std::array::from_fn(|c| columns[c][i]))
            .collect()
    }

    /// Every value of every channel of the two blocks, compared as bits.
    fn assert_same_bits(a: &Block, b: &Block) {
        assert_eq!(a.samples(), b.samples());
        for channel in 0..CHANNEL_COUNT {
            let a: Vec<u64> = a
                .column(channel, 0..a.samples())
                .map(f64::to_bits)
                .collect();
            let b: Vec<u64> = b
                .column(channel, 0..b.samples())
                .map(f64::to_bits)
                .collect();
            assert_eq!(a, b, "channel {channel}");
        }
    }

    fn both(columns: &[Vec<f64>], step_s: Option<f64>) -> (Block, Block) {
        let samples = columns[0].len();
        let raw = Block::new(samples, Encoding::Raw, encode_raw(columns)).unwrap();
        let pco = Block::new(samples, Encoding::Pco, encode_pco(columns, step_s)).unwrap();
        (raw, pco)
    }

    #[test]
    fn blocks_round_trip() {
        let rows: Vec<TraceRow> = (0..5000)
            .map(|i| std::array::from_fn(|c| i as f64 + c as f64 / 100.0))
            .collect();
        let mut writer = BlockWriter::default();
        rows.iter().for_each(|row| writer.push(row));
        let blocks = writer.finish();
        assert_eq!(blocks.len(), 2);
        assert_eq!(blocks[1].samples, 5000 - BLOCK_SAMPLES);
        assert_eq!(blocks[1].first_s, rows[BLOCK_SAMPLES][0]);
        assert_eq!(blocks[1].last_s, rows[4999][0]);
        let second = Block::from(blocks.into_iter().nth(1).unwrap());
        assert_eq!(second.value(3, 10), rows[BLOCK_SAMPLES + 10][3]);
        let window = Selection {
            channels: vec![0, 3],
            from_s: 4100.0,
            to_s: 4110.5,
        };
        let samples = second.samples_within(&window);
        assert_eq!(samples, 4100 - BLOCK_SAMPLES..4111 - BLOCK_SAMPLES);
        let column: Vec<f64> = second.column(3, samples).collect();
        assert_eq!(column.first(), Some(&rows[4100][3]));
        assert_eq!(column.len(), 11);
    }

    #[test]
    fn a_run_clock_is_not_stored_and_reads_back_to_the_bit() {
        // sim-core's time: sample k at (k·every) steps of step_s.
        let (step_s, every) = (1e-5, 100u64);
        let columns: Vec<Vec<f64>> = (0..CHANNEL_COUNT)
            .map(|c| {
                (0..BLOCK_SAMPLES as u64)
                    .map(|k| match c {
                        0 => ((7 * BLOCK_SAMPLES as u64 + k) * every) as f64 * step_s,
                        _ => (k as f64 * 0.37 + c as f64).sin(),
                    })
                    .collect()
            })
            .collect();
        let with_clock = encode_pco(&columns, Some(step_s));
        let without = encode_pco(&columns, None);
        assert_eq!(with_clock[0], TIME_CLOCK);
        assert_eq!(without[0], TIME_STORED);
        assert!(with_clock.len() < without.len());
        let (raw, pco) = both(&columns, Some(step_s));
        assert_same_bits(&raw, &pco);
        // The naive t0 + i·dt is not sim-core's time: it misses some instants.
        let t0 = columns[0][0];
        let dt = columns[0][1] - t0;
        assert!(
            (0..BLOCK_SAMPLES).any(|i| (t0 + i as f64 * dt).to_bits() != columns[0][i].to_bits())
        );
    }

    #[test]
    fn a_time_column_off_the_clock_by_one_bit_is_stored() {
        let step_s = 1e-3;
        let mut columns: Vec<Vec<f64>> = (0..CHANNEL_COUNT)
            .map(|_| (0..100).map(|k| k as f64 * step_s).collect())
            .collect();
        assert_eq!(encode_pco(&columns, Some(step_s))[0], TIME_CLOCK);
        columns[0][57] = f64::from_bits(columns[0][57].to_bits() + 1);
        let data = encode_pco(&columns, Some(step_s));
        assert_eq!(data[0], TIME_STORED, "the fallback keeps the time column");
        let (raw, pco) = both(&columns, Some(step_s));
        assert_same_bits(&raw, &pco);
        // A step that does not divide the times, and one sample, are stored too.
        assert_eq!(encode_pco(&columns, Some(0.0))[0], TIME_STORED);
        let one: Vec<Vec<f64>> = columns.iter().map(|c| c[..1].to_vec()).collect();
        let (raw, pco) = both(&one, Some(step_s));
        assert_same_bits(&raw, &pco);
    }

    #[test]
    fn edge_values_round_trip_to_the_bit() {
        let edges = [
            0.0,
            -0.0,
            f64::MIN_POSITIVE,
            f64::MIN_POSITIVE / 3.0,
            -f64::from_bits(1),
            f64::from_bits(1),
            f64::MAX,
            f64::MIN,
            1e308,
            -1e-308,
            1.0,
            std::f64::consts::PI,
        ];
        let columns: Vec<Vec<f64>> = (0..CHANNEL_COUNT)
            .map(|c| match c {
                0 => (0..500).map(|k| k as f64 * 0.25).collect(),
                // Constant columns, ±0 and subnormal ones among them.
                1 => vec![-0.0; 500],
                2 => vec![f64::from_bits(3); 500],
                3 => vec![f64::MAX; 500],
                _ => (0..500).map(|k| edges[(k * c) % edges.len()]).collect(),
            })
            .collect();
        let (raw, pco) = both(&columns, Some(0.25));
        assert_same_bits(&raw, &pco);
        // Rows in, raw and pco out: the writer's rows are the columns.
        let mut writer = BlockWriter::with_step(0.25);
        rows_of(&columns).iter().for_each(|row| writer.push(row));
        let written = Block::from(writer.finish().pop().unwrap());
        assert_same_bits(&raw, &written);
    }

    #[test]
    fn a_block_whose_lengths_do_not_fit_is_refused() {
        let columns: Vec<Vec<f64>> = (0..CHANNEL_COUNT).map(|_| vec![1.0; 10]).collect();
        let data = encode_pco(&columns, None);
        assert!(Block::new(10, Encoding::Pco, data[..data.len() - 1].to_vec()).is_none());
        let mut longer = data.clone();
        longer.push(0);
        assert!(Block::new(10, Encoding::Pco, longer).is_none());
        assert!(Block::new(10, Encoding::Raw, data).is_none());
        assert!(Block::new(10, Encoding::Pco, vec![9]).is_none());
    }

    fn finite() -> impl Strategy<Value = f64> {
        prop_oneof![
            any::<f64>().prop_filter("finite", |v| v.is_finite()),
            Just(0.0),
            Just(-0.0),
            (1u64..1 << 52).prop_map(f64::from_bits),
            -1e6..1e6f64,
        ]
    }

    proptest! {
        #![proptest_config(ProptestConfig::with_cases(64))]
        #[test]
        fn pco_blocks_read_as_raw_ones(
            samples in 1usize..600,
            seed in prop::collection::vec(finite(), CHANNEL_COUNT..CHANNEL_COUNT * 8),
            step_s in prop_oneof![Just(1e-4), Just(1e-3), Just(0.1), 1e-6..1.0f64],
            every in 1u64..1000,
        ) {
            let columns: Vec<Vec<f64>> = (0..CHANNEL_COUNT)
                .map(|c| {
                    (0..samples)
                        .map(|k| match c {
                            0 => (k as u64 * every) as f64 * step_s,
                            _ => seed[(k * c + k / 7) % seed.len()] * if k % 3 == 0 { 1.0 } else { 0.5 },
                        })
                        .collect()
                })
                .collect();
            let (raw, pco) = both(&columns, Some(step_s));
            assert_same_bits(&raw, &pco);
        }
    }
}
