//! The variational equations of the reduced equation and the rotation, carried across each
//! Taylor step beside the flow: the derivatives of the state with respect to the parameters of
//! a shot, in chunks of parameters one lane each.

use super::*;

/// Derivatives of the state with respect to `D` parameters, one column each: `dw`, `da` for `W`
/// and `W'`, and `xi`, the body-frame perturbation of the rotation (`x -> x exp(hat(xi))`).
#[derive(Clone, Copy, Debug)]
pub(crate) struct Variation<const D: usize> {
    pub dw: SMatrix<f64, 3, D>,
    pub da: SMatrix<f64, 3, D>,
    pub xi: SMatrix<f64, 3, D>,
}

/// One step of a variation: the expansion `e` of the step, its length `h`, the derivative
/// `dc` of the constant `C` with respect to the parameters, the truncation tolerance, and
/// whether the same expansion also takes a step of `-h` (from an interval's midpoint).
pub(super) struct Step<'a, const D: usize> {
    pub(super) e: &'a Expansion,
    pub(super) h: f64,
    pub(super) dc: &'a SMatrix<f64, 3, D>,
    pub(super) tolerance: f64,
    pub(super) both_ways: bool,
}

impl<const D: usize> Variation<D> {
    /// Carries the variation across one step.
    ///
    /// The variational equations are `dW'' = dW' x W + W' x dW + dC` and `xi' = xi x W + dW`;
    /// their series stops once two successive terms fall below the variation tolerance.
    ///
    /// On x86-64 CPUs with AVX and FMA in chunks of four parameters, else of two: the same
    /// arithmetic on each parameter either way (see [`crate::numerics::lanes`]). With [`Step::both_ways`] the series
    /// is also summed at `-h`, the second result.
    pub(super) fn advance(&self, step: &Step<D>, work: &mut VariationWork) -> (Self, Option<Self>) {
        #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
        if avx_and_fma() {
            // SAFETY: the CPU has AVX and FMA.
            return unsafe { self.advance_avx(step, work) };
        }
        self.advance_in::<F64x2>(step, work)
    }

    /// [`Self::advance`] compiled with AVX and FMA enabled, in chunks of four.
    ///
    /// # Safety
    /// The CPU must have AVX and FMA.
    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    #[target_feature(enable = "avx,fma")]
    pub(super) unsafe fn advance_avx(
        &self,
        step: &Step<D>,
        work: &mut VariationWork,
    ) -> (Self, Option<Self>) {
        self.advance_in::<F64x4>(step, work)
    }

    /// [`Self::advance`] in chunks of `V`.
    #[inline(always)]
    pub(super) fn advance_in<V: Lanes>(
        &self,
        step: &Step<D>,
        work: &mut VariationWork,
    ) -> (Self, Option<Self>) {
        let Step {
            e,
            h,
            dc,
            tolerance,
            both_ways,
        } = *step;
        // Chunks of parameters handled (the parameters past D stay zero).
        let chunks = D.div_ceil(PARAMETER_LANES * V::PAIRS);
        assert!(
            chunks * V::PAIRS <= PARAMETER_PAIRS,
            "room for the parameters"
        );
        // Coefficients of W and of W' (a[m] = (m + 1) w[m + 1]), repeated across the lanes
        // where they are used: a broadcast from memory costs no more than a load, and splatting
        // every order up front wrote about 4 kB per step.
        let w = &e.w;
        let mut a = [Vector3::zeros(); ORDER];
        for (m, a) in a.iter_mut().enumerate().take(e.order) {
            *a = w[m + 1] * (m + 1) as f64;
        }
        // Every coefficient is written before it is read, so the workspace needs no clearing.
        let VariationWork { dw, da, xi } = work;
        let mut dc_columns = [[[0.0; PARAMETER_LANES]; PARAMETER_PAIRS]; 3];
        to_columns(dc, &mut dc_columns);
        to_columns(&self.dw, &mut dw[0]);
        to_columns(&self.da, &mut dw[1]);
        da[0] = dw[1];
        to_columns(&self.xi, &mut xi[0]);
        let scale = [&dw[0], &dw[1], &xi[0], &dc_columns]
            .iter()
            .fold(1.0_f64, |scale, m| scale.max(max_abs::<V>(m, chunks)));
        // Orders of the series of dW and xi actually summed.
        let (mut order_w, mut order_xi) = (e.order, e.order);
        let mut small_terms = 0;
        let mut power = 1.0;
        for k in 0..e.order {
            // xi' = dW - W x xi.
            let (known, next) = xi.split_at_mut(k + 1);
            for at in 0..chunks {
                let mut sum = chunk::<V>(&dw[k], at);
                for (v, xi_j) in w[..=k].iter().rev().zip(known.iter()) {
                    let (v, m) = (splat_vector::<V>(v), chunk::<V>(xi_j, at));
                    sum[0] = v[2].mul_add(m[1], v[1].neg_mul_add(m[2], sum[0]));
                    sum[1] = v[0].mul_add(m[2], v[2].neg_mul_add(m[0], sum[1]));
                    sum[2] = v[1].mul_add(m[0], v[0].neg_mul_add(m[1], sum[2]));
                }
                // By the reciprocal, off the chain from order to order (see `next_orders`).
                let factor = V::splat(1.0 / (k + 1) as f64);
                store(&mut next[0], at, sum.map(|x| x * factor));
            }
            if k + 2 > e.order {
                continue;
            }
            // dW'' = dW' x W + W' x dW + dC = W' x dW - W x dW' + dC.
            let factor = V::splat(1.0 / ((k + 1) * (k + 2)) as f64);
            let order = V::splat((k + 2) as f64);
            let (known_w, next_w) = dw.split_at_mut(k + 2);
            let (known_a, next_a) = da.split_at_mut(k + 1);
            for at in 0..chunks {
                let mut sum = if k == 0 {
                    chunk::<V>(&dc_columns, at)
                } else {
                    [V::zero(); 3]
                };
                // Terms j = 0..=k: a[j] x dW[k - j] - W[k - j] x dW'[j].
                let terms = a[..=k]
                    .iter()
                    .zip(known_a.iter())
                    .zip(w[..=k].iter().rev().zip(known_w[..=k].iter().rev()));
                for ((u, d), (v, x)) in terms {
                    let (u, v) = (splat_vector::<V>(u), splat_vector::<V>(v));
                    let (x, d) = (chunk::<V>(x, at), chunk::<V>(d, at));
                    sum[0] = v[2].mul_add(
                        d[1],
                        v[1].neg_mul_add(d[2], u[2].neg_mul_add(x[1], u[1].mul_add(x[2], sum[0]))),
                    );
                    sum[1] = v[0].mul_add(
                        d[2],
                        v[2].neg_mul_add(d[0], u[0].neg_mul_add(x[2], u[2].mul_add(x[0], sum[1]))),
                    );
                    sum[2] = v[1].mul_add(
                        d[0],
                        v[0].neg_mul_add(d[1], u[1].neg_mul_add(x[0], u[0].mul_add(x[1], sum[2]))),
                    );
                }
                let next = sum.map(|x| x * factor);
                store(&mut next_w[0], at, next);
                store(&mut next_a[0], at, next.map(|x| x * order));
            }
            power *= h.abs();
            let term = max_abs::<V>(&xi[k + 1], chunks)
                .max(max_abs::<V>(&dw[k + 2], chunks) * h.abs())
                * power;
            small_terms = if term <= tolerance * scale {
                small_terms + 1
            } else {
                0
            };
            if small_terms == 2 {
                (order_w, order_xi) = (k + 2, k + 1);
                break;
            }
        }
        // Horner's rule for dW, dW' and xi at h (and -h).
        let orders = (order_w, order_xi);
        let forward = Self::sum::<V>(work, chunks, orders, h);
        let back = if both_ways {
            Some(Self::sum::<V>(work, chunks, orders, -h))
        } else {
            None
        };
        (forward, back)
    }

    /// The series in `work` (of `dW` and of `xi` to the given orders) summed at `h`.
    ///
    /// A function, not a closure: a closure the compiler leaves out of line would not be
    /// compiled with AVX.
    #[inline(always)]
    pub(super) fn sum<V: Lanes>(
        work: &VariationWork,
        chunks: usize,
        (order_w, order_xi): (usize, usize),
        h: f64,
    ) -> Self {
        let VariationWork { dw, xi, .. } = work;
        let mut out_w = dw[order_w];
        let mut out_a = dw[order_w];
        let step = V::splat(h);
        let highest = V::splat(order_w as f64);
        combine::<V>(&mut out_a, &dw[order_w], chunks, |_, y| y * highest);
        for k in (0..order_w).rev() {
            combine::<V>(&mut out_w, &dw[k], chunks, |x, y| x.mul_add(step, y));
            if k > 0 {
                let order = V::splat(k as f64);
                combine::<V>(&mut out_a, &dw[k], chunks, |x, y| {
                    y.mul_add(order, x * step)
                });
            }
        }
        let mut out_xi = xi[order_xi];
        for k in (0..order_xi).rev() {
            combine::<V>(&mut out_xi, &xi[k], chunks, |x, y| x.mul_add(step, y));
        }
        Self {
            dw: from_columns(&out_w),
            da: from_columns(&out_a),
            xi: from_columns(&out_xi),
        }
    }
}

/// Writes `chunk` into chunk `c` of `m`.
#[inline(always)]
pub(super) fn store<V: Lanes>(m: &mut Columns, c: usize, chunk: Chunk<V>) {
    for (column, values) in m.iter_mut().zip(chunk) {
        values.store_pairs(&mut column[c * V::PAIRS..]);
    }
}

/// Replaces each chunk `x` of the first `chunks` chunks of `m` by `f(x, y)`, `y` the chunk of
/// `other` at the same place.
#[inline(always)]
pub(super) fn combine<V: Lanes>(
    m: &mut Columns,
    other: &Columns,
    chunks: usize,
    f: impl Fn(V, V) -> V,
) {
    for (column, others) in m.iter_mut().zip(other) {
        for c in (0..chunks).map(|c| c * V::PAIRS) {
            f(V::load_pairs(&column[c..]), V::load_pairs(&others[c..]))
                .store_pairs(&mut column[c..]);
        }
    }
}

/// Scratch space for the Taylor coefficients of a variation, reused across steps and flows.
pub(super) struct VariationWork {
    pub(super) dw: [Columns; ORDER + 1],
    pub(super) da: [Columns; ORDER],
    pub(super) xi: [Columns; ORDER + 1],
}

impl VariationWork {
    pub(super) fn zeros() -> Box<Self> {
        Box::new(Self {
            dw: [[[[0.0; PARAMETER_LANES]; PARAMETER_PAIRS]; 3]; ORDER + 1],
            da: [[[[0.0; PARAMETER_LANES]; PARAMETER_PAIRS]; 3]; ORDER],
            xi: [[[[0.0; PARAMETER_LANES]; PARAMETER_PAIRS]; 3]; ORDER + 1],
        })
    }
}

/// [`flow`] carrying a variation along.
pub(crate) fn flow_with_variation<const D: usize>(
    start: &State,
    c: &Vector3<f64>,
    span: f64,
    accuracy: Accuracy,
    variation: Variation<D>,
    dc: &SMatrix<f64, 3, D>,
) -> Option<(State, Variation<D>)> {
    let mut variation = variation;
    let end = with_scratch(&VARIATION_WORK, VariationWork::zeros, |work| {
        flow(start, c, span, accuracy, |e, _, h| {
            let step = Step {
                e,
                h,
                dc,
                tolerance: accuracy.variation_tolerance,
                both_ways: false,
            };
            variation = variation.advance(&step, work).0;
        })
    })?;
    Some((end, variation))
}

/// [`flow_both_ways`] carrying a variation along each way: the states and variations at
/// `-half` and `half`.
pub(crate) fn flow_both_ways_with_variation<const D: usize>(
    mid: &State,
    c: &Vector3<f64>,
    half: f64,
    accuracy: Accuracy,
    variation: Variation<D>,
    dc: &SMatrix<f64, 3, D>,
) -> Option<(State, State, Variation<D>, Variation<D>)> {
    let (mut back_variation, mut forward_variation) = (variation, variation);
    let (back, forward) = with_scratch(&VARIATION_WORK, VariationWork::zeros, |work| {
        flow_both_ways(mid, c, half, accuracy, |e, _, h, both_ways| {
            let step = Step {
                e,
                h,
                dc,
                tolerance: accuracy.variation_tolerance,
                both_ways,
            };
            if both_ways {
                let (forward, back) = variation.advance(&step, work);
                forward_variation = forward;
                back_variation = back.expect("a step both ways sums both ways");
            } else if h > 0.0 {
                forward_variation = forward_variation.advance(&step, work).0;
            } else {
                back_variation = back_variation.advance(&step, work).0;
            }
        })
    })?;
    Some((back, forward, back_variation, forward_variation))
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::so3::taylor::tests::start;

    #[test]
    fn variation_in_avx_equals_variation_in_portable_lanes_bit_for_bit() {
        if !avx_and_fma() {
            return;
        }
        fn check<const D: usize>(seed: f64) {
            let s = start([0.5 * seed, -0.3, 1.2], [2.0, 1.0 * seed, -1.0]);
            let c = Vector3::new(3.0, -2.0 * seed, 0.5);
            let entry = |i: usize, j: usize| ((i * 7 + j * 3) as f64 * seed).sin();
            let v = Variation::<D> {
                dw: SMatrix::from_fn(entry),
                da: SMatrix::from_fn(|i, j| entry(i + 3, j)),
                xi: SMatrix::from_fn(|i, j| entry(i + 6, j)),
            };
            let dc = SMatrix::<f64, 3, D>::from_fn(|i, j| entry(i + 9, j));
            let (mut portable_lanes, mut avx) = (VariationWork::zeros(), VariationWork::zeros());
            let mut steps = 0;
            for accuracy in [ROUGH, ACCURATE] {
                flow(&s, &c, 1.0, accuracy, |e, _, h| {
                    let step = Step {
                        e,
                        h,
                        dc: &dc,
                        tolerance: accuracy.variation_tolerance,
                        both_ways: true,
                    };
                    let (x, x_back) = v.advance_in::<crate::numerics::lanes::portable::F64x2>(
                        &step,
                        &mut portable_lanes,
                    );
                    // SAFETY: the CPU has AVX and FMA (checked above).
                    let (y, y_back) = unsafe { v.advance_avx(&step, &mut avx) };
                    let (x_back, y_back) = (x_back.unwrap(), y_back.unwrap());
                    for (a, b) in [
                        (x.dw, y.dw),
                        (x.da, y.da),
                        (x.xi, y.xi),
                        (x_back.dw, y_back.dw),
                        (x_back.xi, y_back.xi),
                    ] {
                        assert!(a
                            .iter()
                            .zip(b.iter())
                            .all(|(a, b)| a.to_bits() == b.to_bits()));
                    }
                    steps += 1;
                })
                .unwrap();
            }
            assert!(steps >= 2);
        }
        for seed in [1.0, -0.7, 2.5] {
            check::<6>(seed);
            check::<9>(seed);
            check::<3>(seed);
        }
    }

    #[test]
    fn both_ways_variations_match_finite_differences() {
        // From the midpoint, for a span one expansion covers and one it does not.
        for scale in [0.2, 3.0] {
            let mid = start(
                [0.5, -0.3, 1.2].map(|x| x * scale),
                [2.0, 1.0, -1.0].map(|x| x * scale),
            );
            let c = Vector3::new(3.0, -2.0, 0.5) * scale;
            let v = Variation::<9> {
                dw: SMatrix::from_fn(|i, j| f64::from(i == j)),
                da: SMatrix::from_fn(|i, j| f64::from(i + 3 == j)),
                xi: SMatrix::zeros(),
            };
            let dc = SMatrix::<f64, 3, 9>::from_fn(|i, j| f64::from(i + 6 == j));
            let mut steps = 0;
            let (back, forward) =
                flow_both_ways(&mid, &c, 0.5, ACCURATE, |_, _, _, _| steps += 1).unwrap();
            assert!(
                if scale > 1.0 { steps > 1 } else { steps == 1 },
                "{steps} steps"
            );
            let (b, f, vb, vf) =
                flow_both_ways_with_variation(&mid, &c, 0.5, ACCURATE, v, &dc).unwrap();
            assert_eq!((b, f), (back, forward));
            let eps = 1e-6;
            for col in 0..9 {
                let shifted = |sign: f64| {
                    let (mut p, mut cc) = (mid, c);
                    match col / 3 {
                        0 => p.w[col % 3] += sign * eps,
                        1 => p.a[col % 3] += sign * eps,
                        _ => cc[col % 3] += sign * eps,
                    }
                    flow_both_ways(&p, &cc, 0.5, ACCURATE, |_, _, _, _| {}).unwrap()
                };
                let (plus, minus) = (shifted(1.0), shifted(-1.0));
                for (end, plus, minus, var) in [
                    (&back, plus.0, minus.0, &vb),
                    (&forward, plus.1, minus.1, &vf),
                ] {
                    let x = nalgebra::UnitQuaternion::new_normalize(end.q);
                    let log = |y: &State| {
                        crate::so3::log(
                            &(x.inverse() * nalgebra::UnitQuaternion::new_normalize(y.q)),
                        )
                    };
                    let tolerance = 1e-7 * scale * scale;
                    let xi = (log(&plus) - log(&minus)) / (2.0 * eps);
                    assert!(
                        ((plus.w - minus.w) / (2.0 * eps) - var.dw.column(col)).norm() < tolerance
                    );
                    assert!(
                        ((plus.a - minus.a) / (2.0 * eps) - var.da.column(col)).norm() < tolerance
                    );
                    assert!(
                        (xi - var.xi.column(col)).norm() < tolerance,
                        "{xi} {}",
                        var.xi.column(col)
                    );
                }
            }
        }
    }

    #[test]
    fn variation_matches_finite_differences() {
        let s = start([0.5, -0.3, 1.2], [2.0, 1.0, -1.0]);
        let c = Vector3::new(3.0, -2.0, 0.5);
        let mut v = Variation::<9> {
            dw: SMatrix::zeros(),
            da: SMatrix::zeros(),
            xi: SMatrix::zeros(),
        };
        v.dw.fixed_view_mut::<3, 3>(0, 0).fill_with_identity();
        v.da.fixed_view_mut::<3, 3>(0, 3).fill_with_identity();
        let mut dc = SMatrix::<f64, 3, 9>::zeros();
        dc.fixed_view_mut::<3, 3>(0, 6).fill_with_identity();
        let (end, var) = flow_with_variation(&s, &c, 1.0, ACCURATE, v, &dc).unwrap();
        let eps = 1e-6;
        for col in 0..9 {
            let shifted = |sign: f64| {
                let mut p = s;
                let mut cc = c;
                let d = sign * eps;
                match col / 3 {
                    0 => p.w[col % 3] += d,
                    1 => p.a[col % 3] += d,
                    _ => cc[col % 3] += d,
                }
                flow(&p, &cc, 1.0, ACCURATE, |_, _, _| {}).unwrap()
            };
            let (plus, minus) = (shifted(1.0), shifted(-1.0));
            let dw = (plus.w - minus.w) / (2.0 * eps);
            let da = (plus.a - minus.a) / (2.0 * eps);
            // xi from q: x_plus = x exp(xi eps) => xi ~ log(x^-1 x_plus) / eps.
            let x = nalgebra::UnitQuaternion::new_normalize(end.q);
            let xp = nalgebra::UnitQuaternion::new_normalize(plus.q);
            let xm = nalgebra::UnitQuaternion::new_normalize(minus.q);
            let xi = (crate::so3::log(&(x.inverse() * xp)) - crate::so3::log(&(x.inverse() * xm)))
                / (2.0 * eps);
            assert!((dw - var.dw.column(col)).norm() < 1e-7);
            assert!((da - var.da.column(col)).norm() < 1e-7);
            assert!((xi - var.xi.column(col)).norm() < 1e-7);
        }
    }
}
