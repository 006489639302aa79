//! Strip geometry and steady aerodynamics of the wing and the tail (independent of airspeed and tip
//! mass): one strip per wing element, the tail's strips, the lift effectiveness E of the
//! Weissinger vortex lattice (or plain strip theory), the downwash gradient at the tail, and the
//! rigid neutral point.

use crate::lti::Mat;
use crate::model::aero::Lattice;
use crate::model::description::{AircraftDescription, LiftModel};
use crate::model::ModelError;
use nalgebra::DVector;
use std::f64::consts::PI;

/// Strip geometry and steady aerodynamics (independent of airspeed and tip mass).
pub(crate) struct AeroGeometry {
    /// Wing strips (one per element).
    pub n_wing: usize,
    /// Tail strips.
    pub n_tail: usize,
    /// Strip mid-span y [m] (tail: projected).
    pub y_mid: Vec<f64>,
    /// Strip chord [m].
    pub chord: Vec<f64>,
    /// Strip width [m].
    pub width: Vec<f64>,
    /// x of the axis the strip kinematics refer to (wing: elastic axis; tail: quarter chord) [m].
    pub x_ea: Vec<f64>,
    /// x of the quarter-chord point [m].
    pub x_qc: Vec<f64>,
    /// x of the three-quarter-chord point [m].
    pub x_34: Vec<f64>,
    /// x of the mid-chord point [m].
    pub x_mc: Vec<f64>,
    /// Lift effectiveness, block diagonal wing/tail (tail includes cos Gamma_V) [1/rad].
    pub e: Mat,
    /// d eps / d alpha at each tail strip [-].
    pub deda: Vec<f64>,
    /// cos of the tail dihedral.
    pub cos_dihedral: f64,
    /// Wing reference area of the whole aircraft (both sides) [m^2].
    pub wing_area: f64,
}

pub(super) fn aero_geometry(d: &AircraftDescription) -> Result<AeroGeometry, ModelError> {
    let w = &d.wing;
    let ne = w.y_m.len() - 1;
    let mid = |v: &[f64], e: usize| 0.5 * (v[e] + v[e + 1]);
    let (mut y_mid, mut chord, mut width, mut x_ea, mut x_qc, mut x_34, mut x_mc) =
        (vec![], vec![], vec![], vec![], vec![], vec![], vec![]);
    for e in 0..ne {
        let c = mid(&w.chord_m, e);
        let xle = mid(&w.x_le_m, e);
        y_mid.push(mid(&w.y_m, e));
        chord.push(c);
        width.push(w.y_m[e + 1] - w.y_m[e]);
        x_ea.push(mid(&w.x_ea_m, e));
        x_qc.push(xle + 0.25 * c);
        x_34.push(xle + 0.75 * c);
        x_mc.push(xle + 0.5 * c);
    }
    let wing_lattice = Lattice {
        y_edges: w.y_m.clone(),
        x_qc_edges: (0..=ne)
            .map(|i| w.x_le_m[i] + 0.25 * w.chord_m[i])
            .collect(),
        control: (0..ne).map(|e| (x_34[e], y_mid[e])).collect(),
        chord: chord.clone(),
    };
    let strip_e = |n: usize| Mat::identity(n, n) * (2.0 * PI);
    let e_w = match d.aero.lift_model {
        LiftModel::VortexLattice => wing_lattice.lift_effectiveness().ok_or_else(|| {
            ModelError::Numerical("wing vortex-lattice influence matrix is singular".into())
        })?,
        LiftModel::Strip => strip_e(ne),
    };
    let wing_area = 2.0 * (0..ne).map(|e| chord[e] * width[e]).sum::<f64>();
    let (mut n_tail, mut deda, mut e_t, mut cos_dihedral) = (0, vec![], Mat::zeros(0, 0), 1.0);
    if let Some(t) = &d.tail {
        let nt = t.strips;
        n_tail = nt;
        let s = t.projected_semispan_m;
        let yb: Vec<f64> = (0..=nt).map(|i| s * i as f64 / nt as f64).collect();
        let cb: Vec<f64> = yb
            .iter()
            .map(|&y| t.root_chord_m + (t.tip_chord_m - t.root_chord_m) * y / s)
            .collect();
        let xb: Vec<f64> = yb
            .iter()
            .map(|&y| t.root_le_x_m + y * t.le_sweep_deg.to_radians().tan())
            .collect();
        let mut control = vec![];
        let mut tchord = vec![];
        for i in 0..nt {
            let (c, xle, ym) = (
                0.5 * (cb[i] + cb[i + 1]),
                0.5 * (xb[i] + xb[i + 1]),
                0.5 * (yb[i] + yb[i + 1]),
            );
            y_mid.push(ym);
            chord.push(c);
            tchord.push(c);
            width.push(yb[i + 1] - yb[i]);
            // The rigid tail's kinematics refer to its quarter-chord line.
            x_ea.push(xle + 0.25 * c);
            x_qc.push(xle + 0.25 * c);
            x_34.push(xle + 0.75 * c);
            x_mc.push(xle + 0.5 * c);
            control.push((xle + 0.75 * c, ym));
        }
        cos_dihedral = t.dihedral_deg.to_radians().cos();
        let tail_lattice = Lattice {
            y_edges: yb.clone(),
            x_qc_edges: (0..=nt).map(|i| xb[i] + 0.25 * cb[i]).collect(),
            control,
            chord: tchord,
        };
        e_t = match d.aero.lift_model {
            LiftModel::VortexLattice => tail_lattice.lift_effectiveness().ok_or_else(|| {
                ModelError::Numerical("tail vortex-lattice influence matrix is singular".into())
            })?,
            LiftModel::Strip => strip_e(nt),
        } * cos_dihedral;
        // Downwash at the tail per unit uniform wing angle of attack: the wing circulation is
        // Gamma_j = U c_j c_l,j / 2 with c_l = E_w 1, and eps = -w / U.
        let cl_unit = &e_w * DVector::from_element(ne, 1.0);
        for i in 0..nt {
            let p = [x_qc[ne + i], y_mid[ne + i], t.downwash_point_height_m];
            let wz: f64 = (0..ne)
                .map(|j| 0.5 * chord[j] * cl_unit[j] * wing_lattice.w_induced(p, j))
                .sum();
            deda.push(-wz);
        }
    }
    let ns = ne + n_tail;
    let mut e = Mat::zeros(ns, ns);
    e.view_mut((0, 0), (ne, ne)).copy_from(&e_w);
    if n_tail > 0 {
        e.view_mut((ne, ne), (n_tail, n_tail)).copy_from(&e_t);
    }
    Ok(AeroGeometry {
        n_wing: ne,
        n_tail,
        y_mid,
        chord,
        width,
        x_ea,
        x_qc,
        x_34,
        x_mc,
        e,
        deda,
        cos_dihedral,
        wing_area,
    })
}

/// Rigid quasi-steady neutral point and lift-curve slope: `(x_np, CL_alpha)`.
pub(super) fn neutral_point(g: &AeroGeometry) -> (f64, f64) {
    let ns = g.n_wing + g.n_tail;
    let mut alpha = DVector::from_element(ns, 1.0);
    for i in 0..g.n_tail {
        alpha[g.n_wing + i] = 1.0 - g.deda[i];
    }
    let cl = &g.e * alpha;
    let (mut lift, mut moment) = (0.0, 0.0);
    for j in 0..ns {
        let l = 2.0 * cl[j] * g.chord[j] * g.width[j];
        lift += l;
        moment -= l * g.x_qc[j];
    }
    (-moment / lift, lift / g.wing_area)
}
