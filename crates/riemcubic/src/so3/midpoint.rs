//! The two-point Hermite problem on one knot interval, shot from its midpoint.
//!
//! The unknowns are the state `(W, W', C)` at `s = 1/2`, with the rotation there taken as the
//! identity; the flow both ways to `s = 0` and `s = 1` must meet `W(0) = W0`, `W(1) = W1` and
//! the relative rotation `x(0)^-1 x(1) = x0^-1 x1`, and the curve is then left-multiplied onto
//! `x0`. One expansion at the midpoint serves both halves, at a lower order than an expansion
//! at the start needs for the whole interval (on the benchmark's intervals mostly 17-18 in one
//! step, where from the start an expansion of order 20 usually falls short and a second step
//! follows), at the price of nine unknowns instead of six. The Hermite spline solves its intervals by defect correction with the fourth-order
//! model, four at a time ([`defect_corrected`]); where that does not converge, Newton as in
//! [`crate::so3::hermite`]: rough shots from the fourth-order guess, then accurate flows with the
//! rough Jacobian. Where one expansion covers the interval, the first accurate flow is the
//! last: the corrections of its residual are added to its series as their first variation
//! instead of integrated again ([`corrected_in_series`]). The C2 iteration ([`crate::so3::spline`])
//! takes the same shots and accurate flows, with the end accelerations and their derivatives
//! ([`Accelerations`]).

use nalgebra::{Quaternion, SMatrix, SVector, UnitQuaternion, Vector3};

use crate::numerics::continuation;
use crate::numerics::entries::{finite, largest};
use crate::so3;
use crate::so3::hermite::{self, HermiteData, TARGET};
use crate::so3::newton;
use crate::so3::piece::{Piece, Solved};
use crate::so3::right_division::right_divide;
use crate::so3::symmetries::{self, stack, EndResponses};
use crate::so3::taylor::{
    self, batch::BATCH, Accuracy, MidpointSeries, SecondOrder, Segment, State, COARSE, FINE, ROUGH,
    ROUGH_HERMITE,
};
use crate::tolerance::Tolerance;

/// `(W, W', C)` at `s = 1/2`.
pub(crate) type Unknowns = SVector<f64, 9>;
/// `[W(0) - W0, W(1) - W1, log(x(1)^-1 x(0) x0^-1 x1)]`.
type Residual = SVector<f64, 9>;

/// Rough iterations stop here and accurate ones take over (relative to the velocity scale):
/// the accurate ones converge just as well with a Jacobian this far from the solution.
const ROUGH_TARGET: f64 = 1e-3;
/// Newton corrections added to an accurate series before it counts as not converging.
const CORRECTIONS: usize = 4;
/// Residuals below this (times the velocity scale) end [`defect_corrected`] at the default
/// tolerance: its steps converge linearly and would stop just inside [`TARGET`], where
/// Newton's last, quadratic, step usually lands well inside it. A quarter of it meets the data
/// as closely as Newton did (measured on the benchmark's 1e4 intervals: knot velocities within
/// 6.1e-15 rad/s, 6.7e-15 by Newton, 1.9e-14 stopping at the target) for 2.3 % more
/// instructions. See [`Tolerance::defect_target`].
pub(crate) const DEFECT_TARGET: f64 = TARGET / 4.0;
/// Accurate expansions in [`defect_corrected`]: a second where a step is too large to add to
/// the first as its first variation (on the benchmark's intervals, one in 170).
const DEFECT_EXPANSIONS: usize = 2;
/// Fine flow steps of [`defect_corrected`] beyond the planned ones, taken while the next step
/// is predicted (the residual shrinking by the same factor as the last step) to land above
/// [`FINE_LANDING`] (relative to the velocity scale), where the series' first corrections
/// would be too large to add to it. On faster data the steps contract by only about 10 (on
/// the benchmark's turning at 40-80 deg/s, chords up to 2 rad): there the expansion came too
/// early: 62 % of the intervals expanded again, and 44 % fell back to Newton.
const EXTRA_FINE_STEPS: usize = 3;
/// Just above the [`FINE`] flows' own error (1e-10), below which their steps would land no
/// closer: fine flows side by side are cheaper than the corrections they save (measured at
/// N = 1e4: 10 % less time than with 1e-7 on turning at 40-80 deg/s and on the random walk
/// of steps up to 1 rad, the same on the other kinds).
const FINE_LANDING: f64 = 1e-9;
/// Defect corrections added to one series, beyond [`CORRECTIONS`] only while each shrinks the
/// residual by [`CONTRACTION`] or more. With the extra fine steps, on turning at 40-80 deg/s:
/// 1.7 % of the intervals fell back to Newton (44 % before), and the Hermite spline took about
/// 30 % less time; 21 % of the solves needed more than four corrections.
const DEFECT_CORRECTIONS: usize = 8;
const CONTRACTION: f64 = 0.25;
/// The corrections added to a series may leave it this far (relative to [`TARGET`]) from the
/// flow of the corrected unknowns, by their quadratic term's estimate.
pub(crate) const LINEARISATION: f64 = 0.1;

fn midpoint(p: &Unknowns) -> (State, Vector3<f64>) {
    let state = State {
        q: Quaternion::identity(),
        w: p.fixed_rows::<3>(0).into(),
        a: p.fixed_rows::<3>(3).into(),
    };
    (state, p.fixed_rows::<3>(6).into())
}

/// The unknowns of the solution through the start state `(x0, W0, A0)` with constant `C`, the
/// unknowns of [`crate::so3::hermite`]: the state at `s = 1/2` integrated coarsely, which is
/// plenty for a first guess (its own error is 1e-5 or more).
pub(crate) fn moved_to_midpoint(data: &HermiteData, p: &hermite::Unknowns) -> Option<Unknowns> {
    let start = State {
        q: Quaternion::identity(),
        w: data.w0,
        a: p.fixed_rows::<3>(0).into(),
    };
    let c: Vector3<f64> = p.fixed_rows::<3>(3).into();
    let (w, a) = taylor::velocities_after(&start, &c, 0.5, COARSE)?;
    Some(stack(&w, &a, &c))
}

/// The residual at the end states `back` (`s = 0`) and `forward` (`s = 1`), its rotation
/// error `e`, and `x(1)^-1 x(0)`.
fn residual(
    data: &HermiteData,
    back: &State,
    forward: &State,
) -> (Residual, Vector3<f64>, UnitQuaternion<f64>) {
    let relative = relative_rotation(back, forward);
    let e = so3::log(&(relative * so3::between(&data.x0, &data.x1)));
    let r = stack(&(back.w - data.w0), &(forward.w - data.w1), &e);
    (r, e, relative)
}

/// `x(1)^-1 x(0)` of the end states `back` (`s = 0`) and `forward` (`s = 1`).
fn relative_rotation(back: &State, forward: &State) -> UnitQuaternion<f64> {
    // The flows' end states are normalised already (to rounding, which `log` and the
    // rotations after this do not magnify).
    so3::between(
        &UnitQuaternion::new_unchecked(forward.q),
        &UnitQuaternion::new_unchecked(back.q),
    )
}

/// A shot with the derivative of its residual along the directions `B` (the columns of
/// `basis`) of [`symmetries::flow_both_ways_with_responses`]: `Z = J B` (`J` the Jacobian,
/// never formed).
pub(crate) struct Shot {
    pub residual: Residual,
    pub along_basis: SMatrix<f64, 9, 9>,
    pub basis: SMatrix<f64, 9, 9>,
}

/// `W'(0)` and `W'(1)` of a shot, and their derivatives along its basis (stacked): what the C2
/// iteration needs beside the [`Shot`].
pub(crate) struct Accelerations {
    pub values: [Vector3<f64>; 2],
    pub along_basis: SMatrix<f64, 6, 9>,
}

/// The inverse Jacobian `J^-1 = B Z^-1` of a shot, for its Newton steps `-J^-1 r`.
fn inverse_jacobian(shot: &Shot) -> Option<SMatrix<f64, 9, 9>> {
    right_divide::<9, 18>(&shot.basis, &shot.along_basis)
}

impl Shot {
    /// Room for a shot, which [`shoot_into`] fills.
    pub fn zeros() -> Self {
        Self {
            residual: Residual::zeros(),
            along_basis: SMatrix::zeros(),
            basis: SMatrix::zeros(),
        }
    }
}

/// The shot from `p` written into `shot` (in place: its 1.4 kB, returned, were copied several
/// times), with the responses of both ends along its basis into `y`. Returns the ends, or
/// `None` if the flow fails or the shot is not finite.
#[inline(always)]
fn shoot_into(
    data: &HermiteData,
    p: &Unknowns,
    accuracy: Accuracy,
    shot: &mut Shot,
    y: &mut EndResponses,
) -> Option<[State; 2]> {
    let (mid, c) = midpoint(p);
    let ends = symmetries::flow_both_ways_with_responses(&mid, &c, accuracy, &mut shot.basis, y)?;
    let [back, forward] = &ends;
    let [y_back, y_forward] = &*y;
    let (residual, e, relative) = self::residual(data, back, forward);
    // x(0) -> x(0) exp(xi_0) and x(1) -> x(1) exp(xi_1) move y = x(1)^-1 x(0) x0^-1 x1 to
    // exp(R xi_0 - xi_1) y, R the rotation `relative`, and e = log(y) by J_l^-1(e) times that.
    let inverse = so3::left_jacobian_inverse(&e);
    let turn = inverse * relative.to_rotation_matrix();
    for (j, (b, f)) in y_back.iter().zip(y_forward).enumerate() {
        let mut column = shot.along_basis.column_mut(j);
        column
            .fixed_rows_mut::<3>(0)
            .copy_from(&b.fixed_rows::<3>(0));
        column
            .fixed_rows_mut::<3>(3)
            .copy_from(&f.fixed_rows::<3>(0));
        column
            .fixed_rows_mut::<3>(6)
            .copy_from(&(turn * b.fixed_rows::<3>(6) - inverse * f.fixed_rows::<3>(6)));
    }
    shot.residual = residual;
    (finite(&shot.residual) && finite(&shot.along_basis)).then_some(ends)
}

/// The shot from `p`, boxed: Newton moves it about.
fn shoot(data: &HermiteData, p: &Unknowns, accuracy: Accuracy) -> Option<Box<Shot>> {
    let mut shot = Box::new(Shot::zeros());
    let mut y = [[SVector::zeros(); 9]; 2];
    shoot_into(data, p, accuracy, &mut shot, &mut y)?;
    Some(shot)
}

/// The shot from `p` into `shot`, and the [`Accelerations`] at its ends.
pub(crate) fn shoot_with_accelerations(
    data: &HermiteData,
    p: &Unknowns,
    accuracy: Accuracy,
    shot: &mut Shot,
) -> Option<Accelerations> {
    let mut y = [[SVector::zeros(); 9]; 2];
    let ends = shoot_into(data, p, accuracy, shot, &mut y)?;
    // Rows 3..6 of each response are those of W'.
    Some(Accelerations {
        values: [ends[0].a, ends[1].a],
        along_basis: SMatrix::<f64, 6, 9>::from_fn(|i, j| y[i / 3][j][3 + i % 3]),
    })
}

/// The accurate flow from `p`: its residual, `W'(0)` and `W'(1)`, and, with `record`, the
/// dense output, moved onto `x(0) = x0` (else no segments, for a flow that will probably not
/// be the last).
#[allow(clippy::type_complexity)]
pub(crate) fn accurate(
    data: &HermiteData,
    p: &Unknowns,
    record: bool,
    tol: Tolerance,
) -> Option<(Residual, [Vector3<f64>; 2], Vec<Segment>)> {
    let (mid, c) = midpoint(p);
    let accuracy = tol.accurate();
    let (back, forward, segments) = if record {
        let onto = Solved::onto(&data.x0);
        taylor::record_both_ways(&mid, &c, accuracy, |start| onto(&start.q))?
    } else {
        let (back, forward) = taylor::flow_both_ways(&mid, &c, 0.5, accuracy, |_, _, _, _| {})?;
        (back, forward, Vec::new())
    };
    let (residual, _, _) = self::residual(data, &back, &forward);
    finite(&residual).then_some((residual, [back.a, forward.a], segments))
}

/// An accurate expansion with its residual and `W'(0)`, `W'(1)`.
pub(crate) type AccurateSeries = (Residual, [Vector3<f64>; 2], Box<MidpointSeries>);

/// The accurate expansion at `p`, with its residual and `W'(0)`, `W'(1)`; `None` if one step
/// does not cover the interval (or the flow fails).
pub(crate) fn accurate_series(
    data: &HermiteData,
    p: &Unknowns,
    tol: Tolerance,
) -> Option<AccurateSeries> {
    let (mid, c) = midpoint(p);
    with_residual(data, MidpointSeries::expanded(&mid, &c, tol.accurate())?)
}

/// The series with its residual and `W'(0)`, `W'(1)`; `None` if not finite.
fn with_residual(data: &HermiteData, series: Box<MidpointSeries>) -> Option<AccurateSeries> {
    let (residual, accelerations) = series_residual(data, &series)?;
    Some((residual, accelerations, series))
}

/// [`accurate_series`] of up to [`BATCH`] intervals, their expansions side by side
/// ([`taylor::batch::series`]), in order.
pub(crate) fn accurate_series_batch<'a>(
    data: &'a [HermiteData],
    p: &[Unknowns],
    tol: Tolerance,
) -> impl Iterator<Item = Option<AccurateSeries>> + 'a {
    let live: [bool; BATCH] = std::array::from_fn(|l| l < p.len());
    // Lanes past the intervals repeat the first, and are never read.
    let mids: [(State, Vector3<f64>); BATCH] =
        std::array::from_fn(|l| midpoint(&p[if live[l] { l } else { 0 }]));
    let series =
        taylor::batch::series(&mids.map(|m| m.0), &mids.map(|m| m.1), live, tol.accurate());
    data.iter()
        .zip(series)
        .map(|(data, series)| with_residual(data, series?))
}

/// The residual of a series and its `W'(0)`, `W'(1)`; `None` if not finite.
pub(crate) fn series_residual(
    data: &HermiteData,
    series: &MidpointSeries,
) -> Option<(Residual, [Vector3<f64>; 2])> {
    let (back, forward) = series.ends();
    let (r, _, _) = residual(data, &back, &forward);
    finite(&r).then_some((r, [back.a, forward.a]))
}

/// Adds the change `d` of the unknowns to a series ([`MidpointSeries::correct`]); returns the
/// second-order term left out.
pub(crate) fn correct(series: &mut MidpointSeries, d: &Unknowns) -> SecondOrder {
    series.correct([
        &d.fixed_rows::<3>(0).into(),
        &d.fixed_rows::<3>(3).into(),
        &d.fixed_rows::<3>(6).into(),
    ])
}

/// [`correct`] of up to [`BATCH`] series side by side ([`taylor::batch::correct`]).
pub(crate) fn correct_batch(series: [Option<&mut MidpointSeries>; BATCH], d: &[Unknowns; BATCH]) {
    let change = d.map(|d| {
        [
            d.fixed_rows::<3>(0).into(),
            d.fixed_rows::<3>(3).into(),
            d.fixed_rows::<3>(6).into(),
        ]
    });
    taylor::batch::correct(series, &change);
}

/// The first guess of the unknowns: the fourth-order solution's state at the midpoint
/// ([`hermite::FourthOrder::midpoint`]), right to fourth order as [`HermiteData::first_guess`]
/// moved there by a coarse flow was, for less work (measured: fewer instructions for the
/// guess and for the corrections after it).
pub(crate) fn first_guess(data: &HermiteData) -> Unknowns {
    guess_with_chord(data, data.chord())
}

/// [`first_guess`] from the data's [`chord`](HermiteData::chord).
fn guess_with_chord(data: &HermiteData, chord: Vector3<f64>) -> Unknowns {
    let (w, a, c) = data.fourth_order(chord).midpoint();
    stack(&w, &a, &c)
}

/// Damped Newton with shots of the given accuracy, from `p` until the residual is below
/// `target`. Returns the last point and shot, and whether the target was reached.
fn damped_newton(
    data: &HermiteData,
    p: Unknowns,
    accuracy: Accuracy,
    target: f64,
) -> Result<(Unknowns, Box<Shot>, bool), f64> {
    newton::damped(
        p,
        target,
        |p| shoot(data, p, accuracy),
        |shot| largest(&shot.residual),
        |shot| inverse_jacobian(shot).map(|inverse| -(inverse * shot.residual)),
    )
}

/// Newton from `guess`: rough iterations to [`ROUGH_TARGET`] and one more step, then one
/// accurate expansion corrected in its series, or else accurate residuals with the rough
/// Jacobian; if that stalls, accurate Newton. Returns the unknowns and the dense output; `Err`
/// carries the smallest residual reached.
fn newton(data: &HermiteData, guess: Unknowns, tol: Tolerance) -> Result<(Unknowns, Solved), f64> {
    let scale = data.velocity_scale();
    let (target, accept) = (tol.hermite_target() * scale, tol.hermite_accept() * scale);
    let (p, rough, reached) = damped_newton(data, guess, ROUGH_HERMITE, ROUGH_TARGET * scale)?;
    // The Newton step from the last rough shot lands within about 1e-9 of the solution.
    let inverse = inverse_jacobian(&rough);
    let step = |r: &Residual| inverse.map(|inverse| -(inverse * r));
    let blind = step(&rough.residual).filter(|_| reached);
    if let Some(solved) = blind.and_then(|blind| corrected_in_series(data, p, &blind, step, tol)) {
        return Ok(solved);
    }
    let (p, (residual, _, segments)) = newton::polish(
        p,
        blind,
        target,
        |p, last| accurate(data, p, last, tol),
        |flow| largest(&flow.0),
        |flow| step(&flow.0),
    )?;
    let (p, segments) = if largest(&residual) <= accept {
        (p, segments)
    } else {
        // The rough phase did not get close enough: accurate Newton from here.
        let (p, _, _) = damped_newton(data, p, tol.accurate(), target)?;
        let (residual, _, segments) = accurate(data, &p, true, tol).ok_or(f64::INFINITY)?;
        if largest(&residual) > accept {
            return Err(largest(&residual));
        }
        (p, segments)
    };
    // The dense output of the flow at the solution, recorded again if that flow was not.
    let segments = if segments.is_empty() {
        accurate(data, &p, true, tol).ok_or(f64::INFINITY)?.2
    } else {
        segments
    };
    Ok((p, Solved::Piece(Piece::new(segments))))
}

/// The solution one accurate expansion after the rough phase, which ended at `p` with the
/// Newton step `blind`: the expansion at `p + blind` (if one step covers the interval), its
/// residual's Newton corrections (`step`, with the rough Jacobian) added to the series instead
/// of integrated again. `None` where that does not reach the target within the bound below.
///
/// The landing of the blind step, `F(p + blind)`, is Newton's quadratic term (or more), so
/// `kappa = |F(p + blind)| / |blind|^2` bounds the curvature of `F`, and the flow from the
/// corrected unknowns differs from the corrected series by about `kappa |d|^2` (`d` the
/// corrections' sum), which must stay below [`LINEARISATION`] times the target.
fn corrected_in_series(
    data: &HermiteData,
    p: Unknowns,
    blind: &Unknowns,
    step: impl Fn(&Residual) -> Option<Unknowns>,
    tol: Tolerance,
) -> Option<(Unknowns, Solved)> {
    let target = tol.hermite_target() * data.velocity_scale();
    let p = p + blind;
    let (mut r, _, mut series) = accurate_series(data, &p, tol)?;
    let kappa = largest(&r) / largest(blind).powi(2);
    let mut total = Unknowns::zeros();
    for corrections in 0..=CORRECTIONS {
        if largest(&r) <= target {
            return Some((p + total, Solved::Series(series, data.x0)));
        }
        if corrections == CORRECTIONS {
            break;
        }
        let d = step(&r)?;
        total += d;
        let quadratic = kappa * largest(&total).powi(2);
        if quadratic.is_nan() || quadratic > LINEARISATION * target {
            return None;
        }
        correct(&mut series, &d);
        r = series_residual(data, &series)?.0;
    }
    None
}

/// The data a flow from the midpoint reached: its rotations and velocities at `s = 0` and
/// `s = 1`.
fn reached(back: &State, forward: &State) -> HermiteData {
    HermiteData {
        x0: UnitQuaternion::new_unchecked(back.q),
        x1: UnitQuaternion::new_unchecked(forward.q),
        w0: back.w,
        w1: forward.w,
    }
}

/// Defect correction with the fourth-order model `G` ([`first_guess`], the map from the data
/// to the unknowns): `p -> p + G(data) - G(reached)`, `reached` the data the flow from `p`
/// meets. Were `G` exact, one step would land on the solution; its error is of fifth order in
/// the data, so each step shrinks the error by a factor of fourth order, with no Jacobian.
/// Measured on the benchmark's 1e4 intervals, from the guess: residuals 1e-5, 2e-9, 3e-13,
/// 2e-16 (medians; largest 4e-4, 8e-7, 9e-10, 3e-12). The first two steps from flows of the
/// [`ROUGH`] and the [`FINE`] accuracy (each's error below the step's landing), then one
/// accurate expansion, to which the further steps are added as its first variation
/// ([`MidpointSeries::correct`]) while the second-order terms this leaves out
/// ([`SecondOrder`]) stay below [`LINEARISATION`] times [`TARGET`], else expanded again. On the
/// benchmark's intervals, stopping at [`TARGET`], one such step ended 81 % of the solves, two
/// 15 % and none 4 % (with one rough flow before the expansion instead of two, mostly two
/// steps: 4.4 % more instructions). Where the steps contract less, further fine flow steps
/// ([`EXTRA_FINE_STEPS`]) and corrections ([`DEFECT_CORRECTIONS`]).
///
/// Up to [`BATCH`] intervals at once: each step's flows, and the first accurate expansions,
/// side by side in the lanes of [`taylor::batch`], each lane as on its own (its results do not
/// depend on the other intervals). Measured on the benchmark's 1e4 intervals: the expansions
/// take 57 M instructions instead of 84 M, and the spline 16 % less time.
///
/// `None` for an interval where one expansion does not cover it or the steps do not reach
/// [`Tolerance::defect_target`] this way; Newton with the variational equations then
/// takes over. At a loose `tol` the rough flow's step alone leads to the expansion
/// ([`Tolerance::fine_flows`]).
fn defect_corrected(data: &[HermiteData], tol: Tolerance) -> [Option<Solved>; BATCH] {
    let live: [bool; BATCH] = std::array::from_fn(|l| l < data.len());
    // Lanes past the data repeat the first interval, and are never read.
    let mut defects: [Defect; BATCH] =
        std::array::from_fn(|l| Defect::new(&data[if live[l] { l } else { 0 }]));
    let mut alive = live;
    let flows: &[Accuracy] = if tol.fine_flows() {
        &[ROUGH, FINE]
    } else {
        &[ROUGH]
    };
    // Lanes still taking flow steps, and the residual of each lane's last flow.
    let mut stepping = alive;
    let mut last = [f64::INFINITY; BATCH];
    let extra = if tol.fine_flows() {
        EXTRA_FINE_STEPS
    } else {
        0
    };
    for pass in 0..flows.len() + extra {
        if !stepping.contains(&true) {
            break;
        }
        let accuracy = flows[pass.min(flows.len() - 1)];
        let (mids, c) = midpoints(&defects);
        let ends = taylor::batch::flows_both_ways(&mids, &c, stepping, accuracy);
        for (l, ends) in ends.into_iter().enumerate() {
            match ends {
                _ if !stepping[l] => {}
                Some((back, forward)) => {
                    let defect = &mut defects[l];
                    let relative = relative_rotation(&back, &forward);
                    let scale = defect.data.velocity_scale();
                    let r = largest(&residual(defect.data, &back, &forward).0) / scale;
                    defect.p += defect.step(&back, &forward, &relative);
                    // The steps shrink the residual by about a constant factor: another fine
                    // flow step where this one lands too far for the series' corrections.
                    if pass + 1 >= flows.len() && r * r / last[l] <= FINE_LANDING {
                        stepping[l] = false;
                    }
                    last[l] = r;
                }
                None => (alive[l], stepping[l]) = (false, false),
            }
        }
    }
    let (mids, c) = midpoints(&defects);
    let series = taylor::batch::series(&mids, &c, alive, tol.accurate());
    let mut defects = defects.into_iter();
    series.map(|series| {
        let defect = defects.next().expect("one defect a lane");
        defect.corrected(series?, tol)
    })
}

/// The midpoint states and constants of the current unknowns of each lane.
fn midpoints(defects: &[Defect; BATCH]) -> ([State; BATCH], [Vector3<f64>; BATCH]) {
    let states = defects.each_ref().map(|d| midpoint(&d.p));
    (states.map(|s| s.0), states.map(|s| s.1))
}

/// One interval's defect correction ([`defect_corrected`]).
struct Defect<'a> {
    data: &'a HermiteData,
    /// `G(data)`, the first guess.
    guess: Unknowns,
    /// The data's relative rotation and the angle of its chord, near which the chords of the
    /// data reached are.
    near: UnitQuaternion<f64>,
    angle: f64,
    /// The current unknowns.
    p: Unknowns,
}

impl<'a> Defect<'a> {
    fn new(data: &'a HermiteData) -> Self {
        let chord = data.chord();
        let guess = guess_with_chord(data, chord);
        Self {
            data,
            guess,
            near: so3::between(&data.x0, &data.x1),
            angle: chord.norm(),
            p: guess,
        }
    }

    /// The step `G(data) - G(reached)` from the states `back` and `forward` that the flow from
    /// the current unknowns reaches, with their `relative` rotation.
    fn step(&self, back: &State, forward: &State, relative: &UnitQuaternion<f64>) -> Unknowns {
        let chord = so3::log_near(&relative.inverse(), &self.near, self.angle);
        self.guess - guess_with_chord(&reached(back, forward), chord)
    }

    /// The steps from the accurate `series` at the current unknowns, added to it as its first
    /// variation, or expanded again; the series once it meets the data.
    fn corrected(mut self, mut series: Box<MidpointSeries>, tol: Tolerance) -> Option<Solved> {
        let data = self.data;
        let scale = data.velocity_scale();
        let target = tol.hermite_target() * scale;
        // The series' own coupling to the second-order term, of relative order its velocities
        // (see `SecondOrder`), allowed for by `1 + scale`.
        let limit = LINEARISATION * target / (1.0 + scale);
        'expansions: for expansion in 0..DEFECT_EXPANSIONS {
            if expansion > 0 {
                let (mid, c) = midpoint(&self.p);
                series = MidpointSeries::expanded(&mid, &c, tol.accurate())?;
            }
            let mut quadratic = 0.0;
            let mut previous = f64::INFINITY;
            for corrections in 0..=DEFECT_CORRECTIONS {
                let (back, forward) = series.ends();
                let (r, _, relative) = residual(data, &back, &forward);
                if !finite(&r) {
                    return None;
                }
                // Past the first corrections, only while they still contract well.
                let stalled = corrections >= CORRECTIONS && largest(&r) > CONTRACTION * previous;
                previous = largest(&r);
                if largest(&r) <= tol.defect_target() * scale {
                    return Some(Solved::Series(series, data.x0));
                }
                if corrections == DEFECT_CORRECTIONS || stalled {
                    return None;
                }
                let d = self.step(&back, &forward, &relative);
                self.p += d;
                let second = correct(&mut series, &d);
                quadratic += match second.bound() {
                    bound if bound <= limit - quadratic => bound,
                    _ => second.estimate(&relative),
                };
                if quadratic.is_nan() || quadratic > limit {
                    // Too far to add as a first variation: expand again there.
                    continue 'expansions;
                }
            }
        }
        None
    }
}

/// Newton from the guess `p` of [`crate::so3::hermite`]'s unknowns, moved to the midpoint.
fn newton_from(
    data: &HermiteData,
    p: &hermite::Unknowns,
    tol: Tolerance,
) -> Result<(Unknowns, Solved), f64> {
    newton(data, moved_to_midpoint(data, p).ok_or(f64::INFINITY)?, tol)
}

/// Continuation in the data from the trivial problem (rest at `x0`), each solve from the
/// extrapolated previous solutions, the first from the second-order guess.
fn continued(data: &HermiteData, tol: Tolerance) -> Result<Solved, f64> {
    let chord = data.chord();
    continuation::from_rest(
        Unknowns::zeros(),
        |s: &(Unknowns, Solved)| &s.0,
        |lambda, guess| {
            let scaled = data.scaled(&chord, lambda);
            match guess {
                Some(guess) => newton(&scaled, guess, tol),
                None => newton_from(&scaled, &scaled.second_order_guess(), tol),
            }
        },
    )
    .map(|(_, solved)| solved)
}

/// Solves up to [`BATCH`] Hermite problems by [`defect_corrected`] steps from the
/// fourth-order guess, side by side, or each where they do not converge, by Newton from that
/// guess, or where Newton fails from it (large data, beyond the reach of the series), from the
/// second-order cubic, or else by continuation. Returns each problem's dense output over `s`
/// in `[0, 1]`, in order; `Err` carries the smallest residual reached.
pub(crate) fn solve(
    data: &[HermiteData],
    tol: Tolerance,
) -> impl Iterator<Item = Result<Solved, f64>> + '_ {
    data.iter()
        .zip(defect_corrected(data, tol))
        .map(move |(data, solved)| match solved {
            Some(solved) => Ok(solved),
            None => newton(data, guess_with_chord(data, data.chord()), tol)
                .or_else(|first| {
                    newton_from(data, &data.second_order_guess(), tol)
                        .map_err(|second| first.min(second))
                })
                .map(|(_, solved)| solved)
                .or_else(|first| continued(data, tol).map_err(|second| first.min(second)))
                .or_else(|first| {
                    hermite::along_cubic::<6>(data)
                        .and_then(|solved| newton_from(data, &solved.unknowns, tol))
                        .map(|(_, solved)| solved)
                        .map_err(|second| first.min(second))
                }),
        })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3::hermite::tests::random_data;

    /// The largest error of the dense output against the data at both ends (rotation angle,
    /// velocity relative to the velocity scale), and the largest change of `C = W'' - W' x W`
    /// along the interval (the reduced Euler-Lagrange equation).
    fn errors(data: &HermiteData, piece: &Piece) -> (f64, f64) {
        let angle = |x: UnitQuaternion<f64>, y: &UnitQuaternion<f64>| x.angle_to(y);
        let scale = data.velocity_scale();
        let ends = [
            angle(piece.rotation(0.0), &data.x0),
            angle(piece.rotation(1.0), &data.x1),
            (piece.velocity_derivative(0.0, 0) - data.w0).amax() / scale,
            (piece.velocity_derivative(1.0, 0) - data.w1).amax() / scale,
        ];
        let c = |s: f64| {
            let (w, a) = (
                piece.velocity_derivative(s, 0),
                piece.velocity_derivative(s, 1),
            );
            piece.velocity_derivative(s, 2) - a.cross(&w)
        };
        let c0 = c(0.0);
        let drift = [0.2, 0.45, 0.5, 0.55, 0.8, 1.0]
            .iter()
            .map(|&s| (c(s) - c0).amax() / c0.amax().max(scale))
            .fold(0.0, f64::max);
        (ends.into_iter().fold(0.0, f64::max), drift)
    }

    /// [`solve`] of one interval alone.
    fn solve_one(data: &HermiteData) -> Result<Solved, f64> {
        solve(std::slice::from_ref(data), Tolerance::default())
            .next()
            .expect("one result")
    }

    #[test]
    fn meets_the_data_on_hard_intervals() {
        // Relative rotations up to just below pi and |W| up to 2 pi, solved in batches: most
        // fall back from the defect correction, some beside others that do not.
        let data: Vec<HermiteData> = (0..200)
            .map(|seed| random_data(seed, 3.1, 2.0 * std::f64::consts::PI * 0.999))
            .collect();
        let solved: Vec<_> = data
            .chunks(BATCH)
            .flat_map(|data| solve(data, Tolerance::default()))
            .collect();
        for (seed, (data, solved)) in data.iter().zip(solved).enumerate() {
            let segments =
                solved.unwrap_or_else(|r| panic!("seed {seed}: residual {r:e}, {data:?}"));
            let (ends, drift) = errors(data, &segments.into_piece());
            assert!(ends < 1e-12, "seed {seed}: error at the ends {ends:e}");
            assert!(drift < 1e-10, "seed {seed}: C drifts by {drift:e}");
        }
    }

    #[test]
    fn first_guess_is_right_to_fourth_order() {
        // Against the solution's (W, W', C) at the midpoint: halving the data divides the
        // error of the guess by 16 (by 8 at third order).
        for seed in 0..6 {
            let data = random_data(seed, 2.0, 2.0);
            let error = |scale: f64| {
                let scaled = data.scaled(&data.chord(), scale);
                let piece = solve_one(&scaled).unwrap().into_piece();
                let w = piece.velocity_derivative(0.5, 0);
                let a = piece.velocity_derivative(0.5, 1);
                let c = piece.velocity_derivative(0.5, 2) - a.cross(&w);
                let guess = first_guess(&scaled);
                (guess.fixed_rows::<3>(0) - w)
                    .amax()
                    .max((guess.fixed_rows::<3>(3) - a).amax())
                    .max((guess.fixed_rows::<3>(6) - c).amax())
            };
            let ratio = error(0.1) / error(0.05);
            assert!(ratio > 13.0, "seed {seed}: error ratio {ratio}");
        }
    }

    #[test]
    fn agrees_with_the_solution_shot_from_the_start() {
        // W'(0) and C of the dense output against the unknowns of crate::so3::hermite, on data of
        // every size: the two formulations share no code beyond the integrator.
        for (seed, angle, speed) in [(1, 0.5, 0.4), (2, 1.5, 1.0), (3, 3.0, 5.0), (4, 0.01, 0.02)] {
            let data = random_data(seed, angle, speed);
            let piece = solve_one(&data).unwrap().into_piece();
            let start = hermite::solve::<9>(&data, None).unwrap().unknowns;
            let a0 = piece.velocity_derivative(0.0, 1);
            let w = piece.velocity_derivative(0.0, 0);
            let c = piece.velocity_derivative(0.0, 2) - a0.cross(&w);
            let scale = data.velocity_scale();
            let error = (a0 - start.fixed_rows::<3>(0))
                .amax()
                .max((c - start.fixed_rows::<3>(3)).amax());
            assert!(error < 1e-10 * scale * scale, "seed {seed}: {error:e}");
        }
    }

    /// Data like a smooth spline's: velocities near the chord (times `speed`, near 1), as the
    /// benchmark's (random velocities at the ends of the chord need accelerations that one
    /// expansion does not cover).
    fn smooth_data(seed: u64, speed: f64) -> HermiteData {
        let data = random_data(seed, 0.5, 0.1);
        let chord = data.chord();
        HermiteData {
            w0: chord * speed + data.w0,
            w1: chord * speed + data.w1,
            ..data
        }
    }

    #[test]
    fn second_order_term_of_a_correction_is_estimated_and_bounded() {
        // The flow from the corrected unknowns against the corrected series, for changes of
        // each part of the unknowns alone and of all: the difference is the second-order term,
        // which the estimate (with the coupling's allowance `1 + scale`) must cover without
        // being far above it, and the bound must cover the estimate.
        let mut checked = 0;
        for seed in 0..10 {
            for speed in [0.8, 1.0, 1.1] {
                let data = smooth_data(seed, speed);
                let scale = data.velocity_scale();
                let p = first_guess(&data);
                for part in 0..4 {
                    let d = Unknowns::from_fn(|i, _| {
                        let x = ((seed * 31 + i as u64 * 7 + part * 13) % 17) as f64 / 17.0;
                        if part == 3 || i as u64 / 3 == part {
                            (x - 0.5) * 3e-5
                        } else {
                            0.0
                        }
                    });
                    let Some((_, _, mut series)) = accurate_series(&data, &p, Tolerance::default())
                    else {
                        continue;
                    };
                    let (back, forward) = series.ends();
                    let (_, _, relative) = residual(&data, &back, &forward);
                    let second = correct(&mut series, &d);
                    let (corrected, _) = series_residual(&data, &series).unwrap();
                    let (flown, _, _) =
                        accurate(&data, &(p + d), false, Tolerance::default()).unwrap();
                    // Small changes, so that the third-order term is a few per cent of this
                    // one; the rounding of the residuals is allowed for.
                    let term = largest(&(flown - corrected));
                    let estimate = (1.0 + scale) * second.estimate(&relative);
                    let rounding = 8.0 * f64::EPSILON;
                    assert!(
                        term <= estimate + rounding,
                        "seed {seed}, speed {speed}, part {part}: {term:e} against {estimate:e}"
                    );
                    if term > 50.0 * rounding {
                        assert!(
                            term >= 0.05 * estimate,
                            "seed {seed}: {term:e}, {estimate:e}"
                        );
                        checked += 1;
                    }
                    assert!(second.estimate(&relative) <= second.bound());
                }
            }
        }
        assert!(checked >= 50, "{checked} cases");
    }

    #[test]
    fn defect_corrections_solve_smooth_intervals() {
        // The defect-corrected series against the data and the reduced Euler-Lagrange
        // equation, and against the solution Newton reaches with the variational equations,
        // on the intervals that one expansion covers.
        let mut checked = 0;
        for seed in 0..20 {
            for speed in [0.9, 1.1] {
                let data = smooth_data(seed, speed);
                let guess = first_guess(&data);
                if accurate_series(&data, &guess, Tolerance::default()).is_none() {
                    continue;
                }
                checked += 1;
                let [solved, ..] =
                    defect_corrected(std::slice::from_ref(&data), Tolerance::default());
                let piece = solved
                    .unwrap_or_else(|| panic!("seed {seed}: not defect-corrected"))
                    .into_piece();
                let (ends, drift) = errors(&data, &piece);
                // Within the defect target, up to the rounding of the dense output.
                assert!(
                    ends < DEFECT_TARGET + 4.0 * f64::EPSILON,
                    "seed {seed}: error at the ends {ends:e}"
                );
                assert!(drift < 1e-10, "seed {seed}: C drifts by {drift:e}");
                let newton = newton(&data, guess, Tolerance::default())
                    .unwrap()
                    .1
                    .into_piece();
                for s in [0.0, 0.3, 0.5, 0.8, 1.0] {
                    let angle = piece.rotation(s).angle_to(&newton.rotation(s));
                    let w =
                        (piece.velocity_derivative(s, 0) - newton.velocity_derivative(s, 0)).amax();
                    assert!(
                        angle < 1e-14 && w < 1e-13,
                        "seed {seed}, s = {s}: {angle:e}, {w:e}"
                    );
                }
            }
        }
        assert!(checked >= 30, "{checked} intervals covered");
    }

    #[test]
    fn corrections_added_to_the_series_give_the_flow_of_the_corrected_unknowns() {
        // Smooth data, whose blind step from the rough phase lands close enough for the
        // corrections to be added to the series: its dense output against the flow integrated
        // afresh from the unknowns it returns, which must meet the target too.
        for seed in 0..20 {
            // Velocities near the chord, as on a smooth spline (random velocities at the ends
            // of the chord need accelerations that one expansion does not cover).
            let data = random_data(seed, 0.5, 0.1);
            let chord = data.chord();
            let data = HermiteData {
                w0: chord + data.w0,
                w1: chord + data.w1,
                ..data
            };
            let scale = data.velocity_scale();
            let guess = first_guess(&data);
            let (p, rough, reached) =
                damped_newton(&data, guess, ROUGH_HERMITE, ROUGH_TARGET * scale).unwrap();
            assert!(reached);
            let inverse = inverse_jacobian(&rough).unwrap();
            let step = |r: &Residual| Some(-(inverse * r));
            let blind = step(&rough.residual).unwrap();
            let (solution, segments) =
                corrected_in_series(&data, p, &blind, step, Tolerance::default())
                    .unwrap_or_else(|| panic!("seed {seed}: not corrected in the series"));
            let (residual, _, flown) =
                accurate(&data, &solution, true, Tolerance::default()).unwrap();
            assert!(
                residual.amax() <= TARGET * scale,
                "seed {seed}: {residual:e}"
            );
            let (corrected, flown) = (segments.into_piece(), Piece::new(flown));
            for s in [0.0, 0.15, 0.5, 0.7, 1.0] {
                let angle = corrected.rotation(s).angle_to(&flown.rotation(s));
                assert!(angle < 1e-15, "seed {seed}, s = {s}: {angle:e} rad");
                for n in 0..3 {
                    let w = (corrected.velocity_derivative(s, n) - flown.velocity_derivative(s, n))
                        .amax();
                    assert!(
                        w < 1e-14 * scale,
                        "seed {seed}, s = {s}, derivative {n}: {w:e}"
                    );
                }
            }
        }
    }
}
