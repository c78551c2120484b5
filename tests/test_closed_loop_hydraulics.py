"""The closed loop on the hydraulic plant (#18): the valves led by the told lag, summary.json's hydraulic keys, the
MPC's cylinder rows (against finite differences, an independent inverse dynamics and the nonlinear rollout) and a
closed loop on a cut pump that keeps its demand within it."""

import contextlib
import io
import json
from dataclasses import replace

import numpy as np
import pytest

from swingfree import load_problem
from swingfree.cli import main
from swingfree.closedloop import (
    HYDRAULIC_SUMMARY_KEYS,
    SUMMARY_KEYS,
    make_controller,
    run_closed_loop,
    run_summary,
    summarize_run,
    true_plant,
)
from swingfree.control.hydrorows import ROWS, cylinder_values, row_bounds, rows_function
from swingfree.control.mpc import TrackingMPC, blocks
from swingfree.control.stepmodel import rest_state
from swingfree.errors import ProblemError
from swingfree.hydraulics import CYLINDERS, L_MIN, MPA
from swingfree.hydroplant import HydraulicPlant, valve_demand
from swingfree.loopstudy import resimulate
from swingfree.plan.rows import FLOW_EPS, HYDRAULIC_MARGIN, P_SCALE, Q_SCALE, W_EPS, W_SCALE

from .test_closed_loop import LIFT
from .test_problem_cli import ROOT

PROBLEM = ROOT / "problems" / "closed_loop_hydraulics.toml"
#: the pump cut to half, told and true, and the true swing 13 deg instead of the told 7: the MPC must take out more
#: swing than planned (without the cylinder rows its corrections ask the pump for 219 l/min)
CUT = {"pump_flow_l_min = 400.0": "pump_flow_l_min = 200.0",
       "[plant]                           # the true machine (here: the told valves; 0.10 is 25 % slower)":
       "[plant]\npump_flow_l_min = 200.0\nswing_deg = -13.0"}
#: what the rows' linearisation and their row points (every 2 periods) leave above the pump [relative]
PUMP_TOLERANCE = 0.02


def _variant(tmp_path, changes: dict, name: str = "p.toml"):
    text = PROBLEM.read_text()
    for old, new in changes.items():
        assert old in text
        text = text.replace(old, new)
    path = tmp_path / name
    path.write_text(text)
    return load_problem(path)


@pytest.fixture(scope="module")
def told(tmp_path_factory):
    """``swingfree closed-loop`` of the problem file (told valves): its exit status, summary.json, folder and what
    it printed."""
    out = tmp_path_factory.mktemp("clh")
    with contextlib.redirect_stdout(io.StringIO()) as printed:
        code = main(["closed-loop", str(PROBLEM), "--out", str(out), "--no-robust"])
    return code, json.loads((out / "summary.json").read_text()), out, printed.getvalue()


@pytest.fixture(scope="module")
def cut(tmp_path_factory):
    """The closed loop on the cut pump, with the MPC's cylinder rows and without them (same seed)."""
    problem = _variant(tmp_path_factory.mktemp("cut"), CUT)
    with_rows = run_closed_loop(problem)
    ctl = make_controller(problem)
    ctl.mpc.sm = replace(ctl.mpc.sm, cylinders=None)  # today's MPC: no cylinder rows
    ctl.limiter.sm = ctl.step_model = ctl.mpc.sm
    return problem, with_rows, run_closed_loop(problem, ctl)


def test_the_machine_control_leads_the_valves_by_the_told_lag(tmp_path):
    problem = _variant(tmp_path, {"[plant]                           # the true machine (here: the told valves; "
                                  "0.10 is 25 % slower)\nvalve_time_constant_s = 0.08":
                                  "[plant]\nvalve_time_constant_s = 0.10"})
    plant = true_plant(problem)
    assert isinstance(plant, HydraulicPlant)
    assert plant.valve_lead == 0.08 and plant.hydraulics.supply.valve_time_constant == 0.10  # told lead, true lag


def test_actuators_with_hydraulics_are_refused(tmp_path):
    with pytest.raises(ProblemError, match=r"\[actuators\]: with \[hydraulics\] the controller is told the valves' "
                                           r"lag as \[hydraulics\] valve_time_constant_s"):
        _variant(tmp_path, {"[sensors]": "[actuators]\ntime_constant_s = 0.15\n[sensors]"})


def test_the_closed_loop_on_the_told_cylinders_is_swing_free_and_reports_them(told):
    code, s, _, printed = told
    assert code == 0 and s["status"] == "ok"
    boom = s["peak_pressure_MPa"]["boom"]
    assert f"peak p boom    {boom['value']:.1f} MPa ({boom['side']}, relief 32)" in printed
    assert f"peak pump flow  {s['peak_pump_flow_l_min']['value']:.0f} l/min (pump 400)" in printed
    assert s["residual_swing_deg"] < 0.05 and s["min_us_dyn"] >= 1.0 and s["liftoff_time"] == 0.0
    assert set(s) == set(SUMMARY_KEYS) | set(HYDRAULIC_SUMMARY_KEYS)
    assert s["estimates"]["actuator_lag_s"] == 0.0  # no servo lag identified: the valves are led
    assert set(s["peak_pressure_MPa"]) == set(CYLINDERS)
    boom = s["peak_pressure_MPa"]["boom"]
    # the boom holds 4300 kg near its relief (30.3 MPa at the start, the plan's rows keep 99 % of 32 MPa)
    assert boom["side"] == "cap" and boom["relief"] == 32.0 and 29.0 < boom["value"] < HYDRAULIC_MARGIN * 32.0
    assert s["peak_pressure_MPa"]["stick"]["side"] == "rod"
    for key in ("peak_pump_flow_l_min", "peak_pump_demand_l_min"):
        assert s[key]["pump"] == 400.0 and 150.0 < s[key]["value"] <= 400.0 and 0.0 <= s[key]["t"] <= 17.0


def test_the_executed_joints_re_simulate_to_the_summary_on_the_rigid_machine(told):
    """The cylinders are rigid: the plant's actual joints (executed.csv) driven as ideal joints of the true rigid
    machine give the run's stability and swing."""
    _, s, out, _ = told
    problem = load_problem(PROBLEM)
    again = resimulate(problem, out / "executed.csv", problem.t_f)
    assert again["min_us_dyn"] == pytest.approx(s["min_us_dyn"], abs=1e-4)
    assert again["residual_swing_deg"] == pytest.approx(s["residual_swing_deg"], abs=2e-3)


def test_the_summary_peaks_are_the_plants_series(cut):
    _, run, _ = cut
    s = run_summary(run)
    res, hyd = run.result, run.plant.hydraulics
    force = res.tau / hyd.arms(res.q[:, 1:4])  # F = tau / (dL/dtheta), computed here
    for j, name in enumerate(CYLINDERS):
        p = np.where(force[:, j] > 0, force[:, j] / hyd.cap_areas[j], -force[:, j] / hyd.rod_areas[j]) / MPA
        i = int(np.argmax(p))
        assert s["peak_pressure_MPa"][name]["value"] == pytest.approx(p[i], rel=1e-12)
        assert s["peak_pressure_MPa"][name]["t"] == res.ts[i]
    v = np.column_stack([res.extra[f"valve_{c}"] for c in CYLINDERS])
    demand = np.sum(np.where(v > 0, hyd.cap_areas * v, -hyd.rod_areas * v), axis=1) / L_MIN
    assert s["peak_pump_demand_l_min"]["value"] == pytest.approx(demand.max(), rel=1e-12)
    assert s["peak_pump_flow_l_min"]["value"] == pytest.approx(res.extra["pump_flow"].max() / L_MIN, rel=1e-12)
    assert s["peak_pump_flow_l_min"]["pump"] == 200.0  # the true pump


def test_a_closed_loop_on_a_cut_pump_keeps_its_demand_within_the_pump(cut):
    problem, with_rows, without = cut
    q = 200.0
    peak = valve_demand(with_rows.result, with_rows.plant.hydraulics).max() / L_MIN
    assert with_rows.status == "ok" and peak <= q * (1 + PUMP_TOLERANCE)  # measured 201.7 l/min
    assert np.min(with_rows.result.extra["flow_share"]) > 1 - PUMP_TOLERANCE
    # the rows are what keeps it there: without them the MPC's corrections ask the pump for more
    assert valve_demand(without.result, without.plant.hydraulics).max() / L_MIN > 1.05 * q  # measured 219.2
    assert with_rows.controller.plan.success and with_rows.controller.limits.hydraulics.supply.pump_flow == \
        pytest.approx(q * L_MIN)  # the nominal plan has the cylinder rows of the told (cut) pump
    lag = with_rows.controller.settings.lag  # the set-points carry no servo lead: the machine control leads
    assert not lag.identify and lag.prior == 0.0 and all(c.lead == 0.0 for c in with_rows.commands)


def _state(model, hyd):
    """A period state mid-motion: task pose, rate and acceleration, the passive state off its rest."""
    z = np.r_[4.0, 1.0, np.pi, 0.3, -0.4, 0.1, 0.2, -0.1, 0.05, np.zeros(6)]
    qa = np.asarray(model.ik_rates(z[0:3], z[3:6], z[6:9])[0]).ravel()
    z[9:] = rest_state(model, qa, model.scenario_values) + np.r_[0.002, 0.1, -0.001, 0.01, 0.2, 0.003]
    return z


def test_the_rows_are_the_cylinder_forces_and_the_smooth_pump_flow(cut):
    problem = cut[0]
    model, hyd = problem.model, problem.hydraulics
    z, th = _state(model, hyd), model.scenario_values
    g, D = (np.asarray(a) for a in rows_function(model, hyd)(z, th))
    g = g.ravel()
    # an independent route: the full model's inverse dynamics with the passive accelerations of its split (16)
    qa, qad, qadd = (np.asarray(a).ravel() for a in model.ik_rates(z[0:3], z[3:6], z[6:9]))
    xp_dot = np.asarray(model.parametric["passive_rhs"](z[9:], qa, qad, qadd, [1.0, 1.0], th)).ravel()
    q, qd = np.r_[z[9], qa, z[10], z[11]], np.r_[z[12], qad, z[13], z[14]]
    qdd = np.r_[xp_dot[3], qadd, xp_dot[4], xp_dot[5]]
    tau = np.asarray(model.torques(q, qd, qdd)).ravel()
    force = tau / hyd.arms(qa)
    assert g[:3] * hyd.cap_areas * P_SCALE == pytest.approx(force, rel=1e-9)
    exact = hyd.flows(qa[None], qad[None]).sum()
    assert exact <= g[3] * Q_SCALE <= exact + 0.5 * np.sum(hyd.cap_areas + hyd.rod_areas) * FLOW_EPS
    # the Jacobian against central differences
    fd = np.column_stack([(np.asarray(rows_function(model, hyd)(z + e, th)[0]).ravel()
                           - np.asarray(rows_function(model, hyd)(z - e, th)[0]).ravel()) / 2e-6
                          for e in np.eye(15) * 1e-6])
    assert np.max(np.abs(D - fd)) < 1e-6 * np.max(np.abs(D))
    assert np.max(np.abs(D[4] - fd[4])) < 1e-6 * np.max(np.abs(D[4]))  # the power row, on its own scale
    lo, hi = row_bounds(hyd)
    ld = hyd.arms(qa) * qad
    work = np.sum(np.maximum(force * ld, 0.0))  # the power the pump delivers
    assert work <= g[4] * W_SCALE <= work + 1.5 * W_EPS
    assert ROWS == ("boom-force", "stick-force", "bucket-force", "pump-flow", "pump-power")
    assert hi[3] == pytest.approx(HYDRAULIC_MARGIN * 200.0 * L_MIN / Q_SCALE) and lo[3] == -np.inf
    assert hi[4] == np.inf  # no pump power given: no power rows
    with_power = row_bounds(hyd.with_supply(replace(hyd.supply, pump_power=9e4)))[1][4]
    assert with_power == pytest.approx(HYDRAULIC_MARGIN * 9e4 / W_SCALE)
    assert lo[:3] * hyd.cap_areas * P_SCALE == pytest.approx(-HYDRAULIC_MARGIN * 32e6 * hyd.rod_areas)
    f_sym = cylinder_values(model, hyd, z, th)[0]
    assert np.asarray(f_sym).ravel() == pytest.approx(force, rel=1e-9)


def _row_errors(ctl, scale: float) -> tuple:
    """Per row (4,): the largest error of the QP rows' prediction y + G v against the rows of the period model's
    rollout with the jerk corrections v (the first three blocks, ``scale`` x their jerk limits), from 2 s into the
    lift over the next 3 s, and the largest predicted change."""
    ref, sm, h = ctl.reference, ctl.step_model, ctl.period
    mpc = TrackingMPC(sm, ref, ctl.model, ctl.settings.mpc)
    k, theta = int(round(2.0 / h)), ctl.model.scenario_values
    du = np.zeros((ref.K, 3))
    mpc.linearise(k, ref.zs[k], du, theta)
    bl = blocks(k, ref.K, mpc.s, h)
    r, S = mpc._predict(k, ref.zs[k], du, bl)
    sel = np.arange(2, int(round(3.0 / h)) + 1, 2)
    rows = sm.cylinders.blocks(mpc.lin, 0, sel, r, S)  # lower and upper force rows per cylinder, the pump's upper
    assert len(rows) == 7  # (no pump power given: no power rows)
    nf, free = len(mpc.free), mpc.free
    v = np.zeros(mpc.nv)
    v[:3 * nf] = scale * np.random.default_rng(3).standard_normal(3 * nf)
    for b, js in enumerate(bl):
        du[js[:, None], free] = mpc.usc[free] * v[b * nf:(b + 1) * nf]
    n = ref.K - k
    zs = np.asarray(sm.step.mapaccum(n)(ref.zs[k], (ref.us[k:] + du[k:]).T, np.tile(theta, (n, 1)).T,
                                        np.full((1, n), h))).T
    g_nl = sm.cylinders.values(np.vstack([ref.zs[k], zs])[sel], theta)[0]
    g_lin = mpc.lin.cylinders[0][sel]
    assert sm.cylinders.hi[3] - rows[-1][2] == pytest.approx(g_lin[:, 3], rel=1e-12)  # r = 0: the rows' own values
    assert sm.cylinders.lo[0] - rows[0][1] == pytest.approx(g_lin[:, 0], rel=1e-12)
    errors, changes = [], []
    for j, block in enumerate([rows[1], rows[3], rows[5], rows[6]]):  # the upper rows: + G v
        change = block[0][:, :-2] @ v[:-2]
        errors.append(np.max(np.abs(g_nl[:, j] - g_lin[:, j] - change)))
        changes.append(np.max(np.abs(change)))
    return np.array(errors), np.array(changes)


def test_the_qp_rows_predict_the_nonlinear_rollout(cut):
    """The rows in the QP's variables (``CylinderRows.blocks``) against the nonlinear rollout: the error is of second
    order in the correction (a fifth of it leaves at most a fifteenth of the error; a wrong gradient would leave a
    fifth), and small at the small one."""
    ctl = cut[1].controller
    big, _ = _row_errors(ctl, 0.01)
    small, change = _row_errors(ctl, 0.002)
    assert np.all(change > 1e-3)  # the correction moves every row (0.1 % of A_cap 10 MPa; 0.4 l/min)
    assert np.all(small < big / 15.0)  # measured 25-26 x (the forces), 21 x (the pump flow)
    assert np.all(small < 0.05 * change)  # measured 0.1 % (forces), 3 % (the pump: the bucket near rest,
    # where the smooth |L_d| bends within FLOW_EPS)


def test_the_limiters_safe_manoeuvre_keeps_the_cut_pump(tmp_path):
    """The 8 s lift told 2500 kg lifting 3800 (the limiter stops it: the end pose's ceiling is below u_min) on a
    250 l/min pump, told and true: the safe manoeuvre's MPC has the cylinder rows (the controller's step model) and
    keeps the valves within the pump. Without them its brake and return ask 510.8 l/min, the flow share falls to
    0.49 and min u_s to 1.005 (``scripts/closed_loop_hydraulics.py``)."""
    path = tmp_path / "lift.toml"
    path.write_text(LIFT + "[hydraulics]\npump_flow_l_min = 250.0\n[plant]\nmass = 3800.0\n"
                    "pump_flow_l_min = 250.0\n[sensors]\nrate_hz = 20.0\nswing_noise_deg = 0.1\ndelay_s = 0.05\n")
    problem = load_problem(path)
    run = run_closed_loop(problem)
    ctl = run.controller
    assert run.status == "aborted" and ctl.manoeuvre is not None and ctl.manoeuvre.mpc.sm.cylinders is not None
    assert valve_demand(run.result, run.plant.hydraulics).max() / L_MIN <= 250.0 * (1 + PUMP_TOLERANCE)  # 247.1
    assert summarize_run(run.result, problem.t_f)["min_us_dyn"] >= problem.plan.u_min - 0.02  # measured 1.139


def test_export_controller_refuses_the_cylinders_it_cannot_generate_yet(tmp_path, capsys):
    out = tmp_path / "out"
    assert main(["export-controller", str(PROBLEM), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "[hydraulics]" in err and "export-controller" in err
    assert not out.exists()
