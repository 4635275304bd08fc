//! PyO3 bindings of echovox-core. Thin by design: each function checks shapes, borrows numpy
//! memory as slices, releases the GIL around the engine call, and turns every engine error
//! into a Python `ValueError`. No algorithm lives here.

use echovox_core::{filter, register, resample, CoreError};
use numpy::{
    PyArray1, PyArray2, PyArray3, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

mod amode;
mod calib;
mod codec;
mod distance;
mod interrupt;
mod prereg;
mod render;
mod spatial;
mod track;
mod volume;

/// An engine error as a Python exception: a cancelled call as the interrupt that stopped it,
/// anything else as a ValueError.
pub(crate) fn value_error(e: CoreError) -> PyErr {
    if e.is_cancelled() {
        return interrupt::interrupted();
    }
    PyValueError::new_err(e.0)
}

/// Borrows a C-contiguous array as a slice, or says which argument is not contiguous.
pub(crate) fn slice_of<'a, T: numpy::Element, D: numpy::ndarray::Dimension>(
    a: &'a numpy::PyReadonlyArray<'_, T, D>,
    name: &str,
) -> PyResult<&'a [T]> {
    a.as_slice().map_err(|_| PyValueError::new_err(format!("{name} must be a C-contiguous array")))
}

/// A 4x4 row-major matrix as a (4, 4) array (one allocation, no reshape).
pub(crate) fn matrix4<'py>(py: Python<'py>, m: &[f64; 16]) -> Bound<'py, numpy::PyArray2<f64>> {
    use numpy::IntoPyArray;
    numpy::ndarray::Array2::from_shape_vec((4, 4), m.to_vec()).expect("16 values").into_pyarray(py)
}

#[pyfunction]
#[pyo3(signature = (times, poses, query_times, max_gap))]
fn resample_poses<'py>(
    py: Python<'py>,
    times: PyReadonlyArray1<'py, f64>,
    poses: PyReadonlyArray3<'py, f64>,
    query_times: PyReadonlyArray1<'py, f64>,
    max_gap: f64,
) -> PyResult<(Bound<'py, PyArray3<f64>>, Bound<'py, PyArray1<bool>>)> {
    let shape = poses.shape();
    if shape[1] != 4 || shape[2] != 4 || shape[0] != times.len() {
        return Err(PyValueError::new_err(format!(
            "poses must have shape ({}, 4, 4) to match times, got {:?}",
            times.len(),
            shape
        )));
    }
    let (t, p, q) = (slice_of(&times, "times")?, slice_of(&poses, "poses")?, slice_of(&query_times, "query_times")?);
    let nq = q.len();
    let out = PyArray3::<f64>::zeros(py, [nq, 4, 4], false);
    let valid = PyArray1::<bool>::from_vec(py, vec![false; nq]);
    {
        // SAFETY: both arrays were created above and are not shared with Python yet
        let (o, v) = unsafe { (out.as_slice_mut()?, valid.as_slice_mut()?) };
        py.detach(|| resample::resample_poses(t, p, q, max_gap, o, v)).map_err(value_error)?;
    }
    Ok((out, valid))
}

/// A pose stream that grows as samples arrive (echovox_core::resample::Trajectory).
#[pyclass(module = "echovox._core", name = "Trajectory")]
struct PyTrajectory {
    inner: resample::Trajectory,
}

#[pymethods]
impl PyTrajectory {
    #[new]
    fn new(times: PyReadonlyArray1<'_, f64>, poses: PyReadonlyArray3<'_, f64>) -> PyResult<Self> {
        let shape = poses.shape();
        if shape[1] != 4 || shape[2] != 4 || shape[0] != times.len() {
            return Err(PyValueError::new_err(format!(
                "poses must have shape ({}, 4, 4) to match times, got {:?}",
                times.len(),
                shape
            )));
        }
        let inner =
            resample::Trajectory::new(slice_of(&times, "times")?, slice_of(&poses, "poses")?).map_err(value_error)?;
        Ok(PyTrajectory { inner })
    }

    fn __len__(&self) -> usize {
        self.inner.len()
    }

    #[getter]
    fn last_time(&self) -> Option<f64> {
        self.inner.last_time()
    }

    fn append(&mut self, time: f64, pose: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        if pose.shape() != [4, 4] {
            return Err(PyValueError::new_err(format!("pose must have shape (4, 4), got {:?}", pose.shape())));
        }
        let p: [f64; 16] = slice_of(&pose, "pose")?.try_into().expect("4 x 4");
        self.inner.append(time, &p).map_err(value_error)
    }

    fn at<'py>(
        &self,
        py: Python<'py>,
        query_times: PyReadonlyArray1<'py, f64>,
        max_gap: f64,
    ) -> PyResult<(Bound<'py, PyArray3<f64>>, Bound<'py, PyArray1<bool>>)> {
        let q = slice_of(&query_times, "query_times")?;
        let nq = q.len();
        let out = PyArray3::<f64>::zeros(py, [nq, 4, 4], false);
        let valid = PyArray1::<bool>::from_vec(py, vec![false; nq]);
        {
            // SAFETY: both arrays were created above and are not shared with Python yet
            let (o, v) = unsafe { (out.as_slice_mut()?, valid.as_slice_mut()?) };
            self.inner.at(q, max_gap, o, v).map_err(value_error)?;
        }
        Ok((out, valid))
    }
}

#[pyfunction]
#[pyo3(signature = (times, query_times))]
fn nearest_indices<'py>(
    py: Python<'py>,
    times: PyReadonlyArray1<'py, f64>,
    query_times: PyReadonlyArray1<'py, f64>,
) -> PyResult<(Bound<'py, PyArray1<i64>>, Bound<'py, PyArray1<f64>>)> {
    let (t, q) = (slice_of(&times, "times")?, slice_of(&query_times, "query_times")?);
    let mut index = vec![0usize; q.len()];
    let dt = PyArray1::<f64>::zeros(py, [q.len()], false);
    {
        // SAFETY: created above, not shared yet
        let d = unsafe { dt.as_slice_mut()? };
        py.detach(|| resample::nearest_indices(t, q, &mut index, d)).map_err(value_error)?;
    }
    let index: Vec<i64> = index.into_iter().map(|i| i as i64).collect();
    Ok((PyArray1::from_vec(py, index), dt))
}

#[pyfunction]
#[pyo3(signature = (x, window, polyorder, deriv, delta))]
fn savgol<'py>(
    py: Python<'py>,
    x: PyReadonlyArray2<'py, f64>,
    window: usize,
    polyorder: usize,
    deriv: usize,
    delta: f64,
) -> PyResult<Bound<'py, PyArray2<f64>>> {
    let (n, m) = (x.shape()[0], x.shape()[1]);
    let xs = slice_of(&x, "x")?;
    let out = PyArray2::<f64>::zeros(py, [n, m], false);
    {
        // SAFETY: created above, not shared yet
        let o = unsafe { out.as_slice_mut()? };
        py.detach(|| filter::savgol(xs, n, m, window, polyorder, deriv, delta, o)).map_err(value_error)?;
    }
    Ok(out)
}

/// Causal Savitzky–Golay filter (see echovox.SavgolStream for the documented Python face).
#[pyclass(module = "echovox._core", name = "SavgolStream")]
struct PySavgolStream {
    inner: filter::SavgolStream,
}

#[pymethods]
impl PySavgolStream {
    #[new]
    fn new(window: usize, polyorder: usize, dim: usize) -> PyResult<Self> {
        Ok(PySavgolStream { inner: filter::SavgolStream::new(window, polyorder, dim).map_err(value_error)? })
    }

    /// One sample: a contiguous float64 vector (anything else raises TypeError, and the Python
    /// face converts it). Called once per sample in live loops, so it skips numpy's borrow
    /// bookkeeping: the sample is copied before anything else runs, with the GIL held.
    fn push<'py>(&mut self, py: Python<'py>, sample: &Bound<'py, PyAny>) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let a = sample
            .cast::<PyArray1<f64>>()
            .map_err(|_| pyo3::exceptions::PyTypeError::new_err("sample must be a float64 vector"))?;
        let dim = self.inner.dim();
        let mut input = [0.0f64; 8];
        let mut heap = Vec::new();
        let s: &mut [f64] = if dim <= 8 {
            &mut input[..dim]
        } else {
            heap.resize(dim, 0.0);
            &mut heap
        };
        // SAFETY: read while the GIL is held and nothing else runs; its length is checked below
        let src =
            unsafe { a.as_slice() }.map_err(|_| pyo3::exceptions::PyTypeError::new_err("sample must be contiguous"))?;
        if src.len() != dim {
            return Err(PyValueError::new_err(format!("sample must hold {dim} values, got {}", src.len())));
        }
        s.copy_from_slice(src);
        let out = PyArray1::<f64>::zeros(py, dim, false);
        // SAFETY: created above, not shared yet
        let o = unsafe { out.as_slice_mut()? };
        self.inner.push(s, o).map_err(value_error)?;
        Ok(out)
    }

    fn reset(&mut self) {
        self.inner.reset();
    }

    #[getter]
    fn window(&self) -> usize {
        self.inner.window()
    }

    #[getter]
    fn dim(&self) -> usize {
        self.inner.dim()
    }

    #[getter]
    fn count(&self) -> usize {
        self.inner.count()
    }
}

/// Closed-form rigid (or similarity) registration of paired points: (transform, scale, fre,
/// residuals).
#[pyfunction]
#[pyo3(signature = (source, target, weights, scale))]
#[allow(clippy::type_complexity)]
fn rigid_register<'py>(
    py: Python<'py>,
    source: PyReadonlyArray2<'py, f64>,
    target: PyReadonlyArray2<'py, f64>,
    weights: Option<PyReadonlyArray1<'py, f64>>,
    scale: bool,
) -> PyResult<(Bound<'py, PyArray2<f64>>, f64, f64, Bound<'py, PyArray1<f64>>)> {
    for (name, a) in [("source", &source), ("target", &target)] {
        if a.shape()[1] != 3 {
            return Err(PyValueError::new_err(format!("{name} must have shape (N, 3), got {:?}", a.shape())));
        }
    }
    let points = |a: &[f64]| -> Vec<[f64; 3]> { a.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect() };
    let (s, t) = (points(slice_of(&source, "source")?), points(slice_of(&target, "target")?));
    let w = weights.as_ref().map(|w| slice_of(w, "weights")).transpose()?;
    let fit = py.detach(|| register::rigid::register(&s, &t, w, scale)).map_err(value_error)?;
    let m = matrix4(py, &fit.transform);
    Ok((m, fit.scale, fit.fre, PyArray1::from_vec(py, fit.residuals)))
}

/// The SIMD level the engine runs ("scalar", "avx2", "avx512").
#[pyfunction]
fn simd_level() -> &'static str {
    echovox_core::simd::level().name()
}

/// Caps the SIMD level at `name` (and at what the CPU has); returns the level that runs.
#[pyfunction]
fn set_simd_level(name: &str) -> PyResult<&'static str> {
    let wanted = echovox_core::simd::Level::parse(name).map_err(value_error)?;
    Ok(echovox_core::simd::set_level(wanted).name())
}

/// The most the CPU supports.
#[pyfunction]
fn best_simd_level() -> &'static str {
    echovox_core::simd::best().name()
}

#[pymodule]
fn _core(m: &Bound<'_, PyModule>) -> PyResult<()> {
    m.add_function(wrap_pyfunction!(resample_poses, m)?)?;
    m.add_function(wrap_pyfunction!(nearest_indices, m)?)?;
    m.add_class::<PyTrajectory>()?;
    m.add_function(wrap_pyfunction!(savgol, m)?)?;
    m.add_function(wrap_pyfunction!(rigid_register, m)?)?;
    m.add_function(wrap_pyfunction!(codec::deflate_frame, m)?)?;
    m.add_function(wrap_pyfunction!(codec::crc64, m)?)?;
    m.add_class::<PySavgolStream>()?;
    m.add_class::<volume::PyReconstructor>()?;
    m.add_function(wrap_pyfunction!(volume::isosurface, m)?)?;
    m.add_function(wrap_pyfunction!(volume::largest_piece, m)?)?;
    m.add_class::<spatial::PySurfaceModel>()?;
    m.add_class::<distance::PyDistanceModel>()?;
    m.add_function(wrap_pyfunction!(spatial::icp_register, m)?)?;
    m.add_function(wrap_pyfunction!(render::render_depth, m)?)?;
    m.add_class::<render::PyPixelGrid>()?;
    m.add_class::<track::PyBoneTracker>()?;
    m.add_class::<amode::PyEchoDetector>()?;
    m.add_class::<amode::PyTwenteDetector>()?;
    m.add_function(wrap_pyfunction!(prereg::landmark_preregister, m)?)?;
    m.add_function(wrap_pyfunction!(prereg::multistart_icp, m)?)?;
    m.add_function(wrap_pyfunction!(track::track_status_names, m)?)?;
    m.add_function(wrap_pyfunction!(calib::hand_eye_motions, m)?)?;
    m.add_function(wrap_pyfunction!(calib::point_target_refine, m)?)?;
    m.add_function(wrap_pyfunction!(calib::hand_eye_poses, m)?)?;
    m.add_function(wrap_pyfunction!(simd_level, m)?)?;
    m.add_function(wrap_pyfunction!(set_simd_level, m)?)?;
    m.add_function(wrap_pyfunction!(best_simd_level, m)?)?;
    m.add_function(wrap_pyfunction!(interrupt::install_interrupt_hook, m)?)?;
    m.add_function(wrap_pyfunction!(interrupt::stop_requested, m)?)?;
    m.add_function(wrap_pyfunction!(interrupt::request_stop, m)?)?;
    m.add_function(wrap_pyfunction!(interrupt::call_progress, m)?)?;
    m.add("__version__", env!("CARGO_PKG_VERSION"))?;
    Ok(())
}
