//! The polynomials of one Taylor segment of the dense output, evaluated with their first two
//! derivatives by a two-chain Horner rule, and the energy they hold.

use nalgebra::{Quaternion, SVector, Vector3, Vector4};

use super::ORDER;

/// `k (k - 1) ... (k - n + 1)` for `n` = 0, 1, 2, at `ORDER - m` for `m` in `0..=ORDER`
/// (highest power first, as the coefficients): the factors by which differentiating `n`
/// times multiplies the coefficient of `u^k`.
const DERIVATIVE_WEIGHTS: [[f64; ORDER + 1]; 3] = {
    let mut weights = [[1.0; ORDER + 1]; 3];
    let mut m = 0;
    while m <= ORDER {
        let k = ORDER - m;
        weights[1][m] = k as f64;
        weights[2][m] = (k * k.saturating_sub(1)) as f64;
        m += 1;
    }
    weights
};

/// `sum_k c_k u^k` from the highest coefficient `top` if their number is odd and the pairs
/// `(c_2i+1, c_2i)` below it, highest first, by Horner's rule on the odd and the even powers
/// separately (in `u^2`): two independent chains of half the length, so that a high-order
/// evaluation is not bound by the latency of one chain of dependent multiply-adds.
#[inline(always)]
fn horner<const D: usize>(
    top: Option<SVector<f64, D>>,
    pairs: impl Iterator<Item = (SVector<f64, D>, SVector<f64, D>)>,
    u: f64,
) -> SVector<f64, D> {
    let u2 = u * u;
    let mut even = top.unwrap_or_else(SVector::zeros);
    let mut odd = SVector::zeros();
    for (c_odd, c_even) in pairs {
        odd = odd * u2 + c_odd;
        even = even * u2 + c_even;
    }
    even + odd * u
}

/// [`horner`] of the coefficients `c`, highest power first.
#[inline(always)]
fn sum<const D: usize>(c: &[SVector<f64, D>], u: f64) -> SVector<f64, D> {
    let pairs = c.rchunks_exact(2);
    let top = pairs.remainder().first().copied();
    horner(top, pairs.rev().map(|p| (p[0], p[1])), u)
}

/// [`horner`] of the coefficients `c_k weights_k`, highest power first.
#[inline(always)]
fn weighted_sum<const D: usize>(c: &[SVector<f64, D>], weights: &[f64], u: f64) -> SVector<f64, D> {
    let (pairs, weight_pairs) = (c.rchunks_exact(2), weights.rchunks_exact(2));
    let top = pairs
        .remainder()
        .first()
        .zip(weight_pairs.remainder().first())
        .map(|(c, w)| c * *w);
    let terms = pairs
        .rev()
        .zip(weight_pairs.rev())
        .map(|(c, w)| (c[0] * w[0], c[1] * w[1]));
    horner(top, terms, u)
}

/// The polynomials of one Taylor segment in its local variable `u` in `[0, 1]`: coefficients
/// highest power first, of the same degree for the quaternion and the velocity.
#[derive(Clone, Copy)]
pub(crate) struct Polynomials<'a> {
    /// The rotation quaternion's coefficients, as `(x, y, z, w)`.
    pub q: &'a [Vector4<f64>],
    /// The body angular velocity's (in the interval's scaled time).
    pub w: &'a [Vector3<f64>],
    /// `du/ds`.
    pub inverse_length: f64,
    /// Whether `u` runs over `[-1, 1]` (an expansion that steps both ways), not `[0, 1]`.
    pub both_ways: bool,
}

impl Polynomials<'_> {
    /// The (unnormalised) rotation quaternion at `u`.
    #[inline]
    pub fn quaternion(&self, u: f64) -> Quaternion<f64> {
        Quaternion::from(sum(self.q, u))
    }

    /// The `N`-th derivative (0, 1 or 2) of `W` with respect to the scaled time `s`, at `u`.
    #[inline]
    pub fn velocity_derivative<const N: usize>(&self, u: f64) -> Vector3<f64> {
        let degree = self.w.len() - 1;
        let (Some(w), Some(weights)) = (
            self.w.get(..self.w.len().saturating_sub(N)),
            DERIVATIVE_WEIGHTS[N].get(ORDER - degree..=ORDER - N),
        ) else {
            return Vector3::zeros();
        };
        let v = if N == 0 {
            sum(w, u)
        } else {
            weighted_sum(w, weights, u)
        };
        v * self.inverse_length.powi(N as i32)
    }

    /// `integral |W'(s)|^2 ds` over the segment.
    pub fn acceleration_energy(&self) -> f64 {
        // W'(s) = sum_k d_k u^(k-1) / length with d_k = k w_k, and ds = length du, so the
        // integral is sum_(k,l) d_k.d_l / (k + l - 1) / length: summed along the anti-diagonals
        // k + l = m + 1, each pair once, it divides 2 order - 1 times rather than order^2.
        // Over u in [-1, 1] the integral of u^(m-1) is 2 / m for odd m and 0 for even m.
        let n = self.w.len() - 1;
        let mut d = [Vector3::zeros(); ORDER + 1];
        for (k, dk) in d.iter_mut().enumerate().take(n + 1).skip(1) {
            *dk = self.w[n - k] * k as f64;
        }
        let mut total = 0.0;
        for m in 1..2 * n {
            let first = m.saturating_sub(n - 1).max(1);
            let mut diagonal = 0.0;
            let (mut k, mut l) = (first, m + 1 - first);
            while k < l {
                diagonal += 2.0 * d[k].dot(&d[l]);
                k += 1;
                l -= 1;
            }
            if k == l {
                diagonal += d[k].norm_squared();
            }
            total += match (self.both_ways, m % 2) {
                (false, _) => diagonal / m as f64,
                (true, 1) => 2.0 * diagonal / m as f64,
                (true, _) => 0.0,
            };
        }
        total * self.inverse_length.abs()
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3::taylor::{record, record_both_ways, State, ACCURATE};

    /// Coefficients of every degree up to `ORDER` from a fixed sequence of well-spread values.
    fn coefficients(len: usize) -> Vec<Vector3<f64>> {
        (0..len)
            .map(|j| {
                let x = (j as f64 + 1.0) * 0.618_033_988_749_895;
                Vector3::new(x.sin(), (2.0 * x).cos() - 0.3, 1.0 / (1.0 + x))
            })
            .collect()
    }

    #[test]
    fn two_chains_agree_with_the_power_sum_and_its_derivatives() {
        // Against sum_k c_k u^k written out term by term (highest power first), for odd and
        // even numbers of coefficients, and the first two derivatives likewise.
        for len in 1..=ORDER + 1 {
            let c = coefficients(len);
            let degree = len - 1;
            let p = Polynomials {
                q: &[],
                w: &c,
                inverse_length: 1.0,
                both_ways: false,
            };
            for u in [0.0_f64, 0.3, 0.77, 1.0] {
                let falling = |k: usize, n: usize| (0..n).map(|i| (k - i) as f64).product::<f64>();
                // The sum and the sum of the terms' sizes, which bounds its rounding error.
                let direct = |n: usize| {
                    (n..=degree).fold((Vector3::zeros(), 0.0), |(sum, size), k| {
                        let term = c[degree - k] * (falling(k, n) * u.powi((k - n) as i32));
                        (sum + term, size + term.amax())
                    })
                };
                let evaluated = [
                    p.velocity_derivative::<0>(u),
                    p.velocity_derivative::<1>(u),
                    p.velocity_derivative::<2>(u),
                ];
                for (n, value) in evaluated.iter().enumerate() {
                    let (expected, size) = direct(n);
                    let tolerance = 4.0 * f64::EPSILON * (len + 2) as f64 * size;
                    assert!(
                        (value - expected).amax() <= tolerance,
                        "degree {degree}, derivative {n}, u = {u}: {value:?} against {expected:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn acceleration_energy_matches_quadrature_of_the_samples() {
        // Composite Simpson on |W'|^2 from the dense output's own derivative, 2000 panels, for
        // the segments of a flow from the start and of one both ways from the midpoint.
        let s = State {
            q: nalgebra::Quaternion::identity(),
            w: Vector3::new(0.5, -0.3, 1.2),
            a: Vector3::new(2.0, 1.0, -1.0),
        };
        let c = Vector3::new(3.0, -2.0, 0.5);
        let (_, forward) = record(&s, &c, 1.0, ACCURATE).unwrap();
        assert!(forward.len() >= 2);
        let small = State {
            w: s.w * 0.4,
            a: s.a * 0.4,
            ..s
        };
        let (_, _, both_ways) =
            record_both_ways(&small, &(c * 0.4), ACCURATE, |_| Quaternion::identity()).unwrap();
        // One segment both ways, and (at this size) one step further each way.
        assert_eq!(both_ways.len(), 3);
        assert!(both_ways[1].polynomials().both_ways);
        for seg in forward.iter().chain(&both_ways) {
            let lowest = if seg.polynomials().both_ways {
                -1.0
            } else {
                0.0
            };
            let panels = 2000;
            let width = (1.0 - lowest) / panels as f64;
            let f = |i: usize| {
                seg.velocity_derivative(lowest + i as f64 * width, 1)
                    .norm_squared()
            };
            let simpson: f64 = (0..panels / 2)
                .map(|j| f(2 * j) + 4.0 * f(2 * j + 1) + f(2 * j + 2))
                .sum::<f64>()
                * width
                / 3.0;
            // velocity_derivative is d/ds; the energy is integral ds = length du.
            let expected = simpson * seg.length.abs();
            let energy = seg.polynomials().acceleration_energy();
            assert!(
                (energy - expected).abs() < 1e-10 * expected,
                "{energy} against {expected}"
            );
        }
    }
}
