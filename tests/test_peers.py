"""TOPP-RA and input shaping: their own oracles, and the comparison command."""

import math
import re

import numpy as np
import pytest
import scipy.integrate

from swingfree.cli import main
from swingfree.plan import PlanStatus, shaping, topp
from swingfree.trajectories import Quintic

from .test_problem_cli import ROOT


@pytest.mark.parametrize("name", shaping.SHAPERS)
def test_shaped_profile_leaves_a_rigid_base_pendulum_at_rest(name):
    """Linear pendulum on a pivot moved horizontally by the shaped profile: no residual swing."""
    g, length = 9.81, 1.5
    omega = shaping.pendulum_frequency(g, length)
    prof = shaping.ShapedProfile.over(0.0, 3.0, 6.0, shaping.design(name, omega))
    assert prof.t_f == pytest.approx(6.0)

    def rhs(t, x):  # theta_dd = -(g theta + x_P_dd) / L
        return [x[1], -(g * x[0] + float(prof.values(np.array([t]))[2][0])) / length]

    shifts = prof.shaper.times
    breaks = sorted({0.0, 6.0, *shifts, *(ti + prof.reference.t_f for ti in shifts)})
    x = [0.0, 0.0]
    for a, b in zip(breaks[:-1], breaks[1:]):
        x = scipy.integrate.solve_ivp(rhs, (a, b), x, rtol=1e-11, atol=1e-13, method="DOP853").y[:, -1]
    amplitude = math.hypot(x[0], x[1] / omega)
    # the unshaped reference quintic (shortened by the shaper), for scale
    q = prof.reference
    y = [0.0, 0.0]
    y = scipy.integrate.solve_ivp(lambda t, s: [s[1], -(g * s[0] + float(q.values(np.array([t]))[2][0])) / length],
                                  (0, q.t_f), y, rtol=1e-11, atol=1e-13, method="DOP853").y[:, -1]
    unshaped = math.hypot(y[0], y[1] / omega)
    assert unshaped > 1e-3
    if name == "EI":  # EI trades 5 % residual at the design frequency for robustness
        assert amplitude == pytest.approx(0.05 * unshaped, rel=1e-4)
    else:
        assert amplitude < 1e-7


def test_ei_shaper_is_more_robust_than_zv():
    g = 9.81
    omega = shaping.pendulum_frequency(g, 1.5)

    def residual(shaper, w):
        # residual vibration of an impulse train on an undamped mode at w, relative to one impulse
        a, t = np.array(shaper.amplitudes), np.array(shaper.times)
        return abs(np.sum(a * np.exp(1j * w * t)))

    zv, ei = shaping.design("ZV", omega), shaping.design("EI", omega)
    assert residual(zv, omega) < 1e-12 and residual(ei, omega) == pytest.approx(0.05, abs=1e-12)
    assert residual(ei, 1.2 * omega) < residual(zv, 1.2 * omega)


def test_stability_floor_rows_reproduce_the_ratio():
    rng = np.random.default_rng(0)
    f = topp.stability_rows(1.15)
    for _ in range(20):
        m = rng.normal(0, 1e5, 5)
        res, ov = np.maximum(m, 0).sum(), np.maximum(-m, 0).sum()
        assert (np.max(f @ m) <= 0) == (res - 1.15 * ov >= 0)


@pytest.fixture(scope="module")
def topp_pair(model):
    settings = topp.ToppSettings()
    fast = topp.plan_topp(model, 4.0, 4.0, -4.5, math.pi, settings)
    fixed = topp.plan_topp(model, 4.0, 4.0, -4.5, math.pi, settings, duration=12.0)
    assert fast.success and fixed.success, (fast.message, fixed.message)
    return fast, fixed


def test_fixed_duration_topp_meets_the_duration(topp_pair):
    assert topp_pair[1].t_f == pytest.approx(12.0, rel=1e-3)


def test_time_optimal_topp_is_the_fastest_under_its_limits(model, topp_pair):
    fast, _ = topp_pair
    lim = topp.ToppSettings().limits
    assert fast.t_f < 12.0
    ts = np.linspace(0, fast.t_f, 2000)
    q, qd, qdd = fast.trajectory.evaluate(ts)
    assert np.abs(qd).max() <= lim.joint_speed * 1.01
    assert np.abs(qdd).max() <= lim.joint_accel * 1.01
    # a quintic along the same path that respects the same limits cannot be faster
    for t_f in (fast.t_f * 0.98,):
        from swingfree.trajectories import TaskSpaceTrajectory
        tr = TaskSpaceTrajectory(model.ik_rates, 4.0, Quintic(4.0, -4.5, t_f), math.pi)
        _, qd_q, qdd_q = tr.evaluate(np.linspace(0, t_f, 2000))
        assert np.abs(qd_q).max() > lim.joint_speed or np.abs(qdd_q).max() > lim.joint_accel


def test_topp_path_is_the_paper_line(model, topp_pair):
    fast, _ = topp_pair
    ts = np.linspace(0, fast.t_f, 50)
    q, _, _ = fast.trajectory.evaluate(ts)
    for row in q:
        h = model.points(np.r_[0.0, row, 0.0, 0.0])["H"]
        assert h[0] == pytest.approx(4.0, abs=1e-6)
        assert row.sum() == pytest.approx(math.pi, abs=1e-6)


def test_topp_infeasible_floor_is_a_status_naming_the_height_and_constraint(model):
    res = topp.plan_topp(model, 4.0, 4.0, -4.5, math.pi, topp.ToppSettings(u_min=1.45))
    assert res.status is PlanStatus.INFEASIBLE and res.trajectory is None
    assert re.search(r"y_H = .* m .*binding: stability floor", res.message)
    assert res.binding == ("stability floor",) and "lower u_min" in res.suggestion


def test_topp_floor_below_one_is_refused():
    with pytest.raises(topp.ToppError, match="u_min >= 1"):
        topp.ToppSettings(u_min=0.9)


def test_compare_writes_one_row_per_planner(tmp_path):
    out = tmp_path / "cmp"
    assert main(["compare", str(ROOT / "problems/paper_fig6.toml"), "--out", str(out), "--no-robustness"]) == 0
    lines = (out / "table.csv").read_text().splitlines()
    header = lines[0].split(",")
    assert header[0] == "planner" and "min_us_dyn" in header and "residual_swing_deg" in header
    planners = [line.split(",")[0] for line in lines[1:]]
    assert planners == ["quintic", "topp_time_optimal", "topp_fixed", "zv", "zvd", "ei", "ocp_line", "ocp_line_robust"]
    for name in ("quintic", "zv", "ocp_line", "ocp_line_robust"):
        assert (out / name / "plan.csv").exists()
    assert (out / "overlay.png").stat().st_size > 10_000
