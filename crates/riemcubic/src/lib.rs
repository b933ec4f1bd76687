//! Exact Riemannian cubic splines on SO(3), rigid-body poses, spheres, hyperbolic and
//! Euclidean space.
//!
//! A Riemannian cubic is a critical point of the mean squared covariant acceleration
//! `Phi(x) = integral <D_t x', D_t x'> dt`; its Euler-Lagrange equation is
//! `D_t^3 x' + R(D_t x', x') x' = 0` (Noakes, Heinzinger and Paden, 1989). On SO(3) with the
//! bi-invariant metric `<A, B> = tr(A^T B) / 2` and the body angular velocity `w`
//! (`x' = x hat(w)`), it reduces to `w'' = w' x w + c` with a constant `c`.
//!
//! This crate solves that equation to solver tolerance (Taylor series of order up to 22 with step
//! control, dense output) and builds interpolating splines from it:
//!
//! - [`RotationSpline::hermite`]: rotations and angular velocities given at every knot (the
//!   paper's problem), C1;
//! - [`RotationSpline::interpolate`]: rotations only, C2 with natural, clamped or periodic ends:
//!   the minimiser of `Phi` over C1 interpolants;
//! - [`integrate_reduced`]: the reduced equation (4.2) of the paper on its own;
//! - [`ManifoldSpline`]: the same two problems on any [`Manifold`] ([`Euclidean`], [`Sphere`],
//!   [`Hyperbolic`]), in ambient coordinates, with the C2 assembly shared with SO(3);
//! - [`PoseSpline`]: rigid-body poses in `R^3 x SO(3)` (equivalently SE(3) with the
//!   left-invariant metric of unit inertia), position weighted by a length scale.
//!
//! Units are radians and seconds; angular velocities are in the body frame unless a
//! [`Frame`] argument says otherwise.
//!
//! ```
//! use nalgebra::{UnitQuaternion, Vector3};
//! use riemcubic::{EndConditions, Frame, RotationSpline};
//!
//! let times = [0.0, 1.0, 2.5, 3.0];
//! let rotations: Vec<_> = [[0.0, 0.0, 0.0], [0.5, 0.2, 0.0], [0.4, 1.0, -0.3], [0.0, 1.2, 0.2]]
//!     .iter()
//!     .map(|v| UnitQuaternion::from_scaled_axis(Vector3::from(*v)))
//!     .collect();
//! let spline = RotationSpline::interpolate(&times, &rotations, EndConditions::Natural).unwrap();
//! assert!(spline.rotation(2.5).unwrap().angle_to(&rotations[2]) < 1e-12);
//! assert!(spline.angular_acceleration(0.0, Frame::Body).unwrap().norm() < 1e-9);
//! println!("Phi = {}", spline.energy());
//! ```
#![deny(missing_docs)]

//! The crate's layout follows its architecture: [`so3`] holds the SO(3) stack (the reduced
//! equation, its Taylor integration, Hermite solves and the rotation splines), `ambient` every
//! other space in ambient coordinates ([`manifold`] is its public face), `numerics` what both
//! share (the C2 assembly and the descent of `Phi`, block tridiagonal solves, continuation,
//! lane-wise arithmetic), and `pose` and `smoothing` build on both.

mod ambient;
mod error;
mod extrapolate;
mod numerics;
mod pose;
mod serial;
mod smoothing;
pub mod so3;
mod tolerance;
mod validate;

pub use ambient::manifold;
pub use ambient::manifold::{Euclidean, Hyperbolic, Manifold, Sphere, MEMBERSHIP_TOLERANCE};
pub use ambient::spline::{CurveQuantity, ManifoldEnds, ManifoldSpline};
pub use error::{Error, Result};
pub use extrapolate::{Extrapolate, MAX_EXTRAPOLATION_STEPS};
pub use pose::{PoseEnds, PoseSpline};
pub use smoothing::Smoothed;
pub use so3::hermite::MAX_TURN;
pub use so3::reduced::{integrate_reduced, ReducedSample};
pub use so3::spline::{EndConditions, Frame, Quantity, RotationSpline};
pub use tolerance::{Tolerance, MAX_TOLERANCE, MIN_TOLERANCE};
pub use validate::INTERVAL_LENGTHS;
