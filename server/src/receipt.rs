//! Reproducibility receipts: what a run was (the build, the kernel, the model version, the
//! scenario) and what it produced (its trace), each in a form another run can be held to.

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};
use sim_core::{TraceRow, ValidScenario};
use utoipa::ToSchema;

/// The build's git commit, as `build.rs` found it (`CSDLAB_COMMIT`, or "unknown").
pub const COMMIT: &str = env!("CSDLAB_BUILD_COMMIT");

/// What ran and what it produced, for jobs and study members alike.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize, ToSchema)]
pub struct Receipt {
    /// The server's crate version.
    pub csdlab_version: String,
    /// The git commit the server was built from; "unknown" for a build without `.git`
    /// and without the `CSDLAB_COMMIT` build variable.
    pub commit: String,
    /// The sim-core kernel that ran: "fused" (FMA) or "portable".
    pub kernel: String,
    /// The MODEL.md specification version sim-core implements.
    pub model_version: u32,
    /// SHA-256 (hex) of the canonical resolved scenario: the JSON text the server stores
    /// for it (every default filled in, fields in declaration order).
    pub scenario_sha256: String,
    /// SHA-256 (hex) of the trace: every row in time order, each row its 19 channels in
    /// MODEL.md §7 order as little-endian IEEE-754 f64, however the trace is stored.
    /// Null for a run without a trace (a characteristic).
    pub trace_sha256: Option<String>,
}

impl Receipt {
    /// The receipt of a run of `scenario` on this build and CPU.
    pub fn new(scenario: &ValidScenario, trace_sha256: Option<String>) -> Receipt {
        Receipt::of_document(&crate::input::stored(scenario), trace_sha256)
    }

    /// As [`Receipt::new`], from the scenario's canonical text.
    pub fn of_document(document: &str, trace_sha256: Option<String>) -> Receipt {
        Receipt {
            csdlab_version: env!("CARGO_PKG_VERSION").to_string(),
            commit: COMMIT.to_string(),
            kernel: sim_core::kernel_name().to_string(),
            model_version: sim_core::MODEL_VERSION,
            scenario_sha256: hex(Sha256::digest(document.as_bytes()).as_slice()),
            trace_sha256,
        }
    }

    /// The receipt as stored (JSON text).
    pub fn to_text(&self) -> String {
        serde_json::to_string(self).expect("a receipt serialises")
    }
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// Hashes a trace row by row as a run produces it (see [`Receipt::trace_sha256`]).
#[derive(Default, Clone)]
pub struct TraceHasher {
    hasher: Sha256,
}

impl TraceHasher {
    pub fn push(&mut self, row: &TraceRow) {
        let mut bytes = [0u8; 8 * sim_core::CHANNEL_COUNT];
        for (chunk, value) in bytes.chunks_exact_mut(8).zip(row) {
            chunk.copy_from_slice(&value.to_le_bytes());
        }
        self.hasher.update(bytes);
    }

    pub fn finish(self) -> String {
        hex(self.hasher.finalize().as_slice())
    }
}

/// The plain definition: the SHA-256 of the rows' bytes laid end to end.
pub fn trace_sha256_of_rows(rows: &[TraceRow]) -> String {
    let bytes: Vec<u8> = rows
        .iter()
        .flatten()
        .flat_map(|v| v.to_le_bytes())
        .collect();
    hex(Sha256::digest(&bytes).as_slice())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_streaming_trace_hash_is_the_hash_of_the_rows_laid_end_to_end() {
        let rows: Vec<TraceRow> = (0..300)
            .map(|i| std::array::from_fn(|c| (i * 19 + c) as f64 * 0.37 - 11.0))
            .collect();
        let mut hasher = TraceHasher::default();
        rows.iter().for_each(|row| hasher.push(row));
        assert_eq!(hasher.finish(), trace_sha256_of_rows(&rows));
        let mut changed = rows.clone();
        changed[299][18] = f64::from_bits(changed[299][18].to_bits() ^ 1);
        assert_ne!(trace_sha256_of_rows(&changed), trace_sha256_of_rows(&rows));
    }

    #[test]
    fn an_empty_trace_hashes_as_no_bytes() {
        assert_eq!(
            TraceHasher::default().finish(),
            "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855"
        );
    }
}
