"""Verification of a plan with cylinder rows on the hydraulic plant (issue 18).

A plan for a machine with ``Limits.hydraulics`` is, after ``verify`` accepted it on the ideal joints,
executed once more on the hydraulic plant it was planned for (``hydroplant.run_on_cylinders``: valve lag,
flow sharing, main and port reliefs), its valves led by the told valve lag. Its verdict, summary and
re-simulation are that run's: the plan succeeds only if there no cylinder yields at its port relief or
stalls at its main relief, the valves never ask the pump for more than it gives (``PUMP_TOL``), and, as
on the ideal joints, no support lifts, the floor and the clearance hold and the swing at the end is
within the allowed. The first of these the run misses is named (the cause before its effects: a starved
pump before the support it lifts).
"""

from __future__ import annotations

import math

import numpy as np

from ..hydraulics import CYLINDERS, L_MIN
from ..hydroplant import run_on_cylinders, valve_demand
from ..metrics import summarize
from ..scene import motion_clearance
from .result import PlanStatus
from .verify import Verdict

#: the valves' demand may exceed the pump by this share before the plan counts as beyond it (the sharing's
#: slow-down is then below 0.1 %: well inside the integrator's and the collocation's errors)
PUMP_TOL = 1e-3
#: a cylinder counts as stalled at its main relief when this share of its flow returns to tank
STALL_TOL = 1e-2


def verify_on_cylinders(verdict: Verdict, trajectory, model, request, hydraulics, verification,
                        predicted_min_us: float) -> Verdict:
    """The verdict of a plan on the hydraulic plant (see the module docstring); ``verdict`` unchanged when it
    is not a success or there are no ``hydraulics`` (a ``Hydraulics``)."""
    if hydraulics is None or verdict.status is not PlanStatus.SUCCESS:
        return verdict
    x0 = np.asarray(trajectory.xs[0])[9:15]
    sim = run_on_cylinders(model, hydraulics, trajectory, trajectory.t_motion + verification.rest,
                           t0=trajectory.t0, x0=x0)
    s = summarize(sim)
    gap = abs(s.min_us_dyn - predicted_min_us)
    clear = None if request.scene is None else \
        motion_clearance(request.scene, model.params, sim.ts, sim.q, request.payload_radius)
    problem = _problem(sim, s, request, hydraulics, verification, clear)
    if problem is not None:
        return Verdict(PlanStatus.RESIM_VIOLATION, f"on the hydraulic plant: {problem[0]}", problem[1], "", sim, s,
                       verdict.robust, gap, clear)
    if gap > verification.us_tol:
        return Verdict(PlanStatus.RESIM_MISMATCH, f"on the hydraulic plant the re-simulated min u_s "
                       f"{s.min_us_dyn:.4f} differs from the prediction {predicted_min_us:.4f} by {gap:.4f}",
                       "refine the grid (larger N or degree)", "", sim, s, verdict.robust, gap, clear)
    return Verdict(PlanStatus.SUCCESS, "solved and verified by re-simulation on the hydraulic plant (valve lag, "
                   "flow sharing, relief)", "", "", sim, s, verdict.robust, gap, clear)


def _problem(sim, s, request, hydraulics, verification, clear) -> tuple | None:
    """(message, suggestion) of the first target the plant's run misses, None if it meets them all."""
    floor, allowed = request.u_min, request.residual_swing
    demand = valve_demand(sim, hydraulics)
    pump = hydraulics.supply.pump_flow
    relief = [e for e in sim.events if e.kind == "relief"]
    if relief:
        return (f"the {relief[0].support} cylinder yields at its port relief at t = {relief[0].t:.2f} s",
                f"lower the payload or raise the {relief[0].support} cylinder's relief_pressure_MPa")
    for name in CYLINDERS:
        stall = sim.extra[f"stall_{name}"]
        if stall.max() > STALL_TOL:
            i = int(np.argmax(stall))
            return (f"the {name} cylinder stalls at its main relief at t = {sim.ts[i]:.2f} s",
                    f"lengthen t_f, lower the payload or raise the {name} cylinder's relief_pressure_MPa")
    if demand.max() > pump * (1 + PUMP_TOL):
        i = int(np.argmax(demand))
        return (f"the valves ask the pump for {demand[i] / L_MIN:.1f} l/min at t = {sim.ts[i]:.2f} s, more than "
                f"its {pump / L_MIN:.1f} l/min", "lengthen t_f or raise [hydraulics] pump_flow_l_min")
    if s.liftoff_intervals:
        return (f"the re-simulation lifts support {s.liftoff_intervals[0]['support']} off the ground",
                "raise u_min or lengthen t_f")
    if floor is not None and s.min_us_dyn < floor - verification.us_tol:
        return f"re-simulated min u_s {s.min_us_dyn:.4f} is below the floor {floor}", "refine the grid (larger N)"
    if clear is not None and clear["min_clearance_m"] < request.clearance:
        return (f"the re-simulation comes within {clear['min_clearance_m']:.3f} m of the scene "
                f"({clear['clearance_at']}) at t = {clear['t_min_clearance']:.2f} s", "raise [plan] clearance")
    if allowed is not None and s.residual_swing_deg > math.degrees(allowed):
        return (f"the re-simulation leaves {s.residual_swing_deg:.3f} deg of swing after t_f, more than the "
                f"allowed {math.degrees(allowed):.3f} deg", "refine the grid (larger N) or lengthen t_f")
    return None
