//! `/trace` (columnar JSON), `/trace.csv` (streamed) and `/characteristic`.

use axum::body::{Body, Bytes};
use axum::extract::{Path, State};
use axum::http::header;
use axum::response::{IntoResponse, Response};
use serde::ser::{SerializeMap, Serializer};
use serde::{Deserialize, Serialize};
use sim_core::{CHANNELS, FieldError};
use tokio_stream::wrappers::ReceiverStream;
use utoipa::{IntoParams, ToSchema};

use super::model::{JobRow, JobStatus};
use super::routes::find;
use super::store;
use crate::app::AppState;
use crate::error::{ApiQuery, AppError, Problem};
use crate::trace::{self, Chunk, Selection};

/// CSV text is sent in pieces of about this many bytes, formatted this many samples at a
/// time (about 60 kB with every channel).
const CSV_PIECE_BYTES: usize = 64 * 1024;
const CSV_PIECE_SAMPLES: usize = 256;

#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TraceQuery {
    /// Comma-separated channel names; `time_s` is always included. Default: all.
    channels: Option<String>,
    /// Only samples at or after this time, s.
    from_s: Option<String>,
    /// Only samples at or before this time, s.
    to_s: Option<String>,
    /// Reduce to at most this many points per channel (min/max per bucket, peaks kept).
    max_points: Option<String>,
}

struct TraceRequest {
    selection: Selection,
    max_points: Option<usize>,
}

impl TraceQuery {
    /// Every problem with the query at once.
    fn parse(&self) -> Result<TraceRequest, AppError> {
        let mut errors = Vec::new();
        let mut channels = vec![0];
        if let Some(list) = &self.channels {
            for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
                match sim_core::trace::channel_index(name) {
                    Some(index) => channels.push(index),
                    None => errors.push(FieldError::new(
                        "channels",
                        format!("unknown channel {name:?}"),
                    )),
                }
            }
            channels.sort_unstable();
            channels.dedup();
        } else {
            channels = (0..sim_core::CHANNEL_COUNT).collect();
        }
        let mut time = |field: &str, text: &Option<String>, default: f64| match text {
            None => default,
            Some(text) => match text.parse::<f64>() {
                Ok(value) if value.is_finite() => value,
                _ => {
                    errors.push(FieldError::new(
                        field,
                        format!("must be a number of seconds, not {text:?}"),
                    ));
                    default
                }
            },
        };
        let from_s = time("from_s", &self.from_s, f64::MIN);
        let to_s = time("to_s", &self.to_s, f64::MAX);
        let max_points = match self.max_points.as_deref().map(str::parse::<usize>) {
            None => None,
            Some(Ok(n)) if n >= 2 => Some(n),
            Some(_) => {
                errors.push(FieldError::new(
                    "max_points",
                    "must be a whole number of at least 2",
                ));
                None
            }
        };
        if from_s > to_s {
            errors.push(FieldError::new("from_s", "must not be after to_s"));
        }
        if !errors.is_empty() {
            return Err(AppError::Invalid(errors));
        }
        Ok(TraceRequest {
            selection: Selection {
                channels,
                from_s,
                to_s,
            },
            max_points,
        })
    }
}

/// The job, if it ran `analysis` and has succeeded; otherwise 409 saying where its results
/// are, or that they are not there yet.
async fn finished_job(state: &AppState, id: &str, analysis: &str) -> Result<JobRow, AppError> {
    let row = find(state, id).await?;
    if row.analysis != analysis {
        let instead = if row.analysis == "transient" {
            "its results are its trace and metrics".to_owned()
        } else {
            format!("it has no trace; see /api/v1/jobs/{id}/characteristic")
        };
        return Err(AppError::Conflict(format!(
            "job {id} is a {} analysis; {instead}",
            row.analysis
        )));
    }
    if row.status != JobStatus::Succeeded {
        let results = if analysis == "transient" {
            "trace"
        } else {
            "characteristic"
        };
        return Err(AppError::Conflict(format!(
            "job {id} is {}; its {results} is available once it has succeeded",
            row.status.as_str()
        )));
    }
    Ok(row)
}

/// The selected samples of a trace as columns, in the selection's channel order.
async fn load_columns(
    state: &AppState,
    id: &str,
    selection: &Selection,
) -> Result<Vec<Vec<f64>>, AppError> {
    let rows = store::chunks_within(&state.db, id, selection.from_s, selection.to_s).await?;
    let total = rows.iter().map(|row| row.samples as usize).sum();
    let mut columns = vec![Vec::with_capacity(total); selection.channels.len()];
    for row in rows {
        let chunk = to_chunk(id, row)?;
        let samples = chunk.samples_within(selection);
        for (column, &channel) in columns.iter_mut().zip(&selection.channels) {
            column.extend(chunk.column(channel, samples.clone()));
        }
    }
    Ok(columns)
}

async fn read_chunk(state: &AppState, id: &str, index: i64) -> Result<Chunk, AppError> {
    let row = store::chunk(&state.db, id, index)
        .await?
        .ok_or_else(|| AppError::NotFound(format!("the trace of job {id} is gone")))?;
    to_chunk(id, row)
}

fn to_chunk(id: &str, row: store::ChunkRow) -> Result<Chunk, AppError> {
    Chunk::new(row.samples as usize, row.data).ok_or_else(|| {
        AppError::Internal(format!("trace block {} of job {id} is corrupt", row.block))
    })
}

/// Serialises pairs as a JSON object whose keys keep their order.
struct OrderedMap<V>(Vec<(&'static str, V)>);

impl<V: Serialize> Serialize for OrderedMap<V> {
    fn serialize<S: Serializer>(&self, serializer: S) -> Result<S::Ok, S::Error> {
        let mut map = serializer.serialize_map(Some(self.0.len()))?;
        for (key, value) in &self.0 {
            map.serialize_entry(key, value)?;
        }
        map.end()
    }
}

/// The columnar trace body.
#[derive(Serialize, ToSchema)]
#[schema(example = json!({"channels": ["time_s", "frequency_hz"],
    "units": {"time_s": "s", "frequency_hz": "Hz"},
    "columns": {"time_s": [0.0, 0.001], "frequency_hz": [400.0, 400.01]}, "points": 2}))]
pub struct TraceBody {
    /// Channel names in MODEL.md §7 order, `time_s` first.
    channels: Vec<&'static str>,
    /// The unit of each channel.
    #[schema(value_type = Object)]
    units: OrderedMap<&'static str>,
    /// One array per channel, all `points` long.
    #[schema(value_type = Object)]
    columns: OrderedMap<Vec<f64>>,
    points: usize,
}

/// A succeeded transient job's trace as columnar JSON.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/trace", tag = "traces",
    params(("id" = String, Path, description = "Job id"), TraceQuery),
    responses((status = 200, body = TraceBody),
              (status = 404, body = Problem),
              (status = 409, description = "Not succeeded yet, or a characteristic job", body = Problem),
              (status = 422, description = "Bad query parameters", body = Problem)))]
pub async fn trace_json(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(query): ApiQuery<TraceQuery>,
) -> Result<Response, AppError> {
    let request = query.parse()?;
    finished_job(&state, &id, "transient").await?;
    let mut columns = load_columns(&state, &id, &request.selection).await?;
    if let Some(max_points) = request.max_points {
        columns = trace::min_max_reduce(&columns, max_points);
    }
    let channels: Vec<&'static str> = request.selection.names().collect();
    let body = TraceBody {
        units: OrderedMap(
            request
                .selection
                .channels
                .iter()
                .map(|&c| (CHANNELS[c].name, CHANNELS[c].unit))
                .collect(),
        ),
        points: columns.first().map_or(0, Vec::len),
        columns: OrderedMap(channels.iter().copied().zip(columns).collect()),
        channels,
    };
    let json = serde_json::to_vec(&body).map_err(|e| AppError::Internal(e.to_string()))?;
    Ok(([(header::CONTENT_TYPE, "application/json")], json).into_response())
}

/// A succeeded transient job's trace as CSV, streamed one stored block at a time.
#[utoipa::path(get, path = "/api/v1/jobs/{id}/trace.csv", tag = "traces",
    params(("id" = String, Path, description = "Job id"), TraceQuery),
    responses((status = 200, description = "Header = the MODEL.md §7 channel names; one row per sample",
               body = String, content_type = "text/csv"),
              (status = 404, body = Problem),
              (status = 409, body = Problem),
              (status = 422, body = Problem)))]
pub async fn trace_csv(
    State(state): State<AppState>,
    Path(id): Path<String>,
    ApiQuery(query): ApiQuery<TraceQuery>,
) -> Result<Response, AppError> {
    let request = query.parse()?;
    finished_job(&state, &id, "transient").await?;
    let (sender, receiver) = tokio::sync::mpsc::channel::<Result<Bytes, std::io::Error>>(4);
    let mut text = String::with_capacity(CSV_PIECE_BYTES * 2);
    trace::csv_header(&request.selection, &mut text);
    if let Some(max_points) = request.max_points {
        // A reduced trace is small: reduce it whole, then send it.
        let columns = load_columns(&state, &id, &request.selection).await?;
        let columns = trace::min_max_reduce(&columns, max_points);
        for sample in 0..columns.first().map_or(0, Vec::len) {
            trace::csv_row(columns.iter().map(|c| c[sample]), &mut text);
        }
        let _ = sender.send(Ok(Bytes::from(text))).await;
    } else {
        let indices = store::chunk_indices(
            &state.db,
            &id,
            request.selection.from_s,
            request.selection.to_s,
        )
        .await?;
        tokio::spawn(stream_csv(
            state,
            id,
            indices,
            request.selection,
            text,
            sender,
        ));
    }
    Ok((
        [(header::CONTENT_TYPE, "text/csv; charset=utf-8")],
        Body::from_stream(ReceiverStream::new(receiver)),
    )
        .into_response())
}

/// Sends the CSV rows block by block; stops when the client goes away.
async fn stream_csv(
    state: AppState,
    id: String,
    indices: Vec<i64>,
    selection: Selection,
    mut text: String,
    sender: tokio::sync::mpsc::Sender<Result<Bytes, std::io::Error>>,
) {
    for index in indices {
        let chunk = match read_chunk(&state, &id, index).await {
            Ok(chunk) => chunk,
            Err(error) => {
                tracing::error!(job = %id, %error, "streaming a trace failed");
                let _ = sender
                    .send(Err(std::io::Error::other("trace unavailable")))
                    .await;
                return;
            }
        };
        let samples = chunk.samples_within(&selection);
        for start in samples.clone().step_by(CSV_PIECE_SAMPLES) {
            let end = (start + CSV_PIECE_SAMPLES).min(samples.end);
            chunk.csv_rows(&selection, start..end, &mut text);
            if text.len() >= CSV_PIECE_BYTES {
                let piece =
                    std::mem::replace(&mut text, String::with_capacity(CSV_PIECE_BYTES * 2));
                if sender.send(Ok(Bytes::from(piece))).await.is_err() {
                    return;
                }
            }
        }
    }
    if !text.is_empty() {
        let _ = sender.send(Ok(Bytes::from(text))).await;
    }
}

/// A succeeded characteristic job's curves (MODEL.md §9).
#[utoipa::path(get, path = "/api/v1/jobs/{id}/characteristic", tag = "traces",
    params(("id" = String, Path, description = "Job id")),
    responses((status = 200, description = "`{\"curves\": [...]}`", body = Object),
              (status = 404, body = Problem),
              (status = 409, description = "Not succeeded yet, or a transient job", body = Problem)))]
pub async fn characteristic(
    State(state): State<AppState>,
    Path(id): Path<String>,
) -> Result<Response, AppError> {
    finished_job(&state, &id, "characteristic").await?;
    let text = store::characteristic(&state.db, &id)
        .await?
        .ok_or_else(|| AppError::Internal(format!("job {id} succeeded without its curves")))?;
    Ok(([(header::CONTENT_TYPE, "application/json")], text).into_response())
}
