//! Reading a stored trace: whole columns (reduced or not), or CSV or JSON text a piece at
//! a time. Blocks are read and decoded, columns built and text formatted on the
//! [`Formatters`]' threads; the runtime's threads only hand the pieces to the reader.

use std::sync::Arc;
use std::time::Duration;

use tokio::sync::mpsc;

use super::codec::Block;
use super::formatters::Formatters;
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
    formatters: Formatters,
}

impl TraceService {
    /// With a formatting thread per CPU.
    pub fn new(store: TraceStore) -> TraceService {
        TraceService {
            store,
            formatters: Formatters::per_cpu(),
        }
    }

    /// The selected samples as columns in the selection's channel order, reduced to the
    /// request's point budget if it has one.
    pub async fn columns(
        &self,
        job_id: &str,
        request: &TraceRequest,
    ) -> Result<Vec<Vec<f64>>, TraceError> {
        let (service, runtime) = (self.clone(), tokio::runtime::Handle::current());
        let (job_id, request) = (job_id.to_string(), request.clone());
        self.formatters
            .run(move || {
                let blocks = runtime.block_on(service.blocks_within(&job_id, &request))?;
                Ok(columns_of(blocks, &request))
            })
            .await
    }

    /// The blocks that overlap the request's time range, in order.
    async fn blocks_within(
        &self,
        job_id: &str,
        request: &TraceRequest,
    ) -> Result<Vec<Block>, TraceError> {
        let selection = &request.selection;
        Ok(self
            .store
            .blocks_within(job_id, selection.from_s, selection.to_s)
            .await?)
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
            let (service, runtime) = (self.clone(), tokio::runtime::Handle::current());
            let (job_id, request) = (job_id.to_string(), request.clone());
            let text = self
                .formatters
                .run(move || {
                    let blocks = runtime.block_on(service.blocks_within(&job_id, &request))?;
                    let columns = columns_of(blocks, &request);
                    Ok::<_, TraceError>(match format {
                        Format::Csv => whole_csv(&request.selection, &columns),
                        Format::Json => whole_json(&request.selection, columns),
                    })
                })
                .await?;
            let _ = sender.send(Ok(text)).await;
            return Ok(receiver);
        }
        let selection = Arc::new(request.selection.clone());
        let indices = self
            .store
            .block_indices(job_id, selection.from_s, selection.to_s)
            .await?;
        let service = self.clone();
        let job_id: Arc<str> = Arc::from(job_id);
        let Ok(end) = sender.clone().reserve_owned().await else {
            return Ok(receiver);
        };
        tokio::spawn(async move {
            let mut out = Output::new(sender);
            let streamed = match format {
                Format::Csv => {
                    service
                        .stream_csv(&job_id, &indices, selection, &mut out)
                        .await
                }
                Format::Json => {
                    service
                        .stream_json(&job_id, &indices, selection, &mut out)
                        .await
                }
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

/// The selected samples of `blocks` as columns in the selection's channel order, reduced
/// to the request's point budget if it has one.
fn columns_of(blocks: Vec<Block>, request: &TraceRequest) -> Vec<Vec<f64>> {
    let selection = &request.selection;
    let total = blocks.iter().map(Block::samples).sum();
    let mut columns = vec![Vec::with_capacity(total); selection.channels.len()];
    for block in blocks {
        let samples = block.samples_within(selection);
        for (column, &channel) in columns.iter_mut().zip(&selection.channels) {
            column.extend(block.column(channel, samples.clone()));
        }
    }
    match request.max_points {
        Some(max_points) => min_max_reduce(&columns, max_points),
        None => columns,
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

    /// The text so far, for a formatting thread to go on with; it is given back after.
    fn take(&mut self) -> String {
        std::mem::take(&mut self.text)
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

impl TraceService {
    /// Block `index` of job `job_id`'s trace, which must still be there.
    async fn block(&self, job_id: &str, index: i64) -> Result<Block, TraceError> {
        self.store
            .block(job_id, index)
            .await?
            .ok_or_else(|| TraceError::Gone(job_id.to_string()))
    }

    /// Reads block `index` on the calling formatting thread: decoding a row copies its
    /// 600 kB, which is work for these threads too, not for the runtime's.
    fn block_here(
        &self,
        runtime: &tokio::runtime::Handle,
        job_id: &str,
        index: i64,
    ) -> Result<Block, TraceError> {
        runtime.block_on(self.block(job_id, index))
    }

    /// Sends the CSV header and rows block by block. Each block is read, and each piece
    /// formatted (rows of [`CSV_PIECE_SAMPLES`] until the text makes a piece or the block
    /// ends), on a formatting thread.
    async fn stream_csv(
        &self,
        job_id: &Arc<str>,
        indices: &[i64],
        selection: Arc<Selection>,
        out: &mut Output,
    ) -> Result<(), TraceError> {
        let runtime = tokio::runtime::Handle::current();
        super::csv::header(&selection, &mut out.text);
        for &index in indices {
            let (service, runtime, job_id, selection_of) = (
                self.clone(),
                runtime.clone(),
                Arc::clone(job_id),
                Arc::clone(&selection),
            );
            let (block, samples) = self
                .formatters
                .run(move || {
                    let block = service.block_here(&runtime, &job_id, index)?;
                    let samples = block.samples_within(&selection_of);
                    Ok::<_, TraceError>((Arc::new(block), samples))
                })
                .await?;
            let mut next = samples.start;
            while next < samples.end {
                let (block, selection, end, mut text) = (
                    Arc::clone(&block),
                    Arc::clone(&selection),
                    samples.end,
                    out.take(),
                );
                (out.text, next) = self
                    .formatters
                    .run(move || {
                        let mut start = next;
                        while start < end && text.len() < PIECE_BYTES {
                            let until = (start + CSV_PIECE_SAMPLES).min(end);
                            block.csv_rows(&selection, start..until, &mut text);
                            start = until;
                        }
                        (text, start)
                    })
                    .await;
                out.send_full().await?;
            }
        }
        out.send_rest().await
    }

    /// Sends the columnar JSON: the columns are channel-major, so the blocks are read once
    /// per channel, one at a time, each read and its values formatted on a formatting
    /// thread; `points`, last in the body, is counted on the way.
    async fn stream_json(
        &self,
        job_id: &Arc<str>,
        indices: &[i64],
        selection: Arc<Selection>,
        out: &mut Output,
    ) -> Result<(), TraceError> {
        let runtime = tokio::runtime::Handle::current();
        super::json::head(&selection, &mut out.text);
        let mut points = 0;
        for (column, (&channel, name)) in
            selection.channels.iter().zip(selection.names()).enumerate()
        {
            super::json::column_start(column, name, &mut out.text);
            let mut written = 0;
            for &index in indices {
                let (service, runtime, job_id, selection, mut text) = (
                    self.clone(),
                    runtime.clone(),
                    Arc::clone(job_id),
                    Arc::clone(&selection),
                    out.take(),
                );
                (out.text, written) = self
                    .formatters
                    .run(move || {
                        let block = service.block_here(&runtime, &job_id, index)?;
                        let samples = block.samples_within(&selection);
                        super::json::values(
                            block.column(channel, samples),
                            &mut written,
                            &mut text,
                        );
                        Ok::<_, TraceError>((text, written))
                    })
                    .await?;
                out.send_full().await?;
            }
            points = written;
        }
        super::json::tail(selection.channels.len(), points, &mut out.text);
        out.send_rest().await
    }
}
