"""How much the paper scenarios' summaries move with the integrator: the tolerances of tests/test_cvodes.py.

For every scenario of results/paper/ it re-runs the DOP853 simulator that wrote those
summaries at rtol 1e-8 / atol 1e-9 and 1e-10 / 1e-11 (instead of 1e-9 / 1e-10), and the
default CVODES simulator, and prints the largest change of each summary number.
Usage: PYTHONPATH=. python3 scripts/summary_sensitivity.py
"""

import dataclasses
import json
import math
from pathlib import Path

from swingfree import load_problem, metrics, simulate
from swingfree.paper import SCENARIOS
from swingfree.problem import problem_from_dict

ROOT = Path(__file__).resolve().parents[1]
KEYS = ("min_us_dyn", "t_min_us_dyn", "max_dy_A", "residual_swing_deg")


def problems():
    """Scenario name -> Problem, including the 4300 kg pick-up that reproduce_paper adds."""
    out = {name: load_problem(ROOT / "problems" / f"{name}.toml") for name in SCENARIOS}
    import tomllib
    data = tomllib.loads((ROOT / "problems" / "paper_fig8.toml").read_text())
    data["payload"]["mass"] = 4300.0
    out["paper_fig8_4300kg"] = problem_from_dict(data)
    return out


def _diff(value, ref) -> float:
    """|value - ref|; a NaN (null in JSON: the run ended before the motion did) must stay NaN."""
    if ref is None or math.isnan(value):
        return 0.0 if ref is None and math.isnan(value) else math.inf
    return abs(value - ref)


def changes(summary: dict, ref: dict) -> dict:
    d = {k: _diff(summary[k], ref[k]) for k in KEYS}
    starts = [(iv["start"], iv["end"]) for iv in summary["liftoff_intervals"]]
    ref_starts = [(iv["start"], iv["end"]) for iv in ref["liftoff_intervals"]]
    d["liftoff_times"] = max([max(abs(a - c), abs(b - e)) for (a, b), (c, e) in zip(starts, ref_starts)], default=0.0)
    d["same_counts"] = len(starts) == len(ref_starts) and len(summary["events"]) == len(ref["events"])
    return d


if __name__ == "__main__":
    runs = {"DOP853 rtol 1e-8": dict(method="DOP853", rtol=1e-8, atol=1e-9),
            "DOP853 rtol 1e-10": dict(method="DOP853", rtol=1e-10, atol=1e-11), "cvodes (default)": {}}
    worst = {label: {} for label in runs}
    for name, pb in problems().items():
        ref = json.loads((ROOT / "results" / "paper" / name / "summary.json").read_text())
        for label, change in runs.items():
            d = changes(metrics.summarize(simulate(pb, settings=dataclasses.replace(pb.simulation, **change))), ref)
            print(f"{name:18s} {label:18s} " + " ".join(f"{k}={v:.2g}" for k, v in d.items()))
            for k, v in d.items():
                worst[label][k] = v if k == "same_counts" and not v else max(worst[label].get(k, 0.0), v)
    for label, w in worst.items():
        print(f"worst {label}: {w}")
