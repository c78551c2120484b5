"""Benchmark: the control update, the generated controller (#19) against the Python one, in the same run.

For each closed-loop example (closed_loop_fig5b, closed_loop_heavy): one closed loop with each controller
(same problem, plan and noise seed); the wall time of every ``update``. Then the generated Function alone
on the recorded measurements (wall and the thread's CPU time of each call: what is left without the
scheduler's preemptions on a shared machine), and the exported C program's own update times
(``swingfree export-controller``, built with ``cc -O2``; skipped with --no-c).

Writes results/bench/control.json. Usage: python scripts/bench_control.py [--no-c]
"""

import argparse
import os
import re
import subprocess
import tempfile
import time
from pathlib import Path

import numpy as np

from swingfree.bench import machine
from swingfree.closedloop import make_controller, run_closed_loop, run_summary
from swingfree.control.export import Recorder, export_controller, measurement_rows
from swingfree.control.generated_controller import GeneratedController
from swingfree.problem import load_problem
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = ("closed_loop_fig5b", "closed_loop_heavy")


def stats(ms) -> dict:
    ms = np.asarray(ms, float)
    return {"n": int(ms.size), "median_ms": float(np.median(ms)), "p99_ms": float(np.percentile(ms, 99)),
            "max_ms": float(np.max(ms))}


def calls(gen, rows) -> dict:
    """The compiled Function alone on the recorded measurements: wall and thread CPU time of each call."""
    memory = gen.memory0.copy()
    walls, cpus = [], []
    for row in rows:
        c0, w0 = time.thread_time(), time.perf_counter()
        _, mem, _ = gen._update(float(row[0]), row[2:], memory)
        w1, c1 = time.perf_counter(), time.thread_time()
        memory = mem.copy()
        walls.append((w1 - w0) * 1e3)
        cpus.append((c1 - c0) * 1e3)
    return {"wall": stats(walls), "cpu": stats(cpus)}


def c_program(problem, gen) -> dict:
    """The exported C program's own update times (its printed line)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "export"
        export_controller(problem, out, controller=gen)
        subprocess.run([str(out / "build.sh")], check=True, capture_output=True, env={**os.environ, "CFLAGS": "-O2"})
        run = subprocess.run(["./run_controller", "measurements.csv", "commands.csv"], cwd=out, check=True,
                             capture_output=True, text=True)
    m = re.search(r"median ([\d.]+) ms, p99 ([\d.]+) ms, max ([\d.]+) ms", run.stdout)
    return {"printed": run.stdout.strip(), "median_ms": float(m[1]), "p99_ms": float(m[2]), "max_ms": float(m[3])}


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--no-c", action="store_true", help="skip the exported C program")
    args = ap.parse_args()
    out = {**machine(), "load_before": os.getloadavg(), "problems": {}}
    for name in PROBLEMS:
        problem = load_problem(ROOT / "problems" / f"{name}.toml")
        base = make_controller(problem)
        gen = GeneratedController(base, problem.closed_loop.sensors.delay)  # compiled (cached) before timing
        rec = Recorder(gen)
        r_gen = run_closed_loop(problem, controller=rec)
        r_py = run_closed_loop(problem, controller=base)
        entry = {}
        for which, run in (("generated", r_gen), ("python", r_py)):
            s = run_summary(run)
            entry[which] = {"update": stats(run.update_s * 1e3), "overruns": int(run.overruns),
                            **{k: s[k] for k in ("status", "residual_swing_deg", "min_us_dyn")}}
        entry["generated_function"] = calls(gen, measurement_rows(rec.measurements))
        if not args.no_c:
            entry["c_program"] = c_program(problem, GeneratedController(make_controller(problem),
                                                                        problem.closed_loop.sensors.delay))
        out["problems"][name] = entry
        g, p, f = entry["generated"]["update"], entry["python"]["update"], entry["generated_function"]
        print(f"{name}: generated update median {g['median_ms']:.3f} ms, p99 {g['p99_ms']:.3f} ms, max "
              f"{g['max_ms']:.2f} ms ({entry['generated']['overruns']} overruns); python median "
              f"{p['median_ms']:.1f} ms, p99 {p['p99_ms']:.1f} ms, max {p['max_ms']:.1f} ms "
              f"({entry['python']['overruns']} overruns); the Function alone: wall median "
              f"{f['wall']['median_ms']:.3f} / p99 {f['wall']['p99_ms']:.3f} ms, CPU median "
              f"{f['cpu']['median_ms']:.3f} / p99 {f['cpu']['p99_ms']:.3f} ms", flush=True)
        if "c_program" in entry:
            print(f"  {entry['c_program']['printed']}", flush=True)
    out["load_after"] = os.getloadavg()
    write_json(ROOT / "results" / "bench" / "control.json", out)


if __name__ == "__main__":
    main()
