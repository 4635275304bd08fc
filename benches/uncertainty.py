"""Predicted against observed pose spread (``pose_uncertainty``): a brace on the sample bone,
its true echo depths plus Gaussian noise along the beams, ICP from the true pose over many
noisy frames; the observed standard deviation along each principal direction of the
predicted covariance over the predicted one.

    python benches/uncertainty.py [--trials 400]
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "tests"))

from test_uncertainty import ratios, spread  # noqa: E402  (the experiment the tests run)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("--trials", type=int, default=400)
    args = ap.parse_args()
    print(
        "| transducers | echo noise (mm) | kernel | predicted std, weakest direction (mm) | observed (mm) | observed / "
        "predicted, each direction (weakest first) |"
    )
    print("|---|---|---|---|---|---|")
    for n, sigma, kernel, scale in [
        (26, 0.1, "tukey", 2.0),
        (26, 0.3, "tukey", 2.0),
        (26, 0.6, "tukey", 2.0),
        (12, 0.3, "tukey", 2.0),
        (40, 0.3, "tukey", 2.0),
        (26, 0.3, "l2", 1.0),
        (26, 0.3, "huber", 0.5),
    ]:
        predicted, observed, _ = spread(n, sigma, args.trials, kernel, scale)
        r = ratios(predicted, observed)
        top = np.sqrt(np.linalg.eigvalsh(predicted).max())
        print(
            f"| {n} | {sigma} | {kernel} ({scale} mm) | {top:.3f} | {top * r[0]:.3f} | "
            f"{' '.join(f'{v:.2f}' for v in r)} |"
        )


if __name__ == "__main__":
    main()
