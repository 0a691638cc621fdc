//! Whitespace-separated numeric tables, one row per line, each column with its own number of
//! decimals.

use crate::error::{data_err, CoreResult};
use std::fmt::Write;

/// Formats `rows` (row-major, `decimals.len()` columns) as text lines. A column whose decimals
/// is negative is written as an integer.
pub fn format_table(rows: &[f64], decimals: &[i32]) -> CoreResult<String> {
    let cols = decimals.len();
    if cols == 0 || rows.len() % cols != 0 {
        return data_err(format!("format_table: {} values do not fill rows of {cols} columns", rows.len()));
    }
    let mut s = String::with_capacity(rows.len() * 16);
    for row in rows.chunks_exact(cols) {
        for (c, (v, &d)) in row.iter().zip(decimals).enumerate() {
            if c > 0 {
                s.push(' ');
            }
            // writing into a String cannot fail
            if d < 0 {
                let _ = write!(s, "{}", v.round() as i64);
            } else {
                let _ = write!(s, "{:.*}", d as usize, v);
            }
        }
        s.push('\n');
    }
    Ok(s)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_columns_with_their_decimals() {
        let s = format_table(&[0.0, 116454.005, 30.12345678901, -1.5, 0.0, 1.0, 2.0, 3.0], &[-1, 3, 11, 2]).unwrap();
        assert_eq!(s, "0 116454.005 30.12345678901 -1.50\n0 1.000 2.00000000000 3.00\n");
        assert!(format_table(&[1.0, 2.0, 3.0], &[1, 1]).is_err());
    }
}
