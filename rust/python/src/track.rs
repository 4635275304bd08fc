//! Bindings of echovox_core::register::track: the bone tracker.

use echovox_core::register::track::{BoneTracker, TrackState, TrackStatus, TrackerOptions};
use numpy::{PyArray1, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::spatial::{as_points, icp_options, points_of, pose_of, IcpArgs, PySurfaceModel};
use crate::{slice_of, value_error};

fn status_name(s: TrackStatus) -> &'static str {
    match s {
        TrackStatus::Tracked => "tracked",
        TrackStatus::SpeedLimited => "speed_limited",
        TrackStatus::Implausible => "implausible",
        TrackStatus::TooFewPoints => "too_few_points",
        TrackStatus::TooFewCorrespondences => "too_few_correspondences",
        TrackStatus::Degenerate => "degenerate",
        TrackStatus::BadTimestamp => "bad_timestamp",
    }
}

/// The status names, by code (the codes `update_many` returns).
#[pyfunction]
pub fn track_status_names() -> Vec<&'static str> {
    [
        TrackStatus::Tracked,
        TrackStatus::SpeedLimited,
        TrackStatus::Implausible,
        TrackStatus::TooFewPoints,
        TrackStatus::TooFewCorrespondences,
        TrackStatus::Degenerate,
        TrackStatus::BadTimestamp,
    ]
    .into_iter()
    .map(status_name)
    .collect()
}

#[pyclass(module = "echovox._core", name = "BoneTracker")]
pub struct PyBoneTracker {
    model: Py<PySurfaceModel>,
    inner: BoneTracker,
}

/// A frame's state as Python's TrackState holds it (the anatomical frame, None here, is added
/// there).
type State<'py> =
    (Bound<'py, numpy::PyArray2<f64>>, &'static str, f64, f64, usize, bool, f64, usize, bool, Option<bool>);

#[pymethods]
impl PyBoneTracker {
    #[new]
    #[pyo3(signature = (model, init, max_speed, jitter, min_points, options))]
    fn new(
        model: Py<PySurfaceModel>,
        init: PyReadonlyArray2<'_, f64>,
        max_speed: f64,
        jitter: f64,
        min_points: usize,
        options: IcpArgs,
    ) -> PyResult<Self> {
        let icp = icp_options(options)?;
        let inner = BoneTracker::new(&pose_of(&init, "init")?, TrackerOptions { icp, max_speed, jitter, min_points })
            .map_err(value_error)?;
        Ok(PyBoneTracker { model, inner })
    }

    /// (transform, status, timestamp, rms, iterations, kept_previous, speed, inliers, converged)
    #[pyo3(signature = (points, weights, timestamp))]
    fn update<'py>(
        &mut self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        weights: Option<PyReadonlyArray1<'py, f64>>,
        timestamp: f64,
    ) -> PyResult<State<'py>> {
        let p = points_of(&points, "points")?;
        let w = weights.as_ref().map(|w| slice_of(w, "weights")).transpose()?;
        let model = &self.model.get().inner;
        let inner = &mut self.inner;
        let s = py.detach(|| inner.update(model, p, w, timestamp)).map_err(value_error)?;
        Ok((
            crate::matrix4(py, &s.transform),
            status_name(s.status),
            s.timestamp,
            s.rms,
            s.iterations,
            s.kept_previous,
            s.speed,
            s.inliers,
            s.converged,
            None,
        ))
    }

    /// A recorded series: points (F, N, 3), weights (F, N) or None, timestamps (F,). Returns
    /// (transforms (F, 4, 4), status codes, rms, iterations, kept_previous, speed, inliers,
    /// converged).
    #[pyo3(signature = (points, weights, timestamps))]
    #[allow(clippy::type_complexity)]
    fn update_many<'py>(
        &mut self,
        py: Python<'py>,
        points: PyReadonlyArray3<'py, f64>,
        weights: Option<PyReadonlyArray2<'py, f64>>,
        timestamps: PyReadonlyArray1<'py, f64>,
    ) -> PyResult<(
        Bound<'py, numpy::PyArray3<f64>>,
        Bound<'py, PyArray1<i8>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<u32>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<u32>>,
        Bound<'py, PyArray1<bool>>,
    )> {
        let shape = points.shape().to_vec();
        if shape[2] != 3 {
            return Err(PyValueError::new_err(format!("points must have shape (F, N, 3), got {shape:?}")));
        }
        let (f, n) = (shape[0], shape[1]);
        if timestamps.len() != f {
            return Err(PyValueError::new_err(format!(
                "timestamps must hold one time per frame ({f}), got {}",
                timestamps.len()
            )));
        }
        if let Some(w) = &weights {
            if w.shape() != [f, n] {
                return Err(PyValueError::new_err(format!("weights must have shape ({f}, {n}), got {:?}", w.shape())));
            }
        }
        let pts = as_points(slice_of(&points, "points")?);
        let w = weights.as_ref().map(|w| slice_of(w, "weights")).transpose()?;
        let t = slice_of(&timestamps, "timestamps")?;
        let model = &self.model.get().inner;
        let inner = &mut self.inner;
        let states: Vec<TrackState> = py
            .detach(|| {
                (0..f)
                    .map(|k| inner.update(model, &pts[k * n..(k + 1) * n], w.map(|w| &w[k * n..(k + 1) * n]), t[k]))
                    .collect::<Result<Vec<_>, _>>()
            })
            .map_err(value_error)?;
        let mut m = Vec::with_capacity(16 * f);
        for s in &states {
            m.extend_from_slice(&s.transform);
        }
        Ok((
            PyArray1::from_vec(py, m).reshape([f, 4, 4])?,
            PyArray1::from_vec(py, states.iter().map(|s| s.status as i8).collect()),
            PyArray1::from_vec(py, states.iter().map(|s| s.rms).collect()),
            PyArray1::from_vec(py, states.iter().map(|s| s.iterations as u32).collect()),
            PyArray1::from_vec(py, states.iter().map(|s| s.kept_previous).collect()),
            PyArray1::from_vec(py, states.iter().map(|s| s.speed).collect()),
            PyArray1::from_vec(py, states.iter().map(|s| s.inliers as u32).collect()),
            PyArray1::from_vec(py, states.iter().map(|s| s.converged).collect()),
        ))
    }

    /// The last accepted pose.
    #[getter]
    fn pose<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, numpy::PyArray2<f64>>> {
        Ok(crate::matrix4(py, &self.inner.pose()))
    }

    #[getter]
    fn last_time(&self) -> Option<f64> {
        self.inner.last_time()
    }

    fn reset(&mut self, pose: PyReadonlyArray2<'_, f64>) -> PyResult<()> {
        self.inner.reset(&pose_of(&pose, "pose")?).map_err(value_error)
    }
}
