"""``overview.png``: what the demo did, in one picture drawn with OpenCV (no plotting library):
the reconstructed volume's three orthogonal slices with labels, axis directions and a
millimetre scale bar, and the per-frame errors of the A-mode and optical tracking parts."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .. import io

__all__ = ["write_overview"]

_WHITE, _GREY, _BLACK = (255, 255, 255), (150, 150, 150), (0, 0, 0)
_COLOURS = [(40, 110, 230), (30, 160, 60), (200, 80, 40)]  # BGR: orange-red, green, blue
_FONT = 0  # cv2.FONT_HERSHEY_SIMPLEX


def _text(img, text, xy, scale=0.5, colour=_WHITE, thickness=1):
    import cv2

    cv2.putText(img, text, (int(xy[0]), int(xy[1])), _FONT, scale, colour, thickness, cv2.LINE_AA)


def _slice_panel(
    plane: np.ndarray, pixel_mm: tuple[float, float], title: str, right: str, down: str, height: int = 340
) -> np.ndarray:
    """One slice as a grey panel ``height`` px high, square voxels, with its title, the
    directions of its two axes and a 10 mm scale bar."""
    import cv2

    img = np.asarray(plane, np.float32)
    hi = float(np.percentile(img, 99.5)) or 1.0
    grey = np.clip(img / hi * 255.0, 0, 255).astype(np.uint8)
    h_mm, w_mm = grey.shape[0] * pixel_mm[0], grey.shape[1] * pixel_mm[1]
    scale = (height - 50) / h_mm  # panel px per mm
    width = max(int(round(w_mm * scale)), 200)
    body = cv2.resize(grey, (int(round(w_mm * scale)), height - 50), interpolation=cv2.INTER_NEAREST)
    panel = np.zeros((height, width + 24, 3), np.uint8)
    panel[30 : 30 + body.shape[0], 10 : 10 + body.shape[1]] = body[..., None]
    _text(panel, title, (10, 20), 0.55)
    bar = int(round(10 * scale))
    y = height - 10
    cv2.line(panel, (10, y), (10 + bar, y), _WHITE, 2)
    _text(panel, "10 mm", (16 + bar, y + 4), 0.4)
    cv2.arrowedLine(panel, (width - 60, y), (width - 30, y), _GREY, 1, tipLength=0.3)
    _text(panel, right, (width - 25, y + 4), 0.4, _GREY)
    cv2.arrowedLine(panel, (width + 10, 34), (width + 10, 64), _GREY, 1, tipLength=0.3)
    _text(panel, down, (width + 6, 80), 0.4, _GREY)
    return panel


def _plot(series: dict[str, np.ndarray], title: str, ylabel: str, size=(560, 260)) -> np.ndarray:
    """A line plot of per-frame values: axes, ticks, a legend with each series' median."""
    import cv2

    w, h = size
    img = np.full((h, w, 3), 255, np.uint8)
    left, right, top, bottom = 55, 15, 30, 35
    values = [np.asarray(v, float) for v in series.values() if len(v)]
    top_value = max(float(np.percentile(np.concatenate(values), 99)) * 1.15, 1e-3) if values else 1.0
    n = max((len(v) for v in values), default=1)
    _text(img, title, (left, 20), 0.5, _BLACK)
    cv2.rectangle(img, (left, top), (w - right, h - bottom), _BLACK, 1)
    for k in range(5):
        value = top_value * k / 4
        y = int(h - bottom - (h - top - bottom) * k / 4)
        cv2.line(img, (left - 4, y), (left, y), _BLACK, 1)
        _text(img, f"{value:.2f}", (4, y + 4), 0.35, _BLACK)
    for k in range(5):
        x = int(left + (w - left - right) * k / 4)
        cv2.line(img, (x, h - bottom), (x, h - bottom + 4), _BLACK, 1)
        _text(img, f"{int(round((n - 1) * k / 4))}", (x - 8, h - bottom + 16), 0.35, _BLACK)
    _text(img, "frame", (w // 2 - 15, h - 4), 0.4, _BLACK)
    _text(img, ylabel, (4, top - 8), 0.35, _BLACK)
    for i, (name, v) in enumerate(series.items()):
        v = np.asarray(v, float)
        if not len(v):
            continue
        xs = left + (w - left - right) * np.arange(len(v)) / max(n - 1, 1)
        ys = h - bottom - (h - top - bottom) * np.clip(v / top_value, 0, 1)
        pts = np.stack([xs, ys], axis=1).round().astype(np.int32)
        cv2.polylines(img, [pts], False, _COLOURS[i % 3], 1, cv2.LINE_AA)
        _text(img, f"{name}: median {np.median(v):.3f}", (left + 10, top + 18 + 16 * i), 0.4, _COLOURS[i % 3])
    return img


def _row(panels: list[np.ndarray], background=0) -> np.ndarray:
    height = max(p.shape[0] for p in panels)
    padded = [np.pad(p, ((0, height - p.shape[0]), (0, 10), (0, 0)), constant_values=background) for p in panels]
    return np.concatenate(padded, axis=1)


def write_overview(out_dir, results: dict) -> Path:
    """Draws ``overview.png`` in ``out_dir`` from the demo's volume (``volume.nrrd``) and the
    per-frame errors in ``results`` (the demo parts' return values); returns its path."""
    import cv2

    out = Path(out_dir)
    vol = io.read_volume(out / "volume.nrrd")
    data = vol.data
    nz, ny, nx = data.shape
    sx, sy, sz = vol.spacing
    bone_plane = int(np.argmax(data.mean(axis=(1, 2))))
    slices = _row(
        [
            _slice_panel(
                data[:, ny // 2, :], (sz, sx), f"axial, y = {int(round(vol.origin[1] + sy * (ny // 2))):d} mm", "x", "z"
            ),
            _slice_panel(
                data[:, :, nx // 2],
                (sz, sy),
                f"sagittal, x = {int(round(vol.origin[0] + sx * (nx // 2))):d} mm",
                "y",
                "z",
            ),
            _slice_panel(
                data[bone_plane], (sy, sx), f"coronal, z = {int(round(vol.origin[2] + sz * bone_plane)):d} mm", "x", "y"
            ),
        ]
    )
    sweep = results.get("sweep", {})
    rows = [slices]
    plots = []
    if "amode" in results:
        a = results["amode"]
        plots.append(
            _plot(
                {"position error (mm)": a["error_mm"], "rotation error (deg)": a["rotation_deg"]},
                f"A-mode bone tracking, {a['frames']} frames vs simulated truth",
                "mm / deg",
            )
        )
    if "tracking" in results:
        t = results["tracking"]
        plots.append(
            _plot(
                {"echovox edges": t["edges"]["error_mm"], "OpenCV sub-pixel": t["subpix"]["error_mm"]},
                f"ArUco dodecahedron, {t['frames']} frames: position error vs truth",
                "mm",
            )
        )
    if plots:
        rows.append(_row(plots, background=255))
    width = max(r.shape[1] for r in rows)
    header = np.zeros((40, width, 3), np.uint8)
    _text(
        header,
        f"echovox demo: freehand sweep reconstructed into {sweep.get('volume', '')}; bone surface vs phantom: median "
        f"{sweep.get('surface_median_mm', float('nan')):.2f} mm",
        (10, 26),
        0.6,
    )
    rows = [np.pad(r, ((0, 0), (0, width - r.shape[1]), (0, 0))) for r in [header] + rows]
    picture = np.concatenate(rows, axis=0)
    path = out / "overview.png"
    if not cv2.imwrite(str(path), picture):
        raise OSError(f"cannot write {path}")
    return path
