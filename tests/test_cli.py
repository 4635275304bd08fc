import subprocess
import sys

import echovox as ev
from echovox.cli import main


def test_info_on_the_built_in_sample(tmp_path, capsys):
    assert main(["info", "--output-dir", str(tmp_path), "--resample"]) == 0
    out = capsys.readouterr().out
    assert "60 frames of 128 x 96 px" in out
    assert "ProbeToTracker: 59/60 valid" in out
    assert "ImageToReference resolvable for 59/60 frames" in out
    seq = ev.io.read_sequence(tmp_path / "sample.igs.mha")  # a real file written by echovox
    assert len(seq) == 60 and seq.images.std() > 0


def test_info_on_a_real_file_and_on_errors(plus_images, tmp_path, capsys):
    assert main(["info", str(plus_images / "SpinePhantomFreehand.igs.mha")]) == 0
    assert "21 frames of 820 x 616 px" in capsys.readouterr().out
    bad = tmp_path / "bad.mha"
    bad.write_text("NDims = 3\n")
    assert main(["info", str(bad)]) == 2
    assert "ElementDataFile" in capsys.readouterr().err


def test_console_script_runs():
    r = subprocess.run([sys.executable, "-m", "echovox.cli", "info", "--help"], capture_output=True, text=True)
    assert r.returncode == 0 and "built-in sample" in r.stdout
