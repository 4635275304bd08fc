"""One live query against a long pose stream: `echovox.Trajectory.at` (checked once, O(log n)
per query) beside `echovox.resample_poses` (checks every sample on each call) and scipy's
prebuilt `Slerp` + `np.interp`, at 20,000 and 120,000 poses, in one process, in turns; and
`Trajectory.append` per sample. The answers are checked equal bit for bit.

    python benches/trajectory.py
"""

from __future__ import annotations

import sys
import time
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation, Slerp

import echovox as ev
from echovox import transforms as tf

sys.path.insert(0, str(Path(__file__).resolve().parent))
from band import per_call  # noqa: E402


def main() -> None:
    for n in (20_000, 120_000):
        t = np.arange(n) / 200.0
        p = tf.from_rotvec(
            np.column_stack([np.sin(t), np.cos(0.3 * t), 0.1 * t]), np.column_stack([t, 2 * t, np.sin(t)])
        )
        tr = ev.Trajectory(t, p, max_gap=0.1)
        q = float(t[n // 2] + 0.001)
        qa = np.array([q])
        slerp = Slerp(t, Rotation.from_matrix(p[:, :3, :3]))
        assert np.array_equal(tr.at(qa)[0], ev.resample_poses(t, p, qa, max_gap=0.1)[0])
        a = per_call(lambda: tr.at(q), 20_000)
        b = per_call(lambda: tr.at(qa), 20_000)
        c = per_call(lambda: ev.resample_poses(t, p, qa, max_gap=0.1), n=200)
        d = per_call(lambda: (slerp(qa).as_matrix(), [np.interp(qa, t, p[:, k, 3]) for k in range(3)]), n=2000)
        print(
            f"{n} poses, one query: Trajectory.at {a * 1e6:.2f} us (a float), {b * 1e6:.2f} us (an array); "
            f"resample_poses {c * 1e3:.2f} ms; scipy prebuilt Slerp + np.interp {d * 1e6:.1f} us; same bits: True"
        )
    grow = ev.Trajectory(max_gap=0.5)
    eye = np.eye(4)
    t0 = time.perf_counter()
    for i in range(100_000):
        grow.append(i * 0.005, eye)
    print(f"Trajectory.append: {(time.perf_counter() - t0) / 100_000 * 1e6:.2f} us per sample")


if __name__ == "__main__":
    main()
