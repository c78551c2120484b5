"""The closed-loop sections of a problem file: the true machine, a disturbance and the sensors.

``[plant]`` is the machine the lift really happens on; the controller is told only
the nominal sections (``[payload]``, ``[supports]``, ``[initial]``, ``[actuators]``,
``[sensors]``' noise levels — never the bias). Every key of these sections is optional
(what is absent is nominal or ideal), checked on loading like the rest of the file::

    [actuators]      # the joints as the controller is told them
    time_constant_s = 0.15           # the servos' lag [s] (default 0: ideal); identified online from there
    [plant]          # the true machine
    mass = 2300.0                    # kg
    sling_length = 1.7               # m
    stiffness = 5.5e6                # N/m
    damping = 30.0e3                 # Ns/m
    swing_deg = -8.0                 # the true initial swing [deg] (default: [initial] swing_deg)
    actuator_time_constant_s = 0.2   # each joint a first-order position servo [s] (default: as told)
    joint_speed_limit = [0.6, 0.8, 1.0]  # |q_d| of theta2..4 clipped there [rad/s] (none)
    sling_stiffness = 2.0e6          # an elastic sling [N/m] (rigid)
    [disturbance]    # a gust: the sling's rate jumps at `time`, and/or a force on the payload from `time`
    time = 4.0                       # s
    swing_rate_deg_s = -6.0          # deg/s added to the rate of theta5
    force_N = 300.0                  # horizontal force on the payload [N] (+x: away from the machine) ...
    duration_s = 1.5                 # ... over this interval [s]
    [sensors]        # one rate for every sensor
    rate_hz = 20.0                   # control and measurement rate (default 20)
    delay_s = 0.05                   # measurement delay (default 0)
    swing_noise_deg = 0.2            # sling-angle sensor at the boom tip: white noise (default 0) ...
    swing_bias_deg = 0.3             # ... and a constant bias, unknown to the controller (default 0)
    pitch_noise_deg = 0.02           # base IMU: pitch angle noise (default 0) ...
    pitch_rate_noise_deg_s = 0.1     # ... and pitch rate noise (default 0)
    joint_noise_deg = 0.05           # boom, stick and bucket encoders (default 0)
    boom_torque_noise_kNm = 2.0      # a load sensor: the boom's torque from its cylinders' pressure (default: none)
    seed = 0                         # noise seed (default 0; the CLI's --seed overrides it)
    latency = "fixed"                # "fixed": a command applies one period after its update; "measured":
                                     # at the first period boundary after its measured compute time
"""

from __future__ import annotations

import math
from dataclasses import dataclass

from .errors import ProblemError

_NUM = (int, float)
LATENCIES = ("fixed", "measured")


def _speeds(v) -> bool:
    return len(v) == 3 and all(isinstance(x, _NUM) and not isinstance(x, bool) and math.isfinite(x) and x > 0
                               for x in v)


def _is_relief(v) -> bool:
    """One pressure in (0, 100] MPa, or a list of three."""
    values = v if isinstance(v, list) else [v]
    return (not isinstance(v, list) or len(v) == 3) and all(
        isinstance(p, _NUM) and not isinstance(p, bool) and math.isfinite(p) and 0 < p <= 100 for p in values)


def _is_volume(v) -> bool:
    """One volume in (0, 100] l, or a list of three."""
    values = v if isinstance(v, list) else [v]
    return (not isinstance(v, list) or len(v) == 3) and all(
        isinstance(x, _NUM) and not isinstance(x, bool) and math.isfinite(x) and 0 < x <= 100 for x in values)


def _noise(limit: float):
    return lambda v: 0 <= v <= limit


#: section -> key -> (types, check, description), as ``problem._SCHEMA``
SCHEMA: dict[str, dict[str, tuple]] = {
    "actuators": {
        "time_constant_s": (_NUM, lambda v: 0 <= v <= 2.0,
                            "the joints' servo lag the controller is told [s], in [0, 2] (0: ideal)"),
    },
    "plant": {
        "mass": (_NUM, lambda v: v > 0, "true payload mass [kg], > 0"),
        "sling_length": (_NUM, lambda v: v > 0, "true sling length [m], > 0"),
        "stiffness": (_NUM, lambda v: v > 0, "true support stiffness [N/m], > 0"),
        "damping": (_NUM, lambda v: v >= 0, "true support damping [Ns/m], >= 0"),
        "swing_deg": (_NUM, lambda v: -60 <= v <= 60, "true initial swing [deg], in [-60, 60]"),
        "actuator_time_constant_s": (_NUM, lambda v: 0 <= v <= 2.0,
                                     "true time constant of the joints' position servos [s], in [0, 2] (0: ideal)"),
        "joint_speed_limit": (list, _speeds, "speed limits of theta2..4 [rad/s]: three finite numbers > 0"),
        "sling_stiffness": (_NUM, lambda v: 1e4 <= v <= 1e10, "axial stiffness of the sling [N/m], in [1e4, 1e10]"),
        # the true hydraulics (with [hydraulics] only): where they differ from what planner and controller are told
        "relief_pressure_MPa": ((int, float, list), _is_relief, "true main relief pressure [MPa]: one number in "
                                "(0, 100] for every cylinder, or [boom, stick, bucket]"),
        "pump_flow_l_min": (_NUM, lambda v: 0 < v <= 1e4, "true total pump flow [l/min], in (0, 1e4]"),
        "valve_time_constant_s": (_NUM, lambda v: 0 < v <= 5, "true first-order lag of the valves [s], in (0, 5]"),
        "pump_power_kW": (_NUM, lambda v: 0 < v <= 1e4, "true pump power [kW], in (0, 1e4]"),
        "bulk_modulus_MPa": (_NUM, lambda v: 10 <= v <= 1e6, "the oil's bulk modulus [MPa], in [10, 1e6]: the "
                             "cylinders become oil springs (default: rigid)"),
        "dead_volume_l": ((int, float, list), _is_volume, "oil between valve and piston on each side [l]: one "
                          "number in (0, 100] for every cylinder, or [boom, stick, bucket] (needs bulk_modulus_MPa)"),
    },
    "disturbance": {
        "time": (_NUM, lambda v: v >= 0 and math.isfinite(v), "time of the gust [s], >= 0"),
        "swing_rate_deg_s": (_NUM, math.isfinite, "rate added to theta5 at that time [deg/s]"),
        "force_N": (_NUM, lambda v: math.isfinite(v) and abs(v) <= 1e6,
                    "horizontal force on the payload [N], |force| <= 1e6"),
        "duration_s": (_NUM, lambda v: 0 < v <= 1e3, "duration of the force [s], in (0, 1000]"),
    },
    "sensors": {
        "rate_hz": (_NUM, lambda v: 1.0 <= v <= 1000.0, "control and measurement rate [Hz], in [1, 1000]"),
        "delay_s": (_NUM, lambda v: v >= 0 and math.isfinite(v), "measurement delay [s], >= 0"),
        "swing_noise_deg": (_NUM, _noise(10), "sling-angle noise std [deg], in [0, 10]"),
        "swing_bias_deg": (_NUM, lambda v: -10 <= v <= 10, "sling-angle sensor bias [deg], in [-10, 10]"),
        "pitch_noise_deg": (_NUM, _noise(5), "base pitch noise std [deg], in [0, 5]"),
        "pitch_rate_noise_deg_s": (_NUM, _noise(20), "base pitch-rate noise std [deg/s], in [0, 20]"),
        "joint_noise_deg": (_NUM, _noise(5), "boom/stick/bucket encoder noise std [deg], in [0, 5]"),
        "boom_torque_noise_kNm": (_NUM, lambda v: 0 < v <= 1000, "a load sensor: noise std of the boom's torque from "
                                  "its cylinders' pressure [kN m], in (0, 1000] (absent: no load sensor)"),
        "seed": (int, lambda v: 0 <= v < 2**32, "noise seed, a whole number in [0, 2^32)"),
        "latency": (str, lambda v: v in LATENCIES, f"one of {list(LATENCIES)}"),
    },
}


@dataclass(frozen=True)
class PlantSpec:
    """The true machine: its scenario values (None keeps the nominal one) and what the model lacks."""

    mass: float | None = None          #: payload mass m5 [kg]
    sling_length: float | None = None  #: sling length L6x [m]
    stiffness: float | None = None     #: support stiffness k [N/m]
    damping: float | None = None       #: support damping b [Ns/m]
    swing: float | None = None         #: the true initial swing [rad] (None: the problem's [initial] one)
    actuator_time_constant: float | None = None  #: time constant of the joints' servos [s] (None: as told)
    joint_speed_limit: tuple | None = None  #: |q_d| limits of theta2..4 [rad/s] (None: none)
    sling_stiffness: float | None = None  #: axial sling stiffness [N/m] (None: rigid)
    relief: tuple | None = None  #: true main relief (boom, stick, bucket) [Pa] (None: as [hydraulics])
    pump_flow: float | None = None  #: true pump flow [m^3/s] (None: as [hydraulics])
    valve_time_constant: float | None = None  #: true valves' lag [s] (None: as [hydraulics])
    pump_power: float | None = None  #: true pump power [W] (None: as [hydraulics])
    bulk_modulus: float | None = None  #: the oil's bulk modulus [Pa] (None: rigid cylinders)
    dead_volume: tuple | None = None  #: dead volume per side of (boom, stick, bucket) [m^3] (None: the default)

    def supply_overrides(self) -> dict:
        """The ``hydraulics.Supply`` fields it changes (SI)."""
        names = ("relief", "pump_flow", "valve_time_constant", "pump_power")
        return {k: getattr(self, k) for k in names if getattr(self, k) is not None}

    def overrides(self) -> dict:
        """The ``ExcavatorParams`` fields it changes."""
        names = {"mass": "m5", "sling_length": "L6x", "stiffness": "k", "damping": "b"}
        return {names[k]: float(getattr(self, k)) for k in names if getattr(self, k) is not None}



@dataclass(frozen=True)
class Disturbance:
    """At ``time`` [s] the sling's angular rate jumps by ``swing_rate`` [rad/s]; a horizontal ``force`` [N] acts
    on the payload over [time, time + duration]."""

    time: float              #: [s]
    swing_rate: float = 0.0  #: [rad/s]
    force: float = 0.0       #: [N], +x: away from the machine
    duration: float = 0.0    #: [s]

    @property
    def t_end(self) -> float:
        """When it is over [s]."""
        return self.time + self.duration


@dataclass(frozen=True)
class Sensors:
    """What the loop measures and how (noise standard deviations; angles in rad)."""

    rate_hz: float = 20.0       #: control and measurement rate [Hz]
    swing_noise: float = 0.0    #: sling-angle sensor white noise [rad]
    delay: float = 0.0          #: measurement delay [s]
    swing_bias: float = 0.0     #: sling-angle sensor bias [rad] (the controller is not told)
    pitch_noise: float = 0.0    #: base IMU pitch noise [rad]
    pitch_rate_noise: float = 0.0  #: base IMU pitch-rate noise [rad/s]
    joint_noise: float = 0.0    #: joint encoder noise [rad]
    boom_torque_noise: float | None = None  #: load sensor: noise of the boom's torque [N m] (None: none)
    seed: int = 0               #: noise seed
    latency: str = "fixed"      #: "fixed" or "measured" (``LATENCIES``)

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
    actuator_time_constant: float = 0.0        #: the joints' servo lag the controller is told ([actuators]) [s]


def _sensors(sens: dict) -> Sensors:
    rad = {k: math.radians(sens.get(f"{k}_deg", 0.0)) for k in ("swing_noise", "swing_bias", "pitch_noise",
                                                                  "joint_noise")}
    return Sensors(float(sens.get("rate_hz", 20.0)), rad["swing_noise"], float(sens.get("delay_s", 0.0)),
                   rad["swing_bias"], rad["pitch_noise"], math.radians(sens.get("pitch_rate_noise_deg_s", 0.0)),
                   rad["joint_noise"], seed=int(sens.get("seed", 0)), latency=str(sens.get("latency", "fixed")),
                   boom_torque_noise=1e3 * sens["boom_torque_noise_kNm"] if "boom_torque_noise_kNm" in sens else None)


def _disturbance(dist: dict, t_end: float, where: str) -> Disturbance:
    if "time" not in dist or not ({"swing_rate_deg_s", "force_N"} & set(dist)):
        raise ProblemError(f"{where}[disturbance] needs time and swing_rate_deg_s and/or force_N (with duration_s)")
    if ("force_N" in dist) != ("duration_s" in dist):
        raise ProblemError(f"{where}[disturbance] force_N and duration_s go together: give both or neither")
    if not dist["time"] < t_end:
        raise ProblemError(f"{where}[disturbance] time = {dist['time']} is out of range: expected a time "
                           f"before the end of the run ({t_end} s)")
    return Disturbance(float(dist["time"]), math.radians(dist.get("swing_rate_deg_s", 0.0)),
                       float(dist.get("force_N", 0.0)), float(dist.get("duration_s", 0.0)))


def _plant(plant: dict) -> PlantSpec:
    names = {"mass": "mass", "sling_length": "sling_length", "stiffness": "stiffness", "damping": "damping",
             "sling_stiffness": "sling_stiffness"}
    values = {field: float(plant[key]) for key, field in names.items() if key in plant}
    if "swing_deg" in plant:
        values["swing"] = math.radians(plant["swing_deg"])
    if "actuator_time_constant_s" in plant:
        values["actuator_time_constant"] = float(plant["actuator_time_constant_s"])
    if "joint_speed_limit" in plant:
        values["joint_speed_limit"] = tuple(float(v) for v in plant["joint_speed_limit"])
    if "relief_pressure_MPa" in plant:
        r = plant["relief_pressure_MPa"]
        values["relief"] = tuple(1e6 * float(p) for p in (r if isinstance(r, list) else [r] * 3))
    for key, field, scale in (("pump_flow_l_min", "pump_flow", 1e-3 / 60.0), ("pump_power_kW", "pump_power", 1e3),
                              ("valve_time_constant_s", "valve_time_constant", 1.0)):
        if key in plant:
            values[field] = scale * float(plant[key])
    if "bulk_modulus_MPa" in plant:
        values["bulk_modulus"] = 1e6 * float(plant["bulk_modulus_MPa"])
    if "dead_volume_l" in plant:
        d = plant["dead_volume_l"]
        values["dead_volume"] = tuple(1e-3 * float(x) for x in (d if isinstance(d, list) else [d] * 3))
    return PlantSpec(**values)


_HYDRAULIC_KEYS = ("relief_pressure_MPa", "pump_flow_l_min", "valve_time_constant_s", "pump_power_kW",
                   "bulk_modulus_MPa", "dead_volume_l")
_GENERIC_KEYS = ("actuator_time_constant_s", "joint_speed_limit")


def _check_hydraulic_plant(sections: dict, where: str) -> None:
    """[plant]'s hydraulic keys need [hydraulics]; with it the generic actuator keys and [actuators] are refused."""
    plant = sections.get("plant", {})
    if "hydraulics" in sections:
        for key in _GENERIC_KEYS:
            if key in plant:
                raise ProblemError(f"{where}[plant] {key}: with [hydraulics] the plant is the hydraulic one; give "
                                   f"its valves and pump as [plant] {', '.join(_HYDRAULIC_KEYS)}")
        if "actuators" in sections:  # the valves' told lag is [hydraulics]'s; the machine control leads by it
            raise ProblemError(f"{where}[actuators]: with [hydraulics] the controller is told the valves' lag as "
                               "[hydraulics] valve_time_constant_s; remove [actuators]")
        if "dead_volume_l" in plant and "bulk_modulus_MPa" not in plant:
            raise ProblemError(f"{where}[plant] dead_volume_l needs bulk_modulus_MPa (the cylinders' compliance)")
    else:
        for key in _HYDRAULIC_KEYS:
            if key in plant:
                raise ProblemError(f"{where}[plant] {key} needs a [hydraulics] section (the hydraulics the planner "
                                   "and controller are told)")


def closed_loop_spec(sections: dict, t_f: float, t_end: float, where: str = "") -> ClosedLoopSpec | None:
    """The closed-loop spec from the validated sections present in the file (None if it has none of them).

    Checks what needs the motion: the delay is shorter than the motion, the
    disturbance happens within the simulated time, and the motion is a whole
    number of control periods.
    """
    if not any(k in sections for k in SCHEMA):
        return None
    plant, dist, sens = (sections.get(k, {}) for k in ("plant", "disturbance", "sensors"))
    told_lag = float(sections.get("actuators", {}).get("time_constant_s", 0.0))
    sensors = _sensors(sens)
    if sensors.delay >= t_f:
        raise ProblemError(f"{where}[sensors] delay_s = {sensors.delay} is out of range: expected a delay shorter "
                           f"than the motion ({t_f} s)")
    periods = t_f * sensors.rate_hz
    if abs(periods - round(periods)) > 1e-6 * max(periods, 1.0) or round(periods) < 3:
        raise ProblemError(f"{where}[sensors] rate_hz = {sensors.rate_hz}: the motion ({t_f} s) must last a whole "
                           f"number (>= 3) of control periods")
    disturbance = _disturbance(dist, t_end, where) if dist else None
    _check_hydraulic_plant(sections, where)
    spec_plant = _plant(plant) if "plant" in sections else None
    if spec_plant is not None and spec_plant.joint_speed_limit is not None and \
            (spec_plant.actuator_time_constant if spec_plant.actuator_time_constant is not None else told_lag) == 0:
        raise ProblemError(f"{where}[plant] joint_speed_limit needs joints that lag: give [plant] "
                           "actuator_time_constant_s (or [actuators] time_constant_s) > 0")
    return ClosedLoopSpec(spec_plant, disturbance, sensors, actuator_time_constant=told_lag)
