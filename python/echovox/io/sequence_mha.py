"""PLUS / IGSIO tracked sequences in MetaImage: ``.mha`` (data inline) and ``.mhd`` with a
detached ``.raw`` / ``.zraw``."""

from __future__ import annotations

from pathlib import Path


from . import metaimage
from .errors import FormatError
from .orientation import from_mf, to_mf
from .tracked_sequence import TrackedSequence, decode_frames, encode_frames, split_frame_fields

# fields this module writes itself from the data; everything else is kept verbatim
_LAYOUT = {
    "ObjectType",
    "NDims",
    "BinaryData",
    "BinaryDataByteOrderMSB",
    "ElementByteOrderMSB",
    "CompressedData",
    "CompressedDataSize",
    "DimSize",
    "ElementType",
    "ElementNumberOfChannels",
    "ElementDataFile",
    "UltrasoundImageOrientation",
    "UltrasoundImageType",
    "Kinds",
}
_DEFAULTS = [
    ("AnatomicalOrientation", "RAI"),
    ("CenterOfRotation", "0 0 0"),
    ("ElementSpacing", "1 1 1"),
    ("Offset", "0 0 0"),
    ("TransformMatrix", "1 0 0 0 1 0 0 0 1"),
]


def read(path) -> TrackedSequence:
    header = metaimage.read_header(path)
    path = header.path
    ndims = header.ints("NDims", 1)[0]
    if ndims not in (2, 3):
        raise FormatError(path, "NDims", f"a tracked sequence has 2 or 3 dimensions, got {ndims}")
    dims = header.ints("DimSize", ndims)
    if any(d < 0 for d in dims):
        raise FormatError(path, "DimSize", f"negative size in {dims}")
    width, height = dims[0], dims[1]
    n = dims[2] if ndims == 3 else 1
    channels = header.ints("ElementNumberOfChannels", 1)[0] if header.get("ElementNumberOfChannels") else 1
    if channels < 1:
        raise FormatError(path, "ElementNumberOfChannels", f"must be >= 1, got {channels}")
    dtype = metaimage.element_dtype(header, allow_other=width * height == 0)
    pixels = metaimage.read_pixels(header, width * height * n * channels, dtype)
    shape = (n, height, width) + ((channels,) if channels > 1 else ())
    glob, frames = split_frame_fields(path, header.fields)
    orientation = glob.get("UltrasoundImageOrientation", "")
    try:
        images = to_mf(pixels.reshape(shape), orientation)
    except ValueError as exc:
        raise FormatError(path, "UltrasoundImageOrientation", str(exc)) from None
    decoded = decode_frames(path, n, frames)
    return TrackedSequence(
        images=images,
        orientation=orientation,
        image_type=glob.get("UltrasoundImageType"),
        fields={k: v for k, v in glob.items() if k not in _LAYOUT},
        **decoded,
    )


def write(path, seq: TrackedSequence, orientation: str, compress: bool, stream=None) -> None:
    """Writes ``seq``; ``stream``: its pixels already compressed (see :func:`metaimage.write`)."""
    n = len(seq)
    if stream is not None and orientation not in ("MF", ""):
        raise ValueError("a prepared stream holds frames in MF orientation")
    images = seq.images if stream is not None else from_mf(seq.images, orientation)
    height, width = images.shape[1], images.shape[2]
    fields = [("NDims", "3")]
    kept = dict(seq.fields)
    for key, default in _DEFAULTS:
        fields.append((key, kept.pop(key, default)))
    fields.append(("DimSize", f"{width} {height} {n}"))
    if seq.components > 1:
        fields.append(("ElementNumberOfChannels", str(seq.components)))
    fields.append(("Kinds", "domain domain list"))
    if orientation:
        fields.append(("UltrasoundImageOrientation", orientation))
    if seq.image_type:
        fields.append(("UltrasoundImageType", seq.image_type))
    fields += [(k, v) for k, v in kept.items() if " " not in k]
    fields += encode_frames(seq, "ImageStatus")
    metaimage.write(Path(path), fields, images, compress, stream)
