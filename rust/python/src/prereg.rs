//! Bindings of echovox_core::register::prereg: pre-registration without a starting pose.

use echovox_core::register::prereg::{self, LandmarkOptions, MultiStartOptions};
use numpy::{PyArray2, PyReadonlyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::spatial::{icp_options, points_of, pose_of, IcpArgs, PySurfaceModel};
use crate::{slice_of, value_error};

type Pose<'py> = Bound<'py, PyArray2<f64>>;

/// Ranked landmark candidates: [(transform, fre, matches)].
#[pyfunction]
#[pyo3(signature = (points, regions, weights, grid, tolerance, refine_radius, keep, max_combinations))]
#[allow(clippy::too_many_arguments)]
pub fn landmark_preregister<'py>(
    py: Python<'py>,
    points: PyReadonlyArray2<'py, f64>,
    regions: Vec<PyReadonlyArray2<'py, f64>>,
    weights: Option<PyReadonlyArray1<'py, f64>>,
    grid: f64,
    tolerance: f64,
    refine_radius: f64,
    keep: usize,
    max_combinations: usize,
) -> PyResult<Vec<(Pose<'py>, f64, Vec<usize>)>> {
    let p = points_of(&points, "points")?;
    let r = regions
        .iter()
        .enumerate()
        .map(|(k, a)| points_of(a, &format!("regions[{k}]")).map(<[_]>::to_vec))
        .collect::<PyResult<Vec<_>>>()?;
    let w = weights.as_ref().map(|w| slice_of(w, "weights")).transpose()?;
    let o = LandmarkOptions { grid, tolerance, refine_radius, keep, max_combinations };
    let found = py.detach(|| prereg::landmark_search(p, &r, w, &o)).map_err(value_error)?;
    found.into_iter().map(|c| Ok((crate::matrix4(py, &c.transform), c.fre, c.matches))).collect()
}

/// Ranked multi-start ICP candidates: [(transform, rms, inlier_fraction, votes)].
#[pyfunction]
#[pyo3(signature = (
    model, points, init, weights, options, max_angle, angle_steps, max_shift, shift_steps, merge, keep
))]
#[allow(clippy::too_many_arguments)]
pub fn multistart_icp<'py>(
    py: Python<'py>,
    model: &PySurfaceModel,
    points: PyReadonlyArray2<'py, f64>,
    init: PyReadonlyArray2<'py, f64>,
    weights: Option<PyReadonlyArray1<'py, f64>>,
    options: IcpArgs,
    max_angle: f64,
    angle_steps: usize,
    max_shift: f64,
    shift_steps: usize,
    merge: f64,
    keep: usize,
) -> PyResult<Vec<(Pose<'py>, f64, f64, usize)>> {
    let p = points_of(&points, "points")?;
    let m = pose_of(&init, "init")?;
    let w = weights.as_ref().map(|w| slice_of(w, "weights")).transpose()?;
    let icp_o = icp_options(options)?;
    let o = MultiStartOptions { max_angle, angle_steps, max_shift, shift_steps, merge, keep };
    let found = py.detach(|| prereg::multistart_icp(&model.inner, p, &m, w, &icp_o, &o)).map_err(value_error)?;
    found.into_iter().map(|c| Ok((crate::matrix4(py, &c.transform), c.rms, c.inlier_fraction, c.votes))).collect()
}
