"""Outputs that appear whole or not at all: every file echovox writes is written under a hidden
temporary name beside it and moved into place when complete, so an interrupt, a crash or a full
disk leaves the previous file (or none) and never a half-written one. Errors name the user's
path, never the temporary one."""

from __future__ import annotations

import contextlib
import os
import secrets
from pathlib import Path

from .._checks import PathLike

__all__ = ["atomic_path", "write_bytes", "write_text", "TEMP_MARK"]

#: What every temporary name holds (``.<name>.echovox-tmp-<random><suffix>``).
TEMP_MARK = ".echovox-tmp-"


def _temporary(path: Path) -> Path:
    # the real suffix last, for writers that choose the format by it (pynrrd, trimesh, OpenCV)
    suffix = (
        "".join(path.suffixes[-2:])
        if path.name.lower().endswith((".seq.nrrd", ".igs.mha", ".igs.nrrd"))
        else path.suffix
    )
    return path.with_name(f".{path.name}{TEMP_MARK}{secrets.token_hex(4)}{suffix}")


@contextlib.contextmanager
def atomic_path(path: PathLike):
    """Yields a temporary path in ``path``'s folder to write the output to; when the block ends
    without an error the file is moved onto ``path`` (replacing an older one in one step), and
    on any error (an interrupt included) the temporary file is removed and ``path`` is left as
    it was. An OSError about the temporary file is raised naming ``path``."""
    from .._stages import mark

    path = Path(os.fspath(path))
    tmp = _temporary(path)
    mark(f"writing {path.name}")
    try:
        yield tmp
        if not tmp.exists():
            raise OSError(f"nothing was written to {path}")
        os.replace(tmp, path)
    except OSError as exc:
        _remove(tmp)
        if exc.filename is not None and os.fspath(exc.filename) == str(tmp) and exc.errno:
            raise type(exc)(exc.errno, exc.strerror, str(path)) from None
        if str(tmp) in str(exc):
            raise OSError(str(exc).replace(str(tmp), str(path))) from None
        raise
    except BaseException:
        _remove(tmp)
        raise


def _remove(p: Path) -> None:
    with contextlib.suppress(OSError):
        p.unlink()


def write_bytes(path: PathLike, data: bytes) -> None:
    """Writes ``data`` to ``path`` whole or not at all."""
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def write_text(path: PathLike, text: str) -> None:
    """Writes ``text`` to ``path`` whole or not at all."""
    with atomic_path(path) as tmp:
        tmp.write_text(text)
