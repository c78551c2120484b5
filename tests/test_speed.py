"""A process loads what its command uses, and a compile announces itself once (swingfree.jitcache)."""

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
