"""The wheel: `maturin build --release` (the README's command for a lab's other machines) makes one
abi3 manylinux wheel, which installs into a fresh virtual environment and runs there with no Rust
toolchain on the PATH."""

import os
import re
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]


@pytest.fixture(scope="module")
def wheel(tmp_path_factory) -> Path:
    out = tmp_path_factory.mktemp("wheel")
    maturin = shutil.which("maturin") or pytest.fail("maturin not found: it builds echovox (pip install maturin)")
    r = subprocess.run(
        [maturin, "build", "--release", "--out", str(out)], capture_output=True, text=True, timeout=3000, cwd=ROOT
    )
    assert r.returncode == 0, r.stderr[-3000:]
    (whl,) = out.glob("echovox-*.whl")
    return whl


def test_one_abi3_manylinux_wheel(wheel):
    assert re.fullmatch(r"echovox-[\d.]+-cp39-abi3-manylinux_2_\d+_x86_64\.whl", wheel.name), wheel.name
    names = set(zipfile.ZipFile(wheel).namelist())
    for needed in (
        "echovox/_core.abi3.so",
        "echovox/py.typed",
        "echovox/_core.pyi",
        "echovox/view/page.html",
        "echovox/data/registry.txt",
    ):
        assert needed in names, needed


def interpreters() -> list[str]:
    """This Python, and the oldest the wheel is for (3.9) where the machine has it (pyenv's, say)."""
    out = [sys.executable]
    for candidate in (
        shutil.which("python3.9"),
        str(Path.home() / ".pyenv" / "versions" / "3.9.18" / "bin" / "python"),
    ):
        if candidate and Path(candidate).is_file():
            r = subprocess.run(
                [candidate, "-c", "import sys; print(sys.version_info[:2])"], capture_output=True, text=True
            )
            if r.returncode == 0 and r.stdout.strip() == "(3, 9)":
                out.append(candidate)
                break
    return out


@pytest.mark.parametrize("python", interpreters(), ids=lambda p: "this-python" if p == sys.executable else "python3.9")
def test_installs_and_runs_without_rust(wheel, tmp_path, python):
    venv = tmp_path / "venv"
    subprocess.run([python, "-m", "venv", str(venv)], check=True, timeout=300)
    py = venv / "bin" / "python"
    r = subprocess.run(
        [str(py), "-m", "pip", "install", "-q", "--disable-pip-version-check", str(wheel)],
        capture_output=True,
        text=True,
        timeout=1800,
    )
    assert r.returncode == 0, r.stderr[-3000:]
    # no cargo, rustc or rustup anywhere on the PATH the installed package runs with
    path = os.pathsep.join(
        p for p in os.environ.get("PATH", "").split(os.pathsep) if p and not (Path(p) / "cargo").exists()
    )
    env = {
        "PATH": path,
        "HOME": str(tmp_path),
        "CARGO_HOME": str(tmp_path / "none"),
        "RUSTUP_HOME": str(tmp_path / "none"),
    }
    smoke = (
        "import numpy as np, echovox as ev, shutil, sys\n"
        "assert shutil.which('cargo') is None and shutil.which('rustc') is None\n"
        f"assert ev.__file__.startswith({str(venv)!r}), ev.__file__\n"
        "from echovox.demo.samples import sample_sequence\n"
        "seq = sample_sequence()\n"
        "rec = ev.VolumeReconstructor(1.0)\n"
        "rec.fit_grid(seq.transforms['ProbeToTracker'], seq.frame_size)\n"
        "used = rec.insert_many(seq.images, seq.transforms['ProbeToTracker'])\n"
        "vol = rec.volume()\n"
        "assert used == len(seq) and vol.data.any()\n"
        "print('ok', ev.__version__, ev.simd_level(), vol.dimensions)\n"
    )
    r = subprocess.run([str(py), "-c", smoke], capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path)
    assert r.returncode == 0 and r.stdout.startswith("ok "), r.stdout + r.stderr[-3000:]
    r = subprocess.run(
        [str(venv / "bin" / "echovox"), "info"], capture_output=True, text=True, timeout=600, env=env, cwd=tmp_path
    )
    assert r.returncode == 0 and "frames" in r.stdout, r.stderr[-2000:]
