"""The synthetic soft-body rig: the embedded default source, so everything runs with no hardware."""

from __future__ import annotations

from softprop_data.simulate.run import FORMATS, OutputFormat, simulate
from softprop_data.simulate.simulator import DEFAULT_IMAGE_SIZE, Simulation, SimulationConfig, SimulationError

__all__ = [
    "DEFAULT_IMAGE_SIZE",
    "FORMATS",
    "OutputFormat",
    "Simulation",
    "SimulationConfig",
    "SimulationError",
    "simulate",
]
