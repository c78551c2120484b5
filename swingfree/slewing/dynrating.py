"""Dynamic ratings of a slewed load-chart cell on the 3-D machine (``swingfree.chart``'s over-side rows).

The planar chart's dynamic rows rate the motion into a cell -- H lowered by ``[chart] drop`` along its
vertical line in ``duration`` seconds, starting with ``swing_deg`` of swing -- re-simulated; a slewed row
does the same with the upper structure held at its slew angle, on the unilateral 3-D simulator
(``simulate_slewing``), the starting swing in the boom plane (radial to the slew axis):

- ``quintic_run``: the paper's quintic (``TaskSpaceTrajectory``) at the constant slew angle;
- ``planned_run``: the slewing OCP (``slewing.plan``) from the same start (with the same swing) to rest in the
  cell, at the constant slew angle, verified by its own re-simulation.

``passes`` is the planar criterion made 3-D: not overturned, min u_s^dyn over the support polygon >= the
u_s^st the static rating leaves, every cylinder force within 0.87 of its relief, and **no two tyres off the
ground at once** (the planar "both supports down": the machine rotating about a tipping edge lifts the two
tyres beyond it; one tyre alone lifts on the locked four-point base, statically indeterminate, long before
anything tips, docs/slewing.md). ``swingfree.chart`` bisects over the payload with these as it does with
the planar ones (``chart.largest_passing``).
"""

from __future__ import annotations

import numpy as np

from ..errors import SwingfreeError
from ..hydraulics import Hydraulics
from ..model import EMPTY_HOOK_MASS
from ..trajectories import Quintic, TaskSpaceTrajectory
from . import kinematics as kin3
from .model import SlewingExcavator
from .ocp import SlewingPlanSettings
from .params import SlewingParams
from .plan import planner_for
from .simulate import SlewingTrajectory, SlewMotion, initial_state, simulate_slewing

FORCE_SHARE = 0.87  #: every cylinder force within this share of its relief force (the planar chart's)
REST = 3.0          #: re-simulated time after the motion [s] (the planar chart's)


def loaded(problem, mass: float):
    """The problem's 3-D machine with payload ``mass`` [kg] (models are cached per parameter set)."""
    planar = problem.model.params.replace(m5=max(float(mass), EMPTY_HOOK_MASS))
    overrides = {} if problem.track is None else {"track": problem.track}
    return SlewingExcavator.from_params(SlewingParams.paper(planar=planar, **overrides))


def _poses(problem, x_h: float, y_h: float):
    c = problem.chart
    return (x_h, y_h + c["drop"], c["phi"]), (x_h, y_h, c["phi"]), c["duration"]


def quintic_run(problem, x_h: float, y_h: float, mass: float, row: dict, slew: float):
    """The paper's quintic into the cell at slew angle ``slew`` [rad] with payload ``mass``, re-simulated in 3-D:
    (SlewingResult, '')."""
    start, end, t_f = _poses(problem, x_h, y_h)
    model = loaded(problem, mass)
    arm = TaskSpaceTrajectory(problem.model.ik_rates, x_h, Quintic(start[1], end[1], t_f), start[2])
    qa0 = np.r_[problem.model.inverse_kinematics(*start), slew]
    row["runs"] += 1
    return simulate_slewing(model, SlewingTrajectory(arm, SlewMotion(slew, slew, t_f)), t_f + REST,
                            x0=initial_state(model, qa0, problem.chart["swing"]), settings=problem.simulation), ""


def planned_run(problem, x_h: float, y_h: float, mass: float, row: dict, slew: float,
                settings: SlewingPlanSettings | None = None):
    """The slewing OCP's plan into the cell at slew angle ``slew`` [rad] with payload ``mass``, re-simulated in
    3-D by the planner itself: (SlewingResult or None, why not)."""
    start, end, t_f = _poses(problem, x_h, y_h)
    model = loaded(problem, mass)
    ik = problem.model.inverse_kinematics
    qa0, qaf = np.r_[ik(*start), slew], np.r_[ik(*end), slew]
    row["plans"] += 1
    try:
        plan = planner_for(model, settings).plan_joints(model, qa0, qaf, t_f, swing=problem.chart["swing"])
    except SwingfreeError as exc:
        return None, f"planner: {exc}"
    if not plan.ok:
        return None, f"plan {plan.status.value} at {mass:.0f} kg: {plan.message}"
    return plan.resim, ""


def passes(result, us_target: float, hydraulics: Hydraulics) -> bool:
    """The dynamic criteria on a 3-D run: not overturned, u_s^dyn >= ``us_target``, cylinder forces within 87 %
    of relief, never two tyres off the ground at once."""
    overturned = any(e.kind == "overturned" for e in result.events)
    lifted = np.sum(result.normal_forces <= 0.0, axis=1)
    lo, hi = hydraulics.force_limits()
    forces = hydraulics.forces(result.q[:, [kin3.Q_NAMES.index(n) for n in ("theta2", "theta3", "theta4")]],
                               result.tau[:, :3])
    return (not overturned and int(lifted.max(initial=0)) < 2 and float(result.us_dyn.min()) >= us_target
            and bool(np.all((forces <= FORCE_SHARE * hi) & (forces >= FORCE_SHARE * lo))))
