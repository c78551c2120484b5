"""swingfree: swing-free, tip-safe lifting motions for hydraulic excavators used as cranes.

Public API (names and signatures kept stable):

- ``Excavator.paper(**overrides)``: the seed paper's machine (Table 1)
- ``load_problem(path)``: a validated scenario
- ``simulate(problem)`` or ``simulate(model, trajectory, t_end, initial_swing=...)``
"""

from .errors import SwingfreeError
from .model import Excavator
from .params import ExcavatorParams
from .problem import Problem, load_problem
from .simulate import SimulationResult, SimulationSettings, simulate
from .trajectories import Quintic, SampledTrajectory, TaskSpaceTrajectory

__all__ = [
    "Excavator", "ExcavatorParams", "Problem", "Quintic", "SampledTrajectory", "SimulationResult",
    "SimulationSettings", "SwingfreeError", "TaskSpaceTrajectory", "load_problem", "simulate",
]
__version__ = "0.1.0"
