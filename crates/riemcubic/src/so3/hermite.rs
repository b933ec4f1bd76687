//! The two-point Hermite problem on one knot interval (the paper's "type I" piece).
//!
//! In scaled time `s` in `[0, 1]`, given the end rotations `x0`, `x1` and the scaled body
//! velocities `W0`, `W1`, find `A0 = W'(0)` and the constant `C` of `W'' = W' x W + C` such that
//! `W(1) = W1` and `x(1) = x1`. Newton shooting with the Jacobian from the variational
//! equations, started at the Lie-algebra cubic corrected to fourth order in the data; damped by
//! backtracking, and if that fails, continued in the data from the trivial problem, or along
//! smooth curves meeting the data (beyond `|W|` of about 2 pi, where the first path folds).

use nalgebra::{SMatrix, SVector, UnitQuaternion, Vector3};

use crate::numerics::continuation;
use crate::numerics::entries::{finite, largest};
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
use crate::numerics::lanes::{avx_and_fma, F64x4};
use crate::numerics::lanes::{splat_vector, F64x2x2, Lanes};
use crate::so3;
use crate::so3::newton;
use crate::so3::rotation_vector_spline::RotationVectorCubic;
use crate::so3::symmetries;
use crate::so3::taylor::{self, Accuracy, Segment, State, ACCURATE, ROUGH};

/// The largest `|w| h` (rad) at either knot of an interval that the Hermite solver of SO(3)
/// takes on: five turns. Up to four it is tested to solve; beyond, the paths it follows fold
/// ever more often and each try costs more, so the data is refused at once.
pub const MAX_TURN: f64 = 10.0 * std::f64::consts::PI;

/// `Err` with the larger of `|W0|` and `|W1|` if that exceeds [`MAX_TURN`].
pub(crate) fn within_reach(data: &HermiteData) -> Result<(), f64> {
    let turn = data.w0.norm().max(data.w1.norm());
    if turn > MAX_TURN {
        Err(turn)
    } else {
        Ok(())
    }
}

/// Residuals below this (times the data's velocity scale) end the iteration.
pub(crate) const TARGET: f64 = 1e-14;
/// Residuals below this (times the data's velocity scale) count as converged.
pub(crate) const ACCEPT: f64 = 1e-12;
/// `1 / 6`, by which the formulas below multiply: a division costs several multiplications.
const SIXTH: f64 = 1.0 / 6.0;
/// Rough iterations stop here and accurate ones take over: the derivatives the C2 iteration
/// keeps must be this close to the solution's.
const ROUGH_TARGET: f64 = 1e-6;

/// The nodes `i / 6` and the weights there of the integrals of `N` ([`HermiteData::first_guess`])
/// that the fourth-order solution reads, in the order `int_0^1 (1 - s)^2 / 2 N`,
/// `int_0^1 (1 - s) N`, `int_0^1 N`, and the same over `[0, 1/2]` with `1/2 - s`: the integrals
/// of the Lagrange polynomials of the nodes, in exact rational arithmetic, so exact for `N`
/// of degree six.
const EQUISPACED: [(f64, [f64; 6]); 7] = [
    (
        0.0,
        [
            33.0 / 1400.0,
            41.0 / 840.0,
            41.0 / 840.0,
            1959.0 / 358400.0,
            253.0 / 10752.0,
            137.0 / 2688.0,
        ],
    ),
    (
        1.0 / 6.0,
        [
            33.0 / 350.0,
            3.0 / 14.0,
            9.0 / 35.0,
            1599.0 / 89600.0,
            165.0 / 1792.0,
            27.0 / 112.0,
        ],
    ),
    (
        1.0 / 3.0,
        [
            -3.0 / 560.0,
            3.0 / 140.0,
            9.0 / 280.0,
            -537.0 / 71680.0,
            -267.0 / 17920.0,
            387.0 / 4480.0,
        ],
    ),
    (
        0.5,
        [
            2.0 / 35.0,
            17.0 / 105.0,
            34.0 / 105.0,
            1.0 / 120.0,
            5.0 / 128.0,
            17.0 / 105.0,
        ],
    ),
    (
        2.0 / 3.0,
        [
            -3.0 / 280.0,
            3.0 / 280.0,
            9.0 / 280.0,
            -327.0 / 71680.0,
            -363.0 / 17920.0,
            -243.0 / 4480.0,
        ],
    ),
    (
        5.0 / 6.0,
        [
            3.0 / 350.0,
            3.0 / 70.0,
            9.0 / 35.0,
            129.0 / 89600.0,
            57.0 / 8960.0,
            9.0 / 560.0,
        ],
    ),
    (
        1.0,
        [
            -1.0 / 1200.0,
            0.0,
            41.0 / 840.0,
            -71.0 / 358400.0,
            -47.0 / 53760.0,
            -29.0 / 13440.0,
        ],
    ),
];

/// The nodes of [`EQUISPACED`] as two chunks of four lanes, the last a copy of the first with
/// zero weights: `N` is evaluated at four nodes at once ([`integrals`]).
const NODES: [f64; 2 * CHUNK] = {
    let mut nodes = [0.0; 2 * CHUNK];
    let mut j = 0;
    while j < EQUISPACED.len() {
        nodes[j] = EQUISPACED[j].0;
        j += 1;
    }
    nodes
};
/// The weights of [`EQUISPACED`] at the [`NODES`], one row per integral.
const WEIGHTS: [[f64; 2 * CHUNK]; 6] = {
    let mut weights = [[0.0; 2 * CHUNK]; 6];
    let mut j = 0;
    while j < EQUISPACED.len() {
        let mut m = 0;
        while m < 6 {
            weights[m][j] = EQUISPACED[j].1[m];
            m += 1;
        }
        j += 1;
    }
    weights
};
/// Nodes per chunk of lanes.
const CHUNK: usize = 4;

/// A vector at each node of a chunk, its components in lanes.
type AtNodes<V> = [V; 3];

/// `u x v`, lane-wise.
#[inline(always)]
fn cross<V: Lanes>(u: &AtNodes<V>, v: &AtNodes<V>) -> AtNodes<V> {
    [
        u[1] * v[2] - u[2] * v[1],
        u[2] * v[0] - u[0] * v[2],
        u[0] * v[1] - u[1] * v[0],
    ]
}

/// `s u + v`, lane-wise.
#[inline(always)]
fn scaled_add<V: Lanes>(s: V, u: &AtNodes<V>, v: &AtNodes<V>) -> AtNodes<V> {
    [s * u[0] + v[0], s * u[1] + v[1], s * u[2] + v[2]]
}

/// `u - v`, lane-wise.
#[inline(always)]
fn sub<V: Lanes>(u: &AtNodes<V>, v: &AtNodes<V>) -> AtNodes<V> {
    [u[0] - v[0], u[1] - v[1], u[2] - v[2]]
}

/// `N(s)` of [`HermiteData::first_guess`] at the nodes `s` on the second-order cubic
/// `phi = W0 s + a s^2 / 2 + b s^3 / 6` with the constant `c`.
#[inline(always)]
fn perturbations<V: Lanes>(
    s: V,
    w0: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> AtNodes<V> {
    let (w0, a_v, b_half) = (
        splat_vector::<V>(w0),
        splat_vector::<V>(a),
        splat_vector::<V>(&(b * 0.5)),
    );
    let d2 = scaled_add(s, &splat_vector(b), &a_v);
    let d1 = scaled_add(s, &scaled_add(s, &b_half, &a_v), &w0);
    let phi_over_s = scaled_add(
        s,
        &scaled_add(s, &splat_vector(&(b * SIXTH)), &splat_vector(&(a * 0.5))),
        &w0,
    );
    let phi = [phi_over_s[0] * s, phi_over_s[1] * s, phi_over_s[2] * s];
    // In four cross products: by the Jacobi identity
    // `d1 x (phi x d2) - phi x (d1 x d2) = d2 x (phi x d1)`.
    let first = cross(&d2, &sub(&d1, &cross(&phi, &d1)));
    let second = cross(
        &phi,
        &sub(&b_half, &cross(&phi, &splat_vector(&(c * SIXTH)))),
    );
    let half = V::splat(0.5);
    [
        half * first[0] + second[0],
        half * first[1] + second[1],
        half * first[2] + second[2],
    ]
}

/// The integrals of `N` ([`EQUISPACED`]) on the second-order cubic `(a, b, c)` of
/// [`perturbations`], in the order of [`EQUISPACED`]'s weights.
///
/// On x86-64 CPUs with AVX and FMA in `F64x4` lanes, else in [`F64x2x2`]: the same arithmetic
/// either way (see [`crate::numerics::lanes`]).
fn integrals(
    w0: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> [Vector3<f64>; 6] {
    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    if avx_and_fma() {
        // SAFETY: the CPU has AVX and FMA.
        return unsafe { integrals_avx(w0, a, b, c) };
    }
    integrals_in::<F64x2x2>(w0, a, b, c)
}

/// [`integrals`] compiled with AVX and FMA enabled.
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
#[target_feature(enable = "avx,fma")]
unsafe fn integrals_avx(
    w0: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> [Vector3<f64>; 6] {
    integrals_in::<F64x4>(w0, a, b, c)
}

/// [`integrals`] in lanes `V`.
#[inline(always)]
fn integrals_in<V: Lanes>(
    w0: &Vector3<f64>,
    a: &Vector3<f64>,
    b: &Vector3<f64>,
    c: &Vector3<f64>,
) -> [Vector3<f64>; 6] {
    // Written out, not mapped: a closure the compiler leaves out of line would not be compiled
    // with AVX.
    let n = [
        perturbations(V::load(&NODES[..CHUNK]), w0, a, b, c),
        perturbations(V::load(&NODES[CHUNK..]), w0, a, b, c),
    ];
    [
        integral(&WEIGHTS[0], &n),
        integral(&WEIGHTS[1], &n),
        integral(&WEIGHTS[2], &n),
        integral(&WEIGHTS[3], &n),
        integral(&WEIGHTS[4], &n),
        integral(&WEIGHTS[5], &n),
    ]
}

/// `sum_j weights[j] n(s_j)` over the [`NODES`], `n` at their two chunks.
#[inline(always)]
fn integral<V: Lanes>(weights: &[f64; 2 * CHUNK], [low, high]: &[AtNodes<V>; 2]) -> Vector3<f64> {
    let (first, second) = (V::load(&weights[..CHUNK]), V::load(&weights[CHUNK..]));
    Vector3::new(
        second.mul_add(high[0], first * low[0]).total(),
        second.mul_add(high[1], first * low[1]).total(),
        second.mul_add(high[2], first * low[2]).total(),
    )
}

/// The data of one interval, in scaled time.
#[derive(Clone, Copy, Debug)]
pub(crate) struct HermiteData {
    pub x0: UnitQuaternion<f64>,
    pub x1: UnitQuaternion<f64>,
    pub w0: Vector3<f64>,
    pub w1: Vector3<f64>,
}

/// The unknowns: `A0 = W'(0)` and `C`.
pub(crate) type Unknowns = SVector<f64, 6>;

fn unknowns(a0: &Vector3<f64>, c: &Vector3<f64>) -> Unknowns {
    Unknowns::new(a0.x, a0.y, a0.z, c.x, c.y, c.z)
}

impl HermiteData {
    /// The same problem in reversed time, `x(1 - s)`.
    pub fn reversed(&self) -> Self {
        Self {
            x0: self.x1,
            x1: self.x0,
            w0: -self.w1,
            w1: -self.w0,
        }
    }

    pub fn velocity_scale(&self) -> f64 {
        1.0_f64.max(largest(&self.w0)).max(largest(&self.w1))
    }

    /// The data scaled by `lambda` from the trivial problem (rest at `x0`), for continuation:
    /// velocities times `lambda`, and `x1` moved to `x0 exp(lambda chord)`, with `chord` this
    /// data's [`chord`](Self::chord).
    pub fn scaled(&self, chord: &Vector3<f64>, lambda: f64) -> Self {
        Self {
            x0: self.x0,
            x1: self.x0 * so3::exp(&(chord * lambda)),
            w0: self.w0 * lambda,
            w1: self.w1 * lambda,
        }
    }

    /// The relative rotation `log(x0^-1 x1)` in the body frame of `x0`.
    pub fn chord(&self) -> Vector3<f64> {
        so3::log(&so3::between(&self.x0, &self.x1))
    }

    /// The cubic of the linearised (Lie-algebra) problem corrected to second order in the data:
    /// `(W'(0), C, g)`.
    ///
    /// With `x = x0 exp(phi)`, `W = phi' - phi x phi' / 2 + O(3)`, and the equation becomes
    /// `phi''' = C + g` with `g = A x W0 / 2` constant to second order (`A` the first-order
    /// `W'(0)`), while `W(1) = W1` asks `phi'(1) = W1 + r x W1 / 2`. So the Lie-algebra cubic of
    /// the shifted data `r - g / 6`, `W1 + r x W1 / 2 - g / 2` solves it to third order.
    /// `r` is the [`chord`](Self::chord).
    fn second_order(&self, r: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (a, _) = self.cubic(r, self.w1);
        let g = 0.5 * a.cross(&self.w0);
        let (a0, c) = self.cubic(r - g / 6.0, self.w1 + 0.5 * r.cross(&self.w1) - g / 2.0);
        (a0, c, g)
    }

    /// `(W'(0), C)` of the Lie-algebra cubic `phi` from `W0` to `phi(1) = r`, `phi'(1) = w1`.
    fn cubic(&self, r: Vector3<f64>, w1: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        (
            6.0 * r - 4.0 * self.w0 - 2.0 * w1,
            6.0 * (self.w0 + w1) - 12.0 * r,
        )
    }

    /// The first guess of the unknowns: the solution to fourth order in the data.
    ///
    /// With `x = x0 exp(phi)` and `W = phi' - phi x phi' / 2 + phi x (phi x phi') / 6 + O(4)`,
    /// the equation is `phi''' = C + N(s)` with, to third order,
    /// `N = phi'' x phi' / 2 + phi x phi''' / 2 - 2/3 phi'' x (phi x phi')
    /// + [phi' x (phi x phi'') - phi x (phi' x phi'') - phi x (phi x C)] / 6`,
    /// and the end conditions are `phi(1) = r`,
    /// `phi'(1) = J_r^-1(r) W1 = W1 + r x W1 / 2 + r x (r x W1) / 12 + O(5)`. `N` from the
    /// second-order cubic is right to third order; the Lie-algebra cubic of the data shifted by
    /// the triple integral `P` of `N` (`P(1) = int (1 - s)^2 / 2 N`, `P'(1) = int (1 - s) N`,
    /// exact from seven values, [`EQUISPACED`], `N` being of degree six) then solves to fourth
    /// order, with `W'(0) = phi''(0)` and `C` those of the cubic (`P` starts with
    /// `N(0) s^3 / 6`).
    pub fn first_guess(&self) -> Unknowns {
        self.fourth_order(self.chord()).unknowns()
    }

    /// The fourth-order solution ([`Self::first_guess`]), `r` the [`chord`](Self::chord).
    pub fn fourth_order(&self, r: Vector3<f64>) -> FourthOrder {
        let (a, c, g) = self.second_order(r);
        // The second-order cubic: phi = W0 s + a s^2 / 2 + b s^3 / 6.
        let [shift, slope_shift, end_curvature, half_shift, half_slope_shift, half_curvature] =
            integrals(&self.w0, &a, &(c + g), &c);
        let half_turn = 0.5 * r.cross(&self.w1);
        let end_slope = self.w1 + half_turn + r.cross(&half_turn) * SIXTH;
        let (a0, c) = self.cubic(r - shift, end_slope - slope_shift);
        FourthOrder {
            chord: r,
            w0: self.w0,
            a0,
            c,
            end_slope,
            end_curvature,
            half: [half_shift, half_slope_shift, half_curvature],
        }
    }

    /// The unknowns of the second-order cubic.
    pub fn second_order_guess(&self) -> Unknowns {
        let (a0, c, _) = self.second_order(self.chord());
        unknowns(&a0, &c)
    }

    /// `W'(0)` and `W'(1)` of the second-order cubic: `W' = phi'' - phi x phi'' / 2`, with
    /// `phi''(1) = A0 + C + g`; `r` is the [`chord`](Self::chord).
    pub fn second_order_accelerations(&self, r: Vector3<f64>) -> (Vector3<f64>, Vector3<f64>) {
        let (a0, c, g) = self.second_order(r);
        let end = a0 + c + g;
        (a0, end - 0.5 * r.cross(&end))
    }

    fn start(&self, p: &Unknowns) -> (State, Vector3<f64>) {
        let state = State {
            q: *self.x0.quaternion(),
            w: self.w0,
            a: p.fixed_rows::<3>(0).into(),
        };
        (state, p.fixed_rows::<3>(3).into())
    }

    /// The residual `[W(1) - W1, log(x(1)^-1 x1)]` at the end state, and that rotation error.
    fn residual(&self, end: &State) -> (SVector<f64, 6>, Vector3<f64>) {
        let x_end = UnitQuaternion::new_normalize(end.q);
        let e = so3::log(&so3::between(&x_end, &self.x1));
        let mut residual = SVector::<f64, 6>::zeros();
        residual
            .fixed_rows_mut::<3>(0)
            .copy_from(&(end.w - self.w1));
        residual.fixed_rows_mut::<3>(3).copy_from(&e);
        (residual, e)
    }
}

/// The fourth-order solution of one interval ([`HermiteData::first_guess`]): the shifted
/// cubic's `W'(0)` and `C`, `phi'(1)`, and the triple integral `P` of `N` and its derivatives
/// where they are read.
pub(crate) struct FourthOrder {
    chord: Vector3<f64>,
    w0: Vector3<f64>,
    a0: Vector3<f64>,
    c: Vector3<f64>,
    /// `phi'(1) = J_r^-1(r) W1`, to fourth order.
    end_slope: Vector3<f64>,
    /// `P''(1) = int_0^1 N`.
    end_curvature: Vector3<f64>,
    /// `P(1/2)`, `P'(1/2)` and `P''(1/2)`.
    half: [Vector3<f64>; 3],
}

impl FourthOrder {
    /// The unknowns `(W'(0), C)`.
    pub fn unknowns(&self) -> Unknowns {
        unknowns(&self.a0, &self.c)
    }

    /// `W'(0)` and `W'(1)`: differentiating `W = phi' - phi x phi' / 2 + phi x (phi x phi') / 6`,
    /// `W' = phi'' - phi x phi'' / 2 + [phi' x (phi x phi') + phi x (phi x phi'')] / 6`, at
    /// `s = 1` with `phi = r`, `phi' = J_r^-1(r) W1` and `phi'' = A0 + C + int N` (the
    /// shifted cubic's, plus `P''(1)`).
    pub fn accelerations(&self) -> (Vector3<f64>, Vector3<f64>) {
        let d2 = self.a0 + self.c + self.end_curvature;
        (self.a0, acceleration(&self.chord, &self.end_slope, &d2))
    }

    /// `(W, W', C)` at `s = 1/2`: `phi` and its derivatives there, those of the shifted cubic
    /// plus `P(1/2)`, `P'(1/2)` and `P''(1/2)`, into `W` and `W'` as in [`Self::accelerations`].
    pub fn midpoint(&self) -> (Vector3<f64>, Vector3<f64>, Vector3<f64>) {
        let (a0, c, [shift, slope_shift, curvature]) = (self.a0, self.c, self.half);
        let phi = 0.5 * (self.w0 + 0.5 * (a0 * 0.5 + 0.5 * c * SIXTH)) + shift;
        let d1 = self.w0 + 0.5 * (a0 + 0.5 * c / 2.0) + slope_shift;
        let d2 = a0 + 0.5 * c + curvature;
        let w = d1 - 0.5 * phi.cross(&d1) + phi.cross(&phi.cross(&d1)) * SIXTH;
        (w, acceleration(&phi, &d1, &d2), c)
    }
}

/// `W' = phi'' - phi x phi'' / 2 + [phi' x (phi x phi') + phi x (phi x phi'')] / 6` from `phi`,
/// `phi'` and `phi''`, to third order ([`FourthOrder::accelerations`]).
fn acceleration(phi: &Vector3<f64>, d1: &Vector3<f64>, d2: &Vector3<f64>) -> Vector3<f64> {
    d2 - 0.5 * phi.cross(d2) + (d1.cross(&phi.cross(d1)) + phi.cross(&phi.cross(d2))) * SIXTH
}

/// Derivatives at one point with respect to all `D` parameters (the last six are `A0`, `C`;
/// with `D = 9` the first three are `W0`): of the residual and of `W'(1)`.
#[derive(Clone, Copy)]
pub(crate) struct Derivatives<const D: usize> {
    pub residual: SMatrix<f64, 6, D>,
    pub end_acceleration: SMatrix<f64, 3, D>,
}

impl<const D: usize> Derivatives<D> {
    fn unknowns(&self) -> SMatrix<f64, 6, 6> {
        self.residual.fixed_columns::<6>(D - 6).into()
    }
}

/// A rough shot: the residual and its derivatives.
struct Shot<const D: usize> {
    residual: SVector<f64, 6>,
    derivatives: Derivatives<D>,
}

/// Integrates from the unknowns `p` with the variational equations.
fn shoot<const D: usize>(data: &HermiteData, p: &Unknowns, accuracy: Accuracy) -> Option<Shot<D>> {
    let (start, c) = data.start(p);
    let (end, var) = symmetries::flow_with_jacobian::<D>(&start, &c, accuracy)?;
    // Moving x(1) to x(1) exp(xi) changes e = log(x(1)^-1 x1) by -J_l^-1(e) xi.
    let (residual, e) = data.residual(&end);
    let mut jacobian = SMatrix::<f64, 6, D>::zeros();
    jacobian.fixed_rows_mut::<3>(0).copy_from(&var.dw);
    jacobian
        .fixed_rows_mut::<3>(3)
        .copy_from(&(-so3::left_jacobian_inverse(&e) * var.xi));
    (finite(&residual) && finite(&jacobian)).then_some(Shot {
        residual,
        derivatives: Derivatives {
            residual: jacobian,
            end_acceleration: var.da,
        },
    })
}

/// A converged interval: the unknowns and `W'(1)`; the derivatives are those of a nearby
/// iterate (within about 1e-6), accurate enough for the Newton iterations that use them.
pub(crate) struct HermiteSolution<const D: usize> {
    pub unknowns: Unknowns,
    pub end_acceleration: Vector3<f64>,
    /// `Phi` in scaled time, `int_0^1 |W'|^2 ds`.
    pub energy: f64,
    pub derivatives: Derivatives<D>,
}

/// The accurate flow from `p`: residual, end state and, if `with_energy` (for a flow that
/// will probably be the last: the energy costs about a third of the flow, measured), `Phi`
/// in scaled time, `int |W'|^2 ds`.
pub(crate) fn accurate(
    data: &HermiteData,
    p: &Unknowns,
    with_energy: bool,
) -> Option<(SVector<f64, 6>, State, Option<f64>)> {
    let (start, c) = data.start(p);
    let (end, energy) = if with_energy {
        let (end, energy) = taylor::flow_with_energy(&start, &c, 1.0, ACCURATE)?;
        (end, Some(energy))
    } else {
        (taylor::flow(&start, &c, 1.0, ACCURATE, |_, _, _| {})?, None)
    };
    let (residual, _) = data.residual(&end);
    finite(&residual).then_some((residual, end, energy))
}

/// [`accurate`] with the dense output instead of the energy.
pub(crate) fn recorded(
    data: &HermiteData,
    p: &Unknowns,
) -> Option<(SVector<f64, 6>, State, Vec<Segment>)> {
    let (start, c) = data.start(p);
    let (end, segments) = taylor::record(&start, &c, 1.0, ACCURATE)?;
    let (residual, _) = data.residual(&end);
    finite(&residual).then_some((residual, end, segments))
}

/// Damped Newton with shots of the given accuracy, from `p` until the residual is below
/// `target`. Returns the last point and shot, and whether the target was reached.
fn damped_newton<const D: usize>(
    data: &HermiteData,
    p: Unknowns,
    accuracy: Accuracy,
    target: f64,
) -> Result<(Unknowns, Shot<D>, bool), f64> {
    newton::damped(
        p,
        target,
        |p| shoot::<D>(data, p, accuracy),
        |shot| largest(&shot.residual),
        |shot| shot.derivatives.unknowns().lu().solve(&-shot.residual),
    )
}

/// Newton from `guess`: rough iterations to [`ROUGH_TARGET`] and one more step, then accurate
/// residuals with the rough Jacobian; if that stalls, accurate Newton.
/// `Err` carries the smallest residual reached.
pub(crate) fn newton<const D: usize>(
    data: &HermiteData,
    guess: Unknowns,
) -> Result<HermiteSolution<D>, f64> {
    let scale = data.velocity_scale();
    let (p, rough, reached) = damped_newton::<D>(data, guess, ROUGH, ROUGH_TARGET * scale)?;
    // The Newton step from the last rough shot comes before any accurate flow: it lands within
    // the rough flow's truncation error (about 1e-8) of the solution.
    let lu = rough.derivatives.unknowns().lu();
    let blind = lu.solve(&-rough.residual).filter(|_| reached);
    let (p, (residual, end, energy)) = newton::polish(
        p,
        blind,
        TARGET * scale,
        |p, last| accurate(data, p, last),
        |flow| largest(&flow.0),
        |flow| lu.solve(&-flow.0),
    )?;
    let (p, end, energy, derivatives) = if largest(&residual) <= ACCEPT * scale {
        (p, end, energy, rough.derivatives)
    } else {
        // The rough phase did not get close enough: accurate Newton from here.
        let (p, shot, _) = damped_newton::<D>(data, p, ACCURATE, TARGET * scale)?;
        let (residual, end, energy) = accurate(data, &p, true).ok_or(f64::INFINITY)?;
        if largest(&residual) > ACCEPT * scale {
            return Err(largest(&residual));
        }
        (p, end, energy, shot.derivatives)
    };
    let energy = match energy {
        Some(energy) => energy,
        None => accurate(data, &p, true)
            .and_then(|(.., e)| e)
            .ok_or(f64::INFINITY)?,
    };
    Ok(HermiteSolution {
        unknowns: p,
        end_acceleration: end.a,
        energy,
        derivatives,
    })
}

/// Continuation in the data from the trivial problem (rest at `x0`), each solve from the
/// extrapolated previous solutions, the first from the second-order guess.
fn continued<const D: usize>(data: &HermiteData) -> Result<HermiteSolution<D>, f64> {
    let chord = data.chord();
    continuation::from_rest(
        Unknowns::zeros(),
        |s: &HermiteSolution<D>| &s.unknowns,
        |lambda, guess| {
            let scaled = data.scaled(&chord, lambda);
            newton::<D>(
                &scaled,
                guess.unwrap_or_else(|| scaled.second_order_guess()),
            )
        },
    )
}

/// First, largest and smallest steps of [`along_cubic`] in the head's length.
const FIRST_HEAD: f64 = 0.125;
const MAX_HEAD_STEP: f64 = 0.25;
const MIN_HEAD_STEP: f64 = 1.0 / 256.0;

/// Windings of the rotation-vector cubics [`along_cubic`] follows, in the order tried, about
/// the one nearest the data's mean velocity.
const WINDINGS: [f64; 7] = [0.0, -1.0, 1.0, -2.0, 2.0, -3.0, 3.0];

/// Continuation along smooth curves that meet the data, the interval's
/// [`RotationVectorCubic`]s: the head `[0, sigma]` of one is a Hermite problem of its own,
/// nearly the Lie-algebra cubic for small `sigma`, and each longer head is solved from the last
/// one's solution in unscaled time (`W'(0) / sigma^2`, `C / sigma^3`). Where the path of
/// solutions folds before `sigma = 1` (speeds beyond about 2 pi), the same is tried on the
/// time-reversed problem, then on the cubics of the next windings of the chord.
pub(crate) fn along_cubic<const D: usize>(data: &HermiteData) -> Result<HermiteSolution<D>, f64> {
    let reversed = data.reversed();
    let mut best = f64::INFINITY;
    for winding in WINDINGS {
        let forwards = along_winding::<D>(data, winding);
        let solved = forwards.or_else(|first| {
            let back = along_winding::<6>(&reversed, winding).map_err(|r| first.min(r))?;
            from_reversed::<D>(data, &back)
        });
        match solved {
            Ok(solved) => return Ok(solved),
            Err(residual) => best = best.min(residual),
        }
    }
    Err(best)
}

/// [`along_cubic`] on the cubic that ends at the chord's rotation vector lengthened by
/// `2 pi (j + winding)` about its axis, where `j` makes it nearest the mean velocity
/// `(W0 + W1) / 2` (which a smooth cubic's end is near).
fn along_winding<const D: usize>(
    data: &HermiteData,
    winding: f64,
) -> Result<HermiteSolution<D>, f64> {
    use std::f64::consts::TAU;
    let chord = data.chord();
    let mean = (data.w0 + data.w1) / 2.0;
    let axis = chord
        .try_normalize(f64::EPSILON)
        .unwrap_or_else(|| mean.try_normalize(f64::EPSILON).unwrap_or_else(Vector3::x));
    let nearest = ((mean.dot(&axis) - chord.norm()) / TAU).round();
    let end = chord + axis * (TAU * (nearest + winding));
    following(data, &RotationVectorCubic::new(&end, &data.w0, &data.w1))
}

/// Continuation in a parameter `p` from near 0 to 1 through the Hermite problems `at(p)`
/// (`at(1)` the data), each solved by Newton from `guess(p, last)`, `last` the previous
/// parameter and solution if any. `Err` carries the smallest residual of the failed solves.
fn along_path<const D: usize>(
    (first_step, min_step): (f64, f64),
    at: impl Fn(f64) -> HermiteData,
    guess: impl Fn(f64, Option<(f64, &Unknowns)>) -> Unknowns,
) -> Result<HermiteSolution<D>, f64> {
    let mut last: Option<(f64, HermiteSolution<D>)> = None;
    let mut best = f64::INFINITY;
    let reached = continuation::continuation(first_step, MAX_HEAD_STEP, min_step, |_, next| {
        let start = guess(
            next,
            last.as_ref().map(|(p, solved)| (*p, &solved.unknowns)),
        );
        match newton::<D>(&at(next), start) {
            Ok(solved) => {
                last = Some((next, solved));
                true
            }
            Err(residual) => {
                best = best.min(residual);
                false
            }
        }
    });
    match last {
        Some((_, solved)) if reached => Ok(solved),
        _ => Err(best),
    }
}

/// [`along_cubic`] on one cubic, which must meet the data.
pub(crate) fn following<const D: usize>(
    data: &HermiteData,
    cubic: &RotationVectorCubic,
) -> Result<HermiteSolution<D>, f64> {
    let head = |sigma: f64| {
        if sigma >= 1.0 {
            return *data;
        }
        let (r, w) = cubic.at(sigma);
        HermiteData {
            x0: data.x0,
            x1: data.x0 * so3::exp(&r),
            w0: data.w0 * sigma,
            w1: w * sigma,
        }
    };
    along_path::<D>((FIRST_HEAD, MIN_HEAD_STEP), head, |next, last| match last {
        None => head(next).first_guess(),
        Some((sigma, unknowns)) => {
            let ratio = next / sigma;
            let mut p = *unknowns;
            p.fixed_rows_mut::<3>(0).scale_mut(ratio * ratio);
            p.fixed_rows_mut::<3>(3).scale_mut(ratio * ratio * ratio);
            p
        }
    })
}

/// First and smallest steps of [`flattening`] in the scale of the rotation vectors.
const FIRST_SCALE: f64 = 0.125;
const MIN_SCALE_STEP: f64 = 1.0 / 1024.0;

/// The Riemannian cubic that continues `cubic` (which must meet the data) as the rotation
/// vectors grow from zero: at scale `mu` the problem is that of `cubic.scaled(mu)`, which for
/// small `mu` is nearly flat and solved from the cubic itself, and each larger scale is solved
/// from the last one's unknowns grown in proportion. Another path than [`following`]'s between
/// the same two ends, so it folds elsewhere.
pub(crate) fn flattening<const D: usize>(
    data: &HermiteData,
    cubic: &RotationVectorCubic,
) -> Result<HermiteSolution<D>, f64> {
    let at = |mu: f64| {
        if mu >= 1.0 {
            return *data;
        }
        let (r, w) = cubic.scaled(mu).at(1.0);
        HermiteData {
            x0: data.x0,
            x1: data.x0 * so3::exp(&r),
            w0: data.w0 * mu,
            w1: w,
        }
    };
    along_path::<D>((FIRST_SCALE, MIN_SCALE_STEP), at, |next, last| match last {
        None => Unknowns::from(cubic.scaled(next).unknowns()),
        Some((mu, unknowns)) => unknowns * (next / mu),
    })
}

/// The Riemannian cubic in the winding class of `cubic` (which must meet the data): continued
/// from it by [`following`], else by [`flattening`], else by either on the time-reversed
/// problem from the reversed cubic (whose paths fold elsewhere again).
pub(crate) fn in_class_of<const D: usize>(
    data: &HermiteData,
    cubic: &RotationVectorCubic,
) -> Result<HermiteSolution<D>, f64> {
    let forwards = following::<D>(data, cubic)
        .or_else(|first| flattening::<D>(data, cubic).map_err(|second| first.min(second)));
    forwards.or_else(|first| {
        let reversed = data.reversed();
        let back_cubic = RotationVectorCubic::new(&-cubic.at(1.0).0, &reversed.w0, &reversed.w1);
        let back = following::<6>(&reversed, &back_cubic)
            .or_else(|_| flattening::<6>(&reversed, &back_cubic))
            .map_err(|second| first.min(second))?;
        from_reversed::<D>(data, &back).map_err(|third| first.min(third))
    })
}

/// The solution of `data` by Newton from `back`, the solution of `data.reversed()`.
fn from_reversed<const D: usize>(
    data: &HermiteData,
    back: &HermiteSolution<6>,
) -> Result<HermiteSolution<D>, f64> {
    // Reversed, `x(1 - s)` has velocity `-W(1 - s)`, so `W'(0) = W'_rev(1)` and `C = -C_rev`.
    let c = -back.unknowns.fixed_rows::<3>(3);
    newton::<D>(data, unknowns(&back.end_acceleration, &c))
}

/// How many of [`WINDINGS`] [`branches`] follows: the lowest-energy pieces wind least, and
/// each further winding costs more to follow.
const BRANCH_WINDINGS: usize = 5;

/// Solutions of the Hermite problem found without a guess: Newton's from the fourth-order
/// guess and the one along the rotation-vector cubic of each of the first
/// [`BRANCH_WINDINGS`] windings of the chord.
pub(crate) fn branches<const D: usize>(data: &HermiteData) -> Vec<HermiteSolution<D>> {
    let mut found: Vec<HermiteSolution<D>> = newton::<D>(data, data.first_guess())
        .ok()
        .into_iter()
        .collect();
    found.extend(
        WINDINGS[..BRANCH_WINDINGS]
            .iter()
            .filter_map(|&winding| along_winding::<D>(data, winding).ok()),
    );
    found
}

/// Solves the Hermite problem from `guess`; if `None`, from the fourth-order guess, or where
/// Newton fails from it (large data, beyond the reach of the series), from the second-order
/// cubic, then by continuation from rest, then along rotation-vector cubics. `Err` carries
/// the smallest residual reached.
pub(crate) fn solve<const D: usize>(
    data: &HermiteData,
    guess: Option<Unknowns>,
) -> Result<HermiteSolution<D>, f64> {
    let first = match guess {
        Some(guess) => newton::<D>(data, guess),
        None => newton::<D>(data, data.first_guess()).or_else(|first| {
            newton::<D>(data, data.second_order_guess()).map_err(|second| first.min(second))
        }),
    };
    first
        .or_else(|first| continued::<D>(data).map_err(|second| first.min(second)))
        .or_else(|first| along_cubic::<D>(data).map_err(|second| first.min(second)))
}

#[cfg(test)]
pub(crate) mod tests {
    use super::*;

    /// Random interval data: relative rotations up to `max_angle`, speeds up to `max_speed`.
    pub(crate) fn random_data(seed: u64, max_angle: f64, max_speed: f64) -> HermiteData {
        let mut state = seed
            .wrapping_mul(6364136223846793005)
            .wrapping_add(1442695040888963407);
        let mut uniform = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / ((1u64 << 53) as f64)
        };
        let mut direction = || {
            let v = Vector3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5);
            v.normalize()
        };
        let (d0, d1, d2) = (direction(), direction(), direction());
        let mut u = uniform;
        HermiteData {
            x0: so3::exp(&(d0 * 2.0)),
            x1: so3::exp(&(d0 * 2.0)) * so3::exp(&(d1 * max_angle * u())),
            w0: d2 * max_speed * u(),
            w1: d1.cross(&d2).normalize() * max_speed * u(),
        }
    }

    #[test]
    fn converges_on_hard_intervals() {
        // Relative rotations up to just below pi and |W| up to 2 pi.
        for seed in 0..200 {
            let data = random_data(seed, 3.1, 2.0 * std::f64::consts::PI * 0.999);
            let solution = solve::<9>(&data, None)
                .unwrap_or_else(|r| panic!("seed {seed}: residual {r:e}, data {data:?}"));
            let (residual, _, _) = accurate(&data, &solution.unknowns, false).unwrap();
            assert!(residual.amax() < 1e-12);
        }
    }

    #[test]
    fn converges_up_to_four_turns_per_interval() {
        // Relative rotations up to pi - 1e-9 and |W| up to 8 pi: beyond 2 pi the continuation
        // from rest folds on some intervals and the rotation-vector cubics are followed. A few
        // in a thousand (2 of 2000 seeds) still fold on every cubic tried and raise.
        use std::f64::consts::PI;
        let mut raised = 0;
        for seed in 0..400 {
            let data = random_data(seed, PI - 1e-9, 8.0 * PI);
            let Ok(solution) = solve::<6>(&data, None) else {
                raised += 1;
                continue;
            };
            let (residual, _, _) = accurate(&data, &solution.unknowns, false).unwrap();
            assert!(
                residual.amax() < ACCEPT * data.velocity_scale(),
                "seed {seed}"
            );
        }
        assert!(raised <= 1, "{raised} of 400 raised");
    }

    #[test]
    fn first_guess_is_right_to_fourth_order() {
        // Halving the data divides the error of the guess by 16 (by 8 at third order).
        for seed in 0..6 {
            let data = random_data(seed, 2.0, 2.0);
            let error = |scale: f64| {
                let scaled = HermiteData {
                    x0: data.x0,
                    x1: data.x0 * so3::exp(&(data.chord() * scale)),
                    w0: data.w0 * scale,
                    w1: data.w1 * scale,
                };
                let solution = solve::<9>(&scaled, None).unwrap();
                (scaled.first_guess() - solution.unknowns).amax()
            };
            let ratio = error(0.1) / error(0.05);
            assert!(ratio > 13.0, "seed {seed}: error ratio {ratio}");
        }
    }

    #[test]
    fn fourth_order_accelerations_are_right_to_fourth_order() {
        // W'(0) and W'(1) against the solution's: halving the data divides the error by 16,
        // where that of the second-order accelerations falls by 8.
        for seed in 0..6 {
            let data = random_data(seed, 2.0, 2.0);
            let error = |scale: f64, fourth_order: bool| {
                let scaled = data.scaled(&data.chord(), scale);
                let solution = solve::<9>(&scaled, None).unwrap();
                let r = scaled.chord();
                let (start, end) = if fourth_order {
                    scaled.fourth_order(r).accelerations()
                } else {
                    scaled.second_order_accelerations(r)
                };
                (start - solution.unknowns.fixed_rows::<3>(0))
                    .amax()
                    .max((end - solution.end_acceleration).amax())
            };
            let fourth = error(0.1, true) / error(0.05, true);
            let second = error(0.1, false) / error(0.05, false);
            assert!(fourth > 13.0, "seed {seed}: error ratio {fourth}");
            assert!(
                second < 11.0,
                "seed {seed}: second-order error ratio {second}"
            );
        }
    }

    #[test]
    fn equispaced_weights_integrate_polynomials_of_degree_six() {
        // int_0^L (L - s)^m / m! s^k ds = L^(m + k + 1) k! / (m + k + 1)!.
        let factorial = |n: u32| (1..=n).map(f64::from).product::<f64>();
        for k in 0..=6_u32 {
            let mut column = 0;
            for length in [1.0_f64, 0.5] {
                for m in [2_u32, 1, 0] {
                    let exact =
                        length.powi((m + k + 1) as i32) * factorial(k) / factorial(m + k + 1);
                    let sum: f64 = EQUISPACED
                        .iter()
                        .map(|(s, weights)| weights[column] * s.powi(k as i32))
                        .sum();
                    assert!((sum - exact).abs() < 1e-16, "s^{k}, column {column}");
                    column += 1;
                }
            }
        }
    }

    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    #[test]
    fn integrals_in_avx_equal_integrals_in_portable_lanes_bit_for_bit() {
        // Four lanes of the portable pairs, whose multiply-adds are fused as in AVX with FMA.
        type Portable = crate::numerics::lanes::F64x2x2<crate::numerics::lanes::portable::F64x2>;
        if !avx_and_fma() {
            return;
        }
        for seed in 0..20 {
            let data = random_data(seed, 2.0, 3.0);
            let (a, c, g) = data.second_order(data.chord());
            let portable = integrals_in::<Portable>(&data.w0, &a, &(c + g), &c);
            // SAFETY: the CPU has AVX and FMA (checked above).
            let avx = unsafe { integrals_avx(&data.w0, &a, &(c + g), &c) };
            let bits = |v: &[Vector3<f64>; 6]| v.map(|v| v.map(f64::to_bits));
            assert_eq!(bits(&portable), bits(&avx), "seed {seed}");
        }
    }

    #[test]
    fn integrals_are_the_quadrature_of_the_perturbation_node_by_node() {
        // Against N summed one node at a time, in the formula's own terms.
        for seed in 0..20 {
            let data = random_data(seed, 2.0, 3.0);
            let (a, c, g) = data.second_order(data.chord());
            let b = c + g;
            let n = |s: f64| {
                let d2 = a + s * b;
                let d1 = data.w0 + s * a + s * s * b / 2.0;
                let phi = s * data.w0 + s * s * a / 2.0 + s * s * s * b / 6.0;
                d2.cross(&d1) / 2.0 + phi.cross(&b) / 2.0 - 2.0 / 3.0 * d2.cross(&phi.cross(&d1))
                    + (d1.cross(&phi.cross(&d2))
                        - phi.cross(&d1.cross(&d2))
                        - phi.cross(&phi.cross(&c)))
                        / 6.0
            };
            let mut expected = [Vector3::zeros(); 6];
            for (s, weights) in &EQUISPACED {
                for (e, w) in expected.iter_mut().zip(weights) {
                    *e += n(*s) * *w;
                }
            }
            let got = integrals(&data.w0, &a, &b, &c);
            for (m, (e, g)) in expected.iter().zip(&got).enumerate() {
                let error = (e - g).amax() / (1.0 + e.amax());
                assert!(error < 1e-14, "seed {seed}, integral {m}: {error:e}");
            }
        }
    }

    #[test]
    fn small_motion_is_close_to_the_lie_algebra_cubic() {
        let mut data = random_data(7, 1e-4, 1e-4);
        data.x1 = data.x0 * so3::exp(&Vector3::new(1e-4, 0.0, 0.0));
        let guess = data.first_guess();
        let solution = solve::<9>(&data, None).unwrap();
        assert!((solution.unknowns - guess).amax() < 1e-7);
    }
}
