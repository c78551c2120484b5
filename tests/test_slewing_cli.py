"""The command line with a slewing problem (issue 20): simulate and plan write the planar files with the 3-D
columns, animate draws it in 3-D; closed-loop and robustness refuse it in one line with exit status 2 (compare:
tests/test_slewing_compare.py)."""

import json

import numpy as np
import pytest

from swingfree.cli import main

from .test_problem_cli import ROOT

LIFT = ROOT / "problems" / "slewing_lift.toml"


def test_simulate_writes_the_summary_and_the_3d_columns(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", str(LIFT), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["machine"] == "slewing" and summary["critical_edge"] == "left"
    assert summary["min_us_dyn"] == pytest.approx(1.013, abs=5e-3)     # docs/slewing.md: 1.013 at 6.39 s
    assert summary["residual_swing_deg"] == pytest.approx(2.61, abs=0.05)
    assert {tyre for tyre, _ in summary["liftoffs"]} == {"AR", "BR"}
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for column in ("theta0", "psi", "us_left", "N_AR", "tau0", "swing_deg"):
        assert column in header
    assert "edge left" in capsys.readouterr().out


@pytest.mark.parametrize("argv, message", [
    (["closed-loop", str(LIFT)], "closed-loop does not run the slewing machine yet"),
    (["robustness", str(LIFT), "--samples", "3"], "robustness does not run the slewing machine yet"),
    (["simulate", str(LIFT), "--plots"], "simulate --plots runs the planar machine only"),
    (["plan", str(LIFT), "--mode", "line"], "plan --mode is for the planar machine only"),
    (["plan", str(LIFT), "--u-min", "5.0"], "plan failed (infeasible): the floor u_min = 5.0 is above the stability "
                                            "ceiling"),
])
def test_commands_refuse_a_slewing_problem_in_one_line(tmp_path, capsys, argv, message):
    out = tmp_path / "out"
    assert main([*argv, "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
    assert not out.exists() or not any(out.iterdir())


def test_animate_draws_a_slewing_result_in_3d(tmp_path, capsys):
    out = tmp_path / "sim"
    assert main(["simulate", str(LIFT), "--out", str(out)]) == 0
    gif = tmp_path / "m.gif"
    assert main(["animate", str(out), "--out", str(gif), "--fps", "1"]) == 0
    from PIL import Image

    with Image.open(gif) as im:
        assert im.n_frames == 10                        # 10 s at 1 frame per second
        first = np.asarray(im.convert("RGB"), dtype=float)
        im.seek(8)
        late = np.asarray(im.convert("RGB"), dtype=float)
    assert np.abs(first - late).mean() > 0.5            # the machine has slewed
    assert not list(tmp_path.glob(".*.tmp.gif"))


def test_plan_writes_the_plan_its_resimulation_and_the_baseline(tmp_path, capsys, monkeypatch):
    from swingfree.slewing import study

    from .test_slewing_plan import slewing_plan

    # the tests' plan of this problem (interpreted derivatives, solved once for both files): no compile on a fresh
    # machine, one solve; the command's own path (files, baseline, printout) runs on it
    monkeypatch.setattr(study, "plan_slewing", lambda problem, settings=None: slewing_plan())
    out = tmp_path / "plan"
    assert main(["plan", str(ROOT / "problems" / "slewing_plan.toml"), "--N", "30", "--out", str(out)]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["status"] == "success" and s["resimulated"]["residual_swing_deg"] <= 0.01
    assert s["resimulated"]["min_us_dyn"] >= 0.995 * s["ceiling"]
    assert s["joint_quintic"]["residual_swing_deg"] > 1.0
    header = (out / "plan.csv").read_text().splitlines()[0].split(",")
    assert header[:5] == ["t", "theta2", "theta3", "theta4", "theta0"] and "theta0_dd" in header
    assert "us_left" in (out / "timeseries.csv").read_text().splitlines()[0]
    assert "status          success" in capsys.readouterr().out


@pytest.mark.parametrize("name", ["paper_fig5a", "paper_fig5b", "paper_fig7"])
def test_simulate_of_the_paper_figures_on_the_slewing_machine_gives_the_planar_numbers(tmp_path, name):
    """The issue's target: `simulate` of Figs. 5a/5b/7 with [machine] model = "slewing" gives the planar min u_s^dyn
    and max dy_A within 1e-5 (summary.json of each command)."""
    planar, slewing = tmp_path / "planar", tmp_path / "slewing"
    source = ROOT / "problems" / f"{name}.toml"
    problem = tmp_path / f"{name}.toml"
    problem.write_text(source.read_text() + '\n[machine]\nmodel = "slewing"\n')
    assert main(["simulate", str(source), "--out", str(planar)]) == 0
    assert main(["simulate", str(problem), "--out", str(slewing)]) == 0
    p, s = (json.loads((d / "summary.json").read_text()) for d in (planar, slewing))
    assert s["machine"] == "slewing" and s["critical_edge"] == "front"
    assert abs(s["min_us_dyn"] - p["min_us_dyn"]) < 1e-5
    assert abs(s["max_dy_A"] - p["max_dy_A"]) < 1e-5 and abs(s["max_dy_B"] - p["max_dy_B"]) < 1e-5
