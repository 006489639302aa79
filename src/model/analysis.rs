//! Analyses of a plant: poles, frequency responses (Bode tables, the gust-to-WRBM peak) and
//! 1-cosine gust peak loads, gathered in the serialisable [`ModelSummary`] of `sweep model`.

use super::assemble::{build_plant, Plant, GUST_INPUT};
use super::description::{Aircraft, Configuration};
use super::ModelError;
use crate::gust::one_minus_cos;
use crate::lti::discretize::foh_matrices;
use crate::lti::{Continuous, Mat, StateSpace};
use nalgebra::Complex;
use serde::Serialize;

/// One pole of a system.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct Pole {
    /// Real part [1/s].
    pub re: f64,
    /// Imaginary part [rad/s].
    pub im: f64,
    /// Natural frequency |lambda| [rad/s].
    pub wn_rad_s: f64,
    /// Damping ratio -re / |lambda| [-] (0 for a pole at the origin).
    pub zeta: f64,
}

impl Pole {
    /// From a complex eigenvalue.
    pub fn from_complex(l: Complex<f64>) -> Self {
        let wn = l.norm();
        Self {
            re: l.re,
            im: l.im,
            wn_rad_s: wn,
            zeta: if wn > 0.0 { -l.re / wn } else { 0.0 },
        }
    }
}

/// Peak of a frequency-response magnitude.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FrfPeak {
    /// Frequency of the peak [rad/s].
    pub omega_rad_s: f64,
    /// |wrbm / w_gust| at the peak [N m per m/s].
    pub nm_per_mps: f64,
}

/// Peak incremental WRBM of one 1-cosine gust of unit amplitude.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct GustPeak {
    /// H: gust half-length [m].
    pub hgust_m: f64,
    /// max_t |wrbm(t)| for a 1 m/s gust, open loop [N m per m/s].
    pub peak_nm_per_mps: f64,
}

/// What `sweep model` prints: the plant's size, signals, poles and gust-load figures.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct ModelSummary {
    /// Aircraft name.
    pub name: String,
    /// `free_flying` or `clamped_wing`.
    pub configuration: Configuration,
    /// m_t: tip mass [kg].
    pub tip_mass_kg: f64,
    /// U: airspeed [m/s] (written as `airspeed_m_s`, the name `sweep model --json` has always used).
    #[serde(rename = "airspeed_m_s")]
    pub airspeed_mps: f64,
    /// Number of states.
    pub n_states: usize,
    /// Input names.
    pub inputs: Vec<String>,
    /// Output names.
    pub outputs: Vec<String>,
    /// State names.
    pub states: Vec<String>,
    /// All poles, sorted by natural frequency (conjugate pairs both listed, negative imaginary
    /// part first).
    pub poles: Vec<Pole>,
    /// Peak of |wrbm / w_gust| over 0.1-1000 rad/s.
    pub wrbm_gust_frf_peak: FrfPeak,
    /// Peak WRBM for 1 m/s 1-cosine gusts of half-length 4, 8, 12, 16, 20 m.
    pub wrbm_1cos_peaks: Vec<GustPeak>,
}

/// The gust half-lengths of the summary [m] (the paper's range).
pub const SUMMARY_GUST_HALF_LENGTHS_M: [f64; 5] = [4.0, 8.0, 12.0, 16.0, 20.0];
/// Sample time of the 1-cosine simulations of the summary [s] (exact FOH discretisation; the peak
/// error is < 0.1 % at this step, NOTE.md §6).
pub const SUMMARY_DT_S: f64 = 5e-4;

/// `n` logarithmically spaced frequencies from `lo` to `hi` [rad/s] (inclusive).
pub fn log_grid(lo: f64, hi: f64, n: usize) -> Vec<f64> {
    assert!(
        lo > 0.0 && hi > lo && n >= 2,
        "log_grid: need 0 < lo < hi and n >= 2"
    );
    let (a, b) = (lo.ln(), hi.ln());
    (0..n)
        .map(|i| (a + (b - a) * i as f64 / (n - 1) as f64).exp())
        .collect()
}

/// All poles of a continuous system, sorted by natural frequency then imaginary part.
pub fn poles(sys: &StateSpace<Continuous>) -> Result<Vec<Pole>, ModelError> {
    let mut p: Vec<Pole> = sys
        .try_poles()?
        .into_iter()
        .map(Pole::from_complex)
        .collect();
    p.sort_by(|a, b| {
        a.wn_rad_s
            .total_cmp(&b.wn_rad_s)
            .then(a.im.total_cmp(&b.im))
    });
    Ok(p)
}

/// Frequency response of one input-output pair (by name) at the given frequencies [rad/s].
pub fn frequency_response(
    sys: &StateSpace<Continuous>,
    input: &str,
    output: &str,
    omega_rad_s: &[f64],
) -> Result<Vec<Complex<f64>>, ModelError> {
    let i = sys.input_index(input)?;
    let o = sys.output_index(output)?;
    Ok(sys.freqresp_single(i, o, omega_rad_s))
}

/// Peak of |H(j w)| for one pair: the best point of a 3000-point log grid over `[lo, hi]`
/// [rad/s], refined twice on 201-point linear grids between the neighbours of the best point
/// (final resolution ~1e-7 relative).
pub fn frf_peak(
    sys: &StateSpace<Continuous>,
    input: &str,
    output: &str,
    lo: f64,
    hi: f64,
) -> Result<FrfPeak, ModelError> {
    if !(lo > 0.0 && hi > lo && hi.is_finite()) {
        return Err(ModelError::BadArgument {
            name: "lo/hi",
            message: format!("need 0 < lo < hi, got {lo}, {hi}"),
        });
    }
    let i = sys.input_index(input)?;
    let o = sys.output_index(output)?;
    let best = |grid: &[f64]| -> (usize, f64) {
        let m: Vec<f64> = sys
            .freqresp_single(i, o, grid)
            .iter()
            .map(|h| h.norm())
            .collect();
        let k = (0..m.len())
            .max_by(|&a, &b| m[a].total_cmp(&m[b]))
            .expect("non-empty grid");
        (k, m[k])
    };
    let mut grid = log_grid(lo, hi, 3000);
    let (mut k, mut mag) = best(&grid);
    let mut omega = grid[k];
    for _ in 0..2 {
        let (a, b) = (grid[k.saturating_sub(1)], grid[(k + 1).min(grid.len() - 1)]);
        grid = (0..201).map(|j| a + (b - a) * j as f64 / 200.0).collect();
        let (k2, m2) = best(&grid);
        k = k2;
        if m2 >= mag {
            mag = m2;
            omega = grid[k];
        }
    }
    Ok(FrfPeak {
        omega_rad_s: omega,
        nm_per_mps: mag,
    })
}

/// Open-loop peak |output| for unit-amplitude (1 m/s) 1-cosine gusts on the input `w_gust`, one per
/// half-length, by exact FOH discretisation at `dt_s`. The simulation runs at least 2 s and at
/// least 1.5 s past the end of the longest gust.
pub fn gust_peaks(
    sys: &StateSpace<Continuous>,
    output: &str,
    hgust_m: &[f64],
    airspeed_mps: f64,
    dt_s: f64,
) -> Result<Vec<GustPeak>, ModelError> {
    gust_peaks_window(sys, output, hgust_m, airspeed_mps, dt_s, 1.5, 2.0)
}

/// [`gust_peaks`] over a chosen window: the simulation runs `t_after_s` past the end of the
/// longest gust and at least `t_min_s`.
pub fn gust_peaks_window(
    sys: &StateSpace<Continuous>,
    output: &str,
    hgust_m: &[f64],
    airspeed_mps: f64,
    dt_s: f64,
    t_after_s: f64,
    t_min_s: f64,
) -> Result<Vec<GustPeak>, ModelError> {
    if !(dt_s > 0.0 && dt_s.is_finite()) {
        return Err(ModelError::BadArgument {
            name: "dt_s",
            message: format!("must be positive, got {dt_s}"),
        });
    }
    if let Some(h) = hgust_m.iter().find(|h| !(h.is_finite() && **h > 0.0)) {
        return Err(ModelError::BadArgument {
            name: "hgust_m",
            message: format!("must be positive, got {h}"),
        });
    }
    let ig = sys.input_index(GUST_INPUT)?;
    let io = sys.output_index(output)?;
    let n = sys.n_states();
    let (phi, g1, g2) = foh_matrices(sys.a(), &sys.b().columns(ig, 1).into_owned(), dt_s);
    let c = sys.c().rows(io, 1).into_owned();
    let dd = sys.d()[(io, ig)];
    let hmax = hgust_m.iter().cloned().fold(0.0, f64::max);
    let t_end = (2.0 * hmax / airspeed_mps + t_after_s).max(t_min_s);
    let steps = (t_end / dt_s).ceil() as usize;
    let ng = hgust_m.len();
    let mut x = Mat::zeros(n, ng);
    let mut xn = Mat::zeros(n, ng);
    let mut peak = vec![0.0_f64; ng];
    let wg = |k: usize, j: usize| one_minus_cos(k as f64 * dt_s, hgust_m[j], 1.0, airspeed_mps);
    for k in 0..=steps {
        let y = &c * &x;
        for j in 0..ng {
            peak[j] = peak[j].max((y[(0, j)] + dd * wg(k, j)).abs());
        }
        xn.gemm(1.0, &phi, &x, 0.0);
        for j in 0..ng {
            let (u0, u1) = (wg(k, j), wg(k + 1, j));
            for i in 0..n {
                xn[(i, j)] += g1[(i, 0)] * u0 + g2[(i, 0)] * (u1 - u0);
            }
        }
        std::mem::swap(&mut x, &mut xn);
    }
    Ok(hgust_m
        .iter()
        .zip(peak)
        .map(|(&h, p)| GustPeak {
            hgust_m: h,
            peak_nm_per_mps: p,
        })
        .collect())
}

/// Summary of one plant (see [`ModelSummary`]).
pub fn plant_summary(plant: &Plant) -> Result<ModelSummary, ModelError> {
    let sys = &plant.system;
    Ok(ModelSummary {
        name: plant.info.name.clone(),
        configuration: if sys.output_index("theta").is_ok() {
            Configuration::FreeFlying
        } else {
            Configuration::ClampedWing
        },
        tip_mass_kg: plant.info.tip_mass_kg,
        airspeed_mps: plant.info.airspeed_mps,
        n_states: sys.n_states(),
        inputs: sys.inputs().to_vec(),
        outputs: sys.outputs().to_vec(),
        states: sys.states().to_vec(),
        poles: poles(sys)?,
        wrbm_gust_frf_peak: frf_peak(sys, GUST_INPUT, "wrbm", 0.1, 1000.0)?,
        wrbm_1cos_peaks: gust_peaks(
            sys,
            "wrbm",
            &SUMMARY_GUST_HALF_LENGTHS_M,
            plant.info.airspeed_mps,
            SUMMARY_DT_S,
        )?,
    })
}

/// Builds the plant at `tip_mass_kg` [kg] and summarises it (what `sweep model --json` prints).
pub fn model_summary(ac: &Aircraft, tip_mass_kg: f64) -> Result<ModelSummary, ModelError> {
    plant_summary(&build_plant(ac, tip_mass_kg)?)
}

/// Frequency response of one input-output pair.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BodeColumn {
    /// Input name.
    pub input: String,
    /// Output name.
    pub output: String,
    /// |H| in output units per input unit (e.g. N m per m/s for wrbm / w_gust).
    pub magnitude: Vec<f64>,
    /// arg H, unwrapped along frequency [deg].
    pub phase_deg: Vec<f64>,
}

/// Frequency responses of every input-output pair on one frequency grid.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BodeTable {
    /// Frequencies [rad/s].
    pub omega_rad_s: Vec<f64>,
    /// One column per (output, input) pair, outputs outer, inputs inner.
    pub columns: Vec<BodeColumn>,
}

impl BodeTable {
    /// CSV text: `omega_rad_s` then `mag_<output>_from_<input>` and `phase_deg_<output>_from_<input>`
    /// per pair, one row per frequency.
    pub fn to_csv(&self) -> String {
        let mut s = String::from("omega_rad_s");
        for c in &self.columns {
            s.push_str(&format!(
                ",mag_{o}_from_{i},phase_deg_{o}_from_{i}",
                o = c.output,
                i = c.input
            ));
        }
        s.push('\n');
        for (k, w) in self.omega_rad_s.iter().enumerate() {
            s.push_str(&format!("{w:.9e}"));
            for c in &self.columns {
                s.push_str(&format!(",{:.9e},{:.6}", c.magnitude[k], c.phase_deg[k]));
            }
            s.push('\n');
        }
        s
    }
}

/// Bode table of every input-output pair of `sys` on `omega_rad_s` [rad/s] (ascending).
pub fn bode_table(
    sys: &StateSpace<Continuous>,
    omega_rad_s: &[f64],
) -> Result<BodeTable, ModelError> {
    if let Some(w) = omega_rad_s.iter().find(|w| !(w.is_finite() && **w >= 0.0)) {
        return Err(ModelError::BadArgument {
            name: "omega_rad_s",
            message: format!("frequencies must be >= 0, got {w}"),
        });
    }
    let resp = sys.freqresp(omega_rad_s);
    let mut columns = Vec::new();
    for (o, on) in sys.outputs().iter().enumerate() {
        for (i, inn) in sys.inputs().iter().enumerate() {
            let mut phase = Vec::with_capacity(resp.len());
            let mut prev: Option<f64> = None;
            for h in &resp {
                let mut p = h[(o, i)].arg().to_degrees();
                if let Some(q) = prev {
                    while p - q > 180.0 {
                        p -= 360.0;
                    }
                    while p - q < -180.0 {
                        p += 360.0;
                    }
                }
                prev = Some(p);
                phase.push(p);
            }
            columns.push(BodeColumn {
                input: inn.clone(),
                output: on.clone(),
                magnitude: resp.iter().map(|h| h[(o, i)].norm()).collect(),
                phase_deg: phase,
            });
        }
    }
    Ok(BodeTable {
        omega_rad_s: omega_rad_s.to_vec(),
        columns,
    })
}
