//! Continuation in a parameter from 0 to 1: the globalisation every solver here shares.

use std::ops::{Add, Mul, Sub};

/// Steps a parameter `lambda` from 0 to 1. `attempt(lambda, next)` solves the problem at
/// `next`, starting from what it kept of the solution at `lambda`, keeps the new solution if it
/// converged and says whether it did. After a success the step doubles (up to `max_step`), after
/// a failure it shrinks fourfold; below `min_step` the continuation gives up. Returns whether
/// `lambda` reached 1.
pub(crate) fn continuation(
    first_step: f64,
    max_step: f64,
    min_step: f64,
    mut attempt: impl FnMut(f64, f64) -> bool,
) -> bool {
    let (mut lambda, mut step) = (0.0, first_step);
    while lambda < 1.0 {
        let next = (lambda + step).min(1.0);
        if attempt(lambda, next) {
            lambda = next;
            step = (step * 2.0).min(max_step);
        } else {
            step *= 0.25;
            if step < min_step {
                return false;
            }
        }
    }
    true
}

/// First, largest and smallest steps of [`from_rest`].
const FIRST_STEP: f64 = 0.125;
const MAX_STEP: f64 = 0.5;
const MIN_STEP: f64 = 1e-3;

/// [`continuation`] of a two-point solver in its data, from the trivial problem (`lambda = 0`,
/// whose unknowns are `zero`) to the given one: `solve(next, guess)` solves the problem at
/// `next` from `guess`, or from a guess of its own if `None` (while `lambda` is still 0); each
/// later guess extrapolates linearly from the `unknowns` of the last two solutions. Returns the
/// solution at `lambda = 1`, or else the smallest residual of the failed solves.
pub(crate) fn from_rest<P, S>(
    zero: P,
    unknowns: impl Fn(&S) -> &P,
    mut solve: impl FnMut(f64, Option<P>) -> Result<S, f64>,
) -> Result<S, f64>
where
    P: Clone + Mul<f64, Output = P>,
    for<'a> &'a P: Sub<&'a P, Output = P> + Add<P, Output = P>,
{
    let mut previous = (0.0, zero.clone());
    let mut best = f64::INFINITY;
    let mut solved: Option<S> = None;
    let reached = continuation(FIRST_STEP, MAX_STEP, MIN_STEP, |lambda, next| {
        let current = solved
            .as_ref()
            .map_or_else(|| zero.clone(), |s| unknowns(s).clone());
        let guess = (lambda > 0.0).then(|| {
            let slope = &current - &previous.1;
            &current + slope * ((next - lambda) / (lambda - previous.0))
        });
        match solve(next, guess) {
            Ok(solution) => {
                previous = (lambda, current);
                solved = Some(solution);
                true
            }
            Err(residual) => {
                best = best.min(residual);
                false
            }
        }
    });
    solved.filter(|_| reached).ok_or(best)
}

#[cfg(test)]
mod tests {
    use super::{continuation, from_rest};

    #[test]
    fn reaches_one_and_refines_steps_where_attempts_fail() {
        let mut tried = Vec::new();
        // Attempts fail across 0.5, unless they start within 0.1 of it.
        let reached = continuation(0.25, 0.5, 1e-3, |lambda, next| {
            tried.push(next);
            !(lambda < 0.5 && next > 0.5 && 0.5 - lambda > 0.1)
        });
        assert!(reached);
        assert_eq!(tried.last(), Some(&1.0));
        assert!(tried.windows(2).any(|w| w[1] < w[0]));
    }

    #[test]
    fn from_rest_extrapolates_the_last_two_solutions() {
        // The problem at lambda is solved by lambda * 3 (as a 1-vector), from any guess within
        // 0.5 of it: the first solve gets no guess, the later ones the line through the last
        // two solutions (from the zero of the trivial problem), which is exact here.
        let mut guesses = Vec::new();
        let solution = from_rest(
            nalgebra::Vector1::new(0.0),
            |s: &nalgebra::Vector1<f64>| s,
            |next, guess| {
                guesses.push((next, guess));
                let exact = nalgebra::Vector1::new(3.0 * next);
                match guess {
                    Some(g) if (g - exact).amax() > 0.5 => Err(1.0),
                    _ => Ok(exact),
                }
            },
        );
        assert_eq!(solution, Ok(nalgebra::Vector1::new(3.0)));
        assert_eq!(guesses[0], (0.125, None));
        for (next, guess) in &guesses[1..] {
            assert!(
                (guess.unwrap()[0] - 3.0 * next).abs() < 1e-12,
                "{guesses:?}"
            );
        }
        // A solver that always fails gives its smallest residual.
        let failed = from_rest(
            nalgebra::Vector1::new(0.0),
            |s| s,
            |next, _| Err(1.0 + next),
        );
        assert_eq!(failed, Err(1.0 + 0.125 / 64.0));
    }

    #[test]
    fn gives_up_below_the_smallest_step() {
        let mut calls = 0;
        assert!(!continuation(0.25, 0.5, 1e-3, |_, _| {
            calls += 1;
            false
        }));
        // Steps 0.25, 0.0625, 0.015625 and 0.0039 fail; the next would be below 1e-3.
        assert_eq!(calls, 4);
    }
}
