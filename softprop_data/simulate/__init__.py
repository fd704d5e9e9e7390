"""The synthetic soft-body rig: the embedded default source, so everything runs with no hardware.

Its names are imported on first use (PEP 562): a simulation worker process imports the renderer without the
dataset writer (h5py) that ``simulate`` brings.
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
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

_FROM = {
    "FORMATS": "run",
    "OutputFormat": "run",
    "simulate": "run",
    "DEFAULT_IMAGE_SIZE": "simulator",
    "Simulation": "simulator",
    "SimulationConfig": "simulator",
    "SimulationError": "simulator",
}


def __getattr__(name: str) -> Any:
    if name not in _FROM:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    value = getattr(importlib.import_module(f"{__name__}.{_FROM[name]}"), name)
    globals()[name] = value
    return value
