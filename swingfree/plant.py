"""The closed-loop sections of a problem file: the true machine, a disturbance and the sensors.

``[plant]`` is the machine the lift really happens on; the controller is told only
``[payload]`` and ``[supports]``. Every key of these sections is optional (what is
absent is nominal), checked on loading like the rest of the file::

    [plant]          # the true machine
    mass = 2300.0            # kg
    sling_length = 1.7       # m
    stiffness = 5.5e6        # N/m
    damping = 30.0e3         # Ns/m
    [disturbance]    # a gust or a bump: the sling's angular rate jumps at `time`
    time = 4.0               # s
    swing_rate_deg_s = -6.0  # deg/s added to the rate of theta5
    [sensors]
    rate_hz = 20.0           # control and measurement rate (default 20)
    swing_noise_deg = 0.1    # white noise on the measured sling angle (default 0)
    delay_s = 0.05           # measurement delay (default 0)
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ProblemError

_NUM = (int, float)

#: section -> key -> (types, check, description), as ``problem._SCHEMA``
SCHEMA: dict[str, dict[str, tuple]] = {
    "plant": {
        "mass": (_NUM, lambda v: v > 0, "true payload mass [kg], > 0"),
        "sling_length": (_NUM, lambda v: v > 0, "true sling length [m], > 0"),
        "stiffness": (_NUM, lambda v: v > 0, "true support stiffness [N/m], > 0"),
        "damping": (_NUM, lambda v: v >= 0, "true support damping [Ns/m], >= 0"),
    },
    "disturbance": {
        "time": (_NUM, lambda v: v >= 0 and math.isfinite(v), "time of the jump of the sling's rate [s], >= 0"),
        "swing_rate_deg_s": (_NUM, math.isfinite, "rate added to theta5 at that time [deg/s]"),
    },
    "sensors": {
        "rate_hz": (_NUM, lambda v: 1.0 <= v <= 1000.0, "control and measurement rate [Hz], in [1, 1000]"),
        "swing_noise_deg": (_NUM, lambda v: 0 <= v <= 10, "sling-angle noise std [deg], in [0, 10]"),
        "delay_s": (_NUM, lambda v: v >= 0 and math.isfinite(v), "measurement delay [s], >= 0"),
    },
}


@dataclass(frozen=True)
class PlantSpec:
    """The true machine's scenario values; None keeps the nominal one."""

    mass: float | None = None          #: payload mass m5 [kg]
    sling_length: float | None = None  #: sling length L6x [m]
    stiffness: float | None = None     #: support stiffness k [N/m]
    damping: float | None = None       #: support damping b [Ns/m]

    def overrides(self) -> dict:
        """The ``ExcavatorParams`` fields it changes."""
        names = {"mass": "m5", "sling_length": "L6x", "stiffness": "k", "damping": "b"}
        return {names[k]: float(v) for k, v in vars(self).items() if v is not None}


@dataclass(frozen=True)
class Disturbance:
    """At ``time`` [s] the sling's angular rate jumps by ``swing_rate`` [rad/s]."""

    time: float        #: [s]
    swing_rate: float  #: [rad/s]


@dataclass(frozen=True)
class Sensors:
    """What the loop measures and how."""

    rate_hz: float = 20.0     #: control and measurement rate [Hz]
    swing_noise: float = 0.0  #: std of the white noise on the measured sling angle [rad]
    delay: float = 0.0        #: measurement delay [s]

    @property
    def period(self) -> float:
        """Control period [s]."""
        return 1.0 / self.rate_hz


@dataclass(frozen=True)
class ClosedLoopSpec:
    """The parsed [plant], [disturbance] and [sensors] sections."""

    plant: PlantSpec | None = None             #: None: no [plant] section (the plant is the nominal machine)
    disturbance: Disturbance | None = None     #: None: no disturbance
    sensors: Sensors = Sensors()               #: the sensors (defaults without a [sensors] section)


def closed_loop_spec(sections: dict, t_f: float, t_end: float, where: str = "") -> ClosedLoopSpec | None:
    """The closed-loop spec from the validated sections present in the file (None if it has none of them).

    Checks what needs the motion: the delay is shorter than the motion, the
    disturbance happens within the simulated time, and the motion is a whole
    number of control periods.
    """
    if not any(k in sections for k in SCHEMA):
        return None
    plant, dist, sens = (sections.get(k, {}) for k in ("plant", "disturbance", "sensors"))
    sensors = Sensors(float(sens.get("rate_hz", 20.0)), math.radians(sens.get("swing_noise_deg", 0.0)),
                      float(sens.get("delay_s", 0.0)))
    if sensors.delay >= t_f:
        raise ProblemError(f"{where}[sensors] delay_s = {sensors.delay} is out of range: expected a delay shorter "
                           f"than the motion ({t_f} s)")
    periods = t_f * sensors.rate_hz
    if abs(periods - round(periods)) > 1e-6 * max(periods, 1.0) or round(periods) < 3:
        raise ProblemError(f"{where}[sensors] rate_hz = {sensors.rate_hz}: the motion ({t_f} s) must last a whole "
                           f"number (>= 3) of control periods")
    disturbance = None
    if dist:
        missing = [k for k in ("time", "swing_rate_deg_s") if k not in dist]
        if missing:
            raise ProblemError(f"{where}[disturbance] lacks {missing}; required: time, swing_rate_deg_s")
        if not dist["time"] < t_end:
            raise ProblemError(f"{where}[disturbance] time = {dist['time']} is out of range: expected a time "
                               f"before the end of the run ({t_end} s)")
        disturbance = Disturbance(float(dist["time"]), math.radians(dist["swing_rate_deg_s"]))
    spec_plant = PlantSpec(**{k: float(v) for k, v in plant.items()}) if "plant" in sections else None
    return ClosedLoopSpec(spec_plant, disturbance, sensors)
