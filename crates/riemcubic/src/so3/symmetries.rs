//! The Jacobian of a flow of the reduced equation, with most of its columns in closed form from
//! the symmetries of the equation, so that only the directions they miss are integrated.
//!
//! Take the parameters `p = (W(0), W'(0), C)` of a flow over `s` in `[0, 1]` from a fixed
//! rotation `x(0)`, and its response `(dW(1), dW'(1), xi)` with `x(1) -> x(1) exp(xi)`. Every
//! one-parameter symmetry of `W'' = W' x W + C`, `x' = x W` maps solutions to solutions, so its
//! generator is a solution of the variational equations, known from the solution itself:
//! - time translation, `x(s + e)`: `dW = W'`, `dW' = W''`, `dC = 0`, `xi = W`;
//! - time scaling, `x((1 + e) s)`: `dW = W + s W'`, `dW' = 2 W' + s W''`, `dC = 3 C`,
//!   `xi = s W`;
//! - right translation, `x(s) exp(e zeta)`: `dW = -zeta x W`, `dW' = -zeta x W'`,
//!   `dC = -zeta x C`, `xi = zeta`;
//! - left translation, `x(0) exp(e zeta) x(0)^-1 x(s)`: `W` unchanged and `xi = r^-1 zeta`
//!   with `r = x(0)^-1 x(s)`, which takes the start rotation out of the first and the third.
//!
//! These give up to five of the nine directions of `p`, so only four parameters (five for a
//! rotation about a fixed axis, nine at rest) need their variations integrated: four lanes of
//! one vector register instead of nine. Row elimination on the known directions chooses which
//! (see [`Split`]), and `J K = Y_K` gives the responses to the others.

use nalgebra::{SMatrix, SVector, UnitQuaternion, Vector3};

use crate::numerics::entries::largest;
use crate::so3::taylor::{self, Accuracy, State, Variation};

/// A direction in the parameters `(W(0), W'(0), C)`, or a response `(dW(1), dW'(1), xi)`.
type Nine = SVector<f64, 9>;

/// A known direction is used only if, eliminated against those taken before it, its largest
/// entry is at least this fraction of its largest entry before: their responses carry the
/// nominal flow's truncation error, which a nearly dependent set would amplify.
const INDEPENDENCE: f64 = 0.1;

/// The number of symmetry directions: time translation, time scaling, and right translation
/// about each axis.
const SYMMETRIES: usize = 5;

/// `(a, b, c)` as one nine-vector: a direction, a response, or the midpoint unknowns and
/// residuals of [`crate::so3::midpoint`].
pub(crate) fn stack(a: &Vector3<f64>, b: &Vector3<f64>, c: &Vector3<f64>) -> Nine {
    let mut v = Nine::zeros();
    v.fixed_rows_mut::<3>(0).copy_from(a);
    v.fixed_rows_mut::<3>(3).copy_from(b);
    v.fixed_rows_mut::<3>(6).copy_from(c);
    v
}

/// The symmetry directions at the start of a flow.
fn directions(start: &State, c: &Vector3<f64>) -> [Nine; SYMMETRIES] {
    let (w, a) = (start.w, start.a);
    let turn = |zeta: Vector3<f64>| stack(&-zeta.cross(&w), &-zeta.cross(&a), &-zeta.cross(c));
    [
        stack(&a, &(a.cross(&w) + c), &Vector3::zeros()),
        stack(&w, &(2.0 * a), &(3.0 * c)),
        turn(Vector3::x()),
        turn(Vector3::y()),
        turn(Vector3::z()),
    ]
}

/// Their responses at the end of a flow over the scaled time `span`, in the order of
/// [`directions`].
fn responses_of_symmetries(
    start: &State,
    end: &State,
    c: &Vector3<f64>,
    span: f64,
) -> [Nine; SYMMETRIES] {
    let (w, a) = (end.w, end.a);
    let jerk = a.cross(&w) + c;
    // r^-1 v with r = x(0)^-1 x(1), from states normalised already.
    let relative = crate::so3::between(
        &UnitQuaternion::new_unchecked(end.q),
        &UnitQuaternion::new_unchecked(start.q),
    );
    let turn = |zeta: Vector3<f64>| {
        stack(
            &-zeta.cross(&w),
            &-zeta.cross(&a),
            &(zeta - relative * zeta),
        )
    };
    [
        stack(&a, &jerk, &(w - relative * start.w)),
        stack(&(w + span * a), &(2.0 * a + span * jerk), &(span * w)),
        turn(Vector3::x()),
        turn(Vector3::y()),
        turn(Vector3::z()),
    ]
}

/// Which parameters to integrate and which to take from the symmetries: row elimination with
/// partial pivoting on the known directions `K` picks one pivot parameter per independent
/// direction; the other parameters are integrated as unit directions, and the responses to the
/// pivot parameters follow from `K`.
///
/// The elimination factors the independent directions as `K = E U`: `E` the eliminated
/// directions (each 1 at its pivot and 0 at the pivots before it, so unit lower triangular in
/// the pivot rows, its entries at most 1 in size by the pivoting) and `U` upper triangular
/// (the multipliers, and the pivots on the diagonal). [`jacobian`] solves with both factors.
struct Split {
    /// The independent known directions (the first `known`), in the order of `directions`.
    columns: [usize; SYMMETRIES],
    /// Their pivot parameters.
    pivots: [usize; SYMMETRIES],
    known: usize,
    /// `E`, one column per independent direction.
    eliminated: [Nine; SYMMETRIES],
    /// `U`.
    upper: SMatrix<f64, SYMMETRIES, SYMMETRIES>,
    /// The parameters integrated (the first `integrated`), in increasing order.
    free: [usize; 9],
    integrated: usize,
}

impl Split {
    fn new(directions: &[Nine; SYMMETRIES]) -> Self {
        let mut split = Self::none();
        split.integrated = 0;
        let mut pivot = [false; 9];
        for (i, d) in directions.iter().enumerate() {
            let size = largest(d);
            if !(size > 0.0 && size.is_finite()) {
                continue;
            }
            let j = split.known;
            let mut v = *d;
            for l in 0..j {
                let multiplier = v[split.pivots[l]];
                v -= split.eliminated[l] * multiplier;
                split.upper[(l, j)] = multiplier;
            }
            let (mut p, mut largest) = (0, -1.0);
            for (r, x) in v.iter().enumerate() {
                if !pivot[r] && x.abs() > largest {
                    (p, largest) = (r, x.abs());
                }
            }
            if largest >= INDEPENDENCE * size {
                split.upper[(j, j)] = v[p];
                split.eliminated[j] = v / v[p];
                split.columns[j] = i;
                split.pivots[j] = p;
                pivot[p] = true;
                split.known += 1;
            }
        }
        for (r, _) in pivot.iter().enumerate().filter(|(_, &is_pivot)| !is_pivot) {
            split.free[split.integrated] = r;
            split.integrated += 1;
        }
        split
    }

    /// Every parameter integrated.
    fn none() -> Self {
        Self {
            columns: [0; SYMMETRIES],
            pivots: [0; SYMMETRIES],
            known: 0,
            eliminated: [Nine::zeros(); SYMMETRIES],
            upper: SMatrix::zeros(),
            free: std::array::from_fn(|j| j),
            integrated: 9,
        }
    }
}

/// The unit directions of the parameters `free` (of `(W(0), W'(0), C)`) as a variation, and
/// the derivative of `C` along them.
fn unit_variation<const F: usize>(free: &[usize]) -> (Variation<F>, SMatrix<f64, 3, F>) {
    let unit = |offset: usize| -> SMatrix<f64, 3, F> {
        SMatrix::from_fn(|i, j| f64::from(free[j] == offset + i))
    };
    let variation = Variation::<F> {
        dw: unit(0),
        da: unit(3),
        xi: SMatrix::zeros(),
    };
    (variation, unit(6))
}

/// The responses at either end of a flow both ways, `[s = -1/2, s = 1/2]`, each by columns.
pub(crate) type EndResponses = [[Nine; 9]; 2];

/// The columns of a variation as the first `F` responses of `out`.
fn write_responses<const F: usize>(v: &Variation<F>, out: &mut [Nine; 9]) {
    for (j, response) in out.iter_mut().take(F).enumerate() {
        *response = stack(
            &v.dw.column(j).into(),
            &v.da.column(j).into(),
            &v.xi.column(j).into(),
        );
    }
}

/// The columns of a variation as responses, the others zero.
fn responses<const F: usize>(v: &Variation<F>) -> [Nine; 9] {
    let mut all = [Nine::zeros(); 9];
    write_responses(v, &mut all);
    all
}

/// The flow over `s` in `[0, 1]`, and the responses to the unit directions of `free`.
fn integrated<const F: usize>(
    start: &State,
    c: &Vector3<f64>,
    accuracy: Accuracy,
    free: &[usize],
) -> Option<(State, [Nine; 9])> {
    let (variation, dc) = unit_variation::<F>(free);
    let (end, v) = taylor::flow_with_variation(start, c, 1.0, accuracy, variation, &dc)?;
    Some((end, responses(&v)))
}

/// The flow both ways over `s` in `[-1/2, 1/2]`, with the responses at either end to the unit
/// directions of `free` written as the first `F` of `responses`.
fn integrated_both_ways<const F: usize>(
    mid: &State,
    c: &Vector3<f64>,
    accuracy: Accuracy,
    free: &[usize],
    responses: &mut EndResponses,
) -> Option<[State; 2]> {
    let (variation, dc) = unit_variation::<F>(free);
    let (back, forward, v_back, v_forward) =
        taylor::flow_both_ways_with_variation(mid, c, 0.5, accuracy, variation, &dc)?;
    write_responses(&v_back, &mut responses[0]);
    write_responses(&v_forward, &mut responses[1]);
    Some([back, forward])
}

/// The Jacobian of the response with respect to `(W(0), W'(0), C)` from the responses to the
/// integrated parameters of `split` and those of the symmetries, `known`, by columns.
fn jacobian(split: &Split, integrated: &[Nine; 9], known: &[Nine; SYMMETRIES]) -> [Nine; 9] {
    // Columns as owned vectors: nalgebra's column views and `axpy` on them cost several times
    // the arithmetic here.
    let mut columns = [Nine::zeros(); 9];
    let free = &split.free[..split.integrated];
    for (&r, response) in free.iter().zip(integrated) {
        columns[r] = *response;
    }
    // J K = Y_K with K = E U: the responses to the eliminated directions are J E = Y_K U^-1,
    // and J E = J_free E_free + J_p E_p, with E_p (the pivot rows) unit lower triangular.
    let m = split.known;
    let mut z = [Nine::zeros(); SYMMETRIES];
    for j in 0..m {
        let mut y = known[split.columns[j]];
        for (l, zl) in z.iter().enumerate().take(j) {
            y -= zl * split.upper[(l, j)];
        }
        z[j] = y / split.upper[(j, j)];
    }
    for (zj, e) in z.iter_mut().zip(&split.eliminated).take(m) {
        for (&r, response) in free.iter().zip(integrated) {
            *zj -= response * e[r];
        }
    }
    // J_p E_p = Z, E_p[k][j] = e_j[p_k]: zero above the diagonal, one on it.
    for j in (0..m).rev() {
        let mut column = z[j];
        for k in j + 1..m {
            column -= columns[split.pivots[k]] * split.eliminated[j][split.pivots[k]];
        }
        columns[split.pivots[j]] = column;
    }
    columns
}

/// The last `D` columns of a Jacobian as a variation.
fn variation<const D: usize>(columns: &[Nine; 9]) -> Variation<D> {
    let rows = |offset: usize| SMatrix::from_fn(|i, j| columns[j + 9 - D][offset + i]);
    Variation {
        dw: rows(0),
        da: rows(3),
        xi: rows(6),
    }
}

/// The flow from `start` with constant `c` over `s` in `[0, 1]`, and its Jacobian with respect
/// to the last `D` of the parameters `(W(0), W'(0), C)`, as a variation.
pub(crate) fn flow_with_jacobian<const D: usize>(
    start: &State,
    c: &Vector3<f64>,
    accuracy: Accuracy,
) -> Option<(State, Variation<D>)> {
    let directions = directions(start, c);
    let mut split = Split::new(&directions);
    // The number of parameters integrated is a constant of the code that integrates them:
    // four (the general case) or five (a rotation about a fixed axis), else all nine.
    let free = &split.free[..split.integrated];
    let (end, integrated) = match split.integrated {
        4 => integrated::<4>(start, c, accuracy, free)?,
        5 => integrated::<5>(start, c, accuracy, free)?,
        _ => {
            split = Split::none();
            integrated::<9>(start, c, accuracy, &split.free)?
        }
    };
    let known = responses_of_symmetries(start, &end, c, 1.0);
    let jacobian = jacobian(&split, &integrated, &known);
    Some((end, variation::<D>(&jacobian)))
}

/// The flow from `mid` both ways over `s` in `[-1/2, 1/2]` (see [`taylor::flow_both_ways`]),
/// nine directions in the parameters `(W, W', C)` at `mid` as the columns of a matrix `B` (the
/// integrated unit directions, then the independent symmetry directions), and the responses
/// of the states at `-1/2` and `1/2` to each (`xi` with the rotation at `mid` fixed). A Newton
/// step solves with the residual's derivative along `B`, formed from the responses like a
/// Jacobian, and maps back by `B`, so the Jacobian itself is never formed. `B` and the
/// responses are written in place, every entry (returned, their 2 kB were copied several
/// times on their way to the shot).
#[inline(always)]
pub(crate) fn flow_both_ways_with_responses(
    mid: &State,
    c: &Vector3<f64>,
    accuracy: Accuracy,
    basis: &mut SMatrix<f64, 9, 9>,
    responses: &mut EndResponses,
) -> Option<[State; 2]> {
    let directions = directions(mid, c);
    let mut split = Split::new(&directions);
    let free = &split.free[..split.integrated];
    let ends = match split.integrated {
        4 => integrated_both_ways::<4>(mid, c, accuracy, free, responses)?,
        5 => integrated_both_ways::<5>(mid, c, accuracy, free, responses)?,
        _ => {
            split = Split::none();
            integrated_both_ways::<9>(mid, c, accuracy, &split.free, responses)?
        }
    };
    // A whole zero matrix, stored at once: nalgebra's `fill` visits the entries one by one
    // (9 instructions an entry, measured).
    *basis = SMatrix::zeros();
    for (j, &r) in split.free[..split.integrated].iter().enumerate() {
        basis[(r, j)] = 1.0;
    }
    for (j, &column) in split.columns[..split.known].iter().enumerate() {
        basis.set_column(split.integrated + j, &directions[column]);
    }
    for (end, span) in [(0, -0.5), (1, 0.5)] {
        let known = responses_of_symmetries(mid, &ends[end], c, span);
        for (j, &column) in split.columns[..split.known].iter().enumerate() {
            responses[end][split.integrated + j] = known[column];
        }
    }
    Some(ends)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3::taylor::{flow, ACCURATE, ROUGH};
    use nalgebra::Quaternion;

    fn jacobian_by_integration(start: &State, c: &Vector3<f64>) -> Variation<9> {
        let all: [usize; 9] = std::array::from_fn(|j| j);
        let (_, r) = integrated::<9>(start, c, ACCURATE, &all).unwrap();
        let column = |rows: usize| SMatrix::from_fn(|i, j| r[j][rows + i]);
        Variation {
            dw: column(0),
            da: column(3),
            xi: column(6),
        }
    }

    fn state(q: [f64; 4], w: [f64; 3], a: [f64; 3]) -> State {
        State {
            q: Quaternion::new(q[0], q[1], q[2], q[3]).normalize(),
            w: Vector3::from(w),
            a: Vector3::from(a),
        }
    }

    #[test]
    fn jacobian_matches_the_integrated_variations() {
        // General data (five known directions), a rotation about a fixed axis (four), and
        // rest (none): each against all nine variations integrated.
        let cases = [
            (
                state([0.8, 0.1, -0.5, 0.3], [0.5, -0.3, 1.2], [2.0, 1.0, -1.0]),
                Vector3::new(3.0, -2.0, 0.5),
                5,
            ),
            (
                state([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.7], [0.0, 0.0, -0.4]),
                Vector3::new(0.0, 0.0, 0.9),
                4,
            ),
            (
                state([0.2, 0.9, 0.1, -0.3], [0.0; 3], [0.0; 3]),
                Vector3::zeros(),
                0,
            ),
        ];
        for (start, c, known) in cases {
            assert_eq!(Split::new(&directions(&start, &c)).known, known);
            let (_, fast) = flow_with_jacobian::<9>(&start, &c, ACCURATE).unwrap();
            let full = jacobian_by_integration(&start, &c);
            for (x, y) in [(fast.dw, full.dw), (fast.da, full.da), (fast.xi, full.xi)] {
                assert!((x - y).amax() < 1e-9, "{x} against {y}");
            }
        }
    }

    #[test]
    fn jacobians_both_ways_match_the_integrated_variations() {
        // From the midpoint: the closed-form columns against all nine integrated, at each end.
        let all: [usize; 9] = std::array::from_fn(|j| j);
        for (mid, c) in [
            (
                state([0.8, 0.1, -0.5, 0.3], [0.5, -0.3, 1.2], [2.0, 1.0, -1.0]),
                Vector3::new(3.0, -2.0, 0.5),
            ),
            (
                state([1.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.7], [0.0, 0.0, -0.4]),
                Vector3::new(0.0, 0.0, 0.9),
            ),
            // Large enough that one expansion does not cover the span.
            (
                state([1.0, 0.0, 0.0, 0.0], [4.0, -3.0, 5.0], [20.0, 10.0, -30.0]),
                Vector3::new(-25.0, 35.0, 20.0),
            ),
        ] {
            let (mut basis, mut fast) = (SMatrix::zeros(), [[Nine::zeros(); 9]; 2]);
            let ends =
                flow_both_ways_with_responses(&mid, &c, ACCURATE, &mut basis, &mut fast).unwrap();
            let mut full = [[Nine::zeros(); 9]; 2];
            let full_ends = integrated_both_ways::<9>(&mid, &c, ACCURATE, &all, &mut full).unwrap();
            let inverse = basis.try_inverse().unwrap();
            for end in 0..2 {
                assert_eq!(ends[end], full_ends[end]);
                // The Jacobian Y B^-1 against the nine integrated columns.
                let y = SMatrix::<f64, 9, 9>::from_columns(&fast[end]);
                let jacobian = y * inverse;
                for (j, column) in full[end].iter().enumerate() {
                    assert!(
                        (jacobian.column(j) - column).amax() < 1e-9 * column.amax().max(1.0),
                        "end {end}, column {j}: {} against {column}",
                        jacobian.column(j)
                    );
                }
            }
        }
    }

    #[test]
    fn known_responses_are_variations() {
        // Each symmetry direction integrated as a variation (from the start rotation moved as
        // its generator says) ends at its closed-form response.
        let start = state([0.8, 0.1, -0.5, 0.3], [0.5, -0.3, 1.2], [2.0, 1.0, -1.0]);
        let c = Vector3::new(3.0, -2.0, 0.5);
        let end = flow(&start, &c, 1.0, ROUGH, |_, _, _| {}).unwrap();
        let full = jacobian_by_integration(&start, &c);
        let j = SMatrix::<f64, 9, 9>::from_fn(|i, k| match i / 3 {
            0 => full.dw[(i % 3, k)],
            1 => full.da[(i % 3, k)],
            _ => full.xi[(i % 3, k)],
        });
        let known = responses_of_symmetries(&start, &end, &c, 1.0);
        for (d, r) in directions(&start, &c).iter().zip(known) {
            assert!(
                (j * d - r).amax() < 1e-6 * r.amax().max(1.0),
                "{}",
                j * d - r
            );
        }
    }
}
