//! Criterion benchmarks of the core's hot paths: Hermite and natural C2 construction
//! (N = 1000 keyframes) and evaluation at 10 000 query times.
//!
//! The keyframes follow the same recipe as `benchmarks/compare_scipy.py`: non-uniform steps
//! `h` in [0.5, 1.5) s, body-frame increments of at most 30 degrees about a slowly drifting
//! axis, from a fixed seed. Run with `cargo bench -p riemcubic --bench core`.

use std::hint::black_box;

use criterion::{criterion_group, criterion_main, BenchmarkId, Criterion, Throughput};
use nalgebra::{UnitQuaternion, Vector3};
use riemcubic::{so3, EndConditions, Frame, Quantity, RotationSpline};

const KEYFRAMES: usize = 1_000;
const QUERIES: usize = 10_000;
const SEED: u64 = 20_260_601;

/// Uniform numbers in [0, 1) from a 64-bit linear congruential generator: enough for test data,
/// and no dependency.
struct Uniform(u64);

impl Uniform {
    fn next(&mut self) -> f64 {
        self.0 = self
            .0
            .wrapping_mul(6_364_136_223_846_793_005)
            .wrapping_add(1_442_695_040_888_963_407);
        (self.0 >> 11) as f64 / (1u64 << 53) as f64
    }

    fn in_cube(&mut self) -> Vector3<f64> {
        Vector3::new(
            2.0 * self.next() - 1.0,
            2.0 * self.next() - 1.0,
            2.0 * self.next() - 1.0,
        )
    }
}

/// `n` smooth keyframes: times and rotations.
fn keyframes(n: usize, seed: u64) -> (Vec<f64>, Vec<UnitQuaternion<f64>>) {
    let mut rng = Uniform(seed);
    let max_speed = 20f64.to_radians(); // rad/s; with h < 1.5 s, steps stay below 30 degrees
    let mut axis = rng.in_cube().normalize();
    let (mut times, mut rotations) = (vec![0.0], vec![UnitQuaternion::identity()]);
    for k in 1..n {
        let h = 0.5 + rng.next();
        let angle = max_speed * (0.5 + 0.5 * rng.next()) * h;
        times.push(times[k - 1] + h);
        rotations.push(rotations[k - 1] * so3::exp(&(axis * angle)));
        axis = (axis + 0.3 * rng.in_cube()).normalize();
    }
    (times, rotations)
}

/// `m` sorted query times spread uniformly over `[times[0], times[n - 1]]`.
fn query_times(times: &[f64], m: usize, seed: u64) -> Vec<f64> {
    let mut rng = Uniform(seed);
    let (start, span) = (times[0], times[times.len() - 1] - times[0]);
    let mut t: Vec<f64> = (0..m).map(|_| start + span * rng.next()).collect();
    t.sort_by(f64::total_cmp);
    t
}

fn construction(c: &mut Criterion) {
    let (times, rotations) = keyframes(KEYFRAMES, SEED);
    // Realistic Hermite data: the natural spline's own knot velocities.
    let natural = RotationSpline::interpolate(&times, &rotations, EndConditions::Natural)
        .expect("the natural spline of smooth keyframes");
    let velocities = natural.knot_angular_velocities().to_vec();
    let mut group = c.benchmark_group("construction");
    group.sample_size(10);
    group.throughput(Throughput::Elements(KEYFRAMES as u64));
    group.bench_function(BenchmarkId::new("hermite", KEYFRAMES), |b| {
        b.iter(|| RotationSpline::hermite(black_box(&times), &rotations, &velocities).unwrap())
    });
    group.bench_function(BenchmarkId::new("natural", KEYFRAMES), |b| {
        b.iter(|| {
            RotationSpline::interpolate(black_box(&times), &rotations, EndConditions::Natural)
                .unwrap()
        })
    });
    group.finish();
}

fn evaluation(c: &mut Criterion) {
    let (times, rotations) = keyframes(KEYFRAMES, SEED);
    let spline = RotationSpline::interpolate(&times, &rotations, EndConditions::Natural)
        .expect("the natural spline of smooth keyframes");
    let t = query_times(&times, QUERIES, SEED + 1);
    let mut group = c.benchmark_group("evaluation");
    group.sample_size(50);
    group.throughput(Throughput::Elements(QUERIES as u64));
    for (name, quantity) in [
        ("rotation", Quantity::Rotation),
        ("angular_velocity", Quantity::AngularVelocity),
        ("angular_acceleration", Quantity::AngularAcceleration),
    ] {
        let mut out = vec![0.0; quantity.width() * QUERIES];
        group.bench_function(BenchmarkId::new(name, QUERIES), |b| {
            b.iter(|| {
                spline
                    .evaluate_into(black_box(&t), quantity, Frame::Body, &mut out)
                    .unwrap()
            })
        });
    }
    group.finish();
}

criterion_group!(benches, construction, evaluation);
criterion_main!(benches);
