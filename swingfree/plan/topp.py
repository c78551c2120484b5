"""Time-optimal path parametrisation (TOPP-RA, the ``toppra`` package) of the paper's path.

The geometric path is the paper's: H on the vertical line x = x_H with the
bucket angle phi constant, as joint angles theta2..theta4(s), s in [0, 1]
the fraction of the height travelled. ``IKPath`` gives toppra the exact path
derivatives from the analytic IK and its task Jacobian (no spline fit).

Constraints, on a rigid base with the payload hanging rigidly under P (toppra
sees a fully actuated system; the simulator then shows the swing):

- joint velocity and acceleration limits;
- driving torques (17) through ``JointTorqueConstraint``; or, for a machine with hydraulics
  (``Limits.hydraulics``), the cylinder forces within relief (a ``SecondOrderConstraint``), the
  cylinder speeds and the shared pump flow (limits of the path speed, ``JointVelocityConstraintVarying``);
- the stability floor u_s >= u_min through ``SecondOrderConstraint``. With
  m_i the moment of body i about B, M_res - u_min M_ov = sum_i min(m_i, u_min m_i)
  (for u_min >= 1), a concave function of the moments, and every m_i is affine
  in s_dd and s_d^2 along the path. So the floor is exactly the 2^5 linear
  inequalities sum_i c_i m_i >= 0 with c_i in {1, u_min}: derived, not sampled.

toppra's profiles start and end with a non-zero path acceleration (a jump of
the joint accelerations at t = 0 and t_f) and have no jerk limit; the result
reports the size of those jumps (``accel_jump``) rather than hiding them.
"""

from __future__ import annotations

import itertools
import logging
import time
from dataclasses import dataclass, field

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

from .. import kinematics as kin
from ..errors import SwingfreeError
from ..model import Excavator
from ..trajectories import SampledTrajectory
from .result import PlanStatus
from .settings import Limits

# toppra logs through the standard logging module; the caller decides what to show
logging.getLogger("toppra").addHandler(logging.NullHandler())

#: the stability floor of TOPP-RA when a problem names none
DEFAULT_FLOOR = 1.15


class ToppError(SwingfreeError, ValueError):
    """A TOPP-RA setting that cannot be used (e.g. a floor below 1 for the linear form)."""


@dataclass(frozen=True)
class ToppSettings:
    """What TOPP-RA is given beside the shared ``Limits`` (of which it uses the joint limits)."""

    limits: Limits = field(default_factory=Limits)  #: joint speed, joint acceleration, torque
    u_min: float | None = DEFAULT_FLOOR             #: stability floor on the rigid model, >= 1 (None: none)
    gridpoints: int = 201                           #: path grid points

    def __post_init__(self):
        if self.u_min is not None and not (isinstance(self.u_min, (int, float)) and self.u_min >= 1.0):
            raise ToppError(f"ToppSettings.u_min = {self.u_min!r}: the linear form of the floor needs u_min >= 1 "
                            "(or None)")
        if not (isinstance(self.gridpoints, int) and self.gridpoints >= 3):
            raise ToppError(f"ToppSettings.gridpoints = {self.gridpoints!r}: expected a whole number >= 3")


class IKPath(toppra.interpolator.AbstractGeometricPath):
    """theta2..4(s) for the pose p(s) = start + s (end - start), s in [0, 1], with exact derivatives.

    The paper's path is ``IKPath.vertical``: H on x = x_H from y_s to y_f, phi constant.
    """

    def __init__(self, model: Excavator, start, end):
        self.model = model
        self.start, self.end = np.asarray(start, dtype=float), np.asarray(end, dtype=float)
        model.inverse_kinematics(*np.column_stack([self.start, self.end]))  # raises if unreachable

    @classmethod
    def vertical(cls, model: Excavator, x_h: float, y_s: float, y_f: float, phi: float) -> "IKPath":
        """The paper's path: H on the vertical line x = x_H, phi constant."""
        return cls(model, (x_h, y_s, phi), (x_h, y_f, phi))

    @property
    def dof(self) -> int:
        return 3

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, 1.0])

    @property
    def waypoints(self):
        return None

    def pose(self, s) -> np.ndarray:
        """Poses (3, N) at path positions s (N,)."""
        s = np.atleast_1d(np.asarray(s, float))
        return self.start[:, None] + s[None, :] * (self.end - self.start)[:, None]

    def __call__(self, path_positions, order: int = 0):
        s = np.atleast_1d(np.asarray(path_positions, float))
        n = s.size
        pose = self.pose(s)
        dpose = np.repeat((self.end - self.start)[:, None], n, axis=1)
        q, qs, qss = (np.asarray(v).T for v in self.model.ik_rates(pose, dpose, np.zeros((3, n))))
        out = (q, qs, qss)[order] if order in (0, 1, 2) else None
        if out is None:
            raise ValueError(f"order must be 0, 1 or 2, got {order}")
        return out[0] if np.ndim(path_positions) == 0 else out


class RigidArm:
    """Inverse dynamics and body moments of the arm on a rigid base, payload hanging rigidly.

    With ``phi`` the bucket angle is constant and so is theta5; without, theta5 keeps the
    sling vertical as the bucket turns (theta5 = -pi/2 - delta - phi, phi = theta2 + theta3 + theta4).
    """

    def __init__(self, model: Excavator, phi: float | None = None):
        self.model = model
        self.theta5 = None if phi is None else float(kin.theta5_vertical(model.params, np.r_[0.0, 0.0, 0.0, phi]))
        fn = model.parametric
        self._id = fn["inverse_dynamics"]
        self._stab = fn["stability"]
        self._sp = model.scenario_values

    def _full(self, qa, qad, qadd):
        z = np.zeros(1)
        if self.theta5 is not None:
            return (np.r_[z, qa, self.theta5, z], np.r_[z, qad, z, z], np.r_[z, qadd, z, z])
        theta5 = kin.theta5_vertical(self.model.params, np.r_[0.0, qa])
        return (np.r_[z, qa, theta5, z], np.r_[z, qad, -np.sum(qad), z], np.r_[z, qadd, -np.sum(qadd), z])

    def torques(self, qa, qad, qadd) -> np.ndarray:
        """tau2..tau4 [N m], shape (3,)."""
        return np.asarray(self._id(*self._full(qa, qad, qadd), self._sp)).ravel()[1:4]

    def moments(self, qa, qad, qadd) -> np.ndarray:
        """Net moment about B of each body [N m], shape (5,)."""
        return np.asarray(self._stab(*self._full(qa, qad, qadd), self._sp)[3]).ravel()


def stability_rows(u_min: float) -> np.ndarray:
    """F of the floor as F w <= 0 with w the 5 body moments: rows -c, c in {1, u_min}^5, shape (32, 5)."""
    if u_min < 1.0:
        raise ToppError(f"the linear form of the stability floor needs u_min >= 1, got {u_min}")
    return -np.array(list(itertools.product((1.0, u_min), repeat=5)))


@dataclass(frozen=True)
class ToppResult:
    """A TOPP-RA profile as a joint trajectory, or why there is none."""

    status: PlanStatus                       #: SUCCESS or INFEASIBLE
    message: str                             #: what happened; on failure the height and the binding constraints
    suggestion: str                          #: what to relax ("" on success)
    mode: str                                #: "time-optimal" or "fixed-duration"
    wall_time: float                         #: planning wall time [s]
    trajectory: SampledTrajectory | None = None  #: joints on a 200 Hz grid, holding still afterwards
    t_f: float = float("nan")                #: duration [s]
    accel_jump: tuple = (float("nan"), float("nan"))  #: max |theta_dd| at t = 0 and at t_f [rad/s^2]
    binding: tuple = ()                      #: constraints infeasible alone at the failing grid point

    @property
    def success(self) -> bool:
        return self.status is PlanStatus.SUCCESS


def _path_speed_limit(path, speed_limit):
    """A toppra velocity constraint from a limit on the path speed s_d(s) [1/s]: |q_j_d| <= |q_j_s| s_d_max(s)."""
    def vlim(s):
        bound = np.abs(path(s, 1)) * speed_limit(s) + 1e-12
        return np.column_stack([-bound, bound])
    return toppra.constraint.JointVelocityConstraintVarying(vlim)


def _cylinder_constraints(arm: RigidArm, hyd, path) -> dict:
    """The cylinder constraints of a machine with hydraulics along ``path``: the forces tau / (dL/dtheta) within
    relief (a second-order constraint, exact), and the cylinder speeds and the shared pump flow as limits of the
    path speed: with L_d = dL/dtheta q_s s_d and s_d >= 0 both are linear in s_d along the path."""
    lo, hi = hyd.force_limits()
    cap, rod = hyd.cap_areas, hyd.rod_areas
    q_flow = hyd.supply.pump_flow

    def force_rows(q):
        inv = np.diag(1.0 / hyd.arms(q))
        return np.vstack([inv, -inv])

    def cylinder_rates(s):  # dL/ds of each cylinder at path position s
        return hyd.arms(path(s)) * path(s, 1)

    def speed_limit(s):
        ls = cylinder_rates(s)
        limit = np.where(ls > 0, q_flow / cap, q_flow / rod) / np.maximum(np.abs(ls), 1e-12)
        return float(np.min(limit))

    def flow_limit(s):
        ls = cylinder_rates(s)
        return q_flow / max(float(np.sum(np.where(ls > 0, cap * ls, -rod * ls))), 1e-12)

    g = np.r_[hi, -lo]
    return {"cylinder force": toppra.constraint.SecondOrderConstraint(arm.torques, force_rows, lambda q: g, dof=3),
            "cylinder speed": _path_speed_limit(path, speed_limit),
            "pump flow": _path_speed_limit(path, flow_limit)}


def _constraints(model: Excavator, phi: float | None, st: ToppSettings, which=None, path=None):
    arm = RigidArm(model, phi)
    lim = st.limits
    v = np.tile([-lim.joint_speed, lim.joint_speed], (3, 1))
    a = np.tile([-lim.joint_accel, lim.joint_accel], (3, 1))
    tau = np.column_stack([-np.asarray(lim.torque), np.asarray(lim.torque)])
    cons = {
        "joint speed": toppra.constraint.JointVelocityConstraint(v),
        "joint acceleration": toppra.constraint.JointAccelerationConstraint(a),
    }
    if lim.hydraulics is None:
        cons["torque"] = toppra.constraint.JointTorqueConstraint(arm.torques, tau, np.zeros(3))
    else:  # the cylinders replace the torque limits
        cons.update(_cylinder_constraints(arm, lim.hydraulics, path))
    if st.u_min is not None:
        f = stability_rows(st.u_min)
        cons["stability floor"] = toppra.constraint.SecondOrderConstraint(
            arm.moments, lambda q: f, lambda q: np.zeros(f.shape[0]), dof=3)
    if which is not None:
        cons = {k: c for k, c in cons.items() if k in which}
    return cons


def plan_topp(model: Excavator, x_h: float, y_s: float, y_f: float, phi: float,
              settings: ToppSettings | None = None, duration: float | None = None) -> ToppResult:
    """Parametrise the paper's path: time-optimal, or with the given ``duration`` [s] (TOPPRAsd).

    No feasible parametrisation is a result with status INFEASIBLE whose message
    names the height y_H of the first grid point where no feasible path velocity
    exists and the constraints that are infeasible alone there.
    """
    return plan_topp_line(model, (x_h, y_s, phi), (x_h, y_f, phi), settings, duration)


def plan_topp_line(model: Excavator, start, end, settings: ToppSettings | None = None,
                   duration: float | None = None) -> ToppResult:
    """``plan_topp`` on the straight line between two poses (x_H, y_H, phi) [m, m, rad]."""
    st = settings or ToppSettings()
    path = IKPath(model, start, end)
    phi = float(path.start[2]) if path.start[2] == path.end[2] else None
    grid = np.linspace(0.0, 1.0, st.gridpoints)
    cons = _constraints(model, phi, st, path=path)
    mode = "time-optimal" if duration is None else "fixed-duration"
    t = time.perf_counter()
    kind = toppra.algorithm.TOPPRA if duration is None else toppra.algorithm.TOPPRAsd
    algo = kind(list(cons.values()), path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    if duration is not None:
        algo.set_desired_duration(float(duration))
    traj = algo.compute_trajectory(0.0, 0.0)
    wall = time.perf_counter() - t
    if traj is None:
        return _diagnose(model, path, grid, phi, st, algo, duration, mode, wall)
    t_f = float(traj.duration)
    ts = np.linspace(0.0, t_f, max(int(t_f * 200.0), 50) + 1)
    q, qd, qdd = traj(ts), traj(ts, 1), traj(ts, 2)
    qd[[0, -1]] = 0.0
    return ToppResult(PlanStatus.SUCCESS, f"{mode} profile of {t_f:.3f} s", "", mode, wall,
                      SampledTrajectory(ts, q, qd, qdd), t_f,
                      (float(np.abs(qdd[0]).max()), float(np.abs(qdd[-1]).max())))


def _diagnose(model, path, grid, phi, st, algo, duration, mode, wall) -> ToppResult:
    what = f"a duration of {duration} s" if duration is not None else "a time-optimal profile"
    try:
        k = algo.problem_data.K
        bad = np.flatnonzero(~np.isfinite(k[:, 0]) | (k[:, 0] > k[:, 1] + 1e-12))
        i = int(bad[-1]) if bad.size else 0
    except Exception:  # noqa: BLE001 - diagnosis only
        i = 0
    x, y, _ = path.pose(grid[i])[:, 0]
    binding = []
    for name in _constraints(model, phi, st, path=path):
        alone = toppra.algorithm.TOPPRA(list(_constraints(model, phi, st, {name}, path).values()), path,
                                        gridpoints=grid)
        if alone.compute_trajectory(0.0, 0.0) is None:
            binding.append(name)
    names = ", ".join(binding) or "the combination of the constraints"
    hint = {"stability floor": "lower u_min", "torque": "raise Limits.torque",
            "cylinder force": "raise [hydraulics] relief_pressure_MPa", "cylinder speed": "raise [hydraulics] "
            "pump_flow_l_min", "pump flow": "raise [hydraulics] pump_flow_l_min or lengthen the duration",
            "joint speed": "raise Limits.joint_speed", "joint acceleration": "raise Limits.joint_accel"}
    suggestion = " or ".join(hint[b] for b in binding) if binding else "lengthen the duration or relax the limits"
    return ToppResult(PlanStatus.INFEASIBLE, f"TOPP-RA found no feasible parametrisation for {what}: infeasible at "
                      f"y_H = {y:.3f} m, x_H = {x:.3f} m (grid point {i}); binding: {names}", suggestion, mode, wall,
                      binding=tuple(binding))
