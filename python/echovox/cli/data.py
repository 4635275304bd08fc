"""``echovox data``: the reference data (list it, fetch it into the cache, print a file's path)."""

from __future__ import annotations

import argparse

from ._common import CliError, FAILED, Parser, ProgressBar, add_command, human_bytes


def add_parser(sub: "argparse._SubParsersAction") -> None:
    """Adds ``data`` and its actions to the subcommands."""
    p = add_command(
        sub,
        "data",
        "the reference data: list it, fetch it (with SHA-256 checks), print where a file is",
        "The public recordings the tests and examples use (PLUS, scikit-surgery, OpenCV, LSQRRecipes, the "
        "Twente lab, the Visible Human bones), each file registered with its SHA-256, source, commit and "
        "licence. A folder named by ECHOVOX_DATA (or ../shared/data) is used first; missing files are "
        "downloaded from their projects (or a mirror: ECHOVOX_DATA_URL, --mirror) into the cache "
        "(ECHOVOX_CACHE, or the user's cache folder).",
        "echovox data fetch plus",
    )
    actions = p.add_subparsers(dest="action", required=True, metavar="ACTION", parser_class=Parser)
    ls = actions.add_parser("list", help="the datasets: files, size, licence, source, and how many are here")
    ls.add_argument("name", nargs="?", help="a dataset, folder or file (default: every dataset)")
    f = actions.add_parser(
        "fetch",
        help="download what is missing (every dataset by default), checking each file's SHA-256",
        description="Download the missing files of the datasets, folders or files named (all by default) "
        "into the cache, each checked against its registered SHA-256 (a wrong file is refused and removed).",
        epilog="example: echovox data fetch plus/TestImages/SpinePhantomFreehand.igs.mha",
    )
    f.add_argument("names", nargs="*", metavar="NAME", help="datasets, folders or files (default: all)")
    f.add_argument("--mirror", help="a mirror of the data folder to download from (default: ECHOVOX_DATA_URL)")
    f.add_argument("--quiet", action="store_true", help="no progress bar")
    pa = actions.add_parser("path", help="print the local path of a file or folder (fetching it if missing)")
    pa.add_argument("name", help="a dataset, folder or file")
    pa.add_argument("--no-download", action="store_true", help="fail instead of downloading")
    pa.add_argument("--mirror", help="a mirror of the data folder to download from")


def run(args: "argparse.Namespace") -> int:
    """Runs the data action; returns the exit status."""
    from .. import data

    if args.action == "list":
        return _list(data, args.name)
    if args.action == "path":
        print(data.path(args.name, download=not args.no_download, mirror=args.mirror))
        return 0
    names = args.names or [None]
    for n in names:  # every name checked before anything is downloaded
        data.files(n)
    total = {"found": 0, "downloaded": 0, "unavailable": []}
    with ProgressBar("download", unit="B", quiet=args.quiet) as bar:
        for n in names:
            r = data.fetch(n, mirror=args.mirror, progress=bar)
            total["found"] += len(r.found)
            total["downloaded"] += len(r.downloaded)
            total["unavailable"] += r.unavailable
    print(
        f"{total['downloaded']} file(s) downloaded into {data.cache_folder()}, {total['found']} already here"
        + (f" (local data folder {data.local_folder()})" if data.local_folder() else "")
    )
    if total["unavailable"]:
        first = total["unavailable"][0][1]
        print(
            f"{len(total['unavailable'])} file(s) not fetched: {first}"
            + (" (and likewise the others)" if len(total["unavailable"]) > 1 else "")
        )
        if args.names:  # asked for by name: not all of it could be had
            raise CliError("not every file asked for could be fetched", FAILED)
    return 0


def _list(data, name: str | None) -> int:
    local = data.local_folder()
    print(f"local data folder: {local or 'none (set ECHOVOX_DATA)'}; cache: {data.cache_folder()}")
    if name is not None:
        chosen = data.files(name)
        here = sum(data.present(f) is not None for f in chosen)
        print(f"{name}: {len(chosen)} file(s), {human_bytes(sum(f.size for f in chosen))}, {here} here")
        for f in chosen[:50]:
            print(f"  {f.name}  {human_bytes(f.size)}  sha256 {f.sha256[:16]}  {f.url or '(mirror only)'}")
        if len(chosen) > 50:
            print(f"  ... and {len(chosen) - 50} more")
        return 0
    for ds in data.datasets():
        here = sum(data.present(f) is not None for f in ds.files)
        s = ds.source
        origin = f"{s.repo} @ {s.commit[:8]}" if s.repo else "echovox"
        print(
            f"{ds.name:18} {len(ds.files):5} files {human_bytes(ds.size):>10}  {here:5} here  "
            f"{ds.downloadable:5} downloadable  {origin}; {s.licence}"
        )
        print(f"{'':18} {s.what}")
    return 0
