//! What part of a trace a client asks for: channels, a time window, a point budget.

use serde::Deserialize;
use sim_core::{CHANNEL_COUNT, CHANNELS, Checker, FieldError};
use utoipa::IntoParams;
use utoipa::openapi::RefOr;
use utoipa::openapi::schema::{ArrayBuilder, ObjectBuilder, Schema, Type};

/// Which channels and which time range.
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

/// The query string of `/trace` and `/trace.csv`, as sent.
#[derive(Debug, Deserialize, IntoParams)]
#[into_params(parameter_in = Query)]
pub struct TraceQuery {
    /// Comma-separated channel names; `time_s` is always included. Default: all.
    #[param(value_type = Option<ChannelNames>, inline, style = Form, explode = false)]
    channels: Option<String>,
    /// Only samples at or after this time, s (not after `to_s`).
    #[param(value_type = Option<f64>)]
    from_s: Option<String>,
    /// Only samples at or before this time, s.
    #[param(value_type = Option<f64>)]
    to_s: Option<String>,
    /// Reduce to at most this many points per channel (min/max per bucket, peaks kept).
    #[param(value_type = Option<i64>, minimum = 2)]
    max_points: Option<String>,
}

/// `channels` as the document gives it: channel names, comma-separated (form style, not
/// exploded).
struct ChannelNames;

impl utoipa::PartialSchema for ChannelNames {
    fn schema() -> RefOr<Schema> {
        let names = CHANNELS.iter().map(|channel| channel.name);
        ArrayBuilder::new()
            .items(
                ObjectBuilder::new()
                    .schema_type(Type::String)
                    .enum_values(Some(names)),
            )
            .into()
    }
}

/// A trace query, checked.
#[derive(Debug, Clone)]
pub struct TraceRequest {
    pub selection: Selection,
    pub max_points: Option<usize>,
}

impl TraceQuery {
    /// The request, or every problem with the query at once.
    pub fn parse(&self) -> Result<TraceRequest, Vec<FieldError>> {
        let mut c = Checker::new();
        let channels = match &self.channels {
            None => (0..CHANNEL_COUNT).collect(),
            Some(list) => {
                let mut channels = vec![0];
                for name in list.split(',').map(str::trim).filter(|n| !n.is_empty()) {
                    match sim_core::trace::channel_index(name) {
                        Some(index) => channels.push(index),
                        None => c.push("channels", format!("unknown channel {name:?}")),
                    }
                }
                channels.sort_unstable();
                channels.dedup();
                channels
            }
        };
        let from_s = seconds(&mut c, "from_s", self.from_s.as_deref(), f64::MIN);
        let to_s = seconds(&mut c, "to_s", self.to_s.as_deref(), f64::MAX);
        // An int64, as the document says: more points than that is no reduction anyway.
        let max_points = match self.max_points.as_deref().map(str::parse::<i64>) {
            None => None,
            Some(Ok(n)) if n >= 2 => Some(usize::try_from(n).unwrap_or(usize::MAX)),
            Some(_) => {
                c.push("max_points", "must be a whole number of at least 2");
                None
            }
        };
        if from_s > to_s {
            c.push("from_s", "must not be after to_s");
        }
        c.into_result(TraceRequest {
            selection: Selection {
                channels,
                from_s,
                to_s,
            },
            max_points,
        })
    }
}

/// A time in seconds from the query, `default` if absent (or reported, if not a number).
fn seconds(c: &mut Checker, field: &str, text: Option<&str>, default: f64) -> f64 {
    match text.map(|t| (t, t.parse::<f64>())) {
        None => default,
        Some((_, Ok(value))) if value.is_finite() => value,
        Some((text, _)) => {
            c.push(field, format!("must be a number of seconds, not {text:?}"));
            default
        }
    }
}
