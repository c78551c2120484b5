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
    min_travel: float = 0.05   #: root-sum-square joint travel [rad] over the intervals before the estimate is used
    joint_noise: float = 0.0   #: standard deviation of the encoders [rad] (its share of the travel is removed)

    def __post_init__(self):
        for name in ("prior", "max_lag", "min_travel", "joint_noise"):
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
        self.joint_noise = self.settings.joint_noise
        self._last = None         # (t, q) of the last measurement
        self._yy = 0.0            # sum of (q_b - q_a)^2
        self._py = 0.0            # sum of integral (q_set - q) dt * (q_b - q_a)
        self._n = 0               # joint-intervals seen
        self.tau = self.settings.prior  #: the current estimate [s]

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
            excess = self._yy - self._n * 2 * self.joint_noise**2
            if excess > self.settings.min_travel**2:
                self.tau = float(np.clip(self._py / excess, 0.0, self.settings.max_lag))
        self._last = (float(t), q)
