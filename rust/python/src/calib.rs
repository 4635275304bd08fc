//! Bindings of the calibration cores: the hand-eye refinement and the point-target probe
//! calibration, each one call with the GIL released.

use crate::{slice_of, value_error};
use echovox_core::calib::{hand_eye, point_target, so3};
use numpy::{
    PyArray1, PyArray2, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

fn mat3(s: &[f64]) -> [[f64; 3]; 3] {
    [[s[0], s[1], s[2]], [s[3], s[4], s[5]], [s[6], s[7], s[8]]]
}

fn fixed<const N: usize>(a: &PyReadonlyArray1<'_, f64>, name: &str) -> PyResult<[f64; N]> {
    let s = slice_of(a, name)?;
    s.try_into().map_err(|_| PyValueError::new_err(format!("{name} must hold {N} numbers, got {}", s.len())))
}

type Solved<'py> = (Bound<'py, PyArray2<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>);

fn solved<'py>(py: Python<'py>, s: hand_eye::Solution) -> PyResult<Solved<'py>> {
    let (r, t) = (s.rotation, s.translation);
    let x = [
        r[0][0], r[0][1], r[0][2], t[0], r[1][0], r[1][1], r[1][2], t[1], r[2][0], r[2][1], r[2][2], t[2], 0.0, 0.0,
        0.0, 1.0,
    ];
    Ok((
        crate::matrix4(py, &x),
        PyArray1::from_vec(py, s.rotation_residuals_deg),
        PyArray1::from_vec(py, s.translation_residuals),
    ))
}

/// Hand-eye calibration of paired motions (rotations (K, 3, 3), translations (K, 3)): from
/// `start` (a 4x4 X, e.g. another closed form) or Park-Martin's, refined with `refine`;
/// returns X and each pair's rotation (deg) and translation residuals.
#[pyfunction]
#[pyo3(signature = (ra, ta, rb, tb, start, refine))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn hand_eye_motions<'py>(
    py: Python<'py>,
    ra: PyReadonlyArray3<'py, f64>,
    ta: PyReadonlyArray2<'py, f64>,
    rb: PyReadonlyArray3<'py, f64>,
    tb: PyReadonlyArray2<'py, f64>,
    start: Option<PyReadonlyArray2<'py, f64>>,
    refine: bool,
) -> PyResult<Solved<'py>> {
    let k = ra.shape()[0];
    for (name, shape, want) in [("ra", ra.shape(), [k, 3, 3]), ("rb", rb.shape(), [k, 3, 3])] {
        if shape != want {
            return Err(PyValueError::new_err(format!("{name} must have shape ({k}, 3, 3), got {shape:?}")));
        }
    }
    for (name, shape) in [("ta", ta.shape()), ("tb", tb.shape())] {
        if shape != [k, 3] {
            return Err(PyValueError::new_err(format!("{name} must have shape ({k}, 3), got {shape:?}")));
        }
    }
    let (ra, ta, rb, tb) = (slice_of(&ra, "ra")?, slice_of(&ta, "ta")?, slice_of(&rb, "rb")?, slice_of(&tb, "tb")?);
    let motions: Vec<hand_eye::Motion> = (0..k)
        .map(|i| hand_eye::Motion {
            ra: mat3(&ra[9 * i..9 * i + 9]),
            ta: [ta[3 * i], ta[3 * i + 1], ta[3 * i + 2]],
            rb: mat3(&rb[9 * i..9 * i + 9]),
            tb: [tb[3 * i], tb[3 * i + 1], tb[3 * i + 2]],
        })
        .collect();
    let start = match &start {
        None => None,
        Some(x) => {
            if x.shape() != [4, 4] {
                return Err(PyValueError::new_err(format!("start must be a 4x4 X, got {:?}", x.shape())));
            }
            let m = slice_of(x, "start")?;
            Some((mat3(&[m[0], m[1], m[2], m[4], m[5], m[6], m[8], m[9], m[10]]), [m[3], m[7], m[11]]))
        }
    };
    let s = py.detach(|| hand_eye::solve(&motions, start, refine)).map_err(value_error)?;
    solved(py, s)
}

#[pyfunction]
#[pyo3(signature = (uv, poses, start))]
pub(crate) fn point_target_refine<'py>(
    py: Python<'py>,
    uv: PyReadonlyArray2<'py, f64>,
    poses: PyReadonlyArray3<'py, f64>,
    start: PyReadonlyArray1<'py, f64>,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let n = uv.shape()[0];
    if uv.shape()[1] != 2 || poses.shape() != [n, 4, 4] {
        return Err(PyValueError::new_err(format!(
            "uv must be (N, 2) and poses (N, 4, 4), got {:?} and {:?}",
            uv.shape(),
            poses.shape()
        )));
    }
    let (u, p) = (slice_of(&uv, "uv")?, slice_of(&poses, "poses")?);
    let pix: Vec<[f64; 2]> = u.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
    let mats: Vec<[f64; 16]> = p.chunks_exact(16).map(|c| c.try_into().unwrap()).collect();
    let x0 = fixed::<11>(&start, "start")?;
    let x = py.detach(|| point_target::refine(&pix, &mats, x0)).map_err(value_error)?;
    Ok(PyArray1::from_slice(py, &x))
}

/// Hand-eye calibration from absolute poses (OpenCV's conventions): every pair's motions,
/// Park-Martin and with `refine` the joint refinement, in one call; returns X, each pair's
/// rotation (deg) and translation residuals, and each pair's A rotation vector (for the
/// caller's check of the rotation axes).
#[pyfunction]
#[pyo3(signature = (g, c, refine))]
pub(crate) fn hand_eye_poses<'py>(
    py: Python<'py>,
    g: PyReadonlyArray3<'py, f64>,
    c: PyReadonlyArray3<'py, f64>,
    refine: bool,
) -> PyResult<(
    Bound<'py, PyArray2<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray1<f64>>,
    Bound<'py, PyArray2<f64>>,
)> {
    let n = g.shape()[0];
    if g.shape() != [n, 4, 4] || c.shape() != [n, 4, 4] {
        return Err(PyValueError::new_err(format!(
            "g and c must both be (N, 4, 4), got {:?} and {:?}",
            g.shape(),
            c.shape()
        )));
    }
    let poses = |s: &[f64]| -> Vec<[f64; 16]> { s.chunks_exact(16).map(|m| m.try_into().unwrap()).collect() };
    let (gs, cs) = (poses(slice_of(&g, "g")?), poses(slice_of(&c, "c")?));
    let (s, alpha) = py
        .detach(|| {
            let motions = hand_eye::pairs_from_poses(&gs, &cs);
            let alpha: Vec<[f64; 3]> = motions.iter().map(|m| so3::log(&m.ra)).collect();
            hand_eye::solve(&motions, None, refine).map(|s| (s, alpha))
        })
        .map_err(value_error)?;
    let flat: Vec<f64> = alpha.iter().flatten().copied().collect();
    let (x, rr, tr) = solved(py, s)?;
    Ok((x, rr, tr, PyArray1::from_vec(py, flat).reshape([alpha.len(), 3])?))
}
