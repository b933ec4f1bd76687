//! What evaluation does at query times outside the knot span, shared by every spline.

use std::borrow::Cow;

use crate::error::{Error, Result};
use crate::validate;

/// The most integration steps by which evaluation continues an end interval beyond the span
/// (each is kept while the queries are evaluated): some thousand interval lengths of a smooth
/// motion.
pub const MAX_EXTRAPOLATION_STEPS: usize = 20_000;

/// What evaluation does at times outside the knot span `[t_0, t_N]`.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Default)]
pub enum Extrapolate {
    /// An [`Error::OutOfRange`] naming the first such time.
    #[default]
    Refuse,
    /// The end intervals' Riemannian cubics continue: the first interval's before `t_0`, the
    /// last one's after `t_N`, integrated from their ends as exactly as inside the span. At a
    /// natural end the covariant acceleration is zero at the knot only; the continued curve is
    /// the same cubic, not a geodesic.
    Continue,
    /// Times wrap into the span with period `t_N - t_0` (smooth across the wrap for periodic
    /// end conditions).
    Periodic,
    /// NaN values.
    Nan,
}

/// The query times as the spline evaluates them, after [`Extrapolate`]: checked (finite; in the
/// span if `Refuse`) and, if `Periodic`, wrapped into the span.
pub(crate) fn queries<'a>(
    knots: &[f64],
    queries: &'a [f64],
    extrapolate: Extrapolate,
) -> Result<Cow<'a, [f64]>> {
    if extrapolate == Extrapolate::Refuse {
        validate::all_in_span(knots, queries)?;
        return Ok(Cow::Borrowed(queries));
    }
    if let Some(index) = queries.iter().position(|t| !t.is_finite()) {
        return Err(Error::NonFinite {
            argument: "t",
            index,
        });
    }
    if extrapolate != Extrapolate::Periodic {
        return Ok(Cow::Borrowed(queries));
    }
    let (start, end) = (knots[0], knots[knots.len() - 1]);
    let period = end - start;
    Ok(Cow::Owned(
        queries
            .iter()
            .map(|&t| {
                if (start..=end).contains(&t) {
                    t
                } else {
                    // rem_euclid may round up to the period itself, and the sum past the end.
                    (start + (t - start).rem_euclid(period)).min(end)
                }
            })
            .collect(),
    ))
}

/// The earliest and latest of `queries` outside the span of `knots`, with their indices: how
/// far the end intervals must be continued.
pub(crate) fn reach(knots: &[f64], queries: &[f64]) -> [Option<(usize, f64)>; 2] {
    let (start, end) = (knots[0], knots[knots.len() - 1]);
    let mut reach = [None::<(usize, f64)>; 2];
    for (i, &t) in queries.iter().enumerate() {
        if t < start && reach[0].is_none_or(|(_, earliest)| t < earliest) {
            reach[0] = Some((i, t));
        }
        if t > end && reach[1].is_none_or(|(_, latest)| t > latest) {
            reach[1] = Some((i, t));
        }
    }
    reach
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn periodic_times_wrap_into_the_span() {
        let knots = [1.0, 2.0, 4.0];
        // Just below the start, the remainder rounds up to the period: the end, not past it.
        let below = f64::from_bits(1.0_f64.to_bits() - 1);
        let given = [0.5, 4.5, 1.0, 4.0, 7.0, below];
        let wrapped = queries(&knots, &given, Extrapolate::Periodic).unwrap();
        assert_eq!(&*wrapped, &[3.5, 1.5, 1.0, 4.0, 1.0, 4.0]);
        assert!(wrapped.iter().all(|t| (1.0..=4.0).contains(t)));
    }

    #[test]
    fn non_finite_queries_are_named_and_refused_ones_out_of_the_span() {
        let knots = [0.0, 1.0];
        for how in [
            Extrapolate::Continue,
            Extrapolate::Periodic,
            Extrapolate::Nan,
        ] {
            let error = queries(&knots, &[0.5, f64::NAN], how).unwrap_err();
            assert_eq!(
                error,
                Error::NonFinite {
                    argument: "t",
                    index: 1
                }
            );
        }
        let error = queries(&knots, &[0.5, 1.5], Extrapolate::Refuse).unwrap_err();
        assert!(matches!(error, Error::OutOfRange { index: 1, .. }));
    }

    #[test]
    fn reach_finds_the_farthest_queries_on_each_side() {
        let knots = [0.0, 1.0, 2.0];
        assert_eq!(
            reach(&knots, &[-1.0, 3.0, 0.5, -2.0, 2.5]),
            [Some((3, -2.0)), Some((1, 3.0))]
        );
        assert_eq!(reach(&knots, &[0.0, 2.0]), [None, None]);
    }
}
