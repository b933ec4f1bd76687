//! The byte format of saved splines (Python's pickles): the solved dense output itself, so that
//! loading never solves again and evaluates bit for bit as the saved spline did.
//!
//! Layout: the magic `riemcubic`, the format version (u32), the kind of spline (u8), its
//! fields in the order its `write_to` writes them (little-endian u64 and f64, lengths before
//! sequences), then the FNV-1a hash (u64) of everything before it. Reading checks all of it and
//! every structural invariant the evaluation relies on: corrupted bytes are an
//! [`Error::InvalidBytes`], never a panic or a spline that evaluates to garbage silently.

use nalgebra::SVector;

use crate::error::{Error, Result};

const MAGIC: &[u8; 9] = b"riemcubic";

/// Raised whenever the layout changes: bytes of another version are refused with a clear error.
pub(crate) const FORMAT_VERSION: u32 = 1;

const HASH_BYTES: usize = 8;

/// What a byte string holds.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub(crate) enum Kind {
    Rotation = 1,
    Manifold = 2,
    Pose = 3,
}

impl Kind {
    fn name(byte: u8) -> Option<&'static str> {
        match byte {
            1 => Some("a RotationSpline"),
            2 => Some("a ManifoldSpline"),
            3 => Some("a PoseSpline"),
            _ => None,
        }
    }
}

pub(crate) fn invalid(reason: impl Into<String>) -> Error {
    Error::InvalidBytes {
        reason: reason.into(),
    }
}

/// 64-bit FNV-1a: catches any flipped or dropped byte (not tampering, which is not the aim).
fn hash(bytes: &[u8]) -> u64 {
    bytes.iter().fold(0xcbf2_9ce4_8422_2325, |h, &b| {
        (h ^ u64::from(b)).wrapping_mul(0x0100_0000_01b3)
    })
}

/// Appends a spline's fields.
pub(crate) struct Writer {
    bytes: Vec<u8>,
}

impl Writer {
    pub fn new(kind: Kind) -> Self {
        let mut bytes = MAGIC.to_vec();
        bytes.extend_from_slice(&FORMAT_VERSION.to_le_bytes());
        bytes.push(kind as u8);
        Self { bytes }
    }

    pub fn u64(&mut self, value: usize) {
        self.bytes.extend_from_slice(&(value as u64).to_le_bytes());
    }

    pub fn f64(&mut self, value: f64) {
        self.bytes.extend_from_slice(&value.to_le_bytes());
    }

    pub fn bool(&mut self, value: bool) {
        self.bytes.push(u8::from(value));
    }

    pub fn str(&mut self, value: &str) {
        self.u64(value.len());
        self.bytes.extend_from_slice(value.as_bytes());
    }

    /// A length, then the values.
    pub fn f64s(&mut self, values: impl ExactSizeIterator<Item = f64>) {
        self.u64(values.len());
        for v in values {
            self.f64(v);
        }
    }

    /// A count, then the vectors' components.
    pub fn vectors<const D: usize>(&mut self, values: &[SVector<f64, D>]) {
        self.u64(values.len());
        for v in values {
            v.iter().for_each(|&c| self.f64(c));
        }
    }

    pub fn finish(mut self) -> Vec<u8> {
        let h = hash(&self.bytes);
        self.bytes.extend_from_slice(&h.to_le_bytes());
        self.bytes
    }
}

/// Reads a spline's fields back, each checked.
pub(crate) struct Reader<'a> {
    bytes: &'a [u8],
}

impl<'a> Reader<'a> {
    /// The fields of `bytes` after checking its magic, version, kind and hash.
    pub fn new(bytes: &'a [u8], kind: Kind) -> Result<Self> {
        let header = MAGIC.len() + 4 + 1;
        if bytes.len() < header + HASH_BYTES || &bytes[..MAGIC.len()] != MAGIC {
            return Err(invalid("the bytes do not start with riemcubic's header"));
        }
        let (body, tail) = bytes.split_at(bytes.len() - HASH_BYTES);
        let version = u32::from_le_bytes(body[MAGIC.len()..MAGIC.len() + 4].try_into().unwrap());
        if version != FORMAT_VERSION {
            return Err(invalid(format!(
                "format version {version}, but this riemcubic reads version {FORMAT_VERSION} \
                 only: save the spline again with this version, or load it with the one that \
                 saved it"
            )));
        }
        if hash(body) != u64::from_le_bytes(tail.try_into().unwrap()) {
            return Err(invalid(
                "the checksum does not match (corrupted or truncated bytes)",
            ));
        }
        let found = body[header - 1];
        if found != kind as u8 {
            let wanted = Kind::name(kind as u8).unwrap_or("?");
            return Err(invalid(match Kind::name(found) {
                Some(name) => format!("they hold {name}, not {wanted}"),
                None => format!("unknown kind of spline {found}"),
            }));
        }
        Ok(Self {
            bytes: &body[header..],
        })
    }

    fn take(&mut self, n: usize) -> Result<&'a [u8]> {
        if n > self.bytes.len() {
            return Err(invalid("they end early"));
        }
        let (head, rest) = self.bytes.split_at(n);
        self.bytes = rest;
        Ok(head)
    }

    pub fn u64(&mut self) -> Result<usize> {
        let v = u64::from_le_bytes(self.take(8)?.try_into().unwrap());
        usize::try_from(v).map_err(|_| invalid(format!("a count of {v}")))
    }

    /// A finite value.
    pub fn f64(&mut self, what: &str) -> Result<f64> {
        let v = f64::from_le_bytes(self.take(8)?.try_into().unwrap());
        if v.is_finite() {
            Ok(v)
        } else {
            Err(invalid(format!("{what} is not finite")))
        }
    }

    pub fn bool(&mut self) -> Result<bool> {
        match self.take(1)?[0] {
            0 => Ok(false),
            1 => Ok(true),
            b => Err(invalid(format!("a flag of {b}"))),
        }
    }

    pub fn str(&mut self) -> Result<&'a str> {
        let n = self.u64()?;
        std::str::from_utf8(self.take(n)?).map_err(|_| invalid("a name is not UTF-8"))
    }

    /// A count of items of `item_bytes` bytes each that the rest of the bytes can hold, so
    /// that a corrupted count cannot make the reader allocate without bound.
    pub fn count(&mut self, what: &str, item_bytes: usize) -> Result<usize> {
        let n = self.u64()?;
        if n.saturating_mul(item_bytes.max(1)) > self.bytes.len() {
            return Err(invalid(format!("{n} {what} do not fit in the bytes")));
        }
        Ok(n)
    }

    /// A length, then that many finite values.
    pub fn f64s(&mut self, what: &str) -> Result<Vec<f64>> {
        let n = self.count(what, 8)?;
        (0..n).map(|_| self.f64(what)).collect()
    }

    /// A count, then that many vectors of finite components.
    pub fn vectors<const D: usize>(&mut self, what: &str) -> Result<Vec<SVector<f64, D>>> {
        let n = self.count(what, 8 * D)?;
        (0..n)
            .map(|_| {
                let mut v = SVector::<f64, D>::zeros();
                for c in v.iter_mut() {
                    *c = self.f64(what)?;
                }
                Ok(v)
            })
            .collect()
    }

    /// Checks that nothing is left over.
    pub fn finish(self) -> Result<()> {
        if self.bytes.is_empty() {
            Ok(())
        } else {
            Err(invalid(format!("{} bytes are left over", self.bytes.len())))
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn sample() -> Vec<u8> {
        let mut w = Writer::new(Kind::Rotation);
        w.u64(3);
        w.f64s([1.0, -2.5].into_iter());
        w.bool(true);
        w.str("Sphere(2)");
        w.finish()
    }

    fn read(bytes: &[u8]) -> Result<(usize, Vec<f64>, bool, String)> {
        let mut r = Reader::new(bytes, Kind::Rotation)?;
        let fields = (r.u64()?, r.f64s("values")?, r.bool()?, r.str()?.to_string());
        r.finish()?;
        Ok(fields)
    }

    #[test]
    fn fields_read_back_as_written() {
        let fields = read(&sample()).unwrap();
        assert_eq!(fields, (3, vec![1.0, -2.5], true, "Sphere(2)".to_string()));
    }

    #[test]
    fn every_flipped_byte_and_every_truncation_is_an_error() {
        let bytes = sample();
        for i in 0..bytes.len() {
            let mut bad = bytes.clone();
            bad[i] ^= 0x10;
            assert!(
                matches!(read(&bad), Err(Error::InvalidBytes { .. })),
                "byte {i}"
            );
            assert!(
                matches!(read(&bytes[..i]), Err(Error::InvalidBytes { .. })),
                "length {i}"
            );
        }
    }

    #[test]
    fn another_version_or_kind_is_named() {
        let mut other = sample();
        other[MAGIC.len()] = 7;
        let body = other.len() - HASH_BYTES;
        let h = hash(&other[..body]);
        other[body..].copy_from_slice(&h.to_le_bytes());
        let message = read(&other).unwrap_err().to_string();
        assert!(message.contains("format version 7"), "{message}");
        let pose = Writer::new(Kind::Pose).finish();
        let message = Reader::new(&pose, Kind::Rotation)
            .err()
            .unwrap()
            .to_string();
        assert!(
            message.contains("a PoseSpline, not a RotationSpline"),
            "{message}"
        );
    }

    #[test]
    fn a_count_larger_than_the_bytes_is_refused_before_allocating() {
        let mut w = Writer::new(Kind::Rotation);
        w.u64(usize::MAX / 2);
        let bytes = w.finish();
        let mut r = Reader::new(&bytes, Kind::Rotation).unwrap();
        assert!(matches!(r.f64s("values"), Err(Error::InvalidBytes { .. })));
    }

    mod splines {
        use super::super::*;
        use crate::{
            CurveQuantity, EndConditions, Euclidean, Extrapolate, Frame, ManifoldSpline, PoseEnds,
            PoseSpline, Quantity, RotationSpline, Sphere,
        };
        use nalgebra::{UnitQuaternion, Vector3};

        fn rotations(n: usize) -> (Vec<f64>, Vec<UnitQuaternion<f64>>) {
            let times = (0..n)
                .map(|k| k as f64 * 0.7 + (k * k) as f64 * 0.01)
                .collect();
            let rotations = (0..n)
                .map(|k| {
                    let k = k as f64;
                    UnitQuaternion::from_euler_angles(0.9 * k.sin(), 0.4 * k, -0.3 * k.cos())
                })
                .collect();
            (times, rotations)
        }

        /// Every quantity at times inside and beyond the span, in both frames.
        fn samples(s: &RotationSpline) -> Vec<f64> {
            let span = s.times()[s.times().len() - 1];
            let times: Vec<f64> = (0..97)
                .map(|i| -0.5 + i as f64 * (span + 1.0) / 96.0)
                .collect();
            let mut all = Vec::new();
            for q in [
                Quantity::Rotation,
                Quantity::AngularVelocity,
                Quantity::AngularJerk,
            ] {
                for frame in [Frame::Body, Frame::Spatial] {
                    let mut out = vec![0.0; times.len() * q.width()];
                    s.extrapolate_into(&times, q, frame, Extrapolate::Continue, &mut out)
                        .unwrap();
                    all.extend(out);
                }
            }
            all
        }

        fn same_bits(a: &[f64], b: &[f64]) -> bool {
            a.len() == b.len() && a.iter().zip(b).all(|(x, y)| x.to_bits() == y.to_bits())
        }

        #[test]
        fn a_rotation_spline_reads_back_bit_for_bit() {
            // Over a chunk of dense output (CHUNK_INTERVALS) for the C2 spline, and Hermite.
            let (times, rots) = rotations(crate::so3::dense::CHUNK_INTERVALS + 9);
            let c2 = RotationSpline::interpolate(&times, &rots, EndConditions::Natural).unwrap();
            let w: Vec<_> = (0..times.len())
                .map(|k| Vector3::new(0.3, -0.2, k as f64 * 0.05))
                .collect();
            let hermite = RotationSpline::hermite(&times[..4], &rots[..4], &w[..4]).unwrap();
            for s in [c2, hermite] {
                let back = RotationSpline::from_bytes(&s.to_bytes()).unwrap();
                assert!(same_bits(&samples(&s), &samples(&back)));
                assert_eq!(s.energy().to_bits(), back.energy().to_bits());
                assert_eq!(s.times(), back.times());
                assert_eq!(s.knot_angular_velocities(), back.knot_angular_velocities());
            }
        }

        #[test]
        fn manifold_and_pose_splines_read_back_bit_for_bit() {
            let s = crate::ambient::spline::tests::natural_through_four_sphere_points();
            let times = s.times().to_vec();
            let back = ManifoldSpline::from_bytes(Sphere::new(2), &s.to_bytes()).unwrap();
            let ts: Vec<f64> = (0..41).map(|i| -0.4 + i as f64 * 0.09).collect();
            for q in [
                CurveQuantity::Point,
                CurveQuantity::Velocity,
                CurveQuantity::Jerk,
            ] {
                let (mut a, mut b) = (vec![0.0; 3 * ts.len()], vec![0.0; 3 * ts.len()]);
                s.extrapolate_into(&ts, q, Extrapolate::Continue, &mut a)
                    .unwrap();
                back.extrapolate_into(&ts, q, Extrapolate::Continue, &mut b)
                    .unwrap();
                assert!(same_bits(&a, &b), "{q:?}");
            }
            assert_eq!(s.energy().to_bits(), back.energy().to_bits());
            let message = ManifoldSpline::from_bytes(Sphere::new(3), &s.to_bytes())
                .unwrap_err()
                .to_string();
            assert!(
                message.contains("on Sphere(2), not on Sphere(3)"),
                "{message}"
            );

            let (_, rots) = rotations(4);
            let positions: Vec<_> = (0..4)
                .map(|k| Vector3::new(k as f64, 1.0, -(k as f64).sqrt()))
                .collect();
            let pose =
                PoseSpline::interpolate(&times, &positions, &rots, PoseEnds::Natural, 0.4).unwrap();
            let back = PoseSpline::from_bytes(&pose.to_bytes()).unwrap();
            assert_eq!(pose.energy().to_bits(), back.energy().to_bits());
            assert_eq!(back.length_scale(), 0.4);
            assert!(same_bits(
                &samples(pose.orientation_spline()),
                &samples(back.orientation_spline())
            ));
            let message = RotationSpline::from_bytes(&pose.to_bytes())
                .unwrap_err()
                .to_string();
            assert!(
                message.contains("a PoseSpline, not a RotationSpline"),
                "{message}"
            );
            let e3 = ManifoldSpline::from_bytes(Euclidean::new(3), &pose.to_bytes());
            assert!(matches!(e3, Err(Error::InvalidBytes { .. })));
        }

        /// `bytes` with its hash made to match again, as if the corruption had been written.
        fn rehashed(mut bytes: Vec<u8>) -> Vec<u8> {
            let body = bytes.len() - HASH_BYTES;
            let h = hash(&bytes[..body]);
            bytes[body..].copy_from_slice(&h.to_le_bytes());
            bytes
        }

        #[test]
        fn corrupted_structure_behind_a_valid_checksum_is_an_error_or_a_spline_never_a_panic() {
            // Each byte in turn set to values that break counts, offsets, flags and floats,
            // with the checksum recomputed so that only the structural checks stand guard. A
            // spline that still reads must evaluate everywhere without panicking.
            let (times, rots) = rotations(3);
            let s = RotationSpline::interpolate(&times, &rots, EndConditions::Natural).unwrap();
            let bytes = s.to_bytes();
            let (mut refused, mut read) = (0, 0);
            for i in (MAGIC.len() + 5)..bytes.len() - HASH_BYTES {
                for value in [0x00, 0x01, 0x7f, 0xff] {
                    let mut bad = bytes.clone();
                    if bad[i] == value {
                        continue;
                    }
                    bad[i] = value;
                    match RotationSpline::from_bytes(&rehashed(bad)) {
                        Err(Error::InvalidBytes { .. }) => refused += 1,
                        Err(e) => panic!("byte {i} = {value}: {e}"),
                        Ok(spline) => {
                            read += 1;
                            let ts = [-1.0, 0.0, 0.3, 0.9, 1.44, 2.0];
                            let mut out = vec![0.0; 4 * ts.len()];
                            let _ = spline.extrapolate_into(
                                &ts,
                                Quantity::Rotation,
                                Frame::Body,
                                Extrapolate::Continue,
                                &mut out,
                            );
                            let _ = spline.energy();
                        }
                    }
                }
            }
            assert!(refused > 0 && read > 0, "{refused} refused, {read} read");
        }
    }
}
