"""The predictive stability limiter (#17): each level on purpose, the lower bounds, the guard's floor, the hard tip
constraints, and the safe manoeuvre re-simulated on the plant."""

import math
from dataclasses import replace

import numpy as np
import pytest

from swingfree import load_problem
from swingfree.closedloop import run_closed_loop, summarize_run
from swingfree.control import Controller, Measurement
from swingfree.control.controller import _guard
from swingfree.control.limiter import (
    LimiterSettings,
    StabilityMonitor,
    brake_and_move,
    min_jerk_move,
    period_margin,
    rest_ceiling,
    safety_sensitivities,
)
from swingfree.control.mpc import MPCSettings, Prediction, TrackingMPC, blocks
from swingfree.errors import SwingfreeError
from swingfree.model import Excavator
from swingfree.simulate import simulate

from .test_closed_loop import LIFT

SENSORS = "[sensors]\nrate_hz = 20.0\nswing_noise_deg = 0.1\ndelay_s = 0.05\n"


def _load(tmp_path, extra: str):
    path = tmp_path / "lift.toml"
    path.write_text(LIFT + extra)
    return load_problem(path)


@pytest.fixture(scope="module")
def ctl(tmp_path_factory):
    """A controller of the 8 s lift (told 2500 kg, u_min 1.15) on its nominal machine."""
    from swingfree.closedloop import make_controller

    tmp = tmp_path_factory.mktemp("lim")
    out = make_controller(_load(tmp, SENSORS))
    out.tmp = tmp
    return out


def _prediction(theta, us, n_a=2e4, n_b=2e4, ye=None):
    us = np.asarray(us, float)
    y = np.column_stack([us, np.broadcast_to(n_a, us.shape), np.broadcast_to(n_b, us.shape)])
    return Prediction(np.arange(us.size), y, np.asarray(theta), Ye=np.zeros((us.size, 3, 4)) if ye is None else ye)


def _end(ctl):
    return ctl.reference.zs[-1, 0:3]


@pytest.mark.parametrize("field, value", [("confidence", -1.0), ("warn_margin", 0.001), ("grace", math.nan),
                                          ("act", "yes"), ("manoeuvre_duration", 0.1), ("tyre_floor", math.inf)])
def test_bad_limiter_settings_name_the_field(field, value):
    with pytest.raises(SwingfreeError, match=f"LimiterSettings.{field}"):
        LimiterSettings(**{field: value})


def test_ok_warn_and_stop_by_ceiling_with_grace_and_persistence(ctl):
    theta = ctl.theta_nominal
    c = rest_ceiling(ctl.model, ctl.step_model, _end(ctl), theta)
    high = _prediction(theta, np.full(5, c + 0.3))

    def level(u_min, t=1.0):
        return StabilityMonitor(ctl.model, ctl.step_model, u_min).assess(t, high, _end(ctl), theta, None)

    assert level(c - 0.2).level == "ok"
    warned = level(c - 0.03)
    assert warned.level == "warn" and "lower bound" in warned.reason
    mon = StabilityMonitor(ctl.model, ctl.step_model, c + 0.01)  # the end pose cannot hold u_min
    levels = [mon.assess(t, high, _end(ctl), theta, None).level for t in (0.0, 0.45, 0.5, 0.7, 0.75, 0.8)]
    assert levels == ["ok", "ok", "warn", "warn", "stop", "stop"]  # grace 0.5 s, then 0.25 s on end
    report = mon.report()
    assert report["first_stop_t"] == 0.75 and report["warn_count"] == 2
    assert f"estimated ceiling {c:.3f} < u_min" in report["reason"] and "kg ±" in report["reason"]


def test_a_short_excursion_of_the_prediction_does_not_stop(ctl):
    theta = ctl.theta_nominal
    c = rest_ceiling(ctl.model, ctl.step_model, _end(ctl), theta)
    u_min = c - 0.2
    mon = StabilityMonitor(ctl.model, ctl.step_model, u_min)
    dip, fine = _prediction(theta, [u_min + 0.3, u_min + 0.001]), _prediction(theta, [u_min + 0.3, u_min + 0.3])
    seq = [(0.5, dip), (0.55, dip), (0.6, fine), (0.65, dip), (0.7, dip), (0.75, dip), (0.8, dip), (0.85, dip),
           (0.9, dip)]
    levels = [mon.assess(t, p, _end(ctl), theta, None).level for t, p in seq]
    assert levels == ["warn", "warn", "ok"] + ["warn"] * 5 + ["stop"]  # the dip from 0.65 s lasts 0.25 s at 0.9 s
    assert "predicted min u_s" in mon.stop_reason


def test_stop_by_a_support_load_and_by_a_sensor_failure(ctl):
    theta = ctl.theta_nominal
    c = rest_ceiling(ctl.model, ctl.step_model, _end(ctl), theta)
    mon = StabilityMonitor(ctl.model, ctl.step_model, c - 0.2)
    lifting = _prediction(theta, np.full(3, c), n_b=np.array([2e4, -100.0, 5e3]))
    levels = [mon.assess(t, lifting, _end(ctl), theta, None).level for t in (0.5, 0.6, 0.75)]
    assert levels == ["warn", "warn", "stop"] and "support's predicted load -100 N" in mon.stop_reason
    mon = StabilityMonitor(ctl.model, ctl.step_model, c - 0.2)
    fine = _prediction(theta, np.full(3, c))
    a = mon.assess(0.0, fine, _end(ctl), theta, None, sensor_ok=False)  # at once, even within the grace
    assert a.level == "stop" and "sensor failure" in a.reason


def test_lower_bounds_lie_below_the_estimates_and_widen_with_the_covariance(ctl):
    theta = ctl.theta_nominal
    mon = StabilityMonitor(ctl.model, ctl.step_model, 1.0)
    ceiling, grad = mon.ceiling(_end(ctl), theta)
    assert grad[0] < 0 < ceiling  # more payload, less stability
    ye = np.zeros((3, 3, 4))
    ye[:, 0, 0] = -2e-4 * np.array([1.0, 2.0, 3.0])  # u_s per kg of payload
    pred = _prediction(theta, [1.5, 1.4, 1.45], ye=ye)
    cov = np.diag([0.01, 0.01, 0.02, 0.05]) ** 2
    a1 = mon.assess(1.0, pred, _end(ctl), theta, cov)
    a4 = mon.assess(1.05, pred, _end(ctl), theta, 4 * cov)
    for est, low1, low4 in ((a1.ceiling, a1.ceiling_low, a4.ceiling_low), (a1.us_min, a1.us_min_low, a4.us_min_low)):
        assert low4 < low1 < est
        assert est - low4 == pytest.approx(2 * (est - low1), rel=1e-9)  # the bound is at 3 sigma, sigma ~ sqrt(cov)
    sig = 3 * np.sqrt(cov[0, 0]) * theta[0] * 2e-4 * np.array([1.0, 2.0, 3.0])
    assert a1.us_min_low == pytest.approx(np.min([1.5, 1.4, 1.45] - sig), rel=1e-12)


def test_the_ceiling_is_the_full_models_u_s_at_rest(ctl):
    """Oracle: the model's own static equilibrium and stability measure (as the sweep computes the truth)."""
    for mass in (2500.0, 3800.0):
        plant = Excavator.from_params(ctl.model.params.replace(m5=mass))
        q = plant.equilibrium(plant.inverse_kinematics(*_end(ctl)))
        truth = plant.stability(q, np.zeros(6), np.zeros(6))
        theta = ctl.theta_nominal * np.array([mass / 2500.0, 1.0, 1.0, 1.0])
        assert rest_ceiling(ctl.model, ctl.step_model, _end(ctl), theta) == pytest.approx(truth, abs=1e-6)


def test_safety_sensitivities_match_perturbed_rollouts(ctl):
    """Oracle: the rollout of the period model at a perturbed theta (not its Jacobians)."""
    ref, sm, theta = ctl.reference, ctl.step_model, ctl.theta_nominal
    mpc = TrackingMPC(sm, ref, ctl.model, ctl.settings.mpc)
    mpc.linearise(0, ref.zs[0], np.zeros((ref.K, 3)), theta)
    n = ref.K

    def outputs(th):
        zs = np.asarray(sm.step.mapaccum(n)(ref.zs[0], ref.us.T, np.tile(th, (n, 1)).T, np.full((1, n), ref.h))).T
        return np.asarray(sm.outputs.map(n + 1)(np.vstack([ref.zs[0], zs]).T, th)).T[:, 0:3]

    for j, rel in ((0, 1e-3), (1, 1e-4)):  # payload mass, sling length
        th = theta.copy()
        th[j] *= 1 + rel
        fd = (outputs(th) - outputs(theta)) / (rel * theta[j])
        sens = safety_sensitivities(sm, mpc.lin)[:, 0, j]
        assert np.max(np.abs(sens - fd[:, 0])) < 0.02 * np.max(np.abs(fd[:, 0])), j


def test_the_guard_refuses_a_command_whose_predicted_u_s_breaks_the_floor(ctl):
    ref, sm, theta, h = ctl.reference, ctl.step_model, ctl.theta_nominal, ctl.period
    z0, u = ref.zs[1], ref.us[1]
    weight = theta[0] * ctl.model.params.g
    us_pred = period_margin(sm, z0, u, theta, 0.0, -1e12, weight, h)  # min of u_s over the period
    # oracle: the full unilateral model simulated over the period
    cmd = replace(ctl.first_command, t0=h, t1=2 * h, task=z0[0:9], jerk=u)
    sim = simulate(ctl.model, cmd, 2 * h, x0=z0[9:], t0=h)
    assert us_pred == pytest.approx(min(np.interp([1.5 * h, 2 * h], sim.ts, sim.us_dyn)), abs=2e-3)
    zero = np.zeros(3)
    for floor, refused in ((us_pred - 0.01, False), (us_pred + 0.01, True)):
        jerk, guarded, margin = _guard(z0[0:9], u, zero, ref, h, ctl.model, ctl.limits,
                                       lambda c, f=floor: period_margin(sm, z0, c, theta, f, 0.0, weight, h))
        assert np.array_equal(jerk, u) and guarded is refused and bool(margin < 0) is refused
    mon = StabilityMonitor(ctl.model, sm, 1.0)
    a = mon.assess(1.0, _prediction(theta, [2.0]), _end(ctl), theta, None, guard_margin=-0.01)
    assert a.level == "stop" and "the last guard" in a.reason


def test_the_mpc_keeps_the_tip_rows_hard_and_says_when_it_cannot(ctl):
    ref, theta = ctl.reference, ctl.theta_nominal
    z0, du = ref.zs[0], np.zeros((ref.K, 3))
    mpc = TrackingMPC(ctl.step_model, ref, ctl.model, MPCSettings())
    _, info = mpc.solve(0, z0, du, theta)
    assert info["status"] == "solved" and mpc.soft == 0
    assert np.min(mpc.prediction.y[1:, 0]) >= ref.u_min + mpc.s.hard_margin - 1e-6
    c = rest_ceiling(ctl.model, ctl.step_model, _end(ctl), theta)
    high = TrackingMPC(ctl.step_model, replace(ref, u_min=c + 0.3), ctl.model, MPCSettings())
    _, info = high.solve(0, z0, du, theta)
    assert info["status"] == "soft" and high.soft == 1  # the end pose at rest cannot hold this floor
    assert np.min(high.prediction.y[:, 0]) < c + 0.3  # and the prediction says so


def test_the_brake_stops_within_the_limits_before_moving_back(ctl):
    ref = ctl.reference
    k = int(round(1.0 / ref.h))
    x1 = ref.zs[k, 0:9]  # mid-lift, lowering
    target = ref.zs[k // 2, 0:3]
    assert x1[4] < -0.5 and target[1] > x1[1]
    us = brake_and_move(x1, target, 80, ref)
    task = _integrate(x1, us, ref.h)
    assert np.allclose(task[-1], np.r_[target, np.zeros(6)], atol=1e-9)  # at rest at the hold pose
    assert np.all(np.abs(us) <= np.abs(ref.uhi) + 1e-12) and np.all(np.abs(task[:, 6:9]) <= ref.hi[6:9] + 1e-9)
    # against the time-optimal stop (S-curve at the full jerk and acceleration limits): it slides at least as
    # far (the oracle is a bound) and at most twice as far (measured 1.35-1.71 x at 0.5-2 s into this lift)
    slide, best = x1[1] - task[:, 1].min(), _s_curve_stop(x1[4], x1[7], ref.hi[7], ref.uhi[1])
    assert best <= slide <= 2.0 * best
    # and it is no minimum-jerk move from where it is: that one, over 8 s, slides several metres down the path
    plain = _integrate(x1, min_jerk_move(x1, target, 160, ref.h), ref.h)
    assert x1[1] - plain[:, 1].min() > 2.0 * slide


def _s_curve_stop(v0, a0, acc, jerk, dt=1e-5):
    """Distance [m] of the quickest stop from rate v0 < 0 and acceleration a0 with |a| <= acc, |jerk| <= jerk."""
    v, a, x = v0, a0, 0.0
    while v < 0:
        j = -jerk if a > 0 and v + a * a / (2 * jerk) >= 0 else (jerk if a < acc else 0.0)
        x, v, a = x + v * dt, v + a * dt, min(a + j * dt, acc)
    return -x


def _integrate(x1, us, h):
    task = [np.asarray(x1, float)]
    for u in us:
        p, v, a = task[-1][0:3], task[-1][3:6], task[-1][6:9]
        task.append(np.r_[p + v * h + a * h * h / 2 + u * h**3 / 6, v + a * h + u * h * h / 2, a + u * h])
    return np.array(task)


def test_a_sensor_failure_stops_the_lift_and_the_commands_stay_finite(ctl):
    c2 = Controller(ctl.model, ctl.request, ctl.settings, plan=ctl.plan)
    ref, h = c2.reference, c2.period
    xp, qa = ref.zs[0, 9:], c2.first_command.sample([0.0])[0][0]
    c2.update(Measurement(0.0, xp[0], xp[3], xp[1], qa))
    for k in range(1, 8):
        cmd = c2.update(Measurement(k * h, np.nan, np.nan, np.nan, np.full(3, np.nan)))
        assert np.all(np.isfinite(cmd.task)) and np.all(np.isfinite(cmd.jerk))
    report = c2.limiter_report()
    assert c2.aborted and report["first_stop_t"] == pytest.approx(h) and "sensor failure" in report["reason"]
    assert report["levels"][:2] == ["ok", "stop"]


def test_an_infeasible_plant_is_stopped_and_brought_to_rest_on_a_safe_pose(ctl):
    """Told 2500 kg, lifting 3800 (end pose's true ceiling 1.10 < u_min 1.15): stopped, no lift-off on the plant,
    and the hold re-simulated on the plant for 3 s more from where the run ends: at rest, u_s >= u_min."""
    problem = _load(ctl.tmp, "[plant]\nmass = 3800.0\n" + SENSORS)
    run = run_closed_loop(problem, Controller(ctl.model, ctl.request, ctl.settings, plan=ctl.plan))
    c = run.controller
    report = c.limiter_report()
    assert c.aborted and report["first_stop_t"] <= 2.5  # 2.35 s on the #16 estimator (no heave measured)
    assert any(r in report["reason"] for r in ("estimated ceiling", "predicted min u_s", "the last guard"))
    s = summarize_run(run.result, problem.t_f)
    assert s["liftoff_time"] == 0.0 and s["min_us_dyn"] > 1.0 and s["max_dy_A"] < 0
    last = run.commands[-1]  # the harness's hold of the last task state
    assert np.allclose(last.task[1:3], report["manoeuvre"]["hold_pose"][1:3], atol=1e-9)
    assert np.max(np.abs(last.task[3:9])) < 1e-6  # the arm at rest in the hold pose
    res = run.result
    x_end = np.r_[res.q[-1, [0, 4, 5]], res.qd[-1, [0, 4, 5]]]
    hold = replace(last, t0=res.ts[-1], t1=res.ts[-1] + 3.0)
    sim = simulate(run.plant.model, hold, hold.t1, x0=x_end, t0=hold.t0)
    assert not sim.events and np.min(sim.us_dyn) >= problem.plan.u_min
    assert np.max(np.abs(np.degrees(sim.swing))) < 0.1 and np.max(sim.dy) < 0  # both tyres compressed
    plant = run.plant.model
    q = plant.equilibrium(plant.inverse_kinematics(*report["manoeuvre"]["hold_pose"]))
    assert plant.stability(q, np.zeros(6), np.zeros(6)) >= problem.plan.u_min + 0.02  # truly safe there


def test_a_plant_near_its_ceiling_is_warned_not_stopped(ctl):
    """3300 kg on the machine told 2500: the true ceiling 1.18 holds u_min 1.15 by 0.03."""
    problem = _load(ctl.tmp, "[plant]\nmass = 3300.0\n" + SENSORS)
    run = run_closed_loop(problem, Controller(ctl.model, ctl.request, ctl.settings, plan=ctl.plan))
    report = run.controller.limiter_report()
    assert not run.controller.aborted and report["first_stop_t"] is None and report["level"] == "warn"
    assert report["warn_count"] > 100 and report["levels"][:10] == ["ok"] * 10
    s = summarize_run(run.result, problem.t_f)
    assert s["liftoff_time"] == 0.0 and s["min_us_dyn"] >= problem.plan.u_min


def test_a_ceiling_within_the_ceiling_margin_stops_and_a_prediction_within_it_does_not(ctl):
    """The end pose's ceiling must hold u_min + ceiling_margin (0.025: a real machine's base rocks more than the
    model says); the predicted minimum only u_min + stop_margin (0.005)."""
    theta = ctl.theta_nominal
    c = rest_ceiling(ctl.model, ctl.step_model, _end(ctl), theta)
    u_min = c - 0.02

    def levels(settings, us):
        mon = StabilityMonitor(ctl.model, ctl.step_model, u_min, settings)
        return [mon.assess(t, _prediction(theta, us), _end(ctl), theta, None).level for t in (0.5, 0.6, 0.75)], mon

    stopped, mon = levels(LimiterSettings(), np.full(4, c + 0.3))
    assert stopped == ["warn", "warn", "stop"] and f"estimated ceiling {c:.3f} < u_min" in mon.stop_reason
    assert "+ 0.025" in mon.stop_reason
    assert levels(LimiterSettings(ceiling_margin=0.005), np.full(4, c + 0.3))[0] == ["warn"] * 3
    dipping = np.full(4, u_min + 0.01)  # the prediction 0.01 above u_min: warned, not stopped
    assert levels(LimiterSettings(ceiling_margin=0.005), dipping)[0] == ["warn"] * 3
    with pytest.raises(SwingfreeError, match="LimiterSettings.warn_margin"):
        LimiterSettings(ceiling_margin=0.06)

def test_the_end_margin_is_the_rows_robust_part_in_the_last_seconds_only(ctl):
    """In the motion's last relinearise_end seconds the stability and support rows ask end_margin more where
    feasible: the robust shift the QP drops when it is not (confidence 0: no other robust part)."""
    ref, theta = ctl.reference, ctl.theta_nominal
    du = np.zeros((ref.K, 3))
    mpc = TrackingMPC(ctl.step_model, ref, ctl.model, MPCSettings(end_margin=0.02))
    for k, in_end in ((ref.K // 2, False), (ref.K - 30, True)):
        mpc.solve(k, ref.zs[k], du, theta)
        shift = mpc._condense(k, ref.zs[k], du, blocks(k, ref.K, mpc.s, ref.h))[1]["robust_shift"]
        assert (np.max(shift) > 0) == in_end
    assert mpc.prediction.ks[-1] > ref.K  # the end phase predicts past t_f
    with pytest.raises(SwingfreeError, match="MPCSettings.end_margin"):
        MPCSettings(end_margin=-0.1)
