//! The reduced, normalised design model of one case (module header, "Design model") and the
//! channels of objectives 1, 2 and 5 (relative) on it, with the stacked plant of the full-order bound.

use super::relative::relative_weight;
use super::scales::{rows_of, select_rows, Scales, GUST, WRBM};
use super::spec::{GlaSpec, RelativeSpec};
use super::GlaError;
use crate::lti::reduce::{balred, Reduced};
use crate::lti::{Continuous, LtiError, Mat, StateSpace};
use crate::synth::hinfstruct::{Channel, GenPlant};

/// One design case's reduced, normalised design model and its channels.
#[derive(Clone, Debug)]
pub struct DesignModel {
    /// Case label.
    pub label: String,
    /// Channels of objectives 1 and 2, and the relative objective when the spec has one.
    pub channels: Vec<Channel>,
    /// Reduced model order and the a-priori error bound (normalised units).
    pub reduced_order: usize,
    /// Balanced-truncation error bound.
    pub error_bound: f64,
    /// Order of the objective-2 reference `W2 G_OL` and its balanced-truncation error bound
    /// (normalised objective units: 1 = the allowed change).
    pub reference_order: usize,
    /// Its bound.
    pub reference_error_bound: f64,
    /// Objectives 1 and 2 stacked into one plant, `z = [s_1 z_1; z_2]` on the shared gust and
    /// measurements (channel 2's realisation, whose first states are channel 1's): the full-order
    /// problem of [`lower_bound`](super::lower_bound).
    pub stacked: GenPlant,
}

/// The normalised, reduced design model of one case and its channels (objectives 1, 2 and the relative one).
pub fn design_model(
    label: &str,
    plant: &StateSpace<Continuous>,
    sc: &Scales,
    spec: &GlaSpec,
) -> Result<DesignModel, GlaError> {
    let case_err = |reason: String| GlaError::case(label, reason);
    let mut inputs = vec![GUST.to_string()];
    inputs.extend(spec.structure.commands.iter().cloned());
    let p = plant.select_inputs(&inputs)?.select_outputs(&sc.outputs)?;
    let pn = normalise(&p, sc)?;
    let red = balred(&pn, spec.structure.reduced_order)
        .map_err(|e| case_err(format!("model reduction failed: {e}")))?;
    let (a, b, c, d) = red.system.clone().into_matrices();
    let nu = spec.structure.commands.len();
    let nr = a.nrows();
    let bw = b.columns(0, 1).into_owned();
    let bu = b.columns(1, nu).into_owned();
    let dw = d.columns(0, 1).into_owned();
    let du = d.columns(1, nu).into_owned();
    if du.iter().any(|v| *v != 0.0) {
        return Err(case_err(
            "commands have feedthrough to the outputs (D22 != 0); the synthesis needs D22 = 0"
                .into(),
        ));
    }
    let im = rows_of(&sc.outputs, &spec.structure.measurements);
    let iz2 = rows_of(&sc.outputs, &spec.objective2.outputs);
    let iw = rows_of(&sc.outputs, &[WRBM.to_string()]);
    let cm = select_rows(&c, &im);
    let dmw = select_rows(&dw, &im);
    // Objective 1: z = W1 wrbm_n (W1 = 1 / target in normalised units: OL peak = 1 at the scaling case).
    let ch1 = GenPlant::new(
        a.clone(),
        bw.clone(),
        bu.clone(),
        select_rows(&c, &iw),
        cm.clone(),
        select_rows(&dw, &iw),
        Mat::zeros(1, nu),
        dmw.clone(),
        None,
    )
    .map_err(|e| case_err(e.to_string()))?;
    // Objective 2: W2 (G_CL - G_OL) = W2 G_CL - W2 G_OL. States [x_loop, x_w, x_ref]: per output
    // a second-order Butterworth low-pass W(s) = wc^2 / (s^2 + sqrt2 wc s + wc^2) on the loop's
    // e = C_z x_loop + D_zw w: p' = v, v' = -wc^2 p - sqrt2 wc v + wc^2 e; and x_ref a balanced
    // truncation of W2 G_OL computed from the *full-order* plant, so z = p / fraction - y_ref.
    // (A first-order W2 forbade the change of the 16 rad/s WRBM peak that objective 1 asks for: at
    // 16 rad/s it still weighs 0.18 of its DC value; this one 0.016 at corner 2 rad/s, and 0.97 at
    // 1 rad/s.) Until this revision the reference was an exact copy of the reduced loop model:
    // then the design could not see the reduction error, and at order 30 it hid the phugoid's
    // share of gust -> theta (measured: 8 % change on the design model, 20 % on the full plant
    // below 1 rad/s at 300 g). The reference now carries the full plant's low-frequency response,
    // and at a third of the copy's states (W2 G_OL is low-pass).
    let nz = iz2.len();
    let cz = select_rows(&c, &iz2);
    let dzw = select_rows(&dw, &iz2);
    let wc = spec.objective2.corner_rad_s;
    let reference = objective2_reference(&pn, &iz2, spec, &case_err)?;
    let (ar, br, cr, dr) = reference.system.clone().into_matrices();
    let nref = ar.nrows();
    let n2 = nr + 2 * nz + nref;
    let (ow, oref) = (nr, nr + 2 * nz);
    let mut a2 = Mat::zeros(n2, n2);
    a2.view_mut((0, 0), (nr, nr)).copy_from(&a);
    a2.view_mut((oref, oref), (nref, nref)).copy_from(&ar);
    let mut b1 = Mat::zeros(n2, 1);
    b1.view_mut((0, 0), (nr, 1)).copy_from(&bw);
    b1.view_mut((oref, 0), (nref, 1)).copy_from(&br);
    low_pass_rows(&mut a2, &mut b1, ow, &cz, &dzw, wc);
    let mut b2 = Mat::zeros(n2, nu);
    b2.view_mut((0, 0), (nr, nu)).copy_from(&bu);
    let mut c1 = Mat::zeros(nz, n2);
    for (i, f) in spec.objective2.fractions.iter().enumerate() {
        c1[(i, ow + 2 * i)] = 1.0 / f;
    }
    c1.view_mut((0, oref), (nz, nref)).copy_from(&(-cr));
    let d11_2 = -dr;
    let mut c2 = Mat::zeros(cm.nrows(), n2);
    c2.view_mut((0, 0), (cm.nrows(), nr)).copy_from(&cm);
    let ch2 = GenPlant::new(a2, b1, b2, c1, c2, d11_2, Mat::zeros(nz, nu), dmw, None)
        .map_err(|e| case_err(e.to_string()))?;
    let s1 = 1.0 / spec.objective1.wrbm_peak_target;
    let stacked = stacked_plant(&ch1, &ch2, s1);
    let relative = match &spec.relative {
        Some(r) => Some(relative_channel(&pn, &ch1, r, &case_err)?),
        None => None,
    };
    Ok(DesignModel {
        stacked,
        label: label.to_string(),
        channels: [
            Channel {
                name: format!("{label}: W1 G_CL"),
                plant: ch1,
                scale: 1.0 / spec.objective1.wrbm_peak_target,
            },
            Channel {
                name: format!("{label}: W2 (G_CL - G_OL)"),
                plant: ch2,
                scale: 1.0,
            },
        ]
        .into_iter()
        .chain(relative.map(|(plant, ratio)| Channel {
            name: format!("{label}: W_R G_CL"),
            plant,
            scale: 1.0 / ratio,
        }))
        .collect(),
        reduced_order: nr,
        error_bound: red.error_bound,
        reference_order: nref,
        reference_error_bound: reference.error_bound,
    })
}

/// The relative objective's channel: objective 1's loop with `W_R` (from this case's full-order
/// normalised open loop `pn`, gust -> WRBM, reduced to `model_order`) on its WRBM output, and the
/// channel scale `1 / ratio`.
fn relative_channel(
    pn: &StateSpace<Continuous>,
    ch1: &GenPlant,
    r: &RelativeSpec,
    case_err: &dyn Fn(String) -> GlaError,
) -> Result<(GenPlant, f64), GlaError> {
    let g = pn
        .select_inputs(&[GUST.to_string()])?
        .select_outputs(&[WRBM.to_string()])?;
    let gr = balred(&g, r.model_order)
        .map_err(|e| case_err(format!("reduction of the open loop for W_R failed: {e}")))?;
    let w = relative_weight(&gr.system, r.floor_low, r.floor_high, r.floor_corner_rad_s)
        .map_err(|e| case_err(format!("relative weight W_R: {e}")))?;
    let (aw, bw, cw, dw) = w.into_matrices();
    let (n, nw) = (ch1.a.nrows(), aw.nrows());
    let mut a = Mat::zeros(n + nw, n + nw);
    a.view_mut((0, 0), (n, n)).copy_from(&ch1.a);
    a.view_mut((n, n), (nw, nw)).copy_from(&aw);
    a.view_mut((n, 0), (nw, n)).copy_from(&(&bw * &ch1.c1));
    let mut b1 = Mat::zeros(n + nw, ch1.b1.ncols());
    b1.view_mut((0, 0), (n, ch1.b1.ncols())).copy_from(&ch1.b1);
    b1.view_mut((n, 0), (nw, ch1.b1.ncols()))
        .copy_from(&(&bw * &ch1.d11));
    let mut b2 = Mat::zeros(n + nw, ch1.b2.ncols());
    b2.view_mut((0, 0), (n, ch1.b2.ncols())).copy_from(&ch1.b2);
    let mut c1 = Mat::zeros(1, n + nw);
    c1.view_mut((0, 0), (1, n)).copy_from(&(&dw * &ch1.c1));
    c1.view_mut((0, n), (1, nw)).copy_from(&cw);
    let mut c2 = Mat::zeros(ch1.c2.nrows(), n + nw);
    c2.view_mut((0, 0), (ch1.c2.nrows(), n)).copy_from(&ch1.c2);
    let plant = GenPlant::new(
        a,
        b1,
        b2,
        c1,
        c2,
        &dw * &ch1.d11,
        Mat::zeros(1, ch1.b2.ncols()),
        ch1.d21.clone(),
        None,
    )
    .map_err(|e| case_err(e.to_string()))?;
    Ok((plant, r.ratio))
}

/// The case plant normalised: `y_n = y / s_y`, `u = s_u u_n` (gust in m/s).
fn normalise(p: &StateSpace<Continuous>, sc: &Scales) -> Result<StateSpace<Continuous>, LtiError> {
    // Normalise: y_n = y / s_y, u = s_u u_n (gust in m/s).
    let (a, b, c, d) = p.clone().into_matrices();
    let mut b = b;
    let mut d = d;
    for (j, s) in sc.command_scales.iter().enumerate() {
        b.column_mut(1 + j).scale_mut(*s);
        d.column_mut(1 + j).scale_mut(*s);
    }
    let mut c = c;
    for (i, s) in sc.output_scales.iter().enumerate() {
        c.row_mut(i).scale_mut(1.0 / s);
        d.row_mut(i).scale_mut(1.0 / s);
    }
    p.with_matrices(a, b, c, d)
}

/// Objective 2's reference `W2 G_OL` from the full-order normalised plant `pn` (rows `iz2`): per
/// output the second-order Butterworth low-pass divided by its fraction, reduced by balanced
/// truncation to `objective2.reference_order`.
fn objective2_reference(
    pn: &StateSpace<Continuous>,
    iz2: &[usize],
    spec: &GlaSpec,
    case_err: &dyn Fn(String) -> GlaError,
) -> Result<Reduced<Continuous>, GlaError> {
    let nz = iz2.len();
    let wc = spec.objective2.corner_rad_s;
    let (af, bf, cf, df) = pn.clone().into_matrices();
    let nf = af.nrows();
    let czf = select_rows(&cf, iz2);
    let dzf = select_rows(&df.columns(0, 1).into_owned(), iz2);
    let nrf = nf + 2 * nz;
    let mut ar = Mat::zeros(nrf, nrf);
    ar.view_mut((0, 0), (nf, nf)).copy_from(&af);
    let mut br = Mat::zeros(nrf, 1);
    br.view_mut((0, 0), (nf, 1)).copy_from(&bf.columns(0, 1));
    let mut cr = Mat::zeros(nz, nrf);
    low_pass_rows(&mut ar, &mut br, nf, &czf, &dzf, wc);
    for i in 0..nz {
        cr[(i, nf + 2 * i)] = 1.0 / spec.objective2.fractions[i];
    }
    let sys = StateSpace::new(ar, br, cr, Mat::zeros(nz, 1), Continuous)?;
    balred(&sys, spec.objective2.reference_order).map_err(|e| {
        case_err(format!(
            "reduction of the objective-2 reference failed: {e}"
        ))
    })
}

/// Objective 2's weight W2 on each output row i of `cz x + dzw w` (the plant's first
/// `cz.ncols()` states): a second-order Butterworth low-pass with corner `wc`,
/// `p' = v`, `v' = -wc^2 p - sqrt(2) wc v + wc^2 (cz x + dzw w)`, its states (p, v) at rows
/// `offset + 2 i`, `offset + 2 i + 1` of `a` and `b`.
fn low_pass_rows(a: &mut Mat, b: &mut Mat, offset: usize, cz: &Mat, dzw: &Mat, wc: f64) {
    for i in 0..cz.nrows() {
        let (p, v) = (offset + 2 * i, offset + 2 * i + 1);
        a[(p, v)] = 1.0;
        a[(v, p)] = -wc * wc;
        a[(v, v)] = -std::f64::consts::SQRT_2 * wc;
        for j in 0..cz.ncols() {
            a[(v, j)] = wc * wc * cz[(i, j)];
        }
        b[(v, 0)] = wc * wc * dzw[(i, 0)];
    }
}

/// Objectives 1 and 2 stacked into one plant, `z = [s_1 z_1; z_2]`, on channel 2's realisation
/// (whose first states are channel 1's).
fn stacked_plant(ch1: &GenPlant, ch2: &GenPlant, s1: f64) -> GenPlant {
    let stack_rows = |top: &Mat, bottom: &Mat| {
        let mut m = Mat::zeros(top.nrows() + bottom.nrows(), bottom.ncols());
        m.view_mut((0, 0), (top.nrows(), top.ncols()))
            .copy_from(&(top * s1));
        m.view_mut((top.nrows(), 0), (bottom.nrows(), bottom.ncols()))
            .copy_from(bottom);
        m
    };
    GenPlant {
        c1: stack_rows(&ch1.c1, &ch2.c1),
        d11: stack_rows(&ch1.d11, &ch2.d11),
        d12: stack_rows(&ch1.d12, &ch2.d12),
        ..ch2.clone()
    }
}
