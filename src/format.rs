//! Number formats of labels and result cells, in one place: labels that parse back to the value
//! they name (`fmt_num`, `mass_label`), and shortest round-trip cells (`num`).

/// Formats a number for labels: rounded to 1e-9 and printed in Rust's shortest round-trip form,
/// so `0.05 * 100` prints `5` and labels parse back to the same value.
pub fn fmt_num(x: f64) -> String {
    let r = (x * 1e9).round() / 1e9;
    if r == 0.0 {
        "0".to_string()
    } else {
        format!("{r}")
    }
}

/// Formats a mass [kg] as grams for labels: `0.45` → `450g`, `0.4375` → `437.5g`.
pub fn mass_label(kg: f64) -> String {
    format!("{}g", fmt_num(kg * 1000.0))
}

/// Shortest round-trip decimal for a CSV cell: plain for 1e-4 <= |x| < 1e15 (and 0), exponent form
/// otherwise.
pub fn num(x: f64) -> String {
    if x == 0.0 || (x.abs() >= 1e-4 && x.abs() < 1e15) || !x.is_finite() {
        format!("{x}")
    } else {
        format!("{x:e}")
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn labels_and_cells() {
        assert_eq!(fmt_num(0.05 * 100.0), "5");
        assert_eq!(fmt_num(-1e-12), "0");
        assert_eq!(mass_label(0.4375), "437.5g");
        assert_eq!(mass_label(3.0 * 0.075), "225g");
        assert_eq!(num(0.0), "0");
        assert_eq!(num(2.5e-7), "2.5e-7");
        assert_eq!(num(123.25), "123.25");
    }
}
