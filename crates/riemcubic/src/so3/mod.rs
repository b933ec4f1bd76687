//! SO(3) with its bi-invariant metric: the group's exponential, logarithm and their Jacobians on
//! unit quaternions (public), and the stack that computes its Riemannian cubics through the
//! reduced equation (4.2) `w'' = w' x w + c` in the body frame.
//!
//! From the bottom up: `taylor` integrates (4.2) and the rotation by Taylor series, with
//! their variational equations and dense output (`symmetries` gives five of a flow's
//! Jacobian columns in closed form); `hermite` and `midpoint` solve an interval's two-point
//! Hermite problem by shooting from its start or its midpoint (`newton`, `right_division`);
//! `piece`, `dense` and `beyond` hold and evaluate the solved intervals; `spline` builds
//! the Hermite and C2 splines (`rotation_vector_spline` gives scipy's curve as a start), and
//! `reduced` exposes (4.2) on its own.

mod group;
pub use group::*;

pub(crate) mod beyond;
pub(crate) mod dense;
pub(crate) mod hermite;
pub(crate) mod midpoint;
pub(crate) mod newton;
pub(crate) mod piece;
pub(crate) mod reduced;
pub(crate) mod right_division;
pub(crate) mod rotation_vector_spline;
pub(crate) mod spline;
pub(crate) mod symmetries;
pub(crate) mod taylor;
