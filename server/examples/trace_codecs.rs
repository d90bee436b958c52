//! Measures the candidate encodings of a trace block at rest on real preset traces
//! (BENCHMARKS.md, section "Traces at rest (issue 12, item 4)"):
//!
//! ```text
//! cargo run --release -p server --example trace_codecs -- b737-mission load-steps test-stand
//! ```
//!
//! Each block (4,096 samples) is encoded channel by channel, as the store keeps it. The
//! candidates: per channel byte-shuffle and zstd, XOR with the previous value then
//! byte-shuffle and zstd, and pco; each with the time column (channel 0) stored and
//! without it (a block whose time is the run's clock to the bit stores 25 bytes instead);
//! then what `traces/codec.rs` stores. Bytes per value are over every value of the trace,
//! the time column included, as the raw 8 are.

use std::time::Instant;

use sim_core::{CHANNEL_COUNT, TraceRecorder, TraceRow};

use server::traces::codec;

const BLOCK: usize = codec::BLOCK_SAMPLES;
const ZSTD_LEVEL: i32 = 3;

fn shuffle(values: &[u64]) -> Vec<u8> {
    let mut out = vec![0; values.len() * 8];
    for (i, v) in values.iter().enumerate() {
        for (b, byte) in v.to_le_bytes().into_iter().enumerate() {
            out[b * values.len() + i] = byte;
        }
    }
    out
}

fn unshuffle(bytes: &[u8]) -> Vec<u64> {
    let n = bytes.len() / 8;
    (0..n)
        .map(|i| u64::from_le_bytes(std::array::from_fn(|b| bytes[b * n + i])))
        .collect()
}

trait Candidate {
    fn name(&self) -> &'static str;
    fn encode(&self, column: &[f64]) -> Vec<u8>;
    fn decode(&self, bytes: &[u8]) -> Vec<f64>;
}

struct ShuffleZstd;
impl Candidate for ShuffleZstd {
    fn name(&self) -> &'static str {
        "shuffle+zstd"
    }
    fn encode(&self, column: &[f64]) -> Vec<u8> {
        let bits: Vec<u64> = column.iter().map(|v| v.to_bits()).collect();
        zstd::bulk::compress(&shuffle(&bits), ZSTD_LEVEL).unwrap()
    }
    fn decode(&self, bytes: &[u8]) -> Vec<f64> {
        let raw = zstd::bulk::decompress(bytes, BLOCK * 8).unwrap();
        unshuffle(&raw).into_iter().map(f64::from_bits).collect()
    }
}

struct XorShuffleZstd;
impl Candidate for XorShuffleZstd {
    fn name(&self) -> &'static str {
        "xor+shuffle+zstd"
    }
    fn encode(&self, column: &[f64]) -> Vec<u8> {
        let mut previous = 0u64;
        let bits: Vec<u64> = column
            .iter()
            .map(|v| {
                let b = v.to_bits();
                let x = b ^ previous;
                previous = b;
                x
            })
            .collect();
        zstd::bulk::compress(&shuffle(&bits), ZSTD_LEVEL).unwrap()
    }
    fn decode(&self, bytes: &[u8]) -> Vec<f64> {
        let raw = zstd::bulk::decompress(bytes, BLOCK * 8).unwrap();
        let mut previous = 0u64;
        unshuffle(&raw)
            .into_iter()
            .map(|x| {
                previous ^= x;
                f64::from_bits(previous)
            })
            .collect()
    }
}

struct Pco;
impl Candidate for Pco {
    fn name(&self) -> &'static str {
        "pco"
    }
    fn encode(&self, column: &[f64]) -> Vec<u8> {
        pco::standalone::simpler_compress(column, pco_level()).unwrap()
    }
    fn decode(&self, bytes: &[u8]) -> Vec<f64> {
        pco::standalone::simple_decompress(bytes).unwrap()
    }
}

/// `PCO_LEVEL` or pco's default, 8.
fn pco_level() -> usize {
    std::env::var("PCO_LEVEL")
        .ok()
        .and_then(|l| l.parse().ok())
        .unwrap_or(pco::DEFAULT_COMPRESSION_LEVEL)
}

fn main() {
    let names: Vec<String> = std::env::args().skip(1).collect();
    let candidates: [&dyn Candidate; 3] = [&ShuffleZstd, &XorShuffleZstd, &Pco];
    println!(
        "| preset | samples | uniform-time blocks | candidate | B/value (time stored) | B/value (uniform time not stored) | encode ms/block | decode ms/block |"
    );
    println!("|---|---|---|---|---|---|---|---|");
    for name in names {
        let preset = sim_core::preset(&name).expect("a preset's name");
        let scenario = preset.scenario.validate().expect("presets are valid");
        let mut recorder = TraceRecorder::default();
        sim_core::run(&scenario, &mut recorder).expect("presets run");
        let rows: Vec<TraceRow> = recorder.rows;
        let blocks: Vec<Vec<Vec<f64>>> = rows
            .chunks(BLOCK)
            .map(|block| {
                (0..CHANNEL_COUNT)
                    .map(|c| block.iter().map(|row| row[c]).collect())
                    .collect()
            })
            .collect();
        let step_s = scenario.step_s();
        // A block whose time the store keeps as the run's clock (codec.rs's check).
        let uniform: Vec<bool> = blocks
            .iter()
            .map(|b| codec::encode_pco(b, Some(step_s))[0] == 1)
            .collect();
        let values = rows.len() * CHANNEL_COUNT;
        if std::env::var_os("PER_CHANNEL").is_some() {
            for (c, channel) in sim_core::CHANNELS.iter().enumerate() {
                let sizes: Vec<usize> = candidates
                    .iter()
                    .map(|k| blocks.iter().map(|b| k.encode(&b[c]).len()).sum())
                    .collect();
                let whole: Vec<f64> = rows.iter().map(|r| r[c]).collect();
                let whole_pco = Pco.encode(&whole).len();
                println!(
                    "  {name} {:<18} B/value: {}  pco over the whole trace {:.3}",
                    channel.name,
                    sizes
                        .iter()
                        .map(|s| format!("{:.3}", *s as f64 / rows.len() as f64))
                        .collect::<Vec<_>>()
                        .join(" "),
                    whole_pco as f64 / rows.len() as f64
                );
            }
        }
        for candidate in candidates {
            let (mut with_time, mut without_time) = (0usize, 0usize);
            let mut encode_s = 0.0;
            let mut decode_s = 0.0;
            for (block, &uniform) in blocks.iter().zip(&uniform) {
                let started = Instant::now();
                let encoded: Vec<Vec<u8>> = block.iter().map(|c| candidate.encode(c)).collect();
                encode_s += started.elapsed().as_secs_f64();
                let started = Instant::now();
                let decoded: Vec<Vec<f64>> = encoded.iter().map(|e| candidate.decode(e)).collect();
                decode_s += started.elapsed().as_secs_f64();
                for (column, back) in block.iter().zip(&decoded) {
                    assert!(
                        column
                            .iter()
                            .zip(back)
                            .all(|(a, b)| a.to_bits() == b.to_bits()),
                        "{} is lossless",
                        candidate.name()
                    );
                }
                let sizes: Vec<usize> = encoded.iter().map(Vec::len).collect();
                let all: usize = sizes.iter().sum::<usize>() + 4 * CHANNEL_COUNT;
                with_time += all;
                without_time += if uniform {
                    all - sizes[0] - 4 + 25
                } else {
                    all
                };
            }
            println!(
                "| {name} | {} | {}/{} | {} | {:.3} | {:.3} | {:.3} | {:.3} |",
                rows.len(),
                uniform.iter().filter(|&&u| u).count(),
                uniform.len(),
                candidate.name(),
                with_time as f64 / values as f64,
                without_time as f64 / values as f64,
                encode_s * 1e3 / blocks.len() as f64,
                decode_s * 1e3 / blocks.len() as f64,
            );
        }
        // What the store writes and reads: codec.rs's BlockWriter and Block.
        let started = Instant::now();
        let mut writer = codec::BlockWriter::with_step(step_s);
        rows.iter().for_each(|row| writer.push(row));
        let stored = writer.finish();
        let encode_s = started.elapsed().as_secs_f64();
        let bytes: usize = stored.iter().map(|b| b.data.len()).sum();
        let started = Instant::now();
        let mut checked = 0;
        for (block, stored) in blocks.iter().zip(stored) {
            let read = codec::Block::from(stored);
            for (c, column) in block.iter().enumerate() {
                assert!(
                    read.column(c, 0..column.len())
                        .zip(column)
                        .all(|(a, b)| a.to_bits() == b.to_bits())
                );
                checked += column.len();
            }
        }
        let decode_s = started.elapsed().as_secs_f64();
        assert_eq!(checked, values);
        println!(
            "| {name} | {} | {}/{} | stored (codec.rs: pco level 6, clock time) | - | {:.3} | {:.3} | {:.3} |",
            rows.len(),
            uniform.iter().filter(|&&u| u).count(),
            uniform.len(),
            bytes as f64 / values as f64,
            encode_s * 1e3 / blocks.len() as f64,
            decode_s * 1e3 / blocks.len() as f64,
        );
    }
}
