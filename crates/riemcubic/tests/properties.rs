//! Property-based tests on hard generated keyframes: every returned spline meets its conditions,
//! or the error names the interval or knot.
//!
//! Generated data mixes, within one spline: consecutive rotations up to `pi - 1e-6` apart and
//! repeated identical ones, knot spacing from 1e-6 to 1e6 s, fast spin (`|w| h` up to `4 pi`) and
//! tiny velocities, random quaternion signs. Tolerances as in the Python suite
//! (`tests/spline_conditions.py`): rotations 1e-9 rad; velocities 1e-9 times
//! `V = max(1, h |w0|, h |w1|) / h`; accelerations 1e-9 times the larger of the accelerations and
//! `V / h` on both sides. Left limits at a knot are taken at the float below it and carried
//! across that gap by the equations of a Riemannian cubic (`x' = x hat(w)`, `w''' = w'' x w`).
//!
//! `PROPTEST_CASES` sets the number of cases (default 64 for Hermite, 16 for C2; the C2
//! generator is milder unless `RIEMCUBIC_PROPERTIES=slow`).

use std::f64::consts::PI;

use nalgebra::{Quaternion, UnitQuaternion, Vector3};
use proptest::prelude::*;
use riemcubic::{EndConditions, Error, Frame, RotationSpline};
use std::sync::atomic::{AtomicUsize, Ordering};

const TOLERANCE: f64 = 1e-9;
const NEAR_PI: f64 = PI - 1e-6;
const FAST_SPIN: f64 = 4.0 * PI;
const FLOW_STEPS: usize = 16;
/// The Hermite solver's documented guarantee (docs/reliability.md): it converges on every
/// interval whose relative rotation is at most this (rad) ...
const GUARANTEED_ANGLE: f64 = 3.1;
/// ... and whose scaled knot velocities `|w| h` are at most this.
const GUARANTEED_SPIN: f64 = 0.999 * 2.0 * PI;

/// Cases of one property that solved and that raised, tallied for `--nocapture`.
struct Tally {
    name: &'static str,
    solved: AtomicUsize,
    raised: AtomicUsize,
}

static HERMITE: Tally = Tally::new("hermite");
static NATURAL: Tally = Tally::new("natural");

impl Tally {
    const fn new(name: &'static str) -> Self {
        Self {
            name,
            solved: AtomicUsize::new(0),
            raised: AtomicUsize::new(0),
        }
    }

    /// Counts one case; every `RIEMCUBIC_TALLY_EVERY` cases (default 5 000) prints the tally
    /// so far.
    fn count(&self, solved: bool) {
        let counter = if solved { &self.solved } else { &self.raised };
        counter.fetch_add(1, Ordering::Relaxed);
        let s = self.solved.load(Ordering::Relaxed);
        let r = self.raised.load(Ordering::Relaxed);
        if (s + r).is_multiple_of(tally_every()) {
            eprintln!(
                "{}: {} cases, {s} solved, {r} raised SolverError",
                self.name,
                s + r
            );
        }
    }
}

fn tally_every() -> usize {
    std::env::var("RIEMCUBIC_TALLY_EVERY")
        .ok()
        .and_then(|c| c.parse().ok())
        .filter(|&n| n > 0)
        .unwrap_or(5_000)
}

fn slow() -> bool {
    std::env::var("RIEMCUBIC_PROPERTIES").as_deref() == Ok("slow")
}

fn cases(default: u32) -> u32 {
    std::env::var("PROPTEST_CASES")
        .ok()
        .and_then(|c| c.parse().ok())
        .unwrap_or(default)
}

/// One knot's generated data: spacing to the next knot (log10 s), step angle, axes, spin, sign.
#[derive(Clone, Debug)]
struct Knot {
    log_spacing: f64,
    angle: f64,
    axis: Vector3<f64>,
    spin: f64,
    spin_axis: Vector3<f64>,
    flip: bool,
}

fn unit(v: [f64; 3]) -> Vector3<f64> {
    let v = Vector3::from(v);
    if v.norm() < 1e-3 {
        Vector3::z()
    } else {
        v.normalize()
    }
}

fn knot(max_angle: f64, max_log_spacing: f64) -> impl Strategy<Value = Knot> {
    let angle = prop_oneof![
        Just(0.0),
        0.0..=max_angle,
        Just(max_angle),
        (max_angle - 1e-3)..=max_angle
    ];
    let spacing = prop_oneof![
        -max_log_spacing..=max_log_spacing,
        Just(-max_log_spacing),
        Just(max_log_spacing)
    ];
    let spin = prop_oneof![Just(0.0), 1e-12..1e-9, 0.0..=FAST_SPIN, Just(FAST_SPIN)];
    let vector = [-1.0..1.0f64, -1.0..1.0f64, -1.0..1.0f64];
    (spacing, angle, vector.clone(), spin, vector, any::<bool>()).prop_map(
        |(log_spacing, angle, axis, spin, spin_axis, flip)| Knot {
            log_spacing,
            angle,
            axis: unit(axis),
            spin,
            spin_axis: unit(spin_axis),
            flip,
        },
    )
}

struct Data {
    times: Vec<f64>,
    rotations: Vec<UnitQuaternion<f64>>,
    velocities: Vec<Vector3<f64>>,
}

fn data(knots: &[Knot], start: f64) -> Data {
    let mut times = vec![start];
    let mut rotations = vec![UnitQuaternion::identity()];
    for k in &knots[..knots.len() - 1] {
        let t = times.last().unwrap() + 10f64.powf(k.log_spacing);
        times.push(if t > *times.last().unwrap() {
            t
        } else {
            times.last().unwrap() * (1.0 + 1e-15) + 1e-6
        });
        let next = rotations.last().unwrap() * UnitQuaternion::from_scaled_axis(k.axis * k.angle);
        rotations.push(next);
    }
    let h: Vec<f64> = times.windows(2).map(|w| w[1] - w[0]).collect();
    let velocities = (0..knots.len())
        .map(|i| {
            let longest = h[i.saturating_sub(1)].max(h[i.min(h.len() - 1)]);
            knots[i].spin_axis * (knots[i].spin / longest)
        })
        .collect();
    let rotations = rotations
        .iter()
        .zip(knots)
        .map(|(q, k)| {
            let q = if k.flip {
                -q.into_inner()
            } else {
                q.into_inner()
            };
            UnitQuaternion::new_unchecked(q)
        })
        .collect();
    Data {
        times,
        rotations,
        velocities,
    }
}

/// The error names an interval or knot of this spline.
fn check_error(error: &Error, n: usize) {
    let message = error.to_string();
    match error {
        Error::HermiteFailed { interval, .. } => {
            assert!(*interval < n - 1, "{message}");
            assert!(message.starts_with(&format!(
                "the Hermite solve on interval {interval} did not converge"
            )));
        }
        Error::BeyondReach { interval, .. } => {
            assert!(*interval < n - 1, "{message}");
            assert!(message.starts_with(&format!("interval {interval} would need |w| h")));
        }
        Error::SplineFailed { knot, .. } => {
            assert!(*knot < n, "{message}");
            assert!(message.starts_with(&format!(
                "the C2 conditions did not converge at knot {knot}"
            )));
        }
        other => panic!("not a solver error: {other}"),
    }
}

/// A Hermite failure must lie outside the documented guarantee.
fn check_hermite_error(error: &Error, d: &Data) {
    check_error(error, d.times.len());
    if let Error::HermiteFailed { interval: k, .. } | Error::BeyondReach { interval: k, .. } =
        *error
    {
        let angle = d.rotations[k].angle_to(&d.rotations[k + 1]);
        let h = d.times[k + 1] - d.times[k];
        let spin = d.velocities[k].norm().max(d.velocities[k + 1].norm()) * h;
        assert!(
            angle > GUARANTEED_ANGLE || spin > GUARANTEED_SPIN,
            "{error}, yet the interval is within the guarantee: angle {angle}, |w| h {spin}"
        );
    }
}

/// Rotation, `w`, `w'`, `w''` of a Riemannian cubic.
type State = (Quaternion<f64>, Vector3<f64>, Vector3<f64>, Vector3<f64>);

fn derivative(s: &State) -> State {
    let (q, w, a, b) = s;
    (q * Quaternion::from_imag(*w) * 0.5, *a, *b, b.cross(w))
}

fn combine(s: &State, d: &State, f: f64) -> State {
    (s.0 + d.0 * f, s.1 + d.1 * f, s.2 + d.2 * f, s.3 + d.3 * f)
}

/// The largest float below the finite `t` (`f64::next_down` needs a newer Rust than our MSRV).
fn float_below(t: f64) -> f64 {
    if t == 0.0 {
        -f64::from_bits(1)
    } else if t > 0.0 {
        f64::from_bits(t.to_bits() - 1)
    } else {
        f64::from_bits(t.to_bits() + 1)
    }
}

/// The state at the knot `t` as the limit from the left.
fn left_limit(spline: &RotationSpline, t: f64) -> State {
    let before = float_below(t);
    let w = spline.angular_velocity(before, Frame::Body).unwrap();
    let a = spline.angular_acceleration(before, Frame::Body).unwrap();
    let b = spline.angular_jerk(before, Frame::Body).unwrap() - 0.5 * w.cross(&a);
    let mut s: State = (spline.rotation(before).unwrap().into_inner(), w, a, b);
    let dt = (t - before) / FLOW_STEPS as f64;
    for _ in 0..FLOW_STEPS {
        let k1 = derivative(&s);
        let k2 = derivative(&combine(&s, &k1, dt / 2.0));
        let k3 = derivative(&combine(&s, &k2, dt / 2.0));
        let k4 = derivative(&combine(&s, &k3, dt));
        s = combine(&s, &k1, dt / 6.0);
        s = combine(&s, &k2, dt / 3.0);
        s = combine(&s, &k3, dt / 3.0);
        s = combine(&s, &k4, dt / 6.0);
    }
    s
}

fn angle(a: &Quaternion<f64>, b: &UnitQuaternion<f64>) -> f64 {
    UnitQuaternion::new_normalize(*a).angle_to(b)
}

/// Every interpolation and continuity condition, and finite values inside every interval.
fn check_spline(spline: &RotationSpline, d: &Data, given_velocities: bool, natural: bool) {
    let t = &d.times;
    let n = t.len();
    let w = spline.knot_angular_velocities();
    let scale: Vec<f64> = (0..n - 1)
        .map(|k| {
            let h = t[k + 1] - t[k];
            1.0f64.max(h * w[k].amax()).max(h * w[k + 1].amax()) / h
        })
        .collect();
    for k in 0..n - 1 {
        let h = t[k + 1] - t[k];
        // Right side of knot k, left side of knot k + 1: both ends of interval k.
        let rot = spline.rotation(t[k]).unwrap();
        assert!(
            rot.angle_to(&d.rotations[k]) <= TOLERANCE,
            "rotation at knot {k}"
        );
        let wr = spline.angular_velocity(t[k], Frame::Body).unwrap();
        assert!(
            (wr - w[k]).norm() <= TOLERANCE * scale[k],
            "velocity at knot {k}"
        );
        let (q, wl, al, _) = left_limit(spline, t[k + 1]);
        assert!(
            angle(&q, &d.rotations[k + 1]) <= TOLERANCE,
            "rotation at knot {} (left)",
            k + 1
        );
        assert!(
            (wl - w[k + 1]).norm() <= TOLERANCE * scale[k],
            "velocity at knot {} (left)",
            k + 1
        );
        if given_velocities {
            assert_eq!(w[k], d.velocities[k]);
        } else if k + 1 < n - 1 {
            let ar = spline.angular_acceleration(t[k + 1], Frame::Body).unwrap();
            let bound = al
                .amax()
                .max(ar.amax())
                .max(scale[k] / h)
                .max(scale[k + 1] / (t[k + 2] - t[k + 1]));
            assert!(
                (al - ar).amax() <= TOLERANCE * bound,
                "C2 at knot {}: {} vs {}",
                k + 1,
                al,
                ar
            );
        }
        if natural && k == 0 {
            let a0 = spline.angular_acceleration(t[0], Frame::Body).unwrap();
            assert!(a0.norm() <= TOLERANCE * scale[0] / h, "natural start {a0}");
        }
        if natural && k == n - 2 {
            assert!(al.norm() <= TOLERANCE * scale[k] / h, "natural end {al}");
        }
        for s in [1e-3, 0.37, 0.5, 0.999] {
            let ts = (t[k] + s * h).min(t[n - 1]);
            assert!(spline
                .rotation(ts)
                .unwrap()
                .coords
                .iter()
                .all(|x| x.is_finite()));
            let v = spline.angular_jerk(ts, Frame::Spatial).unwrap();
            let a = spline.angular_acceleration(ts, Frame::Body).unwrap();
            assert!(
                v.iter().chain(a.iter()).all(|x| x.is_finite()),
                "not finite at {ts}"
            );
        }
    }
    assert!(spline.energy().is_finite());
}

fn starts() -> impl Strategy<Value = f64> {
    prop_oneof![Just(0.0), Just(-1e3), Just(1e5)]
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(64)))]
    #[test]
    fn hermite_meets_its_data_or_names_the_interval(
        knots in prop::collection::vec(knot(NEAR_PI, 6.0), 2..if slow() { 40 } else { 7 }),
        start in starts(),
    ) {
        let d = data(&knots, start);
        let result = RotationSpline::hermite(&d.times, &d.rotations, &d.velocities);
        HERMITE.count(result.is_ok());
        match result {
            Ok(spline) => check_spline(&spline, &d, true, false),
            Err(error) => check_hermite_error(&error, &d),
        }
    }
}

proptest! {
    #![proptest_config(ProptestConfig::with_cases(cases(16)))]
    #[test]
    fn natural_spline_is_c2_or_names_the_knot(
        knots in prop::collection::vec(
            knot(if slow() { NEAR_PI } else { 1.5 }, if slow() { 6.0 } else { 0.3 }),
            2..if slow() { 12 } else { 6 },
        ),
        start in starts(),
    ) {
        let d = data(&knots, start);
        let result = RotationSpline::interpolate(&d.times, &d.rotations, EndConditions::Natural);
        NATURAL.count(result.is_ok());
        match result {
            Ok(spline) => check_spline(&spline, &d, false, true),
            Err(error) => check_error(&error, d.times.len()),
        }
    }
}
