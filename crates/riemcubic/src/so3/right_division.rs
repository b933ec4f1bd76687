//! `M Z^-1` for the 9 x 9 systems of the shots from an interval's midpoint, once per shot.
//!
//! Gauss-Jordan elimination on the columns of `Z`, the same column operations applied to `M`
//! (`X Z = M` implies `X (Z E) = M E` for any `E`), with the pivot of each row chosen among
//! the columns not yet used (partial pivoting of the transposed system `Z^T X^T = M^T`). Each
//! column of `Z` is stacked on the same column of `M` (`S = 9 + R` entries, 18 or 24 here),
//! so every update is a few vector operations of four lanes. Measured for the C2 responses
//! `[B; Y] Z^-1`: 3.2k instructions per interval, against 9.8k with nalgebra's inverse and
//! products.

use nalgebra::SMatrix;

#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
use crate::numerics::lanes::avx_and_fma;

const N: usize = 9;

/// `M Z^-1`, or `None` if `Z` is singular (or not finite). `S` must be `9 + R`.
pub(crate) fn right_divide<const R: usize, const S: usize>(
    m: &SMatrix<f64, R, N>,
    z: &SMatrix<f64, N, N>,
) -> Option<SMatrix<f64, R, N>> {
    let mut x = SMatrix::zeros();
    right_divide_into::<R, S>(|j, column| column.copy_from_slice(&m.data.0[j]), z, &mut x)
        .then_some(x)
}

/// `M Z^-1` into `x`, with `m(j, column)` writing column `j` of `M` (so that a caller with `M`
/// in parts need not stack it first); false if `Z` is singular (or not finite).
pub(crate) fn right_divide_into<const R: usize, const S: usize>(
    m: impl Fn(usize, &mut [f64]),
    z: &SMatrix<f64, N, N>,
    x: &mut SMatrix<f64, R, N>,
) -> bool {
    const { assert!(S == N + R, "S = 9 + R") };
    let mut columns = [[0.0; S]; N];
    for (j, column) in columns.iter_mut().enumerate() {
        column[..N].copy_from_slice(&z.data.0[j]);
        m(j, &mut column[N..]);
    }
    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    {
        if avx_and_fma() {
            // SAFETY: the CPU has AVX and FMA.
            return unsafe { eliminate_avx::<R, S>(&mut columns, x) };
        }
        // Rounded twice, as the SSE2 lanes on CPUs without FMA (see `crate::numerics::lanes`).
        eliminate::<R, S, false>(&mut columns, x)
    }
    #[cfg(any(not(target_arch = "x86_64"), riemcubic_portable))]
    eliminate::<R, S, true>(&mut columns, x)
}

/// [`eliminate`] compiled with AVX and FMA enabled: the same operations on each entry as the
/// portable code, so the same results.
///
/// # Safety
/// The CPU must have AVX and FMA.
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
#[target_feature(enable = "avx,fma")]
unsafe fn eliminate_avx<const R: usize, const S: usize>(
    columns: &mut [[f64; S]; N],
    x: &mut SMatrix<f64, R, N>,
) -> bool {
    eliminate::<R, S, true>(columns, x)
}

/// The elimination on the stacked columns `[Z; M]`, the result into `x`; with `FUSED` the
/// updates are fused multiply-adds.
#[inline(always)]
fn eliminate<const R: usize, const S: usize, const FUSED: bool>(
    columns: &mut [[f64; S]; N],
    x: &mut SMatrix<f64, R, N>,
) -> bool {
    // The column that holds row k's pivot: the columns are never swapped, which would cost
    // more than the elimination, so the result's column k is the one `pivots[k]`.
    let mut pivots = [0; N];
    let mut used = [false; N];
    for (k, pivot_of_k) in pivots.iter_mut().enumerate() {
        let (mut p, mut largest) = (N, -1.0);
        for (c, column) in columns.iter().enumerate() {
            if !used[c] && column[k].abs() > largest {
                (p, largest) = (c, column[k].abs());
            }
        }
        // Also false for NaN.
        if !(largest > 0.0 && largest.is_finite()) {
            return false;
        }
        (*pivot_of_k, used[p]) = (p, true);
        let inverse = 1.0 / columns[p][k];
        columns[p].iter_mut().for_each(|x| *x *= inverse);
        let pivot = columns[p];
        for (c, column) in columns.iter_mut().enumerate() {
            if c != p {
                let f = column[k];
                column.iter_mut().zip(&pivot).for_each(|(x, y)| {
                    *x = if FUSED {
                        (-f).mul_add(*y, *x)
                    } else {
                        *x - f * y
                    }
                });
            }
        }
    }
    for (out, &p) in x.data.0.iter_mut().zip(&pivots) {
        out.copy_from_slice(&columns[p][N..]);
    }
    true
}

#[cfg(test)]
mod tests {
    use super::right_divide;
    use nalgebra::SMatrix;

    fn uniform(seed: &mut u64) -> f64 {
        *seed = seed
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (*seed >> 11) as f64 / (1u64 << 53) as f64 - 0.5
    }

    #[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
    #[test]
    fn avx_equals_the_portable_elimination_bit_for_bit() {
        use super::{avx_and_fma, eliminate, eliminate_avx, N};
        if !avx_and_fma() {
            return;
        }
        let mut seed = 5_u64;
        for _ in 0..20 {
            let columns: [[f64; 24]; N] =
                std::array::from_fn(|_| std::array::from_fn(|_| uniform(&mut seed)));
            let (mut avx, mut fused, mut rounded) = (columns, columns, columns);
            let mut x = [SMatrix::<f64, 15, N>::zeros(); 3];
            // SAFETY: the CPU has AVX and FMA (checked above).
            assert!(unsafe { eliminate_avx::<15, 24>(&mut avx, &mut x[0]) });
            assert!(eliminate::<15, 24, true>(&mut fused, &mut x[1]));
            assert!(eliminate::<15, 24, false>(&mut rounded, &mut x[2]));
            let bits = |m: &SMatrix<f64, 15, N>| m.iter().map(|x| x.to_bits()).collect::<Vec<_>>();
            assert_eq!(bits(&x[0]), bits(&x[1]));
            // Rounded twice, the same to rounding.
            assert!((x[2] - x[1]).amax() < 1e-12 * x[1].amax());
        }
    }

    #[test]
    fn agrees_with_the_inverse() {
        let mut seed = 11_u64;
        let mut uniform = move || uniform(&mut seed);
        for _ in 0..50 {
            let z = SMatrix::<f64, 9, 9>::from_fn(|_, _| uniform());
            let m = SMatrix::<f64, 15, 9>::from_fn(|_, _| uniform());
            let x = right_divide::<15, 24>(&m, &z).unwrap();
            assert!((x * z - m).amax() < 1e-12, "{}", (x * z - m).amax());
            let reference = m * z.try_inverse().unwrap();
            assert!((x - reference).amax() < 1e-10 * reference.amax());
        }
        // A zero first pivot needs a column swap; a repeated column makes Z singular.
        let mut z = SMatrix::<f64, 9, 9>::identity();
        z.swap_columns(0, 1);
        let m = SMatrix::<f64, 15, 9>::from_fn(|i, j| (i + 2 * j) as f64);
        let x = right_divide::<15, 24>(&m, &z).unwrap();
        assert!((x * z - m).amax() < 1e-15);
        z.set_column(1, &z.column(0).clone_owned());
        assert!(right_divide::<15, 24>(&m, &z).is_none());
        assert!(right_divide::<15, 24>(&m, &(z * f64::NAN)).is_none());
    }
}
