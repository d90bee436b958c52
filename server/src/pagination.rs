//! Cursor pagination shared by the list endpoints: `limit` and an opaque `cursor` that is
//! the ordering key of the last row of the previous page.

use sim_core::Checker;

/// A validated page request.
#[derive(Debug, Clone, Copy)]
pub struct PageRequest {
    pub limit: i64,
    pub cursor: Option<i64>,
}

impl PageRequest {
    /// Reads `limit` (default `default`, at most `max`) and `cursor`, reporting each that
    /// is malformed.
    pub fn parse(
        limit: Option<&str>,
        cursor: Option<&str>,
        default: i64,
        max: i64,
        c: &mut Checker,
    ) -> PageRequest {
        let limit = match limit.map(str::parse::<i64>) {
            None => default,
            Some(Ok(n)) if (1..=max).contains(&n) => n,
            Some(_) => {
                c.push("limit", format!("must be a whole number from 1 to {max}"));
                default
            }
        };
        let cursor = match cursor.map(str::parse::<i64>) {
            None => None,
            Some(Ok(key)) => Some(key),
            Some(Err(_)) => {
                c.push("cursor", "not a cursor this server handed out");
                None
            }
        };
        PageRequest { limit, cursor }
    }

    /// Rows to fetch: one more than the page, which tells whether there is a next page.
    pub fn fetch(&self) -> i64 {
        self.limit + 1
    }

    /// Cuts the extra row off `rows` and returns the next page's cursor, if there is one.
    pub fn next_cursor<T>(&self, rows: &mut Vec<T>, key: impl Fn(&T) -> i64) -> Option<String> {
        if rows.len() as i64 > self.limit {
            rows.truncate(self.limit as usize);
            rows.last().map(|row| key(row).to_string())
        } else {
            None
        }
    }
}
