"""Block-assembled derivatives against CasADi's own AD of the whole NLP, and compiled against interpreted."""

import casadi as ca
import numpy as np
import pytest

from swingfree import load_problem
from swingfree.plan import DirectCollocation, Planner, PlannerSettings, PlanRequest, SolverOptions
from swingfree.plan.guess import initial_guess
from swingfree.plan.registry import plan_problem
from swingfree.plan.rows import constant_values
from swingfree.plan.stagenlp import build_nlp, compiler_available

from .test_problem_cli import ROOT


@pytest.fixture(scope="module")
def small(model):
    planner = Planner(model, PlannerSettings(transcription=DirectCollocation(N=10),
                                             solver=SolverOptions(compiled=False)))
    tr = planner.transcription
    rng = np.random.default_rng(3)
    n_g = tr.layout.row_kind.size
    keep = rng.random(n_g) > 0.2  # drop some rows, as a request with unbounded rows does
    # a physical point: the planner's initial guess for Fig. 5b, perturbed
    req = PlanRequest.from_problem(load_problem(ROOT / "problems/paper_fig5b.toml"))
    x0 = planner.start_state(req)
    end = np.r_[req.end_pose, np.zeros(6)]
    w = tr.layout.pack(**initial_guess(model, tr.collocation.tau, 10, req.t_f, x0, end))
    w = w + 1e-3 * rng.standard_normal(w.size)
    p = tr.params.values(**dict(zip(("m5", "L6x", "k", "b"), model.scenario_values)), free_time=0.0, inv_n=1 / 10,
                         **constant_values(planner.settings.weights, planner.settings.limits))
    assert p.size == tr.params.size
    lam_g = rng.standard_normal(int(keep.sum()))
    return planner, keep, w, p, lam_g


def _nlp_shape(planner):
    """The blocks, variable count and parameter count of a planner's NLP, as ``build_nlp`` takes them."""
    tr = planner.transcription
    return list(tr.blocks), tr.layout.nw, tr.params.size


def _evaluate(opts, w, p, lam_g, lam_f=0.7):
    f, grad = opts["grad_f"](w, p)
    g, jac = opts["jac_g"](w, p)
    hess = opts["hess_lag"](w, p, lam_f, lam_g)
    return [np.asarray(ca.DM(v).full()) for v in (f, grad, g, jac, hess)]


def test_assembled_derivatives_equal_whole_nlp_ad(small):
    planner, keep, w, p, lam_g = small
    nlp, opts, _ = build_nlp(*_nlp_shape(planner), keep, compiled=False)
    x, par = nlp["x"], nlp["p"]
    lam = ca.MX.sym("lam", nlp["g"].shape[0])
    lag = 0.7 * nlp["f"] + ca.dot(lam, nlp["g"])
    oracle = ca.Function("oracle", [x, par, lam], [nlp["f"], ca.gradient(nlp["f"], x), nlp["g"],
                                                  ca.jacobian(nlp["g"], x), ca.triu(ca.hessian(lag, x)[0])])
    expected = [np.asarray(ca.DM(v).full()) for v in oracle(w, p, lam_g)]
    got = _evaluate(opts, w, p, lam_g)
    for name, a, b in zip(("f", "grad_f", "g", "jac_g", "hess_lag"), got, expected):
        assert a.shape == b.shape, name
        assert np.abs(a - b).max() <= 1e-9 * (1 + np.abs(b).max()), name
    # the Hessian is an upper triangle, as IPOPT expects
    assert opts["hess_lag"].sparsity_out(0).is_triu()


@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_compiled_derivatives_equal_interpreted(small, tmp_path, monkeypatch):
    monkeypatch.setenv("SWINGFREE_CACHE", str(tmp_path))
    planner, keep, w, p, lam_g = small
    _, interp, _ = build_nlp(*_nlp_shape(planner), keep, compiled=False)
    _, comp, info = build_nlp(*_nlp_shape(planner), keep, compiled=True)
    assert info["compiled_now"] and info["library"].startswith(str(tmp_path))
    for a, b in zip(_evaluate(comp, w, p, lam_g), _evaluate(interp, w, p, lam_g)):
        assert np.abs(a - b).max() <= 1e-10 * (1 + np.abs(b).max())
    # a second build loads the cached library
    _, _, info2 = build_nlp(*_nlp_shape(planner), keep, compiled=True)
    assert not info2["compiled_now"] and info2["library"] == info["library"]


@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_damaged_cached_library_is_compiled_again(small, tmp_path, monkeypatch):
    from swingfree.plan.stagenlp import _library_key

    monkeypatch.setenv("SWINGFREE_CACHE", str(tmp_path))
    planner, keep, w, p, _ = small
    lib = tmp_path / f"blocks_{_library_key(list(planner.transcription.blocks))}.so"
    lib.write_bytes(b"not a shared library")  # e.g. left by an interrupted copy
    _, opts, info = build_nlp(*_nlp_shape(planner), keep, compiled=True)
    assert info["compiled_now"] and info["library"] == str(lib)
    assert np.isfinite(np.asarray(opts["jac_g"](w, p)[1].nonzeros())).all()


@pytest.mark.skipif(not compiler_available(), reason="no C compiler")
def test_plan_without_a_compiler_is_the_same_plan():
    problem = load_problem(ROOT / "problems/paper_fig5a.toml")
    plans = {c: plan_problem(problem, mode="line", settings=PlannerSettings(
        transcription=DirectCollocation(N=20), solver=SolverOptions(compiled=c))) for c in (False, True)}
    assert plans[False].solver.derivatives == "interpreted" and plans[True].solver.derivatives == "compiled"
    assert plans[False].solver.iterations == plans[True].solver.iterations
    assert plans[False].z == pytest.approx(plans[True].z, abs=1e-8)
    assert np.abs(plans[False].xs - plans[True].xs).max() < 1e-6
