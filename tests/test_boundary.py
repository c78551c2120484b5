"""Bad input at the boundary: one line naming the option and what is allowed, exit status 2, no files."""

import logging

import numpy as np
import pytest

from swingfree.cli import main
from swingfree.errors import SwingfreeError
from swingfree.plan import DirectCollocation, Limits, PlannerSettings, SolverOptions, Verification, Weights

from .test_problem_cli import ROOT

FIG5A = str(ROOT / "problems/paper_fig5a.toml")


@pytest.mark.parametrize("args, message", [
    (["plan", FIG5A, "--dphi-deg", "-5"], "argument --dphi-deg: expected an angle in [0, 90] deg, got '-5'"),
    (["plan", FIG5A, "--u-min", "-1"], "argument --u-min: expected a floor in (0, 10], got '-1'"),
    (["plan", FIG5A, "--u-min", "nan"], "argument --u-min: expected a floor in (0, 10], got 'nan'"),
    (["plan", FIG5A, "--N", "1"], "argument --N: expected a whole number in [2, 2000], got '1'"),
    (["plan", FIG5A, "--degree", "2.5"], "argument --degree: expected a whole number in [3, 9], got '2.5'"),
    (["plan", FIG5A, "--robust-sling", "a,b"], "argument --robust-sling: expected comma-separated numbers"),
    (["plan", FIG5A, "--mode", "sideways"], "argument --mode: invalid choice: 'sideways'"),
    (["simulate", "nope.toml"], "argument problem: no such file 'nope.toml'"),
    (["simulate", FIG5A, "--trajectory", "nope.csv"], "argument --trajectory: no such file 'nope.csv'"),
    (["identify-tyres", FIG5A, "--mass", "-1", "--inertia", "1", "--la", "1", "--lb", "1", "--xm", "0", "--ym", "1"],
     "argument --mass: expected a finite number > 0, got '-1'"),
    (["identify-tyres", FIG5A, "--mass", "1", "--inertia", "1", "--la", "1", "--lb", "1", "--xm", "0", "--ym", "1",
      "--plot", "fit.jpg"], "argument --plot: expected a .png file in an existing folder, got 'fit.jpg'"),
])
def test_bad_options_give_one_line_and_status_2(args, message, tmp_path, capsys):
    out = tmp_path / "out"
    full = args + (["--out", str(out)] if args[0] in ("plan", "simulate") else [])
    with pytest.raises(SystemExit) as exc:
        main(full)
    assert exc.value.code == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and message in err, err
    assert not out.exists()


def test_out_that_is_a_file_is_refused(tmp_path, capsys):
    existing = tmp_path / "taken"
    existing.write_text("keep me")
    with pytest.raises(SystemExit) as exc:
        main(["simulate", FIG5A, "--out", str(existing)])
    assert exc.value.code == 2
    assert f"argument --out: '{existing}' is an existing file: expected a folder" in capsys.readouterr().err
    assert existing.read_text() == "keep me"


def test_flat_tyre_record_is_a_clear_error(tmp_path, capsys):
    data = tmp_path / "flat.csv"
    ts = np.arange(0.0, 4.0, 0.005)
    data.write_text("t,a_x,a_y\n" + "".join(f"{t},0.0,0.0\n" for t in ts))
    args = ["identify-tyres", str(data), "--mass", "22890", "--inertia", "154320", "--la", "2.5", "--lb", "0.5",
            "--xm", "1.0", "--ym", "0.8"]
    assert main(args) == 2
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "s_dd is constant: no free decay to fit" in err


def test_free_duration_bounds_must_be_ordered(tmp_path):
    import tomllib

    from swingfree.problem import problem_from_dict

    data = tomllib.loads((ROOT / "problems/paper_fig5a.toml").read_text())
    data.setdefault("plan", {}).update(t_f_min=10.0, t_f_max=5.0)
    with pytest.raises(SwingfreeError, match=r"\[plan\] t_f_min = 10.0 must be below t_f_max = 5.0"):
        problem_from_dict(data)


@pytest.mark.parametrize("make, message", [
    (lambda: SolverOptions(linear_solver="superlu"),
     "SolverOptions.linear_solver = 'superlu': expected one of ['mumps'"),
    (lambda: SolverOptions(mu_strategy="fast"), "SolverOptions.mu_strategy = 'fast': expected one of ['monotone'"),
    (lambda: SolverOptions(solver="fatrop"), "SolverOptions.solver = 'fatrop': expected one of ['ipopt']"),
    (lambda: SolverOptions(tol=0.0), "SolverOptions.tol = 0.0: expected a finite number > 0"),
    (lambda: SolverOptions(extra={"ipopt.tol": 1.0}), "without the 'ipopt.' prefix"),
    (lambda: DirectCollocation(scheme="chebyshev"), "DirectCollocation.scheme = 'chebyshev': expected one of"),
    (lambda: DirectCollocation(N=1), "DirectCollocation.N = 1: expected a whole number of intervals in [2, 2000]"),
    (lambda: Limits(joint_speed=-0.8), "Limits.joint_speed = -0.8: expected a finite number > 0"),
    (lambda: Limits(torque=(1.0, 2.0)), "Limits.torque = (1.0, 2.0): expected three finite torques"),
    (lambda: Weights(swing=float("inf")), "Weights.swing = inf: expected a finite number > 0"),
    (lambda: Verification(us_tol=-1), "Verification.us_tol = -1: expected a finite number > 0"),
    (lambda: PlannerSettings(limits="fast"), "PlannerSettings.limits = 'fast': expected a Limits"),
])
def test_settings_reject_bad_values_and_list_what_is_allowed(make, message):
    with pytest.raises(SwingfreeError) as exc:
        make()
    assert message in str(exc.value)


def test_extra_ipopt_options_pass_through_and_win():
    opts = SolverOptions(extra={"acceptable_tol": 1e-3, "max_iter": 7}).ipopt_options()
    assert opts["ipopt.acceptable_tol"] == 1e-3 and opts["ipopt.max_iter"] == 7
    assert opts["ipopt.linear_solver"] == "mumps"
    assert hash(SolverOptions(extra={"a": 1})) == hash(SolverOptions(extra=(("a", 1),)))


def test_planning_prints_no_casadi_warning(capfd):
    from swingfree import load_problem
    from swingfree.plan.registry import plan_problem

    problem = load_problem(FIG5A)
    settings = PlannerSettings(transcription=DirectCollocation(N=12), solver=SolverOptions(compiled=False))
    plan_problem(problem, mode="line", settings=settings)
    captured = capfd.readouterr()
    assert "overconstrained" not in captured.out + captured.err
    assert "WARNING" not in captured.out + captured.err


def test_toppra_logging_is_left_to_the_caller():
    from swingfree.plan import topp  # noqa: F401 - importing it must not change logging

    logger = logging.getLogger("toppra")
    assert logger.level == logging.NOTSET
    assert any(isinstance(h, logging.NullHandler) for h in logger.handlers)
