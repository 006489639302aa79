//! The real `sweep` binary on hostile input: crafted files, absurd sizes and values, output paths
//! that are not regular files, a write that fails halfway. Each must give one line naming the
//! problem, exit code 2 (bad input) or 1 (a failed write), no panic, nothing written and nothing
//! that was there lost.

mod common;

use common::bin::{sweep, SHORT_RUN};

use std::path::{Path, PathBuf};
use std::process::{Command, Output};
use std::time::{Duration, Instant};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

/// Asserts exit code 2, one line of stderr containing every fragment, and no panic.
fn refused(o: &Output, what: &str, frags: &[&str]) {
    let e = stderr(o);
    assert_eq!(o.status.code(), Some(2), "{what}: stderr {e}");
    assert_eq!(e.trim().lines().count(), 1, "{what}: {e}");
    assert!(!e.contains("panicked"), "{what}: {e}");
    for f in frags {
        assert!(e.contains(f), "{what}: '{}' lacks '{f}'", e.trim());
    }
}

/// The names in `dir`, sorted.
fn names(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    v.sort();
    v
}

fn mkfifo(p: &Path) {
    let s = Command::new("mkfifo").arg(p).status().expect("mkfifo");
    assert!(s.success());
}

fn is_fifo(p: &Path) -> bool {
    use std::os::unix::fs::FileTypeExt;
    std::fs::symlink_metadata(p).is_ok_and(|m| m.file_type().is_fifo())
}

fn reference_json() -> serde_json::Value {
    serde_json::from_str(gustsweep::synth::REFERENCE_BUNDLE_JSON).unwrap()
}

fn write_json(p: &Path, v: &serde_json::Value) -> PathBuf {
    std::fs::write(p, v.to_string()).unwrap();
    p.to_path_buf()
}

/// `sweep` in `cwd` under a file-size limit of one 512-byte block, with SIGXFSZ ignored: a write
/// past it fails with EFBIG as on a full disk.
fn sweep_with_tiny_file_limit(args: &[&str], cwd: &Path) -> Output {
    let mut script = String::from("trap '' XFSZ; ulimit -f 1; exec \"$0\"");
    for i in 1..=args.len() {
        script.push_str(&format!(" \"${{{i}}}\""));
    }
    Command::new("sh")
        .arg("-c")
        .arg(script)
        .arg(env!("CARGO_BIN_EXE_sweep"))
        .args(args)
        .current_dir(cwd)
        .env("XDG_RUNTIME_DIR", "/tmp")
        .output()
        .expect("run sweep under sh")
}

#[test]
fn an_output_path_that_is_not_a_regular_file_is_refused_and_kept() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let fifo = dir.join("bode.csv");
    mkfifo(&fifo);
    let o = sweep(&["model", "--bode", fifo.to_str().unwrap()], dir);
    refused(
        &o,
        "model --bode FIFO",
        &["bode.csv", "is a FIFO, not a regular file"],
    );
    assert!(is_fifo(&fifo), "the FIFO was replaced");
    let o = sweep(
        &[
            "model",
            "--export",
            fifo.to_str().unwrap(),
            "--tip-mass",
            "0.3",
        ],
        dir,
    );
    refused(&o, "model --export FIFO", &["bode.csv", "FIFO"]);
    assert!(is_fifo(&fifo));
    // A link to a regular file is written through: the link stays, its target gets the table.
    let target = dir.join("target.csv");
    std::fs::write(&target, "old").unwrap();
    let link = dir.join("link.csv");
    std::os::unix::fs::symlink(&target, &link).unwrap();
    let o = sweep(&["model", "--bode", link.to_str().unwrap()], dir);
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(std::fs::symlink_metadata(&link)
        .unwrap()
        .file_type()
        .is_symlink());
    assert!(std::fs::read_to_string(&target).unwrap().len() > 1000);
    // A link to nothing is refused.
    let dangling = dir.join("dangling.csv");
    std::os::unix::fs::symlink(dir.join("nowhere"), &dangling).unwrap();
    let o = sweep(&["model", "--bode", dangling.to_str().unwrap()], dir);
    refused(&o, "dangling link", &["dangling.csv", "a link to nothing"]);
    assert_eq!(
        names(dir),
        ["bode.csv", "dangling.csv", "link.csv", "target.csv"]
    );
}

#[test]
fn a_result_file_name_taken_by_a_fifo_is_not_replaced() {
    let tmp = tempfile::tempdir().unwrap();
    let out = tmp.path().join("res");
    std::fs::create_dir(&out).unwrap();
    mkfifo(&out.join("envelope.csv"));
    let args = [
        &["--hgust", "8", "--cases", "450g", "--out", "res"],
        SHORT_RUN,
    ]
    .concat();
    let o = sweep(&args, tmp.path());
    // Refused before the sweep runs, as bad input.
    refused(&o, "sweep into a FIFO", &["envelope.csv", "is a FIFO"]);
    assert!(is_fifo(&out.join("envelope.csv")));
    assert_eq!(names(&out), ["envelope.csv"]);
    let o = sweep(&["merge", "--out", "res", "res"], tmp.path());
    refused(&o, "merge into a FIFO", &["envelope.csv", "is a FIFO"]);
    assert!(is_fifo(&out.join("envelope.csv")));
}

#[test]
fn a_single_file_write_that_fails_leaves_no_temporary_file() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let o = sweep_with_tiny_file_limit(&["model", "--bode", "bode.csv"], dir);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    let e = stderr(&o);
    assert_eq!(e.trim().lines().count(), 1, "{e}");
    assert!(e.contains("cannot write bode.csv"), "{e}");
    assert!(names(dir).is_empty(), "left {:?}", names(dir));
    // What was there stays.
    std::fs::write(dir.join("bode.csv"), "old").unwrap();
    let o = sweep_with_tiny_file_limit(&["model", "--bode", "bode.csv"], dir);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(names(dir), ["bode.csv"]);
    assert_eq!(
        std::fs::read_to_string(dir.join("bode.csv")).unwrap(),
        "old"
    );
}

#[test]
fn output_paths_are_checked_before_any_work() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    let fx = Path::new(env!("CARGO_MANIFEST_DIR")).join("tests/fixtures/import");
    let map = fx.join("export300_v5.toml");
    std::fs::create_dir(dir.join("adir")).unwrap();
    for (out, frag) in [("missing/b.json", "missing"), ("adir", "adir")] {
        let o = sweep(
            &["import", "--map", map.to_str().unwrap(), "--out", out],
            dir,
        );
        refused(&o, &format!("import --out {out}"), &[frag]);
        assert!(!stderr(&o).contains(".tmp-"), "{}", stderr(&o));
    }
    // tune: refused at once, before the tuning runs or writes tuning.csv.
    for (out, frag) in [("missing/b.json", "missing"), ("adir", "adir")] {
        let t0 = Instant::now();
        let o = sweep(
            &["tune", "--quick", "--out", "t", "--write-bundle", out],
            dir,
        );
        refused(&o, &format!("tune --write-bundle {out}"), &[frag]);
        assert!(t0.elapsed() < Duration::from_secs(30));
        assert!(!dir.join("t").exists());
    }
    assert_eq!(names(dir), ["adir"]);
    assert!(names(&dir.join("adir")).is_empty());
}

#[test]
fn tune_refuses_a_bundle_without_mdfs_before_printing_anything_else() {
    let tmp = tempfile::tempdir().unwrap();
    let mut v = reference_json();
    for c in v["cases"].as_array_mut().unwrap() {
        c.as_object_mut().unwrap().remove("mdf");
    }
    let b = write_json(&tmp.path().join("no_mdf.json"), &v);
    let o = sweep(
        &[
            "tune",
            "--quick",
            "--model",
            b.to_str().unwrap(),
            "--out",
            "t",
        ],
        tmp.path(),
    );
    refused(&o, "tune without MDFs", &["no model detection filters"]);
    assert!(!tmp.path().join("t").exists());
}

#[test]
fn absurd_grid_sizes_get_the_budget_message_at_once() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    std::fs::write(
        dir.join("seeds.toml"),
        "noise = \"typical\"\nseeds = 1000000000\n",
    )
    .unwrap();
    // 100,000 H x 10,000 amplitudes x 3 cases.
    std::fs::write(
        dir.join("big.toml"),
        "hgust_m = \"4..20:100000\"\namplitude = \"1..2:10000\"\ncases = \"all\"\n",
    )
    .unwrap();
    let cases: [&[&str]; 5] = [
        &["--noise", "typical", "--seeds", "4294967295"],
        &["--turbulence", "sigma=1", "--seeds", "100000000"],
        &["--scenario", "seeds.toml"],
        &["--scenario", "big.toml"],
        &["--scenario", "big.toml", "--shard", "1/1000"],
    ];
    for args in cases {
        let mut a = args.to_vec();
        a.extend(["--quiet", "--backend", "cpu", "--out", "res"]);
        let t0 = Instant::now();
        let o = sweep(&a, dir);
        refused(&o, &format!("{args:?}"), &["grid too large for memory"]);
        assert!(
            t0.elapsed() < Duration::from_secs(5),
            "{args:?} took {:?}",
            t0.elapsed()
        );
        assert!(!dir.join("res").exists());
    }
    // 100,000 distinct gust lengths are checked at once (no pairwise comparison of the axis).
    let t0 = Instant::now();
    let o = sweep(
        &[
            "--hgust",
            "4..20:100000",
            "--amplitude",
            "1..2:100",
            "--quiet",
            "--out",
            "res",
        ],
        dir,
    );
    refused(&o, "--hgust 4..20:100000", &["grid too large for memory"]);
    assert!(t0.elapsed() < Duration::from_secs(5), "{:?}", t0.elapsed());
    let o = sweep(&["model", "--flutter", "--v-steps", "1000000000"], dir);
    refused(&o, "--v-steps", &["--v-steps 1000000000", "10000"]);
}

#[test]
fn usage_errors_and_negative_values_are_one_line() {
    let tmp = tempfile::tempdir().unwrap();
    let cases: [(&[&str], &[&str]); 6] = [
        (&["--bogus"], &["unexpected argument '--bogus'"]),
        (&["--hgust"], &["a value is required for '--hgust"]),
        (
            &["hinf"],
            &["required arguments were not provided", "--plant"],
        ),
        (
            &["model", "--tip-mass", "-1"],
            &["--tip-mass must be >= 0, got -1"],
        ),
        (
            &["model", "--v-steps", "-5"],
            &["--v-steps must be >= 0, got -5"],
        ),
        (
            &["--threads", "-1e300"],
            &["--threads must be >= 0, got -1e300"],
        ),
    ];
    for (args, frags) in cases {
        let o = sweep(args, tmp.path());
        refused(&o, &format!("{args:?}"), frags);
        assert!(!stderr(&o).contains("Usage:"), "{}", stderr(&o));
    }
    // Help still prints in full, on stdout, with exit code 0.
    let o = sweep(&["model", "--help"], tmp.path());
    assert_eq!(o.status.code(), Some(0));
    assert!(String::from_utf8_lossy(&o.stdout).lines().count() > 5);
}

#[test]
fn long_echoes_are_cut() {
    let tmp = tempfile::tempdir().unwrap();
    // 60,000 values (an argument is at most 128 KiB).
    let short = vec!["4"; 60_000].join(",");
    let o = sweep(&["--hgust", &short, "--quiet"], tmp.path());
    refused(
        &o,
        "60,000 values",
        &["--hgust", "appears twice", "more characters"],
    );
    assert!(stderr(&o).len() < 400, "{} bytes", stderr(&o).len());
    let list = vec!["4"; 150_000].join(",");
    // A 150,000-value list in a scenario file: its value, and its line when the line is bad.
    for (text, frag) in [
        (format!("hgust_m = \"{list}\"\n"), "more than 100000 values"),
        (format!("hgust_m = {list}\n"), "line 1, column 12"),
    ] {
        std::fs::write(tmp.path().join("s.toml"), text).unwrap();
        let o = sweep(&["--scenario", "s.toml", "--quiet"], tmp.path());
        refused(&o, frag, &["s.toml", frag, "more characters"]);
        assert!(stderr(&o).len() < 400, "{} bytes", stderr(&o).len());
    }
}

#[test]
fn absurd_values_name_the_flag_and_the_limit() {
    let tmp = tempfile::tempdir().unwrap();
    let dir = tmp.path();
    std::fs::write(dir.join("nz.toml"), "std = 3\n").unwrap();
    let cases: [(&[&str], &[&str]); 9] = [
        (
            &["--t-gust", "1e308"],
            &["--duration / duration_s = 1e308 s", "at most 4294967293"],
        ),
        (
            &["--dt", "1e-12"],
            &["--dt / dt_s = 1e-12 s needs 18800000000000 steps"],
        ),
        (
            &["--duration", "1e12"],
            &["5" /* 5e14 steps */, "a run takes at most 4294967293"],
        ),
        (
            &["--turbulence", "sigma=1,L=1e-300"],
            &["--turbulence", "L must lie in 1..=100000 m, got 1e-300"],
        ),
        (
            &["--turbulence", "sigma=1,L=1e300"],
            &["L must lie in 1..=100000 m, got 1e300"],
        ),
        (
            &["--turbulence", "sigma=1e300"],
            &["sigma must be at most 1000 m/s, got 1e300"],
        ),
        (
            &["--amplitude", "1e300"],
            &["--amplitude", "at most 1000 m/s, got 1e300 m/s"],
        ),
        (
            &["--amplitude", "cs25:1e300"],
            &["U_ref must be at most 1000 m/s"],
        ),
        (&["--noise", "nz.toml"], &["noise-level file nz.toml"]),
    ];
    for (args, frags) in cases {
        let mut a = args.to_vec();
        a.extend(["--quiet", "--backend", "cpu", "--out", "res"]);
        let o = sweep(&a, dir);
        refused(&o, &format!("{args:?}"), frags);
        assert!(stderr(&o).len() < 300, "{args:?}: {}", stderr(&o));
        assert!(!dir.join("res").exists());
    }
}

/// One plant B entry of 1e300, in the case and its mass-grid twin (so the family check passes):
/// every command that reads the bundle refuses it, naming the system, matrix and entry, instead
/// of panicking in an SVD.
#[test]
fn a_bundle_with_a_huge_entry_is_refused_by_every_command() {
    let tmp = tempfile::tempdir().unwrap();
    let mut v = reference_json();
    let m = v["cases"][0]["tip_mass_kg"].as_f64().unwrap();
    v["cases"][0]["plant"]["b"][5][0] = serde_json::json!(1e300);
    for g in v["mass_grid"].as_array_mut().unwrap() {
        if (g["tip_mass_kg"].as_f64().unwrap() - m).abs() < 1e-9 {
            g["plant"]["b"][5][0] = serde_json::json!(1e300);
        }
    }
    let b = write_json(&tmp.path().join("huge.json"), &v);
    let b = b.to_str().unwrap();
    let frags = [
        "huge.json",
        "cases[0].plant: matrix b entry (5, 0)",
        "is 1e300, beyond the largest accepted magnitude 1e30",
    ];
    let commands: [&[&str]; 4] = [
        &["--model", b, "--quiet", "--out", "res"],
        &["gla", "--model", b, "--out", "res", "--quiet"],
        &["detect", "--gap", "--model", b, "--out", "res", "--quiet"],
        &["synth", "--mdfs-for", b, "--out", "b.json", "--quiet"],
    ];
    for args in commands {
        let o = sweep(args, tmp.path());
        refused(&o, &format!("{args:?}"), &frags);
        assert_eq!(names(tmp.path()), ["huge.json"], "{args:?}");
    }
}
