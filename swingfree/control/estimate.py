"""Online estimation of what the controller does not know: the passive state, the scenario parameters and the
sling-angle sensor's bias.

An extended Kalman filter on ``[xp, e, b]``: the passive state
``xp = [theta1, theta5, s, theta1_d, theta5_d, s_d]``, the relative errors
``e`` of the payload mass, the sling length and the tyres' stiffness and
damping, ``theta = theta_nominal (1 + e)`` (``model.SCENARIO_PARAMS`` order:
m5, L6x, k, b), and the bias ``b`` [rad] of the sling-angle sensor. The process
model is the controller's own period model (``stepmodel.StepModel``): the
passive dynamics under the commanded task motion, with the parameters as inputs;
its Jacobians with respect to xp and theta come from the same compiled function,
so the filter costs three small matrix products per period.

What is measured (``MEASURED``): the base's pitch theta1 and pitch rate (an IMU)
and the sling angle theta5 plus the bias (a sensor at the boom tip). The heave s,
its rate and the swing rate are not measured: the model reconstructs them.

What makes each unknown observable:

- the bias: the payload swings about the vertical, which the model knows from the
  joints, whatever the sensor says;
- the sling length: the payload's pendulum (its frequency sqrt(g / L) and how the hook's
  acceleration drives it);
- the payload mass and the tyre stiffness together: the base's static pitch and its
  response to the arm's motion and to the swing;
- the damping: the decay of the base's pitch oscillation, weakly. With the real bench's noisy pitch and
  sling-angle sensors together the filter's damping ran 40-90 % high (within 1 % with ideal sensors, +7 % with
  either noise alone; the mechanism is not shown), so the model predicted the base's rocking to die out too
  fast and tyres lifted after t_f. So the estimate is held at most ``damping_max`` times the told value (1: never
  more damping than told, the side on which a prediction errs towards more rocking); an estimate below the told
  value (a machine with worn dampers) is used as it is. ``consider`` instead holds a parameter at the told value
  with its uncertainty kept in the covariance (a Schmidt-Kalman filter): measured worse on machines whose
  damping is half the told one.

A gust (a jump of the sling's rate) is not a parameter change: when the swing-angle
innovation exceeds ``gate`` standard deviations (and ``gust_floor``) the prior variance of
the swing rate is raised before the update, so the state moves and the parameters do not.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SwingfreeError
from .stepmodel import NTH, StepModel

NXP = 6            #: passive state
NE = NTH           #: relative parameter errors
BIAS = NXP + NE    #: index of the sensor bias in the filter state
NS = NXP + NE + 1  #: filter state
SWING_RATE = 4     #: index of theta5_d in xp
#: the model's own error in the measured values (``MEASURED`` order) [rad, rad/s, rad]: the noise floor
MODEL_ERROR = np.array([5e-5, 5e-4, 5e-4])
#: the model's own error in a measured boom torque [N m] (its floor)
LOAD_ERROR = 500.0
#: measured entries of the filter state: theta1, theta1_d and theta5 (+ the bias)
MEASURED = (0, 3, 1)
#: the names of the relative parameter errors e, in their order
PARAMETER_NAMES = ("mass", "sling", "stiffness", "damping")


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
    sigma_bias: float = 0.0175       #: initial standard deviation of the sling-angle sensor's bias [rad] (1 deg)
    sigma_heave: float = 0.02        #: initial standard deviation of the unmeasured heave s [m] and its rate [m/s]
    sigma_swing_rate: float = 0.05   #: initial standard deviation of the unmeasured swing rate [rad/s]
    drift: float = 1e-3              #: random walk of each parameter error [1/sqrt(s)]
    bias_drift: float = 5e-4         #: random walk of the sensor bias [rad/sqrt(s)] (what a passing gust leaves)
    swing_noise: float = 1e-3        #: standard deviation of the measured sling angle [rad] (floor 2e-4)
    pitch_noise: float = 1e-5        #: standard deviation of the measured theta1 [rad] (floor 2e-5)
    pitch_rate_noise: float = 1e-4   #: standard deviation of the measured theta1_d [rad/s] (floor 2e-4)
    state_noise: float = 3e-4        #: process noise of the base's rates per period [rad/s, m/s] (model error)
    swing_state_noise: float = 2e-4  #: process noise of the swing rate per period [rad/s] (unmeasured forces)
    load_noise: float | None = None  #: standard deviation of a measured boom torque [N m] (None: no load sensor)
    gate: float = 4.0                #: swing-angle innovation [standard deviations] above which it counts as a gust
    gust_floor: float = 0.005        #: ... and at least this large [rad]
    state_only: float = 2.0          #: above this many standard deviations the update corrects the state only
    consider: tuple = ()             #: parameters (``PARAMETER_NAMES``) held at the told value with their
    #: uncertainty kept in the covariance (a Schmidt-Kalman filter)
    damping_max: float = 1.0         #: the damping estimate at most this times the told value (see the docstring)

    def __post_init__(self):
        _positive("EstimatorSettings", self, ("sigma_mass", "sigma_sling", "sigma_stiffness", "sigma_damping",
                                              "sigma_bias", "sigma_heave", "sigma_swing_rate", "drift", "bias_drift",
                                              "swing_noise", "pitch_noise", "pitch_rate_noise", "state_noise",
                                              "swing_state_noise", "gate", "gust_floor", "state_only", "damping_max"))
        if self.load_noise is not None:
            _positive("EstimatorSettings", self, ("load_noise",))
        if not (isinstance(self.consider, tuple) and set(self.consider) <= set(PARAMETER_NAMES)
                and len(set(self.consider)) == len(self.consider)):
            raise SwingfreeError(f"EstimatorSettings.consider = {self.consider!r}: expected a tuple of distinct "
                                 f"names from {list(PARAMETER_NAMES)}")

    @property
    def sigmas(self) -> np.ndarray:
        """Initial standard deviations of e (m5, L6x, k, b)."""
        return np.array([self.sigma_mass, self.sigma_sling, self.sigma_stiffness, self.sigma_damping])

    @property
    def learned(self) -> np.ndarray:
        """(NS,) 1 for a filter state the updates correct, 0 for a considered parameter (``consider``)."""
        learned = np.ones(NS)
        learned[[NXP + PARAMETER_NAMES.index(name) for name in self.consider]] = 0.0
        return learned

    @property
    def error_max(self) -> np.ndarray:
        """Upper bounds (4,) of the relative errors e (m5, L6x, k, b)."""
        return np.array([2.0, 2.0, 2.0, min(2.0, self.damping_max - 1.0)])

    @property
    def noise(self) -> np.ndarray:
        """Standard deviations of the measured values (``MEASURED`` order), with their floors."""
        return np.maximum([self.pitch_noise, self.pitch_rate_noise, self.swing_noise], MODEL_ERROR)


class ParameterEstimator:
    """Extended Kalman filter on the passive state, the relative parameter errors and the sensor bias.

    A gust's prior: an unexplained swing angle of ``a`` [rad] gives the swing rate a variance of
    ``(model_rate a)^2`` (``model_rate`` about the pendulum's frequency [rad/s]).

    Parameters
    ----------
    step_model : StepModel
        The period model (its ``step_jac`` gives the process Jacobians).
    theta_nominal : array (4,)
        The parameters the controller was given (m5 [kg], L6x [m], k [N/m], b [Ns/m]).
    xp0 : array (6,)
        The prior of the passive state: the first measured theta1, theta1_d and theta5 (biased), the static
        heave of the told machine, no heave rate and the told initial swing rate.
    settings : EstimatorSettings
    """

    model_rate = 3.0  #: [rad/s]

    def __init__(self, step_model: StepModel, theta_nominal, xp0, settings: EstimatorSettings | None = None):
        self.model = step_model
        self.settings = s = settings or EstimatorSettings()
        self.theta_nominal = np.asarray(theta_nominal, dtype=float)
        self.x = np.r_[np.asarray(xp0, dtype=float), np.zeros(NE), 0.0]
        noise = s.noise
        self.R = np.diag(noise**2)
        sd = np.array([noise[0], np.hypot(noise[2], s.sigma_bias), s.sigma_heave, noise[1], s.sigma_swing_rate,
                       s.sigma_heave])
        self.P = np.diag(np.r_[sd**2, s.sigmas**2, s.sigma_bias**2])
        self.P[1, BIAS] = self.P[BIAS, 1] = -s.sigma_bias**2  # theta5 = measured - bias
        self.H = np.zeros((len(MEASURED), NS))
        for row, i in enumerate(MEASURED):
            self.H[row, i] = 1.0
        self.H[2, BIAS] = 1.0
        self.gusts = 0  #: updates whose swing-angle innovation was treated as a gust
        self.state_only_updates = 0  #: updates that corrected the passive state only
        self._learning = True
        self._prior_sd = sd
        self._learned = s.learned

    @property
    def theta(self) -> np.ndarray:
        """The estimated parameters (m5, L6x, k, b) in SI units."""
        return self.theta_nominal * (1.0 + self.x[NXP:NXP + NE])

    @property
    def xp(self) -> np.ndarray:
        """The estimated passive state (6,) at the filter's time."""
        return self.x[:NXP].copy()

    @property
    def bias(self) -> float:
        """The estimated sling-angle sensor bias [rad]."""
        return float(self.x[BIAS])

    @property
    def sigma(self) -> np.ndarray:
        """Standard deviations of the relative parameter errors (4,)."""
        return np.sqrt(np.diag(self.P)[NXP:NXP + NE])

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
            F[:NXP, NXP:NXP + NE] = Pth[9:, :] * self.theta_nominal
            self.x[:NXP] = np.asarray(zn).ravel()[9:]
            q = np.r_[np.zeros(3), s.state_noise**2, s.swing_state_noise**2, s.state_noise**2,
                      np.full(NE, s.drift**2 * dt), s.bias_drift**2 * dt]
            self.P = F @ self.P @ F.T + np.diag(q)

    def innovation(self, y) -> np.ndarray:
        """Measured minus predicted values (3,) of ``MEASURED`` for a measurement ``y`` (3,)."""
        return np.asarray(y, dtype=float) - self.H @ self.x

    def update(self, y, learn: bool = True) -> None:
        """Correct with the measured theta1 [rad], theta1_d [rad/s] and (biased) theta5 [rad], ``y`` (3,).

        ``learn = False`` corrects the passive state only (the parameters and the bias keep their estimate and
        covariance): for a measurement the model cannot explain, e.g. while the arm is not where it was told.
        """
        if learn and not self._learning:  # what the state-only updates left unexplained is the state's, not theirs
            self._reopen_state()
        self._learning = learn
        innov = self.innovation(y)
        S = self.H @ self.P @ self.H.T + self.R
        gust = max(self.settings.gate**2 * S[2, 2], self.settings.gust_floor**2)
        if innov[2] ** 2 > gust:  # a gust: let the swing move, not the parameters
            for i, scale in ((1, 1.0), (SWING_RATE, self.model_rate)):
                self.P[i, :] *= 0.0
                self.P[:, i] *= 0.0
                self.P[i, i] = (innov[2] * scale) ** 2
            self.gusts += 1
            S = self.H @ self.P @ self.H.T + self.R
        gain = np.linalg.solve(S, self.H @ self.P).T  # (NS, 3)
        if not learn or innov[2] ** 2 > self.settings.state_only**2 * S[2, 2]:  # the state moves, not the unknowns
            gain[NXP:] = 0.0
            self.state_only_updates += 1
        self._correct(gain, self.H, self.R, innov)

    def _correct(self, gain, H, R, innov) -> None:
        """x += gain innov and the covariance by the Joseph form (right for any gain, e.g. a state-only one);
        gain (NS, m), H (m, NS), R (m, m), innov (m,)."""
        gain = gain * self._learned[:, None]  # a considered parameter keeps its value; the covariance knows it
        self.x = self.x + gain @ innov
        IKH = np.eye(NS) - gain @ H
        self.P = IKH @ self.P @ IKH.T + gain @ R @ gain.T
        self.P = 0.5 * (self.P + self.P.T)
        self.x[NXP:NXP + NE] = np.clip(self.x[NXP:NXP + NE], -0.8, self.settings.error_max)

    def _reopen_state(self) -> None:
        """The passive state's covariance widened by its prior, uncorrelated with the unknowns."""
        P = self.P
        P[:NXP, NXP:] = 0.0
        P[NXP:, :NXP] = 0.0
        P[:NXP, :NXP] += np.diag(self._prior_sd**2)

    def update_load(self, tau2: float, task, learn: bool = True) -> None:
        """Correct with a measured boom torque ``tau2`` [N m] with the arm's task state ``task`` (9,) at the
        filter's time (a scalar update after ``update``; its noise is ``load_noise``, floor ``LOAD_ERROR``)."""
        tau, dz, dth = self.model.load(np.r_[np.asarray(task, float), self.x[:NXP]], self.theta)
        H = np.zeros((1, NS))
        H[0, :NXP] = np.asarray(dz).ravel()[9:]
        H[0, NXP:NXP + NE] = np.asarray(dth).ravel() * self.theta_nominal
        r = max(self.settings.load_noise or 0.0, LOAD_ERROR) ** 2
        innov = float(tau2) - float(np.asarray(tau).item())
        S = (H @ self.P @ H.T).item() + r
        gain = self.P @ H.T / S  # (NS, 1)
        if not learn or innov**2 > self.settings.state_only**2 * S:
            gain[NXP:] = 0.0
        self._correct(gain, H, np.array([[r]]), np.array([innov]))

    def nees(self, truth) -> float:
        """Normalised estimation error squared of the filter state against ``truth`` (NS,)."""
        e = np.asarray(truth, dtype=float) - self.x
        return float(e @ np.linalg.solve(self.P, e))

    def forecast(self, pieces) -> np.ndarray:
        """The passive state (6,) after the commanded ``pieces`` from the filter's estimate (which is kept)."""
        xp = self.x[:NXP].copy()
        for task, jerk, dt in pieces:
            xp = np.asarray(self.model.step(np.r_[task, xp], jerk, self.theta, dt)).ravel()[9:]
        return xp
