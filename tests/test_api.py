"""The public API's hygiene: every public callable documented and its parameters annotated,
short reprs, and the package's layers importing downward only."""

import ast
import importlib
import inspect
from pathlib import Path

import numpy as np

import echovox as ev
import echovox.demo  # noqa: F401 (echovox does not import its demo)

PACKAGES = [
    "echovox",
    "echovox.io",
    "echovox.amode",
    "echovox.tracking",
    "echovox.registration",
    "echovox.volume",
    "echovox.stream",
    "echovox.demo",
    "echovox.transforms",
    "echovox.cli",
    "echovox.calibration",
    "echovox.evaluation",
    "echovox.batch",
]


def _public():
    """(qualified name, object) of every public function, class, method and property."""
    seen = set()
    for name in PACKAGES:
        mod = importlib.import_module(name)
        for attr in getattr(mod, "__all__", [n for n in dir(mod) if not n.startswith("_")]):
            obj = getattr(mod, attr)
            if inspect.ismodule(obj) or id(obj) in seen or not callable(obj):
                continue
            seen.add(id(obj))
            yield f"{name}.{attr}", obj
            if inspect.isclass(obj):
                for an, a in vars(obj).items():
                    if an.startswith("_") and an != "__init__":
                        continue
                    if isinstance(a, (staticmethod, classmethod)):
                        a = a.__func__
                    if isinstance(a, property) or inspect.isfunction(a):
                        yield f"{name}.{attr}.{an}", a


def test_every_public_callable_has_a_docstring_and_annotated_parameters():
    undocumented, unannotated = [], []
    for qual, obj in _public():
        if not qual.endswith("__init__") and not (obj.__doc__ or "").strip():
            undocumented.append(qual)
        fn = obj.fget if isinstance(obj, property) else obj
        if inspect.isclass(fn) or not inspect.isfunction(fn):
            continue
        for p in inspect.signature(fn).parameters.values():
            if (
                p.name not in ("self", "cls")
                and p.kind not in (p.VAR_POSITIONAL, p.VAR_KEYWORD)
                and p.annotation is p.empty
            ):
                unannotated.append(f"{qual}({p.name})")
    assert not undocumented, f"no docstring: {undocumented}"
    assert not unannotated, f"parameters without annotations: {unannotated}"


def test_reprs_summarise_arrays():
    vol = ev.io.Volume(np.zeros((30, 40, 50), np.uint8), (0, 0, 0), (1, 1, 1))
    assert repr(vol).startswith("Volume(data=array(30 x 40 x 50, uint8)") and len(repr(vol)) < 300
    seq = ev.demo.sample_sequence(frames=50)
    assert "array(50 x 96 x 128, uint8)" in repr(seq) and len(repr(seq)) < 600
    from echovox.demo import sample_bone

    model = ev.SurfaceModel(*sample_bone(length=60.0, sections=20, around=16))
    brace, bone_to_brace = ev.amode.brace_on_bone(model, n=30, seed=1)
    assert repr(brace).startswith("Brace(transducers=list(len 30)") and len(repr(brace)) < 200
    state = ev.BoneTracker(model, ev.transforms.invert(bone_to_brace)).update(brace.points(np.full(30, 8.0)))
    assert "transform=array(4 x 4, float64)" in repr(state) and len(repr(state)) < 400


def test_layers_import_downward_only():
    """io imports nothing of echovox above it; no package imports the demo or the command line."""
    root = Path(ev.__file__).parent
    above_io = ("volume", "registration", "amode", "tracking", "stream", "demo", "cli")
    for path in root.rglob("*.py"):
        package = path.relative_to(root).parts[0]
        for node in ast.walk(ast.parse(path.read_text())):
            if isinstance(node, ast.ImportFrom) and node.level:
                target = (node.module or "").split(".")[0]
                if path.parent != root and node.level == 1:
                    target = package  # a sibling in its own package
                if package == "io":
                    assert target not in above_io, f"{path}: io imports {node.module}"
                if (
                    package not in ("demo", "cli")
                    and node.level >= 1
                    and target in ("demo", "cli")
                    and package != target
                ):
                    assert package == "__main__.py", f"{path}: imports {node.module}"


def test_engine_files_import_in_no_circle():
    """Inside each module of rust/core, files depend on each other without a circle (shared
    types in their own small files)."""
    import re

    core = Path(__file__).resolve().parents[1] / "rust" / "core" / "src"
    for folder in [p for p in core.iterdir() if p.is_dir()]:
        files = {
            p.stem: p.read_text().split("#[cfg(test)]")[0]
            for p in folder.glob("*.rs")
            if p.stem not in ("mod", "tests")
        }
        graph = {n: (set(re.findall(r"super::(\w+)", t)) & set(files)) - {n} for n, t in files.items()}
        state = {}

        def visit(n, path):
            state[n] = "open"
            for m in graph[n]:
                assert state.get(m) != "open", (
                    f"{folder.name}: files import each other in a circle: {' -> '.join(path + [m])}"
                )
                if m not in state:
                    visit(m, path + [m])
            state[n] = "done"

        for n in graph:
            if n not in state:
                visit(n, [n])
