"""The predictive stability limiter: the loop stops a lift before it tips, and says why.

Every control update (``StabilityMonitor.assess``) it predicts, on the estimated
machine, the smallest u_s^dyn over the rest of the motion (the tracking MPC's
prediction after its QP: ``mpc.Prediction``), the end pose's ceiling (u_s at rest
there, ``ceiling``) and the smallest support force, each as an estimate and as a
lower bound at ``confidence`` standard deviations of the parameter errors
(first order: the sensitivities of the rollout to theta by the period model's
Jacobians, of the ceiling by differences of the rest state; the covariance is the
estimator's). The levels:

- ``warn``: a lower bound within ``warn_margin`` of u_min (reported; the lift goes on);
- ``stop``: the *estimate* of the predicted minimum below u_min + ``stop_margin`` or
  of the ceiling below u_min + ``ceiling_margin``, a support's predicted force at ``tyre_floor``, or the
  MPC unable to keep its hard tip constraints (status ``soft``), each for
  ``persistence`` seconds on end (a single update's excursion is no reason to
  abort); or at once: a sensor failure (a
  measurement that is not finite) or the last guard finding no command whose
  predicted u_s and support forces hold the floor.

Grace: the predictions are judged only from ``grace`` seconds on (the guard's floor
too). At the start the estimator holds the told parameters while the measured
base already sits in the true machine's equilibrium (heavier payload, softer
tyres): the model then predicts a violent rebound of the base (u_s^dyn 0.82 and a
support force of -13 kN in the first update of Fig. 7 on 15 % more payload) that
is gone after the parameter estimates converge (0.25 s, measured in ``history``).

On a stop the controller abandons the plan for a ``SafeManoeuvre`` planned from the
current state on the estimated machine: the nearest pose behind it on the planned
path (back towards the start, where the lift was safe) whose ceiling's lower bound
holds u_min + ``hold_margin``, reached at rest in ``manoeuvre_duration`` seconds: a
dead-beat brake, then the minimum-jerk move of the task's triple integrator. Braking a
lowering payload loads the machine, so the brake is chosen from a family
(``BRAKE_SCALES``: its jerk from 90 % down to 15 % of the limit): the hardest whose
predicted margin to tipping (u_s - 1, a tyre's load) over the move and the hold after it
(``rollout_margin``, on the period model of the estimated machine) is ``BRAKE_MARGIN``,
else the one of the largest margin (a gentler brake travels further on). It
is tracked by a tracking MPC of its own (the same QP: residual swing after the move
minimised, the tip constraints hard, on their lower bounds at ``confidence`` where it can
be and else on the estimate), then held. Planning it costs one small QP build, one root
solve per candidate pose and up to five brakes and rollouts, within one period's budget
(measured: the manoeuvre's ``plan_ms``).
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from ..errors import SwingfreeError
from .linear import safety_sensitivities, sigma
from .mpc import MPCSettings, Prediction, Reference, TrackingMPC
from .stepmodel import NTH, StepModel, rest_state

LEVELS = ("ok", "warn", "stop")
BRAKE_SCALES = (0.9, 0.6, 0.4, 0.25, 0.15)  #: the safe manoeuvre's brakes: jerk as a fraction of its limit
BRAKE_MARGIN = 0.02  #: the hardest brake whose predicted tipping margin (u_s - 1; N / payload weight) is this


@dataclass(frozen=True)
class LimiterSettings:
    """Levels, margins and the safe manoeuvre of the stability limiter (u_s margins dimensionless)."""

    act: bool = True                  #: execute the safe manoeuvre on a stop (False: monitor and report only)
    confidence: float = 3.0           #: lower bounds at this many standard deviations of the parameter errors
    warn_margin: float = 0.05         #: warn when a lower bound of u_s comes within this of u_min
    stop_margin: float = 0.005        #: stop when an estimate of the predicted minimum falls below u_min + this
    ceiling_margin: float = 0.025     #: ... or of the end pose's ceiling below u_min + this (a real machine whose
    #: ceiling held u_min by 0.015-0.018 lifted a tyre in its last second: its base rocks more than the model says)
    tyre_floor: float = 0.0           #: stop when a support's predicted normal force reaches this [N]
    grace: float = 0.5                #: the predictions are judged (warn, stop, the guard's floor) from this time
    #: on [s]: before, the estimates are still converging from the told values (a sensor failure stops at once)
    settled: float = 0.03             #: ... or from ``settled_grace`` on once the payload mass's relative standard
    settled_grace: float = 0.25       #: deviation is below ``settled`` (a load sensor gives that in 0.25 s) [s]
    persistence: float = 0.25         #: an estimate's stop condition must hold this long [s] (sensor/guard: at once)
    hold_margin: float = 0.02         #: the hold pose's ceiling (lower bound) holds u_min + this
    manoeuvre_duration: float = 6.0   #: duration of the move to the hold pose [s] (lengthened if the jerk needs it;
    #: in 4 s a +25 % payload on soft tyres bounced on its elastic sling until it went slack and a tyre lifted)
    settle_swing: float = 0.002       #: at the hold pose a swing amplitude above this [rad] gets a new move there
    settle_duration: float = 4.5      #: ... of this duration [s] (two pendulum periods of a 1.3 m sling)
    guard: bool = True                #: the last guard refuses commands whose predicted u_s or support force breaks
    #: the floor (u_min, tyre_floor) over their period

    def __post_init__(self):
        for name in ("act", "guard"):
            if not isinstance(getattr(self, name), bool):
                raise SwingfreeError(f"LimiterSettings.{name} = {getattr(self, name)!r}: expected true or false")
        for name in ("confidence", "warn_margin", "stop_margin", "ceiling_margin", "grace", "settled", "settled_grace",
                     "persistence", "hold_margin", "manoeuvre_duration", "settle_swing", "settle_duration"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise SwingfreeError(f"LimiterSettings.{name} = {v!r}: expected a finite number >= 0")
        if not (isinstance(self.tyre_floor, (int, float)) and math.isfinite(self.tyre_floor)):
            raise SwingfreeError(f"LimiterSettings.tyre_floor = {self.tyre_floor!r}: expected a finite force [N]")
        if self.warn_margin < max(self.stop_margin, self.ceiling_margin):
            raise SwingfreeError(f"LimiterSettings.warn_margin = {self.warn_margin}: expected >= stop_margin "
                                 f"= {self.stop_margin} and ceiling_margin = {self.ceiling_margin} (a warning comes "
                                 "before a stop)")
        for name in ("manoeuvre_duration", "settle_duration"):
            if getattr(self, name) < 0.5:
                raise SwingfreeError(f"LimiterSettings.{name} = {getattr(self, name)}: expected >= 0.5 s")


@dataclass(frozen=True)
class Assessment:
    """The limiter's view at one update."""

    t: float              #: update time [s]
    level: str            #: "ok", "warn" or "stop" (a stop stays: the safe manoeuvre runs)
    us_min: float         #: predicted minimum of u_s^dyn over the rest of the motion (estimate; nan: none)
    us_min_low: float     #: ... its lower bound
    ceiling: float        #: u_s at rest in the end pose (estimate)
    ceiling_low: float    #: ... its lower bound
    tyre_min: float       #: predicted minimum normal force of the supports [N] (estimate)
    reason: str           #: why the level is not ok ("" when ok)


def _shift(theta, theta_ref, nominal) -> np.ndarray:
    """Relative parameter change theta - theta_ref in units of the nominal values (4,)."""
    return (np.asarray(theta, float) - np.asarray(theta_ref, float)) / nominal


class StabilityMonitor:
    """The levels of the limiter (see the module docstring).

    Parameters
    ----------
    model : Excavator
        The nominal machine (geometry; the parameters come as theta).
    step_model : StepModel
    u_min : float
        The floor on u_s^dyn.
    settings : LimiterSettings
    """

    def __init__(self, model, step_model: StepModel, u_min: float, settings: LimiterSettings | None = None):
        self.model, self.sm, self.u_min = model, step_model, float(u_min)
        self.s = settings or LimiterSettings()
        self.nominal = np.asarray(model.scenario_values, float)
        self.assessments: list[Assessment] = []
        self.stop_reason = ""
        self._since = None          # time the current estimate-based stop condition began
        self._ceilings = {}         # pose -> (theta, ceiling, gradient in e, theta of the gradient)
        self._sensitivities = (None, None)  # (linearisation, its safety_sensitivities)

    # ------------------------------------------------------------------ the ceiling
    def ceiling(self, pose, theta, exact: bool = False) -> tuple:
        """u_s at rest in the task pose ``pose`` (3,) for ``theta``, and its gradient in the relative errors (4,).

        The value is solved again (one rest state) when theta moved by more than 1e-3 relative since the last
        solve at this pose, the gradient (four more, forward differences) when it moved by more than 2e-2
        or ``exact``; in between the value is extrapolated to first order.
        """
        key = tuple(np.round(np.asarray(pose, float), 9))
        theta = np.asarray(theta, float)
        hit = self._ceilings.get(key)
        moved = np.inf if hit is None else np.max(np.abs(_shift(theta, hit[0], self.nominal)))
        if not exact and moved <= 1e-3:
            return hit[1] + float(hit[2] @ _shift(theta, hit[0], self.nominal)), hit[2]
        c0 = rest_ceiling(self.model, self.sm, pose, theta)
        if exact or hit is None or np.max(np.abs(_shift(theta, hit[3], self.nominal))) > 2e-2:
            de = 1e-4
            grad = np.array([(rest_ceiling(self.model, self.sm, pose, theta + de * self.nominal * np.eye(NTH)[i])
                              - c0) / de for i in range(NTH)])
            theta_grad = theta.copy()
        else:
            grad, theta_grad = hit[2], hit[3]
        self._ceilings[key] = (theta.copy(), c0, grad, theta_grad)
        return c0, grad

    def sensitivities(self, prediction: Prediction) -> np.ndarray:
        """d(u_s, N_A, N_B)/dtheta at the prediction's points (m, 3, 4): its own, or its linearisation's
        (computed once per linearisation, when first asked)."""
        if prediction.Ye is not None:
            return prediction.Ye
        if prediction.lin is None:
            return np.zeros((prediction.y.shape[0], 3, NTH))
        if prediction.lin.sens is not None:  # the MPC's robust rows computed them
            return prediction.lin.sens[prediction.rows]
        if self._sensitivities[0] is not prediction.lin:
            self._sensitivities = (prediction.lin, safety_sensitivities(self.sm, prediction.lin))
        return self._sensitivities[1][prediction.rows]

    # ------------------------------------------------------------------ one update
    def assess(self, t: float, prediction: Prediction | None, end_pose, theta, cov, *, qp_status: str = "solved",
               sensor_ok: bool = True, guard_margin: float = math.inf) -> Assessment:
        """The level at update time ``t`` [s] from the MPC's ``prediction`` (None: none this update), the end pose
        of the motion (3,), the estimate ``theta`` (4,) and the covariance of its relative errors ``cov`` (4, 4)."""
        s, u_min, c = self.s, self.u_min, self.s.confidence
        theta = np.asarray(theta, float)
        known = cov is not None  # (no covariance: nothing estimated, the grace holds)
        cov = np.asarray(cov, float) if cov is not None else np.zeros((NTH, NTH))
        us_min = us_low = tyre_min = ceil = ceil_low = math.nan
        settled = known and t >= s.settled_grace - 1e-9 and math.sqrt(max(cov[0, 0], 0.0)) < s.settled  # a load sensor
        judged = t >= s.grace - 1e-9 or settled  # within the grace nothing is predicted (the estimates converge)
        if prediction is not None and judged:
            de = _shift(theta, prediction.theta, self.nominal)
            Ye = self.sensitivities(prediction) * self.nominal  # per unit of relative error
            y = prediction.y + Ye @ de
            sig = sigma(Ye[:, 0, :], cov)
            us_min, us_low = float(np.min(y[:, 0])), float(np.min(y[:, 0] - c * sig))
            tyre_min = float(np.min(y[:, 1:3]))
        if judged:
            ceil, grad = self.ceiling(end_pose, theta)
            ceil_low = ceil - c * float(sigma(grad, cov))
        mass = theta[0]
        mass_pm = c * math.sqrt(max(cov[0, 0], 0.0)) * self.nominal[0]
        told = f"with payload {mass:.0f} kg ± {mass_pm:.0f}"
        # the reasons, most severe first
        now, lasting, warn = [], [], []
        if not sensor_ok:
            now.append("sensor failure: a measurement is not finite")
        if guard_margin < 0:
            now.append(f"the last guard: every candidate command breaks the floor (margin {guard_margin:.4f})")
        if ceil < u_min + s.ceiling_margin:
            lasting.append(f"estimated ceiling {ceil:.3f} < u_min {u_min:g} + {s.ceiling_margin:g} {told}")
        if us_min < u_min + s.stop_margin:
            lasting.append(f"predicted min u_s {us_min:.3f} < u_min {u_min:g} + {s.stop_margin:g} {told}")
        if tyre_min <= s.tyre_floor:
            lasting.append(f"a support's predicted load {tyre_min:.0f} N reaches {s.tyre_floor:g} N {told}")
        if qp_status.startswith("soft"):
            lasting.append(f"the MPC cannot keep u_s >= u_min {u_min:g} and the supports loaded {told}")
        if ceil_low < u_min + s.warn_margin:
            warn.append(f"ceiling {ceil:.3f}, lower bound {ceil_low:.3f} < u_min {u_min:g} + {s.warn_margin:g}")
        if us_low < u_min + s.warn_margin:
            warn.append(f"predicted min u_s {us_min:.3f}, lower bound {us_low:.3f} < u_min {u_min:g} + "
                        f"{s.warn_margin:g}")
        if not judged:  # within the grace nothing but a sensor failure counts
            lasting, warn = [], []
        if lasting:
            self._since = t if self._since is None else self._since
        else:
            self._since = None
        stop_now = now + (lasting if self._since is not None and t - self._since >= s.persistence - 1e-9 else [])
        if stop_now and not self.stop_reason:
            self.stop_reason = "; ".join(stop_now)
        if self.stop_reason:
            level, reason = "stop", self.stop_reason
        elif warn or lasting:
            level, reason = "warn", "; ".join(lasting + warn)
        else:
            level, reason = "ok", ""
        a = Assessment(t, level, us_min, us_low, ceil, ceil_low, tyre_min, reason)
        self.assessments.append(a)
        return a

    def report(self) -> dict:
        """The limiter's record: first warn and stop times [s], the reason, the warn count and the levels."""
        levels = [a.level for a in self.assessments]
        first = {lv: next((a.t for a in self.assessments if a.level == lv), None) for lv in ("warn", "stop")}
        finite = [a for a in self.assessments if math.isfinite(a.ceiling) and a.t >= self.s.grace - 1e-9]
        return {"level": levels[-1] if levels else "ok", "first_warn_t": first["warn"], "first_stop_t": first["stop"],
                "reason": self.stop_reason or next((a.reason for a in self.assessments if a.reason), ""),
                "warn_count": levels.count("warn"), "warn_episodes": warn_episodes(levels),
                "min_ceiling_estimate": min((a.ceiling for a in finite), default=None),
                "min_ceiling_lower_bound": min((a.ceiling_low for a in finite), default=None),
                "levels": levels}


def warn_episodes(levels) -> int:
    """How many runs of consecutive ``warn`` levels a sequence of levels has."""
    return sum(1 for i, lv in enumerate(levels) if lv == "warn" and (i == 0 or levels[i - 1] != "warn"))


def rest_ceiling(model, step_model: StepModel, pose, theta) -> float:
    """u_s at rest in static equilibrium at the task pose ``pose`` (x_H, y_H, phi) for parameters ``theta``."""
    pose = np.asarray(pose, float)
    qa = np.asarray(model.ik_rates(pose, np.zeros(3), np.zeros(3))[0]).ravel()
    xp = rest_state(model, qa, theta)
    return float(np.asarray(step_model.outputs(np.r_[pose, np.zeros(6), xp], np.asarray(theta, float)))[0, 0])


def period_margin(step_model: StepModel, z0, u, theta, u_min: float, tyre_floor: float, weight: float,
                  h: float) -> float:
    """The smallest predicted margin of a period with task jerk ``u`` (3,) from the estimated state ``z0`` (15,):
    u_s - u_min and (N - tyre_floor) / weight at its middle and end (>= 0: the floor holds)."""
    out = []
    for dt in (0.5 * h, h):
        z = step_model.step(z0, u, theta, dt)
        y = np.asarray(step_model.outputs(z, theta)).ravel()
        out += [y[0] - u_min, (y[1] - tyre_floor) / weight, (y[2] - tyre_floor) / weight]
    m = float(np.min(out))
    return m if math.isfinite(m) else -math.inf


def rollout_margin(step_model: StepModel, z0, us, theta, u_min: float, tyre_floor: float, weight: float,
                   h: float, hold: float) -> float:
    """The smallest predicted margin (u_s - u_min, (N - tyre_floor) / weight) of the task jerks ``us`` (n, 3)
    from the estimated state ``z0`` (15,), and ``hold`` seconds at rest after them, on the period model."""
    us = np.vstack([us, np.zeros((int(round(hold / h)), 3))])
    n = us.shape[0]
    roll = step_model.step.mapaccum(n)
    with np.errstate(invalid="ignore", over="ignore"):
        zs = np.asarray(roll(np.asarray(z0, float), us.T, np.tile(theta, (n, 1)).T, np.full((1, n), h)))
        y = np.asarray(step_model.outputs.map(n)(zs, np.asarray(theta, float)))
    m = float(np.min(np.r_[y[0] - u_min, (y[1] - tyre_floor) / weight, (y[2] - tyre_floor) / weight]))
    return m if math.isfinite(m) else -math.inf


def min_jerk_move(x1, target, n: int, h: float) -> np.ndarray:
    """Task jerks (n, 3) of the n periods that take the task state ``x1`` (9,) to ``target`` (3,) at rest with the
    least sum of squared jerks (exact for the triple integrator of each coordinate)."""
    phi = np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    gamma = np.array([h**3 / 6, h * h / 2, h])
    powers = [np.eye(3)]
    for _ in range(n):
        powers.append(phi @ powers[-1])
    M = np.column_stack([powers[n - 1 - i] @ gamma for i in range(n)])  # (3, n)
    x = np.vstack([x1[0:3], x1[3:6], x1[6:9]])  # (derivative, coordinate)
    rhs = np.vstack([target, np.zeros(3), np.zeros(3)]) - powers[n] @ x
    return np.linalg.lstsq(M, rhs, rcond=None)[0]


def brake_and_move(x1, target, n_min: int, ref: Reference, scale: float = 0.9, strict: bool = True):
    """Task jerks (n, 3) from the task state ``x1`` (9,): first the shortest dead-beat stop (task rate and
    acceleration to zero, the least squared jerk) whose jerk stays within ``scale`` times its limits and whose
    acceleration within its limits, then the minimum-jerk move to ``target`` (3,) at rest within them,
    n >= n_min periods in all. No such brake within 10 s: None if ``strict``, else the 10 s one."""
    h = ref.h
    jerk = scale * np.where(np.isfinite(ref.uhi), np.abs(ref.uhi), np.inf)
    acc = np.where(np.isfinite(ref.hi[6:9]), np.maximum(np.abs(ref.hi[6:9]), np.abs(ref.lo[6:9])), np.inf)
    acc = np.maximum(acc, np.abs(x1[6:9]))  # (an acceleration beyond its limit at the stop may only shrink)
    phi = np.array([[1.0, h], [0.0, 1.0]])
    gamma = np.array([h * h / 2, h])
    x = np.vstack([x1[3:6], x1[6:9]])  # (rate, acceleration) x coordinate
    M, power = gamma[:, None], phi  # nb = 1: the columns phi^(nb - 1 - i) gamma, and phi^nb
    for _ in range(2, int(round(10.0 / h))):  # nb = 2, 3, ... periods
        M, power = np.column_stack([phi @ M, gamma]), phi @ power
        brake = np.linalg.lstsq(M, -power @ x, rcond=None)[0]  # (nb, 3)
        if not np.all(np.abs(brake) <= jerk):
            continue
        states = _task_states(x1, brake, h)
        if np.all(np.abs(states[:, 6:9]) <= acc + 1e-9):
            break
    else:  # no brake within these limits in 10 s
        if strict:
            return None
    xb = states[-1]
    nm0 = max(n_min - brake.shape[0], int(round(1.0 / h)))
    for nm in (nm0, int(1.5 * nm0), 2 * nm0, 3 * nm0):
        move = min_jerk_move(xb, target, nm, h)
        if np.all(np.abs(move) <= jerk):
            break
    return np.vstack([brake, move])


def _task_states(x0, us, h: float) -> np.ndarray:
    """Task states (n + 1, 9) from ``x0`` (9,) under the constant jerks ``us`` (n, 3) of n periods."""
    out = [np.asarray(x0, float)]
    for u in us:
        p, v, a = out[-1][0:3], out[-1][3:6], out[-1][6:9]
        out.append(np.r_[p + v * h + a * h * h / 2 + u * h**3 / 6, v + a * h + u * h * h / 2, a + u * h])
    return np.array(out)


class SafeManoeuvre:
    """The move a stop puts in the plan's place: to the nearest safe pose behind on the path, at rest, held.

    Its periods are counted from the stop's update ``k0`` (period 0 is the command already sent);
    ``ref`` and ``du`` play the plan's reference and corrections for the controller's guard and landing.
    """

    def __init__(self, k0: int, ref: Reference, mpc: TrackingMPC, target_index: int, target_ceiling: tuple,
                 plan_ms: float, context: tuple):
        self.k0, self.ref, self.mpc = k0, ref, mpc
        self.du = np.zeros((ref.K, 3))
        self.target_index = target_index    #: period of the plan whose pose is the hold pose
        self.target_ceiling = target_ceiling  #: its ceiling (estimate, lower bound)
        self.plan_ms = plan_ms              #: wall time of planning it (the longest of its re-plans) [ms]
        self.start_t = k0 * ref.h           #: time of the stop [s]
        self.settles = 0                    #: moves re-planned at the hold pose to take out a swing (a gust)
        self._context = context             # (plan_ref, monitor, mpc_settings, model, settings)

    @classmethod
    def plan(cls, k0: int, z0, jerk0, theta, cov, plan_ref: Reference, monitor: StabilityMonitor,
             mpc_settings: MPCSettings, model, settings: LimiterSettings, target: tuple | None = None,
             duration: float | None = None) -> "SafeManoeuvre":
        """The manoeuvre from the estimated state ``z0`` (15,) at the stop's update k0 (period k0's jerk ``jerk0``
        already sent), on the estimated ``theta`` with the covariance ``cov`` of its relative errors; ``target``
        (plan period, ceiling) skips the search of the hold pose."""
        t0 = time.perf_counter()
        h = plan_ref.h
        cov = np.zeros((NTH, NTH)) if cov is None else np.asarray(cov, float)
        j, ceiling = target or _hold_pose(k0, theta, cov, plan_ref, monitor, model, settings)
        target_pose = plan_ref.zs[j, 0:3]
        x1 = _task_states(z0[0:9], [jerk0], h)[-1]
        n0 = max(4, int(round((duration or settings.manoeuvre_duration) / h)))
        weight = max(float(theta[0]) * model.params.g, 1.0)
        # the hardest brake predicted to keep both tyres down with BRAKE_MARGIN (a gentler one travels further on),
        # else the one of the largest margin; made and rolled out hardest first, until one holds
        family, margins = [], []
        for scale in BRAKE_SCALES:
            move = brake_and_move(x1, target_pose, n0 - 1, plan_ref, scale)
            if move is None:
                continue
            family.append(np.vstack([jerk0, move]))
            margins.append(rollout_margin(monitor.sm, z0, family[-1], theta, 1.0, settings.tyre_floor, weight, h,
                                          settings.settle_duration))
            if margins[-1] >= BRAKE_MARGIN:
                break
        if family:
            us = family[-1] if margins[-1] >= BRAKE_MARGIN else family[int(np.argmax(margins))]
        else:
            us = np.vstack([jerk0, brake_and_move(x1, target_pose, n0 - 1, plan_ref, BRAKE_SCALES[0], strict=False)])
        n = us.shape[0]
        task = _task_states(z0[0:9], us, h)
        zs = np.hstack([task, np.tile(np.asarray(z0, float)[9:], (n + 1, 1))])  # passive columns: unused
        ref = Reference(h, zs, us, plan_ref.lo, plan_ref.hi, plan_ref.ulo, plan_ref.uhi, plan_ref.free,
                        plan_ref.u_min, plan_ref.joint_speed)
        mpc = TrackingMPC(monitor.sm, ref, model, replace(mpc_settings, confidence=settings.confidence))
        return cls(k0, ref, mpc, j, ceiling, (time.perf_counter() - t0) * 1e3,
                   (plan_ref, monitor, mpc_settings, model, settings))

    @property
    def end_t(self) -> float:
        """When the move and its landing end and the hold begins [s]."""
        return (self.k0 + self.ref.K + 3) * self.ref.h

    @property
    def end_pose(self) -> np.ndarray:
        """The hold pose (3,)."""
        return self.ref.zs[-1, 0:3]

    def solve(self, k: int, z_k, theta, jerk_k, cov=None) -> dict:
        """The manoeuvre's MPC at the controller's update k (k >= k0) from the estimated state ``z_k`` (period k's
        jerk ``jerk_k`` sent); once held, a swing above ``settle_swing`` gets a new move to the same pose (if it
        ends within the plan's K periods, while the loop surely runs)."""
        kl = k - self.k0
        plan_ref, monitor, mpc_settings, model, settings = self._context
        fits = k + int(round(settings.settle_duration / plan_ref.h)) <= plan_ref.K  # done while the plan's loop runs
        if kl >= self.ref.K + 3 and fits and swing_amplitude(monitor.sm, z_k, theta) > settings.settle_swing:
            new = SafeManoeuvre.plan(k, z_k, jerk_k, theta, cov, plan_ref, monitor, mpc_settings, model, settings,
                                     (self.target_index, self.target_ceiling), settings.settle_duration)
            self.k0, self.ref, self.mpc, self.du = new.k0, new.ref, new.mpc, new.du
            self.plan_ms = max(self.plan_ms, new.plan_ms)
            self.settles += 1
            kl = 0
        if kl >= self.ref.K:
            self.mpc.prediction = None
            return {"status": "hold", "slack": 0.0}
        self.du, info = self.mpc.solve(kl, z_k, self.du, theta, cov)
        return info


    def report(self) -> dict:
        """The manoeuvre for summary.json: start [s], duration [s], hold pose, its ceiling, planning time [ms]."""
        return {"start_t": self.start_t, "duration_s": self.ref.K * self.ref.h,
                "hold_pose": [float(v) for v in self.end_pose], "hold_plan_period": int(self.target_index),
                "hold_ceiling": float(self.target_ceiling[0]),
                "hold_ceiling_lower_bound": float(self.target_ceiling[1]), "plan_ms": self.plan_ms,
                "settles": self.settles, "end_t": self.end_t}


def swing_amplitude(step_model: StepModel, z, theta) -> float:
    """The payload's swing amplitude [rad] in the state ``z`` (15,): hypot(psi, psi_d / omega), omega = sqrt(g/L)."""
    y = np.asarray(step_model.outputs(z, theta)).ravel()
    omega = math.sqrt(9.81 / max(float(theta[1]), 1e-3))
    return float(math.hypot(y[6], y[7] / omega))


def _hold_pose(k0: int, theta, cov, plan_ref: Reference, monitor: StabilityMonitor, model,
               settings: LimiterSettings) -> tuple:
    """The nearest pose of the plan at or before period k0 whose ceiling's lower bound holds u_min + hold_margin
    (else the pose of the largest ceiling): (plan period, (ceiling, its lower bound))."""
    u_min, c = plan_ref.u_min, settings.confidence
    stride = max(1, int(round(0.2 / plan_ref.h)))
    best = None
    for j in [*range(min(k0, plan_ref.K), 0, -stride), 0]:
        pose = plan_ref.zs[j, 0:3]
        est = rest_ceiling(model, monitor.sm, pose, theta)
        if best is None or est > best[1]:
            best = (j, est)
        if est >= u_min + settings.hold_margin:
            est, grad = monitor.ceiling(pose, theta, exact=True)
            if est - c * float(sigma(grad, cov)) >= u_min + settings.hold_margin:
                best = (j, est)
                break
    est, grad = monitor.ceiling(plan_ref.zs[best[0], 0:3], theta)
    return best[0], (est, est - c * float(sigma(grad, cov)))
