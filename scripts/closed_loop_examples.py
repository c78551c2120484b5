"""The two closed-loop example lifts (problems/closed_loop_fig5b.toml, closed_loop_heavy.toml): every output
into results/closed_loop/<name>/ and their tables into the README.
Usage: python scripts/closed_loop_examples.py
"""

from pathlib import Path

from swingfree.loopstudy import closed_loop_study
from swingfree.problem import load_problem
from swingfree.report import update_readme

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = {
    "closed_loop_fig5b": "the sling 10 % longer and elastic, the arm a 0.2 s servo (told 0.15 s), a 300 N gust "
                         "for 1.5 s at 4 s, every sensor noisy, 50 ms delay",
    "closed_loop_heavy": "Fig. 7 with 10 % more payload, a 10 % shorter elastic sling, tyres 30 % softer, the "
                         "arm a 0.2 s servo (told 0.15 s), a -300 N gust for 1.5 s at 6 s, every sensor noisy",
}

if __name__ == "__main__":
    parts = ["The two example lifts, every motion on the same true machine with the same gust\n"
             "(`python3 scripts/closed_loop_examples.py`, or `swingfree closed-loop problems/<name>.toml "
             "--out results/closed_loop/<name>`):\n"]
    for name, what in EXAMPLES.items():
        out = ROOT / "results" / "closed_loop" / name
        summary = closed_loop_study(load_problem(ROOT / "problems" / f"{name}.toml"), out)
        print(f"{name}: {summary['status']}, residual {summary['residual_swing_deg']:.4f} deg, "
              f"min u_s {summary['min_us_dyn']:.4f}")
        table = (out / "table.md").read_text().split("\n", 2)[2]
        parts.append(f"#### {name}: {what}\n\n{table.strip()}\n")
    update_readme(ROOT / "README.md", "closed-loop-table", "\n".join(parts))
