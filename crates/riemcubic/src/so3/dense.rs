//! The dense output of a rotation spline: the Taylor polynomials of all its integration steps
//! packed in time order into contiguous arrays, so that evaluating sorted times streams through
//! memory and touches only the coefficients it needs.

use nalgebra::{Vector3, Vector4};

use crate::error::Result;
use crate::serial::{invalid, Reader, Writer};
use crate::so3::piece::Solved;
use crate::so3::taylor::polynomials::Polynomials;
use crate::so3::taylor::{lower_end, MidpointSeries, ORDER};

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
    use crate::so3::taylor::{record, State, ACCURATE};
    use nalgebra::Quaternion;

    #[test]
    fn a_series_packs_as_its_segment() {
        // Packed straight from a midpoint series, beside a piece of two segments: the same
        // headers and coefficients, to the last bit, as its segment built and packed.
        use crate::so3::piece::Piece;
        use crate::so3::taylor::MidpointSeries;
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
