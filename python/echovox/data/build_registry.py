"""Writes the registry of the reference data (every file's path, SHA-256 and size) from a data
folder: ``python -m echovox.data.build_registry ../shared/data``. For maintainers: run it when the
data folder changes; tests/test_data.py checks the registry against the folder where it is present."""

from __future__ import annotations

import hashlib
import sys
from pathlib import Path

from .sources import source_of

REGISTRY = Path(__file__).with_name("registry.txt")
HEADER = "# echovox reference data: path (relative to the data folder), SHA-256, bytes. Written by build_registry.\n"


def sha256(path: Path) -> str:
    h = hashlib.sha256()
    with open(path, "rb") as f:
        for block in iter(lambda: f.read(1 << 20), b""):
            h.update(block)
    return h.hexdigest()


def entries(folder: Path) -> list[tuple[str, str, int]]:
    """(path, sha256, size) of every file under ``folder`` that a source holds, sorted by path."""
    out = []
    for p in sorted(folder.rglob("*")):
        rel = p.relative_to(folder).as_posix()
        if p.is_file() and source_of(rel) is not None:
            out.append((rel, sha256(p), p.stat().st_size))
    return out


def main(argv: list[str]) -> int:
    if len(argv) != 1 or not Path(argv[0]).is_dir():
        print("usage: python -m echovox.data.build_registry DATA_FOLDER", file=sys.stderr)
        return 2
    rows = entries(Path(argv[0]))
    tmp = REGISTRY.with_suffix(".tmp")
    tmp.write_text(HEADER + "".join(f"{p} {h} {n}\n" for p, h, n in rows))
    tmp.replace(REGISTRY)
    print(f"{len(rows)} files written to {REGISTRY}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1:]))
