//! The largest matrix entry the numerics accept. Norms, Gramians, Hamiltonians and decompositions
//! multiply and square entries; an entry near the top of the f64 range (1e300) overflows them to
//! infinity and NaN, so a model with one is refused where it is read, naming the matrix and entry.

use super::Mat;

/// Largest accepted entry magnitude: products of about ten such entries, summed over a thousand
/// states, stay finite in f64, and it lies far beyond any physical model in SI units (the
/// reference plant's largest entry is 3.3e6).
pub const MAX_ENTRY_MAGNITUDE: f64 = 1e30;

/// The first entry of `m` (row-major order) that is not finite or exceeds
/// [`MAX_ENTRY_MAGNITUDE`] in magnitude, as `entry (i, j) (0-based row, column) is x, ...`.
pub fn entry_problem(m: &Mat) -> Option<String> {
    for i in 0..m.nrows() {
        for j in 0..m.ncols() {
            let x = m[(i, j)];
            if !x.is_finite() {
                return Some(format!(
                    "entry ({i}, {j}) (0-based row, column) is {x}, expected a finite number"
                ));
            }
            if x.abs() > MAX_ENTRY_MAGNITUDE {
                return Some(format!(
                    "entry ({i}, {j}) (0-based row, column) is {x:e}, beyond the largest accepted magnitude {MAX_ENTRY_MAGNITUDE:e}"
                ));
            }
        }
    }
    None
}

/// Checks named matrices with [`entry_problem`]; the error is `matrix NAME entry (i, j) ...`.
pub fn check_entries(matrices: &[(&str, &Mat)]) -> Result<(), String> {
    for (name, m) in matrices {
        if let Some(p) = entry_problem(m) {
            return Err(format!("matrix {name} {p}"));
        }
    }
    Ok(())
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn entries_beyond_the_limit_or_not_finite_are_named() {
        let mut m = Mat::from_element(2, 3, 3.3e6);
        assert_eq!(entry_problem(&m), None);
        m[(1, 2)] = -MAX_ENTRY_MAGNITUDE;
        assert_eq!(entry_problem(&m), None);
        m[(1, 2)] = -1e308;
        let e = check_entries(&[("a", &Mat::zeros(1, 1)), ("c1", &m)]).unwrap_err();
        assert!(
            e.starts_with("matrix c1 entry (1, 2) (0-based row, column) is -1e308, beyond"),
            "{e}"
        );
        m[(0, 1)] = f64::NAN;
        assert!(entry_problem(&m).unwrap().starts_with("entry (0, 1)"));
    }
}
