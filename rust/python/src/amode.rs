//! Bindings of echovox_core::amode: the echo detector.

use echovox_core::amode::detect::{DetectorOptions, Echo, EchoDetector, Envelope, Method, Sample};
use echovox_core::amode::twente::{LabEcho, TwenteDetector};
use numpy::{
    PyArray1, PyArray2, PyArrayDyn, PyArrayMethods, PyReadonlyArray1, PyReadonlyArray2, PyUntypedArrayMethods,
};
use pyo3::exceptions::{PyTypeError, PyValueError};
use pyo3::prelude::*;

use crate::{slice_of, value_error};

#[pyclass(module = "echovox._core", name = "EchoDetector")]
pub struct PyEchoDetector {
    inner: EchoDetector,
    /// the last call's echoes (kept, so that a frame's call allocates only its arrays)
    out: Vec<Echo>,
}

/// (depth, confidence, sharpness, valid), each of the leading shape.
type Echoes<'py> =
    (Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<bool>>);

fn method_of(name: &str) -> PyResult<Method> {
    match name {
        "onset" => Ok(Method::Onset),
        "peak" => Ok(Method::Peak),
        "matched" => Ok(Method::Matched),
        _ => Err(PyValueError::new_err(format!("method must be 'onset', 'peak' or 'matched', got {name:?}"))),
    }
}

fn envelope_of(name: &str) -> PyResult<Envelope> {
    match name {
        "rectified" => Ok(Envelope::Rectified),
        "hilbert" => Ok(Envelope::Hilbert),
        _ => Err(PyValueError::new_err(format!("envelope must be 'rectified' or 'hilbert', got {name:?}"))),
    }
}

/// A detector of frames of (lines, samples) (the engine's two), for [`each`].
trait Frames: Send {
    type Out: Copy + Send;
    const NONE: Self::Out;
    fn shape(&self) -> (usize, usize);
    fn frame<T: Sample>(&mut self, frame: &[T], out: &mut [Self::Out]) -> echovox_core::error::Result<()>;
}

impl Frames for EchoDetector {
    type Out = Echo;
    const NONE: Echo = Echo::NONE;
    fn shape(&self) -> (usize, usize) {
        EchoDetector::shape(self)
    }
    fn frame<T: Sample>(&mut self, frame: &[T], out: &mut [Echo]) -> echovox_core::error::Result<()> {
        self.detect(frame, out)
    }
}

impl Frames for TwenteDetector {
    type Out = LabEcho;
    const NONE: LabEcho = LabEcho { depth: f64::NAN, sharpness: 0.0 };
    fn shape(&self) -> (usize, usize) {
        TwenteDetector::shape(self)
    }
    fn frame<T: Sample>(&mut self, frame: &[T], out: &mut [LabEcho]) -> echovox_core::error::Result<()> {
        self.detect(frame, out)
    }
}

/// Detects the echoes of every frame of `frames` (shape (..., n_lines, n_samples), int16,
/// float32 or float64, read in place when C-contiguous) into `out` (sized here), the GIL
/// released.
fn each<'py, D: Frames>(d: &mut D, py: Python<'py>, frames: &Bound<'py, PyAny>, out: &mut Vec<D::Out>) -> PyResult<()> {
    let (lines, samples) = d.shape();
    let per = lines * samples;
    fn run<D: Frames, T: Sample + numpy::Element + Copy>(
        d: &mut D,
        py: Python<'_>,
        a: &Bound<'_, PyArrayDyn<T>>,
        out: &mut [D::Out],
        lines: usize,
        per: usize,
    ) -> PyResult<()> {
        // SAFETY: the samples are only read, during this call; no code of this extension
        // ever holds a user's array mutably (rust-numpy's borrow tracking, which costs a
        // few microseconds per frame, guards against nothing more: writes from Python
        // itself are not tracked either way)
        // (any other layout, Fortran order included, is copied in C order first)
        let copy: Vec<T>;
        let s = match a.is_c_contiguous().then(|| unsafe { a.as_slice() }) {
            Some(Ok(s)) => s,
            _ => {
                copy = a.readonly().as_array().iter().copied().collect();
                &copy
            }
        };
        py.detach(|| {
            for (k, o) in out.chunks_exact_mut(lines).enumerate() {
                d.frame(&s[k * per..(k + 1) * per], o)?;
            }
            Ok(())
        })
        .map_err(value_error)
    }
    let array =
        frames.cast::<numpy::PyUntypedArray>().map_err(|_| PyTypeError::new_err("frame must be a numpy array"))?;
    let shape = array.shape();
    let n = shape.len();
    if n < 2 || shape[n - 2] != lines || shape[n - 1] != samples {
        return Err(PyValueError::new_err(format!("frames must have shape (..., {lines}, {samples}), got {shape:?}")));
    }
    out.resize(shape[..n - 2].iter().product::<usize>() * lines, D::NONE);
    if let Ok(a) = frames.cast::<PyArrayDyn<i16>>() {
        run(d, py, a, out, lines, per)
    } else if let Ok(a) = frames.cast::<PyArrayDyn<f32>>() {
        run(d, py, a, out, lines, per)
    } else if let Ok(a) = frames.cast::<PyArrayDyn<f64>>() {
        run(d, py, a, out, lines, per)
    } else {
        Err(PyTypeError::new_err("frames must be int16, float32 or float64"))
    }
}

/// One field of every echo as a new numpy array, written in place (no intermediate vector, no
/// owner object besides the array).
fn column<'py, E, T: numpy::Element + Copy>(
    py: Python<'py>,
    out: &[E],
    field: impl Fn(&E) -> T,
) -> Bound<'py, PyArray1<T>> {
    // SAFETY: the new array is C-contiguous, of out.len() elements, and every one is written
    // before it is handed to Python
    unsafe {
        let a = PyArray1::<T>::new(py, out.len(), false);
        let p = a.data();
        for (i, e) in out.iter().enumerate() {
            p.add(i).write(field(e));
        }
        a
    }
}

#[pymethods]
impl PyEchoDetector {
    #[new]
    #[pyo3(signature = (
        n_lines, n_samples, sampling_rate, speed_of_sound, method, envelope, highpass, lowpass, tgc, ring_down,
        threshold, dominance, offset, template, windows, zero_phase=false, relative=0.0, history=16
    ))]
    #[allow(clippy::too_many_arguments)]
    fn new(
        n_lines: usize,
        n_samples: usize,
        sampling_rate: f64,
        speed_of_sound: f64,
        method: &str,
        envelope: &str,
        highpass: f64,
        lowpass: f64,
        tgc: f64,
        ring_down: f64,
        threshold: f64,
        dominance: f64,
        offset: f64,
        template: Option<PyReadonlyArray1<'_, f64>>,
        windows: Option<PyReadonlyArray2<'_, f64>>,
        zero_phase: bool,
        relative: f64,
        history: usize,
    ) -> PyResult<Self> {
        let template = template.map(|t| slice_of(&t, "template").map(|s| s.to_vec())).transpose()?.unwrap_or_default();
        let o = DetectorOptions {
            sampling_rate,
            speed_of_sound,
            method: method_of(method)?,
            envelope: envelope_of(envelope)?,
            highpass,
            lowpass,
            tgc,
            ring_down,
            threshold,
            dominance,
            offset,
            template,
            zero_phase,
            relative,
            history,
        };
        let w = match &windows {
            Some(w) => {
                if w.shape()[1] != 2 {
                    return Err(PyValueError::new_err(format!(
                        "windows must have shape (n_transducers, 2), got {:?}",
                        w.shape()
                    )));
                }
                Some(slice_of(w, "windows")?.chunks_exact(2).map(|c| [c[0], c[1]]).collect::<Vec<_>>())
            }
            None => None,
        };
        Ok(PyEchoDetector {
            inner: EchoDetector::new(o, n_lines, n_samples, w.as_deref()).map_err(value_error)?,
            out: Vec::new(),
        })
    }

    /// The echoes of every frame of `frames` ((..., n_lines, n_samples)), flat.
    fn detect<'py>(&mut self, py: Python<'py>, frames: &Bound<'py, PyAny>) -> PyResult<Echoes<'py>> {
        let mut out = std::mem::take(&mut self.out);
        let done = each(&mut self.inner, py, frames, &mut out);
        let arrays = done.map(|_| {
            (
                column(py, &out, |e| e.depth),
                column(py, &out, |e| e.confidence),
                column(py, &out, |e| e.sharpness),
                column(py, &out, |e| e.valid),
            )
        });
        self.out = out;
        arrays
    }

    /// The high-passed, gain-compensated lines and their envelopes.
    fn filtered<'py>(
        &mut self,
        py: Python<'py>,
        frame: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<(Bound<'py, PyArray2<f64>>, Bound<'py, PyArray2<f64>>)> {
        let (lines, samples) = self.inner.shape();
        if frame.shape() != [lines, samples] {
            return Err(PyValueError::new_err(format!(
                "frame must have shape ({lines}, {samples}), got {:?}",
                frame.shape()
            )));
        }
        let f = slice_of(&frame, "frame")?;
        let (mut s, mut e) = (vec![0.0; f.len()], vec![0.0; f.len()]);
        let d = &mut self.inner;
        py.detach(|| d.filtered(f, &mut s, &mut e)).map_err(value_error)?;
        Ok((PyArray1::from_vec(py, s).reshape([lines, samples])?, PyArray1::from_vec(py, e).reshape([lines, samples])?))
    }

    #[getter]
    fn offset(&self) -> f64 {
        self.inner.options().offset
    }

    #[setter]
    fn set_offset(&mut self, offset: f64) -> PyResult<()> {
        self.inner.set_offset(offset).map_err(value_error)
    }

    /// Forgets the recording's levels.
    fn reset_levels(&mut self) {
        self.inner.reset_levels()
    }

    /// The recording's frame level so far (None before the first frame or when off).
    #[getter]
    fn frame_level(&mut self) -> Option<f64> {
        self.inner.frame_level()
    }

    #[getter]
    fn depth_step(&self) -> f64 {
        self.inner.depth_step()
    }

    /// Each line's search range in samples, [first, end).
    #[getter]
    fn ranges(&self) -> Vec<(usize, usize)> {
        self.inner.ranges().to_vec()
    }
}

/// The Twente lab's detection (echovox_core::amode::twente).
#[pyclass(module = "echovox._core", name = "TwenteDetector")]
pub struct PyTwenteDetector {
    inner: TwenteDetector,
    out: Vec<LabEcho>,
}

#[pymethods]
impl PyTwenteDetector {
    #[new]
    fn new(
        windows: PyReadonlyArray2<'_, f64>,
        n_samples: usize,
        sampling_rate: f64,
        depth_step: f64,
    ) -> PyResult<Self> {
        if windows.shape()[1] != 2 {
            return Err(PyValueError::new_err(format!(
                "windows must have shape (n_transducers, 2), got {:?}",
                windows.shape()
            )));
        }
        let w: Vec<[f64; 2]> = slice_of(&windows, "windows")?.chunks_exact(2).map(|c| [c[0], c[1]]).collect();
        Ok(PyTwenteDetector {
            inner: TwenteDetector::new(&w, n_samples, sampling_rate, depth_step).map_err(value_error)?,
            out: Vec::new(),
        })
    }

    /// (depth, sharpness) of every frame of `frames` ((..., n_lines, n_samples)), flat.
    fn detect<'py>(
        &mut self,
        py: Python<'py>,
        frames: &Bound<'py, PyAny>,
    ) -> PyResult<(Bound<'py, PyArray1<f64>>, Bound<'py, PyArray1<f64>>)> {
        let mut out = std::mem::take(&mut self.out);
        let done = each(&mut self.inner, py, frames, &mut out);
        let arrays = done.map(|_| (column(py, &out, |e| e.depth), column(py, &out, |e| e.sharpness)));
        self.out = out;
        arrays
    }

    /// The envelope of every line over its window (zero elsewhere).
    fn envelopes<'py>(
        &mut self,
        py: Python<'py>,
        frame: PyReadonlyArray2<'py, f64>,
    ) -> PyResult<Bound<'py, PyArray2<f64>>> {
        let (lines, samples) = self.inner.shape();
        if frame.shape() != [lines, samples] {
            return Err(PyValueError::new_err(format!(
                "frame must have shape ({lines}, {samples}), got {:?}",
                frame.shape()
            )));
        }
        let f = slice_of(&frame, "frame")?;
        let mut e = vec![0.0; f.len()];
        let d = &mut self.inner;
        py.detach(|| d.envelopes(f, &mut e)).map_err(value_error)?;
        PyArray1::from_vec(py, e).reshape([lines, samples])
    }
}
