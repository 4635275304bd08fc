"""Fuzzing of the sequence readers: damaged files either read or raise FormatError, never
anything else (no crash, no other exception type, no runaway allocation)."""

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from echovox.io import FormatError, read_sequence, write_sequence
from echovox.demo.samples import sample_sequence


@pytest.fixture(scope="module")
def originals(tmp_path_factory):
    folder = tmp_path_factory.mktemp("fuzz")
    seq = sample_sequence(frames=4, width=16, height=12)
    out = {}
    for suffix, compress in ((".mha", True), (".mha", False), (".nrrd", True), (".nrrd", False)):
        p = folder / f"s{int(compress)}{suffix}"
        write_sequence(p, seq, compress=compress)
        out[p.name] = p.read_bytes()
    return out


edits = st.lists(st.tuples(st.floats(0, 1, exclude_max=True), st.integers(0, 255)), min_size=1, max_size=8)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(which=st.integers(0, 3), cut=st.floats(0, 1), mutations=edits)
def test_damaged_files_raise_format_error_only(originals, tmp_path, which, cut, mutations):
    name = sorted(originals)[which]
    data = bytearray(originals[name])
    for where, value in mutations:
        data[int(where * len(data))] = value
    data = data[: max(1, int(cut * len(data) * 1.2))]  # sometimes truncated, sometimes whole
    p = tmp_path / name
    p.write_bytes(bytes(data))
    try:
        seq = read_sequence(p)
    except FormatError:
        return
    assert len(seq) >= 1
    assert np.all(np.isfinite(seq.timestamps) | np.isnan(seq.timestamps))


def test_every_reader_raises_only_format_error_on_mutated_files(tmp_path):
    """A seeded campaign of tests/fuzzing.py over every reader's seed files (bounded in time;
    the long campaign's figures are in benches/RESULTS.md)."""
    import os
    from pathlib import Path

    from fuzzing import campaign

    data = Path(os.environ.get("ECHOVOX_DATA", Path(__file__).resolve().parents[1].parent / "shared" / "data"))
    r = campaign(6000, seed=20261217, data=data if data.is_dir() else None, seconds=60, folder=tmp_path)
    assert r["inputs"] >= 1000
    assert not r["findings"], r["findings"][:5]


def test_a_campaign_can_be_limited_to_some_readers(tmp_path):
    """``only`` (the command's --readers) keeps the seeds of those readers, the Twente-style rig
    files among them, and names the readers when one is unknown."""
    from fuzzing import campaign, make_seeds

    seeds = make_seeds(tmp_path / "all")
    assert {"twente.ini", "twente.csv"} <= {name for _, name, _ in seeds}
    r = campaign(300, seed=3, folder=tmp_path / "brace", only={"brace_ini", "brace_table"})
    assert r["inputs"] == 300 and r["seeds"] == sum(reader in ("brace_ini", "brace_table") for reader, _, _ in seeds)
    assert not r["findings"], r["findings"][:5]
    with pytest.raises(ValueError, match="no reader named .'brace_xml'."):
        campaign(10, folder=tmp_path / "bad", only={"brace_xml"})
