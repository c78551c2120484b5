"""Online estimation of what the controller does not know: the passive state and the scenario parameters.

An extended Kalman filter on ``[xp, e]``: the passive state
``xp = [theta1, theta5, s, theta1_d, theta5_d, s_d]`` and the relative errors
``e`` of the payload mass, the sling length and the tyres' stiffness and
damping, ``theta = theta_nominal (1 + e)`` (``model.SCENARIO_PARAMS`` order:
m5, L6x, k, b). The process model is the controller's own period model
(``stepmodel.StepModel``): the passive dynamics under the commanded task
motion, with the parameters as inputs; its Jacobians with respect to xp and
theta come from the same compiled function, so the filter costs three small
matrix products per period.

What makes each parameter observable:

- the sling length: the payload's pendulum (its frequency sqrt(g / L) and how the hook's
  acceleration drives it);
- the payload mass and the tyre stiffness together: the static pitch and heave of the
  base (force and moment balance on the two tyres give both, because the payload hangs
  away from the machine's centre of mass) and the base's response to the arm's motion;
- the damping: the decay of the base's pitch and heave oscillation (weakly, while the
  arm accelerates).

A gust (a jump of the sling's rate) is not a parameter change: when the swing-rate
innovation exceeds ``gate`` standard deviations (and ``gust_floor``) its prior variance is raised to the
innovation's square before the update, so the state jumps and the parameters do not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SwingfreeError
from .stepmodel import NTH, StepModel

NXP = 6            #: passive state
NE = NTH           #: relative parameter errors
NS = NXP + NE      #: filter state
SWING_RATE = 4     #: index of theta5_d in xp


def _positive(owner: str, obj, names) -> None:
    for name in names:
        v = getattr(obj, name)
        if not (isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) and v > 0):
            raise SwingfreeError(f"{owner}.{name} = {v!r}: expected a finite number > 0")


@dataclass(frozen=True)
class EstimatorSettings:
    """Prior and noise model of the estimator (relative parameter errors are dimensionless)."""

    sigma_mass: float = 0.2          #: initial standard deviation of the payload mass error (0.2: 20 %)
    sigma_sling: float = 0.2         #: initial standard deviation of the sling length error
    sigma_stiffness: float = 0.3     #: initial standard deviation of the tyre stiffness error
    sigma_damping: float = 0.5       #: initial standard deviation of the tyre damping error
    drift: float = 1e-3              #: random walk of each parameter error [1/sqrt(s)]
    swing_noise: float = 1e-3        #: standard deviation of the measured sling angle [rad] (floor 1e-4)
    base_noise: float = 1e-5         #: standard deviation of the measured theta1 [rad] and s [m]
    rate_noise: float = 1e-4         #: standard deviation of the measured rates [rad/s, m/s]
    state_noise: float = 1e-5        #: process noise of the passive rates per period [rad/s, m/s] (model error)
    gate: float = 6.0                #: swing-rate innovation [standard deviations] above which it counts as a gust
    gust_floor: float = 0.01         #: ... and at least this large [rad/s]

    def __post_init__(self):
        _positive("EstimatorSettings", self, ("sigma_mass", "sigma_sling", "sigma_stiffness", "sigma_damping",
                                              "drift", "swing_noise", "base_noise", "rate_noise", "state_noise",
                                              "gate", "gust_floor"))

    @property
    def sigmas(self) -> np.ndarray:
        """Initial standard deviations of e (m5, L6x, k, b)."""
        return np.array([self.sigma_mass, self.sigma_sling, self.sigma_stiffness, self.sigma_damping])


class ParameterEstimator:
    """Extended Kalman filter on the passive state and the relative parameter errors.

    Parameters
    ----------
    step_model : StepModel
        The period model (its ``step_jac`` gives the process Jacobians).
    theta_nominal : array (4,)
        The parameters the controller was given (m5 [kg], L6x [m], k [N/m], b [Ns/m]).
    xp0 : array (6,)
        The first measured passive state.
    settings : EstimatorSettings
    """

    def __init__(self, step_model: StepModel, theta_nominal, xp0, settings: EstimatorSettings | None = None):
        self.model = step_model
        self.settings = s = settings or EstimatorSettings()
        self.theta_nominal = np.asarray(theta_nominal, dtype=float)
        self.x = np.r_[np.asarray(xp0, dtype=float), np.zeros(NE)]
        self.P = np.diag(np.r_[np.full(3, s.base_noise**2), np.full(3, s.rate_noise**2), s.sigmas**2])
        self.R = np.diag(np.square([s.base_noise, max(s.swing_noise, 1e-4), s.base_noise,
                                    s.rate_noise, s.rate_noise, s.rate_noise]))
        self.gusts = 0  #: updates whose swing-rate innovation was treated as a gust

    @property
    def theta(self) -> np.ndarray:
        """The estimated parameters (m5, L6x, k, b) in SI units."""
        return self.theta_nominal * (1.0 + self.x[NXP:])

    @property
    def xp(self) -> np.ndarray:
        """The estimated passive state (6,) at the filter's time."""
        return self.x[:NXP].copy()

    @property
    def sigma(self) -> np.ndarray:
        """Standard deviations of the relative parameter errors (4,)."""
        return np.sqrt(np.diag(self.P)[NXP:])

    @property
    def theta_covariance(self) -> np.ndarray:
        """Covariance (4, 4) of the relative parameter errors e (m5, L6x, k, b)."""
        return self.P[NXP:NXP + NE, NXP:NXP + NE].copy()

    def predict(self, pieces) -> None:
        """Propagate the filter through commanded pieces ``(task state (9,), jerk (3,), duration [s])``."""
        s = self.settings
        for task, jerk, dt in pieces:
            zn, A, _, Pth = self.model.step_jac(np.r_[task, self.x[:NXP]], jerk, self.theta, dt)
            A, Pth = np.asarray(A), np.asarray(Pth)
            F = np.eye(NS)
            F[:NXP, :NXP] = A[9:, 9:]
            F[:NXP, NXP:] = Pth[9:, :] * self.theta_nominal
            self.x[:NXP] = np.asarray(zn).ravel()[9:]
            q = np.r_[np.zeros(3), np.full(3, s.state_noise**2), np.full(NE, s.drift**2 * dt)]
            self.P = F @ self.P @ F.T + np.diag(q)

    def update(self, y) -> None:
        """Correct with a measured passive state ``y`` (6,) (theta1, theta5, s and their rates)."""
        innov = np.asarray(y, dtype=float) - self.x[:NXP]
        i = SWING_RATE
        var = self.P[i, i] + self.R[i, i]
        gust = max(self.settings.gate**2 * var, self.settings.gust_floor**2)
        if innov[i] ** 2 > gust:  # a gust: let the state jump, not the parameters
            self.P[i, :] *= 0.0
            self.P[:, i] *= 0.0
            self.P[i, i] = innov[i] ** 2
            self.gusts += 1
        S = self.P[:NXP, :NXP] + self.R
        gain = np.linalg.solve(S, self.P[:NXP, :]).T  # (NS, 6)
        self.x = self.x + gain @ innov
        self.P = self.P - gain @ self.P[:NXP, :]
        self.P = 0.5 * (self.P + self.P.T)
        self.x[NXP:] = np.clip(self.x[NXP:], -0.8, 2.0)

    def forecast(self, pieces) -> np.ndarray:
        """The passive state (6,) after the commanded ``pieces`` from the filter's estimate (which is kept)."""
        xp = self.x[:NXP].copy()
        for task, jerk, dt in pieces:
            xp = np.asarray(self.model.step(np.r_[task, xp], jerk, self.theta, dt)).ravel()[9:]
        return xp
