//! The columnar JSON body of `/trace`: whole ([`TraceBody`], for a reduced trace), or
//! written a piece at a time with the same bytes ([`head`], [`column_start`], [`values`],
//! [`tail`]) for a full one.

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

/// The body up to the first column: `{"channels":[...],"units":{...},"columns":{`.
pub fn head(selection: &Selection, out: &mut String) {
    let channels: Vec<&'static str> = selection.names().collect();
    let units = OrderedMap(
        selection
            .channels
            .iter()
            .map(|&c| (CHANNELS[c].name, CHANNELS[c].unit))
            .collect(),
    );
    out.push_str("{\"channels\":");
    out.push_str(&serde_json::to_string(&channels).expect("names serialise"));
    out.push_str(",\"units\":");
    out.push_str(&serde_json::to_string(&units).expect("units serialise"));
    out.push_str(",\"columns\":{");
}

/// Opens the array of the `index`th column, named `name`.
pub fn column_start(index: usize, name: &str, out: &mut String) {
    if index > 0 {
        out.push_str("],");
    }
    out.push_str(&serde_json::to_string(name).expect("a name serialises"));
    out.push_str(":[");
}

/// Appends values to the open column; `written` counts the column's values so far.
/// Each number is written by serde_json itself, so the bytes are those of [`TraceBody`].
pub fn values(values: impl Iterator<Item = f64>, written: &mut usize, out: &mut String) {
    let mut number = Vec::with_capacity(32);
    for value in values {
        if *written > 0 {
            out.push(',');
        }
        *written += 1;
        number.clear();
        serde_json::to_writer(&mut number, &value).expect("writing to a Vec");
        out.push_str(std::str::from_utf8(&number).expect("JSON is UTF-8"));
    }
}

/// Closes the last column and the body; `columns` is how many were written.
pub fn tail(columns: usize, points: usize, out: &mut String) {
    if columns > 0 {
        out.push(']');
    }
    out.push_str("},\"points\":");
    out.push_str(&points.to_string());
    out.push('}');
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The pieces, written a few values at a time, spell what the whole body serialises to.
    #[test]
    fn the_written_body_is_byte_for_byte_the_serialised_one() {
        let odd = [
            0.0,
            -0.0,
            1.0,
            400.0,
            -1.5e-7,
            1e16,
            1e300,
            5e-324,
            f64::MAX,
            f64::NAN,
            f64::INFINITY,
            0.1 + 0.2,
        ];
        let mut state = 0x2545_f491_4f6c_dd1d_u64;
        let mut column = |c: usize| -> Vec<f64> {
            (0..1000)
                .map(|i| {
                    state ^= state << 13;
                    state ^= state >> 7;
                    state ^= state << 17;
                    match i % 3 {
                        0 => odd[(i + c) % odd.len()],
                        1 => f64::from_bits(state),
                        _ => 400.0 + (state >> 11) as f64 / (1u64 << 53) as f64,
                    }
                })
                .collect()
        };
        for selection in [
            Selection::everything(),
            Selection {
                channels: vec![0, 2, 5],
                ..Selection::everything()
            },
        ] {
            let columns: Vec<Vec<f64>> = selection.channels.iter().map(|&c| column(c)).collect();
            let whole = serde_json::to_string(&TraceBody::new(&selection, columns.clone()))
                .expect("serialises");
            let mut written = String::new();
            head(&selection, &mut written);
            for (index, (values_of, name)) in columns.iter().zip(selection.names()).enumerate() {
                column_start(index, name, &mut written);
                let mut count = 0;
                for chunk in values_of.chunks(37) {
                    values(chunk.iter().copied(), &mut count, &mut written);
                }
            }
            tail(columns.len(), 1000, &mut written);
            assert_eq!(written, whole);
        }
        let empty = Selection {
            channels: vec![0],
            from_s: 1.0,
            to_s: 0.0,
        };
        let whole = serde_json::to_string(&TraceBody::new(&empty, vec![vec![]])).unwrap();
        let mut written = String::new();
        head(&empty, &mut written);
        column_start(0, "time_s", &mut written);
        tail(1, 0, &mut written);
        assert_eq!(written, whole);
    }
}
