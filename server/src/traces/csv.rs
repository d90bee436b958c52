//! Traces as CSV text: the header of the selected channels, and rows whose numbers read
//! back as the same f64 the JSON carries.

use std::fmt::Write as _;

use super::selection::Selection;

/// The CSV header line of the selected channels.
pub fn header(selection: &Selection, out: &mut String) {
    let names: Vec<&str> = selection.names().collect();
    out.push_str(&names.join(","));
    out.push('\n');
}

/// One CSV row, each value as `{}` prints it: the shortest text that reads back as the
/// same f64, so the CSV and the JSON carry identical numbers.
pub fn row(values: impl Iterator<Item = f64>, out: &mut String) {
    let mut buffer = ryu::Buffer::new();
    for (i, value) in values.enumerate() {
        if i > 0 {
            out.push(',');
        }
        push_number(value, &mut buffer, out);
    }
    out.push('\n');
}

/// Writes `value` exactly as `{}` does, with Ryu where that is safe. In [1e-5, 1e6) Ryu
/// finds the same shortest digits as `{}` and spells them alike but for a trailing `.0`
/// (`numbers_are_written_exactly_as_display_writes_them` checks this); beyond that range
/// the two can differ in the 17th digit, so those values, rare in a trace, are left to
/// `{}`.
fn push_number(value: f64, buffer: &mut ryu::Buffer, out: &mut String) {
    let magnitude = value.abs();
    if magnitude == 0.0 || (1e-5..1e6).contains(&magnitude) {
        let text = buffer.format_finite(value);
        out.push_str(text.strip_suffix(".0").unwrap_or(text));
    } else {
        write!(out, "{value}").expect("writing to a String");
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn numbers_are_written_exactly_as_display_writes_them() {
        let mut buffer = ryu::Buffer::new();
        let mut check = |value: f64| {
            let mut fast = String::new();
            push_number(value, &mut buffer, &mut fast);
            assert_eq!(fast, format!("{value}"), "bits {:#x}", value.to_bits());
        };
        for special in [
            0.0, -0.0, 1.0, -1.0, 400.0, 1e-5, 9.99e-6, 1e15, 1e16, 1e300, 5e-324,
        ] {
            check(special);
        }
        for special in [
            f64::NAN,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::MAX,
            f64::MIN_POSITIVE,
        ] {
            check(special);
        }
        // A deterministic xorshift over raw bit patterns and over values of trace size.
        let mut state = 0x9e37_79b9_7f4a_7c15_u64;
        for _ in 0..300_000 {
            state ^= state << 13;
            state ^= state >> 7;
            state ^= state << 17;
            check(f64::from_bits(state));
            // Every decade of the fast range, with full 52-bit mantissas and both signs.
            let decade = (state >> 53) % 11;
            let mantissa = f64::from_bits((state & ((1 << 52) - 1)) | (1023 << 52));
            let sign = if state & 1 == 1 { -1.0 } else { 1.0 };
            check(sign * mantissa * 10f64.powi(decade as i32 - 5));
        }
    }
}
