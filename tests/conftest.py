from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import settings

# the same examples on every run, so that CI is reproducible
settings.register_profile("echovox", derandomize=True, deadline=None)
settings.load_profile("echovox")

ROOT = Path(__file__).resolve().parents[1]


def data_dir() -> Path | None:
    env = os.environ.get("ECHOVOX_DATA")
    candidates = [Path(env)] if env else []
    candidates.append(ROOT.parent / "shared" / "data")
    for c in candidates:
        if c.is_dir():
            return c
    return None


@pytest.fixture(scope="session")
def shared_data() -> Path:
    d = data_dir()
    if d is None:
        pytest.skip("reference data not found: set ECHOVOX_DATA or place it at ../shared/data")
    return d


@pytest.fixture(scope="session")
def plus_images(shared_data) -> Path:
    return shared_data / "plus" / "TestImages"
