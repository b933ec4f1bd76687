//! One solved knot interval: its dense output over the scaled time `s` in `[0, 1]`.

use nalgebra::{UnitQuaternion, Vector3};

use crate::taylor::Segment;

/// The Riemannian cubic on one knot interval, stored as Taylor segments.
#[derive(Clone, Debug)]
pub(crate) struct Piece {
    segments: Vec<Segment>,
}

impl Piece {
    pub fn new(segments: Vec<Segment>) -> Self {
        debug_assert!(!segments.is_empty());
        Self { segments }
    }

    fn locate(&self, s: f64) -> (&Segment, f64) {
        // Segments run from s = 0 in the direction of their (signed) lengths.
        let i = self
            .segments
            .partition_point(|seg| (s - seg.start) * seg.length.signum() >= 0.0)
            .saturating_sub(1);
        let seg = &self.segments[i];
        (seg, (s - seg.start) * seg.inverse_length)
    }

    /// The rotation at `s`.
    pub fn rotation(&self, s: f64) -> UnitQuaternion<f64> {
        let (seg, u) = self.locate(s);
        UnitQuaternion::new_normalize(seg.quaternion(u))
    }

    /// The `n`-th scaled-time derivative of the body velocity `W` at `s` (n = 0, 1, 2).
    pub fn velocity_derivative(&self, s: f64, n: usize) -> Vector3<f64> {
        let (seg, u) = self.locate(s);
        seg.velocity_derivative(u, n)
    }

    /// `integral_0^1 |W'(s)|^2 ds`.
    pub fn acceleration_energy(&self) -> f64 {
        self.segments.iter().map(Segment::acceleration_energy).sum()
    }
}
