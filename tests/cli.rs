//! The real `sweep` binary run in temporary directories: the main job, sharding and merging, and a
//! corpus of bad inputs that must each give one clear line, exit code 2, and no result files.

mod common;

use common::bin::sweep;

use std::path::{Path, PathBuf};
use std::process::{Command, Output};

fn stderr(o: &Output) -> String {
    String::from_utf8_lossy(&o.stderr).into_owned()
}

fn read_csv(path: &Path) -> (Vec<String>, Vec<Vec<String>>) {
    let mut r = csv::Reader::from_path(path).unwrap_or_else(|e| panic!("{}: {e}", path.display()));
    let head = r.headers().unwrap().iter().map(String::from).collect();
    let rows = r
        .records()
        .map(|x| x.unwrap().iter().map(String::from).collect())
        .collect();
    (head, rows)
}

fn col(head: &[String], name: &str) -> usize {
    head.iter()
        .position(|h| h == name)
        .unwrap_or_else(|| panic!("no column {name} in {head:?}"))
}

/// One gust on the 450 g case, results in `r` (backend left to `auto`).
const ONE_GUST: &[&str] = &[
    "--hgust",
    "8",
    "--cases",
    "450g",
    "--t-gust",
    "3",
    "--duration",
    "4.5",
    "--quiet",
    "--out",
    "r",
];

/// A short, cheap sweep used by several tests (2 gusts, 3 cases, short window).
const SMALL: &[&str] = &[
    "--hgust",
    "4,12",
    "--cases",
    "all",
    "--t-gust",
    "3",
    "--duration",
    "4.5",
    "--backend",
    "cpu",
    "--quiet",
];

#[test]
fn main_job_writes_the_four_result_files_with_the_documented_columns() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let mut args = SMALL.to_vec();
    args.extend(["--out", out.to_str().unwrap()]);
    let o = sweep(&args, dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    for f in ["scenarios.csv", "envelope.csv", "run.json", "envelope.svg"] {
        assert!(out.join(f).is_file(), "{f} missing");
    }
    let (head, rows) = read_csv(&out.join("scenarios.csv"));
    for c in [
        "scenario",
        "hgust_m",
        "amplitude_mps",
        "mass_trajectory",
        "tip_mass_at_gust_kg",
        "controller",
        "wrbm_peak_nm",
        "wrbm_peak_ol_nm",
        "reduction_pct",
        "case_selected_at_gust",
        "status",
    ] {
        col(&head, c);
    }
    // 2 gusts x 3 cases, each under open loop and at least one controller mode.
    let ctrl = col(&head, "controller");
    let ol: Vec<_> = rows.iter().filter(|r| r[ctrl] == "open-loop").collect();
    assert_eq!(ol.len(), 6);
    let peak = col(&head, "wrbm_peak_nm");
    let st = col(&head, "status");
    for r in &ol {
        let p: f64 = r[peak].parse().unwrap();
        // Open-loop 1 m/s gust peaks of the reference aircraft are of order 200 N m (NOTE.md §1.10).
        assert!(p > 50.0 && p < 1000.0, "open-loop peak {p}");
        assert_eq!(r[st], "ok");
    }
    let (eh, er) = read_csv(&out.join("envelope.csv"));
    for c in [
        "mass_trajectory",
        "amplitude_mps",
        "controller",
        "wrbm_env_ol_nm",
        "wrbm_env_cl_nm",
        "reduction_pct",
        "hgust_crit_ol_m",
        "hgust_crit_cl_m",
    ] {
        col(&eh, c);
    }
    assert!(er.len() >= 3);
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("run.json")).unwrap()).unwrap();
    assert_eq!(info["backend"], "cpu");
    assert_eq!(info["bundle_sha256"].as_str().unwrap().len(), 64);
    // The hash names the embedded file's bytes (issue 12: it was taken of a re-serialisation).
    assert_eq!(
        info["bundle_sha256"].as_str().unwrap(),
        gustsweep::bundle::Bundle::sha256_hex(gustsweep::synth::REFERENCE_BUNDLE_JSON)
    );
    assert!(info["scenario_steps_per_s"].as_f64().unwrap() > 0.0);
    // The detection excitation that ran: the paper's 1 deg step at 1 s for the reference bundle.
    assert_eq!(info["excitation_u_ail_deg"], 1.0);
    assert_eq!(info["excitation_t_s"], 1.0);
    let svg = std::fs::read_to_string(out.join("envelope.svg")).unwrap();
    assert!(svg.starts_with("<svg") || svg.starts_with("<?xml"));
    // No temporary files left behind.
    for e in std::fs::read_dir(&out).unwrap() {
        let n = e.unwrap().file_name().into_string().unwrap();
        assert!(!n.contains(".tmp"), "left {n}");
    }
}

/// `--backend gpu` writes the same result files as `--backend cpu` within the GPU's stated tolerances
/// (DESIGN.md §5: peaks within 1e-3 relative of CPU f64; here also selected cases and statuses equal).
/// Without an adapter the test prints why and passes, unless `GUSTSWEEP_REQUIRE_GPU` is set (CI sets it
/// and installs the software Vulkan driver).
/// A tuned bundle's recorded detection step (`bundles/noise-aware.json`: 3 deg at 1 s) is the
/// excitation that runs, and run.json says so.
#[test]
fn run_json_records_the_excitation_of_a_tuned_bundle() {
    let dir = tempfile::tempdir().unwrap();
    let bundle = Path::new(env!("CARGO_MANIFEST_DIR")).join("bundles/noise-aware.json");
    let o = sweep(
        &[
            "--model",
            bundle.to_str().unwrap(),
            "--hgust",
            "8",
            "--cases",
            "300g",
            "--quiet",
            "--backend",
            "cpu",
            "--out",
            "out",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir.path().join("out/run.json")).unwrap())
            .unwrap();
    assert_eq!(info["excitation_u_ail_deg"], 3.0);
    assert_eq!(info["excitation_t_s"], 1.0);
}

#[test]
fn gpu_backend_writes_the_cpu_results_within_tolerance() {
    let dir = tempfile::tempdir().unwrap();
    let run = |backend: &str| {
        let out = dir.path().join(backend);
        let mut args: Vec<&str> = SMALL.iter().copied().filter(|a| *a != "cpu").collect();
        let i = args.iter().position(|a| *a == "--backend").unwrap();
        args.insert(i + 1, backend);
        args.extend(["--out", out.to_str().unwrap()]);
        (sweep(&args, dir.path()), out)
    };
    let (g, gout) = run("gpu");
    if !g.status.success() {
        let why = stderr(&g);
        assert_eq!(g.status.code(), Some(2), "{why}");
        assert!(
            common::backends::gpu_required().is_none(),
            "{} but the GPU backend did not run: {why}",
            common::backends::gpu_required().unwrap_or_default()
        );
        eprintln!("skipped: no GPU backend here ({})", why.trim());
        return;
    }
    let (c, cout) = run("cpu");
    assert!(c.status.success(), "{}", stderr(&c));
    let info: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(gout.join("run.json")).unwrap()).unwrap();
    assert_eq!(info["backend"], "gpu");
    assert_eq!(info["precision"], "f32");
    assert!(!info["adapter"].as_str().unwrap_or_default().is_empty());
    for file in ["scenarios.csv", "envelope.csv"] {
        let (gh, gr) = read_csv(&gout.join(file));
        let (ch, cr) = read_csv(&cout.join(file));
        assert_eq!(gh, ch, "{file}: columns");
        assert_eq!(gr.len(), cr.len(), "{file}: rows");
        let mut worst = 0.0f64;
        for (grow, crow) in gr.iter().zip(&cr) {
            for ((name, gv), cv) in gh.iter().zip(grow).zip(crow) {
                match (gv.parse::<f64>(), cv.parse::<f64>()) {
                    // Flagged rows carry NaN reductions on both backends.
                    (Ok(a), Ok(b)) if a.is_nan() || b.is_nan() => {
                        assert!(
                            a.is_nan() && b.is_nan(),
                            "{file} {name}: gpu {a} vs cpu {b}"
                        );
                    }
                    // A reduction is 100 (1 - cl / ol): two peaks each within 1e-3 move it by at most
                    // 0.2 percentage points.
                    (Ok(a), Ok(b)) if name == "reduction_pct" => {
                        assert!((a - b).abs() <= 0.2, "{file} {name}: gpu {a} vs cpu {b}");
                    }
                    // Critical gust lengths are grid values: the same one must win.
                    (Ok(a), Ok(b)) if name.starts_with("hgust") => {
                        assert!((a - b).abs() <= 1e-9, "{file} {name}: gpu {a} vs cpu {b}");
                    }
                    (Ok(a), Ok(b)) => {
                        let rel = (a - b).abs() / a.abs().max(b.abs()).max(1.0);
                        worst = worst.max(rel);
                        assert!(rel <= 1e-3, "{file} {name}: gpu {a} vs cpu {b} ({rel:.2e})");
                    }
                    _ => assert_eq!(gv, cv, "{file} {name}"),
                }
            }
        }
        eprintln!(
            "{file}: {} rows, worst relative difference gpu vs cpu f64 {worst:.2e}",
            gr.len()
        );
    }
}

#[test]
fn shards_merge_to_the_unsharded_envelope() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    let mut a = SMALL.to_vec();
    a.extend(["--out", whole.to_str().unwrap()]);
    assert!(sweep(&a, dir.path()).status.success());
    let mut shard_dirs: Vec<PathBuf> = Vec::new();
    for k in 1..=2 {
        let d = dir.path().join(format!("s{k}"));
        let shard = format!("{k}/2");
        let mut a = SMALL.to_vec();
        a.extend(["--shard", &shard, "--out", d.to_str().unwrap()]);
        let o = sweep(&a, dir.path());
        assert!(o.status.success(), "{}", stderr(&o));
        shard_dirs.push(d);
    }
    let merged = dir.path().join("merged");
    let mut m = vec!["merge", "--quiet", "--out", merged.to_str().unwrap()];
    for d in &shard_dirs {
        m.push(d.to_str().unwrap());
    }
    let o = sweep(&m, dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    // Each run's arithmetic does not depend on the runs that share its block (engine::dense), so the
    // shards' rows, and the envelope merged from them, equal the whole run's to the last digit.
    for file in ["scenarios.csv", "envelope.csv"] {
        let (h1, mut r1) = read_csv(&whole.join(file));
        let (h2, mut r2) = read_csv(&merged.join(file));
        assert_eq!(h1, h2, "{file}");
        r1.sort();
        r2.sort();
        assert_eq!(r1, r2, "{file}");
    }
}

/// `sweep merge --check` (issue 15): the missing shard numbers on stdout and exit 1, a crashed
/// task's directory (no run.json) counted as missing, exit 0 once complete, and a shard of a
/// different run (f32 beside f64) refused with exit 2 naming the field; nothing is written.
#[test]
fn merge_check_lists_missing_shards_for_resubmission() {
    let dir = tempfile::tempdir().unwrap();
    let shard = |k: usize, extra: &[&str]| -> PathBuf {
        let d = dir.path().join(format!("shard-{k}"));
        let s = format!("{k}/3");
        let mut a = SMALL.to_vec();
        a.extend(["--shard", &s, "--out", d.to_str().unwrap()]);
        a.extend(extra);
        let o = sweep(&a, dir.path());
        assert!(o.status.success(), "{}", stderr(&o));
        d
    };
    let (d1, d3) = (shard(1, &[]), shard(3, &[]));
    let crashed = dir.path().join("shard-2");
    std::fs::create_dir_all(&crashed).unwrap();
    let check = |dirs: &[&PathBuf]| {
        let mut a = vec!["merge", "--check", "--out", "never"];
        a.extend(dirs.iter().map(|d| d.to_str().unwrap()));
        sweep(&a, dir.path())
    };
    let o = check(&[&d1, &crashed, &d3]);
    assert_eq!(o.status.code(), Some(1), "{}", stderr(&o));
    assert_eq!(String::from_utf8_lossy(&o.stdout), "2\n");
    assert!(stderr(&o).contains("2/3"), "{}", stderr(&o));
    let d2 = shard(2, &[]);
    let o = check(&[&d1, &d2, &d3]);
    assert_eq!(o.status.code(), Some(0), "{}", stderr(&o));
    assert!(o.stdout.is_empty());
    std::fs::remove_dir_all(&d2).unwrap();
    let d2 = shard(2, &["--precision", "f32"]);
    let o = check(&[&d1, &d2, &d3]);
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("precision"), "{}", stderr(&o));
    assert!(!dir.path().join("never").exists());
}

/// Merged = unsharded to the last digit for N = 1, 3 and 7 (N = 2 above, 4 in .ci/slurm-test.sh),
/// with the shard directories given in reverse order (shards complete in any order on a cluster).
#[test]
fn merges_of_any_shard_count_and_order_equal_the_whole_run() {
    let dir = tempfile::tempdir().unwrap();
    let whole = dir.path().join("whole");
    // SMALL with seven gusts, so that every one of seven shards has a scenario.
    let grid: Vec<&str> = SMALL
        .iter()
        .map(|&x| if x == "4,12" { "4..12:7" } else { x })
        .collect();
    let mut a = grid.clone();
    a.extend(["--out", whole.to_str().unwrap()]);
    assert!(sweep(&a, dir.path()).status.success());
    for n in [1usize, 3, 7] {
        let mut dirs: Vec<PathBuf> = Vec::new();
        for k in 1..=n {
            let d = dir.path().join(format!("n{n}-s{k}"));
            let shard = format!("{k}/{n}");
            let mut a = grid.clone();
            a.extend(["--shard", &shard, "--out", d.to_str().unwrap()]);
            let o = sweep(&a, dir.path());
            assert!(o.status.success(), "{}", stderr(&o));
            dirs.push(d);
        }
        dirs.reverse();
        let merged = dir.path().join(format!("merged-{n}"));
        let mut m = vec!["merge", "--quiet", "--out", merged.to_str().unwrap()];
        m.extend(dirs.iter().map(|d| d.to_str().unwrap()));
        let o = sweep(&m, dir.path());
        assert!(o.status.success(), "N = {n}: {}", stderr(&o));
        for file in ["scenarios.csv", "envelope.csv"] {
            assert_eq!(
                std::fs::read(whole.join(file)).unwrap(),
                std::fs::read(merged.join(file)).unwrap(),
                "N = {n}: {file}"
            );
        }
    }
}

/// Shards of two different grids (same bundle, timing and N, other gust half-lengths) are refused
/// by `sweep merge`, naming the scenario grid (run.json's `grid_sha256`), and nothing is written.
#[test]
fn shards_of_different_grids_do_not_merge() {
    let dir = tempfile::tempdir().unwrap();
    let mut dirs = Vec::new();
    for (k, hgust) in [(1, "4,12"), (2, "4,16")] {
        let d = dir.path().join(format!("s{k}"));
        let shard = format!("{k}/2");
        let grid: Vec<&str> = SMALL
            .iter()
            .map(|&x| if x == "4,12" { hgust } else { x })
            .collect();
        let mut a = grid;
        a.extend(["--shard", &shard, "--out", d.to_str().unwrap()]);
        let o = sweep(&a, dir.path());
        assert!(o.status.success(), "{}", stderr(&o));
        dirs.push(d);
    }
    let merged = dir.path().join("merged");
    let o = sweep(
        &[
            "merge",
            "--out",
            merged.to_str().unwrap(),
            dirs[0].to_str().unwrap(),
            dirs[1].to_str().unwrap(),
        ],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2), "{}", stderr(&o));
    assert!(stderr(&o).contains("scenario grid"), "{}", stderr(&o));
    assert!(!merged.exists());
}

#[test]
fn bad_inputs_give_one_line_exit_2_and_no_files() {
    let dir = tempfile::tempdir().unwrap();
    let bad_toml = dir.path().join("bad.toml");
    std::fs::write(&bad_toml, "hgust_m = [4.0, 8.0]\nno_such_field = 3\n").unwrap();
    let bad_json = dir.path().join("bad.json");
    std::fs::write(&bad_json, "{\"name\": \"x\", ").unwrap();
    let file = dir.path().join("a_file");
    std::fs::write(&file, "x").unwrap();
    let unwritable = file.join("sub");
    let cases: Vec<(Vec<&str>, &str)> = vec![
        (vec!["--hgust", "20..4"], "hgust"),
        (vec!["--hgust", "4..20:0"], "hgust"),
        (vec!["--hgust", "-3"], "hgust"),
        (vec!["--hgust", "abc"], "hgust"),
        (vec!["--cases", "999g"], "999g"),
        (vec!["--cases", "7"], "7"),
        (vec!["--controller", "banana"], "banana"),
        (vec!["--mass", "2kg"], "mass"),
        (vec!["--shard", "3/2"], "shard"),
        (vec!["--shard", "0/2"], "shard"),
        (vec!["--dt", "-0.1"], "dt"),
        (
            vec!["--scenario", bad_toml.to_str().unwrap()],
            "no_such_field",
        ),
        (vec!["--scenario", "/nonexistent/file.toml"], "nonexistent"),
        (vec!["--model", bad_json.to_str().unwrap()], "bad.json"),
        (vec!["--out", unwritable.to_str().unwrap()], "sub"),
        (vec!["--threads", "0"], "threads"),
    ];
    for (args, needle) in cases {
        let out = dir.path().join("out_should_not_exist");
        let mut a = args.clone();
        a.extend(["--quiet", "--backend", "cpu"]);
        if !args.contains(&"--out") {
            a.extend(["--out", out.to_str().unwrap()]);
        }
        let o = sweep(&a, dir.path());
        let err = stderr(&o);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{args:?}: exit {:?}, stderr {err}",
            o.status.code()
        );
        assert!(
            err.to_lowercase().contains(&needle.to_lowercase()),
            "{args:?}: '{err}' does not name '{needle}'"
        );
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
        assert!(!out.exists(), "{args:?} created {}", out.display());
    }
}

#[test]
fn an_existing_result_directory_is_not_damaged_by_a_bad_run() {
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("res");
    let mut a = SMALL.to_vec();
    a.extend(["--out", out.to_str().unwrap()]);
    assert!(sweep(&a, dir.path()).status.success());
    let before = std::fs::read(out.join("scenarios.csv")).unwrap();
    let o = sweep(
        &[
            "--hgust",
            "20..4",
            "--quiet",
            "--out",
            out.to_str().unwrap(),
        ],
        dir.path(),
    );
    assert_eq!(o.status.code(), Some(2));
    assert_eq!(std::fs::read(out.join("scenarios.csv")).unwrap(), before);
}

#[test]
fn model_subcommand_prints_the_documented_json_and_refuses_bad_masses() {
    let dir = tempfile::tempdir().unwrap();
    let o = sweep(&["model", "--tip-mass", "0.3", "--json"], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert_eq!(v["n_states"], 76);
    assert_eq!(v["inputs"], serde_json::json!(["u_ail", "u_rud", "w_gust"]));
    assert_eq!(v["outputs"].as_array().unwrap().len(), 8);
    let p = &v["poles"][0];
    for k in ["re", "im", "wn_rad_s", "zeta"] {
        assert!(p[k].is_number(), "pole field {k}");
    }
    // NOTE.md §1.10 / the model issue: the gust -> WRBM peak near 16 rad/s (paper ≈ 16).
    let w = v["wrbm_gust_frf_peak"]["omega_rad_s"].as_f64().unwrap();
    assert!((14.0..18.0).contains(&w), "FRF peak at {w} rad/s");
    assert!(v["wrbm_gust_frf_peak"]["nm_per_mps"].as_f64().unwrap() > 100.0);
    let peaks = v["wrbm_1cos_peaks"].as_array().unwrap();
    assert_eq!(peaks.len(), 5);
    assert_eq!(peaks[0]["hgust_m"], 4.0);
    let o = sweep(&["model", "--tip-mass", "2"], dir.path());
    assert_eq!(o.status.code(), Some(2));
    assert!(stderr(&o).contains("tip mass"), "{}", stderr(&o));
}

/// Issue 12 papercut: the README's `sweep model --aircraft models/goland.toml --flutter` failed with
/// "tip mass 0.3 kg is outside 0..=0 kg"; the default tip mass is now the description's basis mass.
#[test]
fn model_default_tip_mass_fits_the_description() {
    let dir = tempfile::tempdir().unwrap();
    let goland = concat!(env!("CARGO_MANIFEST_DIR"), "/models/goland.toml");
    let o = sweep(
        &[
            "model",
            "--aircraft",
            goland,
            "--json",
            "--flutter",
            "--v-min",
            "120",
            "--v-max",
            "160",
            "--v-steps",
            "5",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert_eq!(v["tip_mass_kg"], 0.0);
    let o = sweep(&["model", "--json"], dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).expect("one JSON object");
    assert_eq!(v["tip_mass_kg"], 0.3);
}

/// Issue 12 papercut: with a Vulkan driver installed (CI installs Mesa's) and `XDG_RUNTIME_DIR`
/// unset, every run printed libwayland's "XDG_RUNTIME_DIR is invalid or not set" twice. A run on
/// `--backend auto` (which probes the adapters) now prints nothing but its result.
#[test]
fn no_wayland_noise_without_xdg_runtime_dir() {
    let dir = tempfile::tempdir().unwrap();
    let o = Command::new(env!("CARGO_BIN_EXE_sweep"))
        .args(ONE_GUST)
        .args(["--controller", "open-loop"])
        .current_dir(dir.path())
        .env_remove("XDG_RUNTIME_DIR")
        .env_remove("NODEVICE_SELECT")
        .output()
        .expect("run sweep");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(!stderr(&o).contains("XDG_RUNTIME_DIR"), "{}", stderr(&o));
}

/// Histories of a scenario run under the robust controller (whose batch has no MDFs) sit beside
/// the others with NaN residual columns; this failed with "column 'r_1' has 0 values" (issue 12).
#[test]
fn robust_runs_have_histories_too() {
    let dir = tempfile::tempdir().unwrap();
    let args = [
        ONE_GUST,
        &["--controller", "matched,robust", "--histories", "0"],
    ]
    .concat();
    let o = sweep(&args, dir.path());
    assert!(o.status.success(), "{}", stderr(&o));
    let (head, rows) = read_csv(&dir.path().join("r/histories.csv"));
    let (ctl, r1) = (col(&head, "controller"), col(&head, "r_1"));
    let robust: Vec<&Vec<String>> = rows.iter().filter(|r| r[ctl] == "robust").collect();
    assert!(!robust.is_empty());
    assert!(robust.iter().all(|r| r[r1] == "NaN"), "{:?}", robust[0]);
    assert!(rows.iter().any(|r| r[ctl] == "matched" && r[r1] != "NaN"));
}

/// `--threads` far above the cores (issue 11: 100000 appeared to hang) is capped with one note and
/// the results equal those of a normal thread count.
#[test]
fn absurd_thread_counts_are_capped_not_hung() {
    let dir = tempfile::tempdir().unwrap();
    let run = |threads: &str, out: &str| {
        let args = [
            "--hgust",
            "8",
            "--cases",
            "all",
            "--t-gust",
            "3",
            "--duration",
            "4.5",
            "--backend",
            "cpu",
            "--controller",
            "open-loop",
            "--threads",
            threads,
            "--out",
            out,
        ];
        sweep(&args, dir.path())
    };
    let t0 = std::time::Instant::now();
    let o = run("100000", "many");
    assert!(o.status.success(), "{}", stderr(&o));
    assert!(t0.elapsed().as_secs() < 60, "took {:?}", t0.elapsed());
    assert!(
        stderr(&o).contains("--threads 100000 capped to"),
        "{}",
        stderr(&o)
    );
    let o1 = run("1", "one");
    assert!(o1.status.success(), "{}", stderr(&o1));
    let read = |d: &str| std::fs::read_to_string(dir.path().join(d).join("scenarios.csv")).unwrap();
    assert_eq!(read("many"), read("one"));
}

/// `sweep synth`'s MDF options (issue 14): a missing, malformed or directory `--mdfs-for` bundle,
/// an unknown `--mdf-design`, an `--mdf-table` or `--out` that cannot be written, a `--gla`
/// specification that is missing, has an unknown key or a bad value. Each is refused
/// before any synthesis: one line naming what is wrong, exit code 2, neither the bundle nor the
/// table written.
#[test]
fn synth_mdf_option_bad_inputs_give_one_line_exit_2_and_no_files() {
    let dir = tempfile::tempdir().unwrap();
    let reference = concat!(env!("CARGO_MANIFEST_DIR"), "/bundles/reference.json");
    let bad_json = dir.path().join("bad.json");
    std::fs::write(&bad_json, "{\"name\": \"x\", ").unwrap();
    let not_a_bundle = dir.path().join("not_a_bundle.json");
    std::fs::write(&not_a_bundle, "{\"name\": \"x\"}").unwrap();
    let file = dir.path().join("a_file");
    std::fs::write(&file, "x").unwrap();
    let table_under_file = file.join("mdf.csv");
    let table_dir = dir.path().join("a_dir");
    std::fs::create_dir(&table_dir).unwrap();
    let out = dir.path().join("out_should_not_exist.json");
    let table = dir.path().join("table_should_not_exist.csv");
    let spec = gustsweep::synth::gla::REFERENCE_GLA_TOML;
    let bad_spec_key = dir.path().join("bad_key.toml");
    std::fs::write(
        &bad_spec_key,
        spec.replace("[damping]", "[damping]\nbogus = 1"),
    )
    .unwrap();
    let bad_spec_value = dir.path().join("bad_value.toml");
    std::fs::write(&bad_spec_value, spec.replace("ratio = 0.95", "ratio = 0")).unwrap();
    let s = |p: &Path| p.to_str().unwrap().to_string();
    let cases: Vec<(Vec<String>, &str)> = vec![
        (
            vec!["--mdfs-for".into(), "/nonexistent/bundle.json".into()],
            "nonexistent",
        ),
        (vec!["--mdfs-for".into(), s(&bad_json)], "bad.json"),
        (vec!["--mdfs-for".into(), s(&not_a_bundle)], "not_a_bundle"),
        (vec!["--mdfs-for".into(), s(&table_dir)], "a_dir"),
        (
            vec!["--mdf-design".into(), "approximate".into()],
            "approximate",
        ),
        (vec!["--mdf-design".into(), "".into()], "mdf-design"),
        (
            vec![
                "--mdfs-for".into(),
                reference.into(),
                "--mdf-table".into(),
                s(&table_under_file),
            ],
            "mdf.csv",
        ),
        (
            vec![
                "--mdfs-for".into(),
                reference.into(),
                "--mdf-table".into(),
                s(&table_dir),
            ],
            "a_dir",
        ),
        // Without --mdfs-for the check must come before the minutes of the full synthesis.
        (vec!["--mdf-table".into(), s(&table_under_file)], "mdf.csv"),
        (
            vec!["--gla".into(), "/nonexistent/gla.toml".into()],
            "gla.toml",
        ),
        (vec!["--gla".into(), s(&bad_spec_key)], "bogus"),
        (vec!["--gla".into(), s(&bad_spec_value)], "relative.ratio"),
        (
            vec![
                "--mdfs-for".into(),
                reference.into(),
                "--out".into(),
                s(&file.join("b.json")),
            ],
            "b.json",
        ),
    ];
    for (args, needle) in cases {
        let mut a: Vec<&str> = vec!["synth"];
        a.extend(args.iter().map(String::as_str));
        if !args.iter().any(|x| x == "--out") {
            a.extend(["--out", out.to_str().unwrap()]);
        }
        if !args.iter().any(|x| x == "--mdf-table") {
            a.extend(["--mdf-table", table.to_str().unwrap()]);
        }
        let t0 = std::time::Instant::now();
        let o = sweep(&a, dir.path());
        let err = stderr(&o);
        assert_eq!(
            o.status.code(),
            Some(2),
            "{args:?}: exit {:?}, stderr {err}",
            o.status.code()
        );
        assert_eq!(
            err.trim().lines().count(),
            1,
            "{args:?}: not one line: {err}"
        );
        assert!(
            err.to_lowercase().contains(&needle.to_lowercase()),
            "{args:?}: '{err}' does not name '{needle}'"
        );
        assert!(!err.contains("panicked"), "{args:?} panicked: {err}");
        assert!(o.stdout.is_empty(), "{args:?}");
        assert!(!out.exists(), "{args:?} wrote {}", out.display());
        assert!(!table.exists(), "{args:?} wrote {}", table.display());
        assert!(!table_under_file.exists() && table_dir.read_dir().unwrap().next().is_none());
        assert!(
            t0.elapsed().as_secs_f64() < 10.0,
            "{args:?}: refused only after {:.1} s (synthesis ran?)",
            t0.elapsed().as_secs_f64()
        );
    }
}

/// `sweep synth --mdfs-for` (exact design; seconds, no GLA synthesis): a bundle with new MDFs for
/// the same cases, the controllers, evaluator and switching kept, the design named in the
/// provenance, and no table unless asked for.
#[test]
fn synth_mdfs_for_replaces_only_the_mdfs() {
    let dir = tempfile::tempdir().unwrap();
    let reference = concat!(env!("CARGO_MANIFEST_DIR"), "/bundles/reference.json");
    let o = sweep(
        &[
            "synth",
            "--mdfs-for",
            reference,
            "--mdf-design",
            "exact",
            "--out",
            "b.json",
            "--quiet",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", stderr(&o));
    assert_eq!(std::fs::read_dir(dir.path()).unwrap().count(), 1);
    let r = gustsweep::bundle::Bundle::load(Path::new(reference)).unwrap();
    let b = gustsweep::bundle::Bundle::load(&dir.path().join("b.json")).unwrap();
    assert!(b.has_mdfs());
    assert_eq!(b.case_labels(), r.case_labels());
    assert_eq!(b.evaluator, r.evaluator);
    assert_eq!(b.switching, r.switching);
    assert_eq!(b.mass_grid.len(), r.mass_grid.len());
    let close = |x: &gustsweep::lti::Mat, y: &gustsweep::lti::Mat| {
        x.shape() == y.shape()
            && x.iter()
                .zip(y.iter())
                .all(|(u, v)| (u - v).abs() <= 1e-12 * u.abs().max(1.0))
    };
    for (cb, cr) in b.cases.iter().zip(&r.cases) {
        let (kb, kr) = (
            cb.controller.as_ref().unwrap(),
            cr.controller.as_ref().unwrap(),
        );
        assert!(
            close(kb.a(), kr.a()) && close(kb.b(), kr.b()),
            "{}",
            cb.label
        );
        assert!(
            close(kb.c(), kr.c()) && close(kb.d(), kr.d()),
            "{}",
            cb.label
        );
    }
    let design = &b.provenance.extra["mdf_design"];
    assert_eq!(design["method"], "exact", "{design}");
    assert!(
        b.provenance.description.contains("--mdfs-for"),
        "{}",
        b.provenance.description
    );
}
