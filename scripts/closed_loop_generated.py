"""The generated controller (#19) against the Python one on the same closed-loop runs, side by side.

Runs: the closed-loop examples (closed_loop_fig5b, closed_loop_heavy), Fig. 7 (paper_fig7, its default
bench) and the 16 corners of ``closed_loop_sweep.py --bench real`` (payload and sling +-15 %, tyres +-30 %,
damping -50 %, 0.2 s servos told 0.15 s, elastic sling, +-300 N gusts, noisy biased sensors, 50 ms delay).
Each run: the same problem, plan and sensor seed for every controller: the generated one (the default: the
plan's linearisation on the told machine baked as data, the estimate to first order), the same with its window's
model relinearised every update about the rollout from the estimate on the estimated machine (an RTI step,
``GeneratedSettings(rollout=True)``) and the Python one.

``--factors``: instead, one mismatch at a time on Fig. 5b's real bench (the first corner's bench with the true
payload mass, sling, tyre stiffness or damping alone off the told one), to find which error the generated
controller does not meet (results/closed_loop/generated_factors.json and .md).

``--variant JSON``: instead, the generated controller alone with ``GeneratedSettings`` changed by the JSON object
(lists become tuples, e.g. '{"blocks": [1, 1, 1, 2, 2, 4, 4, 8], "exact_rest": false}': session 6's window) on the
real bench's feasible corners (their true ceiling holds u_min), one JSON line per corner on stdout, no files.

Writes results/closed_loop/generated.json and generated.md.
Usage: python scripts/closed_loop_generated.py [--quick | --factors | --variant JSON]   (--quick: the examples only)
"""

import argparse
import copy
import json
import time
import tomllib
from pathlib import Path

from closed_loop_sweep import BASES, ceiling, variants

from swingfree.closedloop import make_controller, run_closed_loop, run_summary
from swingfree.control.generated import GeneratedSettings
from swingfree.control.generated_controller import GeneratedController
from swingfree.problem import load_problem, problem_from_dict
from swingfree.report import markdown_table, write_atomic, write_json

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("status", "residual_swing_deg", "min_us_dyn", "update_ms_median", "update_ms_p99", "update_ms_max",
        "overruns", "qp_failures", "guarded")


def _row(label: str, corner: str, which: str, s: dict, wall: float) -> dict:
    e = s["estimates"]
    return {"run": label, "corner": corner, "controller": which, **{k: s[k] for k in KEYS},
            "sling_length": e["sling_length"], "mass": e["mass"], "lag": e["actuator_lag_s"], "run_s": wall}


def side_by_side(problem, label: str, corner: str = "") -> list:
    base = make_controller(problem)
    spec = problem.closed_loop
    delay = spec.sensors.delay if spec is not None else 0.0
    gen = GeneratedController(base, delay)  # the default: the plan's linearisation baked as data
    rti = GeneratedController(base, delay, GeneratedSettings(mpc=base.settings.mpc, rollout=True))
    rows = []
    for which, ctl in (("generated", gen), ("generated, RTI rollout", rti), ("python", base)):
        t = time.perf_counter()
        s = run_summary(run_closed_loop(problem, controller=ctl))
        rows.append(_row(label, corner, which, s, time.perf_counter() - t))
        print(f"{label} {corner} {which}: {s['status']}, residual {s['residual_swing_deg']:.4f} deg, min u_s "
              f"{s['min_us_dyn']:.4f}, update {s['update_ms_median']:.2f} / {s['update_ms_p99']:.2f} ms",
              flush=True)
    return rows


#: one mismatch at a time (relative payload mass, sling length, tyre stiffness; damping factor)
FACTORS = ((0, 0, 0, 1), (0.15, 0, 0, 1), (-0.15, 0, 0, 1), (0, 0.15, 0, 1), (0, -0.15, 0, 1), (0, 0, -0.3, 1),
           (0, 0, 0.3, 1), (0, 0, 0, 0.5))


def factor_rows(base: str = "closed_loop_fig5b") -> list:
    """``side_by_side`` on the real bench with one of the plant's parameters off the told one (``FACTORS``)."""
    data = tomllib.loads((ROOT / "problems" / f"{base}.toml").read_text())
    bench = next(iter(variants(data, "real")))[1]
    told = (data["payload"]["mass"], data["payload"]["sling_length"], data["supports"]["stiffness"],
            data["supports"]["damping"])
    rows = []
    for dm, dl, dk, db in FACTORS:
        d = copy.deepcopy(bench)
        d["plant"].update(mass=told[0] * (1 + dm), sling_length=told[1] * (1 + dl), stiffness=told[2] * (1 + dk),
                          damping=told[3] * db)
        label = f"m{dm:+.0%} L{dl:+.0%} k{dk:+.0%} b x{db:g}"
        rows += side_by_side(problem_from_dict(d, source=f"{base} {label}"), base, label)
    return rows


def variant_rows(changes: dict) -> list:
    """The generated controller with ``GeneratedSettings`` changed by ``changes`` on the feasible real corners."""
    rows = []
    for base in BASES:
        data = tomllib.loads((ROOT / "problems" / f"{base}.toml").read_text())
        for (dm, dl, dk), d in variants(data, "real"):
            problem = problem_from_dict(d, source=f"{base} {dm} {dl} {dk}")
            if ceiling(problem) < problem.plan.u_min:
                continue
            ctl = make_controller(problem)
            gs = GeneratedSettings(mpc=ctl.settings.mpc, **changes)
            gen = GeneratedController(ctl, problem.closed_loop.sensors.delay, gs)
            t = time.perf_counter()
            s = run_summary(run_closed_loop(problem, controller=gen))
            row = _row(base, f"m{dm:+.0%} L{dl:+.0%} k{dk:+.0%}", json.dumps(changes), s, time.perf_counter() - t)
            print(json.dumps(row), flush=True)
            rows.append(row)
    return rows


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the examples only")
    ap.add_argument("--factors", action="store_true", help="one mismatch at a time on Fig. 5b's real bench")
    ap.add_argument("--variant", metavar="JSON", help="GeneratedSettings changes: the feasible corners only, stdout")
    args = ap.parse_args()
    if args.variant is not None:
        changes = {k: tuple(v) if isinstance(v, list) else v for k, v in json.loads(args.variant).items()}
        variant_rows(changes)
        return
    rows = []
    if args.factors:
        rows = factor_rows()
    for name in () if args.factors else ("closed_loop_fig5b", "closed_loop_heavy", "paper_fig7"):
        rows += side_by_side(load_problem(ROOT / "problems" / f"{name}.toml"), name)
    if not (args.quick or args.factors):
        for base in BASES:
            data = tomllib.loads((ROOT / "problems" / f"{base}.toml").read_text())
            for (dm, dl, dk), d in variants(data, "real"):
                corner = f"m{dm:+.0%} L{dl:+.0%} k{dk:+.0%}"
                rows += side_by_side(problem_from_dict(d, source=f"{base} {corner}"), base, corner)
    out = ROOT / "results" / "closed_loop"
    stem = "generated_factors" if args.factors else "generated"
    write_json(out / f"{stem}.json", {"rows": rows})
    fmt = {"residual_swing_deg": ".4f", "min_us_dyn": ".4f", "update_ms_median": ".2f", "update_ms_p99": ".2f",
           "update_ms_max": ".2f", "sling_length": ".4f", "mass": ".0f", "lag": ".3f"}
    cols = [(c, c, fmt.get(c, "")) for c in ("run", "corner", "controller", *KEYS, "sling_length", "mass", "lag")]
    table = markdown_table(rows, cols)
    command = "python3 scripts/closed_loop_generated.py" + (" --factors" if args.factors else "")
    write_atomic(out / f"{stem}.md", "# The generated controller against the Python one (same runs)\n\n"
                 f"`{command}`\n\n" + table + "\n")
    print(json.dumps({"runs": len(rows)}))


if __name__ == "__main__":
    main()
