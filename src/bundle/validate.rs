//! The checks a bundle passes before it is used or written: signals, plant family, mass grid, MDFs,
//! controllers and parameters. Errors name the system or field.

use super::{field_err, sys_err, Bundle, BundleError, System};
use super::{COMMANDS, MASS_TOLERANCE_KG, PLANT_INPUTS};

// ------------------------------------------------------------------------------------------------

fn check_plant_signals(p: &System, at: &str, load: &str) -> Result<(), BundleError> {
    let required = &PLANT_INPUTS[..];
    for n in p.inputs() {
        if !required.contains(&n.as_str()) {
            return Err(BundleError::UnknownSignal {
                system: at.to_string(),
                kind: "input",
                name: n.clone(),
                allowed: format!("plant inputs are {}", required.join(", ")),
            });
        }
    }
    for r in required {
        if !p.inputs().iter().any(|n| n == r) {
            return Err(sys_err(
                at,
                format!(
                    "missing plant input '{r}' (a plant has inputs {}; a command the model lacks is a zero column)",
                    required.join(", ")
                ),
            ));
        }
    }
    if p.output_index(load).is_none() {
        return Err(sys_err(
            at,
            format!(
                "has no output '{load}', the bundle's load (outputs: {})",
                p.outputs().join(", ")
            ),
        ));
    }
    Ok(())
}

fn check_same_family(
    p: &System,
    at: &str,
    r: &System,
    rat: &str,
    shared_basis: bool,
) -> Result<(), BundleError> {
    if p.n_states() != r.n_states() {
        return Err(sys_err(
            at,
            format!(
                "{} states but {rat} has {} (all plants must have one state count: one state basis, or a smaller model padded with unexcited states)",
                p.n_states(),
                r.n_states()
            ),
        ));
    }
    if p.dt() != r.dt() {
        let dom = |d: Option<f64>| {
            d.map_or("continuous".to_string(), |d| {
                format!("discrete at dt = {d} s")
            })
        };
        return Err(sys_err(
            at,
            format!(
                "is {} but {rat} is {} (all plants must share one time domain)",
                dom(p.dt()),
                dom(r.dt())
            ),
        ));
    }
    let states: (&[String], &[String]) = if shared_basis {
        (p.states(), r.states())
    } else {
        (&[], &[])
    };
    for (kind, a, b) in [
        ("inputs", p.inputs(), r.inputs()),
        ("outputs", p.outputs(), r.outputs()),
        ("states", states.0, states.1),
    ] {
        if a != b {
            return Err(sys_err(
                at,
                format!("{kind} [{}] differ from those of {rat} [{}] (same names in the same order required)", a.join(", "), b.join(", ")),
            ));
        }
    }
    Ok(())
}

/// First entry where two equally shaped plants differ by more than 1e-9 relative to the matrix scale.
fn plant_difference(p: &System, q: &System) -> Option<String> {
    for (name, x, y) in [
        ("a", p.a(), q.a()),
        ("b", p.b(), q.b()),
        ("c", p.c(), q.c()),
        ("d", p.d(), q.d()),
    ] {
        let scale = 1.0 + x.amax().max(y.amax());
        for i in 0..x.nrows() {
            for j in 0..x.ncols() {
                if (x[(i, j)] - y[(i, j)]).abs() > 1e-9 * scale {
                    return Some(format!(
                        "matrix {name} entry ({i}, {j}): {} vs {}",
                        x[(i, j)],
                        y[(i, j)]
                    ));
                }
            }
        }
    }
    None
}

fn check_label(label: &str, at: &str) -> Result<(), BundleError> {
    let t = label.trim();
    if t.is_empty() || t != label {
        return Err(field_err(
            at,
            format!("label '{label}' must be non-empty without surrounding spaces"),
        ));
    }
    if label.contains([',', ':', '"'])
        || label.parse::<usize>().is_ok()
        || ["all", "none"].contains(&label.to_ascii_lowercase().as_str())
    {
        return Err(field_err(
            at,
            format!("label '{label}' must not contain ',', ':' or '\"', be a number, 'all' or 'none' (it is used in --cases lists)"),
        ));
    }
    Ok(())
}

/// Controller inputs are measured outputs (plant outputs other than the load), its outputs
/// exactly the commands.
fn check_controller(k: &System, at: &str, measured: &[&str]) -> Result<(), BundleError> {
    let at = at.to_string();
    for n in k.inputs() {
        if !measured.contains(&n.as_str()) {
            return Err(BundleError::UnknownSignal {
                system: at,
                kind: "input",
                name: n.clone(),
                allowed: format!(
                    "controller inputs are measured outputs: {}",
                    measured.join(", ")
                ),
            });
        }
    }
    for n in k.outputs() {
        if !COMMANDS.contains(&n.as_str()) {
            return Err(BundleError::UnknownSignal {
                system: at,
                kind: "output",
                name: n.clone(),
                allowed: format!(
                    "controller outputs are exactly the commands {}",
                    COMMANDS.join(", ")
                ),
            });
        }
    }
    if k.n_outputs() != COMMANDS.len() {
        return Err(sys_err(
            &at,
            format!(
                "a controller has exactly the outputs {} (any order), got [{}]",
                COMMANDS.join(", "),
                k.outputs().join(", ")
            ),
        ));
    }
    Ok(())
}

impl Bundle {
    /// Checks everything that the types do not: positive airspeed; case labels and masses; every
    /// plant has exactly the plant signals and all plants (cases and grid) share the state count and
    /// the signal names; the mass grid increases strictly and contains every design-case mass with the
    /// same plant; MDF inputs are measured outputs or commands and an MDF has one output; controller
    /// inputs are measured outputs and its outputs are exactly `u_ail`, `u_rud`; evaluator and
    /// switching parameters in range. Errors name the system or field.
    pub fn validate(&self) -> Result<(), BundleError> {
        self.validate_entries()?;
        self.validate_cases()?;
        self.validate_family()?;
        self.validate_systems()?;
        self.validate_parameters()
    }

    /// Every matrix entry of every system is finite and within
    /// [`MAX_ENTRY_MAGNITUDE`](crate::lti::MAX_ENTRY_MAGNITUDE): larger ones overflow the norms and
    /// decompositions of the analyses and syntheses.
    fn validate_entries(&self) -> Result<(), BundleError> {
        let mut systems: Vec<(String, &System)> = Vec::new();
        for (i, c) in self.cases.iter().enumerate() {
            systems.push((format!("cases[{i}].plant"), &c.plant));
            if let Some(q) = &c.mdf {
                systems.push((format!("cases[{i}].mdf"), q));
            }
            if let Some(k) = &c.controller {
                systems.push((format!("cases[{i}].controller"), k));
            }
        }
        for (j, g) in self.mass_grid.iter().enumerate() {
            systems.push((format!("mass_grid[{j}].plant"), &g.plant));
        }
        if let Some(k) = &self.robust_controller {
            systems.push(("robust_controller".to_string(), k));
        }
        for (at, s) in systems {
            for (matrix, m) in [("a", s.a()), ("b", s.b()), ("c", s.c()), ("d", s.d())] {
                if let Some(reason) = crate::lti::magnitude::entry_problem(m) {
                    return Err(BundleError::Matrix {
                        system: at,
                        matrix,
                        reason,
                    });
                }
            }
        }
        Ok(())
    }

    /// Name, airspeed, case labels and masses.
    fn validate_cases(&self) -> Result<(), BundleError> {
        if self.name.trim().is_empty() {
            return Err(field_err("name", "must not be empty"));
        }
        if !(self.airspeed_mps.is_finite() && self.airspeed_mps > 0.0) {
            return Err(field_err(
                "airspeed_mps",
                format!("must be positive, got {} m/s", self.airspeed_mps),
            ));
        }
        if self.cases.is_empty() {
            return Err(field_err(
                "cases",
                "a bundle needs at least one design case",
            ));
        }
        for (i, c) in self.cases.iter().enumerate() {
            let at = format!("cases[{i}]");
            check_label(&c.label, &format!("{at}.label"))?;
            if self.cases[..i].iter().any(|o| o.label == c.label) {
                return Err(field_err(
                    &format!("{at}.label"),
                    format!("label '{}' is used twice", c.label),
                ));
            }
            if !(c.tip_mass_kg.is_finite() && c.tip_mass_kg >= 0.0) {
                return Err(field_err(
                    &format!("{at}.tip_mass_kg"),
                    format!("must be >= 0 kg, got {}", c.tip_mass_kg),
                ));
            }
            if let Some(o) = self.cases[..i]
                .iter()
                .position(|o| (o.tip_mass_kg - c.tip_mass_kg).abs() <= MASS_TOLERANCE_KG)
            {
                return Err(field_err(
                    &format!("{at}.tip_mass_kg"),
                    format!("{} kg is also the mass of cases[{o}]", c.tip_mass_kg),
                ));
            }
        }
        Ok(())
    }

    /// Plant family: signals and shapes of every plant, the mass grid and its design-case masses.
    fn validate_family(&self) -> Result<(), BundleError> {
        let reference = &self.cases[0].plant;
        let (load, shared) = (self.load_output.as_str(), self.shared_state_basis);
        for (i, c) in self.cases.iter().enumerate() {
            let at = format!("cases[{i}].plant");
            check_plant_signals(&c.plant, &at, load)?;
            check_same_family(&c.plant, &at, reference, "cases[0].plant", shared)?;
        }
        if let Some(dt) = reference.dt() {
            if !(dt.is_finite() && dt > 0.0) {
                return Err(sys_err(
                    "cases[0].plant",
                    format!("sample time must be positive, got {dt} s"),
                ));
            }
        }
        if self.mass_grid.is_empty() {
            return Err(field_err(
                "mass_grid",
                "must not be empty (omit it to use the design cases)",
            ));
        }
        for (j, g) in self.mass_grid.iter().enumerate() {
            let at = format!("mass_grid[{j}].plant");
            if !(g.tip_mass_kg.is_finite() && g.tip_mass_kg >= 0.0) {
                return Err(field_err(
                    &format!("mass_grid[{j}].tip_mass_kg"),
                    format!("must be >= 0 kg, got {}", g.tip_mass_kg),
                ));
            }
            if j > 0 && g.tip_mass_kg <= self.mass_grid[j - 1].tip_mass_kg {
                return Err(field_err(
                    "mass_grid",
                    format!(
                        "tip masses must increase strictly: mass_grid[{}] = {} kg, mass_grid[{j}] = {} kg",
                        j - 1,
                        self.mass_grid[j - 1].tip_mass_kg,
                        g.tip_mass_kg
                    ),
                ));
            }
            check_plant_signals(&g.plant, &at, load)?;
            check_same_family(&g.plant, &at, reference, "cases[0].plant", shared)?;
        }
        for (i, c) in self.cases.iter().enumerate() {
            let Some(j) = self
                .mass_grid
                .iter()
                .position(|g| (g.tip_mass_kg - c.tip_mass_kg).abs() <= MASS_TOLERANCE_KG)
            else {
                return Err(field_err(
                    "mass_grid",
                    format!(
                        "does not contain the tip mass {} kg of cases[{i}] ('{}')",
                        c.tip_mass_kg, c.label
                    ),
                ));
            };
            if let Some(diff) = plant_difference(&self.mass_grid[j].plant, &c.plant) {
                return Err(sys_err(
                    &format!("mass_grid[{j}].plant"),
                    format!(
                        "differs from cases[{i}].plant at the same tip mass {} kg: {diff}",
                        c.tip_mass_kg
                    ),
                ));
            }
        }
        Ok(())
    }

    /// MDFs and controllers.
    fn validate_systems(&self) -> Result<(), BundleError> {
        // Measured outputs: every plant output except the load.
        let measured: Vec<&str> = self.cases[0]
            .plant
            .outputs()
            .iter()
            .map(String::as_str)
            .filter(|o| *o != self.load_output)
            .collect();
        let mut mdf_inputs = measured.clone();
        mdf_inputs.extend(COMMANDS);
        for (i, c) in self.cases.iter().enumerate() {
            if let Some(q) = &c.mdf {
                let at = format!("cases[{i}].mdf");
                for n in q.inputs() {
                    if !mdf_inputs.contains(&n.as_str()) {
                        return Err(BundleError::UnknownSignal {
                            system: at,
                            kind: "input",
                            name: n.clone(),
                            allowed: format!(
                                "MDF inputs are measured outputs or commands: {}",
                                mdf_inputs.join(", ")
                            ),
                        });
                    }
                }
                if q.n_inputs() == 0 {
                    return Err(sys_err(&at, "an MDF needs at least one input"));
                }
                if q.n_outputs() != 1 {
                    return Err(sys_err(
                        &at,
                        format!(
                            "an MDF has exactly one output (the residual r_i), got {}",
                            q.n_outputs()
                        ),
                    ));
                }
            }
            if let Some(k) = &c.controller {
                check_controller(k, &format!("cases[{i}].controller"), &measured)?;
            }
        }
        if let Some(k) = &self.robust_controller {
            check_controller(k, "robust_controller", &measured)?;
        }
        Ok(())
    }

    /// Evaluator and switching parameters.
    fn validate_parameters(&self) -> Result<(), BundleError> {
        // Parameters (paper Eq. 19: alpha >= 0, beta > 0, lambda > 0).
        let e = &self.evaluator;
        let pos = |x: f64| x.is_finite() && x > 0.0;
        if !(e.alpha.is_finite() && e.alpha >= 0.0) {
            return Err(field_err(
                "evaluator.alpha",
                format!("must be >= 0, got {}", e.alpha),
            ));
        }
        if !pos(e.beta) {
            return Err(field_err(
                "evaluator.beta",
                format!("must be > 0, got {}", e.beta),
            ));
        }
        if !pos(e.lambda_per_s) {
            return Err(field_err(
                "evaluator.lambda_per_s",
                format!("must be > 0 1/s, got {}", e.lambda_per_s),
            ));
        }
        let s = &self.switching;
        if !pos(s.omega0_rad_s) {
            return Err(field_err(
                "switching.omega0_rad_s",
                format!("must be > 0 rad/s, got {}", s.omega0_rad_s),
            ));
        }
        if !pos(s.zeta) {
            return Err(field_err(
                "switching.zeta",
                format!("must be > 0, got {}", s.zeta),
            ));
        }
        if s.initial_case >= self.cases.len() {
            return Err(field_err(
                "switching.initial_case",
                format!(
                    "{} is not a case index (0-based; the bundle has {} cases)",
                    s.initial_case,
                    self.cases.len()
                ),
            ));
        }
        Ok(())
    }
}
