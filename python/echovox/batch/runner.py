"""Many recordings, one Dask task each: a LocalCluster by default (worker processes, one task
at a time each, the engine's threads set to the worker's share of the cores), or the cluster
whose scheduler address is given. Outputs are written into a scratch folder and moved into
place, then a completion record is written last, so an output is either whole or absent and a
rerun skips what is complete. One recording's failure is reported with its input and reason
while the others finish."""

from __future__ import annotations

import contextlib
import glob
import json
import os
import shutil
import time
import uuid
from dataclasses import dataclass, field
from pathlib import Path

from .._repr import summarised
from .tasks import TASKS, Task, stem

__all__ = ["run", "BatchResult", "run_one"]


def _record_path(out: Path, task: str, name: str) -> Path:
    return out / f".{name}.{task}.done.json"


_SCRATCH = ".partial-"


def remove_scratch(out: Path, only_dead: bool = True) -> list[Path]:
    """Removes the scratch folders that runs left in ``out`` (killed workers, an interrupted
    batch): those of processes no longer running, or all with ``only_dead=False``."""
    gone = []
    for p in out.glob(f".*{_SCRATCH}*"):
        if not p.is_dir():
            continue
        try:
            pid = int(p.name.split(_SCRATCH, 1)[1].split("-", 1)[0])
        except ValueError:
            continue
        if only_dead and _alive(pid):
            continue
        shutil.rmtree(p, ignore_errors=True)
        gone.append(p)
    return gone


def _alive(pid: int) -> bool:
    try:
        os.kill(pid, 0)
    except ProcessLookupError:
        return False
    except PermissionError:
        return True
    return True


def run_one(task: "str | Task", input_path: str, output_dir: str, options: dict) -> dict:
    """One recording through ``task``: skipped when its outputs and completion record exist,
    else done in a scratch folder and moved into ``output_dir``. Returns its row (input,
    status "done" or "skipped", seconds, the task's figures, the engine's thread count)."""
    spec = task if isinstance(task, Task) else TASKS[task]
    task = spec.name
    path, out = Path(input_path), Path(output_dir)
    name = stem(path)
    outputs = [out / o for o in spec.outputs(name)]
    record = _record_path(out, task, name)
    if record.is_file() and all(o.exists() for o in outputs):
        row = json.loads(record.read_text())
        return row | {"status": "skipped"}
    scratch = out / f".{name}.{task}{_SCRATCH}{os.getpid()}-{uuid.uuid4().hex[:8]}"
    scratch.mkdir(parents=True)
    try:
        t0 = time.perf_counter()
        figures = spec.work(path, scratch, options)
        seconds = time.perf_counter() - t0
        for o in outputs:
            made = scratch / o.name
            if not made.exists():
                raise RuntimeError(f"the {task} task did not write {o.name}")
            if o.is_dir():
                shutil.rmtree(o)
            os.replace(made, o)
        row = {
            "input": str(path),
            "task": task,
            "outputs": [str(o) for o in outputs],
            "seconds": round(seconds, 4),
            "engine_threads": os.environ.get("RAYON_NUM_THREADS", "all"),
            **figures,
        }
        tmp = record.with_name(record.name + ".tmp")
        tmp.write_text(json.dumps(row, indent=2, default=str) + "\n")
        os.replace(tmp, record)
        return row | {"status": "done"}
    finally:
        shutil.rmtree(scratch, ignore_errors=True)


@summarised
@dataclass
class BatchResult:
    """``rows`` one dict per input in the order given: ``input``, ``status`` ("done",
    "skipped" or "failed"), ``seconds``, the task's figures (``frames`` among them) or
    ``error`` (the reason); ``seconds`` the batch's wall time; ``workers`` how many ran it (0:
    in this process)."""

    task: str
    rows: list = field(repr=False)
    seconds: float
    workers: int

    @property
    def failed(self) -> list:
        """The rows that failed."""
        return [r for r in self.rows if r["status"] == "failed"]

    def table(self) -> str:
        """The summary table, one line per recording."""
        keys = [
            k
            for k in dict.fromkeys(k for r in self.rows for k in r)
            if k not in ("input", "status", "task", "outputs", "error", "engine_threads")
        ]
        head = ["recording", "status"] + keys
        lines = [head]
        for r in self.rows:
            cells = [Path(r["input"]).name, r["status"]] + [("" if r.get(k) is None else str(r.get(k))) for k in keys]
            if r["status"] == "failed":
                cells = [Path(r["input"]).name, "failed: " + r.get("error", "")]
            lines.append(cells)
        width = [max(len(row[i]) for row in lines if i < len(row)) for i in range(len(head))]
        return "\n".join(
            "  ".join(c.ljust(width[i]) if i < len(width) else c for i, c in enumerate(row)).rstrip() for row in lines
        )


def _inputs(inputs) -> list[Path]:
    if isinstance(inputs, (str, os.PathLike)):
        found = sorted(glob.glob(os.fspath(inputs)))
        if not found:
            raise FileNotFoundError(f"no input matches {os.fspath(inputs)!r}")
        paths = [Path(p) for p in found]
    else:
        paths = [Path(p) for p in inputs]
    if not paths:
        raise ValueError("no inputs")
    for p in paths:
        if not p.exists():
            raise FileNotFoundError(f"input {p} does not exist")
    names = [stem(p) for p in paths]
    twice = sorted({n for n in names if names.count(n) > 1})
    if twice:
        raise ValueError(
            f"inputs must have different names (their outputs are named after them); repeated: {', '.join(twice)}"
        )
    return paths


def run(
    task: "str | Task",
    inputs: "str | os.PathLike | list",
    output_dir: "str | os.PathLike",
    options: dict | None = None,
    scheduler: str | None = None,
    workers: int | None = None,
    progress: bool = True,
) -> BatchResult:
    """Runs ``task`` ("reconstruct", "amode-track", "track" or "calibrate", or a :class:`Task`, such as
    the command line's calibrations in ``echovox.cli.batch_procedures.CALIBRATIONS``) on each of
    ``inputs`` (paths, or a glob pattern) into ``output_dir``, one Dask task per recording.

    ``workers``: with no ``scheduler``, a LocalCluster of that many worker processes (default:
    one per core, at most one per input), each running one task at a time with the engine's
    threads set to its share of the cores (``RAYON_NUM_THREADS``), so that they do not
    oversubscribe the machine; ``workers=0`` runs them one after the other in this process (the
    serial run, the same bits). ``scheduler``: the address of an existing cluster's scheduler
    (its workers' thread settings are theirs). ``options``: the task's settings (reconstruct:
    ``config``, optional ``image_to_reference``; amode-track: ``brace``, ``mesh``, ``init``,
    optional ``geometry``, ``offset``, ``search``; track: ``camera``, ``rigs`` (a list),
    optional ``refine``; calibrate: optional ``transform``, ``method``, ``ransac``).

    Resumable: an input whose outputs and completion record exist is skipped. A failure is
    reported in its row (the input and the reason) while the others finish. Returns a
    :class:`BatchResult`; ``progress`` shows a bar over the recordings."""
    from tqdm import tqdm

    if not isinstance(task, Task) and task not in TASKS:
        raise ValueError(f"task must be one of {', '.join(TASKS)} or a batch Task, got {task!r}")
    spec = task if isinstance(task, Task) else TASKS[task]
    options = dict(options or {})
    spec.check(options)
    paths = _inputs(inputs)
    out = Path(output_dir)
    if out.exists() and not out.is_dir():
        raise NotADirectoryError(f"output_dir {out} is a file")
    out.mkdir(parents=True, exist_ok=True)
    remove_scratch(out)  # what killed runs left
    if workers is not None and (not isinstance(workers, int) or isinstance(workers, bool) or workers < 0):
        raise ValueError(f"workers must be an int >= 0, got {workers!r}")
    rows: dict[int, dict] = {}
    start = time.perf_counter()
    bar = tqdm(total=len(paths), desc=f"batch {spec.name}", unit="recording", disable=not progress)

    def done(i: int, row: dict) -> None:
        rows[i] = row
        bar.update(1)
        if row["status"] == "failed":
            bar.write(f"{paths[i]}: failed: {row['error']}")

    try:
        if workers == 0 and scheduler is None:
            for i, p in enumerate(paths):
                try:
                    done(i, run_one(task, str(p), str(out), options))
                except Exception as exc:  # one recording's failure does not stop the others
                    done(i, {"input": str(p), "status": "failed", "error": f"{type(exc).__name__}: {exc}"})
            used = 0
        else:
            used = _run_dask(task, paths, out, options, scheduler, workers, done)
    except KeyboardInterrupt:
        remove_scratch(out, only_dead=scheduler is None)  # this run's own workers are gone
        raise
    finally:
        bar.close()
    return BatchResult(
        task=spec.name, rows=[rows[i] for i in range(len(paths))], seconds=time.perf_counter() - start, workers=used
    )


def _run_dask(task, paths, out, options, scheduler, workers, done) -> int:
    from dask.distributed import Client, LocalCluster

    cluster = None
    if scheduler is None:
        n = workers or max(1, min(len(paths), os.cpu_count() or 1))
        share = max(1, (os.cpu_count() or 1) // n)
        cluster = _start_cluster(
            lambda: LocalCluster(
                n_workers=n,
                threads_per_worker=1,
                processes=True,
                dashboard_address=None,
                env={"RAYON_NUM_THREADS": str(share)},
            )
        )
        client = Client(cluster)
    else:
        client = Client(scheduler, timeout="10s")
    try:
        used = len(client.scheduler_info().get("workers", {}))
        futures = {
            client.submit(
                run_one,
                task,
                str(p),
                str(out),
                options,
                key=f"{getattr(task, 'name', task)}-{stem(p)}-{uuid.uuid4().hex[:6]}",
                pure=False,
            ): i
            for i, p in enumerate(paths)
        }
        from .._stages import mark

        mark("progress batch")
        pending = dict(futures)
        while pending:  # polled, not blocked on: a signal's handler runs here within a tick whichever thread took it
            finished = [f for f in pending if f.done()]
            if not finished:
                time.sleep(0.05)
                continue
            for f in finished:
                i = pending.pop(f)
                if f.status == "error":
                    exc = f.exception()
                    done(i, {"input": str(paths[i]), "status": "failed", "error": f"{type(exc).__name__}: {exc}"})
                else:
                    done(i, f.result())
        return used
    except KeyboardInterrupt:
        _quiet_close(client, cluster, futures if "futures" in locals() else {})
        raise
    finally:
        if client.status not in ("closed", "closing"):
            client.close()
        if cluster is not None and cluster.status.name not in ("closed", "closing"):
            cluster.close()


def _start_cluster(make):
    """The LocalCluster ``make()`` gives, started on a helper thread with SIGINT and SIGTERM
    blocked: the event loop it starts, and so the worker processes, keep them blocked, so a
    Ctrl-C in the terminal (which reaches the whole process group) is handled by this process
    alone and no worker prints a traceback. This thread waits for it and can be interrupted:
    then the workers started so far are ended."""
    import signal
    import threading

    box: dict = {}

    def start():
        signal.pthread_sigmask(signal.SIG_BLOCK, {signal.SIGINT, signal.SIGTERM})
        try:
            box["cluster"] = make()
        except BaseException as exc:  # handed to the waiting thread
            box["error"] = exc

    helper = threading.Thread(target=start, name="echovox-cluster-start", daemon=True)
    helper.start()
    try:
        while helper.is_alive():
            helper.join(0.05)
    except KeyboardInterrupt:
        _quiet_close(None, box.get("cluster"), {}, kill=True)
        raise
    if "error" in box:
        raise box["error"]
    return box["cluster"]


def _quiet_close(client, cluster, futures, kill: bool = False) -> None:
    """Stops the cluster after an interrupt, fast and without Dask's warnings and tracebacks
    (the interrupt is the one thing to report)."""
    import logging

    for name in ("distributed", "tornado", "asyncio"):
        logging.getLogger(name).setLevel(logging.CRITICAL + 1)
    if cluster is not None or kill:  # our own workers: ended at once (a task in the engine would run on)
        import psutil

        with contextlib.suppress(BaseException):
            for child in psutil.Process().children(recursive=True):
                with contextlib.suppress(psutil.Error):
                    if "resource_tracker" not in " ".join(child.cmdline()):  # multiprocessing's own: left to end itself
                        child.kill()
    if client is not None:
        if cluster is None:  # another cluster's workers: its tasks of ours are cancelled
            with contextlib.suppress(BaseException):
                client.cancel(list(futures), force=True)
        with contextlib.suppress(BaseException):
            client.close(timeout=1)
    if cluster is not None:
        with contextlib.suppress(BaseException):
            cluster.close(timeout=1)
