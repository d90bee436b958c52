//! The CSV text of a recording as rows of (time, value): the delimiter found (comma,
//! semicolon or tab; with a semicolon or tab a decimal comma is read too), a header row
//! found or not, the two columns picked by name or index, every bad cell reported.

use super::{Column, MAX_ROWS, Problems, RecordingSpec, TimeUnit};
use crate::validate::FieldError;

/// One data row that read cleanly.
pub(super) struct Row {
    /// The row's line in the file, 1-based, the header counted.
    pub line: u64,
    /// s (relative to the first timestamp for ISO-8601 times).
    pub time: f64,
    /// In the recording's unit.
    pub value: f64,
}

pub(super) struct Table {
    pub rows: Vec<Row>,
    /// Data rows in the file, read cleanly or not.
    pub data_rows: usize,
    /// The columns, by header name where the file has a header.
    pub time_column: Column,
    pub value_column: Column,
    /// How problems name the columns: `"N2"`, or the column's 1-based number.
    pub time_label: String,
    pub value_label: String,
}

/// The delimiter: the first line's semicolon or tab if it has one, otherwise a comma.
fn delimiter(text: &str) -> u8 {
    let first = text.lines().find(|l| !l.trim().is_empty()).unwrap_or("");
    if first.contains(';') {
        b';'
    } else if first.contains('\t') {
        b'\t'
    } else {
        b','
    }
}

/// A number as a recording writes it; `decimal_comma` reads `12,5` as 12.5.
fn number(cell: &str, decimal_comma: bool) -> Result<f64, String> {
    let text = if decimal_comma {
        cell.replace(',', ".")
    } else {
        cell.to_string()
    };
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok(v),
        Ok(v) => Err(format!("{v} is not a value")),
        Err(_) => Err(format!("{cell:?} is not a number")),
    }
}

/// The time of a cell, s; ISO-8601 timestamps as nanoseconds since the epoch, turned
/// into seconds after the first row's.
enum Time {
    Seconds(f64),
    Nanos(i128),
}

fn time(cell: &str, unit: TimeUnit, decimal_comma: bool) -> Result<Time, String> {
    match unit {
        TimeUnit::Seconds => number(cell, decimal_comma).map(Time::Seconds),
        TimeUnit::Milliseconds => number(cell, decimal_comma).map(|ms| Time::Seconds(ms * 1e-3)),
        TimeUnit::Iso8601 => {
            let stamp = cell.parse::<jiff::Timestamp>().or_else(|_| {
                cell.parse::<jiff::civil::DateTime>()
                    .and_then(|dt| dt.to_zoned(jiff::tz::TimeZone::UTC))
                    .map(|z| z.timestamp())
            });
            stamp
                .map(|s| Time::Nanos(s.as_nanosecond()))
                .map_err(|_| format!("{cell:?} is not an ISO-8601 timestamp"))
        }
    }
}

/// The index of `column` in `header` (or as given), or the problem at `field`.
fn resolve(
    column: &Column,
    field: &str,
    header: Option<&csv::StringRecord>,
) -> Result<usize, FieldError> {
    match (column, header) {
        (Column::Index(i), _) => Ok(*i),
        (Column::Name(name), Some(header)) => {
            header.iter().position(|h| h == name).ok_or_else(|| {
                let names: Vec<&str> = header.iter().collect();
                FieldError::new(
                    field,
                    format!("no column named {name:?}; the header has {names:?}"),
                )
            })
        }
        (Column::Name(name), None) => Err(FieldError::new(
            field,
            format!("the file has no header row, so no column named {name:?}: give its index"),
        )),
    }
}

impl Table {
    /// The rows of `spec.csv`; bad cells go to `problems`, a file that cannot be read as
    /// a table at all (no rows, a column that does not exist) is an error at its field.
    pub fn read(spec: &RecordingSpec, problems: &mut Problems) -> Result<Table, Vec<FieldError>> {
        // A spreadsheet's export may start with a byte-order mark: not part of the header.
        let text = spec.csv.strip_prefix('\u{feff}').unwrap_or(&spec.csv);
        let delimiter = delimiter(text);
        let decimal_comma = delimiter != b',';
        let mut reader = csv::ReaderBuilder::new()
            .has_headers(false)
            .flexible(true)
            .trim(csv::Trim::All)
            .delimiter(delimiter)
            .from_reader(text.as_bytes());
        let mut records = reader.records().filter(|r| {
            // Blank lines are not rows.
            !matches!(r, Ok(record) if record.iter().all(str::is_empty))
        });
        let Some(first) = records.next() else {
            return Err(vec![FieldError::new("csv", "is empty: no rows to read")]);
        };
        let first = first.map_err(|e| vec![FieldError::new("csv", format!("row 1: {e}"))])?;
        // A header is a first row whose time cell is not a time.
        let by_name = matches!(spec.time_column, Column::Name(_))
            || matches!(spec.value_column, Column::Name(_));
        let first_time_cell = match &spec.time_column {
            Column::Index(i) => first.get(*i),
            Column::Name(_) => None,
        };
        let has_header = by_name
            || first_time_cell.is_none_or(|c| time(c, spec.time_unit, decimal_comma).is_err());
        let header = has_header.then_some(&first);
        let columns = (
            resolve(&spec.time_column, "time_column", header),
            resolve(&spec.value_column, "value_column", header),
        );
        let (time_at, value_at) = match columns {
            (Ok(t), Ok(v)) => (t, v),
            (t, v) => return Err([t.err(), v.err()].into_iter().flatten().collect()),
        };
        if time_at == value_at {
            return Err(vec![FieldError::new(
                "value_column",
                "is the time column: the value must be another column",
            )]);
        }
        let label = |at: usize| match header.and_then(|h| h.get(at)) {
            Some(name) => format!("{name:?}"),
            None => format!("{}", at + 1),
        };
        let name_of = |at: usize| match header.and_then(|h| h.get(at)) {
            Some(name) => Column::Name(name.to_string()),
            None => Column::Index(at),
        };
        let mut table = Table {
            rows: Vec::new(),
            data_rows: 0,
            time_column: name_of(time_at),
            value_column: name_of(value_at),
            time_label: label(time_at),
            value_label: label(value_at),
        };
        let time_label = table.time_label.clone();
        let mut origin: Option<i128> = None;
        let data = (!has_header)
            .then_some(Ok(first))
            .into_iter()
            .chain(records);
        for record in data {
            table.data_rows += 1;
            if table.data_rows > MAX_ROWS {
                return Err(vec![FieldError::new(
                    "csv",
                    format!("has more than {MAX_ROWS} data rows; keep a window of it"),
                )]);
            }
            let record = match record {
                Ok(record) => record,
                Err(e) => {
                    let line = e.position().map_or(0, |p| p.line());
                    problems.push(line, format!("row {line}: {e}"));
                    continue;
                }
            };
            let line = record.position().map_or(0, |p| p.line());
            let cell = |at: usize, label: &str| match record.get(at) {
                None => Err(format!(
                    "row {line}: has {} cells, so no column {label}",
                    record.len()
                )),
                Some("") => Err(format!("row {line}, column {label}: blank cell")),
                Some(text) => Ok(text),
            };
            let t = cell(time_at, &time_label).and_then(|text| {
                time(text, spec.time_unit, decimal_comma)
                    .map_err(|e| format!("row {line}, column {time_label}: {e}"))
            });
            let v = cell(value_at, &table.value_label).and_then(|text| {
                number(text, decimal_comma)
                    .map_err(|e| format!("row {line}, column {}: {e}", table.value_label))
            });
            match (t, v) {
                (Ok(t), Ok(value)) => {
                    let time = match t {
                        Time::Seconds(s) => s,
                        Time::Nanos(ns) => {
                            let origin = *origin.get_or_insert(ns);
                            (ns - origin) as f64 * 1e-9
                        }
                    };
                    table.rows.push(Row { line, time, value });
                }
                (t, v) => {
                    for problem in [t.err(), v.err()].into_iter().flatten() {
                        problems.push(line, problem);
                    }
                }
            }
        }
        if table.data_rows == 0 {
            return Err(vec![FieldError::new(
                "csv",
                "has a header but no data rows",
            )]);
        }
        Ok(table)
    }
}
