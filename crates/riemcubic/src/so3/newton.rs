//! Newton's method for the shooting formulations of the Hermite problem ([`crate::so3::hermite`]
//! from the interval's start, [`crate::so3::midpoint`] from its midpoint): damped iterations with
//! shots that carry their Jacobian, then a polish of accurate flows with the last Jacobian.

use std::ops::{Add, Mul};

/// Shots tried along a Newton step before giving up: halving down to this fraction.
const MIN_DAMPING: f64 = 1.0 / 1024.0;
const MAX_ITERATIONS: usize = 40;
/// Accurate iterations with the rough Jacobian (each gains four to eight digits).
const POLISH_ITERATIONS: usize = 3;

/// Damped Newton from `p` until `norm` of the shot is below `target`, with `shoot` the shot at
/// a point and `step` its Newton step. Returns the last point and shot and whether the target
/// was reached; `Err` carries the residual when no step can be taken from the first shot.
pub(crate) fn damped<P, S>(
    mut p: P,
    target: f64,
    shoot: impl Fn(&P) -> Option<S>,
    norm: impl Fn(&S) -> f64,
    step: impl Fn(&S) -> Option<P>,
) -> Result<(P, S, bool), f64>
where
    P: Copy + Add<Output = P> + Mul<f64, Output = P>,
{
    let mut shot = shoot(&p).ok_or(f64::INFINITY)?;
    for _ in 0..MAX_ITERATIONS {
        let current = norm(&shot);
        if current <= target {
            return Ok((p, shot, true));
        }
        let step = step(&shot).ok_or(current)?;
        let mut damping = 1.0;
        loop {
            let trial = p + step * damping;
            if let Some(next) = shoot(&trial) {
                if norm(&next) < current {
                    p = trial;
                    shot = next;
                    break;
                }
            }
            damping *= 0.5;
            if damping < MIN_DAMPING {
                return Ok((p, shot, false));
            }
        }
    }
    Ok((p, shot, false))
}

/// The polish after the rough phase ended at `p`: the `blind` step from the last rough shot
/// (taken before any accurate flow), then accurate flows, each corrected by `step` (with the
/// rough Jacobian), while the residual falls, until it is below `target`. `accurate(p, last)`
/// is the accurate flow at `p`, `last` saying whether it probably ends the iteration. Returns
/// the point and its flow, converged or not; `Err` if no accurate flow could be taken.
pub(crate) fn polish<P, F>(
    mut p: P,
    blind: Option<P>,
    target: f64,
    accurate: impl Fn(&P, bool) -> Option<F>,
    norm: impl Fn(&F) -> f64,
    step: impl Fn(&F) -> Option<P>,
) -> Result<(P, F), f64>
where
    P: Copy + Add<Output = P>,
{
    let blind = blind.and_then(|step| Some((step, accurate(&(p + step), false)?)));
    let mut current = match blind {
        Some((step, next)) => {
            p = p + step;
            next
        }
        None => accurate(&p, false).ok_or(f64::INFINITY)?,
    };
    for _ in 0..POLISH_ITERATIONS {
        let residual = norm(&current);
        if residual <= target {
            break;
        }
        let Some(step) = step(&current) else {
            break;
        };
        match accurate(&(p + step), true) {
            Some(next) if norm(&next) < residual => {
                p = p + step;
                current = next;
            }
            _ => break,
        }
    }
    Ok((p, current))
}
