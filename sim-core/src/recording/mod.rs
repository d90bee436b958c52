//! Recorded profiles: a CSV of time and value (flight data, a test cell's log) read into a
//! breakpoint list that stays within a stated tolerance of every recorded sample.
//!
//! [`read`] does it all or nothing: every problem of the file (a blank cell, a backwards
//! time, a value outside the model's range, an N2 jump) is reported with its row and
//! column, and a file with any problem gives no profile. What it gives carries its
//! [`Source`], so a result can be traced back to the recording.

mod decimate;
mod table;

use serde::{Deserialize, Serialize};
use sha2::{Digest, Sha256};

pub use decimate::{decimate, max_deviation, thin};

use crate::scenario::Breakpoints;
use crate::validate::{Checker, FieldError};

/// The CFM56-3's 100 % N2 speed, rpm: the default for an N2 recording in percent
/// (the B737-300's engine, as the b737-mission preset).
pub const CFM56_3_RATED_N2_RPM: f64 = 14_460.0;
/// The most problems one file reports; the last entry then counts the rest.
pub const MAX_PROBLEMS: usize = 100;
/// The most data rows one recording may have (a whole day at 16 Hz is 1.4 M).
pub const MAX_ROWS: usize = 2_000_000;
/// The highest N2 the model accepts from a recording, in percent of the rated speed.
pub const MAX_N2_PERCENT: f64 = 150.0;

/// Which profile a recording becomes.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "lowercase")]
pub enum Quantity {
    /// `engine.n2_rpm`: no steps (a shaft speed cannot jump), above 0.
    N2,
    /// `load.power_kw`: steps allowed, at least 0.
    Load,
}

/// A column, by its header's name or its 0-based index.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema), schema(as = RecordingColumn))]
#[serde(untagged)]
pub enum Column {
    Index(usize),
    Name(String),
}

/// How the time column is written.
#[derive(Debug, Clone, Copy, Default, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema), schema(as = RecordingTimeUnit))]
pub enum TimeUnit {
    #[default]
    #[serde(rename = "s")]
    Seconds,
    #[serde(rename = "ms")]
    Milliseconds,
    /// ISO-8601 / RFC 3339 timestamps (`2026-03-01T10:15:00.125Z`; without an offset, UTC).
    #[serde(rename = "iso8601")]
    Iso8601,
}

/// The unit of the value column.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema), schema(as = RecordingUnit))]
pub enum Unit {
    #[serde(rename = "rpm")]
    Rpm,
    /// Percent of the rated N2 speed.
    #[serde(rename = "%")]
    Percent,
    #[serde(rename = "kW")]
    Kw,
    #[serde(rename = "W")]
    W,
    /// Apparent power, with a power factor.
    #[serde(rename = "kVA")]
    Kva,
}

impl Unit {
    pub fn symbol(self) -> &'static str {
        match self {
            Unit::Rpm => "rpm",
            Unit::Percent => "%",
            Unit::Kw => "kW",
            Unit::W => "W",
            Unit::Kva => "kVA",
        }
    }

    /// The decimation tolerance when none is given, in this unit: 0.1 % of the rated N2
    /// (14.5 rpm at 14,460), 0.5 kW of load.
    fn default_tolerance(self, rated_rpm: f64) -> f64 {
        match self {
            Unit::Rpm => 1e-3 * rated_rpm,
            Unit::Percent => 0.1,
            Unit::Kw | Unit::Kva => 0.5,
            Unit::W => 500.0,
        }
    }
}

fn first_column() -> Column {
    Column::Index(0)
}

fn second_column() -> Column {
    Column::Index(1)
}

fn ten_seconds() -> f64 {
    10.0
}

/// A recording as a scenario document gives it in place of a breakpoint list.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema))]
#[serde(deny_unknown_fields)]
pub struct RecordingSpec {
    /// The file's text.
    pub csv: String,
    /// The file's name, kept in the [`Source`].
    #[serde(default)]
    pub name: Option<String>,
    #[serde(default = "first_column")]
    pub time_column: Column,
    #[serde(default = "second_column")]
    pub value_column: Column,
    #[serde(default)]
    pub time_unit: TimeUnit,
    /// N2: rpm (default) or %; load: kW (default), W or kVA.
    #[serde(default)]
    pub unit: Option<Unit>,
    /// kW per kVA, for a load in kVA.
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0, maximum = 1.0))]
    pub power_factor: Option<f64>,
    /// `[from, to]`, s after the first row: only these rows are kept, and the profile's
    /// time 0 is `from`.
    #[serde(default)]
    pub window_s: Option<[f64; 2]>,
    /// The largest deviation of the breakpoint line from any sample, in `unit`.
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub tolerance: Option<f64>,
    /// N2 only: an instantaneous jump (two rows at one time) becomes a ramp this long.
    #[serde(default)]
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub ramp_s: Option<f64>,
    /// A gap between two rows longer than this is a problem, s.
    #[serde(default = "ten_seconds")]
    #[cfg_attr(feature = "openapi", schema(exclusive_minimum = 0.0))]
    pub max_gap_s: f64,
}

impl RecordingSpec {
    /// A spec of `csv` with every option at its default.
    pub fn new(csv: impl Into<String>) -> RecordingSpec {
        RecordingSpec {
            csv: csv.into(),
            name: None,
            time_column: first_column(),
            value_column: second_column(),
            time_unit: TimeUnit::default(),
            unit: None,
            power_factor: None,
            window_s: None,
            tolerance: None,
            ramp_s: None,
            max_gap_s: ten_seconds(),
        }
    }
}

/// Where a profile came from: kept in the scenario beside the breakpoints.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[cfg_attr(feature = "openapi", derive(utoipa::ToSchema), schema(as = RecordingSource))]
#[serde(deny_unknown_fields)]
pub struct Source {
    pub file: Option<String>,
    /// SHA-256 of the file's text (its UTF-8 bytes), hex.
    pub sha256: String,
    /// Data rows read (the header not counted).
    pub rows: usize,
    pub time_column: Column,
    pub value_column: Column,
    pub time_unit: TimeUnit,
    pub unit: Unit,
    /// The 100 % speed an N2 recording in % was read with.
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub rated_rpm: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub power_factor: Option<f64>,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub window_s: Option<[f64; 2]>,
    /// In `unit`.
    pub tolerance: f64,
    #[serde(default, skip_serializing_if = "Option::is_none")]
    pub ramp_s: Option<f64>,
    /// Breakpoints the recording became.
    pub breakpoints: usize,
    /// The largest |breakpoint line − sample| over every kept sample, in `unit`.
    pub max_deviation: f64,
}

/// A recording read: its samples in the profile's unit (rpm, kW), the breakpoints, and
/// where they came from.
#[derive(Debug, Clone, PartialEq)]
pub struct Recorded {
    pub samples: Breakpoints,
    pub breakpoints: Breakpoints,
    pub source: Source,
}

/// Reads `spec` as the profile of `quantity`; `rated_rpm` converts an N2 in %.
///
/// Problems name their field relative to the spec: `csv` for the file's rows (each
/// message starting `row N`, with the column where a cell is at fault), or the option.
pub fn read(
    spec: &RecordingSpec,
    quantity: Quantity,
    rated_rpm: f64,
) -> Result<Recorded, Vec<FieldError>> {
    let options = Options::check(spec, quantity, rated_rpm)?;
    let mut problems = Problems::default();
    let table = table::Table::read(spec, &mut problems)?;
    problems.next_pass();
    let mut samples = options.clean(&table, &mut problems);
    problems.into_result()?;
    if let Some([from, to]) = spec.window_s {
        samples.retain(|[t, _]| (from..=to).contains(t));
        if samples.is_empty() {
            return Err(vec![FieldError::new(
                "window_s",
                format!("keeps no row: the recording has none between {from} s and {to} s"),
            )]);
        }
        samples.iter_mut().for_each(|p| p[0] -= from);
    }
    // Decimate in the recording's unit, so the tolerance and the deviation are as given.
    let breakpoints = decimate(&samples, options.tolerance);
    let deviation = max_deviation(&samples, &breakpoints);
    let scale = options.scale;
    let in_profile_unit = |points: Breakpoints| -> Breakpoints {
        points.into_iter().map(|[t, v]| [t, v * scale]).collect()
    };
    let source = Source {
        file: spec.name.clone(),
        sha256: hex(&Sha256::digest(spec.csv.as_bytes())),
        rows: table.data_rows,
        time_column: table.time_column,
        value_column: table.value_column,
        time_unit: spec.time_unit,
        unit: options.unit,
        rated_rpm: (options.unit == Unit::Percent).then_some(rated_rpm),
        power_factor: (options.unit == Unit::Kva).then_some(scale),
        window_s: spec.window_s,
        tolerance: options.tolerance,
        ramp_s: spec.ramp_s,
        breakpoints: breakpoints.len(),
        max_deviation: deviation,
    };
    Ok(Recorded {
        samples: in_profile_unit(samples),
        breakpoints: in_profile_unit(breakpoints),
        source,
    })
}

fn hex(bytes: &[u8]) -> String {
    bytes.iter().map(|b| format!("{b:02x}")).collect()
}

/// A spec's options, checked, with what they mean for this quantity.
struct Options {
    quantity: Quantity,
    unit: Unit,
    /// Profile unit per recording unit (rpm per %, kW per W, kW per kVA).
    scale: f64,
    /// The valid range of a value, in the recording's unit: (low, high], low excluded
    /// for N2 (a stopped engine), included for load.
    range: (f64, f64),
    tolerance: f64,
    ramp_s: Option<f64>,
    max_gap_s: f64,
}

impl Options {
    fn check(
        spec: &RecordingSpec,
        quantity: Quantity,
        rated_rpm: f64,
    ) -> Result<Options, Vec<FieldError>> {
        let mut c = Checker::new();
        let unit = match (quantity, spec.unit) {
            (Quantity::N2, None) => Unit::Rpm,
            (Quantity::Load, None) => Unit::Kw,
            (Quantity::N2, Some(u @ (Unit::Rpm | Unit::Percent))) => u,
            (Quantity::Load, Some(u @ (Unit::Kw | Unit::W | Unit::Kva))) => u,
            (Quantity::N2, Some(u)) => {
                c.push(
                    "unit",
                    format!("an N2 recording is in rpm or %, not {}", u.symbol()),
                );
                Unit::Rpm
            }
            (Quantity::Load, Some(u)) => {
                c.push(
                    "unit",
                    format!("a load recording is in kW, W or kVA, not {}", u.symbol()),
                );
                Unit::Kw
            }
        };
        if unit == Unit::Percent && !(rated_rpm.is_finite() && rated_rpm > 0.0) {
            c.push(
                "unit",
                format!("N2 in % needs engine.n2_rated_rpm above 0 (got {rated_rpm})"),
            );
        }
        let scale = match unit {
            Unit::Rpm | Unit::Kw => 1.0,
            Unit::Percent => rated_rpm / 100.0,
            Unit::W => 1e-3,
            Unit::Kva => match spec.power_factor {
                Some(pf) if pf.is_finite() && pf > 0.0 && pf <= 1.0 => pf,
                Some(pf) => {
                    c.push(
                        "power_factor",
                        format!("must be above 0 and at most 1 (got {pf})"),
                    );
                    1.0
                }
                None => {
                    c.push("power_factor", "a load in kVA needs its power factor");
                    1.0
                }
            },
        };
        if spec.power_factor.is_some() && unit != Unit::Kva {
            c.push("power_factor", "only a load in kVA has a power factor");
        }
        let tolerance = spec
            .tolerance
            .unwrap_or_else(|| unit.default_tolerance(rated_rpm));
        c.positive("tolerance", tolerance);
        if let Some(ramp) = spec.ramp_s {
            if quantity == Quantity::Load {
                c.push(
                    "ramp_s",
                    "only an N2 recording ramps its jumps: a load may step",
                );
            } else {
                c.positive("ramp_s", ramp);
            }
        }
        c.positive("max_gap_s", spec.max_gap_s);
        if let Some([from, to]) = spec.window_s
            && c.finite("window_s", from)
            && c.finite("window_s", to)
            && !(0.0 <= from && from < to)
        {
            c.push(
                "window_s",
                format!("a window [from, to] needs 0 <= from < to (got [{from}, {to}])"),
            );
        }
        let range = match quantity {
            Quantity::N2 => (0.0, MAX_N2_PERCENT * rated_rpm / 100.0 / scale),
            Quantity::Load => (0.0, f64::INFINITY),
        };
        c.into_result(Options {
            quantity,
            unit,
            scale,
            range,
            tolerance,
            ramp_s: spec.ramp_s,
            max_gap_s: spec.max_gap_s,
        })
    }

    /// The rows as samples `[t_s, value]`, times from the first row; every problem of
    /// range, order, gaps and jumps reported.
    fn clean(&self, table: &table::Table, problems: &mut Problems) -> Breakpoints {
        let rows = &table.rows;
        let symbol = self.unit.symbol();
        let (low, high) = self.range;
        let t0 = rows.first().map_or(0.0, |r| r.time);
        let mut samples: Breakpoints = Vec::with_capacity(rows.len());
        // The previous row as the file gives it.
        let mut previous: Option<&table::Row> = None;
        for row in rows {
            let in_range = match self.quantity {
                Quantity::N2 => row.value > low && row.value <= high,
                Quantity::Load => row.value >= low,
            };
            if !in_range {
                let range = match self.quantity {
                    Quantity::N2 => format!("(0, {high}] {symbol}"),
                    Quantity::Load => format!("[0, ∞) {symbol}"),
                };
                problems.push(
                    row.line,
                    format!(
                        "row {}, column {}: {} {symbol} is out of the model's range {range}",
                        row.line, table.value_label, row.value
                    ),
                );
            }
            let given = row.time - t0;
            let mut t = given;
            if let Some(before) = previous {
                let before_t = before.time - t0;
                if given < before_t {
                    problems.push(
                        row.line,
                        format!(
                            "row {}, column {}: time {given} s is before row {}'s {before_t} s",
                            row.line, table.time_label, before.line
                        ),
                    );
                } else if given == before_t {
                    if row.value == before.value {
                        problems.push(
                            row.line,
                            format!(
                                "row {}: repeats row {} (time {given} s, value {} {symbol})",
                                row.line, before.line, row.value
                            ),
                        );
                        previous = Some(row);
                        continue;
                    }
                    if self.quantity == Quantity::N2 {
                        match self.ramp_s {
                            Some(ramp) => {
                                t = samples.last().map_or(given, |p| p[0]) + ramp;
                            }
                            None => problems.push(
                                row.line,
                                format!(
                                    "row {}, column {}: N2 jumps from {} to {} {symbol} at \
                                     {given} s (two rows at one time), and a shaft speed cannot \
                                     jump: give ramp_s to ramp it",
                                    row.line, table.value_label, before.value, row.value
                                ),
                            ),
                        }
                    }
                } else if given - before_t > self.max_gap_s {
                    problems.push(
                        row.line,
                        format!(
                            "row {}, column {}: a gap of {} s after row {} (at {before_t} s) \
                             is longer than max_gap_s = {} s",
                            row.line,
                            table.time_label,
                            given - before_t,
                            before.line,
                            self.max_gap_s
                        ),
                    );
                }
                if let Some(&[last, _]) = samples.last()
                    && given >= before_t
                    && t < last
                {
                    problems.push(
                        row.line,
                        format!(
                            "row {}, column {}: at {given} s it comes before the end of the \
                             ramp of an earlier jump ({last} s); give a shorter ramp_s",
                            row.line, table.time_label
                        ),
                    );
                }
            }
            previous = Some(row);
            samples.push([t, row.value]);
        }
        samples
    }
}

/// Every problem of one file, each a message starting `row N`, in row order; at most
/// [`MAX_PROBLEMS`] listed, and then how many more there are. Problems come in two passes
/// (the cells, then the order of the rows), each in row order, each kept to its first
/// [`MAX_PROBLEMS`], merged at the end.
#[derive(Default)]
struct Problems {
    passes: [Vec<(u64, String)>; 2],
    pass: usize,
    count: usize,
}

impl Problems {
    fn push(&mut self, line: u64, message: String) {
        self.count += 1;
        let listed = &mut self.passes[self.pass];
        if listed.len() < MAX_PROBLEMS {
            listed.push((line, message));
        }
    }

    /// The cells are read: what follows is the second pass.
    fn next_pass(&mut self) {
        self.pass = 1;
    }

    fn into_result(self) -> Result<(), Vec<FieldError>> {
        let [mut cells, order] = self.passes;
        cells.extend(order);
        // Stable: a row's cell problems before its order problems.
        cells.sort_by_key(|(line, _)| *line);
        cells.truncate(MAX_PROBLEMS);
        let mut listed: Vec<FieldError> = cells
            .into_iter()
            .map(|(_, message)| FieldError::new("csv", message))
            .collect();
        if self.count > MAX_PROBLEMS {
            let more = self.count - MAX_PROBLEMS;
            listed.push(FieldError::new("csv", format!("and {more} more problems")));
        }
        if listed.is_empty() {
            Ok(())
        } else {
            Err(listed)
        }
    }
}

#[cfg(test)]
mod tests;
