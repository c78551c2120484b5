import json
import math
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from swingfree import load_problem
from swingfree.cli import main
from swingfree.errors import ProblemError

ROOT = Path(__file__).resolve().parents[1]
PROBLEMS = sorted((ROOT / "problems").glob("*.toml"))


@pytest.mark.parametrize("path", PROBLEMS, ids=lambda p: p.stem)
def test_every_shipped_problem_loads(path):
    pb = load_problem(path)
    assert pb.t_end >= pb.t_f > 0
    assert pb.model.params.m5 > 0


def test_paper_problem_values_are_converted_to_si():
    pb = load_problem(ROOT / "problems/paper_fig5b.toml")
    assert pb.phi == pytest.approx(math.pi)
    assert pb.initial_swing == pytest.approx(math.radians(-10.0))
    assert pb.model.params.m5 == 2500.0 and pb.model.params.b == 45.01e3
    assert pb.t_end == 15.0


BASE = """
name = "t"
[payload]
mass = 2500.0
[motion]
x_H = 4.0
y_H_start = 4.0
y_H_end = -4.5
phi_deg = 180.0
duration = 12.0
"""


@pytest.mark.parametrize("edit, message", [
    (("mass = 2500.0", "mass = -3.0"),
     r"\[payload\] mass = -3.0 is out of range: expected payload mass m5 \[kg\], >= 0"),
    (("duration = 12.0", "duration = 0.0"), r"\[motion\] duration = 0.0 is out of range"),
    (("duration = 12.0", "duration = 12.0\ncolour = 1"),
     r"unknown key \[motion\] 'colour'; allowed: \['duration', 'phi_deg'"),
    (("x_H = 4.0", "x_H = 14.0"), r"unreachable.*reach of boom and stick is 1.500 to 7.500 m"),
    (("duration = 12.0", 'duration = "long"'), r"\[motion\] duration = 'long': wrong type"),
    (("[payload]", "[payloads]"), r"unknown key or section 'payloads'"),
    (("x_H = 4.0\n", ""), r"\[motion\] lacks \['x_H'\]"),
])
def test_bad_problem_values_name_the_field(tmp_path, edit, message):
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace(*edit))
    with pytest.raises(ProblemError, match=message):
        load_problem(path)


def test_cli_bad_input_exits_nonzero_with_a_message_and_writes_nothing(tmp_path, capsys):
    path = tmp_path / "bad.toml"
    path.write_text(BASE.replace("mass = 2500.0", "mass = -1.0"))
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swingfree: error:") and "mass" in err and "Traceback" not in err
    assert not out.exists() or not any(out.iterdir())


def test_cli_simulate_writes_summary_and_timeseries(tmp_path):
    path = tmp_path / "ok.toml"
    path.write_text(BASE.replace("duration = 12.0", "duration = 4.0"))
    out = tmp_path / "out"
    assert main(["simulate", str(path), "--out", str(out)]) == 0
    summary = json.loads((out / "summary.json").read_text())
    for key in ("min_us_dyn", "t_min_us_dyn", "min_us_static", "residual_swing_deg", "max_swing_deg",
                "max_dy_A", "liftoff_intervals", "peak_torques"):
        assert key in summary
    header = (out / "timeseries.csv").read_text().splitlines()[0].split(",")
    for col in ("t", "theta1", "s", "us_dyn", "us_static", "N_A", "N_B", "dy_A", "dy_B", "tau2", "swing_deg"):
        assert col in header
    assert not list(out.glob(".*"))  # no temporary files left


def test_cli_simulates_a_trajectory_file_like_the_quintic(tmp_path):
    from swingfree import report
    from swingfree.trajectories import PLAN_COLUMNS, to_table

    path = tmp_path / "ok.toml"
    path.write_text(BASE.replace("duration = 12.0", "duration = 4.0"))
    pb = load_problem(path)
    ts = np.linspace(0, 4.0, 401)
    table = to_table(pb.trajectory, ts)
    report.write_csv(tmp_path / "plan.csv", dict(zip(PLAN_COLUMNS, table.T)))
    assert main(["simulate", str(path), "--out", str(tmp_path / "a")]) == 0
    assert main(["simulate", str(path), "--trajectory", str(tmp_path / "plan.csv"), "--out", str(tmp_path / "b")]) == 0
    a = json.loads((tmp_path / "a/summary.json").read_text())
    b = json.loads((tmp_path / "b/summary.json").read_text())
    assert b["min_us_dyn"] == pytest.approx(a["min_us_dyn"], abs=1e-5)


def test_python_m_swingfree_runs(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "swingfree", "simulate", "missing.toml", "--out", str(tmp_path)],
                          capture_output=True, text=True)
    assert proc.returncode == 2
    assert proc.stderr == "swingfree simulate: error: argument problem: no such file 'missing.toml'\n"


def test_plan_section_checks_robust_sling(tmp_path):
    from swingfree.errors import SwingfreeError

    text = (ROOT / "problems/paper_fig5a.toml").read_text()
    bad = tmp_path / "bad.toml"
    bad.write_text(text + "\n[plan]\nrobust_sling = [-0.2, 0.0]\n" if "[plan]" not in text
                   else text.replace("[plan]", "[plan]\nrobust_sling = [-0.2, 0.0]"))
    with pytest.raises(SwingfreeError, match="robust_sling"):
        load_problem(bad)


def test_cli_says_when_the_machine_overturns(tmp_path, capsys):
    """Fig. 8's rigid pick-up with 4300 kg tips the machine over (the paper findings say so at 4.77 s)."""
    text = (ROOT / "problems/paper_fig8.toml").read_text().replace("mass = 3500.0", "mass = 4300.0")
    path = tmp_path / "heavy.toml"
    path.write_text(text)
    assert main(["simulate", str(path), "--out", str(tmp_path / "out")]) == 0
    printed = capsys.readouterr().out
    assert "OVERTURNED      the machine tipped over: the run stopped at t = 4.77 s" in printed
