"""The README's Python blocks run, in order and in one namespace, with the working folder set
to the reference data's PLUS test images (files they write go to a temporary folder); the README
stays short and its links into docs/ resolve."""

import os
import re
import shutil
from pathlib import Path

README = Path(__file__).resolve().parents[1] / "README.md"


def _blocks() -> list[str]:
    return re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)


def test_the_readme_python_blocks_run(plus_images, tmp_path, monkeypatch, capsys):
    blocks = _blocks()
    assert len(blocks) >= 1
    work = tmp_path / "TestImages"
    work.mkdir()
    for name in ("SpinePhantomFreehand.igs.mha",):
        os.symlink(plus_images / name, work / name)
    shutil.copytree(plus_images.parent / "ConfigFiles", tmp_path / "ConfigFiles", symlinks=True)
    monkeypatch.chdir(work)
    namespace: dict = {}
    for i, code in enumerate(blocks):
        exec(compile(code, f"README.md python block {i + 1}", "exec"), namespace)
    out = capsys.readouterr().out
    assert "(105, 106, 147) True" in out
    assert (work / "spine.nrrd").is_file() and (work / "spine.html").is_file()


def test_the_readme_fits_on_a_screen_or_two():
    """What a newcomer needs: at most about 150 lines, the rest in docs/."""
    lines = README.read_text().splitlines()
    assert len(lines) <= 150, len(lines)
    for target in re.findall(r"\]\((docs/[^)#]+)", README.read_text()):
        assert (README.parent / target).exists(), target


def test_the_readme_commands_are_the_ci_commands():
    text = README.read_text()
    ci = (README.parent / ".ci" / "run").read_text()
    test_command = 'bash .ci/system-packages && pip install ".[test]" && python -m pytest && cargo test --workspace'
    assert f"```bash\n{test_command}\n```" in text and test_command in ci
    assert "```bash\npip install . && echovox demo\n```" in text
