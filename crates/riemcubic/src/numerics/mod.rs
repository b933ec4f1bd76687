//! Numerics shared by every space: the C2 assembly and the descent of `Phi` over the knot
//! velocities, block tridiagonal solves, continuation, lane-wise arithmetic and entry-wise
//! checks of small matrices.

pub(crate) mod assembly;
pub(crate) mod block_tridiagonal;
pub(crate) mod continuation;
pub(crate) mod descent;
pub(crate) mod entries;
pub(crate) mod lanes;
