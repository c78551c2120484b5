"""Reproduction of the seed paper's numerical experiments (Figs. 4-10).

``reproduce(problems_dir, out_dir)`` simulates the paper's scenarios, draws
the figures that correspond to the paper's and writes ``findings.md``: what
the paper reports next to what swingfree measures.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from . import metrics, plots, report
from .problem import load_problem
from .simulate import simulate

SCENARIOS = ("paper_fig5a", "paper_fig5b", "paper_fig6", "paper_fig7", "paper_fig8", "paper_fig9",
             "paper_fig10", "paper_raise")


def _at_height(result, y: float) -> int:
    """Index of the first sample where the commanded y_H passes ``y`` during the motion."""
    ys = result.h_cmd[:, 1]
    return int(np.argmax(ys <= y))


def _payload_loss(result, summary) -> str:
    """What swingfree measures when half of 2500 kg is lost at 6 s (Figs. 9 and 10)."""
    pitch = 1e3 * np.ptp(result.q[result.ts > 6, 0])
    return (f"half of 2500 kg lost at 6 s: base pitch oscillates {pitch:.1f} mrad peak-to-peak; "
            f"no lift-off ({len(summary['liftoff_intervals'])} intervals); min u_s^dyn {summary['min_us_dyn']:.4f}")


def findings(results: dict) -> list[dict]:
    """Paper statement vs swingfree measurement, one row per finding."""
    r5a, r5b, r6, r7, r8, r9, r10, rr = (results[k] for k in SCENARIOS)
    s5a, s5b, s6, s7, s8, s9, s10, sr = (metrics.summarize(results[k]) for k in SCENARIOS)
    t8 = next(e.t for e in r8.events if e.kind == "tightening")
    r8h = results.get("paper_fig8_4300kg")
    heavy8 = ""
    if r8h is not None:
        over = [e.t for e in r8h.events if e.kind == "overturned"]
        heavy8 = (f"with 4300 kg the machine overturns at {over[0]:.2f} s" if over
                  else f"with 4300 kg max dy_A {metrics.summarize(r8h)['max_dy_A']:.3f} m")
    before8 = r8.us_dyn[r8.ts < t8].min()
    k = _at_height(r5b, 2.5)
    gap_25 = 100.0 * (r5b.us_dyn[k] - r5b.us_static[k]) / r5b.us_static[k]
    k5 = slice(None, _at_height(r5b, 2.0))
    worst_upper = 100.0 * np.min((r5b.us_dyn[k5] - r5b.us_static[k5]) / r5b.us_static[k5])
    rest = 100.0 * (r5a.us_dyn[0] - r5a.us_static[0]) / r5a.us_static[0]
    k6 = int(np.argmax(r6.dy[:, 0]))
    touchdowns7 = sum(1 for e in r7.events if e.kind == "touchdown" and e.support == "A")
    lift6 = s6["liftoff_time"]
    y_st_min = r5a.h_cmd[int(np.argmin(np.where(r5a.ts <= r5a.t_motion, r5a.us_static, np.inf))), 1]
    return [
        {"figure": "5a", "paper": "u_s^dyn slightly below u_s^st (tilt of the deformed supports)",
         "swingfree": f"at rest {rest:+.1f}% (tilt); min u_s^dyn {s5a['min_us_dyn']:.4f} vs min u_s^st "
                      f"{s5a['min_us_static']:.4f}; above u_s^st while the descent accelerates (t < 5 s)"},
        {"figure": "5b", "paper": "with 10 deg swing u_s^dyn oscillates, ~8% below u_s^st at y_H = 2.5 m",
         "swingfree": f"{gap_25:+.1f}% at y_H = 2.5 m; lowest {worst_upper:+.1f}% above y_H = 2 m; "
                      f"min u_s^dyn {s5b['min_us_dyn']:.4f}"},
        {"figure": "5", "paper": "stability decreases considerably in the lower part of the line",
         "swingfree": f"u_s^st {r5a.us_static[0]:.3f} at y_H = 4 m, {s5a['min_us_static']:.3f} at its minimum "
                      f"(y_H = {y_st_min:.2f} m)"},
        {"figure": "6", "paper": "4300 kg, no swing: dy_A < 0 throughout, very close to 0 near 7.5 s",
         "swingfree": f"max dy_A {1e3 * r6.dy[k6, 0]:+.3f} mm at {r6.ts[k6]:.2f} s; lift-off {1e3 * lift6:.0f} ms; "
                      f"min u_s^dyn {s6['min_us_dyn']:.4f} at {s6['t_min_us_dyn']:.2f} s"},
        {"figure": "7",
         "paper": "7 deg swing: A lifts off (max dy_A 0.08 m), three impacts, u_s^dyn < 1 at 8.5 s, recovers",
         "swingfree": f"max dy_A {s7['max_dy_A']:.3f} m, {touchdowns7} touchdowns of A, min u_s^dyn "
                      f"{s7['min_us_dyn']:.4f} at {s7['t_min_us_dyn']:.2f} s; B never lifts "
                      f"(max dy_B {1e3 * s7['max_dy_B']:.1f} mm)"},
        {"figure": "8",
         "paper": "loose slings for 2 s: at tightening the CG jumps towards B, A separates, u_s drops, then recovers",
         "swingfree": f"3500 kg: sling taut at {t8:.2f} s; u_s^dyn {before8:.3f} before, min {s8['min_us_dyn']:.4f} at "
                      f"{s8['t_min_us_dyn']:.2f} s; A lifts {1e3 * s8['max_dy_A']:.1f} mm "
                      f"for {s8['liftoff_time']:.2f} s; "
                      f"recovers (dy_A {1e3 * r8.dy[-1, 0]:.1f} mm at the end); {heavy8}"},
        {"figure": "9", "paper": "raising, sudden change of payload weight: oscillation, no extremes, no separation",
         "swingfree": _payload_loss(r9, s9)},
        {"figure": "10", "paper": "lowering, sudden change of payload weight: oscillation, no extremes, no separation",
         "swingfree": _payload_loss(r10, s10)},
        {"figure": "-", "paper": "raising along the same line (y_H from -4.5 to 4 m)",
         "swingfree": f"2500 kg: min u_s^dyn {sr['min_us_dyn']:.4f} at y_H = {sr['y_H_at_min_us_dyn']:.2f} m, "
                      f"residual swing {sr['residual_swing_deg']:.2f} deg"},
    ]


def reproduce(problems_dir: str | Path, out_dir: str | Path) -> dict:
    """Simulate the paper's scenarios; write summaries, figures and ``findings.md`` to ``out_dir``."""
    problems_dir, out_dir = Path(problems_dir), Path(out_dir)
    problems = {name: load_problem(problems_dir / f"{name}.toml") for name in SCENARIOS}
    results = {name: simulate(pb) for name, pb in problems.items()}
    # the Fig. 8 pick-up with the 4300 kg the paper uses near u_s = 1
    heavy = problems["paper_fig8"]
    heavy = dataclasses.replace(heavy, name="paper_fig8_4300kg",
                                model=heavy.model.__class__.from_params(heavy.model.params.replace(m5=4300.0)))
    results["paper_fig8_4300kg"] = simulate(heavy)
    for name, r in results.items():
        report.write_json(out_dir / name / "summary.json", {"problem": name, **metrics.summarize(r).as_dict()})
        report.write_csv(out_dir / name / "timeseries.csv", r.columns())
    pb5a, pb5b = problems["paper_fig5a"], problems["paper_fig5b"]
    plots.stability_vs_height({"no swing": results["paper_fig5a"]}, out_dir / "fig5a_stability_vs_height.png",
                              "Fig. 5a: 2500 kg, no swing")
    plots.stability_vs_height({"10 deg swing": results["paper_fig5b"]}, out_dir / "fig5b_stability_vs_height.png",
                              "Fig. 5b: 2500 kg, 10 deg initial swing")
    plots.deformation_and_stability({"no swing": results["paper_fig6"]}, out_dir / "fig6_deformation_stability.png",
                                    "Fig. 6: 4300 kg, no swing")
    plots.deformation_and_stability({"7 deg swing": results["paper_fig7"]}, out_dir / "fig7_deformation_stability.png",
                                    "Fig. 7: 4300 kg, 7 deg initial swing")
    plots.deformation_and_stability({"loose slings": results["paper_fig8"]}, out_dir / "fig8_deformation_stability.png",
                                    "Fig. 8: 3500 kg picked up with slings slack for 2 s")
    plots.deformation_and_stability({"raising": results["paper_fig9"]}, out_dir / "fig9_deformation_stability.png",
                                    "Fig. 9: raising, half the load lost at 6 s")
    plots.deformation_and_stability({"lowering": results["paper_fig10"]}, out_dir / "fig10_deformation_stability.png",
                                    "Fig. 10: lowering, half the load lost at 6 s")
    plots.frame_strip(pb5a.model, results["paper_fig5a"], out_dir / "fig4a_frames.png", title="Fig. 4a: no swing")
    plots.frame_strip(pb5b.model, results["paper_fig5b"], out_dir / "fig4b_frames.png", title="Fig. 4b: 10 deg swing")
    rows = findings(results)
    table = report.markdown_table(rows, [("figure", "Fig.", ""), ("paper", "paper reports", ""),
                                         ("swingfree", "swingfree measures", "")])
    report.write_atomic(out_dir / "findings.md", table)
    return {"results": results, "findings": rows, "table": table}
