"""Model validation against measured joint torques (the paper's small-scale experiment, Fig. 13).

Given measured actuated joint trajectories and the driving torques measured
with them (e.g. from cylinder pressures), simulate the model along the
measured motion and compare its torques (17) with the measured ones.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .model import Excavator
from .simulate import SimulationSettings, simulate
from .trajectories import SampledTrajectory


@dataclass(frozen=True)
class TorqueValidation:
    """Predicted vs measured driving torques on the measured time grid."""

    ts: np.ndarray           #: (N,) [s]
    predicted: np.ndarray    #: (N, 3) tau2..tau4 of the model [N m]
    measured: np.ndarray     #: (N, 3) measured tau2..tau4 [N m]
    rmse: np.ndarray         #: (3,) root mean square error per joint [N m]
    nrmse: np.ndarray        #: (3,) rmse / RMS of the measured torque per joint

    @property
    def error(self) -> float:
        """One number: the largest normalised RMS error over the joints."""
        return float(np.max(self.nrmse))


def torque_comparison(model: Excavator, ts, qa, qad, qadd, tau_measured, *, initial_swing: float = 0.0,
                      settings: SimulationSettings | None = None) -> TorqueValidation:
    """Simulate ``model`` along measured joint samples and compare its torques with ``tau_measured``.

    Parameters
    ----------
    ts : (N,) increasing times [s]
    qa, qad, qadd : (N, 3) measured theta2..theta4 [rad] and rates (filtered)
    tau_measured : (N, 3) measured driving torques [N m]
    """
    ts = np.asarray(ts, float)
    traj = SampledTrajectory(ts - ts[0], qa, qad, qadd)
    sim = simulate(model, traj, float(ts[-1] - ts[0]), initial_swing=initial_swing,
                   settings=settings or SimulationSettings())
    predicted = np.column_stack([np.interp(ts - ts[0], sim.ts, sim.tau[:, j]) for j in range(3)])
    measured = np.asarray(tau_measured, float)
    rmse = np.sqrt(np.mean((predicted - measured) ** 2, axis=0))
    nrmse = rmse / np.sqrt(np.mean(measured**2, axis=0))
    return TorqueValidation(ts=ts, predicted=predicted, measured=measured, rmse=rmse, nrmse=nrmse)
