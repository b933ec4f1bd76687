//! Python bindings of the `riemcubic` core: conversions and error mapping only.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use nalgebra::{DVector, Vector3};
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::{PyBytes, PyTuple};
use riemcubic::{
    CurveQuantity, EndConditions, Error, Euclidean, Extrapolate, Frame, Hyperbolic, Manifold,
    ManifoldEnds, ManifoldSpline, PoseEnds, PoseSpline, Quantity, RotationSpline, Sphere,
    Tolerance,
};

pyo3::create_exception!(
    riemcubic._core,
    SolverError,
    PyRuntimeError,
    "A solve did not converge; the message names the interval or knot and the residual."
);

/// A rayon pool of `workers` threads (`-1`: one per CPU), made once per size and kept.
fn pool(workers: isize) -> PyResult<Arc<rayon::ThreadPool>> {
    let threads = match workers {
        -1 => std::thread::available_parallelism().map_or(1, |n| n.get()),
        w if w >= 1 => w as usize,
        w => {
            return Err(PyValueError::new_err(format!(
                "`workers` must be a positive integer or -1, got {w}"
            )))
        }
    };
    static POOLS: OnceLock<Mutex<HashMap<usize, Arc<rayon::ThreadPool>>>> = OnceLock::new();
    let mut pools = POOLS
        .get_or_init(Default::default)
        .lock()
        .unwrap_or_else(|e| e.into_inner());
    if let Some(pool) = pools.get(&threads) {
        return Ok(pool.clone());
    }
    let pool = rayon::ThreadPoolBuilder::new()
        .num_threads(threads)
        .build()
        .map_err(|e| {
            PyRuntimeError::new_err(format!("cannot start {threads} worker threads: {e}"))
        })?;
    let pool = Arc::new(pool);
    pools.insert(threads, pool.clone());
    Ok(pool)
}

fn to_py_err(error: Error) -> PyErr {
    match error {
        Error::HermiteFailed { .. }
        | Error::BeyondReach { .. }
        | Error::SplineFailed { .. }
        | Error::SmoothingFailed { .. } => SolverError::new_err(error.to_string()),
        _ => PyValueError::new_err(error.to_string()),
    }
}

/// The tolerance `tol` asks for: the default accuracy for None.
fn tolerance(tol: Option<f64>) -> PyResult<Tolerance> {
    tol.map_or(Ok(Tolerance::default()), Tolerance::new)
        .map_err(to_py_err)
}

fn rows<const W: usize>(name: &str, array: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<[f64; W]>> {
    let view = array.as_array();
    if view.ncols() != W {
        return Err(PyValueError::new_err(format!(
            "`{name}` must have shape (N, {W}), got {:?}",
            view.shape()
        )));
    }
    Ok(view
        .rows()
        .into_iter()
        .map(|r| std::array::from_fn(|i| r[i]))
        .collect())
}

fn vectors(name: &str, array: &PyReadonlyArray2<'_, f64>) -> PyResult<Vec<Vector3<f64>>> {
    Ok(rows::<3>(name, array)?
        .into_iter()
        .map(Vector3::from)
        .collect())
}

/// An (M, W) array from M rows.
fn table<const W: usize>(
    py: Python<'_>,
    rows: impl Iterator<Item = [f64; W]>,
) -> Bound<'_, PyArray2<f64>> {
    let flat: Vec<f64> = rows.flatten().collect();
    let m = flat.len() / W;
    numpy::ndarray::Array2::from_shape_vec((m, W), flat)
        .expect("M rows of W values")
        .into_pyarray(py)
}

/// An (M, W) array filled by `fill` with the GIL released.
fn sampled<'py>(
    py: Python<'py>,
    m: usize,
    width: usize,
    fill: impl FnOnce(&mut [f64]) -> riemcubic::Result<()> + Send,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let out = PyArray2::<f64>::zeros(py, [m, width], false);
    {
        let mut write = out.readwrite();
        let buffer = write
            .as_slice_mut()
            .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
        py.detach(|| fill(buffer)).map_err(to_py_err)?;
    }
    Ok(out)
}

fn parse_frame(frame: &str) -> PyResult<Frame> {
    match frame {
        "body" => Ok(Frame::Body),
        "spatial" => Ok(Frame::Spatial),
        _ => Err(PyValueError::new_err(format!(
            "`frame` must be 'body' or 'spatial', got {frame:?}"
        ))),
    }
}

fn parse_extrapolate(extrapolate: &str) -> PyResult<Extrapolate> {
    match extrapolate {
        "refuse" => Ok(Extrapolate::Refuse),
        "continue" => Ok(Extrapolate::Continue),
        "periodic" => Ok(Extrapolate::Periodic),
        "nan" => Ok(Extrapolate::Nan),
        _ => Err(PyValueError::new_err(format!(
            "`extrapolate` must be 'refuse', 'continue', 'periodic' or 'nan', got {extrapolate:?}"
        ))),
    }
}

fn parse_quantity(quantity: &str) -> PyResult<Quantity> {
    match quantity {
        "rotation" => Ok(Quantity::Rotation),
        "angular_velocity" => Ok(Quantity::AngularVelocity),
        "angular_acceleration" => Ok(Quantity::AngularAcceleration),
        "angular_jerk" => Ok(Quantity::AngularJerk),
        _ => Err(PyValueError::new_err(format!(
            "unknown quantity {quantity:?}"
        ))),
    }
}

/// The compiled spline; `riemcubic.RotationSpline` wraps it.
#[pyclass(module = "riemcubic._core", frozen)]
struct RotationSplineCore {
    inner: RotationSpline,
    /// The pool that built it, which evaluations use too.
    pool: Arc<rayon::ThreadPool>,
}

#[pymethods]
impl RotationSplineCore {
    /// Hermite spline from times (N,), quaternions (N, 4) as (x, y, z, w) and body angular
    /// velocities (N, 3).
    #[staticmethod]
    #[pyo3(signature = (times, quaternions, angular_velocities, workers=1, tol=None))]
    fn hermite(
        py: Python<'_>,
        times: PyReadonlyArray1<'_, f64>,
        quaternions: PyReadonlyArray2<'_, f64>,
        angular_velocities: PyReadonlyArray2<'_, f64>,
        workers: isize,
        tol: Option<f64>,
    ) -> PyResult<Self> {
        let pool = pool(workers)?;
        let tol = tolerance(tol)?;
        let times = times.as_array().to_vec();
        let rotations =
            riemcubic::so3::unit_quaternions_xyzw(&rows::<4>("rotations", &quaternions)?)
                .map_err(to_py_err)?;
        let velocities = vectors("angular_velocities", &angular_velocities)?;
        let inner = py
            .detach(|| {
                pool.install(|| {
                    RotationSpline::hermite_with_tolerance(&times, &rotations, &velocities, tol)
                })
            })
            .map_err(to_py_err)?;
        Ok(Self { inner, pool })
    }

    /// C2 spline; `bc` is 'natural', 'clamped' (with body `start`, `end`) or 'periodic'.
    #[staticmethod]
    #[pyo3(signature = (times, quaternions, bc, start=None, end=None, workers=1, tol=None))]
    #[allow(clippy::too_many_arguments)]
    fn interpolate(
        py: Python<'_>,
        times: PyReadonlyArray1<'_, f64>,
        quaternions: PyReadonlyArray2<'_, f64>,
        bc: &str,
        start: Option<[f64; 3]>,
        end: Option<[f64; 3]>,
        workers: isize,
        tol: Option<f64>,
    ) -> PyResult<Self> {
        let pool = pool(workers)?;
        let tol = tolerance(tol)?;
        let ends = match (bc, start, end) {
            ("natural", _, _) => EndConditions::Natural,
            ("periodic", _, _) => EndConditions::Periodic,
            ("clamped", Some(s), Some(e)) => EndConditions::Clamped {
                start: s.into(),
                end: e.into(),
            },
            ("clamped", _, _) => {
                return Err(PyValueError::new_err(
                    "bc='clamped' needs both end velocities",
                ))
            }
            _ => return Err(PyValueError::new_err(format!("unknown bc {bc:?}"))),
        };
        let times = times.as_array().to_vec();
        let rotations =
            riemcubic::so3::unit_quaternions_xyzw(&rows::<4>("rotations", &quaternions)?)
                .map_err(to_py_err)?;
        let inner = py
            .detach(|| {
                pool.install(|| {
                    RotationSpline::interpolate_with_tolerance(&times, &rotations, ends, tol)
                })
            })
            .map_err(to_py_err)?;
        Ok(Self { inner, pool })
    }

    /// Smoothing spline with parameter `lam` and `weights` (N,) or None; returns the spline,
    /// the rotation angle to each keyframe (N,) and the trace of the influence matrix (None
    /// unless `influence`).
    #[staticmethod]
    #[pyo3(signature = (times, quaternions, lam, weights=None, workers=1, influence=true))]
    fn smooth<'py>(
        py: Python<'py>,
        times: PyReadonlyArray1<'_, f64>,
        quaternions: PyReadonlyArray2<'_, f64>,
        lam: f64,
        weights: Option<Vec<f64>>,
        workers: isize,
        influence: bool,
    ) -> PyResult<(Self, Bound<'py, PyArray1<f64>>, Option<f64>)> {
        let pool = pool(workers)?;
        let times = times.as_array().to_vec();
        let rotations =
            riemcubic::so3::unit_quaternions_xyzw(&rows::<4>("rotations", &quaternions)?)
                .map_err(to_py_err)?;
        let smoothed = py
            .detach(|| {
                pool.install(|| {
                    RotationSpline::smooth(&times, &rotations, lam, weights.as_deref(), influence)
                })
            })
            .map_err(to_py_err)?;
        let residuals = PyArray1::from_vec(py, smoothed.residuals);
        Ok((
            Self {
                inner: smoothed.spline,
                pool,
            },
            residuals,
            smoothed.influence,
        ))
    }

    /// Samples `quantity` at `times`: an (M, 4) array of (x, y, z, w) quaternions for
    /// 'rotation', else (M, 3); `extrapolate` says what times outside the span give.
    #[pyo3(signature = (times, quantity, frame, extrapolate="refuse"))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        times: PyReadonlyArray1<'py, f64>,
        quantity: &str,
        frame: &str,
        extrapolate: &str,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let quantity = parse_quantity(quantity)?;
        let frame = parse_frame(frame)?;
        let extrapolate = parse_extrapolate(extrapolate)?;
        let times = times.as_array().to_vec();
        let spline = &self.inner;
        sampled(py, times.len(), quantity.width(), |buffer| {
            // One worker: evaluate here rather than wake the pool's thread (microseconds a call).
            if self.pool.current_num_threads() == 1 {
                spline.extrapolate_into_on_this_thread(&times, quantity, frame, extrapolate, buffer)
            } else {
                self.pool.install(|| {
                    spline.extrapolate_into(&times, quantity, frame, extrapolate, buffer)
                })
            }
        })
    }

    /// Phi over the whole span.
    fn energy(&self) -> f64 {
        self.inner.energy()
    }

    /// Phi on each interval.
    fn interval_energies<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.interval_energies().into_pyarray(py)
    }

    /// Body angular velocities at the knots, (N, 3).
    fn knot_angular_velocities<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        table(
            py,
            self.inner
                .knot_angular_velocities()
                .iter()
                .map(|v| (*v).into()),
        )
    }

    /// The knot times.
    fn times<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.times().to_vec().into_pyarray(py)
    }

    /// The spline as versioned, checksummed bytes: its knots and solved dense output.
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.to_bytes())
    }

    /// The spline saved by `to_bytes`, evaluating with `workers` threads.
    #[staticmethod]
    #[pyo3(signature = (data, workers=1))]
    fn from_bytes(data: &[u8], workers: isize) -> PyResult<Self> {
        let inner = RotationSpline::from_bytes(data).map_err(to_py_err)?;
        Ok(Self {
            inner,
            pool: pool(workers)?,
        })
    }

    /// Pickles as its bytes and its number of threads.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let threads = self.pool.current_num_threads() as isize;
        reduced::<Self>(py, (self.to_bytes(py), threads))
    }
}

/// `(cls.from_bytes, args)`: how a core pickles.
fn reduced<'py, T: pyo3::PyTypeInfo>(
    py: Python<'py>,
    args: impl IntoPyObject<'py>,
) -> PyResult<Bound<'py, PyTuple>> {
    let load = py.get_type::<T>().getattr("from_bytes")?;
    (load, args).into_pyobject(py)
}

/// The rows of an (N, m) array as vectors.
fn dynamic_rows(array: &PyReadonlyArray2<'_, f64>) -> Vec<DVector<f64>> {
    array
        .as_array()
        .rows()
        .into_iter()
        .map(|r| DVector::from_iterator(r.len(), r.iter().copied()))
        .collect()
}

/// A spline on one of the model spaces.
#[derive(Clone)]
enum AnySpline {
    Euclidean(ManifoldSpline<Euclidean>),
    Sphere(ManifoldSpline<Sphere>),
    Hyperbolic(ManifoldSpline<Hyperbolic>),
}

/// Runs `$body` with `$s` bound to the spline inside an `AnySpline`.
macro_rules! with_spline {
    ($any:expr, $s:ident => $body:expr) => {
        match $any {
            AnySpline::Euclidean($s) => $body,
            AnySpline::Sphere($s) => $body,
            AnySpline::Hyperbolic($s) => $body,
        }
    };
}

/// A model space by name and dimension.
#[derive(Clone, Copy)]
enum Space {
    Euclidean(usize),
    Sphere(usize),
    Hyperbolic(usize),
}

fn parse_space(kind: &str, n: usize) -> PyResult<Space> {
    match kind {
        "euclidean" if n >= 1 => Ok(Space::Euclidean(n)),
        "sphere" if n >= 2 => Ok(Space::Sphere(n)),
        "hyperbolic" if n >= 2 => Ok(Space::Hyperbolic(n)),
        _ => Err(PyValueError::new_err(format!(
            "no manifold {kind:?} of dimension {n}"
        ))),
    }
}

/// Builds a spline on `space` with `$build`, an expression in the manifold `$m` (a macro,
/// since closures cannot be generic).
macro_rules! on_space {
    ($space:expr, $m:ident => $build:expr) => {
        match $space {
            Space::Euclidean(n) => {
                let $m = Euclidean::new(n);
                $build.map(AnySpline::Euclidean)
            }
            Space::Sphere(n) => {
                let $m = Sphere::new(n);
                $build.map(AnySpline::Sphere)
            }
            Space::Hyperbolic(n) => {
                let $m = Hyperbolic::new(n);
                $build.map(AnySpline::Hyperbolic)
            }
        }
    };
}

fn parse_curve_quantity(quantity: &str) -> PyResult<CurveQuantity> {
    match quantity {
        "point" => Ok(CurveQuantity::Point),
        "velocity" => Ok(CurveQuantity::Velocity),
        "acceleration" => Ok(CurveQuantity::Acceleration),
        "jerk" => Ok(CurveQuantity::Jerk),
        _ => Err(PyValueError::new_err(format!(
            "unknown quantity {quantity:?}"
        ))),
    }
}

/// The compiled manifold spline; `riemcubic.ManifoldSpline` wraps it.
#[pyclass(module = "riemcubic._core", frozen)]
struct ManifoldSplineCore {
    inner: AnySpline,
}

#[pymethods]
impl ManifoldSplineCore {
    /// Hermite spline on the space `kind` ('euclidean', 'sphere', 'hyperbolic') of dimension
    /// `n`, from times (N,), points (N, m) and velocities (N, m). `tol` is checked as for the
    /// other splines; the manifold solver runs at its default accuracy, which meets any `tol`.
    #[staticmethod]
    #[pyo3(signature = (kind, n, times, points, velocities, project, tol=None))]
    #[allow(clippy::too_many_arguments)]
    fn hermite(
        py: Python<'_>,
        kind: &str,
        n: usize,
        times: PyReadonlyArray1<'_, f64>,
        points: PyReadonlyArray2<'_, f64>,
        velocities: PyReadonlyArray2<'_, f64>,
        project: bool,
        tol: Option<f64>,
    ) -> PyResult<Self> {
        tolerance(tol)?;
        let space = parse_space(kind, n)?;
        let times = times.as_array().to_vec();
        let (points, velocities) = (dynamic_rows(&points), dynamic_rows(&velocities));
        let inner = py
            .detach(|| {
                on_space!(space, m => ManifoldSpline::hermite(m, &times, &points, &velocities, project))
            })
            .map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// C2 spline; `bc` is 'natural', 'clamped' (with `start`, `end`) or 'periodic'; `tol` as
    /// for [`Self::hermite`].
    #[staticmethod]
    #[pyo3(signature = (kind, n, times, points, bc, project, start=None, end=None, tol=None))]
    #[allow(clippy::too_many_arguments)]
    fn interpolate(
        py: Python<'_>,
        kind: &str,
        n: usize,
        times: PyReadonlyArray1<'_, f64>,
        points: PyReadonlyArray2<'_, f64>,
        bc: &str,
        project: bool,
        start: Option<Vec<f64>>,
        end: Option<Vec<f64>>,
        tol: Option<f64>,
    ) -> PyResult<Self> {
        tolerance(tol)?;
        let ends = match (bc, start, end) {
            ("natural", _, _) => ManifoldEnds::Natural,
            ("periodic", _, _) => ManifoldEnds::Periodic,
            ("clamped", Some(s), Some(e)) => ManifoldEnds::Clamped {
                start: DVector::from_vec(s),
                end: DVector::from_vec(e),
            },
            ("clamped", _, _) => {
                return Err(PyValueError::new_err(
                    "bc='clamped' needs both end velocities",
                ))
            }
            _ => return Err(PyValueError::new_err(format!("unknown bc {bc:?}"))),
        };
        let space = parse_space(kind, n)?;
        let times = times.as_array().to_vec();
        let points = dynamic_rows(&points);
        let inner = py
            .detach(|| {
                on_space!(space, m => ManifoldSpline::interpolate(m, &times, &points, ends.clone(), project))
            })
            .map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// Smoothing spline on the space `kind` of dimension `n` with parameter `lam` and `weights`
    /// (N,) or None; returns the spline, the geodesic distance to each keyframe (N,) and the
    /// trace of the influence matrix (None unless `influence`).
    #[staticmethod]
    #[pyo3(signature = (kind, n, times, points, lam, project, weights=None, influence=true))]
    #[allow(clippy::too_many_arguments)]
    fn smooth<'py>(
        py: Python<'py>,
        kind: &str,
        n: usize,
        times: PyReadonlyArray1<'_, f64>,
        points: PyReadonlyArray2<'_, f64>,
        lam: f64,
        project: bool,
        weights: Option<Vec<f64>>,
        influence: bool,
    ) -> PyResult<(Self, Bound<'py, PyArray1<f64>>, Option<f64>)> {
        let space = parse_space(kind, n)?;
        let times = times.as_array().to_vec();
        let points = dynamic_rows(&points);
        let (mut residuals, mut trace) = (Vec::new(), None);
        let inner = py
            .detach(|| {
                on_space!(space, m => ManifoldSpline::smooth(m, &times, &points, lam, weights.as_deref(), project, influence)
                    .map(|s| {
                        (residuals, trace) = (s.residuals, s.influence);
                        s.spline
                    }))
            })
            .map_err(to_py_err)?;
        Ok((Self { inner }, PyArray1::from_vec(py, residuals), trace))
    }

    /// Samples `quantity` ('point', 'velocity', 'acceleration', 'jerk') at `times`: (M, m);
    /// `extrapolate` says what times outside the span give.
    #[pyo3(signature = (times, quantity, extrapolate="refuse"))]
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        times: PyReadonlyArray1<'py, f64>,
        quantity: &str,
        extrapolate: &str,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let quantity = parse_curve_quantity(quantity)?;
        let extrapolate = parse_extrapolate(extrapolate)?;
        let times = times.as_array().to_vec();
        let width = with_spline!(&self.inner, s => s.knot_velocities()[0].len());
        sampled(
            py,
            times.len(),
            width,
            |buffer| with_spline!(&self.inner, s => s.extrapolate_into(&times, quantity, extrapolate, buffer)),
        )
    }

    /// Phi over the whole span.
    fn energy(&self) -> f64 {
        with_spline!(&self.inner, s => s.energy())
    }

    /// Phi on each interval.
    fn interval_energies<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        with_spline!(&self.inner, s => s.interval_energies()).into_pyarray(py)
    }

    /// Velocities at the knots, (N, m).
    fn knot_velocities<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray2<f64>> {
        let rows = with_spline!(&self.inner, s => s.knot_velocities().to_vec());
        let width = rows[0].len();
        let flat: Vec<f64> = rows.iter().flat_map(|r| r.iter().copied()).collect();
        numpy::ndarray::Array2::from_shape_vec((rows.len(), width), flat)
            .expect("N rows of m values")
            .into_pyarray(py)
    }

    /// The knot times.
    fn times<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        with_spline!(&self.inner, s => s.times().to_vec()).into_pyarray(py)
    }

    /// The spline as versioned, checksummed bytes: its manifold, knots and solved dense output.
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &with_spline!(&self.inner, s => s.to_bytes()))
    }

    /// The spline on the space `kind` of dimension `n` saved by `to_bytes`.
    #[staticmethod]
    fn from_bytes(kind: &str, n: usize, data: &[u8]) -> PyResult<Self> {
        let inner = on_space!(parse_space(kind, n)?, m => ManifoldSpline::from_bytes(m, data))
            .map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// Pickles as its space and bytes.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        let (kind, n) = match &self.inner {
            AnySpline::Euclidean(s) => ("euclidean", s.manifold().dimension()),
            AnySpline::Sphere(s) => ("sphere", s.manifold().dimension()),
            AnySpline::Hyperbolic(s) => ("hyperbolic", s.manifold().dimension()),
        };
        reduced::<Self>(py, (kind, n, self.to_bytes(py)))
    }
}

/// The compiled pose spline; `riemcubic.PoseSpline` wraps it.
#[pyclass(module = "riemcubic._core", frozen)]
struct PoseSplineCore {
    inner: PoseSpline,
}

#[pymethods]
impl PoseSplineCore {
    /// Hermite pose spline from times (N,), positions (N, 3), quaternions (N, 4) as
    /// (x, y, z, w), linear velocities (N, 3) and body angular velocities (N, 3).
    #[staticmethod]
    #[pyo3(signature = (times, positions, quaternions, linear_velocities, angular_velocities, length_scale, tol=None))]
    #[allow(clippy::too_many_arguments)]
    fn hermite(
        py: Python<'_>,
        times: PyReadonlyArray1<'_, f64>,
        positions: PyReadonlyArray2<'_, f64>,
        quaternions: PyReadonlyArray2<'_, f64>,
        linear_velocities: PyReadonlyArray2<'_, f64>,
        angular_velocities: PyReadonlyArray2<'_, f64>,
        length_scale: f64,
        tol: Option<f64>,
    ) -> PyResult<Self> {
        let tol = tolerance(tol)?;
        let times = times.as_array().to_vec();
        let positions = vectors("positions", &positions)?;
        let rotations =
            riemcubic::so3::unit_quaternions_xyzw(&rows::<4>("rotations", &quaternions)?)
                .map_err(to_py_err)?;
        let linear = vectors("linear_velocities", &linear_velocities)?;
        let angular = vectors("angular_velocities", &angular_velocities)?;
        let inner = py
            .detach(|| {
                PoseSpline::hermite_with_tolerance(
                    &times,
                    &positions,
                    &rotations,
                    &linear,
                    &angular,
                    length_scale,
                    tol,
                )
            })
            .map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// C2 pose spline; `bc` is 'natural', 'clamped' (with `ends` = (linear start, linear end,
    /// angular start, angular end)) or 'periodic'.
    #[staticmethod]
    #[pyo3(signature = (times, positions, quaternions, bc, length_scale, ends=None, tol=None))]
    #[allow(clippy::too_many_arguments)]
    fn interpolate(
        py: Python<'_>,
        times: PyReadonlyArray1<'_, f64>,
        positions: PyReadonlyArray2<'_, f64>,
        quaternions: PyReadonlyArray2<'_, f64>,
        bc: &str,
        length_scale: f64,
        ends: Option<[[f64; 3]; 4]>,
        tol: Option<f64>,
    ) -> PyResult<Self> {
        let tol = tolerance(tol)?;
        let ends = match (bc, ends) {
            ("natural", _) => PoseEnds::Natural,
            ("periodic", _) => PoseEnds::Periodic,
            ("clamped", Some([a, b, c, d])) => PoseEnds::Clamped {
                linear_start: a.into(),
                linear_end: b.into(),
                angular_start: c.into(),
                angular_end: d.into(),
            },
            ("clamped", None) => {
                return Err(PyValueError::new_err(
                    "bc='clamped' needs the end velocities",
                ))
            }
            _ => return Err(PyValueError::new_err(format!("unknown bc {bc:?}"))),
        };
        let times = times.as_array().to_vec();
        let positions = vectors("positions", &positions)?;
        let rotations =
            riemcubic::so3::unit_quaternions_xyzw(&rows::<4>("rotations", &quaternions)?)
                .map_err(to_py_err)?;
        let inner = py
            .detach(|| {
                PoseSpline::interpolate_with_tolerance(
                    &times,
                    &positions,
                    &rotations,
                    ends,
                    length_scale,
                    tol,
                )
            })
            .map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// Smoothing pose spline with parameter `lam` and `weights` (N,) or None; returns the
    /// spline, the position distances then rotation angles to the keyframes (2N,) and the
    /// trace of the influence matrix (None unless `influence`).
    #[staticmethod]
    #[pyo3(signature = (times, positions, quaternions, lam, length_scale, weights=None, influence=true))]
    #[allow(clippy::too_many_arguments)]
    fn smooth<'py>(
        py: Python<'py>,
        times: PyReadonlyArray1<'_, f64>,
        positions: PyReadonlyArray2<'_, f64>,
        quaternions: PyReadonlyArray2<'_, f64>,
        lam: f64,
        length_scale: f64,
        weights: Option<Vec<f64>>,
        influence: bool,
    ) -> PyResult<(Self, Bound<'py, PyArray1<f64>>, Option<f64>)> {
        let times = times.as_array().to_vec();
        let positions = vectors("positions", &positions)?;
        let rotations =
            riemcubic::so3::unit_quaternions_xyzw(&rows::<4>("rotations", &quaternions)?)
                .map_err(to_py_err)?;
        let smoothed = py
            .detach(|| {
                PoseSpline::smooth(
                    &times,
                    &positions,
                    &rotations,
                    lam,
                    weights.as_deref(),
                    length_scale,
                    influence,
                )
            })
            .map_err(to_py_err)?;
        let residuals = PyArray1::from_vec(py, smoothed.residuals);
        Ok((
            Self {
                inner: smoothed.spline,
            },
            residuals,
            smoothed.influence,
        ))
    }

    /// The position part.
    fn position(&self) -> ManifoldSplineCore {
        ManifoldSplineCore {
            inner: AnySpline::Euclidean(self.inner.position_spline().clone()),
        }
    }

    /// The orientation part.
    fn orientation(&self) -> PyResult<RotationSplineCore> {
        Ok(RotationSplineCore {
            inner: self.inner.orientation_spline().clone(),
            pool: pool(1)?,
        })
    }

    /// The length scale L.
    fn length_scale(&self) -> f64 {
        self.inner.length_scale()
    }

    /// Phi = Phi_rotation + Phi_position / L^2 over the whole span.
    fn energy(&self) -> f64 {
        self.inner.energy()
    }

    /// The spline as versioned, checksummed bytes: both parts and the length scale.
    fn to_bytes<'py>(&self, py: Python<'py>) -> Bound<'py, PyBytes> {
        PyBytes::new(py, &self.inner.to_bytes())
    }

    /// The spline saved by `to_bytes`.
    #[staticmethod]
    fn from_bytes(data: &[u8]) -> PyResult<Self> {
        let inner = PoseSpline::from_bytes(data).map_err(to_py_err)?;
        Ok(Self { inner })
    }

    /// Pickles as its bytes.
    fn __reduce__<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyTuple>> {
        reduced::<Self>(py, (self.to_bytes(py),))
    }

    /// Phi on each interval.
    fn interval_energies<'py>(&self, py: Python<'py>) -> Bound<'py, PyArray1<f64>> {
        self.inner.interval_energies().into_pyarray(py)
    }
}

fn vector3(name: &'static str, v: Vec<f64>) -> PyResult<Vector3<f64>> {
    if v.len() != 3 {
        return Err(PyValueError::new_err(format!(
            "`{name}` must have 3 components, got {}",
            v.len()
        )));
    }
    Ok(Vector3::new(v[0], v[1], v[2]))
}

/// Integrates (4.2) `w'' = w' x w + c` with `x' = x hat(w)`, `x(0) = I`; returns w, w' (M, 3)
/// and the rotations as (x, y, z, w) quaternions (M, 4).
#[pyfunction]
#[allow(clippy::type_complexity)]
fn integrate_reduced<'py>(
    py: Python<'py>,
    w0: Vec<f64>,
    dw0: Vec<f64>,
    c: Vec<f64>,
    times: PyReadonlyArray1<'py, f64>,
) -> PyResult<(
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray2<f64>>,
)> {
    let (w0, dw0, c) = (vector3("w0", w0)?, vector3("dw0", dw0)?, vector3("c", c)?);
    let times = times.as_array().to_vec();
    let samples = py
        .detach(|| riemcubic::integrate_reduced(w0, dw0, c, &times))
        .map_err(to_py_err)?;
    Ok((
        table(py, samples.iter().map(|s| s.w.into())),
        table(py, samples.iter().map(|s| s.dw.into())),
        table(py, samples.iter().map(|s| s.rotation.coords.into())),
    ))
}

/// The extension's allocator: glibc's malloc returns the large work arrays of a construction
/// to the system when it frees them and faults them in afresh on the next one (measured at
/// N = 1e5 keyframes: 150k page faults and 0.2-0.35 s of system time per natural spline, a
/// fifth of its time), where mimalloc keeps them for reuse (about 3k faults).
#[global_allocator]
static GLOBAL: mimalloc::MiMalloc = mimalloc::MiMalloc;

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<RotationSplineCore>()?;
    m.add_class::<ManifoldSplineCore>()?;
    m.add_class::<PoseSplineCore>()?;
    m.add_function(wrap_pyfunction!(integrate_reduced, m)?)?;
    m.add("SolverError", m.py().get_type::<SolverError>())?;
    Ok(())
}
