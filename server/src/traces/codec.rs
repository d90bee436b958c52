//! Traces at rest: blocks of consecutive samples, channel-major, little-endian f64.

use std::ops::Range;

use sim_core::{CHANNEL_COUNT, TraceRow};

use super::selection::Selection;

/// Samples per stored block: large enough that a 40 s trace is ten rows, small enough
/// that streaming one block at a time keeps memory constant.
pub const BLOCK_SAMPLES: usize = 4096;

/// One block as it is stored.
pub struct TraceBlock {
    pub first_s: f64,
    pub last_s: f64,
    pub samples: usize,
    pub data: Vec<u8>,
}

/// Builds a trace's blocks sample by sample, so that a run holds its trace once, already
/// in the stored form.
#[derive(Default)]
pub struct BlockWriter {
    done: Vec<TraceBlock>,
    open: Vec<TraceRow>,
}

impl BlockWriter {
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
        let mut data = Vec::with_capacity(self.open.len() * CHANNEL_COUNT * 8);
        for channel in 0..CHANNEL_COUNT {
            for row in &self.open {
                data.extend_from_slice(&row[channel].to_le_bytes());
            }
        }
        self.done.push(TraceBlock {
            first_s: first[0],
            last_s: last[0],
            samples: self.open.len(),
            data,
        });
        self.open.clear();
    }
}

/// A stored block, read back.
pub struct Block {
    samples: usize,
    data: Vec<u8>,
}

impl Block {
    /// `None` if the blob does not hold `samples` values for every channel.
    pub fn new(samples: usize, data: Vec<u8>) -> Option<Block> {
        (data.len() == samples * CHANNEL_COUNT * 8).then_some(Block { samples, data })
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
            super::csv::row(
                selection.channels.iter().map(|&c| self.value(c, sample)),
                out,
            );
        }
    }
}

impl From<TraceBlock> for Block {
    fn from(stored: TraceBlock) -> Self {
        Block {
            samples: stored.samples,
            data: stored.data,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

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
        let second = Block::new(blocks[1].samples, blocks[1].data.clone()).unwrap();
        assert_eq!(second.value(3, 10), rows[BLOCK_SAMPLES + 10][3]);
        assert_eq!(blocks[1].first_s, rows[BLOCK_SAMPLES][0]);
        assert_eq!(blocks[1].last_s, rows[4999][0]);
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
}
