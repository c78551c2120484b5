"""The closed loop on the corners of the mismatch box (#11, #16), with the open-loop plan beside it.

Plants: payload mass and sling length +-15 %, tyre stiffness +-30 %, damping -50 %, on the two
closed-loop example lifts (their [plant], [disturbance] and [sensors] replaced), on two benches:

- ``ideal``: ideal joints, a rigid sling, a gust of +-8 deg/s at 4 s (sign alternating), 0.1 deg of
  sling-angle noise and 50 ms of delay (what #11 measured, with today's sensors: no rates measured);
- ``real`` (#16's targets): the arm a 0.2 s servo (the controller told 0.15 s), an elastic sling of
  2e6 N/m, a gust of +-300 N on the payload for 1.5 s from 4 s, every sensor noisy (0.2 deg swing
  noise with a 0.3 deg bias, 0.02 deg pitch, 0.1 deg/s pitch rate, 0.05 deg encoders), 50 ms of delay.

- ``load``: the real bench and a load sensor (the boom's torque from its cylinders' pressure, 2 kN m of noise).

Writes results/closed_loop/sweep_<bench>.json and sweep_<bench>.md.
Usage: python scripts/closed_loop_sweep.py [--bench ideal|real|load] [--report]
"""

import argparse
import itertools
import json
import time
import tomllib
from pathlib import Path

import numpy as np

from swingfree.closedloop import (
    make_controller,
    plant_model,
    run_closed_loop,
    run_summary,
    simulate_on_plant,
    summarize_run,
)
from swingfree.errors import SwingfreeError
from swingfree.problem import problem_from_dict
from swingfree.report import markdown_table, update_readme, write_atomic, write_json

ROOT = Path(__file__).resolve().parents[1]
BASES = ("closed_loop_fig5b", "closed_loop_heavy")


REAL_SENSORS = {"rate_hz": 20.0, "delay_s": 0.05, "swing_noise_deg": 0.2, "swing_bias_deg": 0.3,
                "pitch_noise_deg": 0.02, "pitch_rate_noise_deg_s": 0.1, "joint_noise_deg": 0.05}


def variants(data: dict, bench: str = "ideal"):
    """The corner problems of one base lift."""
    told = data["payload"]["mass"], data["payload"]["sling_length"], data["supports"]["stiffness"]
    damping = data["supports"]["damping"]
    for i, (dm, dl, dk) in enumerate(itertools.product((-0.15, 0.15), (-0.15, 0.15), (-0.3, 0.3))):
        d = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
        d["plant"] = {"mass": told[0] * (1 + dm), "sling_length": told[1] * (1 + dl),
                      "stiffness": told[2] * (1 + dk), "damping": 0.5 * damping}
        sign = 1.0 if i % 2 else -1.0
        if bench in ("real", "load"):
            d["actuators"] = {"time_constant_s": 0.15}  # told; the truth is slower
            d["plant"].update(actuator_time_constant_s=0.2, sling_stiffness=2.0e6)
            d["disturbance"] = {"time": 4.0, "force_N": 300.0 * sign, "duration_s": 1.5}
            d["sensors"] = dict(REAL_SENSORS)
            if bench == "load":  # ... and a load sensor: the boom's torque from its cylinders' pressure
                d["sensors"]["boom_torque_noise_kNm"] = 2.0
        else:
            d.pop("actuators", None)  # ideal joints, a rigid sling
            d["disturbance"] = {"time": 4.0, "swing_rate_deg_s": 8.0 * sign}
            d["sensors"] = {"rate_hz": 20.0, "swing_noise_deg": 0.1, "delay_s": 0.05}
        yield (dm, dl, dk), d


def ceiling(problem) -> float:
    """u_s at rest in the end pose on the true machine: no motion can hold a floor above it."""
    plant = plant_model(problem)
    q = plant.equilibrium(plant.inverse_kinematics(problem.x_h, problem.y_end, problem.phi))
    return plant.stability(q, np.zeros(6), np.zeros(6))


def main(bench: str):
    rows = []
    for base in BASES:
        data = tomllib.loads((ROOT / "problems" / f"{base}.toml").read_text())
        for (dm, dl, dk), d in variants(data, bench):
            problem = problem_from_dict(d, source=f"{base} variant")
            t = time.perf_counter()
            ctl = make_controller(problem)
            row = {"lift": base, "mass": f"{dm:+.0%}", "sling": f"{dl:+.0%}", "stiffness": f"{dk:+.0%}",
                   "damping": "-50%", "gust": _gust(d["disturbance"]), "u_min": problem.plan.u_min,
                   "true_ceiling": ceiling(problem)}
            try:
                ol = summarize_run(simulate_on_plant(problem, ctl.plan.trajectory(), problem.t_end), problem.t_f)
            except SwingfreeError as exc:
                ol = {"residual_swing_deg": float("nan"), "min_us_dyn": float("nan"), "liftoff_time": float("nan")}
                row["note"] = f"open loop: {exc}"
            run = run_closed_loop(problem, ctl)
            s = run_summary(run)
            truth = run.plant.model.params
            rows.append({
                **row, "status": s["status"],
                "open_residual_deg": ol["residual_swing_deg"], "open_min_us": ol["min_us_dyn"],
                "open_liftoff_s": ol["liftoff_time"], "residual_deg": s["residual_swing_deg"],
                "min_us": s["min_us_dyn"], "max_dy_A": s["max_dy_A"], "liftoff_s": s["liftoff_time"],
                "update_ms_median": s["update_ms_median"], "update_ms_max": s["update_ms_max"],
                "overruns": s["overruns"], "sling_error": s["estimates"]["sling_length"] / truth.L6x - 1,
                "mass_error": s["estimates"]["mass"] / truth.m5 - 1,
                "bias_error_deg": s["estimates"]["sensor_bias_deg"] - d["sensors"].get("swing_bias_deg", 0.0),
                "lag_s": s["estimates"]["actuator_lag_s"], "qp_failures": s["qp_failures"], "guarded": s["guarded"],
                **_limiter(ctl), "note": s["message"], "wall_s": time.perf_counter() - t})
            r = rows[-1]
            print(f"{base} m{r['mass']} L{r['sling']} k{r['stiffness']}: {r['status']}, residual "
                  f"{r['residual_deg']:.4f} deg (open {r['open_residual_deg']:.2f}), min u_s {r['min_us']:.4f} "
                  f"(ceiling {r['true_ceiling']:.4f}), lift-off {r['liftoff_s']:.2f} s, "
                  f"update {r['update_ms_median']:.1f}/{r['update_ms_max']:.1f} ms")
    write_json(ROOT / "results" / "closed_loop" / f"sweep_{bench}.json", rows)
    report(rows, bench)


def _gust(dist: dict) -> str:
    if "force_N" in dist:
        return f"{dist['force_N']:+.0f} N for {dist['duration_s']:g} s"
    return f"{dist['swing_rate_deg_s']:+.0f} deg/s"


def _limiter(ctl) -> dict:
    """The stability limiter's outcome of one run: level, first stop [s], warned updates, the reason."""
    r = ctl.limiter_report()
    return {"limiter": r["level"], "first_stop_s": r["first_stop_t"], "warns": r["warn_count"],
            "limiter_reason": r["reason"] if r["aborted"] else "", "min_ceiling_estimate": r["min_ceiling_estimate"]}


def report(rows: list, bench: str) -> None:
    """sweep_<bench>.md and a summary line: the targets on the plants whose ceiling leaves room for the floor."""
    fmt = [("lift", "lift", ""), ("mass", "mass", ""), ("sling", "sling", ""), ("stiffness", "k", ""),
           ("gust", "gust", ""), ("status", "closed loop", ""), ("true_ceiling", "true ceiling", ".4f"),
           ("open_residual_deg", "open-loop residual [deg]", ".2f"), ("open_min_us", "open-loop min u_s", ".4f"),
           ("open_liftoff_s", "open-loop lift-off [s]", ".2f"), ("residual_deg", "closed residual [deg]", ".4f"),
           ("min_us", "closed min u_s", ".4f"), ("liftoff_s", "closed lift-off [s]", ".2f"),
           ("update_ms_median", "update median [ms]", ".1f"), ("update_ms_max", "update max [ms]", ".1f"),
           ("overruns", "overruns", ""), ("sling_error", "L estimate error", ".2%"),
           ("mass_error", "m5 estimate error", ".2%"), ("bias_error_deg", "bias error [deg]", ".3f"),
           ("lag_s", "lag estimate [s]", ".3f"), ("limiter", "limiter", ""), ("first_stop_s", "stop at [s]", ".2f"),
           ("warns", "warned updates", ""), ("limiter_reason", "stop reason", ""), ("note", "note", "")]
    write_atomic(ROOT / "results" / "closed_loop" / f"sweep_{bench}.md", markdown_table(rows, fmt))
    ok = [r for r in rows if r["true_ceiling"] >= r["u_min"] + 0.01]
    false_stops = sum(1 for r in ok if r.get("limiter") == "stop")
    stopped = [r for r in rows if r not in ok and r.get("limiter") == "stop"]
    print(f"limiter: {false_stops} stops on the {len(ok)} feasible plants (warned updates "
          f"{[r.get('warns') for r in ok]}); {len(stopped)} of {len(rows) - len(ok)} infeasible plants stopped, "
          f"lift-off on them {[r.get('liftoff_s') for r in stopped]}, statuses {[r['status'] for r in rows[len(ok):]]}")
    bad = [f"{r['lift']} m{r['mass']} L{r['sling']} k{r['stiffness']}: {r['status']}"
           for r in ok if r["status"] != "ok"]
    worst = max(r["residual_deg"] for r in ok)
    margin = min(r["min_us"] - r["u_min"] for r in ok)
    lift = max(r["liftoff_s"] for r in ok)
    medians = [r["update_ms_median"] for r in rows]
    print(f"{len(ok)} of {len(rows)} plants leave room for the floor: worst residual {worst:.4f} deg, "
          f"min u_s - u_min >= {margin:+.4f}, lift-off {lift:.2f} s; update medians {min(medians):.1f}"
          f"-{max(medians):.1f} ms, max {max(r['update_ms_max'] for r in rows):.1f} ms, "
          f"overruns {sum(r['overruns'] for r in rows)}; not ok: {bad or 'none'}")


def readme_summary() -> None:
    """The README's summary of both benches (from the sweep_<bench>.json files there are)."""
    rows = []
    for bench in ("ideal", "real", "load"):
        path = ROOT / "results" / "closed_loop" / f"sweep_{bench}.json"
        if not path.exists():
            continue
        runs = json.loads(path.read_text())
        ok = [r for r in runs if r["true_ceiling"] >= r["u_min"] + 0.01]
        bad = [r for r in runs if r not in ok]
        rows.append({
            "bench": BENCH_LABELS[bench], "feasible": f"{sum(r['status'] == 'ok' for r in ok)} of {len(ok)} ok",
            "residual": f"{min(r['residual_deg'] for r in ok):.3f}-{max(r['residual_deg'] for r in ok):.3f}",
            "open": f"{min(r['open_residual_deg'] for r in ok):.1f}-{max(r['open_residual_deg'] for r in ok):.1f}",
            "margin": f"{min(r['min_us'] - r['u_min'] for r in ok):+.3f}",
            "liftoff": "none" if max(r["liftoff_s"] for r in ok) == 0 else "yes",
            "sling": f"{max(abs(r['sling_error']) for r in ok):.1%}",
            "mass": f"{max(abs(r['mass_error']) for r in ok):.1%}",
            "bias": f"{max(abs(r.get('bias_error_deg', 0.0)) for r in ok):.3f}",
            "stops": sum(r.get("limiter") == "stop" for r in ok),
            "infeasible": ", ".join(f"{r['status']}" for r in bad)})
    table = markdown_table(rows, [
        ("bench", "bench", ""), ("feasible", "feasible plants", ""), ("residual", "residual swing [deg]", ""),
        ("open", "open-loop plan's [deg]", ""), ("margin", "min u_s - u_min", ""), ("liftoff", "lift-off", ""),
        ("sling", "sling error", ""), ("mass", "mass error", ""), ("bias", "bias error [deg]", ""),
        ("stops", "false stops", ""), ("infeasible", "the 4 infeasible plants", "")])
    update_readme(ROOT / "README.md", "closed-loop-sweep", table)


BENCH_LABELS = {"ideal": "ideal joints, rigid sling, ±8 deg/s rate jumps, 0.1 deg swing noise only",
                "real": "0.2 s servos (told 0.15), elastic sling, ±300 N gusts, every sensor noisy with a bias",
                "load": "the real bench and a load sensor (the boom's torque, 2 kN m of noise)"}


if __name__ == "__main__":
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--bench", choices=("ideal", "real", "load"), default="real")
    parser.add_argument("--report", action="store_true", help="only rewrite the table from the json")
    args = parser.parse_args()
    if args.report:
        report(json.loads((ROOT / "results" / "closed_loop" / f"sweep_{args.bench}.json").read_text()), args.bench)
    else:
        main(args.bench)
    readme_summary()
