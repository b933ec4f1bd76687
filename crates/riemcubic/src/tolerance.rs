//! How accurately a spline meets its conditions: the `tol` a caller chooses, and the solver
//! tolerances that follow from it.

use crate::error::{Error, Result};
use crate::so3::taylor::{Accuracy, ACCURATE};
use crate::so3::{hermite, midpoint};

/// The finest `tol`: the default construction's guarantee (see `docs/reliability.md`).
pub const MIN_TOLERANCE: f64 = 1e-9;
/// The loosest `tol`: beyond it the knot conditions say little about the curve.
pub const MAX_TOLERANCE: f64 = 1e-2;

/// The relative accuracy to which a spline's construction meets its knot conditions
/// (rotations, velocities, C2 continuity, end conditions), in the measures of
/// `docs/reliability.md`: velocities relative to the velocity scale `V`, accelerations to the
/// acceleration scale `A`, rotations in radians.
///
/// [`Tolerance::default`] is the solver's own accuracy (the conditions met to 1e-9, residuals
/// driven to about 1e-14); [`Tolerance::new`] stops the solver's iterations as soon as the
/// conditions are met to `tol`, and integrates to a thousandth of it, which trades accuracy
/// for speed.
#[derive(Clone, Copy, Debug, Default, PartialEq)]
pub struct Tolerance {
    /// `None` for the default accuracy.
    tol: Option<f64>,
}

impl Tolerance {
    /// A tolerance of `tol`, within [`MIN_TOLERANCE`] and [`MAX_TOLERANCE`]; else
    /// [`Error::Tolerance`].
    pub fn new(tol: f64) -> Result<Self> {
        if (MIN_TOLERANCE..=MAX_TOLERANCE).contains(&tol) {
            Ok(Self { tol: Some(tol) })
        } else {
            Err(Error::Tolerance { value: tol })
        }
    }

    /// The `tol` given, or `None` for the default accuracy.
    pub fn tol(&self) -> Option<f64> {
        self.tol
    }

    /// Hermite residuals (max-norm, relative to the velocity scale) below this end an
    /// iteration and count as converged. With `tol` one share of it: the Euclidean velocity
    /// error is up to `sqrt 3` times the residual, the rotation error (rad) also up to `|W|`
    /// times (at most 10 pi, [`crate::MAX_TURN`]). No further target below it: it already
    /// holds the conditions' margins.
    pub(crate) fn hermite_target(&self) -> f64 {
        self.tol.map_or(hermite::TARGET, |tol| tol * HERMITE_SHARE)
    }

    /// Hermite residuals below this end the defect correction of an interval: with `tol` the
    /// target itself, which holds the conditions' margins.
    pub(crate) fn defect_target(&self) -> f64 {
        self.tol
            .map_or(midpoint::DEFECT_TARGET, |tol| tol * HERMITE_SHARE)
    }

    /// Hermite residuals below this count as converged.
    pub(crate) fn hermite_accept(&self) -> f64 {
        self.tol.map_or(hermite::ACCEPT, |tol| tol * HERMITE_SHARE)
    }

    /// Relative C2 residuals (max-norm) below this end the C2 iteration.
    pub(crate) fn c2_target(&self) -> f64 {
        self.tol.map_or(C2_TARGET, |tol| tol * C2_SHARE)
    }

    /// Relative C2 residuals below this count as converged.
    pub(crate) fn c2_accept(&self) -> f64 {
        self.tol.map_or(C2_ACCEPT, |tol| tol * C2_SHARE)
    }

    /// The Taylor accuracy of the dense output and of every accepted residual. The residuals
    /// are measured on the series themselves, which are what evaluation reads, so their
    /// truncation bounds only how far the pieces are from solving the cubic's equation: a
    /// thousandth of `tol` (by default as accurate as double precision allows).
    pub(crate) fn accurate(&self) -> Accuracy {
        self.tol
            .map_or(ACCURATE, |tol| ACCURATE.loosened(tol * TRUNCATION_SHARE))
    }

    /// Whether the flows of the default accuracy's last defect-correction step are needed:
    /// from the rough flow's landing (about 1e-9 of the velocity scale, 1e-6 at worst) the
    /// series' own corrections reach a Hermite target above 1e-11.
    pub(crate) fn fine_flows(&self) -> bool {
        self.hermite_target() < 1e-11
    }
}

/// The share of `tol` left to the Hermite residuals ([`Tolerance::hermite_accept`]).
const HERMITE_SHARE: f64 = 1.0 / 64.0;
/// The share of `tol` left to the C2 residuals: the Euclidean norm of an end acceleration is up
/// to `sqrt 3` times the max-norm, and rounding differs from the solver's where evaluated.
const C2_SHARE: f64 = 0.25;
/// The share of `tol` left to the truncation of the dense output ([`Tolerance::accurate`]).
const TRUNCATION_SHARE: f64 = 1e-3;

/// The default relative C2 target and acceptance (with the intervals' acceleration scales as
/// floor), shared by the C2 iteration and the descent of `Phi`.
pub(crate) const C2_TARGET: f64 = 1e-13;
pub(crate) const C2_ACCEPT: f64 = 1e-10;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn tolerances_outside_the_range_are_refused() {
        for tol in [0.0, -1e-6, 1e-10, 0.011, f64::NAN, f64::INFINITY] {
            assert!(
                matches!(Tolerance::new(tol), Err(Error::Tolerance { .. })),
                "{tol}"
            );
        }
        assert!(Tolerance::new(MIN_TOLERANCE).is_ok() && Tolerance::new(MAX_TOLERANCE).is_ok());
    }

    #[test]
    fn internal_tolerances_scale_with_tol() {
        let loose = Tolerance::new(1e-6).unwrap();
        assert_eq!(loose.hermite_accept(), 1e-6 / 64.0);
        assert_eq!(loose.c2_accept(), 0.25e-6);
        assert!(loose.accurate().tolerance() > ACCURATE.tolerance());
    }

    /// Keyframes of a random walk: steps of up to 1 rad about random axes, 0.5 to 1.5 s apart.
    fn walk(n: usize) -> (Vec<f64>, Vec<nalgebra::UnitQuaternion<f64>>) {
        let mut state = 7_u64;
        let mut uniform = move || {
            state = state
                .wrapping_mul(6364136223846793005)
                .wrapping_add(1442695040888963407);
            ((state >> 11) as f64) / ((1u64 << 53) as f64)
        };
        let (mut times, mut rotations) = (vec![0.0], vec![nalgebra::UnitQuaternion::identity()]);
        for k in 1..n {
            let step = nalgebra::Vector3::new(uniform() - 0.5, uniform() - 0.5, uniform() - 0.5);
            times.push(times[k - 1] + 0.5 + uniform());
            rotations.push(rotations[k - 1] * crate::so3::exp(&step));
        }
        (times, rotations)
    }

    #[test]
    fn a_natural_spline_meets_its_conditions_to_tol() {
        use crate::{EndConditions, Frame, RotationSpline};
        let (times, rotations) = walk(40);
        for tol in [1e-4, 1e-6, 1e-8] {
            let tolerance = Tolerance::new(tol).unwrap();
            let spline = RotationSpline::interpolate_with_tolerance(
                &times,
                &rotations,
                EndConditions::Natural,
                tolerance,
            )
            .unwrap();
            let v = spline.knot_angular_velocities();
            let n = times.len() - 1;
            let h = |k: usize| times[k + 1] - times[k];
            // The acceleration scale `V / h` of interval `k` (see docs/reliability.md).
            let scale = |k: usize| v[k].norm().max(v[k + 1].norm()).max(1.0 / h(k)) / h(k);
            for k in 0..n {
                let t = times[k];
                assert!(spline.rotation(t).unwrap().angle_to(&rotations[k]) <= tol);
                let velocity = spline.angular_velocity(t, Frame::Body).unwrap();
                assert!((velocity - v[k]).norm() <= tol * scale(k) * h(k));
            }
            let ends: Vec<_> = (0..n).map(|k| spline.interval_ends(k)).collect();
            for k in 1..n {
                let jump = (ends[k][0][0] - ends[k - 1][1][0]).amax();
                let size = ends[k][0][0].amax().max(ends[k - 1][1][0].amax());
                assert!(
                    jump <= tol * size.max(scale(k)).max(scale(k - 1)),
                    "{tol} at {k}"
                );
            }
            assert!(ends[0][0][0].norm() <= tol * scale(0));
            assert!(ends[n - 1][1][0].norm() <= tol * scale(n - 1));
        }
    }
}
