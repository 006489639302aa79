//! Result files: written atomically and read back exactly; envelopes of a merged set of shards equal
//! those of the unsharded run byte for byte; bad output directories, duplicate rows and inconsistent
//! histories write nothing; the SVG and the summary are well formed.

use gustsweep::report::{
    envelopes, merge, read_run_json, read_scenarios_csv, summary_table, write_results, EnvelopeRow,
    History, RunInfo, RunStatus, ScenarioRow, OPEN_LOOP,
};
use gustsweep::scenario::{
    expand, shard, AmplitudeSpec, ControllerMode, MassTrajectory, Scenario, SweepSpec,
};
use std::path::Path;

mod common;
use common::xorshift::XorShift;

fn labels() -> Vec<String> {
    ["450g", "300g", "150g"]
        .iter()
        .map(|s| s.to_string())
        .collect()
}

const MODES: [&str; 3] = [OPEN_LOOP, "matched", "mmac"];

fn grid(n_h: usize) -> Vec<Scenario> {
    let mut s = SweepSpec::defaults(
        3,
        vec![
            ControllerMode::OpenLoop,
            ControllerMode::Matched,
            ControllerMode::Mmac,
        ],
    );
    s.hgust_m = (0..n_h)
        .map(|i| 4.0 + 16.0 * i as f64 / (n_h - 1) as f64)
        .collect();
    s.amplitudes = vec![
        AmplitudeSpec::Mps(1.0),
        AmplitudeSpec::Cs25 {
            u_ref_mps: 17.07,
            f_g: 0.5,
        },
    ];
    s.masses.push(MassTrajectory::Ramp {
        from_kg: 0.45,
        to_kg: 0.15,
        t_start_s: 0.0,
        duration_s: 60.0,
    });
    expand(&s, 50.0)
}

/// Synthetic rows: an open-loop peak with its maximum near H = 8 m (shape of reference NOTE §1.10),
/// a mode- and mass-dependent reduction with seeded noise, and a few diverged runs.
fn rows_for(scenarios: &[Scenario]) -> Vec<ScenarioRow> {
    let l = labels();
    let mut out = Vec::new();
    for sc in scenarios {
        let mut rng = XorShift(0x1234_5678 ^ (sc.id as u64 + 1).wrapping_mul(0x9E3779B97F4A7C15));
        let m = sc.mass.tip_mass_at(15.0, &[0.45, 0.3, 0.15]);
        let ol = sc.amplitude_mps
            * (150.0 + 120.0 * (-(sc.hgust_m - 8.0).powi(2) / 30.0).exp())
            * (1.0 + 0.1 * m);
        for (k, mode) in MODES.iter().enumerate() {
            let red = if k == 0 {
                0.0
            } else {
                0.05 + 0.2 * (0.45 - m) + 0.02 * k as f64 + 0.01 * rng.next_unit()
            };
            let peak = ol * (1.0 - red);
            let diverged = k == 2 && sc.id % 17 == 5;
            out.push(ScenarioRow {
                scenario: sc.id,
                hgust_m: sc.hgust_m,
                amplitude_mps: sc.amplitude_mps,
                amplitude_spec: sc.amplitude.label(),
                mass_trajectory: sc.mass.label(&l),
                tip_mass_at_gust_kg: m,
                controller: mode.to_string(),
                wrbm_peak_nm: if diverged { f64::NAN } else { peak },
                wrbm_peak_pos_nm: peak,
                wrbm_peak_neg_nm: -0.6 * peak,
                wrbm_peak_ol_nm: ol,
                reduction_pct: 100.0 * (1.0 - peak / ol),
                case_selected_at_gust: if k == 0 {
                    String::new()
                } else {
                    l[gustsweep::scenario::nearest_case(m, &[0.45, 0.3, 0.15])].clone()
                },
                status: if diverged {
                    RunStatus::Diverged
                } else {
                    RunStatus::Ok
                },
                seed: 0,
                noise_factor: 0.0,
                turb_sigma_mps: 0.0,
                turb_scale_m: 762.0,
                wrbm_rms_nm: 0.3 * peak,
                wrbm_rms_ol_nm: 0.3 * ol,
                wrbm_rms_psd_nm: 0.29 * ol,
            });
        }
    }
    out
}

fn info(n_scen: usize, shard: Option<String>) -> RunInfo {
    RunInfo {
        version: "0.1.0".into(),
        bundle_name: "test".into(),
        bundle_sha256: "ab".repeat(32),
        backend: "cpu".into(),
        adapter: "test cpu".into(),
        precision: "f64".into(),
        dt_s: 0.002,
        steps: 9400,
        n_scenarios: n_scen,
        n_runs: 3 * n_scen,
        threads: 2,
        shard,
        wall_time_s: 1.5,
        scenario_steps_per_s: 1e6,
        ..Default::default()
    }
}

/// Row equality with NaN equal to NaN.
fn same(a: &[ScenarioRow], b: &[ScenarioRow]) -> bool {
    let f = |x: f64, y: f64| x == y || (x.is_nan() && y.is_nan());
    a.len() == b.len()
        && a.iter().zip(b).all(|(x, y)| {
            let (mut x2, mut y2) = (x.clone(), y.clone());
            let ok = f(x.wrbm_peak_nm, y.wrbm_peak_nm);
            x2.wrbm_peak_nm = 0.0;
            y2.wrbm_peak_nm = 0.0;
            ok && x2 == y2
        })
}

fn names_in(dir: &Path) -> Vec<String> {
    let mut v: Vec<String> = std::fs::read_dir(dir)
        .unwrap()
        .map(|e| e.unwrap().file_name().into_string().unwrap())
        .collect();
    v.sort();
    v
}

#[test]
fn results_are_written_and_read_back_exactly() {
    let g = grid(10);
    let rows = rows_for(&g);
    let dir = tempfile::tempdir().unwrap();
    let out = dir.path().join("results").join("run1"); // created if missing
    let i = info(g.len(), None);
    let files = write_results(&out, &rows, &i, &[]).unwrap();
    let want = ["envelope.csv", "envelope.svg", "run.json", "scenarios.csv"];
    assert_eq!(names_in(&out), want, "no temporary files are left");
    assert_eq!(files.len(), 4);
    let back = read_scenarios_csv(&out.join("scenarios.csv")).unwrap();
    assert!(same(&back, &rows), "scenarios.csv round trip");
    // run.json is the run's info plus the record of the two tables as written.
    let back_info = read_run_json(&out.join("run.json")).unwrap();
    let recorded: Vec<(&str, usize)> = back_info
        .files
        .iter()
        .map(|f| (f.name.as_str(), f.rows))
        .collect();
    assert_eq!(
        recorded,
        [("scenarios.csv", rows.len()), ("envelope.csv", 24)]
    );
    for f in &back_info.files {
        let bytes = std::fs::read(out.join(&f.name)).unwrap();
        assert_eq!(f, &gustsweep::report::FileRecord::of(&f.name, &bytes));
    }
    assert_eq!(
        RunInfo {
            files: Vec::new(),
            ..back_info
        },
        i
    );
    // envelope.csv holds exactly envelopes(rows).
    let mut r = csv::Reader::from_path(out.join("envelope.csv")).unwrap();
    let env: Vec<EnvelopeRow> = r.deserialize().map(|x| x.unwrap()).collect();
    assert_eq!(env, envelopes(&rows));
    // 4 masses x 2 amplitudes x 3 modes.
    assert_eq!(env.len(), 24);
    let header = std::fs::read_to_string(out.join("scenarios.csv")).unwrap();
    assert!(header.starts_with(
        "scenario,hgust_m,amplitude_mps,amplitude_spec,mass_trajectory,tip_mass_at_gust_kg,controller,wrbm_peak_nm,\
         wrbm_peak_pos_nm,wrbm_peak_neg_nm,wrbm_peak_ol_nm,reduction_pct,case_selected_at_gust,status,\
         seed,noise_factor,turb_sigma_mps,turb_scale_m,wrbm_rms_nm,wrbm_rms_ol_nm,wrbm_rms_psd_nm\n"
    ));
}

/// The envelope is the maximum over H; checked against a direct computation on the rows.
#[test]
fn envelope_matches_a_direct_computation() {
    let rows = rows_for(&grid(10));
    let env = envelopes(&rows);
    for e in &env {
        let group: Vec<&ScenarioRow> = rows
            .iter()
            .filter(|r| {
                r.mass_trajectory == e.mass_trajectory
                    && r.amplitude_spec == e.amplitude_spec
                    && r.controller == e.controller
            })
            .collect();
        let ok: Vec<&&ScenarioRow> = group.iter().filter(|r| r.status == RunStatus::Ok).collect();
        let cl = ok
            .iter()
            .map(|r| r.wrbm_peak_nm)
            .fold(f64::NEG_INFINITY, f64::max);
        let ol = ok
            .iter()
            .map(|r| r.wrbm_peak_ol_nm)
            .fold(f64::NEG_INFINITY, f64::max);
        assert_eq!(e.wrbm_env_cl_nm, cl);
        assert_eq!(e.wrbm_env_ol_nm, ol);
        assert_eq!(e.reduction_pct, 100.0 * (1.0 - cl / ol));
        assert_eq!(e.n_hgust + e.n_flagged, group.len());
        let at = |f: &dyn Fn(&ScenarioRow) -> f64, v: f64| {
            ok.iter().find(|r| f(r) == v).unwrap().hgust_m
        };
        assert_eq!(e.hgust_crit_cl_m, at(&|r| r.wrbm_peak_nm, cl));
        assert_eq!(e.hgust_crit_ol_m, at(&|r| r.wrbm_peak_ol_nm, ol));
        if e.amplitude_spec == "1" && e.n_flagged == 0 {
            // The synthetic open-loop shape peaks at 8 m: the nearest grid point is 4 + 16 * 2/9 m.
            assert_eq!(e.hgust_crit_ol_m, 4.0 + 16.0 * 2.0 / 9.0);
        }
        if e.controller == OPEN_LOOP {
            assert_eq!(e.reduction_pct, 0.0);
        } else {
            assert!(e.reduction_pct > 0.0);
        }
    }
    assert!(
        env.iter().any(|e| e.n_flagged > 0),
        "the corpus has diverged rows"
    );
}

#[test]
fn merged_shards_equal_the_unsharded_run() {
    let g = grid(10);
    let rows = rows_for(&g);
    let dir = tempfile::tempdir().unwrap();
    let single = dir.path().join("single");
    write_results(&single, &rows, &info(g.len(), None), &[]).unwrap();
    let n = 3;
    let mut dirs = Vec::new();
    for k in (1..=n).rev() {
        // Shards listed in reverse to show that order does not matter.
        let part = shard(&g, k, n).unwrap();
        let d = dir.path().join(format!("shard{k}"));
        write_results(
            &d,
            &rows_for(&part),
            &info(part.len(), Some(format!("{k}/{n}"))),
            &[],
        )
        .unwrap();
        dirs.push(d);
    }
    let (merged, mi) = merge(&dirs).unwrap();
    assert!(same(
        &merged,
        &read_scenarios_csv(&single.join("scenarios.csv")).unwrap()
    ));
    assert_eq!(
        (mi.n_scenarios, mi.n_runs, mi.shard.as_deref()),
        (g.len(), 3 * g.len(), None)
    );
    assert_eq!(mi.wall_time_s, 4.5);
    let out = dir.path().join("merged");
    write_results(&out, &merged, &mi, &[]).unwrap();
    for f in ["envelope.csv", "scenarios.csv"] {
        assert_eq!(
            std::fs::read(out.join(f)).unwrap(),
            std::fs::read(single.join(f)).unwrap(),
            "{f} differs"
        );
    }
    // Refusals: a shard twice, a missing shard, a shard of another run, overlapping plain runs.
    let e = merge(&[dirs[0].clone(), dirs[0].clone(), dirs[1].clone()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("given twice"), "{e}");
    let e = merge(&dirs[..2]).unwrap_err().to_string();
    assert!(e.contains("shard(s) 1/3 missing"), "{e}");
    let other = dir.path().join("other");
    let mut oi = info(g.len(), Some("1/3".into()));
    oi.bundle_sha256 = "cd".repeat(32);
    write_results(&other, &rows_for(&shard(&g, 1, 3).unwrap()), &oi, &[]).unwrap();
    let e = merge(&[dirs[0].clone(), dirs[1].clone(), other])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("different runs") && e.contains("bundle_sha256"),
        "{e}"
    );
    // A shard whose rows lack a mode comes from another run.
    let fewer = dir.path().join("fewer");
    let part: Vec<ScenarioRow> = rows_for(&shard(&g, 1, 3).unwrap())
        .into_iter()
        .filter(|r| r.controller != "mmac")
        .collect();
    write_results(
        &fewer,
        &part,
        &info(part.len() / 2, Some("1/3".into())),
        &[],
    )
    .unwrap();
    let e = merge(&[dirs[0].clone(), dirs[1].clone(), fewer])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("controller modes are matched,mmac,open-loop vs matched,open-loop"),
        "{e}"
    );
    let e = merge(&[single.clone(), out.clone()])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("scenario 0 under controller 'open-loop' is in both"),
        "{e}"
    );
    let e = merge(&[dir.path().join("nowhere")])
        .unwrap_err()
        .to_string();
    assert!(e.contains("nowhere"), "{e}");
}

/// Shards merge only when their grid hashes agree; an empty hash (results written before the
/// hash existed) is not compared.
#[test]
fn merge_compares_the_grid_hashes_of_the_shards() {
    let g = grid(4);
    let dir = tempfile::tempdir().unwrap();
    let write = |name: &str, k: usize, sha: &str| {
        let d = dir.path().join(name);
        let mut i = info(0, Some(format!("{k}/2")));
        let part = shard(&g, k, 2).unwrap();
        i.n_scenarios = part.len();
        i.n_runs = 3 * part.len();
        i.grid_sha256 = sha.to_string();
        write_results(&d, &rows_for(&part), &i, &[]).unwrap();
        d
    };
    let a1 = write("a1", 1, &"a".repeat(64));
    let a2 = write("a2", 2, &"a".repeat(64));
    let b2 = write("b2", 2, &"b".repeat(64));
    let old2 = write("old2", 2, "");
    let (rows, info) = merge(&[a1.clone(), a2]).unwrap();
    assert_eq!(info.n_scenarios, g.len());
    assert_eq!(info.grid_sha256, "a".repeat(64));
    assert_eq!(rows.len(), 3 * g.len());
    let e = merge(&[a1.clone(), b2]).unwrap_err().to_string();
    assert!(
        e.contains("different runs") && e.contains("grid_sha256 (the scenario grid)"),
        "{e}"
    );
    assert!(merge(&[a1, old2]).is_ok());
}

#[test]
fn bad_input_writes_nothing() {
    let g = grid(4);
    let rows = rows_for(&g);
    let i = info(g.len(), None);
    let dir = tempfile::tempdir().unwrap();
    // An output directory below a regular file cannot be created: the error names the path.
    let blocker = dir.path().join("file");
    std::fs::write(&blocker, "x").unwrap();
    let e = write_results(&blocker.join("out"), &rows, &i, &[])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("cannot create output directory") && e.contains("file/out"),
        "{e}"
    );
    let e = write_results(&blocker, &rows, &i, &[])
        .unwrap_err()
        .to_string();
    assert!(e.contains("file"), "{e}");
    // Duplicate rows: refused before the directory exists.
    let mut dup = rows.clone();
    dup.push(rows[4].clone());
    let out = dir.path().join("dup");
    let e = write_results(&out, &dup, &i, &[]).unwrap_err().to_string();
    assert!(e.contains("appears twice"), "{e}");
    assert!(!out.exists());
    // Inconsistent histories: refused, nothing written.
    let h1 = History {
        scenario: 0,
        controller: OPEN_LOOP.into(),
        t_s: vec![0.0, 0.1],
        columns: vec![("wrbm_nm".into(), vec![1.0, 2.0])],
    };
    let mut h2 = h1.clone();
    h2.columns[0].1.pop();
    let e = write_results(&out, &rows, &i, &[h1.clone(), h2])
        .unwrap_err()
        .to_string();
    assert!(
        e.contains("history of scenario 0") && e.contains("'wrbm_nm' has 1 values but t_s has 2"),
        "{e}"
    );
    let mut h3 = h1.clone();
    h3.columns[0].0 = "u_ail_rad".into();
    assert!(write_results(&out, &rows, &i, &[h1, h3])
        .unwrap_err()
        .to_string()
        .contains("differ"));
    assert!(!out.exists());
    // A bad scenarios.csv is reported with its path and line.
    let bad = dir.path().join("bad.csv");
    std::fs::write(&bad, "scenario,hgust_m\n1,2\n").unwrap();
    let e = read_scenarios_csv(&bad).unwrap_err().to_string();
    assert!(
        e.contains("bad.csv") && e.contains("missing column 'amplitude_mps'"),
        "{e}"
    );
    write_results(&out, &rows, &i, &[]).unwrap();
    let csv = out.join("scenarios.csv");
    let text = std::fs::read_to_string(&csv).unwrap();
    let mut lines: Vec<String> = text.lines().map(String::from).collect();
    let mut fields: Vec<&str> = lines[1].split(',').collect();
    fields[1] = "abc"; // hgust_m of the first data row
    lines[1] = fields.join(",");
    std::fs::write(&csv, lines.join("\n")).unwrap();
    let e = read_scenarios_csv(&csv).unwrap_err().to_string();
    assert!(e.contains("scenarios.csv") && e.contains("line 2"), "{e}");
}

#[test]
fn histories_are_written_in_long_format() {
    let g = grid(4);
    let rows = rows_for(&g);
    let dir = tempfile::tempdir().unwrap();
    let t: Vec<f64> = (0..5).map(|k| k as f64 * 0.002).collect();
    let hist: Vec<History> = ["open-loop", "fixed:450g"]
        .iter()
        .map(|c| History {
            scenario: 3,
            controller: c.to_string(),
            t_s: t.clone(),
            columns: vec![
                ("wrbm_nm".into(), t.iter().map(|x| 100.0 * x).collect()),
                ("u_ail_rad".into(), vec![0.0; 5]),
            ],
        })
        .collect();
    let files = write_results(dir.path(), &rows, &info(g.len(), None), &hist).unwrap();
    assert!(files.iter().any(|f| f.ends_with("histories.csv")));
    let text = std::fs::read_to_string(dir.path().join("histories.csv")).unwrap();
    let lines: Vec<&str> = text.lines().collect();
    assert_eq!(lines.len(), 1 + 2 * 5);
    assert_eq!(lines[0], "scenario,controller,t_s,wrbm_nm,u_ail_rad");
    assert_eq!(lines[2], format!("3,open-loop,0.002,{},0", 100.0 * 0.002));
    assert!(lines[6].starts_with("3,fixed:450g,0,"));
    // Parses as CSV with a consistent column count.
    let mut r = csv::Reader::from_reader(text.as_bytes());
    assert_eq!(r.records().count(), 10);
}

#[test]
fn svg_has_one_line_per_mode_and_panel() {
    let g = grid(10);
    let rows = rows_for(&g);
    let svg = gustsweep::report::envelope_svg(&rows, "test", &gustsweep::report::LoadLabel::wrbm());
    assert!(
        svg.starts_with("<svg xmlns=\"http://www.w3.org/2000/svg\"")
            && svg.trim_end().ends_with("</svg>")
    );
    // 4 masses x 2 amplitudes = 8 panels (<= 12), 3 modes each.
    assert_eq!(svg.matches("<polyline").count(), 8 * 3);
    assert_eq!(svg.matches("<g>").count(), svg.matches("</g>").count());
    assert_eq!(svg.matches("<g>").count(), 8);
    for s in [
        "H [m]",
        "WRBM peak [N m]",
        "450g, 1 m/s",
        "ramp:450g..150g@60s, cs25:17.07:0.5",
        "mmac",
        "open-loop",
    ] {
        assert!(svg.contains(s), "missing {s}");
    }
    // Every coordinate is finite and inside the canvas.
    let (w, h) = (3.0 * 380.0 + 20.0, 50.0 + 3.0 * 280.0 + 40.0);
    for pts in svg.split("points=\"").skip(1) {
        for p in pts.split('"').next().unwrap().split(' ') {
            let (x, y) = p.split_once(',').unwrap();
            let (x, y): (f64, f64) = (x.parse().unwrap(), y.parse().unwrap());
            assert!((0.0..=w).contains(&x) && (0.0..=h).contains(&y), "{x},{y}");
        }
    }
    // Many masses: one panel per mass at the first amplitude.
    let mut many = Vec::new();
    for m in 0..16 {
        for r in &rows {
            let mut r = r.clone();
            r.scenario += m * 1000;
            r.mass_trajectory = format!("{}g", 160 + 10 * m);
            many.push(r);
        }
    }
    let svg = gustsweep::report::envelope_svg(&many, "", &gustsweep::report::LoadLabel::wrbm());
    assert_eq!(svg.matches("<g>").count(), 16);
    assert!(svg.contains("(amplitude 1 m/s)"));
}

#[test]
fn summary_fits_one_screen() {
    let rows = rows_for(&grid(10));
    let env = envelopes(&rows);
    let s = summary_table(&rows, &env, &gustsweep::report::LoadLabel::wrbm());
    assert!(s.starts_with("80 scenarios x 3 modes = 240 runs"), "{s}");
    // Counts, header and rule, one row per envelope, and the line saying no load is raised.
    assert_eq!(s.lines().count(), 1 + 2 + env.len() + 1);
    assert!(
        s.contains("no closed-loop peak above its open loop's"),
        "{s}"
    );
    // A controller that raises one gust's peak is named, with the count and the worst ratio.
    let mut raised = rows.clone();
    let r = raised
        .iter_mut()
        .find(|r| r.controller == "mmac" && r.status == RunStatus::Ok)
        .unwrap();
    r.wrbm_peak_nm = 1.25 * r.wrbm_peak_ol_nm;
    let (h, mass) = (r.hgust_m, r.mass_trajectory.clone());
    let s2 = summary_table(
        &raised,
        &envelopes(&raised),
        &gustsweep::report::LoadLabel::wrbm(),
    );
    let line = s2
        .lines()
        .find(|l| l.starts_with("WARNING mmac"))
        .expect(&s2);
    assert!(
        line.contains("on 1 of ") && line.contains("worst 1.250x"),
        "{line}"
    );
    assert!(
        line.contains(&format!("H = {h:.1} m")) && line.contains(&mass),
        "{line}"
    );
    assert!(!s2.contains("WARNING matched"), "{s2}");
    let m = env.iter().find(|e| e.controller == "matched").unwrap();
    assert!(s.contains(&format!("{:.1}", m.reduction_pct)));
    // 16 masses x 2 amplitudes x 3 modes = 96 envelope rows: one line per mode instead.
    let mut many = Vec::new();
    for k in 0..16 {
        for r in &rows {
            let mut r = r.clone();
            r.scenario += k * 1000;
            r.mass_trajectory = format!("{}g{k}", r.mass_trajectory);
            many.push(r);
        }
    }
    let env = envelopes(&many);
    assert_eq!(env.len(), 4 * 16 * 2 * 3);
    let s = summary_table(&many, &env, &gustsweep::report::LoadLabel::wrbm());
    assert!(s.lines().count() <= 10, "{s}");
    assert!(s.contains("matched") && s.contains("mmac") && s.contains("see envelope.csv"));
}

/// A shard whose files are not what its run.json recorded does not merge, and `merge --check`
/// lists it as incomplete: a lost row, a header alone, a halved peak, a NaN peak in an `ok` row,
/// an edited `n_runs` (each named by its file).
#[test]
fn damaged_shards_are_refused_and_listed_for_resubmission() {
    let g = grid(10);
    let dir = tempfile::tempdir().unwrap();
    let dirs: Vec<std::path::PathBuf> = (1..=2)
        .map(|k| {
            let part = shard(&g, k, 2).unwrap();
            let d = dir.path().join(format!("shard{k}"));
            let mut i = info(part.len(), Some(format!("{k}/2")));
            i.n_runs = 3 * part.len();
            write_results(&d, &rows_for(&part), &i, &[]).unwrap();
            d
        })
        .collect();
    assert!(merge(&dirs).is_ok());
    let csv = std::fs::read_to_string(dirs[1].join("scenarios.csv")).unwrap();
    let json = std::fs::read_to_string(dirs[1].join("run.json")).unwrap();
    let lines: Vec<&str> = csv.lines().collect();
    let halved = {
        let head: Vec<&str> = lines[0].split(',').collect();
        let k = head.iter().position(|c| *c == "wrbm_peak_nm").unwrap();
        let mut f: Vec<String> = lines[2].split(',').map(str::to_string).collect();
        f[k] = (f[k].parse::<f64>().unwrap() / 2.0).to_string();
        let mut l = lines.clone();
        let row = f.join(",");
        l[2] = &row;
        l.join("\n") + "\n"
    };
    let n_runs = json
        .lines()
        .find(|l| l.contains("\"n_runs\""))
        .unwrap()
        .to_string();
    let cases: Vec<(&str, String, String)> = vec![
        (
            "lost row",
            lines[..lines.len() - 1].join("\n") + "\n",
            json.clone(),
        ),
        ("header only", lines[0].to_string() + "\n", json.clone()),
        ("halved peak", halved, json.clone()),
        (
            "edited n_runs",
            csv.clone(),
            json.replace(&n_runs, "  \"n_runs\": 7,"),
        ),
    ];
    for (what, c, j) in cases {
        let bad = dir.path().join("bad");
        let _ = std::fs::remove_dir_all(&bad);
        std::fs::create_dir(&bad).unwrap();
        for f in ["envelope.csv", "envelope.svg"] {
            std::fs::copy(dirs[1].join(f), bad.join(f)).unwrap();
        }
        std::fs::write(bad.join("scenarios.csv"), c).unwrap();
        std::fs::write(bad.join("run.json"), j).unwrap();
        let set = [dirs[0].clone(), bad.clone()];
        let e = merge(&set).unwrap_err().to_string();
        assert!(
            e.contains("bad") && e.contains("scenarios.csv"),
            "{what}: {e}"
        );
        let check = gustsweep::report::check_shard_set(&set).unwrap();
        assert_eq!(check.incomplete, [bad.clone()], "{what}");
        assert_eq!(check.missing, [2], "{what}");
    }
    // A NaN peak in an ok row of a run.json without records (written before they existed).
    let bad = dir.path().join("bad");
    let rows: Vec<&str> = csv.lines().collect();
    let head: Vec<&str> = rows[0].split(',').collect();
    let (k, ks) = (
        head.iter().position(|c| *c == "wrbm_peak_nm").unwrap(),
        head.iter().position(|c| *c == "status").unwrap(),
    );
    let i = (1..rows.len())
        .find(|&i| rows[i].split(',').nth(ks) == Some("ok"))
        .unwrap();
    let mut f: Vec<String> = rows[i].split(',').map(str::to_string).collect();
    f[k] = "NaN".into();
    let row = f.join(",");
    let mut l = rows.clone();
    l[i] = &row;
    std::fs::write(bad.join("scenarios.csv"), l.join("\n") + "\n").unwrap();
    let mut old: serde_json::Value = serde_json::from_str(&json).unwrap();
    old.as_object_mut().unwrap().remove("files");
    std::fs::write(bad.join("run.json"), old.to_string()).unwrap();
    let e = merge(&[dirs[0].clone(), bad.clone()])
        .unwrap_err()
        .to_string();
    assert!(e.contains("is ok but its peak is not finite"), "{e}");
}
