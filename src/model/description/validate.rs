//! Validation of an aircraft description: every field is checked and the first problem found is
//! returned as `ModelError::Invalid`, naming the field.

use super::{AircraftDescription, Configuration, Surface};
use crate::model::ModelError;

/// Most tail strips accepted.
const MAX_TAIL_STRIPS: usize = 1000;

fn bad(field: impl Into<String>, message: impl Into<String>) -> ModelError {
    ModelError::Invalid {
        field: field.into(),
        message: message.into(),
    }
}

fn finite(field: &str, v: f64) -> Result<(), ModelError> {
    if v.is_finite() {
        Ok(())
    } else {
        Err(bad(field, format!("must be finite, got {v}")))
    }
}

fn positive(field: &str, v: f64) -> Result<(), ModelError> {
    finite(field, v)?;
    if v > 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("must be positive, got {v}")))
    }
}

fn non_negative(field: &str, v: f64) -> Result<(), ModelError> {
    finite(field, v)?;
    if v >= 0.0 {
        Ok(())
    } else {
        Err(bad(field, format!("must not be negative, got {v}")))
    }
}

fn each(
    field: &str,
    v: &[f64],
    check: fn(&str, f64) -> Result<(), ModelError>,
) -> Result<(), ModelError> {
    for (i, &x) in v.iter().enumerate() {
        check(&format!("{field}[{i}]"), x)?;
    }
    Ok(())
}

fn length(field: &str, v: &[f64], n: usize, what: &str) -> Result<(), ModelError> {
    if v.len() != n {
        return Err(bad(
            field,
            format!("must have {n} entries (one per {what}), has {}", v.len()),
        ));
    }
    Ok(())
}

fn indicial(prefix: &str, coef: &[f64], expo: &[f64]) -> Result<(), ModelError> {
    let (cf, ef) = (
        format!("aero.{prefix}_coefficients"),
        format!("aero.{prefix}_exponents"),
    );
    if coef.is_empty() {
        return Err(bad(&cf, "must have at least one term"));
    }
    length(&ef, expo, coef.len(), &format!("entry of {cf}"))?;
    each(&cf, coef, finite)?;
    each(&ef, expo, positive)?;
    let s: f64 = coef.iter().sum();
    if !(0.0..=1.0 + 1e-12).contains(&s) {
        return Err(bad(&cf, format!("must sum to a value in [0, 1] (the indicial function starts at 1 - sum), sum is {s}")));
    }
    Ok(())
}

/// Validates every field; the first problem found is returned, naming the field.
pub(super) fn validate(d: &AircraftDescription) -> Result<(), ModelError> {
    if d.name.trim().is_empty() {
        return Err(bad("name", "must not be empty"));
    }
    positive("flight.airspeed_mps", d.flight.airspeed_mps)?;
    positive("flight.air_density_kg_m3", d.flight.air_density_kg_m3)?;
    non_negative("flight.gravity_mps2", d.flight.gravity_mps2)?;

    let ne = validate_wing(d)?;

    non_negative("tip_mass.max_kg", d.tip_mass.max_kg)?;
    non_negative("tip_mass.basis_kg", d.tip_mass.basis_kg)?;
    if d.tip_mass.basis_kg > d.tip_mass.max_kg {
        return Err(bad(
            "tip_mass.basis_kg",
            format!(
                "must not exceed tip_mass.max_kg = {} kg, got {} kg",
                d.tip_mass.max_kg, d.tip_mass.basis_kg
            ),
        ));
    }
    finite("tip_mass.chordwise_offset_m", d.tip_mass.chordwise_offset_m)?;

    let n_free = 3 * ne;
    if d.structure.ritz_modes == 0 || d.structure.ritz_modes > n_free {
        return Err(bad(
            "structure.ritz_modes",
            format!(
                "must lie in 1..={n_free} (free degrees of freedom of the wing), got {}",
                d.structure.ritz_modes
            ),
        ));
    }
    non_negative("structure.damping_ratio", d.structure.damping_ratio)?;
    if d.structure.damping_ratio >= 1.0 {
        return Err(bad(
            "structure.damping_ratio",
            format!("must be below 1, got {}", d.structure.damping_ratio),
        ));
    }

    positive("aero.lag_semichord_m", d.aero.lag_semichord_m)?;
    indicial(
        "wagner",
        &d.aero.wagner_coefficients,
        &d.aero.wagner_exponents,
    )?;
    indicial(
        "kussner",
        &d.aero.kussner_coefficients,
        &d.aero.kussner_exponents,
    )?;

    finite("gust.zone1_x_m", d.gust.zone1_x_m)?;
    if d.gust.wing_zones == 0 {
        return Err(bad("gust.wing_zones", "must be at least 1"));
    }
    // Zones are bins over the strips (one per element); more bins than strips only adds empty ones.
    if d.gust.wing_zones > ne {
        return Err(bad(
            "gust.wing_zones",
            format!(
                "must not exceed the {ne} wing strips (one per element of wing.y_m), got {}",
                d.gust.wing_zones
            ),
        ));
    }

    match d.configuration {
        Configuration::FreeFlying => {
            let Some(f) = &d.fuselage else {
                return Err(bad(
                    "fuselage",
                    "a free_flying description needs a [fuselage] section",
                ));
            };
            positive("fuselage.total_mass_kg", f.total_mass_kg)?;
            positive(
                "fuselage.pitch_radius_of_gyration_m",
                f.pitch_radius_of_gyration_m,
            )?;
            finite("fuselage.static_margin", f.static_margin)?;
            positive("fuselage.reference_chord_m", f.reference_chord_m)?;
            non_negative("fuselage.drag_coefficient", f.drag_coefficient)?;
            finite("fuselage.accelerometer_offset_m", f.accelerometer_offset_m)?;
        }
        Configuration::ClampedWing => {
            if d.fuselage.is_some() {
                return Err(bad(
                    "fuselage",
                    "a clamped_wing description has no [fuselage] section",
                ));
            }
            if d.tail.is_some() {
                return Err(bad(
                    "tail",
                    "a clamped_wing description has no [tail] section",
                ));
            }
        }
    }
    validate_tail(d)?;

    validate_controls(d)?;
    Ok(())
}

/// The `[wing]` checks of [`validate`] (node stations, section and lumped properties, WRBM
/// station); returns the element count.
fn validate_wing(d: &AircraftDescription) -> Result<usize, ModelError> {
    let w = &d.wing;
    let nn = w.y_m.len();
    if nn < 2 {
        return Err(bad(
            "wing.y_m",
            format!("needs at least 2 node stations, has {nn}"),
        ));
    }
    let ne = nn - 1;
    each("wing.y_m", &w.y_m, finite)?;
    if w.y_m[0] < 0.0 {
        return Err(bad(
            "wing.y_m[0]",
            format!(
                "must not be negative (y = 0 is the symmetry plane), got {}",
                w.y_m[0]
            ),
        ));
    }
    for i in 1..nn {
        if w.y_m[i] <= w.y_m[i - 1] {
            return Err(bad(
                format!("wing.y_m[{i}]"),
                format!(
                    "stations must be strictly increasing, but {} follows {}",
                    w.y_m[i],
                    w.y_m[i - 1]
                ),
            ));
        }
    }
    for (f, v) in [
        ("wing.chord_m", &w.chord_m),
        ("wing.x_le_m", &w.x_le_m),
        ("wing.x_ea_m", &w.x_ea_m),
    ] {
        length(f, v, nn, "node")?;
        each(f, v, finite)?;
    }
    each("wing.chord_m", &w.chord_m, positive)?;
    for i in 0..nn {
        let rel = w.x_ea_m[i] - w.x_le_m[i];
        if !(0.0..=w.chord_m[i]).contains(&rel) {
            return Err(bad(
                format!("wing.x_ea_m[{i}]"),
                format!("elastic axis must lie between leading and trailing edge, x_ea - x_le = {rel} m, chord {} m", w.chord_m[i]),
            ));
        }
    }
    for (f, v) in [
        ("wing.mass_per_length_kg_m", &w.mass_per_length_kg_m),
        ("wing.ei_n_m2", &w.ei_n_m2),
        ("wing.gj_n_m2", &w.gj_n_m2),
        ("wing.i_cg_kg_m", &w.i_cg_kg_m),
    ] {
        length(f, v, ne, "element")?;
        each(f, v, positive)?;
    }
    length("wing.x_cg_over_chord", &w.x_cg_over_chord, ne, "element")?;
    for (i, &x) in w.x_cg_over_chord.iter().enumerate() {
        let f = format!("wing.x_cg_over_chord[{i}]");
        finite(&f, x)?;
        if !(0.0..=1.0).contains(&x) {
            return Err(bad(f, format!("must lie in [0, 1], got {x}")));
        }
    }
    for (f, v) in [
        ("wing.lumped_mass_kg", &w.lumped_mass_kg),
        ("wing.lumped_first_moment_kg_m", &w.lumped_first_moment_kg_m),
        ("wing.lumped_inertia_kg_m2", &w.lumped_inertia_kg_m2),
    ] {
        length(f, v, nn, "node")?;
        each(f, v, finite)?;
    }
    each("wing.lumped_mass_kg", &w.lumped_mass_kg, non_negative)?;
    each(
        "wing.lumped_inertia_kg_m2",
        &w.lumped_inertia_kg_m2,
        non_negative,
    )?;
    for i in 0..nn {
        let (m, s, ii) = (
            w.lumped_mass_kg[i],
            w.lumped_first_moment_kg_m[i],
            w.lumped_inertia_kg_m2[i],
        );
        // Cauchy-Schwarz: (sum m x)^2 <= (sum m)(sum m x^2) for any set of point masses.
        if s * s > m * ii * (1.0 + 1e-9) + 1e-15 {
            return Err(bad(
                format!("wing.lumped_first_moment_kg_m[{i}]"),
                format!(
                    "S^2 = {} exceeds m I = {} (no set of point masses has these values)",
                    s * s,
                    m * ii
                ),
            ));
        }
    }
    finite("wing.wrbm_station_y_m", w.wrbm_station_y_m)?;
    if w.wrbm_station_y_m < w.y_m[0] || w.wrbm_station_y_m >= w.y_m[nn - 1] {
        return Err(bad(
            "wing.wrbm_station_y_m",
            format!(
                "must lie in [{}, {}) m, got {}",
                w.y_m[0],
                w.y_m[nn - 1],
                w.wrbm_station_y_m
            ),
        ));
    }
    Ok(ne)
}

/// The `[tail]` checks of [`validate`], with `gust.tail_zones` (which must match the tail's presence).
fn validate_tail(d: &AircraftDescription) -> Result<(), ModelError> {
    match &d.tail {
        Some(t) => {
            positive("tail.root_chord_m", t.root_chord_m)?;
            positive("tail.tip_chord_m", t.tip_chord_m)?;
            positive("tail.projected_semispan_m", t.projected_semispan_m)?;
            finite("tail.root_le_x_m", t.root_le_x_m)?;
            finite("tail.le_sweep_deg", t.le_sweep_deg)?;
            if t.le_sweep_deg.abs() >= 80.0 {
                return Err(bad(
                    "tail.le_sweep_deg",
                    format!("must lie in (-80, 80) deg, got {}", t.le_sweep_deg),
                ));
            }
            finite("tail.dihedral_deg", t.dihedral_deg)?;
            if !(0.0..90.0).contains(&t.dihedral_deg) {
                return Err(bad(
                    "tail.dihedral_deg",
                    format!("must lie in [0, 90) deg, got {}", t.dihedral_deg),
                ));
            }
            if t.strips == 0 {
                return Err(bad("tail.strips", "must be at least 1"));
            }
            if t.strips > MAX_TAIL_STRIPS {
                return Err(bad(
                    "tail.strips",
                    format!(
                        "must be at most {MAX_TAIL_STRIPS} (every strip adds states to a dense plant), got {}",
                        t.strips
                    ),
                ));
            }
            finite("tail.downwash_point_height_m", t.downwash_point_height_m)?;
            if d.gust.tail_zones == 0 {
                return Err(bad(
                    "gust.tail_zones",
                    "must be at least 1 when there is a tail",
                ));
            }
            if d.gust.tail_zones > t.strips {
                return Err(bad(
                    "gust.tail_zones",
                    format!(
                        "must not exceed the {} tail strips (tail.strips), got {}",
                        t.strips, d.gust.tail_zones
                    ),
                ));
            }
        }
        None => {
            if d.gust.tail_zones != 0 {
                return Err(bad(
                    "gust.tail_zones",
                    format!(
                        "must be 0 without a [tail] section, got {}",
                        d.gust.tail_zones
                    ),
                ));
            }
        }
    }
    Ok(())
}

/// The `[[controls]]` checks of [`validate`] (names, surface, span edges, chord fraction,
/// effectiveness, actuator).
fn validate_controls(d: &AircraftDescription) -> Result<(), ModelError> {
    for (i, c) in d.controls.iter().enumerate() {
        let f = |name: &str| format!("controls[{i}].{name}");
        let ok_name = !c.name.is_empty()
            && c.name
                .chars()
                .all(|ch| ch.is_ascii_lowercase() || ch.is_ascii_digit() || ch == '_');
        if !ok_name {
            return Err(bad(
                f("name"),
                format!(
                    "must be non-empty lower-case letters, digits or '_', got '{}'",
                    c.name
                ),
            ));
        }
        if d.controls[..i].iter().any(|o| o.name == c.name) {
            return Err(bad(
                f("name"),
                format!("duplicate control name '{}'", c.name),
            ));
        }
        if c.surface == Surface::Tail && d.tail.is_none() {
            return Err(bad(
                f("surface"),
                "is 'tail' but the description has no [tail] section",
            ));
        }
        finite(&f("y_inner_m"), c.y_inner_m)?;
        finite(&f("y_outer_m"), c.y_outer_m)?;
        if c.y_outer_m <= c.y_inner_m {
            return Err(bad(
                f("y_outer_m"),
                format!(
                    "must exceed y_inner_m = {} m, got {} m",
                    c.y_inner_m, c.y_outer_m
                ),
            ));
        }
        // The span the surface sits on: the wing's node stations, or the tail's projected semispan.
        let (lo, hi, span) = match (c.surface, &d.tail) {
            (Surface::Tail, Some(t)) => (0.0, t.projected_semispan_m, "tail.projected_semispan_m"),
            _ => (d.wing.y_m[0], d.wing.y_m[d.wing.y_m.len() - 1], "wing.y_m"),
        };
        if c.y_inner_m < lo || c.y_outer_m > hi {
            return Err(bad(
                f(if c.y_inner_m < lo {
                    "y_inner_m"
                } else {
                    "y_outer_m"
                }),
                format!(
                    "the surface from {} to {} m must lie within the span {lo}..{hi} m ({span})",
                    c.y_inner_m, c.y_outer_m
                ),
            ));
        }
        finite(&f("chord_fraction"), c.chord_fraction)?;
        if !(c.chord_fraction > 0.0 && c.chord_fraction < 1.0) {
            return Err(bad(
                f("chord_fraction"),
                format!("must lie in (0, 1), got {}", c.chord_fraction),
            ));
        }
        positive(&f("effectiveness"), c.effectiveness)?;
        if c.effectiveness > 1.0 {
            return Err(bad(
                f("effectiveness"),
                format!("must not exceed 1, got {}", c.effectiveness),
            ));
        }
        positive(&f("actuator_frequency_rad_s"), c.actuator_frequency_rad_s)?;
        positive(&f("actuator_damping_ratio"), c.actuator_damping_ratio)?;
    }
    Ok(())
}
