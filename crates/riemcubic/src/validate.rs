//! Checks of user input, each naming the offending argument and index.

use nalgebra::Vector3;

use crate::error::{Error, Result};

/// The knot interval lengths (s) every spline accepts: within them the accelerations (`~1/h^2`)
/// and the energy (`~1/h^3`) of any sensible motion are normal floating-point numbers.
pub const INTERVAL_LENGTHS: std::ops::RangeInclusive<f64> = 1e-100..=1e100;

/// At least two keyframes, as many rotations as times, times finite and strictly increasing,
/// interval lengths within [`INTERVAL_LENGTHS`].
pub(crate) fn keyframes(times: &[f64], rotations: usize) -> Result<()> {
    if times.len() < 2 {
        return Err(Error::TooFewKeyframes {
            got: times.len(),
            needed: 2,
        });
    }
    if rotations != times.len() {
        return Err(Error::LengthMismatch {
            argument: "rotations",
            expected: times.len(),
            got: rotations,
        });
    }
    if let Some(index) = times.iter().position(|t| !t.is_finite()) {
        return Err(Error::NonFinite {
            argument: "times",
            index,
        });
    }
    if let Some(i) = times.windows(2).position(|w| w[1] <= w[0]) {
        return Err(Error::TimesNotIncreasing { index: i + 1 });
    }
    if let Some((index, length)) = times
        .windows(2)
        .map(|w| w[1] - w[0])
        .enumerate()
        .find(|(_, h)| !INTERVAL_LENGTHS.contains(h))
    {
        return Err(Error::IntervalLength { index, length });
    }
    Ok(())
}

/// An output buffer of `width` values for each of `queries` times.
pub(crate) fn output(out: &[f64], width: usize, queries: usize) -> Result<()> {
    if out.len() == width * queries {
        return Ok(());
    }
    Err(Error::LengthMismatch {
        argument: "out",
        expected: width * queries,
        got: out.len(),
    })
}

/// `expected` finite vectors.
pub(crate) fn vectors(argument: &'static str, v: &[Vector3<f64>], expected: usize) -> Result<()> {
    if v.len() != expected {
        return Err(Error::LengthMismatch {
            argument,
            expected,
            got: v.len(),
        });
    }
    if let Some(index) = v.iter().position(|x| !x.iter().all(|c| c.is_finite())) {
        return Err(Error::NonFinite { argument, index });
    }
    Ok(())
}

/// `Ok` if the query `t` (number `index` of the queries) lies in the span of the knot `times`.
pub(crate) fn in_span(times: &[f64], t: f64, index: usize) -> Result<()> {
    let (start, end) = (times[0], times[times.len() - 1]);
    if t >= start && t <= end {
        Ok(())
    } else {
        Err(Error::OutOfRange {
            index,
            time: t,
            start,
            end,
        })
    }
}

/// `Ok` if every query lies in the span of the knot `times`; else the error of the first that
/// does not. One branch-free pass in the common case.
pub(crate) fn all_in_span(times: &[f64], queries: &[f64]) -> Result<()> {
    let (start, end) = (times[0], times[times.len() - 1]);
    let inside = queries
        .iter()
        .fold(true, |inside, &t| inside & (t >= start) & (t <= end));
    if inside {
        return Ok(());
    }
    for (index, &t) in queries.iter().enumerate() {
        in_span(times, t, index)?;
    }
    Ok(())
}

/// The interval of the knot `times` holding `t`, which lies in their span: at a knot the one
/// starting there, at the last knot the last. `hint` is where to look first: sorted queries
/// mostly stay in the interval of the previous one or move to the next.
#[inline(always)]
pub(crate) fn interval(times: &[f64], t: f64, hint: usize) -> usize {
    let last = times.len() - 2;
    let holds = |k: usize| times[k] <= t && (t < times[k + 1] || k == last);
    if hint <= last && holds(hint) {
        hint
    } else if hint < last && holds(hint + 1) {
        hint + 1
    } else {
        times
            .partition_point(|&x| x <= t)
            .saturating_sub(1)
            .min(last)
    }
}
