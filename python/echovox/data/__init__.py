"""The reference data the tests and examples use: real recordings of PLUS, scikit-surgery, OpenCV,
LSQRRecipes, the Twente lab and the Visible Human bones, each file listed with its SHA-256 in a
registry (``registry.txt``) beside its source, commit and licence (:mod:`echovox.data.sources`).

:func:`path` finds a file locally (``ECHOVOX_DATA``, then ``../shared/data`` beside the source
checkout or the working folder, then the download cache) and otherwise downloads it with pooch from
its project's repository at the registered commit (or from a mirror of the data folder:
``ECHOVOX_DATA_URL`` or ``mirror=``), checks its hash, and keeps it in the cache (``ECHOVOX_CACHE``,
or the user's cache folder). A download goes to a temporary file renamed only once its hash matches:
an interrupted or wrong download leaves nothing under the file's name.

A name is a file's path in the data folder (``"plus/TestImages/SpinePhantomFreehand.igs.mha"``), a
folder of it (``"amode/twente/test2_static"``), or a source's name (``"plus"``, ``"twente"``: see
:func:`datasets`).
"""

from __future__ import annotations

import os
import re
from dataclasses import dataclass
from pathlib import Path

from .._repr import summarised
from .sources import SOURCES, Source, source_of

__all__ = [
    "DataFile",
    "Dataset",
    "FetchReport",
    "files",
    "datasets",
    "local_folder",
    "cache_folder",
    "present",
    "path",
    "fetch",
]

_REGISTRY = Path(__file__).with_name("registry.txt")
_CHECKOUT = Path(__file__).resolve().parents[3]  # python/echovox/data -> the repository's root


@summarised
@dataclass(frozen=True)
class DataFile:
    """One registered file: ``name`` (its path in the data folder), ``sha256``, ``size`` in bytes,
    its ``source`` and ``url`` (None: no public address of its own; a mirror has it)."""

    name: str
    sha256: str
    size: int
    source: Source

    @property
    def url(self) -> str | None:
        return self.source.url(self.name)


@summarised
@dataclass(frozen=True)
class Dataset:
    """A source's files in the registry: ``downloadable`` of them have a public address."""

    source: Source
    files: tuple[DataFile, ...]

    @property
    def name(self) -> str:
        return self.source.name

    @property
    def size(self) -> int:
        return sum(f.size for f in self.files)

    @property
    def downloadable(self) -> int:
        return sum(f.url is not None for f in self.files)


@summarised
@dataclass
class FetchReport:
    """What :func:`fetch` did: ``found`` files already present (local folder or cache),
    ``downloaded`` ones, and ``unavailable`` ones with the reason (no public address and no mirror)."""

    found: list[Path]
    downloaded: list[Path]
    unavailable: list[tuple[str, str]]


_FILES: dict[str, DataFile] | None = None


def _registry() -> dict[str, DataFile]:
    global _FILES
    if _FILES is None:
        out = {}
        for line in _REGISTRY.read_text().splitlines():
            if line and not line.startswith("#"):
                name, digest, size = line.split(" ")
                out[name] = DataFile(name, digest, int(size), source_of(name))
        _FILES = out
    return _FILES


def datasets() -> list[Dataset]:
    """Every source with its registered files."""
    reg = _registry()
    return [Dataset(s, tuple(f for f in reg.values() if f.source is s)) for s in SOURCES]


def files(name: str | None = None) -> list[DataFile]:
    """The registered files a name covers (every file when None); a ValueError names the nearest
    names when it covers none."""
    reg = _registry()
    if name is None:
        return list(reg.values())
    if not isinstance(name, str) or not name.strip():
        raise ValueError(f"a data name must be a non-empty string, got {name!r}")
    name = name.strip().strip("/")
    by_source = {s.name: s for s in SOURCES}
    if name in by_source:
        return [f for f in reg.values() if f.source is by_source[name]]
    if name in reg:
        return [reg[name]]
    under = [f for n, f in reg.items() if n.startswith(name + "/")]
    if under:
        return under
    import difflib

    close = difflib.get_close_matches(name, [*by_source, *reg], n=3, cutoff=0.5)
    hint = f"; did you mean {', '.join(close)}?" if close else f"; datasets: {', '.join(by_source)}"
    raise ValueError(f"no reference data named {name!r}{hint}")


def local_folder() -> Path | None:
    """The data folder on this machine: ``ECHOVOX_DATA`` if set, else ``../shared/data`` beside the
    source checkout or the working folder, where present; None when there is none."""
    env = os.environ.get("ECHOVOX_DATA")
    if env:
        return Path(env) if Path(env).is_dir() else None
    for c in (_CHECKOUT.parent / "shared" / "data", Path.cwd().parent / "shared" / "data"):
        if c.is_dir():
            return c
    return None


def cache_folder() -> Path:
    """Where downloads are kept: ``ECHOVOX_CACHE``, or the user's cache folder for echovox."""
    env = os.environ.get("ECHOVOX_CACHE")
    if env:
        return Path(env)
    import pooch

    return Path(pooch.os_cache("echovox"))


def present(f: DataFile) -> Path | None:
    """Where the registered file ``f`` is on this machine (the local data folder, then the cache), or None."""
    local = local_folder()
    if local is not None and (local / f.name).is_file():
        return local / f.name
    cached = cache_folder() / f.name
    return cached if cached.is_file() else None


def _mirror(mirror: str | None) -> str | None:
    m = mirror if mirror is not None else os.environ.get("ECHOVOX_DATA_URL")
    return m.rstrip("/") if m else None


def _download(f: DataFile, mirror: str | None) -> Path:
    import pooch
    import requests

    pooch.get_logger().setLevel("WARNING")  # its "Downloading data from ..." lines: the progress bar says it
    url = f"{mirror}/{f.name}" if mirror else f.url
    target = cache_folder() / f.name
    target.parent.mkdir(parents=True, exist_ok=True)
    try:
        got = pooch.retrieve(url, known_hash=f"sha256:{f.sha256}", fname=target.name, path=target.parent)
    except ValueError as exc:  # pooch's hash mismatch (the download is removed)
        got = re.search(r"but got ([0-9a-f]{12})", str(exc))
        raise ValueError(
            f"{f.name}: the file at {url} is not the registered one (SHA-256 {f.sha256[:12]}..."
            + (f", got {got.group(1)}...)" if got else ")")
            + ": refused"
        ) from None
    except requests.exceptions.HTTPError as exc:
        raise ConnectionError(f"{f.name}: {url} answered {exc.response.status_code}") from None
    except (requests.exceptions.ConnectionError, requests.exceptions.Timeout, OSError) as exc:
        raise ConnectionError(
            f"{f.name}: could not download {url} ({type(exc).__name__}): offline? Set ECHOVOX_DATA to a "
            "folder holding the data, or ECHOVOX_DATA_URL to a reachable mirror"
        ) from None
    return Path(got)


def path(name: str, download: bool = True, mirror: str | None = None) -> Path:
    """The local path of the registered file ``name``, or of the folder holding every file a folder or
    dataset name covers: the local data folder's when it holds them all, else the cache's, where the
    missing files are downloaded (when ``download``) and the ones only the local folder has are copied,
    so that the folder returned holds every one. Raises FileNotFoundError when a file is missing and
    cannot be downloaded (with what to do), ConnectionError when a download fails, ValueError when a
    downloaded file's hash is wrong."""
    chosen = files(name)
    single = len(chosen) == 1 and chosen[0].name == name.strip().strip("/")
    local = local_folder()
    if local is not None and all((local / f.name).is_file() for f in chosen):
        root = local
    else:
        root = cache_folder()
        m = _mirror(mirror)
        for f in chosen:
            if (root / f.name).is_file():
                continue
            if local is not None and (local / f.name).is_file():
                _copy(local / f.name, root / f.name)
                continue
            if not download:
                raise FileNotFoundError(
                    f"{f.name} is not here: `echovox data fetch {name}` downloads it (or set ECHOVOX_DATA)"
                )
            if m is None and f.url is None:
                raise FileNotFoundError(_no_address(f))
            _download(f, m)
    return root / chosen[0].name if single else root / _common_folder([f.name for f in chosen])


def _copy(src: Path, dst: Path) -> None:
    """``src`` copied to ``dst`` under a temporary name first (nothing half-copied under its name)."""
    import shutil

    from ..io.atomic import atomic_path

    dst.parent.mkdir(parents=True, exist_ok=True)
    with atomic_path(dst) as tmp:
        shutil.copyfile(src, tmp)


def _common_folder(names: list[str]) -> str:
    parts = os.path.commonpath(names)
    return parts if parts not in names else os.path.dirname(parts)


def _no_address(f: DataFile) -> str:
    s = f.source
    where = f"{s.repo} @ {s.commit[:8]}" if s.repo else "echovox's maintainers"
    return (
        f"{f.name} has no public address of its own (derived from {where}'s tests or measured for echovox): "
        "set ECHOVOX_DATA_URL to a mirror of the data folder, or ECHOVOX_DATA to a copy of it"
    )


def fetch(name: str | None = None, mirror: str | None = None, progress=None) -> FetchReport:
    """Makes every file ``name`` covers (all when None) present, downloading the missing ones that
    have an address (the registry's, or ``mirror`` / ``ECHOVOX_DATA_URL``'s); ``progress(done,
    total)`` in bytes. Files without any address are listed in the report's ``unavailable``."""
    from ..interrupt import raise_pending

    chosen = files(name)
    m = _mirror(mirror)
    found, downloaded, unavailable, todo = [], [], [], []
    for f in chosen:
        p = present(f)
        if p is not None:
            found.append(p)
        elif m is None and f.url is None:
            unavailable.append((f.name, _no_address(f)))
        else:
            todo.append(f)
    total, done = sum(f.size for f in todo), 0
    for f in todo:
        raise_pending()
        downloaded.append(_download(f, m))
        done += f.size
        if progress is not None:
            progress(done, total)
    return FetchReport(found, downloaded, unavailable)
