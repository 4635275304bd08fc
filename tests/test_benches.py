"""benches/compare.py rewrites RESULTS.md: the sections written up from other scripts survive."""

import importlib.util
from pathlib import Path

BENCHES = Path(__file__).resolve().parents[1] / "benches"


def load_compare():
    spec = importlib.util.spec_from_file_location("compare", BENCHES / "compare.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def test_compare_keeps_the_hand_written_sections(tmp_path):
    compare = load_compare()
    out = tmp_path / "RESULTS.md"
    compare.write_results(out, ["# old table", "| a | 1 |"])
    assert out.read_text() == "# old table\n| a | 1 |\n"
    out.write_text(out.read_text() + f"\n{compare.HAND_WRITTEN}\n## Recording\n\nfigures by hand\n")
    compare.write_results(out, ["# new table", "| a | 2 |"])
    text = out.read_text()
    assert text.startswith("# new table\n| a | 2 |\n") and "old table" not in text
    assert text.endswith(f"{compare.HAND_WRITTEN}\n## Recording\n\nfigures by hand\n")
    # the file compare.py writes has the marker, so a run keeps the recording and fuzzing figures
    results = (BENCHES / "RESULTS.md").read_text()
    assert compare.HAND_WRITTEN in results
    assert "## Recording" in results.split(compare.HAND_WRITTEN, 1)[1]


def test_the_plus_column_comes_from_the_side_by_side_timings(monkeypatch, tmp_path):
    import json
    import statistics

    import pytest

    compare = load_compare()
    import os

    data = Path(os.environ.get("ECHOVOX_DATA", compare.HERE.parent.parent / "shared" / "data"))
    timings = data / "plus" / "peer_timings.json"
    if not timings.is_file():
        pytest.skip("../shared/data/plus/peer_timings.json is not here")
    runs = json.loads(timings.read_text())["runs"]
    per_frame, stick, where, _ = compare.plus_quoted()
    nn = [row["plus_ms"] for run in runs for row in run["rows"] if row["case"] == "NN-MEAN"]
    assert per_frame["NN-MEAN"] == statistics.median(nn) and len(nn) == len(runs)
    assert set(per_frame) == {"NN-MEAN", "LN-MAX", "NN-LATE fan", "LN-MEAN fan"} and 0.5 in stick
    assert "peer_timings.json" in where
    # without the file there is no PLUS column to print
    monkeypatch.setenv("ECHOVOX_DATA", str(tmp_path))
    assert compare.plus_quoted()[:2] == ({}, {})


def test_simd_levels_reads_plus_from_the_side_by_side_timings():
    """benches/simd_levels.py (run by compare.py in a process of its own) imports, takes PLUS's
    figures from peer_timings.json through compare.plus_quoted, and writes a row with or without a
    peer."""
    import sys

    sys.path.insert(0, str(BENCHES))
    try:
        spec = importlib.util.spec_from_file_location("simd_levels", BENCHES / "simd_levels.py")
        module = importlib.util.module_from_spec(spec)
        spec.loader.exec_module(module)
    finally:
        sys.path.remove(str(BENCHES))
    assert module.PLUS_AVX2 == module.compare.plus_quoted()[0]
    row = dict(case="NN-MEAN", path="double", level="avx2", ours=1.5e-3, unit="ms/frame", peer_name="PLUS")
    with_peer, without = module.table([dict(row, peer=7.0e-3), dict(row, peer=None)])[2:]
    assert with_peer.endswith("| 7.00 ms | 4.7x |") and without.endswith("| - | - | - |")


def test_engine_ab_times_two_builds_in_one_process():
    """benches/engine_ab.py loads a second copy of the engine beside the installed one, runs each
    case with both in turns and compares their outputs (the same build twice: the same bits)."""
    import subprocess
    import sys

    from echovox import _core

    cmd = [sys.executable, str(BENCHES / "engine_ab.py"), "--before", _core.__file__, "--rounds", "1"]
    r = subprocess.run([*cmd, "--cases", "nn-late"], capture_output=True, text=True, timeout=600)
    assert r.returncode == 0, r.stderr
    rows = [line for line in r.stdout.splitlines() if line.startswith("| nn-late |")]
    assert [row.split("|")[2].strip() for row in rows] == ["PLUS-compatible", "double"]
    assert all(row.rstrip(" |").endswith("yes") for row in rows), r.stdout
    bad = subprocess.run([*cmd[:3], "/nonexistent/_core.so"], capture_output=True, text=True, timeout=60)
    assert bad.returncode != 0 and "no engine library at /nonexistent/_core.so" in bad.stderr
