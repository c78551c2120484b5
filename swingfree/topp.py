"""Time-optimal path parametrisation (TOPP-RA, the ``toppra`` package) of the paper's path.

The geometric path is the paper's: H on the vertical line x = x_H with the
bucket angle phi constant, as joint angles theta2..theta4(s), s in [0, 1]
the fraction of the height travelled. ``IKPath`` gives toppra the exact path
derivatives from the analytic IK and its task Jacobian (no spline fit).

Constraints, on a rigid base with the payload hanging rigidly under P (toppra
sees a fully actuated system; the simulator then shows the swing):

- joint velocity and acceleration limits;
- driving torques (17) through ``JointTorqueConstraint``;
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
from dataclasses import dataclass

import numpy as np
import toppra
import toppra.algorithm
import toppra.constraint

from . import kinematics as kin
from .errors import SwingfreeError
from .model import Excavator
from .trajectories import SampledTrajectory

logging.getLogger("toppra").setLevel(logging.ERROR)


class ToppError(SwingfreeError, RuntimeError):
    """toppra could not parametrise the path; the message names the grid point and the constraint."""


@dataclass(frozen=True)
class ToppLimits:
    """Joint-space limits for TOPP-RA."""

    joint_speed: float = 0.8                      #: |theta2..4_d| [rad/s]
    joint_accel: float = 1.0                      #: |theta2..4_dd| [rad/s^2]
    torque: tuple = (1.5e6, 6.0e5, 2.0e5)         #: |tau2|, |tau3|, |tau4| [N m]
    u_min: float | None = 1.15                    #: stability floor (None: none)
    gridpoints: int = 201                         #: path grid


class IKPath(toppra.interpolator.AbstractGeometricPath):
    """theta2..4(s) for H = (x_H, y_s + s (y_f - y_s)) and constant phi, with exact derivatives."""

    def __init__(self, model: Excavator, x_h: float, y_s: float, y_f: float, phi: float):
        self.model, self.x_h, self.y_s, self.y_f, self.phi = model, x_h, y_s, y_f, phi
        model.inverse_kinematics(x_h, np.array([y_s, y_f]), phi)  # raises if unreachable

    @property
    def dof(self) -> int:
        return 3

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, 1.0])

    @property
    def waypoints(self):
        return None

    def height(self, s):
        return self.y_s + np.asarray(s, float) * (self.y_f - self.y_s)

    def __call__(self, path_positions, order: int = 0):
        s = np.atleast_1d(np.asarray(path_positions, float))
        n = s.size
        pose = np.vstack([np.full(n, self.x_h), self.height(s), np.full(n, self.phi)])
        dpose = np.vstack([np.zeros(n), np.full(n, self.y_f - self.y_s), np.zeros(n)])
        q, qs, qss = (np.asarray(v).T for v in self.model.ik_rates(pose, dpose, np.zeros((3, n))))
        out = (q, qs, qss)[order] if order in (0, 1, 2) else None
        if out is None:
            raise ValueError(f"order must be 0, 1 or 2, got {order}")
        return out[0] if np.ndim(path_positions) == 0 else out


class RigidArm:
    """Inverse dynamics and body moments of the arm on a rigid base, payload hanging rigidly."""

    def __init__(self, model: Excavator, phi: float):
        self.model = model
        self.theta5 = float(kin.theta5_vertical(model.params, np.r_[0.0, 0.0, 0.0, phi]))
        fn = model.parametric
        self._id = fn["inverse_dynamics"]
        self._stab = fn["stability"]
        self._sp = model.scenario_values

    def _full(self, qa, qad, qadd):
        z = np.zeros(1)
        return (np.r_[z, qa, self.theta5, z], np.r_[z, qad, z, z], np.r_[z, qadd, z, z])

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


@dataclass
class ToppResult:
    """A TOPP-RA profile as a joint trajectory, with its duration and end-acceleration jumps."""

    trajectory: SampledTrajectory  #: joints on a 200 Hz grid, holding still afterwards
    t_f: float                     #: duration [s]
    accel_jump: dict               #: max |theta_dd| at t = 0 and t_f [rad/s^2]
    mode: str                      #: "time-optimal" or "fixed-duration"
    wall_time: float               #: planning wall time [s]


def _constraints(model: Excavator, phi: float, lim: ToppLimits, which=None):
    arm = RigidArm(model, phi)
    v = np.tile([-lim.joint_speed, lim.joint_speed], (3, 1))
    a = np.tile([-lim.joint_accel, lim.joint_accel], (3, 1))
    tau = np.column_stack([-np.asarray(lim.torque), np.asarray(lim.torque)])
    cons = {
        "joint speed": toppra.constraint.JointVelocityConstraint(v),
        "joint acceleration": toppra.constraint.JointAccelerationConstraint(a),
        "torque": toppra.constraint.JointTorqueConstraint(arm.torques, tau, np.zeros(3)),
    }
    if lim.u_min is not None:
        f = stability_rows(lim.u_min)
        cons["stability floor"] = toppra.constraint.SecondOrderConstraint(
            arm.moments, lambda q: f, lambda q: np.zeros(f.shape[0]), dof=3)
    if which is not None:
        cons = {k: c for k, c in cons.items() if k in which}
    return cons


def plan_topp(model: Excavator, x_h: float, y_s: float, y_f: float, phi: float,
              limits: ToppLimits | None = None, duration: float | None = None) -> ToppResult:
    """Parametrise the paper's path: time-optimal, or with the given ``duration`` [s] (TOPPRAsd).

    Raises
    ------
    ToppError
        Naming the height y_H of the first grid point where no feasible path
        velocity exists and the constraints that are infeasible alone there.
    """
    import time

    lim = limits or ToppLimits()
    path = IKPath(model, x_h, y_s, y_f, phi)
    grid = np.linspace(0.0, 1.0, lim.gridpoints)
    cons = _constraints(model, phi, lim)
    t = time.perf_counter()
    if duration is None:
        algo = toppra.algorithm.TOPPRA(list(cons.values()), path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
    else:
        algo = toppra.algorithm.TOPPRAsd(list(cons.values()), path, gridpoints=grid, parametrizer="ParametrizeConstAccel")
        algo.set_desired_duration(float(duration))
    traj = algo.compute_trajectory(0.0, 0.0)
    wall = time.perf_counter() - t
    if traj is None:
        raise _diagnose(model, path, grid, phi, lim, algo, duration)
    t_f = float(traj.duration)
    ts = np.linspace(0.0, t_f, max(int(t_f * 200.0), 50) + 1)
    q, qd, qdd = traj(ts), traj(ts, 1), traj(ts, 2)
    qd[[0, -1]] = 0.0
    return ToppResult(
        trajectory=SampledTrajectory(ts, q, qd, qdd), t_f=t_f,
        accel_jump={"start": float(np.abs(qdd[0]).max()), "end": float(np.abs(qdd[-1]).max())},
        mode="time-optimal" if duration is None else "fixed-duration", wall_time=wall,
    )


def _diagnose(model, path, grid, phi, lim, algo, duration) -> ToppError:
    what = f"a duration of {duration} s" if duration is not None else "a time-optimal profile"
    try:
        k = algo.problem_data.K
        bad = np.flatnonzero(~np.isfinite(k[:, 0]) | (k[:, 0] > k[:, 1] + 1e-12))
        i = int(bad[-1]) if bad.size else 0
    except Exception:  # noqa: BLE001 - diagnosis only
        i = 0
    y = float(path.height(grid[i]))
    binding = []
    for name in _constraints(model, phi, lim):
        alone = toppra.algorithm.TOPPRA(list(_constraints(model, phi, lim, {name}).values()), path, gridpoints=grid)
        if alone.compute_trajectory(0.0, 0.0) is None:
            binding.append(name)
    names = ", ".join(binding) or "the combination of the constraints"
    return ToppError(f"TOPP-RA found no feasible parametrisation for {what}: infeasible at y_H = {y:.3f} m "
                     f"(grid point {i}); binding: {names}")
