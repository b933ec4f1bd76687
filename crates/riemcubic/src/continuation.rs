//! Continuation in a parameter from 0 to 1: the globalisation every solver here shares.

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

#[cfg(test)]
mod tests {
    use super::continuation;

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
