"""Tracked sequences in NRRD: the PLUS layout (``.igs.nrrd``: list axis last, per-frame
``Seq_FrameNNNN_*:=`` fields) and 3D Slicer volume sequences (``.seq.nrrd``: list axis last,
``axis K index values`` holding the timestamps; older files put the list axis first)."""

from __future__ import annotations


import numpy as np

from ._payload import compress as deflate
from .errors import FormatError
from .nrrd_header import DTYPE_NAME, read_data, read_header
from .orientation import from_mf, to_mf
from .tracked_sequence import TrackedSequence, decode_frames, encode_frames, fmt, fmt_list, split_frame_fields
from .metaimage import parse_numbers

_COMPONENT_KINDS = {
    "vector",
    "covariant-vector",
    "normal",
    "rgb-color",
    "rgba-color",
    "3-color",
    "4-color",
    "scalar",
    "2-vector",
    "3-vector",
    "4-vector",
    "complex",
    "point",
}
_ORIENTATION_KEY, _TYPE_KEY = "ultrasound image orientation", "ultrasound image type"
_AXIS_KEY_PREFIX = "axis "


def _spacing(header, domain_axes) -> list[float] | None:
    raw = header.fields.get("space directions")
    if raw is None:
        return None
    vectors = raw.replace(")", ") ").split()
    # tokens are '(a,b[,c])' or 'none'
    parsed = []
    for tok in vectors:
        if tok == "none":
            parsed.append(None)
        else:
            try:
                parsed.append(np.array([float(v) for v in tok.strip("()").split(",")]))
            except ValueError:
                raise FormatError(header.path, "space directions", f"malformed vector {tok!r}") from None
    if len(parsed) != len(header.ints("sizes")):
        raise FormatError(header.path, "space directions", f"expected one entry per axis, got {len(parsed)}")
    return [float(np.linalg.norm(parsed[a])) if parsed[a] is not None else 1.0 for a in domain_axes]


def read(path) -> TrackedSequence:
    header = read_header(path)
    path = header.path
    sizes = header.ints("sizes")
    kinds = header.fields.get("kinds", " ".join(["domain"] * len(sizes))).lower().split()
    if len(kinds) != len(sizes):
        raise FormatError(path, "kinds", f"expected {len(sizes)} kinds, got {len(kinds)}")
    lists = [a for a, k in enumerate(kinds) if k in ("list", "time")]
    domains = [a for a, k in enumerate(kinds) if k in ("domain", "space")]
    comps = [a for a, k in enumerate(kinds) if k in _COMPONENT_KINDS]
    if (
        len(lists) > 1
        or len(comps) > 1
        or len(domains) not in (2, 3)
        or len(lists) + len(comps) + len(domains) != len(kinds)
    ):
        raise FormatError(
            path, "kinds", f"expected 2 or 3 domain axes, at most one list and one component axis, got {kinds}"
        )
    if len(domains) == 3 and sizes[domains[2]] != 1:
        raise FormatError(
            path, "sizes", f"frames of a tracked sequence are 2D; this holds volumes of depth {sizes[domains[2]]}"
        )
    flat = read_data(header)
    arr = flat.reshape(sizes[::-1])
    npax = lambda a: len(sizes) - 1 - a  # noqa: E731  (numpy axis of NRRD axis a)
    order = [npax(a) for a in lists] + [npax(a) for a in reversed(domains)] + [npax(a) for a in comps]
    arr = arr.transpose(order)
    if not lists:
        arr = arr[None]
    if len(domains) == 3:
        arr = arr[:, 0]
    if comps and sizes[comps[0]] == 1:
        arr = arr[..., 0]
    n = arr.shape[0]
    kv = dict(header.key_values)
    orientation = kv.pop(_ORIENTATION_KEY, "")
    image_type = kv.pop(_TYPE_KEY, None)
    glob, frames = split_frame_fields(path, kv)
    try:
        images = to_mf(arr, orientation)
    except ValueError as exc:
        raise FormatError(path, _ORIENTATION_KEY, str(exc)) from None
    decoded = decode_frames(path, n, frames)
    if lists:
        index_key = f"axis {lists[0]} index values"
        # Slicer's own files carry the time in the index values; PLUS fields win where present
        if index_key in glob and not frames:
            values = parse_numbers(path, index_key, glob[index_key])
            if len(values) != n:
                raise FormatError(path, index_key, f"expected {n} values, got {len(values)}")
            decoded["timestamps"] = np.array(values)
    # axis-numbered keys describe this file's layout; they are written anew
    glob = {k: v for k, v in glob.items() if not k.startswith(_AXIS_KEY_PREFIX)}
    spacing = _spacing(header, domains[:2])
    if spacing is not None and "ElementSpacing" not in glob:
        glob["ElementSpacing"] = " ".join(fmt(s) for s in spacing + [1.0])
    return TrackedSequence(images=images, orientation=orientation, image_type=image_type, fields=glob, **decoded)


def write(path, seq: TrackedSequence, orientation: str, compress: bool, layout: str = "plus") -> None:
    """``layout="plus"``: dimension 3 (4 with components), sizes [C] W H N, list axis last, as
    PLUS writes. ``layout="slicer"``: dimension 4 (5), sizes [C] W H 1 N, the timestamps also in
    ``axis K index values``, as 3D Slicer's Sequences module writes volume sequences. Both carry
    every PLUS per-frame field."""
    if layout not in ("plus", "slicer"):
        raise ValueError(f"layout must be 'plus' or 'slicer', got {layout!r}")
    images = from_mf(seq.images, orientation)
    n, height, width = images.shape[:3]
    comp = seq.components > 1
    key = images.dtype.newbyteorder("<").str[1:]
    if key not in DTYPE_NAME:
        raise TypeError(f"pixel type {images.dtype} cannot be written to NRRD")
    fields = dict(seq.fields)
    # the pixel spacing goes into the space directions; the full ElementSpacing text is kept too
    sx, sy = (
        (parse_numbers(path, "ElementSpacing", fields["ElementSpacing"]) + [1.0, 1.0])[:2]
        if "ElementSpacing" in fields
        else (1.0, 1.0)
    )
    comp_kind, comp_size, comp_dir = (["vector"], [str(seq.components)], ["none"]) if comp else ([], [], [])
    if layout == "plus":
        kinds = comp_kind + ["domain", "domain", "list"]
        sizes = comp_size + [str(width), str(height), str(n)]
        space = [
            "space dimension: 2",
            "space directions: " + " ".join(comp_dir + [f"({fmt(sx)},0)", f"(0,{fmt(sy)})", "none"]),
            "space origin: (0,0)",
        ]
    else:
        kinds = comp_kind + ["domain", "domain", "domain", "list"]
        sizes = comp_size + [str(width), str(height), "1", str(n)]
        space = [
            "space: left-posterior-superior",
            "space directions: " + " ".join(comp_dir + [f"({fmt(sx)},0,0)", f"(0,{fmt(sy)},0)", "(0,0,1)", "none"]),
            "space origin: (0,0,0)",
        ]
    list_axis = len(kinds) - 1
    lines = [
        "NRRD0004",
        "# Complete NRRD file format specification at:",
        "# http://teem.sourceforge.net/nrrd/format.html",
        f"type: {DTYPE_NAME[key]}",
        f"dimension: {len(kinds)}",
        *space,
        f"sizes: {' '.join(sizes)}",
        f"kinds: {' '.join(kinds)}",
        f"encoding: {'gzip' if compress else 'raw'}",
        "endian: little",
    ]
    kvs: list[tuple[str, str]] = []
    if orientation:
        kvs.append((_ORIENTATION_KEY, orientation))
    if seq.image_type:
        kvs.append((_TYPE_KEY, seq.image_type))
    if layout == "slicer":
        ts = np.where(np.isfinite(seq.timestamps), seq.timestamps, np.arange(n, dtype=float))
        kvs += [
            (f"axis {list_axis} index type", "numeric"),
            (f"axis {list_axis} index values", fmt_list(ts)),
            (f"axis {list_axis} quantity", "time"),
            (f"axis {list_axis} unit", "s"),
            ("DataNodeClassName", fields.pop("DataNodeClassName", "vtkMRMLScalarVolumeNode")),
        ]
    kvs += list(fields.items()) + encode_frames(seq, "Status")
    for k, v in kvs:
        if "\n" in k + v or ":=" in k:
            raise ValueError(f"field {k!r} cannot be written to NRRD (holds a newline or ':=')")
    text = "\n".join(lines + [f"{k}:={v}" for k, v in kvs]) + "\n\n"
    payload = np.ascontiguousarray(images).astype(images.dtype.newbyteorder("<"), copy=False).tobytes()
    if compress:
        payload = deflate(payload, "gzip")
    from .atomic import atomic_path

    with atomic_path(path) as tmp, open(tmp, "wb") as fh:
        fh.write(text.encode("latin-1"))
        fh.write(payload)
