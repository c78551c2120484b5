"""The slewing machine's measured numbers (docs/slewing.md): the paper's figures without slew against the planar
simulator, the over-side static u_s of the paper's machine, and 90 deg slewing lifts (2.5 t and 4.3 t).

Usage: python scripts/slewing_study.py  (about 15 s; prints, writes nothing)
"""

import math
import time
import tomllib
from pathlib import Path

import numpy as np

from swingfree.kinematics import inverse_kinematics
from swingfree.problem import problem_from_dict
from swingfree.simulate import simulate
from swingfree.slewing.model import SlewingExcavator
from swingfree.slewing.simulate import simulate_problem

ROOT = Path(__file__).resolve().parents[1]


def data(name: str) -> dict:
    return tomllib.loads((ROOT / "problems" / f"{name}.toml").read_text())


def figures() -> None:
    print("paper figures, slewing machine (no slew) minus planar simulator:")
    for name in ("paper_fig5a", "paper_fig5b", "paper_fig6", "paper_fig7"):
        planar = simulate(problem_from_dict(data(name)))
        t = time.perf_counter()
        r = simulate_problem(problem_from_dict({**data(name), "machine": {"model": "slewing"}}))
        wall = time.perf_counter() - t
        print(f"  {name}: min u_s^dyn {r.us_dyn.min():.10f} (diff {r.us_dyn.min() - planar.us_dyn.min():+.2e}), "
              f"max dy_A {r.dy[:, 2:].max():.10f} m (diff {r.dy[:, 2:].max() - planar.dy[:, 0].max():+.2e} m), "
              f"{len(r.events)} tyre events, {wall:.2f} s")


def over_side() -> None:
    m = SlewingExcavator.paper()
    planar = m.params.planar
    print("static u_s^st of the paper's machine (2.5 t, phi = 180 deg), by slew angle [deg]:")
    for x_h, y_h in ((4.0, 0.0), (5.0, 0.0), (5.0, 2.0)):
        qa = inverse_kinematics(planar, x_h, y_h, math.pi)
        row = [m.static_stability(np.r_[qa, math.radians(a)]) for a in (0, 30, 60, 90, 180)]
        print(f"  x_H = {x_h}, y_H = {y_h}: " + ", ".join(f"{a}: {u:.3f}" for a, u in zip((0, 30, 60, 90, 180), row))
              + f"; over side / over front {row[3] / row[0]:.3f}")
    print("static tipping loads [kg] (u_s^st = 1 on the critical edge; rated = 75 %), phi = 180 deg:")
    for x_h, y_h in ((4.0, 0.0), (5.0, 0.0), (5.0, 2.0), (6.0, 0.0)):
        qa = inverse_kinematics(planar, x_h, y_h, math.pi)
        front, side, rear = (m.tipping_loads(np.r_[qa, math.radians(a)]).min() for a in (0.0, 90.0, 180.0))
        print(f"  x_H = {x_h}, y_H = {y_h}: over front {front:.0f}, over side {side:.0f}, over rear {rear:.0f}; "
              f"side / front {side / front:.3f}")


def slew_lifts() -> None:
    for mass in (2500.0, 4300.0):
        d = {**data("paper_fig5a"), "machine": {"model": "slewing"}}
        d["payload"] = {**d["payload"], "mass": mass}
        d["motion"] = dict(x_H=4.0, y_H_start=2.0, y_H_end=0.0, phi_deg=180.0, duration=8.0,
                           slew_deg_start=0.0, slew_deg_end=90.0)
        d["simulation"] = {"t_end": 10.0}
        t = time.perf_counter()
        r = simulate_problem(problem_from_dict(d))
        wall = time.perf_counter() - t
        i = int(np.argmin(r.us_dyn))
        after = r.ts > 8.0
        res = f"{math.degrees(r.swing[after].max()):.2f}" if after.any() else "-"
        print(f"90 deg slew, {mass:.0f} kg, H (4, 2 -> 0) m in 8 s: min u_s^dyn {r.us_dyn.min():.4f} at "
              f"{r.ts[i]:.2f} s (edge {r.critical_edge()}, slew {math.degrees(r.q[i, 7]):.1f} deg); max |psi| "
              f"{math.degrees(np.abs(r.q[:, 8]).max()):.2f} deg; spherical swing max "
              f"{math.degrees(r.swing.max()):.2f} deg, after the motion {res} deg; max |roll| "
              f"{math.degrees(np.abs(r.q[:, 6]).max()):.2f} deg; {wall:.2f} s")
        print("  events: " + ", ".join(f"{e.t:.3f} {e.support} {e.kind}" for e in r.events))


if __name__ == "__main__":
    figures()
    over_side()
    slew_lifts()
