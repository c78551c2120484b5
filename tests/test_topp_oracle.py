"""TOPP-RA against independent optima, and the activity of its constraints on the paper's path.

(a) Durations against optima known in closed form:
    - a straight joint-space line with only a speed and an acceleration limit
      (bang-coast-bang), solved by toppra as ``swingfree.plan.topp.plan_topp`` calls it
      (``TOPPRA``, ``ParametrizeConstAccel``, the grid of ``ToppLimits``);
    - ``plan_topp`` itself on the paper's path with only the joint speed binding:
      the optimum is the speed-limit curve, sdot(s) = v / max_i |dtheta_i/ds|.
(b) On the paper's path with Fig. 5a's problem: which constraints are active on
    the time-optimal profile, evaluated along the returned trajectory with
    ``RigidArm`` (toppra's own model), and a profile 2 % faster violates one.
"""

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import pytest
import toppra
import toppra.algorithm
import toppra.constraint
import toppra.interpolator

from swingfree import load_problem
from swingfree.plan.settings import Limits
from swingfree.plan.topp import RigidArm, ToppSettings
from swingfree.plan.topp import plan_topp as _plan_topp


@dataclass(frozen=True)
class ToppLimits:
    """The limits these tests vary, in one flat object (the planner takes them as ``ToppSettings``)."""

    joint_speed: float = 0.8                # [rad/s]
    joint_accel: float = 1.0                # [rad/s^2]
    torque: tuple = (1.5e6, 6.0e5, 2.0e5)   # [N m]
    u_min: float | None = 1.15
    gridpoints: int = 201

    def settings(self) -> ToppSettings:
        limits = Limits(joint_speed=self.joint_speed, joint_accel=self.joint_accel, torque=self.torque)
        return ToppSettings(limits=limits, u_min=self.u_min, gridpoints=self.gridpoints)


def plan_topp(model, x_h, y_s, y_f, phi, lim: ToppLimits, duration=None):
    """``swingfree.plan.topp.plan_topp`` with these limits; it must find a profile."""
    res = _plan_topp(model, x_h, y_s, y_f, phi, lim.settings(), duration)
    assert res.success, res.message
    return res

ROOT = Path(__file__).resolve().parents[1]

# On a line toppra's profile (path speed squared linear in s between grid points) has a
# closed-form optimum on its grid (``grid_bang_coast_bang``); toppra's duration differs from
# it by at most 5.8e-7 at 201 points (1.4e-7 at 51, 1.6e-6 at 801: it grows with the number
# of stage LPs it solves). Tolerance 17 times that.
TOL_LP = 1e-5
# The grid optimum against the continuous one: the switch from bang to coast falls inside a
# grid interval: at most 2.9e-5 at 201 points (4.6e-4 at 51, 1.7e-6 at 801: second order),
# zero when the switch falls on a grid point.
TOL_LINE_GRID = 1e-4
# plan_topp with only the speed binding against the same optimum on its grid (below): 6e-8.
TOL_GRID = 1e-6
# Grid tolerances of the constraints between grid points, at the 201 points of ToppLimits,
# measured on Fig. 5a (and halving/quartering at 401 points, i.e. first/second order):
TOL_SPEED = 3e-4       # joint speed: 6.7e-5 above the limit (1.7e-5 at 401 points)
TOL_ACCEL = 2e-4       # joint acceleration: 1.9e-5 above (4.6e-6 at 401; 5.4e-5 with tau2 <= 2.9e5 N m)
TOL_US = 3e-5          # u_s floor: 5.6e-6 below (9e-9 at 401)
TOL_TORQUE = 1e-2      # torque where it binds: 3.8e-3 above (2.0e-3 at 401)


class JointLine(toppra.interpolator.AbstractGeometricPath):
    """Straight joint-space path q(s) = q0 + s (q1 - q0), s in [0, 1]."""

    def __init__(self, q0, q1):
        self.q0 = np.asarray(q0, dtype=float)
        self.dq = np.asarray(q1, dtype=float) - self.q0

    @property
    def dof(self) -> int:
        return self.q0.size

    @property
    def path_interval(self) -> np.ndarray:
        return np.array([0.0, 1.0])

    @property
    def waypoints(self):
        return None

    def __call__(self, path_positions, order: int = 0):
        s = np.atleast_1d(np.asarray(path_positions, dtype=float))
        if order == 0:
            out = self.q0 + s[:, None] * self.dq
        elif order == 1:
            out = np.tile(self.dq, (s.size, 1))
        elif order == 2:
            out = np.zeros((s.size, self.dof))
        else:
            raise ValueError(f"order must be 0, 1 or 2, got {order}")
        return out[0] if np.ndim(path_positions) == 0 else out


def bang_coast_bang(distance: float, v: float, a: float) -> float:
    """Minimum time [s] to move ``distance`` from rest to rest with |speed| <= v and |accel| <= a."""
    if distance > v * v / a:
        return distance / v + v / a
    return 2.0 * math.sqrt(distance / a)


def grid_bang_coast_bang(distance: float, v: float, a: float, gridpoints: int) -> float:
    """The same optimum on a grid of s in [0, 1] with the path speed squared x linear between grid points.

    With sdot_max = v / distance and |s_dd| <= a / distance, the largest x reachable at s_i
    from rest at both ends is min(2 a_s s_i, sdot_max^2, 2 a_s (1 - s_i)); each interval
    then takes 2 ds / (sqrt(x_i) + sqrt(x_i+1)).
    """
    s = np.linspace(0.0, 1.0, gridpoints)
    v_s, a_s = v / distance, a / distance
    x = np.minimum.reduce([2.0 * a_s * s, np.full(gridpoints, v_s**2), 2.0 * a_s * (1.0 - s)])
    root = np.sqrt(x)
    return float(np.sum(2.0 * np.diff(s) / (root[1:] + root[:-1])))


def duration_matches(t: float, t_opt: float, rel: float) -> bool:
    """True if a duration ``t`` equals the optimum ``t_opt`` to ``rel`` (relative)."""
    return abs(t / t_opt - 1.0) <= rel


def toppra_line_duration(distances, lim: ToppLimits) -> float:
    """Duration [s] of toppra's time-optimal profile along a straight joint line, configured as plan_topp."""
    n = len(distances)
    path = JointLine(np.zeros(n), distances)
    cons = [toppra.constraint.JointVelocityConstraint(np.tile([-lim.joint_speed, lim.joint_speed], (n, 1))),
            toppra.constraint.JointAccelerationConstraint(np.tile([-lim.joint_accel, lim.joint_accel], (n, 1)))]
    algo = toppra.algorithm.TOPPRA(cons, path, gridpoints=np.linspace(0.0, 1.0, lim.gridpoints),
                                   parametrizer="ParametrizeConstAccel")
    return float(algo.compute_trajectory(0.0, 0.0).duration)


@pytest.mark.parametrize("distances", [[2.0], [5.0], [0.3], [1.2, -2.5, 0.4]],
                         ids=["coast-on-grid", "coast", "bang-bang", "three-joints"])
def test_line_duration_is_the_closed_form_optimum(distances):
    """Straight joint line: the joint with the largest travel binds; bang-coast-bang (or bang-bang) in closed form."""
    lim = ToppLimits()
    travel = max(abs(d) for d in distances)
    t_opt = bang_coast_bang(travel, lim.joint_speed, lim.joint_accel)
    t_grid = grid_bang_coast_bang(travel, lim.joint_speed, lim.joint_accel, lim.gridpoints)
    t = toppra_line_duration(distances, lim)
    assert duration_matches(t, t_grid, TOL_LP), (t, t_grid)
    assert duration_matches(t_grid, t_opt, TOL_LINE_GRID) and t_grid >= t_opt * (1 - 1e-15)
    assert duration_matches(t, t_opt, TOL_LP + TOL_LINE_GRID), (t, t_opt)
    assert not duration_matches(1.11 * t, t_opt, TOL_LP + TOL_LINE_GRID)  # a result 11 % slower is refused


@pytest.fixture(scope="module")
def fig5a():
    return load_problem(ROOT / "problems" / "paper_fig5a.toml")


def _speed_limited_optimum(problem, v: float, gridpoints: int) -> tuple[float, float, float]:
    """Time-optimal duration on the paper's path with only |theta_i_d| <= v, from the IK alone.

    The path parameter s in [0, 1] is the fraction of the height travelled (as plan_topp's).
    Returns (continuous optimum, optimum on the grid, the grid's first-order cost): on a grid
    toppra's path speed squared is linear in s between grid points and zero at both ends, so
    the grid optimum is sum_i 2 ds / (sdot_i + sdot_i+1) with sdot_i on the speed-limit curve
    and sdot_0 = sdot_N = 0; the first and last intervals take twice their time on the curve,
    ds (1 / sdot_max(0) + 1 / sdot_max(1)) more than the continuous optimum.
    dtheta/ds by central differences of the analytic IK (step 1e-6, error ~1e-12).
    """
    m = problem.model

    def dq_ds(s):
        h = 1e-6
        y = lambda u: problem.y_start + u * (problem.y_end - problem.y_start)  # noqa: E731
        return (m.inverse_kinematics(problem.x_h, y(s + h), problem.phi)
                - m.inverse_kinematics(problem.x_h, y(s - h), problem.phi)) / (2 * h)

    fine = np.linspace(1e-6, 1.0 - 1e-6, 100001)
    inv_speed = np.abs(dq_ds(fine)).max(axis=1) / v            # 1 / sdot_max(s)
    t_cont = float(np.sum(0.5 * (inv_speed[1:] + inv_speed[:-1]) * np.diff(fine)))
    grid = np.linspace(0.0, 1.0, gridpoints)
    sdot = v / np.abs(dq_ds(np.clip(grid, 1e-6, 1 - 1e-6))).max(axis=1)
    sdot[[0, -1]] = 0.0
    t_grid = float(np.sum(2.0 * np.diff(grid) / (sdot[1:] + sdot[:-1])))
    ends = float(np.diff(grid)[0] * (inv_speed[0] + inv_speed[-1]))
    return t_cont, t_grid, ends


def test_plan_topp_speed_limited_duration_is_the_optimum(fig5a):
    """plan_topp on the paper's path, only the joint speed binding (acceleration 1e4 rad/s^2, no torque, no floor)."""
    pb = fig5a
    lim = ToppLimits(joint_accel=1e4, torque=(1e12, 1e12, 1e12), u_min=None)
    res = plan_topp(pb.model, pb.x_h, pb.y_start, pb.y_end, pb.phi, lim)
    t_cont, t_grid, ends = _speed_limited_optimum(pb, lim.joint_speed, lim.gridpoints)
    assert duration_matches(res.t_f, t_grid, TOL_GRID), (res.t_f, t_grid)
    # the grid's own cost, 1.6 % of the duration at 201 points, is the end intervals' (first order
    # in 1/N): to 4.0 % of it at 201 points, 2.0 % at 401, 1.0 % at 801
    assert t_grid - t_cont == pytest.approx(ends, rel=0.1)
    # a TOPP result 11 % slower than the optimum (here: planned for a 10 % lower speed limit) is refused
    slow = plan_topp(pb.model, pb.x_h, pb.y_start, pb.y_end, pb.phi,
                     ToppLimits(joint_speed=lim.joint_speed / 1.11, joint_accel=1e4, torque=lim.torque, u_min=None))
    assert slow.t_f == pytest.approx(1.11 * res.t_f, rel=1e-6)
    assert not duration_matches(slow.t_f, t_grid, TOL_GRID)


def _along(problem, res, lim: ToppLimits, speedup: float = 1.0) -> dict:
    """Constraint ratios along a TOPP trajectory (time-scaled by ``speedup``), on toppra's rigid model.

    Returns
    -------
    dict
        ``speed``, ``accel``: max |theta_i_d| / limit and max |theta_i_dd| / limit (over joints);
        ``torque``: (3,) max |tau_i| / limit; ``us``: min u_s of the rigid model.
    """
    arm = RigidArm(problem.model, problem.phi)
    ts = res.trajectory.ts
    q, qd, qdd = res.trajectory.evaluate(ts)
    qd, qdd = qd * speedup, qdd * speedup**2
    tau = np.array([arm.torques(*x) for x in zip(q, qd, qdd)])
    mom = np.array([arm.moments(*x) for x in zip(q, qd, qdd)])
    us = np.clip(mom, 0.0, None).sum(axis=1) / np.clip(-mom, 0.0, None).sum(axis=1)
    return {"speed": np.abs(qd).max() / lim.joint_speed, "accel": np.abs(qdd).max() / lim.joint_accel,
            "torque": np.abs(tau).max(axis=0) / np.asarray(lim.torque), "us": us.min()}


def _violated(r: dict, lim: ToppLimits) -> list[str]:
    """Names of the limits a profile violates beyond the grid tolerances."""
    bad = []
    if r["speed"] > 1 + TOL_SPEED:
        bad.append("speed")
    if r["accel"] > 1 + TOL_ACCEL:
        bad.append("acceleration")
    if np.any(r["torque"] > 1 + TOL_TORQUE):
        bad.append("torque")
    if lim.u_min is not None and r["us"] < lim.u_min - TOL_US:
        bad.append("stability floor")
    return bad


@pytest.fixture(scope="module")
def optimal_5a(fig5a):
    """Time-optimal TOPP profile of Fig. 5a with the limits `swingfree compare` uses (u_min from the problem)."""
    lim = ToppLimits(u_min=fig5a.plan.u_min)
    return lim, plan_topp(fig5a.model, fig5a.x_h, fig5a.y_start, fig5a.y_end, fig5a.phi, lim)


def test_time_optimal_profile_rides_the_floor_and_the_joint_limits(fig5a, optimal_5a):
    """u_s floor, joint speed and acceleration are active (reached within the grid tolerance), none is broken.

    With the default torque limits (1.5e6, 6e5, 2e5) N m the torques stay far below
    (max 21 % of the limit, tau2): on this path the torque constraint is not active.
    """
    lim, res = optimal_5a
    r = _along(fig5a, res, lim)
    assert _violated(r, lim) == []
    assert r["us"] == pytest.approx(lim.u_min, abs=TOL_US)
    assert r["speed"] == pytest.approx(1.0, abs=TOL_SPEED)
    assert r["accel"] == pytest.approx(1.0, abs=TOL_ACCEL)
    assert np.all(r["torque"] < 0.5)


def test_torque_limit_binds_when_it_is_the_tightest(fig5a, optimal_5a):
    """tau2 limited to 3e5 N m (static need along the path: 2.68e5): active, respected, and it costs time."""
    lim = ToppLimits(u_min=fig5a.plan.u_min, torque=(3.0e5, 6.0e5, 2.0e5))
    res = plan_topp(fig5a.model, fig5a.x_h, fig5a.y_start, fig5a.y_end, fig5a.phi, lim)
    r = _along(fig5a, res, lim)
    assert _violated(r, lim) == []
    assert r["torque"][0] == pytest.approx(1.0, abs=TOL_TORQUE)
    assert res.t_f > 1.05 * optimal_5a[1].t_f
    assert _violated(_along(fig5a, res, lim, speedup=1.02), lim)


def test_a_uniformly_faster_profile_violates_a_limit(fig5a, optimal_5a):
    """The same path 2 % faster (theta_d x 1.02, theta_dd x 1.02^2) breaks a limit: the profile was optimal."""
    lim, res = optimal_5a
    bad = _violated(_along(fig5a, res, lim, speedup=1.02), lim)
    assert "speed" in bad and "stability floor" in bad
