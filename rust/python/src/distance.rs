//! `_core.DistanceModel`: unsigned distances to a mesh (no normals), for mesh distances.

use echovox_core::spatial::distance::DistanceModel;
use numpy::{PyArray1, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::spatial::{points_of, rows3};
use crate::{slice_of, value_error};

#[pyclass(module = "echovox._core", name = "DistanceModel", frozen)]
pub struct PyDistanceModel {
    inner: DistanceModel,
}

#[pymethods]
impl PyDistanceModel {
    #[new]
    fn new(py: Python<'_>, vertices: PyReadonlyArray2<'_, f64>, faces: PyReadonlyArray2<'_, u32>) -> PyResult<Self> {
        let v = points_of(&vertices, "vertices")?;
        if faces.shape()[1] != 3 {
            return Err(PyValueError::new_err(format!("faces must have shape (M, 3), got {:?}", faces.shape())));
        }
        let f: Vec<[u32; 3]> = slice_of(&faces, "faces")?.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let inner = py.detach(|| DistanceModel::new(v, &f)).map_err(value_error)?;
        Ok(PyDistanceModel { inner })
    }

    /// (distinct positions (K, 3), each vertex's position index (N,))
    fn distinct_positions<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, numpy::PyArray2<f64>>, Bound<'py, PyArray1<i64>>)> {
        let (p, ids) = self.inner.distinct_positions();
        Ok((rows3(py, p.iter().flatten().copied().collect())?, PyArray1::from_vec(py, ids.iter().map(|&i| i as i64).collect())))
    }

    /// The unsigned distance of each point to the surface within max_distance (NaN beyond).
    fn distances<'py>(&self, py: Python<'py>, points: PyReadonlyArray2<'py, f64>, max_distance: f64) -> PyResult<Bound<'py, PyArray1<f64>>> {
        let p = points_of(&points, "points")?;
        let d = py.detach(|| self.inner.distances(p, max_distance)).map_err(value_error)?;
        Ok(PyArray1::from_vec(py, d))
    }

    #[getter]
    fn degenerate_triangles(&self) -> usize {
        self.inner.degenerate_triangles()
    }

    #[getter]
    fn n_triangles(&self) -> usize {
        self.inner.n_triangles()
    }
}
