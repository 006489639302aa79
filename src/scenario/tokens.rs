//! The lowest layer of the command-line grammar, shared by the axis types and the parsers: number,
//! time and angle tokens, evenly spaced values, the tolerance for equal values and the number
//! format of labels.

pub(super) use crate::format::fmt_num;

/// Parses a finite number; the error reason says what was wrong.
pub(super) fn number(tok: &str) -> Result<f64, String> {
    let t = tok.trim();
    if t.is_empty() {
        return Err("missing number".to_string());
    }
    let v: f64 = t.parse().map_err(|_| format!("'{t}' is not a number"))?;
    if !v.is_finite() {
        return Err(format!("'{t}' is not finite"));
    }
    Ok(v)
}

/// Evenly spaced values from `a` to `b` inclusive (`n >= 2`); the last value is exactly `b`.
pub(super) fn linspace(a: f64, b: f64, n: usize) -> Vec<f64> {
    (0..n)
        .map(|i| {
            if i + 1 == n {
                b
            } else {
                a + (b - a) * i as f64 / (n - 1) as f64
            }
        })
        .collect()
}

pub(super) fn close(a: f64, b: f64) -> bool {
    (a - b).abs() <= 1e-12 * a.abs().max(b.abs())
}

/// Parses a time with an optional `s` suffix [s].
pub(super) fn parse_seconds(tok: &str) -> Result<f64, String> {
    let t = tok.trim();
    number(t.strip_suffix('s').unwrap_or(t))
}

pub(super) fn parse_angle_value(tok: &str) -> Result<f64, String> {
    let t = tok.trim();
    if let Some(n) = t.strip_suffix("deg") {
        Ok(number(n)?.to_radians())
    } else if let Some(n) = t.strip_suffix("rad") {
        number(n)
    } else {
        Err(format!("angle '{t}' needs a unit: deg or rad"))
    }
}
