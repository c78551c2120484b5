"""Static ratings of a slewed load-chart cell on the 3-D machine (``swingfree.chart``'s over-side rows).

A manufacturer's chart gives "over front" and "over side (360 deg)" columns: the upper structure
slewed, the payload tips the machine over the support polygon's weakest edge, not over the front
axle. In a pose qa = [theta2, theta3, theta4, theta0] (base level and undeformed, payload hanging,
at rest) every body moment about an edge is independent of the payload except the payload's own,
which is linear in it (``SlewingExcavator.tipping_loads``); the tipping load of the cell is the
smallest over the edges, its edge is reported. The hydraulic branch is the planar one (the arm's
holding torques do not depend on the slew angle on level ground), so the chart passes it in.
"""

from __future__ import annotations

import math

import numpy as np

from ..model import SCENARIO_PARAMS
from . import kinematics as kin3
from .model import SlewingExcavator


def tipping_load(model: SlewingExcavator, qa) -> tuple[float, str]:
    """(payload [kg] at which u_s^st over the critical edge is 1, that edge) in pose ``qa`` (4,)."""
    loads = model.tipping_loads(np.asarray(qa, dtype=float))
    k = int(np.argmin(loads))
    return float(loads[k]), kin3.EDGES[k]


def static_stability(model: SlewingExcavator, qa, mass: float) -> float:
    """u_s^st over the support polygon in pose ``qa`` (4,) with payload ``mass`` [kg]."""
    sp = np.array(model.scenario_values, dtype=float)
    sp[SCENARIO_PARAMS.index("m5")] = mass
    return float(model.parametric["static_stability"](np.asarray(qa, dtype=float), sp)[0])


def slewed_rating(model: SlewingExcavator, qa_arm, slew: float, hydraulic_kg: float, tipping_share: float,
                  hydraulic_share: float) -> dict:
    """The static columns of a chart row at slew angle ``slew`` [rad] for arm angles ``qa_arm`` (3,).

    Returns tipping_kg, rated_static_kg = min(tipping_share tipping, hydraulic_share hydraulic),
    limited_by, tipping_edge and us_static_at_rated (None where not finite).
    """
    qa = np.r_[np.asarray(qa_arm, dtype=float), slew]
    tip, edge = tipping_load(model, qa)
    rated = min(tipping_share * tip, hydraulic_share * hydraulic_kg)
    out = {"tipping_kg": tip if math.isfinite(tip) else None, "tipping_edge": edge,
           "limited_by": "tipping" if tipping_share * tip <= hydraulic_share * hydraulic_kg else "hydraulics",
           "rated_static_kg": None, "us_static_at_rated": None}
    if math.isfinite(rated) and rated > 0.0:
        out.update(rated_static_kg=float(rated), us_static_at_rated=static_stability(model, qa, rated))
    return out
