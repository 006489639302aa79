//! The state layout of the plant: names and indices of the rigid-body and structural states, the
//! Wagner lags, the Kuessner lags per gust zone, the Padé delay states and the actuator states, in
//! this order; and the input layout (controls, then the gust).

use super::Ctx;

/// What a Wagner lag state filters.
#[derive(Clone, Copy)]
pub(super) enum LagOf {
    /// The rate of coordinate i (used for h: the lag is written on w = h').
    Rate(usize),
    /// The displacement of coordinate i.
    Pos(usize),
    /// The deflection of control c.
    Control(usize),
}

/// Names and indices of the states and inputs.
pub(super) struct StateLayout {
    /// State names.
    pub(super) names: Vec<String>,
    /// Position state of each coordinate (none for h: only its rate w is a state).
    pub(super) pos: Vec<Option<usize>>,
    /// Velocity state of each coordinate.
    pub(super) vel: Vec<usize>,
    /// The speed perturbation u (free flight only).
    pub(super) iu: Option<usize>,
    /// What each Wagner lag filters: the coordinates, then the controls.
    pub(super) lag_of: Vec<LagOf>,
    /// `wagner[k][l]`: state of Wagner term k filtering `lag_of[l]`.
    pub(super) wagner: Vec<Vec<usize>>,
    /// `kussner[k][z]`: state of Kuessner term k in zone z (zone 1: `usize::MAX`, not built).
    pub(super) kussner: Vec<Vec<usize>>,
    /// `pade[z]`: the two Padé states of the delay into zone z (zone 1: `usize::MAX`).
    pub(super) pade: Vec<[usize; 2]>,
    /// `act[c]`: deflection and rate states of control c.
    pub(super) act: Vec<[usize; 2]>,
    /// Number of states.
    pub(super) n: usize,
    /// Number of inputs.
    pub(super) n_in: usize,
    /// The gust input column.
    pub(super) ig: usize,
}

/// The layout for `nz` gust zones.
pub(super) fn state_layout(cx: &Ctx, nz: usize) -> StateLayout {
    let Ctx {
        d,
        free_flying,
        n_rigid,
        n_modes,
        nxi,
        nc,
        ..
    } = *cx;
    // ---- state layout ----
    let mut names: Vec<String> = Vec::new();
    let mut push = |s: String| {
        names.push(s);
        names.len() - 1
    };
    let (mut pos, mut vel): (Vec<Option<usize>>, Vec<usize>) = (vec![None; nxi], vec![0; nxi]);
    let mut iu = None;
    if free_flying {
        iu = Some(push("u".into()));
        vel[0] = push("w".into());
        pos[1] = Some(push("theta".into()));
        vel[1] = push("q".into());
    }
    for k in 0..n_modes {
        pos[n_rigid + k] = Some(push(format!("eta{}", k + 1)));
    }
    for k in 0..n_modes {
        vel[n_rigid + k] = push(format!("eta{}_dot", k + 1));
    }
    let coord_name = |i: usize| -> String {
        if free_flying && i == 0 {
            "w".into()
        } else if free_flying && i == 1 {
            "theta".into()
        } else {
            format!("eta{}", i - n_rigid + 1)
        }
    };
    let mut lag_of: Vec<LagOf> = Vec::new();
    for (i, p) in pos.iter().enumerate() {
        lag_of.push(if p.is_none() {
            LagOf::Rate(i)
        } else {
            LagOf::Pos(i)
        });
    }
    for c in 0..nc {
        lag_of.push(LagOf::Control(c));
    }
    let wag = &d.aero;
    let mut wagner: Vec<Vec<usize>> = Vec::new();
    for k in 0..wag.wagner_coefficients.len() {
        let mut v = Vec::new();
        for l in &lag_of {
            let nm = match *l {
                LagOf::Rate(i) | LagOf::Pos(i) => coord_name(i),
                LagOf::Control(c) => format!("delta_{}", d.controls[c].name),
            };
            v.push(push(format!("wagner{}_{nm}", k + 1)));
        }
        wagner.push(v);
    }
    let mut kussner: Vec<Vec<usize>> = Vec::new();
    for k in 0..wag.kussner_coefficients.len() {
        let mut v = vec![usize::MAX];
        for z in 1..nz {
            v.push(push(format!("kussner{}_zone{}", k + 1, z + 1)));
        }
        kussner.push(v);
    }
    let mut pade = vec![[usize::MAX; 2]];
    for z in 1..nz {
        pade.push([
            push(format!("pade_zone{}_x1", z + 1)),
            push(format!("pade_zone{}_x2", z + 1)),
        ]);
    }
    let mut act = Vec::new();
    for cs in &d.controls {
        act.push([
            push(format!("delta_{}", cs.name)),
            push(format!("delta_{}_dot", cs.name)),
        ]);
    }
    let n = names.len();
    let n_in = nc + 1;
    let ig = nc; // gust input column
    StateLayout {
        names,
        pos,
        vel,
        iu,
        lag_of,
        wagner,
        kussner,
        pade,
        act,
        n,
        n_in,
        ig,
    }
}
