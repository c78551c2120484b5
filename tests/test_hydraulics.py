"""Cylinder kinematics against independent oracles (statics of the pins, finite differences), the data, and
the [hydraulics] table of a problem file."""

import math

import casadi as ca
import numpy as np
import pytest

from swingfree import kinematics as kin
from swingfree import load_problem
from swingfree.errors import ProblemError
from swingfree.hydraulics import CYLINDERS, L_MIN, MPA, Hydraulics, Supply

from .test_problem_cli import BASE

HYD = Hydraulics.paper()
CENTRE = np.radians([15.0, -86.0, 235.0])


def _grid(j: int, n: int = 101) -> np.ndarray:
    """Poses (n, 3) sweeping joint j over its cylinder's stroke, the others at the design centre."""
    lo, hi = np.sort(HYD.joint_ranges()[j])
    qa = np.tile(CENTRE, (n, 1))
    qa[:, j] = np.linspace(lo, hi, n)
    return qa


def _cross(a, b) -> float:
    return a[0] * b[1] - a[1] * b[0]


def _unit(a, b) -> np.ndarray:
    d = np.asarray(b, float) - np.asarray(a, float)
    return d / np.linalg.norm(d)


def _statics_torque(qa, force: float) -> np.ndarray:
    """Joint torques (3,) that cylinder forces ``force`` (pushing) exert, from the pins' statics (not from L)."""
    p, pins = kin, HYD.pins
    l1x, l1y, l2x, l3x = HYD.links
    rot = kin._rot
    # boom: the rod pin on the boom is pushed along base pin -> rod pin; torque about E (base frame)
    a = rot(p.NP, qa[0], *pins.boom_rod)
    rod = np.array([l1x + a[0], l1y + a[1]])
    tau2 = _cross(rod - [l1x, l1y], force * _unit(pins.boom_base, rod))
    # stick: torque about F of the force on the tail (boom frame, F = (L2x, 0))
    c = rot(p.NP, qa[1], *pins.stick_rod)
    tail = np.array([l2x + c[0], c[1]])
    tau3 = _cross(tail - [l2x, 0.0], force * _unit(pins.stick_base, tail))
    # bucket: equilibrium of the joint K (cylinder force, rocker and link are two-force members), then the
    # link's force on the bucket pin M about G (stick frame)
    k = np.array(HYD.rocker_joint(qa[2]))
    m = np.array(rot(p.NP, qa[2], *pins.bucket_pin)) + [l3x, 0.0]
    u_cyl, u_rocker, u_link = _unit(pins.bucket_base, k), _unit(pins.rocker_pivot, k), _unit(k, m)
    # force * u_cyl + f_r * u_rocker - f_l * u_link = 0 at K (f_l: compression of the link, pushing M)
    f_r, f_l = np.linalg.solve(np.column_stack([u_rocker, -u_link]), -force * u_cyl)
    tau4 = _cross(m - [l3x, 0.0], f_l * u_link)
    return np.array([tau2, tau3, tau4])


@pytest.mark.parametrize("j", range(3), ids=CYLINDERS)
def test_virtual_work_force_times_arm_is_the_joint_torque(j):
    """An independent oracle: the torque a cylinder force exerts, from the statics of its pins and linkage."""
    for qa in _grid(j, 25):
        force = 2.0e5
        assert force * HYD.arms(qa)[j] == pytest.approx(_statics_torque(qa, force)[j], rel=1e-9, abs=1e-6)


@pytest.mark.parametrize("j", range(3), ids=CYLINDERS)
def test_arm_is_the_derivative_of_the_length(j):
    """dL/dtheta against central differences of L(theta) over the joint's whole stroke, to 1e-8."""
    h = 1e-5
    qa = _grid(j, 201)
    up, down = qa.copy(), qa.copy()
    up[:, j] += h
    down[:, j] -= h
    fd = (np.asarray(HYD.lengths(up.T)[j]) - np.asarray(HYD.lengths(down.T)[j])) / (2 * h)
    assert np.max(np.abs(HYD.arms(qa)[:, j] - fd)) < 1e-8


def test_each_length_depends_on_its_own_joint_only_and_the_rate_is_arm_times_speed():
    qa = ca.SX.sym("qa", 3)
    jac = ca.Function("j", [qa], [ca.jacobian(HYD.function(qa)[0], qa)])(CENTRE + 0.1)
    assert np.allclose(np.asarray(jac) - np.diag(np.diag(np.asarray(jac))), 0.0, atol=1e-14)
    qad = np.array([0.3, -0.2, 0.5])
    assert np.asarray(HYD.rate_function(CENTRE, qad)).ravel() == pytest.approx(HYD.arms(CENTRE) * qad, rel=1e-14)


def test_strokes_cover_every_pose_the_scenarios_use_and_the_arms_never_toggle():
    ranges = np.degrees(np.sort(HYD.joint_ranges(), axis=1))
    needed = np.array([[-42.0, 74.0], [-146.0, -26.0], [180.0, 291.0]])  # the data file's reasoning
    assert np.all(ranges[:, 0] < needed[:, 0]) and np.all(ranges[:, 1] > needed[:, 1])
    for j in range(3):
        lengths = np.asarray(HYD.lengths(_grid(j).T)[j])
        assert lengths.min() == pytest.approx(HYD.cylinders[j].retracted, abs=1e-6)
        assert lengths.max() == pytest.approx(HYD.cylinders[j].extended, abs=1e-6)
        arms = HYD.arms(_grid(j))[:, j]
        assert np.all(np.abs(arms) > 0.15) and len(set(np.sign(arms))) == 1


def test_areas_and_force_limits_of_the_data_file():
    boom = HYD.cylinders[0]
    assert boom.count == 2 and boom.cap_area == pytest.approx(2 * math.pi / 4 * 0.12**2)
    assert boom.rod_area == pytest.approx(2 * math.pi / 4 * (0.12**2 - 0.085**2))
    lo, hi = HYD.force_limits()
    assert hi[0] == pytest.approx(32e6 * boom.cap_area) and lo[2] == pytest.approx(-32e6 * HYD.cylinders[2].rod_area)
    cap, rod = HYD.pressures(np.array([hi[0], lo[1], 0.0]))
    assert cap == pytest.approx([32e6, 0, 0]) and rod == pytest.approx([0, 32e6, 0])


def test_flows_take_the_cap_area_extending_and_the_annulus_retracting():
    qad = np.array([0.1, 0.1, 0.1])
    ld = HYD.arms(CENTRE) * qad
    expected = np.where(ld > 0, HYD.cap_areas * ld, -HYD.rod_areas * ld)
    assert HYD.flows(CENTRE, qad) == pytest.approx(expected)
    assert np.all(HYD.flows(CENTRE, -qad) >= 0)


HYD_PROBLEM = BASE + "[hydraulics]\n"


def test_a_problem_without_hydraulics_has_none_and_one_with_the_table_is_parsed(tmp_path):
    path = tmp_path / "p.toml"
    path.write_text(BASE)
    assert load_problem(path).hydraulics is None
    path.write_text(HYD_PROBLEM + "relief_pressure_MPa = [30.0, 31.0, 33.0]\npump_flow_l_min = 300.0\n"
                    "valve_time_constant_s = 0.05\npump_power_kW = 90.0\n")
    s = load_problem(path).hydraulics.supply
    assert s == Supply((30e6, 31e6, 33e6), 300.0 * L_MIN, 0.05, 90e3)
    path.write_text(HYD_PROBLEM + "relief_pressure_MPa = 28.0\n")
    s = load_problem(path).hydraulics.supply
    assert s.relief == (28 * MPA,) * 3 and s.pump_flow == pytest.approx(400 * L_MIN) and s.pump_power is None


@pytest.mark.parametrize("line, message", [
    ("relief_pressure_MPa = -3.0", r"\[hydraulics\] relief_pressure_MPa = -3.0 is out of range: expected main relief"),
    ("relief_pressure_MPa = [30.0, 31.0]", r"relief_pressure_MPa = \[30.0, 31.0\] is out of range"),
    ("relief_pressure_MPa = 'high'", r"relief_pressure_MPa = 'high': wrong type"),
    ("pump_flow_l_min = 0.0", r"\[hydraulics\] pump_flow_l_min = 0.0 is out of range: expected total pump flow"),
    ("valve_time_constant_s = true", r"valve_time_constant_s = True: expected"),
    ("pump_power_kW = -1", r"pump_power_kW = -1 is out of range"),
    ("pump_pressure = 3.0", r"unknown key \[hydraulics\] 'pump_pressure'; allowed: \['pump_flow_l_min'"),
])
def test_bad_hydraulics_values_name_the_field(tmp_path, line, message):
    path = tmp_path / "bad.toml"
    path.write_text(HYD_PROBLEM + line + "\n")
    with pytest.raises(ProblemError, match=message):
        load_problem(path)


def test_a_chart_problem_needs_no_motion_but_other_problems_still_do(tmp_path):
    path = tmp_path / "chart.toml"
    path.write_text('name = "c"\n[chart]\nradii = [5.0]\nheights = [1.0]\nduration = 3.0\n')
    problem = load_problem(path)
    assert problem.x_h is None and problem.task is None and problem.t_f == 3.0
    path.write_text('name = "c"\n[chart]\nradii = [5.0]\nheights = [1.0]\n[events]\nsling_slack_time = 1.0\n')
    with pytest.raises(ProblemError, match=r"\[events\] sling_slack_time needs a \[motion\]"):
        load_problem(path)
    path.write_text('name = "c"\n[payload]\nmass = 100.0\n')
    with pytest.raises(ProblemError, match=r"\[motion\] lacks"):
        load_problem(path)


def test_bad_cylinder_and_supply_data_are_refused_naming_the_field():
    from swingfree.errors import ParameterError
    from swingfree.hydraulics import Cylinder

    with pytest.raises(ParameterError, match=r"\[boom\] rod = 0.13 must be thinner than bore = 0.12"):
        Cylinder("boom", 2, 0.12, 0.13, 1.7, 1.4)
    with pytest.raises(ParameterError, match=r"\[stick\] stroke = -1.0: expected a length > 0"):
        Cylinder("stick", 1, 0.135, 0.095, 1.7, -1.0)
    with pytest.raises(ParameterError, match=r"Supply.relief = \(1.0, 2.0\): expected one pressure"):
        Supply(relief=(1.0, 2.0))
    with pytest.raises(ParameterError, match=r"Supply.pump_power = 0.0: expected a power > 0"):
        Supply(pump_power=0.0)
