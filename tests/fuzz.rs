//! A fuzz harness on the stable toolchain: byte flips, truncations, insertions and duplicated
//! chunks over the inputs users hand to gustsweep (MAT v5 and v7.3/HDF5 files, an import mapping,
//! a bundle, a scenario file, an aircraft description). For every mutated input the reader returns
//! a value or one clean error (one line, naming the file where it is given one), never a panic, and
//! no call runs past a stated time.
//!
//! The budget is in seconds per target: `GUSTSWEEP_FUZZ_SECONDS` (default 3), the sequence from
//! `GUSTSWEEP_FUZZ_SEED` (default fixed, so CI runs the same inputs each time). A longer run:
//! `GUSTSWEEP_FUZZ_SECONDS=600 GUSTSWEEP_FUZZ_SEED=$RANDOM cargo test --release --test fuzz -- --nocapture`.
//! An input that fails is written to `target/fuzz-failures/` for replay.

mod common;

use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use std::sync::{Arc, Mutex};
use std::time::{Duration, Instant};

/// Longest a single reader call may take on a mutated input (the test profile, a loaded 2-core
/// machine): the unmutated inputs read in milliseconds.
const CALL_LIMIT: Duration = Duration::from_secs(5);

fn root() -> &'static Path {
    Path::new(env!("CARGO_MANIFEST_DIR"))
}

fn budget() -> Duration {
    let s = std::env::var("GUSTSWEEP_FUZZ_SECONDS")
        .ok()
        .and_then(|v| v.parse::<f64>().ok())
        .filter(|s| s.is_finite() && *s > 0.0)
        .unwrap_or(3.0);
    Duration::from_secs_f64(s)
}

fn seed() -> u64 {
    std::env::var("GUSTSWEEP_FUZZ_SEED")
        .ok()
        .and_then(|v| v.parse::<u64>().ok())
        .unwrap_or(0x2545_f491_4f6c_dd1d)
        | 1
}

/// xorshift64: the mutation sequence.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 << 13;
        self.0 ^= self.0 >> 7;
        self.0 ^= self.0 << 17;
        self.0
    }
    fn below(&mut self, n: usize) -> usize {
        if n == 0 {
            0
        } else {
            (self.next() % n as u64) as usize
        }
    }
}

/// One mutation of `base`: flip up to four bytes, truncate, insert random bytes, or duplicate a
/// chunk; for text inputs the inserted bytes are drawn from characters that matter to the format.
fn mutate(base: &[u8], rng: &mut Rng, text: bool) -> Vec<u8> {
    let mut b = base.to_vec();
    match rng.below(4) {
        0 => {
            for _ in 0..=rng.below(4) {
                let k = rng.below(b.len());
                if let Some(x) = b.get_mut(k) {
                    *x ^= (rng.next() >> 32) as u8 | 1;
                }
            }
        }
        1 => b.truncate(rng.below(b.len())),
        2 => {
            const TEXT: &[u8] = b"0123456789.-+eE[]{}=,:\"' \n#abcxyz_\\";
            let k = rng.below(b.len() + 1);
            let n = 1 + rng.below(16);
            let ins: Vec<u8> = (0..n)
                .map(|_| {
                    if text {
                        TEXT[rng.below(TEXT.len())]
                    } else {
                        (rng.next() >> 24) as u8
                    }
                })
                .collect();
            b.splice(k..k, ins);
        }
        _ => {
            let (a, n) = (rng.below(b.len()), 1 + rng.below(64));
            let chunk: Vec<u8> = b[a..(a + n).min(b.len())].to_vec();
            let k = rng.below(b.len() + 1);
            b.splice(k..k, chunk);
        }
    }
    b
}

/// Panics raised in gustsweep's own code (`src/`), caught or not: the HDF5 reader turns a panic of
/// the HDF5 library into a "corrupt file" error (and so does nothing here), but one of ours would be
/// a bug it hides. Panics inside the library are counted apart and not printed.
static OWN_PANICS: Mutex<Vec<String>> = Mutex::new(Vec::new());

fn install_panic_hook() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let default = std::panic::take_hook();
        std::panic::set_hook(Box::new(move |info| {
            let own = info
                .location()
                .is_some_and(|l| l.file().starts_with("src/"));
            if own {
                let at = info
                    .location()
                    .map(|l| format!("{}:{}", l.file(), l.line()));
                OWN_PANICS
                    .lock()
                    .unwrap_or_else(|p| p.into_inner())
                    .push(format!("{} at {}", info, at.unwrap_or_default()));
            }
            if own || !std::thread::current().name().unwrap_or("").is_empty() {
                default(info);
            }
        }));
    });
}

fn own_panics() -> usize {
    OWN_PANICS.lock().unwrap_or_else(|p| p.into_inner()).len()
}

/// Runs `read` on mutations of `base` for the budget in a worker thread. Fails on a panic, on an
/// error message of more than one line (or, with `name`, one that does not name the file), on a
/// call past [`CALL_LIMIT`], and when the worker does not come back (a hang).
fn fuzz(
    target: &str,
    base: Vec<u8>,
    text: bool,
    name: Option<&'static str>,
    read: fn(&[u8]) -> Result<(), String>,
) {
    install_panic_hook();
    let current: Arc<Mutex<Vec<u8>>> = Arc::new(Mutex::new(Vec::new()));
    let cur = Arc::clone(&current);
    let budget = budget();
    let (tx, rx) = std::sync::mpsc::channel();
    let seed = seed()
        ^ target
            .bytes()
            .fold(0u64, |h, c| h.wrapping_mul(31) ^ u64::from(c));
    std::thread::spawn(move || {
        let mut rng = Rng(seed | 1);
        let t0 = Instant::now();
        let mut n = 0usize;
        let mut outcome = Ok(());
        // The unmutated input reads cleanly: the harness exercises the reader, not a broken base.
        if let Err(e) = read(&base) {
            outcome = Err(format!("the unmutated input fails: {e}"));
        }
        while outcome.is_ok() && t0.elapsed() < budget {
            let input = mutate(&base, &mut rng, text);
            *cur.lock().unwrap() = input.clone();
            let t = Instant::now();
            let before = own_panics();
            let r = catch_unwind(AssertUnwindSafe(|| read(&input)));
            let dt = t.elapsed();
            n += 1;
            let caught = own_panics() > before;
            outcome = match r {
                Err(_) => Err("panicked".to_string()),
                Ok(_) if caught => Err(format!(
                    "panicked in gustsweep's code and was caught: {}",
                    OWN_PANICS
                        .lock()
                        .unwrap()
                        .last()
                        .cloned()
                        .unwrap_or_default()
                )),
                Ok(_) if dt > CALL_LIMIT => Err(format!("took {:.1} s", dt.as_secs_f64())),
                Ok(Err(e)) if e.trim().is_empty() || e.trim().contains('\n') => {
                    Err(format!("error not one line: {e:?}"))
                }
                Ok(Err(e)) if name.is_some_and(|f| !e.contains(f)) => {
                    Err(format!("error does not name {}: {e}", name.unwrap_or("")))
                }
                _ => Ok(()),
            };
        }
        let _ = tx.send((outcome, n));
    });
    let (outcome, n) = match rx.recv_timeout(budget + CALL_LIMIT * 2) {
        Ok(v) => v,
        Err(_) => (Err("hung (no return)".to_string()), 0),
    };
    if let Err(why) = outcome {
        let dir = root().join("target/fuzz-failures");
        let _ = std::fs::create_dir_all(&dir);
        let path: PathBuf = dir.join(format!("{target}.bin"));
        let _ = std::fs::write(&path, &*current.lock().unwrap_or_else(|p| p.into_inner()));
        panic!("{target}: {why}; input written to {}", path.display());
    }
    eprintln!("{target}: {n} mutated inputs, each a value or one clean error");
}

fn fixture(name: &str) -> Vec<u8> {
    std::fs::read(root().join("tests/fixtures/import").join(name)).unwrap()
}

fn text(b: &[u8]) -> String {
    String::from_utf8_lossy(b).into_owned()
}

#[test]
fn mat_v5_files() {
    for f in ["misc_v5_plain.mat", "misc_v5_zip.mat", "export300_v5.mat"] {
        fuzz(f, fixture(f), false, Some("fuzz.mat"), |b| {
            gustsweep::import::mat5::read(Path::new("fuzz.mat"), b)
                .map(|_| ())
                .map_err(|e| e.to_string())
        });
    }
}

#[test]
fn mat_v73_hdf5_files() {
    fuzz(
        "misc_v73.mat",
        fixture("misc_v73.mat"),
        false,
        Some("fuzz.mat"),
        |b| {
            gustsweep::import::h5::read(Path::new("fuzz.mat"), b.to_vec(), true)
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );
}

#[test]
fn import_mapping() {
    fuzz(
        "mapping",
        fixture("export300_v5.toml"),
        true,
        Some("fuzz.toml"),
        |b| {
            gustsweep::import::mapping::Mapping::from_toml_str(&text(b), Path::new("fuzz.toml"))
                .map(|_| ())
                .map_err(|e| e.to_string())
        },
    );
}

#[test]
fn bundle_json() {
    // A small bundle: the 300 g export fixture (the reference bundle is a megabyte).
    fuzz("bundle", fixture("export300.json"), true, None, |b| {
        gustsweep::bundle::Bundle::from_json_str(&text(b))
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
}

#[test]
fn scenario_file() {
    let base = std::fs::read(root().join("scenarios/paper.toml")).unwrap();
    fuzz("scenario", base, true, Some("fuzz.toml"), |b| {
        gustsweep::scenario::SweepFile::from_toml_str(&text(b), Path::new("fuzz.toml"))
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
}

#[test]
fn aircraft_description() {
    let base = std::fs::read(root().join("models/flexop.toml")).unwrap();
    // Parse errors name the text's origin; validation errors name the field (the CLI adds the file).
    fuzz("aircraft", base, true, None, |b| {
        gustsweep::model::Aircraft::from_toml_str(&text(b), "fuzz.toml")
            .map(|_| ())
            .map_err(|e| e.to_string())
    });
}

/// Two shards of a small run written by the engine, the second one's files then mutated.
fn shard_dirs() -> &'static (PathBuf, PathBuf, Vec<u8>, Vec<u8>) {
    static DIRS: std::sync::OnceLock<(PathBuf, PathBuf, Vec<u8>, Vec<u8>)> =
        std::sync::OnceLock::new();
    DIRS.get_or_init(|| {
        let tmp = std::env::temp_dir().join(format!("gustsweep-fuzz-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&tmp);
        std::fs::create_dir_all(&tmp).unwrap();
        for k in 1..=2 {
            let (shard, out) = (format!("{k}/2"), format!("s{k}"));
            let args = [
                &[
                    "--hgust",
                    "6,10",
                    "--cases",
                    "450g,150g",
                    "--shard",
                    &shard,
                    "--out",
                    &out,
                ],
                common::bin::SHORT_RUN,
            ]
            .concat();
            let o = common::bin::sweep(&args, &tmp);
            assert!(o.status.success(), "{}", String::from_utf8_lossy(&o.stderr));
        }
        let fuzz = tmp.join("fuzzshard");
        std::fs::create_dir_all(&fuzz).unwrap();
        for f in ["envelope.csv", "envelope.svg"] {
            std::fs::copy(tmp.join("s2").join(f), fuzz.join(f)).unwrap();
        }
        let csv = std::fs::read(tmp.join("s2/scenarios.csv")).unwrap();
        let json = std::fs::read(tmp.join("s2/run.json")).unwrap();
        (tmp.join("s1"), fuzz, csv, json)
    })
}

fn merge_with(csv: &[u8], json: &[u8]) -> Result<(), String> {
    let (good, fuzz, _, _) = shard_dirs();
    std::fs::write(fuzz.join("scenarios.csv"), csv).unwrap();
    std::fs::write(fuzz.join("run.json"), json).unwrap();
    let set = [good.clone(), fuzz.clone()];
    let _ = gustsweep::report::check_shard_set(&set).map_err(|e| e.to_string())?;
    gustsweep::report::merge(&set)
        .map(|_| ())
        .map_err(|e| e.to_string())
}

#[test]
fn merge_shard_directories() {
    let (_, _, csv, json) = shard_dirs();
    fuzz("shard scenarios.csv", csv.clone(), true, None, |b| {
        merge_with(b, &shard_dirs().3)
    });
    fuzz("shard run.json", json.clone(), true, None, |b| {
        merge_with(&shard_dirs().2, b)
    });
    let _ = std::fs::remove_dir_all(shard_dirs().0.parent().unwrap());
}
