"""The plant's hydraulics (issue 18, part 4): valve lag, flow sharing, relief stall and yield, the [plant] keys."""

from types import SimpleNamespace

import numpy as np
import pytest
from scipy.integrate import solve_ivp

from swingfree.closedloop import judge, true_plant
from swingfree.errors import ProblemError
from swingfree.hydraulics import L_MIN, MPA, Hydraulics, Supply
from swingfree.hydroplant import POSITION_GAIN_RATIO, HydraulicPlant, pump_demand, sharing_factor
from swingfree.problem import load_problem

from .test_plantmodel import JointRamp
from .test_problem_cli import ROOT

FIG5B = ROOT / "problems" / "paper_fig5b.toml"


@pytest.fixture(scope="module")
def fig5b():
    return load_problem(FIG5B)


def _plant(problem, **supply):
    return HydraulicPlant(problem.model, Hydraulics.paper(problem.model.params, Supply(**supply)),
                          settings=problem.simulation)


def _qa0(problem):
    return problem.trajectory.evaluate([0.0])[0][0]


def _speeds(plant, r):
    """Actual cylinder speeds L_d (N, 3) [m/s] of a result: arm(theta) theta_d."""
    return plant.hydraulics.arms(r.q[:, 1:4]) * r.qd[:, 1:4]


def test_flow_sharing_factor_is_exact_on_a_synthetic_demand():
    hyd = Hydraulics.paper()
    v = np.array([0.12, -0.20, 0.05])  # boom extending, stick retracting, bucket extending [m/s]
    demand = pump_demand(v, hyd.cap_areas, hyd.rod_areas)
    by_hand = hyd.cap_areas[0] * 0.12 + hyd.rod_areas[1] * 0.20 + hyd.cap_areas[2] * 0.05
    assert demand == pytest.approx(by_hand, rel=1e-15)
    s = sharing_factor(demand, demand / 3.0)
    assert s == pytest.approx(1.0 / 3.0, rel=1e-15)
    assert pump_demand(s * v, hyd.cap_areas, hyd.rod_areas) == pytest.approx(demand / 3.0, rel=1e-14)
    assert sharing_factor(demand, 2.0 * demand) == 1.0
    work = 5.0e4  # W: the power bounds it when it is the tighter
    assert sharing_factor(demand, 2.0 * demand, work, 1.0e4) == pytest.approx(0.2, rel=1e-15)


def test_flow_sharing_on_the_plant_scales_every_cylinder_by_one_factor(fig5b):
    """Fig. 5b's quintic on a pump of 100 l/min: where the valves ask more, every cylinder gets Q / D."""
    plant = _plant(fig5b, pump_flow=100.0 * L_MIN)
    r, _ = plant.advance(fig5b.trajectory, 0.0, 12.0, plant.initial_state(_qa0(fig5b), fig5b.initial_swing))
    e, hyd = r.extra, plant.hydraulics
    v = np.column_stack([e[f"valve_{c}"] for c in ("boom", "stick", "bucket")])
    s = sharing_factor(pump_demand(v, hyd.cap_areas, hyd.rod_areas), 100.0 * L_MIN)
    assert s.min() < 0.8  # the pump binds
    assert np.max(np.abs(e["flow_share"] - s)) < 1e-12
    assert e["pump_flow"].max() == pytest.approx(100.0 * L_MIN, rel=1e-9)
    assert np.max(np.abs(_speeds(plant, r) - s[:, None] * v)) < 1e-9  # no relief acts: L_d = s v


def test_valve_lag_step_response_matches_its_ode(fig5b):
    """A speed step of the boom's set-point: valve and length follow the lag with the position loop, as a
    scipy integration of v' = (L_d_set + k_p (L_set - L) - v) / T_v, L' = v (an independent oracle)."""
    t_v, w = 0.08, 0.05
    plant = _plant(fig5b, valve_time_constant=t_v)
    hyd, q0 = plant.hydraulics, _qa0(fig5b)
    sp = JointRamp(q0, np.zeros(3), np.array([w, 0.0, 0.0]), 1.0)
    r, _ = plant.advance(sp, 0.0, 1.0, plant.initial_state(q0, 0.0))

    def set_point(t):
        qs = q0 + np.array([w * t, 0.0, 0.0])
        return hyd.lengths(qs)[0], hyd.arms(qs)[0] * w

    def rhs(t, y):
        length_set, ld_set = set_point(t)
        return [y[1], (ld_set + POSITION_GAIN_RATIO / t_v * (length_set - y[0]) - y[1]) / t_v]

    ref = solve_ivp(rhs, (0.0, 1.0), [hyd.lengths(q0)[0], 0.0], t_eval=r.ts, rtol=1e-11, atol=1e-13)
    length = np.array([hyd.lengths(q)[0] for q in r.q[:, 1:4]])
    assert np.max(np.abs(r.extra["valve_boom"] - ref.y[1])) < 1e-7
    assert np.max(np.abs(length - ref.y[0])) < 1e-8
    i = np.searchsorted(r.ts, t_v)  # one time constant in: well short of the demand
    assert 0.2 < r.extra["valve_boom"][i] / set_point(t_v)[1] < 0.8


def _holding_pressure(fig5b):
    plant = _plant(fig5b)
    q0 = _qa0(fig5b)
    r, _ = plant.advance(JointRamp(q0, np.zeros(3), np.zeros(3), 0.1), 0.0, 0.1, plant.initial_state(q0, 0.0))
    return r.extra["force_boom"][0] / plant.hydraulics.cap_areas[0]


def test_a_lifting_cylinder_stalls_at_its_main_relief(fig5b):
    """Main relief 2 MPa below the boom's holding pressure: raising the boom stalls, lowering it does not."""
    p_hold = _holding_pressure(fig5b)
    assert p_hold > 5 * MPA  # the boom cylinders push (cap side)
    q0 = _qa0(fig5b)
    moved = {}
    for relief in (p_hold - 2 * MPA, 32 * MPA):
        plant = HydraulicPlant(fig5b.model, Hydraulics.paper(fig5b.model.params, Supply(relief=relief)),
                               settings=fig5b.simulation, port_relief_ratio=2.0)
        for rate in (0.05, -0.05):
            r, _ = plant.advance(JointRamp(q0, np.zeros(3), np.array([rate, 0, 0]), 1.0), 0.0, 1.0,
                                 plant.initial_state(q0, 0.0))
            moved[relief > p_hold, rate > 0] = r.q[-1, 1] - q0[0]
            assert not [e for e in r.events if e.kind == "relief"]
    assert abs(moved[False, True]) < 0.05 * 0.05  # stalled: the boom creeps < 5 % of its set-point (relief lag)
    assert moved[True, True] > 0.03 and moved[False, False] < -0.03 and moved[True, False] < -0.03


def test_a_holding_cylinder_yields_at_its_port_relief_and_the_run_is_unsafe(fig5b):
    """Relief at half the holding pressure: at rest the boom's port relief opens, the load drops, unsafe."""
    p_hold = _holding_pressure(fig5b)
    plant = _plant(fig5b, relief=(0.5 * p_hold, 32 * MPA, 32 * MPA))
    q0 = _qa0(fig5b)
    r, _ = plant.advance(JointRamp(q0, np.zeros(3), np.zeros(3), 0.3), 0.0, 0.3, plant.initial_state(q0, 0.0))
    reliefs = [e for e in r.events if e.kind == "relief"]
    assert reliefs and reliefs[0].support == "boom" and reliefs[0].t < 0.01
    assert r.q[-1, 1] < q0[0] - 0.01  # the boom drops
    ctl = SimpleNamespace(failure=None, aborted=False, reference=SimpleNamespace(u_min=-np.inf))
    status, message = judge(r, ctl)
    assert status == "unsafe" and "boom" in message and "relief" in message


def _problem(tmp_path, extra: str):
    path = tmp_path / "p.toml"
    path.write_text(FIG5B.read_text() + extra)
    return load_problem(path)


HYD = "\n[hydraulics]\npump_flow_l_min = 400.0\n"


def test_the_plant_keys_make_the_true_supply(tmp_path):
    problem = _problem(tmp_path, HYD + "\n[plant]\npump_flow_l_min = 150.0\nrelief_pressure_MPa = [30.0, 31.0, 29.0]"
                                       "\nvalve_time_constant_s = 0.1\npump_power_kW = 90.0\n"
                                       "bulk_modulus_MPa = 1400.0\ndead_volume_l = [1.0, 2.0, 3.0]\n")
    plant = true_plant(problem)
    sup = plant.hydraulics.supply
    assert isinstance(plant, HydraulicPlant)
    assert sup.pump_flow == pytest.approx(150.0 * L_MIN) and sup.relief == pytest.approx((30e6, 31e6, 29e6))
    assert sup.valve_time_constant == 0.1 and sup.pump_power == pytest.approx(9e4)
    assert plant.bulk_modulus == pytest.approx(1.4e9) and plant.dead_volume == pytest.approx([1e-3, 2e-3, 3e-3])
    assert problem.hydraulics.supply.pump_flow == pytest.approx(400.0 * L_MIN)  # the told one is unchanged
    assert not isinstance(true_plant(load_problem(FIG5B)), HydraulicPlant)


@pytest.mark.parametrize("extra, message", [
    (HYD + "\n[plant]\npump_flow_l_min = 0.0\n", r"\[plant\] pump_flow_l_min"),
    (HYD + "\n[plant]\nrelief_pressure_MPa = [30.0, 31.0]\n", r"\[plant\] relief_pressure_MPa"),
    (HYD + "\n[plant]\nvalve_time_constant_s = -1.0\n", r"\[plant\] valve_time_constant_s"),
    (HYD + "\n[plant]\npump_power_kW = \"big\"\n", r"\[plant\] pump_power_kW"),
    (HYD + "\n[plant]\nbulk_modulus_MPa = 0.0\n", r"\[plant\] bulk_modulus_MPa"),
    (HYD + "\n[plant]\nbulk_modulus_MPa = 1400.0\ndead_volume_l = [1.0, 2.0]\n", r"\[plant\] dead_volume_l"),
    (HYD + "\n[plant]\ndead_volume_l = 2.0\n", r"\[plant\] dead_volume_l needs bulk_modulus_MPa"),
    ("\n[plant]\npump_flow_l_min = 100.0\n", r"\[plant\] pump_flow_l_min needs a \[hydraulics\]"),
    (HYD + "\n[plant]\nactuator_time_constant_s = 0.2\n", r"\[plant\] actuator_time_constant_s: with \[hydraulics\]"),
    (HYD + "\n[plant]\njoint_speed_limit = [0.5, 0.5, 0.5]\n", r"\[plant\] joint_speed_limit: with \[hydraulics\]"),
])
def test_bad_plant_hydraulics_are_refused(tmp_path, extra, message):
    with pytest.raises(ProblemError, match=message):
        _problem(tmp_path, extra)


def test_oil_springs_boom_mode_matches_the_linearised_eigen_analysis(fig5b):
    """Started in the linearised plant's boom mode (beta = 1.4 GPa), the boom rings at that mode's damped
    frequency: zero crossings of theta2 over 0.6 s vs the eigenvalue, to 1 %."""
    plant = HydraulicPlant(fig5b.model, Hydraulics.paper(fig5b.model.params), settings=fig5b.simulation,
                           bulk_modulus=1.4e9)
    q0 = _qa0(fig5b)
    x_eq = plant.initial_state(q0, 0.0)
    modes = plant.modes(x_eq, q0)
    boom = [m for m in modes if m["coordinate"] == "theta2"]
    assert len(boom) == 1 and 5.0 < boom[0]["frequency_hz"] < 20.0  # far above the 0.4 Hz pendulum
    assert all(m["damping_ratio"] > 0 for m in modes)  # stable
    u = boom[0]["vector"]
    x0 = x_eq + 1e-4 * np.real(u / u[6])  # the mode's real part (theta2 1e-4 rad off, the others in phase)
    r, _ = plant.advance(JointRamp(q0, np.zeros(3), np.zeros(3), 0.6), 0.0, 0.6, x0)
    d = r.q[:, 1] - q0[0]
    i = np.flatnonzero(np.sign(d[1:]) != np.sign(d[:-1]))
    crossings = r.ts[i] - d[i] * (r.ts[i + 1] - r.ts[i]) / (d[i + 1] - d[i])
    assert crossings.size >= 8
    measured = 1.0 / (2.0 * np.mean(np.diff(crossings)))
    assert measured == pytest.approx(boom[0]["damped_hz"], rel=0.01)


def test_stiff_oil_reproduces_the_rigid_cylinders(fig5b):
    """beta -> infinity: Fig. 5b's quintic on oil springs converges to the rigid cylinders as 1 / beta."""
    tr, q0 = fig5b.trajectory, _qa0(fig5b)
    hyd = Hydraulics.paper(fig5b.model.params)

    def run(beta):
        plant = HydraulicPlant(fig5b.model, hyd, settings=fig5b.simulation, bulk_modulus=beta)
        r, _ = plant.advance(tr, 0.0, 6.0, plant.initial_state(q0, fig5b.initial_swing))
        return r

    rigid = run(None)
    errs = []
    for beta in (1.4e10, 1.4e11):
        r = run(beta)
        assert np.array_equal(r.ts, rigid.ts)
        errs.append(max(np.max(np.abs(r.q[:, 1:4] - rigid.q[:, 1:4])), np.max(np.abs(r.swing - rigid.swing))))
    assert 7.0 < errs[0] / errs[1] < 13.0 and errs[1] < 1e-3  # 1 / beta (measured: 3.8e-3, 3.9e-4 rad)
