"""Cylinder forces, pressures and pump flow in the run summaries, and the paper's Fig. 13 relation."""

import csv
import json

import numpy as np
import pytest

from swingfree import load_problem, simulate
from swingfree.cli import main
from swingfree.hydraulics import CYLINDERS, L_MIN, MPA, Hydraulics
from swingfree.model import Excavator
from swingfree.validation import torque_comparison

from .test_problem_cli import ROOT

FIG5A = (ROOT / "problems/paper_fig5a.toml").read_text()
HYD_TABLE = "\n[hydraulics]\nrelief_pressure_MPa = [32.0, 30.0, 28.0]\npump_flow_l_min = 400.0\n"


def _columns(path) -> dict:
    with open(path, newline="") as fh:
        rows = list(csv.DictReader(fh))
    return {k: np.array([float(r[k]) for r in rows]) for k in rows[0]}


def _numbers(tree) -> list:
    """The numbers of a JSON tree, depth first (strings and lists of them left out)."""
    if isinstance(tree, dict):
        return [x for k in sorted(tree) for x in _numbers(tree[k])]
    if isinstance(tree, list):
        return [x for v in tree for x in _numbers(v)]
    return [float(tree)] if isinstance(tree, (int, float)) else []


def test_simulate_reports_peak_pressures_and_pump_flow_only_with_hydraulics(tmp_path):
    path = tmp_path / "fig5a.toml"
    path.write_text(FIG5A)
    assert main(["simulate", str(path), "--out", str(tmp_path / "plain")]) == 0
    plain = json.loads((tmp_path / "plain/summary.json").read_text())
    assert "peak_pressure_MPa" not in plain and "peak_pump_flow_l_min" not in plain
    path.write_text(FIG5A + HYD_TABLE)
    assert main(["simulate", str(path), "--out", str(tmp_path / "hyd")]) == 0
    summary = json.loads((tmp_path / "hyd/summary.json").read_text())
    # the hydraulic plant, its valves led by their lag, executes the quintic as the ideal joints do
    rest = {k: v for k, v in summary.items() if not k.startswith("peak_p")}
    assert rest.keys() == plain.keys()
    assert _numbers(rest) == pytest.approx(_numbers(plain), rel=1e-6, abs=1e-9)
    assert summary["peak_pump_demand_l_min"]["value"] == pytest.approx(summary["peak_pump_flow_l_min"]["value"],
                                                                       rel=1e-9)  # no flow sharing
    # recomputed from the time series by hand: F = tau / arm, p = F / A on the loaded side
    cols = _columns(tmp_path / "hyd/timeseries.csv")
    hyd = Hydraulics.paper()
    qa = np.column_stack([cols[f"theta{j}"] for j in (2, 3, 4)])
    tau = np.column_stack([cols[f"tau{j}"] for j in (2, 3, 4)])
    forces = tau / hyd.arms(qa)
    for j, name in enumerate(CYLINDERS):
        area = np.where(forces[:, j] > 0, hyd.cap_areas[j], hyd.rod_areas[j])
        p = np.abs(forces[:, j]) / area / MPA
        peak = summary["peak_pressure_MPa"][name]
        assert peak["value"] == pytest.approx(p.max(), rel=1e-6) and peak["t"] == pytest.approx(cols["t"][p.argmax()])
        assert peak["relief"] == [32.0, 30.0, 28.0][j]
    assert summary["peak_pressure_MPa"]["boom"]["side"] == "cap"  # the boom cylinders hold the arm up
    ld = hyd.arms(qa) * np.column_stack([cols[f"theta{j}_d"] for j in (2, 3, 4)])
    flow = np.sum(np.where(ld > 0, hyd.cap_areas * ld, -hyd.rod_areas * ld), axis=1) / L_MIN
    assert summary["peak_pump_flow_l_min"]["value"] == pytest.approx(flow.max(), rel=1e-6)
    assert 0 < summary["peak_pump_flow_l_min"]["value"] < 400.0 and summary["peak_pump_flow_l_min"]["pump"] == 400.0


def test_fig13_force_from_the_torques_matches_the_force_from_the_pressures():
    """The paper's Fig. 13 on a synthetic record: a 'measured' lowering with chamber pressures (the loaded chamber
    from the true machine's forces, 1.5 MPa back pressure on the other, 0.3 MPa sensor noise); the model's force
    tau / arm along the measured motion agrees with p_cap A_cap - p_rod A_rod, and a wrong payload mass shows."""
    problem = load_problem(ROOT / "problems/paper_fig5a.toml")
    hyd = Hydraulics.paper()
    run = simulate(problem.model, problem.trajectory, 8.0)
    keep = slice(0, None, 10)  # a 20 Hz record
    ts, qa, qad, qadd = run.ts[keep], run.q[keep, 1:4], run.qd[keep, 1:4], run.qdd[keep, 1:4]
    true = hyd.forces(qa, run.tau[keep])
    rng = np.random.default_rng(0)
    back = 1.5 * MPA
    p_cap = np.where(true > 0, (true + back * hyd.rod_areas) / hyd.cap_areas, back)
    p_rod = np.where(true > 0, back, (-true + back * hyd.cap_areas) / hyd.rod_areas)
    p_cap, p_rod = p_cap + rng.normal(0, 0.3 * MPA, p_cap.shape), p_rod + rng.normal(0, 0.3 * MPA, p_rod.shape)
    measured = hyd.force_from_pressures(p_cap, p_rod)

    def error(model):
        cmp = torque_comparison(model, ts, qa, qad, qadd, measured * hyd.arms(qa))
        predicted = cmp.predicted / hyd.arms(qa)
        return np.sqrt(np.mean((predicted - measured) ** 2, axis=0))

    noise = 0.3 * MPA * np.hypot(hyd.cap_areas, hyd.rod_areas)  # RMS force error the sensor noise alone makes [N]
    right = error(problem.model)
    wrong = error(Excavator.paper(m5=3500.0, k=problem.model.params.k, b=problem.model.params.b, L6x=1.5))
    assert np.all(right < 1.15 * noise) and np.all(right > 0.85 * noise)  # nothing but the noise is left
    assert wrong[0] > 3 * noise[0] and wrong[1] > 3 * noise[1]  # 1000 kg too much shows on boom and stick
