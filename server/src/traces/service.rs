//! Reading a stored trace: whole columns (reduced or not), or CSV or JSON text a piece at
//! a time.

use std::time::Duration;

use tokio::sync::mpsc;

use super::codec::Block;
use super::reduce::min_max_reduce;
use super::selection::{Selection, TraceRequest};
use super::store::TraceStore;
use crate::db::StoreError;

/// Text goes out in pieces of about this many bytes; CSV is formatted this many samples
/// at a time (about 60 kB with every channel).
const PIECE_BYTES: usize = 64 * 1024;
const CSV_PIECE_SAMPLES: usize = 256;
/// Pieces formatted ahead of a slow reader (one slot is kept for the stream's end).
const PIECES_AHEAD: usize = 4;
/// How long a reader may take nothing before its trace is abandoned and its body ends
/// in an error: a reader that stops reading holds no more than the pieces ahead.
pub const WRITE_TIMEOUT: Duration = Duration::from_secs(30);

#[derive(Debug, thiserror::Error)]
pub enum TraceError {
    #[error("the trace of job {0} is gone")]
    Gone(String),
    #[error("the reader took nothing for {0:?}")]
    SlowReader(Duration),
    #[error(transparent)]
    Store(#[from] StoreError),
}

/// The text of a trace, piece by piece, as a reader takes it; an error ends it early.
pub type Pieces = mpsc::Receiver<Result<String, TraceError>>;

/// The format a trace is streamed in.
#[derive(Debug, Clone, Copy)]
enum Format {
    Csv,
    Json,
}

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

    /// The trace as CSV: the header, then the rows.
    pub async fn csv(&self, job_id: &str, request: &TraceRequest) -> Result<Pieces, TraceError> {
        self.pieces(job_id, request, Format::Csv).await
    }

    /// The trace as the columnar JSON of [`super::json::TraceBody`], byte for byte.
    pub async fn json(&self, job_id: &str, request: &TraceRequest) -> Result<Pieces, TraceError> {
        self.pieces(job_id, request, Format::Json).await
    }

    /// A reduced trace is small and is formatted whole; a full one is read and formatted
    /// one block at a time while the reader keeps up, and no further once the reader is
    /// gone or has taken nothing for [`WRITE_TIMEOUT`].
    async fn pieces(
        &self,
        job_id: &str,
        request: &TraceRequest,
        format: Format,
    ) -> Result<Pieces, TraceError> {
        let (sender, receiver) = mpsc::channel(PIECES_AHEAD);
        if request.max_points.is_some() {
            let columns = self.columns(job_id, request).await?;
            let text = match format {
                Format::Csv => whole_csv(&request.selection, &columns),
                Format::Json => whole_json(&request.selection, columns),
            };
            let _ = sender.send(Ok(text)).await;
            return Ok(receiver);
        }
        let selection = request.selection.clone();
        let indices = self
            .store
            .block_indices(job_id, selection.from_s, selection.to_s)
            .await?;
        let store = self.store.clone();
        let job_id = job_id.to_string();
        let Ok(end) = sender.clone().reserve_owned().await else {
            return Ok(receiver);
        };
        tokio::spawn(async move {
            let mut out = Output::new(sender);
            let streamed = match format {
                Format::Csv => stream_csv(&store, &job_id, &indices, &selection, &mut out).await,
                Format::Json => stream_json(&store, &job_id, &indices, &selection, &mut out).await,
            };
            match streamed {
                Ok(()) => drop(end),
                // The reader has gone: there is no one to tell.
                Err(TraceError::SlowReader(_)) if out.sender.is_closed() => drop(end),
                Err(error @ TraceError::SlowReader(_)) => {
                    tracing::warn!(job = %job_id, %error, "abandoned a trace's slow reader");
                    end.send(Err(error));
                }
                Err(error) => {
                    tracing::error!(job = %job_id, %error, "streaming a trace failed");
                    end.send(Err(error));
                }
            }
        });
        Ok(receiver)
    }
}

/// The CSV text of whole columns.
fn whole_csv(selection: &Selection, columns: &[Vec<f64>]) -> String {
    let mut text = String::new();
    super::csv::header(selection, &mut text);
    for sample in 0..columns.first().map_or(0, Vec::len) {
        super::csv::row(columns.iter().map(|c| c[sample]), &mut text);
    }
    text
}

/// The JSON text of whole columns.
fn whole_json(selection: &Selection, columns: Vec<Vec<f64>>) -> String {
    serde_json::to_string(&super::json::TraceBody::new(selection, columns))
        .expect("a trace body serialises")
}

/// The text being formatted and where its pieces go.
struct Output {
    text: String,
    sender: mpsc::Sender<Result<String, TraceError>>,
}

impl Output {
    fn new(sender: mpsc::Sender<Result<String, TraceError>>) -> Output {
        Output {
            text: String::with_capacity(PIECE_BYTES * 2),
            sender,
        }
    }

    /// Sends the text so far once it makes a piece.
    async fn send_full(&mut self) -> Result<(), TraceError> {
        if self.text.len() >= PIECE_BYTES {
            self.send().await?;
        }
        Ok(())
    }

    /// Sends what text is left.
    async fn send_rest(&mut self) -> Result<(), TraceError> {
        if !self.text.is_empty() {
            self.send().await?;
        }
        Ok(())
    }

    /// Sends the text so far, waiting at most [`WRITE_TIMEOUT`] for room. A reader that
    /// has gone fails it as `SlowReader` too, told apart by the closed channel: either way
    /// the stream stops.
    async fn send(&mut self) -> Result<(), TraceError> {
        let piece = std::mem::replace(&mut self.text, String::with_capacity(PIECE_BYTES * 2));
        self.sender
            .send_timeout(Ok(piece), WRITE_TIMEOUT)
            .await
            .map_err(|_| TraceError::SlowReader(WRITE_TIMEOUT))
    }
}

/// Block `index` of job `job_id`'s trace, which must still be there.
async fn block(store: &TraceStore, job_id: &str, index: i64) -> Result<Block, TraceError> {
    store
        .block(job_id, index)
        .await?
        .ok_or_else(|| TraceError::Gone(job_id.to_string()))
}

/// Sends the CSV header and rows block by block.
async fn stream_csv(
    store: &TraceStore,
    job_id: &str,
    indices: &[i64],
    selection: &Selection,
    out: &mut Output,
) -> Result<(), TraceError> {
    super::csv::header(selection, &mut out.text);
    for &index in indices {
        let block = block(store, job_id, index).await?;
        let samples = block.samples_within(selection);
        for start in samples.clone().step_by(CSV_PIECE_SAMPLES) {
            let end = (start + CSV_PIECE_SAMPLES).min(samples.end);
            block.csv_rows(selection, start..end, &mut out.text);
            out.send_full().await?;
        }
    }
    out.send_rest().await
}

/// Sends the columnar JSON: the columns are channel-major, so the blocks are read once per
/// channel, one at a time; `points`, last in the body, is counted on the way.
async fn stream_json(
    store: &TraceStore,
    job_id: &str,
    indices: &[i64],
    selection: &Selection,
    out: &mut Output,
) -> Result<(), TraceError> {
    super::json::head(selection, &mut out.text);
    let mut points = 0;
    for (column, (&channel, name)) in selection.channels.iter().zip(selection.names()).enumerate() {
        super::json::column_start(column, name, &mut out.text);
        let mut written = 0;
        for &index in indices {
            let block = block(store, job_id, index).await?;
            let samples = block.samples_within(selection);
            super::json::values(block.column(channel, samples), &mut written, &mut out.text);
            out.send_full().await?;
        }
        points = written;
    }
    super::json::tail(selection.channels.len(), points, &mut out.text);
    out.send_rest().await
}
