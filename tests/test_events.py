"""Hybrid events: loose slings (inelastic tightening), sudden payload loss, raising, overturning."""

import math

import numpy as np
import pytest

from swingfree import Excavator, load_problem, metrics
from swingfree import kinematics as kin
from swingfree.simulate import MassChange, simulate, sling_tightening
from swingfree.trajectories import Quintic, TaskSpaceTrajectory

from .test_problem_cli import ROOT


def _jacobian_of_point(params, q, name, h=1e-7):
    cols = []
    for e in np.eye(6):
        p1 = np.array(kin.points(params, q + h * e)[name])
        p0 = np.array(kin.points(params, q - h * e)[name])
        cols.append((p1 - p0) / (2 * h))
    return np.column_stack(cols)


def test_sling_tightening_matches_a_newton_impulse_balance():
    """Generalized-momentum tightening vs an independent impulse balance on machine and payload.

    Newton: the sling impulse Lambda along e = (R - P)/|R - P| acts on the payload
    (-Lambda e, from rest) and on the machine at P (+Lambda e); the machine's passive
    coordinates theta1, s take it through J_P^T; after the impact the sling does not stretch.
    """
    loaded = Excavator.paper(m5=3000.0)
    machine = Excavator.paper(m5=1e-9)
    p = loaded.params
    qa = loaded.inverse_kinematics(4.0, -3.0, math.pi)
    q = np.r_[-0.01, qa, 0.3, -0.02]  # sling 0.3 rad from the bucket's vertical direction
    qd = np.r_[0.01, 0.05, -0.08, 0.03, 0.0, -0.004]
    after = sling_tightening(loaded, q, qd)

    e = np.array(kin.points(p, q)["R"]) - np.array(kin.points(p, q)["P"])
    e /= np.linalg.norm(e)
    jp = _jacobian_of_point(p, q, "P")
    mm = machine.mass_matrix(q)
    ib = [0, 5]  # theta1, s
    # unknowns: theta1_d+, s_d+, Lambda
    a = np.zeros((3, 3))
    rhs = np.zeros(3)
    fixed = qd.copy()
    fixed[ib] = 0.0
    for row, i in enumerate(ib):  # machine momentum: M[i, :] (qd+ - qd-) = (J_P^T e)_i Lambda
        a[row, :2] = mm[i, ib]
        a[row, 2] = -(jp.T @ e)[i]
        rhs[row] = mm[i, :] @ qd - mm[i, :] @ fixed
    # taut sling: (v_R+ - v_P+) . e = 0 with v_R+ = -Lambda e / m5
    a[2, :2] = (jp[:, ib].T @ e)
    a[2, 2] = 1.0 / p.m5
    rhs[2] = -(jp @ fixed) @ e
    t1d, sd, lam = np.linalg.solve(a, rhs)
    qd_newton = fixed.copy()
    qd_newton[ib] = [t1d, sd]
    v_p = jp @ qd_newton
    v_r = -lam * e / p.m5
    e_perp = np.array([-e[1], e[0]])
    qd_newton[4] = (v_r - v_p) @ e_perp / p.L6x - qd_newton[:4].sum()
    assert after == pytest.approx(qd_newton, rel=1e-5, abs=1e-8)
    assert lam > 0  # the sling pulls
    # inelastic: kinetic energy is lost (the payload was at rest)
    t_before = 0.5 * qd @ machine.mass_matrix(q) @ qd
    t_after = 0.5 * after @ loaded.mass_matrix(q) @ after
    assert t_after < t_before


def test_loose_sling_pickup_fig8():
    pb = load_problem(ROOT / "problems/paper_fig8.toml")
    r = simulate(pb)
    tight = [e for e in r.events if e.kind == "tightening"]
    assert len(tight) == 1 and tight[0].t == pytest.approx(2.0, abs=0.02)
    before = r.ts < tight[0].t
    assert np.all(np.isnan(r.swing[before])) and not np.any(np.isnan(r.swing[~before]))
    # picking up the load: stability drops sharply, A separates, then the machine recovers
    s = metrics.summarize(r)
    assert r.us_dyn[before].min() > 1.5 and s["min_us_dyn"] < 1.0
    assert s["max_dy_A"] > 0.0 and not s["overturned"]
    assert r.dy[-1, 0] < 0.0


def test_rigid_pickup_of_4300_kg_overturns_and_the_run_stops():
    import tomllib

    from swingfree.problem import problem_from_dict

    data = tomllib.loads((ROOT / "problems/paper_fig8.toml").read_text())
    data["payload"]["mass"] = 4300.0
    r = simulate(problem_from_dict(data))
    assert metrics.summarize(r)["overturned"]
    assert r.ts[-1] < 17.0 and abs(r.q[-1, 0]) == pytest.approx(0.35, abs=1e-3)


@pytest.mark.parametrize("name", ["paper_fig9", "paper_fig10"])
def test_sudden_loss_of_half_the_load(name):
    pb = load_problem(ROOT / f"problems/{name}.toml")
    r = simulate(pb)
    s = metrics.summarize(r)
    assert any(e.kind.startswith("mass") and e.t == 6.0 for e in r.events)
    k = int(np.searchsorted(r.ts, 6.0))
    # the state and the tyre forces are continuous across the switch
    assert np.abs(r.q[k + 1] - r.q[k - 1]).max() < 0.01
    assert np.abs(r.normal_forces[k + 1] - r.normal_forces[k - 1]).max() < 0.01 * r.normal_forces[k - 1].max()
    # the compressed tyres push the lighter machine back: the base rocks (the paper's oscillation) ...
    full = simulate(pb.model, pb.trajectory, pb.t_end, initial_swing=pb.initial_swing)
    later = r.ts > 6.5
    assert np.ptp(r.q[later, 0]) > np.ptp(full.q[later, 0])
    # ... but with half the load the machine is more stable from then on, and no tyre lifts
    assert np.mean(r.us_dyn[later]) > np.mean(full.us_dyn[later]) + 0.1
    assert s["liftoff_intervals"] == () and not s["overturned"]


def test_losing_the_whole_load_leaves_an_empty_hook(model):
    tr = TaskSpaceTrajectory(model.ik_rates, 4.0, Quintic(4.0, -4.5, 12.0), math.pi)
    full = simulate(model, tr, 15.0)
    lost = simulate(model, tr, 15.0, events=[MassChange(6.0, 0.0)])
    assert np.all(lost.us_dyn[lost.ts > 6.5] > full.us_dyn[lost.ts > 6.5])
    assert np.all(lost.us_dyn[lost.ts > 12.0] > full.us_dyn[lost.ts > 12.0] + 0.5)
    empty = Excavator.paper().without_payload()
    assert lost.us_dyn[-1] == pytest.approx(empty.stability(*_rest(empty, lost.q[-1])), rel=5e-3)


def _rest(model, q):
    return model.equilibrium(q[1:4]), np.zeros(6), np.zeros(6)


def test_raising_runs_the_quintic_upwards():
    pb = load_problem(ROOT / "problems/paper_raise.toml")
    r = simulate(pb)
    assert r.h_cmd[0, 1] == pytest.approx(-4.5) and r.h_cmd[-1, 1] == pytest.approx(4.0)
    assert metrics.summarize(r).liftoff_intervals == ()
