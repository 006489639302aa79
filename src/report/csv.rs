//! CSV text of the result rows and of the histories.

use super::{History, ReportError};
use serde::Serialize;
use std::fmt::Write as _;

pub(super) fn csv_bytes<T: Serialize>(
    items: &[T],
    header: &[&str],
    what: &str,
) -> Result<Vec<u8>, ReportError> {
    let invalid = |e: csv::Error| ReportError::Invalid {
        what: what.to_string(),
        reason: e.to_string(),
    };
    let mut w = csv::WriterBuilder::new()
        .has_headers(false)
        .from_writer(Vec::new());
    w.write_record(header).map_err(invalid)?;
    for it in items {
        w.serialize(it).map_err(invalid)?;
    }
    w.into_inner().map_err(|e| ReportError::Invalid {
        what: what.to_string(),
        reason: e.to_string(),
    })
}

pub(super) fn histories_csv(histories: &[History]) -> Result<Vec<u8>, ReportError> {
    let first = &histories[0];
    let names: Vec<&str> = first.columns.iter().map(|(n, _)| n.as_str()).collect();
    for h in histories {
        let what = format!("history of scenario {} ({})", h.scenario, h.controller);
        let these: Vec<&str> = h.columns.iter().map(|(n, _)| n.as_str()).collect();
        if these != names {
            return Err(ReportError::Invalid {
                what,
                reason: format!(
                    "columns [{}] differ from [{}] of the first history",
                    these.join(", "),
                    names.join(", ")
                ),
            });
        }
        for (n, c) in &h.columns {
            if c.len() != h.t_s.len() {
                return Err(ReportError::Invalid {
                    what,
                    reason: format!(
                        "column '{n}' has {} values but t_s has {}",
                        c.len(),
                        h.t_s.len()
                    ),
                });
            }
        }
    }
    let mut out = String::new();
    out.push_str("scenario,controller,t_s");
    for n in &names {
        out.push(',');
        out.push_str(&csv_field(n));
    }
    out.push('\n');
    for h in histories {
        let ctl = csv_field(&h.controller);
        for (k, t) in h.t_s.iter().enumerate() {
            let _ = write!(out, "{},{ctl},{t}", h.scenario);
            for (_, c) in &h.columns {
                let _ = write!(out, ",{}", c[k]);
            }
            out.push('\n');
        }
    }
    Ok(out.into_bytes())
}

pub(crate) fn csv_field(s: &str) -> String {
    if s.contains([',', '"', '\n', '\r']) {
        format!("\"{}\"", s.replace('"', "\"\""))
    } else {
        s.to_string()
    }
}
