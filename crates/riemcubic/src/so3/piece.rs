//! One solved knot interval: its dense output over the scaled time `s` in `[0, 1]`.

use nalgebra::{Quaternion, UnitQuaternion, Vector3};

use crate::so3::taylor::{MidpointSeries, Segment};

/// The Riemannian cubic on one knot interval, stored as Taylor segments.
#[derive(Clone, Debug)]
pub(crate) struct Piece {
    /// In the order of `s` (of their lower ends: a segment may run either way from its start).
    segments: Vec<Segment>,
}

impl Piece {
    pub fn new(mut segments: Vec<Segment>) -> Self {
        debug_assert!(!segments.is_empty());
        segments.sort_by(|a, b| a.lower().total_cmp(&b.lower()));
        Self { segments }
    }

    /// The segment holding `s` and the local variable in it.
    pub fn segment_at(&self, s: f64) -> (&Segment, f64) {
        let i = self.segments.partition_point(|seg| seg.lower() <= s);
        let seg = &self.segments[i.saturating_sub(1)];
        (seg, (s - seg.start) * seg.inverse_length)
    }

    /// The rotation at `s`.
    pub fn rotation(&self, s: f64) -> UnitQuaternion<f64> {
        let (seg, u) = self.segment_at(s);
        UnitQuaternion::new_normalize(seg.quaternion(u))
    }

    /// The `n`-th scaled-time derivative of the body velocity `W` at `s` (n = 0, 1, 2).
    pub fn velocity_derivative(&self, s: f64, n: usize) -> Vector3<f64> {
        let (seg, u) = self.segment_at(s);
        seg.velocity_derivative(u, n)
    }

    /// The Taylor segments, in the order of `s`.
    pub fn segments(&self) -> &[Segment] {
        &self.segments
    }
}

/// A solved knot interval's dense output as the spline packs it
/// ([`crate::so3::dense::PackedSegments`]): its segments, or the one expansion at its midpoint that
/// covers it, with the interval's start rotation `x0` that it is moved onto. Packed straight
/// from the series, whose segment is then never built.
pub(crate) enum Solved {
    Piece(Piece),
    Series(Box<MidpointSeries>, UnitQuaternion<f64>),
}

impl Solved {
    /// The left-multiplication that moves a series' start rotation onto `x0`.
    pub fn onto(x0: &UnitQuaternion<f64>) -> impl Fn(&Quaternion<f64>) -> Quaternion<f64> + '_ {
        move |start| x0.quaternion() * start.conjugate()
    }

    /// As a [`Piece`], for evaluation.
    #[cfg(test)]
    pub fn into_piece(self) -> Piece {
        match self {
            Solved::Piece(piece) => piece,
            Solved::Series(series, x0) => Piece::new(series.segments(Self::onto(&x0))),
        }
    }
}
