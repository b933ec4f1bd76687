//! The one error type of the crate.

use std::fmt;

/// Everything that can go wrong when building or evaluating a spline.
///
/// Input errors name the offending argument and, where there is one, its index;
/// solver errors name the knot interval (or knot) and the residual reached.
#[derive(Debug, Clone, PartialEq)]
pub enum Error {
    /// Fewer keyframes than the problem needs.
    TooFewKeyframes {
        /// How many were given.
        got: usize,
        /// How many are needed.
        needed: usize,
    },
    /// An argument's length does not match the number of keyframes.
    LengthMismatch {
        /// The argument's name.
        argument: &'static str,
        /// The expected length.
        expected: usize,
        /// The length given.
        got: usize,
    },
    /// A NaN or infinite value.
    NonFinite {
        /// The argument's name.
        argument: &'static str,
        /// The index of the offending item.
        index: usize,
    },
    /// `times[index] <= times[index - 1]`.
    TimesNotIncreasing {
        /// The index of the first time that does not exceed its predecessor.
        index: usize,
    },
    /// A knot interval too short or too long for its accelerations (`1 / h^2`) and energy
    /// (`1 / h^3`) to stay within floating-point range: see [`crate::INTERVAL_LENGTHS`].
    IntervalLength {
        /// The interval index `k` (between knots `k` and `k + 1`).
        index: usize,
        /// Its length `times[k + 1] - times[k]` (s).
        length: f64,
    },
    /// A quaternion of zero (or subnormal) norm.
    ZeroQuaternion {
        /// The index of the offending keyframe.
        index: usize,
    },
    /// A negative weight.
    NegativeWeight {
        /// The index of the offending weight.
        index: usize,
        /// Its value.
        value: f64,
    },
    /// Fewer than two keyframes with a positive weight: the smoothing problem then has a whole
    /// family of minimisers.
    TooFewWeighted {
        /// How many weights are positive.
        got: usize,
    },
    /// The smoothing spline's conditions (C2 and the jumps of the covariant jerk) did not
    /// converge.
    SmoothingFailed {
        /// The knot with the largest residual.
        knot: usize,
        /// That residual, relative to its scale.
        residual: f64,
    },
    /// A query time outside the spline's time span.
    OutOfRange {
        /// The index of the offending query.
        index: usize,
        /// Its value.
        time: f64,
        /// The first knot time.
        start: f64,
        /// The last knot time.
        end: f64,
    },
    /// A query time so far outside the span that continuing the end interval's cubic to it
    /// would take more than [`crate::MAX_EXTRAPOLATION_STEPS`] integration steps.
    TooFarBeyond {
        /// The index of the offending query.
        index: usize,
        /// Its value.
        time: f64,
    },
    /// Bytes that are not a spline serialised by this version of the crate.
    InvalidBytes {
        /// What is wrong with them.
        reason: String,
    },
    /// A `tol` outside [`crate::MIN_TOLERANCE`] to [`crate::MAX_TOLERANCE`] (or not a number).
    Tolerance {
        /// The value given.
        value: f64,
    },
    /// A periodic spline whose first and last keyframes differ.
    NotPeriodic {
        /// The angle between the first and last keyframes, in radians.
        angle: f64,
    },
    /// A point further from the manifold than [`crate::MEMBERSHIP_TOLERANCE`].
    NotOnManifold {
        /// The argument's name.
        argument: &'static str,
        /// The index of the offending point.
        index: usize,
        /// Its distance from the manifold (as the manifold's `point_defect` measures it).
        defect: f64,
    },
    /// A velocity that is not tangent to the manifold at its point, to
    /// [`crate::MEMBERSHIP_TOLERANCE`].
    NotTangent {
        /// The argument's name.
        argument: &'static str,
        /// The index of the offending vector.
        index: usize,
        /// Its normal part relative to its size.
        defect: f64,
    },
    /// A vector of the wrong number of components.
    WrongDimension {
        /// The argument's name.
        argument: &'static str,
        /// The index of the offending vector.
        index: usize,
        /// The expected number of components.
        expected: usize,
        /// The number given.
        got: usize,
    },
    /// A periodic spline whose first and last points differ.
    NotClosed {
        /// The largest coordinate difference between the first and last points.
        distance: f64,
    },
    /// A space of too small a dimension (`Sphere(1)`, say).
    DimensionTooSmall {
        /// The space's name.
        space: &'static str,
        /// The dimension asked for.
        got: usize,
        /// The smallest dimension it supports.
        needed: usize,
    },
    /// A parameter that must be positive and finite is not.
    NotPositive {
        /// The argument's name.
        argument: &'static str,
        /// Its value.
        value: f64,
    },
    /// The Hermite (two-point) problem on one knot interval did not converge.
    HermiteFailed {
        /// The interval index `k` (between knots `k` and `k + 1`).
        interval: usize,
        /// The residual reached (max-norm, scaled velocity and rotation in radians).
        residual: f64,
    },
    /// The Hermite problem on one knot interval asks for more turns than the solver follows
    /// ([`crate::MAX_TURN`]): keyframes too close in time for the rotation between them.
    BeyondReach {
        /// The interval index `k` (between knots `k` and `k + 1`).
        interval: usize,
        /// The larger of `|w| h` at its two knots (rad).
        turn: f64,
    },
    /// The C2 conditions of an interpolating spline did not converge.
    SplineFailed {
        /// The knot with the largest C2 residual.
        knot: usize,
        /// That residual (jump of the angular acceleration, rad/s^2).
        residual: f64,
    },
}

impl fmt::Display for Error {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Error::TooFewKeyframes { got, needed } => {
                write!(f, "need at least {needed} keyframes, got {got}")
            }
            Error::LengthMismatch {
                argument,
                expected,
                got,
            } => {
                write!(f, "`{argument}` has length {got}, expected {expected}")
            }
            Error::NonFinite { argument, index } => {
                write!(f, "`{argument}[{index}]` is not finite")
            }
            Error::TimesNotIncreasing { index } => write!(
                f,
                "`times` must be strictly increasing: times[{index}] <= times[{}]",
                index - 1
            ),
            Error::IntervalLength { index, length } => write!(
                f,
                "`times[{}] - times[{index}]` = {length:e} s: interval lengths must lie in [{:e}, {:e}] s",
                index + 1,
                crate::INTERVAL_LENGTHS.start(),
                crate::INTERVAL_LENGTHS.end()
            ),
            Error::ZeroQuaternion { index } => {
                write!(f, "`rotations[{index}]` is a zero quaternion")
            }
            Error::OutOfRange {
                index,
                time,
                start,
                end,
            } => write!(
                f,
                "query time `t[{index}]` = {time:?} is outside the spline's span [{start:?}, {end:?}]"
            ),
            Error::TooFarBeyond { index, time } => write!(
                f,
                "query time `t[{index}]` = {time:?} is too far outside the spline's span: \
                 continuing the end interval's cubic there would take more than {} integration \
                 steps",
                crate::MAX_EXTRAPOLATION_STEPS
            ),
            Error::InvalidBytes { reason } => {
                write!(f, "not a riemcubic spline: {reason}")
            }
            Error::Tolerance { value } => write!(
                f,
                "`tol` = {value:e}: must lie in [{:e}, {:e}]",
                crate::MIN_TOLERANCE,
                crate::MAX_TOLERANCE
            ),
            Error::NotPeriodic { angle } => write!(
                f,
                "periodic ends need rotations[0] == rotations[-1]; they differ by {angle:e} rad"
            ),
            Error::NotOnManifold {
                argument,
                index,
                defect,
            } => write!(
                f,
                "`{argument}[{index}]` is not on the manifold (off by {defect:e})"
            ),
            Error::NotTangent {
                argument,
                index,
                defect,
            } => write!(
                f,
                "`{argument}[{index}]` is not tangent to the manifold at its point (normal part {defect:e})"
            ),
            Error::WrongDimension {
                argument,
                index,
                expected,
                got,
            } => write!(
                f,
                "`{argument}[{index}]` has {got} components, expected {expected}"
            ),
            Error::NotClosed { distance } => write!(
                f,
                "periodic ends need points[0] == points[-1]; they differ by {distance:e}"
            ),
            Error::DimensionTooSmall { space, got, needed } => {
                write!(f, "{space}(n) needs n >= {needed}, got {got}")
            }
            Error::NegativeWeight { index, value } => {
                write!(f, "`weights[{index}]` must not be negative, got {value}")
            }
            Error::TooFewWeighted { got } => write!(
                f,
                "`weights` must give at least two keyframes a positive weight, got {got}"
            ),
            Error::SmoothingFailed { knot, residual } => write!(
                f,
                "the smoothing spline's conditions did not converge at knot {knot} (residual {residual:e})"
            ),
            Error::NotPositive { argument, value } => {
                write!(f, "`{argument}` must be positive and finite, got {value}")
            }
            Error::HermiteFailed { interval, residual } => write!(
                f,
                "the Hermite solve on interval {interval} did not converge (residual {residual:e})"
            ),
            Error::BeyondReach { interval, turn } => write!(
                f,
                "interval {interval} would need |w| h = {turn:.3e} rad at a knot, beyond the {:.1} \
                 rad (five turns) the Hermite solver follows: keyframes near it are too close in \
                 time for the rotation between them",
                crate::MAX_TURN
            ),
            Error::SplineFailed { knot, residual } => write!(
                f,
                "the C2 conditions did not converge at knot {knot} (residual {residual:e})"
            ),
        }
    }
}

impl std::error::Error for Error {}

/// The crate's result type.
pub type Result<T> = std::result::Result<T, Error>;
