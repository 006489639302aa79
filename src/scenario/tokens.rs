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

/// Whether some two values are [`close`], and if so the later (in the order given) of such a
/// pair, found in O(n log n) so that a 100,000-value axis is checked at once: sorted, a value
/// close to another is close to its sorted neighbour on the side of the other (for values of one
/// sign, `close` is a band relative to the larger magnitude; values of opposite signs are never
/// close, except zeros), so only neighbours are compared; of the close neighbour pairs the one
/// whose later member comes first is named (for exact repeats, the first repeat).
pub(super) fn first_close_pair(v: &[f64]) -> Option<usize> {
    let mut order: Vec<usize> = (0..v.len()).collect();
    order.sort_by(|&i, &j| v[i].total_cmp(&v[j]).then(i.cmp(&j)));
    order
        .windows(2)
        .filter(|w| close(v[w[0]], v[w[1]]))
        .map(|w| w[0].max(w[1]))
        .min()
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

#[cfg(test)]
mod tests {
    use super::*;

    /// Whether `v` has a close pair, by comparing all pairs.
    fn brute_force(v: &[f64]) -> bool {
        (0..v.len()).any(|i| v[..i].iter().any(|&u| close(u, v[i])))
    }

    #[test]
    fn close_pairs_are_found_as_by_comparing_all_pairs() {
        assert_eq!(first_close_pair(&[4.0, 8.0, 12.0]), None);
        assert_eq!(first_close_pair(&[4.0, 8.0, 4.0, 8.0]), Some(2));
        assert_eq!(first_close_pair(&[8.0, 4.0, 4.0 * (1.0 + 1e-13)]), Some(2));
        assert_eq!(first_close_pair(&[0.0, -0.0]), Some(1));
        let mut x = 0x2545_f491_4f6c_dd1d_u64;
        let mut next = || {
            x ^= x << 13;
            x ^= x >> 7;
            x ^= x << 17;
            x
        };
        for _ in 0..200 {
            let v: Vec<f64> = (0..12)
                .map(|_| {
                    let base = [1.0, 2.0, -3.0, 1e6, 5.5][(next() % 5) as usize];
                    base * (1.0 + [0.0, 1e-13, 5e-13, 2e-12, 1e-3][(next() % 5) as usize])
                })
                .collect();
            let found = first_close_pair(&v);
            assert_eq!(found.is_some(), brute_force(&v), "{v:?}");
            if let Some(i) = found {
                // It is the later member of a close pair.
                assert!(v[..i].iter().any(|&u| close(u, v[i])), "{v:?}: {i}");
            }
        }
        let many: Vec<f64> = (1..=100_000).map(f64::from).collect();
        assert_eq!(first_close_pair(&many), None);
    }
}
