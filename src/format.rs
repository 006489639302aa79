//! Number formats of labels and result cells, in one place: labels that parse back to the value
//! they name (`fmt_num`, `mass_label`), and shortest round-trip cells (`num`); and the echo of a
//! user's text in a message, cut when long (`clip`), and a TOML parse error on one line
//! (`toml_error`).

/// Formats a number for labels: rounded to 1e-9 and printed in Rust's shortest round-trip form,
/// so `0.05 * 100` prints `5` and labels parse back to the same value. From 1e15 on (where the
/// rounding has nothing left to round, and `x * 1e9` overflows for the largest values) the
/// exponent form is printed (`1e300`, not 301 digits or `inf`).
pub fn fmt_num(x: f64) -> String {
    if x.abs() >= 1e15 {
        return format!("{x:e}");
    }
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

/// A TOML parse error of `text` on one line: `line L, column C (`source line`): message`, or the
/// message alone when the parser gives no position (toml's own rendering is a multi-line snippet).
pub fn toml_error(text: &str, e: &toml::de::Error) -> String {
    let msg = e.message().trim().replace('\n', " ");
    match e.span() {
        Some(sp) => {
            let before = text.get(..sp.start.min(text.len())).unwrap_or(text);
            let line = before.matches('\n').count() + 1;
            let col = before.len() - before.rfind('\n').map_or(0, |i| i + 1) + 1;
            let src = clip(text.lines().nth(line - 1).unwrap_or("").trim());
            format!("line {line}, column {col} (`{src}`): {msg}")
        }
        None => msg,
    }
}

/// Longest echo of a user's text in a message [characters]; see [`clip`].
pub const MAX_ECHO_CHARS: usize = 80;

/// A user's text as echoed in a one-line message: whole up to [`MAX_ECHO_CHARS`] characters,
/// else its start, `...` and the count of characters left out (a 150,000-value list stays short).
pub fn clip(s: &str) -> String {
    let n = s.chars().count();
    if n <= MAX_ECHO_CHARS {
        return s.to_string();
    }
    let head: String = s.chars().take(MAX_ECHO_CHARS - 20).collect();
    format!("{head}... ({} more characters)", n - (MAX_ECHO_CHARS - 20))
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
        assert_eq!(fmt_num(1e300), "1e300");
        assert_eq!(fmt_num(-2.5e15), "-2.5e15");
        assert_eq!(fmt_num(f64::INFINITY), "inf");
        assert_eq!(fmt_num(123456789.5), "123456789.5");
        assert_eq!(clip("4,8"), "4,8");
        let long = "1,".repeat(75_000);
        let c = clip(&long);
        assert!(
            c.len() < 100 && c.ends_with("... (149940 more characters)"),
            "{c}"
        );
    }
}
