//! The cluster recipes of `deploy/` (issue 15), checked without a cluster: the Kubernetes manifests
//! parse (a reader for the block-style YAML subset they are written in) and carry what the shard
//! command needs; the Slurm scripts refuse to start without their parameters. (.ci/slurm-test.sh
//! runs the Slurm path for real on a one-node Slurm.)

use serde_json::{Map, Value};
use std::path::Path;
use std::process::Command;

fn repo(p: &str) -> std::path::PathBuf {
    Path::new(env!("CARGO_MANIFEST_DIR")).join(p)
}

/// Block-style YAML (mappings `key: value` / `key:` + deeper block, sequences `- item` and
/// `- key: value`, plain or quoted scalars, `#` comments) into JSON values; panics on anything else.
fn yaml(text: &str) -> Value {
    let mut lines: Vec<(usize, String)> = text
        .lines()
        .filter(|l| !l.trim().is_empty() && !l.trim_start().starts_with('#'))
        .map(|l| (l.len() - l.trim_start().len(), l.trim().to_string()))
        .collect();
    let mut i = 0;
    let v = block(&mut lines, &mut i, 0);
    assert_eq!(i, lines.len(), "unparsed YAML from line {:?}", lines.get(i));
    v
}

fn scalar(s: &str) -> Value {
    let s = s.trim();
    if let Some(q) = s.strip_prefix('"').and_then(|r| r.strip_suffix('"')) {
        return Value::String(q.to_string());
    }
    if let Ok(n) = s.parse::<i64>() {
        return Value::from(n);
    }
    Value::String(s.to_string())
}

fn block(lines: &mut Vec<(usize, String)>, i: &mut usize, indent: usize) -> Value {
    let is_item = |l: &str| l == "-" || l.starts_with("- ");
    if is_item(&lines[*i].1) {
        let mut seq = Vec::new();
        while *i < lines.len() && lines[*i].0 == indent && is_item(&lines[*i].1) {
            let item = lines[*i].1[1..].trim().to_string();
            if item.contains(": ") || item.ends_with(':') {
                // `- key: value`: the item is a mapping whose first line sits two columns in.
                lines[*i] = (indent + 2, item);
                seq.push(block(lines, i, indent + 2));
            } else {
                seq.push(scalar(&item));
                *i += 1;
            }
        }
        return Value::Array(seq);
    }
    let mut map = Map::new();
    while *i < lines.len() && lines[*i].0 == indent && !is_item(&lines[*i].1) {
        let line = lines[*i].1.clone();
        let (key, rest) = match line.split_once(": ") {
            Some((k, r)) => (k.to_string(), r.to_string()),
            None => (
                line.strip_suffix(':').expect("a mapping line").to_string(),
                String::new(),
            ),
        };
        *i += 1;
        let value = if !rest.is_empty() {
            scalar(&rest)
        } else if *i < lines.len()
            && (lines[*i].0 > indent || (lines[*i].0 == indent && is_item(&lines[*i].1)))
        {
            let deeper = lines[*i].0;
            block(lines, i, deeper)
        } else {
            Value::Null
        };
        map.insert(key, value);
    }
    Value::Object(map)
}

fn manifest(name: &str) -> Value {
    yaml(&std::fs::read_to_string(repo(&format!("deploy/k8s/{name}"))).unwrap())
}

#[test]
fn the_yaml_reader_reads_what_the_manifests_use() {
    let v =
        yaml("a: 1\nb:\n  c: \"x y\"\n  d:\n    - p\n    - q: 2\n      r: s\n# note\ne:\n- 3\n");
    assert_eq!(
        v,
        serde_json::json!({"a": 1, "b": {"c": "x y", "d": ["p", {"q": 2, "r": "s"}]}, "e": [3]})
    );
}

/// The Indexed Job runs N completions with shard `index + 1 / N` into the shared volume, and the
/// merge Job reads the same volume and output root.
#[test]
fn kubernetes_indexed_job_carries_the_shard_command() {
    let job = manifest("indexed-job.yaml");
    assert_eq!(job["kind"], "Job");
    let spec = &job["spec"];
    assert_eq!(spec["completionMode"], "Indexed");
    let n = spec["completions"].as_i64().expect("completions");
    assert!(n >= 1 && spec["parallelism"].as_i64().unwrap() <= n);
    let pod = &spec["template"]["spec"];
    assert_eq!(pod["restartPolicy"], "Never");
    let c = &pod["containers"][0];
    let cmd = c["args"][0].as_str().expect("shard command");
    assert!(
        cmd.contains(&format!("--shard $((JOB_COMPLETION_INDEX + 1))/{n}")),
        "{cmd}"
    );
    assert!(cmd.contains("--out /data/out/shard-$((JOB_COMPLETION_INDEX + 1))"));
    let mount = &c["volumeMounts"][0];
    assert_eq!(mount["mountPath"], "/data");
    let claim = &pod["volumes"][0]["persistentVolumeClaim"]["claimName"];

    let merge = manifest("merge-job.yaml");
    let mpod = &merge["spec"]["template"]["spec"];
    let mcmd = mpod["containers"][0]["args"][0].as_str().unwrap();
    assert!(
        mcmd.contains("sweep merge") && mcmd.contains("/data/out/shard-*/"),
        "{mcmd}"
    );
    assert_eq!(
        &mpod["volumes"][0]["persistentVolumeClaim"]["claimName"],
        claim
    );
    assert_eq!(
        mpod["containers"][0]["volumeMounts"][0]["mountPath"],
        "/data"
    );
}

/// Without N or OUT the Slurm scripts stop at once with a message naming the parameter.
#[test]
fn slurm_scripts_refuse_to_start_without_their_parameters() {
    for script in ["deploy/slurm/submit.sh", "deploy/slurm/sweep-array.sbatch"] {
        let o = Command::new("bash")
            .arg(repo(script))
            .env_remove("N")
            .env_remove("OUT")
            .output()
            .unwrap();
        assert!(!o.status.success(), "{script}");
        let e = String::from_utf8_lossy(&o.stderr);
        assert!(e.contains("set N"), "{script}: {e}");
    }
    let o = Command::new("bash")
        .arg(repo("deploy/slurm/submit.sh"))
        .env("N", "4")
        .env("OUT", "/tmp/never")
        .env("SWEEP", "/nonexistent/sweep")
        .output()
        .unwrap();
    assert_eq!(o.status.code(), Some(2));
    assert!(String::from_utf8_lossy(&o.stderr).contains("SWEEP"));
}
