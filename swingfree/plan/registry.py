"""One protocol for every planner: a callable from a problem to an ``Outcome``.

``PLANNERS`` maps a name to a ``PlannerFn``; ``compare`` and the tests loop
over it. A planner never raises for a motion it cannot make: it returns an
outcome whose status says so, with a message and a suggestion. The OCP
planners re-simulate their plans themselves (``verify``); the others return a
trajectory that the caller simulates.
"""

from __future__ import annotations

import time
from dataclasses import dataclass, replace
from typing import Protocol

from ..errors import SwingfreeError
from ..scene import SLOTS
from ..trajectories import LineTrajectory, TaskSpaceTrajectory
from . import shaping
from .ocp import planner_for
from .request import PlanRequest
from .result import PlanResult, PlanStatus
from .settings import PlannerSettings

#: sling-length errors of the robust OCP in comparisons (a problem's [plan] robust_sling overrides)
ROBUST_SLING = (-0.2, 0.2)


@dataclass(frozen=True)
class Outcome:
    """What every planner returns."""

    planner: str             #: the row name, e.g. "topp_fixed" or "ocp_line"
    status: PlanStatus       #: SUCCESS, or why there is no motion
    message: str             #: one line: what was made, or what failed
    suggestion: str          #: what to relax ("" on success)
    trajectory: object       #: a trajectory the simulator accepts (None unless SUCCESS)
    duration: float          #: motion time [s] (NaN without a motion)
    wall_time: float         #: planning wall time [s] (the OCP: the NLP solve, not its one-time build)
    plan: PlanResult | None = None  #: the OCP's whole result

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.SUCCESS


class PlannerFn(Protocol):
    """A planner: ``(problem, settings) -> Outcome``; ``settings`` carries the shared limits."""

    def __call__(self, problem, settings: PlannerSettings) -> Outcome: ...


def plan_problem(problem, mode: str | None = None, free_time: bool | None = None,
                 settings: PlannerSettings | None = None, **changes) -> PlanResult:
    """Plan ``problem`` by optimal control (optionally overriding its [plan] mode, free time and request fields).

    A problem's ``[plan] robust_sling`` and ``robust_mass`` apply unless ``settings`` name their own.
    """
    request = PlanRequest.from_problem(problem, mode=mode, free_time=free_time, **changes)
    settings = settings or PlannerSettings()
    if problem.plan.robust_sling and not settings.robust_sling:
        settings = replace(settings, robust_sling=problem.plan.robust_sling)
    if problem.plan.robust_mass and not settings.robust_mass:
        settings = replace(settings, robust_mass=problem.plan.robust_mass)
    settings = with_hydraulics(settings, problem)
    return planner_for(problem.model, _with_scene(settings, problem)).plan(request, model=problem.model)


def with_hydraulics(settings: PlannerSettings, problem) -> PlannerSettings:
    """Settings whose limits hold the problem's cylinders and [hydraulics] supply (unchanged without the table,
    or when the settings name their own)."""
    if getattr(problem, "hydraulics", None) is None or settings.limits.hydraulics is not None:
        return settings
    return replace(settings, limits=replace(settings.limits, hydraulics=problem.hydraulics))


def _with_scene(settings: PlannerSettings, problem) -> PlannerSettings:
    """Settings with room for the problem's scene (clearance rows), if it has one."""
    if problem.scene is None or settings.scene_slots >= len(problem.scene.polygons):
        return settings
    return replace(settings, scene_slots=SLOTS)


def quintic(problem, settings: PlannerSettings) -> Outcome:
    """The paper's equation (1): H on the vertical line, quintic in height."""
    t = time.perf_counter()
    traj = problem.trajectory
    return Outcome("quintic", PlanStatus.SUCCESS, "the paper's equation (1)", "", traj, problem.t_f,
                   time.perf_counter() - t)


def _topp(name: str, fixed: bool):
    def run(problem, settings: PlannerSettings) -> Outcome:
        from . import topp  # toppra (and the matplotlib it imports) only when a TOPP planner runs

        floor = problem.plan.u_min if problem.plan.u_min is not None else topp.DEFAULT_FLOOR
        st = topp.ToppSettings(limits=settings.limits, u_min=floor if floor >= 1.0 else None)
        res = topp.plan_topp_line(problem.model, problem.start_pose, problem.end_pose, st,
                                  duration=problem.t_f if fixed else None)
        if not res.success:
            return Outcome(name, res.status, res.message, res.suggestion, None, float("nan"), res.wall_time)
        note = f"accel jump {res.accel_jump[0]:.2f} / {res.accel_jump[1]:.2f} rad/s^2 at the ends"
        return Outcome(name, PlanStatus.SUCCESS, note, "", res.trajectory, res.t_f, res.wall_time)
    run.__doc__ = (f"TOPP-RA on the quintic's path (the straight line between the poses), "
                   f"{'with the quintic duration' if fixed else 'time-optimal'}.")
    return run


def _shaper(name: str):
    def run(problem, settings: PlannerSettings) -> Outcome:
        t = time.perf_counter()
        omega = shaping.pendulum_frequency(problem.model.params.g, problem.model.params.L6x)
        try:
            if problem.task:
                prof = shaping.ShapedProfile.over(0.0, 1.0, problem.t_f, shaping.design(name, omega))
            else:
                prof = shaping.ShapedProfile.over(problem.y_start, problem.y_end, problem.t_f,
                                                  shaping.design(name, omega))
        except SwingfreeError as exc:
            return Outcome(name.lower(), PlanStatus.INFEASIBLE, str(exc), "lengthen the duration",
                           None, float("nan"), time.perf_counter() - t)
        traj = LineTrajectory(problem.model.ik_rates, *problem.task, prof) if problem.task else \
            TaskSpaceTrajectory(problem.model.ik_rates, problem.x_h, prof, problem.phi)
        return Outcome(name.lower(), PlanStatus.SUCCESS, f"tuned to omega = {omega:.3f} rad/s", "", traj, prof.t_f,
                       time.perf_counter() - t)
    run.__doc__ = f"The quintic convolved with a {name} shaper tuned to the sling pendulum."
    return run


def _ocp(robust: bool):
    def run(problem, settings: PlannerSettings) -> Outcome:
        errors = (problem.plan.robust_sling or ROBUST_SLING) if robust else ()
        planner = planner_for(problem.model, _with_scene(replace(settings, robust_sling=errors), problem))
        plan = planner.plan(PlanRequest.from_problem(problem), model=problem.model)
        name = f"ocp_{plan.request.mode.value}" + ("_robust" if robust else "")
        message = f"z = {plan.z:.4f}" if plan.success else plan.message
        return Outcome(name, plan.status, message, plan.suggestion, plan.trajectory() if plan.success else None,
                       plan.t_f if plan.success else float("nan"), plan.solver.solve_time, plan)
    run.__doc__ = "Optimal control on the full model" + (", at rest on several sling lengths." if robust else ".")
    return run


#: every planner, in the order of the comparison tables
PLANNERS: dict[str, PlannerFn] = {
    "quintic": quintic,
    "topp_time_optimal": _topp("topp_time_optimal", fixed=False),
    "topp_fixed": _topp("topp_fixed", fixed=True),
    **{name.lower(): _shaper(name) for name in shaping.SHAPERS},
    "ocp": _ocp(robust=False),
    "ocp_robust": _ocp(robust=True),
}


def run_all(problem, settings: PlannerSettings | None = None, names=None, progress: bool = False) -> list[Outcome]:
    """The outcome of every planner of ``PLANNERS`` (or those in ``names``) on ``problem``, in order
    (with a progress bar on stderr if ``progress``)."""
    from tqdm import tqdm

    settings = with_hydraulics(settings or PlannerSettings(), problem)
    unknown = set(names or ()) - set(PLANNERS)
    if unknown:
        raise SwingfreeError(f"unknown planners {sorted(unknown)}; allowed: {list(PLANNERS)}")
    chosen = [(name, fn) for name, fn in PLANNERS.items() if names is None or name in names]
    with tqdm(chosen, desc=f"planners on {problem.name}", unit="planner", disable=not progress, leave=False) as bar:
        return [fn(problem, settings) for _, fn in bar]
