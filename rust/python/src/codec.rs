//! Bindings of the recording codec: a frame's pixels to byte-aligned raw deflate chunks.

use echovox_core::codec;
use numpy::PyReadonlyArray1;
use pyo3::prelude::*;
use pyo3::types::PyBytes;

use crate::{slice_of, value_error};

/// (chunk, adler32): the frame's bytes (a flat uint8 array) as raw deflate in byte-aligned
/// strips compressed in parallel, the GIL released; see echovox_core::codec::deflate_frame.
#[pyfunction]
#[pyo3(signature = (data, strips, level, reverse_triplets, adler))]
pub fn deflate_frame<'py>(
    py: Python<'py>,
    data: PyReadonlyArray1<'py, u8>,
    strips: usize,
    level: u32,
    reverse_triplets: bool,
    adler: u32,
) -> PyResult<(Bound<'py, PyBytes>, u32)> {
    let d = slice_of(&data, "data")?;
    let (chunk, sum) = py.detach(|| codec::deflate_frame(d, strips, level, reverse_triplets, adler)).map_err(value_error)?;
    Ok((PyBytes::new(py, &chunk), sum))
}
