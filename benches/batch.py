"""A batch of 8 reconstructions through `echovox.batch.run` on a Dask LocalCluster of one worker
and of two (each worker's engine on its share of the cores), beside the serial run in this
process; the volumes compared bit for bit. The sweeps are the demo's (`simulate_sweep`, 120
frames each, different seeds), reconstructed at 0.4 mm with linear interpolation.

    python benches/batch.py [--sweeps 8] [--frames 120]
"""

from __future__ import annotations

import argparse
import sys
import tempfile
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))

import echovox as ev  # noqa: E402
from compare import cpu_features  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--sweeps", type=int, default=8)
    ap.add_argument("--frames", type=int, default=120)
    args = ap.parse_args()
    from echovox.demo.sweep import image_to_probe, simulate_sweep

    with tempfile.TemporaryDirectory() as tmp:
        d = Path(tmp)
        for k in range(args.sweeps):
            ev.io.write_sequence(d / f"sweep{k}.igs.mha", simulate_sweep(args.frames, seed=k).sequence)
        matrix = " ".join(repr(float(v)) for v in image_to_probe().ravel())
        cfg = d / "recon.xml"
        cfg.write_text(f"""<PlusConfiguration version="2.1">
  <CoordinateDefinitions><Transform From="Image" To="Probe" Matrix="{matrix}"/></CoordinateDefinitions>
  <VolumeReconstruction OutputSpacing="0.4 0.4 0.4" ImageCoordinateFrame="Image" ReferenceCoordinateFrame="Reference"
    Interpolation="LINEAR" Optimization="NONE" CompoundingMode="MEAN" FillHoles="OFF" NumberOfThreads="0"/>
</PlusConfiguration>
""")
        print(f"CPU: {cpu_features()}; {args.sweeps} sweeps of {args.frames} frames")
        results = {}
        for label, workers in (
            ("serial, this process", 0),
            ("LocalCluster, 1 worker", 1),
            ("LocalCluster, 2 workers", 2),
            ("serial again", 0),
        ):
            out = d / f"out-{label.replace(' ', '_').replace(',', '')}"
            r = ev.batch.run(
                "reconstruct",
                sorted(d.glob("sweep*.igs.mha")),
                out,
                {"config": str(cfg)},
                workers=workers,
                progress=False,
            )
            assert not r.failed, r.failed
            results[label] = (r, out)
            per = sum(row["seconds"] for row in r.rows) / len(r.rows)
            print(
                f"{label}: {r.seconds:.2f} s for the batch (cluster start-up included), {per:.2f} s per reconstruction "
                f"inside its task, "
                f"engine threads {sorted({row['engine_threads'] for row in r.rows})}"
            )
        base = results["serial, this process"][1]

        def same(a, b) -> bool:
            va, vb = ev.io.read_volume(a), ev.io.read_volume(b)
            return (
                va.data.tobytes() == vb.data.tobytes()
                and va.origin.tobytes() == vb.origin.tobytes()
                and va.spacing.tobytes() == vb.spacing.tobytes()
            )

        for label, (_, out) in results.items():
            equal = all(same(out / f"sweep{k}.nrrd", base / f"sweep{k}.nrrd") for k in range(args.sweeps))
            print(
                f"  {label}: voxels, origin and spacing equal to the serial run bit for bit: {equal} (the files differ "
                f"only in pynrrd's date line)"
            )
        one, two = results["LocalCluster, 1 worker"][0].seconds, results["LocalCluster, 2 workers"][0].seconds
        print(f"one worker / two workers: {one / two:.2f}x")


if __name__ == "__main__":
    main()
