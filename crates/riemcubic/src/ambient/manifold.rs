//! Riemannian manifolds embedded in an ambient vector space, and the three model spaces:
//! Euclidean space, the unit sphere and hyperbolic space (hyperboloid model).

use nalgebra::{DMatrix, DVector};

use crate::error::{Error, Result};

/// `n` if it is at least `needed`, else the error naming the space.
fn at_least(space: &'static str, n: usize, needed: usize) -> Result<usize> {
    if n >= needed {
        Ok(n)
    } else {
        Err(Error::DimensionTooSmall {
            space,
            got: n,
            needed,
        })
    }
}

/// Points and tangent vectors off the manifold by more than this are rejected as input.
pub const MEMBERSHIP_TOLERANCE: f64 = 1e-9;

/// A Riemannian manifold `M` embedded in an ambient space `R^m` with a constant symmetric
/// bilinear form `<., .>` (Euclidean or Minkowski) whose restriction to each tangent space is the
/// metric of `M`. Points and tangent vectors are ambient coordinate vectors of length
/// [`ambient_dimension`](Manifold::ambient_dimension).
///
/// The covariant derivative along a curve `x(t)` is the tangential projection
/// `D_t Y = P_x(dY/dt)`. Every space here has constant sectional curvature `kappa`, so its
/// second fundamental form is `dY/dt - D_t Y = -kappa <x', Y> x` and its curvature is
/// `R(X, Y) Z = kappa (<Y, Z> X - <X, Z> Y)`: the Euler-Lagrange system in ambient coordinates
/// is then a cubic polynomial, which the ambient Taylor integrator expands exactly.
pub trait Manifold: Clone + std::fmt::Debug + Send + Sync {
    /// A short name for messages, such as `"Sphere(2)"`.
    fn name(&self) -> String;

    /// The dimension `m` of the ambient space.
    fn ambient_dimension(&self) -> usize;

    /// The intrinsic dimension `d` (the size of each tangent space).
    fn dimension(&self) -> usize;

    /// The constant sectional curvature `kappa` (0, 1 or -1 for the model spaces).
    fn curvature_constant(&self) -> f64;

    /// The ambient bilinear form; on tangent vectors it is the Riemannian metric.
    fn inner(&self, u: &DVector<f64>, v: &DVector<f64>) -> f64;

    /// How far `x` is from the manifold (0 on it; relative to the size of `x` where that matters).
    fn point_defect(&self, x: &DVector<f64>) -> f64;

    /// The nearest point of the manifold to `x` in the sense of the model (radial projection),
    /// or `None` if there is none.
    fn project_point(&self, x: &DVector<f64>) -> Option<DVector<f64>>;

    /// The tangential projection `P_x(v)`.
    fn project_tangent(&self, x: &DVector<f64>, v: &DVector<f64>) -> DVector<f64>;

    /// The exponential map: the point at time 1 on the geodesic from `x` with velocity `v`.
    fn exp(&self, x: &DVector<f64>, v: &DVector<f64>) -> DVector<f64>;

    /// The inverse of [`exp`](Manifold::exp) at `x`: the shortest `v` with `exp(x, v) = y`;
    /// `None` if it is not unique (antipodal points of a sphere).
    fn log(&self, x: &DVector<f64>, y: &DVector<f64>) -> Option<DVector<f64>>;

    /// An `m x d` matrix whose columns are an orthonormal basis of the tangent space at `x`.
    fn tangent_basis(&self, x: &DVector<f64>) -> DMatrix<f64>;

    /// How far `v` is from tangent at `x`: the normal part of `v` relative to `|v|` (0 if tangent).
    fn tangent_defect(&self, x: &DVector<f64>, v: &DVector<f64>) -> f64 {
        let normal = v - self.project_tangent(x, v);
        let size = v.norm();
        if size == 0.0 {
            0.0
        } else {
            normal.norm() / size
        }
    }

    /// The covariant derivative `D_t Y = P_x(dY/dt)` of a tangent field `Y` along a curve
    /// through `x`.
    fn covariant_derivative(&self, x: &DVector<f64>, dy_dt: &DVector<f64>) -> DVector<f64> {
        self.project_tangent(x, dy_dt)
    }

    /// The curvature tensor `R(a, b) c = kappa (<b, c> a - <a, c> b)` at any point.
    fn curvature(&self, a: &DVector<f64>, b: &DVector<f64>, c: &DVector<f64>) -> DVector<f64> {
        (a * self.inner(b, c) - b * self.inner(a, c)) * self.curvature_constant()
    }

    /// The metric norm of a tangent vector.
    fn norm(&self, v: &DVector<f64>) -> f64 {
        self.inner(v, v).max(0.0).sqrt()
    }
}

/// Euclidean space `R^n`: Riemannian cubics are cubic polynomials.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Euclidean {
    n: usize,
}

impl Euclidean {
    /// `R^n`; [`Error::DimensionTooSmall`] unless `n >= 1`.
    pub fn try_new(n: usize) -> Result<Self> {
        Ok(Self {
            n: at_least("Euclidean", n, 1)?,
        })
    }

    /// `R^n`.
    ///
    /// # Panics
    /// If `n < 1` (see [`Euclidean::try_new`]).
    pub fn new(n: usize) -> Self {
        Self::try_new(n).unwrap_or_else(|error| panic!("{error}"))
    }
}

impl Manifold for Euclidean {
    fn name(&self) -> String {
        format!("Euclidean({})", self.n)
    }
    fn ambient_dimension(&self) -> usize {
        self.n
    }
    fn dimension(&self) -> usize {
        self.n
    }
    fn curvature_constant(&self) -> f64 {
        0.0
    }
    fn inner(&self, u: &DVector<f64>, v: &DVector<f64>) -> f64 {
        u.dot(v)
    }
    fn point_defect(&self, _x: &DVector<f64>) -> f64 {
        0.0
    }
    fn project_point(&self, x: &DVector<f64>) -> Option<DVector<f64>> {
        Some(x.clone())
    }
    fn project_tangent(&self, _x: &DVector<f64>, v: &DVector<f64>) -> DVector<f64> {
        v.clone()
    }
    fn exp(&self, x: &DVector<f64>, v: &DVector<f64>) -> DVector<f64> {
        x + v
    }
    fn log(&self, x: &DVector<f64>, y: &DVector<f64>) -> Option<DVector<f64>> {
        Some(y - x)
    }
    fn tangent_basis(&self, _x: &DVector<f64>) -> DMatrix<f64> {
        DMatrix::identity(self.n, self.n)
    }
}

/// The unit sphere `S^n` in `R^(n+1)` with the round metric (curvature 1). `Sphere::new(3)` is
/// the group of unit quaternions; its metric is a quarter of the bi-invariant metric
/// `tr(A^T B) / 2` of SO(3) pulled back by the double cover, so it has the same cubics.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Sphere {
    n: usize,
}

impl Sphere {
    /// `S^n`; [`Error::DimensionTooSmall`] unless `n >= 2`.
    pub fn try_new(n: usize) -> Result<Self> {
        Ok(Self {
            n: at_least("Sphere", n, 2)?,
        })
    }

    /// `S^n`.
    ///
    /// # Panics
    /// If `n < 2` (see [`Sphere::try_new`]).
    pub fn new(n: usize) -> Self {
        Self::try_new(n).unwrap_or_else(|error| panic!("{error}"))
    }
}

/// An orthonormal basis (for the form `inner`) of the `inner`-complement of `x`: the ambient
/// unit vectors but the one numbered `skip`, by Gram-Schmidt twice (`<x, x>` may be negative).
fn complement_basis(
    x: &DVector<f64>,
    inner: impl Fn(&DVector<f64>, &DVector<f64>) -> f64,
    skip: usize,
) -> DMatrix<f64> {
    let m = x.len();
    let xx = inner(x, x);
    let mut columns: Vec<DVector<f64>> = Vec::with_capacity(m - 1);
    for j in (0..m).filter(|&j| j != skip) {
        let mut v = DVector::zeros(m);
        v[j] = 1.0;
        for _ in 0..2 {
            v -= x * (inner(x, &v) / xx);
            for c in &columns {
                v -= c * inner(c, &v);
            }
        }
        let norm = inner(&v, &v).sqrt();
        columns.push(v / norm);
    }
    DMatrix::from_columns(&columns)
}

impl Manifold for Sphere {
    fn name(&self) -> String {
        format!("Sphere({})", self.n)
    }
    fn ambient_dimension(&self) -> usize {
        self.n + 1
    }
    fn dimension(&self) -> usize {
        self.n
    }
    fn curvature_constant(&self) -> f64 {
        1.0
    }
    fn inner(&self, u: &DVector<f64>, v: &DVector<f64>) -> f64 {
        u.dot(v)
    }
    fn point_defect(&self, x: &DVector<f64>) -> f64 {
        (x.norm() - 1.0).abs()
    }
    fn project_point(&self, x: &DVector<f64>) -> Option<DVector<f64>> {
        let norm = x.norm();
        (norm > 0.0 && norm.is_finite()).then(|| x / norm)
    }
    fn project_tangent(&self, x: &DVector<f64>, v: &DVector<f64>) -> DVector<f64> {
        v - x * x.dot(v)
    }
    fn exp(&self, x: &DVector<f64>, v: &DVector<f64>) -> DVector<f64> {
        let theta = v.norm();
        if theta < 1e-300 {
            return x + v;
        }
        x * theta.cos() + v * (theta.sin() / theta)
    }
    fn log(&self, x: &DVector<f64>, y: &DVector<f64>) -> Option<DVector<f64>> {
        let w = y - x * x.dot(y);
        let s = w.norm();
        let theta = s.atan2(x.dot(y));
        if s < 1e-300 {
            // y = x, or y = -x (no unique shortest geodesic).
            return (theta < 1.0).then_some(w);
        }
        Some(w * (theta / s))
    }
    fn tangent_basis(&self, x: &DVector<f64>) -> DMatrix<f64> {
        complement_basis(x, |u, v| u.dot(v), x.iamax())
    }
}

/// Hyperbolic space `H^n` (curvature -1) as the hyperboloid `<x, x> = -1`, `x_0 > 0`, in
/// Minkowski space `R^(1,n)` with `<u, v> = -u_0 v_0 + u_1 v_1 + ... + u_n v_n`.
///
/// Coordinates grow like `e^r` with the distance `r` from `(1, 0, ..., 0)`, and the model's
/// rounding with them (`<x, x>` is accurate to about `1e-16 |x|^2`): keep data within a few
/// units of distance of that point, moving them there by an isometry (a Lorentz boost) first
/// if need be.
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Hyperbolic {
    n: usize,
}

impl Hyperbolic {
    /// `H^n`; [`Error::DimensionTooSmall`] unless `n >= 2`.
    pub fn try_new(n: usize) -> Result<Self> {
        Ok(Self {
            n: at_least("Hyperbolic", n, 2)?,
        })
    }

    /// `H^n`.
    ///
    /// # Panics
    /// If `n < 2` (see [`Hyperbolic::try_new`]).
    pub fn new(n: usize) -> Self {
        Self::try_new(n).unwrap_or_else(|error| panic!("{error}"))
    }
}

fn minkowski(u: &DVector<f64>, v: &DVector<f64>) -> f64 {
    u.dot(v) - 2.0 * u[0] * v[0]
}

impl Manifold for Hyperbolic {
    fn name(&self) -> String {
        format!("Hyperbolic({})", self.n)
    }
    fn ambient_dimension(&self) -> usize {
        self.n + 1
    }
    fn dimension(&self) -> usize {
        self.n
    }
    fn curvature_constant(&self) -> f64 {
        -1.0
    }
    fn inner(&self, u: &DVector<f64>, v: &DVector<f64>) -> f64 {
        minkowski(u, v)
    }
    /// `|<x, x> + 1| / (1 + |x|^2)` (Euclidean `|x|`: the rounding scale of `<x, x>`), or
    /// infinity on the lower sheet.
    fn point_defect(&self, x: &DVector<f64>) -> f64 {
        if x[0] <= 0.0 {
            return f64::INFINITY;
        }
        (minkowski(x, x) + 1.0).abs() / (1.0 + x.norm_squared())
    }
    fn project_point(&self, x: &DVector<f64>) -> Option<DVector<f64>> {
        let q = -minkowski(x, x);
        (q > 0.0 && x[0] > 0.0 && q.is_finite()).then(|| x / q.sqrt())
    }
    fn project_tangent(&self, x: &DVector<f64>, v: &DVector<f64>) -> DVector<f64> {
        v + x * minkowski(x, v)
    }
    /// The Minkowski-normal part of `v` (along `x`), relative to the Euclidean sizes of `x`, `v`.
    fn tangent_defect(&self, x: &DVector<f64>, v: &DVector<f64>) -> f64 {
        let size = x.norm() * v.norm();
        if size == 0.0 {
            0.0
        } else {
            minkowski(x, v).abs() / size
        }
    }
    fn exp(&self, x: &DVector<f64>, v: &DVector<f64>) -> DVector<f64> {
        let theta = minkowski(v, v).max(0.0).sqrt();
        if theta < 1e-300 {
            return x + v;
        }
        x * theta.cosh() + v * (theta.sinh() / theta)
    }
    fn log(&self, x: &DVector<f64>, y: &DVector<f64>) -> Option<DVector<f64>> {
        let w = y + x * minkowski(x, y);
        let s = minkowski(&w, &w).max(0.0).sqrt();
        if s < 1e-300 {
            return Some(w);
        }
        Some(w * (s.asinh() / s))
    }
    fn tangent_basis(&self, x: &DVector<f64>) -> DMatrix<f64> {
        // Leave out the time axis: the spatial unit vectors projected span the tangent space.
        complement_basis(x, minkowski, 0)
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn point_on<M: Manifold>(m: &M, seed: f64) -> DVector<f64> {
        let raw = DVector::from_fn(m.ambient_dimension(), |i, _| {
            (seed * (i as f64 + 1.3)).sin()
        });
        match m.curvature_constant() {
            c if c < 0.0 => {
                let mut x = raw;
                x[0] = 0.0;
                x[0] = (1.0 + x.norm_squared()).sqrt();
                x
            }
            _ => m.project_point(&raw).unwrap(),
        }
    }

    fn check<M: Manifold>(m: &M) {
        let x = point_on(m, 0.7);
        let y = point_on(m, 2.1);
        assert!(m.point_defect(&x) < 1e-15 && m.point_defect(&y) < 1e-15);
        let e = m.tangent_basis(&x);
        assert_eq!(e.shape(), (m.ambient_dimension(), m.dimension()));
        for i in 0..m.dimension() {
            let ei = e.column(i).into_owned();
            assert!(m.tangent_defect(&x, &ei) < 1e-14);
            for j in 0..m.dimension() {
                let expected = if i == j { 1.0 } else { 0.0 };
                assert!((m.inner(&ei, &e.column(j).into_owned()) - expected).abs() < 1e-13);
            }
        }
        let v = m.log(&x, &y).unwrap();
        assert!(m.tangent_defect(&x, &v) < 1e-14);
        assert!((m.exp(&x, &v) - &y).amax() < 1e-13);
        // Sectional curvature of the plane of e0, e1 is kappa.
        if m.dimension() >= 2 {
            let (a, b) = (e.column(0).into_owned(), e.column(1).into_owned());
            let k = m.inner(&m.curvature(&a, &b, &b), &a);
            assert!((k - m.curvature_constant()).abs() < 1e-13);
        }
    }

    #[test]
    fn exp_log_basis_and_curvature_are_consistent() {
        check(&Euclidean::new(3));
        check(&Sphere::new(2));
        check(&Sphere::new(3));
        check(&Hyperbolic::new(2));
        check(&Hyperbolic::new(4));
    }

    #[test]
    fn membership_checks_see_small_defects() {
        let s = Sphere::new(2);
        let x = DVector::from_vec(vec![0.0, 0.0, 1.0 + 1e-8]);
        assert!(s.point_defect(&x) > MEMBERSHIP_TOLERANCE);
        let x = DVector::from_vec(vec![0.0, 0.0, 1.0]);
        let v = DVector::from_vec(vec![1.0, 0.0, 1e-8]);
        assert!(s.tangent_defect(&x, &v) > MEMBERSHIP_TOLERANCE);
        let h = Hyperbolic::new(2);
        let lower = DVector::from_vec(vec![-1.0, 0.0, 0.0]);
        assert!(h.point_defect(&lower) > MEMBERSHIP_TOLERANCE);
    }

    #[test]
    fn too_small_dimensions_are_errors_naming_the_space() {
        assert_eq!(
            Sphere::try_new(1).unwrap_err().to_string(),
            "Sphere(n) needs n >= 2, got 1"
        );
        assert!(Hyperbolic::try_new(1).is_err());
        assert!(Euclidean::try_new(0).is_err());
        assert_eq!(Sphere::try_new(3).unwrap().dimension(), 3);
    }
}
