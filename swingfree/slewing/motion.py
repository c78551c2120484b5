"""Joint motions of the slewing machine's actuated joints [theta2, theta3, theta4, theta0] with a closed form.

Both classes are trajectories for ``slewing.simulate.simulate_slewing``: ``symbolic(t)``
(CasADi expressions of the joints and their rates in a scalar ``t``), ``evaluate(ts)``,
``breakpoints`` and ``t_motion``. Before 0 and after ``t_motion`` the joints rest.

- ``JointQuinticMotion``: each joint its own rest-to-rest quintic (the paper's (1)) between
  two joint vectors, all in the same duration: the planning baseline of issue 20; optionally
  input-shaped (a train of delayed, weighted copies ending at the same time: the shaper peers).
- ``CubicSplineMotion``: piecewise constant jerk on a uniform grid (the slewing OCP's
  motion): on interval k the joints are the cubic from node k's (qa, qad, qadd) under jerk u_k.
"""

from __future__ import annotations

import math

import casadi as ca
import numpy as np

from ..errors import SwingfreeError
from ..trajectories import quintic_values

NA = 4  #: actuated joints: theta2, theta3, theta4, theta0


class JointQuinticMotion:
    """Each actuated joint's rest-to-rest quintic from ``qa_start`` to ``qa_end`` (4,) [rad] in ``t_f`` [s].

    With ``amplitudes`` (summing to 1) and ``delays`` [s] it is input-shaped: sum_i A_i q(t - t_i) of the quintic
    q shortened by the last delay, so that it still ends at ``t_f`` (``plan.shaping`` designs the impulses).
    """

    def __init__(self, qa_start, qa_end, t_f: float, amplitudes=(1.0,), delays=(0.0,)):
        self.qa_start = np.asarray(qa_start, dtype=float)
        self.qa_end = np.asarray(qa_end, dtype=float)
        if self.qa_start.shape != (NA,) or self.qa_end.shape != (NA,):
            raise SwingfreeError(f"JointQuinticMotion needs two joint vectors of {NA} entries")
        if not (math.isfinite(t_f) and t_f > 0):
            raise SwingfreeError(f"JointQuinticMotion needs a duration t_f > 0 s, got {t_f!r}")
        self.amplitudes, self.delays = tuple(float(a) for a in amplitudes), tuple(float(d) for d in delays)
        if len(self.amplitudes) != len(self.delays) or abs(sum(self.amplitudes) - 1) > 1e-12 or \
                min(self.delays) < 0 or max(self.delays) >= t_f:
            raise SwingfreeError("JointQuinticMotion's impulses need as many amplitudes (sum 1) as delays in [0, t_f)")
        self.t_f = self.t_motion = float(t_f)
        self.base = self.t_f - max(self.delays)
        self.breakpoints = tuple(sorted({0.0, self.t_f, *self.delays, *(d + self.base for d in self.delays)}))
        t = ca.SX.sym("t")
        out = [0, 0, 0]
        for a, d in zip(self.amplitudes, self.delays):
            v = quintic_values(t - d, ca.DM(self.qa_start), ca.DM(self.qa_end), self.base, ca)
            out = [o + a * w for o, w in zip(out, v)]
        self._fn = ca.Function("joint_quintic", [t], out)

    def symbolic(self, t):
        """(qa, qad, qadd), each a CasADi 4-vector, in the scalar ``t`` [s]."""
        return tuple(self._fn(t))

    def evaluate(self, ts):
        """(qa, qad, qadd), each (N, 4), at times ``ts`` (N,) [s]."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))[:, None]
        out = [0, 0, 0]
        for a, d in zip(self.amplitudes, self.delays):
            v = quintic_values(ts - d, self.qa_start[None, :], self.qa_end[None, :], self.base)
            out = [o + a * w for o, w in zip(out, v)]
        return tuple(out)


def cubic_nodes(x0, us, h: float) -> np.ndarray:
    """Node states (n + 1, 12) [qa, qad, qadd] from the first (12,) under jerks ``us`` (n, 4) on intervals of h [s]."""
    xs = [np.asarray(x0, dtype=float)]
    for u in np.asarray(us, dtype=float):
        q, v, a = xs[-1][:NA], xs[-1][NA:2 * NA], xs[-1][2 * NA:]
        xs.append(np.r_[q + v * h + a * h**2 / 2 + u * h**3 / 6, v + a * h + u * h**2 / 2, a + u * h])
    return np.array(xs)


class CubicSplineMotion:
    """Piecewise constant jerk on n intervals of ``t_f / n``.

    Parameters
    ----------
    xs : (n + 1, 12)
        Node states [qa, qad, qadd] [rad, rad/s, rad/s^2]; only node 0 and the jerks define the
        motion (the others are rebuilt from them, ``cubic_nodes``, so the motion is exactly C2).
    us : (n, 4)
        Jerk of each interval [rad/s^3].
    t_f : float
        Duration [s]; the joints rest at the end node from then on.
    """

    def __init__(self, xs, us, t_f: float):
        us = np.asarray(us, dtype=float)
        n = us.shape[0]
        if us.ndim != 2 or us.shape[1] != NA or np.asarray(xs).shape != (n + 1, 3 * NA):
            raise SwingfreeError(f"CubicSplineMotion needs nodes (n + 1, {3 * NA}) and jerks (n, {NA})")
        self.t_f = self.t_motion = float(t_f)
        self.h = self.t_f / n
        self.us = us
        self.xs = cubic_nodes(np.asarray(xs, dtype=float)[0], us, self.h)
        self.breakpoints = tuple(float(v) for v in np.arange(n + 1) * self.h)
        end = np.r_[self.xs[-1][:NA], np.zeros(2 * NA)]
        self._coef = np.vstack([self.xs[:n], end])           # per piece (n + 1): node state
        self._jerk = np.vstack([us, np.zeros(NA)])
        self._t0 = np.r_[np.arange(n) * self.h, self.t_f]
        t = ca.SX.sym("t")
        edges = ca.DM(self._t0[1:])
        x = [ca.pw_const(t, edges, ca.DM(self._coef[:, j])) for j in range(3 * NA)]
        u = [ca.pw_const(t, edges, ca.DM(self._jerk[:, j])) for j in range(NA)]
        s = ca.fmax(t - ca.pw_const(t, edges, ca.DM(self._t0)), 0.0)
        q = ca.vertcat(*[x[j] + x[NA + j] * s + x[2 * NA + j] * s**2 / 2 + u[j] * s**3 / 6 for j in range(NA)])
        v = ca.vertcat(*[x[NA + j] + x[2 * NA + j] * s + u[j] * s**2 / 2 for j in range(NA)])
        a = ca.vertcat(*[x[2 * NA + j] + u[j] * s for j in range(NA)])
        self._fn = ca.Function("cubic_spline_motion", [t], [q, v, a])

    def symbolic(self, t):
        """(qa, qad, qadd), each a CasADi 4-vector, in the scalar ``t`` [s]."""
        return tuple(self._fn(t))

    def evaluate(self, ts):
        """(qa, qad, qadd), each (N, 4), at times ``ts`` (N,) [s]."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        k = np.clip(np.searchsorted(self._t0, ts, side="right") - 1, 0, len(self._t0) - 1)
        s = np.clip(ts - self._t0[k], 0.0, None)[:, None]
        x, u = self._coef[k], self._jerk[k]
        q, v, a = x[:, :NA], x[:, NA:2 * NA], x[:, 2 * NA:]
        return q + v * s + a * s**2 / 2 + u * s**3 / 6, v + a * s + u * s**2 / 2, a + u * s


class PathMotion:
    """The joints on the straight joint-space path qa(s) = qa_start + s (qa_end - qa_start), s in [0, 1],
    under a piecewise constant path acceleration (TOPP-RA's profile, ``slewing.topp``).

    Parameters
    ----------
    qa_start, qa_end : (4,)
        Joints at s = 0 and s = 1 [rad].
    ss : (n + 1,)
        Path positions of the grid, increasing from 0 to 1 [-].
    sds : (n + 1,)
        Path speed at each grid point [1/s], >= 0, zero at both ends; on interval k the path acceleration is
        (sds[k+1]^2 - sds[k]^2) / (2 (ss[k+1] - ss[k])) and the interval lasts 2 (ss[k+1] - ss[k]) /
        (sds[k] + sds[k+1]) (exact for a constant acceleration).
    """

    def __init__(self, qa_start, qa_end, ss, sds):
        self.qa_start, self.qa_end = np.asarray(qa_start, dtype=float), np.asarray(qa_end, dtype=float)
        ss, sds = np.asarray(ss, dtype=float), np.asarray(sds, dtype=float)
        if self.qa_start.shape != (NA,) or self.qa_end.shape != (NA,):
            raise SwingfreeError(f"PathMotion needs two joint vectors of {NA} entries")
        if ss.ndim != 1 or ss.shape != sds.shape or ss.size < 2 or abs(ss[0]) > 1e-12 or abs(ss[-1] - 1) > 1e-12 \
                or np.any(np.diff(ss) <= 0):
            raise SwingfreeError("PathMotion needs increasing path positions from 0 to 1 and a speed at each")
        mean = sds[:-1] + sds[1:]
        if not np.all(np.isfinite(sds)) or np.any(sds < 0) or np.any(mean <= 0):
            raise SwingfreeError("PathMotion needs finite path speeds >= 0 that never stop inside the path")
        ds = np.diff(ss)
        dts = 2.0 * ds / mean
        self.sdds = (sds[1:] ** 2 - sds[:-1] ** 2) / (2.0 * ds)      # (n,) [1/s^2]
        self.ts = np.r_[0.0, np.cumsum(dts)]                          # (n + 1,) knot times [s]
        self.ss, self.sds = ss, sds
        self.t_f = self.t_motion = float(self.ts[-1])
        self.breakpoints = tuple(float(v) for v in self.ts)
        # per piece (n + 2: at rest before 0, the n intervals, at rest from t_f on): s, s_d, s_dd at its start
        self._coef = np.column_stack([np.r_[0.0, ss[:-1], 1.0], np.r_[0.0, sds[:-1], 0.0], np.r_[0.0, self.sdds, 0.0]])
        self._t0 = np.r_[0.0, self.ts]
        t = ca.SX.sym("t")
        edges = ca.DM(self.ts)
        s0, v0, a0 = (ca.pw_const(t, edges, ca.DM(self._coef[:, j])) for j in range(3))
        tau = ca.fmax(t - ca.pw_const(t, edges, ca.DM(self._t0)), 0.0)
        delta = ca.DM(self.qa_end - self.qa_start)
        s, sd, sdd = s0 + v0 * tau + a0 * tau**2 / 2, v0 + a0 * tau, a0
        self._fn = ca.Function("path_motion", [t], [ca.DM(self.qa_start) + s * delta, sd * delta, sdd * delta])

    def path(self, ts):
        """(s, sd, sdd), each (N,), at times ``ts`` (N,) [s]."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        k = np.searchsorted(self.ts, ts, side="right")
        tau = np.clip(ts - self._t0[k], 0.0, None)
        s0, v0, a0 = self._coef[k].T
        return s0 + v0 * tau + a0 * tau**2 / 2, v0 + a0 * tau, a0

    def symbolic(self, t):
        """(qa, qad, qadd), each a CasADi 4-vector, in the scalar ``t`` [s]."""
        return tuple(self._fn(t))

    def evaluate(self, ts):
        """(qa, qad, qadd), each (N, 4), at times ``ts`` (N,) [s]."""
        s, sd, sdd = self.path(ts)
        delta = (self.qa_end - self.qa_start)[None, :]
        return self.qa_start[None, :] + s[:, None] * delta, sd[:, None] * delta, sdd[:, None] * delta
