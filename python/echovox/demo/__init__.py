"""The demo (``echovox demo``) and its built-in samples: a simulated freehand sweep over a bone
phantom reconstructed into a volume, a simulated A-mode brace tracking a bone, and an ArUco
dodecahedron tracked in rendered camera frames; ``overview.png`` shows the three together."""

from .amode import run_amode_demo
from .samples import sample_bone, sample_sequence
from .sweep import run_demo, simulate_sweep
from .tracking import run_tracking_demo

__all__ = ["run_demo", "run_amode_demo", "run_tracking_demo", "simulate_sweep", "sample_sequence", "sample_bone"]
