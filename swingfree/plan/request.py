"""What is wanted of a plan: the path freedom and the request (start, end, duration, floor)."""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass, replace

from ..errors import SwingfreeError


class PathMode(str, enum.Enum):
    """Freedom of the cutting edge H between the given start and end poses."""

    PAPER = "paper"        #: H on the vertical line, phi constant: only the timing is free
    LINE = "line"          #: H on the vertical line, phi within +-dphi
    CORRIDOR = "corridor"  #: |x_H - x_line| <= width, phi within +-dphi
    FREE = "free"          #: end poses and limits only


def path_mode(value) -> PathMode:
    """``value`` (a PathMode or its name) as a PathMode, or an error listing the allowed names."""
    try:
        return PathMode(value)
    except ValueError:
        raise SwingfreeError(f"PlanRequest.mode = {value!r}: expected one of {[m.value for m in PathMode]}") from None


def _finite(value) -> bool:
    return isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)


@dataclass(frozen=True)
class PlanRequest:
    """What is wanted: from a start state to an end pose at rest.

    Poses are (x_H [m], y_H [m], phi [rad]) of the cutting edge H.
    """

    start_pose: tuple                 #: (x_H, y_H, phi) at t = 0 [m, m, rad]
    end_pose: tuple                   #: (x_H, y_H, phi) at t_f
    t_f: float                        #: duration [s] (initial guess when free_time)
    mode: PathMode = PathMode.LINE    #: path freedom
    dphi: float = math.radians(20.0)  #: bucket angle freedom in line/corridor/free [rad], in [0, pi/2]
    corridor_width: float = 0.5       #: half width of the corridor [m], >= 0
    u_min: float | None = None        #: floor on u_s^dyn, > 0 (None: no floor)
    free_time: bool = False           #: minimise the duration (needs u_min)
    t_f_bounds: tuple = (1.0, 60.0)   #: bounds of a free duration [s]
    initial_swing: float = 0.0        #: sling angle from the vertical at t = 0 [rad]
    initial_swing_rate: float = 0.0   #: its rate [rad/s]
    residual_swing: float | None = None  #: largest re-simulated swing allowed after t_f [rad] (None: not checked)
    x0: tuple | None = None           #: measured start state (15,) [p, p_d, p_dd, xp]; overrides the above
    scene: object = None              #: ``scene.Scene`` to keep clear of (None: no clearance rows)
    clearance: float = 0.0            #: min distance of payload circle, sling and bucket from the scene [m]
    payload_radius: float = 0.0       #: bounding circle of the payload [m]
    name: str = "plan"                #: label

    def __post_init__(self):
        object.__setattr__(self, "mode", path_mode(self.mode))
        for name in ("start_pose", "end_pose"):
            pose = tuple(getattr(self, name))
            if len(pose) != 3 or not all(_finite(v) for v in pose):
                raise SwingfreeError(f"PlanRequest.{name} = {pose!r}: expected (x_H [m], y_H [m], phi [rad]), finite")
            object.__setattr__(self, name, tuple(float(v) for v in pose))
        checks = (
            ("t_f", _finite(self.t_f) and self.t_f > 0, "a duration > 0 s"),
            ("dphi", _finite(self.dphi) and 0 <= self.dphi <= math.pi / 2, "an angle in [0, pi/2] rad (0 to 90 deg)"),
            ("corridor_width", _finite(self.corridor_width) and self.corridor_width >= 0, "a half width >= 0 m"),
            ("u_min", self.u_min is None or (_finite(self.u_min) and self.u_min > 0), "None or a floor > 0"),
            ("residual_swing", self.residual_swing is None
             or (_finite(self.residual_swing) and self.residual_swing >= 0), "None or an angle >= 0 rad"),
            ("t_f_bounds", len(self.t_f_bounds) == 2 and all(_finite(v) for v in self.t_f_bounds)
             and 0 < self.t_f_bounds[0] < self.t_f_bounds[1], "(t_min, t_max) with 0 < t_min < t_max [s]"),
            ("initial_swing", _finite(self.initial_swing) and abs(self.initial_swing) < math.pi / 2,
             "an angle in (-pi/2, pi/2) rad"),
            ("initial_swing_rate", _finite(self.initial_swing_rate), "a finite rate [rad/s]"),
            ("clearance", _finite(self.clearance) and self.clearance >= 0, "a distance >= 0 m"),
            ("payload_radius", _finite(self.payload_radius) and self.payload_radius >= 0, "a radius >= 0 m"),
        )
        for name, ok, allowed in checks:
            if not ok:
                raise SwingfreeError(f"PlanRequest.{name} = {getattr(self, name)!r}: expected {allowed}")
        if self.x0 is not None:
            x0 = tuple(float(v) for v in self.x0)
            if len(x0) != 15 or not all(math.isfinite(v) for v in x0):
                raise SwingfreeError(f"PlanRequest.x0 has {len(x0)} values: expected 15 finite [p, p_d, p_dd, xp]")
            object.__setattr__(self, "x0", x0)

    @classmethod
    def from_problem(cls, problem, mode: str | None = None, free_time: bool | None = None, **changes) -> "PlanRequest":
        """The request of a problem file: its quintic's start and end, duration and [plan] options."""
        opts = problem.plan
        req = cls(
            start_pose=problem.start_pose,
            end_pose=problem.end_pose,
            t_f=problem.t_f,
            mode=mode or opts.mode,
            dphi=opts.dphi,
            corridor_width=opts.corridor_width,
            u_min=opts.u_min,
            free_time=opts.free_time if free_time is None else free_time,
            t_f_bounds=(opts.t_f_min, opts.t_f_max),
            initial_swing=problem.initial_swing,
            initial_swing_rate=problem.initial_swing_rate,
            residual_swing=opts.residual_swing,
            scene=problem.scene,
            clearance=opts.clearance,
            payload_radius=problem.payload_radius,
            name=problem.name,
        )
        return replace(req, **changes)
