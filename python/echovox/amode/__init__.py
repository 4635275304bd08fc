"""A-mode ultrasound: echo detection in RF lines, brace geometry, RF simulation, recordings
and live bone tracking."""

from .brace import Brace, Transducer
from .detector import METHODS, EchoDetector, Echoes, barker_pulse, gaussian_pulse
from .pipeline import Pipeline, PipelineResult
from .simulate import SimulatedFrame, brace_on_bone, simulate_rf

__all__ = ["Brace", "Transducer", "EchoDetector", "Echoes", "METHODS", "gaussian_pulse", "barker_pulse", "simulate_rf", "SimulatedFrame", "brace_on_bone", "Pipeline", "PipelineResult"]
