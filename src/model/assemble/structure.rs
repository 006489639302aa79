//! The structural part of the plant: beam FE at the plant's tip mass, the fixed Ritz basis of
//! clamped modes at the basis tip mass (`reference-model/NOTE.md` §3), the rigid-body embedding of
//! heave and pitch about the nominal CG, the fuselage group (NOTE.md §1.9), and the reduced mass
//! and stiffness matrices.

use super::geometry::{neutral_point, AeroGeometry};
use super::BuildOptions;
use crate::lti::Mat;
use crate::model::description::{Aircraft, Configuration};
use crate::model::fe::{self, BeamFe};
use crate::model::ModelError;

/// Sum of the vertical-translation mass of the FE model (all lumped and tip masses included) [kg].
fn translational_mass(fe: &BeamFe) -> f64 {
    let mut s = 0.0;
    for i in 0..fe.nn {
        for j in 0..fe.nn {
            s += fe.m[(3 * i, 3 * j)];
        }
    }
    s
}

/// Structural part: FE, Ritz basis, rigid embedding, reduced mass/stiffness, fuselage group.
pub(crate) struct Structural {
    pub fe: BeamFe,
    /// d = T xi (nd x n_xi).
    pub t: Mat,
    pub mq: Mat,
    pub kq: Mat,
    pub n_rigid: usize,
    pub basis_omega: Vec<f64>,
    pub x_ref: f64,
    pub x_fus: f64,
    pub half_mass: f64,
    pub x_np: f64,
    pub cla: f64,
}

pub(crate) fn structural(
    ac: &Aircraft,
    geom: &AeroGeometry,
    tip_mass_kg: f64,
    opts: &BuildOptions,
) -> Result<Structural, ModelError> {
    let d = ac.description();
    ac.check_tip_mass(tip_mass_kg)?;
    let w = &d.wing;
    let off = d.tip_mass.chordwise_offset_m;
    let fe = fe::build(w, tip_mass_kg, off);
    let basis_mass = opts.ritz_basis_tip_mass_kg.unwrap_or(d.tip_mass.basis_kg);
    if !(basis_mass.is_finite() && basis_mass >= 0.0) {
        return Err(ModelError::BadArgument {
            name: "ritz_basis_tip_mass_kg",
            message: format!("must be a finite non-negative mass, got {basis_mass}"),
        });
    }
    let n_modes = opts.ritz_modes.unwrap_or(d.structure.ritz_modes);
    let nd = 3 * fe.nn;
    if n_modes == 0 || n_modes > nd - 3 {
        return Err(ModelError::BadArgument {
            name: "ritz_modes",
            message: format!("must lie in 1..={}, got {n_modes}", nd - 3),
        });
    }
    let fe_b = fe::build(w, basis_mass, off);
    let (basis_omega, phi) = fe::clamped_modes(&fe_b, n_modes)?;
    let free = fe::free_dofs(fe.nn);
    let (n_rigid, x_np, cla) = match d.configuration {
        Configuration::FreeFlying => {
            let (x_np, cla) = neutral_point(geom);
            (2, x_np, cla)
        }
        Configuration::ClampedWing => (0, f64::NAN, f64::NAN),
    };
    let nxi = n_rigid + n_modes;
    let mut t = Mat::zeros(nd, nxi);
    for (r, &dof) in free.iter().enumerate() {
        for k in 0..n_modes {
            t[(dof, n_rigid + k)] = phi[(r, k)];
        }
    }
    let (mut x_ref, mut x_fus, mut half_mass) = (f64::NAN, f64::NAN, translational_mass(&fe));
    let mut fus_block = None;
    if let (Configuration::FreeFlying, Some(f)) = (d.configuration, &d.fuselage) {
        x_ref = x_np - f.static_margin * f.reference_chord_m;
        for i in 0..fe.nn {
            t[(3 * i, 0)] = 1.0;
            t[(3 * i, 1)] = -(w.x_ea_m[i] - x_ref);
            t[(3 * i + 2, 1)] = 1.0;
        }
        let m_wing0 = translational_mass(&fe::build(w, 0.0, off));
        let m_fus = f.total_mass_kg - 2.0 * m_wing0;
        if m_fus <= 0.0 {
            return Err(ModelError::Invalid {
                field: "fuselage.total_mass_kg".into(),
                message: format!(
                    "must exceed the mass of both wings ({:.3} kg), got {} kg",
                    2.0 * m_wing0,
                    f.total_mass_kg
                ),
            });
        }
        let mh = 0.5 * m_fus;
        // Fuselage group placed so that it and the nominal wing's nodal translational masses have
        // their centroid at x_ref (NOTE.md §1.9; the prototype's definition).
        let fe_nom = fe::build(w, d.tip_mass.basis_kg, off);
        let mw_nom = translational_mass(&fe_nom);
        let mut xw = 0.0;
        for i in 0..fe.nn {
            let row: f64 = (0..fe.nn).map(|j| fe_nom.m[(3 * i, 3 * j)]).sum();
            xw += row * w.x_ea_m[i];
        }
        xw /= mw_nom;
        x_fus = ((mh + mw_nom) * x_ref - mw_nom * xw) / mh;
        let ih = mh * f.pitch_radius_of_gyration_m.powi(2);
        let dxf = x_fus - x_ref;
        fus_block = Some([[mh, -mh * dxf], [-mh * dxf, mh * dxf * dxf + ih]]);
        half_mass += mh;
    }
    let mut mq = t.transpose() * &fe.m * &t;
    let mut kq = t.transpose() * &fe.k * &t;
    if let Some(b) = fus_block {
        for i in 0..2 {
            for j in 0..2 {
                mq[(i, j)] += b[i][j];
            }
        }
    }
    // K_FE T_r = 0 exactly for the rigid embedding (tested in fe.rs): zero the round-off.
    for r in 0..n_rigid {
        for j in 0..nxi {
            kq[(r, j)] = 0.0;
            kq[(j, r)] = 0.0;
        }
    }
    let mq = (&mq + mq.transpose()) * 0.5;
    let kq = (&kq + kq.transpose()) * 0.5;
    Ok(Structural {
        fe,
        t,
        mq,
        kq,
        n_rigid,
        basis_omega,
        x_ref,
        x_fus,
        half_mass,
        x_np,
        cla,
    })
}
