//! The knot rates of scipy's `RotationSpline`: on each interval a cubic in the rotation vector
//! `r(t)` of `x_k^-1 x(t)`, C2 in the angular velocity at the knots, with the end rates given
//! (scipy takes the end chords over their intervals), and the cubic of each interval
//! ([`RotationVectorCubic`]). The Hermite spline through the keyframes with these rates, its
//! pieces followed along scipy's, is in the winding class of scipy's curve, and a descent of
//! `Phi` from it ends below scipy's energy: the start that keeps the C2 spline below scipy's
//! curve wherever those pieces solve.
//!
//! The system is that of scipy's reference (Smooth Attitude Interpolation, N. Mayorov, 2019):
//! the C2 conditions are linear in the rates but for a term quadratic in the rotation vectors'
//! derivatives, which a fixed-point iteration updates.

use nalgebra::{Matrix3, Vector3, U3};

use crate::numerics::block_tridiagonal::BlockTridiagonal;

/// Fixed-point iterations and their relative tolerance (scipy's).
const ITERATIONS: usize = 10;
const TOLERANCE: f64 = 1e-9;
/// Below this angle the coefficients are their Taylor series (as scipy's).
const SMALL: f64 = 1e-4;
/// Gauss-Legendre nodes on `[-1, 1]` and weights, five points (exact to degree nine).
const GAUSS_LEGENDRE_5: [(f64, f64); 5] = [
    (-0.906_179_845_938_664, 0.236_926_885_056_189_1),
    (-0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.0, 0.568_888_888_888_888_9),
    (0.538_469_310_105_683_1, 0.478_628_670_499_366_5),
    (0.906_179_845_938_664, 0.236_926_885_056_189_1),
];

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

/// The body angular velocity at every knot (rad/s) of the rotation-vector spline with interval
/// lengths `h`, chords `r` (`log(x_k^-1 x_(k+1))`) and end rates `start` and `end`; `None` if
/// its linear system is singular (it is diagonally dominant, so only for non-finite data).
pub(crate) fn knot_rates(
    h: &[f64],
    r: &[Vector3<f64>],
    start: Vector3<f64>,
    end: Vector3<f64>,
) -> Option<Vec<Vector3<f64>>> {
    let m = h.len();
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

/// The rotation-vector cubic of one interval in scaled time: `r(s) = c0 s^3 + c1 s^2 + w0 s`,
/// the rotation vector of `x0^-1 x(s)`, from `r(0) = 0` with body velocity `w0` to `r(1) =`
/// the chord with body velocity `w1` (scipy's piece, with its rates). A smooth curve meeting
/// the Hermite data, whose heads `[0, sigma]` are Hermite problems trivial for small `sigma`.
pub(crate) struct RotationVectorCubic {
    w0: Vector3<f64>,
    c0: Vector3<f64>,
    c1: Vector3<f64>,
}

impl RotationVectorCubic {
    /// The cubic with chord `r` and scaled knot velocities `w0`, `w1`.
    pub fn new(r: &Vector3<f64>, w0: &Vector3<f64>, w1: &Vector3<f64>) -> Self {
        let end = rotvec_dot_per_rate(r) * w1;
        Self {
            w0: *w0,
            c0: -2.0 * r + w0 + end,
            c1: 3.0 * r - 2.0 * w0 - end,
        }
    }

    /// The rotation vector and the body velocity at `s`.
    pub fn at(&self, s: f64) -> (Vector3<f64>, Vector3<f64>) {
        let (r, r_dot) = self.rotation_vector(s);
        (r, rate_per_rotvec_dot(&r) * r_dot)
    }

    /// `r(s)` and `r'(s)`.
    fn rotation_vector(&self, s: f64) -> (Vector3<f64>, Vector3<f64>) {
        let r = ((self.c0 * s + self.c1) * s + self.w0) * s;
        let r_dot = (self.c0 * (3.0 * s) + self.c1 * 2.0) * s + self.w0;
        (r, r_dot)
    }

    /// `Phi` of this curve in scaled time, `int_0^1 |W'|^2 ds`: Gauss-Legendre quadrature on
    /// panels of at most a radian of `r`'s growth, good to about 1e-9 relative.
    pub fn energy(&self) -> f64 {
        let growth = self.w0.norm() + self.c0.norm() * 3.0 + self.c1.norm() * 2.0;
        let panels = (growth.ceil() as usize).clamp(2, 4096);
        let width = 1.0 / panels as f64;
        (0..panels)
            .map(|p| {
                GAUSS_LEGENDRE_5
                    .iter()
                    .map(|&(node, weight)| {
                        let s = (p as f64 + 0.5 + 0.5 * node) * width;
                        let (r, r_dot) = self.rotation_vector(s);
                        let r_ddot = self.c0 * (6.0 * s) + self.c1 * 2.0;
                        let w_dot = rate_per_rotvec_dot(&r) * r_ddot + quadratic_term(&r, &r_dot);
                        weight * w_dot.norm_squared()
                    })
                    .sum::<f64>()
                    * (0.5 * width)
            })
            .sum()
    }

    /// The same curve with every rotation vector scaled by `mu`: as `mu -> 0` its Hermite
    /// problem flattens into the Lie algebra's, whose cubic it is.
    pub fn scaled(&self, mu: f64) -> Self {
        Self {
            w0: self.w0 * mu,
            c0: self.c0 * mu,
            c1: self.c1 * mu,
        }
    }

    /// The unknowns `(W'(0), C)` of the Hermite problem that start Newton on the Riemannian
    /// cubic nearest this curve: `W'(0) = 2 c1` and `W''(0) = 6 c0 - w0 x c1`, and the reduced
    /// equation `W'' = W' x W + C` gives `C`.
    pub fn unknowns(&self) -> [f64; 6] {
        let a0 = 2.0 * self.c1;
        let c = 6.0 * self.c0 - self.w0.cross(&self.c1) - a0.cross(&self.w0);
        [a0.x, a0.y, a0.z, c.x, c.y, c.z]
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3;

    #[test]
    fn cubic_meets_its_data_and_its_derivative_is_its_velocity() {
        let r = Vector3::new(1.2, -0.7, 2.1);
        let (w0, w1) = (Vector3::new(3.0, 1.0, -2.0), Vector3::new(-4.0, 0.5, 6.0));
        let cubic = RotationVectorCubic::new(&r, &w0, &w1);
        let (start, v0) = cubic.at(0.0);
        let (end, v1) = cubic.at(1.0);
        assert!(start.norm() == 0.0 && (v0 - w0).norm() < 1e-14);
        assert!((end - r).norm() < 1e-14 && (v1 - w1).norm() < 1e-13);
        // The body velocity is x^-1 x' of x = exp(r(s)), by central differences.
        let s = 0.37;
        let d = 1e-6;
        let (a, _) = cubic.at(s - d);
        let (b, _) = cubic.at(s + d);
        let numeric = so3::log(&(so3::exp(&a).inverse() * so3::exp(&b))) / (2.0 * d);
        assert!((numeric - cubic.at(s).1).norm() < 1e-7);
    }

    #[test]
    fn energy_is_the_integral_of_the_squared_acceleration_of_the_velocity() {
        // Against the composite Simpson rule on W' by central differences of `at`'s velocity,
        // for a mild cubic and one turning several times.
        for (r, w0, w1) in [
            (
                Vector3::new(0.3, -0.2, 0.5),
                Vector3::new(0.4, 0.1, -0.3),
                Vector3::new(-0.2, 0.6, 0.1),
            ),
            (
                Vector3::new(1.2, -0.7, 2.1),
                Vector3::new(9.0, 3.0, -6.0),
                Vector3::new(-12.0, 1.5, 18.0),
            ),
        ] {
            let cubic = RotationVectorCubic::new(&r, &w0, &w1);
            let (steps, d) = (20_000, 1e-5);
            let squared = |s: f64| {
                let (lo, hi) = ((s - d).max(0.0), (s + d).min(1.0));
                ((cubic.at(hi).1 - cubic.at(lo).1) / (hi - lo)).norm_squared()
            };
            let simpson: f64 = (0..=steps)
                .map(|i| {
                    let weight = if i == 0 || i == steps {
                        1.0
                    } else if i % 2 == 1 {
                        4.0
                    } else {
                        2.0
                    };
                    weight * squared(i as f64 / steps as f64)
                })
                .sum::<f64>()
                / (3.0 * steps as f64);
            let energy = cubic.energy();
            assert!(
                (energy - simpson).abs() < 1e-6 * simpson,
                "{energy} against {simpson}"
            );
        }
    }
}
