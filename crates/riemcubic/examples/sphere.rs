//! Directions on the unit sphere S^2: the natural C2 Riemannian cubic spline through unit
//! vectors, sampled with its covariant acceleration.
//!
//! Run with `cargo run --release --example sphere -p riemcubic`.

use nalgebra::DVector;
use riemcubic::{CurveQuantity, ManifoldEnds, ManifoldSpline, Sphere};

fn main() -> Result<(), riemcubic::Error> {
    let times = [0.0, 1.0, 2.0, 3.5];
    let points: Vec<DVector<f64>> = [
        [1.0, 0.0, 0.0],
        [0.0, 1.0, 0.0],
        [0.0, 0.6, 0.8],
        [-0.6, 0.0, 0.8],
    ]
    .iter()
    .map(|p| DVector::from_column_slice(p))
    .collect();
    let spline = ManifoldSpline::interpolate(
        Sphere::new(2),
        &times,
        &points,
        ManifoldEnds::Natural,
        false,
    )?;
    println!("Phi = {:.6}", spline.energy());
    println!("    t       x         y         z      |D_t x'|");
    for i in 0..=7 {
        let t = 3.5 * i as f64 / 7.0;
        let x = spline.evaluate(t, CurveQuantity::Point)?;
        let a = spline.evaluate(t, CurveQuantity::Acceleration)?;
        println!(
            "{t:5.2} {:9.5} {:9.5} {:9.5} {:9.5}",
            x[0],
            x[1],
            x[2],
            a.norm()
        );
    }
    Ok(())
}
