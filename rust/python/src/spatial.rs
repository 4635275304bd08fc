//! Bindings of echovox_core::spatial: the surface model.

use echovox_core::register::icp::{self, Correspondence, IcpOptions, Kernel, Stop};
use echovox_core::spatial::band::{BandOptions, BandStats};
use echovox_core::spatial::surface::SurfaceModel;
use numpy::{PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray2, PyUntypedArrayMethods};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

use crate::{slice_of, value_error};

/// The arrays the queries return.
type Rows<'py> = Bound<'py, PyArray2<f64>>;
type Col<'py, T> = Bound<'py, PyArray1<T>>;

/// Points stored x, y, z after each other as an (N, 3) array.
pub(crate) fn rows3(py: Python<'_>, v: Vec<f64>) -> PyResult<Rows<'_>> {
    let n = v.len() / 3;
    PyArray1::from_vec(py, v).reshape([n, 3])
}

#[pyclass(module = "echovox._core", name = "SurfaceModel", frozen)]
pub struct PySurfaceModel {
    pub(crate) inner: SurfaceModel,
}

/// An (N, 3) C-contiguous array's rows as points, read in place (no copy).
pub(crate) fn points_of<'a>(a: &'a PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<&'a [[f64; 3]]> {
    if a.shape()[1] != 3 {
        return Err(PyValueError::new_err(format!("{name} must have shape (N, 3), got {:?}", a.shape())));
    }
    Ok(as_points(slice_of(a, name)?))
}

/// An (M, 3) uint32 array's rows as triangles, in place.
pub(crate) fn faces_of<'a>(faces: &'a PyReadonlyArray2<'_, u32>) -> PyResult<&'a [[u32; 3]]> {
    if faces.shape()[1] != 3 {
        return Err(PyValueError::new_err(format!("faces must have shape (M, 3), got {:?}", faces.shape())));
    }
    let flat = slice_of(faces, "faces")?;
    // SAFETY: [u32; 3] has u32's alignment and no padding; whole rows only
    Ok(unsafe { std::slice::from_raw_parts(flat.as_ptr() as *const [u32; 3], flat.len() / 3) })
}

/// Distinct positions (K, 3) and each vertex's position index (N,), as Python gets them.
pub(crate) fn positions_out<'py>(py: Python<'py>, p: &[[f64; 3]], ids: &[u32]) -> PyResult<(Rows<'py>, Col<'py, i64>)> {
    Ok((
        rows3(py, p.iter().flatten().copied().collect())?,
        PyArray1::from_vec(py, ids.iter().map(|&i| i as i64).collect()),
    ))
}

/// x, y, z after each other as points, in place.
pub(crate) fn as_points(flat: &[f64]) -> &[[f64; 3]] {
    // SAFETY: [f64; 3] has f64's alignment and no padding; whole points only
    unsafe { std::slice::from_raw_parts(flat.as_ptr() as *const [f64; 3], flat.len() / 3) }
}

#[pymethods]
impl PySurfaceModel {
    /// `band`: (reach mm, cell mm or 0 for the model's mean edge length, memory limit bytes,
    /// queries of a block answered by the tree before it is built in the background, 0 to
    /// build at the first), or None for no narrow band.
    #[new]
    #[pyo3(signature = (vertices, faces, band=None))]
    fn new(
        py: Python<'_>,
        vertices: PyReadonlyArray2<'_, f64>,
        faces: PyReadonlyArray2<'_, u32>,
        band: Option<(f64, f64, usize, u32)>,
    ) -> PyResult<Self> {
        let v = points_of(&vertices, "vertices")?;
        let f = faces_of(&faces)?;
        let mut inner = py.detach(|| SurfaceModel::new(v, f)).map_err(value_error)?;
        if let Some((reach, cell, memory_limit, build_after)) = band {
            let cell = if cell > 0.0 { cell } else { inner.mean_edge() };
            inner.set_band(Some(BandOptions { reach, cell, memory_limit, build_after })).map_err(value_error)?;
        }
        Ok(PySurfaceModel { inner })
    }

    /// The band's (reach, cell, memory limit, build after), or None.
    #[getter]
    fn band_options(&self) -> Option<(f64, f64, usize, u32)> {
        self.inner.band_options().map(|o| (o.reach, o.cell, o.memory_limit, o.build_after))
    }

    /// Builds the whole band now (all cores); its stats (see `band_stats`), None without a band.
    fn build_band(&self, py: Python<'_>) -> PyResult<Option<StatsTuple>> {
        crate::interrupt::begin(py)?;
        let stats = py.detach(|| self.inner.build_band());
        echovox_core::cancel::check().map_err(value_error)?;
        Ok(stats.map(stats_tuple))
    }

    /// (blocks, blocks built, blocks over budget, cells, candidates, max candidates, bytes) of
    /// the blocks built so far, or None without a band.
    #[getter]
    fn band_stats(&self) -> Option<StatsTuple> {
        self.inner.band_stats().map(stats_tuple)
    }

    #[getter]
    fn mean_edge(&self) -> f64 {
        self.inner.mean_edge()
    }

    /// A model of a point cloud with normals (no triangles).
    #[staticmethod]
    fn from_points(
        py: Python<'_>,
        points: PyReadonlyArray2<'_, f64>,
        normals: PyReadonlyArray2<'_, f64>,
    ) -> PyResult<Self> {
        let (p, n) = (points_of(&points, "points")?, points_of(&normals, "normals")?);
        let inner = py.detach(|| SurfaceModel::from_points(p, n)).map_err(value_error)?;
        Ok(PySurfaceModel { inner })
    }

    /// (distinct vertex positions (K, 3), each input vertex's position index (N,))
    fn distinct_positions<'py>(&self, py: Python<'py>) -> PyResult<(Rows<'py>, Col<'py, i64>)> {
        let (p, ids) = self.inner.distinct_positions();
        positions_out(py, p, ids)
    }

    #[getter]
    fn has_surface(&self) -> bool {
        self.inner.has_surface()
    }

    /// (points, signed distances, triangles (-1: none), features (0 face, 1 edge, 2 vertex,
    /// -1 none), normals, found, smooth normals)
    #[allow(clippy::type_complexity)]
    #[pyo3(signature = (points, max_distance, use_band=true))]
    fn closest_points<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        max_distance: f64,
        use_band: bool,
    ) -> PyResult<(Rows<'py>, Col<'py, f64>, Col<'py, i64>, Col<'py, i8>, Rows<'py>, Col<'py, bool>, Rows<'py>)> {
        let p = points_of(&points, "points")?;
        crate::interrupt::begin(py)?;
        let c = py.detach(|| self.inner.closest_columns(p, max_distance, use_band)).map_err(value_error)?;
        Ok((
            rows3(py, c.point)?,
            PyArray1::from_vec(py, c.signed_distance),
            PyArray1::from_vec(py, c.triangle),
            PyArray1::from_vec(py, c.feature),
            rows3(py, c.normal)?,
            PyArray1::from_vec(py, c.found),
            rows3(py, c.smooth_normal)?,
        ))
    }

    /// (points, distances, vertices (-1: none), normals, found)
    #[allow(clippy::type_complexity)]
    fn nearest_vertices<'py>(
        &self,
        py: Python<'py>,
        points: PyReadonlyArray2<'py, f64>,
        max_distance: f64,
    ) -> PyResult<(Rows<'py>, Col<'py, f64>, Col<'py, i64>, Rows<'py>, Col<'py, bool>)> {
        let p = points_of(&points, "points")?;
        let found = py.detach(|| self.inner.nearest_vertices(p, max_distance)).map_err(value_error)?;
        let n = found.len();
        let (mut q, mut d, mut k, mut nn, mut ok) =
            (vec![f64::NAN; 3 * n], vec![f64::NAN; n], vec![-1i64; n], vec![f64::NAN; 3 * n], vec![false; n]);
        for (i, c) in found.iter().enumerate() {
            if let Some(c) = c {
                q[3 * i..3 * i + 3].copy_from_slice(&c.point);
                nn[3 * i..3 * i + 3].copy_from_slice(&c.normal);
                (d[i], k[i], ok[i]) = (c.distance, c.vertex as i64, true);
            }
        }
        Ok((
            rows3(py, q)?,
            PyArray1::from_vec(py, d),
            PyArray1::from_vec(py, k),
            rows3(py, nn)?,
            PyArray1::from_vec(py, ok),
        ))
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
    ) -> PyResult<(Rows<'py>, Col<'py, f64>, Col<'py, i64>, Rows<'py>, Col<'py, bool>, Col<'py, bool>)> {
        let (o, d) = (points_of(&origins, "origins")?, points_of(&directions, "directions")?);
        let hits = py.detach(|| self.inner.raycast_many(o, d, max_distance, cull_back_faces)).map_err(value_error)?;
        let n = hits.len();
        let (mut q, mut dist, mut t, mut nn, mut front, mut ok) = (
            vec![f64::NAN; 3 * n],
            vec![f64::NAN; n],
            vec![-1i64; n],
            vec![f64::NAN; 3 * n],
            vec![false; n],
            vec![false; n],
        );
        for (i, h) in hits.iter().enumerate() {
            if let Some(h) = h {
                q[3 * i..3 * i + 3].copy_from_slice(&h.point);
                nn[3 * i..3 * i + 3].copy_from_slice(&h.normal);
                (dist[i], t[i], front[i], ok[i]) = (h.distance, h.triangle as i64, h.front, true);
            }
        }
        Ok((
            rows3(py, q)?,
            PyArray1::from_vec(py, dist),
            PyArray1::from_vec(py, t),
            rows3(py, nn)?,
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

type StatsTuple = (usize, usize, usize, usize, usize, usize, usize);

fn stats_tuple(s: BandStats) -> StatsTuple {
    (s.blocks, s.blocks_built, s.blocks_over_budget, s.cells, s.candidates, s.max_candidates, s.bytes)
}

/// The ICP options as Python passes them: (max_iterations, max_distance, kernel code,
/// kernel_scale, trim_fraction, correspondence code, tolerance); the codes index
/// ("l2", "huber", "tukey", "cauchy") and ("mesh", "vertex", "walk").
pub(crate) type IcpArgs = (usize, f64, u8, f64, f64, u8, f64);

/// A 4x4 pose from Python.
pub(crate) fn pose_of(a: &PyReadonlyArray2<'_, f64>, name: &str) -> PyResult<[f64; 16]> {
    if a.shape() != [4, 4] {
        return Err(PyValueError::new_err(format!("{name} must have shape (4, 4), got {:?}", a.shape())));
    }
    Ok(slice_of(a, name)?.try_into().expect("4 x 4"))
}

/// The ICP options from their Python codes.
pub(crate) fn icp_options(args: IcpArgs) -> PyResult<IcpOptions> {
    let (max_iterations, max_distance, kernel, kernel_scale, trim_fraction, correspondence, tolerance) = args;
    let kernel = match kernel {
        0 => Kernel::L2,
        1 => Kernel::Huber,
        2 => Kernel::Tukey,
        3 => Kernel::Cauchy,
        _ => {
            return Err(PyValueError::new_err(format!(
                "kernel code must be 0..3 (l2, huber, tukey, cauchy), got {kernel}"
            )))
        }
    };
    let correspondence = match correspondence {
        0 => Correspondence::Mesh,
        1 => Correspondence::Vertex,
        2 => Correspondence::Walk,
        _ => {
            return Err(PyValueError::new_err(format!(
                "correspondence code must be 0 (mesh), 1 (vertex) or 2 (walk), got {correspondence}"
            )))
        }
    };
    Ok(IcpOptions { max_iterations, max_distance, kernel, kernel_scale, trim_fraction, correspondence, tolerance })
}

/// Point-to-plane ICP of `points` against `model` from `init`: (transform, iterations, stop,
/// rms_plane, rms_surface, inliers, condition, weakest direction).
#[pyfunction]
#[pyo3(signature = (model, points, init, weights, options))]
#[allow(clippy::type_complexity)]
pub fn icp_register<'py>(
    py: Python<'py>,
    model: &PySurfaceModel,
    points: PyReadonlyArray2<'py, f64>,
    init: PyReadonlyArray2<'py, f64>,
    weights: Option<numpy::PyReadonlyArray1<'py, f64>>,
    options: IcpArgs,
) -> PyResult<(Rows<'py>, usize, &'static str, f64, f64, Col<'py, bool>, f64, Col<'py, f64>)> {
    let p = points_of(&points, "points")?;
    let m = pose_of(&init, "init")?;
    let o = icp_options(options)?;
    let w = weights.as_ref().map(|w| slice_of(w, "weights")).transpose()?;
    let r = py.detach(|| icp::icp(&model.inner, p, &m, w, &o)).map_err(crate::value_error)?;
    let stop = match r.stop {
        Stop::Converged => "converged",
        Stop::MaxIterations => "max_iterations",
        Stop::TooFewCorrespondences => "too_few_correspondences",
        Stop::Degenerate => "degenerate",
    };
    Ok((
        crate::matrix4(py, &r.transform),
        r.iterations,
        stop,
        r.rms_plane,
        r.rms_surface,
        PyArray1::from_vec(py, r.inliers),
        r.condition,
        PyArray1::from_slice(py, &r.weakest),
    ))
}
