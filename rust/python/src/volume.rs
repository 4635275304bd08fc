//! Bindings of echovox_core::volume: one Python class over every pixel type.

use echovox_core::volume::{
    self, Accumulation, Compounding, Fan, Grid, HoleFill, Interpolation, Options, Reconstructor,
};
use numpy::ndarray::IxDyn;
use numpy::{
    IntoPyArray, PyArrayDyn, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyReadonlyArray3,
    PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;
use pyo3::types::PyAny;

use crate::value_error;
use echovox_core::CoreError;

enum Inner {
    U8(Reconstructor<u8>),
    I8(Reconstructor<i8>),
    U16(Reconstructor<u16>),
    I16(Reconstructor<i16>),
    U32(Reconstructor<u32>),
    I32(Reconstructor<i32>),
    F32(Reconstructor<f32>),
    F64(Reconstructor<f64>),
}

macro_rules! each {
    ($inner:expr, $r:ident, $t:ident => $body:expr) => {
        match $inner {
            Inner::U8($r) => {
                #[allow(dead_code)]
                type $t = u8;
                $body
            }
            Inner::I8($r) => {
                #[allow(dead_code)]
                type $t = i8;
                $body
            }
            Inner::U16($r) => {
                #[allow(dead_code)]
                type $t = u16;
                $body
            }
            Inner::I16($r) => {
                #[allow(dead_code)]
                type $t = i16;
                $body
            }
            Inner::U32($r) => {
                #[allow(dead_code)]
                type $t = u32;
                $body
            }
            Inner::I32($r) => {
                #[allow(dead_code)]
                type $t = i32;
                $body
            }
            Inner::F32($r) => {
                #[allow(dead_code)]
                type $t = f32;
                $body
            }
            Inner::F64($r) => {
                #[allow(dead_code)]
                type $t = f64;
                $body
            }
        }
    };
}

#[pyclass(module = "echovox._core", name = "Reconstructor")]
pub struct PyReconstructor {
    inner: Inner,
    shape: (usize, usize, usize),
}

fn parse_interpolation(s: &str) -> PyResult<Interpolation> {
    match s {
        "nearest" => Ok(Interpolation::Nearest),
        "linear" => Ok(Interpolation::Linear),
        _ => Err(PyValueError::new_err(format!("interpolation must be 'nearest' or 'linear', got {s:?}"))),
    }
}

fn parse_compounding(s: &str) -> PyResult<Compounding> {
    match s {
        "mean" => Ok(Compounding::Mean),
        "max" => Ok(Compounding::Maximum),
        "latest" => Ok(Compounding::Latest),
        "importance" => Ok(Compounding::Importance),
        _ => Err(PyValueError::new_err(format!(
            "compounding must be 'mean', 'max', 'latest' or 'importance', got {s:?}"
        ))),
    }
}

fn matrix_of(m: &[f64]) -> [f64; 16] {
    let mut out = [0.0; 16];
    out.copy_from_slice(&m[..16]);
    out
}

#[pymethods]
impl PyReconstructor {
    #[new]
    #[pyo3(signature = (dtype, origin, spacing, dims, width, height, comps, interpolation, compounding, clip, fan,
                        pixel_rejection, plus_compatible, pixel_spacing, importance, threads, max_bytes))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        dtype: &str,
        origin: [f64; 3],
        spacing: [f64; 3],
        dims: [usize; 3],
        width: usize,
        height: usize,
        comps: usize,
        interpolation: &str,
        compounding: &str,
        clip: Option<[f64; 4]>,
        fan: Option<[f64; 6]>,
        pixel_rejection: Option<f64>,
        plus_compatible: bool,
        pixel_spacing: [f64; 2],
        importance: Option<PyReadonlyArray2<'_, u8>>,
        threads: Option<usize>,
        max_bytes: u64,
    ) -> PyResult<Self> {
        let opts = Options {
            interpolation: parse_interpolation(interpolation)?,
            compounding: parse_compounding(compounding)?,
            clip,
            fan: fan.map(|f| Fan {
                origin: [f[0], f[1]],
                angles_deg: [f[2], f[3]],
                radius_start: f[4],
                radius_stop: f[5],
            }),
            pixel_rejection,
            plus_compatible,
            pixel_spacing,
        };
        let grid = Grid { origin, spacing, dims };
        let mask = match importance {
            Some(m) => {
                if m.shape() != [height, width] {
                    return Err(PyValueError::new_err(format!(
                        "importance_mask must have shape ({height}, {width}), got {:?}",
                        m.shape()
                    )));
                }
                Some(m.as_array().iter().copied().collect())
            }
            None => None,
        };
        macro_rules! make {
            ($v:ident, $t:ty) => {
                Inner::$v(
                    Reconstructor::<$t>::new(grid, opts, width, height, comps, mask, threads, max_bytes)
                        .map_err(value_error)?,
                )
            };
        }
        let inner = match dtype {
            "uint8" => make!(U8, u8),
            "int8" => make!(I8, i8),
            "uint16" => make!(U16, u16),
            "int16" => make!(I16, i16),
            "uint32" => make!(U32, u32),
            "int32" => make!(I32, i32),
            "float32" => make!(F32, f32),
            "float64" => make!(F64, f64),
            _ => return Err(PyTypeError::new_err(format!("unsupported pixel type {dtype}"))),
        };
        Ok(PyReconstructor { inner, shape: (height, width, comps) })
    }

    /// Inserts frames[i] with matrices[i] where valid[i]; returns how many were inserted.
    fn insert_many(
        &mut self,
        py: Python<'_>,
        frames: &Bound<'_, PyAny>,
        matrices: PyReadonlyArray3<'_, f64>,
        valid: PyReadonlyArray1<'_, bool>,
    ) -> PyResult<usize> {
        let m = matrices.as_slice().map_err(|_| PyValueError::new_err("matrices must be C-contiguous"))?;
        let v = valid.as_slice().map_err(|_| PyValueError::new_err("valid must be C-contiguous"))?;
        let (h, w, c) = self.shape;
        let per = h * w * c;
        each!(&mut self.inner, r, T => {
            let arr = frames
                .cast::<PyArrayDyn<T>>()
                .map_err(|_| PyTypeError::new_err(format!("frames must be {} arrays", <T as volume::Pixel>::NAME)))?;
            let ro = arr.readonly();
            let data = ro.as_slice().map_err(|_| PyValueError::new_err("frames must be C-contiguous"))?;
            let n = v.len();
            if data.len() != n * per || m.len() != n * 16 {
                return Err(PyValueError::new_err(format!("expected {n} frames of {h} x {w} x {c} and {n} matrices")));
            }
            crate::interrupt::begin(py)?;
            py.detach(|| {
                let mut inserted = 0;
                for i in 0..n {
                    if !v[i] {
                        continue;
                    }
                    echovox_core::cancel::check()?;
                    r.insert(&data[i * per..(i + 1) * per], &matrix_of(&m[16 * i..16 * i + 16]))
                        .map_err(|e| CoreError::new(format!("frame {i}: {}", e.0)))?;
                    inserted += 1;
                }
                Ok::<usize, CoreError>(inserted)
            })
            .map_err(value_error)
        })
    }

    /// (values (nz, ny, nx[, c]), accumulation (nz, ny, nx), uint16 or float32)
    fn snapshot<'py>(&self, py: Python<'py>) -> PyResult<(Bound<'py, PyAny>, Bound<'py, PyAny>)> {
        let c = self.shape.2;
        each!(&self.inner, r, T => {
            let g = *r.grid();
            crate::interrupt::begin(py)?;
            let (data, acc) = py.detach(|| r.snapshot_cancellable()).map_err(value_error)?;
            let mut shape = vec![g.dims[2], g.dims[1], g.dims[0]];
            let acc_shape = shape.clone();
            if c > 1 {
                shape.push(c);
            }
            let d = numpy::ndarray::ArrayD::from_shape_vec(IxDyn(&shape), data)
                    .expect("sized by the grid").into_pyarray(py).into_any();
            let a = match acc {
                Accumulation::Plus(a) => numpy::ndarray::ArrayD::from_shape_vec(IxDyn(&acc_shape), a)
                    .expect("sized").into_pyarray(py).into_any(),
                Accumulation::Weight(a) => numpy::ndarray::ArrayD::from_shape_vec(IxDyn(&acc_shape), a)
                    .expect("sized").into_pyarray(py).into_any(),
            };
            Ok((d, a))
        })
    }

    /// The voxel values (nz, ny, nx[, c]) without the accumulation.
    fn values<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        let c = self.shape.2;
        each!(&self.inner, r, T => {
            let g = *r.grid();
            let mut shape = vec![g.dims[2], g.dims[1], g.dims[0]];
            if c > 1 {
                shape.push(c);
            }
            crate::interrupt::begin(py)?;
            let data = py.detach(|| r.values_cancellable()).map_err(value_error)?;
            Ok(numpy::ndarray::ArrayD::from_shape_vec(IxDyn(&shape), data)
                    .expect("sized by the grid").into_pyarray(py).into_any())
        })
    }

    /// The accumulation (nz, ny, nx), uint16 or float32, without the voxel values.
    fn accumulation<'py>(&self, py: Python<'py>) -> PyResult<Bound<'py, PyAny>> {
        each!(&self.inner, r, T => {
            let g = *r.grid();
            let shape = vec![g.dims[2], g.dims[1], g.dims[0]];
            crate::interrupt::begin(py)?;
            Ok(match py.detach(|| r.accumulation_cancellable()).map_err(value_error)? {
                Accumulation::Plus(a) => numpy::ndarray::ArrayD::from_shape_vec(IxDyn(&shape), a)
                    .expect("sized").into_pyarray(py).into_any(),
                Accumulation::Weight(a) => numpy::ndarray::ArrayD::from_shape_vec(IxDyn(&shape), a)
                    .expect("sized").into_pyarray(py).into_any(),
            })
        })
    }

    /// methods: list of (name, a, b, c) with name in gaussian, gaussian_accumulation,
    /// distance_weight_inverse, nearest_neighbor (a = size, b = stdev, c = min_ratio) or stick
    /// (a = length limit, b = number of sticks). Returns (filled values, holes left).
    fn fill_holes<'py>(
        &self,
        py: Python<'py>,
        methods: Vec<(String, f64, f64, f64)>,
    ) -> PyResult<(Bound<'py, PyAny>, usize)> {
        let mut list = Vec::new();
        for (name, a, b, c) in methods {
            let size = a as usize;
            list.push(match name.as_str() {
                "gaussian" => HoleFill::Gaussian { size, stdev: b as f32, min_ratio: c as f32 },
                "gaussian_accumulation" => {
                    HoleFill::GaussianAccumulation { size, stdev: b as f32, min_ratio: c as f32 }
                }
                "distance_weight_inverse" => HoleFill::DistanceWeightInverse { size, min_ratio: c as f32 },
                "nearest_neighbor" => HoleFill::NearestNeighbor { size, min_ratio: c as f32 },
                "stick" => HoleFill::Stick { length_limit: size, sticks: b as usize },
                _ => return Err(PyValueError::new_err(format!("unknown hole filling method {name:?}"))),
            });
        }
        let c = self.shape.2;
        each!(&self.inner, r, T => {
            let g = *r.grid();
            crate::interrupt::begin(py)?;
            let (data, left) = py.detach(|| r.fill_holes(&list)).map_err(value_error)?;
            let mut shape = vec![g.dims[2], g.dims[1], g.dims[0]];
            if c > 1 {
                shape.push(c);
            }
            Ok((numpy::ndarray::ArrayD::from_shape_vec(IxDyn(&shape), data)
                    .expect("sized").into_pyarray(py).into_any(), left))
        })
    }

    #[getter]
    fn frames_inserted(&self) -> u64 {
        each!(&self.inner, r, T => r.frames_inserted())
    }

    #[getter]
    fn overflow(&self) -> u64 {
        each!(&self.inner, r, T => r.overflow())
    }

    #[getter]
    fn threads(&self) -> usize {
        each!(&self.inner, r, T => r.threads())
    }
}

/// (vertices (N, 3) in voxel index coordinates x, y, z; faces (M, 3)) of the level surface of a
/// (Z, Y, X) float32 volume.
#[pyfunction]
#[pyo3(signature = (values, level))]
#[allow(clippy::type_complexity)]
pub fn isosurface<'py>(
    py: Python<'py>,
    values: PyReadonlyArray3<'py, f32>,
    level: f64,
) -> PyResult<(Bound<'py, numpy::PyArray2<f64>>, Bound<'py, numpy::PyArray2<i64>>)> {
    let shape = values.shape();
    let dims = [shape[2], shape[1], shape[0]];
    let v = crate::slice_of(&values, "values")?;
    let mesh = py.detach(|| volume::isosurface::isosurface(v, dims, level)).map_err(value_error)?;
    let (nv, nf) = (mesh.vertices.len(), mesh.faces.len());
    let vertices = numpy::ndarray::Array2::from_shape_vec((nv, 3), mesh.vertices.into_iter().flatten().collect())
        .expect("three per vertex");
    let faces =
        numpy::ndarray::Array2::from_shape_vec((nf, 3), mesh.faces.into_iter().flatten().map(i64::from).collect())
            .expect("three per face");
    Ok((vertices.into_pyarray(py), faces.into_pyarray(py)))
}

/// The indices of the faces of the largest connected piece (see
/// echovox_core::volume::isosurface::largest_piece), the GIL released.
#[pyfunction]
pub fn largest_piece<'py>(
    py: Python<'py>,
    n_vertices: usize,
    faces: numpy::PyReadonlyArray2<'py, i64>,
) -> PyResult<Bound<'py, numpy::PyArray1<i64>>> {
    if faces.shape()[1] != 3 {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "faces must have shape (M, 3), got {:?}",
            faces.shape()
        )));
    }
    let flat = crate::slice_of(&faces, "faces")?;
    if let Some(v) = flat.iter().find(|&&v| v < 0 || v > u32::MAX as i64) {
        return Err(pyo3::exceptions::PyValueError::new_err(format!(
            "faces must index vertices 0..{n_vertices}, got {v}"
        )));
    }
    let f: Vec<[u32; 3]> = flat.chunks_exact(3).map(|c| [c[0] as u32, c[1] as u32, c[2] as u32]).collect();
    let keep = py.detach(|| volume::isosurface::largest_piece(n_vertices, &f)).map_err(value_error)?;
    Ok(numpy::PyArray1::from_vec(py, keep.into_iter().map(i64::from).collect()))
}
