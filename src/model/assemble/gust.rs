//! Gust zones: the reference zone 1 (the alpha vane, no strip) and the strips grouped by the
//! chordwise position of their quarter chord into wing and tail zones, each zone seeing the gust
//! delayed by the Padé(2) cascade of the travel times between successive zones, which gives the
//! zone gust signals `w_z = Cz[z] x + Dz[z] w_gust`.

use super::layout::StateLayout;
use super::{Ctx, StateMatrices};
use crate::model::aero::pade2;
use crate::model::ModelError;
use nalgebra::DVector;

/// Strips grouped into gust zones.
pub(super) struct GustZones {
    /// Zone of each strip (index into `zone_x`).
    pub(super) zone_of_strip: Vec<usize>,
    /// x of the gust zones, zone 1 (the reference) first [m].
    pub(super) zone_x: Vec<f64>,
}

/// The zones; an error unless they follow each other downstream.
pub(super) fn gust_zones(cx: &Ctx) -> Result<GustZones, ModelError> {
    let Ctx {
        d, geom, ne, ns, ..
    } = *cx;
    // ---- gust zones ----
    let bins = |xs: &[f64], nb: usize| -> Vec<usize> {
        let lo = xs.iter().cloned().fold(f64::INFINITY, f64::min) - 1e-9;
        let hi = xs.iter().cloned().fold(f64::NEG_INFINITY, f64::max) + 1e-9;
        xs.iter()
            .map(|&x| (((x - lo) / (hi - lo) * nb as f64).floor() as usize).min(nb - 1))
            .collect()
    };
    let mut zone_of_strip = vec![0usize; ns];
    let mut zone_x = vec![d.gust.zone1_x_m];
    {
        let mut assign = |idx: std::ops::Range<usize>, nb: usize| {
            if idx.is_empty() {
                return;
            }
            let xs: Vec<f64> = idx.clone().map(|j| geom.x_qc[j]).collect();
            let b = bins(&xs, nb);
            for bin in 0..nb {
                let members: Vec<usize> = (0..xs.len()).filter(|&k| b[k] == bin).collect();
                if members.is_empty() {
                    continue;
                }
                let z = zone_x.len();
                zone_x.push(members.iter().map(|&k| xs[k]).sum::<f64>() / members.len() as f64);
                for &k in &members {
                    zone_of_strip[idx.start + k] = z;
                }
            }
        };
        assign(0..ne, d.gust.wing_zones);
        assign(ne..ns, d.gust.tail_zones);
    }
    let nz = zone_x.len();
    for z in 1..nz {
        if zone_x[z] <= zone_x[z - 1] {
            let field = if z == 1 { "gust.zone1_x_m" } else { "gust" };
            return Err(ModelError::Invalid {
                field: field.into(),
                message: format!(
                    "gust zones must follow each other downstream, but zone {} (x = {:.4} m) is not aft of zone {} (x = {:.4} m){}",
                    z + 1,
                    zone_x[z],
                    z,
                    zone_x[z - 1],
                    if z == 1 { "; zone 1 must lie upstream of every lifting strip" } else { "" }
                ),
            });
        }
    }
    Ok(GustZones {
        zone_of_strip,
        zone_x,
    })
}

/// Zone gust signals `w_z = Cz[z] x + Dz[z] w_gust`.
pub(super) struct ZoneSignals {
    /// `Cz[z]` (one row of n).
    pub(super) cz: Vec<DVector<f64>>,
    /// `Dz[z]`.
    pub(super) dz: Vec<f64>,
}

/// The Padé(2) cascade rows of `A` and `B`, and the zone signals.
pub(super) fn pade_cascade(
    cx: &Ctx,
    zones: &GustZones,
    lay: &StateLayout,
    sm: &mut StateMatrices,
) -> ZoneSignals {
    let u0 = cx.u0;
    let zone_x = &zones.zone_x;
    let nz = zone_x.len();
    let (n, ig, pade) = (lay.n, lay.ig, &lay.pade);
    let StateMatrices { a, b } = sm;
    // ---- Padé cascade: zone signals w_z = Cz[z] x + Dz[z] w_gust ----
    let mut cz: Vec<DVector<f64>> = vec![DVector::<f64>::zeros(n)];
    let mut dz: Vec<f64> = vec![1.0];
    for z in 1..nz {
        let (a0, a1) = pade2((zone_x[z] - zone_x[z - 1]) / u0);
        let [s1i, s2i] = pade[z];
        a[(s1i, s2i)] = 1.0;
        a[(s2i, s1i)] = -a0;
        a[(s2i, s2i)] = -a1;
        for j in 0..n {
            a[(s2i, j)] += cz[z - 1][j];
        }
        b[(s2i, ig)] += dz[z - 1];
        let mut c = cz[z - 1].clone();
        c[s2i] += -2.0 * a1;
        cz.push(c);
        dz.push(dz[z - 1]);
    }
    ZoneSignals { cz, dz }
}
