"""How the closed loop holds as the bench gets real (#16): sensors, the arm's lag, an elastic sling, a force gust.

Fig. 5b's closed-loop lift (problems/closed_loop_fig5b.toml: the sling 10 % longer than told) on benches that
add, one at a time, what a real machine has; every figure is the plant's re-simulation. Where the arm lags, each
row also runs the controller with the lag unknown to it (told nothing, not identified).
Writes results/closed_loop/realism.json and realism.md.
Usage: python scripts/closed_loop_realism.py
"""

import copy
import dataclasses
import time
import tomllib
from pathlib import Path

from swingfree.closedloop import make_controller, run_closed_loop, run_summary, simulate_on_plant, summarize_run
from swingfree.control import ControllerSettings, LagSettings
from swingfree.problem import problem_from_dict
from swingfree.report import markdown_table, update_readme, write_atomic, write_json

ROOT = Path(__file__).resolve().parents[1]
SENSORS = {"rate_hz": 20.0, "delay_s": 0.05, "swing_noise_deg": 0.2, "swing_bias_deg": 0.3, "pitch_noise_deg": 0.02,
           "pitch_rate_noise_deg_s": 0.1, "joint_noise_deg": 0.05}
GUST = {"time": 4.0, "force_N": 300.0, "duration_s": 1.5}
REAL = {"actuators": {"time_constant_s": 0.15}, "plant": {"actuator_time_constant_s": 0.2}}
SLING = {"sling_stiffness": 2.0e6}
LIMIT = {"joint_speed_limit": [0.6, 0.8, 1.0]}
#: (label, [sensors], sections to add: [actuators] and [plant] keys, [disturbance] or None for the rate jump)
BENCHES = (
    ("sling-angle noise 0.1 deg only, ideal joints", {"rate_hz": 20.0, "delay_s": 0.05, "swing_noise_deg": 0.1},
     {}, None),
    ("every sensor: noise and a 0.3 deg bias", SENSORS, {}, None),
    ("... and the arm a 0.2 s servo, told 0.15 s", SENSORS, REAL, None),
    ("... the arm a 0.2 s servo, told nothing", SENSORS, {"plant": {"actuator_time_constant_s": 0.2}}, None),
    ("... told 0.15 s, flow-limited joints [0.6, 0.8, 1.0] rad/s", SENSORS,
     {**REAL, "plant": {**REAL["plant"], **LIMIT}}, None),
    ("... and an elastic sling 2e6 N/m", SENSORS, {**REAL, "plant": {**REAL["plant"], **LIMIT, **SLING}}, None),
    ("... and a 300 N gust for 1.5 s instead of the rate jump", SENSORS,
     {**REAL, "plant": {**REAL["plant"], **LIMIT, **SLING}}, GUST),
)


#: what every bench starts from: the told lift with the sling 10 % longer, a rate-jump gust, nothing else
BASE_PLANT = {"sling_length": 1.65}
BASE_GUST = {"time": 4.0, "swing_rate_deg_s": -6.0}


def bench_problem(data: dict, sensors: dict, sections: dict, disturbance):
    d = copy.deepcopy(data)
    d.pop("actuators", None)
    d["sensors"] = dict(sensors)
    d["plant"] = {**BASE_PLANT, **sections.get("plant", {})}
    if "actuators" in sections:
        d["actuators"] = dict(sections["actuators"])
    d["disturbance"] = dict(disturbance if disturbance is not None else BASE_GUST)
    return problem_from_dict(d, source=str(ROOT / "problems" / "closed_loop_fig5b.toml"))


def measure(problem, identify: bool = True) -> dict:
    if identify:
        ctl = make_controller(problem)
    else:  # the lag unknown: told nothing, not identified (the plant's own lag is explicit in its [plant])
        blind = dataclasses.replace(problem, closed_loop=dataclasses.replace(problem.closed_loop,
                                                                             actuator_time_constant=0.0))
        ctl = make_controller(blind, ControllerSettings(lag=LagSettings(identify=False)))
    t = time.perf_counter()
    run = run_closed_loop(problem, ctl)
    s = run_summary(run)
    truth = run.plant.model.params
    return {"status": s["status"], "residual_deg": s["residual_swing_deg"], "min_us": s["min_us_dyn"],
            "liftoff_s": s["liftoff_time"], "sling_m": s["estimates"]["sling_length"], "true_sling_m": truth.L6x,
            "mass_kg": s["estimates"]["mass"], "true_mass_kg": truth.m5,
            "bias_deg": s["estimates"]["sensor_bias_deg"], "lag_s": s["estimates"]["actuator_lag_s"],
            "qp_failures": s["qp_failures"], "overruns": s["overruns"], "update_ms_median": s["update_ms_median"],
            "wall_s": time.perf_counter() - t}


def main():
    data = tomllib.loads((ROOT / "problems" / "closed_loop_fig5b.toml").read_text())
    rows = []
    for label, sensors, sections, disturbance in BENCHES:
        problem = bench_problem(data, sensors, sections, disturbance)
        ctl = make_controller(problem)
        open_loop = summarize_run(simulate_on_plant(problem, ctl.plan.trajectory(), problem.t_end), problem.t_f)
        row = {"bench": label, "open_residual_deg": open_loop["residual_swing_deg"], **measure(problem)}
        if "actuator_time_constant_s" in sections.get("plant", {}):
            blind = measure(problem, identify=False)
            row.update(blind_residual_deg=blind["residual_deg"], blind_min_us=blind["min_us"],
                       blind_status=blind["status"])
        rows.append(row)
        print(f"{label}: {row['status']}, residual {row['residual_deg']:.4f} deg, min u_s {row['min_us']:.4f}, "
              f"bias {row['bias_deg']:.3f} deg, lag {row['lag_s']:.3f} s"
              + (f"; lag unknown: {row['blind_residual_deg']:.4f} deg" if "blind_residual_deg" in row else ""))
    out = ROOT / "results" / "closed_loop"
    write_json(out / "realism.json", rows)
    table = markdown_table(rows, [
        ("bench", "bench", ""), ("open_residual_deg", "open-loop plan residual [deg]", ".3f"),
        ("status", "closed loop", ""), ("residual_deg", "residual swing [deg]", ".4f"),
        ("min_us", "min u_s^dyn", ".4f"), ("sling_m", "sling estimate [m] (true 1.65)", ".4f"),
        ("mass_kg", "mass estimate [kg] (true 2500)", ".0f"), ("bias_deg", "bias estimate [deg] (true 0.3)", ".3f"),
        ("lag_s", "lag estimate [s]", ".3f"), ("blind_residual_deg", "lag unknown: residual [deg]", ".4f"),
        ("blind_min_us", "lag unknown: min u_s", ".4f"), ("blind_status", "lag unknown: status", "")])
    write_atomic(out / "realism.md", table)
    update_readme(ROOT / "docs" / "closed_loop.md", "closed-loop-realism", table)


if __name__ == "__main__":
    main()
