"""A controller a machine's loop calls: it keeps the lift swing-free and tip-safe when the machine is not the model.

Design (measured in ``scripts/bench_control.py`` and ``swingfree closed-loop``):

1. **The plan.** At construction the planner makes the nominal plan on a grid whose
   intervals are whole numbers of control periods (``aligned_intervals``); it is the
   reference (``mpc.Reference``). On the nominal machine the controller only replays it.
2. **Estimation** (``estimate.ParameterEstimator``): each period an extended Kalman
   filter on the passive state and the relative errors of the payload mass, sling
   length, tyre stiffness and damping takes the measurement (base IMU theta1, s;
   sling-angle sensor theta5; their rates). Measurements may be late by a delay:
   the filter runs at the measurement's time and its state is carried forward to
   the present through the commands already executed (``forecast``).
3. **Tracking MPC** (``mpc.TrackingMPC``): one condensed QP per period (qpOASES via
   ``casadi.conic``) on the deviation from the plan, linearised about the rollout of
   the estimated machine, minimises the swing left after t_f, keeps u_s >= u_min and
   both supports loaded, and ends the task motion exactly at the plan's end. Its
   jerk corrections are piecewise constant on blocks of periods.
4. **The command** of a period is the task jerk (plan + correction) on a task state
   that continues the last one, so the commanded joints are C2 across periods
   (piecewise-cubic task states through the exact IK). It takes effect one period
   after the update that made it, as in a real loop: the update at t_k decides the
   period [t_{k+1}, t_{k+2}].
5. **Last guard** (``_guard``): before a command leaves, the jerk is clipped to its
   limits and, if the period would break a joint-speed, task-rate, task-acceleration
   or pose bound, the correction is halved (then dropped, then the safest candidate
   is taken); every such change is counted in ``Controller.guarded``. It also predicts u_s and the support
   forces over the period on the estimated machine (``limiter.period_margin``) and takes a candidate that holds
   the floor; if none does, the command stays the MPC's and the limiter stops.
6. **The stability limiter** (``limiter``): after the MPC, ``StabilityMonitor.assess`` sets the level (ok, warn,
   stop) from the MPC's prediction, the end pose's ceiling and their lower bounds; on a stop a
   ``SafeManoeuvre`` (brake, back along the path to the nearest safe pose, held) replaces the plan
   (``Controller.aborted``, ``Controller.limiter_report()``).

After t_f the controller holds the end pose (any remaining task deviation is
removed by a three-period dead-beat landing, exact for the triple integrator).

Why not re-plan by the full NLP in the loop: a warm re-plan takes 0.4-0.5 s on this
machine, beyond the 200 ms worst case of one update; the MPC's re-linearisation
about the estimated machine is one real-time SQP iteration of the same problem per
period instead.

Measured (2-core machine, 20 Hz; ``scripts/closed_loop_sweep.py``,
``scripts/bench_control.py``): on the 12 corners of payload and sling +-15 %,
stiffness +-30 %, damping -50 %, gusts +-8 deg/s, 0.1 deg noise and 50 ms delay
whose end pose can hold the floor, 0.0001-0.018 deg of residual swing (the
open-loop plan 1.4-9.9 deg), min u_s >= u_min + 0.038, no lift-off; updates
9.5-12.7 ms median, 56-69 ms worst in the bench.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import casadi as ca
import numpy as np

from .. import kinematics as kin
from ..errors import SwingfreeError
from ..model import Excavator
from ..plan.ocp import planner_for
from ..plan.request import PlanRequest
from ..plan.settings import PlannerSettings
from ..plan.transcription import state_bounds
from .estimate import EstimatorSettings, ParameterEstimator
from .limiter import LimiterSettings, SafeManoeuvre, StabilityMonitor, period_margin
from .mpc import MPCSettings, Reference, TrackingMPC
from .stepmodel import StepModel


@dataclass(frozen=True)
class ControllerSettings:
    """Options of the closed loop (SI units)."""

    period: float = 0.05                 #: control period [s] (20 Hz)
    estimate: bool = True                #: estimate payload, sling and tyres online (False: trust the model)
    mpc: MPCSettings = field(default_factory=MPCSettings)              #: the tracking MPC
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)  #: the estimator's prior and noise
    compiled: bool | None = None         #: compile the period model to C (None: if a compiler exists)
    limiter: LimiterSettings = field(default_factory=LimiterSettings)  #: the predictive stability limiter

    def __post_init__(self):
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period) and 1e-3 <= self.period <= 1.0):
            raise SwingfreeError(f"ControllerSettings.period = {self.period!r}: expected a period in [0.001, 1] s")
        for name, kind in (("mpc", MPCSettings), ("estimator", EstimatorSettings), ("limiter", LimiterSettings)):
            if not isinstance(getattr(self, name), kind):
                raise SwingfreeError(f"ControllerSettings.{name}: expected a {kind.__name__}")


@dataclass(frozen=True)
class Measurement:
    """What the machine's sensors report, sampled at time ``t`` [s]."""

    t: float            #: sample time [s] (it may lag the update's time by the sensors' delay)
    xp: np.ndarray      #: theta1 [rad], theta5 [rad], s [m] and their rates, (6,)
    qa: np.ndarray | None = None  #: actuated joints theta2..4 [rad]: recorded (their tracking error in ``history``);
    #: the model's actuated joints follow the set-points exactly, so the controller plans from its own commands


@dataclass(frozen=True)
class Command:
    """The set-points of one period: constant task jerk from a task state; joints through the IK."""

    t0: float             #: start of the period [s]
    t1: float             #: end [s]
    task: np.ndarray      #: task state (p, p_d, p_dd) at t0 (9,)
    jerk: np.ndarray      #: task jerk (3,) [m/s^3, m/s^3, rad/s^3]
    ik_rates: object = field(repr=False)  #: the model's IK (pose, rate, acc) -> joints
    guarded: bool = False  #: the last guard changed it

    def task_at(self, ts) -> tuple:
        """Task pose, rate and acceleration, each (N, 3), at times ``ts`` within the period."""
        s = (np.atleast_1d(np.asarray(ts, float)) - self.t0)[:, None]
        x, u = self.task, self.jerk
        return (x[0:3] + x[3:6] * s + x[6:9] * s**2 / 2 + u * s**3 / 6, x[3:6] + x[6:9] * s + u * s**2 / 2,
                x[6:9] + u * s)

    def sample(self, ts) -> tuple:
        """Joint set-points (q, q_d, q_dd), each (N, 3) [rad, rad/s, rad/s^2], at times ``ts``."""
        p, v, a = self.task_at(ts)
        return tuple(np.asarray(o, float).T for o in self.ik_rates(p.T, v.T, a.T))

    # a trajectory the simulator accepts (one period)
    @property
    def t_motion(self) -> float:
        return self.t1

    @property
    def breakpoints(self) -> tuple:
        return (self.t0, self.t1)

    def evaluate(self, ts) -> tuple:
        return self.sample(ts)

    def symbolic(self, t):
        """The period's joints as CasADi expressions of ``t`` (the simulator compiles them)."""
        s = t - self.t0
        x, u = ca.DM(self.task), ca.DM(self.jerk)
        p = x[0:3] + x[3:6] * s + x[6:9] * s**2 / 2 + u * s**3 / 6
        v = x[3:6] + x[6:9] * s + u * s**2 / 2
        return tuple(self.ik_rates(p, v, x[6:9] + u * s))

    @property
    def end_task(self) -> np.ndarray:
        """Task state at t1 (9,): where the next period starts."""
        return np.hstack([c[0] for c in self.task_at([self.t1])])


def aligned_intervals(t_f: float, period: float, target: int) -> int:
    """Planner intervals N near ``target`` for a plan of ``t_f`` [s] whose interval is whole periods [s]."""
    K = t_f / period
    if abs(K - round(K)) > 1e-6 * max(K, 1.0) or round(K) < 3:
        raise SwingfreeError(f"the motion's duration {t_f} s is not a whole number (>= 3) of control periods of "
                             f"{period} s: choose [sensors] rate_hz so that duration * rate_hz is whole")
    K = int(round(K))
    options = [K // m for m in range(1, K + 1) if K % m == 0 and 2 <= K // m <= 2000]
    return min(options, key=lambda n: (abs(n - target), -n))


def reference_from_plan(plan, period: float, limits) -> Reference:
    """The plan on the control grid (its node states, its re-simulated passive motion, its jerk per period)."""
    K = int(round(plan.t_f / period))
    ts = plan.t0 + np.arange(K + 1) * period
    p, v, a = plan.task(ts)
    sim = plan.resim
    cols = [np.interp(ts, sim.ts, c) for c in (sim.q[:, 0], sim.q[:, 4], sim.q[:, 5], sim.qd[:, 0], sim.qd[:, 4],
                                                 sim.qd[:, 5])]
    zs = np.hstack([p, v, a, np.column_stack(cols)])
    per = int(round(plan.t_f / plan.N / period))
    us = np.repeat(np.asarray(plan.us), per, axis=0)
    lo, hi, ulo, uhi, _ = state_bounds(plan.request, limits)
    free = tuple(i for i in range(3) if lo[i] != hi[i])
    u_min = plan.request.u_min if plan.request.u_min is not None else 1.0
    return Reference(period, zs, us, lo[:9], hi[:9], ulo, uhi, free, float(u_min), limits.joint_speed)


class Controller:
    """Closed-loop control of one lift (see the module docstring).

    Parameters
    ----------
    model : Excavator
        The nominal machine: what the controller is told (payload, sling, tyres).
    request : PlanRequest
        The lift.
    settings : ControllerSettings
    planner_settings : PlannerSettings
        For the nominal plan; its grid is replaced by one aligned with the period.
    plan : PlanResult, optional
        A nominal plan already made on an aligned grid (else it is planned here).
    """

    def __init__(self, model: Excavator, request: PlanRequest, settings: ControllerSettings | None = None,
                 planner_settings: PlannerSettings | None = None, plan=None):
        self.model, self.request = model, request
        self.settings = s = settings or ControllerSettings()
        h = s.period
        ps = planner_settings or PlannerSettings()
        if plan is None:
            n = aligned_intervals(request.t_f, h, ps.transcription.N)
            ps = replace(ps, transcription=replace(ps.transcription, N=n))
            plan = planner_for(model, ps).plan(request, model=model)
            if not plan.success:
                raise SwingfreeError(f"the nominal plan failed ({plan.status.value}): {plan.message}; "
                                     f"suggestion: {plan.suggestion}")
        self.plan_settings = ps  #: the planner settings of the nominal plan (its grid aligned with the period)
        self.limits = ps.limits
        self.plan = plan
        self.reference = ref = reference_from_plan(plan, h, self.limits)
        self.step_model = StepModel.build(model, h, s.compiled)
        self.mpc = TrackingMPC(self.step_model, ref, model, s.mpc)
        self.theta_nominal = model.scenario_values.copy()
        self.estimator: ParameterEstimator | None = None
        self.du = np.zeros((ref.K, 3))
        self.commands = [Command(0.0, h, ref.zs[0, :9].copy(), ref.us[0].copy(), model.ik_rates)]
        self.history = []    #: one dict per update: t, theta, sigma, status, slack, swing estimate
        self.guarded = 0     #: commands changed by the last guard
        self._t_filter = None
        self.limiter = StabilityMonitor(model, self.step_model, ref.u_min, s.limiter)  #: the stability limiter
        self.manoeuvre: SafeManoeuvre | None = None  #: the safe manoeuvre once the limiter stopped the lift
        self._z_k, self._guard_margin, self._limiter_s = None, math.inf, 0.0

    # ------------------------------------------------------------------ the loop
    @property
    def period(self) -> float:
        return self.settings.period

    @property
    def first_command(self) -> Command:
        """The command of the first period [0, h] (the plan's; it exists before any measurement)."""
        return self.commands[0]

    @property
    def theta(self) -> np.ndarray:
        """The current estimate of (m5 [kg], L6x [m], k [N/m], b [Ns/m])."""
        return self.estimator.theta if (self.estimator is not None and self.settings.estimate) else self.theta_nominal

    def update(self, measurement: Measurement) -> Command:
        """One control update at t_k = k h (k: the number of updates so far); returns the command of period k + 1."""
        t_start = time.perf_counter()
        h, k, ref = self.period, len(self.history), self.reference
        t_k = k * h
        if not measurement.t <= t_k + 1e-9:
            raise SwingfreeError(f"measurement from t = {measurement.t} s at the update of t = {t_k} s: "
                                 "a measurement cannot come from the future")
        finite = bool(np.all(np.isfinite(np.asarray(measurement.xp, float))))
        xp_k = self._estimate(measurement, t_k) if finite else self._forecast_lost(t_k)
        tracking = float("nan")
        if measurement.qa is not None:
            tracking = float(np.max(np.abs(np.asarray(measurement.qa, float)
                                           - self._commanded_joints(measurement.t))))
        z_k = self._z_k = np.r_[self.commands[k].task, xp_k]
        info = {"status": "hold", "slack": 0.0}
        if self.manoeuvre is not None:
            info = self.manoeuvre.solve(k, z_k, self.theta, self.commands[k].jerk, self._covariance)
        elif k < ref.K:
            self.du, info = self.mpc.solve(k, z_k, self.du, self.theta)
        self._limiter_s = 0.0  # the limiter's wall time of this update (monitor, manoeuvre, the guard's floor)
        level = self._limit(k, info, finite, math.inf)
        command = self._next_command(k + 1)
        if self._guard_margin < 0 and self.manoeuvre is None:  # the guard found no command that holds the floor
            level = self._limit(k, info, finite, self._guard_margin, again=True)
            command = self._next_command(k + 1)
        self.commands.append(command)
        sig = self.estimator.sigma if self.estimator is not None else np.zeros(4)
        self.history.append({"t": t_k, "theta": self.theta.copy(), "sigma": sig, "status": info["status"],
                             "slack": info.get("slack", 0.0), "predicted_swing": info.get("predicted_swing"),
                             "xp": xp_k, "joint_error": tracking, "times": info.get("times"),
                             "iterations": info.get("iterations"), "relinearised": info.get("relinearised", False),
                             "ceiling": self.mpc.ceiling, "limiter": level,
                             "limiter_ms": self._limiter_s * 1e3, "wall": time.perf_counter() - t_start})
        return command

    @property
    def aborted(self) -> bool:
        """The limiter stopped the lift and the safe manoeuvre replaced the plan."""
        return self.manoeuvre is not None

    def limiter_report(self) -> dict:
        """summary.json's ``limiter``: levels, first warn and stop times [s], reason, warn count, the manoeuvre."""
        out = self.limiter.report()
        out["aborted"] = self.aborted
        out["manoeuvre"] = self.manoeuvre.report() if self.manoeuvre is not None else None
        out["soft_qps"] = self.mpc.soft + (self.manoeuvre.mpc.soft if self.manoeuvre is not None else 0)
        return out

    @property
    def _covariance(self):
        """The covariance of the relative parameter errors (4, 4), or None when nothing is estimated."""
        return self.estimator.theta_covariance if (self.estimator is not None and self.settings.estimate) else None

    def _limit(self, k: int, info: dict, finite: bool, guard_margin: float, again: bool = False) -> str:
        """The limiter's hook after the MPC: assess, and on a stop put the safe manoeuvre in the plan's place."""
        t0 = time.perf_counter()
        mpc = self.manoeuvre.mpc if self.manoeuvre is not None else self.mpc
        end = mpc.ref.zs[-1, 0:3]
        cov = self._covariance
        if again:
            self.limiter.assessments.pop()  # the update's assessment is replaced by the one with the guard's verdict
        a = self.limiter.assess(k * self.period, mpc.prediction, end, self.theta, cov, qp_status=info["status"],
                                sensor_ok=finite, guard_margin=guard_margin)
        if a.level == "stop" and self.manoeuvre is None and self.settings.limiter.act:
            self.manoeuvre = SafeManoeuvre.plan(k, self._z_k, self.commands[k].jerk, self.theta, cov, self.reference,
                                                self.limiter, self.settings.mpc, self.model, self.settings.limiter)
            self.manoeuvre.solve(k, self._z_k, self.theta, self.commands[k].jerk, cov)
        self._limiter_s += time.perf_counter() - t0
        return a.level

    def _floor_margin(self, j: int):
        """The guard's check of period j's jerk: the predicted margin to the floor (None: no check)."""
        lim = self.settings.limiter
        if not lim.guard or self._z_k is None or j > len(self.commands) or (j - 1) * self.period < lim.grace - 1e-9:
            return None
        h, theta = self.period, self.theta
        c = self.commands[j - 1]
        z_j = np.asarray(self.step_model.step(np.r_[c.task, self._z_k[9:]], c.jerk, theta, h)).ravel()
        weight = max(theta[0] * self.model.params.g, 1.0)
        floor = self.settings.limiter.tyre_floor
        def margin(u):
            t0 = time.perf_counter()
            out = period_margin(self.step_model, z_j, u, theta, self.reference.u_min, floor, weight, h)
            self._limiter_s += time.perf_counter() - t0
            return out
        return margin

    def _forecast_lost(self, t_k: float) -> np.ndarray:
        """The passive state at t_k without a usable measurement: the filter's (or the model's) forecast."""
        if self.estimator is not None and self.settings.estimate:
            return self.estimator.forecast(self._pieces(self._t_filter, t_k))
        if self._z_k is None:
            return self.reference.zs[0, 9:].copy()
        k = len(self.history)
        return self._forecast_model(self._z_k[9:], (k - 1) * self.period, t_k)

    # ------------------------------------------------------------------ internals
    def _pieces(self, t_a: float, t_b: float) -> list:
        """The executed commands between t_a and t_b as (task state, jerk, duration) pieces."""
        h, out, t = self.period, [], t_a
        while t < t_b - 1e-12:
            j = min(int(math.floor(t / h + 1e-9)), len(self.commands) - 1)
            c = self.commands[j]
            t_next = min(c.t1, t_b) if j < len(self.commands) - 1 else t_b
            p, v, a = c.task_at([t])
            out.append((np.r_[p[0], v[0], a[0]], c.jerk, t_next - t))
            t = t_next
        return out

    def _commanded_joints(self, t: float) -> np.ndarray:
        j = min(int(math.floor(t / self.period + 1e-9)), len(self.commands) - 1)
        return self.commands[j].sample([t])[0][0]

    def _estimate(self, m: Measurement, t_k: float) -> np.ndarray:
        """The passive state at t_k from the measurement (filtered, delay compensated)."""
        xp = np.asarray(m.xp, dtype=float)
        if not self.settings.estimate:
            return xp if m.t >= t_k - 1e-12 else self._forecast_model(xp, m.t, t_k)
        if self.estimator is None:
            self.estimator = ParameterEstimator(self.step_model, self.theta_nominal, xp, self.settings.estimator)
            self._t_filter = m.t
        else:
            if m.t > self._t_filter:
                self.estimator.predict(self._pieces(self._t_filter, m.t))
                self._t_filter = m.t
            self.estimator.update(xp)
        return self.estimator.forecast(self._pieces(self._t_filter, t_k))

    def _forecast_model(self, xp, t_a, t_b):
        for task, jerk, dt in self._pieces(t_a, t_b):
            xp = np.asarray(self.step_model.step(np.r_[task, xp], jerk, self.theta_nominal, dt)).ravel()[9:]
        return xp

    def _next_command(self, j: int) -> Command:
        """The command of period j, from the task state where period j - 1 ends (the plan's, or the safe
        manoeuvre's after a stop)."""
        h, m = self.period, self.manoeuvre
        ref, du, jl = (self.reference, self.du, j) if m is None else (m.ref, m.du, j - m.k0)
        x0 = self.commands[j - 1].end_task
        self._guard_margin = math.inf
        if jl < ref.K:
            u, guarded, self._guard_margin = _guard(x0, ref.us[jl], du[jl], ref, h, self.model, self.limits,
                                                    self._floor_margin(j))
            du[jl] = u - ref.us[jl]
        else:
            u, guarded = _land(x0, ref.zs[-1, :9], ref.K + 3 - jl, h), False
        self.guarded += int(guarded)
        return Command(j * h, (j + 1) * h, x0, u, self.model.ik_rates, guarded)


def _land(x0, end, steps_left: int, h: float) -> np.ndarray:
    """Jerk of the next period of a dead-beat landing: constant-jerk periods that put the task state exactly
    at ``end`` (9,) at rest after three periods (exact for the triple integrator); zero once it is there."""
    dev = np.asarray(x0, float) - end
    if steps_left < 1 or np.max(np.abs(dev)) < 1e-12:
        return np.zeros(3)
    n = min(3, steps_left)
    phi = np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    gamma = np.array([h**3 / 6, h * h / 2, h])
    M = np.column_stack([np.linalg.matrix_power(phi, n - 1 - i) @ gamma for i in range(n)])
    free = np.linalg.matrix_power(phi, n) @ np.vstack([dev[0:3], dev[3:6], dev[6:9]])  # (3 derivatives, 3 coords)
    return np.linalg.lstsq(M, -free, rcond=None)[0][0]


def _period_violation(x0, u, ref: Reference, h: float, model: Excavator, limits) -> float:
    """How far a period with jerk u from task state x0 breaks the limits (0: within them), relative."""
    s = np.array([0.0, 0.5, 1.0])[:, None] * h
    p = x0[0:3] + x0[3:6] * s + x0[6:9] * s**2 / 2 + u * s**3 / 6
    v = x0[3:6] + x0[6:9] * s + u * s**2 / 2
    a = x0[6:9] + u * s
    x = np.hstack([p, v, a])
    span = np.where(np.isfinite(ref.hi - ref.lo) & (ref.hi > ref.lo), ref.hi - ref.lo, 1.0)
    out = float(np.max(np.maximum(ref.lo - x, 0) / span) + np.max(np.maximum(x - ref.hi, 0) / span))
    gx = p[:, 0] - model.params.L4x * np.cos(p[:, 2]) - model.params.L1x
    gy = p[:, 1] - model.params.L4x * np.sin(p[:, 2]) - model.params.L1y
    lo_r, hi_r = kin.reach(model.params)
    d = np.hypot(gx, gy)
    out += float(np.max(np.maximum(lo_r + limits.reach_margin - d, 0) + np.maximum(d - hi_r + limits.reach_margin, 0)))
    if out > 0:  # outside the workspace the IK has no answer
        return out
    qad = np.asarray(model.ik_rates(p.T, v.T, a.T)[1])
    return float(np.max(np.maximum(np.abs(qad) - limits.joint_speed, 0)) / limits.joint_speed)


def _guard(x0, u_plan, correction, ref: Reference, h: float, model: Excavator, limits, floor=None) -> tuple:
    """The jerk actually commanded: the plan's plus the correction, clipped to the jerk limits; the correction
    halved, then dropped, if the period would break a limit or (``floor``: jerk -> predicted margin of u_s and
    the support forces to their floor over the period) the floor; if none holds both, the first within the
    limits (else the least violating), as without the floor: the MPC plans ahead, a greedy step would not.
    Returns (jerk, whether the guard changed or refused it, the largest floor margin of the candidates: < 0 when
    none holds the floor, inf when not checked)."""
    wanted = u_plan + correction
    candidates = [np.clip(u_plan + f * correction, ref.ulo, ref.uhi) for f in (1.0, 0.5, 0.0)]
    violations, margins = [], []
    for i, c in enumerate(candidates):
        v = _period_violation(x0, c, ref, h, model, limits)
        margin = math.inf if floor is None else floor(c)
        if v <= 1e-6 and margin >= 0:  # the plan itself sits on some bounds to the solver's tolerance
            return c, bool(i > 0 or np.max(np.abs(c - wanted)) > 1e-12), margin
        violations.append(v)
        margins.append(margin)
    within = [i for i, v in enumerate(violations) if v <= 1e-6]
    best = within[0] if within else int(np.argmin(violations))
    c = candidates[best]
    return c, True, float(max(margins))  # changed, or refused for the floor (the limiter then stops)
