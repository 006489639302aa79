//! The problem's data and the static-gain form (module header, "Static-gain form"): generalised
//! plant, objective channel, controller, the controller's parameter layout, the plant augmented
//! for order k and its closed loop.

use super::HinfError;
use crate::lti::{Continuous, LtiError, Mat, StateSpace};

/// A generalised plant with `D22 = 0` (continuous time).
#[derive(Clone, Debug, PartialEq)]
pub struct GenPlant {
    /// State matrix (nx x nx).
    pub a: Mat,
    /// Exogenous input matrix (nx x nw).
    pub b1: Mat,
    /// Control input matrix (nx x nu).
    pub b2: Mat,
    /// Performance output matrix (nz x nx).
    pub c1: Mat,
    /// Measurement matrix (ny x nx).
    pub c2: Mat,
    /// w -> z feedthrough (nz x nw).
    pub d11: Mat,
    /// u -> z feedthrough (nz x nu).
    pub d12: Mat,
    /// w -> y feedthrough (ny x nw).
    pub d21: Mat,
}

impl GenPlant {
    /// Checks shapes and finiteness; `d22`, if given, must be zero.
    #[allow(clippy::too_many_arguments)]
    pub fn new(
        a: Mat,
        b1: Mat,
        b2: Mat,
        c1: Mat,
        c2: Mat,
        d11: Mat,
        d12: Mat,
        d21: Mat,
        d22: Option<&Mat>,
    ) -> Result<Self, HinfError> {
        let nx = a.nrows();
        let (nw, nu, nz, ny) = (b1.ncols(), b2.ncols(), c1.nrows(), c2.nrows());
        let shapes: [(&str, &Mat, (usize, usize)); 8] = [
            ("a", &a, (nx, nx)),
            ("b1", &b1, (nx, nw)),
            ("b2", &b2, (nx, nu)),
            ("c1", &c1, (nz, nx)),
            ("c2", &c2, (ny, nx)),
            ("d11", &d11, (nz, nw)),
            ("d12", &d12, (nz, nu)),
            ("d21", &d21, (ny, nw)),
        ];
        for (name, m, want) in shapes {
            if m.shape() != want {
                return Err(HinfError::BadProblem(format!(
                    "plant matrix {name} must be {}x{} but is {}x{}",
                    want.0,
                    want.1,
                    m.nrows(),
                    m.ncols()
                )));
            }
            if let Some(i) = m.iter().position(|v| !v.is_finite()) {
                return Err(HinfError::BadProblem(format!(
                    "plant matrix {name} has a non-finite entry at ({}, {})",
                    i % m.nrows().max(1),
                    i / m.nrows().max(1)
                )));
            }
        }
        if nu == 0 || ny == 0 || nw == 0 || nz == 0 {
            return Err(HinfError::BadProblem(format!(
                "plant needs at least one of each signal: nw {nw}, nu {nu}, nz {nz}, ny {ny}"
            )));
        }
        if let Some(d22) = d22 {
            if d22.shape() != (ny, nu) {
                return Err(HinfError::BadProblem(format!(
                    "plant matrix d22 must be {ny}x{nu} but is {}x{}",
                    d22.nrows(),
                    d22.ncols()
                )));
            }
            if d22.iter().any(|v| *v != 0.0) {
                return Err(HinfError::BadProblem(
                    "plant matrix d22 must be zero (u -> y feedthrough is not supported)".into(),
                ));
            }
        }
        Ok(Self {
            a,
            b1,
            b2,
            c1,
            c2,
            d11,
            d12,
            d21,
        })
    }

    /// Number of states.
    pub fn nx(&self) -> usize {
        self.a.nrows()
    }
    /// Number of control inputs.
    pub fn nu(&self) -> usize {
        self.b2.ncols()
    }
    /// Number of measurements.
    pub fn ny(&self) -> usize {
        self.c2.nrows()
    }
}

/// One objective channel: `scale * ||T(K)||inf`.
#[derive(Clone, Debug)]
pub struct Channel {
    /// Name used in reports.
    pub name: String,
    /// The generalised plant of this channel.
    pub plant: GenPlant,
    /// Positive scale (1 / target).
    pub scale: f64,
}

/// A dynamic controller `x' = A x + B y`, `u = C x + D y`.
#[derive(Clone, Debug, PartialEq)]
pub struct Controller {
    /// k x k.
    pub a: Mat,
    /// k x ny.
    pub b: Mat,
    /// nu x k.
    pub c: Mat,
    /// nu x ny.
    pub d: Mat,
}

impl Controller {
    /// Order k.
    pub fn order(&self) -> usize {
        self.a.nrows()
    }

    /// The controller as a state space with the given signal names.
    pub fn to_state_space<S: AsRef<str>>(
        &self,
        inputs: &[S],
        outputs: &[S],
    ) -> Result<StateSpace<Continuous>, LtiError> {
        StateSpace::with_names(
            self.a.clone(),
            self.b.clone(),
            self.c.clone(),
            self.d.clone(),
            Continuous,
            inputs,
            outputs,
        )
    }
}

/// Parameter layout of a controller of order k with ny inputs and nu outputs.
#[derive(Clone, Copy, Debug)]
pub(super) struct Layout {
    pub(super) k: usize,
    pub(super) ny: usize,
    pub(super) nu: usize,
    pub(super) feed: bool,
}

impl Layout {
    /// The layout of an order-`k` controller of `plant` (its measurements in, its controls out).
    pub(super) fn for_plant(plant: &GenPlant, k: usize, feed: bool) -> Self {
        Layout {
            k,
            ny: plant.ny(),
            nu: plant.nu(),
            feed,
        }
    }

    /// The layout of `ctl` itself.
    pub(super) fn of_controller(ctl: &Controller, feed: bool) -> Self {
        Layout {
            k: ctl.order(),
            ny: ctl.b.ncols().max(ctl.d.ncols()),
            nu: ctl.c.nrows().max(ctl.d.nrows()),
            feed,
        }
    }

    pub(super) fn n(&self) -> usize {
        self.k * self.k
            + self.k * self.ny
            + self.nu * self.k
            + if self.feed { self.nu * self.ny } else { 0 }
    }

    pub(super) fn unpack(&self, p: &[f64]) -> Controller {
        let (k, ny, nu) = (self.k, self.ny, self.nu);
        // Row-major blocks A_K, B_K, C_K, then D_K when free (the order of `pack`).
        let mut it = p.iter().copied();
        let mut block = |r: usize, c: usize| {
            let mut m = Mat::zeros(r, c);
            for i in 0..r {
                for j in 0..c {
                    m[(i, j)] = it.next().unwrap_or(0.0);
                }
            }
            m
        };
        let a = block(k, k);
        let b = block(k, ny);
        let c = block(nu, k);
        let d = if self.feed {
            block(nu, ny)
        } else {
            Mat::zeros(nu, ny)
        };
        Controller { a, b, c, d }
    }

    pub(super) fn pack(&self, c: &Controller) -> Vec<f64> {
        let mut p = Vec::with_capacity(self.n());
        let push = |p: &mut Vec<f64>, m: &Mat| {
            for i in 0..m.nrows() {
                for j in 0..m.ncols() {
                    p.push(m[(i, j)]);
                }
            }
        };
        push(&mut p, &c.a);
        push(&mut p, &c.b);
        push(&mut p, &c.c);
        if self.feed {
            push(&mut p, &c.d);
        }
        p
    }

    /// `K~ = [[D, C], [B, A]]`, (nu + k) x (ny + k).
    pub(super) fn static_gain(&self, c: &Controller) -> Mat {
        let (k, ny, nu) = (self.k, self.ny, self.nu);
        let mut g = Mat::zeros(nu + k, ny + k);
        g.view_mut((0, 0), (nu, ny)).copy_from(&c.d);
        g.view_mut((0, ny), (nu, k)).copy_from(&c.c);
        g.view_mut((nu, 0), (k, ny)).copy_from(&c.b);
        g.view_mut((nu, ny), (k, k)).copy_from(&c.a);
        g
    }

    /// Gradient with respect to `K~` mapped to the parameter vector.
    pub(super) fn grad_of_static(&self, g: &Mat) -> Vec<f64> {
        let (k, ny, nu) = (self.k, self.ny, self.nu);
        let ctl = Controller {
            a: g.view((nu, ny), (k, k)).into_owned(),
            b: g.view((nu, 0), (k, ny)).into_owned(),
            c: g.view((0, ny), (nu, k)).into_owned(),
            d: g.view((0, 0), (nu, ny)).into_owned(),
        };
        self.pack(&ctl)
    }
}

/// A channel's plant augmented for order k.
#[derive(Clone, Debug)]
pub(super) struct Aug {
    a: Mat,
    b1: Mat,
    pub(super) b2: Mat,
    c1: Mat,
    pub(super) c2: Mat,
    d11: Mat,
    pub(super) d12: Mat,
    pub(super) d21: Mat,
    pub(super) scale: f64,
}

impl Aug {
    pub(super) fn new(ch: &Channel, k: usize) -> Self {
        let p = &ch.plant;
        let (nx, nu, ny) = (p.nx(), p.nu(), p.ny());
        let nw = p.b1.ncols();
        let nz = p.c1.nrows();
        let mut a = Mat::zeros(nx + k, nx + k);
        a.view_mut((0, 0), (nx, nx)).copy_from(&p.a);
        let mut b1 = Mat::zeros(nx + k, nw);
        b1.view_mut((0, 0), (nx, nw)).copy_from(&p.b1);
        let mut b2 = Mat::zeros(nx + k, nu + k);
        b2.view_mut((0, 0), (nx, nu)).copy_from(&p.b2);
        let mut c1 = Mat::zeros(nz, nx + k);
        c1.view_mut((0, 0), (nz, nx)).copy_from(&p.c1);
        let mut c2 = Mat::zeros(ny + k, nx + k);
        c2.view_mut((0, 0), (ny, nx)).copy_from(&p.c2);
        for i in 0..k {
            b2[(nx + i, nu + i)] = 1.0;
            c2[(ny + i, nx + i)] = 1.0;
        }
        let mut d12 = Mat::zeros(nz, nu + k);
        d12.view_mut((0, 0), (nz, nu)).copy_from(&p.d12);
        let mut d21 = Mat::zeros(ny + k, nw);
        d21.view_mut((0, 0), (ny, nw)).copy_from(&p.d21);
        Self {
            a,
            b1,
            b2,
            c1,
            c2,
            d11: p.d11.clone(),
            d12,
            d21,
            scale: ch.scale,
        }
    }

    pub(super) fn closed_loop(&self, kt: &Mat) -> (Mat, Mat, Mat, Mat) {
        let b2k = &self.b2 * kt;
        let d12k = &self.d12 * kt;
        (
            &self.a + &b2k * &self.c2,
            &self.b1 + &b2k * &self.d21,
            &self.c1 + &d12k * &self.c2,
            &self.d11 + &d12k * &self.d21,
        )
    }
}

/// Parameter vector of a controller in the order of
/// [`objective_and_gradient`](super::objective_and_gradient).
pub fn pack_controller(ctl: &Controller, feedthrough: bool) -> Vec<f64> {
    Layout::of_controller(ctl, feedthrough).pack(ctl)
}

/// Controller from a parameter vector (inverse of [`pack_controller`]).
pub fn unpack_controller(
    p: &[f64],
    order: usize,
    ny: usize,
    nu: usize,
    feedthrough: bool,
) -> Controller {
    Layout {
        k: order,
        ny,
        nu,
        feed: feedthrough,
    }
    .unpack(p)
}

/// Closed loop of a channel with a controller, as a state space (w -> z).
pub fn closed_loop(plant: &GenPlant, ctl: &Controller) -> Result<StateSpace<Continuous>, LtiError> {
    let ch = Channel {
        name: String::new(),
        plant: plant.clone(),
        scale: 1.0,
    };
    let l = Layout::for_plant(plant, ctl.order(), true);
    let aug = Aug::new(&ch, l.k);
    let (a, b, c, d) = aug.closed_loop(&l.static_gain(ctl));
    StateSpace::new(a, b, c, d, Continuous)
}
