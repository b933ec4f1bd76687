//! The paper's reduced equation (4.2) on its own: `w'' = w' x w + c`, `x' = x hat(w)`.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::error::{Error, Result};
use crate::so3::piece::Piece;
use crate::so3::taylor::{self, State};

/// One sample of a solution of the reduced equation.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct ReducedSample {
    /// Body angular velocity `w(t)` (rad/s).
    pub w: Vector3<f64>,
    /// Its derivative `w'(t)` (rad/s^2).
    pub dw: Vector3<f64>,
    /// The rotation `x(t)`, with `x(0)` the identity.
    pub rotation: UnitQuaternion<f64>,
}

/// Integrates the reduced equation (4.2) of the paper, `w'' = w' x w + c`, in the body frame,
/// with the rotation `x' = x hat(w)`, `x(0) = I`, from `w(0) = w0` and `w'(0) = dw0`, and samples
/// it at `times` (any finite times, before or after 0).
///
/// Every Riemannian cubic on SO(3) is `x(t_0)` times such a solution.
///
/// ```
/// use nalgebra::Vector3;
/// // A rotation about a fixed axis with constant angular acceleration: w' = c, w'' = 0.
/// let axis = Vector3::z();
/// let samples = riemcubic::integrate_reduced(axis, axis * 0.5, Vector3::zeros(), &[1.0]).unwrap();
/// assert!((samples[0].w - axis * 1.5).norm() < 1e-12);
/// assert!((samples[0].rotation.angle() - 1.25).abs() < 1e-12);
/// ```
pub fn integrate_reduced(
    w0: Vector3<f64>,
    dw0: Vector3<f64>,
    c: Vector3<f64>,
    times: &[f64],
) -> Result<Vec<ReducedSample>> {
    for (argument, v) in [("w0", &w0), ("dw0", &dw0), ("c", &c)] {
        if !v.iter().all(|x| x.is_finite()) {
            return Err(Error::NonFinite { argument, index: 0 });
        }
    }
    if let Some(index) = times.iter().position(|t| !t.is_finite()) {
        return Err(Error::NonFinite {
            argument: "times",
            index,
        });
    }
    let start = State {
        q: Quaternion::identity(),
        w: w0,
        a: dw0,
    };
    let branch = |span: f64| -> Result<Option<Piece>> {
        if span == 0.0 {
            return Ok(None);
        }
        // The solutions grow at most quadratically, so only absurd spans fail.
        let (_, segments) =
            taylor::record(&start, &c, span, taylor::ACCURATE_LONG).ok_or(Error::NonFinite {
                argument: "times",
                index: 0,
            })?;
        Ok(Some(Piece::new(segments)))
    };
    let latest = times.iter().copied().fold(0.0, f64::max);
    let earliest = times.iter().copied().fold(0.0, f64::min);
    let (forward, backward) = (branch(latest)?, branch(earliest)?);
    Ok(times
        .iter()
        .map(|&t| {
            let piece = if t > 0.0 {
                forward.as_ref()
            } else {
                backward.as_ref()
            };
            match piece {
                Some(p) if t != 0.0 => ReducedSample {
                    w: p.velocity_derivative(t, 0),
                    dw: p.velocity_derivative(t, 1),
                    rotation: p.rotation(t),
                },
                _ => ReducedSample {
                    w: w0,
                    dw: dw0,
                    rotation: UnitQuaternion::identity(),
                },
            }
        })
        .collect())
}
