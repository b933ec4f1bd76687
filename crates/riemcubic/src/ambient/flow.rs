//! Taylor-series integration of the Euler-Lagrange system in ambient coordinates, with its
//! variational equations and dense output.
//!
//! With `V1 = x'`, `V2 = D_t x'`, `V3 = D_t^2 x'` and `dY/dt = D_t Y - kappa <x', Y> x` on a
//! space of constant curvature `kappa` (see [`Manifold`]), the system
//! `D_t V1 = V2, D_t V2 = V3, D_t V3 = -R(V2, V1) V1` reads
//!
//! ```text
//! x'  = V1
//! V1' = V2 - kappa <V1, V1> x
//! V2' = V3 - kappa <V1, V2> x
//! V3' = -kappa (<V1, V1> V2 - <V1, V2> V1) - kappa <V1, V3> x
//! ```
//!
//! Why a Taylor method: the right-hand side is a cubic polynomial, so its Taylor coefficients
//! come from Cauchy products in O(order^2) per step, to any order, and the variational
//! equations are expanded by the same recursion; order 20 with steps from the decay of the last
//! coefficients (as [`crate::so3::taylor`] does for SO(3)) reaches rounding level on unit intervals in
//! a handful of steps, and the truncated series of each step is the dense output, exact to the
//! same tolerance at every query, with the covariant derivatives `V2`, `V3` available directly.
//! On `R^n` (`kappa = 0`) the series ends at degree 3 and one step is exact.

use nalgebra::{DMatrix, DVector};

use crate::ambient::manifold::Manifold;
use crate::error::Result;
use crate::serial::{invalid, Reader, Writer};

/// Order of the Taylor series of each step.
const ORDER: usize = 20;
/// Local truncation tolerance, relative to the size of the state.
const TOLERANCE: f64 = 1e-16;
/// More steps than this on one unit interval means the data are far outside any sensible range.
const MAX_STEPS: usize = 20_000;

/// The state `(x, V1, V2, V3)` in ambient coordinates (scaled time).
#[derive(Clone, Debug, PartialEq)]
pub(crate) struct State {
    pub y: [DVector<f64>; 4],
}

/// Derivatives of the state with respect to `D` parameters: one `m x D` matrix per component.
#[derive(Clone, Debug)]
pub(crate) struct Variation {
    pub y: [DMatrix<f64>; 4],
}

/// The ambient form and curvature of the system.
#[derive(Clone, Copy)]
struct Form {
    kappa: f64,
    /// `true` for the Minkowski form `-u0 v0 + u1 v1 + ...`.
    lorentzian: bool,
}

impl Form {
    fn of<M: Manifold>(manifold: &M) -> Self {
        let m = manifold.ambient_dimension();
        let e0 = DVector::from_fn(m, |i, _| if i == 0 { 1.0 } else { 0.0 });
        Self {
            kappa: manifold.curvature_constant(),
            lorentzian: manifold.inner(&e0, &e0) < 0.0,
        }
    }

    fn inner(&self, u: &[f64], v: &[f64]) -> f64 {
        let sum: f64 = u.iter().zip(v).map(|(a, b)| a * b).sum();
        if self.lorentzian {
            sum - 2.0 * u[0] * v[0]
        } else {
            sum
        }
    }
}

/// The three scalar products the system needs, by index into `V1, V2, V3`.
const PRODUCTS: [(usize, usize); 3] = [(1, 1), (1, 2), (1, 3)];

/// Taylor coefficients of one step of the base solution, in powers of the elapsed time, stored
/// flat (no allocation inside the recursion): coefficient `k` of component `i` is the slice
/// `coefficient(i, k)` of length `m`.
pub(crate) struct Expansion {
    m: usize,
    y: Vec<f64>,
    /// Coefficients of `<V1, V1>`, `<V1, V2>`, `<V1, V3>`.
    s: [[f64; ORDER + 1]; 3],
}

impl Expansion {
    fn offset(&self, i: usize, k: usize) -> usize {
        (i * (ORDER + 1) + k) * self.m
    }

    fn coefficient(&self, i: usize, k: usize) -> &[f64] {
        let o = self.offset(i, k);
        &self.y[o..o + self.m]
    }

    fn new(form: Form, start: &State) -> Self {
        let m = start.y[0].len();
        let mut e = Self {
            m,
            y: vec![0.0; 4 * (ORDER + 1) * m],
            s: [[0.0; ORDER + 1]; 3],
        };
        for (i, v) in start.y.iter().enumerate() {
            let o = e.offset(i, 0);
            e.y[o..o + m].copy_from_slice(v.as_slice());
        }
        let kappa = form.kappa;
        for k in 0..ORDER {
            for (p, &(a, b)) in PRODUCTS.iter().enumerate() {
                e.s[p][k] = (0..=k)
                    .map(|j| form.inner(e.coefficient(a, j), e.coefficient(b, k - j)))
                    .sum();
            }
            let scale = 1.0 / (k + 1) as f64;
            for r in 0..m {
                let at = |i: usize, j: usize| e.y[(i * (ORDER + 1) + j) * m + r];
                // Coefficient k of (s_p times component i), at row r.
                let product =
                    |p: usize, i: usize| (0..=k).map(|j| e.s[p][j] * at(i, k - j)).sum::<f64>();
                let mut next = [at(1, k), at(2, k), at(3, k), 0.0];
                if kappa != 0.0 {
                    next[1] -= kappa * product(0, 0);
                    next[2] -= kappa * product(1, 0);
                    next[3] -= kappa * (product(0, 2) - product(1, 1) + product(2, 0));
                }
                for (i, value) in next.into_iter().enumerate() {
                    e.y[(i * (ORDER + 1) + k + 1) * m + r] = value * scale;
                }
            }
        }
        e
    }

    /// The largest step whose truncation error stays below the tolerance.
    fn step_bound(&self, scale: f64) -> f64 {
        let mut bound = f64::INFINITY;
        for k in [ORDER - 1, ORDER] {
            let size = (0..4)
                .flat_map(|i| self.coefficient(i, k).iter())
                .fold(0.0, |a: f64, b| a.max(b.abs()))
                / scale;
            if size > 0.0 {
                bound = bound.min((TOLERANCE / size).powf(1.0 / k as f64));
            }
        }
        bound
    }

    fn state_at(&self, h: f64) -> State {
        State {
            y: std::array::from_fn(|i| {
                let mut out = DVector::from_column_slice(self.coefficient(i, ORDER));
                for k in (0..ORDER).rev() {
                    out *= h;
                    out += DVector::from_column_slice(self.coefficient(i, k));
                }
                out
            }),
        }
    }
}

impl Variation {
    /// Carries the variation across one step of length `h` of the expansion `e`, by the same
    /// recursion linearised: `d(s X) = s dX + ds X` with `d<Va, Vb> = <dVa, Vb> + <Va, dVb>`.
    /// Coefficient `k` of component `i` is the column-major `m x D` block `block(i, k)`.
    fn advance(&self, form: Form, e: &Expansion, h: f64) -> Self {
        let (m, d) = (self.y[0].nrows(), self.y[0].ncols());
        let size = m * d;
        let block = |i: usize, k: usize| (i * (ORDER + 1) + k) * size;
        let mut dy = vec![0.0; 4 * (ORDER + 1) * size];
        for (i, v) in self.y.iter().enumerate() {
            dy[block(i, 0)..block(i, 0) + size].copy_from_slice(v.as_slice());
        }
        // sigma[p][k * d + col]: coefficient k of the variation of product p, column col.
        let mut sigma: [Vec<f64>; 3] = std::array::from_fn(|_| vec![0.0; (ORDER + 1) * d]);
        let kappa = form.kappa;
        for k in 0..ORDER {
            if kappa != 0.0 {
                for (p, &(a, b)) in PRODUCTS.iter().enumerate() {
                    for col in 0..d {
                        let column = |i: usize, j: usize| {
                            let o = block(i, j) + col * m;
                            &dy[o..o + m]
                        };
                        sigma[p][k * d + col] = (0..=k)
                            .map(|j| {
                                form.inner(e.coefficient(b, k - j), column(a, j))
                                    + form.inner(e.coefficient(a, j), column(b, k - j))
                            })
                            .sum();
                    }
                }
            }
            // Coefficient k + 1 of each component, block by block: the linear part, then for
            // each term s_p X_i of the system, s_p dX_i + sigma_p X_i.
            let mut next: [Vec<f64>; 4] = std::array::from_fn(|i| {
                if i < 3 {
                    dy[block(i + 1, k)..block(i + 1, k) + size].to_vec()
                } else {
                    vec![0.0; size]
                }
            });
            if kappa != 0.0 {
                // (target component, sign, product p, component i)
                let terms = [
                    (1, 1.0, 0, 0),
                    (2, 1.0, 1, 0),
                    (3, 1.0, 0, 2),
                    (3, -1.0, 1, 1),
                    (3, 1.0, 2, 0),
                ];
                for (target, sign, p, i) in terms {
                    let out = &mut next[target];
                    for j in 0..=k {
                        let weight = -kappa * sign * e.s[p][j];
                        let source = &dy[block(i, k - j)..block(i, k - j) + size];
                        for (o, v) in out.iter_mut().zip(source) {
                            *o += weight * v;
                        }
                        let x = e.coefficient(i, k - j);
                        for col in 0..d {
                            let weight = -kappa * sign * sigma[p][j * d + col];
                            for (o, v) in out[col * m..(col + 1) * m].iter_mut().zip(x) {
                                *o += weight * v;
                            }
                        }
                    }
                }
            }
            let scale = 1.0 / (k + 1) as f64;
            for (i, values) in next.iter().enumerate() {
                let target = &mut dy[block(i, k + 1)..block(i, k + 1) + size];
                for (t, v) in target.iter_mut().zip(values) {
                    *t = v * scale;
                }
            }
        }
        Self {
            y: std::array::from_fn(|i| {
                let mut out = DMatrix::from_column_slice(m, d, &dy[block(i, ORDER)..][..size]);
                for k in (0..ORDER).rev() {
                    out *= h;
                    out += DMatrix::from_column_slice(m, d, &dy[block(i, k)..][..size]);
                }
                out
            }),
        }
    }
}

/// `sum_k c_k h^k` for the coefficients `c_0..c_ORDER`.
fn horner(coefficients: &[DVector<f64>], h: f64) -> DVector<f64> {
    let mut out = coefficients[ORDER].clone();
    for c in coefficients[..ORDER].iter().rev() {
        out *= h;
        out += c;
    }
    out
}

/// One step of the dense output: the Taylor coefficients scaled to `u = (s - start) / length`.
#[derive(Clone, Debug)]
pub(crate) struct Segment {
    pub start: f64,
    pub length: f64,
    y: [Vec<DVector<f64>>; 4],
}

impl Segment {
    fn new(e: &Expansion, start: f64, length: f64) -> Self {
        let y = std::array::from_fn(|i| {
            let mut scale = 1.0;
            (0..=ORDER)
                .map(|k| {
                    let scaled = DVector::from_column_slice(e.coefficient(i, k)) * scale;
                    scale *= length;
                    scaled
                })
                .collect()
        });
        Self { start, length, y }
    }

    /// Component `i` (0: `x`, 1: `V1`, 2: `V2`, 3: `V3`) at `u`.
    pub fn component(&self, i: usize, u: f64) -> DVector<f64> {
        horner(&self.y[i], u)
    }

    /// `integral <V2, V2> ds` over the segment, exactly for the truncated series.
    fn acceleration_energy<M: Manifold>(&self, manifold: &M) -> f64 {
        let c = &self.y[2];
        let mut total = 0.0;
        for k in 0..=ORDER {
            for l in 0..=ORDER {
                total += manifold.inner(&c[k], &c[l]) / (k + l + 1) as f64;
            }
        }
        total * self.length.abs()
    }
}

/// The dense output of one interval in scaled time `s` in `[0, 1]`.
#[derive(Clone, Debug)]
pub(crate) struct Trajectory {
    segments: Vec<Segment>,
}

impl Trajectory {
    /// Component `i` (0: `x`, 1: `V1`, 2: `V2`, 3: `V3`) at `s`.
    pub fn component(&self, i: usize, s: f64) -> DVector<f64> {
        let k = self
            .segments
            .partition_point(|seg| seg.start <= s)
            .saturating_sub(1);
        let seg = &self.segments[k];
        seg.component(i, (s - seg.start) / seg.length)
    }

    /// Appends the segments to `w`, as [`Self::read_from`] reads them.
    pub fn write_to(&self, w: &mut Writer) {
        w.u64(self.segments.len());
        for seg in &self.segments {
            w.f64(seg.start);
            w.f64(seg.length);
            for c in seg.y.iter().flatten() {
                w.f64s(c.iter().copied());
            }
        }
    }

    /// A trajectory in `R^width` written by [`Self::write_to`], its shape checked.
    pub fn read_from(r: &mut Reader<'_>, width: usize) -> Result<Self> {
        let coefficient_bytes = 4 * (ORDER + 1) * (8 + 8 * width);
        let n = r.count("segments", 16 + coefficient_bytes)?;
        if n == 0 {
            return Err(invalid("an interval has no dense output"));
        }
        let mut segments = Vec::with_capacity(n);
        for _ in 0..n {
            let (start, length) = (r.f64("a segment's start")?, r.f64("a segment's length")?);
            if length == 0.0 {
                return Err(invalid("a segment has zero length"));
            }
            let mut component = || -> Result<Vec<DVector<f64>>> {
                (0..=ORDER)
                    .map(|_| {
                        let c = r.f64s("a coefficient")?;
                        (c.len() == width)
                            .then(|| DVector::from_vec(c))
                            .ok_or_else(|| invalid("a coefficient has the wrong dimension"))
                    })
                    .collect()
            };
            let y = [component()?, component()?, component()?, component()?];
            segments.push(Segment { start, length, y });
        }
        Ok(Self { segments })
    }

    /// `integral_0^1 <V2, V2> ds`.
    pub fn acceleration_energy<M: Manifold>(&self, manifold: &M) -> f64 {
        self.segments
            .iter()
            .map(|s| s.acceleration_energy(manifold))
            .sum()
    }
}

/// Integrates over `s` in `[0, 1]` from `start`, carrying `variation` along if given, and
/// recording the dense output if asked. `None` if the solution needs an absurd number of steps
/// or stops being finite.
pub(crate) fn flow<M: Manifold>(
    manifold: &M,
    start: &State,
    variation: Option<Variation>,
    record: bool,
) -> Option<(State, Option<Variation>, Option<Trajectory>)> {
    flow_over(manifold, start, 1.0, MAX_STEPS, variation, record)
}

/// The dense output of the flow from `start` over `s` in `[0, span]` (`span > 0`), in at most
/// `max_steps` steps.
pub(crate) fn record<M: Manifold>(
    manifold: &M,
    start: &State,
    span: f64,
    max_steps: usize,
) -> Option<Trajectory> {
    flow_over(manifold, start, span, max_steps, None, true)?.2
}

/// [`flow`] over `[0, span]` in at most `max_steps` steps.
fn flow_over<M: Manifold>(
    manifold: &M,
    start: &State,
    span: f64,
    max_steps: usize,
    mut variation: Option<Variation>,
    record: bool,
) -> Option<(State, Option<Variation>, Option<Trajectory>)> {
    let form = Form::of(manifold);
    let scale = start.y.iter().map(|v| v.amax()).fold(1.0, f64::max);
    let mut state = start.clone();
    let mut segments = Vec::new();
    let mut s = 0.0;
    for _ in 0..max_steps {
        let e = Expansion::new(form, &state);
        let bound = e.step_bound(scale);
        if bound.is_nan() || bound <= 0.0 {
            return None;
        }
        let remaining = span - s;
        let last = remaining <= bound;
        let h = if last { remaining } else { bound };
        if let Some(v) = variation.as_mut() {
            *v = v.advance(form, &e, h);
        }
        if record {
            segments.push(Segment::new(&e, s, h));
        }
        state = e.state_at(h);
        if !state.y.iter().all(|v| v.iter().all(|c| c.is_finite())) {
            return None;
        }
        if last {
            let trajectory = record.then_some(Trajectory { segments });
            return Some((state, variation, trajectory));
        }
        s += h;
    }
    None
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::ambient::manifold::{Hyperbolic, Sphere};

    fn sphere_start() -> State {
        let x = DVector::from_vec(vec![0.0, 0.6, 0.8]);
        let p = |v: Vec<f64>| {
            let v = DVector::from_vec(v);
            &v - &x * x.dot(&v)
        };
        State {
            y: [
                x.clone(),
                p(vec![1.5, -0.4, 0.3]),
                p(vec![-2.0, 1.0, 0.5]),
                p(vec![3.0, 2.0, -1.0]),
            ],
        }
    }

    fn hyperbolic_start() -> State {
        let x = DVector::from_vec(vec![(1.0f64 + 0.25 + 0.09).sqrt(), 0.5, -0.3]);
        let h = Hyperbolic::new(2);
        let p = |v: Vec<f64>| h.project_tangent(&x, &DVector::from_vec(v));
        State {
            y: [
                x.clone(),
                p(vec![0.0, 1.2, 0.7]),
                p(vec![0.0, -1.0, 2.0]),
                p(vec![0.0, 3.0, 1.0]),
            ],
        }
    }

    /// Fixed-step RK4 on the same ambient system.
    fn rk4<M: Manifold>(m: &M, start: &State, steps: usize) -> State {
        let kappa = m.curvature_constant();
        let f = |y: &[DVector<f64>; 4]| -> [DVector<f64>; 4] {
            let (x, v1, v2, v3) = (&y[0], &y[1], &y[2], &y[3]);
            let (s11, s12, s13) = (m.inner(v1, v1), m.inner(v1, v2), m.inner(v1, v3));
            [
                v1.clone(),
                v2 - x * (kappa * s11),
                v3 - x * (kappa * s12),
                -(v2 * s11 - v1 * s12) * kappa - x * (kappa * s13),
            ]
        };
        let add = |y: &[DVector<f64>; 4], k: &[DVector<f64>; 4], h: f64| -> [DVector<f64>; 4] {
            std::array::from_fn(|i| &y[i] + &k[i] * h)
        };
        let h = 1.0 / steps as f64;
        let mut y = start.y.clone();
        for _ in 0..steps {
            let k1 = f(&y);
            let k2 = f(&add(&y, &k1, h / 2.0));
            let k3 = f(&add(&y, &k2, h / 2.0));
            let k4 = f(&add(&y, &k3, h));
            y = std::array::from_fn(|i| {
                &y[i] + (&k1[i] + &k2[i] * 2.0 + &k3[i] * 2.0 + &k4[i]) * (h / 6.0)
            });
        }
        State { y }
    }

    fn distance(a: &State, b: &State) -> f64 {
        (0..4)
            .map(|i| (&a.y[i] - &b.y[i]).amax())
            .fold(0.0, f64::max)
    }

    #[test]
    fn rk4_converges_to_the_taylor_solution_at_fourth_order() {
        for (m, start) in [
            (Sphere::new(2).curvature_constant(), sphere_start()),
            (-1.0, hyperbolic_start()),
        ] {
            let check = |exact: State, errors: Vec<f64>| {
                for pair in errors.windows(2) {
                    let order = (pair[0] / pair[1]).log2();
                    assert!((order - 4.0).abs() < 0.15, "order {order}: {errors:?}");
                }
                exact
            };
            if m > 0.0 {
                let s = Sphere::new(2);
                let exact = flow(&s, &start, None, false).unwrap().0;
                let errors = [100, 200, 400]
                    .iter()
                    .map(|&n| distance(&rk4(&s, &start, n), &exact))
                    .collect();
                check(exact, errors);
            } else {
                let h = Hyperbolic::new(2);
                let exact = flow(&h, &start, None, false).unwrap().0;
                let errors = [100, 200, 400]
                    .iter()
                    .map(|&n| distance(&rk4(&h, &start, n), &exact))
                    .collect();
                check(exact, errors);
            }
        }
    }

    #[test]
    fn the_solution_stays_on_the_sphere_with_tangent_fields() {
        let s = Sphere::new(2);
        let (_, _, trajectory) = flow(&s, &sphere_start(), None, true).unwrap();
        let trajectory = trajectory.unwrap();
        for i in 0..=50 {
            let u = i as f64 / 50.0;
            let x = trajectory.component(0, u);
            assert!((x.norm() - 1.0).abs() < 1e-13);
            for c in 1..4 {
                assert!(x.dot(&trajectory.component(c, u)).abs() < 1e-12);
            }
        }
    }

    /// Checks the constraints and the invariant `<V1, V3> - <V2, V2> / 2` (constant along every
    /// Riemannian cubic: its derivative is `<D_t V3, V1> = -<R(V2, V1) V1, V1> = 0`) along the
    /// solution from `start`, to rounding relative to the sizes of the terms.
    fn check_invariants<M: Manifold>(manifold: &M, start: &State, radius2: f64) {
        let trajectory = flow(manifold, start, None, true).unwrap().2.unwrap();
        let dot = |a: &DVector<f64>, b: &DVector<f64>| manifold.inner(a, b);
        let invariant = |v: &[DVector<f64>]| dot(&v[1], &v[3]) - dot(&v[2], &v[2]) / 2.0;
        let first = invariant(&start.y);
        for i in 0..=40 {
            let v: Vec<DVector<f64>> = (0..4)
                .map(|c| trajectory.component(c, i as f64 / 40.0))
                .collect();
            // Rounding scales: |x|^2 for the constraint, |x| |V| for tangency, the terms'
            // sizes for the invariant (the hyperboloid's coordinates grow exponentially).
            let size = v[0].norm_squared();
            assert!(
                (dot(&v[0], &v[0]) - radius2).abs() < 1e-13 * size,
                "step {i}"
            );
            for c in &v[1..] {
                assert!(
                    dot(&v[0], c).abs() < 1e-13 * size.sqrt() * c.norm(),
                    "step {i}"
                );
            }
            let scale = v[1].norm() * v[3].norm() + v[2].norm_squared();
            assert!((invariant(&v) - first).abs() < 1e-13 * scale, "step {i}");
        }
    }

    #[test]
    fn invariant_and_constraints_hold_to_rounding_on_a_fast_interval() {
        let fast = |mut s: State, factor: f64| {
            for i in 1..4 {
                s.y[i] *= factor * i as f64;
            }
            s
        };
        // |V1| ~ 3, |V2| ~ 9, |V3| ~ 22 on the sphere. On the hyperboloid the coordinates grow
        // like e^distance and the model's rounding with them, so a milder motion there.
        check_invariants(&Sphere::new(2), &fast(sphere_start(), 2.0), 1.0);
        check_invariants(&Hyperbolic::new(2), &fast(hyperbolic_start(), 1.0), -1.0);
    }

    #[test]
    fn variation_matches_finite_differences() {
        let s = Sphere::new(2);
        let start = sphere_start();
        let basis = s.tangent_basis(&start.y[0]);
        // Vary V1, V2, V3 in the tangent basis: 6 columns.
        let mut v = Variation {
            y: std::array::from_fn(|_| DMatrix::zeros(3, 6)),
        };
        for c in 0..6 {
            v.y[1 + c / 2].set_column(c, &basis.column(c % 2));
        }
        let (_, var, _) = flow(&s, &start, Some(v), false).unwrap();
        let var = var.unwrap();
        let eps = 1e-6;
        for c in 0..6 {
            let shifted = |sign: f64| {
                let mut p = start.clone();
                p.y[1 + c / 2] += basis.column(c % 2) * (sign * eps);
                flow(&s, &p, None, false).unwrap().0
            };
            let (plus, minus) = (shifted(1.0), shifted(-1.0));
            for i in 0..4 {
                let fd = (&plus.y[i] - &minus.y[i]) / (2.0 * eps);
                assert!(
                    (fd - var.y[i].column(c)).amax() < 1e-7,
                    "column {c}, part {i}"
                );
            }
        }
    }
}
