"""The arm as the controller sees it: position servos that lag their set-points, and the lead that undoes it.

A hydraulic joint with a proportional valve is, to first order, a position servo
``q_d = (q_set - q) / tau``: it runs about ``tau * q_d`` behind its set-point, which
distorts the hook's acceleration exactly where the payload's pendulum is sensitive
(at 2.4 rad/s a lag of 0.2 s shifts the phase by 26 deg). The controller wants the
joints to follow a *desired* motion ``q_des`` (its task-space plan through the IK),
so it sends the lead-compensated set-point

    q_set = q_des + tau_hat * q_des_d,

which the servo turns back into ``q = q_des`` when ``tau_hat = tau`` (the error then obeys
``e_d = -e / tau``). ``tau_hat`` is identified online from the joint encoders
(``LagIdentifier``): over each interval between two measurements the servo law gives

    tau (q_b - q_a) = integral of (q_set - q) dt,

one linear equation per joint in tau, with the set-points known exactly (the
commands) and q measured at both ends (the integral of q by the trapezoid rule).
The least-squares estimate over every interval, with the encoder noise's share of
``sum (q_b - q_a)^2`` removed, is ``tau_hat``; it is used once the joints have moved
enough (``min_travel``) and is clipped to ``[0, max_lag]``. On an ideal arm it
converges to 0 (the set-point is then the desired motion).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SwingfreeError


@dataclass(frozen=True)
class LagSettings:
    """How the controller compensates the joints' servo lag."""

    identify: bool = True      #: identify the lag online from the encoders (False: use ``prior`` throughout)
    prior: float = 0.0         #: the lag assumed until it is identified [s]
    max_lag: float = 0.5       #: largest lag it believes [s]
    min_travel: float = 0.004  #: root-sum-square joint travel [rad] over the intervals before the estimate is used
    joint_noise: float = 0.0   #: standard deviation of the encoders [rad] (its share of the travel is removed)
    lead_rate: float = 0.5     #: how fast the lead follows the identified lag [s/s] (the set-points stay smooth)
    tolerance: float = 0.003   #: the arm is where it was told within this [rad] (+ 4 encoder sigmas): else the
    #: estimator corrects its state only (the model's arm is not the real one)

    def __post_init__(self):
        for name in ("prior", "max_lag", "min_travel", "joint_noise", "lead_rate", "tolerance"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v >= 0):
                raise SwingfreeError(f"LagSettings.{name} = {v!r}: expected a finite number >= 0")
        if self.prior > self.max_lag:
            raise SwingfreeError(f"LagSettings.prior = {self.prior}: expected at most max_lag = {self.max_lag}")


class LagIdentifier:
    """Least-squares estimate of the servo time constant from measured joints (see the module docstring).

    Parameters
    ----------
    settings : LagSettings
    """

    def __init__(self, settings: LagSettings | None = None):
        self.settings = settings or LagSettings()
        self._last = None         # (t, q) of the last measurement
        self._yy = 0.0            # sum of (q_b - q_a)^2
        self._py = 0.0            # sum of integral (q_set - q) dt * (q_b - q_a)
        self._n = 0               # joint-intervals seen
        self.tau = self.settings.prior  #: the current estimate [s]
        self.identified = not self.settings.identify  #: the estimate rests on enough travel (or is not identified)

    def on_track(self, error: float) -> bool:
        """Whether the lag is known (identified, or told) and a measured tracking error [rad] (the largest
        joint's) is within the tolerance: the arm is then where the controller's model puts it."""
        known = self.identified or self.settings.prior > 0
        return known and error <= self.settings.tolerance + 4.0 * self.settings.joint_noise

    def observe(self, t: float, q, setpoint_integral) -> None:
        """Take the joints ``q`` (3,) [rad] measured at ``t`` [s].

        ``setpoint_integral(t_a, t_b)`` returns the integral of the set-points (3,) [rad s] that were sent
        over [t_a, t_b].
        """
        q = np.asarray(q, dtype=float)
        if self._last is not None and t > self._last[0] + 1e-12 and self.settings.identify:
            t_a, q_a = self._last
            y = q - q_a
            phi = np.asarray(setpoint_integral(t_a, t), dtype=float) - (t - t_a) * (q + q_a) / 2
            self._yy += float(y @ y)
            self._py += float(phi @ y)
            self._n += y.size
            excess = self._yy - self._n * 2 * self.settings.joint_noise**2
            if excess > self.settings.min_travel**2:
                self.tau = float(np.clip(self._py / excess, 0.0, self.settings.max_lag))
                self.identified = True
        self._last = (float(t), q)


#: longest piece [s] of the lagging arm's motion given to the period model (its jerk is not constant)
ARM_SUBSTEP = 0.01


def _response(coef, tau: float, p0, s: float) -> np.ndarray:
    """Position, rate, acceleration and jerk (4, 3) at ``s`` of the first-order filter p_d = (c(s) - p) / tau
    from p(0) = p0, for a cubic input c(s) = sum coef[i] s^i (coef (4, 3)): the particular solution
    P = c - tau c_d + tau^2 c_dd - tau^3 c_ddd plus the decaying free response."""
    c0, c1, c2, c3 = coef
    P = [c0 - tau * c1 + 2 * tau**2 * c2 - 6 * tau**3 * c3,  # the particular solution's Taylor coefficients
         c1 - 2 * tau * c2 + 6 * tau**2 * c3, c2 - 3 * tau * c3, c3]
    e = math.exp(-s / tau)
    free = np.asarray(p0, float) - P[0]
    pos = P[0] + P[1] * s + P[2] * s**2 + P[3] * s**3 + free * e
    vel = P[1] + 2 * P[2] * s + 3 * P[3] * s**2 - free * e / tau
    acc = 2 * P[2] + 6 * P[3] * s + free * e / tau**2
    jerk = 6 * P[3] - free * e / tau**3
    return np.array([pos, vel, acc, jerk])


class ArmModel:
    """The arm's task-space motion as the controller models it: a first-order servo of time constant ``tau``
    [s] on the commanded set-points (the desired cubic led by the command's ``lead``), exact for the cubic
    input (``_response``). The joint-space servo is taken as one in task space (the IK is smooth and the
    lag's error small). The arm's position at each command's start is cached; ``tau`` is fixed for an instance.
    """

    def __init__(self, tau: float, p0):
        self.tau = float(tau)
        self._starts = {0.0: np.asarray(p0, float).copy()}  # command start time -> arm position there

    @staticmethod
    def _coef(c) -> np.ndarray:
        """The set-point's cubic in s = t - t0 (4, 3): the desired cubic plus (lead + lead_rate s) times its rate."""
        x, u, lead, r = c.task, c.jerk, c.lead, c.lead_rate
        return np.array([x[0:3] + lead * x[3:6], x[3:6] + lead * x[6:9] + r * x[3:6],
                         x[6:9] / 2 + lead * u / 2 + r * x[6:9], u / 6 + r * u / 2])

    def _start(self, c) -> np.ndarray:
        key = round(c.t0, 9)
        if key not in self._starts:
            raise KeyError(f"the arm's state at t = {c.t0} s is not known: commands must be followed in order")
        return self._starts[key]

    def state(self, c, t: float) -> np.ndarray:
        """Position, rate, acceleration and jerk (12,) of the arm at ``t`` within command ``c``'s period."""
        coef, p0 = self._coef(c), self._start(c)
        end = round(c.t1, 9)
        if end not in self._starts:
            self._starts[end] = _response(coef, self.tau, p0, c.t1 - c.t0)[0]
        return _response(coef, self.tau, p0, t - c.t0).ravel()

    def pieces(self, c, t_a: float, t_b: float) -> list:
        """(task state (9,), jerk (3,), duration [s]) sub-pieces of the arm's motion over [t_a, t_b] within ``c``:
        each starts at the exact state; its constant jerk makes its acceleration end exactly."""
        n = max(1, math.ceil((t_b - t_a) / ARM_SUBSTEP - 1e-9))
        ts = np.linspace(t_a, t_b, n + 1)
        states = [self.state(c, t).reshape(4, 3) for t in ts]
        return [(np.r_[a[0], a[1], a[2]], (b[2] - a[2]) / (t1 - t0), t1 - t0)
                for a, b, t0, t1 in zip(states[:-1], states[1:], ts[:-1], ts[1:])]
