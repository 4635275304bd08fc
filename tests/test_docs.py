"""The documentation site: mkdocs builds it with warnings as errors (the command-line reference from
the parsers, the API from the docstrings, benches/RESULTS.md included), and every Python block of the
guides runs, page by page in its own namespace, with the working folder set to a copy of the
reference data's PLUS test images."""

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

ROOT = Path(__file__).resolve().parents[1]
GUIDES = sorted((ROOT / "docs" / "guides").glob("*.md"))
#: the guides whose blocks read the reference data's files
NEEDS_DATA = {"reconstruction.md", "viewing.md", "data.md"}


def blocks(page: Path) -> list[str]:
    return re.findall(r"```python\n(.*?)```", page.read_text(encoding="utf-8"), flags=re.S)


def test_the_site_builds_with_warnings_as_errors(tmp_path):
    pytest.importorskip("mkdocs")
    pytest.importorskip("mkdocstrings")
    # the hooks import echovox as this process does (the installed package, or the tree on PYTHONPATH)
    import echovox

    env = dict(
        os.environ,
        PYTHONPATH=os.pathsep.join([str(Path(echovox.__file__).parents[1]), os.environ.get("PYTHONPATH", "")]),
    )
    site = tmp_path / "site"
    r = subprocess.run(
        [sys.executable, "-m", "mkdocs", "build", "--strict", "--site-dir", str(site)],
        cwd=ROOT,
        capture_output=True,
        text=True,
        timeout=900,
        env=env,
    )
    assert r.returncode == 0, r.stdout[-3000:] + r.stderr[-5000:]
    for page in ["index.html", "getting-started/index.html", "api/index.html", "benchmarks/index.html"]:
        assert (site / page).is_file(), page
    for guide in GUIDES:
        assert (site / "guides" / guide.stem / "index.html").is_file(), guide.name
    from echovox.cli import COMMANDS

    cli = (site / "command-line" / "index.html").read_text(encoding="utf-8")
    for name in COMMANDS:
        assert f"echovox {name}" in cli, name
    assert "--plus-compatible" in cli and "--output-mesh" in cli
    api = (site / "api" / "index.html").read_text(encoding="utf-8")
    for name in ("VolumeReconstructor", "EchoDetector", "ArucoTracker", "html_page", "fetch"):
        assert name in api, name
    bench = (site / "benchmarks" / "index.html").read_text(encoding="utf-8")
    assert "Volume reconstruction" in bench  # benches/RESULTS.md's own sections


def test_every_guide_has_a_page_in_the_navigation():
    nav = (ROOT / "mkdocs.yml").read_text(encoding="utf-8")
    for guide in GUIDES:
        assert f"guides/{guide.name}" in nav, guide.name
    for needed in ("reconstruction", "tracking", "calibration", "amode", "evaluation", "streaming", "batch"):
        assert (ROOT / "docs" / "guides" / f"{needed}.md").is_file(), needed


@pytest.mark.parametrize("page", GUIDES, ids=lambda p: p.stem)
def test_the_guides_python_blocks_run(page, tmp_path, monkeypatch, capsys, request):
    code = blocks(page)
    if not code:
        pytest.skip(f"{page.name} has no Python blocks")
    work = tmp_path / "TestImages"
    work.mkdir()
    if page.name in NEEDS_DATA:
        plus = request.getfixturevalue("plus_images")
        # the working folder moves below: name the data folder as a user without ../shared/data would
        monkeypatch.setenv("ECHOVOX_DATA", str(request.getfixturevalue("shared_data")))
        for f in plus.iterdir():
            os.symlink(f, work / f.name)
        shutil.copytree(plus.parent / "ConfigFiles", tmp_path / "ConfigFiles", symlinks=True)
    monkeypatch.chdir(work)
    namespace: dict = {}
    for i, block in enumerate(code):
        exec(compile(block, f"{page.name} python block {i + 1}", "exec"), namespace)
    out = capsys.readouterr().out
    if page.name == "reconstruction.md":
        assert "(21, 616, 820)" in out and (work / "spine.nrrd").is_file()
    if page.name == "amode.md":
        assert namespace["state"].status == "tracked"
    if page.name == "tracking.md":
        pose, truth = namespace["pose"], namespace["rig_to_camera"]
        assert pose.status == "tracked" and float(np.linalg.norm(pose.rig_to_camera[:3, 3] - truth[:3, 3])) < 1.0
    if page.name == "viewing.md":
        assert (work / "spine.png").is_file() and (work / "spine.html").is_file()
        assert "[147, 106, 105] [0.0, 251.0]" in out
    if page.name == "data.md":
        assert "SpinePhantomFreehand.igs.mha" in out and "['plus', 'twente', 'vhf-bones']" in out
