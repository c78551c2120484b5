"""The closed loop a machine's controller embeds: the nominal plan tracked on a machine that is not the model.

- ``stepmodel``: the machine over one control period (compiled CasADi functions);
- ``estimate``: the extended Kalman filter on the passive state, the scenario parameters and the sensor bias;
- ``mpc``: the linear time-varying tracking MPC (one condensed QP per period);
- ``command``: ``Command``, one period's set-points;
- ``actuators``: the joints' servo lag, identified online, and the lead that undoes it;
- ``limiter``: the predictive stability limiter (its monitor, levels and safe manoeuvre);
- ``controller``: ``Controller``, its ``Measurement`` and ``Command``, the last guard and the landing.
"""

from .actuators import LagIdentifier, LagSettings
from .command import Command
from .controller import Controller, ControllerSettings, Measurement
from .estimate import EstimatorSettings, ParameterEstimator
from .limiter import LimiterSettings
from .mpc import MPCSettings, TrackingMPC

__all__ = ["Command", "Controller", "ControllerSettings", "EstimatorSettings", "LagIdentifier", "LagSettings",
           "LimiterSettings", "MPCSettings", "Measurement", "ParameterEstimator", "TrackingMPC"]
