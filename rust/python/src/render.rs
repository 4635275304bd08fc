//! Depth maps of posed surface models (bindings only).

use crate::spatial::PySurfaceModel;
use crate::{slice_of, value_error};
use echovox_core::spatial::render::{render, Pinhole, PixelGrid, Target};
use numpy::ndarray::{Array2, Array3};
use numpy::{IntoPyArray, PyArray2, PyArray3, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

type Image<'py, T> = Bound<'py, PyArray2<T>>;

/// A camera's pixels sorted for rasterisation, with their rays (kept across renders).
#[pyclass(module = "echovox._core", name = "PixelGrid", frozen)]
pub struct PyPixelGrid {
    inner: PixelGrid,
}

#[pymethods]
impl PyPixelGrid {
    /// `camera` (fx, fy, cx, cy, skew); `rays` (W * H, 2) each pixel's ray (x, y), None for the
    /// pinhole matrix's own.
    #[new]
    #[pyo3(signature = (width, height, camera, rays=None))]
    fn new(
        py: Python<'_>,
        width: usize,
        height: usize,
        camera: (f64, f64, f64, f64, f64),
        rays: Option<PyReadonlyArray2<'_, f64>>,
    ) -> PyResult<Self> {
        let (fx, fy, cx, cy, skew) = camera;
        let k = Pinhole { fx, fy, cx, cy, skew };
        let rays: Option<&[[f64; 2]]> = match &rays {
            Some(r) => {
                if r.shape()[1] != 2 {
                    return Err(PyValueError::new_err(format!("rays must have shape (N, 2), got {:?}", r.shape())));
                }
                Some(slice_of(r, "rays")?.as_chunks::<2>().0)
            }
            None => None,
        };
        let inner = py.detach(|| PixelGrid::new(k, width, height, rays)).map_err(value_error)?;
        Ok(PyPixelGrid { inner })
    }
}

/// (depth (H, W) float64 NaN for none, target (H, W) int32 -1 for none, triangle (H, W) int32,
/// normals (H, W, 3) or None)
#[pyfunction]
#[pyo3(signature = (models, poses, grid, max_depth, normals))]
#[allow(clippy::type_complexity)]
pub fn render_depth<'py>(
    py: Python<'py>,
    models: Vec<PyRef<'py, PySurfaceModel>>,
    poses: PyReadonlyArray3<'py, f64>,
    grid: &PyPixelGrid,
    max_depth: f64,
    normals: bool,
) -> PyResult<(Image<'py, f64>, Image<'py, i32>, Image<'py, i32>, Option<Bound<'py, PyArray3<f64>>>)> {
    if poses.shape() != [models.len(), 4, 4] {
        return Err(PyValueError::new_err(format!(
            "poses must have shape ({}, 4, 4), got {:?}",
            models.len(),
            poses.shape()
        )));
    }
    let p = slice_of(&poses, "poses")?;
    let targets: Vec<Target> = models
        .iter()
        .enumerate()
        .map(|(i, m)| Target { model: &m.inner, model_to_camera: p[16 * i..16 * i + 16].try_into().expect("4 x 4") })
        .collect();
    let out = py.detach(|| render(&targets, &grid.inner, max_depth, normals)).map_err(value_error)?;
    let (width, height) = grid.inner.size();
    let shape = (height, width);
    let normal = out.normal.map(|n| {
        Array3::from_shape_vec((height, width, 3), n.into_iter().flatten().collect())
            .expect("three per pixel")
            .into_pyarray(py)
    });
    Ok((
        Array2::from_shape_vec(shape, out.depth).expect("one per pixel").into_pyarray(py),
        Array2::from_shape_vec(shape, out.target).expect("one per pixel").into_pyarray(py),
        Array2::from_shape_vec(shape, out.triangle).expect("one per pixel").into_pyarray(py),
        normal,
    ))
}
