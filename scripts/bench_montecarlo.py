"""Benchmark: the Monte Carlo study (#19's target: the README's study, 100 machines, every planner and the closed
loop, in <= 3 min on 2 workers), in three parts, in one run.

1. ``open_loop``: the open-loop runs (every planner's motion on ``--samples`` drawn machines) serially in this
   process planner by planner (the order before #19: with more than 32 machines every run rebuilt its drawn
   machine's model) and machine by machine (``montecarlo.study``'s order now), and on a 2-worker
   ``LocalCluster`` with the study's costs (the cluster's start-up inside the wall time, as a user waits).
2. ``closed_loop``: ``--closed`` closed-loop samples per controller (python, generated) serially in this
   process, each with the controller built afresh (the plan solved again, the generated Function built) and
   from the worker's cache (``montecarlo.fresh_controller``): CPU and wall time per sample, and whether the rows
   are the same.
3. ``study``: the README's whole command, ``python3 -m swingfree robustness problems/robustness_fig5b.toml
   --samples 100 --workers 2 --controller generated --out TMP``, as a user runs it (imports, planning, cluster,
   files); ``--python-study`` also times it with ``--controller python`` (about 6 min on an idle machine).

The machine may be shared: every part records its CPU time (this process, and for the command its whole process
tree) and the 1-minute load average before and after. Writes results/bench/montecarlo.json.
Usage: python3 scripts/bench_montecarlo.py [--samples 40] [--closed 3] [--study-samples 100] [--python-study]
"""

import argparse
import os
import resource
import subprocess
import sys
import tempfile
import time
from pathlib import Path

from swingfree import montecarlo, sweep
from swingfree.plan.registry import run_all
from swingfree.problem import load_problem
from swingfree.report import write_json

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "robustness_fig5b.toml"


def timed_sample(*args) -> tuple:
    """``montecarlo.run_sample`` with its CPU time [s] and worker process id (dask pickles it by value)."""
    c = time.process_time()
    row = montecarlo.run_sample(*args)
    return row, time.process_time() - c, os.getpid()


def _clock() -> tuple:
    return os.getloadavg()[0], time.process_time(), time.perf_counter()


def _since(start: tuple) -> dict:
    load0, c0, t0 = start
    return {"wall_s": time.perf_counter() - t0, "cpu_s_this_process": time.process_time() - c0,
            "load_avg_1min_before": load0, "load_avg_1min_after": os.getloadavg()[0]}


def open_loop(problem, samples: int) -> dict:
    t = time.perf_counter()
    specs = {o.planner: montecarlo.motion_spec(o) for o in run_all(problem, None) if o.success}
    out = {"samples": samples, "planners": sorted(specs), "planning_wall_s": time.perf_counter() - t}
    drawn = montecarlo.draws(problem, samples)
    by_planner = [(problem.source, specs[name], values) for name in specs for values in drawn]
    by_machine = [(problem.source, specs[name], values) for values in drawn for name in specs]
    out["tasks"] = len(by_machine)
    results = {}
    costs = [montecarlo.TASK_COST["open"]] * len(by_machine)
    for label, tasks, settings, cost in (
            ("serial_by_planner", by_planner, sweep.SweepSettings(workers=1, progress=False), None),
            ("serial", by_machine, sweep.SweepSettings(workers=1, progress=False), None),
            ("2_workers_batched", by_machine, sweep.SweepSettings(workers=2, progress=False), costs)):
        start = _clock()
        timed = sweep.run(timed_sample, tasks, settings, costs=cost)
        rows = {(id(a[1]), a[2]["mass"]): r for a, (r, _, _) in zip(tasks, timed)}
        results[label] = [rows[(id(a[1]), a[2]["mass"])] for a in by_planner]
        per_worker: dict = {}
        for _, cpu, pid in timed:
            per_worker[str(pid)] = per_worker.get(str(pid), 0.0) + cpu
        out[label] = {**_since(start), "task_cpu_s_per_worker": per_worker}
        print(label, out[label], flush=True)
    out["same_numbers"] = all(results[k] == results["serial"] for k in results)
    out["2_workers_batched"]["speedup"] = out["serial"]["wall_s"] / out["2_workers_batched"]["wall_s"]
    out["2_workers_batched"]["cpu_bound_speedup"] = (sum(out["serial"]["task_cpu_s_per_worker"].values())
                                                     / max(out["2_workers_batched"]["task_cpu_s_per_worker"].values()))
    return out


def closed_loop(problem, n: int) -> dict:
    drawn = montecarlo.draws(problem, n)
    seeds = sweep.task_seeds(problem.uncertainty["seed"] + 1, n)
    out = {"samples": n}
    for controller in ("generated", "python"):
        montecarlo.fresh_controller(problem.source, controller)  # the worker's one-off build (not counted)
        part, rows = {}, {}
        for cached in (True, False):
            key = "cached" if cached else "afresh"
            cpu, wall, rows[key] = [], [], []
            for values, seed in zip(drawn, seeds):
                c, t = time.process_time(), time.perf_counter()
                rows[key].append(montecarlo.run_closed_loop_sample(problem.source, values, seed, controller,
                                                                   cached=cached))
                cpu.append(time.process_time() - c)
                wall.append(time.perf_counter() - t)
            part[key] = {"cpu_s_per_sample": sum(cpu) / n, "wall_s_per_sample": sum(wall) / n,
                         "cpu_s": cpu, "load_avg_1min_after": os.getloadavg()[0]}
        part["same_rows"] = rows["cached"] == rows["afresh"]
        part["rows"] = rows["cached"]
        part["study_cpu_s_estimate_100_on_2_workers"] = 100 * part["cached"]["cpu_s_per_sample"] / 2
        out[controller] = part
        print(controller, {k: v for k, v in part.items() if k != "rows"}, flush=True)
    return out


def study_command(controller: str, samples: int) -> dict:
    """The README's command in a new process; wall time, and the CPU of its whole process tree."""
    with tempfile.TemporaryDirectory() as tmp:
        cmd = [sys.executable, "-m", "swingfree", "robustness", str(PROBLEM.relative_to(ROOT)), "--samples",
               str(samples), "--workers", "2", "--controller", controller, "--out", str(Path(tmp) / "mc")]
        r0, load0, t0 = resource.getrusage(resource.RUSAGE_CHILDREN), os.getloadavg()[0], time.perf_counter()
        run = subprocess.run(cmd, cwd=ROOT, capture_output=True, text=True)
        wall = time.perf_counter() - t0
        r1 = resource.getrusage(resource.RUSAGE_CHILDREN)
        summary = (Path(tmp) / "mc" / "summary.md").read_text() if run.returncode == 0 else run.stderr[-2000:]
    out = {"command": " ".join(["python3", *cmd[1:-1], "DIR"]), "returncode": run.returncode, "wall_s": wall,
           "cpu_s_process_tree": (r1.ru_utime - r0.ru_utime) + (r1.ru_stime - r0.ru_stime),
           "load_avg_1min_before": load0, "load_avg_1min_after": os.getloadavg()[0], "summary_md": summary}
    print(controller, {k: v for k, v in out.items() if k != "summary_md"}, flush=True)
    return out


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--samples", type=int, default=40, help="drawn machines of the open-loop part")
    ap.add_argument("--closed", type=int, default=3, help="closed-loop samples per controller")
    ap.add_argument("--study-samples", type=int, default=100, help="machines of the whole command")
    ap.add_argument("--python-study", action="store_true", help="also time the command with --controller python")
    a = ap.parse_args()
    problem = load_problem(PROBLEM)
    out = {"problem": problem.name, "cpus": os.cpu_count(), "target": "the README's study in <= 180 s on 2 workers"}
    out["study"] = {"generated": study_command("generated", a.study_samples)}
    if a.python_study:
        out["study"]["python"] = study_command("python", a.study_samples)
    out["closed_loop"] = closed_loop(problem, a.closed)
    out["open_loop"] = open_loop(problem, a.samples)
    out["note"] = ("wall includes the local cluster's start-up (worker processes importing swingfree and loading the "
                   "cached compiled functions); the machine may be shared by other sessions: compare the CPU times")
    write_json(ROOT / "results" / "bench" / "montecarlo.json", out)
    print({k: v["wall_s"] for k, v in out["study"].items()})


if __name__ == "__main__":
    main()
