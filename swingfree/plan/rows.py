"""The planner's path constraints and NLP parameters, each by name.

``PATH_ROWS`` is the one table of the path constraints of a collocation
point: each row's expression, its bounds, whether it depends on the passive
motion, and what to relax when it binds. The NLP rows, their bounds, the name
of the binding constraint and the suggestion all come from it, so a new row is
one entry here. ``ParameterLayout`` names every entry of the NLP parameter
vector in the same way.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..model import SCENARIO_PARAMS

INF = np.inf

#: the constants of the NLP parameter vector (weights and limits), after the scenario and the switches
CONSTANTS = ("w_stability", "w_time", "w_swing", "w_jerk", "joint_speed", "torque2", "torque3", "torque4",
             "task_jerk", "phi_jerk")
#: the switches: 1 for a free duration, and 1/N
SWITCHES = ("free_time", "inv_n")


@dataclass(frozen=True)
class PointValues:
    """What one collocation point offers the rows (CasADi SX): see ``transcription.point_function``."""

    x: ca.SX        #: state (15,): p, p_d, p_dd of the cutting edge, passive xp
    z: ca.SX        #: the floor of u_s^dyn (a decision variable)
    restoring: ca.SX    #: smooth M_res [N m]
    overturning: ca.SX  #: smooth M_ov [N m]
    f_raw: ca.SX    #: support forces before the unilateral clamp (2,) [N], negative while pressing
    dy: ca.SX       #: support deflections (2,) [m], negative while compressed
    qad: ca.SX      #: actuated joint rates (3,) [rad/s]
    tau: ca.SX      #: driving torques tau2..4 (3,) [N m]
    reach2: ca.SX   #: squared distance |EG|^2 of the stick joint from the boom joint [m^2]
    c: "NamedVector"  #: the constants of the NLP parameter vector


@dataclass(frozen=True)
class BoundsContext:
    """What the rows' bounds depend on: the limits, the workspace and the request's state bounds."""

    limits: object          #: ``settings.Limits``
    reach: tuple            #: (inner, outer) radius of the boom+stick annulus [m]
    state_lo: np.ndarray    #: lower bounds of the state (15,)
    state_hi: np.ndarray    #: upper bounds of the state (15,)


@dataclass(frozen=True)
class PathRow:
    """One path constraint of a collocation point."""

    name: str                                          #: the name reported when it binds
    expression: Callable[[PointValues], ca.SX]         #: its value (scaled to order 1)
    bounds: Callable[[BoundsContext], tuple]           #: (lo, hi); +-inf for a side that is free
    passive: bool                                      #: depends on the passive motion (repeated per sling length)
    suggestion: str                                    #: what to relax when it binds


def _nonpositive(_ctx) -> tuple:
    return (-INF, 0.0)


def _unit(_ctx) -> tuple:
    return (-1.0, 1.0)


def _reach(ctx: BoundsContext) -> tuple:
    lo, hi = ctx.reach
    m = ctx.limits.reach_margin
    return ((lo + m) ** 2, (hi - m) ** 2)


def _task(i: int):
    """Bounds of task state i between the nodes: a coordinate fixed at the nodes (with zero rate and
    acceleration) is fixed in between, and an equality there would only make the Jacobian rank-deficient."""
    def bounds(ctx: BoundsContext) -> tuple:
        lo, hi = float(ctx.state_lo[i]), float(ctx.state_hi[i])
        return (-INF, INF) if lo == hi else (lo, hi)
    return bounds


def _joint_rows(stem: str, quantity: str, limits: tuple, passive: bool, suggestion: str) -> tuple:
    """Rows |quantity_j| / limit_j <= 1 for the three actuated joints (``limits``: constant names)."""
    return tuple(PathRow(f"{stem}-{j + 2}", lambda v, j=j, lim=lim: getattr(v, quantity)[j] / v.c[lim],
                         _unit, passive, suggestion) for j, lim in enumerate(limits))


_LIFT_A = "lengthen t_f or lower the payload mass (support A would lift)"
_TASK = ("x_H", "y_H", "phi", "x_H-rate", "y_H-rate", "phi-rate")
_TASK_SUGGESTIONS = ("widen the corridor", "check the start and end heights", "widen dphi",
                     "lengthen t_f or raise Limits.task_speed", "lengthen t_f or raise Limits.task_speed",
                     "lengthen t_f or raise Limits.phi_speed")

#: the path constraints of every collocation point, in the order of the NLP rows
PATH_ROWS: tuple[PathRow, ...] = (
    PathRow("stability", lambda v: (v.restoring - v.z * v.overturning) * 1e-5, lambda _: (0.0, INF), True,
            "lower u_min, lengthen t_f or widen dphi (the floor cannot be held)"),
    PathRow("support-force-A", lambda v: v.f_raw[0] * 1e-5, _nonpositive, True, _LIFT_A),
    PathRow("support-force-B", lambda v: v.f_raw[1] * 1e-5, _nonpositive, True, "lengthen t_f (support B would lift)"),
    PathRow("contact-A", lambda v: v.dy[0] * 1e2, _nonpositive, True, _LIFT_A),
    PathRow("contact-B", lambda v: v.dy[1] * 1e2, _nonpositive, True, "lengthen t_f"),
    *_joint_rows("joint-speed", "qad", ("joint_speed",) * 3, False, "lengthen t_f or raise Limits.joint_speed"),
    *_joint_rows("torque", "tau", ("torque2", "torque3", "torque4"), True, "lengthen t_f or raise Limits.torque"),
    PathRow("reach", lambda v: v.reach2, _reach, False, "move the poses inside the workspace"),
    *(PathRow(name, (lambda v, i=i: v.x[i]), _task(i), False, hint)
      for i, (name, hint) in enumerate(zip(_TASK, _TASK_SUGGESTIONS))),
)

#: what to relax when no path row binds but the dynamics (the end at rest) cannot be met
DYNAMICS_SUGGESTION = "lengthen t_f or relax the rate limits"
#: the indices of the rows that depend on the passive motion
PASSIVE_ROWS = tuple(i for i, row in enumerate(PATH_ROWS) if row.passive)


def row_index(name: str) -> int:
    """Index of the path row called ``name``."""
    return [row.name for row in PATH_ROWS].index(name)


def path_expressions(values: PointValues) -> ca.SX:
    """The path rows of one point, stacked in table order."""
    return ca.vertcat(*[row.expression(values) for row in PATH_ROWS])


def path_bounds(ctx: BoundsContext) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (lo, hi) of the path rows of one collocation point, each shape (len(PATH_ROWS),)."""
    lo, hi = zip(*(row.bounds(ctx) for row in PATH_ROWS))
    return np.array(lo, dtype=float), np.array(hi, dtype=float)


class NamedVector:
    """Entries of a vector (numeric or symbolic) by name."""

    def __init__(self, names: tuple, vector):
        self.names, self.vector = tuple(names), vector
        self._index = {n: i for i, n in enumerate(self.names)}

    def __getitem__(self, name: str):
        return self.vector[self._index[name]]


@dataclass(frozen=True)
class ParameterLayout:
    """Named layout of the NLP parameter vector.

    Order: the scenario (``SCENARIO_PARAMS``: m5, L6x, k, b), the switches
    (``SWITCHES``), the constants (``CONSTANTS``), then one relative error per
    extra sling length of a robust plan, then one per extra payload mass.
    """

    n_errors: int = 0  #: number of extra sling lengths
    n_mass: int = 0    #: number of extra payload masses

    @property
    def names(self) -> tuple:
        errors = tuple(f"sling_error_{i + 1}" for i in range(self.n_errors))
        masses = tuple(f"mass_error_{i + 1}" for i in range(self.n_mass))
        return (*SCENARIO_PARAMS, *SWITCHES, *CONSTANTS, *errors, *masses)

    @property
    def size(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        """Position of the entry ``name``."""
        return self.names.index(name)

    def named(self, P) -> NamedVector:
        """The whole vector ``P`` by name."""
        return NamedVector(self.names, P)

    def scenario(self, P):
        """The scenario entries (m5, L6x, k, b) of ``P``."""
        return P[0:len(SCENARIO_PARAMS)]

    def constants(self, P):
        """The constants part of ``P`` (``CONSTANTS`` in order)."""
        start = self.index(CONSTANTS[0])
        return P[start:start + len(CONSTANTS)]

    def sling_error(self, P, m: int):
        """The relative error of extra sling length m (1-based)."""
        return P[self.index(f"sling_error_{m}")]

    def mass_error(self, P, m: int):
        """The relative error of extra payload mass m (1-based)."""
        return P[self.index(f"mass_error_{m}")]

    def values(self, **named) -> np.ndarray:
        """The numeric vector from every entry given by name (``sling_errors``, ``mass_errors`` as sequences)."""
        errors = tuple(named.pop("sling_errors", ()))
        masses = tuple(named.pop("mass_errors", ()))
        if len(errors) != self.n_errors or len(masses) != self.n_mass:
            raise ValueError(f"expected {self.n_errors} sling and {self.n_mass} mass errors, got {len(errors)} "
                             f"and {len(masses)}")
        named.update({f"sling_error_{i + 1}": e for i, e in enumerate(errors)})
        named.update({f"mass_error_{i + 1}": e for i, e in enumerate(masses)})
        missing = set(self.names) - set(named)
        extra = set(named) - set(self.names)
        if missing or extra:
            raise ValueError(f"NLP parameters: missing {sorted(missing)}, unknown {sorted(extra)}")
        return np.array([float(named[n]) for n in self.names])


def constant_values(weights, limits) -> dict:
    """The constants of the parameter vector from the objective weights and the limits, by name."""
    return {"w_stability": weights.stability, "w_time": weights.time, "w_swing": weights.swing,
            "w_jerk": weights.jerk, "joint_speed": limits.joint_speed, "torque2": limits.torque[0],
            "torque3": limits.torque[1], "torque4": limits.torque[2], "task_jerk": limits.task_jerk,
            "phi_jerk": limits.phi_jerk}
