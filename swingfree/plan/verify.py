"""Classification of a solve and verification of a plan by re-simulation on the full model.

A solved plan is re-simulated on the unilateral model (and on every extra
sling length of a robust plan) before it is called a success; a failed solve
names its most violated constraint and what to relax. Everything a
``PlanResult`` says about its outcome comes from here.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SwingfreeError
from ..metrics import RunSummary, summarize
from ..scene import motion_clearance
from ..simulate import SimulationSettings, simulate
from .result import PlanStatus, RobustCheck
from .rows import DYNAMICS_SUGGESTION, PATH_ROWS

#: IPOPT return statuses of a solve that reached its tolerance
SOLVED = ("Solve_Succeeded", "Solved_To_Acceptable_Level")
#: ... of one that proved (locally) infeasible
INFEASIBLE = ("Infeasible_Problem_Detected", "Restoration_Failed", "Local_Infeasibility")
#: ... of one that ran out of iterations or time
LIMITS = ("Maximum_Iterations_Exceeded", "Maximum_CpuTime_Exceeded")
#: row violations below this count as satisfied (scaled rows)
VIOLATION_TOL = 1e-6


@dataclass(frozen=True)
class Verdict:
    """The outcome of a plan: status, message, suggestion and what it was judged on."""

    status: PlanStatus          #: the classification
    message: str                #: one line
    suggestion: str = ""        #: what to relax
    binding: str = ""           #: most violated constraint of a failed solve
    resim: object = None        #: ``SimulationResult`` of the nominal re-simulation
    summary: RunSummary | None = None  #: its metrics
    robust: tuple = ()          #: ``RobustCheck`` per extra sling length
    gap: float = float("nan")   #: |predicted - re-simulated| min u_s
    clearance: dict | None = None  #: the re-simulation's smallest clearance (``scene.motion_clearance``)


def binding(row_kind: np.ndarray, violation: np.ndarray, rows: tuple = PATH_ROWS, times=None) -> str:
    """Name of the most violated constraint, with its violation, from the rows' violations.

    ``row_kind`` and ``violation`` have one entry per NLP row; kind -1 marks a
    dynamics row, else the row's index in ``rows``. With ``times`` (the time [s] of
    each row) the name says where: "pump-flow at t = 3.20 s (violation 0.3)".
    """
    path = row_kind >= 0
    per = np.array([violation[row_kind == k].max(initial=0.0) for k in range(len(rows))])
    k = int(np.argmax(per))
    if per[k] <= VIOLATION_TOL:
        dynamics = violation[~path].max(initial=0.0)
        return "dynamics (the end at rest cannot be reached in t_f)" if dynamics > VIOLATION_TOL else "none"
    where = ""
    if times is not None:
        worst = np.flatnonzero(row_kind == k)[int(np.argmax(violation[row_kind == k]))]
        where = f" at t = {float(times[worst]):.2f} s"
    return f"{rows[k].name}{where} (violation {per[k]:.3g})"


def suggestion_for(binding_name: str, rows: tuple = PATH_ROWS) -> str:
    """What to relax when ``binding_name`` (as ``binding`` returns it) binds."""
    head = binding_name.split(" ")[0]
    if head == "dynamics":
        return DYNAMICS_SUGGESTION
    for row in rows:
        if row.name == head:
            return row.suggestion
    return "relax the limits or lengthen t_f"


def classify_failure(return_status: str, iterations: int, bind: str, rows: tuple = PATH_ROWS) -> Verdict:
    """The verdict of a solve that did not reach its tolerance."""
    hint = suggestion_for(bind, rows)
    if return_status in INFEASIBLE or "nfeasib" in return_status:
        return Verdict(PlanStatus.INFEASIBLE, f"no motion satisfies the constraints (solver: {return_status}); "
                       f"most violated: {bind}", hint, bind)
    if return_status in LIMITS:
        return Verdict(PlanStatus.ITERATION_LIMIT, f"the solver stopped after {iterations} iterations "
                       f"({return_status}); most violated: {bind}", hint, bind)
    return Verdict(PlanStatus.SOLVER_ERROR, f"the solver failed: {return_status}; most violated: {bind}", hint, bind)


def check_return_status(return_status: str, linear_solver: str) -> None:
    """Raise a clear error for a solver that rejected its options (e.g. an HSL solver that is not installed)."""
    if return_status == "Invalid_Option":
        raise SwingfreeError(f"IPOPT rejected its options (PlannerSettings.solver.linear_solver = {linear_solver!r}; "
                             "CasADi bundles 'mumps')")


def _resimulate(model, trajectory, rest: float):
    return simulate(model, trajectory, trajectory.t_motion + rest, x0=np.asarray(trajectory.xs[0])[9:15],
                    settings=SimulationSettings(), t0=trajectory.t0)


def verify(trajectory, model, request, predicted_min_us: float, errors: tuple, verification,
           mass_errors: tuple = ()) -> Verdict:
    """Re-simulate a solved plan and judge it.

    Parameters
    ----------
    trajectory : PlanTrajectory
        The plan; it starts at ``trajectory.t0`` from the state ``trajectory.xs[0]``.
    model : Excavator
        The machine planned for.
    request : PlanRequest
        What was asked (its floor ``u_min``, allowed ``residual_swing``, scene and clearance).
    predicted_min_us : float
        The collocation's smallest u_s^dyn.
    errors : tuple
        Relative errors of the extra sling lengths of a robust plan (each re-simulated too).
    verification : settings.Verification
        Tolerances.
    mass_errors : tuple
        Relative errors of the extra payload masses of a robust plan (each re-simulated too).

    Returns
    -------
    Verdict
        SUCCESS, RESIM_VIOLATION (lift-off, floor broken by more than ``us_tol``, a body
        closer to the scene than ``request.clearance`` on the exact geometry, residual
        swing above ``request.residual_swing``) or RESIM_MISMATCH (min u_s off the
        prediction by more than ``us_tol``), in that order of precedence.
    """
    sim = _resimulate(model, trajectory, verification.rest)
    s = summarize(sim)
    gap = abs(s.min_us_dyn - predicted_min_us)
    tol, floor = verification.us_tol, request.u_min
    allowed = request.residual_swing
    robust = tuple(_robust_check(model, trajectory, e, verification.rest) for e in errors) + \
        tuple(_robust_check(model, trajectory, 0.0, verification.rest, e) for e in mass_errors)
    lifted = [r for r in robust if r.liftoff_intervals]
    clear = None if request.scene is None else \
        motion_clearance(request.scene, model.params, sim.ts, sim.q, request.payload_radius)
    if s.liftoff_intervals:
        status = PlanStatus.RESIM_VIOLATION
        msg = f"re-simulation lifts support {s.liftoff_intervals[0]['support']} off the ground"
        hint = "raise u_min or lengthen t_f"
    elif floor is not None and s.min_us_dyn < floor - tol:
        status, msg = PlanStatus.RESIM_VIOLATION, f"re-simulated min u_s {s.min_us_dyn:.4f} is below the floor {floor}"
        hint = "refine the grid (larger N)"
    elif clear is not None and clear["min_clearance_m"] < request.clearance:
        status = PlanStatus.RESIM_VIOLATION
        body, piece = clear["clearance_at"].split(" / ")
        msg = (f"re-simulation brings the {body} within {clear['min_clearance_m']:.3f} m of {piece} at "
               f"t = {clear['t_min_clearance']:.2f} s (clearance {request.clearance} m)")
        hint = "raise [plan] clearance for the planner's margin, or lengthen t_f"
    elif allowed is not None and s.residual_swing_deg > math.degrees(allowed):
        status = PlanStatus.RESIM_VIOLATION
        msg = (f"re-simulation leaves {s.residual_swing_deg:.3f} deg of swing after t_f, more than the allowed "
               f"{math.degrees(allowed):.3f} deg")
        hint = "refine the grid (larger N) or lengthen t_f"
    elif gap > tol:
        status = PlanStatus.RESIM_MISMATCH
        msg = (f"re-simulated min u_s {s.min_us_dyn:.4f} differs from the prediction {predicted_min_us:.4f} "
               f"by {gap:.4f}")
        hint = "refine the grid (larger N or degree)"
    elif lifted:
        status = PlanStatus.RESIM_VIOLATION
        what = f"the sling {lifted[0].sling_length_error:+.0%} long" if lifted[0].sling_length_error else \
            f"the payload {lifted[0].mass_error:+.0%} heavy"
        msg = f"with {what} the re-simulation lifts a support"
        hint = "raise u_min or lengthen t_f"
    else:
        status, msg, hint = PlanStatus.SUCCESS, "solved and verified by re-simulation", ""
    return Verdict(status, msg, hint, "", sim, s, robust, gap, clear)


def _robust_check(model, trajectory, error: float, rest: float, mass_error: float = 0.0) -> RobustCheck:
    m = model.with_sling_scaled(1 + error) if error else model.with_payload_fraction(1 + mass_error)
    s = summarize(_resimulate(m, trajectory, rest))
    return RobustCheck(error, s.min_us_dyn, s.residual_swing_deg, s.max_swing_deg, s.liftoff_intervals, mass_error)
