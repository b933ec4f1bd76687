//! An interval's flow as one Taylor series about its midpoint, corrected by first variations
//! rather than integrated again, with the second-order term that the correction leaves out.

use super::*;

/// Scratch space for [`MidpointSeries::correct`]: the series and its variation laid out for
/// the products, and the variation's coefficients.
pub(super) struct Correction {
    pub(super) series: Convolution,
    pub(super) variation: Convolution,
    pub(super) q: [Quaternion<f64>; ORDER + 1],
    pub(super) w: [Vector3<f64>; ORDER + 1],
}

impl Correction {
    pub(super) fn zeros() -> Box<Self> {
        Box::new(Self {
            series: Convolution::zeros(),
            variation: Convolution::zeros(),
            q: [Quaternion::new(0.0, 0.0, 0.0, 0.0); ORDER + 1],
            w: [Vector3::zeros(); ORDER + 1],
        })
    }
}

/// Coefficients of a correction's variation that [`SecondOrder`] keeps: those after decay below
/// a part in 1e5 of the first at the ends (about a tenth an order), well within what an
/// estimate needs.
pub(super) const SECOND_ORDER_TERMS: usize = 6;

/// What adding a first variation to a series ([`MidpointSeries::correct`]) leaves out: the
/// second-order term, at the ends `s = 0` and `s = 1`, to leading order, from the first `W`
/// coefficients `dw` of the variation and `w` of the series (about the midpoint, in
/// `t = s - 1/2`).
///
/// The term `eta` of `W` obeys `eta'' = dW' x dW` and the coupling `W' x eta + eta' x W`
/// to the series, of relative order `|W| t`, left to the caller. The rotation's, `xi2` in
/// `x = x_series exp(xi1 + xi2)` (body frame), obeys `xi2' = eta + xi1 x dW / 2 + xi2 x W`
/// (from `x' = x W` to second order), whose last term turns `xi2` without changing its size;
/// `xi1' = dW + xi1 x W` is the first variation's. The rotation error
/// `log(x(1)^-1 x(0) ...)` adds `-(R^-1 xi1(1/2)) x xi1(-1/2) / 2` from the product of the
/// ends, `R = x_series(1)^-1 x_series(0)`.
pub(crate) struct SecondOrder {
    pub(super) dw: [Vector3<f64>; SECOND_ORDER_TERMS],
    pub(super) w: [Vector3<f64>; SECOND_ORDER_TERMS],
    pub(super) terms: usize,
}

impl SecondOrder {
    pub(super) fn new(dw: &[Vector3<f64>], w: &[Vector3<f64>]) -> Self {
        let terms = dw.len().min(w.len()).min(SECOND_ORDER_TERMS);
        let mut kept = [[Vector3::zeros(); SECOND_ORDER_TERMS]; 2];
        kept[0][..terms].copy_from_slice(&dw[..terms]);
        kept[1][..terms].copy_from_slice(&w[..terms]);
        let [dw, w] = kept;
        Self { dw, w, terms }
    }

    /// A bound on [`Self::estimate`] from the sizes of the coefficients: with
    /// `S = sum |dw_k| / 2^k` and `S' = sum k |dw_k| / 2^(k - 1)` (bounds on the largest entries
    /// of `dW` and `dW'` over the interval; `|u x v| <= 2 |u| |v|` in the largest entry),
    /// `|eta| <= S S' / 4`, and the rotation's terms are below `S S' / 12 + 3 S^2 / 4` (`xi1`
    /// turned by the series keeps the length of `int dW`, within `sqrt 3` of its largest entry).
    pub fn bound(&self) -> f64 {
        let (mut s, mut ds, mut power) = (0.0, 0.0, 1.0);
        for (k, c) in self.dw[..self.terms].iter().enumerate() {
            let size = largest(c);
            ds += k as f64 * size * power * 2.0;
            s += size * power;
            power *= 0.5;
        }
        (s * ds / 4.0).max(s * ds / 12.0 + 0.75 * s * s)
    }

    /// The terms summed from their series' coefficients; `relative` is `R`.
    pub fn estimate(&self, relative: &UnitQuaternion<f64>) -> f64 {
        let (dw, w, n) = (&self.dw, &self.w, self.terms);
        // The coefficients of t^k in dW' x dW (f), of xi1 (xi, from xi[0] = 0) and of t^k in
        // xi1 x dW / 2 (g).
        let mut f = [Vector3::zeros(); SECOND_ORDER_TERMS];
        let mut xi = [Vector3::zeros(); SECOND_ORDER_TERMS + 1];
        let mut g = [Vector3::zeros(); SECOND_ORDER_TERMS];
        for k in 0..n {
            let mut turn = dw[k];
            for j in 0..=k {
                if j + 1 < n {
                    f[k] += dw[j + 1].cross(&dw[k - j]) * (j + 1) as f64;
                }
                turn += xi[j].cross(&w[k - j]);
                g[k] += 0.5 * xi[j].cross(&dw[k - j]);
            }
            xi[k + 1] = turn * RECIPROCALS[k + 1];
        }
        let (mut velocity, mut rotation) = (0.0_f64, 0.0);
        let mut ends = [Vector3::zeros(); 2];
        for (end, t) in [0.5_f64, -0.5].into_iter().enumerate() {
            let (mut eta, mut xi2) = (Vector3::zeros(), Vector3::zeros());
            // t^(k + 1) at order k.
            let mut power = t;
            for k in 0..n {
                let [r1, r2, r3] = [1, 2, 3].map(|i| RECIPROCALS[k + i]);
                ends[end] += xi[k + 1] * power;
                // eta = sum f_k t^(k + 2) / ((k + 1)(k + 2)); xi2 = int (eta + g).
                let power2 = power * t;
                eta += f[k] * (power2 * r1 * r2);
                xi2 += f[k] * (power2 * t * r1 * r2 * r3) + g[k] * (power * r1);
                power = power2;
            }
            velocity = velocity.max(largest(&eta));
            rotation += largest(&xi2);
        }
        let product = 0.5 * (relative.inverse() * ends[0]).cross(&ends[1]);
        velocity.max(rotation + largest(&product))
    }
}

/// `1 / k`, from `k = 1` (`0` at `0`, never read).
pub(super) const RECIPROCALS: [f64; SECOND_ORDER_TERMS + 3] = {
    let mut r = [0.0; SECOND_ORDER_TERMS + 3];
    let mut k = 1;
    while k < r.len() {
        r[k] = 1.0 / k as f64;
        k += 1;
    }
    r
};

/// A knot interval's solution as the one expansion at its midpoint that covers the scaled time
/// `[0, 1]` both ways, for Newton corrections added to the series as their first variation
/// ([`Self::correct`]) rather than integrated again: the flow from the corrected midpoint
/// state differs from the corrected series by terms of the order of the correction squared.
/// The coefficients alone (1.3 kB), without the products' layout.
#[derive(Clone, Debug)]
pub(crate) struct MidpointSeries {
    pub(super) order: usize,
    pub(super) q: [Quaternion<f64>; ORDER + 1],
    pub(super) w: [Vector3<f64>; ORDER + 1],
    pub(super) velocity_scale: f64,
    pub(super) tolerance: f64,
}

impl MidpointSeries {
    /// The expansion at `mid` over `[-1/2, 1/2]` ([`flow_both_ways`] with `half = 1/2`);
    /// `None` if one step does not cover both halves. Built from the expansion whole, past its
    /// order too (never read), instead of zeroed first and copied into: a series is written
    /// once, to memory not yet in any cache (measured: 3 % of the Hermite spline's time).
    pub fn expanded(mid: &State, c: &Vector3<f64>, accuracy: Accuracy) -> Option<Box<Self>> {
        let velocity_scale = velocity_scale(mid, c);
        with_expansion(|e| {
            let step = e.expand(mid, c, 0.5, velocity_scale, accuracy.whole());
            (step >= 0.5).then(|| {
                Box::new(Self {
                    order: e.order,
                    q: e.q,
                    w: e.w,
                    velocity_scale,
                    tolerance: accuracy.tolerance,
                })
            })
        })
    }

    /// The states at `s = 0` and `s = 1`, the quaternions renormalised.
    pub fn ends(&self) -> (State, State) {
        let n = self.order;
        states_both_ways(&self.q[..=n], &self.w[..=n], 0.5)
    }

    /// Adds the first variation along the change `(dW, dW', dC)` of the midpoint state, the
    /// rotation there held fixed, to the order where its terms at the ends fall within the
    /// tolerance (at most the series' own). Corrections added one after another are each
    /// linearised at the series as it stands, which differs from the expansion by the earlier
    /// corrections: the difference is of their product, below the rounding of the terms.
    ///
    /// Returns what it leaves out: the [`SecondOrder`] term.
    pub fn correct(&mut self, change: [&Vector3<f64>; 3]) -> SecondOrder {
        with_scratch(&CORRECTION, Correction::zeros, |scratch| {
            let terms = self.correct_with(change, scratch);
            SecondOrder::new(&scratch.w[..terms], &self.w)
        })
    }

    /// [`Self::correct`] in the given scratch space; returns the number of coefficients of the
    /// variation of `W`, which the scratch space holds.
    pub(super) fn correct_with(
        &mut self,
        change: [&Vector3<f64>; 3],
        scratch: &mut Correction,
    ) -> usize {
        #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
        if avx_and_fma() {
            // SAFETY: the CPU has AVX and FMA.
            return unsafe { self.correct_avx(change, scratch) };
        }
        self.correct_in::<F64x2x2>(change, scratch)
    }

    /// [`Self::correct`] compiled with AVX and FMA enabled.
    ///
    /// # Safety
    /// The CPU must have AVX and FMA.
    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    #[target_feature(enable = "avx,fma")]
    pub(super) unsafe fn correct_avx(
        &mut self,
        change: [&Vector3<f64>; 3],
        scratch: &mut Correction,
    ) -> usize {
        self.correct_in::<F64x4>(change, scratch)
    }

    /// [`Self::correct`] in lanes `V`: the recursion of [`Expansion::expand_in`]
    /// differentiated, `dq' = (dq (0, W) + q (0, dW)) / 2` and `dW'' = dW' x W + W' x dW + dC`.
    #[inline(always)]
    pub(super) fn correct_in<V: Lanes>(
        &mut self,
        [dw, da, dc]: [&Vector3<f64>; 3],
        scratch: &mut Correction,
    ) -> usize {
        const HALF: f64 = 0.5;
        let n = self.order;
        let Correction {
            series,
            variation,
            q,
            w,
        } = scratch;
        // The series laid out for the products, order by order as they are read: the
        // variation usually stops well below the series' order.
        series.restart();
        series.set_q(0, &self.q[0]);
        series.set_w(0, &self.w[0]);
        series.set_w(1, &self.w[1]);
        // The variation of the rotation at the midpoint is zero.
        variation.restart();
        q[0] = Quaternion::new(0.0, 0.0, 0.0, 0.0);
        variation.set_q(0, &q[0]);
        (w[0], w[1]) = (*dw, *da);
        variation.set_w(0, dw);
        variation.set_w(1, da);
        let scale = self.velocity_scale;
        let inverse_scale = 1.0 / scale;
        let size = |q: &Quaternion<f64>, w: &Vector3<f64>| coefficient_size(q, w, inverse_scale);
        let mut last = n;
        // HALF^(order - 1) and HALF^order.
        let mut powers = (1.0, 1.0);
        for k in 0..n {
            if k > 0 {
                series.set_q(k, &self.q[k]);
                series.set_w(k + 1, &self.w[k + 1]);
            }
            let products =
                Convolution::summed_products::<V, 2>([(series, variation), (variation, series)], k);
            variation.next_orders(k, products, dc, n, (q, w));
            let order = k + 1;
            powers = (powers.1, powers.1 * HALF);
            if order >= MIN_ORDER
                && size(&q[order - 1], &w[order - 1]) * powers.0 <= self.tolerance
                && size(&q[order], &w[order]) * powers.1 <= self.tolerance
            {
                last = order;
                break;
            }
        }
        // The variation's coefficients up to its last order (and `W`'s one beyond); those
        // past them in the scratch space are left from earlier corrections.
        for (coefficient, change) in self.q.iter_mut().zip(&q[..=last]) {
            *coefficient += change;
        }
        let terms = (last + 2).min(n + 1);
        for (coefficient, change) in self.w.iter_mut().zip(&w[..terms]) {
            *coefficient += change;
        }
        terms
    }

    /// The highest order of its coefficients.
    pub fn order(&self) -> usize {
        self.order
    }

    /// The series' rotation at `s = 0`, normalised.
    pub(super) fn start_rotation(&self) -> Quaternion<f64> {
        let n = self.order;
        let mut start = self.q[n];
        for q in self.q[..n].iter().rev() {
            start = start * -0.5 + q;
        }
        start / start.norm()
    }

    /// The dense output, as [`record_both_ways`] gives it: the rotation left-multiplied by
    /// `g(x(0))`, with `x(0)` the series' (normalised) rotation at `s = 0`. One segment, from
    /// [`Self::SEGMENT_START`] by [`Self::SEGMENT_LENGTH`] both ways. The spline packs the
    /// coefficients straight from the series instead ([`Self::append_segment`]); this is their
    /// reference.
    #[cfg(test)]
    pub fn segments(&self, g: impl FnOnce(&Quaternion<f64>) -> Quaternion<f64>) -> Vec<Segment> {
        let n = self.order;
        let mut segment = Segment::new(
            &self.q[..=n],
            &self.w[..=n],
            Self::SEGMENT_START,
            Self::SEGMENT_LENGTH,
            true,
        );
        segment.rotate(&g(&self.start_rotation()));
        vec![segment]
    }

    /// The start of the segment of [`Self::segments`]: the interval's midpoint.
    pub const SEGMENT_START: f64 = 0.5;
    /// Its length, both ways.
    pub const SEGMENT_LENGTH: f64 = 0.5;

    /// The coefficients of the one segment of [`Self::segments`], highest power first,
    /// appended to `q` and `w` without building the segment.
    pub fn append_segment(
        &self,
        g: impl FnOnce(&Quaternion<f64>) -> Quaternion<f64>,
        q: &mut Vec<Vector4<f64>>,
        w: &mut Vec<Vector3<f64>>,
    ) {
        let n = self.order;
        let g = g(&self.start_rotation());
        // In one pass each, rotated after scaling where the segment rotates the scaled
        // coefficients: the scales are powers of two, by which products and sums scale exactly,
        // so the coefficients are the same to the bit (tested against the segment's).
        const { assert!(Self::SEGMENT_LENGTH == 0.5, "a power of two") };
        let mut scales = [1.0; ORDER + 1];
        for k in 1..=n {
            scales[k] = scales[k - 1] * Self::SEGMENT_LENGTH;
        }
        q.extend((0..=n).rev().map(|k| (g * self.q[k]).coords * scales[k]));
        w.extend((0..=n).rev().map(|k| self.w[k] * scales[k]));
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3::taylor::tests::{distance, start};

    #[test]
    fn a_corrected_series_is_the_series_of_the_corrected_state_to_second_order() {
        // The series at `mid` with the variation along a change of size 1e-8 added, against
        // the series expanded afresh at the changed state: they differ by the square of the
        // change (and rounding), where the uncorrected series differs by the change itself.
        let mid = start([0.4, -0.3, 0.2], [0.1, 0.25, -0.2]);
        let c = Vector3::new(-0.3, 0.2, 0.15);
        let [dw, da, dc] =
            [[3.0, -2.0, 1.0], [-1.0, 2.0, 2.0], [2.0, 1.0, -3.0]].map(|v| Vector3::from(v) * 1e-8);
        let moved = State {
            w: mid.w + dw,
            a: mid.a + da,
            ..mid
        };
        let expanded = |mid: &State, c: &Vector3<f64>| {
            MidpointSeries::expanded(mid, c, ACCURATE).expect("one step covers the interval")
        };
        let fresh = expanded(&moved, &(c + dc));
        let mut corrected = expanded(&mid, &c);
        let uncorrected = corrected.ends();
        corrected.correct([&dw, &da, &dc]);
        let (fresh_ends, corrected_ends) = (fresh.ends(), corrected.ends());
        for (f, (c, u)) in [fresh_ends.0, fresh_ends.1].iter().zip(
            [corrected_ends.0, corrected_ends.1]
                .iter()
                .zip([uncorrected.0, uncorrected.1]),
        ) {
            assert!(distance(f, c) < 1e-15, "{:e}", distance(f, c));
            assert!(distance(f, &u) > 1e-9);
        }
        // Inside the interval too, in the dense output: rounding grows with each derivative
        // (the polynomials are in u = 2 s - 1), the change itself would show as 1e-8.
        let (fresh, corrected) = (
            fresh.segments(|_| Quaternion::identity()),
            corrected.segments(|_| Quaternion::identity()),
        );
        for u in [-0.7, -0.2, 0.35, 0.9] {
            let q = (fresh[0].quaternion(u) - corrected[0].quaternion(u)).norm();
            assert!(q < 1e-15, "u = {u}: {q:e}");
            for (n, bound) in [1e-15, 2e-15, 1e-14].into_iter().enumerate() {
                let w = (fresh[0].velocity_derivative(u, n)
                    - corrected[0].velocity_derivative(u, n))
                .amax();
                assert!(w < bound, "u = {u}, derivative {n}: {w:e}");
            }
        }
    }
}
