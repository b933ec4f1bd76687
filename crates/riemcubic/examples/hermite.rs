//! The paper's problem: a Hermite Riemannian cubic spline through rotations and angular
//! velocities, then its C2 sibling from the rotations alone.
//!
//! Run with `cargo run --release --example hermite -p riemcubic`.

use nalgebra::{UnitQuaternion, Vector3};
use riemcubic::{EndConditions, Frame, RotationSpline};

fn main() -> Result<(), riemcubic::Error> {
    let times = [0.0, 1.0, 2.5, 3.0];
    let rotations: Vec<UnitQuaternion<f64>> = [
        [0.0, 0.0, 0.0],
        [0.6, 0.2, 0.0],
        [0.4, 1.4, -0.3],
        [0.0, 1.2, 0.9],
    ]
    .iter()
    .map(|v| UnitQuaternion::from_scaled_axis(Vector3::from(*v)))
    .collect();
    let velocities = [
        Vector3::new(0.5, 0.0, 0.0),
        Vector3::new(0.2, 0.6, 0.0),
        Vector3::zeros(),
        Vector3::new(0.0, 0.0, 0.4),
    ];

    let hermite = RotationSpline::hermite(&times, &rotations, &velocities)?;
    let natural = RotationSpline::interpolate(&times, &rotations, EndConditions::Natural)?;
    println!(
        "Phi (Hermite) = {:.6}, Phi (natural C2) = {:.6}",
        hermite.energy(),
        natural.energy()
    );
    println!(
        "{:>5} {:>28} {:>28}",
        "t", "w Hermite (body, rad/s)", "w natural (body, rad/s)"
    );
    for i in 0..=6 {
        let t = 3.0 * f64::from(i) / 6.0;
        let a = hermite.angular_velocity(t, Frame::Body)?;
        let b = natural.angular_velocity(t, Frame::Body)?;
        println!(
            "{t:5.2} {:>8.4} {:>8.4} {:>8.4}    {:>8.4} {:>8.4} {:>8.4}",
            a.x, a.y, a.z, b.x, b.y, b.z
        );
    }
    Ok(())
}
