//! Bindings of the calibration cores: the hand-eye refinement and the point-target probe
//! calibration, each one call with the GIL released.

use crate::{slice_of, value_error};
use echovox_core::calib::{hand_eye, point_target};
use numpy::{
    PyArray1, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3, PyUntypedArrayMethods,
};
use pyo3::exceptions::PyValueError;
use pyo3::prelude::*;

fn mat3(s: &[f64]) -> [[f64; 3]; 3] {
    [[s[0], s[1], s[2]], [s[3], s[4], s[5]], [s[6], s[7], s[8]]]
}

fn fixed<const N: usize>(a: &PyReadonlyArray1<'_, f64>, name: &str) -> PyResult<[f64; N]> {
    let s = slice_of(a, name)?;
    s.try_into().map_err(|_| {
        PyValueError::new_err(format!("{name} must hold {N} numbers, got {}", s.len()))
    })
}

#[pyfunction]
#[pyo3(signature = (ra, ta, rb, tb, start, scale))]
#[allow(clippy::too_many_arguments)]
pub(crate) fn hand_eye_refine<'py>(
    py: Python<'py>,
    ra: PyReadonlyArray3<'py, f64>,
    ta: PyReadonlyArray2<'py, f64>,
    rb: PyReadonlyArray3<'py, f64>,
    tb: PyReadonlyArray2<'py, f64>,
    start: PyReadonlyArray1<'py, f64>,
    scale: f64,
) -> PyResult<Bound<'py, PyArray1<f64>>> {
    let k = ra.shape()[0];
    for (name, shape, want) in [("ra", ra.shape(), [k, 3, 3]), ("rb", rb.shape(), [k, 3, 3])] {
        if shape != want {
            return Err(PyValueError::new_err(format!(
                "{name} must have shape ({k}, 3, 3), got {shape:?}"
            )));
        }
    }
    for (name, shape) in [("ta", ta.shape()), ("tb", tb.shape())] {
        if shape != [k, 3] {
            return Err(PyValueError::new_err(format!(
                "{name} must have shape ({k}, 3), got {shape:?}"
            )));
        }
    }
    let (ra, ta, rb, tb) = (
        slice_of(&ra, "ra")?,
        slice_of(&ta, "ta")?,
        slice_of(&rb, "rb")?,
        slice_of(&tb, "tb")?,
    );
    let motions: Vec<hand_eye::Motion> = (0..k)
        .map(|i| hand_eye::Motion {
            ra: mat3(&ra[9 * i..9 * i + 9]),
            ta: [ta[3 * i], ta[3 * i + 1], ta[3 * i + 2]],
            rb: mat3(&rb[9 * i..9 * i + 9]),
            tb: [tb[3 * i], tb[3 * i + 1], tb[3 * i + 2]],
        })
        .collect();
    let x0 = fixed::<6>(&start, "start")?;
    let x = py
        .detach(|| hand_eye::refine(&motions, x0, scale))
        .map_err(value_error)?;
    Ok(PyArray1::from_slice(py, &x))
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
    let x = py
        .detach(|| point_target::refine(&pix, &mats, x0))
        .map_err(value_error)?;
    Ok(PyArray1::from_slice(py, &x))
}
