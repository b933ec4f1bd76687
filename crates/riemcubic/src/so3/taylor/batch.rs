//! [`BATCH`] expansions, or corrections of series, at once, one in each of four lanes
//! ("vertically"): for the flows and the series of the Hermite spline's defect correction and
//! for the series and their corrections in the C2 iteration's accurate sweeps.
//!
//! [`Expansion::expand`](super::Expansion) runs its Cauchy products over the coefficients of
//! one expansion four at a time, summing the lanes at every order, and spends as much again
//! on each order's own work (the sums, the new coefficients, the stopping test). Here each
//! lane is another expansion: the products run one coefficient at a time for all four, with
//! no sums across lanes, and each order's work is shared by the four. Lanes never mix, and
//! each lane stops at its own order, so a lane's coefficients do not depend on the others'.

use std::cell::RefCell;

use nalgebra::{Quaternion, Vector3};

#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
use crate::numerics::lanes::{avx_and_fma, F64x4};
use crate::numerics::lanes::{F64x2x2, Lanes};

use super::{
    flow_both_ways, states_from_parts, step_allowed, truncated, velocity_scale, with_scratch,
    Accuracy, MidpointSeries, State, MIN_ORDER, ORDER,
};

/// Expansions in a batch: the lanes of [`F64x4`] (or of two pairs, [`F64x2x2`]).
pub(crate) const BATCH: usize = 4;

/// The coefficients of a batch, each entry the four lanes' values: `q` as `(w, x, y, z)`, `W`,
/// and `W'` (`a[m] = (m + 1) w[m + 1]`). Every entry is written before any result kept reads
/// it (a lane past its own order may read what an earlier batch left, into results never
/// read), so the workspace is reused without clearing.
struct Coefficients {
    q: [[[f64; BATCH]; 4]; ORDER + 1],
    w: [[[f64; BATCH]; 3]; ORDER + 1],
    a: [[[f64; BATCH]; 3]; ORDER],
}

impl Coefficients {
    fn zeros() -> Box<Self> {
        Box::new(Self {
            q: [[[0.0; BATCH]; 4]; ORDER + 1],
            w: [[[0.0; BATCH]; 3]; ORDER + 1],
            a: [[[0.0; BATCH]; 3]; ORDER],
        })
    }

    /// Lane `lane`'s coefficient `m` of the rotation and of `W`.
    fn of(&self, lane: usize, m: usize) -> (Quaternion<f64>, Vector3<f64>) {
        let (q, w) = (&self.q[m], &self.w[m]);
        (
            Quaternion::new(q[0][lane], q[1][lane], q[2][lane], q[3][lane]),
            Vector3::new(w[0][lane], w[1][lane], w[2][lane]),
        )
    }
}

/// The series and their variations for [`correct`].
struct Corrections {
    series: Coefficients,
    variation: Coefficients,
}

impl Corrections {
    fn zeros() -> Box<Self> {
        Box::new(Self {
            series: *Coefficients::zeros(),
            variation: *Coefficients::zeros(),
        })
    }
}

thread_local! {
    static COEFFICIENTS: RefCell<Box<Coefficients>> = RefCell::new(Coefficients::zeros());
    static CORRECTIONS: RefCell<Box<Corrections>> = RefCell::new(Corrections::zeros());
}

/// Where each lane of a batch stopped: its order, and the step that order allows (at most the
/// target, as [`Expansion::expand`](super::Expansion) returns).
struct Stops {
    order: [usize; BATCH],
    step: [f64; BATCH],
    /// Each lane's velocity scale, which the stopping test measures `W` by.
    velocity_scale: [f64; BATCH],
}

/// The four lanes of `v`.
#[inline(always)]
fn lanes<V: Lanes>(v: V) -> [f64; BATCH] {
    let mut pairs = [[0.0; 2]; 2];
    v.store_pairs(&mut pairs);
    [pairs[0][0], pairs[0][1], pairs[1][0], pairs[1][1]]
}

/// `v` from its four lanes.
#[inline(always)]
fn from_lanes<V: Lanes>(v: &[f64; BATCH]) -> V {
    V::load(v)
}

/// Expands the solutions through `starts` with constants `c` (one in each lane; those not
/// `live` are computed but never stop the batch) to the lowest order that covers a step of
/// `target` within the tolerance, as [`Expansion::expand`](super::Expansion) does for each.
fn expand<V: Lanes>(
    e: &mut Coefficients,
    starts: &[State; BATCH],
    c: &[Vector3<f64>; BATCH],
    live: [bool; BATCH],
    target: f64,
    accuracy: Accuracy,
) -> Stops {
    const { assert!(V::PAIRS * 2 == BATCH, "a lane for each expansion") };
    let tolerance = accuracy.tolerance;
    let scales: [f64; BATCH] = std::array::from_fn(|l| velocity_scale(&starts[l], &c[l]));
    let inverse_scale = from_lanes::<V>(&scales.map(|s| 1.0 / s));
    for i in 0..4 {
        e.q[0][i] = std::array::from_fn(|l| starts[l].q.coords[(i + 3) % 4]);
    }
    for i in 0..3 {
        e.w[0][i] = std::array::from_fn(|l| starts[l].w[i]);
        e.w[1][i] = std::array::from_fn(|l| starts[l].a[i]);
        e.a[0][i] = e.w[1][i];
    }
    let c: [[f64; BATCH]; 3] = [0, 1, 2].map(|i| std::array::from_fn(|l| c[l][i]));
    let c: [V; 3] = load(&c);
    let mut stops = Stops {
        order: live.map(|live| if live { 0 } else { usize::MAX }),
        step: [target; BATCH],
        velocity_scale: scales,
    };
    // target^(order - 1) and target^order.
    let mut powers = (1.0, 1.0);
    for k in 0..accuracy.max_order {
        let sums = products::<V>(e, k);
        next_orders(e, k, sums, &c);
        let order = k + 1;
        powers = (powers.1, powers.1 * target);
        if order < MIN_ORDER {
            continue;
        }
        let (last, before) = (
            sizes(e, order, inverse_scale),
            sizes(e, order - 1, inverse_scale),
        );
        for l in 0..BATCH {
            if stops.order[l] == 0 && truncated((before[l], last[l]), powers, tolerance) {
                stops.order[l] = order;
            }
        }
        if order == accuracy.max_order {
            for l in 0..BATCH {
                if stops.order[l] == 0 {
                    stops.order[l] = order;
                    let sizes = (before[l], last[l]);
                    stops.step[l] = step_allowed(order, sizes, tolerance).min(target);
                }
            }
        }
        if stops.order.iter().all(|&o| o != 0) {
            break;
        }
    }
    stops
}

/// The coefficients `q[k + 1]` and (up to [`ORDER`]) `w[k + 2]`, `a[k + 1]` from the sums
/// `(dq, dda)` of the products at order `k`, of `q' = q (0, W) / 2` and `W'' = W' x W + C`.
#[inline(always)]
fn next_orders<V: Lanes>(e: &mut Coefficients, k: usize, (dq, dda): ([V; 4], [V; 3]), c: &[V; 3]) {
    let half = V::splat(0.5 / (k + 1) as f64);
    for (i, dq) in dq.iter().enumerate() {
        e.q[k + 1][i] = lanes(*dq * half);
    }
    if k + 2 <= ORDER {
        let scale = V::splat(1.0 / ((k + 1) * (k + 2)) as f64);
        let weight = V::splat((k + 2) as f64);
        for i in 0..3 {
            let ddw = if k == 0 { dda[i] + c[i] } else { dda[i] };
            let w = ddw * scale;
            e.w[k + 2][i] = lanes(w);
            e.a[k + 1][i] = lanes(w * weight);
        }
    }
}

/// At order `k`, in each lane: `sum_j q[j] (0, w[k - j])` as `(w, x, y, z)` and
/// `sum_j a[j] x w[k - j]`, in one pass over `j`. (No closures here or below: they would not
/// inherit the AVX of [`expand_avx`], and the lanes' operations would not inline.)
#[inline(always)]
fn products<V: Lanes>(e: &Coefficients, k: usize) -> ([V; 4], [V; 3]) {
    // Lets the compiler drop the bounds checks below.
    assert!(k < ORDER);
    let mut sums = ([V::zero(); 4], [V::zero(); 3]);
    for j in 0..=k {
        add_terms(e, e, j, k, &mut sums);
    }
    sums.0[0] = V::zero() - sums.0[0];
    sums
}

/// Adds the terms `j` of order `k` of the products to `sums`: `q[j] (0, w[k - j])`, with
/// `(s, v) (0, w) = (-v.w, s w + v x w)` (the first entry negated later), and
/// `a[j] x w[k - j]`, with `q` and `a` from `left` and `w` from `right`.
#[inline(always)]
fn add_terms<V: Lanes>(
    left: &Coefficients,
    right: &Coefficients,
    j: usize,
    k: usize,
    (q, a): &mut ([V; 4], [V; 3]),
) {
    let c = &left.q[j];
    let [s, x, y, z]: [V; 4] = [
        from_lanes(&c[0]),
        from_lanes(&c[1]),
        from_lanes(&c[2]),
        from_lanes(&c[3]),
    ];
    let [wx, wy, wz] = load::<V>(&right.w[k - j]);
    q[0] = z.mul_add(wz, y.mul_add(wy, x.mul_add(wx, q[0])));
    q[1] = z.neg_mul_add(wy, y.mul_add(wz, s.mul_add(wx, q[1])));
    q[2] = x.neg_mul_add(wz, z.mul_add(wx, s.mul_add(wy, q[2])));
    q[3] = y.neg_mul_add(wx, x.mul_add(wy, s.mul_add(wz, q[3])));
    let [ax, ay, az] = load::<V>(&left.a[j]);
    a[0] = az.neg_mul_add(wy, ay.mul_add(wz, a[0]));
    a[1] = ax.neg_mul_add(wz, az.mul_add(wx, a[1]));
    a[2] = ay.neg_mul_add(wx, ax.mul_add(wy, a[2]));
}

/// The three lanes' vectors of `v`.
#[inline(always)]
fn load<V: Lanes>(v: &[[f64; BATCH]; 3]) -> [V; 3] {
    [from_lanes(&v[0]), from_lanes(&v[1]), from_lanes(&v[2])]
}

/// The largest entry of each lane's coefficients `m` ([`super::coefficient_size`]), `W`'s times
/// `inverse_scale`; NaN entries are passed over.
#[inline(always)]
fn sizes<V: Lanes>(e: &Coefficients, m: usize, inverse_scale: V) -> [f64; BATCH] {
    let mut size = V::zero();
    for q in &e.q[m] {
        size = size.larger(from_lanes::<V>(q).abs());
    }
    for w in &e.w[m] {
        size = size.larger(from_lanes::<V>(w).abs() * inverse_scale);
    }
    lanes(size)
}

/// [`expand`] in `F64x4` lanes where the CPU has AVX and FMA, else in [`F64x2x2`]: the same
/// arithmetic either way (see [`crate::numerics::lanes`]).
fn expand_here(
    e: &mut Coefficients,
    starts: &[State; BATCH],
    c: &[Vector3<f64>; BATCH],
    live: [bool; BATCH],
    target: f64,
    accuracy: Accuracy,
) -> Stops {
    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    if avx_and_fma() {
        // SAFETY: the CPU has AVX and FMA.
        return unsafe { expand_avx(e, starts, c, live, target, accuracy) };
    }
    expand::<F64x2x2>(e, starts, c, live, target, accuracy)
}

/// [`expand`] compiled with AVX and FMA enabled.
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
#[target_feature(enable = "avx,fma")]
unsafe fn expand_avx(
    e: &mut Coefficients,
    starts: &[State; BATCH],
    c: &[Vector3<f64>; BATCH],
    live: [bool; BATCH],
    target: f64,
    accuracy: Accuracy,
) -> Stops {
    expand::<F64x4>(e, starts, c, live, target, accuracy)
}

/// [`flow_both_ways`] over `[-1/2, 1/2]` from each `live` lane's midpoint state `mids` with
/// constant `c`: the states at both ends, `None` where the flow fails. A lane that one
/// expansion does not cover is flown on its own.
pub(crate) fn flows_both_ways(
    mids: &[State; BATCH],
    c: &[Vector3<f64>; BATCH],
    live: [bool; BATCH],
    accuracy: Accuracy,
) -> [Option<(State, State)>; BATCH] {
    let ends: [Option<Option<(State, State)>>; BATCH] =
        with_scratch(&COEFFICIENTS, Coefficients::zeros, |e| {
            let stops = expand_here(e, mids, c, live, 0.5, accuracy.whole());
            let covered: [bool; BATCH] = std::array::from_fn(|l| {
                let step = stops.step[l];
                live[l] && step.is_finite() && step >= 0.5
            });
            let parts = states_here(e, &stops.order, covered, 0.5);
            std::array::from_fn(|l| {
                let step = stops.step[l];
                if !(live[l] && step.is_finite() && step > 0.0) {
                    None
                } else if covered[l] {
                    Some(Some(states_from_parts(parts.0[l], parts.1[l], 0.5)))
                } else {
                    Some(None)
                }
            })
        });
    std::array::from_fn(|l| match ends[l] {
        Some(Some(ends)) => Some(ends),
        Some(None) => flow_both_ways(&mids[l], &c[l], 0.5, accuracy, |_, _, _, _| {}),
        None => None,
    })
}

/// Each lane's sums for [`states_from_parts`] at `-h` and `h`.
type Parts = (
    [[Quaternion<f64>; 2]; BATCH],
    [[[Vector3<f64>; 2]; 2]; BATCH],
);

/// The sums of the even and the odd powers of each `used` lane's series up to its `order`,
/// for [`states_from_parts`], as [`super::states_both_ways`] sums them for one series (the
/// same operations in the same order, lane by lane): the coefficients past a lane's order are
/// zeroed first, so that the lanes can run from the highest order together.
fn states<V: Lanes>(
    e: &mut Coefficients,
    order: &[usize; BATCH],
    used: [bool; BATCH],
    h: f64,
) -> Parts {
    let top = (0..BATCH)
        .filter(|&l| used[l])
        .map(|l| order[l])
        .max()
        .unwrap_or(0);
    for l in 0..BATCH {
        for m in order[l].min(top) + 1..=top {
            for q in &mut e.q[m] {
                q[l] = 0.0;
            }
            for w in &mut e.w[m] {
                w[l] = 0.0;
            }
        }
    }
    let h2 = V::splat(h * h);
    let mut q = [[V::zero(); 4]; 2];
    let mut w = [[V::zero(); 3]; 2];
    let mut a = [[V::zero(); 3]; 2];
    let mut m = top + 1;
    while m > 0 {
        m -= 1;
        // W' = sum of m w_m s^(m-1): odd m give the even powers of s.
        let (parity, weight) = (m % 2, V::splat(m as f64));
        for (sum, c) in q[parity].iter_mut().zip(&e.q[m]) {
            *sum = sum.mul_add(h2, from_lanes(c));
        }
        for i in 0..3 {
            let c: V = from_lanes(&e.w[m][i]);
            w[parity][i] = w[parity][i].mul_add(h2, c);
            if m > 0 {
                a[1 - parity][i] = a[1 - parity][i].mul_add(h2, c * weight);
            }
        }
    }
    // Into each lane's values, without closures (see `products`).
    let (mut q_lanes, mut w_lanes, mut a_lanes) = (
        [[[0.0; BATCH]; 4]; 2],
        [[[0.0; BATCH]; 3]; 2],
        [[[0.0; BATCH]; 3]; 2],
    );
    for p in 0..2 {
        for i in 0..4 {
            q_lanes[p][i] = lanes(q[p][i]);
        }
        for i in 0..3 {
            w_lanes[p][i] = lanes(w[p][i]);
            a_lanes[p][i] = lanes(a[p][i]);
        }
    }
    let (q, w, a) = (q_lanes, w_lanes, a_lanes);
    let quaternion =
        |p: usize, l: usize| Quaternion::new(q[p][0][l], q[p][1][l], q[p][2][l], q[p][3][l]);
    let vector = |v: &[[[f64; BATCH]; 3]; 2], p: usize, l: usize| {
        Vector3::new(v[p][0][l], v[p][1][l], v[p][2][l])
    };
    (
        std::array::from_fn(|l| [quaternion(0, l), quaternion(1, l)]),
        std::array::from_fn(|l| {
            [
                [vector(&w, 0, l), vector(&w, 1, l)],
                [vector(&a, 0, l), vector(&a, 1, l)],
            ]
        }),
    )
}

/// [`states`] in `F64x4` lanes where the CPU has AVX and FMA, else in [`F64x2x2`].
fn states_here(e: &mut Coefficients, order: &[usize; BATCH], used: [bool; BATCH], h: f64) -> Parts {
    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    if avx_and_fma() {
        // SAFETY: the CPU has AVX and FMA.
        return unsafe { states_avx(e, order, used, h) };
    }
    states::<F64x2x2>(e, order, used, h)
}

/// [`states`] compiled with AVX and FMA enabled.
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
#[target_feature(enable = "avx,fma")]
unsafe fn states_avx(
    e: &mut Coefficients,
    order: &[usize; BATCH],
    used: [bool; BATCH],
    h: f64,
) -> Parts {
    states::<F64x4>(e, order, used, h)
}

/// [`MidpointSeries::expanded`] of each `live` lane's midpoint state `mids` with constant `c`;
/// `None` where one step does not cover both halves.
pub(crate) fn series(
    mids: &[State; BATCH],
    c: &[Vector3<f64>; BATCH],
    live: [bool; BATCH],
    accuracy: Accuracy,
) -> [Option<Box<MidpointSeries>>; BATCH] {
    with_scratch(&COEFFICIENTS, Coefficients::zeros, |e| {
        let stops = expand_here(e, mids, c, live, 0.5, accuracy.whole());
        std::array::from_fn(|l| {
            (live[l] && stops.step[l] >= 0.5).then(|| {
                // Zeros past the lane's order (never read).
                let mut series = Box::new(MidpointSeries {
                    order: stops.order[l],
                    q: [Quaternion::new(0.0, 0.0, 0.0, 0.0); ORDER + 1],
                    w: [Vector3::zeros(); ORDER + 1],
                    velocity_scale: stops.velocity_scale[l],
                    tolerance: accuracy.tolerance,
                });
                for m in 0..=series.order {
                    (series.q[m], series.w[m]) = e.of(l, m);
                }
                series
            })
        })
    })
}

/// [`MidpointSeries::correct`] of each series given, by the change `(dW, dW', dC)` of its
/// midpoint state, side by side: the variations' recursions in the lanes, each lane stopping
/// at its own order. (The second-order terms are not kept: the C2 iteration bounds its
/// corrections otherwise.)
pub(crate) fn correct(
    mut series: [Option<&mut MidpointSeries>; BATCH],
    change: &[[Vector3<f64>; 3]; BATCH],
) {
    with_scratch(&CORRECTIONS, Corrections::zeros, |work| {
        let last = correct_here(work, &series, change);
        for (l, series) in series.iter_mut().enumerate() {
            let Some(series) = series.as_deref_mut() else {
                continue;
            };
            // The variation's coefficients up to its last order (and `W`'s one beyond).
            for m in 0..=last[l] {
                series.q[m] += work.variation.of(l, m).0;
            }
            for m in 0..(last[l] + 2).min(series.order + 1) {
                series.w[m] += work.variation.of(l, m).1;
            }
        }
    })
}

/// The variations of [`correct`] into `work`; each lane's last order.
fn correct_in<V: Lanes>(
    work: &mut Corrections,
    series: &[Option<&mut MidpointSeries>; BATCH],
    change: &[[Vector3<f64>; 3]; BATCH],
) -> [usize; BATCH] {
    let Corrections {
        series: s,
        variation: v,
    } = work;
    let top = series.iter().flatten().map(|s| s.order).max().unwrap_or(0);
    for (l, one) in series.iter().enumerate() {
        let Some(one) = one else { continue };
        lay_out(s, one, l, 0);
        // The variation of the rotation at the midpoint is zero.
        for i in 0..4 {
            v.q[0][i][l] = 0.0;
        }
        let [dw, da, _] = &change[l];
        for i in 0..3 {
            (v.w[0][i][l], v.w[1][i][l], v.a[0][i][l]) = (dw[i], da[i], da[i]);
        }
    }
    let dc: [[f64; BATCH]; 3] = [0, 1, 2].map(|i| std::array::from_fn(|l| change[l][2][i]));
    let dc: [V; 3] = load(&dc);
    let inverse_scale =
        std::array::from_fn(|l| series[l].as_ref().map_or(1.0, |s| 1.0 / s.velocity_scale));
    let inverse_scale = from_lanes::<V>(&inverse_scale);
    let mut last = [usize::MAX; BATCH];
    for (l, one) in series.iter().enumerate() {
        if let Some(one) = one {
            last[l] = if one.order == 0 { 0 } else { usize::MAX - 1 };
        }
    }
    // HALF^(order - 1) and HALF^order.
    let mut powers = (1.0, 1.0);
    for k in 0..top {
        if k > 0 {
            for (l, one) in series.iter().enumerate() {
                if let Some(one) = one.as_deref().filter(|_| last[l] == usize::MAX - 1) {
                    lay_out(s, one, l, k);
                }
            }
        }
        let sums = variation_products::<V>(s, v, k);
        next_orders(v, k, sums, &dc);
        let order = k + 1;
        powers = (powers.1, powers.1 * 0.5);
        let (latest, before) = if order >= MIN_ORDER {
            (
                sizes(v, order, inverse_scale),
                sizes(v, order - 1, inverse_scale),
            )
        } else {
            ([f64::INFINITY; BATCH], [f64::INFINITY; BATCH])
        };
        for (l, one) in series.iter().enumerate() {
            let Some(one) = one else { continue };
            if last[l] != usize::MAX - 1 {
                continue;
            }
            if order >= MIN_ORDER && truncated((before[l], latest[l]), powers, one.tolerance)
                || order == one.order
            {
                last[l] = order;
            }
        }
        if last.iter().all(|&o| o != usize::MAX - 1) {
            break;
        }
    }
    last
}

/// Lane `l` of the series `one` laid out in `s` for the products at order `k`, as they are
/// read order by order (the variation usually stops well below the series' order): `q[k]`,
/// `W[k + 1]` and `W'[k]`, and at order 0 also `W[0]`.
fn lay_out(s: &mut Coefficients, one: &MidpointSeries, l: usize, k: usize) {
    let q = &one.q[k];
    for (i, x) in [q.w, q.i, q.j, q.k].into_iter().enumerate() {
        s.q[k][i][l] = x;
    }
    if k == 0 {
        for i in 0..3 {
            s.w[0][i][l] = one.w[0][i];
        }
    }
    if k < one.order {
        for i in 0..3 {
            let w = one.w[k + 1][i];
            s.w[k + 1][i][l] = w;
            s.a[k][i][l] = w * (k + 1) as f64;
        }
    }
}

/// At order `k`, in each lane: `sum_j s.q[j] (0, v.w[k - j]) + v.q[j] (0, s.w[k - j])` and
/// `sum_j s.a[j] x v.w[k - j] + v.a[j] x s.w[k - j]`, the first variations of [`products`].
#[inline(always)]
fn variation_products<V: Lanes>(s: &Coefficients, v: &Coefficients, k: usize) -> ([V; 4], [V; 3]) {
    assert!(k < ORDER);
    let mut sums = ([V::zero(); 4], [V::zero(); 3]);
    for j in 0..=k {
        add_terms(s, v, j, k, &mut sums);
        add_terms(v, s, j, k, &mut sums);
    }
    sums.0[0] = V::zero() - sums.0[0];
    sums
}

/// [`correct_in`] in `F64x4` lanes where the CPU has AVX and FMA, else in [`F64x2x2`].
fn correct_here(
    work: &mut Corrections,
    series: &[Option<&mut MidpointSeries>; BATCH],
    change: &[[Vector3<f64>; 3]; BATCH],
) -> [usize; BATCH] {
    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    if avx_and_fma() {
        // SAFETY: the CPU has AVX and FMA.
        return unsafe { correct_avx(work, series, change) };
    }
    correct_in::<F64x2x2>(work, series, change)
}

/// [`correct_in`] compiled with AVX and FMA enabled.
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
#[target_feature(enable = "avx,fma")]
unsafe fn correct_avx(
    work: &mut Corrections,
    series: &[Option<&mut MidpointSeries>; BATCH],
    change: &[[Vector3<f64>; 3]; BATCH],
) -> [usize; BATCH] {
    correct_in::<F64x4>(work, series, change)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3::taylor::{ACCURATE, FINE, ROUGH};
    use nalgebra::UnitQuaternion;

    /// A midpoint state and constant that one expansion covers, from a fixed sequence.
    pub(super) fn lane(seed: usize) -> (State, Vector3<f64>) {
        let wave = |k: usize| (0.618_033_988_749_895 * (seed * 10 + k) as f64 + 0.3).sin();
        let v = |k: usize| Vector3::new(wave(k), wave(k + 1), wave(k + 2));
        let q = UnitQuaternion::from_scaled_axis(v(0) * 2.0).into_inner();
        (
            State {
                q,
                w: v(3) * 0.7,
                a: v(6) * 0.4,
            },
            v(9) * 0.7,
        )
    }

    pub(super) fn batch_of(seeds: [usize; BATCH]) -> ([State; BATCH], [Vector3<f64>; BATCH]) {
        let lanes = seeds.map(lane);
        (lanes.map(|l| l.0), lanes.map(|l| l.1))
    }

    fn bits(s: &State) -> [u64; 10] {
        let mut b = [0; 10];
        for (b, x) in b.iter_mut().zip(s.q.coords.iter().chain(&s.w).chain(&s.a)) {
            *b = x.to_bits();
        }
        b
    }

    #[test]
    fn each_lane_is_expanded_as_on_its_own() {
        // A lane beside three others, alone (the others not live, which give nothing) and in
        // another place beside others again: the same bits, for the flows of each accuracy and
        // for the series.
        let live = [true; BATCH];
        for first in [0, 4, 8] {
            let seeds = [first, first + 1, first + 2, first + 3];
            let (mids, c) = batch_of(seeds);
            let series_together = series(&mids, &c, live, ACCURATE);
            for accuracy in [ROUGH, FINE, ACCURATE] {
                let together = flows_both_ways(&mids, &c, live, accuracy);
                for l in 0..BATCH {
                    let mut just = [false; BATCH];
                    just[l] = true;
                    let moved = (l + 1) % BATCH;
                    let (mut others, mut other_c) = batch_of([first + 20; BATCH]);
                    (others[moved], other_c[moved]) = (mids[l], c[l]);
                    let alone = flows_both_ways(&mids, &c, just, accuracy);
                    assert!((0..BATCH).all(|m| m == l || alone[m].is_none()));
                    let beside = flows_both_ways(&others, &other_c, live, accuracy);
                    let (back, forward) = together[l].expect("covered");
                    for (ends, at) in [(alone[l], l), (beside[moved], moved)] {
                        let (b, f) = ends.expect("covered");
                        assert_eq!(bits(&b), bits(&back), "lane {l} at {at}");
                        assert_eq!(bits(&f), bits(&forward), "lane {l} at {at}");
                    }
                    if accuracy.tolerance == ACCURATE.tolerance {
                        let [alone, ..] = {
                            let mut s = series(&mids, &c, just, ACCURATE);
                            s.rotate_left(l);
                            s
                        };
                        let alone = alone.expect("covered");
                        let with = series_together[l].as_ref().expect("covered");
                        assert_eq!(alone.order, with.order);
                        for m in 0..=with.order {
                            assert_eq!(alone.q[m], with.q[m], "lane {l}, coefficient {m}");
                            assert_eq!(alone.w[m], with.w[m], "lane {l}, coefficient {m}");
                        }
                    }
                }
            }
        }
    }

    #[test]
    fn batches_agree_with_the_expansion_of_one() {
        // Against `flow_both_ways` and `MidpointSeries::expanded`, which sum their products in
        // another order: the same orders, and the same states and coefficients to rounding.
        let live = [true; BATCH];
        for first in [0, 4, 8, 12] {
            let (mids, c) = batch_of([first, first + 1, first + 2, first + 3]);
            for accuracy in [ROUGH, FINE, ACCURATE] {
                let ends = flows_both_ways(&mids, &c, live, accuracy);
                for l in 0..BATCH {
                    let (back, forward) = ends[l].expect("covered");
                    let one = flow_both_ways(&mids[l], &c[l], 0.5, accuracy, |_, _, _, _| {});
                    let (b, f) = one.expect("covered");
                    for (x, y) in [(back, b), (forward, f)] {
                        let error = (x.q.coords - y.q.coords)
                            .amax()
                            .max((x.w - y.w).amax())
                            .max((x.a - y.a).amax());
                        assert!(error < 1e-14, "lane {l}: {error:e}");
                    }
                }
            }
            let batched = series(&mids, &c, live, ACCURATE);
            for (l, batched) in batched.into_iter().enumerate() {
                let batched = batched.expect("covered");
                // The flow's ends summed in the lanes, from the same coefficients: the bits of
                // the series' own, summed one series at a time.
                let (back, forward) = flows_both_ways(&mids, &c, live, ACCURATE)[l].unwrap();
                let own = batched.ends();
                assert_eq!((bits(&back), bits(&forward)), (bits(&own.0), bits(&own.1)));
                let one = MidpointSeries::expanded(&mids[l], &c[l], ACCURATE).expect("covered");
                assert_eq!(batched.order, one.order, "lane {l}");
                assert_eq!(batched.velocity_scale, one.velocity_scale);
                for m in 0..=one.order {
                    let q = (batched.q[m].coords - one.q[m].coords).amax();
                    let w = (batched.w[m] - one.w[m]).amax();
                    assert!(q.max(w) < 1e-15, "lane {l}, coefficient {m}: {q:e}, {w:e}");
                }
            }
        }
    }

    #[test]
    fn a_lane_one_expansion_does_not_cover_is_flown_alone() {
        // Fast enough that a rough expansion to its highest order falls short of the half
        // interval: flown in steps, as `flow_both_ways` does, beside lanes that one covers.
        let (mut mids, mut c) = batch_of([0, 1, 2, 3]);
        mids[2].w *= 12.0;
        mids[2].a *= 20.0;
        c[2] *= 30.0;
        let mut steps = 0;
        let one = flow_both_ways(&mids[2], &c[2], 0.5, ROUGH, |_, _, _, _| steps += 1);
        assert!(steps > 1, "{steps} steps");
        let ends = flows_both_ways(&mids, &c, [true; BATCH], ROUGH);
        let ((b, f), (back, forward)) = (ends[2].expect("flown"), one.expect("flown"));
        assert_eq!((bits(&b), bits(&f)), (bits(&back), bits(&forward)));
        assert!(series(&mids, &c, [true; BATCH], ACCURATE)[2].is_none());
        assert!(ends.iter().all(Option::is_some));
    }

    #[test]
    fn corrections_side_by_side_agree_with_one_at_a_time() {
        // Against `MidpointSeries::correct` (another summation order): the same corrected
        // coefficients to rounding; a lane left out unchanged.
        let live = [true; BATCH];
        let (mids, c) = batch_of([0, 1, 2, 3]);
        let mut batched = series(&mids, &c, live, ACCURATE).map(|s| s.expect("covered"));
        let mut one = batched.clone();
        let change: [[Vector3<f64>; 3]; BATCH] = std::array::from_fn(|l| {
            let (d, dc) = lane(l + 30);
            [d.w * 1e-6, d.a * 1e-6, dc * 1e-6]
        });
        let original = batched.clone();
        let untouched = batched[2].clone();
        let mut given = batched.each_mut().map(|s| Some(&mut **s));
        given[2] = None;
        correct(given, &change);
        for l in [0, 1, 3] {
            one[l].correct(change[l].each_ref());
            let (b, o) = (&batched[l], &one[l]);
            for m in 0..=o.order {
                let q = (b.q[m].coords - o.q[m].coords).amax();
                let w = (b.w[m] - o.w[m]).amax();
                assert!(q.max(w) < 1e-16, "lane {l}, coefficient {m}: {q:e}, {w:e}");
            }
            let moved = (b.w[2] - original[l].w[2]).amax();
            assert!(moved > 1e-9, "lane {l} corrected: {moved:e}");
        }
        assert_eq!(batched[2].w, untouched.w);
    }

    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    #[test]
    fn avx_lanes_expand_as_portable_lanes_bit_for_bit() {
        // Four lanes of the portable pairs, whose multiply-adds are fused as in AVX with FMA.
        type Portable = F64x2x2<crate::numerics::lanes::portable::F64x2>;
        if !avx_and_fma() {
            return;
        }
        let (mut avx, mut portable) = (Coefficients::zeros(), Coefficients::zeros());
        for first in [0, 4, 8] {
            let (mids, c) = batch_of([first, first + 1, first + 2, first + 3]);
            for accuracy in [ROUGH, ACCURATE] {
                let live = [true; BATCH];
                let p = expand::<Portable>(&mut portable, &mids, &c, live, 0.5, accuracy);
                // SAFETY: the CPU has AVX and FMA (checked above).
                let a = unsafe { expand_avx(&mut avx, &mids, &c, live, 0.5, accuracy) };
                assert_eq!(p.order, a.order);
                assert_eq!(p.step.map(f64::to_bits), a.step.map(f64::to_bits));
                let top = *a.order.iter().max().unwrap();
                for m in 0..=top {
                    for l in 0..BATCH {
                        let (pq, pw) = portable.of(l, m);
                        let (aq, aw) = avx.of(l, m);
                        assert_eq!(pq.coords.map(f64::to_bits), aq.coords.map(f64::to_bits));
                        assert_eq!(pw.map(f64::to_bits), aw.map(f64::to_bits));
                    }
                }
            }
        }
    }
}
