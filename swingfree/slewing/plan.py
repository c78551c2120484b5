"""Planning slewing lifts: solve the slewing OCP (``slewing.ocp``), then verify it by re-simulation.

``SlewingPlanner(model, settings).plan(problem)`` (or ``plan_slewing(problem)``) returns a
``SlewingPlan``: the status (``plan.result.PlanStatus``, the planar statuses), the motion
(``motion.CubicSplineMotion``), the floor z, the ceiling, the prediction, the solver's account and
the re-simulation on the unilateral 3-D simulator (``slewing.simulate``). A plan is a success only
when it re-simulates with every tyre on the ground, u_s^dyn within ``us_tol`` of the prediction and
above the floor, and (when the problem asks) its residual swing below ``[plan] residual_swing_deg``.
The baseline of issue 20 is ``baseline_motion``: each joint's own quintic.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..errors import SwingfreeError
from ..model import SCENARIO_PARAMS
from ..params import ExcavatorParams
from ..plan.result import PlanStatus
from ..plan.shaping import design, pendulum_frequency
from ..plan.stagenlp import build_nlp, compiler_available
from ..plan.verify import INFEASIBLE, LIMITS, SOLVED, VIOLATION_TOL, check_return_status
from ..simulate import SimulationSettings
from . import kinematics as kin3
from .model import SlewingExcavator
from .motion import CubicSplineMotion, JointQuinticMotion
from .ocp import (
    NA,
    NP,
    NPAR,
    NX,
    ROW_NAMES,
    ROW_SUGGESTIONS,
    X_SCALE,
    SlewingPlanSettings,
    SlewingTranscription,
    parameter_values,
)
from .params import SlewingParams
from .simulate import SlewingResult, initial_state, simulate_slewing, slewing_model

_I = list(kin3.PASSIVE)


def joint_targets(problem) -> tuple:
    """(qa_start, qa_end), each (4,) [rad]: the planar IK of the problem's start and end poses and its slew."""
    ik = problem.model.inverse_kinematics
    return (np.r_[ik(*problem.start_pose), problem.slew[0]], np.r_[ik(*problem.end_pose), problem.slew[1]])


def baseline_motion(problem, shaper: str | None = None) -> JointQuinticMotion:
    """The baseline of a slewing problem: each actuated joint's quintic from start to end in t_f; with
    ``shaper`` ("ZV", "ZVD" or "EI") input-shaped for the sling's pendulum sqrt(g / L) (``plan.shaping``),
    ending at the same t_f: the shaper peers."""
    qa0, qaf = joint_targets(problem)
    if shaper is None:
        return JointQuinticMotion(qa0, qaf, problem.t_f)
    p = problem.model.params
    s = design(shaper, pendulum_frequency(p.g, p.L6x))
    if s.length >= problem.t_f:
        raise SwingfreeError(f"the {shaper} shaper lasts {s.length:.2f} s, longer than t_f = {problem.t_f} s")
    return JointQuinticMotion(qa0, qaf, problem.t_f, s.amplitudes, s.times)


@dataclass(frozen=True)
class ResimSummary:
    """What a re-simulation of a slewing motion shows (the numbers of the plan's verdict)."""

    min_us_dyn: float          #: smallest u_s^dyn [-]
    t_min_us: float            #: its time [s]
    critical_edge: str         #: edge of the smallest u_s^dyn
    max_swing_deg: float       #: largest spherical swing [deg]
    residual_swing_deg: float  #: largest spherical swing after t_f [deg]
    max_roll_deg: float        #: largest |roll| [deg]
    liftoffs: tuple            #: (tyre, t) of every release

    @classmethod
    def of(cls, sim: SlewingResult) -> "ResimSummary":
        k = int(np.argmin(sim.us_dyn))
        after = sim.ts >= sim.t_motion - 1e-9
        return cls(float(sim.us_dyn[k]), float(sim.ts[k]), sim.critical_edge(),
                   float(np.degrees(sim.swing.max())), float(np.degrees(sim.swing[after].max(initial=0.0))),
                   float(np.degrees(np.abs(sim.q[:, kin3.Q_NAMES.index("phi")]).max())),
                   tuple((e.support, round(e.t, 4)) for e in sim.events if e.kind == "release"))

    def as_dict(self) -> dict:
        return {**vars(self), "liftoffs": [list(v) for v in self.liftoffs]}


@dataclass(frozen=True)
class SlewingPlan:
    """The outcome of a slewing plan; ``motion`` is None when the solver found none."""

    status: PlanStatus
    message: str
    suggestion: str
    binding: str
    t_f: float
    z: float                     #: the floor of u_s^dyn the plan holds (its collocation points) [-]
    ceiling: float               #: u_s at rest in the end (and start) pose [-]
    predicted_min_us: float      #: the collocation's smallest exact u_s^dyn [-]
    predicted_max_swing_deg: float
    return_status: str
    iterations: int
    build_time: float            #: planner build [s]
    solve_time: float            #: IPOPT wall time [s]
    motion: CubicSplineMotion | None
    x0: np.ndarray               #: the start's passive state (10,)
    resim: SlewingResult | None
    resim_summary: ResimSummary | None

    @property
    def ok(self) -> bool:
        return self.status is PlanStatus.SUCCESS

    def summary(self) -> dict:
        """The JSON summary (SI and degrees as named)."""
        out = {"status": self.status.value, "message": self.message, "suggestion": self.suggestion,
               "binding": self.binding, "t_f": self.t_f, "z": self.z, "ceiling": self.ceiling,
               "predicted_min_us_dyn": self.predicted_min_us, "predicted_max_swing_deg": self.predicted_max_swing_deg,
               "solver": {"return_status": self.return_status, "iterations": self.iterations,
                          "build_time": self.build_time, "solve_time": self.solve_time}}
        if self.resim_summary is not None:
            out["resimulated"] = self.resim_summary.as_dict()
        return out


class SlewingPlanner:
    """The slewing OCP of one machine geometry and settings, built (and its derivatives compiled) once."""

    def __init__(self, model: SlewingExcavator, settings: SlewingPlanSettings | None = None):
        self.model = model
        self.settings = settings or SlewingPlanSettings()
        t = time.perf_counter()
        self.transcription = SlewingTranscription.build(model, self.settings)
        tr = self.transcription
        compiled = self.settings.solver.compiled
        compiled = bool(compiler_available() if compiled is None else compiled)
        nlp, derivs, _ = build_nlp(list(tr.blocks), tr.layout.nw, NPAR,
                                   np.ones(tr.layout.row_kind.size, dtype=bool), compiled=compiled)
        options = {"print_time": False, "calc_lam_p": False, "no_nlp_grad": True, "inputs_check": False,
                   **self.settings.solver.ipopt_options(), **derivs}
        self.solver = ca.nlpsol("swingfree_slewing_ocp", "ipopt", nlp, options)
        self.build_time = time.perf_counter() - t

    def bounds(self, qa0, qaf, x0, t_f: float, ceiling: float, u_min, model: SlewingExcavator) -> tuple:
        """(lbx, ubx) of the variables: start fixed, end at rest, joint, rate, acceleration and jerk limits."""
        st, lay = self.settings, self.transcription.layout
        p = model.params
        lo, hi = np.full(NX, -np.inf), np.full(NX, np.inf)
        lo[:3] = np.minimum(qa0[:3], qaf[:3]) - st.joint_margin
        hi[:3] = np.maximum(qa0[:3], qaf[:3]) + st.joint_margin
        speed = np.r_[np.full(3, st.joint_speed), p.slew_rate_max]
        accel = np.r_[np.full(3, st.joint_accel), p.slew_acc_max]
        lo[NA:2 * NA], hi[NA:2 * NA], lo[2 * NA:3 * NA], hi[2 * NA:3 * NA] = -speed, speed, -accel, accel
        lbs, ubs = np.tile(lo, (lay.n + 1, 1)), np.tile(hi, (lay.n + 1, 1))
        lbs[0] = ubs[0] = np.r_[qa0, np.zeros(2 * NA), x0]
        lbs[-1, :3 * NA] = ubs[-1, :3 * NA] = np.r_[qaf, np.zeros(2 * NA)]
        lbs[-1, 3 * NA + NP:] = ubs[-1, 3 * NA + NP:] = 0.0
        lbx, ubx = np.full(lay.nw, -np.inf), np.full(lay.nw, np.inf)
        lbx[lay.ix_x], ubx[lay.ix_x] = lbs / X_SCALE, ubs / X_SCALE
        jerk = np.r_[np.full(3, st.joint_jerk), st.slew_jerk]
        lbx[lay.ix_u], ubx[lay.ix_u] = np.tile(-jerk, (lay.n, 1)), np.tile(jerk, (lay.n, 1))
        lbx[lay.ix_z], ubx[lay.ix_z] = (0.0 if u_min is None else u_min), ceiling
        return lbx, ubx

    def guess(self, model, qa0, qaf, x0, t_f: float) -> dict:
        """The baseline (each joint's quintic) and its bilateral simulation at the nodes and collocation points."""
        lay = self.transcription.layout
        base = JointQuinticMotion(qa0, qaf, t_f)
        sim = simulate_slewing(model, base, t_f, x0=x0, settings=SimulationSettings(unilateral=False,
                                                                                   output_rate=100.0))
        h = t_f / lay.n
        t_nodes = np.arange(lay.n + 1) * h
        t_col = (np.arange(lay.n)[:, None] + self.transcription.collocation.tau[None, 1:]).ravel() * h

        def interp(ts, arr):
            return np.column_stack([np.interp(ts, sim.ts, arr[:, i]) for i in range(arr.shape[1])])

        q, qd, qdd = base.evaluate(t_nodes)
        xs = np.hstack([q, qd, qdd, interp(t_nodes, sim.q[:, _I]), interp(t_nodes, sim.qd[:, _I])])
        us = np.diff(qdd, axis=0) / h
        return {"xs": xs, "ac": interp(t_col, sim.qdd[:, _I]), "us": us, "z": float(sim.us_dyn.min())}

    def plan(self, problem, model: SlewingExcavator | None = None) -> SlewingPlan:
        """Plan the slewing problem's lift (its poses, slew angles, duration and [plan] u_min), then verify it."""
        if problem.machine != "slewing":
            raise SwingfreeError(f"problem {problem.name!r} is not a slewing problem ([machine] model = "
                                 f"{problem.machine!r})")
        model = model or slewing_model(problem)
        if geometry(model.params) != geometry(self.model.params):
            raise SwingfreeError("the slewing planner was built for another machine geometry; build one for this model")
        qa0, qaf = joint_targets(problem)
        return self.plan_joints(model, qa0, qaf, problem.t_f, problem.plan.u_min, problem.plan.residual_swing)

    def plan_joints(self, model, qa0, qaf, t_f: float, u_min=None, residual_swing=None,
                    swing: float = 0.0) -> SlewingPlan:
        """Plan from rest at ``qa0`` to rest at ``qaf`` (each (4,) [rad]) in ``t_f`` [s] on ``model``; the payload
        starts deflected by ``swing`` [rad] in the boom plane (``simulate.initial_state``)."""
        st, tr, lay = self.settings, self.transcription, self.transcription.layout
        qa0, qaf = np.asarray(qa0, float), np.asarray(qaf, float)
        x0 = initial_state(model, qa0, swing)
        top = ceiling(model, qa0, qaf)
        common = dict(t_f=float(t_f), ceiling=top, build_time=self.build_time, x0=x0)
        if u_min is not None and u_min > top:
            return unreachable_floor(u_min, **common)
        unloaded = unloaded_at_rest(model, qa0, qaf, t_f, st.min_tyre_force)
        if unloaded is not None:
            return _infeasible_at_rest(unloaded, **common)
        lbx, ubx = self.bounds(qa0, qaf, x0, t_f, top, u_min, model)
        w0 = np.clip(lay.pack(**self.guess(model, qa0, qaf, x0, t_f)), lbx, ubx)
        lbg, ubg = tr.row_bounds()
        pvec = parameter_values(model, st, t_f)
        t = time.perf_counter()
        sol = self.solver(x0=w0, lbx=lbx, ubx=ubx, lbg=lbg, ubg=ubg, p=pvec)
        solve_time = time.perf_counter() - t
        stats = self.solver.stats()
        ret = stats.get("return_status", "")
        check_return_status(ret, st.solver.linear_solver)
        w = np.asarray(sol["x"]).ravel()
        fixed = lbx == ubx
        w[fixed] = lbx[fixed]
        g = np.asarray(sol["g"]).ravel()
        violation = np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0)
        solution = lay.unpack(w)
        xc, ac, uc, _ = tr.collocation_states(solution, t_f)
        pts = tr.point.map(xc.shape[0])(xc.T, ac.T, uc.T, model.scenario_values, solution["z"])
        pred_us, pred_swing = float(np.min(np.asarray(pts[4]))), float(np.degrees(np.max(np.asarray(pts[5]))))
        info = dict(z=solution["z"], predicted_min_us=pred_us, predicted_max_swing_deg=pred_swing,
                    return_status=ret, iterations=int(stats.get("iter_count", -1)), solve_time=solve_time,
                    **{k: v for k, v in common.items() if k != "build_time"}, build_time=self.build_time)
        if ret not in SOLVED:
            bind = binding(lay.row_kind, violation, tr.row_times(t_f))
            kind = PlanStatus.INFEASIBLE if ret in INFEASIBLE or "nfeasib" in ret else \
                PlanStatus.ITERATION_LIMIT if ret in LIMITS else PlanStatus.SOLVER_ERROR
            return SlewingPlan(kind, f"no slewing motion found (solver: {ret}); most violated: {bind}",
                               ROW_SUGGESTIONS.get(bind.split(" ")[0].rsplit("-", 1)[0], ROW_SUGGESTIONS["dynamics"]),
                               bind, motion=None, resim=None, resim_summary=None, **info)
        motion = CubicSplineMotion(solution["xs"][:, :3 * NA], solution["us"], t_f)
        sim = simulate_slewing(model, motion, t_f + st.rest, x0=x0)
        s = ResimSummary.of(sim)
        status, msg, hint = _verdict(s, pred_us, u_min, residual_swing, st.us_tol)
        return SlewingPlan(status, msg, hint, "", motion=motion, resim=sim, resim_summary=s, **info)


def _verdict(s: ResimSummary, predicted: float, u_min, residual_swing, tol: float) -> tuple:
    """(status, message, suggestion) of a solved plan from its re-simulation."""
    if s.liftoffs:
        tyre, t = s.liftoffs[0]
        return (PlanStatus.RESIM_VIOLATION, f"re-simulation lifts tyre {tyre} off the ground at t = {t:.2f} s",
                "raise [plan] u_min, lighten the payload or lengthen t_f")
    if u_min is not None and s.min_us_dyn < u_min - tol:
        return (PlanStatus.RESIM_VIOLATION, f"re-simulated min u_s {s.min_us_dyn:.4f} is below the floor {u_min}",
                "refine the grid (SlewingPlanSettings.N)")
    if residual_swing is not None and s.residual_swing_deg > math.degrees(residual_swing):
        return (PlanStatus.RESIM_VIOLATION, f"re-simulation leaves {s.residual_swing_deg:.4f} deg of swing after "
                f"t_f, more than the allowed {math.degrees(residual_swing):.4f} deg", "refine the grid (N)")
    if abs(s.min_us_dyn - predicted) > tol:
        return (PlanStatus.RESIM_MISMATCH, f"re-simulated min u_s {s.min_us_dyn:.4f} differs from the prediction "
                f"{predicted:.4f} by {abs(s.min_us_dyn - predicted):.4f}", "refine the grid (N or degree)")
    return PlanStatus.SUCCESS, "solved and verified by re-simulation", ""


def ceiling(model: SlewingExcavator, qa_start, qa_end) -> float:
    """u_s^dyn at rest in static equilibrium in the end pose and the start pose (no motion beats it)."""
    zero = np.zeros(kin3.N)
    return float(min(model.stability(model.equilibrium(qa), zero, zero) for qa in (qa_start, qa_end)))


def unloaded_at_rest(model: SlewingExcavator, qa_start, qa_end, t_f: float, min_force: float = 0.0):
    """(tyre, pose, force [N], time [s]) of a tyre carrying less than ``min_force`` at rest in static equilibrium
    in the start or end pose (on bilateral tyres: a pull where the real tyre lifts), or None: the OCP keeps every
    tyre loaded, so no plan can start or end there."""
    for qa, pose, t in ((qa_start, "start", 0.0), (qa_end, "end", t_f)):
        forces = -model.support_forces(model.equilibrium(qa), np.zeros(kin3.N), unilateral=False)
        k = int(np.argmin(forces))
        if forces[k] < min_force:
            return kin3.SUPPORTS[k], pose, float(forces[k]), t
    return None


def _infeasible_at_rest(unloaded, t_f: float, ceiling: float, build_time: float, x0) -> SlewingPlan:
    tyre, pose, force, t = unloaded
    nan = float("nan")
    return SlewingPlan(PlanStatus.INFEASIBLE, f"tyre {tyre} carries {force / 1e3:.1f} kN at rest in the {pose} pose "
                       "(it lifts off): the planner keeps all four tyres on the ground",
                       ROW_SUGGESTIONS["tyre-load"], f"tyre-load-{tyre} at t = {t:.2f} s (at rest)", t_f, nan,
                       ceiling, nan, nan, "not solved", 0, build_time, 0.0, None, x0, None, None)


def unreachable_floor(u_min: float, t_f: float, ceiling: float, build_time: float, x0) -> SlewingPlan:
    """The INFEASIBLE plan of a floor above the ceiling (nothing solved)."""
    nan = float("nan")
    return SlewingPlan(PlanStatus.INFEASIBLE, f"the floor u_min = {u_min} is above the stability ceiling "
                       f"{ceiling:.4f} (u_s at rest in the end or start pose): no motion can hold it",
                       f"lower u_min below {ceiling:.4f}, lighten the payload or shorten the radius", "stability",
                       t_f, nan, ceiling, nan, nan, "not solved", 0, build_time, 0.0, None, x0, None, None)


def binding(row_kind: np.ndarray, violation: np.ndarray, times: np.ndarray) -> str:
    """Name of the most violated row with its time: "stability-left at t = 6.20 s (violation 0.03)"."""
    per = np.array([violation[row_kind == k].max(initial=0.0) for k in range(len(ROW_NAMES))])
    k = int(np.argmax(per))
    if per[k] <= VIOLATION_TOL:
        dyn = violation[row_kind < 0]
        if dyn.max(initial=0.0) <= VIOLATION_TOL:
            return "none"
        worst = np.flatnonzero(row_kind < 0)[int(np.argmax(dyn))]
        return f"dynamics at t = {float(times[worst]):.2f} s (violation {dyn.max():.3g})"
    rows = np.flatnonzero(row_kind == k)
    worst = rows[int(np.argmax(violation[rows]))]
    return f"{ROW_NAMES[k]} at t = {float(times[worst]):.2f} s (violation {per[k]:.3g})"


def geometry(params: SlewingParams) -> SlewingParams:
    """``params`` with the scenario parameters (m5, L6x, k, b) of the paper: what a planner is built for."""
    paper = ExcavatorParams.paper()
    return params.replace(planar=params.planar.replace(**{k: getattr(paper, k) for k in SCENARIO_PARAMS}))


def planner_for(model: SlewingExcavator, settings: SlewingPlanSettings | None = None) -> "SlewingPlanner":
    """The planner of ``model``'s geometry (any payload, sling and tyres), built once per process and settings."""
    return _planner_for(geometry(model.params), settings or SlewingPlanSettings())


@functools.lru_cache(maxsize=4)
def _planner_for(params: SlewingParams, settings: SlewingPlanSettings) -> SlewingPlanner:
    return SlewingPlanner(SlewingExcavator.from_params(params), settings)


def plan_slewing(problem, settings: SlewingPlanSettings | None = None) -> SlewingPlan:
    """Plan a slewing problem with a planner cached per machine geometry and settings. What no plan can do is
    refused (INFEASIBLE) before any planner is built: a floor above the ceiling, a tyre unloaded at rest."""
    if problem.machine != "slewing":
        raise SwingfreeError(f"problem {problem.name!r} is not a slewing problem ([machine] model = "
                             f"{problem.machine!r})")
    settings = settings or SlewingPlanSettings()
    model = slewing_model(problem)
    qa0, qaf = joint_targets(problem)
    top, u_min = ceiling(model, qa0, qaf), problem.plan.u_min
    common = dict(t_f=problem.t_f, ceiling=top, build_time=0.0, x0=initial_state(model, qa0))
    if u_min is not None and u_min > top:
        return unreachable_floor(u_min, **common)
    unloaded = unloaded_at_rest(model, qa0, qaf, problem.t_f, settings.min_tyre_force)
    if unloaded is not None:
        return _infeasible_at_rest(unloaded, **common)
    return _planner_for(geometry(model.params), settings).plan(problem, model)
