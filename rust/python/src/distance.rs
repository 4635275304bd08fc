//! `_core.DistanceModel`: unsigned distances to a mesh (no normals), for mesh distances.

use echovox_core::spatial::distance::DistanceModel;
use numpy::{PyArray1, PyReadonlyArray2};
use pyo3::prelude::*;

use crate::spatial::{faces_of, points_of, positions_out};
use crate::value_error;

#[pyclass(module = "echovox._core", name = "DistanceModel", frozen)]
pub struct PyDistanceModel {
    inner: DistanceModel,
}

#[pymethods]
impl PyDistanceModel {
    #[new]
    fn new(py: Python<'_>, vertices: PyReadonlyArray2<'_, f64>, faces: PyReadonlyArray2<'_, u32>) -> PyResult<Self> {
        let v = points_of(&vertices, "vertices")?;
        let f = faces_of(&faces)?;
        let inner = py.detach(|| DistanceModel::new(v, f)).map_err(value_error)?;
        Ok(PyDistanceModel { inner })
    }

    /// (distinct positions (K, 3), each vertex's position index (N,))
    fn distinct_positions<'py>(
        &self,
        py: Python<'py>,
    ) -> PyResult<(Bound<'py, numpy::PyArray2<f64>>, Bound<'py, PyArray1<i64>>)> {
        let (p, ids) = self.inner.distinct_positions();
        positions_out(py, p, ids)
    }

    /// The unsigned distance of each point to the surface within max_distance (NaN beyond).
    fn distances<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        max_distance: f64,
    ) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let p = points_of(&points, "points")?;
        crate::interrupt::begin(py)?;
        let d = py.detach(|| self.inner.distances(p, max_distance)).map_err(value_error)?;
        Ok(PyArray1::from_vec(py, d))
    }

    /// (triangles given, those left out for having no area)
    #[getter]
    fn triangles(&self) -> (usize, usize) {
        (self.inner.n_triangles(), self.inner.degenerate_triangles())
    }
}
