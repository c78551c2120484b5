"""Fig. 7 beyond the physics: the stability limiter on 10, 15, 20 and 25 % more payload than told (#17).

Each plant is problems/closed_loop_heavy.toml (told 4300 kg; the sling -10 % and elastic, tyres -30 %, the arm
a 0.2 s servo, a -300 N gust at 6 s, every sensor noisy, 50 ms of delay: #16's real bench) with its [plant] mass
changed, run with the limiter (the default controller) and without it (no limiter action, no floor in the guard,
soft tip rows in the MPC); and the Fig. 5b example with the limiter. Status: "aborted" =
stopped by the limiter, no lift-off, the payload at rest at the end (largest swing over the last second < 0.1 deg);
"unsafe" = a lift-off or u_s below 1; "plant failed" = the plant's integrator gave up. Writes
results/closed_loop/limiter.json and limiter.md.
Usage: python scripts/closed_loop_limiter.py
"""

import time
import tomllib
from pathlib import Path

import numpy as np

from swingfree.closedloop import make_controller, plant_model, run_closed_loop, summarize_run
from swingfree.control import ControllerSettings, MPCSettings
from swingfree.control.limiter import LimiterSettings
from swingfree.errors import SwingfreeError
from swingfree.problem import problem_from_dict
from swingfree.report import markdown_table, write_atomic, write_json

ROOT = Path(__file__).resolve().parents[1]
TOLD = 4300.0
WITHOUT = ControllerSettings(limiter=LimiterSettings(act=False, guard=False), mpc=MPCSettings(hard_tip=False))


def true_ceiling(problem) -> float:
    """u_s at rest in the end pose on the true machine."""
    plant = plant_model(problem)
    q = plant.equilibrium(plant.inverse_kinematics(problem.x_h, problem.y_end, problem.phi))
    return plant.stability(q, np.zeros(6), np.zeros(6))


def one(name: str, data: dict, extra: float | None, limiter: bool) -> dict:
    """One closed loop; its row."""
    d = {k: dict(v) if isinstance(v, dict) else v for k, v in data.items()}
    if extra is not None:
        d["plant"]["mass"] = TOLD * (1 + extra)
    problem = problem_from_dict(d, source=f"{name} variant")
    ctl = make_controller(problem, None if limiter else WITHOUT)
    row = {"lift": name, "payload": f"+{extra:.0%}" if extra is not None else "told", "limiter": limiter,
           "true_ceiling": true_ceiling(problem), "u_min": problem.plan.u_min}
    t = time.perf_counter()
    try:
        run = run_closed_loop(problem, ctl)
    except SwingfreeError as exc:
        row.update(status="plant failed", note=str(exc)[:90])
        run = None
    rep = ctl.limiter_report()
    row.update(first_warn_s=rep["first_warn_t"], first_stop_s=rep["first_stop_t"], warns=rep["warn_count"],
               reason=rep["reason"] if rep["aborted"] else "", wall_s=time.perf_counter() - t)
    lim = np.array([h["limiter_ms"] for h in ctl.history])
    row.update(limiter_ms_median=float(np.median(lim)), limiter_ms_p95=float(np.percentile(lim, 95)))
    if rep["manoeuvre"] is not None:
        row.update(hold_y=rep["manoeuvre"]["hold_pose"][1], manoeuvre_ms=rep["manoeuvre"]["plan_ms"])
    if run is None:
        return row
    r = run.result
    s = summarize_run(r, problem.t_f)
    last = r.ts > r.ts[-1] - 1.0
    end_swing = float(np.max(np.abs(np.degrees(r.swing[last]))))
    overturned = any(e.kind == "overturned" for e in r.events)
    unsafe = overturned or s["liftoff_time"] > 0 or s["min_us_dyn"] < 1.0
    status = "unsafe" if unsafe else ("aborted" if ctl.aborted and end_swing < 0.1 else
                                      ("ok" if not ctl.aborted else "stopped, swinging"))
    row.update(status=status, min_us=s["min_us_dyn"], t_min_us=s["t_min_us_dyn"], liftoff_s=s["liftoff_time"],
               max_dy_A=s["max_dy_A"], end_swing_deg=end_swing, end_us=float(r.us_dyn[-1]))
    return row


def main():
    rows = []
    heavy = tomllib.loads((ROOT / "problems" / "closed_loop_heavy.toml").read_text())
    fig5b = tomllib.loads((ROOT / "problems" / "closed_loop_fig5b.toml").read_text())
    rows.append(one("closed_loop_fig5b", fig5b, None, True))
    for extra in (0.10, 0.15, 0.20, 0.25):
        for limiter in (True, False):
            rows.append(one("closed_loop_heavy", heavy, extra, limiter))
            r = rows[-1]
            print(f"heavy +{extra:.0%} limiter={limiter}: {r['status']}, stop {r['first_stop_s']}, "
                  f"min u_s {r.get('min_us', float('nan')):.4f}, lift-off {r.get('liftoff_s', float('nan')):.2f} s, "
                  f"end swing {r.get('end_swing_deg', float('nan')):.4f} deg; {r['reason']}")
    write_json(ROOT / "results" / "closed_loop" / "limiter.json", rows)
    fmt = [("lift", "lift", ""), ("payload", "payload", ""), ("limiter", "limiter", ""),
           ("true_ceiling", "true ceiling", ".4f"), ("status", "status", ""), ("first_warn_s", "warn at [s]", ".2f"),
           ("first_stop_s", "stop at [s]", ".2f"), ("warns", "warned updates", ""), ("min_us", "min u_s^dyn", ".4f"),
           ("liftoff_s", "lift-off [s]", ".2f"), ("max_dy_A", "max dy_A [m]", ".4f"),
           ("end_swing_deg", "swing in the last s [deg]", ".4f"), ("end_us", "u_s at the end", ".4f"),
           ("hold_y", "hold y_H [m]", ".2f"), ("manoeuvre_ms", "manoeuvre planned in [ms]", ".1f"),
           ("limiter_ms_median", "limiter median [ms]", ".2f"), ("limiter_ms_p95", "limiter p95 [ms]", ".2f"),
           ("reason", "stop reason", ""), ("note", "note", "")]
    write_atomic(ROOT / "results" / "closed_loop" / "limiter.md", markdown_table(rows, fmt))


if __name__ == "__main__":
    main()
