//! Every other space, in ambient coordinates: the [`manifold`] trait and its model spaces, the
//! [`flow`] of the Euler-Lagrange system, the two-point [`hermite`] problem and the
//! [`spline`]s, with the C2 assembly shared with SO(3).

pub(crate) mod flow;
pub(crate) mod hermite;
pub mod manifold;
pub(crate) mod spline;
