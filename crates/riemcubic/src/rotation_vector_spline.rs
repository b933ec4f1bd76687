//! The knot rates of scipy's `RotationSpline`: on each interval a cubic in the rotation vector
//! `r(t)` of `x_k^-1 x(t)`, C2 in the angular velocity at the knots, with the end rates given
//! (scipy takes the end chords over their intervals). The Hermite spline through the keyframes
//! with these rates is in the winding class of scipy's curve, and a descent of `Phi` from it
//! ends below its energy: the start that makes the C2 spline never worse than scipy's curve.
//!
//! The system is that of scipy's reference (Smooth Attitude Interpolation, N. Mayorov, 2019):
//! the C2 conditions are linear in the rates but for a term quadratic in the rotation vectors'
//! derivatives, which a fixed-point iteration updates.

use nalgebra::{Matrix3, UnitQuaternion, Vector3, U3};

use crate::block_tridiagonal::BlockTridiagonal;
use crate::so3;

/// Fixed-point iterations and their relative tolerance (scipy's).
const ITERATIONS: usize = 10;
const TOLERANCE: f64 = 1e-9;
/// Below this angle the coefficients are their Taylor series (as scipy's).
const SMALL: f64 = 1e-4;

/// `(I - k1 hat(r) + k2 hat(r)^2)`: body angular velocity per unit of `r'` at `r`.
fn rate_per_rotvec_dot(r: &Vector3<f64>) -> Matrix3<f64> {
    let t = r.norm();
    let (k1, k2) = if t > SMALL {
        ((1.0 - t.cos()) / (t * t), (t - t.sin()) / (t * t * t))
    } else {
        (0.5 - t * t / 24.0, 1.0 / 6.0 - t * t / 120.0)
    };
    let s = r.cross_matrix();
    Matrix3::identity() - s * k1 + s * s * k2
}

/// The inverse of [`rate_per_rotvec_dot`]: `r'` per unit of body angular velocity at `r`.
fn rotvec_dot_per_rate(r: &Vector3<f64>) -> Matrix3<f64> {
    let t = r.norm();
    let k = if t > SMALL {
        (1.0 - 0.5 * t / (0.5 * t).tan()) / (t * t)
    } else {
        1.0 / 12.0 + t * t / 720.0
    };
    let s = r.cross_matrix();
    Matrix3::identity() + s * 0.5 + s * s * k
}

/// The part of the angular acceleration quadratic in `r'`, at `r`.
fn quadratic_term(r: &Vector3<f64>, r_dot: &Vector3<f64>) -> Vector3<f64> {
    let t = r.norm();
    let (k1, k2, k3) = if t > SMALL {
        let (s, c) = t.sin_cos();
        (
            (-t * s - 2.0 * (c - 1.0)) / t.powi(4),
            (-2.0 * t + 3.0 * s - t * c) / t.powi(5),
            (t - s) / t.powi(3),
        )
    } else {
        (
            1.0 / 12.0 - t * t / 180.0,
            -1.0 / 60.0 + t * t / 12604.0,
            1.0 / 6.0 - t * t / 120.0,
        )
    };
    let cp = r.cross(r_dot);
    r.dot(r_dot) * (cp * k1 + r.cross(&cp) * k2) + r_dot.cross(&cp) * k3
}

/// The body angular velocity at every knot (rad/s) of the rotation-vector spline with end
/// rates `start` and `end`; `None` if its linear system is singular (it is diagonally dominant,
/// so only for non-finite data).
pub(crate) fn knot_rates(
    times: &[f64],
    rotations: &[UnitQuaternion<f64>],
    start: Vector3<f64>,
    end: Vector3<f64>,
) -> Option<Vec<Vector3<f64>>> {
    let m = times.len() - 1;
    let h: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    let r: Vec<Vector3<f64>> = rotations
        .windows(2)
        .map(|pair| so3::log(&(pair[0].inverse() * pair[1])))
        .collect();
    if m == 1 {
        return Some(vec![start, end]);
    }
    let to_rotvec_dot: Vec<Matrix3<f64>> = r.iter().map(rotvec_dot_per_rate).collect();
    let to_rate: Vec<Matrix3<f64>> = r.iter().map(rate_per_rotvec_dot).collect();
    // Row j is the C2 condition at knot j + 1, in the rates of knots 1..m-1.
    let mut system = BlockTridiagonal::<U3>::with_capacity(m - 1);
    let mut constant = Vec::with_capacity(m - 1);
    for j in 0..m - 1 {
        system.lower.push(to_rate[j] * (2.0 / h[j]));
        system
            .diag
            .push(Matrix3::identity() * (4.0 * (1.0 / h[j] + 1.0 / h[j + 1])));
        system.upper.push(to_rotvec_dot[j + 1] * (2.0 / h[j + 1]));
        constant.push((r[j] / (h[j] * h[j]) + r[j + 1] / (h[j + 1] * h[j + 1])) * 6.0);
    }
    constant[0] -= to_rate[0] * start * (2.0 / h[0]);
    constant[m - 2] -= to_rotvec_dot[m - 1] * end * (2.0 / h[m - 1]);
    let factored = system.factor(false)?;

    let mut rates: Vec<Vector3<f64>> = (0..m).map(|k| r[k] / h[k]).collect();
    rates[m - 1] = end;
    // `rates[j]` is the rate at knot j + 1.
    for _ in 0..ITERATIONS {
        let rhs: Vec<Vector3<f64>> = (0..m - 1)
            .map(|j| constant[j] - quadratic_term(&r[j], &(to_rotvec_dot[j] * rates[j])))
            .collect();
        let next = factored.solve(&rhs)?;
        let settled = next.iter().zip(&rates).all(|(a, b)| {
            (a - b)
                .iter()
                .zip(a.iter())
                .all(|(d, x)| d.abs() < TOLERANCE * (1.0 + x.abs()))
        });
        rates[..m - 1].copy_from_slice(&next);
        if settled {
            break;
        }
    }
    let mut knots = Vec::with_capacity(m + 1);
    knots.push(start);
    knots.extend_from_slice(&rates);
    knots
        .iter()
        .all(|v| v.iter().all(|x| x.is_finite()))
        .then_some(knots)
}

/// The unknowns `(W'(0), C)` of the Hermite problem (scaled time) that start Newton on the
/// Riemannian cubic nearest the rotation-vector cubic of the interval with chord `r` and scaled
/// knot velocities `w0`, `w1`: that cubic `R(s) = C0 s^3 + C1 s^2 + w0 s` has `W'(0) = 2 C1`
/// and `W''(0) = 6 C0 - w0 x C1`, and the reduced equation `W'' = W' x W + C` gives `C`.
pub(crate) fn piece_guess(r: &Vector3<f64>, w0: &Vector3<f64>, w1: &Vector3<f64>) -> [f64; 6] {
    let end = rotvec_dot_per_rate(r) * w1;
    let c0 = -2.0 * r + w0 + end;
    let c1 = 3.0 * r - 2.0 * w0 - end;
    let a0 = 2.0 * c1;
    let c = 6.0 * c0 - w0.cross(&c1) - a0.cross(w0);
    [a0.x, a0.y, a0.z, c.x, c.y, c.z]
}
