//! Lane-wise `f64` arithmetic for the Taylor code's hot loops: two lanes in SSE2 registers on
//! x86-64 (part of its baseline, so no run-time dispatch), a plain pair elsewhere; four lanes
//! in AVX registers where the CPU has AVX and FMA, else as two pairs ([`F64x2x2`]).
//!
//! Every operation is one IEEE operation per lane, in the order written, with no mixing of
//! lanes except in the sums of the lanes, whose order is fixed. [`Lanes::mul_add`] rounds once
//! (a fused multiply-add) in the AVX and the portable implementations, so their results are
//! the same on every machine (tested below; build with `RUSTFLAGS="--cfg riemcubic_portable"`
//! to run everything on the portable one). The SSE2 implementation serves only x86-64 CPUs
//! without FMA, where a fused multiply-add in software would cost about ten times the Taylor
//! code's time (measured): it rounds the product first, so its results may differ in the last
//! bits.

#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
pub(crate) use sse2::F64x2;

#[cfg(any(not(target_arch = "x86_64"), riemcubic_portable))]
pub(crate) use portable::F64x2;

#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
pub(crate) use avx::F64x4;

/// Whether this CPU runs the code compiled for AVX and FMA: `F64x4`, and the fused scalar code
/// beside it.
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
#[inline]
pub(crate) fn avx_and_fma() -> bool {
    std::is_x86_feature_detected!("avx") && std::is_x86_feature_detected!("fma")
}

use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Sub, SubAssign};

use nalgebra::Vector3;

/// The three components of `v`, each repeated across the lanes.
#[inline(always)]
pub(crate) fn splat_vector<V: Lanes>(v: &Vector3<f64>) -> [V; 3] {
    [V::splat(v.x), V::splat(v.y), V::splat(v.z)]
}

/// Lane-wise arithmetic on a whole number of pairs of lanes, for code written once for several
/// widths: [`F64x2`] everywhere, and on x86-64 `F64x4` (AVX) where the CPU has it. The lanes
/// never mix, so the width does not change any result.
pub(crate) trait Lanes:
    Copy
    + Add<Output = Self>
    + Sub<Output = Self>
    + Mul<Output = Self>
    + Div<Output = Self>
    + AddAssign
    + SubAssign
{
    /// Pairs of lanes in one value.
    const PAIRS: usize;
    fn zero() -> Self;
    fn splat(x: f64) -> Self;
    /// The first [`Self::PAIRS`] pairs of `pairs`.
    fn load_pairs(pairs: &[[f64; 2]]) -> Self;
    /// Into the first [`Self::PAIRS`] pairs of `pairs`.
    fn store_pairs(self, pairs: &mut [[f64; 2]]);
    /// The lane-wise larger of `self` and `other`, keeping `self` where `other` is NaN.
    fn larger(self, other: Self) -> Self;
    fn abs(self) -> Self;
    /// The largest lane, NaN lanes ignored.
    fn largest(self) -> f64;
    /// The first `2 * PAIRS` values of `values`.
    fn load(values: &[f64]) -> Self;
    /// The sum of the lanes, in an order fixed by the number of lanes: `l0 + l1`, or
    /// `(l0 + l2) + (l1 + l3)`.
    fn total(self) -> f64;
    /// `self * a + b`, rounded once (twice in SSE2, see the module's documentation).
    fn mul_add(self, a: Self, b: Self) -> Self;
    /// `b - self * a`, rounded as [`Self::mul_add`].
    fn neg_mul_add(self, a: Self, b: Self) -> Self;
}

/// [`Lanes`] for a type of two lanes with the same methods of its own.
macro_rules! pair_lanes {
    ($pair:ty) => {
        impl Lanes for $pair {
            const PAIRS: usize = 1;
            #[inline(always)]
            fn zero() -> Self {
                <$pair>::zero()
            }
            #[inline(always)]
            fn splat(x: f64) -> Self {
                <$pair>::splat(x)
            }
            #[inline(always)]
            fn load_pairs(pairs: &[[f64; 2]]) -> Self {
                <$pair>::load(&pairs[0])
            }
            #[inline(always)]
            fn store_pairs(self, pairs: &mut [[f64; 2]]) {
                self.store(&mut pairs[0])
            }
            #[inline(always)]
            fn larger(self, other: Self) -> Self {
                <$pair>::larger(self, other)
            }
            #[inline(always)]
            fn abs(self) -> Self {
                <$pair>::abs(self)
            }
            #[inline(always)]
            fn largest(self) -> f64 {
                let mut both = [0.0; 2];
                self.store(&mut both);
                if both[1] > both[0] {
                    both[1]
                } else {
                    both[0]
                }
            }
            #[inline(always)]
            fn load(values: &[f64]) -> Self {
                <$pair>::load(values[..2].try_into().expect("two values"))
            }
            #[inline(always)]
            fn total(self) -> f64 {
                self.sum()
            }
            #[inline(always)]
            fn mul_add(self, a: Self, b: Self) -> Self {
                <$pair>::mul_add(self, a, b)
            }
            #[inline(always)]
            fn neg_mul_add(self, a: Self, b: Self) -> Self {
                <$pair>::neg_mul_add(self, a, b)
            }
        }
    };
}
pair_lanes!(F64x2);
#[cfg(all(test, target_arch = "x86_64", not(riemcubic_portable)))]
pair_lanes!(portable::F64x2);

/// Four lanes as two pairs ([`F64x2`] unless a test says otherwise): the arithmetic of
/// `F64x4` where AVX and FMA are missing, lane for lane and in the same order, so that code
/// written for four lanes gives the same results as on four.
#[derive(Clone, Copy, Debug)]
pub(crate) struct F64x2x2<P = F64x2> {
    low: P,
    high: P,
}

impl<P: Lanes> Lanes for F64x2x2<P> {
    const PAIRS: usize = 2;
    #[inline(always)]
    fn zero() -> Self {
        Self {
            low: P::zero(),
            high: P::zero(),
        }
    }
    #[inline(always)]
    fn splat(x: f64) -> Self {
        Self {
            low: P::splat(x),
            high: P::splat(x),
        }
    }
    #[inline(always)]
    fn load_pairs(pairs: &[[f64; 2]]) -> Self {
        Self {
            low: P::load_pairs(&pairs[..1]),
            high: P::load_pairs(&pairs[1..2]),
        }
    }
    #[inline(always)]
    fn store_pairs(self, pairs: &mut [[f64; 2]]) {
        self.low.store_pairs(&mut pairs[..1]);
        self.high.store_pairs(&mut pairs[1..2]);
    }
    #[inline(always)]
    fn larger(self, other: Self) -> Self {
        Self {
            low: self.low.larger(other.low),
            high: self.high.larger(other.high),
        }
    }
    #[inline(always)]
    fn abs(self) -> Self {
        Self {
            low: self.low.abs(),
            high: self.high.abs(),
        }
    }
    #[inline(always)]
    fn largest(self) -> f64 {
        let (low, high) = (self.low.largest(), self.high.largest());
        if high > low {
            high
        } else {
            low
        }
    }
    #[inline(always)]
    fn load(values: &[f64]) -> Self {
        Self {
            low: P::load(&values[..2]),
            high: P::load(&values[2..4]),
        }
    }
    #[inline(always)]
    fn total(self) -> f64 {
        (self.low + self.high).total()
    }
    #[inline(always)]
    fn mul_add(self, a: Self, b: Self) -> Self {
        Self {
            low: self.low.mul_add(a.low, b.low),
            high: self.high.mul_add(a.high, b.high),
        }
    }
    #[inline(always)]
    fn neg_mul_add(self, a: Self, b: Self) -> Self {
        Self {
            low: self.low.neg_mul_add(a.low, b.low),
            high: self.high.neg_mul_add(a.high, b.high),
        }
    }
}

macro_rules! lane_pair_wise {
    ($trait:ident, $method:ident, $assign:ident, $assign_method:ident) => {
        impl<P: Lanes> $trait for F64x2x2<P> {
            type Output = Self;
            #[inline(always)]
            fn $method(self, other: Self) -> Self {
                Self {
                    low: $trait::$method(self.low, other.low),
                    high: $trait::$method(self.high, other.high),
                }
            }
        }
        impl<P: Lanes> $assign for F64x2x2<P> {
            #[inline(always)]
            fn $assign_method(&mut self, other: Self) {
                *self = $trait::$method(*self, other);
            }
        }
    };
}
lane_pair_wise!(Add, add, AddAssign, add_assign);
lane_pair_wise!(Sub, sub, SubAssign, sub_assign);
lane_pair_wise!(Mul, mul, MulAssign, mul_assign);
lane_pair_wise!(Div, div, DivAssign, div_assign);

/// `+`, `-`, `*`, `/` and their assignments on a wrapper of one x86-64 vector register, each
/// one intrinsic.
#[cfg(target_arch = "x86_64")]
macro_rules! intrinsic_lane_wise {
    ($type:ident, $trait:ident, $method:ident, $assign:ident, $assign_method:ident, $intrinsic:ident) => {
        impl $trait for $type {
            type Output = Self;
            #[inline(always)]
            #[allow(unused_unsafe)]
            fn $method(self, other: Self) -> Self {
                Self(unsafe { $intrinsic(self.0, other.0) })
            }
        }
        impl $assign for $type {
            #[inline(always)]
            fn $assign_method(&mut self, other: Self) {
                *self = $trait::$method(*self, other);
            }
        }
    };
}

#[cfg(target_arch = "x86_64")]
#[cfg_attr(riemcubic_portable, allow(dead_code))]
mod sse2 {
    use core::arch::x86_64::{
        __m128d, _mm_add_pd, _mm_andnot_pd, _mm_cvtsd_f64, _mm_div_pd, _mm_loadu_pd, _mm_max_pd,
        _mm_mul_pd, _mm_set1_pd, _mm_setzero_pd, _mm_storeu_pd, _mm_sub_pd, _mm_unpackhi_pd,
    };
    use core::ops::{Add, AddAssign, Div, Mul, Sub, SubAssign};

    /// Two lanes in one SSE2 register.
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct F64x2(__m128d);

    // SSE2 is enabled on every x86-64 target, so these intrinsics are always available; the
    // `unsafe` blocks are needed by compilers before 1.87 and, for the loads and stores, for
    // the raw pointers (into arrays of two, so always in bounds).
    #[allow(unused_unsafe)]
    impl F64x2 {
        #[inline(always)]
        pub fn zero() -> Self {
            Self(unsafe { _mm_setzero_pd() })
        }

        #[inline(always)]
        pub fn splat(x: f64) -> Self {
            Self(unsafe { _mm_set1_pd(x) })
        }

        #[inline(always)]
        pub fn load(lanes: &[f64; 2]) -> Self {
            Self(unsafe { _mm_loadu_pd(lanes.as_ptr()) })
        }

        #[inline(always)]
        pub fn store(self, lanes: &mut [f64; 2]) {
            unsafe { _mm_storeu_pd(lanes.as_mut_ptr(), self.0) }
        }

        /// The lane-wise larger of `self` and `other`, keeping `self` where `other` is NaN.
        #[inline(always)]
        pub fn larger(self, other: Self) -> Self {
            // maxpd returns its first operand where it is the greater, else its second (also
            // where either is NaN).
            Self(unsafe { _mm_max_pd(other.0, self.0) })
        }

        /// Lane-wise absolute values.
        #[inline(always)]
        pub fn abs(self) -> Self {
            unsafe { Self(_mm_andnot_pd(_mm_set1_pd(-0.0), self.0)) }
        }

        /// The first lane plus the second.
        #[inline(always)]
        pub fn sum(self) -> f64 {
            unsafe { _mm_cvtsd_f64(self.0) + _mm_cvtsd_f64(_mm_unpackhi_pd(self.0, self.0)) }
        }

        /// `self * a + b`, the product rounded first: this type serves CPUs without FMA.
        #[inline(always)]
        pub fn mul_add(self, a: Self, b: Self) -> Self {
            self * a + b
        }

        /// `b - self * a`, the product rounded first.
        #[inline(always)]
        pub fn neg_mul_add(self, a: Self, b: Self) -> Self {
            b - self * a
        }
    }

    intrinsic_lane_wise!(F64x2, Add, add, AddAssign, add_assign, _mm_add_pd);
    intrinsic_lane_wise!(F64x2, Sub, sub, SubAssign, sub_assign, _mm_sub_pd);
    intrinsic_lane_wise!(F64x2, Mul, mul, MulAssign, mul_assign, _mm_mul_pd);
    intrinsic_lane_wise!(F64x2, Div, div, DivAssign, div_assign, _mm_div_pd);
    use core::ops::{DivAssign, MulAssign};
}

/// Four lanes in one AVX register: used only inside functions compiled with AVX and FMA
/// enabled and called after detecting both, where these wrappers inline into plain
/// AVX instructions.
#[cfg(all(target_arch = "x86_64", not(riemcubic_portable)))]
mod avx {
    use core::arch::x86_64::{
        __m256d, _mm256_add_pd, _mm256_andnot_pd, _mm256_castpd256_pd128, _mm256_div_pd,
        _mm256_extractf128_pd, _mm256_fmadd_pd, _mm256_fnmadd_pd, _mm256_loadu_pd, _mm256_max_pd,
        _mm256_mul_pd, _mm256_set1_pd, _mm256_setzero_pd, _mm256_storeu_pd, _mm256_sub_pd,
        _mm_add_pd, _mm_add_sd, _mm_cvtsd_f64, _mm_unpackhi_pd,
    };
    use core::ops::{Add, AddAssign, Div, Mul, Sub, SubAssign};

    #[derive(Clone, Copy, Debug)]
    pub(crate) struct F64x4(__m256d);

    // SAFETY (every `unsafe` block below): values of this type exist only on CPUs with AVX and FMA
    // (see the module's documentation); the loads and stores go through arrays of four.
    impl super::Lanes for F64x4 {
        const PAIRS: usize = 2;
        #[inline(always)]
        fn zero() -> Self {
            Self(unsafe { _mm256_setzero_pd() })
        }
        #[inline(always)]
        fn splat(x: f64) -> Self {
            Self(unsafe { _mm256_set1_pd(x) })
        }
        #[inline(always)]
        fn load_pairs(pairs: &[[f64; 2]]) -> Self {
            let four: &[[f64; 2]; 2] = pairs[..2].try_into().expect("two pairs");
            Self(unsafe { _mm256_loadu_pd(four.as_ptr().cast()) })
        }
        #[inline(always)]
        fn store_pairs(self, pairs: &mut [[f64; 2]]) {
            let four: &mut [[f64; 2]; 2] = (&mut pairs[..2]).try_into().expect("two pairs");
            unsafe { _mm256_storeu_pd(four.as_mut_ptr().cast(), self.0) }
        }
        #[inline(always)]
        fn larger(self, other: Self) -> Self {
            // As maxpd: the first operand where it is the greater, else the second.
            Self(unsafe { _mm256_max_pd(other.0, self.0) })
        }
        #[inline(always)]
        fn abs(self) -> Self {
            Self(unsafe { _mm256_andnot_pd(_mm256_set1_pd(-0.0), self.0) })
        }
        #[inline(always)]
        fn largest(self) -> f64 {
            let mut four = [[0.0; 2]; 2];
            self.store_pairs(&mut four);
            let larger = |a: f64, b: f64| if b > a { b } else { a };
            larger(
                larger(four[0][0], four[0][1]),
                larger(four[1][0], four[1][1]),
            )
        }
        #[inline(always)]
        fn load(values: &[f64]) -> Self {
            let four: &[f64; 4] = values[..4].try_into().expect("four values");
            Self(unsafe { _mm256_loadu_pd(four.as_ptr()) })
        }
        #[inline(always)]
        fn total(self) -> f64 {
            // (l0 + l2, l1 + l3), then the sum of those two: the order of F64x2x2.
            unsafe {
                let halves = _mm_add_pd(
                    _mm256_castpd256_pd128(self.0),
                    _mm256_extractf128_pd::<1>(self.0),
                );
                _mm_cvtsd_f64(_mm_add_sd(halves, _mm_unpackhi_pd(halves, halves)))
            }
        }
        #[inline(always)]
        fn mul_add(self, a: Self, b: Self) -> Self {
            Self(unsafe { _mm256_fmadd_pd(self.0, a.0, b.0) })
        }
        #[inline(always)]
        fn neg_mul_add(self, a: Self, b: Self) -> Self {
            Self(unsafe { _mm256_fnmadd_pd(self.0, a.0, b.0) })
        }
    }

    intrinsic_lane_wise!(F64x4, Add, add, AddAssign, add_assign, _mm256_add_pd);
    intrinsic_lane_wise!(F64x4, Sub, sub, SubAssign, sub_assign, _mm256_sub_pd);
    intrinsic_lane_wise!(F64x4, Mul, mul, MulAssign, mul_assign, _mm256_mul_pd);
    intrinsic_lane_wise!(F64x4, Div, div, DivAssign, div_assign, _mm256_div_pd);
    use core::ops::{DivAssign, MulAssign};
}

#[cfg(any(test, not(target_arch = "x86_64"), riemcubic_portable))]
pub(crate) mod portable {
    use core::ops::{Add, AddAssign, Div, DivAssign, Mul, MulAssign, Sub, SubAssign};

    /// Two lanes as a plain pair.
    #[derive(Clone, Copy, Debug)]
    pub(crate) struct F64x2([f64; 2]);

    #[cfg_attr(all(test, not(riemcubic_portable)), allow(dead_code))]
    impl F64x2 {
        #[inline(always)]
        pub fn zero() -> Self {
            Self([0.0; 2])
        }

        #[inline(always)]
        pub fn splat(x: f64) -> Self {
            Self([x; 2])
        }

        #[inline(always)]
        pub fn load(lanes: &[f64; 2]) -> Self {
            Self(*lanes)
        }

        #[inline(always)]
        pub fn store(self, lanes: &mut [f64; 2]) {
            *lanes = self.0;
        }

        /// The lane-wise larger of `self` and `other`, keeping `self` where `other` is NaN.
        #[inline(always)]
        pub fn larger(self, other: Self) -> Self {
            Self([0, 1].map(|l| {
                if other.0[l] > self.0[l] {
                    other.0[l]
                } else {
                    self.0[l]
                }
            }))
        }

        /// Lane-wise absolute values.
        #[inline(always)]
        pub fn abs(self) -> Self {
            Self(self.0.map(f64::abs))
        }

        /// The first lane plus the second.
        #[inline(always)]
        pub fn sum(self) -> f64 {
            self.0[0] + self.0[1]
        }

        /// Lane-wise `self * a + b`, rounded once.
        #[inline(always)]
        pub fn mul_add(self, a: Self, b: Self) -> Self {
            Self([0, 1].map(|l| self.0[l].mul_add(a.0[l], b.0[l])))
        }

        /// Lane-wise `b - self * a`, rounded once.
        #[inline(always)]
        pub fn neg_mul_add(self, a: Self, b: Self) -> Self {
            Self([0, 1].map(|l| (-self.0[l]).mul_add(a.0[l], b.0[l])))
        }
    }

    macro_rules! lane_wise {
        ($trait:ident, $method:ident, $assign:ident, $assign_method:ident, $op:tt) => {
            impl $trait for F64x2 {
                type Output = Self;
                #[inline(always)]
                fn $method(self, other: Self) -> Self {
                    Self([self.0[0] $op other.0[0], self.0[1] $op other.0[1]])
                }
            }
            impl $assign for F64x2 {
                #[inline(always)]
                fn $assign_method(&mut self, other: Self) {
                    *self = $trait::$method(*self, other);
                }
            }
        };
    }
    lane_wise!(Add, add, AddAssign, add_assign, +);
    lane_wise!(Sub, sub, SubAssign, sub_assign, -);
    lane_wise!(Mul, mul, MulAssign, mul_assign, *);
    lane_wise!(Div, div, DivAssign, div_assign, /);
}

#[cfg(all(test, target_arch = "x86_64"))]
mod tests {
    use super::{portable, sse2};

    fn bits(x: f64) -> u64 {
        x.to_bits()
    }

    #[test]
    fn sse2_and_portable_lanes_agree_bit_for_bit() {
        // Values of every kind, including signed zeros, subnormals, infinities and NaN.
        let values = [
            0.0,
            -0.0,
            1.0,
            -3.5,
            1e-310,
            -2.2e-308,
            1e300,
            f64::INFINITY,
            f64::NEG_INFINITY,
            f64::NAN,
            std::f64::consts::PI,
            -1.0 / 3.0,
        ];
        let unpack = |store: &dyn Fn(&mut [f64; 2])| {
            let mut out = [0.0; 2];
            store(&mut out);
            out.map(bits)
        };
        for &a0 in &values {
            for &b0 in &values {
                let (a, b) = ([a0, b0], [b0, -a0]);
                let (s, p) = (
                    (sse2::F64x2::load(&a), sse2::F64x2::load(&b)),
                    (portable::F64x2::load(&a), portable::F64x2::load(&b)),
                );
                let pairs = [
                    (
                        unpack(&|o| (s.0 + s.1).store(o)),
                        unpack(&|o| (p.0 + p.1).store(o)),
                    ),
                    (
                        unpack(&|o| (s.0 - s.1).store(o)),
                        unpack(&|o| (p.0 - p.1).store(o)),
                    ),
                    (
                        unpack(&|o| (s.0 * s.1).store(o)),
                        unpack(&|o| (p.0 * p.1).store(o)),
                    ),
                    (
                        unpack(&|o| (s.0 / s.1).store(o)),
                        unpack(&|o| (p.0 / p.1).store(o)),
                    ),
                    (
                        unpack(&|o| s.0.larger(s.1).store(o)),
                        unpack(&|o| p.0.larger(p.1).store(o)),
                    ),
                    (
                        unpack(&|o| s.0.abs().store(o)),
                        unpack(&|o| p.0.abs().store(o)),
                    ),
                    (
                        unpack(&|o| sse2::F64x2::splat(a0).store(o)),
                        unpack(&|o| portable::F64x2::splat(a0).store(o)),
                    ),
                ];
                for (x, y) in pairs {
                    // NaN payloads may differ; NaN-ness may not.
                    for l in 0..2 {
                        let (x, y) = (f64::from_bits(x[l]), f64::from_bits(y[l]));
                        assert!(x.is_nan() && y.is_nan() || x.to_bits() == y.to_bits());
                    }
                }
                let (x, y) = (s.0.sum(), p.0.sum());
                assert!(x.is_nan() && y.is_nan() || bits(x) == bits(y));
            }
        }
    }

    #[test]
    fn multiply_adds_round_once_except_in_sse2() {
        // 1 + 2^-30 squared is 1 + 2^-29 + 2^-60, whose last term only a fused multiply-add
        // keeps: (1 + 2^-30)^2 - (1 + 2^-29) is 2^-60 fused and 0 rounded twice.
        let x = 1.0 + 2f64.powi(-30);
        let y = -(1.0 + 2f64.powi(-29));
        let unpack = |store: &dyn Fn(&mut [f64; 2])| {
            let mut out = [0.0; 2];
            store(&mut out);
            out
        };
        let (a, b) = ([x, 3.0], [y, 0.5]);
        let (sx, sy) = (sse2::F64x2::load(&[x, x]), sse2::F64x2::load(&a));
        let (px, py) = (portable::F64x2::load(&[x, x]), portable::F64x2::load(&a));
        let (sb, pb) = (sse2::F64x2::load(&b), portable::F64x2::load(&b));
        let fused = [x.mul_add(x, y), x.mul_add(3.0, 0.5)];
        assert_eq!(fused[0], 2f64.powi(-60));
        assert_eq!(unpack(&|o| px.mul_add(py, pb).store(o)), fused);
        assert_eq!(
            unpack(&|o| sx.mul_add(sy, sb).store(o)),
            [0.0, x * 3.0 + 0.5]
        );
        // b - x a: with b = -y and a = x, 1 + 2^-29 - (1 + 2^-30)^2 = -2^-60 fused.
        let (sb, pb) = (
            sse2::F64x2::load(&[-y, 0.5]),
            portable::F64x2::load(&[-y, 0.5]),
        );
        let fused = [(-x).mul_add(x, -y), (-x).mul_add(3.0, 0.5)];
        assert_eq!(fused[0], -(2f64.powi(-60)));
        assert_eq!(unpack(&|o| px.neg_mul_add(py, pb).store(o)), fused);
        assert_eq!(
            unpack(&|o| sx.neg_mul_add(sy, sb).store(o)),
            [0.0, 0.5 - x * 3.0]
        );
    }
}
