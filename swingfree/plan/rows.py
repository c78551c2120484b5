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

from ..hydraulics import CYLINDERS, L_MIN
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
    points: dict = None  #: world positions (2,) of H, P and R (the payload) [m]
    scene: ca.SX = None  #: the scene part of the NLP parameters: faces (slots, FACES, 3) then the payload radius
    qa: ca.SX = None     #: actuated joint angles (3,) [rad]


@dataclass(frozen=True)
class BoundsContext:
    """What the rows' bounds depend on: the limits, the workspace and the request's state bounds."""

    limits: object          #: ``settings.Limits``
    reach: tuple            #: (inner, outer) radius of the boom+stick annulus [m]
    state_lo: np.ndarray    #: lower bounds of the state (15,)
    state_hi: np.ndarray    #: upper bounds of the state (15,)
    clearance: float | None = None  #: required clearance [m] (None: no clearance rows)
    used_slots: int = 0     #: scene polygons in use (the other slots' rows are left out)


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

#: smoothing width of the clearance rows [m]: each smooth max or min below is a bound on the true one
#: that is off by at most CLEARANCE_WIDTH log(number of terms) - see ``clearance_margin``
CLEARANCE_WIDTH = 0.02
#: the bodies that keep clear: (name, first point, second point, with the payload radius)
BODIES = (("payload", "R", "R", True), ("sling", "P", "R", False), ("bucket", "H", "P", False))


def clearance_margin(slots: int, faces: int) -> float:
    """How much the clearance rows may understate the true clearance [m] (the price of smoothness)."""
    return CLEARANCE_WIDTH * (np.log(faces) + np.log(2) + np.log(max(slots, 1)))


def _smooth_max(v, w: float):
    """w log sum exp(v / w), computed stably: between max(v) and max(v) + w log(len(v))."""
    m = ca.mmax(v)
    return m + w * ca.log(ca.sum1(ca.exp((v - m) / w)))


def _soft_min(v, w: float):
    """-w log sum exp(-v / w) of a vector: between min(v) - w log(len(v)) and min(v)."""
    return -_smooth_max(-v, w)


def _soft_min_pairs(a, b, w: float):
    """Elementwise -w log(exp(-a / w) + exp(-b / w)): between min(a, b) - w log 2 and min(a, b)."""
    m = ca.fmin(a, b)
    return m - w * ca.log(ca.exp((m - a) / w) + ca.exp((m - b) / w))


def clearance_expression(values: PointValues, body: tuple, slots: int, faces: int) -> ca.SX:
    """A lower bound of the clearance [m] of ``body`` from every polygon of the scene.

    With a polygon's faces n_i . x <= b_i and g_i(x) = n_i . x - b_i, a segment a-b is at
    least d from the polygon if some face has g_i(a) >= d and g_i(b) >= d (the segment lies
    beyond that face). Smoothly: the soft min over the two ends (below the min), the soft max
    over the faces less w log(faces) (below the max), and the soft min over the polygons - so
    the row never overstates the clearance and understates it by at most ``clearance_margin``.
    Unused slots hold a far-away half-plane and do not count.
    """
    _, first, second, with_radius = body
    w = CLEARANCE_WIDTH
    a, b = values.points[first], values.points[second]
    per_polygon = []
    for slot in range(slots):
        table = ca.reshape(values.scene[slot * faces * 3:(slot + 1) * faces * 3], 3, faces)  # columns [nx, ny, b]
        g = (table[0, :] * a[0] + table[1, :] * a[1] - table[2, :]).T
        if first != second:
            gb = (table[0, :] * b[0] + table[1, :] * b[1] - table[2, :]).T
            g = _soft_min_pairs(g, gb, w)
        per_polygon.append(_smooth_max(g, w) - w * np.log(faces))
    d = _soft_min(ca.vertcat(*per_polygon), w)
    return d - values.scene[-1] if with_radius else d


def _clearance_bounds(ctx: BoundsContext) -> tuple:
    return (-INF, INF) if ctx.clearance is None or ctx.used_slots == 0 else (float(ctx.clearance), INF)


def path_rows(slots: int = 0, faces: int = 4, hydraulics=None) -> tuple:
    """The path rows of a planner with room for ``slots`` scene polygons of ``faces`` faces each:
    ``PATH_ROWS``, then one clearance row per body (they depend on the passive motion), then, for a
    machine with ``hydraulics`` (a ``Hydraulics``), the cylinder rows (``hydraulic_rows``)."""
    extra = tuple(PathRow(f"clearance-{body[0]}", (lambda v, body=body: clearance_expression(v, body, slots, faces)),
                          _clearance_bounds, True,
                          "lower [plan] clearance, move the poses away from the obstacle or lengthen t_f")
                  for body in BODIES) if slots else ()
    if hydraulics is None:
        return PATH_ROWS + extra
    # the cylinders replace the torque limits: their rows leave the table (and the NLP)
    return tuple(r for r in PATH_ROWS if not r.name.startswith("torque-")) + extra + hydraulic_rows(hydraulics)


#: the cylinder rows hold at the collocation points; their bounds keep this share of relief, pump flow and power,
#: so that between the points and on the unilateral re-simulation they hold too (without it Fig. 5b's paper-mode
#: plan re-simulated 0.12 % above the pump, Fig. 6's 0.3 % above the boom's relief)
HYDRAULIC_MARGIN = 0.99
#: scales of the cylinder rows: pressure [Pa], flow [m^3/s], power [W]
P_SCALE, Q_SCALE, W_SCALE = 1e7, 400.0 * L_MIN, 1e5
#: smoothing of |x_d| in the pump-flow row [m/s] and of max(0, F x_d) in the pump-power row [W]: both
#: smooth forms are above the exact ones (by at most (A_cap + A_rod) / 2 * FLOW_EPS per cylinder, W_EPS / 2:
#: 10.7 l/min for the three cylinders at rest, less than 0.3 l/min at 0.05 m/s); at 2 mm/s IPOPT needed the
#: per-cylinder speed rows to converge (75 iterations on Fig. 5b without them), at 5 mm/s it does not (46)
FLOW_EPS, W_EPS = 5e-3, 100.0


def _cylinder_values(v: PointValues, hyd):
    """Cylinder forces F (3,) [N] (positive pushing) and rates L_d (3,) [m/s] at a collocation point."""
    arm = hyd.arms_symbolic(v.qa)
    return v.tau / arm, arm * v.qad


def supplied_flow(ld, hyd):
    """Smooth pump flow [m^3/s] of cylinder rates ``ld`` (3,): sum of A_cap x_d+ + A_rod x_d-, from above."""
    cap, rod = hyd.cap_areas, hyd.rod_areas
    mag = ca.sqrt(ld**2 + FLOW_EPS**2)
    return ca.sum1(0.5 * ca.DM(cap + rod) * mag + 0.5 * ca.DM(cap - rod) * ld)


def supplied_power(forces, ld):
    """Smooth pump power [W]: sum over the cylinders of max(0, F x_d) (the work the pump does), from above."""
    work = forces * ld
    return ca.sum1(0.5 * (work + ca.sqrt(work**2 + W_EPS**2)))


def _hyd_bounds(kind: str, j: int = 0):
    def bounds(ctx: BoundsContext) -> tuple:
        hyd = ctx.limits.hydraulics
        sup = hyd.supply
        m = HYDRAULIC_MARGIN
        if kind == "force":
            lo, hi = hyd.force_limits()
            return (m * lo[j] / (hyd.cap_areas[j] * P_SCALE), m * hi[j] / (hyd.cap_areas[j] * P_SCALE))
        if kind == "flow":
            return (-INF, m * sup.pump_flow / Q_SCALE)
        return (-INF, INF) if sup.pump_power is None else (-INF, m * sup.pump_power / W_SCALE)
    return bounds


def hydraulic_rows(hyd) -> tuple:
    """The cylinder rows: per cylinder its force within relief (rod side pulling, cap side pushing); the shared
    pump flow sum A_i |x_i_d| <= Q, which keeps every cylinder's speed within what the pump alone gives it
    (Q / A_cap extending, Q / A_rod retracting: rows of their own for these cost 540 NLP rows on Fig. 5b and,
    with FLOW_EPS = 5 mm/s, no iteration); the pump power sum max(0, F_i x_i_d) <= P (dropped without a power)."""
    rows = []
    for j, name in enumerate(CYLINDERS):
        rows.append(PathRow(f"{name}-force", lambda v, j=j: _cylinder_values(v, hyd)[0][j]
                            / (hyd.cap_areas[j] * P_SCALE), _hyd_bounds("force", j), True,
                            f"lengthen t_f, lower the payload or raise the {name} cylinder's "
                            "[hydraulics] relief_pressure_MPa"))
    rows.append(PathRow("pump-flow", lambda v: supplied_flow(_cylinder_values(v, hyd)[1], hyd) / Q_SCALE,
                        _hyd_bounds("flow"), False, "lengthen t_f or raise [hydraulics] pump_flow_l_min"))
    rows.append(PathRow("pump-power", lambda v: supplied_power(*_cylinder_values(v, hyd)) / W_SCALE,
                        _hyd_bounds("power"), True, "lengthen t_f or raise [hydraulics] pump_power_kW"))
    return tuple(rows)


HYDRAULIC_SUFFIXES = ("-force", "pump-flow", "pump-power")


def is_hydraulic(row: PathRow) -> bool:
    """Whether ``row`` is one of the cylinder rows of ``hydraulic_rows``."""
    return row.name.endswith(HYDRAULIC_SUFFIXES)


def worst_hydraulic_row(rows: tuple, path, times, limits) -> str | None:
    """The cylinder row that a motion planned without the cylinder rows breaks most, relative to its bound.

    ``path`` (len(rows), n_points) are the rows' values at the collocation points at times ``times``
    (n_points,) [s]; ``limits`` the ``Limits`` with the hydraulics. None when it breaks none of them.
    """
    ctx = BoundsContext(limits, (0.0, INF), np.zeros(15), np.zeros(15))
    path = np.asarray(path, dtype=float)
    best, where = 0.0, None
    for k, row in enumerate(rows):
        if not is_hydraulic(row):
            continue
        lo, hi = row.bounds(ctx)
        excess = np.zeros(path.shape[1])
        if np.isfinite(hi):
            excess = np.maximum(excess, (path[k] - hi) / max(abs(hi), 1e-9))
        if np.isfinite(lo):
            excess = np.maximum(excess, (lo - path[k]) / max(abs(lo), 1e-9))
        i = int(np.argmax(excess))
        if excess[i] > best:
            best, where = float(excess[i]), (row.name, float(times[i]))
    if where is None or best < 1e-3:  # a motion within 0.1 % of every cylinder limit: they are not the reason
        return None
    return f"{where[0]} at t = {where[1]:.2f} s (without the cylinder rows the motion needs {1 + best:.2f} x its limit)"


#: what to relax when no path row binds but the dynamics (the end at rest) cannot be met
DYNAMICS_SUGGESTION = "lengthen t_f or relax the rate limits"
def passive_indices(rows: tuple) -> list:
    """The indices of the rows that depend on the passive motion (repeated for every extra model)."""
    return [i for i, row in enumerate(rows) if row.passive]


def row_index(name: str) -> int:
    """Index of the path row called ``name``."""
    return [row.name for row in PATH_ROWS].index(name)


def path_expressions(values: PointValues, rows: tuple = PATH_ROWS) -> ca.SX:
    """The path rows of one point, stacked in table order."""
    return ca.vertcat(*[row.expression(values) for row in rows])


def path_bounds(ctx: BoundsContext, rows: tuple = PATH_ROWS) -> tuple[np.ndarray, np.ndarray]:
    """Bounds (lo, hi) of the path rows of one collocation point, each shape (len(rows),)."""
    lo, hi = zip(*(row.bounds(ctx) for row in rows))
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
    (``SWITCHES``), the constants (``CONSTANTS``), one relative error per
    extra sling length of a robust plan, one per extra payload mass, then the
    scene: the faces of every polygon slot (``scene.face_table`` flattened:
    slot, face, [n_x, n_y, b]) and the payload radius.
    """

    n_errors: int = 0    #: number of extra sling lengths
    n_mass: int = 0      #: number of extra payload masses
    scene_size: int = 0  #: entries of the scene (0: a planner without clearance rows)

    @property
    def names(self) -> tuple:
        errors = tuple(f"sling_error_{i + 1}" for i in range(self.n_errors))
        masses = tuple(f"mass_error_{i + 1}" for i in range(self.n_mass))
        scene = (*(f"scene_{i}" for i in range(self.scene_size - 1)), "payload_radius") if self.scene_size else ()
        return (*SCENARIO_PARAMS, *SWITCHES, *CONSTANTS, *errors, *masses, *scene)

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

    def scene(self, P):
        """The scene part of ``P`` (empty for a planner without clearance rows)."""
        return P[self.size - self.scene_size:self.size]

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
        scene = np.asarray(named.pop("scene", ()), dtype=float).ravel()
        if scene.size != self.scene_size:
            raise ValueError(f"expected {self.scene_size} scene entries, got {scene.size}")
        named.update(zip(self.names[self.size - self.scene_size:], scene))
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
