"""A controller a machine's loop calls: it keeps the lift swing-free and tip-safe when the machine is not the model.

Design (measured in ``scripts/bench_control.py``, ``scripts/closed_loop_realism.py`` and ``swingfree closed-loop``):

1. **The plan.** At construction the planner makes the nominal plan on a grid whose
   intervals are whole numbers of control periods (``aligned_intervals``); it is the
   reference (``mpc.Reference``). On the nominal machine the controller only replays it.
2. **Measurements** (``Measurement``) are what a machine's sensors give: the base's
   pitch and pitch rate (IMU), the sling angle at the boom tip (with an unknown bias)
   and the three joint encoders, all at one rate and possibly late by a delay. The heave,
   its rate and the swing rate are not measured. A measurement that is not finite stops
   the controller: it brakes the arm to rest and holds (``failure``).
3. **Estimation** (``estimate.ParameterEstimator``): each period an extended Kalman
   filter on the passive state, the relative errors of the payload mass, sling length,
   tyre stiffness and damping, and the sensor's bias takes the measurement. It runs at
   the measurement's time; its state is carried forward to the present through the
   commands already executed (``forecast``).
4. **The arm's lag** (``actuators``): the joints are servos that lag their set-points;
   the controller identifies the lag online from the encoders and sends set-points led
   by it, so the joints follow the desired motion its model assumes.
5. **Tracking MPC** (``mpc.TrackingMPC``): one condensed QP per period (qpOASES via
   ``casadi.conic``) on the deviation from the plan, linearised about the rollout of
   the estimated machine, minimises the swing left after t_f, keeps u_s >= u_min and
   both supports loaded, and ends the task motion exactly at the plan's end. Its
   jerk corrections are piecewise constant on blocks of periods.
6. **The command** of a period is the task jerk (plan + correction) on a task state
   that continues the last one, so the desired joints are C2 across periods
   (piecewise-cubic task states through the exact IK). It takes effect one period
   after the update that made it, as in a real loop: the update at t_k decides the
   period [t_{k+1}, t_{k+2}].
7. **Last guard** (``_guard``): before a command leaves, the jerk is clipped to its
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
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field, replace

import numpy as np

from .. import kinematics as kin
from ..errors import SwingfreeError
from ..model import Excavator
from ..plan.ocp import planner_for
from ..plan.request import PlanRequest
from ..plan.settings import PlannerSettings
from ..plan.transcription import state_bounds
from .actuators import ArmModel, LagIdentifier, LagSettings
from .command import Command, brake_jerk, land_jerk, landed
from .estimate import EstimatorSettings, ParameterEstimator
from .hydrorows import with_rows
from .limiter import LimiterSettings, SafeManoeuvre, StabilityMonitor, period_margin
from .mpc import MPCSettings, Reference, TrackingMPC
from .stepmodel import StepModel, rest_state

#: periods over which a failed controller brakes the arm to rest
BRAKE_PERIODS = 6
LANDING = 20  #: periods after the plan's end in which a landing puts the commands at rest at its end pose


@dataclass(frozen=True)
class ControllerSettings:
    """Options of the closed loop (SI units)."""

    period: float = 0.05                 #: control period [s] (20 Hz)
    estimate: bool = True                #: estimate payload, sling and tyres online (False: trust the model)
    mpc: MPCSettings = field(default_factory=MPCSettings)              #: the tracking MPC
    estimator: EstimatorSettings = field(default_factory=EstimatorSettings)  #: the estimator's prior and noise
    lag: LagSettings = field(default_factory=LagSettings)              #: the joints' servo lag and its lead
    compiled: bool | None = None         #: compile the period model to C (None: if a compiler exists)
    limiter: LimiterSettings = field(default_factory=LimiterSettings)  #: the predictive stability limiter

    def __post_init__(self):
        if not (isinstance(self.period, (int, float)) and math.isfinite(self.period) and 1e-3 <= self.period <= 1.0):
            raise SwingfreeError(f"ControllerSettings.period = {self.period!r}: expected a period in [0.001, 1] s")
        for name, kind in (("mpc", MPCSettings), ("estimator", EstimatorSettings), ("lag", LagSettings),
                           ("limiter", LimiterSettings)):
            if not isinstance(getattr(self, name), kind):
                raise SwingfreeError(f"ControllerSettings.{name}: expected a {kind.__name__}")


@dataclass(frozen=True)
class Measurement:
    """What the machine's sensors report, sampled at time ``t`` [s]."""

    t: float            #: sample time [s] (it may lag the update's time by the sensors' delay)
    pitch: float        #: the base's pitch theta1 [rad] (IMU)
    pitch_rate: float   #: its rate [rad/s] (IMU)
    swing: float        #: the sling angle theta5 [rad] as the sensor at the boom tip reads it (bias included)
    joints: np.ndarray  #: theta2..4 [rad] (encoders), (3,)
    boom_torque: float | None = None  #: the boom's torque [N m] from its cylinders' pressure (None: no load sensor)

    @property
    def values(self) -> np.ndarray:
        """pitch, pitch rate, swing (3,): what the estimator takes."""
        return np.array([self.pitch, self.pitch_rate, self.swing], dtype=float)

    def problem(self) -> str | None:
        """None if every channel is a finite number, else what is wrong (one line)."""
        load = () if self.boom_torque is None else (self.boom_torque,)
        try:
            values = np.r_[self.t, self.values, np.asarray(self.joints, dtype=float).ravel(), load]
        except (TypeError, ValueError):
            return f"measurement at t = {self.t}: a channel is not a number"
        if values.size != 7 + len(load):
            return f"measurement at t = {self.t}: expected 3 joints, got {values.size - 4 - len(load)}"
        names = ("t", "pitch", "pitch_rate", "swing", "theta2", "theta3", "theta4", "boom_torque")
        bad = [n for n, v in zip(names, values) if not math.isfinite(v)]
        return f"measurement at t = {self.t}: not finite: {', '.join(bad)}" if bad else None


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
        The lift (its initial swing is the told one: the estimator's prior).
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
        self.step_model = with_rows(StepModel.build(model, h, s.compiled), model, self.limits.hydraulics, s.compiled)
        self.mpc = TrackingMPC(self.step_model, ref, model, s.mpc)
        self.theta_nominal = model.scenario_values.copy()
        self.estimator: ParameterEstimator | None = None
        self.lag = LagIdentifier(s.lag)
        self.du = np.zeros((ref.K, 3))
        self.commands = [Command(0.0, h, ref.zs[0, :9].copy(), ref.us[0].copy(), model.ik_rates,
                                 lead=self.lag.tau)]
        self.history = []    #: one dict per update: t, theta, sigma, bias, lag, status, slack, swing estimate
        self.guarded = 0     #: commands changed by the last guard
        self.failure: str | None = None  #: why the controller stopped (None: it runs)
        self._t_filter = None
        self._arm: ArmModel | None = None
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

    @property
    def bias(self) -> float:
        """The estimated bias of the sling-angle sensor [rad]."""
        return self.estimator.bias if self.estimator is not None else 0.0

    def update(self, measurement: Measurement) -> Command:
        """One control update at t_k = k h (k: the number of updates so far); returns the command of period k + 1."""
        t_start = time.perf_counter()
        h, k, ref = self.period, len(self.history), self.reference
        t_k = k * h
        if not measurement.t <= t_k + 1e-9:
            raise SwingfreeError(f"measurement from t = {measurement.t} s at the update of t = {t_k} s: "
                                 "a measurement cannot come from the future")
        if self.failure is None:
            self.failure = measurement.problem()
        finite, tracking = self.failure is None, float("nan")
        if finite:
            self.lag.observe(measurement.t, measurement.joints, self._setpoint_integral)
            tracking = self._tracking(measurement)
            xp_k = self._estimate(measurement, t_k, self.lag.on_track(tracking))
        else:
            xp_k = self._forecast_lost(t_k)
        z_k = self._z_k = np.r_[self.commands[k].task, xp_k]
        info = {"status": "hold", "slack": 0.0}
        if self.manoeuvre is not None:
            info = self.manoeuvre.solve(k, z_k, self.theta, self.commands[k].jerk, self._covariance)
        elif k < ref.K and finite:
            self.du, info = self.mpc.solve(k, z_k, self.du, self.theta, self._covariance)
        self._limiter_s = 0.0  # the limiter's wall time of this update (monitor, manoeuvre, the guard's floor)
        level = self._limit(k, info, finite, math.inf)
        command = self._next_command(k + 1)
        if self._guard_margin < 0 and self.manoeuvre is None:  # the guard found no command that holds the floor
            level = self._limit(k, info, finite, self._guard_margin, again=True)
            command = self._next_command(k + 1)
        self.commands.append(command)
        sig = self.estimator.sigma if self.estimator is not None else np.zeros(4)
        self.history.append({"t": t_k, "theta": self.theta.copy(), "sigma": sig, "bias": self.bias,
                             "lag": self.lag.tau, "status": info["status"],
                             "slack": info.get("slack", 0.0), "predicted_swing": info.get("predicted_swing"),
                             "xp": xp_k, "joint_error": tracking, "times": info.get("times"),
                             "iterations": info.get("iterations"), "relinearised": info.get("relinearised", False),
                             "ceiling": self.mpc.ceiling, "limiter": level,
                             "limiter_ms": self._limiter_s * 1e3, "wall": time.perf_counter() - t_start})
        return command

    @property
    def landed(self) -> bool:
        """The last command starts at rest at the end pose (the plan's, or the safe manoeuvre's hold pose): the
        motion has landed and the pose is held from there."""
        ref = self.manoeuvre.ref if self.manoeuvre is not None else self.reference
        return landed(self.commands[-1].task, ref.zs[-1, :9])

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
    def _command_at(self, t: float) -> Command:
        return self.commands[min(int(math.floor(t / self.period + 1e-9)), len(self.commands) - 1)]

    def _forecast_model(self, xp, t_a: float, t_b: float) -> np.ndarray:
        """The passive state (6,) at t_b from xp at t_a on the told machine (no filter yet)."""
        for task, jerk, dt in self._pieces(t_a, t_b):
            xp = np.asarray(self.step_model.step(np.r_[task, xp], jerk, self.theta_nominal, dt)).ravel()[9:]
        return xp

    def _pieces(self, t_a: float, t_b: float) -> list:
        """The arm's motion between t_a and t_b [s] as (task state (9,), jerk (3,), duration [s]) pieces.

        With no lag the arm is the desired chain (the commands' cubics, exactly). With a lag it is the
        servo's response to the set-points (``actuators.ArmModel``), in sub-pieces of ``ARM_SUBSTEP`` at most.
        """
        out = []
        arm = self._arm_model()
        for c, t, t_next in self._spans(t_a, t_b):
            if arm is None:
                p, v, a = c.task_at([t])
                out.append((np.r_[p[0], v[0], a[0]], c.jerk, t_next - t))
            else:
                out += arm.pieces(c, t, t_next)
        return out

    def _spans(self, t_a: float, t_b: float):
        """(command, t, t_next) over [t_a, t_b]: each executed command's share of it (the last runs on)."""
        t = t_a
        while t < t_b - 1e-12:
            c = self._command_at(t)
            t_next = min(c.t1, t_b) if c is not self.commands[-1] else t_b
            yield c, t, t_next
            t = t_next

    def _arm_model(self) -> ArmModel | None:
        """The arm's model for the identified lag (None: the arm is the desired chain)."""
        tau = self.lag.tau
        if tau < 1e-4:
            return None
        if self._arm is None or abs(self._arm.tau - tau) > 1e-3:
            self._arm = ArmModel(tau, self.commands[0].task[0:3])
            for c in self.commands[:-1]:  # its positions at the commands' starts, in order
                self._arm.state(c, c.t0)
        return self._arm

    def _arm_at(self, t: float) -> np.ndarray:
        """The arm's task state (9,) at t [s]."""
        arm = self._arm_model()
        c = self._command_at(t)
        if arm is None:
            p, v, a = c.task_at([t])
            return np.r_[p[0], v[0], a[0]]
        return arm.state(c, t)[:9]

    def _tracking(self, m: Measurement) -> float:
        """The largest joint's distance [rad] between the encoders and where the model puts the arm."""
        x = self._arm_at(m.t)
        q = np.asarray(self.model.ik_rates(x[0:3], x[3:6], x[6:9])[0]).ravel()
        return float(np.max(np.abs(np.asarray(m.joints, float) - q)))

    def _setpoint_integral(self, t_a: float, t_b: float) -> np.ndarray:
        """Integral of the set-points sent over [t_a, t_b] (3,) [rad s]."""
        return sum((c.setpoint_integral(t, t_next) for c, t, t_next in self._spans(t_a, t_b)), np.zeros(3))

    def _start_estimator(self, m: Measurement) -> None:
        """The filter's prior from the first measurement and the told machine and lift."""
        s = self.settings
        est = s.estimator
        if not s.estimate:  # the parameters are trusted: no room for them to move
            est = replace(est, sigma_mass=1e-9, sigma_sling=1e-9, sigma_stiffness=1e-9, sigma_damping=1e-9,
                          drift=1e-12)
        heave = rest_state(self.model, m.joints, self.theta_nominal)[2]
        xp0 = np.array([m.pitch, m.swing, heave, m.pitch_rate, self.request.initial_swing_rate, 0.0])
        self.estimator = ParameterEstimator(self.step_model, self.theta_nominal, xp0, est)
        self._t_filter = m.t

    def _estimate(self, m: Measurement, t_k: float, learn: bool = True) -> np.ndarray:
        """The passive state at t_k from the measurement (filtered, delay compensated); ``learn``: the
        parameters and the bias may move."""
        if self.estimator is None:
            self._start_estimator(m)
        else:
            if m.t > self._t_filter:
                self.estimator.predict(self._pieces(self._t_filter, m.t))
                self._t_filter = m.t
            self.estimator.update(m.values, learn)
            if m.boom_torque is not None:
                self.estimator.update_load(m.boom_torque, self._arm_at(m.t), learn)
        return self.estimator.forecast(self._pieces(self._t_filter, t_k))

    def _next_command(self, j: int) -> Command:
        """The command of period j, from the task state where period j - 1 ends (the plan's, or the safe
        manoeuvre's after a stop)."""
        h, m = self.period, self.manoeuvre
        ref, du, jl = (self.reference, self.du, j) if m is None else (m.ref, m.du, j - m.k0)
        x0 = self.commands[j - 1].end_task
        self._guard_margin = math.inf
        if self.failure is not None and m is None:  # no limiter to take over: brake to rest and hold
            u, guarded = brake_jerk(x0, h, BRAKE_PERIODS, ref.ulo, ref.uhi), False
        elif jl < ref.K:
            u, guarded, self._guard_margin = _guard(x0, ref.us[jl], du[jl], ref, h, self.model, self.limits,
                                                    self._floor_margin(j))
            du[jl] = u - ref.us[jl]
        else:
            u, guarded = land_jerk(x0, ref.zs[-1, :9], h, ref.ulo, ref.uhi, ref.K + LANDING - jl), False
        self.guarded += int(guarded)
        lead = self.commands[j - 1].end_lead
        most = self.settings.lag.lead_rate * h  # the lead follows the identified lag at a bounded rate
        step = float(np.clip(self.lag.tau - lead, -most, most))
        return Command(j * h, (j + 1) * h, x0, u, self.model.ik_rates, guarded, lead, step / h)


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
