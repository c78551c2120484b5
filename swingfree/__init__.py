"""swingfree: swing-free, tip-safe lifting motions for hydraulic excavators used as cranes.

Public API (names and signatures kept stable):

- ``Excavator.paper(**overrides)``: the seed paper's machine (Table 1)
- ``load_problem(path)``: a validated scenario
- ``simulate(problem)`` or ``simulate(model, trajectory, t_end, initial_swing=...)``
"""

import importlib

from .errors import SwingfreeError

#: where each public name lives: imported on first use, so that ``python -m swingfree CMD`` loads only
#: what the command needs
_LAZY = {"Excavator": "model", "ExcavatorParams": "params", "Problem": "problem", "load_problem": "problem",
         "SimulationResult": "simulate", "SimulationSettings": "simulate", "simulate": "simulate",
         "Quintic": "trajectories", "SampledTrajectory": "trajectories", "TaskSpaceTrajectory": "trajectories"}

__all__ = [
    "Excavator", "ExcavatorParams", "Problem", "Quintic", "SampledTrajectory", "SimulationResult",
    "SimulationSettings", "SwingfreeError", "TaskSpaceTrajectory", "load_problem", "simulate",
]
__version__ = "0.1.0"


def __getattr__(name: str):
    if name in _LAZY:
        value = getattr(importlib.import_module(f".{_LAZY[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'swingfree' has no attribute {name!r}")


def __dir__():
    return sorted(set(globals()) | set(_LAZY))
