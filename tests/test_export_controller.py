"""``swingfree export-controller``: the generated C builds with the system compiler and reproduces the commands
of the same Function called in-process (to 1e-9); bad input is one line and exit 2."""

import os
import shutil
import subprocess
from pathlib import Path

import numpy as np
import pytest

from swingfree.cli import main
from swingfree.closedloop import make_controller
from swingfree.control.export import COMMAND_COLUMNS, MEASUREMENT_COLUMNS, export_controller, read_csv
from swingfree.control.generated_controller import GeneratedController
from swingfree.problem import load_problem

ROOT = Path(__file__).resolve().parents[1]
PROBLEM = ROOT / "problems" / "closed_loop_fig5b.toml"

pytestmark = pytest.mark.skipif(shutil.which("cc") is None and shutil.which("gcc") is None,
                                reason="no C compiler")


@pytest.fixture(scope="module")
def exported(tmp_path_factory):
    problem = load_problem(PROBLEM)
    # in-process through CasADi's virtual machine (no compile in the test); the C must still agree to 1e-9
    ctl = GeneratedController(make_controller(problem), problem.closed_loop.sensors.delay, compiled=False)
    out = tmp_path_factory.mktemp("export") / "controller"
    summary = export_controller(problem, out, controller=ctl)
    env = {**os.environ, "CFLAGS": "-O0"}  # the fastest build (the numbers are the same at -O2)
    if shutil.which("cc") is None:
        env["CC"] = "gcc"
    subprocess.run([str(out / "build.sh")], check=True, env=env, capture_output=True, text=True)
    return out, summary


def test_the_exported_program_reproduces_the_in_process_commands(exported):
    out, summary = exported
    assert summary["status"] == "ok" and summary["updates"] > 200
    run = subprocess.run(["./run_controller", "measurements.csv", "commands.csv"], cwd=out, capture_output=True,
                         text=True, check=True)
    assert "update time median" in run.stdout and "ms" in run.stdout
    header = (out / "commands.csv").read_text().splitlines()[0]
    assert header == ",".join(COMMAND_COLUMNS) == (out / "commands_python.csv").read_text().splitlines()[0]
    c, py = read_csv(out / "commands.csv"), read_csv(out / "commands_python.csv")
    assert c.shape == py.shape == (summary["updates"], len(COMMAND_COLUMNS))
    assert np.max(np.abs(c - py)) <= 1e-9
    # the commands move (the run is a lift, not a constant), and the lead follows the identified lag
    assert np.ptp(c[:, COMMAND_COLUMNS.index("y_H")]) > 5.0
    assert c[-1, COMMAND_COLUMNS.index("lead")] == pytest.approx(0.2, abs=0.01)


def test_the_export_holds_every_file_and_static_sizes(exported):
    out, _ = exported
    names = {p.name for p in out.iterdir()}
    assert {"sf_controller.c", "sf_controller.h", "sf_controller_data.h", "run_controller.c", "build.sh",
            "measurements.csv", "commands_python.csv", "run_controller"} <= names
    header = (out / "sf_controller.h").read_text()
    assert "sf_controller_update(const casadi_real** arg, casadi_real** res" in header
    data = (out / "sf_controller_data.h").read_text()
    assert "static const double SF_MEMORY0" in data and "#define SF_SZ_W" in data
    main_c = (out / "run_controller.c").read_text()
    assert "malloc" not in main_c  # static memory
    assert (out / "measurements.csv").read_text().splitlines()[0] == ",".join(MEASUREMENT_COLUMNS)


def test_the_program_rejects_bad_measurements_with_one_line(exported, tmp_path):
    out, _ = exported
    bad = tmp_path / "bad.csv"
    bad.write_text("k,t,pitch\n0,0,1\n")
    run = subprocess.run([str(out / "run_controller"), str(bad), str(tmp_path / "c.csv")], capture_output=True,
                         text=True)
    assert run.returncode == 2 and run.stderr.count("\n") == 1 and "expected the header" in run.stderr
    rows = (out / "measurements.csv").read_text().splitlines()
    bad.write_text("\n".join([rows[0], rows[1], rows[1]]) + "\n")  # k repeats
    run = subprocess.run([str(out / "run_controller"), str(bad), str(tmp_path / "c.csv")], capture_output=True,
                         text=True)
    assert run.returncode == 2 and "expected k = 1" in run.stderr
    run = subprocess.run([str(out / "run_controller"), str(tmp_path / "missing.csv"), "c.csv"],
                         capture_output=True, text=True)
    assert run.returncode == 2 and "cannot read" in run.stderr


def test_the_cli_refuses_a_folder_that_is_not_an_export(tmp_path, capsys):
    other = tmp_path / "other"
    other.mkdir()
    (other / "notes.txt").write_text("mine")
    assert main(["export-controller", str(PROBLEM), "--out", str(other)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "--out" in err and "other files" in err
    assert [p.name for p in other.iterdir()] == ["notes.txt"]  # nothing written


def test_the_cli_refuses_a_delay_longer_than_a_period(tmp_path, capsys):
    text = PROBLEM.read_text().replace("delay_s = 0.05", "delay_s = 0.08")
    path = tmp_path / "late.toml"
    path.write_text(text)
    out = tmp_path / "out"
    assert main(["export-controller", str(path), "--out", str(out)]) == 2
    err = capsys.readouterr().err.strip()
    assert err.count("\n") == 0 and "delay" in err
    assert not out.exists()
