//! The two-point Hermite problem on any [`Manifold`], by Newton shooting.
//!
//! In scaled time `s` in `[0, 1]`, given the end points `x0`, `x1` and the scaled velocities
//! `W0`, `W1`, find `V2(0)` and `V3(0)` (in the tangent basis at `x0`: `2d` unknowns) such
//! that the solution of the ambient system meets `V1(1) = W1` and `x(1) = x1`. Both
//! conditions are read in the tangent basis at `x1` (`2d` equations: a chart of the manifold
//! near `x1`), with an ambient check that the end point really is `x1`. The Jacobian comes from
//! the variational equations. The first guess is the Euclidean cubic in the tangent space at
//! `x0` (exp/log coordinates); damped by backtracking, and if that fails, continued in the data
//! from the trivial problem.

use nalgebra::{DMatrix, DVector};

use crate::ambient::flow::{self, State, Trajectory, Variation};
use crate::ambient::manifold::Manifold;
use crate::numerics::continuation;

/// Residuals below this (times the data's scale) end the iteration.
const TARGET: f64 = 1e-14;
/// Residuals below this (times the data's scale) count as converged.
const ACCEPT: f64 = 1e-12;
const MAX_ITERATIONS: usize = 40;
const MIN_DAMPING: f64 = 1.0 / 1024.0;
/// The residual reads `x(1) - x1` in the tangent basis at `x1`, a chart near `x1` only: a
/// solution must also have `x(1)` this close to `x1` in ambient coordinates (times the scale).
/// Loose, since input points may be off the manifold by up to the membership tolerance, which
/// no `x(1)` on it can match more closely; it rejects the far solutions (such as the antipode
/// on a sphere), which are off by order one.
const CHART: f64 = 1e-6;

/// A knot point with its tangent basis `E` (`m x d`) and the dual rows `E^T G`, so that the
/// coordinates of a tangent vector `v` are `dual * v`.
#[derive(Clone, Debug)]
pub(crate) struct Knot {
    pub x: DVector<f64>,
    pub basis: DMatrix<f64>,
    pub dual: DMatrix<f64>,
}

impl Knot {
    pub fn new<M: Manifold>(manifold: &M, x: DVector<f64>) -> Self {
        let basis = manifold.tangent_basis(&x);
        let m = x.len();
        let dual = DMatrix::from_fn(basis.ncols(), m, |i, j| {
            let unit = DVector::from_fn(m, |r, _| if r == j { 1.0 } else { 0.0 });
            manifold.inner(&basis.column(i).into_owned(), &unit)
        });
        Self { x, basis, dual }
    }
}

/// The data of one interval, in scaled time (ambient velocities).
pub(crate) struct HermiteData<'a, M: Manifold> {
    pub manifold: &'a M,
    pub start: &'a Knot,
    pub end: &'a Knot,
    pub w0: DVector<f64>,
    pub w1: DVector<f64>,
}

/// The result of one shot. With `with_velocity`, the Jacobians have `3d` columns (the first-knot
/// velocity coordinates, then the unknowns), otherwise `2d`.
pub(crate) struct Shot {
    /// `(E1^T G (V1(1) - W1), E1^T G (x(1) - x1))`.
    pub residual: DVector<f64>,
    pub jacobian: DMatrix<f64>,
    /// The ambient distance of `x(1)` from `x1` (the chart's check).
    miss: f64,
    /// `V2(1)` in the basis at `x1`, and its Jacobian.
    pub end_acceleration: DVector<f64>,
    pub end_acceleration_jacobian: DMatrix<f64>,
}

impl<M: Manifold> HermiteData<'_, M> {
    fn d(&self) -> usize {
        self.start.basis.ncols()
    }

    /// The largest scaled velocity component, at least 1.
    pub(crate) fn velocity_scale(&self) -> f64 {
        1.0_f64.max(self.w0.amax()).max(self.w1.amax())
    }

    fn scale(&self) -> f64 {
        self.velocity_scale().max(self.end.x.amax())
    }

    fn start_state(&self, p: &DVector<f64>) -> State {
        let (d, e) = (self.d(), &self.start.basis);
        State {
            y: [
                self.start.x.clone(),
                self.w0.clone(),
                e * p.rows(0, d),
                e * p.rows(d, d),
            ],
        }
    }

    /// The Euclidean cubic in the tangent space at `x0`, with `W1` carried there by projection.
    pub fn first_guess(&self) -> DVector<f64> {
        let m = self.manifold;
        let r = m
            .log(&self.start.x, &self.end.x)
            .unwrap_or_else(|| DVector::zeros(self.start.x.len()));
        let w1 = m.project_tangent(&self.start.x, &self.w1);
        let a = &r * 6.0 - &self.w0 * 4.0 - &w1 * 2.0;
        let c = (&self.w0 + &w1) * 6.0 - &r * 12.0;
        let dual = &self.start.dual;
        let mut p = DVector::zeros(2 * self.d());
        p.rows_mut(0, self.d()).copy_from(&(dual * a));
        p.rows_mut(self.d(), self.d()).copy_from(&(dual * c));
        p
    }

    /// Integrates from the unknowns `p` and forms the residual and its derivatives.
    pub fn shoot(&self, p: &DVector<f64>, with_velocity: bool) -> Option<Shot> {
        let (d, m) = (self.d(), self.start.x.len());
        let columns = if with_velocity { 3 * d } else { 2 * d };
        let offset = columns - 2 * d;
        let mut variation = Variation {
            y: std::array::from_fn(|_| DMatrix::zeros(m, columns)),
        };
        let e = &self.start.basis;
        if with_velocity {
            variation.y[1].columns_mut(0, d).copy_from(e);
        }
        variation.y[2].columns_mut(offset, d).copy_from(e);
        variation.y[3].columns_mut(offset + d, d).copy_from(e);
        let (end, var, _) =
            flow::flow(self.manifold, &self.start_state(p), Some(variation), false)?;
        let var = var?;
        let dual = &self.end.dual;
        let position = &end.y[0] - &self.end.x;
        let mut residual = DVector::zeros(2 * d);
        residual
            .rows_mut(0, d)
            .copy_from(&(dual * (&end.y[1] - &self.w1)));
        residual.rows_mut(d, d).copy_from(&(dual * &position));
        let mut jacobian = DMatrix::zeros(2 * d, columns);
        jacobian.rows_mut(0, d).copy_from(&(dual * &var.y[1]));
        jacobian.rows_mut(d, d).copy_from(&(dual * &var.y[0]));
        let finite = residual
            .iter()
            .chain(jacobian.iter())
            .all(|v| v.is_finite());
        finite.then(|| Shot {
            residual,
            jacobian,
            miss: position.amax(),
            end_acceleration: dual * &end.y[2],
            end_acceleration_jacobian: dual * &var.y[2],
        })
    }

    /// The dense output from the unknowns `p`.
    pub fn trajectory(&self, p: &DVector<f64>) -> Trajectory {
        flow::flow(self.manifold, &self.start_state(p), None, true)
            .and_then(|(_, _, t)| t)
            .expect("a converged flow integrates again")
    }
}

/// A converged interval.
pub(crate) struct HermiteSolution {
    pub unknowns: DVector<f64>,
    pub shot: Shot,
}

/// Damped Newton from `guess`; `Err` carries the smallest residual reached.
pub(crate) fn newton<M: Manifold>(
    data: &HermiteData<'_, M>,
    guess: DVector<f64>,
    with_velocity: bool,
) -> Result<HermiteSolution, f64> {
    let scale = data.scale();
    let d = data.d();
    let converged =
        |shot: &Shot| shot.residual.amax() <= ACCEPT * scale && shot.miss <= CHART * scale;
    let mut p = guess;
    let mut shot = data.shoot(&p, with_velocity).ok_or(f64::INFINITY)?;
    let mut norm = shot.residual.amax();
    for _ in 0..MAX_ITERATIONS {
        if norm <= TARGET * scale {
            break;
        }
        let columns = shot.jacobian.ncols();
        let unknowns = shot.jacobian.columns(columns - 2 * d, 2 * d).into_owned();
        let Some(step) = unknowns.lu().solve(&-&shot.residual) else {
            return Err(norm);
        };
        let mut damping = 1.0;
        loop {
            let trial = &p + &step * damping;
            if let Some(next) = data.shoot(&trial, with_velocity) {
                let next_norm = next.residual.amax();
                if next_norm < norm {
                    p = trial;
                    shot = next;
                    norm = next_norm;
                    break;
                }
            }
            damping *= 0.5;
            if damping < MIN_DAMPING {
                // No further progress: converged to rounding, or stuck.
                return if converged(&shot) {
                    Ok(HermiteSolution { unknowns: p, shot })
                } else {
                    Err(norm)
                };
            }
        }
    }
    if converged(&shot) {
        Ok(HermiteSolution { unknowns: p, shot })
    } else {
        Err(norm)
    }
}

/// Continuation in the data: from rest at `x0` (`lambda = 0`) to the given problem
/// (`lambda = 1`) along the geodesic from `x0` to `x1`, each solve started from the
/// extrapolated previous solutions.
fn continued<M: Manifold>(
    data: &HermiteData<'_, M>,
    with_velocity: bool,
) -> Result<HermiteSolution, f64> {
    let m = data.manifold;
    let chord = m.log(&data.start.x, &data.end.x).ok_or(f64::INFINITY)?;
    let problem = |lambda: f64| {
        let x1 = if lambda >= 1.0 {
            data.end.x.clone()
        } else {
            m.exp(&data.start.x, &(&chord * lambda))
        };
        let w1 = m.project_tangent(&x1, &data.w1) * lambda;
        (Knot::new(m, x1), data.w0.clone() * lambda, w1)
    };
    continuation::from_rest(
        DVector::zeros(2 * data.d()),
        |s: &HermiteSolution| &s.unknowns,
        |next, guess| {
            let (end, w0, w1) = problem(next);
            let scaled = HermiteData {
                manifold: m,
                start: data.start,
                end: if next >= 1.0 { data.end } else { &end },
                w0,
                w1,
            };
            let guess = guess.unwrap_or_else(|| scaled.first_guess());
            newton(&scaled, guess, with_velocity)
        },
    )
}

/// Solves the Hermite problem from `guess` (the Euclidean cubic in exp/log coordinates if
/// `None`); `Err` carries the smallest residual reached.
pub(crate) fn solve<M: Manifold>(
    data: &HermiteData<'_, M>,
    guess: Option<DVector<f64>>,
    with_velocity: bool,
) -> Result<HermiteSolution, f64> {
    let guess = guess.unwrap_or_else(|| data.first_guess());
    newton(data, guess, with_velocity)
        .or_else(|first| continued(data, with_velocity).map_err(|second| first.min(second)))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ambient::manifold::{Euclidean, Hyperbolic, Sphere};

    fn data_on<M: Manifold>(m: &M, x0: Vec<f64>, x1: Vec<f64>, w0: Vec<f64>, w1: Vec<f64>) {
        let (k0, k1) = (
            Knot::new(m, m.project_point(&DVector::from_vec(x0)).unwrap()),
            Knot::new(m, m.project_point(&DVector::from_vec(x1)).unwrap()),
        );
        let data = HermiteData {
            manifold: m,
            w0: m.project_tangent(&k0.x, &DVector::from_vec(w0)),
            w1: m.project_tangent(&k1.x, &DVector::from_vec(w1)),
            start: &k0,
            end: &k1,
        };
        let solution = solve(&data, None, true).unwrap();
        assert!(solution.shot.residual.amax() < 1e-12);
        let t = data.trajectory(&solution.unknowns);
        assert!((t.component(0, 1.0) - &k1.x).amax() < 1e-12);
        assert!((t.component(1, 1.0) - &data.w1).amax() < 1e-12);
        assert!((t.component(1, 0.0) - &data.w0).amax() < 1e-15);
    }

    #[test]
    fn converges_on_each_space() {
        data_on(
            &Euclidean::new(3),
            vec![0.0, 1.0, 2.0],
            vec![1.0, -1.0, 0.5],
            vec![1.0, 2.0, 3.0],
            vec![-1.0, 0.0, 1.0],
        );
        data_on(
            &Sphere::new(2),
            vec![1.0, 0.0, 0.0],
            vec![0.0, 1.0, 0.3],
            vec![0.0, 1.0, 2.0],
            vec![-1.5, 0.2, 1.0],
        );
        data_on(
            &Sphere::new(3),
            vec![1.0, 0.2, 0.0, -0.3],
            vec![-0.2, 1.0, 0.3, 0.5],
            vec![0.0, 1.0, 2.0, -1.0],
            vec![-1.5, 0.2, 1.0, 0.0],
        );
        data_on(
            &Hyperbolic::new(2),
            vec![1.5, 0.5, 0.8],
            vec![2.0, -1.0, 1.5],
            vec![0.0, 1.0, 2.0],
            vec![0.0, -0.5, 1.0],
        );
    }
}
