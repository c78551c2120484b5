"""Build the plan library (``swingfree/data/plan_library.npz``): solved Fig. 5b-like line plans on a grid.

The grid: the line's abscissa x_H, the start and end heights of H and the payload mass,
around Fig. 5b (x_H 3.5-4.5 m, y_start 3.5-4.5 m, y_end -5.0 to -4.0 m, 1500-3000 kg: three values each;
nodes out of reach or without a plan stay empty),
everything else as
``problems/paper_fig5b.toml`` with the default ``PlannerSettings`` (N = 60). Each node is solved warm-started
from the nearest node solved before it (the library so far), or from the quintic when that fails; its primal
solution minus its own quintic guess and its multipliers are stored (see ``swingfree.plan.library``).
Rebuild after a change of the planner (its settings, the rows, the machine): a planner whose fingerprint
differs ignores the library, and ``tests/test_speed.py`` says so. Takes about 2 minutes.
Usage: python scripts/build_plan_library.py [--levels 3,3,3,3] [--out swingfree/data/plan_library.npz]
"""

import argparse
import dataclasses
import itertools
import time
from pathlib import Path

import numpy as np

from swingfree.errors import SwingfreeError
from swingfree.model import Excavator
from swingfree.plan import PlannerSettings, PlanRequest, planner_for
from swingfree.plan.library import AXES, LIBRARY_PATH, PlanLibrary, request_key
from swingfree.plan.verify import SOLVED
from swingfree.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
#: the box around Fig. 5b: (low, high) of x_H [m], y_start [m], y_end [m], payload mass [kg]
BOX = ((3.5, 4.5), (3.5, 4.5), (-5.0, -4.0), (1500.0, 3000.0))


def request_at(problem, coords):
    """The Fig. 5b problem moved to grid coordinates (x_H, y_start, y_end, mass): (PlanRequest, model)."""
    x_h, y0, y1, mass = coords
    model = Excavator.from_params(problem.model.params.replace(m5=float(mass)))
    moved = dataclasses.replace(problem, model=model, x_h=float(x_h), y_start=float(y0), y_end=float(y1))
    return PlanRequest.from_problem(moved, mode="line"), model


def solve_node(planner, req, model, start=None):
    """One raw NLP solve: (return status, iterations, w, lam_x, lam_g (all rows), quintic guess (nw,))."""
    x0, ceiling = planner.start_state(req, model), planner.ceiling(req, model)
    saved, planner.plan_library = planner.plan_library, start
    try:
        inputs = planner.nlp_inputs(req, model, x0, ceiling)
    finally:
        planner.plan_library = saved
    b, keep = inputs["b"], inputs["b"]["keep"]
    warm = {"lam_x0": inputs["lam_x0"], "lam_g0": inputs["lam_g0"][keep]} if "lam_x0" in inputs else {}
    solver = planner._solver_for(keep, warm=bool(warm))
    sol = solver(x0=inputs["w0"], lbx=b["lbx"], ubx=b["ubx"], lbg=b["lbg"][keep], ubg=b["ubg"][keep],
                 p=inputs["p"], **warm)
    stats = solver.stats()
    lam_g = np.zeros(keep.size)
    lam_g[keep] = np.asarray(sol["lam_g"]).ravel()
    return (stats["return_status"], stats["iter_count"], np.asarray(sol["x"]).ravel(),
            np.asarray(sol["lam_x"]).ravel(), lam_g, inputs["guess"])


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--levels", default="3,3,3,3", help="grid values per axis: x_H, y_start, y_end, mass")
    ap.add_argument("--out", type=Path, default=LIBRARY_PATH)
    a = ap.parse_args()
    problem = load_problem(ROOT / "problems" / "paper_fig5b.toml")
    planner = planner_for(problem.model, PlannerSettings())
    levels = [int(v) for v in a.levels.split(",")]
    axes = tuple(np.linspace(lo, hi, n) for (lo, hi), n in zip(BOX, levels))
    shape = tuple(ax.size for ax in axes)
    lay = planner.transcription.layout
    dw, lam_x = np.zeros((*shape, lay.nw)), np.zeros((*shape, lay.nw))
    lam_g = np.zeros((*shape, lay.row_kind.size))
    context = request_key(*request_at(problem, [ax[0] for ax in axes]))[1]
    valid = np.zeros(shape, dtype=bool)
    done = []
    t_all = time.perf_counter()
    for index in itertools.product(*(range(n) for n in shape)):
        coords = [float(ax[i]) for ax, i in zip(axes, index)]
        try:
            req, model = request_at(problem, coords)
            for pose in (req.start_pose, req.end_pose):
                model.inverse_kinematics(*pose)
        except SwingfreeError as exc:  # outside the machine's reach: the node stays empty
            print(f"{index} {np.round(coords, 3).tolist()}: no plan ({exc})")
            continue
        status, t = None, time.perf_counter()
        if done:  # warm from the nearest solved node: a library holding that node alone
            near = min(done, key=lambda j: sum(abs(p - q) for p, q in zip(j, index)))
            one = PlanLibrary(tuple(np.array([ax[i], ax[i] + 1.0]) for ax, i in zip(axes, index)),
                              *(np.broadcast_to(arr[near], (2,) * len(AXES) + arr.shape[-1:])
                                for arr in (dw, lam_x, lam_g)), context, planner.library_key,
                              np.ones((2,) * len(AXES), dtype=bool))
            status, iters, w, lx, lg, guess = solve_node(planner, req, model, start=one)
            how = f"warm from {near}"
        if status not in SOLVED:
            status, iters, w, lx, lg, guess = solve_node(planner, req, model)
            how = "cold"
        if status not in SOLVED:  # the node stays empty: its cells interpolate over their other corners
            print(f"{index} {np.round(coords, 3).tolist()}: no plan ({status}, {how})", flush=True)
            continue
        dw[index], lam_x[index], lam_g[index], valid[index] = w - guess, lx, lg, True
        done.append(index)
        print(f"{index} {np.round(coords, 3).tolist()}: {status}, {iters} iterations ({how}), "
              f"{time.perf_counter() - t:.2f} s", flush=True)
    lib = PlanLibrary(axes, dw, lam_x, lam_g, context, planner.library_key, valid)
    path = lib.save(a.out)
    print(f"{len(done)} of {valid.size} nodes in {time.perf_counter() - t_all:.0f} s -> {path} "
          f"({path.stat().st_size / 1e6:.2f} MB)")


if __name__ == "__main__":
    main()
