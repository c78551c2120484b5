"""The slewing machine's measured numbers (docs/slewing.md): the paper's figures without slew against the planar
simulator, the over-side static u_s of the paper's machine, and 90 deg slewing lifts (2.5 t and 4.3 t).

Usage: python scripts/slewing_study.py  (about 15 s; prints, writes nothing)
       python scripts/slewing_study.py --plan  (the planning study: the cells at rest, the plan of
       problems/slewing_plan.toml against each joint's quintic and the arm + slew quintic; ~1 min with the
       planner's derivatives cached, ~15 min to compile them once)
"""

import math
import sys
import time
import tomllib
from pathlib import Path

import numpy as np

from swingfree import Excavator
from swingfree.kinematics import inverse_kinematics
from swingfree.problem import problem_from_dict
from swingfree.simulate import simulate
from swingfree.slewing.model import SlewingExcavator
from swingfree.slewing.simulate import simulate_problem

ROOT = Path(__file__).resolve().parents[1]


def data(name: str) -> dict:
    return tomllib.loads((ROOT / "problems" / f"{name}.toml").read_text())


def reduction(n: int = 1000) -> None:
    """Largest relative deviations from the planar model at n random reduced states (as tests/conftest.py draws)."""
    planar, m = Excavator.paper(), SlewingExcavator.paper()
    rng = np.random.default_rng(20)
    q6 = np.column_stack([rng.uniform(-0.05, 0.05, n), rng.uniform(0.2, 1.3, n), rng.uniform(-2.6, -0.6, n),
                          rng.uniform(2.0, 4.5, n), rng.uniform(-1.0, 1.0, n), rng.uniform(-0.05, 0.02, n)]).T
    qd6, qdd6 = rng.normal(0.0, 0.3, (6, n)), rng.normal(0.0, 1.0, (6, n))
    q9, qd9, qdd9 = (np.vstack([a, np.zeros((3, n))]) for a in (q6, qd6, qdd6))
    sp = np.tile(planar.scenario_values[:, None], n)

    def both(name, args6, args9, k=0):
        a = np.asarray(planar.parametric[name].map(n)(*args6, sp)[k] if k is not None else
                       planar.parametric[name].map(n)(*args6, sp))
        b = np.asarray(m.functions[name].map(n)(*args9)[k] if k is not None else m.functions[name].map(n)(*args9))
        return a, b

    m6, m9 = both("mass_matrix", (q6,), (q9,), None)
    m6, m9 = m6.reshape(6, n, 6), m9.reshape(9, n, 9)
    h6, h9 = both("bias", (q6, qd6), (q9, qd9), None)
    f6, f9 = both("support_forces", (q6, qd6), (q9, qd9))
    u6, _ = both("stability", (q6, qd6, qdd6), (q9, qd9, qdd9))
    u9 = np.asarray(m.functions["stability"].map(n)(q9, qd9, qdd9)[1])[0]
    fin = np.isfinite(u6.ravel())
    dev_m = np.abs(m9[:6, :, :6] - m6).max() / np.abs(m6).max()
    dev_h = np.abs(h9[:6] - h6).max() / np.abs(h6).max()
    dev_f = np.abs(f9 - 0.5 * f6[[1, 1, 0, 0]]).max() / np.abs(f6).max()
    dev_u = np.max(np.abs(u9[fin] - u6.ravel()[fin]) / u6.ravel()[fin])
    print(f"reduction at {n} states (largest deviation / largest entry): M {dev_m:.1e}, V + G {dev_h:.1e}, "
          f"tyre forces {dev_f:.1e}, u_s (relative) {dev_u:.1e}")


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


def cells_at_rest() -> None:
    """Why problems/slewing_plan.toml: u_s at rest (equilibrium on the tyres) and the tyre forces, slewed 90 deg."""
    print("at rest slewed 90 deg (phi = 180 deg): u_s^st level, u_s at equilibrium, tyre forces BL BR AR AL [kN]:")
    for mass in (2500.0, 2000.0):
        m = SlewingExcavator.paper(planar=Excavator.paper(m5=mass).params)
        for x_h, y_h in ((5.0, 0.0), (5.0, 2.0), (4.0, 0.0), (4.0, 2.0)):
            qa = np.r_[inverse_kinematics(m.params.planar, x_h, y_h, math.pi), math.pi / 2]
            q = m.equilibrium(qa)
            f = m.support_forces(q, np.zeros(9), unilateral=False) / 1e3
            print(f"  {mass:.0f} kg at ({x_h}, {y_h}) m: {m.static_stability(qa):.3f}, "
                  f"{m.stability(q, np.zeros(9), np.zeros(9)):.3f}, " + " ".join(f"{v:+.1f}" for v in f)
                  + ("  (a tyre in tension: it lifts)" if f.max() > 0 else ""))


def plan_study() -> None:
    from swingfree.problem import load_problem

    for name in ("slewing_plan", "slewing_plan_5m"):
        plan_one(load_problem(ROOT / "problems" / f"{name}.toml"))


def plan_one(problem) -> None:
    from swingfree.slewing.plan import ResimSummary, baseline_motion, plan_slewing
    from swingfree.slewing.simulate import simulate_slewing, slewing_model

    t = time.perf_counter()
    plan = plan_slewing(problem)
    wall = time.perf_counter() - t
    print(f"plan {problem.name}: {plan.status.value} ({plan.message}); {plan.iterations} iterations, "
          f"solve {plan.solve_time:.2f} s, build {plan.build_time:.1f} s, {wall:.1f} s in all; z {plan.z:.5f}, "
          f"ceiling {plan.ceiling:.5f}, predicted min u_s {plan.predicted_min_us:.5f}")
    m = slewing_model(problem)
    runs = {"plan (OCP, N = 40)": plan.resim_summary,
            "each joint's quintic": ResimSummary.of(simulate_slewing(m, baseline_motion(problem), 11.0, x0=plan.x0)),
            "arm quintic (H vertical) + slew quintic": ResimSummary.of(simulate_problem(problem))}
    for shaper in ("ZV", "ZVD", "EI"):
        runs[f"each joint's quintic, {shaper}-shaped"] = ResimSummary.of(
            simulate_slewing(m, baseline_motion(problem, shaper), 11.0, x0=plan.x0))
    for name, s in runs.items():
        print(f"  {name}: min u_s^dyn {s.min_us_dyn:.5f} ({100 * (s.min_us_dyn / plan.ceiling - 1):+.3f} % of the "
              f"ceiling) at {s.t_min_us:.2f} s over {s.critical_edge}, residual swing {s.residual_swing_deg:.5f} deg, "
              f"max swing {s.max_swing_deg:.2f} deg, max roll {s.max_roll_deg:.2f} deg, lift-offs {list(s.liftoffs)}")


if __name__ == "__main__":
    if "--plan" in sys.argv:
        cells_at_rest()
        plan_study()
        sys.exit(0)
    reduction()
    figures()
    over_side()
    slew_lifts()
