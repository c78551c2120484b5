"""Benchmark: the whole ``swingfree plan problems/paper_fig5b.toml --mode line`` process, before and after.

Side by side in one run: the code of a base commit (``git archive`` into a temporary folder) and of this
work tree, each as a fresh ``python3 -m swingfree plan ...`` process with the caches warm (one untimed
run of each first), alternately, ``--repeat`` times; wall time and the child's CPU time (user + sys).
The base is the session's start (f6f1dc0: no library of solved plans); this tree is timed without and with ``--plots``.
Writes results/bench/plan_process.json.
Usage: python scripts/bench_plan_process.py [--base f6f1dc0] [--repeat 5]
"""

import argparse
import os
import resource
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]
ARGS = ["plan", "problems/paper_fig5b.toml", "--mode", "line"]


def one(tree: Path, out: Path, extra=()) -> tuple:
    """(wall [s], CPU [s]) of one plan process run in ``tree``."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    t = time.perf_counter()
    subprocess.run([sys.executable, "-m", "swingfree", *ARGS, "--out", str(out), *extra], cwd=tree, check=True,
                   stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    wall = time.perf_counter() - t
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    return wall, (after.ru_utime - before.ru_utime) + (after.ru_stime - before.ru_stime)


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--base", default="f6f1dc0")
    ap.add_argument("--repeat", type=int, default=5)
    a = ap.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = Path(tmp) / "base"
        base.mkdir()
        archive = subprocess.run(["git", "archive", a.base], cwd=ROOT, check=True, capture_output=True).stdout
        subprocess.run(["tar", "-x", "-C", str(base)], input=archive, check=True)
        runs = {"base": (base, ()), "this": (ROOT, ()), "this_with_plots": (ROOT, ("--plots",))}
        for tree, extra in runs.values():  # warm the caches (derivative libraries, integrators)
            one(tree, Path(tmp) / "warm", extra)
        times = {k: [] for k in runs}
        for i in range(a.repeat):
            for k, (tree, extra) in runs.items():
                times[k].append(one(tree, Path(tmp) / f"{k}{i}", extra))
    out = {"command": "python3 -m swingfree " + " ".join(ARGS) + " --out DIR", "base_commit": a.base,
           "repeat": a.repeat, "cpus": os.cpu_count(), "load_avg_1min": os.getloadavg()[0]}
    for k, v in times.items():
        out[k] = {"wall_s_median": statistics.median(w for w, _ in v),
                  "cpu_s_median": statistics.median(c for _, c in v),
                  "wall_s": [w for w, _ in v], "cpu_s": [c for _, c in v]}
        print(f"{k:16s} wall {out[k]['wall_s_median']:.2f} s, CPU {out[k]['cpu_s_median']:.2f} s (medians)")
    write_json(ROOT / "results" / "bench" / "plan_process.json", out)


if __name__ == "__main__":
    main()
