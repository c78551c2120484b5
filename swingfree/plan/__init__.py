"""Every planner of swingfree, behind one protocol.

- ``request``: what is wanted (``PathMode``, ``PlanRequest``);
- ``settings``: how (``Limits``, ``DirectCollocation``, ``Weights``, ``Verification``,
  ``SolverOptions``, ``PlannerSettings``);
- ``rows``: the path constraints and NLP parameters by name;
- ``transcription``, ``guess``, ``stagenlp``: the collocation NLP;
- ``ocp``: the optimal-control ``Planner``; ``verify``: its re-simulation gate;
- ``result``: ``PlanStatus``, ``PlanResult``, ``PlanTrajectory``;
- ``topp``, ``shaping``: the peers (TOPP-RA, input shaping);
- ``registry``: every planner as a callable from a problem to an ``Outcome``.
"""

from .ocp import Planner, planner_for
from .request import PathMode, PlanRequest
from .result import PlanResult, PlanStatus, PlanTrajectory
from .settings import DirectCollocation, Limits, PlannerSettings, SolverOptions, Verification, Weights

__all__ = ["DirectCollocation", "Limits", "PathMode", "PlanRequest", "PlanResult", "PlanStatus", "PlanTrajectory",
           "Planner", "PlannerSettings", "SolverOptions", "Verification", "Weights", "planner_for"]
