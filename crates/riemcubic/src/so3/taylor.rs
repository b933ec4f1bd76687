//! Taylor-series integration of the reduced SO(3) equation and of its variational equations.
//!
//! In scaled time the body angular velocity `W` of a Riemannian cubic obeys `W'' = W' x W + C`
//! and the rotation (a unit quaternion) `q' = q (0, W) / 2`. Both right-hand sides are
//! polynomial, so Taylor coefficients follow from Cauchy products to any order; the step is
//! chosen from the decay of the last two coefficients (Jorba and Zou, 2005). The truncated
//! series of each step is kept as the dense output, so evaluation never re-integrates.

pub(crate) mod batch;
mod midpoint_series;
pub(crate) mod polynomials;
mod variation;

use midpoint_series::Correction;
pub(crate) use midpoint_series::{MidpointSeries, SecondOrder};
use variation::VariationWork;
pub(crate) use variation::{flow_both_ways_with_variation, flow_with_variation, Variation};

use std::cell::RefCell;

use nalgebra::{Quaternion, SMatrix, UnitQuaternion, Vector3, Vector4};

use polynomials::Polynomials;

use crate::numerics::entries::largest;
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
use crate::numerics::lanes::{avx_and_fma, F64x4};
use crate::numerics::lanes::{splat_vector, F64x2, F64x2x2, Lanes};

/// Highest order of the Taylor series of a step of a flow. Above the 18 that minimises the
/// work per unit time (see [`Accuracy::max_order`]) so that one accurate step covers more
/// intervals whole: at 20, 2.4 % of the benchmark's 1e4 Hermite intervals needed more than
/// one, and the Newton iteration on their segments took 6 % of the spline's instructions; at
/// 22 none do (Hermite 214 -> 204 M instructions, natural 394 -> 383 M; 21 to 24 within 1.5 %
/// of that).
const STEP_ORDER: usize = 22;
/// Highest order of a series: one expansion that is to cover an interval whole
/// ([`MidpointSeries`], [`Accuracy::whole`]) goes on to it. On rough keyframes it then
/// covers what at [`STEP_ORDER`] took several steps, re-integrated at every Newton step: on
/// random walks of steps up to 1 rad at N = 1e4, 87 % of the intervals, at 30 none (Hermite
/// 138 -> 60 ms, natural 236 -> 160 ms). A series stops at the lowest order that covers its
/// span, so smooth intervals cost the same.
pub(crate) const ORDER: usize = 30;
/// Lowest order used: below it the coefficient-decay estimate of the error is not trusted.
const MIN_ORDER: usize = 6;

/// How accurately to integrate.
#[derive(Clone, Copy, Debug)]
pub(crate) struct Accuracy {
    /// Local truncation tolerance, relative to the size of the state.
    tolerance: f64,
    /// Truncation tolerance of the variational equations.
    variation_tolerance: f64,
    /// Highest order; about `-ln(tolerance) / 2` minimises the work per unit time when the
    /// step is limited by the radius of convergence (Jorba and Zou, 2005).
    max_order: usize,
    /// More steps than this over the span gives up: sensible data need a few dozen, so more
    /// means a Newton trial far off, better rejected at once than integrated.
    max_steps: usize,
}

impl Accuracy {
    /// The local truncation tolerance.
    #[cfg(test)]
    pub(crate) fn tolerance(&self) -> f64 {
        self.tolerance
    }

    /// This accuracy for one expansion that is to cover its span whole: up to [`ORDER`].
    fn whole(self) -> Self {
        Self {
            max_order: ORDER,
            ..self
        }
    }

    /// This accuracy with its truncation tolerance loosened to `tolerance`, where looser.
    pub(crate) fn loosened(self, tolerance: f64) -> Self {
        Self {
            tolerance: self.tolerance.max(tolerance),
            ..self
        }
    }
}

/// Solver tolerance: the dense output and every accepted residual.
pub(crate) const ACCURATE: Accuracy = Accuracy {
    tolerance: 1e-16,
    variation_tolerance: 1e-10,
    max_order: STEP_ORDER,
    max_steps: 5_000,
};
/// [`ACCURATE`] over long spans: the reduced equation integrated on its own.
pub(crate) const ACCURATE_LONG: Accuracy = Accuracy {
    max_steps: 10_000_000,
    ..ACCURATE
};
/// [`ACCURATE`] for continuing a spline's end interval beyond its span, whose every step is
/// kept as dense output (about 1 kB each).
pub(crate) const EXTRAPOLATION: Accuracy = Accuracy {
    max_steps: crate::MAX_EXTRAPOLATION_STEPS,
    ..ACCURATE
};
/// For the first Newton iterations, whose only job is to get within about 1e-8 of the solution.
/// The order may go up to 16: a step then often spans the whole interval, and the series of
/// the variations stops by its own tolerance, usually well below that order. From residuals of
/// 1e-5 (where the C2 iteration's rough phase ends) the Jacobian is needed to about 1e-5: it
/// then differs from the solution's by no more than it would anyway at that distance. Also
/// the C2 iteration's first shot, from the fourth-order model's guess (residuals `e` of 1e-3
/// to 1e-2), whose step lands at about `e^2 / 100`: a shot to 1e-7 with variations to 1e-4
/// took 2 % fewer instructions on the benchmark's splines with the same residuals after it,
/// but one case fewer of the slow natural property's 300 converged (seed 7: 50, against 51).
pub(crate) const ROUGH: Accuracy = Accuracy {
    tolerance: 1e-8,
    variation_tolerance: 1e-5,
    max_order: 16,
    max_steps: 500,
};
/// For Newton on one Hermite problem when only the solution is kept. From the fourth-order
/// first guess (residuals of 1e-5 to 2e-4 on smooth data) one rough shot usually suffices,
/// and its Jacobian also serves the accurate corrections. Measured on the benchmark's 1e4
/// smooth intervals: after this shot, one accurate expansion with one correction in its
/// series ends 90 % of the solves and with two 6 % (2.4 % need more than one expansion, 1.1 %
/// more than linear corrections), for 1.8 % fewer instructions than after a shot to 1e-9 with
/// variations to 1e-5; variations to 1e-3, or a flow to 1e-7, took more.
pub(crate) const ROUGH_HERMITE: Accuracy = Accuracy {
    variation_tolerance: 1e-4,
    ..ROUGH
};
/// For the second step of the defect correction of a Hermite interval ([`crate::so3::midpoint`]),
/// which lands within about 1e-12 of the solution from about 1e-9: the flow must be at least
/// that accurate (measured: from 1e-9 to 1e-12, the same instructions within 0.5 %).
pub(crate) const FINE: Accuracy = Accuracy {
    tolerance: 1e-10,
    ..ROUGH
};
/// For moving a first guess to the interval's midpoint, whose own error is 1e-5 or more: the
/// velocities to 1e-5 (the variations' tolerance is that of a Newton step from residuals of
/// 1e-2, which needs the Jacobian only to about that).
pub(crate) const COARSE: Accuracy = Accuracy {
    tolerance: 1e-5,
    variation_tolerance: 1e-2,
    max_order: 16,
    max_steps: 500,
};

/// Position, velocity and acceleration of the reduced system at one instant (scaled time).
#[derive(Clone, Copy, Debug, PartialEq)]
pub(crate) struct State {
    /// Rotation as a (nearly) unit quaternion.
    pub q: Quaternion<f64>,
    /// Body angular velocity `W`.
    pub w: Vector3<f64>,
    /// Its derivative `W'`.
    pub a: Vector3<f64>,
}

/// Taylor coefficients of one step, in powers of the time elapsed since the step's start,
/// up to `order`.
pub(crate) struct Expansion {
    pub order: usize,
    pub q: [Quaternion<f64>; ORDER + 1],
    pub w: [Vector3<f64>; ORDER + 1],
    /// The same coefficients laid out for the Cauchy products.
    series: Convolution,
}

/// Parameters per pair of the coefficient arrays of [`Variation::advance`]: its loops handle
/// one chunk of pairs at once ([`Lanes::PAIRS`], in one vector register). Parameters never
/// mix, so the results do not depend on the lanes or the instruction set.
const PARAMETER_LANES: usize = 2;
/// Room for the parameters of a variation, in pairs (`D` up to 12, in chunks of one or two
/// pairs).
const PARAMETER_PAIRS: usize = 6;

/// One pair of parameters of one component.
type Pair = [f64; PARAMETER_LANES];
/// One Taylor coefficient of a variation, parameter-major: `[component][pair][lane]`, so that
/// a chunk of parameters of one component is contiguous. Parameters past `D` hold zeros.
type Columns = [[Pair; PARAMETER_PAIRS]; 3];
/// A chunk of lanes of each component: the partial results of one loop body.
type Chunk<V> = [V; 3];

/// The largest absolute entry of the first `chunks` chunks (NaN entries ignored), as one
/// `maxpd` per chunk: nalgebra's `amax` and `f64::max` cost several times more here.
#[inline(always)]
fn max_abs<V: Lanes>(m: &Columns, chunks: usize) -> f64 {
    let mut lanes = V::zero();
    for column in m {
        for c in 0..chunks {
            lanes = lanes.larger(V::load_pairs(&column[c * V::PAIRS..]).abs());
        }
    }
    lanes.largest()
}

/// The entries of `m` (column `r` the parameter `r`) as [`Columns`], zeros past `D`.
fn to_columns<const D: usize>(m: &SMatrix<f64, 3, D>, out: &mut Columns) {
    for (i, column) in out.iter_mut().enumerate() {
        for (c, chunk) in column.iter_mut().enumerate() {
            for (l, x) in chunk.iter_mut().enumerate() {
                let r = c * PARAMETER_LANES + l;
                *x = if r < D { m[(i, r)] } else { 0.0 };
            }
        }
    }
}

fn from_columns<const D: usize>(m: &Columns) -> SMatrix<f64, 3, D> {
    SMatrix::from_fn(|i, r| m[i][r / PARAMETER_LANES][r % PARAMETER_LANES])
}

/// Chunk `c` of the parameters of `m`.
#[inline(always)]
fn chunk<V: Lanes>(m: &Columns, c: usize) -> Chunk<V> {
    // Written out, not `map`ped: a closure the compiler leaves out of line would not be
    // compiled with AVX.
    let at = c * V::PAIRS;
    [
        V::load_pairs(&m[0][at..]),
        V::load_pairs(&m[1][at..]),
        V::load_pairs(&m[2][at..]),
    ]
}

/// Lanes of the Cauchy products in [`Expansion::expand`]: partial sums per convolution, in one
/// `F64x4` each where the CPU has AVX and FMA, else in an [`F64x2x2`]. The summation order is
/// fixed by the code, not by the instruction set (see [`crate::numerics::lanes`] for the rounding).
const LANES: usize = 4;
/// Length of the coefficient arrays of [`Convolution`]: every order, plus room for the last
/// chunk of lanes to read zeros past either end.
const PADDED: usize = ORDER + LANES;

/// The Taylor coefficients of [`Expansion::expand`] as structure-of-arrays, zero-padded, with
/// those of `W` stored in reverse (`reversed[ORDER - m]` is the coefficient `m`) so that the
/// sums `sum_j f[j] g[k - j]` read both factors forwards.
///
/// The products at order `k` read `q` and `a` up to index `k + 3` (the last chunk of lanes),
/// each entry past those written times a zero past `ORDER` in `reversed`, which is never
/// written. So those entries must be finite, and they are kept zero: [`Self::restart`] zeroes
/// the first few, and each write zeroes the entry three places on. A buffer can then be reused
/// for any number of series without clearing it, whatever an earlier series left in it.
struct Convolution {
    /// Quaternion coefficients `q[m]`: scalar, then the three vector components.
    q: [[f64; PADDED]; 4],
    /// Coefficients of `W'`: `a[m] = (m + 1) w[m + 1]`.
    a: [[f64; PADDED]; 3],
    /// Coefficients of `W`, reversed.
    reversed: [[f64; PADDED]; 3],
}

impl Convolution {
    fn zeros() -> Self {
        Self {
            q: [[0.0; PADDED]; 4],
            a: [[0.0; PADDED]; 3],
            reversed: [[0.0; PADDED]; 3],
        }
    }

    /// Readies the buffer for a new series, to be written from order 0 up: the entries of `q`
    /// and `a` that the first products read beyond those written are zeroed.
    fn restart(&mut self) {
        for q in &mut self.q {
            q[1..LANES].fill(0.0);
        }
        for a in &mut self.a {
            a[..LANES].fill(0.0);
        }
    }

    /// Sets `w[m]` (and `a[m - 1]`, zeroing `a[m + 2]`).
    fn set_w(&mut self, m: usize, w: &Vector3<f64>) {
        for i in 0..3 {
            self.reversed[i][ORDER - m] = w[i];
            if m > 0 {
                self.a[i][m - 1] = w[i] * m as f64;
                self.a[i][m + 2] = 0.0;
            }
        }
    }

    /// Sets `q[m]`, zeroing `q[m + 3]`.
    fn set_q(&mut self, m: usize, q: &Quaternion<f64>) {
        self.q[0][m] = q.w;
        self.q[0][m + 3] = 0.0;
        for i in 0..3 {
            self.q[i + 1][m] = q.coords[i];
            self.q[i + 1][m + 3] = 0.0;
        }
    }

    /// The coefficients `q[k + 1]` and (up to order `top`) `w[k + 2]` from the `products` at
    /// order `k` ([`Self::products`]), of `q' = q (0, W) / 2` and `W'' = W' x W + C`, set here
    /// too.
    #[inline(always)]
    fn next_orders(
        &mut self,
        k: usize,
        (dq, dda): (Quaternion<f64>, Vector3<f64>),
        c: &Vector3<f64>,
        top: usize,
        (q, w): (
            &mut [Quaternion<f64>; ORDER + 1],
            &mut [Vector3<f64>; ORDER + 1],
        ),
    ) {
        q[k + 1] = dq * (0.5 / (k + 1) as f64);
        self.set_q(k + 1, &q[k + 1]);
        if k + 2 <= top {
            let ddw = if k == 0 { dda + c } else { dda };
            // By the reciprocal: each order waits on the one before, and a division in that
            // chain took about 2 % of the time of both splines (measured).
            w[k + 2] = ddw * (1.0 / ((k + 1) * (k + 2)) as f64);
            self.set_w(k + 2, &w[k + 2]);
        }
    }

    /// At order `k`: `sum_j q[j] (0, w[k - j])` as a quaternion and `sum_j a[j] x w[k - j]`.
    #[inline(always)]
    fn products<V: Lanes>(&self, k: usize) -> (Quaternion<f64>, Vector3<f64>) {
        Self::summed_products::<V, 1>([(self, self)], k)
    }

    /// The sums of [`Self::products`] over `pairs`, each pair's `q` and `a` from the first and
    /// its `w` from the second, in the same partial sums.
    #[inline(always)]
    fn summed_products<V: Lanes, const P: usize>(
        pairs: [(&Self, &Self); P],
        k: usize,
    ) -> (Quaternion<f64>, Vector3<f64>) {
        // Each sum in LANES partial sums; the entries past k are zeros on one side or the other.
        // Two passes, four sums for the quaternion and three for the cross product, so that the
        // partial sums and the loaded chunks fit in the sixteen vector registers.
        let chunks = (k + LANES) / LANES;
        let offset = ORDER - k;
        let lane = |v: &[f64; PADDED], at: usize| V::load(&v[at..at + LANES]);
        let mut q = [V::zero(); 4];
        for chunk in 0..chunks {
            let j = chunk * LANES;
            for (left, right) in pairs {
                let [s, x, y, z] = [0, 1, 2, 3].map(|i| lane(&left.q[i], j));
                let [wx, wy, wz] = [0, 1, 2].map(|i| lane(&right.reversed[i], offset + j));
                // (s, v) (0, w) = (-v.w, s w + v x w).
                q[0] = z.mul_add(wz, y.mul_add(wy, x.mul_add(wx, q[0])));
                q[1] = z.neg_mul_add(wy, y.mul_add(wz, s.mul_add(wx, q[1])));
                q[2] = x.neg_mul_add(wz, z.mul_add(wx, s.mul_add(wy, q[2])));
                q[3] = y.neg_mul_add(wx, x.mul_add(wy, s.mul_add(wz, q[3])));
            }
        }
        let mut a = [V::zero(); 3];
        for chunk in 0..chunks {
            let j = chunk * LANES;
            for (left, right) in pairs {
                let [ax, ay, az] = [0, 1, 2].map(|i| lane(&left.a[i], j));
                let [wx, wy, wz] = [0, 1, 2].map(|i| lane(&right.reversed[i], offset + j));
                a[0] = az.neg_mul_add(wy, ay.mul_add(wz, a[0]));
                a[1] = ax.neg_mul_add(wz, az.mul_add(wx, a[1]));
                a[2] = ay.neg_mul_add(wx, ax.mul_add(wy, a[2]));
            }
        }
        let [s, x, y, z] = q.map(V::total);
        let [ax, ay, az] = a.map(V::total);
        (Quaternion::new(-s, x, y, z), Vector3::new(ax, ay, az))
    }
}

impl Expansion {
    /// Room for the coefficients of the steps of flows, reused from step to step and from flow
    /// to flow (no coefficient is read before the step that reads it has written it, and the
    /// products' layout restarts with each step, see [`Convolution`]).
    fn empty() -> Self {
        Self {
            order: 0,
            q: [Quaternion::identity(); ORDER + 1],
            w: [Vector3::zeros(); ORDER + 1],
            series: Convolution::zeros(),
        }
    }

    /// Expands the solution through `start` with constant `c` to the lowest order that covers a
    /// step of `target` within the tolerance (at most [`ORDER`]); returns the step length that
    /// order allows (at most `target`).
    ///
    /// On x86-64 CPUs with AVX and FMA in `F64x4` lanes, else in [`F64x2x2`]: the same
    /// arithmetic either way (see [`crate::numerics::lanes`]).
    fn expand(
        &mut self,
        start: &State,
        c: &Vector3<f64>,
        target: f64,
        velocity_scale: f64,
        accuracy: Accuracy,
    ) -> f64 {
        #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
        if avx_and_fma() {
            // SAFETY: the CPU has AVX and FMA.
            return unsafe { self.expand_avx(start, c, target, velocity_scale, accuracy) };
        }
        self.expand_in::<F64x2x2>(start, c, target, velocity_scale, accuracy)
    }

    /// [`Self::expand`] compiled with AVX and FMA enabled.
    ///
    /// # Safety
    /// The CPU must have AVX and FMA.
    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    #[target_feature(enable = "avx,fma")]
    unsafe fn expand_avx(
        &mut self,
        start: &State,
        c: &Vector3<f64>,
        target: f64,
        velocity_scale: f64,
        accuracy: Accuracy,
    ) -> f64 {
        self.expand_in::<F64x4>(start, c, target, velocity_scale, accuracy)
    }

    /// [`Self::expand`] in lanes `V`.
    #[inline(always)]
    fn expand_in<V: Lanes>(
        &mut self,
        start: &State,
        c: &Vector3<f64>,
        target: f64,
        velocity_scale: f64,
        accuracy: Accuracy,
    ) -> f64 {
        let tolerance = accuracy.tolerance;
        let Self {
            order: _,
            q,
            w,
            series,
        } = self;
        q[0] = start.q;
        w[0] = start.w;
        w[1] = start.a;
        series.restart();
        series.set_q(0, &q[0]);
        series.set_w(0, &w[0]);
        series.set_w(1, &w[1]);
        let inverse_scale = 1.0 / velocity_scale;
        let size = |q: &Quaternion<f64>, w: &Vector3<f64>| coefficient_size(q, w, inverse_scale);
        // target^(order - 1) and target^order.
        let mut powers = (1.0, 1.0);
        for k in 0..accuracy.max_order {
            let products = series.products::<V>(k);
            series.next_orders(k, products, c, ORDER, (q, w));
            let order = k + 1;
            powers = (powers.1, powers.1 * target);
            if order >= MIN_ORDER {
                let sizes = (
                    size(&q[order - 1], &w[order - 1]),
                    size(&q[order], &w[order]),
                );
                if truncated(sizes, powers, tolerance) {
                    self.order = order;
                    return target;
                }
                if order == accuracy.max_order {
                    self.order = order;
                    return step_allowed(order, sizes, tolerance).min(target);
                }
            }
        }
        unreachable!("the loop returns at the highest order")
    }

    /// The states at `-h` and `h` (the quaternions renormalised).
    fn states_both_ways(&self, h: f64) -> (State, State) {
        states_both_ways(&self.q[..=self.order], &self.w[..=self.order], h)
    }

    /// The state after a time `h` (the quaternion renormalised).
    fn state_at(&self, h: f64) -> State {
        let n = self.order;
        let mut q = self.q[n];
        let mut w = self.w[n];
        let mut a = self.w[n] * n as f64;
        for k in (0..n).rev() {
            q = q * h + self.q[k];
            w = w * h + self.w[k];
            if k > 0 {
                a = a * h + self.w[k] * k as f64;
            }
        }
        State {
            q: q * q.norm().recip(),
            w,
            a,
        }
    }
}

/// Whether a series stops at an order: the sizes of its coefficients of the order before and
/// of the order itself, times the step's powers `(h^(order - 1), h^order)`, within the
/// tolerance (Jorba and Zou).
fn truncated((before, last): (f64, f64), powers: (f64, f64), tolerance: f64) -> bool {
    before * powers.0 <= tolerance && last * powers.1 <= tolerance
}

/// The step a series that stops at `order` allows, from the sizes of its coefficients of the
/// order before and of the order itself: the largest within the tolerance.
fn step_allowed(order: usize, (before, last): (f64, f64), tolerance: f64) -> f64 {
    let mut bound = f64::INFINITY;
    for (m, size) in [(order - 1, before), (order, last)] {
        if size > 0.0 {
            bound = bound.min((tolerance / size).powf(1.0 / m as f64));
        }
    }
    bound
}

/// The largest entry of the coefficients `q` and `w` of one order, `w`'s relative to the
/// velocity scale (given as its inverse): what the truncation tolerances measure. NaN entries
/// are passed over.
fn coefficient_size(q: &Quaternion<f64>, w: &Vector3<f64>, inverse_scale: f64) -> f64 {
    let larger = |a: f64, b: f64| if b > a { b } else { a };
    let q = q.coords.iter().fold(0.0, |m, x| larger(m, x.abs()));
    w.iter().fold(q, |m, x| larger(m, x.abs() * inverse_scale))
}

/// The states at `-h` and `h` of the series with the coefficients `q`, `w` (the quaternions
/// renormalised), from the even and odd parts of the series by Horner's rule in `h^2`: each
/// coefficient used once for both.
fn states_both_ways(q: &[Quaternion<f64>], w: &[Vector3<f64>], h: f64) -> (State, State) {
    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    {
        if avx_and_fma() {
            // SAFETY: the CPU has AVX and FMA.
            return unsafe { states_both_ways_avx(q, w, h) };
        }
        states_both_ways_in::<false>(q, w, h)
    }
    #[cfg(any(not(target_arch = "x86_64"), riemcubic_portable))]
    states_both_ways_in::<true>(q, w, h)
}

/// [`states_both_ways`] compiled with AVX and FMA enabled.
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
#[target_feature(enable = "avx,fma")]
unsafe fn states_both_ways_avx(
    q: &[Quaternion<f64>],
    w: &[Vector3<f64>],
    h: f64,
) -> (State, State) {
    states_both_ways_in::<true>(q, w, h)
}

/// [`states_both_ways`], with fused multiply-adds if `FUSED`.
#[inline(always)]
fn states_both_ways_in<const FUSED: bool>(
    q: &[Quaternion<f64>],
    w: &[Vector3<f64>],
    h: f64,
) -> (State, State) {
    // x -> x h^2 + m y entry by entry, fused where the CPU has FMA (see `crate::numerics::lanes`).
    #[inline(always)]
    fn step<const FUSED: bool>(x: f64, h2: f64, y: f64) -> f64 {
        if FUSED {
            x.mul_add(h2, y)
        } else {
            x * h2 + y
        }
    }
    #[inline(always)]
    fn quaternion<const FUSED: bool>(x: &mut Quaternion<f64>, h2: f64, y: &Quaternion<f64>) {
        for (x, y) in x.coords.iter_mut().zip(y.coords.iter()) {
            *x = step::<FUSED>(*x, h2, *y);
        }
    }
    #[inline(always)]
    fn vector<const FUSED: bool>(x: &mut Vector3<f64>, h2: f64, y: &Vector3<f64>, m: f64) {
        for (x, y) in x.iter_mut().zip(y.iter()) {
            *x = step::<FUSED>(*x, h2, m * y);
        }
    }
    let h2 = h * h;
    let zero = Vector3::zeros();
    let (mut q_even, mut q_odd) = (
        Quaternion::new(0.0, 0.0, 0.0, 0.0),
        Quaternion::new(0.0, 0.0, 0.0, 0.0),
    );
    let (mut w_even, mut w_odd) = (zero, zero);
    // W' = sum of k w_k s^(k-1): odd k give the even powers of s.
    let (mut a_even, mut a_odd) = (zero, zero);
    for k in (0..q.len()).rev() {
        let (q, w) = (q[k], w[k]);
        if k % 2 == 0 {
            quaternion::<FUSED>(&mut q_even, h2, &q);
            vector::<FUSED>(&mut w_even, h2, &w, 1.0);
            if k > 0 {
                vector::<FUSED>(&mut a_odd, h2, &w, k as f64);
            }
        } else {
            quaternion::<FUSED>(&mut q_odd, h2, &q);
            vector::<FUSED>(&mut w_odd, h2, &w, 1.0);
            vector::<FUSED>(&mut a_even, h2, &w, k as f64);
        }
    }
    states_from_parts([q_even, q_odd], [[w_even, w_odd], [a_even, a_odd]], h)
}

/// The states at `-h` and `h` from the sums of the even and the odd powers of a series by
/// Horner's rule in `h^2` (the odd ones still to multiply by `h`), `[even, odd]` for the
/// rotation, and for `W` and `W'` (the quaternions renormalised).
#[inline(always)]
fn states_from_parts(
    [q_even, q_odd]: [Quaternion<f64>; 2],
    [[w_even, w_odd], [a_even, a_odd]]: [[Vector3<f64>; 2]; 2],
    h: f64,
) -> (State, State) {
    let (q_odd, w_odd, a_odd) = (q_odd * h, w_odd * h, a_odd * h);
    let state = |q: Quaternion<f64>, w, a| State {
        q: q * q.norm().recip(),
        w,
        a,
    };
    (
        state(q_even - q_odd, w_even - w_odd, a_even - a_odd),
        state(q_even + q_odd, w_even + w_odd, a_even + a_odd),
    )
}

thread_local! {
    /// One workspace per thread: every coefficient is written before it is read, so it is
    /// never cleared, and a flow does not zero 18 kB before it starts.
    static VARIATION_WORK: RefCell<Box<VariationWork>> = RefCell::new(VariationWork::zeros());
    /// The same for the expansions of flows and series ([`Convolution`] on its reuse), and
    /// below for the corrections of series: zeroing 3 kB for each flow and 5 kB for each
    /// correction cost about 1.5 % of the natural spline's time and 3 % of the Hermite
    /// spline's at N = 1e4 (measured).
    static EXPANSION: RefCell<Box<Expansion>> = RefCell::new(Box::new(Expansion::empty()));
    static CORRECTION: RefCell<Box<Correction>> = RefCell::new(Correction::zeros());
}

/// `f` with this thread's scratch space in `cell`, or with a new one from `new` if that is in
/// use further up the stack.
fn with_scratch<T, R>(
    cell: &'static std::thread::LocalKey<RefCell<Box<T>>>,
    new: impl FnOnce() -> Box<T>,
    f: impl FnOnce(&mut T) -> R,
) -> R {
    cell.with(|cell| match cell.try_borrow_mut() {
        Ok(mut scratch) => f(&mut scratch),
        Err(_) => f(&mut new()),
    })
}

/// [`with_scratch`] for an [`Expansion`].
fn with_expansion<R>(f: impl FnOnce(&mut Expansion) -> R) -> R {
    with_scratch(&EXPANSION, || Box::new(Expansion::empty()), f)
}

/// One step of the dense output: the Taylor coefficients scaled to the local variable
/// `u = (s - start) / length` in `[0, 1]` (in `[-1, 1]` for an expansion that steps both
/// ways), highest power first.
#[derive(Clone, Debug)]
pub(crate) struct Segment {
    pub start: f64,
    pub length: f64,
    /// `1 / length`: evaluation multiplies rather than divides.
    pub inverse_length: f64,
    /// Whether the segment also covers the span of `-length` before its start.
    both_ways: bool,
    order: usize,
    /// The rotation quaternion's coefficients, as `(x, y, z, w)` (the first `order + 1`).
    q: [Vector4<f64>; ORDER + 1],
    w: [Vector3<f64>; ORDER + 1],
}

/// The lower end of the span in `s` that a segment from `start` by `length` covers (its start,
/// or its end if it runs backwards or both ways).
pub(crate) fn lower_end(start: f64, length: f64, both_ways: bool) -> f64 {
    if both_ways {
        start - length.abs()
    } else {
        start.min(start + length)
    }
}

impl Segment {
    /// The segment of the series with the coefficients `qs`, `ws` (from the start), stepping
    /// from `start` by `length` (and by `-length` too if `both_ways`).
    fn new(
        qs: &[Quaternion<f64>],
        ws: &[Vector3<f64>],
        start: f64,
        length: f64,
        both_ways: bool,
    ) -> Self {
        let n = qs.len() - 1;
        let mut segment = Self {
            start,
            length,
            inverse_length: 1.0 / length,
            both_ways,
            order: n,
            q: [Vector4::zeros(); ORDER + 1],
            w: [Vector3::zeros(); ORDER + 1],
        };
        // In powers of the local variable, highest first.
        let mut scale = 1.0;
        for k in 0..=n {
            segment.q[n - k] = qs[k].coords * scale;
            segment.w[n - k] = ws[k] * scale;
            scale *= length;
        }
        segment
    }

    /// The segment of the expansion `e` from `start` by `length` (both ways if `both_ways`).
    fn of(e: &Expansion, start: f64, length: f64, both_ways: bool) -> Self {
        let n = e.order;
        Self::new(&e.q[..=n], &e.w[..=n], start, length, both_ways)
    }

    /// The lower end of the span in `s` that the segment covers ([`lower_end`]).
    pub fn lower(&self) -> f64 {
        lower_end(self.start, self.length, self.both_ways)
    }

    /// Left-multiplies the rotation by `g`: `x(s) -> g x(s)`.
    fn rotate(&mut self, g: &Quaternion<f64>) {
        for c in &mut self.q[..=self.order] {
            *c = (g * Quaternion::from(*c)).coords;
        }
    }

    /// The segment's polynomials.
    pub fn polynomials(&self) -> Polynomials<'_> {
        Polynomials {
            q: &self.q[..=self.order],
            w: &self.w[..=self.order],
            inverse_length: self.inverse_length,
            both_ways: self.both_ways,
        }
    }

    /// The (unnormalised) rotation quaternion at `u`.
    pub fn quaternion(&self, u: f64) -> Quaternion<f64> {
        self.polynomials().quaternion(u)
    }

    /// The `n`-th derivative (0, 1 or 2) of `W` with respect to the scaled time `s`, at `u`.
    pub fn velocity_derivative(&self, u: f64, n: usize) -> Vector3<f64> {
        let p = self.polynomials();
        match n {
            0 => p.velocity_derivative::<0>(u),
            1 => p.velocity_derivative::<1>(u),
            _ => p.velocity_derivative::<2>(u),
        }
    }
}

/// The scale of the velocities of a flow from `state`, relative to which [`Expansion::expand`]
/// measures `W` against its tolerance.
fn velocity_scale(state: &State, c: &Vector3<f64>) -> f64 {
    1.0_f64
        .max(state.w.amax())
        .max(state.a.amax())
        .max(c.amax())
}

/// Integrates from `start` over a scaled time `span` (either sign), calling `each_step` with the
/// expansion, start and length of every step. `None` if the solution needs an absurd number of
/// steps (data or iterates far outside any sensible range) or stops being finite.
pub(crate) fn flow(
    start: &State,
    c: &Vector3<f64>,
    span: f64,
    accuracy: Accuracy,
    mut each_step: impl FnMut(&Expansion, f64, f64),
) -> Option<State> {
    let velocity_scale = velocity_scale(start, c);
    let direction = span.signum();
    let mut state = *start;
    with_expansion(|e| {
        let mut s = 0.0;
        for _ in 0..accuracy.max_steps {
            let remaining = (span - s).abs();
            let step = e.expand(&state, c, remaining, velocity_scale, accuracy);
            if !(step.is_finite() && step > 0.0) {
                return None;
            }
            let last = step >= remaining;
            let h = direction * if last { remaining } else { step };
            each_step(e, s, h);
            state = e.state_at(h);
            if last {
                return Some(state);
            }
            s += h;
        }
        None
    })
}

/// `W` and `W'` a scaled time `span` after `start`, from the reduced equation alone: the
/// rotation's series, two thirds of the work of a step, is not computed. One Taylor step to
/// the lowest order whose last two terms are within the tolerance (relative to the velocity
/// scale), else [`flow`] with the rotation. For first guesses, which need only velocities.
pub(crate) fn velocities_after(
    start: &State,
    c: &Vector3<f64>,
    span: f64,
    accuracy: Accuracy,
) -> Option<(Vector3<f64>, Vector3<f64>)> {
    let scale = velocity_scale(start, c);
    let size = |w: &Vector3<f64>| w.amax() / scale;
    let h = span.abs();
    let mut w = [Vector3::zeros(); ORDER + 1];
    (w[0], w[1]) = (start.w, start.a);
    // h^(order - 1) and h^order.
    let mut powers = (1.0, h);
    for order in 2..=accuracy.max_order {
        // W'' = W' x W + C at order k = order - 2: the sum over m + n = k + 1 of
        // m w[m] x w[n], whose terms (m, n) and (n, m) pair to (m - n) w[m] x w[n].
        let top = order - 1;
        let mut sum = (w[top] * top as f64).cross(&w[0]);
        if top == 1 {
            sum += c;
        }
        for m in top / 2 + 1..top {
            sum += (w[m] * (2 * m - top) as f64).cross(&w[top - m]);
        }
        w[order] = sum / (order * (order - 1)) as f64;
        powers = (powers.1, powers.1 * h);
        if order >= MIN_ORDER
            && size(&w[order - 1]) * powers.0 <= accuracy.tolerance
            && size(&w[order]) * powers.1 <= accuracy.tolerance
        {
            // Horner's rule for W and W' at span.
            let (mut value, mut slope) = (w[order], w[order] * order as f64);
            for m in (0..order).rev() {
                value = value * span + w[m];
                if m > 0 {
                    slope = slope * span + w[m] * m as f64;
                }
            }
            return (value.iter().chain(slope.iter()).all(|x| x.is_finite()))
                .then_some((value, slope));
        }
    }
    let end = flow(start, c, span, accuracy, |_, _, _| {})?;
    Some((end.w, end.a))
}

/// Integrates from `mid` over `[-half, half]` (`half > 0`): the solution's expansion at `mid`
/// serves both directions (and on sensible knot intervals covers the whole span in one step).
/// `each_step` gets the expansion, start (relative
/// to `mid`) and signed length of every step, and whether that expansion also steps by minus
/// that length. Returns the states at `-half` and `half`.
pub(crate) fn flow_both_ways(
    mid: &State,
    c: &Vector3<f64>,
    half: f64,
    accuracy: Accuracy,
    mut each_step: impl FnMut(&Expansion, f64, f64, bool),
) -> Option<(State, State)> {
    let (back, forward, h) = with_expansion(|e| {
        let step = e.expand(mid, c, half, velocity_scale(mid, c), accuracy);
        if !(step.is_finite() && step > 0.0) {
            return None;
        }
        let h = step.min(half);
        each_step(e, 0.0, h, true);
        let (back, forward) = e.states_both_ways(h);
        Some((back, forward, h))
    })?;
    if h >= half {
        return Some((back, forward));
    }
    let rest = half - h;
    let forward = flow(&forward, c, rest, accuracy, |e, s, l| {
        each_step(e, h + s, l, false)
    })?;
    let back = flow(&back, c, -rest, accuracy, |e, s, l| {
        each_step(e, s - h, l, false)
    })?;
    Some((back, forward))
}

/// [`flow_both_ways`] from `mid` at `s = 1/2` over a knot interval's scaled time `[0, 1]`,
/// with its dense output, the rotation left-multiplied by `g(x(0))` (the rotation at `s = 0`
/// as integrated, normalised): the states at 0 and 1 and the segments in the order of `s`.
pub(crate) fn record_both_ways(
    mid: &State,
    c: &Vector3<f64>,
    accuracy: Accuracy,
    g: impl FnOnce(&State) -> Quaternion<f64>,
) -> Option<(State, State, Vec<Segment>)> {
    // Usually the one segment of the expansion at the midpoint.
    let mut segments = Vec::with_capacity(1);
    let (start, end) = flow_both_ways(mid, c, 0.5, accuracy, |e, s, h, both_ways| {
        segments.push(Segment::of(e, 0.5 + s, h, both_ways));
    })?;
    let g = g(&start);
    for segment in &mut segments {
        segment.rotate(&g);
    }
    segments.sort_by(|a, b| a.lower().total_cmp(&b.lower()));
    let rotated = |state: State| State {
        q: g * state.q,
        ..state
    };
    Some((rotated(start), rotated(end), segments))
}

/// The flow from `start` over `span` with `integral |W'(s)|^2 ds` over it, from the segments
/// [`record`] would keep, without keeping them.
pub(crate) fn flow_with_energy(
    start: &State,
    c: &Vector3<f64>,
    span: f64,
    accuracy: Accuracy,
) -> Option<(State, f64)> {
    let mut energy = 0.0;
    let end = flow(start, c, span, accuracy, |e, s, h| {
        energy += Segment::of(e, s, h, false)
            .polynomials()
            .acceleration_energy();
    })?;
    Some((end, energy))
}

/// The flow from `start` over `span` with its dense output.
pub(crate) fn record(
    start: &State,
    c: &Vector3<f64>,
    span: f64,
    accuracy: Accuracy,
) -> Option<(State, Vec<Segment>)> {
    // Room for the two steps that a knot interval usually takes: a segment is over 1 kB, and
    // growing from one would copy it.
    let mut segments = Vec::with_capacity(2);
    let end = flow(start, c, span, accuracy, |e, s, h| {
        segments.push(Segment::of(e, s, h, false))
    })?;
    Some((end, segments))
}

#[cfg(test)]
mod tests {
    use super::*;

    pub(super) fn start(w: [f64; 3], a: [f64; 3]) -> State {
        State {
            q: Quaternion::identity(),
            w: Vector3::from(w),
            a: Vector3::from(a),
        }
    }

    /// Fixed-step classical RK4 on the same system, for the convergence-order check.
    fn rk4(s: &State, c: &Vector3<f64>, steps: usize) -> State {
        let f = |y: &State| State {
            q: y.q * Quaternion::from_imag(y.w) * 0.5,
            w: y.a,
            a: y.a.cross(&y.w) + c,
        };
        let add = |y: &State, k: &State, h: f64| State {
            q: y.q + k.q * h,
            w: y.w + k.w * h,
            a: y.a + k.a * h,
        };
        let h = 1.0 / steps as f64;
        let mut y = *s;
        for _ in 0..steps {
            let k1 = f(&y);
            let k2 = f(&add(&y, &k1, h / 2.0));
            let k3 = f(&add(&y, &k2, h / 2.0));
            let k4 = f(&add(&y, &k3, h));
            y = State {
                q: y.q + (k1.q + k2.q * 2.0 + k3.q * 2.0 + k4.q) * (h / 6.0),
                w: y.w + (k1.w + k2.w * 2.0 + k3.w * 2.0 + k4.w) * (h / 6.0),
                a: y.a + (k1.a + k2.a * 2.0 + k3.a * 2.0 + k4.a) * (h / 6.0),
            };
        }
        y
    }

    pub(super) fn distance(a: &State, b: &State) -> f64 {
        let qa = a.q / a.q.norm();
        let qb = b.q / b.q.norm();
        let dq = (qa - qb).norm().min((qa + qb).norm());
        dq.max((a.w - b.w).amax()).max((a.a - b.a).amax())
    }

    #[test]
    fn velocities_after_agree_with_the_flow() {
        let case = |size: f64| {
            let s = start([size, -0.4 * size, 0.7 * size], [0.5 * size, size, -size]);
            (s, Vector3::new(-size, 2.0 * size, 0.3 * size))
        };
        // Small data: one step of the velocities' series, to either tolerance, both ways.
        for (size, span) in [(0.3, 0.5), (0.05, -0.5), (0.8, 1.0)] {
            let (s, c) = case(size);
            let scale = velocity_scale(&s, &c);
            let end = flow(&s, &c, span, ACCURATE, |_, _, _| {}).unwrap();
            for (accuracy, tolerance) in [(ACCURATE, 1e-14), (COARSE, 1e-4)] {
                let (w, a) = velocities_after(&s, &c, span, accuracy).unwrap();
                let error = (w - end.w).amax().max((a - end.a).amax()) / scale;
                assert!(error < tolerance, "size {size}, span {span}: {error:e}");
            }
        }
        // Large data, beyond one step: the flow with the rotation, exactly.
        let (s, c) = case(20.0);
        let end = flow(&s, &c, 0.5, COARSE, |_, _, _| {}).unwrap();
        assert_eq!(velocities_after(&s, &c, 0.5, COARSE), Some((end.w, end.a)));
    }

    #[test]
    fn rk4_converges_to_the_taylor_solution_at_fourth_order() {
        // Independent check of the Taylor integrator: RK4's error against it falls as h^4.
        let s = start([2.0, -1.0, 3.0], [5.0, 4.0, -7.0]);
        let c = Vector3::new(-10.0, 20.0, 5.0);
        let exact = flow(&s, &c, 1.0, ACCURATE, |_, _, _| {}).unwrap();
        let errors: Vec<f64> = [200, 400, 800]
            .iter()
            .map(|&n| distance(&rk4(&s, &c, n), &exact))
            .collect();
        for pair in errors.windows(2) {
            let order = (pair[0] / pair[1]).log2();
            assert!(
                (order - 4.0).abs() < 0.15,
                "observed order {order}, errors {errors:?}"
            );
        }
    }

    #[test]
    fn invariants_hold_at_the_extremes_of_the_range() {
        // |W| = 2 pi, |W'| = |C| = 50: |W''| and the spatial W'' are constant,
        // and so is |W'|^2 / 2 - C.W.
        let w0 = Vector3::new(1.0, 2.0, -1.5).normalize() * 2.0 * std::f64::consts::PI;
        let a0 = Vector3::new(-3.0, 1.0, 2.0).normalize() * 50.0;
        let c = Vector3::new(2.0, 2.0, 1.0).normalize() * 50.0;
        let s = State {
            q: Quaternion::identity(),
            w: w0,
            a: a0,
        };
        let (_, segments) = record(&s, &c, 1.0, ACCURATE).unwrap();
        let jerk0 = a0.cross(&w0) + c;
        let energy0 = a0.norm_squared() / 2.0 - c.dot(&w0);
        for seg in &segments {
            for u in [0.0, 0.3, 0.7, 1.0] {
                let w = seg.velocity_derivative(u, 0);
                let a = seg.velocity_derivative(u, 1);
                let jerk = seg.velocity_derivative(u, 2);
                let q = seg.quaternion(u);
                let x = nalgebra::UnitQuaternion::new_normalize(q);
                assert!((jerk.norm() - jerk0.norm()).abs() < 1e-9 * jerk0.norm());
                assert!((x * jerk - jerk0).norm() < 1e-9 * jerk0.norm());
                let energy = a.norm_squared() / 2.0 - c.dot(&w);
                assert!((energy - energy0).abs() < 1e-10 * energy0.abs().max(1.0));
                assert!((q.norm() - 1.0).abs() < 1e-13);
            }
        }
    }

    #[test]
    fn accurate_to_1e12_in_rotation_over_a_unit_interval() {
        // Richardson-free check: halving the tolerance-driven step by integrating in two halves
        // (a different step sequence) must agree to 1e-12.
        let w0 = Vector3::new(-4.0, 3.0, 2.5);
        let a0 = Vector3::new(30.0, -40.0, 10.0);
        let c = Vector3::new(-25.0, 35.0, 20.0);
        let s = State {
            q: Quaternion::identity(),
            w: w0,
            a: a0,
        };
        let whole = flow(&s, &c, 1.0, ACCURATE, |_, _, _| {}).unwrap();
        let mut y = s;
        for _ in 0..7 {
            y = flow(&y, &c, 1.0 / 7.0, ACCURATE, |_, _, _| {}).unwrap();
        }
        assert!(distance(&whole, &y) < 1e-12, "{}", distance(&whole, &y));
    }

    /// Scratch space as an earlier series might have left it, every entry NaN except those
    /// that [`Convolution`] keeps zero and never writes (past `ORDER` in `reversed`).
    fn poison(c: &mut Convolution) {
        for row in c.q.iter_mut().chain(c.a.iter_mut()) {
            row.fill(f64::NAN);
        }
        for row in &mut c.reversed {
            row[..=ORDER].fill(f64::NAN);
        }
    }

    #[test]
    fn reused_scratch_space_gives_the_bits_of_new_space() {
        let nan = f64::NAN;
        let series_bits = |q: &[Quaternion<f64>], w: &[Vector3<f64>]| -> Vec<u64> {
            let q = q.iter().flat_map(|q| q.coords.iter().copied());
            q.chain(w.iter().flat_map(|w| w.iter().copied()))
                .map(f64::to_bits)
                .collect()
        };
        for (seed, target) in [(1.0, 1.0), (-0.7, 0.3), (2.5, 1.0), (40.0, 0.05)] {
            let s = start([0.5 * seed, -0.3, 1.2], [2.0, 1.0 * seed, -1.0]);
            let c = Vector3::new(3.0, -2.0 * seed, 0.5);
            for accuracy in [COARSE, ROUGH, ACCURATE] {
                let mut new = Expansion::empty();
                let mut reused = Expansion::empty();
                poison(&mut reused.series);
                reused.q.fill(Quaternion::new(nan, nan, nan, nan));
                reused.w.fill(Vector3::repeat(nan));
                let x = new.expand(&s, &c, target, 2.0, accuracy);
                let y = reused.expand(&s, &c, target, 2.0, accuracy);
                assert_eq!(x.to_bits(), y.to_bits());
                assert_eq!(new.order, reused.order);
                let n = new.order;
                assert_eq!(
                    series_bits(&new.q[..=n], &new.w[..=n]),
                    series_bits(&reused.q[..=n], &reused.w[..=n])
                );
                // And a correction of the series.
                let change = [1e-6 * seed, -2e-7, 3e-7].map(|x| Vector3::new(x, -x, 0.5 * x));
                let change = [&change[0], &change[1], &change[2]];
                let mut series = MidpointSeries {
                    order: n,
                    q: new.q,
                    w: new.w,
                    velocity_scale: 2.0,
                    tolerance: accuracy.tolerance,
                };
                let mut again = series.clone();
                series.correct_with(change, &mut Correction::zeros());
                let mut scratch = Correction::zeros();
                poison(&mut scratch.series);
                poison(&mut scratch.variation);
                scratch.q.fill(Quaternion::new(nan, nan, nan, nan));
                scratch.w.fill(Vector3::repeat(nan));
                again.correct_with(change, &mut scratch);
                assert_eq!(
                    series_bits(&series.q, &series.w),
                    series_bits(&again.q, &again.w)
                );
            }
        }
    }

    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    #[test]
    fn expansion_in_avx_equals_expansion_in_portable_lanes_bit_for_bit() {
        // Four lanes of the portable pairs, whose multiply-adds are fused as in AVX with FMA.
        type Portable = crate::numerics::lanes::F64x2x2<crate::numerics::lanes::portable::F64x2>;
        if !avx_and_fma() {
            return;
        }
        let bits = |e: &Expansion| -> Vec<u64> {
            let q = e.q[..=e.order]
                .iter()
                .flat_map(|q| q.coords.iter().copied());
            let w = e.w[..=e.order].iter().flat_map(|w| w.iter().copied());
            q.chain(w).map(f64::to_bits).collect()
        };
        for (seed, target) in [(1.0, 1.0), (-0.7, 0.3), (2.5, 1.0), (40.0, 0.05)] {
            let s = start([0.5 * seed, -0.3, 1.2], [2.0, 1.0 * seed, -1.0]);
            let c = Vector3::new(3.0, -2.0 * seed, 0.5);
            for accuracy in [COARSE, ROUGH, ACCURATE] {
                let (mut portable_lanes, mut avx) = (Expansion::empty(), Expansion::empty());
                let x = portable_lanes.expand_in::<Portable>(&s, &c, target, 2.0, accuracy);
                // SAFETY: the CPU has AVX and FMA (checked above).
                let y = unsafe { avx.expand_avx(&s, &c, target, 2.0, accuracy) };
                assert_eq!(x.to_bits(), y.to_bits());
                assert_eq!(portable_lanes.order, avx.order);
                assert_eq!(bits(&portable_lanes), bits(&avx));
                // And the states both ways summed from its series.
                let (q, w) = (&avx.q[..=avx.order], &avx.w[..=avx.order]);
                // SAFETY: the CPU has AVX and FMA (checked above).
                let fused = unsafe { states_both_ways_avx(q, w, target) };
                assert_eq!(fused, states_both_ways_in::<true>(q, w, target));
                // And the corrections added to their series.
                let change = [1e-6 * seed, -2e-7, 3e-7].map(|x| Vector3::new(x, -x, 0.5 * x));
                let change = [&change[0], &change[1], &change[2]];
                let series = |e: &Expansion| MidpointSeries {
                    order: e.order,
                    q: e.q,
                    w: e.w,
                    velocity_scale: 2.0,
                    tolerance: accuracy.tolerance,
                };
                let (mut portable_lanes, mut avx) = (series(&portable_lanes), series(&avx));
                portable_lanes.correct_in::<Portable>(change, &mut Correction::zeros());
                // SAFETY: the CPU has AVX and FMA (checked above).
                unsafe { avx.correct_avx(change, &mut Correction::zeros()) };
                let bits = |s: &MidpointSeries| -> Vec<u64> {
                    let q = s.q.iter().flat_map(|q| q.coords.iter().copied());
                    q.chain(s.w.iter().flat_map(|w| w.iter().copied()))
                        .map(f64::to_bits)
                        .collect()
                };
                assert_eq!(bits(&portable_lanes), bits(&avx));
            }
        }
    }

    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    #[test]
    fn states_both_ways_are_the_series_summed_at_each_end() {
        let mid = State {
            q: Quaternion::new(0.8, 0.1, -0.5, 0.3).normalize(),
            ..start([0.5, -0.3, 1.2], [2.0, 1.0, -1.0])
        };
        let mut e = Expansion::empty();
        let h = e.expand(&mid, &Vector3::new(3.0, -2.0, 0.5), 0.5, 1.2, ACCURATE);
        let (back, forward) = e.states_both_ways(h);
        for (both_ways, single) in [(back, e.state_at(-h)), (forward, e.state_at(h))] {
            assert!((both_ways.q.coords - single.q.coords).amax() < 1e-15);
            assert!((both_ways.w - single.w).amax() < 1e-14);
            assert!((both_ways.a - single.a).amax() < 1e-14);
        }
    }
}
