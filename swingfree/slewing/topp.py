"""TOPP-RA (the ``toppra`` package) on the slewing lift's joint path: the issue 20 peer of the slewing plan.

The geometric path is the joint-space straight line from the start's joints to the end's,
qa(s) = qa_start + s (qa_end - qa_start), qa = [theta2, theta3, theta4, theta0]: the path each joint's
quintic (the slewing baseline) follows, so that TOPP-RA and the baseline differ in their timing only.
Constraints, on a rigid level base with the payload hanging rigidly under P (toppra sees a fully
actuated system; the 3-D simulator then shows the base rocking and the spherical swing):

- joint speed and acceleration limits: the arm's ``SlewingPlanSettings.joint_speed/joint_accel`` and
  the slew drive's ``SlewingParams.slew_rate_max/slew_acc_max``, the slewing OCP's bounds;
- the stability floor over every tipping edge, u_s(edge) >= u_min: with m_ei the moment of body i about
  edge e (``stability.edge_moments``: weight and d'Alembert loads in 3-D, restoring positive),
  M_res - u_min M_ov = sum_i min(m_ei, u_min m_ei) for u_min >= 1, concave in the moments, and each m_ei
  is affine in s_dd and s_d^2 along the path; so the floor is exactly the 4 x 2^5 linear rows
  sum_i c_i m_ei >= 0, c_i in {1, u_min}, a ``SecondOrderConstraint`` (as ``plan.topp`` does over B).

toppra's profile has a constant path acceleration per grid interval (``ParametrizeConstAccel``); it is run
exactly as such (``motion.PathMotion``), with the jumps of the joint accelerations at its knots (at t = 0 and
t_f too: TOPP-RA has no jerk limit), which the result reports.
"""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass, field

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

from ..errors import SwingfreeError
from ..plan.result import PlanStatus
from ..plan.topp import DEFAULT_FLOOR, stability_rows
from . import kinematics as kin3
from .model import SlewingExcavator
from .motion import NA, PathMotion
from .ocp import SlewingPlanSettings

logging.getLogger("toppra").addHandler(logging.NullHandler())

_II = list(kin3.ACTUATED)


@dataclass(frozen=True)
class SlewingToppSettings:
    """What TOPP-RA is given on the slewing path (SI, radians)."""

    joint_speed: float = SlewingPlanSettings.joint_speed  #: |theta2..4_d| [rad/s]
    joint_accel: float = SlewingPlanSettings.joint_accel  #: |theta2..4_dd| [rad/s^2]
    u_min: float | None = DEFAULT_FLOOR  #: stability floor over every edge on the rigid model, >= 1 (None: none)
    gridpoints: int = 101                #: path grid points

    def __post_init__(self):
        for name in ("joint_speed", "joint_accel"):
            value = getattr(self, name)
            if not (isinstance(value, (int, float)) and np.isfinite(value) and value > 0):
                raise SwingfreeError(f"SlewingToppSettings.{name} must be a finite number > 0, got {value!r}")
        if self.u_min is not None and not (isinstance(self.u_min, (int, float)) and self.u_min >= 1.0):
            raise SwingfreeError(f"SlewingToppSettings.u_min = {self.u_min!r}: the linear form of the floor needs "
                                 "u_min >= 1 (or None)")
        if not (isinstance(self.gridpoints, int) and not isinstance(self.gridpoints, bool) and self.gridpoints >= 3):
            raise SwingfreeError(f"SlewingToppSettings.gridpoints = {self.gridpoints!r}: expected a whole number >= 3")


class JointLinePath(toppra.interpolator.AbstractGeometricPath):
    """qa(s) = start + s (end - start), s in [0, 1], (4,) joints [rad]: exact derivatives."""

    def __init__(self, start, end):
        self.start, self.end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)

    @property
    def dof(self) -> int:
        return NA

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, 1.0])

    @property
    def waypoints(self):
        return None

    def __call__(self, path_positions, order: int = 0):
        s = np.atleast_1d(np.asarray(path_positions, dtype=float))
        delta = self.end - self.start
        if order == 0:
            out = self.start[None, :] + s[:, None] * delta[None, :]
        elif order == 1:
            out = np.repeat(delta[None, :], s.size, axis=0)
        elif order == 2:
            out = np.zeros((s.size, NA))
        else:
            raise ValueError(f"order must be 0, 1 or 2, got {order}")
        return out[0] if np.ndim(path_positions) == 0 else out


class RigidSlewingArm:
    """Body moments about each tipping edge on a rigid level base, the payload hanging rigidly under P."""

    def __init__(self, model: SlewingExcavator):
        self.model = model
        self._stab = model.functions["stability"]
        self._delta = model.params.planar.delta

    def full(self, qa, qad, qadd) -> tuple:
        """(q, qd, qdd), each (9,): base level and at rest, theta5 keeping the sling vertical, psi = 0."""
        q, qd, qdd = np.zeros(kin3.N), np.zeros(kin3.N), np.zeros(kin3.N)
        q[_II], qd[_II], qdd[_II] = qa, qad, qadd
        q[4] = -np.pi / 2 - self._delta - np.sum(qa[:3])
        qd[4], qdd[4] = -np.sum(qad[:3]), -np.sum(qadd[:3])
        return q, qd, qdd

    def moments(self, qa, qad, qadd) -> np.ndarray:
        """Moments (20,) [N m] of the bodies (``stability.STABILITY_BODIES``) about each edge, edge-major."""
        return np.asarray(self._stab(*self.full(qa, qad, qadd))[4]).ravel()

    def static_us(self, qa) -> float:
        """u_s^dyn at rest in the pose qa (4,) on this rigid model [-]."""
        z = np.zeros(NA)
        return float(self._stab(*self.full(qa, z, z))[0])


def edge_rows(u_min: float, edges: int = len(kin3.EDGES)) -> np.ndarray:
    """F of the floor over every edge as F w <= 0, w the (edges x 5) moments edge-major: (edges 2^5, edges 5)."""
    block = stability_rows(u_min)
    return np.kron(np.eye(edges), block) if edges > 1 else block


@dataclass(frozen=True)
class SlewingToppResult:
    """A TOPP-RA profile of the slewing path as a joint motion, or why there is none."""

    status: PlanStatus                     #: SUCCESS or INFEASIBLE
    message: str                           #: what happened; on failure the path position and the binding constraints
    mode: str                              #: "time-optimal" or "fixed-duration"
    wall_time: float                       #: planning wall time [s]
    u_min: float | None                    #: the floor TOPP-RA held on the rigid model [-]
    motion: PathMotion | None = None       #: the profile, exactly as toppra computed it
    t_f: float = float("nan")              #: duration [s]
    accel_jump: tuple = (float("nan"), float("nan"))  #: max |qa_dd| at t = 0 and at t_f [rad/s^2]
    binding: tuple = field(default=())     #: constraints infeasible alone (on failure)

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.SUCCESS


def _constraints(arm: RigidSlewingArm, st: SlewingToppSettings, which=None) -> dict:
    p = arm.model.params
    v = np.r_[np.full(3, st.joint_speed), p.slew_rate_max]
    a = np.r_[np.full(3, st.joint_accel), p.slew_acc_max]
    cons = {"joint speed": toppra.constraint.JointVelocityConstraint(np.column_stack([-v, v])),
            "joint acceleration": toppra.constraint.JointAccelerationConstraint(np.column_stack([-a, a]))}
    if st.u_min is not None:
        f = edge_rows(st.u_min)
        cons["stability floor"] = toppra.constraint.SecondOrderConstraint(
            arm.moments, lambda q: f, lambda q: np.zeros(f.shape[0]), dof=NA)
    return {k: c for k, c in cons.items() if which is None or k in which}


def plan_slewing_topp(model: SlewingExcavator, qa_start, qa_end, settings: SlewingToppSettings | None = None,
                      duration: float | None = None) -> SlewingToppResult:
    """Parametrise the joint line from ``qa_start`` to ``qa_end`` (each (4,) [rad]): time-optimal, or with the
    given ``duration`` [s] (TOPPRAsd). No feasible parametrisation is an INFEASIBLE result naming the path
    position of the first grid point without a feasible path speed and the constraints infeasible alone."""
    st = settings or SlewingToppSettings()
    qa_start, qa_end = np.asarray(qa_start, dtype=float), np.asarray(qa_end, dtype=float)
    path = JointLinePath(qa_start, qa_end)
    arm = RigidSlewingArm(model)
    grid = np.linspace(0.0, 1.0, st.gridpoints)
    mode = "time-optimal" if duration is None else "fixed-duration"
    t = time.perf_counter()
    kind = toppra.algorithm.TOPPRA if duration is None else toppra.algorithm.TOPPRAsd
    algo = kind(list(_constraints(arm, st).values()), path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    if duration is not None:
        algo.set_desired_duration(float(duration))
    _, sds, _ = algo.compute_parameterization(0.0, 0.0)
    wall = time.perf_counter() - t
    if sds is None or not np.all(np.isfinite(sds)):
        return _diagnose(arm, path, grid, st, algo, duration, mode, wall)
    motion = PathMotion(qa_start, qa_end, grid, np.clip(sds, 0.0, None))
    jumps = np.abs(qa_end - qa_start) * np.abs(motion.sdds[[0, -1]])[:, None]
    return SlewingToppResult(PlanStatus.SUCCESS, f"{mode} profile of {motion.t_f:.3f} s", mode, wall, st.u_min,
                             motion, motion.t_f, (float(jumps[0].max()), float(jumps[1].max())))


def _diagnose(arm, path, grid, st, algo, duration, mode, wall) -> SlewingToppResult:
    what = f"a duration of {duration} s" if duration is not None else "a time-optimal profile"
    k = algo.problem_data.K
    bad = np.array([], dtype=int) if k is None else np.flatnonzero(~np.isfinite(k[:, 0]) | (k[:, 0] > k[:, 1] + 1e-12))
    i = int(bad[-1]) if bad.size else 0
    binding = tuple(name for name in _constraints(arm, st)
                    if toppra.algorithm.TOPPRA(list(_constraints(arm, st, {name}).values()), path,
                                               gridpoints=grid).compute_parameterization(0.0, 0.0)[1] is None)
    names = ", ".join(binding) or "the combination of the constraints"
    return SlewingToppResult(PlanStatus.INFEASIBLE, f"TOPP-RA found no feasible parametrisation of the slewing path "
                             f"for {what}: infeasible at s = {grid[i]:.3f} (grid point {i}); binding: {names}",
                             mode, wall, st.u_min, binding=binding)


def default_floor(model: SlewingExcavator, qa_start, qa_end, u_min=None, samples: int = 21) -> float | None:
    """The floor TOPP-RA holds: ``u_min`` if given, else ``plan.topp.DEFAULT_FLOOR`` capped at 0.98 of the rigid
    model's smallest u_s at rest along the path (which no timing beats); None where that is below 1."""
    if u_min is not None:
        return float(u_min) if u_min >= 1.0 else None
    arm = RigidSlewingArm(model)
    path = JointLinePath(qa_start, qa_end)
    rest = min(arm.static_us(qa) for qa in path(np.linspace(0.0, 1.0, samples)))
    floor = min(DEFAULT_FLOOR, 0.98 * rest)
    return floor if floor >= 1.0 else None
