"""The closed loop on the hydraulic plant (issue 18): problems/closed_loop_hydraulics.toml (Fig. 7's heavy lift,
4300 kg, line mode, every sensor noisy, 50 ms of delay; told 32 MPa, 400 l/min, valves 0.08 s).

1. Where the valves' lead belongs, on the told valves and on valves 25 % slower (0.10 s): the machine control leads
   the valves by the told lag (``valves``: what ``closedloop.true_plant`` builds), no lead at all (``none``: the
   last session's closed loop), or the controller's set-points led as for a first-order servo by the told lag,
   ``q_set = q + 0.08 q_d`` (``set-points``: the ``Command``'s lead of [actuators]).
2. The MPC's cylinder rows: the pump cut to half (200 l/min, told and true), or a pump power of 15 kW (told and
   true), and the true swing 13 deg instead of the told 7, with and without the rows (the nominal plan has the
   cylinder rows in both). The pump power is sum max(0, F_i s v_i) of the plant's forces and flow-shared valve
   speeds; the power share is the plant's power regulator's.
3. The cylinders as oil springs (true bulk modulus 1.4 GPa, 2 l dead volumes; the controller knows rigid ones):
   the closed loop and its nominal plan open loop ("open loop": no controller, the valves led).
4. The limiter's safe manoeuvre on the cylinders: an 8 s lift (x_H = 4 m, y_H 3 -> -3 m, told 2500 kg, u_min 1.15,
   the test suite's) lifting 3800 kg, which the limiter stops (the end pose's ceiling is below u_min), on a
   250 l/min pump (told and true), with and without the rows.

Writes results/hydraulics/closed_loop.md and .json: status, min u_s^dyn, residual swing, peak valve demand and
delivered flow, smallest flow share, peak boom pressure, the limiter's stop, soft QPs. One run each.

Usage: python scripts/closed_loop_hydraulics.py
"""

import math
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

from swingfree import load_problem
from swingfree.closedloop import (
    make_controller,
    run_closed_loop,
    run_summary,
    simulate_on_plant,
    summarize_run,
    true_plant,
)
from swingfree.control import ControllerSettings, LagSettings
from swingfree.hydraulics import CYLINDERS, L_MIN
from swingfree.report import markdown_table, write_atomic, write_json

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "closed_loop_hydraulics.toml"
OUT = ROOT / "results" / "hydraulics" / "closed_loop"


#: the test suite's 8 s lift (tests/test_closed_loop.py LIFT) on a 250 l/min pump, lifting 3800 kg told 2500
LIFT = """
name = "lift_hydraulics"
[payload]
mass = 2500.0
sling_length = 1.5
[motion]
x_H = 4.0
y_H_start = 3.0
y_H_end = -3.0
phi_deg = 180.0
duration = 8.0
[initial]
swing_deg = -6.0
[simulation]
t_end = 10.0
[plan]
mode = "line"
u_min = 1.15
[hydraulics]
pump_flow_l_min = 250.0
[plant]
mass = 3800.0
pump_flow_l_min = 250.0
[sensors]
rate_hz = 20.0
swing_noise_deg = 0.1
delay_s = 0.05
"""


def variant(problem, *, valves=None, pump=None, power=None, swing=None, mass=None, oil=None):
    """The problem with the true valve lag [s], the pump [l/min] or its power [kW] (told and true), the true swing
    [deg], the true payload [kg] or the true oil's bulk modulus [MPa] (2 l dead volumes) changed."""
    spec = problem.closed_loop
    plant = spec.plant
    if valves is not None:
        plant = replace(plant, valve_time_constant=valves)
    if oil is not None:
        plant = replace(plant, bulk_modulus=oil * 1e6, dead_volume=(2e-3,) * 3)
    for key, value in (("pump_flow", None if pump is None else pump * L_MIN),
                       ("pump_power", None if power is None else power * 1e3)):
        if value is not None:
            plant = replace(plant, **{key: value})
            told = problem.hydraulics.with_supply(replace(problem.hydraulics.supply, **{key: value}))
            problem = replace(problem, hydraulics=told)
    if swing is not None:
        plant = replace(plant, swing=math.radians(swing))
    if mass is not None:
        plant = replace(plant, mass=mass)
    return replace(problem, closed_loop=replace(spec, plant=plant))


def open_loop(problem) -> dict:
    """The controller's nominal plan executed open loop on the plant (the machine control leading the valves)."""
    t0 = time.perf_counter()
    ctl = make_controller(problem)
    plant = true_plant(problem)
    res = simulate_on_plant(problem, ctl.plan.trajectory(), problem.t_end, plant=plant)
    s = {**summarize_run(res, problem.t_f), **plant.summary(res)}
    lifted = [e for e in res.events if e.kind == "liftoff"]
    return {"status": f"lift-off at {lifted[0].t:.2f} s" if lifted else "no lift-off", "message": "",
            "min_us_dyn": s["min_us_dyn"], "residual_swing_deg": s["residual_swing_deg"],
            "peak_demand_l_min": s["peak_pump_demand_l_min"]["value"],
            "peak_flow_l_min": s["peak_pump_flow_l_min"]["value"], "min_share": float(np.min(res.extra["flow_share"])),
            "peak_boom_MPa": s["peak_pressure_MPa"]["boom"]["value"], "wall_s": time.perf_counter() - t0}


def run(problem, lead: str = "valves", rows: bool = True) -> dict:
    """One closed loop; ``lead``: valves, none or set-points (module docstring); ``rows``: the MPC's cylinder rows;
    ``lead = "open loop"``: the nominal plan without the controller (``open_loop``)."""
    if lead == "open loop":
        return open_loop(problem)
    t0 = time.perf_counter()
    told = problem.hydraulics.supply.valve_time_constant
    if lead == "set-points":  # the Command's servo lead by the told valve lag, fixed
        ctl = make_controller(problem, ControllerSettings(lag=LagSettings(identify=False, prior=told)))
        ctl.lag.tau = told
        ctl.commands[0] = replace(ctl.commands[0], lead=told)
    else:
        ctl = make_controller(problem)
    if not rows:
        ctl.mpc.sm = replace(ctl.mpc.sm, cylinders=None)  # the MPC (and the safe manoeuvre) without them
        ctl.limiter.sm = ctl.step_model = ctl.mpc.sm
    plant = true_plant(problem, valve_lead=0.0 if lead != "valves" else None)
    r = run_closed_loop(problem, ctl, plant=plant)
    s = run_summary(r)
    res, e = r.result, r.result.extra
    power = sum(np.maximum(0.0, e[f"force_{c}"] * e[f"valve_{c}"] * e["flow_share"]) for c in CYLINDERS)
    return {"status": s["status"], "message": s["message"], "min_us_dyn": s["min_us_dyn"],
            "residual_swing_deg": s["residual_swing_deg"],
            "peak_demand_l_min": s["peak_pump_demand_l_min"]["value"],
            "peak_flow_l_min": s["peak_pump_flow_l_min"]["value"],
            "min_share": float(np.min(res.extra["flow_share"])),
            "peak_power_kW": float(np.max(power) / 1e3),
            "min_power_share": float(np.min(e["pump_share"])) if "pump_share" in e else "",
            "peak_boom_MPa": s["peak_pressure_MPa"]["boom"]["value"],
            "stop_t": s["limiter"].get("first_stop_t") or "", "soft_qps": s["limiter"].get("soft_qps"),
            "mass_estimate": s["estimates"]["mass"], "wall_s": time.perf_counter() - t0}


def main() -> list:
    base = load_problem(PROBLEM)
    cases = [("told valves (0.08 s)", "valves", True, {}), ("told valves (0.08 s)", "none", True, {}),
             ("told valves (0.08 s)", "set-points", True, {}),
             ("valves 0.10 s", "valves", True, {"valves": 0.10}), ("valves 0.10 s", "none", True, {"valves": 0.10}),
             ("valves 0.10 s", "set-points", True, {"valves": 0.10}),
             ("pump 200 l/min, swing 13 deg", "valves", True, {"pump": 200.0, "swing": -13.0}),
             ("pump 200 l/min, swing 13 deg", "valves", False, {"pump": 200.0, "swing": -13.0}),
             ("pump power 15 kW, swing 13 deg", "valves", True, {"power": 15.0, "swing": -13.0}),
             ("pump power 15 kW, swing 13 deg", "valves", False, {"power": 15.0, "swing": -13.0}),
             ("oil springs 1.4 GPa, 2 l", "valves", True, {"oil": 1400.0}),
             ("oil springs 1.4 GPa, 2 l", "open loop", True, {"oil": 1400.0}),
             ("8 s lift, 3800 kg (told 2500), pump 250 l/min", "valves", True, None),
             ("8 s lift, 3800 kg (told 2500), pump 250 l/min", "valves", False, None)]
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "lift.toml"
        path.write_text(LIFT)
        lift = load_problem(path)
    rows = []
    for plant, lead, with_rows, change in cases:
        row = {"plant": plant, "lead": lead, "rows": "-" if lead == "open loop" else "yes" if with_rows else "no",
               **run(lift if change is None else variant(base, **change), lead, with_rows)}
        print(row, flush=True)
        rows.append(row)
    OUT.parent.mkdir(parents=True, exist_ok=True)
    write_json(OUT.with_suffix(".json"), rows)
    table = markdown_table(rows, [
        ("plant", "true plant", ""), ("lead", "valves led by", ""), ("rows", "MPC cylinder rows", ""),
        ("status", "status", ""), ("min_us_dyn", "min u_s^dyn", ".4f"),
        ("residual_swing_deg", "residual swing [deg]", ".4f"),
        ("peak_demand_l_min", "peak valve demand [l/min]", ".1f"),
        ("peak_flow_l_min", "peak pump flow [l/min]", ".1f"), ("min_share", "min flow share", ".3f"),
        ("peak_power_kW", "peak pump power [kW]", ".2f"), ("min_power_share", "min power share", ".3f"),
        ("peak_boom_MPa", "peak boom [MPa]", ".2f"), ("stop_t", "limiter stop [s]", ".2f"),
        ("mass_estimate", "mass estimate [kg]", ".0f"), ("message", "message", "")])
    write_atomic(OUT.with_suffix(".md"), f"<!-- closed-loop-hydraulics:start -->\n{table}\n"
                                          "<!-- closed-loop-hydraulics:end -->\n")
    return rows


if __name__ == "__main__":
    main()
