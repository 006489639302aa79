//! Discrete gusts: the 1-cosine gust of the paper (Eq. 7), its duration, the CS-25.341 design gust
//! velocity and flight profile alleviation factor, Pratt's critical gust half-length (Eq. 25) and gust
//! zone delays (Eq. 8).
//!
//! Pure functions of their arguments: no I/O, no state.

use std::f64::consts::PI;

/// CS-25.341(a)(5)(i): reference gust velocity U_ref at sea level, 17.07 m/s EAS.
pub const CS25_U_REF_SEA_LEVEL_MPS: f64 = 17.07;

/// CS-25.341(a)(5): the gust gradient (half-length) H at which U_ds = U_ref F_g, 107 m (= 350 ft).
pub const CS25_H_REF_M: f64 = 107.0;

/// Vertical velocity of the 1-cosine gust (Eq. 7 of the paper):
/// `w(t) = U/2 (1 - cos(pi U_inf t / H))` for `0 <= t <= 2 H / U_inf`, and 0 otherwise.
///
/// - `t_since_start_s`: t, time since the gust front reached the point [s].
/// - `hgust_m`: H, gust half-length [m].
/// - `amplitude_mps`: U, peak gust velocity U_gust,max [m/s] (reached at t = H / U_inf).
/// - `airspeed_mps`: U_inf, true airspeed [m/s].
pub fn one_minus_cos(
    t_since_start_s: f64,
    hgust_m: f64,
    amplitude_mps: f64,
    airspeed_mps: f64,
) -> f64 {
    OneMinusCos::new(hgust_m, amplitude_mps, airspeed_mps).at(t_since_start_s)
}

/// One 1-cosine gust ([`one_minus_cos`]) with its duration worked out once: what a simulation
/// evaluates at every step (the same bits as [`one_minus_cos`]).
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct OneMinusCos {
    /// H, gust half-length [m].
    pub hgust_m: f64,
    /// U, peak gust velocity [m/s].
    pub amplitude_mps: f64,
    /// U_inf, true airspeed [m/s].
    pub airspeed_mps: f64,
    /// `2 H / U_inf` [s] ([`gust_duration_s`]).
    pub duration_s: f64,
}

impl OneMinusCos {
    /// The gust of half-length `hgust_m` [m] and peak `amplitude_mps` [m/s] at `airspeed_mps` [m/s].
    pub fn new(hgust_m: f64, amplitude_mps: f64, airspeed_mps: f64) -> Self {
        Self {
            hgust_m,
            amplitude_mps,
            airspeed_mps,
            duration_s: gust_duration_s(hgust_m, airspeed_mps),
        }
    }

    /// Vertical velocity [m/s] at `t_since_start_s` [s] after the gust front reached the point.
    #[inline]
    pub fn at(&self, t_since_start_s: f64) -> f64 {
        let t = t_since_start_s;
        if !(0.0..=self.duration_s).contains(&t) {
            return 0.0;
        }
        0.5 * self.amplitude_mps * (1.0 - (PI * self.airspeed_mps * t / self.hgust_m).cos())
    }
}

/// Time the aircraft needs to fly through a 1-cosine gust of half-length `hgust_m` [m] at
/// `airspeed_mps` [m/s]: `2 H / U_inf` [s].
pub fn gust_duration_s(hgust_m: f64, airspeed_mps: f64) -> f64 {
    2.0 * hgust_m / airspeed_mps
}

/// CS-25.341(a)(5) design gust velocity `U_ds = U_ref F_g (H / 107)^(1/6)` [m/s EAS].
///
/// - `hgust_m`: H, gust gradient (= the paper's gust half-length) [m]; CS-25 considers 9 m to 107 m.
/// - `u_ref_mps`: U_ref, reference gust velocity [m/s EAS], 17.07 m/s at sea level
///   ([`CS25_U_REF_SEA_LEVEL_MPS`]).
/// - `f_g`: F_g, flight profile alleviation factor [-], in (0, 1].
pub fn cs25_design_gust_mps(hgust_m: f64, u_ref_mps: f64, f_g: f64) -> f64 {
    u_ref_mps * f_g * (hgust_m / CS25_H_REF_M).powf(1.0 / 6.0)
}

/// CS-25.341(a)(6) flight profile alleviation factor at sea level, `F_g = 0.5 (F_gz + F_gm)` with
/// `F_gz = 1 - Z_mo / 76200 m` and `F_gm = sqrt(R2 tan(pi R1 / 4))`.
///
/// - `r1`: R1 = maximum landing weight / maximum take-off weight [-].
/// - `r2`: R2 = maximum zero-fuel weight / maximum take-off weight [-].
/// - `z_mo_m`: Z_mo, maximum operating altitude [m].
pub fn cs25_alleviation_factor_sea_level(r1: f64, r2: f64, z_mo_m: f64) -> f64 {
    let f_gz = 1.0 - z_mo_m / 76200.0;
    let f_gm = (r2 * (PI * r1 / 4.0).tan()).sqrt();
    0.5 * (f_gz + f_gm)
}

/// Pratt's critical gust half-length `H_crit = 12.5 c_ref` [m] (paper Eq. 25), for a reference chord
/// `c_ref_m` [m].
pub fn pratt_critical_half_length_m(c_ref_m: f64) -> f64 {
    12.5 * c_ref_m
}

/// Time delay between two gust zones (Eq. 8, `G_z,delay(s) = exp(-t_z,delay s)`): the gust, stationary
/// in space, reaches a zone at `x_zone_m` [m aft] `(x_zone - x_first) / U_inf` [s] after the zone at
/// `x_first_m` [m aft], at airspeed `airspeed_mps` [m/s].
pub fn zone_delay_s(x_zone_m: f64, x_first_m: f64, airspeed_mps: f64) -> f64 {
    (x_zone_m - x_first_m) / airspeed_mps
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Eq. 7 closed form: zero at both ends, U/2 at a quarter and three quarters, U at the middle
    /// (t = H / U_inf), zero outside [0, 2H/U_inf].
    #[test]
    fn one_minus_cos_shape() {
        let (h, u, v) = (8.0, 1.5, 50.0);
        let tg = gust_duration_s(h, v);
        assert!((tg - 0.32).abs() < 1e-15); // 2 * 8 m / 50 m/s = 0.32 s
        assert_eq!(one_minus_cos(0.0, h, u, v), 0.0);
        assert!(one_minus_cos(tg, h, u, v).abs() < 1e-15);
        assert!((one_minus_cos(tg / 2.0, h, u, v) - u).abs() < 1e-15);
        assert!((one_minus_cos(tg / 4.0, h, u, v) - u / 2.0).abs() < 1e-15);
        assert!((one_minus_cos(3.0 * tg / 4.0, h, u, v) - u / 2.0).abs() < 1e-15);
        assert_eq!(one_minus_cos(-1e-9, h, u, v), 0.0);
        assert_eq!(one_minus_cos(tg + 1e-9, h, u, v), 0.0);
        assert_eq!(one_minus_cos(10.0, h, u, v), 0.0);
        // Symmetric about the middle.
        for k in 1..20 {
            let t = tg * k as f64 / 40.0;
            assert!((one_minus_cos(t, h, u, v) - one_minus_cos(tg - t, h, u, v)).abs() < 1e-12);
        }
    }

    /// Integral of the 1-cos gust over its duration is U/2 * 2H/U_inf = U H / U_inf (closed form);
    /// trapezoidal rule on 2000 intervals.
    #[test]
    fn one_minus_cos_integral() {
        let (h, u, v) = (12.0, 2.0, 45.0);
        let tg = gust_duration_s(h, v);
        let n = 2000;
        let dt = tg / n as f64;
        let s: f64 = (0..=n)
            .map(|k| {
                let w = one_minus_cos(k as f64 * dt, h, u, v);
                if k == 0 || k == n {
                    0.5 * w
                } else {
                    w
                }
            })
            .sum::<f64>()
            * dt;
        assert!((s - u * h / v).abs() < 1e-9, "{s}");
    }

    /// CS-25.341(a)(5): U_ds = U_ref F_g at H = 107 m; (H/107)^(1/6) = 2 exactly at H = 107 * 2^6 m;
    /// and at H = 9 m the factor is 0.6619265310301143 (independent Python computation (9/107)**(1/6)).
    #[test]
    fn cs25_design_gust() {
        assert!((cs25_design_gust_mps(107.0, 17.07, 0.8) - 17.07 * 0.8).abs() < 1e-12);
        assert!((cs25_design_gust_mps(107.0 * 64.0, 10.0, 1.0) - 20.0).abs() < 1e-12);
        assert!((cs25_design_gust_mps(9.0, 1.0, 1.0) - 0.6619265310301143).abs() < 1e-14);
        // Independent Python computation: 17.07*(20/107)**(1/6) = 12.907472965915318.
        assert!(
            (cs25_design_gust_mps(20.0, CS25_U_REF_SEA_LEVEL_MPS, 1.0) - 12.907472965915318).abs()
                < 1e-12
        );
    }

    /// CS-25.341(a)(6) closed-form points: R1 = R2 = 1, Z_mo = 0 gives F_gm = sqrt(tan(pi/4)) = 1 and
    /// F_g = 1; R1 = 1, R2 = 0.25, Z_mo = 38100 m gives F_gm = 0.5, F_gz = 0.5, F_g = 0.5.
    #[test]
    fn cs25_alleviation_factor() {
        assert!((cs25_alleviation_factor_sea_level(1.0, 1.0, 0.0) - 1.0).abs() < 1e-15);
        assert!((cs25_alleviation_factor_sea_level(1.0, 0.25, 38100.0) - 0.5).abs() < 1e-15);
    }

    /// Paper Eq. 25: H_crit = 12.5 c_r = 4.66 m for c_r = 0.373 m (12.5 * 0.373 = 4.6625).
    #[test]
    fn pratt_value_from_the_paper() {
        let h = pratt_critical_half_length_m(0.373);
        assert!((h - 4.6625).abs() < 1e-12);
        assert!((h - 4.66).abs() < 0.005);
    }

    /// Reference-model NOTE §2.2: the maximum zone delay 3.2 m / 50 m/s = 64 ms.
    #[test]
    fn zone_delay() {
        assert!((zone_delay_s(2.2, -1.0, 50.0) - 0.064).abs() < 1e-15);
        assert_eq!(zone_delay_s(1.0, 1.0, 50.0), 0.0);
    }
}
