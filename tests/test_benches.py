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
