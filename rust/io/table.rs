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
            if d < 0 {
                push_fixed(&mut s, *v, 0);
            } else {
                push_fixed(&mut s, *v, d as u32);
            }
        }
        s.push('\n');
    }
    Ok(s)
}

/// Appends v with `d` decimals. Values that fit in 18 digits once scaled go through integer
/// arithmetic (rounded half away from zero), several times faster than `format!`'s exact
/// float printing; anything else falls back to it.
#[inline]
fn push_fixed(s: &mut String, v: f64, d: u32) {
    const POW10: [f64; 16] = [1e0, 1e1, 1e2, 1e3, 1e4, 1e5, 1e6, 1e7, 1e8, 1e9, 1e10, 1e11, 1e12, 1e13, 1e14, 1e15];
    let scaled = if (d as usize) < POW10.len() { (v.abs() * POW10[d as usize]).round() } else { f64::INFINITY };
    if !(scaled < 9e17) {
        // writing into a String cannot fail
        let _ = write!(s, "{:.*}", d as usize, v);
        return;
    }
    let mut n = scaled as u64;
    if v < 0.0 && n != 0 {
        s.push('-');
    }
    let mut buf = [0u8; 24];
    let mut i = buf.len();
    let mut digits = 0u32;
    loop {
        if digits == d && d > 0 {
            i -= 1;
            buf[i] = b'.';
        }
        i -= 1;
        buf[i] = b'0' + (n % 10) as u8;
        n /= 10;
        digits += 1;
        if n == 0 && digits > d {
            break;
        }
    }
    // only ASCII digits, '.' were written
    s.push_str(std::str::from_utf8(&buf[i..]).unwrap_or("nan"));
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn formats_columns_with_their_decimals() {
        let s = format_table(&[0.0, 116454.005, 30.12345678901, -1.5, 0.0, 1.0, 2.0, 3.0], &[-1, 3, 11, 2]).unwrap();
        assert_eq!(s, "0 116454.005 30.12345678901 -1.50\n0 1.000 2.00000000000 3.00\n");
        assert!(format_table(&[1.0, 2.0, 3.0], &[1, 1]).is_err());
        let s = format_table(&[-0.0004, -0.25, 1e20, f64::NAN, 0.05, 7.0], &[3, 1, 2, 2, 1, 0]).unwrap();
        assert_eq!(s, "0.000 -0.3 100000000000000000000.00 NaN 0.1 7\n");
    }
}
