//! Reading a stored trace: whole columns (reduced or not) or CSV text a piece at a time.

use tokio::sync::mpsc;

use super::codec::Block;
use super::reduce::min_max_reduce;
use super::selection::{Selection, TraceRequest};
use super::store::TraceStore;
use crate::db::StoreError;

/// CSV text goes out in pieces of about this many bytes, formatted this many samples at a
/// time (about 60 kB with every channel).
const CSV_PIECE_BYTES: usize = 64 * 1024;
const CSV_PIECE_SAMPLES: usize = 256;
/// CSV pieces formatted ahead of a slow reader.
const CSV_PIECES_AHEAD: usize = 4;

#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("the trace of job {0} is gone")]
    Gone(String),
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// CSV text of a trace, piece by piece, as a reader takes it.
pub type CsvPieces = mpsc::Receiver<Result<String, TraceError>>;

#[derive(Debug, Clone)]
pub struct TraceService {
    store: TraceStore,
}

impl TraceService {
    pub fn new(store: TraceStore) -> TraceService {
        TraceService { store }
    }

    /// The selected samples as columns in the selection's channel order, reduced to the
    /// request's point budget if it has one.
    pub async fn columns(
        &self,
        job_id: &str,
        request: &TraceRequest,
    ) -> Result<Vec<Vec<f64>>, TraceError> {
        let selection = &request.selection;
        let blocks = self
            .store
            .blocks_within(job_id, selection.from_s, selection.to_s)
            .await?;
        let total = blocks.iter().map(Block::samples).sum();
        let mut columns = vec![Vec::with_capacity(total); selection.channels.len()];
        for block in blocks {
            let samples = block.samples_within(selection);
            for (column, &channel) in columns.iter_mut().zip(&selection.channels) {
                column.extend(block.column(channel, samples.clone()));
            }
        }
        Ok(match request.max_points {
            Some(max_points) => min_max_reduce(&columns, max_points),
            None => columns,
        })
    }

    /// The trace as CSV: the header, then the rows. A reduced trace is small and is
    /// formatted whole; a full one is read and formatted one block at a time while the
    /// reader keeps up, and no further once the reader is gone.
    pub async fn csv(&self, job_id: &str, request: &TraceRequest) -> Result<CsvPieces, TraceError> {
        let (sender, receiver) = mpsc::channel(CSV_PIECES_AHEAD);
        let mut text = String::with_capacity(CSV_PIECE_BYTES * 2);
        super::csv::header(&request.selection, &mut text);
        if request.max_points.is_some() {
            let columns = self.columns(job_id, request).await?;
            for sample in 0..columns.first().map_or(0, Vec::len) {
                super::csv::row(columns.iter().map(|c| c[sample]), &mut text);
            }
            let _ = sender.send(Ok(text)).await;
        } else {
            let selection = request.selection.clone();
            let indices = self
                .store
                .block_indices(job_id, selection.from_s, selection.to_s)
                .await?;
            let store = self.store.clone();
            let job_id = job_id.to_string();
            tokio::spawn(async move {
                if let Err(error) =
                    stream_csv(&store, &job_id, &indices, &selection, text, &sender).await
                {
                    tracing::error!(job = %job_id, %error, "streaming a trace failed");
                    let _ = sender.send(Err(error)).await;
                }
            });
        }
        Ok(receiver)
    }
}

/// Sends the CSV rows block by block; returns early when the reader goes away.
async fn stream_csv(
    store: &TraceStore,
    job_id: &str,
    indices: &[i64],
    selection: &Selection,
    mut text: String,
    sender: &mpsc::Sender<Result<String, TraceError>>,
) -> Result<(), TraceError> {
    for &index in indices {
        let block = store
            .block(job_id, index)
            .await?
            .ok_or_else(|| TraceError::Gone(job_id.to_string()))?;
        let samples = block.samples_within(selection);
        for start in samples.clone().step_by(CSV_PIECE_SAMPLES) {
            let end = (start + CSV_PIECE_SAMPLES).min(samples.end);
            block.csv_rows(selection, start..end, &mut text);
            if text.len() >= CSV_PIECE_BYTES {
                let piece =
                    std::mem::replace(&mut text, String::with_capacity(CSV_PIECE_BYTES * 2));
                if sender.send(Ok(piece)).await.is_err() {
                    return Ok(());
                }
            }
        }
    }
    if !text.is_empty() {
        let _ = sender.send(Ok(text)).await;
    }
    Ok(())
}
