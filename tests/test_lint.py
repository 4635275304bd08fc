"""The linters and formatters of both languages over the whole tree (CI runs them through this file).

Python: ruff's lint rules and format check (pyproject.toml's [tool.ruff]). Rust: rustfmt's check
(rustfmt.toml) and clippy with every warning an error (the workspace's [lints]: the few style lints the
numeric code departs from are allowed there with their reasons; unsafe_op_in_unsafe_fn is denied).
"""

import shutil
import subprocess
import sys

import pytest

from conftest import ROOT

PYTHON_TREES = ["python", "tests", "benches", "docs"]
WIDTH = 120


def run(cmd: list[str], timeout: float = 1200) -> subprocess.CompletedProcess:
    return subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True, timeout=timeout)


def test_ruff_lint():
    r = run([sys.executable, "-m", "ruff", "check", *PYTHON_TREES])
    assert r.returncode == 0, r.stdout + r.stderr


def test_ruff_format():
    r = run([sys.executable, "-m", "ruff", "format", "--check", *PYTHON_TREES])
    assert r.returncode == 0, r.stdout + r.stderr


def cargo() -> str:
    exe = shutil.which("cargo")
    if exe is None:
        pytest.fail("cargo not found: the Rust toolchain is needed to build echovox")
    return exe


def test_rustfmt():
    r = run([cargo(), "fmt", "--all", "--check"])
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]


def test_clippy_no_warnings():
    r = run([cargo(), "clippy", "--workspace", "--all-targets", "--release", "--", "-D", "warnings"], timeout=2400)
    assert r.returncode == 0, r.stderr[-6000:]


def test_lines_within_the_formatters_width():
    """rustfmt leaves long string literals and comments alone and ruff's E501 covers only Python: every
    tracked source line of both languages within the width both formatters are set to."""
    files = run(["git", "ls-files", "*.py", "*.rs", "*.pyi"]).stdout.split()
    if not files:
        pytest.skip("not a git checkout")
    long = []
    for f in files:
        for k, line in enumerate((ROOT / f).read_text(encoding="utf-8").splitlines(), 1):
            if len(line) > WIDTH:
                long.append(f"{f}:{k} ({len(line)})")
    assert not long, "\n".join(long[:30])
    assert f"max_width = {WIDTH}" in (ROOT / "rustfmt.toml").read_text()
    assert f"line-length = {WIDTH}" in (ROOT / "pyproject.toml").read_text()
