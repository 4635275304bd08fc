//! Bindings of echovox_core::spatial: the surface model.

use echovox_core::spatial::surface::SurfaceModel;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::{slice_of, value_error};

#[pyclass(module = "echovox._core", name = "SurfaceModel", frozen)]
pub struct PySurfaceModel {
    inner: SurfaceModel,
}

fn points_of(a: &PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<Vec<[f64; 3]>> {
    if a.shape()[1] != 3 {
        return Err(PyValueError::new_err(format!("{name} must have shape (N, 3), got {:?}", a.shape())));
    }
    Ok(slice_of(a, name)?.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect())
}

#[pymethods]
impl PySurfaceModel {
    #[new]
    fn new(py: Python<'_>, vertices: PyReadonlyArray2<'_, f64>, faces: PyReadonlyArray2<'_, u32>) -> PyResult<Self> {
        let v = points_of(&vertices, "vertices")?;
        if faces.shape()[1] != 3 {
            return Err(PyValueError::new_err(format!("faces must have shape (M, 3), got {:?}", faces.shape())));
        }
        let f: Vec<[u32; 3]> = slice_of(&faces, "faces")?.chunks_exact(3).map(|c| [c[0], c[1], c[2]]).collect();
        let inner = py.detach(|| SurfaceModel::new(&v, &f)).map_err(value_error)?;
        Ok(PySurfaceModel { inner })
    }

    /// (points, signed distances, triangles (-1: none), features (0 face, 1 edge, 2 vertex,
    /// -1 none), normals, found)
    #[allow(clippy::type_complexity)]
    fn closest_points<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        max_distance: f64,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray1<i8>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<bool>>,
    )> {
        let p = points_of(&points, "points")?;
        let found = py.detach(|| self.inner.closest_many(&p, max_distance)).map_err(value_error)?;
        let n = found.len();
        let (mut q, mut d, mut t, mut f, mut nn, mut ok) = (vec![f64::NAN; 3 * n], vec![f64::NAN; n], vec![-1i64; n], vec![-1i8; n], vec![f64::NAN; 3 * n], vec![false; n]);
        for (i, c) in found.iter().enumerate() {
            if let Some(c) = c {
                q[3 * i..3 * i + 3].copy_from_slice(&c.point);
                nn[3 * i..3 * i + 3].copy_from_slice(&c.normal);
                (d[i], t[i], f[i], ok[i]) = (c.signed_distance, c.triangle as i64, c.feature as i8, true);
            }
        }
        Ok((
            PyArray1::from_vec(py, q).reshape([n, 3])?,
            PyArray1::from_vec(py, d),
            PyArray1::from_vec(py, t),
            PyArray1::from_vec(py, f),
            PyArray1::from_vec(py, nn).reshape([n, 3])?,
            PyArray1::from_vec(py, ok),
        ))
    }

    /// (points, distances, vertices (-1: none), normals, found)
    #[allow(clippy::type_complexity)]
    fn nearest_vertices<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        max_distance: f64,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<i64>>, Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<bool>>)> {
        let p = points_of(&points, "points")?;
        let found = py.detach(|| self.inner.nearest_vertices(&p, max_distance)).map_err(value_error)?;
        let n = found.len();
        let (mut q, mut d, mut k, mut nn, mut ok) = (vec![f64::NAN; 3 * n], vec![f64::NAN; n], vec![-1i64; n], vec![f64::NAN; 3 * n], vec![false; n]);
        for (i, c) in found.iter().enumerate() {
            if let Some(c) = c {
                q[3 * i..3 * i + 3].copy_from_slice(&c.point);
                nn[3 * i..3 * i + 3].copy_from_slice(&c.normal);
                (d[i], k[i], ok[i]) = (c.distance, c.vertex as i64, true);
            }
        }
        Ok((PyArray1::from_vec(py, q).reshape([n, 3])?, PyArray1::from_vec(py, d), PyArray1::from_vec(py, k), PyArray1::from_vec(py, nn).reshape([n, 3])?, PyArray1::from_vec(py, ok)))
    }

    /// (points, distances, triangles (-1: none), normals, front, found)
    #[allow(clippy::type_complexity)]
    fn raycast<'py>(
        &self,
        py: Python<'py>,
        origins: PyReadonlyArray2<'py, f64>,
        directions: PyReadonlyArray2<'py, f64>,
        max_distance: f64,
        cull_back_faces: bool,
    ) -> PyResult<(
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<f64>>,
        Bound<'py, PyArray1<i64>>,
        Bound<'py, PyArray2<f64>>,
        Bound<'py, PyArray1<bool>>,
        Bound<'py, PyArray1<bool>>,
    )> {
        let (o, d) = (points_of(&origins, "origins")?, points_of(&directions, "directions")?);
        let hits = py.detach(|| self.inner.raycast_many(&o, &d, max_distance, cull_back_faces)).map_err(value_error)?;
        let n = hits.len();
        let (mut q, mut dist, mut t, mut nn, mut front, mut ok) = (vec![f64::NAN; 3 * n], vec![f64::NAN; n], vec![-1i64; n], vec![f64::NAN; 3 * n], vec![false; n], vec![false; n]);
        for (i, h) in hits.iter().enumerate() {
            if let Some(h) = h {
                q[3 * i..3 * i + 3].copy_from_slice(&h.point);
                nn[3 * i..3 * i + 3].copy_from_slice(&h.normal);
                (dist[i], t[i], front[i], ok[i]) = (h.distance, h.triangle as i64, h.front, true);
            }
        }
        Ok((
            PyArray1::from_vec(py, q).reshape([n, 3])?,
            PyArray1::from_vec(py, dist),
            PyArray1::from_vec(py, t),
            PyArray1::from_vec(py, nn).reshape([n, 3])?,
            PyArray1::from_vec(py, front),
            PyArray1::from_vec(py, ok),
        ))
    }

    #[getter]
    fn degenerate_triangles(&self) -> usize {
        self.inner.degenerate_triangles()
    }

    #[getter]
    fn n_triangles(&self) -> usize {
        self.inner.n_triangles()
    }

    #[getter]
    fn n_vertices(&self) -> usize {
        self.inner.n_vertices()
    }
}
