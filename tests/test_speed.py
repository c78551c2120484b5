"""Speed: a process loads what its command uses, a compile announces itself once (swingfree.jitcache), a CSV
reads back bit for bit, and a cold plan starts from the library of solved plans (swingfree.plan.library)."""

import os
import stat
import subprocess
import sys

import casadi as ca
import numpy as np
import pytest

from swingfree import jitcache

from .test_problem_cli import ROOT

HEAVY = ("matplotlib", "toppra", "dask", "scipy.optimize", "scipy.integrate")


def test_the_plan_command_imports_no_plotting_topp_dask_or_scipy_optimize():
    code = ("import sys\nimport swingfree, swingfree.cli, swingfree.study, swingfree.plan.registry\n"
            "from swingfree.problem import load_problem\n"
            f"print(sorted(m for m in {HEAVY!r} if m in sys.modules))")
    run = subprocess.run([sys.executable, "-c", code], cwd=ROOT, capture_output=True, text=True, check=True)
    assert run.stdout.strip() == "[]"


@pytest.mark.skipif(jitcache.compiler() is None, reason="no C compiler")
def test_a_compile_is_announced_once_with_progress_and_the_cached_run_is_silent(tmp_path, monkeypatch, capsys):
    cache, bin_dir = tmp_path / "cache", tmp_path / "bin"
    bin_dir.mkdir()
    slow_cc = bin_dir / "slowcc"  # the real compiler, 0.5 s slower: the progress ticker must speak
    slow_cc.write_text(f"#!/bin/sh\nsleep 0.5\nexec {jitcache.compiler()} \"$@\"\n")
    slow_cc.chmod(slow_cc.stat().st_mode | stat.S_IEXEC)
    monkeypatch.setenv("SWINGFREE_CACHE", str(cache))
    monkeypatch.setenv("CC", str(slow_cc))
    monkeypatch.setattr(jitcache, "PROGRESS_EVERY", 0.1)
    x = ca.SX.sym("x", 2)
    fn = ca.Function("sf_test_square", [x], [x * x])
    first = jitcache.compiled_functions([fn], True, what="a test function")
    err = capsys.readouterr().err.splitlines()
    assert err[0].startswith("swingfree: compiling a test function to C (") and str(cache) in err[0]
    assert "about" in err[0] and "not in the cache yet" in err[0]
    assert any("still compiling a test function" in line for line in err[1:-1])
    assert err[-1].startswith("swingfree: compiled a test function in ")
    assert list(cache.glob("functions_*.so"))
    second = jitcache.compiled_functions([fn], True, what="a test function")
    assert capsys.readouterr().err == ""
    for f in (first[0], second[0]):
        np.testing.assert_array_equal(np.asarray(f([3.0, -2.0])).ravel(), [9.0, 4.0])


def test_the_estimate_follows_the_code_size():
    assert jitcache.estimate_seconds(int(jitcache.COMPILE_RATE * 120)) == pytest.approx(120.0)
    assert os.path.isabs(str(jitcache.cache_dir()))


# ---------------------------------------------------------------- plan.csv at full precision (issue 19, part 3)
def test_a_csv_reads_back_bit_for_bit(tmp_path):
    from swingfree.csvio import read_columns
    from swingfree.report import write_csv

    rng = np.random.default_rng(3)
    cols = {"t": np.arange(7) * 0.005, "q": rng.normal(size=7) * 1e3, "tiny": rng.normal(size=7) * 1e-12}
    cols["q"][2] = -0.0
    write_csv(tmp_path / "c.csv", cols)
    back = read_columns(tmp_path / "c.csv", list(cols), ValueError)
    for k, values in enumerate(cols.values()):
        np.testing.assert_array_equal(back[:, k], values)
        assert np.signbit(back[:, k]).tolist() == np.signbit(values).tolist()


# ---------------------------------------------------------------- the plan library (issue 19, part 6)
def _library(values, valid=None):
    """A 2 x 3 x 2 x 2 library whose entry at every node is ``values(node coordinates)`` (one number)."""
    from swingfree.plan.library import PlanLibrary

    axes = (np.array([3.0, 4.0]), np.array([1.0, 2.0, 4.0]), np.array([-5.0, -4.0]), np.array([1e3, 3e3]))
    grid = np.stack(np.meshgrid(*axes, indexing="ij"), axis=-1)
    data = np.apply_along_axis(values, -1, grid)[..., None]
    valid = np.ones(data.shape[:-1], dtype=bool) if valid is None else valid
    return PlanLibrary(axes, data, data, data, {"a": 1.0}, "key", valid)


def test_the_library_interpolates_multilinearly_and_only_inside_its_box():
    def linear(c):
        return 2.0 * c[0] - 3.0 * c[1] + 0.5 * c[2] + 1e-3 * c[3]

    lib = _library(linear)
    rng = np.random.default_rng(7)
    for _ in range(20):
        c = [rng.uniform(a[0], a[-1]) for a in lib.axes]
        weights = lib.weights(c)
        assert sum(w for _, w in weights) == pytest.approx(1.0)
        assert sum(w * float(lib.dw[i][0]) for i, w in weights) == pytest.approx(linear(c), rel=1e-12)
    assert lib.weights([3.5, 4.5, -4.5, 2e3]) is None  # y_start beyond the box
    node = [a[1] if a.size > 2 else a[0] for a in lib.axes]
    assert lib.weights(node) == [((0, 1, 0, 0), 1.0)]  # a node is its own entry


def test_an_empty_node_is_left_out_and_the_weights_renormalised():
    valid = np.ones((2, 3, 2, 2), dtype=bool)
    valid[1, 0, 0, 0] = False
    lib = _library(lambda c: c[0], valid)
    weights = lib.weights([3.5, 1.5, -4.5, 2e3])
    assert len(weights) == 15 and (1, 0, 0, 0) not in dict(weights)
    assert sum(w for _, w in weights) == pytest.approx(1.0)
    assert lib.weights([4.0, 1.0, -5.0, 1e3]) is None  # the empty node alone


def test_a_library_of_the_wrong_shape_is_refused():
    from swingfree.errors import SwingfreeError
    from swingfree.plan.library import PlanLibrary

    lib = _library(lambda c: c[0])
    with pytest.raises(SwingfreeError, match="PlanLibrary.lam_g has shape"):
        PlanLibrary(lib.axes, lib.dw, lib.lam_x, lib.lam_g[:1], lib.context, lib.key, lib.valid)
    with pytest.raises(SwingfreeError, match="PlanLibrary.axes"):
        PlanLibrary(lib.axes[:3], lib.dw, lib.lam_x, lib.lam_g, lib.context, lib.key, lib.valid)


@pytest.fixture(scope="module")
def fig5b_planner():
    from swingfree.plan import PlannerSettings, planner_for
    from swingfree.problem import load_problem

    problem = load_problem(ROOT / "problems" / "paper_fig5b.toml")
    return problem, planner_for(problem.model, PlannerSettings())


def _request(problem, dx, dy0, dy1, mass):
    import dataclasses

    from swingfree.model import Excavator
    from swingfree.plan import PlanRequest

    model = Excavator.from_params(problem.model.params.replace(m5=mass))
    moved = dataclasses.replace(problem, model=model, x_h=problem.x_h + dx, y_start=problem.y_start + dy0,
                                y_end=problem.y_end + dy1)
    return PlanRequest.from_problem(moved, mode="line"), model


def test_the_shipped_library_fits_the_default_planner(fig5b_planner):
    """Fails after a change of the planner's settings, rows or machine: rebuild with
    scripts/build_plan_library.py (a stale library is ignored, and cold plans are slow again)."""
    from swingfree.plan.library import request_key, shipped_library

    problem, planner = fig5b_planner
    lib = shipped_library()
    assert lib is not None and planner.plan_library is lib
    assert lib.key == planner.library_key
    req, model = _request(problem, 0.13, -0.21, 0.17, 2100.0)
    assert lib.weights(request_key(req, model)[0]) is not None
    nw = planner.transcription.layout.nw
    wide = (np.zeros(nw), np.full(nw, -np.inf), np.full(nw, np.inf))
    assert lib.start(req, model, planner.library_key, *wide) is not None
    assert lib.start(req, model, "another planner", *wide) is None
    import dataclasses
    assert lib.start(dataclasses.replace(req, t_f=req.t_f + 1.0), model, planner.library_key, *wide) is None


def test_a_plan_from_the_library_is_the_quintics_optimum_in_fewer_iterations(fig5b_planner):
    problem, planner = fig5b_planner
    req, model = _request(problem, 0.13, -0.21, 0.17, 2100.0)  # not a node
    from_library = planner.plan(req, model=model)
    saved, planner.plan_library = planner.plan_library, None
    try:
        from_quintic = planner.plan(req, model=model)
    finally:
        planner.plan_library = saved
    assert from_library.success and from_quintic.success
    assert from_library.z == pytest.approx(from_quintic.z, abs=1e-6)
    assert np.abs(from_library.xs - from_quintic.xs).max() < 1e-3
    assert from_library.solver.iterations < from_quintic.solver.iterations


def test_a_library_node_holds_its_request_solution(fig5b_planner):
    """At a node the start is the node's own solution (float32): IPOPT only confirms it (measured 3)."""
    problem, planner = fig5b_planner
    req, model = _request(problem, 0.0, 0.0, 0.0, 2250.0)  # the node (4.0, 4.0, -4.5) m, 2250 kg
    plan = planner.plan(req, model=model)
    assert plan.success and plan.solver.iterations <= 4


def test_a_failing_library_start_falls_back_to_the_quintic(fig5b_planner):
    import dataclasses

    problem, planner = fig5b_planner
    req, model = _request(problem, 0.13, -0.21, 0.17, 2100.0)
    saved = planner.plan_library
    broken = dataclasses.replace(saved, lam_g=np.full_like(saved.lam_g, np.nan))
    planner.plan_library = broken
    try:
        plan = planner.plan(req, model=model)
    finally:
        planner.plan_library = saved
    assert plan.success
