//! The environment axes of a sweep (issue 14): sensor-noise factors, continuous von Kármán
//! turbulence (intensity, scale length) and the number of realisations, with their command-line
//! grammar and the noise-level file.
//!
//! - `--noise typical|none|<factor>x|FILE[,...]`: factors on the sensor-noise levels (`typical` =
//!   `1x`, `none` = `0x`); a FILE (TOML: `bandwidth_hz = 0`, `[std] theta = 1e-3, ...`) replaces the
//!   typical levels ([`crate::signals::TYPICAL_SENSOR_NOISE_STD`]) and counts as `1x`.
//! - `--turbulence sigma=S[;S..][,L=L[;L..]]`: von Kármán vertical turbulence, sigma [m/s], scale
//!   length L [m] (default 762 m, CS-25 AMC 25.341(b)); `none`.
//! - `--seeds N`: N realisations (seeds 1..=N) of every scenario with noise or turbulence.

use super::error::{field_err, parse_err, ScenarioError};
use crate::engine::SensorNoise;
use serde::Deserialize;
use std::collections::BTreeMap;
use std::path::Path;

/// The CS-25 continuous-turbulence scale length L = 2,500 ft = 762 m (AMC 25.341(b)).
pub const DEFAULT_SCALE_LENGTH_M: f64 = 762.0;

/// Accepted turbulence scale lengths L [m]: the filter's poles lie at U/L, so a far shorter L
/// (1e-300 m) makes them too fast for its real Schur form and a far longer one (1e300 m) puts
/// them at 0, where its Lyapunov equation is singular; atmospheric scale lengths lie well
/// inside (CS-25: 762 m).
pub const SCALE_LENGTH_RANGE_M: (f64, f64) = (1.0, 1e5);

/// The problem with a turbulence intensity sigma [m/s] and scale length L [m], if any.
fn turbulence_problem(sigma: f64, l: f64) -> Option<String> {
    use crate::format::num;
    let (lo, hi) = SCALE_LENGTH_RANGE_M;
    if !(sigma.is_finite() && sigma >= 0.0) {
        return Some(format!("sigma must be >= 0 m/s, got {}", num(sigma)));
    }
    if sigma > super::axes::MAX_GUST_MPS {
        return Some(format!(
            "sigma must be at most {} m/s, got {}",
            super::axes::MAX_GUST_MPS,
            num(sigma)
        ));
    }
    if !(l.is_finite() && (lo..=hi).contains(&l)) {
        return Some(format!(
            "scale length L must lie in {lo}..={hi} m, got {}",
            num(l)
        ));
    }
    None
}

/// Noise, turbulence and realisations of a sweep.
#[derive(Clone, Debug, PartialEq)]
pub struct Environment {
    /// Sensor-noise factors (an axis; `[0]`: no noise).
    pub noise_factors: Vec<f64>,
    /// The levels at factor 1, and the band limit.
    pub noise: SensorNoise,
    /// Turbulence (sigma [m/s], L [m]) (an axis; `[(0, L)]`: none).
    pub turbulence: Vec<(f64, f64)>,
    /// Realisations per scenario with noise or turbulence.
    pub seeds: u32,
}

impl Default for Environment {
    /// No noise, no turbulence, one realisation; the typical levels, white.
    fn default() -> Self {
        Environment {
            noise_factors: vec![0.0],
            noise: typical_noise(),
            turbulence: vec![(0.0, DEFAULT_SCALE_LENGTH_M)],
            seeds: 1,
        }
    }
}

/// The environment of one scenario.
#[derive(Copy, Clone, Debug, Default, PartialEq)]
pub struct ScenarioEnv {
    /// Factor on the sensor-noise levels (0: none).
    pub noise_factor: f64,
    /// Turbulence intensity sigma [m/s] (0: none).
    pub turb_sigma_mps: f64,
    /// Turbulence scale length L [m].
    pub turb_scale_m: f64,
    /// Seed of the realisation (0 without noise and turbulence).
    pub seed: u32,
}

impl ScenarioEnv {
    /// True with neither noise nor turbulence.
    pub fn is_quiet(&self) -> bool {
        self.noise_factor == 0.0 && self.turb_sigma_mps == 0.0
    }
    /// A label for grouping and hashing: empty when quiet, else e.g. `noise=0.1x turb=1.5@762`.
    pub fn label(&self) -> String {
        let mut parts = Vec::new();
        if self.noise_factor != 0.0 {
            parts.push(format!("noise={}x", self.noise_factor));
        }
        if self.turb_sigma_mps != 0.0 {
            parts.push(format!(
                "turb={}@{}",
                self.turb_sigma_mps, self.turb_scale_m
            ));
        }
        parts.join(" ")
    }
}

impl Environment {
    /// True when no noise factor and no turbulence intensity is nonzero.
    pub fn is_quiet(&self) -> bool {
        self.noise_factors.iter().all(|&f| f == 0.0) && !self.is_turbulent()
    }

    /// True when some turbulence intensity is nonzero.
    pub fn is_turbulent(&self) -> bool {
        self.turbulence.iter().any(|&(s, _)| s > 0.0)
    }

    /// The environments of the grid: turbulence outermost, then noise factor, then seed.
    pub fn combinations(&self) -> Vec<ScenarioEnv> {
        let mut out = Vec::new();
        for &(sigma, l) in &self.turbulence {
            for &f in &self.noise_factors {
                let base = ScenarioEnv {
                    noise_factor: f,
                    turb_sigma_mps: sigma,
                    turb_scale_m: l,
                    seed: 0,
                };
                if base.is_quiet() {
                    out.push(base);
                } else {
                    out.extend((1..=self.seeds).map(|seed| ScenarioEnv { seed, ..base }));
                }
            }
        }
        out
    }

    /// Number of [`Environment::combinations`], counted without making them (saturating).
    pub fn n_combinations(&self) -> u128 {
        let mut n = 0u128;
        for &(sigma, _) in &self.turbulence {
            for &f in &self.noise_factors {
                n = n.saturating_add(if f == 0.0 && sigma == 0.0 {
                    1
                } else {
                    u128::from(self.seeds)
                });
            }
        }
        n
    }

    /// Checks the axes; errors name the field.
    pub fn validate(&self) -> Result<(), ScenarioError> {
        if self.seeds == 0 {
            return Err(field_err("seeds", "must be at least 1"));
        }
        for (i, &f) in self.noise_factors.iter().enumerate() {
            if !(f.is_finite() && f >= 0.0) {
                return Err(field_err("noise", format!("factors must be >= 0, got {f}")));
            }
            if self.noise_factors[..i].contains(&f) {
                return Err(field_err("noise", format!("factor {f}x appears twice")));
            }
        }
        for (i, &(s, l)) in self.turbulence.iter().enumerate() {
            if let Some(p) = turbulence_problem(s, l) {
                return Err(field_err("turbulence", p));
            }
            if self.turbulence[..i].contains(&(s, l)) {
                return Err(field_err(
                    "turbulence",
                    format!("sigma={s} L={l} appears twice"),
                ));
            }
        }
        let bw = self.noise.bandwidth_hz;
        if !(bw.is_finite() && bw >= 0.0) {
            return Err(field_err(
                "noise.bandwidth_hz",
                format!("must be >= 0 Hz, got {bw}"),
            ));
        }
        for (n, s) in &self.noise.std {
            if !(s.is_finite() && *s >= 0.0) {
                return Err(field_err(
                    "noise.std",
                    format!("{n}: a standard deviation must be >= 0, got {s}"),
                ));
            }
        }
        Ok(())
    }
}

/// The typical sensor-noise levels of the reference aircraft's measured outputs, white.
pub fn typical_noise() -> SensorNoise {
    SensorNoise {
        std: crate::signals::TYPICAL_SENSOR_NOISE_STD
            .iter()
            .map(|(n, s)| ((*n).to_string(), *s))
            .collect(),
        bandwidth_hz: 0.0,
    }
}

/// `--noise`: factors, and the level file if one is named (at most one).
pub fn parse_noise(s: &str, what: &str) -> Result<(Vec<f64>, Option<SensorNoise>), ScenarioError> {
    parse_noise_in(s, what, Path::new(""))
}

/// [`parse_noise`] with a level file relative to `dir` (a scenario file's directory).
pub fn parse_noise_in(
    s: &str,
    what: &str,
    dir: &Path,
) -> Result<(Vec<f64>, Option<SensorNoise>), ScenarioError> {
    let mut factors = Vec::new();
    let mut file = None;
    for part in s.split(',').map(str::trim) {
        let f = match part.to_ascii_lowercase().as_str() {
            "" => return Err(parse_err(what, s, "empty item")),
            "typical" => 1.0,
            "none" => 0.0,
            p if p.ends_with('x') && p[..p.len() - 1].parse::<f64>().is_ok() => {
                p[..p.len() - 1].parse::<f64>().expect("checked")
            }
            _ => {
                if file.is_some() {
                    return Err(parse_err(what, s, "at most one noise-level file"));
                }
                file = Some(load_noise_file(&dir.join(part))?);
                1.0
            }
        };
        if !(f.is_finite() && f >= 0.0) {
            return Err(parse_err(what, s, format!("factor {f} must be >= 0")));
        }
        factors.push(f);
    }
    Ok((factors, file))
}

/// `--turbulence sigma=S[;S..][,L=L[;L..]]` or `none`: every (sigma, L) combination.
pub fn parse_turbulence(s: &str, what: &str) -> Result<Vec<(f64, f64)>, ScenarioError> {
    let t = s.trim();
    if t.eq_ignore_ascii_case("none") {
        return Ok(vec![(0.0, DEFAULT_SCALE_LENGTH_M)]);
    }
    let mut sigma: Option<Vec<f64>> = None;
    let mut scale = vec![DEFAULT_SCALE_LENGTH_M];
    for part in t.split(',').map(str::trim) {
        let (k, v) = part.split_once('=').ok_or_else(|| {
            parse_err(
                what,
                s,
                format!("'{part}' is not key=value (sigma=.., L=..)"),
            )
        })?;
        let vals = v
            .split(';')
            .map(|x| {
                x.trim()
                    .parse::<f64>()
                    .map_err(|_| parse_err(what, s, format!("'{}' is not a number", x.trim())))
            })
            .collect::<Result<Vec<f64>, _>>()?;
        match k.trim() {
            "sigma" => sigma = Some(vals),
            "L" | "l" => scale = vals,
            other => {
                return Err(parse_err(
                    what,
                    s,
                    format!("unknown key '{other}' (sigma [m/s], L [m])"),
                ))
            }
        }
    }
    let sigma = sigma.ok_or_else(|| parse_err(what, s, "sigma=.. is required"))?;
    let mut out = Vec::new();
    for &sg in &sigma {
        for &l in &scale {
            if let Some(p) = turbulence_problem(sg, l) {
                return Err(parse_err(what, s, p));
            }
            out.push((sg, l));
        }
    }
    Ok(out)
}

/// `--seeds N`: at least 1.
pub fn parse_seeds(s: &str, what: &str) -> Result<u32, ScenarioError> {
    match s.trim().parse::<u32>() {
        Ok(n) if n >= 1 => Ok(n),
        _ => Err(parse_err(what, s, "must be a whole number >= 1")),
    }
}

#[derive(Deserialize)]
#[serde(deny_unknown_fields)]
struct NoiseFile {
    #[serde(default)]
    bandwidth_hz: f64,
    std: BTreeMap<String, f64>,
}

/// A noise-level file: `bandwidth_hz = <Hz>` (optional, 0 = white) and a table `[std]` of output
/// name = standard deviation (in the output's unit, per simulation sample).
pub fn load_noise_file(path: &Path) -> Result<SensorNoise, ScenarioError> {
    let file_err = |message: String| ScenarioError::NoiseFile {
        path: path.to_path_buf(),
        message,
    };
    let text = std::fs::read_to_string(path).map_err(|source| ScenarioError::NoiseRead {
        path: path.to_path_buf(),
        source,
    })?;
    let f: NoiseFile =
        toml::from_str(&text).map_err(|e| file_err(e.message().trim().replace('\n', " ")))?;
    if !(f.bandwidth_hz.is_finite() && f.bandwidth_hz >= 0.0) {
        return Err(file_err(format!(
            "bandwidth_hz must be >= 0 Hz, got {}",
            f.bandwidth_hz
        )));
    }
    for (n, s) in &f.std {
        if !(s.is_finite() && *s >= 0.0) {
            return Err(file_err(format!(
                "std.{n}: a standard deviation must be >= 0, got {s}"
            )));
        }
    }
    if f.std.is_empty() {
        return Err(file_err("the [std] table is empty".into()));
    }
    Ok(SensorNoise {
        std: f.std.into_iter().collect(),
        bandwidth_hz: f.bandwidth_hz,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn noise_turbulence_and_seed_grammar() {
        let (f, file) = parse_noise("typical, none, 0.1x", "--noise").unwrap();
        assert_eq!((f, file), (vec![1.0, 0.0, 0.1], None));
        for bad in ["-1x", "", "nofile.toml"] {
            assert!(parse_noise(bad, "--noise").is_err(), "{bad}");
        }
        assert_eq!(
            parse_turbulence("sigma=1;2,L=762;100", "--turbulence").unwrap(),
            vec![(1.0, 762.0), (1.0, 100.0), (2.0, 762.0), (2.0, 100.0)]
        );
        assert_eq!(
            parse_turbulence("sigma=1.5", "t").unwrap(),
            vec![(1.5, DEFAULT_SCALE_LENGTH_M)]
        );
        for bad in ["sigma=-1", "sigma=1,L=0", "L=10", "sigma=x", "tau=3"] {
            let e = parse_turbulence(bad, "--turbulence")
                .unwrap_err()
                .to_string();
            assert!(e.starts_with("--turbulence"), "{bad}: {e}");
        }
        assert_eq!(parse_seeds("4", "--seeds").unwrap(), 4);
        assert!(parse_seeds("0", "--seeds").is_err());
    }

    #[test]
    fn quiet_scenarios_run_once_noisy_ones_per_seed() {
        let env = Environment {
            noise_factors: vec![0.0, 1.0],
            seeds: 3,
            ..Environment::default()
        };
        let c = env.combinations();
        assert_eq!(c.len(), 1 + 3);
        assert_eq!((c[0].seed, c[0].is_quiet()), (0, true));
        assert_eq!(c[1..].iter().map(|e| e.seed).collect::<Vec<_>>(), [1, 2, 3]);
        assert_eq!(c[2].label(), "noise=1x");
    }

    #[test]
    fn a_noise_file_with_a_negative_level_is_refused() {
        let d = tempfile::tempdir().unwrap();
        let p = d.path().join("n.toml");
        std::fs::write(&p, "bandwidth_hz = 20\n[std]\ntheta = 1e-3\nq = -1\n").unwrap();
        let e = load_noise_file(&p).unwrap_err().to_string();
        assert!(e.contains("n.toml") && e.contains("std.q"), "{e}");
        std::fs::write(&p, "bandwidth_hz = 20\n[std]\ntheta = 1e-3\n").unwrap();
        let n = load_noise_file(&p).unwrap();
        assert_eq!((n.bandwidth_hz, n.std.len()), (20.0, 1));
        // A scenario file's level file is relative to its directory.
        let (f, levels) = parse_noise_in("0.1x, n.toml", "noise", d.path()).unwrap();
        assert_eq!((f, levels), (vec![0.1, 1.0], Some(n)));
    }
}
