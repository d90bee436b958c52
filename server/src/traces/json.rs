//! The columnar JSON body of `/trace`.

use serde::Serialize;
use serde::ser::{SerializeMap, Serializer};
use sim_core::CHANNELS;
use utoipa::ToSchema;

use super::selection::Selection;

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

impl TraceBody {
    /// `columns` in the selection's channel order.
    pub fn new(selection: &Selection, columns: Vec<Vec<f64>>) -> TraceBody {
        let channels: Vec<&'static str> = selection.names().collect();
        TraceBody {
            units: OrderedMap(
                selection
                    .channels
                    .iter()
                    .map(|&c| (CHANNELS[c].name, CHANNELS[c].unit))
                    .collect(),
            ),
            points: columns.first().map_or(0, Vec::len),
            columns: OrderedMap(channels.iter().copied().zip(columns).collect()),
            channels,
        }
    }
}
