//! `sweep import`: a user's model file (MAT v5, MAT v7.3, SHARPy .h5) through a mapping file into
//! a bundle (`--map FILE --out BUNDLE.json`), or a listing of what a file holds with a skeleton
//! mapping to edit (`--inspect FILE`).

use super::common::CliError;
use crate::import;
use clap::Args;
use std::path::PathBuf;

/// Arguments of `sweep import`.
#[derive(Args, Debug)]
pub struct ImportArgs {
    /// Mapping file (TOML; see README "Bringing your own model").
    #[arg(long, conflicts_with = "inspect", requires = "out")]
    map: Option<PathBuf>,
    /// Bundle JSON to write.
    #[arg(long)]
    out: Option<PathBuf>,
    /// List the variables of a .mat or .h5 file (paths, types, shapes) and print a skeleton
    /// mapping on stdout.
    #[arg(long)]
    inspect: Option<PathBuf>,
}

/// Runs `sweep import`.
pub fn run(a: &ImportArgs) -> Result<(), CliError> {
    if let Some(f) = &a.inspect {
        let src = import::open(f).map_err(CliError::bad)?;
        print!("{}", inspect_text(&src));
        return Ok(());
    }
    let (Some(map_file), Some(out)) = (&a.map, &a.out) else {
        return Err(CliError::bad(
            "sweep import needs --map FILE --out BUNDLE.json, or --inspect FILE",
        ));
    };
    super::common::check_file_writable(out)?;
    let bundle = import::build::import(map_file).map_err(CliError::bad)?;
    bundle.save(out).map_err(CliError::runtime)?;
    let p = &bundle.cases[0].plant;
    eprintln!(
        "wrote {}: {} case(s), {} states, outputs {}, {}, load '{}'",
        out.display(),
        bundle.cases.len(),
        p.n_states(),
        p.outputs().join(", "),
        p.dt().map_or("continuous".to_string(), |dt| format!(
            "discrete at dt = {dt} s"
        )),
        bundle.load_output
    );
    Ok(())
}

/// Shape of a matrix variable, if it is one.
fn shape(src: &import::Source, path: &str) -> Option<(usize, usize)> {
    match src.lookup(path) {
        Ok(import::Value::Matrix(m)) => Some((m.rows, m.cols)),
        _ => None,
    }
}

/// The listing and a skeleton mapping: A is the largest square matrix (one named `A`/`a` first),
/// B, C, D the matrices whose names start with b, c, d and whose shapes fit; the sample time a
/// scalar named dt or Ts.
fn inspect_text(src: &import::Source) -> String {
    use std::fmt::Write as _;
    let entries = src.entries();
    let mut out = format!(
        "# {} ({}): {} entries\n",
        src.file.display(),
        src.format,
        entries.len()
    );
    for e in &entries {
        let _ = writeln!(out, "#   {:<40} {}", e.path, e.kind);
    }
    let mats: Vec<(String, usize, usize)> = entries
        .iter()
        .filter_map(|e| shape(src, &e.path).map(|(r, c)| (e.path.clone(), r, c)))
        .collect();
    let last = |p: &str| {
        p.rsplit(['.', '/'])
            .next()
            .unwrap_or(p)
            .to_ascii_lowercase()
    };
    let a = mats
        .iter()
        .filter(|(p, r, c)| r == c && *r > 1 && last(p) == "a")
        .chain(mats.iter().filter(|(_, r, c)| r == c && *r > 1))
        .max_by_key(|(p, r, _)| (last(p) == "a", *r));
    let q = |s: &str| format!("\"{s}\"");
    let list = |v: &[&String]| match v {
        [] => "\"?\"".to_string(),
        [one] => q(one),
        many => format!(
            "[{}]",
            many.iter().map(|s| q(s)).collect::<Vec<_>>().join(", ")
        ),
    };
    let (n, a_path) = a.map_or((0, "?".to_string()), |(p, r, _)| (*r, p.clone()));
    let starts = |p: &str, ch: char| last(p).starts_with(ch);
    let b: Vec<&String> = mats
        .iter()
        .filter(|(p, r, _)| *r == n && starts(p, 'b') && *p != a_path)
        .map(|(p, _, _)| p)
        .collect();
    let c: Vec<&String> = mats
        .iter()
        .filter(|(p, _, cc)| *cc == n && starts(p, 'c') && *p != a_path)
        .map(|(p, _, _)| p)
        .collect();
    let m_cols: usize = b.iter().filter_map(|p| shape(src, p)).map(|s| s.1).sum();
    let p_rows: usize = c.iter().filter_map(|p| shape(src, p)).map(|s| s.0).sum();
    let d: Vec<&String> = mats
        .iter()
        .filter(|(p, r, _)| *r == p_rows && starts(p, 'd') && last(p) != "dt")
        .map(|(p, _, _)| p)
        .collect();
    let dt = entries
        .iter()
        .find(|e| ["dt", "ts"].contains(&last(&e.path).as_str()))
        .map(|e| e.path.clone());
    let _ = write!(
        out,
        "\n# Skeleton mapping (edit, then: sweep import --map THIS.toml --out bundle.json).\n\
         # Found: A {n}x{n}, B with {m_cols} columns, C with {p_rows} rows.\n\
         name = \"my-model\"\n\
         airspeed_mps = 0.0          # the true airspeed of the linearisation [m/s] (or airspeed_path)\n\
         index_base = 1              # indices below: 1-based (MATLAB) or 0 (Python)\n\
         file = {}\n\
         a = {}\n\
         b = {}\n\
         c = {}\n\
         d = {}\n\
         {}\n\
         load = \"wrbm\"              # the output whose envelope is reported\n\n\
         [inputs.w_gust]             # the gust column [m/s]\n\
         column = {m_cols}\n\
         reference = \"?\"\n\
         [inputs.u_ail]              # aileron command [rad]: one column, or columns with gains\n\
         columns = [1]\n\
         gains = [1.0]\n\
         # kind = \"rate\"             # if the columns are rates integrated into states:\n\
         # deflection_states = [?]\n\
         # actuator_time_constant_s = 0.02\n\n\
         [[outputs]]\n\
         name = \"wrbm\"               # wing-root bending moment [N m] (any name; see `load`)\n\
         row = 1\n\
         unit_factor = 1.0\n\n\
         [[case]]\n\
         label = \"case1\"\n\
         tip_mass_kg = 0.0\n\n\
         [provenance]\n\
         source = \"?\"\n\
         licence = \"?\"\n\
         commit = \"?\"\n",
        q(&src.file.file_name().map_or(String::new(), |f| f.to_string_lossy().into_owned())),
        q(&a_path),
        list(&b),
        list(&c),
        if d.is_empty() { "[]  # none found: D = 0".to_string() } else { list(&d) },
        dt.map_or("dt = \"continuous\"      # or seconds, or dt_path = \"...\"".to_string(), |p| format!("dt_path = {}", q(&p))),
    );
    out
}
