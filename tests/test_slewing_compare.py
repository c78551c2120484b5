"""TOPP-RA on the slewing path and ``swingfree compare`` of a slewing problem (issue 20 parts 4 and 5): every
slewing planner as peers, re-simulated on the unilateral 3-D simulator, in one table."""

import contextlib
import csv
import io
import json

import numpy as np
import pytest

from swingfree.cli import main
from swingfree.errors import SwingfreeError
from swingfree.plan.result import PlanStatus
from swingfree.problem import load_problem
from swingfree.slewing import compare as slewing_compare
from swingfree.slewing.motion import PathMotion
from swingfree.slewing.plan import joint_targets
from swingfree.slewing.simulate import slewing_model
from swingfree.slewing.stability import STABILITY_BODIES
from swingfree.slewing.topp import (
    RigidSlewingArm,
    SlewingToppSettings,
    default_floor,
    edge_rows,
    plan_slewing_topp,
)

from .test_problem_cli import ROOT

PLAN = ROOT / "problems" / "slewing_plan.toml"
PLANNERS = ["quintic", "joint_quintic", "zv", "zvd", "ei", "topp_time_optimal", "topp_fixed", "ocp"]


@pytest.fixture(scope="module")
def lift():
    problem = load_problem(PLAN)
    model = slewing_model(problem)
    return problem, model, *joint_targets(problem)


def test_path_motion_is_its_profile_its_rates_are_its_derivatives_and_it_rests_after_t_f():
    qa0, qaf = np.array([0.8, -1.5, 3.0, 0.0]), np.array([0.6, -1.3, 2.6, 1.57])
    ss = np.linspace(0.0, 1.0, 6)
    sds = np.array([0.0, 0.3, 0.5, 0.5, 0.2, 0.0])
    m = PathMotion(qa0, qaf, ss, sds)
    # the knots: s and s_d as given, each interval's duration 2 ds / (sd_k + sd_k+1) (constant acceleration)
    s, sd, _ = m.path(m.ts)
    np.testing.assert_allclose(s, ss, atol=1e-14)
    np.testing.assert_allclose(sd, sds, atol=1e-14)
    assert m.t_f == pytest.approx(np.sum(2 * 0.2 / (sds[:-1] + sds[1:])), rel=1e-14)
    ts = np.linspace(-0.5, m.t_f + 1.0, 4001)
    q, qd, qdd = m.evaluate(ts)
    h = ts[1] - ts[0]
    inner = slice(1, -1)
    far = np.min(np.abs(ts[1:-1, None] - np.asarray(m.breakpoints)[None, :]), axis=1) > 2 * h
    np.testing.assert_allclose(qd[inner][far], ((q[2:] - q[:-2]) / (2 * h))[far], atol=1e-9)  # the angles' rates
    np.testing.assert_allclose(qdd[inner][far], ((qd[2:] - qd[:-2]) / (2 * h))[far], atol=1e-9)
    np.testing.assert_allclose(q[ts >= m.t_f], np.tile(qaf, (np.sum(ts >= m.t_f), 1)), atol=1e-12)
    np.testing.assert_allclose(q[ts <= 0], np.tile(qa0, (np.sum(ts <= 0), 1)), atol=1e-14)
    assert np.abs(qd[(ts <= 0) | (ts >= m.t_f)]).max() < 1e-14
    closed = np.array([np.concatenate([np.asarray(x).ravel() for x in m.symbolic(t)]) for t in ts[::97]])
    np.testing.assert_allclose(closed, np.hstack([q[::97], qd[::97], qdd[::97]]), atol=1e-12)


@pytest.mark.parametrize("ss, sds, message", [
    (np.array([0.0, 0.5, 0.9]), np.array([0.0, 1.0, 0.0]), "from 0 to 1"),
    (np.array([0.0, 0.5, 1.0]), np.array([0.0, 0.0, 0.0]), "never stop inside the path"),
    (np.array([0.0, 0.5, 1.0]), np.array([0.0, -1.0, 0.0]), "speeds >= 0"),
])
def test_a_bad_path_profile_is_refused(ss, sds, message):
    with pytest.raises(SwingfreeError, match=message):
        PathMotion(np.zeros(4), np.ones(4), ss, sds)


def test_the_linear_floor_rows_are_m_res_minus_u_min_m_ov_of_every_edge():
    rng = np.random.default_rng(20)
    u_min = 1.3
    f = edge_rows(u_min)
    assert f.shape == (4 * 32, 4 * len(STABILITY_BODIES))
    for _ in range(200):
        w = rng.normal(scale=1e5, size=(4, 5))
        margin = np.clip(w, 0, None).sum(1) - u_min * np.clip(-w, 0, None).sum(1)   # M_res - u_min M_ov per edge
        worst = (f @ w.ravel()).reshape(4, 32).max(axis=1)
        np.testing.assert_allclose(worst, -margin, rtol=1e-12, atol=1e-6)


def test_topp_keeps_the_joint_limits_and_the_floor_over_every_edge_on_the_rigid_model(lift):
    problem, model, qa0, qaf = lift
    p = model.params
    limits = np.r_[0.8, 0.8, 0.8, p.slew_rate_max], np.r_[1.0, 1.0, 1.0, p.slew_acc_max]
    arm = RigidSlewingArm(model)
    rest = min(arm.static_us(qa0), arm.static_us(qaf))
    free = plan_slewing_topp(model, qa0, qaf, SlewingToppSettings(u_min=None))
    held = plan_slewing_topp(model, qa0, qaf, SlewingToppSettings(u_min=0.995 * rest))
    for res in (free, held):
        assert res.success, res.message
        ts = np.linspace(0, res.t_f, 1501)
        _, qd, qdd = res.motion.evaluate(ts)
        assert np.all(np.abs(qd).max(0) <= limits[0] * (1 + 1e-6))
        assert np.all(np.abs(qdd).max(0) <= limits[1] * (1 + 1e-6))
    # without the floor the slew drive's limits set the time: 90 deg at 0.5 rad/s^2 bang-bang, 2 sqrt(pi/2 / 0.5)
    assert free.t_f == pytest.approx(2 * np.sqrt((qaf[3] - qa0[3]) / p.slew_acc_max), rel=2e-3)
    # with it the profile is slower and the rigid model's u_s stays above the floor along it (between knots too)
    assert held.t_f > free.t_f + 0.5
    ts = np.linspace(0, held.t_f, 801)
    us_free = [arm_us(arm, free.motion, t) for t in np.linspace(0, free.t_f, 801)]
    us_held = [arm_us(arm, held.motion, t) for t in ts]
    assert min(us_free) < 0.995 * rest - 0.01 < min(us_held) + 0.01
    assert min(us_held) >= 0.995 * rest - 2e-3
    fixed = plan_slewing_topp(model, qa0, qaf, SlewingToppSettings(u_min=1.15), duration=problem.t_f)
    assert fixed.success and fixed.t_f == pytest.approx(problem.t_f, abs=1e-3)


def arm_us(arm, motion, t):
    q, qd, qdd = (v[0] for v in motion.evaluate([t]))
    return float(arm._stab(*arm.full(q, qd, qdd))[0])


def test_topp_names_the_floor_when_no_timing_holds_it(lift):
    _, model, qa0, qaf = lift
    rest = min(RigidSlewingArm(model).static_us(qa) for qa in (qa0, qaf))
    res = plan_slewing_topp(model, qa0, qaf, SlewingToppSettings(u_min=rest + 0.05))
    assert res.status is PlanStatus.INFEASIBLE and res.motion is None
    assert res.binding == ("stability floor",) and "binding: stability floor" in res.message
    assert default_floor(model, qa0, qaf) == pytest.approx(1.15)          # the planar default, below the rest u_s
    assert default_floor(model, qa0, qaf, 0.9) is None                   # a floor below 1 is no linear floor


@pytest.mark.parametrize("change, message", [
    ({"u_min": 0.9}, "SlewingToppSettings.u_min"), ({"gridpoints": 2}, "SlewingToppSettings.gridpoints"),
    ({"joint_speed": 0.0}, "SlewingToppSettings.joint_speed"), ({"joint_accel": float("inf")}, "joint_accel"),
])
def test_bad_topp_settings_name_the_field(change, message):
    with pytest.raises(SwingfreeError, match=message):
        SlewingToppSettings(**change)


@pytest.fixture(scope="module")
def compared(tmp_path_factory):
    from .test_slewing_plan import slewing_plan

    out = tmp_path_factory.mktemp("compare") / "slewing"
    mp, printed = pytest.MonkeyPatch(), io.StringIO()
    # the tests' plan of this problem (interpreted derivatives, solved once for every slewing test file)
    mp.setattr(slewing_compare, "plan_slewing", lambda problem, settings=None: slewing_plan())
    try:
        with contextlib.redirect_stdout(printed):
            code = main(["compare", str(PLAN), "--out", str(out), "--no-robustness"])
    finally:
        mp.undo()
    return code, out, printed.getvalue()


def test_compare_runs_every_slewing_planner_and_the_plan_beats_its_peers(compared):
    code, out, _ = compared
    assert code == 0
    with open(out / "table.csv") as fh:
        rows = {r["planner"]: r for r in csv.DictReader(fh)}
    assert list(rows) == PLANNERS and all(r["status"] == "ok" for r in rows.values())
    num = {name: {k: float(r[k]) for k in ("duration", "min_us_dyn", "residual_swing_deg")} for name, r in rows.items()}
    ocp = num.pop("ocp")
    assert ocp["residual_swing_deg"] <= 0.01 and rows["ocp"]["liftoffs"] == "0"
    assert all(ocp["residual_swing_deg"] < 0.1 * n["residual_swing_deg"] for n in num.values())
    assert all(ocp["min_us_dyn"] > n["min_us_dyn"] for n in num.values())
    assert num["topp_fixed"]["duration"] == pytest.approx(8.0, abs=1e-3)
    assert num["topp_time_optimal"]["duration"] < 4.0                   # the slew drive's bang-bang, 3.54 s
    assert float(rows["topp_time_optimal"]["peak_theta0_d"]) <= 1.0 + 1e-6
    # the baselines' numbers are those of swingfree simulate and plan (docs/slewing.md): 1.2943, 2.655 deg
    assert num["joint_quintic"]["min_us_dyn"] == pytest.approx(1.2943, abs=2e-4)
    assert num["joint_quintic"]["residual_swing_deg"] == pytest.approx(2.655, abs=2e-3)
    for name in PLANNERS:       # each a folder swingfree animate can draw: its joints, its re-simulation
        s = json.loads((out / name / "summary.json").read_text())
        assert s["machine"] == "slewing" and s["trajectory"] == name
        assert s["min_us_dyn"] == pytest.approx(float(rows[name]["min_us_dyn"]), rel=1e-9)
        header = (out / name / "plan.csv").read_text().splitlines()[0].split(",")
        assert header[:5] == ["t", "theta2", "theta3", "theta4", "theta0"]
        assert "us_left" in (out / name / "timeseries.csv").read_text().splitlines()[0]
    assert "| ocp | 8.00 |" in (out / "table.md").read_text()
    assert json.loads((out / "run.json").read_text())["planners"] == PLANNERS


def test_compare_prints_one_line_per_planner(compared):
    _, out, printed = compared
    lines = printed.splitlines()
    for name in PLANNERS:
        line = next(v for v in lines if v.startswith(name + " "))
        assert "min u_s" in line and "residual swing" in line and "(left)" in line
    assert f"written to {out}/table.md" in printed


def test_animate_of_a_slewing_compare_folder_draws_its_plan(compared, tmp_path):
    _, out, _ = compared
    gif = tmp_path / "m.gif"
    with contextlib.redirect_stdout(io.StringIO()) as printed:
        assert main(["animate", str(out), "--out", str(gif), "--fps", "1"]) == 0
    assert str(gif) in printed.getvalue()
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames >= 11                        # the plan's re-simulation: 8 s and 3 s of rest


@pytest.mark.parametrize("extra, message", [
    ("[events]\nmass_change_time = 4.0\nmass_fraction = 0.5\n", "the slewing simulator has no [events] yet"),
])
def test_compare_refuses_what_the_slewing_machine_cannot_run_yet_in_one_line(tmp_path, capsys, extra, message):
    problem = tmp_path / "p.toml"
    problem.write_text(PLAN.read_text() + "\n" + extra)
    out = tmp_path / "out"
    assert main(["compare", str(problem), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists()


def test_compare_slewing_refuses_a_planar_problem(tmp_path):
    with pytest.raises(SwingfreeError, match="is not a slewing problem"):
        slewing_compare.compare_slewing(load_problem(ROOT / "problems" / "paper_fig5b.toml"), tmp_path / "x")


def test_an_overturned_peer_is_reported_as_such_without_a_residual_swing():
    """2.0 t at 5 m (problems/slewing_plan_5m.toml): TOPP-RA's time-optimal slew (4.04 s) holds the floor on the
    rigid model, yet the swinging payload overturns the machine over its left side."""
    from swingfree.slewing.simulate import initial_state, simulate_slewing

    problem = load_problem(ROOT / "problems" / "slewing_plan_5m.toml")
    model = slewing_model(problem)
    qa0, qaf = joint_targets(problem)
    res = plan_slewing_topp(model, qa0, qaf, SlewingToppSettings(u_min=default_floor(model, qa0, qaf)))
    result = simulate_slewing(model, res.motion, res.t_f + 3.0, x0=initial_state(model, qa0))
    row = slewing_compare._row({"planner": "topp_time_optimal", "motion": res.motion, "wall": 0.0, "note": "x"},
                               result)
    assert row["status"] == "overturned" and row["overturned"] and row["critical_edge"] == "left"
    assert "residual_swing_deg" not in row and row["note"].startswith("overturned at t = ")
    assert result.ts[-1] < res.t_f + 3.0 and row["min_us_dyn"] < 1.0
    curve = slewing_compare.robustness_curves(problem, {"topp": res.motion}, (0.0,))["topp"]
    assert len(curve) == 1 and np.isnan(curve[0])                          # no residual swing of a tipped run


def test_a_plan_refused_at_rest_is_a_failed_row_and_the_peers_still_run(tmp_path):
    """problems/slewing_lift.toml ends at H = (4, 0) m slewed 90 deg, where tyre BR pulls at rest: the OCP refuses
    it before any solve (docs/slewing.md), the other planners run."""
    rows = slewing_compare.compare_slewing(load_problem(ROOT / "problems" / "slewing_lift.toml"), tmp_path,
                                           robustness=False)
    by = {r["planner"]: r for r in rows}
    assert list(by) == PLANNERS and by["ocp"]["status"] == "failed"
    assert "tyre BR carries" in by["ocp"]["note"] and not (tmp_path / "ocp").exists()
    assert all(by[n]["status"] in ("ok", "overturned") for n in PLANNERS[:-1])
    assert by["quintic"]["min_us_dyn"] == pytest.approx(1.0131, abs=1e-4)     # as swingfree simulate reports it
    with open(tmp_path / "table.csv") as fh:
        assert [r["status"] for r in csv.DictReader(fh)][-1] == "failed"
