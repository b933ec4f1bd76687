//! Python bindings of the `riemcubic` core: conversions and error mapping only.

use std::collections::HashMap;
use std::sync::{Arc, Mutex, OnceLock};

use nalgebra::Vector3;
use numpy::{IntoPyArray, PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::exceptions::{PyRuntimeError, PyValueError};
use pyo3::prelude::*;
use riemcubic::{EndConditions, Error, Frame, Quantity, RotationSpline};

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
        Error::HermiteFailed { .. } | Error::SplineFailed { .. } => {
            SolverError::new_err(error.to_string())
        }
        _ => PyValueError::new_err(error.to_string()),
    }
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

fn parse_frame(frame: &str) -> PyResult<Frame> {
    match frame {
        "body" => Ok(Frame::Body),
        "spatial" => Ok(Frame::Spatial),
        _ => Err(PyValueError::new_err(format!(
            "`frame` must be 'body' or 'spatial', got {frame:?}"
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
    #[pyo3(signature = (times, quaternions, angular_velocities, workers=1))]
    fn hermite(
        py: Python<'_>,
        times: PyReadonlyArray1<'_, f64>,
        quaternions: PyReadonlyArray2<'_, f64>,
        angular_velocities: PyReadonlyArray2<'_, f64>,
        workers: isize,
    ) -> PyResult<Self> {
        let pool = pool(workers)?;
        let times = times.as_array().to_vec();
        let rotations =
            riemcubic::so3::unit_quaternions_xyzw(&rows::<4>("rotations", &quaternions)?)
                .map_err(to_py_err)?;
        let velocities = vectors("angular_velocities", &angular_velocities)?;
        let inner = py
            .detach(|| pool.install(|| RotationSpline::hermite(&times, &rotations, &velocities)))
            .map_err(to_py_err)?;
        Ok(Self { inner, pool })
    }

    /// C2 spline; `bc` is 'natural', 'clamped' (with body `start`, `end`) or 'periodic'.
    #[staticmethod]
    #[pyo3(signature = (times, quaternions, bc, start=None, end=None, workers=1))]
    fn interpolate(
        py: Python<'_>,
        times: PyReadonlyArray1<'_, f64>,
        quaternions: PyReadonlyArray2<'_, f64>,
        bc: &str,
        start: Option<[f64; 3]>,
        end: Option<[f64; 3]>,
        workers: isize,
    ) -> PyResult<Self> {
        let pool = pool(workers)?;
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
            .detach(|| pool.install(|| RotationSpline::interpolate(&times, &rotations, ends)))
            .map_err(to_py_err)?;
        Ok(Self { inner, pool })
    }

    /// Samples `quantity` at `times`: an (M, 4) array of (x, y, z, w) quaternions for
    /// 'rotation', else (M, 3).
    fn evaluate<'py>(
        &self,
        py: Python<'py>,
        times: PyReadonlyArray1<'py, f64>,
        quantity: &str,
        frame: &str,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let quantity = parse_quantity(quantity)?;
        let frame = parse_frame(frame)?;
        let times = times.as_array().to_vec();
        let out = PyArray2::<f64>::zeros(py, [times.len(), quantity.width()], false);
        {
            let mut write = out.readwrite();
            let buffer = write
                .as_slice_mut()
                .map_err(|e| PyRuntimeError::new_err(e.to_string()))?;
            py.detach(|| {
                self.pool
                    .install(|| self.inner.evaluate_into(&times, quantity, frame, buffer))
            })
            .map_err(to_py_err)?;
        }
        Ok(out)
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

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_class::<RotationSplineCore>()?;
    m.add_function(wrap_pyfunction!(integrate_reduced, m)?)?;
    m.add("SolverError", m.py().get_type::<SolverError>())?;
    Ok(())
}
