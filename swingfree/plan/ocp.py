"""Swing-free, tip-safe motion planning by direct collocation on the full 6-DOF model.

Problem, transcription and solution are separate, as in rockit:

- ``PlanRequest`` (``request``) says what is wanted: start state, end pose,
  duration, path mode, floor; ``PlanRequest.from_problem`` reads a scenario.
- ``Transcription`` (``transcription``) is the NLP: collocation blocks and one
  index layout, built once per machine geometry and ``PlannerSettings``.
- ``Planner.plan(request) -> PlanResult`` solves it, and ``verify`` re-simulates
  the plan on the unilateral model before it is called a success.

The objective is lexicographic in spirit:

1. maximise z, the minimum of u_s^dyn (M_res - z M_ov >= 0 at every collocation
   point, with a smooth max splitting each body's moment), capped at the
   *stability ceiling* (u_s at rest in the end pose, which no motion can beat);
2. minimise the swing: the mean of psi^2 + (psi_d / omega)^2, psi the sling
   angle from the vertical, omega = sqrt(g / L);
3. a small jerk term.

The end requires the whole machine at rest in equilibrium (task rates zero,
passive rates and accelerations zero), so no residual swing or rocking is left.
The payload mass, sling length, k and b, 1/N, the weights and the limits are
NLP parameters (``rows.ParameterLayout``), and the start state, end pose,
duration, mode widths and floor enter through bounds, so re-planning never
rebuilds. The exact derivatives are taken per interval and compiled to C once
per machine geometry and degree (``stagenlp``).

Robust plans (``PlannerSettings.robust_sling``, ``robust_mass``): every extra sling
length or payload mass is a copy of the passive dynamics sharing the actuated
motion, z and the end at rest, so one motion leaves no swing and holds the floor
on each of them; each is re-simulated.

A ``Planner`` keeps no state between plans: ``replan(previous, state, t_now)``
takes the plan it continues, so callers sharing a planner never cross.
"""

from __future__ import annotations

import functools
import math
import time
from dataclasses import replace

import casadi as ca
import numpy as np

from .. import kinematics as kin
from ..errors import SwingfreeError
from ..model import SCENARIO_PARAMS, Excavator
from ..params import ExcavatorParams
from ..scene import FACES, face_table
from ..simulate import initial_state
from .guess import clear_waypoints, initial_guess
from .hydroverify import verify_on_cylinders
from .library import WARM_OPTIONS, fingerprint, shipped_library
from .request import PlanRequest
from .result import PlanResult, PlanStatus, PlanTrajectory, Prediction, SolverStats
from .rows import constant_values, is_hydraulic, worst_hydraulic_row
from .settings import PlannerSettings
from .stagenlp import block_functions, build_nlp, compiler_available
from .transcription import NU, NX, Transcription
from .verify import SOLVED, Verdict, binding, check_return_status, classify_failure, verify


class Planner:
    """Builds the collocation NLP once for a model geometry and settings, then plans and re-plans.

    Parameters
    ----------
    model : Excavator
        The machine; its scenario parameters (payload mass, sling length, k, b)
        are NLP parameters, so one planner serves every payload.
    settings : PlannerSettings
    """

    def __init__(self, model: Excavator, settings: PlannerSettings | None = None):
        self.model = model
        self.settings = settings or PlannerSettings()
        t = time.perf_counter()
        tr = self.settings.transcription
        self.transcription = Transcription.build(model, tr.N, tr.degree, tr.scheme, tr.smoothing,
                                                 self.settings.robust_sling, self.settings.scene_slots,
                                                 self.settings.robust_mass, self.settings.limits.hydraulics)
        compiled = self.settings.solver.compiled
        self.compiled = bool(compiler_available() if compiled is None else compiled)
        self._solvers = {}
        lay = self.transcription.layout
        #: the first guesses of cold requests (``library``); None: always the quintic
        self.plan_library = shipped_library()
        self.library_key = fingerprint(self.settings, _geometry(model.params), lay.nw, lay.row_kind.size)
        # compile (or load) the derivatives now, so that the first plan does not pay for it; a solver is built
        # per row set when a plan first needs it (a solver of all rows, built here before, served no request)
        self.library = block_functions(list(self.transcription.blocks), self.compiled)[1]
        self.build_time = time.perf_counter() - t
        qa, qad = ca.SX.sym("qa", 3), ca.SX.sym("qad", 3)
        jac = ca.jacobian(ca.vertcat(*kin.task_pose(model.params, qa, kin.CA)), qa)
        self._task_rates = ca.Function("task_rates", [qa, qad], [jac, ca.jtimes(jac @ qad, qa, qad)])

    # ------------------------------------------------------------------ API
    def ceiling(self, req: PlanRequest, model: Excavator | None = None) -> float:
        """Stability ceiling: u_s at rest in the end pose (and the start, when it starts at rest)."""
        m = model or self.model
        at_rest = req.x0 is None and req.initial_swing == 0 and req.initial_swing_rate == 0
        values = []
        for pose in [req.end_pose] + ([req.start_pose] if at_rest else []):
            q = m.equilibrium(m.inverse_kinematics(*pose))
            values.append(m.stability(q, np.zeros(6), np.zeros(6)))
        return float(min(values))

    def start_state(self, req: PlanRequest, model: Excavator | None = None) -> np.ndarray:
        """Start state (15,): the request's measured x0, or rest at the start pose with its swing."""
        if req.x0 is not None:
            return np.asarray(req.x0, dtype=float)
        m = model or self.model
        qa0 = m.inverse_kinematics(*req.start_pose)
        xp0 = initial_state(m, qa0, req.initial_swing, req.initial_swing_rate)
        return np.concatenate([req.start_pose, np.zeros(6), xp0])

    def plan(self, request, model: Excavator | None = None, previous: PlanResult | None = None,
             t0: float = 0.0) -> PlanResult:
        """Plan a motion for ``request`` (a PlanRequest or a problem) on ``model`` (default: the planner's).

        The payload mass, sling length, k and b are taken from ``model``; it must
        share the planner model's geometry. ``previous`` warm-starts the solve
        from a plan, from its time ``t0`` [s] on; without it, a request that the
        plan library covers (``plan_library``, see ``library``) starts from its
        solved neighbours, any other from the quintic.
        """
        if not isinstance(request, PlanRequest):
            model = model or request.model
            request = PlanRequest.from_problem(request)
        model = model or self.model
        self._check_geometry(model)
        if request.free_time and request.u_min is None:
            raise SwingfreeError("a free-time plan needs a stability floor: set u_min (CLI --u-min or [plan] u_min)")
        for pose, what in ((request.start_pose, "start"), (request.end_pose, "end")):
            try:
                model.inverse_kinematics(*pose)
            except SwingfreeError as exc:
                raise type(exc)(f"{what} pose: {exc}") from exc
        if request.scene is not None and len(request.scene.polygons) > self.transcription.slots:
            raise SwingfreeError(f"the request's scene has {len(request.scene.polygons)} convex pieces; this planner "
                                 f"has room for {self.transcription.slots}: build it with "
                                 f"PlannerSettings(scene_slots >= {len(request.scene.polygons)})")
        x0 = self.start_state(request, model)
        ceiling = self.ceiling(request, model)
        if request.u_min is not None and request.u_min > ceiling:
            return self._unreachable_floor(request, ceiling, t0, model)
        result = self._solve(request, model, x0, ceiling, previous, t0)
        if result.status is PlanStatus.RESIM_MISMATCH and self.settings.refine > 0:
            return self._refined(result, request, model, t0)
        return result

    def _refined(self, coarse: PlanResult, request, model, t0) -> PlanResult:
        """The plan re-solved on a 1.5x finer grid, warm-started from the coarse one (which disagreed with
        its re-simulation); the result lists the grids it was refined from."""
        st = self.settings
        finer = replace(st, transcription=replace(st.transcription, N=math.ceil(1.5 * st.transcription.N)),
                        refine=st.refine - 1)
        fine = planner_for(model, finer).plan(request, model=model, previous=coarse, t0=t0)
        return replace(fine, refined_from=(coarse.N, *fine.refined_from))

    def replan(self, previous: PlanResult, state, t_now: float, request: PlanRequest | None = None) -> PlanResult:
        """Re-plan from a measured ``state`` at time ``t_now`` [s] of ``previous``, to the same end.

        ``state`` is the 15-vector [p, p_d, p_dd, xp] (see ``state_from_joints``).
        The remaining duration is the previous plan's end time minus ``t_now``;
        the solve is warm-started from it. ``request`` replaces its request
        (e.g. a new floor); the planner keeps nothing between calls.
        """
        if previous is None:
            raise SwingfreeError("replan needs the plan it continues (previous); call plan() first")
        t_end = previous.t0 + previous.t_f
        if t_end - t_now <= 0.1:
            raise SwingfreeError(f"nothing left to re-plan: t_now = {t_now:.3f} s is within 0.1 s of the plan's "
                                 f"end {t_end:.3f} s or past it")
        state = np.asarray(state, dtype=float)
        req = PlanRequest(**{**vars(request or previous.request), "x0": tuple(state), "t_f": t_end - t_now,
                             "start_pose": tuple(state[:3])})
        model = previous.model if previous.model is not None else self.model
        return self.plan(req, model=model, previous=previous, t0=t_now)

    def state_from_joints(self, qa, qad, qadd, xp) -> np.ndarray:
        """Planner state (15,) from measured actuated joints (q, q_d, q_dd) and passive state xp (6,)."""
        qa, qad, qadd = (np.asarray(v, float) for v in (qa, qad, qadd))
        p = kin.task_pose(self.model.params, qa)
        j, jdq = (np.asarray(v) for v in self._task_rates(qa, qad))
        return np.concatenate([np.array(p, float), j @ qad, j @ qadd + jdq.ravel(), np.asarray(xp, float)])

    # ------------------------------------------------------------------ internals
    def nlp_inputs(self, req, model, x0, ceiling, previous=None, t0: float = 0.0) -> dict:
        """The NLP's bounds ``b`` (``Transcription.bounds``), parameters ``p``, the quintic's (or ``previous``'s)
        guess ``guess`` (nw,), the first guess ``w0`` (nw,) within the bounds and, when the plan library covers
        a cold request, the multipliers ``lam_x0``, ``lam_g0`` (all rows) to start from."""
        tr, lay = self.transcription, self.transcription.layout
        b = tr.bounds(req, self.settings.limits, x0, ceiling)
        waypoints = clear_waypoints(model, req) if req.scene is not None and previous is None else None
        guess = initial_guess(model, tr.collocation.tau, lay.n, req.t_f, x0, b["end"], previous, t0, waypoints)
        w_guess = lay.pack(**guess)
        pvec = tr.params.values(**dict(zip(SCENARIO_PARAMS, model.scenario_values)),
                                free_time=1.0 if req.free_time else 0.0, inv_n=1.0 / lay.n,
                                **constant_values(self.settings.weights, self.settings.limits),
                                sling_errors=tr.errors[1:], mass_errors=tr.mass_errors,
                                scene=self._scene_values(req))
        out = {"b": b, "p": pvec, "guess": w_guess, "w0": np.clip(w_guess, b["lbx"], b["ubx"])}
        if previous is None and waypoints is None and self.plan_library is not None:
            start = self.plan_library.start(req, model, self.library_key, w_guess, b["lbx"], b["ubx"])
            if start is not None:
                out.update(zip(("w0", "lam_x0", "lam_g0"), start))
        return out

    def _solve(self, req, model, x0, ceiling, previous, t0) -> PlanResult:
        tr, lay = self.transcription, self.transcription.layout
        inputs = self.nlp_inputs(req, model, x0, ceiling, previous, t0)
        b, pvec, w0 = inputs["b"], inputs["p"], inputs["w0"]
        keep = b["keep"]
        _check_bounds(b, keep)
        warm = {"lam_x0": inputs["lam_x0"], "lam_g0": inputs["lam_g0"][keep]} if "lam_x0" in inputs else {}
        solver = self._solver_for(keep, warm=bool(warm))
        t = time.perf_counter()
        sol = solver(x0=w0, lbx=b["lbx"], ubx=b["ubx"], lbg=b["lbg"][keep], ubg=b["ubg"][keep], p=pvec, **warm)
        stats = solver.stats()
        if warm and stats.get("return_status", "") not in SOLVED:  # the library's start failed: from the quintic
            solver, w0 = self._solver_for(keep), np.clip(inputs["guess"], b["lbx"], b["ubx"])
            sol = solver(x0=w0, lbx=b["lbx"], ubx=b["ubx"], lbg=b["lbg"][keep], ubg=b["ubg"][keep], p=pvec)
            stats = {**solver.stats(), "iter_count": stats.get("iter_count", 0) + solver.stats().get("iter_count", 0)}
        solve_time = time.perf_counter() - t
        ret = stats.get("return_status", "")
        check_return_status(ret, self.settings.solver.linear_solver)
        w = np.asarray(sol["x"]).ravel()
        fixed = b["lbx"] == b["ubx"]
        w[fixed] = b["lbx"][fixed]  # IPOPT may relax fixed bounds by ~1e-8; the start and end are exact
        g = np.zeros(keep.size)
        g[keep] = np.asarray(sol["g"]).ravel()
        lbg, ubg = np.where(keep, b["lbg"], -np.inf), np.where(keep, b["ubg"], np.inf)
        violation = np.maximum(lbg - g, 0) + np.maximum(g - ubg, 0)
        solution = lay.unpack(w)
        stats_ = SolverStats(ret, int(stats.get("iter_count", -1)), self.build_time, solve_time,
                             "compiled" if self.compiled else "interpreted")
        traj = PlanTrajectory(t0, solution["t_f"], solution["xs"], solution["us"], model.ik_rates)
        predicted = self._prediction(solution, model.scenario_values, violation, pvec)
        if ret in SOLVED:
            verdict = verify(traj, model, req, predicted.min_us_dyn, tr.errors[1:], self.settings.verification,
                             tr.mass_errors)
            verdict = verify_on_cylinders(verdict, traj, model, req, self.settings.limits.hydraulics,
                                          self.settings.verification, predicted.min_us_dyn)
            predicted = Prediction(**{**vars(predicted), "resim_min_us_gap": verdict.gap})
        else:
            bind = self._hydraulic_binding(b, w0, pvec, t0) or \
                binding(lay.row_kind, violation, tr.rows, tr.row_times(solution["t_f"], t0))
            verdict = classify_failure(ret, stats_.iterations, bind, tr.rows)
        return self._result(verdict, req, t0, solution, ceiling, predicted, stats_, model)

    def _hydraulic_binding(self, b, w0, pvec, t0) -> str | None:
        """For a failed solve with cylinder rows: solve once without them; if that motion exists, the cylinder
        row it breaks most binds (``rows.worst_hydraulic_row``). None otherwise."""
        tr = self.transcription
        hyd = [k for k, row in enumerate(tr.rows) if is_hydraulic(row)]
        if not hyd:
            return None
        keep = b["keep"] & ~np.isin(tr.layout.row_kind, hyd)
        solver = self._solver_for(keep)
        sol = solver(x0=w0, lbx=b["lbx"], ubx=b["ubx"], lbg=b["lbg"][keep], ubg=b["ubg"][keep], p=pvec)
        if solver.stats().get("return_status", "") not in SOLVED:
            return None
        solution = tr.layout.unpack(np.asarray(sol["x"]).ravel())
        xc, ac, uc = tr.collocation_states(solution)
        path = tr.point.map(xc.shape[0])(xc.T, ac.T, uc.T, tr.params.scenario(pvec),
                                         solution["z"], tr.params.constants(pvec), tr.params.scene(pvec))[1]
        h = solution["t_f"] / tr.layout.n
        times = t0 + (np.arange(tr.layout.n)[:, None] + tr.collocation.tau[None, 1:]).ravel() * h
        return worst_hydraulic_row(tr.rows, path, times, self.settings.limits)

    def _scene_values(self, req) -> np.ndarray:
        """The scene part of the NLP parameters: the faces of the request's polygons and the payload radius."""
        if not self.transcription.slots:
            return np.zeros(0)
        polygons = req.scene.polygons if req.scene is not None else ()
        faces = face_table(polygons, self.transcription.slots, FACES)
        return np.r_[faces.ravel(), req.payload_radius]

    def _prediction(self, solution, sp, violation, pvec) -> Prediction:
        """u_s and the swing at the collocation points, and the largest row violations."""
        tr = self.transcription
        xc, ac, uc = tr.collocation_states(solution)
        pts = tr.point.map(xc.shape[0])(xc.T, ac.T, uc.T, sp, solution["z"], tr.params.constants(pvec),
                                        tr.params.scene(pvec))
        dyn = tr.layout.row_kind < 0
        return Prediction(min_us_dyn=float(np.min(np.asarray(pts[4]))),
                          max_swing_deg=float(np.degrees(np.max(np.abs(np.asarray(pts[5]))))),
                          max_defect=float(np.max(violation[dyn])),
                          max_path_violation=float(np.max(violation[~dyn])))

    def _result(self, verdict: Verdict, req, t0, solution, ceiling, predicted, stats, model) -> PlanResult:
        return PlanResult(status=verdict.status, message=verdict.message, suggestion=verdict.suggestion,
                          binding=verdict.binding, request=req, t0=t0, t_f=solution["t_f"], xs=solution["xs"],
                          us=solution["us"], z=solution["z"], ceiling=ceiling, predicted=predicted, solver=stats,
                          ik_rates=model.ik_rates, model=model, resim=verdict.resim, resim_summary=verdict.summary,
                          robust=verdict.robust, clearance=verdict.clearance)

    def _unreachable_floor(self, req, ceiling, t0, model) -> PlanResult:
        n = self.transcription.layout.n
        verdict = Verdict(PlanStatus.INFEASIBLE,
                          f"the floor u_min = {req.u_min} is above the stability ceiling {ceiling:.4f} "
                          "(u_s at rest in the end pose): no motion can hold it",
                          f"lower u_min below {ceiling:.4f}, or choose an end pose closer to the machine", "stability")
        solution = {"t_f": req.t_f, "xs": np.zeros((n + 1, NX)), "us": np.zeros((n, NU)), "z": float("nan")}
        return self._result(verdict, req, t0, solution, ceiling, Prediction(), SolverStats(build_time=self.build_time),
                            model)

    def _check_geometry(self, model: Excavator):
        a, b = model.params, self.model.params
        diff = [k for k in a.names() if k not in SCENARIO_PARAMS and getattr(a, k) != getattr(b, k)]
        if diff:
            raise SwingfreeError(f"the planner was built for another machine geometry (differs in {diff}); "
                                 "build a Planner for this model")

    def _solver_for(self, keep: np.ndarray, warm: bool = False):
        """The IPOPT solver of the NLP whose constraint rows are ``keep``; built once per row set. ``warm``: one
        that starts from given multipliers too (``library.WARM_OPTIONS``; the settings' ``extra`` still win)."""
        key = (keep.tobytes(), warm)
        if key not in self._solvers:
            tr = self.transcription
            nlp, derivs, self.library = build_nlp(list(tr.blocks), tr.layout.nw, tr.params.size, keep,
                                                  compiled=self.compiled)
            options = {"print_time": False, "calc_lam_p": False, "no_nlp_grad": True,
                       # the bounds are checked in _check_bounds; CasADi's own check counts the fixed variables
                       # as equality constraints and warns "NLP is overconstrained" on every solve
                       "inputs_check": False, **self.settings.solver.ipopt_options(), **derivs}
            if warm:
                warm_options = {**WARM_OPTIONS, **dict(self.settings.solver.extra)}
                options.update({f"ipopt.{k}": v for k, v in warm_options.items()})
            self._solvers[key] = ca.nlpsol("swingfree_ocp", self.settings.solver.solver, nlp, options)
        return self._solvers[key]


def _check_bounds(b: dict, keep: np.ndarray) -> None:
    """Well-posed bounds (what CasADi's disabled input check would have asserted)."""
    bad_x = ~(b["lbx"] <= b["ubx"]) | (b["lbx"] == np.inf) | (b["ubx"] == -np.inf)
    bad_g = ~(b["lbg"][keep] <= b["ubg"][keep])
    if bad_x.any() or bad_g.any():
        raise SwingfreeError(f"ill-posed plan request: {int(bad_x.sum())} variable and {int(bad_g.sum())} row "
                             "bounds have lower > upper (check the poses, the floor and the duration bounds)")


@functools.lru_cache(maxsize=8)
def _planner_for(geometry: ExcavatorParams, settings: PlannerSettings) -> Planner:
    return Planner(Excavator.from_params(geometry), settings)


def _geometry(params: ExcavatorParams) -> ExcavatorParams:
    """``params`` with the paper's scenario parameters (payload, sling, supports): the machine's geometry."""
    return params.replace(**{k: getattr(ExcavatorParams.paper(), k) for k in SCENARIO_PARAMS})


def planner_for(model: Excavator, settings: PlannerSettings | None = None) -> Planner:
    """A planner for ``model``'s geometry, built once per geometry and settings in this process.

    Planners keep no state between plans, so sharing one is safe (within one thread:
    CasADi solvers are not thread-safe).
    """
    return _planner_for(_geometry(model.params), settings or PlannerSettings())
