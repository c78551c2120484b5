"""What the controller sends each period: a task-space cubic and the joint set-points it makes.

A ``Command`` holds the task state (pose, rate, acceleration) at the period's start and a
constant task jerk, so the *desired* joints (``desired``) are the exact IK of a cubic and
C2 across periods. What the joints' servos receive (``sample``, ``evaluate``, ``symbolic``:
the set-points) is the desired motion led by the lag the controller compensates
(``actuators``): ``q_set = q + L(t) q_d``, with its rate and acceleration (the IK's third
derivative comes from CasADi's forward mode). The lead ``L(t) = lead + lead_rate (t - t0)``
changes linearly within a period, so the set-points stay continuous when the identified lag
changes. With no lead the set-points are the desired motion.

``land_jerk`` and ``brake_jerk`` are the task jerks of a dead-beat landing at the plan's end (at rest there,
within the jerk limits) and of a stop (rate and acceleration to zero within the jerk limits).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np

_SETPOINTS: dict = {}


def setpoint_function(ik_rates: ca.Function) -> ca.Function:
    """(p, p_d, p_dd, jerk, lead, lead_rate) -> (q_set, q_set_d, q_set_dd), each (3,), for the IK ``ik_rates``
    (cached): the set-points led by L [s] changing at L_d [s/s]."""
    key = id(ik_rates)
    if key not in _SETPOINTS:
        p, v, a, u = (ca.SX.sym(n, 3) for n in ("p", "v", "a", "u"))
        lead, rate = ca.SX.sym("lead"), ca.SX.sym("lead_rate")
        q, qd, qdd = ik_rates(p, v, a)
        x = ca.vertcat(p, v, a)
        qddd = ca.jtimes(qdd, x, ca.vertcat(v, a, u))
        fn = ca.Function("setpoints", [p, v, a, u, lead, rate],
                         [q + lead * qd, qd + lead * qdd + rate * qd, qdd + lead * qddd + 2 * rate * qdd])
        _SETPOINTS[key] = (ik_rates, fn)  # the IK is kept alive with its key
    return _SETPOINTS[key][1]


_SEGMENTS: dict = {}


def setpoint_segment(ik_rates: ca.Function) -> ca.Function:
    """(t, theta = [t0, task state (9), jerk (3), lead, lead_rate]) -> (q_set, q_set_d, q_set_dd): one period's
    set-points as one Function for every period (the simulator shares its compiled integrators between them)."""
    key = id(ik_rates)
    if key not in _SEGMENTS:
        t, theta = ca.SX.sym("t"), ca.SX.sym("theta", 15)
        s, x, u = t - theta[0], theta[1:10], theta[10:13]
        p = x[0:3] + x[3:6] * s + x[6:9] * s**2 / 2 + u * s**3 / 6
        v = x[3:6] + x[6:9] * s + u * s**2 / 2
        out = setpoint_function(ik_rates)(p, v, x[6:9] + u * s, u, theta[13] + theta[14] * s, theta[14])
        _SEGMENTS[key] = (ik_rates, ca.Function("setpoint_segment", [t, theta], list(out)))
    return _SEGMENTS[key][1]


@dataclass(frozen=True)
class Command:
    """The set-points of one period: constant task jerk from a task state; joints through the IK."""

    t0: float             #: start of the period [s]
    t1: float             #: end [s]
    task: np.ndarray      #: task state (p, p_d, p_dd) at t0 (9,) [m, rad and their rates]
    jerk: np.ndarray      #: task jerk (3,) [m/s^3, m/s^3, rad/s^3]
    ik_rates: object = field(repr=False)  #: the model's IK (pose, rate, acc) -> joints
    guarded: bool = False  #: the last guard changed it
    lead: float = 0.0      #: the servo lag the set-points compensate at t0 [s] ...
    lead_rate: float = 0.0  #: ... and its rate over the period [s/s]

    def lead_at(self, ts) -> np.ndarray:
        """The lead [s] at times ``ts`` (N,)."""
        return self.lead + self.lead_rate * (np.atleast_1d(np.asarray(ts, float)) - self.t0)

    def task_at(self, ts) -> tuple:
        """Task pose, rate and acceleration, each (N, 3), at times ``ts`` within the period."""
        s = (np.atleast_1d(np.asarray(ts, float)) - self.t0)[:, None]
        x, u = self.task, self.jerk
        return (x[0:3] + x[3:6] * s + x[6:9] * s**2 / 2 + u * s**3 / 6, x[3:6] + x[6:9] * s + u * s**2 / 2,
                x[6:9] + u * s)

    def desired(self, ts) -> tuple:
        """The joints the controller wants (q, q_d, q_dd), each (N, 3) [rad, rad/s, rad/s^2], at ``ts``."""
        p, v, a = self.task_at(ts)
        return tuple(np.asarray(o, float).T for o in self.ik_rates(p.T, v.T, a.T))

    def sample(self, ts) -> tuple:
        """Joint set-points (q, q_d, q_dd), each (N, 3) [rad, rad/s, rad/s^2], at times ``ts`` within the period."""
        if self.lead == 0.0 and self.lead_rate == 0.0:
            return self.desired(ts)
        p, v, a = self.task_at(ts)
        u = np.broadcast_to(self.jerk[:, None], (3, p.shape[0]))
        fn = setpoint_function(self.ik_rates)
        return tuple(np.asarray(o, float).T for o in fn(p.T, v.T, a.T, u, self.lead_at(ts)[None, :], self.lead_rate))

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
        """The period's set-points as CasADi expressions of ``t`` (the simulator compiles them)."""
        fn, theta = self.parametric()
        return tuple(fn(t, ca.DM(theta)))

    def parametric(self) -> tuple:
        """(``setpoint_segment``, its parameters (15,)): the set-points as a shared CasADi Function."""
        return setpoint_segment(self.ik_rates), np.r_[self.t0, self.task, self.jerk, self.lead, self.lead_rate]

    def setpoint_integral(self, t_a: float, t_b: float) -> np.ndarray:
        """Integral of the set-points q_set (3,) [rad s] over [t_a, t_b] within the period (Simpson, 5 points)."""
        ts = np.linspace(t_a, t_b, 5)
        q = self.sample(ts)[0]
        w = np.array([1.0, 4.0, 2.0, 4.0, 1.0]) * (t_b - t_a) / 12.0
        return w @ q

    @property
    def end_lead(self) -> float:
        """The lead at t1 [s]: where the next period's starts."""
        return self.lead + self.lead_rate * (self.t1 - self.t0)

    @property
    def end_task(self) -> np.ndarray:
        """Task state at t1 (9,): where the next period starts."""
        return np.hstack([c[0] for c in self.task_at([self.t1])])


def brake_jerk(x0, h: float, periods: int, ulo, uhi) -> np.ndarray:
    """Jerk of the next period of a stop: the task rate and acceleration brought to zero over the fewest
    constant-jerk periods (at least ``periods``) whose least-squares jerks stay within the limits (the pose
    left free; jerk limits ``ulo``, ``uhi`` (3,)); clipped to them if even 400 periods are not enough."""
    phi = np.array([[1.0, h], [0.0, 1.0]])
    gamma = np.array([h * h / 2, h])
    state = np.vstack([x0[3:6], x0[6:9]])  # (rate, acceleration) x (x_H, y_H, phi)
    return _dead_beat(phi, gamma, state, periods, ulo, uhi)


def land_jerk(x0, end, h: float, ulo, uhi, periods: int = 3) -> np.ndarray:
    """Jerk of the next period of a dead-beat landing: ``periods`` (at least 3; more if the jerks need them)
    constant-jerk periods whose least-squares jerks stay within the limits ``ulo``, ``uhi`` (3,) and put the task
    state exactly at ``end`` (9,) at rest (exact for the triple integrator); zero once it is there. Re-planned
    every period towards one end time, the landing ends at rest at ``end`` (``landed``)."""
    dev = np.asarray(x0, float) - end
    if np.max(np.abs(dev)) < 1e-12:
        return np.zeros(3)
    phi = np.array([[1.0, h, h * h / 2], [0.0, 1.0, h], [0.0, 0.0, 1.0]])
    gamma = np.array([h**3 / 6, h * h / 2, h])
    state = np.vstack([dev[0:3], dev[3:6], dev[6:9]])  # (3 derivatives, 3 coords)
    return _dead_beat(phi, gamma, state, max(3, int(periods)), ulo, uhi)


def _dead_beat(phi, gamma, state, periods: int, ulo, uhi) -> np.ndarray:
    """The first jerk (3,) of the fewest constant-jerk periods (at least ``periods``) that take ``state``
    (derivatives x coordinates) to zero under ``x+ = phi x + gamma u`` with least-squares jerks within
    ``ulo``, ``uhi`` (3,); clipped to them if even 400 periods are not enough."""
    lo, hi = np.where(np.isfinite(ulo), ulo, -np.inf), np.where(np.isfinite(uhi), uhi, np.inf)
    n = periods
    while True:
        M = np.column_stack([np.linalg.matrix_power(phi, n - 1 - i) @ gamma for i in range(n)])
        jerks = np.linalg.lstsq(M, -np.linalg.matrix_power(phi, n) @ state, rcond=None)[0]  # (n, 3)
        if np.all((jerks >= lo - 1e-12) & (jerks <= hi + 1e-12)) or n >= 400:
            return np.clip(jerks[0], ulo, uhi)
        n = int(math.ceil(n * 1.25))


def landed(x, end, tol: float = 1e-6) -> bool:
    """Whether the task state ``x`` (9,) is at ``end`` (9,) at rest (within ``tol`` in SI units)."""
    return bool(np.max(np.abs(np.asarray(x, float) - end)) <= tol)
