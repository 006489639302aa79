//! The weight of the relative load objective (`[relative]` of the specification): a stable,
//! minimum-phase `W_R` with `|W_R(jw)|^-2 = |G(jw)|^2 + floor_low^2 + floor_high^2 |HP(jw)|^2`,
//! so that `||W_R G_CL||inf <= ratio` says `|G_CL| <= ratio sqrt(|G_OL|^2 + floor^2)` at every
//! frequency.
//!
//! Why this form: a bound on `|G_CL - G_OL|` against the WRBM *peak* lets the closed loop double
//! the load where the open loop is small (at 1 rad/s the open loop is 5 % of its peak), and a
//! filter added after the design cannot shape the whole band. Dividing by the open loop's own
//! magnitude makes the bound relative at each frequency; the floor keeps the weight finite where
//! the free aircraft's open loop tends to zero (below the phugoid) and, through the high-pass,
//! leaves the band above the flexible modes to objectives 1 and 3, where the open loop has
//! antiresonances and an absolute bound is what matters for the loads.
//!
//! Construction (spectral factorisation, e.g. B. D. O. Anderson and J. B. Moore, *Optimal
//! Filtering*, 1979, §9.3): the density `Phi = [G E][G E]~ + floor_low^2` of the system
//! `x' = A x + B w`, `y = C x + D w` (G and `E = floor_high HP` side by side) has the stable,
//! minimum-phase factor `H = (1 + C (sI - A)^-1 L) sqrt(R)` with `R = D D^T + floor_low^2`,
//! `L = (P C^T + B D^T) / R` and `P` the stabilising solution of the filter Riccati equation
//! `A P + P A^T + B B^T - (P C^T + B D^T) R^-1 (P C^T + B D^T)^T = 0` (the innovations model of a
//! Kalman filter). Its inverse `W_R = (1 - C (sI - A + L C)^-1 L) / sqrt(R)` is stable because
//! `A - L C` is.

use crate::lti::riccati::care;
use crate::lti::{Continuous, LtiError, Mat, StateSpace};

/// The weight `W_R` from a stable SISO open loop `g` (normalised units) and the floors.
pub fn relative_weight(
    g: &StateSpace<Continuous>,
    floor_low: f64,
    floor_high: f64,
    corner_rad_s: f64,
) -> Result<StateSpace<Continuous>, LtiError> {
    if g.n_inputs() != 1 || g.n_outputs() != 1 {
        return Err(LtiError::Precondition(format!(
            "relative weight: the open loop must be SISO, got {} x {}",
            g.n_outputs(),
            g.n_inputs()
        )));
    }
    if !g.is_stable() {
        return Err(LtiError::Precondition(
            "relative weight: the reduced open loop is not stable".into(),
        ));
    }
    let (ag, bg, cg, dg) = g.clone().into_matrices();
    let ng = ag.nrows();
    let n = ng + 2;
    let w = corner_rad_s;
    let s2 = std::f64::consts::SQRT_2;
    // [G E]: E = floor_high s^2 / (s^2 + sqrt2 w s + w^2) = floor_high (1 + [-w^2, -sqrt2 w] x_e).
    let mut a = Mat::zeros(n, n);
    a.view_mut((0, 0), (ng, ng)).copy_from(&ag);
    a[(ng, ng + 1)] = 1.0;
    a[(ng + 1, ng)] = -w * w;
    a[(ng + 1, ng + 1)] = -s2 * w;
    let mut b = Mat::zeros(n, 2);
    b.view_mut((0, 0), (ng, 1)).copy_from(&bg);
    b[(ng + 1, 1)] = 1.0;
    let mut c = Mat::zeros(1, n);
    c.view_mut((0, 0), (1, ng)).copy_from(&cg);
    c[(0, ng)] = -floor_high * w * w;
    c[(0, ng + 1)] = -floor_high * s2 * w;
    let d = Mat::from_row_slice(1, 2, &[dg[(0, 0)], floor_high]);
    let r = (&d * d.transpose())[(0, 0)] + floor_low * floor_low;
    let s = &b * d.transpose();
    // A~ = A - S R^-1 C, Q~ = B B^T - S R^-1 S^T; A~ P + P A~^T - P C^T R^-1 C P + Q~ = 0.
    let at = &a - &s * &c / r;
    let mut q = &b * b.transpose() - &s * s.transpose() / r;
    // Q~ = B (I - D^T R^-1 D) B^T is positive semidefinite; keep it exactly symmetric.
    q = (&q + q.transpose()) * 0.5;
    let p = care(
        &at.transpose(),
        &c.transpose(),
        &q,
        &Mat::from_element(1, 1, r),
    )?;
    let l = (&p * c.transpose() + &s) / r;
    let sr = r.sqrt();
    let aw = &a - &l * &c;
    StateSpace::new(
        aw,
        l,
        -&c / sr,
        Mat::from_element(1, 1, 1.0 / sr),
        Continuous,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    /// `|W_R|^-2` equals the density it factors, `|G|^2 + f_l^2 + f_h^2 |HP|^2`, computed directly
    /// at each frequency; W_R stable (its poles are the factor's zeros).
    #[test]
    fn weight_inverts_the_floored_density() {
        // A lightly damped mode with a zero at the origin (like a free aircraft's gust -> WRBM).
        let (wn, z) = (3.0, 0.05);
        let g = StateSpace::new(
            Mat::from_row_slice(2, 2, &[0.0, 1.0, -wn * wn, -2.0 * z * wn]),
            Mat::from_row_slice(2, 1, &[0.0, 1.0]),
            Mat::from_row_slice(1, 2, &[0.0, 2.0]),
            Mat::zeros(1, 1),
            Continuous,
        )
        .unwrap();
        let (fl, fh, wc) = (0.01, 0.5, 25.0);
        let wr = relative_weight(&g, fl, fh, wc).unwrap();
        assert!(wr.is_stable());
        let grid: Vec<f64> = (0..200)
            .map(|i| 10f64.powf(-2.0 + 5.0 * i as f64 / 199.0))
            .collect();
        let gw = g.freqresp_single(0, 0, &grid);
        let ww = wr.freqresp_single(0, 0, &grid);
        for ((om, gv), wv) in grid.iter().zip(&gw).zip(&ww) {
            let x = om / wc;
            let hp2 = x.powi(4) / (1.0 + x.powi(4));
            let phi = gv.norm_sqr() + fl * fl + fh * fh * hp2;
            let got = 1.0 / wv.norm_sqr();
            assert!(
                (got / phi - 1.0).abs() < 1e-9,
                "w {om}: |W|^-2 {got} vs density {phi}"
            );
        }
    }

    #[test]
    fn refuses_an_unstable_open_loop() {
        let g = StateSpace::new(
            Mat::from_element(1, 1, 1.0),
            Mat::from_element(1, 1, 1.0),
            Mat::from_element(1, 1, 1.0),
            Mat::zeros(1, 1),
            Continuous,
        )
        .unwrap();
        assert!(relative_weight(&g, 0.01, 0.5, 25.0).is_err());
    }
}
