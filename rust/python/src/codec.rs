//! Bindings of the codecs: a frame's pixels to byte-aligned raw deflate chunks, and the
//! CRC-64 of OpenIGTLink messages.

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
    let (chunk, sum) =
        py.detach(|| codec::deflate_frame(d, strips, level, reverse_triplets, adler)).map_err(value_error)?;
    Ok((PyBytes::new(py, &chunk), sum))
}

/// The CRC-64 (ECMA-182, OpenIGTLink's) of bytes or a flat uint8 array, the GIL released.
#[pyfunction]
#[pyo3(signature = (data, crc=0))]
pub fn crc64(py: Python<'_>, data: &Bound<'_, PyAny>, crc: u64) -> PyResult<u64> {
    if let Ok(b) = data.cast::<PyBytes>() {
        let bytes = b.as_bytes();
        return Ok(py.detach(|| codec::crc64(crc, bytes)));
    }
    let a: PyReadonlyArray1<'_, u8> = data
        .extract()
        .map_err(|_| pyo3::exceptions::PyTypeError::new_err("data must be bytes or a 1-D uint8 array"))?;
    let bytes = slice_of(&a, "data")?;
    Ok(py.detach(|| codec::crc64(crc, bytes)))
}
