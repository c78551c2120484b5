"""Hydraulic actuation: boom, stick and bucket cylinders, their kinematics, forces, pressures and flows.

The cylinders are the machine's (``swingfree/data/hydraulics.toml``): pins in the frames of the links
they join (the frames of ``kinematics``), bore, rod, retracted length and stroke. For each actuated
joint j (theta2, theta3, theta4) the cylinder length L_j depends on that joint only:

- boom: from a pin on the base to a pin on the boom, L2(theta2) = |E + R(theta2) a - b| (base frame);
- stick: from a pin on the boom to the stick's tail, L3(theta3) = |F + R(theta3) c - e| (boom frame);
- bucket: from a pin on the stick to the joint K of the rocker (pivot N on the stick) and the link
  (to the pin M on the bucket), a four-bar: K is where the circles |K - N| = rocker and
  |K - M(theta4)| = link cross, on the cylinder's side (stick frame).

By virtual work the cylinder force F_j (positive pushing) and the joint's driving torque tau_j (17)
satisfy tau_j = F_j dL_j/dtheta_j: ``arms`` are the exact derivatives dL_j/dtheta_j (CasADi). A
pushing cylinder is loaded on its cap side, p = F / A_cap; a pulling one on its rod side,
p = -F / A_rod (the other chamber at tank pressure, 0 gauge). An extending cylinder takes
A_cap dL/dt of oil from the pump, a retracting one A_rod |dL/dt|.

Everything is SI (pressures Pa, flows m^3/s); MPa and l/min only at the boundary (the data file and a
problem's ``[hydraulics]`` table).
"""

from __future__ import annotations

import functools
import math
import tomllib
from dataclasses import dataclass, field, replace
from importlib import resources

import casadi as ca
import numpy as np

from . import kinematics as kin
from .errors import ParameterError
from .kinematics import CA, NP
from .params import ExcavatorParams

CYLINDERS = ("boom", "stick", "bucket")  #: the cylinders, in the order of theta2, theta3, theta4
MPA = 1e6                   #: Pa per MPa
L_MIN = 1e-3 / 60.0         #: m^3/s per l/min
_DATA = "hydraulics.toml"


def _pair(v, what: str) -> tuple:
    if not (isinstance(v, (list, tuple)) and len(v) == 2 and all(isinstance(x, (int, float)) for x in v)):
        raise ParameterError(f"hydraulics: {what} must be a pair [x, y] of numbers [m], got {v!r}")
    return (float(v[0]), float(v[1]))


@dataclass(frozen=True)
class Cylinder:
    """One joint's cylinder (or identical cylinders side by side)."""

    name: str          #: boom, stick or bucket
    count: int         #: cylinders acting together
    bore: float        #: piston diameter [m]
    rod: float         #: rod diameter [m]
    retracted: float   #: pin-to-pin length fully retracted [m]
    stroke: float      #: stroke [m]

    def __post_init__(self):
        if not (isinstance(self.count, int) and self.count >= 1):
            raise ParameterError(f"hydraulics [{self.name}] count = {self.count!r}: expected a whole number >= 1")
        for key in ("bore", "rod", "retracted", "stroke"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"hydraulics [{self.name}] {key} = {v!r}: expected a length > 0 [m]")
        if not self.rod < self.bore:
            raise ParameterError(f"hydraulics [{self.name}] rod = {self.rod} must be thinner than bore = {self.bore}")

    @property
    def cap_area(self) -> float:
        """Piston area of all its cylinders [m^2]."""
        return self.count * math.pi / 4.0 * self.bore**2

    @property
    def rod_area(self) -> float:
        """Annulus (rod-side) area of all its cylinders [m^2]."""
        return self.count * math.pi / 4.0 * (self.bore**2 - self.rod**2)

    @property
    def extended(self) -> float:
        """Pin-to-pin length fully extended [m]."""
        return self.retracted + self.stroke


@dataclass(frozen=True)
class Pins:
    """Where the cylinders and the bucket linkage are pinned, each in its link's frame [m]."""

    boom_base: tuple     #: boom cylinder on the base, base frame
    boom_rod: tuple      #: boom cylinder on the boom, boom frame
    stick_base: tuple    #: stick cylinder on the boom, boom frame
    stick_rod: tuple     #: stick cylinder on the stick's tail, stick frame
    bucket_base: tuple   #: bucket cylinder on the stick, stick frame
    rocker_pivot: tuple  #: rocker pivot N on the stick, stick frame
    rocker: float        #: rocker length N->K [m]
    link: float          #: link length K->M [m]
    bucket_pin: tuple    #: link pin M on the bucket, bucket frame


@dataclass(frozen=True)
class Supply:
    """What the pump and valves give: the ``[hydraulics]`` table of a problem (SI)."""

    relief: tuple = (32e6, 32e6, 32e6)  #: main relief pressure per cylinder (boom, stick, bucket) [Pa]
    pump_flow: float = 400.0 * L_MIN    #: total pump flow [m^3/s]
    valve_time_constant: float = 0.08   #: first-order lag of the valves [s]
    pump_power: float | None = None     #: pump power [W] (None: no power limit)

    def __post_init__(self):
        relief = tuple(float(p) for p in (self.relief if np.ndim(self.relief) else (self.relief,) * 3))
        if len(relief) != 3 or not all(math.isfinite(p) and p > 0 for p in relief):
            raise ParameterError(f"Supply.relief = {self.relief!r}: expected one pressure > 0 [Pa] or three")
        object.__setattr__(self, "relief", relief)
        for key in ("pump_flow", "valve_time_constant"):
            v = getattr(self, key)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ParameterError(f"Supply.{key} = {v!r}: expected a number > 0")
        p = self.pump_power
        if p is not None and not (isinstance(p, (int, float)) and math.isfinite(p) and p > 0):
            raise ParameterError(f"Supply.pump_power = {p!r}: expected a power > 0 [W] or None")

    @classmethod
    def from_section(cls, section: dict, defaults: "Supply | None" = None) -> "Supply":
        """From a validated ``[hydraulics]`` table (MPa, l/min, kW); absent keys keep ``defaults``."""
        d = defaults or default_supply()
        relief = section.get("relief_pressure_MPa")
        return cls(relief=d.relief if relief is None else tuple(np.broadcast_to(np.asarray(relief) * MPA, 3)),
                   pump_flow=float(section["pump_flow_l_min"]) * L_MIN if "pump_flow_l_min" in section
                   else d.pump_flow,
                   valve_time_constant=float(section.get("valve_time_constant_s", d.valve_time_constant)),
                   pump_power=float(section["pump_power_kW"]) * 1e3 if "pump_power_kW" in section
                   else d.pump_power)


def _rot(lib, angle, v):
    c, s = lib.cos(angle), lib.sin(angle)
    return v[0] * c - v[1] * s, v[0] * s + v[1] * c


def _dist(lib, a, b):
    return lib.sqrt((a[0] - b[0]) ** 2 + (a[1] - b[1]) ** 2)


@dataclass(frozen=True)
class Hydraulics:
    """The machine's cylinders on its links, and the supply: lengths, arms, forces, pressures, flows.

    ``links`` are the link data the pins hang on: (L1x, L1y, L2x, L3x) [m] of ``ExcavatorParams``.
    Hashable (a planner's settings may hold it).
    """

    links: tuple                 #: (L1x, L1y, L2x, L3x) [m]
    cylinders: tuple             #: (boom, stick, bucket) ``Cylinder``
    pins: Pins                   #: pin positions
    supply: Supply = field(default_factory=Supply)  #: relief, pump flow, valve lag, pump power

    @classmethod
    def paper(cls, params: ExcavatorParams | None = None, supply: Supply | None = None) -> "Hydraulics":
        """The data file's cylinders on ``params``' links (default: Table 1), with ``supply`` (default: the file's)."""
        p = params or ExcavatorParams.paper()
        data = _data()
        cyl = tuple(Cylinder(name, **{k: data[name][k] for k in ("count", "bore", "rod", "retracted", "stroke")})
                    for name in CYLINDERS)
        b, s, k = data["boom"], data["stick"], data["bucket"]
        pins = Pins(_pair(b["base_pin"], "[boom] base_pin"), _pair(b["rod_pin"], "[boom] rod_pin"),
                    _pair(s["base_pin"], "[stick] base_pin"), _pair(s["rod_pin"], "[stick] rod_pin"),
                    _pair(k["base_pin"], "[bucket] base_pin"), _pair(k["rocker_pivot"], "[bucket] rocker_pivot"),
                    float(k["rocker"]), float(k["link"]), _pair(k["bucket_pin"], "[bucket] bucket_pin"))
        return cls((p.L1x, p.L1y, p.L2x, p.L3x), cyl, pins, supply or default_supply())

    def with_supply(self, supply: Supply) -> "Hydraulics":
        """The same cylinders with another supply."""
        return replace(self, supply=supply)

    # ------------------------------------------------------------------ kinematics
    def rocker_joint(self, theta4, lib=NP):
        """The joint K of rocker and link (x, y) in the stick frame [m] for bucket angle theta4 [rad]."""
        pins = self.pins
        n = pins.rocker_pivot
        m = _rot(lib, theta4, pins.bucket_pin)
        m = (self.links[3] + m[0], m[1])
        dx, dy = m[0] - n[0], m[1] - n[1]
        d = lib.sqrt(dx * dx + dy * dy)
        a = (pins.rocker**2 - pins.link**2 + d * d) / (2.0 * d)
        h = lib.sqrt(pins.rocker**2 - a * a)
        return n[0] + (a * dx - h * dy) / d, n[1] + (a * dy + h * dx) / d

    def lengths(self, qa, lib=NP):
        """Cylinder lengths (L_boom, L_stick, L_bucket) [m] for actuated angles ``qa`` = (theta2, theta3, theta4).

        ``qa`` may hold numpy arrays of samples, or CasADi symbols with ``lib=CA``.
        """
        pins, (l1x, l1y, l2x, _) = self.pins, self.links
        rod = _rot(lib, qa[0], pins.boom_rod)
        boom = _dist(lib, (l1x + rod[0], l1y + rod[1]), pins.boom_base)
        tail = _rot(lib, qa[1], pins.stick_rod)
        stick = _dist(lib, (l2x + tail[0], tail[1]), pins.stick_base)
        bucket = _dist(lib, self.rocker_joint(qa[2], lib), pins.bucket_base)
        return boom, stick, bucket

    def segments(self, params: ExcavatorParams, q, outlines: bool = False) -> dict:
        """World positions of the cylinders and the bucket linkage for coordinates ``q`` (6,), for drawing:
        name -> ((x0, y0), (x1, y1)) [m] (boom, stick, bucket cylinders, rocker N-K, link K-M); with
        ``outlines`` instead the links through their pins: name -> [(x, y), ...] (base, boom, stick, bucket)."""
        pts = kin.points(params, q)
        ang = kin.absolute_angles(q)

        def world(frame_origin, angle, local):
            d = _rot(NP, angle, local)
            return (frame_origin[0] + d[0], frame_origin[1] + d[1])

        pins = self.pins
        k_local = self.rocker_joint(q[3])
        k, n = world(pts["F"], ang["stick"], k_local), world(pts["F"], ang["stick"], pins.rocker_pivot)
        plates = {"base": [pts["C1"], world(pts["C1"], ang["base"], pins.boom_base), pts["E"]],
                  "boom": [pts["E"], world(pts["E"], ang["boom"], pins.boom_rod), pts["F"], pts["C2"],
                           world(pts["E"], ang["boom"], pins.stick_base), pts["E"]],
                  "stick": [world(pts["F"], ang["stick"], pins.stick_rod),
                            world(pts["F"], ang["stick"], pins.bucket_base), n, pts["G"], pts["F"],
                            world(pts["F"], ang["stick"], pins.stick_rod)],
                  "bucket": [pts["H"], pts["G"], world(pts["G"], ang["bucket"], pins.bucket_pin), pts["G"], pts["P"]]}
        if outlines:
            return plates
        return {"boom": (world(pts["C1"], ang["base"], pins.boom_base), world(pts["E"], ang["boom"], pins.boom_rod)),
                "stick": (world(pts["E"], ang["boom"], pins.stick_base), world(pts["F"], ang["stick"], pins.stick_rod)),
                "bucket": (world(pts["F"], ang["stick"], pins.bucket_base), k), "rocker": (n, k),
                "link": (k, world(pts["G"], ang["bucket"], pins.bucket_pin))}

    @functools.cached_property
    def function(self) -> ca.Function:
        """CasADi Function qa (3) -> (L (3) [m], arm (3) [m/rad]): lengths and moment arms dL_j/dtheta_j (exact)."""
        qa = ca.SX.sym("qa", 3)
        length = ca.vertcat(*self.lengths(qa, CA))
        arm = ca.diag(ca.jacobian(length, qa))
        return ca.Function("cylinders", [qa], [length, arm], ["qa"], ["L", "arm"])

    @functools.cached_property
    def curvature_function(self) -> ca.Function:
        """CasADi Function qa (3) -> d2L_j/dtheta_j^2 (3) [m/rad^2]: the arms' rates of change (exact)."""
        qa = ca.SX.sym("qa", 3)
        return ca.Function("cylinder_curvatures", [qa], [ca.diag(ca.jacobian(self.function(qa)[1], qa))],
                           ["qa"], ["d2L"])

    @functools.cached_property
    def rate_function(self) -> ca.Function:
        """CasADi Function (qa, qad) -> L_d (3) [m/s]: the cylinders' rates dL/dt = arm * theta_d."""
        qa, qad = ca.SX.sym("qa", 3), ca.SX.sym("qad", 3)
        return ca.Function("cylinder_rates", [qa, qad], [self.function(qa)[1] * qad], ["qa", "qad"], ["L_d"])

    def arms(self, qas) -> np.ndarray:
        """Moment arms dL/dtheta [m/rad] at poses ``qas`` (N, 3) or (3,), same shape."""
        qas = np.asarray(qas, dtype=float)
        out = np.asarray(self.function(np.atleast_2d(qas).T)[1]).T
        return out.reshape(qas.shape)

    def arms_symbolic(self, qa):
        """Moment arms (3,) as a CasADi expression of ``qa``."""
        return self.function(qa)[1]

    def joint_ranges(self) -> np.ndarray:
        """(3, 2) joint angles [rad] at which each cylinder is fully retracted and fully extended.

        Found by bisection on L_j(theta_j) within +-pi of the design centre (the data file's reasoning).
        """
        out = np.zeros((3, 2))
        centres = np.radians([15.0, -86.0, 235.0])
        for j, cyl in enumerate(self.cylinders):
            for k, target in enumerate((cyl.retracted, cyl.extended)):
                out[j, k] = self._angle_at(j, target, centres[j])
        return out

    def _angle_at(self, j: int, target: float, centre: float) -> float:
        grid = centre + np.radians(np.linspace(-100.0, 100.0, 2001))
        qa = np.tile(np.radians([15.0, -86.0, 235.0])[:, None], (1, grid.size))
        qa[j] = grid
        lengths = np.asarray(self.lengths(qa)[j]) - target
        cross = np.flatnonzero(np.sign(lengths[:-1]) != np.sign(lengths[1:]))
        if not cross.size:
            raise ParameterError(f"hydraulics: the {CYLINDERS[j]} cylinder never reaches {target:.3f} m")
        lo, hi = grid[cross[0]], grid[cross[0] + 1]
        for _ in range(60):
            mid = 0.5 * (lo + hi)
            qa_m = np.radians([15.0, -86.0, 235.0])
            qa_m[j] = mid
            if np.sign(self.lengths(qa_m)[j] - target) == np.sign(lengths[cross[0]]):
                lo = mid
            else:
                hi = mid
        return 0.5 * (lo + hi)

    # ------------------------------------------------------------------ forces, pressures, flows
    @property
    def cap_areas(self) -> np.ndarray:
        """Piston areas (3,) [m^2]."""
        return np.array([c.cap_area for c in self.cylinders])

    @property
    def rod_areas(self) -> np.ndarray:
        """Annulus areas (3,) [m^2]."""
        return np.array([c.rod_area for c in self.cylinders])

    def force_limits(self) -> tuple[np.ndarray, np.ndarray]:
        """(lo, hi) cylinder forces (3,) [N] at relief: -p A_rod pulling, p A_cap pushing."""
        p = np.asarray(self.supply.relief)
        return -p * self.rod_areas, p * self.cap_areas

    def forces(self, qas, taus) -> np.ndarray:
        """Cylinder forces [N] (positive pushing) F = tau / arm for poses ``qas`` and torques ``taus`` (N, 3)."""
        return np.asarray(taus, dtype=float) / self.arms(qas)

    def pressures(self, forces) -> tuple[np.ndarray, np.ndarray]:
        """(cap, rod) chamber pressures [Pa] (same shape as ``forces``): the loaded chamber carries the force."""
        f = np.asarray(forces, dtype=float)
        return np.maximum(f, 0.0) / self.cap_areas, np.maximum(-f, 0.0) / self.rod_areas

    def force_from_pressures(self, p_cap, p_rod) -> np.ndarray:
        """Cylinder forces [N] from measured chamber pressures [Pa] (same shapes, (N, 3)): p_cap A_cap - p_rod A_rod."""
        return np.asarray(p_cap, dtype=float) * self.cap_areas - np.asarray(p_rod, dtype=float) * self.rod_areas

    def flows(self, qas, qads) -> np.ndarray:
        """Oil each cylinder takes from the pump [m^3/s], (N, 3): A_cap L_d extending, A_rod |L_d| retracting."""
        ld = self.arms(qas) * np.asarray(qads, dtype=float)
        return np.where(ld > 0.0, self.cap_areas * ld, -self.rod_areas * ld)

    def report(self, ts, qas, qads, taus) -> dict:
        """The summary keys of a run: ``peak_pressure_MPa`` per cylinder (value, time, side) and
        ``peak_pump_flow_l_min`` (value, time) from samples ``ts`` (N,) and joints, torques (N, 3)."""
        ts = np.asarray(ts, dtype=float)
        cap, rod = self.pressures(self.forces(qas, taus))
        peaks = {}
        for j, name in enumerate(CYLINDERS):
            both = np.maximum(cap[:, j], rod[:, j])
            i = int(np.argmax(both))
            peaks[name] = {"value": float(both[i] / MPA), "t": float(ts[i]),
                           "side": "cap" if cap[i, j] >= rod[i, j] else "rod",
                           "relief": self.supply.relief[j] / MPA}
        total = self.flows(qas, qads).sum(axis=1)
        i = int(np.argmax(total))
        return {"peak_pressure_MPa": peaks,
                "peak_pump_flow_l_min": {"value": float(total[i] / L_MIN), "t": float(ts[i]),
                                         "pump": self.supply.pump_flow / L_MIN}}


@functools.lru_cache(maxsize=1)
def _data() -> dict:
    return tomllib.loads(resources.files("swingfree.data").joinpath(_DATA).read_text())


def default_supply() -> Supply:
    """The data file's ``[supply]``: relief, pump flow, valve lag (and pump power, if it gives one)."""
    s = _data()["supply"]
    return Supply(relief=tuple(np.broadcast_to(np.asarray(s["relief_pressure_MPa"], dtype=float) * MPA, 3)),
                  pump_flow=float(s["pump_flow_l_min"]) * L_MIN,
                  valve_time_constant=float(s["valve_time_constant_s"]),
                  pump_power=float(s["pump_power_kW"]) * 1e3 if "pump_power_kW" in s else None)
