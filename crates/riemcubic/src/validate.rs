//! Checks of user input, each naming the offending argument and index.

use nalgebra::Vector3;

use crate::error::{Error, Result};

/// At least two keyframes, as many rotations as times, times finite and strictly increasing.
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
    Ok(())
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

/// The interval of the knot `times` holding the query `t` (number `index` of the query): at a
/// knot the one starting there, at the last knot the last; and the scaled time in it.
pub(crate) fn locate(times: &[f64], t: f64, index: usize) -> Result<(usize, f64)> {
    let (start, end) = (times[0], times[times.len() - 1]);
    if !(t >= start && t <= end) {
        return Err(Error::OutOfRange {
            index,
            time: t,
            start,
            end,
        });
    }
    let k = times
        .partition_point(|&x| x <= t)
        .saturating_sub(1)
        .min(times.len() - 2);
    let h = times[k + 1] - times[k];
    Ok((k, (t - times[k]) / h))
}
