"""Prescribed motions of the actuated joints theta2..theta4.

A trajectory answers ``evaluate(ts) -> (qa, qad, qadd)``, each of shape
(N, 3) [rad, rad/s, rad/s^2], and holds still after ``t_motion``. Those with
a closed form also give ``symbolic(t)``, CasADi expressions the simulator
fuses into one compiled right-hand side.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from pathlib import Path

import casadi as ca
import numpy as np
import scipy.interpolate

from .csvio import read_columns
from .errors import TrajectoryError

PLAN_COLUMNS = (
    "t", "theta2", "theta3", "theta4",
    "theta2_d", "theta3_d", "theta4_d",
    "theta2_dd", "theta3_dd", "theta4_dd",
)


@dataclass(frozen=True)
class Quintic:
    """Rest-to-rest fifth-order polynomial (1) from ``y_s`` to ``y_f`` in ``t_f`` seconds.

    Zero velocity and acceleration at both ends; constant outside [0, t_f].
    Works for lowering (y_f < y_s) and raising (y_f > y_s).
    """

    y_s: float  #: start value
    y_f: float  #: end value
    t_f: float  #: duration [s], > 0

    def __post_init__(self):
        if not (self.t_f > 0 and math.isfinite(self.t_f)):
            raise TrajectoryError(f"quintic duration t_f must be > 0 s, got {self.t_f!r}")

    def values(self, t, lib=np):
        """(y, y_d, y_dd) at times t (numpy arrays, or CasADi with ``lib=casadi``)."""
        if lib is np:
            t = np.asarray(t, dtype=float)
        return quintic_values(t, self.y_s, self.y_f, self.t_f, lib)

    def jerk(self, t) -> np.ndarray:
        """Third derivative at times t (numpy); zero outside [0, t_f], discontinuous at both ends."""
        t = np.asarray(t, dtype=float)
        tau = t / self.t_f
        inside = (tau >= 0.0) & (tau <= 1.0)
        return np.where(inside, (self.y_f - self.y_s) / self.t_f**3 * 60 * (1 - 6 * tau + 6 * tau**2), 0.0)


def quintic_values(t, y_s, y_f, t_f, lib=np):
    """(y, y_d, y_dd) of the quintic (1) from y_s to y_f in t_f [s], held outside [0, t_f].

    numpy arrays, or CasADi expressions (any argument symbolic) with ``lib=casadi``.
    """
    tau = np.clip(t / t_f, 0.0, 1.0) if lib is np else lib.fmin(lib.fmax(t / t_f, 0.0), 1.0)
    dy = y_f - y_s
    y = y_s + dy * tau**3 * (6 * tau**2 - 15 * tau + 10)
    yd = dy / t_f * 30 * tau**2 * (1 - tau) ** 2
    ydd = dy / t_f**2 * 60 * tau * (1 - tau) * (1 - 2 * tau)
    return y, yd, ydd


@functools.lru_cache(maxsize=32)
def _line_quintic(ik_rates: ca.Function) -> ca.Function:
    """(t, theta = [x_H, y_start, y_end, t_f, phi]) -> (qa, qad, qadd): H on a vertical line by a quintic."""
    t, theta = ca.SX.sym("t"), ca.SX.sym("theta", 5)
    y, yd, ydd = quintic_values(t, theta[1], theta[2], theta[3], ca)
    joints = ik_rates(ca.vertcat(theta[0], y, theta[4]), ca.vertcat(0, yd, 0), ca.vertcat(0, ydd, 0))
    return ca.Function("line_quintic", [t, theta], list(joints))


@functools.lru_cache(maxsize=32)
def jerk_segment(ik_rates: ca.Function) -> ca.Function:
    """(t, theta = [t0, pose, pose_d, pose_dd (3 each), jerk (3)]) -> (qa, qad, qadd): a task-space motion of
    constant jerk from a task state at t0 through the IK (the closed loop's ``Command`` of one period).

    One Function serves every period, so the simulator shares its compiled integrators between them.
    """
    t, theta = ca.SX.sym("t"), ca.SX.sym("theta", 13)
    s, x, u = t - theta[0], theta[1:10], theta[10:13]
    p = x[0:3] + x[3:6] * s + x[6:9] * s**2 / 2 + u * s**3 / 6
    v = x[3:6] + x[6:9] * s + u * s**2 / 2
    return ca.Function("jerk_segment", [t, theta], list(ik_rates(p, v, x[6:9] + u * s)))


def joint_samples(fn, ts) -> tuple:
    """(qa, qad, qadd), each (N, 3), of a joint-motion function ``fn(t) -> (qa, qad, qadd)`` at times ``ts``."""
    ts = np.atleast_1d(np.asarray(ts, dtype=float))
    return tuple(np.asarray(v, dtype=float).T for v in fn(ts[None, :]))


class TaskSpaceTrajectory:
    """H moves on a vertical line x_H = const with constant bucket angle phi, y_H(t) a ``Quintic``.

    The joint angles and their rates come from the analytic IK and its task
    Jacobian (``kinematics.ik_rates_function``) in the undeformed base frame.

    Parameters
    ----------
    ik_rates : casadi.Function
        ``model.ik_rates`` of the machine.
    x_h : float
        Abscissa of the vertical line [m].
    profile : Quintic
        y_H(t) [m].
    phi : float
        Absolute bucket angle [rad].
    """

    def __init__(self, ik_rates: ca.Function, x_h: float, profile: Quintic, phi: float):
        self._ik_rates = ik_rates
        self.x_h = float(x_h)
        self.profile = profile
        self.phi = float(phi)
        self.t_motion = profile.t_f
        self.breakpoints = (0.0, profile.t_f)
        if isinstance(profile, Quintic):  # the shared Function of every quintic line, with this one's numbers
            theta = ca.DM([self.x_h, profile.y_s, profile.y_f, profile.t_f, self.phi])
            line = _line_quintic(ik_rates)
            self._fn = lambda t: line(t, theta)
        else:
            t = ca.SX.sym("t")
            y, yd, ydd = profile.values(t, ca)
            qa, qad, qadd = ik_rates(ca.vertcat(self.x_h, y, self.phi), ca.vertcat(0, yd, 0), ca.vertcat(0, ydd, 0))
            self._fn = ca.Function("trajectory", [t], [qa, qad, qadd])

    def symbolic(self, t):
        """(qa, qad, qadd) as CasADi expressions of a scalar symbol ``t``."""
        return tuple(self._fn(t))

    def parametric(self):
        """The motion as (Function (t, theta) -> (qa, qad, qadd), theta) when the profile is a ``Quintic``, else None.

        One Function serves every line, height and duration (the simulator shares its
        compiled integrators between them); theta = [x_H, y_start, y_end, t_f, phi].
        """
        if not isinstance(self.profile, Quintic):
            return None
        p = self.profile
        return _line_quintic(self._ik_rates), np.array([self.x_h, p.y_s, p.y_f, p.t_f, self.phi])

    def evaluate(self, ts):
        """Joint samples (qa, qad, qadd), each shape (N, 3), at times ``ts`` (N,) [s]."""
        return joint_samples(self._fn, ts)

    def task(self, ts):
        """Cutting-edge height (y_H, y_H_d, y_H_dd), each shape (N,), at times ``ts``."""
        return self.profile.values(np.asarray(ts, dtype=float))


class LineTrajectory:
    """H moves on the straight line between two poses (x_H, y_H, phi together) by a unit profile.

    p(t) = start + s(t) (end - start), with s(t) from 0 to 1 a ``Quintic(0, 1, t_f)`` (the
    paper's timing (1)) or any profile with ``values(t, lib)`` and ``t_f``; joints from the
    analytic IK as in ``TaskSpaceTrajectory``.

    Parameters
    ----------
    ik_rates : casadi.Function
        ``model.ik_rates`` of the machine.
    start, end : (3,) sequence
        Poses (x_H [m], y_H [m], phi [rad]).
    profile : Quintic
        s(t), from 0 to 1.
    """

    def __init__(self, ik_rates: ca.Function, start, end, profile):
        self.start, self.end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        self.profile = profile
        self.t_motion = profile.t_f
        self.breakpoints = (0.0, profile.t_f)
        t = ca.SX.sym("t")
        u, ud, udd = profile.values(t, ca)
        d = ca.DM(self.end - self.start)
        qa, qad, qadd = ik_rates(ca.DM(self.start) + u * d, ud * d, udd * d)
        self._fn = ca.Function("trajectory", [t], [qa, qad, qadd])

    def symbolic(self, t):
        """(qa, qad, qadd) as CasADi expressions of a scalar symbol ``t``."""
        return self._fn(t)

    def evaluate(self, ts):
        """Joint samples (qa, qad, qadd), each shape (N, 3), at times ``ts`` (N,) [s]."""
        return joint_samples(self._fn, ts)


class SampledTrajectory:
    """Joint trajectory from samples of q, qd, qdd, interpolated by quintic Hermite pieces.

    Consistent derivatives between samples (scipy ``BPoly.from_derivatives``);
    the joints hold the last sample after ``ts[-1]``.

    Parameters
    ----------
    ts : array, shape (N,)
        Strictly increasing times [s], N >= 2.
    qa, qad, qadd : arrays, shape (N, 3)
        theta2..theta4 [rad] and their rates.
    """

    def __init__(self, ts, qa, qad, qadd):
        ts = np.asarray(ts, dtype=float)
        arrays = [np.asarray(a, dtype=float) for a in (qa, qad, qadd)]
        if ts.ndim != 1 or ts.size < 2:
            raise TrajectoryError(f"trajectory needs at least 2 samples, got {ts.size}")
        if not np.all(np.diff(ts) > 0):
            i = int(np.flatnonzero(np.diff(ts) <= 0)[0])
            raise TrajectoryError(f"trajectory times must increase strictly; t[{i}]={ts[i]} >= t[{i + 1}]={ts[i + 1]}")
        for name, a in zip(("q", "qd", "qdd"), arrays):
            if a.shape != (ts.size, 3):
                raise TrajectoryError(f"trajectory {name} must have shape ({ts.size}, 3), got {a.shape}")
            if not np.all(np.isfinite(a)):
                raise TrajectoryError(f"trajectory {name} contains NaN or infinite values")
        if not np.all(np.isfinite(ts)):
            raise TrajectoryError("trajectory times contain NaN or infinite values")
        self.ts = ts
        self.t_motion = float(ts[-1])
        self.breakpoints = (float(ts[0]), float(ts[-1]))
        y = np.stack(arrays, axis=1)  # (N, 3 derivatives, 3 joints)
        self._poly = scipy.interpolate.BPoly.from_derivatives(ts, y, extrapolate=False)
        self._dpoly = self._poly.derivative()
        self._ddpoly = self._dpoly.derivative()
        self._first = arrays[0][0]
        self._last = arrays[0][-1]

    def symbolic(self, t):
        return None

    def evaluate(self, ts):
        """Joint samples (qa, qad, qadd), each shape (N, 3), at times ``ts`` (N,) [s]."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        tc = np.clip(ts, self.ts[0], self.ts[-1])
        qa = self._poly(tc)
        qad = self._dpoly(tc)
        qadd = self._ddpoly(tc)
        outside = (ts < self.ts[0]) | (ts > self.ts[-1])
        qad[outside] = 0.0
        qadd[outside] = 0.0
        return qa, qad, qadd

    @classmethod
    def from_csv(cls, path: str | Path) -> "SampledTrajectory":
        """Read a plan CSV with columns ``PLAN_COLUMNS`` (radians, SI)."""
        data = read_columns(path, PLAN_COLUMNS, TrajectoryError, "trajectory file")
        return cls(data[:, 0], data[:, 1:4], data[:, 4:7], data[:, 7:10])


def to_table(trajectory, ts) -> np.ndarray:
    """Samples of ``trajectory`` at ``ts`` as a (N, 10) array in ``PLAN_COLUMNS`` order."""
    qa, qad, qadd = trajectory.evaluate(ts)
    return np.column_stack([np.asarray(ts, dtype=float), qa, qad, qadd])
