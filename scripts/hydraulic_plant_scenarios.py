"""The paper scenarios' plans (paper and line modes, N = 80, with the cylinder rows of the told supply: 32 MPa, 400
l/min) executed on the hydraulic plant (valve lag 0.08 s, flow sharing, relief): with the told pump and with the
pump cut to a third on the plant only. Writes results/hydraulics/plant_scenarios.md and .json: per plan the plan's
peak pump demand (ideal joints), the ideal re-simulation's and the plant's min u_s^dyn and residual swing, the
plant's peak pump flow, its smallest flow-sharing factor, how late the joints arrive and any relief event.

Usage: python scripts/hydraulic_plant_scenarios.py
"""

from dataclasses import replace
from pathlib import Path

import numpy as np

from swingfree import load_problem
from swingfree.hydraulics import L_MIN, Hydraulics, default_supply
from swingfree.hydroplant import HydraulicPlant
from swingfree.metrics import hydraulic_summary, summarize
from swingfree.plan import DirectCollocation, PlannerSettings
from swingfree.plan.registry import plan_problem
from swingfree.report import markdown_table, write_atomic, write_json
from swingfree.study import PAPER_SCENARIOS

ROOT = Path(__file__).resolve().parents[1]


def on_plant(problem, hyd: Hydraulics, trajectory) -> dict:
    """The trajectory's set-points on the hydraulic plant from rest with the initial swing."""
    plant = HydraulicPlant(problem.model, hyd, settings=problem.simulation)
    qa0 = trajectory.evaluate([0.0])[0][0]
    x0 = plant.initial_state(qa0, problem.initial_swing, problem.initial_swing_rate)
    r, _ = plant.advance(trajectory, 0.0, max(problem.t_end, trajectory.t_motion), x0)
    s = summarize(r)
    q_end = trajectory.evaluate([trajectory.t_motion])[0][0]
    err = np.degrees(np.max(np.abs(r.q[:, 1:4] - q_end), axis=1))
    i_f = min(int(np.searchsorted(r.ts, trajectory.t_motion)), r.ts.size - 1)
    arrive = r.ts[np.flatnonzero(err > 0.05)[-1]] - trajectory.t_motion if np.any(err > 0.05) else 0.0
    return {"min_us": s.min_us_dyn, "residual_swing_deg": s.residual_swing_deg,
            "peak_flow_l_min": float(r.extra["pump_flow"].max() / L_MIN),
            "min_share": float(r.extra["flow_share"].min()), "late_s": float(arrive),
            "lag_at_tf_deg": float(err[i_f]), "t_end": float(r.ts[-1]),
            "events": sorted({e.kind for e in r.events}), "relief": [f"{e.support}@{e.t:.2f}" for e in r.events
                                                                     if e.kind == "relief"]}


def main() -> list:
    settings = PlannerSettings(transcription=DirectCollocation(N=80))
    told = default_supply()
    rows = []
    for name in PAPER_SCENARIOS:
        problem = load_problem(ROOT / "problems" / f"{name}.toml")
        hyd = Hydraulics.paper(problem.model.params, told)
        for mode in ("paper", "line"):
            plan = plan_problem(replace(problem, hydraulics=hyd), mode=mode, settings=settings)
            if plan.resim is None:
                rows.append({"scenario": name, "mode": mode, "status": plan.status.value})
                continue
            ideal = plan.resim_summary
            planned_flow = hydraulic_summary(plan.resim, hyd)["peak_pump_flow_l_min"]["value"]
            for pump in (told.pump_flow / L_MIN, told.pump_flow / L_MIN / 3):
                plant = on_plant(problem, hyd.with_supply(replace(told, pump_flow=pump * L_MIN)), plan.trajectory())
                row = {"scenario": name, "mode": mode, "status": plan.status.value, "plant_pump_l_min": pump,
                       "plan_flow_l_min": planned_flow, "ideal_min_us": ideal.min_us_dyn,
                       "ideal_residual_deg": ideal.residual_swing_deg, **plant}
                rows.append(row)
                print(row, flush=True)
    table = markdown_table(rows, [
        ("scenario", "scenario", ""), ("mode", "mode", ""), ("status", "plan", ""),
        ("plant_pump_l_min", "plant's pump [l/min]", ".0f"),
        ("plan_flow_l_min", "plan's peak demand [l/min]", ".1f"), ("ideal_min_us", "min u_s ideal", ".4f"),
        ("min_us", "min u_s plant", ".4f"), ("ideal_residual_deg", "residual ideal [deg]", ".3f"),
        ("residual_swing_deg", "residual plant [deg]", ".3f"), ("peak_flow_l_min", "peak pump flow [l/min]", ".1f"),
        ("min_share", "min flow share", ".3f"), ("lag_at_tf_deg", "joint lag at t_f [deg]", ".3f"),
        ("late_s", "arrives after t_f [s]", ".2f"), ("events", "events", ""), ("relief", "relief events", "")])
    out = ROOT / "results" / "hydraulics"
    write_json(out / "plant_scenarios.json", rows)
    write_atomic(out / "plant_scenarios.md", table)
    print(table)
    return rows


if __name__ == "__main__":
    main()
