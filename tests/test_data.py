"""echovox.data and `echovox data`: the registry against the data folder, and downloads from a real
HTTP server on loopback (right hash accepted, wrong hash refused and removed, offline a clear message)."""

import contextlib
import hashlib
import http.server
import os
import shutil
import socket
import subprocess
import sys
import threading
from pathlib import Path

import pytest

import echovox as ev
import echovox.data as evd
from conftest import data_dir

SMALL = "calib/lsqrrecipes/pivotCalibrationData.txt"


@contextlib.contextmanager
def serving(folder: Path):
    """A real HTTP server on 127.0.0.1 serving ``folder``; yields its base URL."""

    class Quiet(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *a, **k):
            super().__init__(*a, directory=str(folder), **k)

        def log_message(self, *a):
            pass

    server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Quiet)
    t = threading.Thread(target=server.serve_forever, daemon=True)
    t.start()
    try:
        yield f"http://127.0.0.1:{server.server_address[1]}"
    finally:
        server.shutdown()
        server.server_close()


def closed_port() -> int:
    s = socket.socket()
    s.bind(("127.0.0.1", 0))
    port = s.getsockname()[1]
    s.close()
    return port


@pytest.fixture
def isolated(tmp_path, monkeypatch):
    """No local data folder, an empty cache, no mirror from the environment."""
    empty = tmp_path / "no-data"
    empty.mkdir()
    monkeypatch.setenv("ECHOVOX_DATA", str(empty))
    monkeypatch.setenv("ECHOVOX_CACHE", str(tmp_path / "cache"))
    monkeypatch.delenv("ECHOVOX_DATA_URL", raising=False)
    return tmp_path


@pytest.fixture
def own_entry(monkeypatch):
    """A registry holding one file made here (so that the download path is tested without the data)."""
    content = b"0.0 1.0 2.0\n" * 1000
    digest = hashlib.sha256(content).hexdigest()
    src = evd.sources.source_of(SMALL)
    entry = evd.DataFile(SMALL, digest, len(content), src)
    monkeypatch.setattr(evd, "_FILES", {SMALL: entry})
    return content


def test_registry_lists_every_source_with_hashes():
    files = evd.files()
    assert len(files) > 3000
    assert all(len(f.sha256) == 64 and f.size > 0 for f in files)
    names = {d.name for d in evd.datasets()}
    assert {"plus", "twente", "vhf-bones", "lsqrrecipes", "aruco-sksurgery", "pivot-sksurgery"} <= names
    spine = evd.files("plus/TestImages/SpinePhantomFreehand.igs.mha")[0]
    assert spine.url == (
        "https://github.com/PlusToolkit/PlusLibData/raw/51dcbb76d9f29fad94cf80788a7a0b7c704fb5dc/"
        "TestImages/SpinePhantomFreehand.igs.mha"
    )
    assert spine.source.licence == "BSD-3-Clause"
    ini = evd.files("amode/twente/test2_static/transducerconfig_default.ini")[0]
    assert ini.url.endswith("/data/experiment_wo_mocap/transducerconfig_default.ini")
    assert len(evd.files("twente")) == len(evd.files("amode/twente"))
    with pytest.raises(ValueError, match="did you mean plus"):
        evd.files("plsu")
    with pytest.raises(ValueError, match="non-empty"):
        evd.files("")


def test_registry_matches_the_data_folder(shared_data):
    """Every file of the data folder registered, with the hash and size it has."""
    on_disk = {p.relative_to(shared_data).as_posix(): p for p in shared_data.rglob("*") if p.is_file()}
    on_disk.pop("README.md", None)
    reg = {f.name: f for f in evd.files()}
    assert set(on_disk) == set(reg)
    for name, p in on_disk.items():
        assert p.stat().st_size == reg[name].size, name
        assert hashlib.sha256(p.read_bytes()).hexdigest() == reg[name].sha256, name


def test_local_folder_first(shared_data, monkeypatch):
    monkeypatch.setenv("ECHOVOX_DATA", str(shared_data))
    assert evd.path(SMALL, download=False) == shared_data / SMALL
    assert evd.path("amode/twente/test2_static", download=False) == shared_data / "amode/twente/test2_static"
    assert evd.path("lsqrrecipes", download=False) == shared_data / "calib/lsqrrecipes"


def test_download_with_the_right_hash(isolated, own_entry):
    mirror = isolated / "mirror"
    (mirror / SMALL).parent.mkdir(parents=True)
    (mirror / SMALL).write_bytes(own_entry)
    with pytest.raises(FileNotFoundError, match="echovox data fetch"):
        evd.path(SMALL, download=False)
    with serving(mirror) as url:
        got = evd.path(SMALL, mirror=url)
    assert got == isolated / "cache" / SMALL and got.read_bytes() == own_entry
    # present now: found in the cache without a server
    report = evd.fetch(SMALL, mirror=f"http://127.0.0.1:{closed_port()}")
    assert report.found == [got] and not report.downloaded


def test_wrong_hash_refused_and_removed(isolated, own_entry):
    mirror = isolated / "mirror"
    (mirror / SMALL).parent.mkdir(parents=True)
    (mirror / SMALL).write_bytes(own_entry[:-1] + b"9")
    with serving(mirror) as url, pytest.raises(ValueError, match="not the registered one"):
        evd.path(SMALL, mirror=url)
    assert not list((isolated / "cache").rglob("*.txt")), "a refused download left a file behind"


def test_offline_and_missing_give_clear_messages(isolated, own_entry):
    with pytest.raises(ConnectionError, match="offline"):
        evd.path(SMALL, mirror=f"http://127.0.0.1:{closed_port()}")
    with serving(isolated) as url, pytest.raises(ConnectionError, match="answered 404"):
        evd.path(SMALL, mirror=url)
    assert not (isolated / "cache" / SMALL).exists()


def test_derived_file_without_a_mirror(isolated):
    derived = "calib/opencv_handeye/regression_24871.json"
    assert evd.files(derived)[0].url is None
    with pytest.raises(FileNotFoundError, match="ECHOVOX_DATA_URL"):
        evd.path(derived)
    r = evd.fetch(derived)
    assert r.unavailable and not r.downloaded


def cli(*args, env=None):
    return subprocess.run(
        [sys.executable, "-m", "echovox", *args], capture_output=True, text=True, timeout=120, env=env
    )


def test_cli_fetch_from_a_mirror(isolated, shared_data):
    """`echovox data fetch` in a fresh process against a loopback mirror of the real data: the
    registered hashes accepted; a tampered file refused with one line."""
    mirror = isolated / "mirror"
    for name in ("calib/lsqrrecipes", "meshes/VHF_Left_Bone_Fibula_smooth.stl"):
        src = shared_data / name
        dst = mirror / name
        dst.parent.mkdir(parents=True, exist_ok=True)
        (shutil.copytree if src.is_dir() else shutil.copy)(src, dst)
    env = dict(os.environ)
    with serving(mirror) as url:
        r = cli(
            "data",
            "fetch",
            "lsqrrecipes",
            "meshes/VHF_Left_Bone_Fibula_smooth.stl",
            "--mirror",
            url,
            "--quiet",
            env=env,
        )
        assert r.returncode == 0, r.stderr
        assert "4 file(s) downloaded" in r.stdout
        cache = isolated / "cache"
        for p in (mirror / "calib/lsqrrecipes").iterdir():
            assert (cache / "calib/lsqrrecipes" / p.name).read_bytes() == p.read_bytes()
        r = cli("data", "path", "lsqrrecipes", "--no-download", env=env)
        assert r.returncode == 0 and r.stdout.strip() == str(cache / "calib/lsqrrecipes")
        tampered = mirror / "meshes/VHF_Left_Bone_Fibula_smooth.stl"
        tampered.write_bytes(tampered.read_bytes()[:-4])
        (cache / "meshes/VHF_Left_Bone_Fibula_smooth.stl").unlink()
        r = cli("data", "fetch", "meshes/VHF_Left_Bone_Fibula_smooth.stl", "--mirror", url, env=env)
    assert r.returncode == 2 and "not the registered one" in r.stderr, r.stderr
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert not (cache / "meshes/VHF_Left_Bone_Fibula_smooth.stl").exists()


def test_cli_offline_and_bad_names(isolated):
    env = dict(os.environ)
    r = cli("data", "fetch", SMALL, "--mirror", f"http://127.0.0.1:{closed_port()}", env=env)
    assert r.returncode == 1 and "offline?" in r.stderr and "Traceback" not in r.stderr, r.stderr
    r = cli("data", "path", "plsu", env=env)
    assert r.returncode == 2 and "did you mean plus" in r.stderr
    r = cli("data", "list", env=env)
    assert r.returncode == 0 and "PlusToolkit/PlusLibData @ 51dcbb76" in r.stdout


def test_readme_names_the_fetch_command():
    text = (Path(__file__).resolve().parents[1] / "README.md").read_text()
    assert "echovox data fetch" in text
    assert data_dir() is None or ev.data.local_folder() is not None


def test_a_folder_split_between_the_local_copy_and_the_mirror(isolated, monkeypatch):
    """A folder the local data folder holds only in part: its path is the cache's, holding every file
    (the local ones copied, the others downloaded)."""
    src = evd.sources.source_of(SMALL)
    contents = {"calib/lsqrrecipes/a.txt": b"1 2 3\n" * 50, "calib/lsqrrecipes/b.txt": b"4 5 6\n" * 70}
    reg = {n: evd.DataFile(n, hashlib.sha256(c).hexdigest(), len(c), src) for n, c in contents.items()}
    monkeypatch.setattr(evd, "_FILES", reg)
    local, mirror = isolated / "no-data", isolated / "mirror"
    (local / "calib/lsqrrecipes").mkdir(parents=True)
    (local / "calib/lsqrrecipes/a.txt").write_bytes(contents["calib/lsqrrecipes/a.txt"])
    (mirror / "calib/lsqrrecipes").mkdir(parents=True)
    (mirror / "calib/lsqrrecipes/b.txt").write_bytes(contents["calib/lsqrrecipes/b.txt"])
    with pytest.raises(FileNotFoundError, match="b.txt is not here"):
        evd.path("lsqrrecipes", download=False)
    with serving(mirror) as url:
        got = evd.path("lsqrrecipes", mirror=url)
    assert got == isolated / "cache" / "calib" / "lsqrrecipes"
    assert {p.name: p.read_bytes() for p in got.iterdir()} == {n.split("/")[-1]: c for n, c in contents.items()}
    (local / "calib/lsqrrecipes/b.txt").write_bytes(contents["calib/lsqrrecipes/b.txt"])
    assert evd.path("lsqrrecipes", download=False) == local / "calib" / "lsqrrecipes"  # whole: the local copy
