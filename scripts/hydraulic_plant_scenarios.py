"""The paper scenarios' plans (paper and line modes, N = 80, cylinder rows of the told supply: 32 MPa, 400 l/min,
valves 0.08 s) executed open loop on hydraulic plants that differ from the told one: as told (what the plan's
verification runs), with the valves' lead switched off (the set-points as the ideal joints take them), with
25 % more valve lag than told, and with the pump cut to a third on the plant only. Writes
results/hydraulics/plant_scenarios.md and .json: per plan and plant the min u_s^dyn, the residual swing, the
peak valve demand, the smallest flow-sharing factor, how late the joints arrive and any relief event.

Usage: python scripts/hydraulic_plant_scenarios.py
"""

from dataclasses import replace
from pathlib import Path

import numpy as np

from swingfree import load_problem
from swingfree.hydraulics import L_MIN, Hydraulics, default_supply
from swingfree.hydroplant import HydraulicPlant, run_on_cylinders, valve_demand
from swingfree.metrics import summarize
from swingfree.plan import DirectCollocation, PlannerSettings
from swingfree.plan.registry import plan_problem
from swingfree.report import markdown_table, write_atomic, write_json
from swingfree.study import PAPER_SCENARIOS

ROOT = Path(__file__).resolve().parents[1]
TOLD = default_supply()
#: the plants: label -> (true supply, the valves led by the told lag)
PLANTS = {"as told": (TOLD, True), "no lead": (TOLD, False),
          "valves 0.10 s": (replace(TOLD, valve_time_constant=0.10), True),
          "pump 133 l/min": (replace(TOLD, pump_flow=TOLD.pump_flow / 3), True)}


def on_plant(problem, hyd: Hydraulics, trajectory, supply, lead: bool):
    """The trajectory's set-points on the hydraulic plant of ``supply`` from rest with the initial swing."""
    t_end = max(problem.t_end, trajectory.t_motion)
    kw = {"initial_swing": problem.initial_swing, "initial_swing_rate": problem.initial_swing_rate}
    if lead:
        return run_on_cylinders(problem.model, hyd, trajectory, t_end, true_supply=supply, **kw)
    plant = HydraulicPlant(problem.model, hyd.with_supply(supply))
    x0 = plant.initial_state(trajectory.evaluate([0.0])[0][0], problem.initial_swing, problem.initial_swing_rate)
    return plant.advance(trajectory, 0.0, t_end, x0)[0]


def measures(r, hyd: Hydraulics, trajectory) -> dict:
    s = summarize(r)
    q_end = trajectory.evaluate([trajectory.t_motion])[0][0]
    err = np.degrees(np.max(np.abs(r.q[:, 1:4] - q_end), axis=1))
    late = r.ts[np.flatnonzero(err > 0.05)[-1]] - trajectory.t_motion if np.any(err > 0.05) else 0.0
    return {"min_us": s.min_us_dyn, "residual_swing_deg": s.residual_swing_deg,
            "peak_demand_l_min": float(valve_demand(r, hyd).max() / L_MIN),
            "min_share": float(r.extra["flow_share"].min()), "late_s": float(late),
            "events": sorted({e.kind for e in r.events}),
            "relief": [f"{e.support}@{e.t:.2f}" for e in r.events if e.kind == "relief"]}


def main() -> list:
    settings = PlannerSettings(transcription=DirectCollocation(N=80))
    rows = []
    for name in PAPER_SCENARIOS:
        problem = load_problem(ROOT / "problems" / f"{name}.toml")
        hyd = Hydraulics.paper(problem.model.params, TOLD)
        for mode in ("paper", "line"):
            plan = plan_problem(replace(problem, hydraulics=hyd), mode=mode, settings=settings)
            if plan.resim is None:
                rows.append({"scenario": name, "mode": mode, "status": plan.status.value})
                continue
            for label, (supply, lead) in PLANTS.items():
                r = on_plant(problem, hyd, plan.trajectory(), supply, lead)
                row = {"scenario": name, "mode": mode, "status": plan.status.value, "plant": label,
                       **measures(r, hyd, plan.trajectory())}
                rows.append(row)
                print(row, flush=True)
    table = markdown_table(rows, [
        ("scenario", "scenario", ""), ("mode", "mode", ""), ("status", "plan", ""), ("plant", "plant", ""),
        ("min_us", "min u_s", ".4f"), ("residual_swing_deg", "residual swing [deg]", ".3f"),
        ("peak_demand_l_min", "peak valve demand [l/min]", ".1f"), ("min_share", "min flow share", ".3f"),
        ("late_s", "arrives after t_f [s]", ".2f"), ("events", "events", ""), ("relief", "relief events", "")])
    out = ROOT / "results" / "hydraulics"
    write_json(out / "plant_scenarios.json", rows)
    write_atomic(out / "plant_scenarios.md", table)
    print(table)
    return rows


if __name__ == "__main__":
    main()
