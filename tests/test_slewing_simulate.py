"""The slewing machine's hybrid simulation: the paper's figures without slew, a slewing lift, problem-file keys."""

import math
import tomllib

import numpy as np
import pytest

from swingfree.errors import ProblemError, SimulationError
from swingfree.problem import load_problem, problem_from_dict
from swingfree.simulate import SimulationSettings, simulate
from swingfree.slewing import kinematics as kin3
from swingfree.slewing.simulate import simulate_problem, slewing_model

from .test_paper_regression import TOL_DY, TOL_US
from .test_problem_cli import ROOT


def _data(name: str) -> dict:
    return tomllib.loads((ROOT / "problems" / f"{name}.toml").read_text())


def _slewing(data: dict, **motion) -> dict:
    out = {**data, "machine": {"model": "slewing"}}
    if motion:
        out["motion"] = {**data["motion"], **motion}
    return out


@pytest.mark.parametrize("name", ["paper_fig5a", "paper_fig5b", "paper_fig6", "paper_fig7"])
def test_the_paper_figures_on_the_slewing_machine(name):
    """No slew: min u_s^dyn, max dy_A, every contact change as the planar simulator's: within the issue's 1e-5
    and within the band one decade of rtol moves the planar results (test_paper_regression: 5e-9, 1e-8 m)."""
    planar = simulate(problem_from_dict(_data(name)))
    r = simulate_problem(problem_from_dict(_slewing(_data(name))))
    assert np.array_equal(r.ts, planar.ts)
    assert abs(r.us_dyn.min() - planar.us_dyn.min()) < min(1e-5, TOL_US)
    assert abs(r.dy[:, 2:].max() - planar.dy[:, 0].max()) < min(1e-5, TOL_DY)   # tyres AR, AL: the planar A
    assert abs(r.dy[:, :2].max() - planar.dy[:, 1].max()) < min(1e-5, TOL_DY)
    assert np.max(np.abs(r.q[:, :6] - planar.q)) < 1e-6
    assert np.max(np.abs(r.q[:, 6:])) < 1e-12                       # roll, slew, psi stay zero
    assert r.critical_edge() == "front"
    assert np.max(np.abs(r.swing - np.abs(planar.swing))) < 1e-6   # the spherical swing is the planar one
    # each planar contact change happens to both tyres of that axle at the same time
    expected = [(e.t, s, e.kind) for e in planar.events for s in (("AR", "AL") if e.support == "A" else ("BL", "BR"))]
    got = [(e.t, e.support, e.kind) for e in r.events]
    assert sorted(s + k for _, s, k in got) == sorted(s + k for _, s, k in expected)
    assert np.allclose(sorted(t for t, _, _ in got), sorted(t for t, _, _ in expected), atol=1e-6)


def _slew_lift(end_deg: float, mass: float = 2500.0):
    data = _slewing(_data("paper_fig5a"), x_H=4.0, y_H_start=2.0, y_H_end=0.0, duration=8.0,
                    slew_deg_start=0.0, slew_deg_end=end_deg)
    data["payload"] = {**data["payload"], "mass": mass}
    data["simulation"] = {"t_end": 10.0}
    return problem_from_dict(data)


@pytest.fixture(scope="module")
def slew_left():
    """The shipped problems/slewing_lift.toml (the lift of ``_slew_lift(90.0)``)."""
    return simulate_problem(load_problem(ROOT / "problems" / "slewing_lift.toml"))


def test_a_slewing_lift_swings_the_payload_across_and_turns_the_critical_edge(slew_left):
    r = slew_left
    assert r.q[-1, 7] == pytest.approx(math.pi / 2, abs=1e-12)
    assert np.degrees(np.abs(r.q[:, 8]).max()) > 3.0          # slewing swings the payload out of the boom plane
    assert r.critical[0] == kin3.EDGES.index("front") and r.critical_edge() == "left"
    assert r.us_dyn[0] > r.us_dyn.min()
    # the rigid four-point base unloads the diagonal tyre first: AR lifts while no edge tips (u_s > 1)
    first = r.events[0]
    assert (first.support, first.kind) == ("AR", "release")
    assert r.us_dyn[np.searchsorted(r.ts, first.t)] > 1.0
    # the ground reactions carry the weight at rest before the motion
    p = slewing_model(_slew_lift(90.0)).params.planar
    weight = p.g * (p.m1 + p.m2 + p.m3 + p.m4 + p.m5)
    assert r.normal_forces[0].sum() == pytest.approx(weight, rel=1e-9)


def test_the_result_columns(slew_left):
    cols = slew_left.columns()
    assert {"theta0", "psi_d", "us_left", "N_AR", "dy_BL", "tau0", "swing_deg", "critical_edge"} <= set(cols)
    assert all(v.shape == slew_left.ts.shape for v in cols.values())
    assert np.degrees(slew_left.swing[slew_left.ts >= 8.0]).max() > 1.0   # the joint quintics leave a swing


def test_slewing_right_mirrors_slewing_left(slew_left):
    """The machine is symmetric about its boom plane: slewing -90 deg is the mirror image of +90 deg."""
    r = simulate_problem(_slew_lift(-90.0))
    flip = np.array([1.0] * 6 + [-1.0] * 3)
    assert np.allclose(r.q, slew_left.q * flip, atol=1e-8)
    assert np.allclose(r.us_edges, slew_left.us_edges[:, [0, 3, 2, 1]], rtol=1e-7, atol=0)
    assert np.allclose(r.normal_forces, slew_left.normal_forces[:, [1, 0, 3, 2]], atol=1e-3)
    mirror = {"AR": "AL", "AL": "AR", "BL": "BR", "BR": "BL"}
    assert [(e.support, e.kind) for e in r.events] == [(mirror[e.support], e.kind) for e in slew_left.events]


def test_an_overloaded_slew_overturns_over_the_side():
    r = simulate_problem(_slew_lift(90.0, mass=4300.0))
    assert r.events[-1].kind == "overturned"
    assert r.critical_edge() == "left" and r.us_dyn.min() < 1.0
    assert abs(r.q[-1, 6]) >= 0.35 - 1e-9                    # it rolled over (pitch stayed small)


def test_track_is_read_and_changes_the_over_side_stability():
    data = _slewing(_data("paper_fig5a"))
    data["supports"] = {**data["supports"], "track": 2.6}
    wide, narrow = slewing_model(problem_from_dict(data)), slewing_model(_slew_lift(90.0))
    assert (wide.params.track, narrow.params.track) == (2.6, 2.2)
    qa = np.array([0.6, -1.2, 2.4])
    assert wide.static_stability(np.r_[qa, math.pi / 2]) > narrow.static_stability(np.r_[qa, math.pi / 2])
    assert wide.static_stability(np.r_[qa, 0.0]) == pytest.approx(narrow.static_stability(np.r_[qa, 0.0]), rel=1e-12)
    assert problem_from_dict(data).slew == (0.0, 0.0)
    assert _slew_lift(90.0).slew == (0.0, pytest.approx(math.pi / 2))


@pytest.mark.parametrize("change, match", [
    ({"machine": {"model": "tracked"}}, r"\[machine\] model = 'tracked' is out of range"),
    ({"machine": {"model": 3}}, r"\[machine\] model = 3: wrong type"),
    ({"machine": {"kind": "slewing"}}, r"unknown key \[machine\] 'kind'"),
    ({"supports": {"track": 0.1}}, r"\[supports\] track = 0.1 is out of range"),
    ({"motion": {"slew_deg_end": "90"}}, r"\[motion\] slew_deg_end = '90': wrong type"),
    ({"motion": {"slew_deg_start": 1000.0}}, r"\[motion\] slew_deg_start = 1000.0 is out of range"),
])
def test_bad_slewing_keys_are_refused(change, match):
    data = _slewing(_data("paper_fig5a"))
    for section, values in change.items():
        data[section] = {**data.get(section, {}), **values} if section != "machine" else values
    with pytest.raises(ProblemError, match=match):
        problem_from_dict(data)


@pytest.mark.parametrize("section, key, value", [("supports", "track", 2.2), ("motion", "slew_deg_end", 90.0)])
def test_slewing_keys_need_the_slewing_machine(section, key, value):
    data = _data("paper_fig5a")
    data[section] = {**data[section], key: value}
    with pytest.raises(ProblemError, match=rf'\[{section}\] {key} needs \[machine\] model = "slewing"'):
        problem_from_dict(data)


def test_a_planar_only_caller_can_refuse_a_slewing_problem():
    problem_from_dict(_data("paper_fig5a")).require_planar("load-chart")  # planar: nothing happens
    with pytest.raises(ProblemError, match=r"x.toml: load-chart runs the planar machine only; .*'slewing'"):
        problem_from_dict(_slewing(_data("paper_fig5a")), source="x.toml").require_planar("load-chart")


def test_each_simulator_refuses_the_other_machine():
    with pytest.raises(SimulationError, match="slewing.simulate.simulate_problem"):
        simulate(problem_from_dict(_slewing(_data("paper_fig5a"))))
    with pytest.raises(SimulationError, match='not "slewing"'):
        simulate_problem(problem_from_dict(_data("paper_fig5a")))
    with pytest.raises(SimulationError, match="no \\[events\\]"):
        simulate_problem(problem_from_dict(_slewing(_data("paper_fig6") | {"events": {"sling_slack": 0.1}})))


def _task(start, end, machine="slewing") -> dict:
    data = {k: v for k, v in _data("paper_fig5a").items() if k not in ("motion", "initial", "plan")}
    data["task"] = {"start": start, "end": end, "duration": 8.0}
    data["simulation"] = {"t_end": 10.0}
    return {**data, "machine": {"model": machine}}


def test_task_poses_carry_the_slew_angle():
    """[task] poses [x_H, y_H, phi_deg, slew_deg]: the same lift as the [motion] with slew_deg_start/end."""
    task = problem_from_dict(_task([4.0, 3.0, 180.0, 0.0], [4.0, 2.0, 180.0, 90.0]))
    assert task.slew == (0.0, pytest.approx(math.pi / 2)) and task.task[1] == (4.0, 2.0, pytest.approx(math.pi))
    motion = _slewing(_data("paper_fig5a"), x_H=4.0, y_H_start=3.0, y_H_end=2.0, duration=8.0, slew_deg_end=90.0)
    motion["simulation"] = {"t_end": 10.0}
    a, b = simulate_problem(task), simulate_problem(problem_from_dict(motion))
    assert np.allclose(a.q, b.q, atol=1e-10) and np.allclose(a.us_dyn, b.us_dyn, rtol=1e-10)
    assert a.q[-1, 7] == pytest.approx(math.pi / 2, abs=1e-12)


@pytest.mark.parametrize("start, end, machine, match", [
    ([4.0, 3.0, 180.0, 0.0], [4.0, 2.0, 180.0, 90.0], "planar", r'need \[machine\] model = "slewing"'),
    ([4.0, 3.0, 180.0, 0.0], [4.0, 2.0, 180.0], "slewing", "both have a slew angle"),
    ([4.0, 3.0, 180.0, 0.0], [4.0, 2.0, 180.0, 900.0], "slewing", r"slew angle \(4th entry\) 900.0 is out of range"),
    ([4.0, 3.0, 180.0, 0.0, 1.0], [4.0, 2.0, 180.0, 9.0], "slewing", r"\[task\] start = .* is out of range"),
])
def test_bad_task_slew_angles_are_refused(start, end, machine, match):
    with pytest.raises(ProblemError, match=match):
        problem_from_dict(_task(start, end, machine))


def test_work_of_the_drives_is_the_energy_gained_plus_the_tyres_dissipation():
    """Power balance of a slewing lift on bilateral tyres: E(t) - E(0) = int tau . qa_d dt - int sum b/2 dyd^2 dt.

    E (Lagrangian energy), tau (d'Alembert inverse dynamics) and the simulated motion are three separate
    computations; the slew drive does work on the machine as the arm does.
    """
    problem = load_problem(ROOT / "problems" / "slewing_lift.toml")
    r = simulate_problem(problem, settings=SimulationSettings(unilateral=False, output_rate=1000.0, rtol=1e-10,
                                                              atol=1e-11))
    m, n = slewing_model(problem), r.ts.size
    energy = np.asarray(m.functions["energy"].map(n)(r.q.T, r.qd.T)[0]).ravel()
    dyd = np.asarray(m.functions["support_forces"].map(n)(r.q.T, r.qd.T)[3]).T
    power = np.sum(r.tau * r.qd[:, list(kin3.ACTUATED)], axis=1) - 0.5 * m.params.planar.b * np.sum(dyd**2, axis=1)
    work = np.r_[0.0, np.cumsum(0.5 * (power[1:] + power[:-1]) * np.diff(r.ts))]
    assert np.abs(r.tau[:, 3]).max() > 1e3                            # the slew drive works
    assert np.ptp(energy) > 1e4
    assert np.max(np.abs(energy - energy[0] - work)) < 1e-7 * np.ptp(energy)   # measured 1e-8
