//! Evaluation of the dense output: the Taylor polynomials of the integration steps, and all
//! those of a rotation spline packed in time order into contiguous arrays, so that evaluating
//! sorted times streams through memory and touches only the coefficients it needs.

use nalgebra::{Quaternion, SVector, Vector3, Vector4};

use crate::error::Result;
use crate::piece::Solved;
use crate::serial::{invalid, Reader, Writer};
use crate::taylor::{lower_end, MidpointSeries, ORDER};

/// `k (k - 1) ... (k - n + 1)` for `n` = 0, 1, 2, at `ORDER - m` for `m` in `0..=ORDER`
/// (highest power first, as the coefficients): the factors by which differentiating `n`
/// times multiplies the coefficient of `u^k`.
const DERIVATIVE_WEIGHTS: [[f64; ORDER + 1]; 3] = {
    let mut weights = [[1.0; ORDER + 1]; 3];
    let mut m = 0;
    while m <= ORDER {
        let k = ORDER - m;
        weights[1][m] = k as f64;
        weights[2][m] = (k * k.saturating_sub(1)) as f64;
        m += 1;
    }
    weights
};

/// `sum_k c_k u^k` from the highest coefficient `top` if their number is odd and the pairs
/// `(c_2i+1, c_2i)` below it, highest first, by Horner's rule on the odd and the even powers
/// separately (in `u^2`): two independent chains of half the length, so that a high-order
/// evaluation is not bound by the latency of one chain of dependent multiply-adds.
#[inline(always)]
fn horner<const D: usize>(
    top: Option<SVector<f64, D>>,
    pairs: impl Iterator<Item = (SVector<f64, D>, SVector<f64, D>)>,
    u: f64,
) -> SVector<f64, D> {
    let u2 = u * u;
    let mut even = top.unwrap_or_else(SVector::zeros);
    let mut odd = SVector::zeros();
    for (c_odd, c_even) in pairs {
        odd = odd * u2 + c_odd;
        even = even * u2 + c_even;
    }
    even + odd * u
}

/// [`horner`] of the coefficients `c`, highest power first.
#[inline(always)]
fn sum<const D: usize>(c: &[SVector<f64, D>], u: f64) -> SVector<f64, D> {
    let pairs = c.rchunks_exact(2);
    let top = pairs.remainder().first().copied();
    horner(top, pairs.rev().map(|p| (p[0], p[1])), u)
}

/// [`horner`] of the coefficients `c_k weights_k`, highest power first.
#[inline(always)]
fn weighted_sum<const D: usize>(c: &[SVector<f64, D>], weights: &[f64], u: f64) -> SVector<f64, D> {
    let (pairs, weight_pairs) = (c.rchunks_exact(2), weights.rchunks_exact(2));
    let top = pairs
        .remainder()
        .first()
        .zip(weight_pairs.remainder().first())
        .map(|(c, w)| c * *w);
    let terms = pairs
        .rev()
        .zip(weight_pairs.rev())
        .map(|(c, w)| (c[0] * w[0], c[1] * w[1]));
    horner(top, terms, u)
}

/// The polynomials of one Taylor segment in its local variable `u` in `[0, 1]`: coefficients
/// highest power first, of the same degree for the quaternion and the velocity.
#[derive(Clone, Copy)]
pub(crate) struct Polynomials<'a> {
    /// The rotation quaternion's coefficients, as `(x, y, z, w)`.
    pub q: &'a [Vector4<f64>],
    /// The body angular velocity's (in the interval's scaled time).
    pub w: &'a [Vector3<f64>],
    /// `du/ds`.
    pub inverse_length: f64,
    /// Whether `u` runs over `[-1, 1]` (an expansion that steps both ways), not `[0, 1]`.
    pub both_ways: bool,
}

impl Polynomials<'_> {
    /// The (unnormalised) rotation quaternion at `u`.
    #[inline]
    pub fn quaternion(&self, u: f64) -> Quaternion<f64> {
        Quaternion::from(sum(self.q, u))
    }

    /// The `N`-th derivative (0, 1 or 2) of `W` with respect to the scaled time `s`, at `u`.
    #[inline]
    pub fn velocity_derivative<const N: usize>(&self, u: f64) -> Vector3<f64> {
        let degree = self.w.len() - 1;
        let (Some(w), Some(weights)) = (
            self.w.get(..self.w.len().saturating_sub(N)),
            DERIVATIVE_WEIGHTS[N].get(ORDER - degree..=ORDER - N),
        ) else {
            return Vector3::zeros();
        };
        let v = if N == 0 {
            sum(w, u)
        } else {
            weighted_sum(w, weights, u)
        };
        v * self.inverse_length.powi(N as i32)
    }

    /// `integral |W'(s)|^2 ds` over the segment.
    pub fn acceleration_energy(&self) -> f64 {
        // W'(s) = sum_k d_k u^(k-1) / length with d_k = k w_k, and ds = length du, so the
        // integral is sum_(k,l) d_k.d_l / (k + l - 1) / length: summed along the anti-diagonals
        // k + l = m + 1, each pair once, it divides 2 order - 1 times rather than order^2.
        // Over u in [-1, 1] the integral of u^(m-1) is 2 / m for odd m and 0 for even m.
        let n = self.w.len() - 1;
        let mut d = [Vector3::zeros(); ORDER + 1];
        for (k, dk) in d.iter_mut().enumerate().take(n + 1).skip(1) {
            *dk = self.w[n - k] * k as f64;
        }
        let mut total = 0.0;
        for m in 1..2 * n {
            let first = m.saturating_sub(n - 1).max(1);
            let mut diagonal = 0.0;
            let (mut k, mut l) = (first, m + 1 - first);
            while k < l {
                diagonal += 2.0 * d[k].dot(&d[l]);
                k += 1;
                l -= 1;
            }
            if k == l {
                diagonal += d[k].norm_squared();
            }
            total += match (self.both_ways, m % 2) {
                (false, _) => diagonal / m as f64,
                (true, 1) => 2.0 * diagonal / m as f64,
                (true, _) => 0.0,
            };
        }
        total * self.inverse_length.abs()
    }
}

/// Where one segment's coefficients lie in [`PackedSegments`].
#[derive(Clone, Copy, Debug, PartialEq)]
struct Header {
    /// The lower end of the segment's span in the interval's scaled time `s`.
    lower: f64,
    /// Where its local variable is 0 (its lower or upper end, or its middle).
    start: f64,
    inverse_length: f64,
    both_ways: bool,
    /// Index of the segment's highest coefficient, and their number.
    offset: usize,
    len: usize,
}

/// Asks the CPU to bring `value` into its caches ahead of its use (a hint; nothing on other
/// architectures).
#[inline(always)]
fn prefetch<T>(value: &T) {
    #[cfg(target_arch = "x86_64")]
    {
        use std::arch::x86_64::{_mm_prefetch, _MM_HINT_T0};
        const CACHE_LINE: usize = 64;
        let start = (value as *const T).cast::<i8>();
        for offset in (0..size_of::<T>()).step_by(CACHE_LINE) {
            // SAFETY: a prefetch only hints, never faults (the address is that of `value`'s own
            // bytes in any case), and SSE, which it needs, is part of x86-64.
            unsafe { _mm_prefetch::<_MM_HINT_T0>(start.wrapping_add(offset)) };
        }
    }
    #[cfg(not(target_arch = "x86_64"))]
    let _ = value;
}

/// Knot intervals per [`PackedChunk`]: few enough that a chunk's series, solved and packed on
/// one thread, are still in its cache when they are packed (64 series take about 84 kB).
pub(crate) const CHUNK_INTERVALS: usize = 64;

/// The dense output of every knot interval of a spline, packed in time order in chunks of
/// [`CHUNK_INTERVALS`] intervals.
#[derive(Clone, Debug)]
pub(crate) struct PackedSegments {
    chunks: Vec<PackedChunk>,
}

impl PackedSegments {
    /// The chunks of intervals `0..CHUNK_INTERVALS`, `CHUNK_INTERVALS..2 CHUNK_INTERVALS`, ...
    pub fn from_chunks(chunks: Vec<PackedChunk>) -> Self {
        Self { chunks }
    }

    /// Packs the solved intervals, in order.
    pub fn new(solved: Vec<Solved>) -> Self {
        let mut solved = solved.into_iter();
        let chunks = std::iter::from_fn(|| {
            let chunk: Vec<Solved> = solved.by_ref().take(CHUNK_INTERVALS).collect();
            (!chunk.is_empty()).then(|| PackedChunk::new(chunk))
        });
        Self::from_chunks(chunks.collect())
    }

    #[inline(always)]
    fn chunk(&self, k: usize) -> (&PackedChunk, usize) {
        (&self.chunks[k / CHUNK_INTERVALS], k % CHUNK_INTERVALS)
    }

    /// Appends the packed arrays to `w`, as [`Self::read_from`] reads them.
    pub fn write_to(&self, w: &mut Writer) {
        w.u64(self.chunks.len());
        for chunk in &self.chunks {
            w.u64(chunk.first.len());
            chunk.first.iter().for_each(|&f| w.u64(f));
            w.u64(chunk.headers.len());
            for h in &chunk.headers {
                w.f64(h.lower);
                w.f64(h.start);
                w.f64(h.inverse_length);
                w.bool(h.both_ways);
                w.u64(h.offset);
                w.u64(h.len);
            }
            w.vectors(&chunk.q);
            w.vectors(&chunk.w);
        }
    }

    /// The dense output of `intervals` knot intervals written by [`Self::write_to`], with
    /// every index that evaluation follows checked.
    pub fn read_from(r: &mut Reader<'_>, intervals: usize) -> Result<Self> {
        let expected = intervals.div_ceil(CHUNK_INTERVALS);
        let n = r.count("chunks", 1)?;
        if n != expected {
            return Err(invalid(format!(
                "{n} chunks of dense output for {intervals} intervals"
            )));
        }
        let chunks = (0..n)
            .map(|c| {
                let held = (intervals - c * CHUNK_INTERVALS).min(CHUNK_INTERVALS);
                PackedChunk::read_from(r, held)
            })
            .collect::<Result<_>>()?;
        Ok(Self { chunks })
    }

    /// The polynomials of the segments of interval `k`, in the order of `s`.
    pub fn segments(&self, k: usize) -> impl Iterator<Item = Polynomials<'_>> {
        let (chunk, k) = self.chunk(k);
        chunk.headers[chunk.first[k]..chunk.first[k + 1]]
            .iter()
            .map(|h| chunk.polynomials(h))
    }

    /// The polynomials of interval `k`'s segment, with its start and `1 / length`, if it has
    /// only one.
    #[inline(always)]
    pub fn only(&self, k: usize) -> Option<(Polynomials<'_>, f64, f64)> {
        let (chunk, k) = self.chunk(k);
        let (j, end) = (chunk.first[k], chunk.first[k + 1]);
        (end == j + 1).then(|| {
            let h = &chunk.headers[j];
            (chunk.polynomials(h), h.start, h.inverse_length)
        })
    }

    /// The polynomials of the segment of interval `k` that holds the scaled time `s`, and
    /// the local variable there.
    #[inline(always)]
    pub fn at(&self, k: usize, s: f64) -> (Polynomials<'_>, f64) {
        let (chunk, k) = self.chunk(k);
        let (mut j, end) = (chunk.first[k], chunk.first[k + 1]);
        while j + 1 < end && chunk.headers[j + 1].lower <= s {
            j += 1;
        }
        let h = &chunk.headers[j];
        (chunk.polynomials(h), (s - h.start) * h.inverse_length)
    }
}

/// The dense output of up to [`CHUNK_INTERVALS`] consecutive knot intervals, packed in time
/// order into contiguous arrays.
#[derive(Clone, Debug)]
pub(crate) struct PackedChunk {
    /// The segments of interval `k` are `first[k]..first[k + 1]`.
    first: Vec<usize>,
    headers: Vec<Header>,
    q: Vec<Vector4<f64>>,
    w: Vec<Vector3<f64>>,
}

impl PackedChunk {
    /// Packs the solved intervals.
    pub fn new(solved: Vec<Solved>) -> Self {
        debug_assert!(solved.len() <= CHUNK_INTERVALS);
        let (mut segments, mut coefficients) = (0, 0);
        for s in &solved {
            match s {
                Solved::Piece(piece) => {
                    segments += piece.segments().len();
                    coefficients += piece
                        .segments()
                        .iter()
                        .map(|s| s.polynomials().w.len())
                        .sum::<usize>();
                }
                Solved::Series(series, _) => {
                    segments += 1;
                    coefficients += series.order() + 1;
                }
            }
        }
        let mut packed = Self {
            first: Vec::with_capacity(solved.len() + 1),
            headers: Vec::with_capacity(segments),
            q: Vec::with_capacity(coefficients),
            w: Vec::with_capacity(coefficients),
        };
        packed.first.push(0);
        for (k, s) in solved.iter().enumerate() {
            // A series packed long after it was solved (the C2 spline's) is read from memory,
            // and waiting for each took about a third of the packing's time (measured): the one
            // two intervals on is fetched while this one is packed.
            if let Some(Solved::Series(series, _)) = solved.get(k + 2) {
                prefetch(&**series);
            }
            match s {
                Solved::Piece(piece) => {
                    for segment in piece.segments() {
                        let p = segment.polynomials();
                        packed.push_header(segment.start, segment.length, p.both_ways, p.w.len());
                        packed.q.extend_from_slice(p.q);
                        packed.w.extend_from_slice(p.w);
                    }
                }
                Solved::Series(series, x0) => {
                    packed.push_header(
                        MidpointSeries::SEGMENT_START,
                        MidpointSeries::SEGMENT_LENGTH,
                        true,
                        series.order() + 1,
                    );
                    series.append_segment(Solved::onto(x0), &mut packed.q, &mut packed.w);
                }
            }
            packed.first.push(packed.headers.len());
        }
        packed
    }

    /// The header of a segment whose `len` coefficients are appended next.
    fn push_header(&mut self, start: f64, length: f64, both_ways: bool, len: usize) {
        self.headers.push(Header {
            lower: lower_end(start, length, both_ways),
            start,
            inverse_length: 1.0 / length,
            both_ways,
            offset: self.w.len(),
            len,
        });
    }

    /// A chunk of `intervals` intervals from `r` (see [`PackedSegments::read_from`]).
    fn read_from(r: &mut Reader<'_>, intervals: usize) -> Result<Self> {
        let n = r.count("segment bounds", 8)?;
        let first: Vec<usize> = (0..n).map(|_| r.u64()).collect::<Result<_>>()?;
        let headers_len = r.count("segments", 41)?;
        let mut headers = Vec::with_capacity(headers_len);
        for _ in 0..headers_len {
            headers.push(Header {
                lower: r.f64("a segment's lower end")?,
                start: r.f64("a segment's start")?,
                inverse_length: r.f64("a segment's inverse length")?,
                both_ways: r.bool()?,
                offset: r.u64()?,
                len: r.u64()?,
            });
        }
        let q = r.vectors::<4>("a quaternion coefficient")?;
        let w = r.vectors::<3>("a velocity coefficient")?;
        let bounds_ok = first.len() == intervals + 1
            && first.first() == Some(&0)
            && first.last() == Some(&headers.len())
            && first.windows(2).all(|f| f[0] < f[1]);
        if !bounds_ok {
            return Err(invalid(
                "the segments of the dense output do not cover its intervals",
            ));
        }
        let fits = |h: &Header| {
            (1..=ORDER + 1).contains(&h.len)
                && h.offset
                    .checked_add(h.len)
                    .is_some_and(|end| end <= w.len())
                && h.inverse_length != 0.0
        };
        if q.len() != w.len() || !headers.iter().all(fits) {
            return Err(invalid(
                "a segment of the dense output lies outside its coefficients",
            ));
        }
        Ok(Self {
            first,
            headers,
            q,
            w,
        })
    }

    fn polynomials(&self, h: &Header) -> Polynomials<'_> {
        let range = h.offset..h.offset + h.len;
        Polynomials {
            q: &self.q[range.clone()],
            w: &self.w[range],
            inverse_length: h.inverse_length,
            both_ways: h.both_ways,
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::taylor::{record, record_both_ways, State, ACCURATE};

    /// Coefficients of every degree up to `ORDER` from a fixed sequence of well-spread values.
    fn coefficients(len: usize) -> Vec<Vector3<f64>> {
        (0..len)
            .map(|j| {
                let x = (j as f64 + 1.0) * 0.618_033_988_749_895;
                Vector3::new(x.sin(), (2.0 * x).cos() - 0.3, 1.0 / (1.0 + x))
            })
            .collect()
    }

    #[test]
    fn two_chains_agree_with_the_power_sum_and_its_derivatives() {
        // Against sum_k c_k u^k written out term by term (highest power first), for odd and
        // even numbers of coefficients, and the first two derivatives likewise.
        for len in 1..=ORDER + 1 {
            let c = coefficients(len);
            let degree = len - 1;
            let p = Polynomials {
                q: &[],
                w: &c,
                inverse_length: 1.0,
                both_ways: false,
            };
            for u in [0.0_f64, 0.3, 0.77, 1.0] {
                let falling = |k: usize, n: usize| (0..n).map(|i| (k - i) as f64).product::<f64>();
                // The sum and the sum of the terms' sizes, which bounds its rounding error.
                let direct = |n: usize| {
                    (n..=degree).fold((Vector3::zeros(), 0.0), |(sum, size), k| {
                        let term = c[degree - k] * (falling(k, n) * u.powi((k - n) as i32));
                        (sum + term, size + term.amax())
                    })
                };
                let evaluated = [
                    p.velocity_derivative::<0>(u),
                    p.velocity_derivative::<1>(u),
                    p.velocity_derivative::<2>(u),
                ];
                for (n, value) in evaluated.iter().enumerate() {
                    let (expected, size) = direct(n);
                    let tolerance = 4.0 * f64::EPSILON * (len + 2) as f64 * size;
                    assert!(
                        (value - expected).amax() <= tolerance,
                        "degree {degree}, derivative {n}, u = {u}: {value:?} against {expected:?}"
                    );
                }
            }
        }
    }

    #[test]
    fn acceleration_energy_matches_quadrature_of_the_samples() {
        // Composite Simpson on |W'|^2 from the dense output's own derivative, 2000 panels, for
        // the segments of a flow from the start and of one both ways from the midpoint.
        let s = State {
            q: nalgebra::Quaternion::identity(),
            w: Vector3::new(0.5, -0.3, 1.2),
            a: Vector3::new(2.0, 1.0, -1.0),
        };
        let c = Vector3::new(3.0, -2.0, 0.5);
        let (_, forward) = record(&s, &c, 1.0, ACCURATE).unwrap();
        assert!(forward.len() >= 2);
        let small = State {
            w: s.w * 0.4,
            a: s.a * 0.4,
            ..s
        };
        let (_, _, both_ways) =
            record_both_ways(&small, &(c * 0.4), ACCURATE, |_| Quaternion::identity()).unwrap();
        // One segment both ways, and (at this size) one step further each way.
        assert_eq!(both_ways.len(), 3);
        assert!(both_ways[1].polynomials().both_ways);
        for seg in forward.iter().chain(&both_ways) {
            let lowest = if seg.polynomials().both_ways {
                -1.0
            } else {
                0.0
            };
            let panels = 2000;
            let width = (1.0 - lowest) / panels as f64;
            let f = |i: usize| {
                seg.velocity_derivative(lowest + i as f64 * width, 1)
                    .norm_squared()
            };
            let simpson: f64 = (0..panels / 2)
                .map(|j| f(2 * j) + 4.0 * f(2 * j + 1) + f(2 * j + 2))
                .sum::<f64>()
                * width
                / 3.0;
            // velocity_derivative is d/ds; the energy is integral ds = length du.
            let expected = simpson * seg.length.abs();
            let energy = seg.polynomials().acceleration_energy();
            assert!(
                (energy - expected).abs() < 1e-10 * expected,
                "{energy} against {expected}"
            );
        }
    }

    #[test]
    fn a_series_packs_as_its_segment() {
        // Packed straight from a midpoint series, beside a piece of two segments: the same
        // headers and coefficients, to the last bit, as its segment built and packed.
        use crate::piece::Piece;
        use crate::taylor::MidpointSeries;
        use nalgebra::UnitQuaternion;
        let mid = State {
            q: Quaternion::identity(),
            w: Vector3::new(0.4, -0.3, 0.2),
            a: Vector3::new(0.1, 0.25, -0.2),
        };
        let c = Vector3::new(-0.3, 0.2, 0.15);
        let series = MidpointSeries::expanded(&mid, &c, ACCURATE).unwrap();
        let x0 = UnitQuaternion::from_euler_angles(0.3, -1.1, 2.0);
        let built = Piece::new(series.segments(Solved::onto(&x0)));
        let (_, other) = record(&mid, &(c * 30.0), 1.0, ACCURATE).unwrap();
        assert!(other.len() >= 2);
        let direct = PackedChunk::new(vec![
            Solved::Piece(Piece::new(other.clone())),
            Solved::Series(series, x0),
        ]);
        let reference =
            PackedChunk::new(vec![Solved::Piece(Piece::new(other)), Solved::Piece(built)]);
        assert_eq!(direct.first, reference.first);
        assert_eq!(direct.q, reference.q);
        assert_eq!(direct.w, reference.w);
        assert_eq!(direct.headers, reference.headers);
    }
}
