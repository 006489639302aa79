//! `sweep hinf` on a user's generalised plant (COMPleib AC15 as JSON), and its bad-input messages;
//! `sweep gla` on the embedded bundle.

mod common;

use common::bin::sweep;

/// COMPleib AC15 (F. Leibfritz, COMPleib 1.1, 2005; shared/benchmarks/compleib-known-answers.md).
const AC15: &str = r#"{
  "a": [[-0.037, 0.0123, 0.00055, -1.0], [0, 0, 1, 0], [-6.37, 0, -0.23, 0.0618], [1.25, 0, 0.016, -0.0457]],
  "b1": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1]],
  "b2": [[0.00084, 0.000236], [0, 0], [0.08, 0.804], [-0.0862, -0.0665]],
  "c1": [[1,0,0,0],[0,1,0,0],[0,0,1,0],[0,0,0,1],[0,0,0,0],[0,0,0,0]],
  "c2": [[0,1,0,0],[0,0,1,0],[0,0,0,1]],
  "d11": [[0,0,0,0],[0,0,0,0],[0,0,0,0],[0,0,0,0],[0,0,0,0],[0,0,0,0]],
  "d12": [[0,0],[0,0],[0,0],[0,0],[1,0],[0,1]],
  "d21": [[0,0,0,0],[0,0,0,0],[0,0,0,0]]
}"#;

#[test]
fn hinf_prints_the_published_ac15_value() {
    let dir = tempfile::tempdir().unwrap();
    std::fs::write(dir.path().join("ac15.json"), AC15).unwrap();
    let o = sweep(
        &[
            "hinf",
            "--plant",
            "ac15.json",
            "--order",
            "0",
            "--starts",
            "6",
            "--seed",
            "7",
            "--threads",
            "2",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let v: serde_json::Value = serde_json::from_slice(&o.stdout).unwrap();
    let gamma = v["gamma"].as_f64().unwrap();
    // HIFOO 15.2919 (COMPleib known answers): 15.30 or lower from seeded starts.
    assert!((15.0..=15.30).contains(&gamma), "gamma {gamma}");
    assert_eq!(v["controller"]["d"].as_array().unwrap().len(), 2);
    assert_eq!(v["controller"]["d"][0].as_array().unwrap().len(), 3);
    assert_eq!(v["starts"].as_u64(), Some(6));
    assert!(v["time_s"].as_f64().unwrap() >= 0.0);
}

#[test]
fn hinf_bad_plants_exit_2_with_one_line() {
    let dir = tempfile::tempdir().unwrap();
    let cases: [(&str, &str, &str); 5] = [
        ("dims.json", &AC15.replace("\"c2\": [[0,1,0,0],", "\"c2\": [[0,1,0],"), "c2: row 1 has 4 entries"),
        ("nan.json", "{\"a\": [[1e999]], \"b1\": [[1]], \"b2\": [[1]], \"c1\": [[1]], \"c2\": [[1]], \"d11\": [[0]], \"d12\": [[0]], \"d21\": [[0]]}", "out of range"),
        ("d22.json", "{\"a\": [[-1]], \"b1\": [[1]], \"b2\": [[1]], \"c1\": [[1]], \"c2\": [[1]], \"d11\": [[0]], \"d12\": [[0]], \"d21\": [[0]], \"d22\": [[1]]}", "d22 must be zero"),
        ("unstab.json", "{\"a\": [[1]], \"b1\": [[1]], \"b2\": [[0]], \"c1\": [[1]], \"c2\": [[1]], \"d11\": [[0]], \"d12\": [[0]], \"d21\": [[0]]}", "no stabilising controller"),
        ("junk.json", "{\"a\": 3}", "ac"),
    ];
    for (name, text, msg) in cases {
        std::fs::write(dir.path().join(name), text).unwrap();
        let o = sweep(
            &[
                "hinf",
                "--plant",
                name,
                "--starts",
                "2",
                "--max-iterations",
                "50",
            ],
            dir.path(),
        );
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{name}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{name}: {err}");
        assert!(err.contains(msg) || name == "junk.json", "{name}: {err}");
        assert!(o.stdout.is_empty(), "{name}");
    }
    // Entries whose magnitude overflows the norms, an absurd time limit or order: refused at once,
    // naming the matrix, the flag.
    std::fs::write(dir.path().join("ac15.json"), AC15).unwrap();
    let b1_first = AC15.find("\"b1\": [[").unwrap() + "\"b1\": [[".len();
    let end = b1_first + AC15[b1_first..].find([',', ']']).unwrap();
    let mut big = AC15.to_string();
    big.replace_range(b1_first..end, "1e308");
    std::fs::write(dir.path().join("big.json"), &big).unwrap();
    let cases: [(&[&str], &str); 4] = [
        (&["--plant", "big.json"], "matrix b1 entry (0, 0)"),
        (
            &["--plant", "ac15.json", "--time-limit", "1e300"],
            "--time-limit",
        ),
        (
            &["--plant", "ac15.json", "--time-limit", "0"],
            "--time-limit",
        ),
        (
            &["--plant", "ac15.json", "--order", "100000"],
            "--order 100000",
        ),
    ];
    for (args, msg) in cases {
        let mut a = vec!["hinf"];
        a.extend_from_slice(args);
        let t0 = std::time::Instant::now();
        let o = sweep(&a, dir.path());
        let err = String::from_utf8_lossy(&o.stderr);
        assert_eq!(o.status.code(), Some(2), "{args:?}: {err}");
        assert_eq!(err.trim().lines().count(), 1, "{args:?}: {err}");
        assert!(err.contains(msg), "{args:?}: {err}");
        assert!(t0.elapsed().as_secs_f64() < 5.0, "{args:?}");
    }
}

#[test]
fn gla_report_writes_its_files() {
    let dir = tempfile::tempdir().unwrap();
    let o = sweep(&["gla", "--out", "out", "--quiet"], dir.path());
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    for f in [
        "gla_bode.csv",
        "gla_bode.svg",
        "gla_objectives.csv",
        "gla_robustness.csv",
        "gla_gusts.csv",
    ] {
        let p = dir.path().join("out").join(f);
        assert!(p.exists(), "{f}");
    }
    let rob = std::fs::read_to_string(dir.path().join("out/gla_robustness.csv")).unwrap();
    // 3 case controllers + robust, on the 5 grid plants 0.15..0.45 kg.
    assert_eq!(rob.lines().count(), 1 + 4 * 5, "{rob}");
    let obj = std::fs::read_to_string(dir.path().join("out/gla_objectives.csv")).unwrap();
    assert_eq!(obj.lines().count(), 1 + 3 + 3, "{obj}");
    // Per controller on its case(s), 24 gust lengths; the embedded controllers raise none.
    let gusts = std::fs::read_to_string(dir.path().join("out/gla_gusts.csv")).unwrap();
    assert_eq!(gusts.lines().count(), 1 + 6 * 24, "{gusts}");
    assert!(
        gusts.lines().skip(1).all(|l| l.ends_with(",false")),
        "{gusts}"
    );
}

/// The main job on the embedded bundle (issue 10 acceptance): distinct `matched` and `robust`
/// reductions, `matched` at least 20 % on every case, `mmac` within 1 point of `matched` once the
/// switching has converged (gust at 15 s), and a `robust` row per scenario.
#[test]
fn main_job_reports_matched_mmac_and_robust() {
    let dir = tempfile::tempdir().unwrap();
    let o = sweep(
        &[
            "--hgust",
            "4..20",
            "--cases",
            "all",
            "--out",
            "out",
            "--quiet",
            "--threads",
            "2",
        ],
        dir.path(),
    );
    assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
    let mut r = csv::Reader::from_path(dir.path().join("out/envelope.csv")).unwrap();
    let head: Vec<String> = r.headers().unwrap().iter().map(String::from).collect();
    let col = |n: &str| head.iter().position(|h| h == n).unwrap();
    let (im, ic, ir) = (
        col("mass_trajectory"),
        col("controller"),
        col("reduction_pct"),
    );
    let rows: Vec<Vec<String>> = r
        .records()
        .map(|x| x.unwrap().iter().map(String::from).collect())
        .collect();
    let red = |m: &str, c: &str| -> f64 {
        rows.iter()
            .find(|x| x[im] == m && x[ic] == c)
            .unwrap_or_else(|| panic!("{m} {c}"))[ir]
            .parse()
            .unwrap()
    };
    for m in ["450g", "300g", "150g"] {
        let (k, q, rb) = (red(m, "matched"), red(m, "mmac"), red(m, "robust"));
        assert!(k >= 20.0, "{m}: matched {k}");
        assert!((k - q).abs() <= 1.0, "{m}: matched {k} vs mmac {q}");
        assert!(rb > 10.0, "{m}: robust {rb}");
    }
    // The case controllers are distinct designs, not the robust law under three names (their
    // reductions lie within half a point of the robust one's here, but not to the last digit).
    assert!(["450g", "300g", "150g"]
        .iter()
        .all(|m| (red(m, "matched") - red(m, "robust")).abs() > 1e-3));
}
