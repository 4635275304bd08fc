"""The figures the README quotes from PLUS's own recordings, measured: N-wire probe calibration on
fCal's recording (fCal_Test_Calibration_3NWires, 188 frames) against fCal's result file, and
temporal calibration on PLUS's water-tank recordings against PLUS's TrackerLagSec. (The tests
assert the same figures within their bounds; this prints them.)

    python benches/reference_data.py
"""

from __future__ import annotations

import os
import re
import sys
import time
import xml.etree.ElementTree as ET
from pathlib import Path

import numpy as np

import echovox.io as io
from echovox.calibration import nwire, temporal

HERE = Path(__file__).resolve().parent
DATA = Path(os.environ.get("ECHOVOX_DATA", HERE.parent.parent / "shared" / "data")) / "plus"
#: the corners of fCal's 820 x 616 image, for the distance between two ImageToProbe transforms
CORNERS = np.array([[0, 0, 0, 1], [820, 0, 0, 1], [0, 616, 0, 1], [820, 616, 0, 1]], float)


def fcal_figures() -> dict:
    images = DATA / "TestImages"
    root = ET.parse(images / "FreehandCalibration3NWires.results.xml").getroot()
    plus = np.array(root.find(".//CalibrationResults/Transform").get("Matrix").split(), float).reshape(4, 4)
    plus_error = float(root.find(".//ReprojectionError3DStatistics").get("CalibrationMeanMm"))
    plus_points = np.array(
        [
            [[float(v) for v in p.get("Position").split()[:2]] for p in f.find("SegmentedPoints").findall("Point")]
            for f in root.find(".//CalibrationData").findall("Frame")
        ]
    )
    sequence = io.read_sequence(images / "fCal_Test_Calibration_3NWires.igs.mha")
    config = DATA / "ConfigFiles" / "Testing" / "PlusDeviceSet_fCal_Sim_SpatialCalibration_1.2.xml"
    t0 = time.perf_counter()
    r = nwire(sequence, config)
    seconds = time.perf_counter() - t0
    d = np.linalg.norm(r.points_px - plus_points, axis=2)
    corner_mm = np.linalg.norm((CORNERS @ (r.image_to_probe - plus).T)[:, :3], axis=1).max()
    return dict(
        frames=len(sequence),
        segmented=int(r.segmented.sum()),
        median_px=float(np.median(d)),
        p95_px=float(np.percentile(d, 95)),
        corner_mm=float(corner_mm),
        error_mm=float(r.reprojection_3d_mean),
        plus_error_mm=plus_error,
        seconds=seconds,
    )


def temporal_figures() -> list[dict]:
    images = DATA / "TestImages"
    plus_lag = float(
        re.search(r'TrackerLagSec="([^"]+)"', (images / "TemporalCalibrationResultsBaseline.xml").read_text()).group(1)
    )
    video = io.read_sequence(images / "WaterTankBottomTranslationVideoBuffer.igs.mha")
    rows = []
    for name in ("WaterTankBottomTranslationTrackerBuffer", "WaterTankBottomTranslationTrackerBuffer-trimmed"):
        tracker = io.read_sequence(images / f"{name}.igs.mha")
        t0 = time.perf_counter()
        r = temporal(tracker, video)
        rows.append(dict(tracker=name, lag=float(r.lag), plus_lag=plus_lag, seconds=time.perf_counter() - t0))
    return rows


def main() -> int:
    f = fcal_figures()
    print(
        f"fCal N-wire ({f['frames']} frames, {f['seconds']:.1f} s): {f['segmented']} segmented; points "
        f"{f['median_px']:.3f} px "
        f"from fCal's (median; 95th percentile {f['p95_px']:.3f} px); ImageToProbe {f['corner_mm']:.4f} mm from fCal's "
        f"at the "
        f"image corners; 3D reprojection error {f['error_mm']:.4f} mm (fCal: {f['plus_error_mm']:.4f} mm)"
    )
    for r in temporal_figures():
        print(
            f"temporal calibration, {r['tracker']} ({r['seconds']:.1f} s): TrackerLagSec {r['lag']:.4f} s "
            f"(PLUS: {r['plus_lag']:.4f} s, difference {1e3 * abs(r['lag'] - r['plus_lag']):.1f} ms; PLUS's tolerance "
            f"5 ms)"
        )
    return 0


if __name__ == "__main__":
    sys.exit(main())
