"""A sparse NLP assembled from small repeated blocks, with compiled exact derivatives.

Direct collocation gives an NLP whose every nonlinear term lives in one of a
few *blocks* (one per interval, one at the end), each touching a few dozen
variables. Letting CasADi expand the whole NLP into one expression and
differentiate that gives exact but slow derivatives: the Lagrangian Hessian is
millions of interpreted instructions, too large to compile. Here the
derivatives are taken per block instead, before the blocks are repeated:

- per block, exact ``jac_g``, ``grad_f`` and the upper triangle of the
  Lagrangian Hessian with respect to its local variables (SX);
- these are compiled once to C (a few seconds) and cached on disk, keyed by a
  hash of the block functions, so a second process only loads a library;
- the NLP's ``grad_f``, ``jac_g`` and ``hess_lag`` callbacks evaluate each block
  function once over all its repetitions (``Function.map``) and assemble the
  global sparse result with constant sparse scatter matrices.

Without a C compiler the same functions are evaluated by CasADi's virtual
machine; the result is identical, only slower.
"""

from __future__ import annotations

import time
from dataclasses import dataclass

import casadi as ca
import numpy as np

from ..jitcache import announce, cache_dir, compile_library, compiled_functions, compiler, library_key

__all__ = ["Block", "block_functions", "build_nlp", "cache_dir", "compiled_functions", "compiler_available"]


@dataclass(frozen=True)
class Block:
    """A nonlinear piece of the NLP, repeated over a grid.

    ``fn(w_local, p) -> (g_local, f_local)`` is an SX function of the block's
    local variables (``n_local``) and the whole NLP parameter vector.
    ``index`` shape (n_rep, n_local): the NLP variable of each local variable in
    each repetition; local variables of one repetition are distinct.
    """

    fn: ca.Function
    index: np.ndarray


def compiler_available() -> bool:
    """Whether a C compiler (``$CC``, gcc or cc) is on the PATH."""
    return compiler() is not None


def _library_key(blocks: list[Block]) -> str:
    """The cache key of the blocks' derivative library."""
    return library_key([b.fn for b in blocks])


def _derivatives(fn: ca.Function, name: str) -> list[ca.Function]:
    """The block function and its exact local derivatives, all SX."""
    w = ca.SX.sym("w", fn.size1_in(0))
    p = ca.SX.sym("p", fn.size1_in(1))
    g, f = fn(w, p)
    lam_f = ca.SX.sym("lam_f")
    lam_g = ca.SX.sym("lam_g", g.shape[0])
    hess = ca.triu(ca.hessian(lam_f * f + ca.dot(lam_g, g), w)[0])
    return [
        ca.Function(f"{name}_fg", [w, p], [g, f]),
        ca.Function(f"{name}_jac", [w, p], [g, ca.jacobian(g, w)]),
        ca.Function(f"{name}_grad", [w, p], [f, ca.densify(ca.gradient(f, w))]),
        ca.Function(f"{name}_hess", [w, p, lam_f, lam_g], [hess]),
    ]


def block_functions(blocks: list[Block], compiled: bool) -> tuple[list[list[ca.Function]], dict]:
    """Per block [fg, jac, grad, hess] Functions, compiled (cached on disk) or interpreted.

    Returns the functions and info: ``library`` (path or None) and ``compiled_now``.
    """
    names = [f"b{i}" for i in range(len(blocks))]
    info = {"library": None, "compiled_now": False}
    if compiled:
        lib = cache_dir() / f"blocks_{_library_key(blocks)}.so"
        kinds = ("fg", "jac", "grad", "hess")
        while True:
            if not lib.exists():
                t0 = time.perf_counter()
                announce(f"building the planner's exact derivatives ({len(blocks)} blocks), then compiling them to C: "
                         "the first plan on this machine waits for it, once")
                fns = [f for b, n in zip(blocks, names) for f in _derivatives(b.fn, n)]
                announce(f"  derivatives built in {time.perf_counter() - t0:.0f} s")
                compile_library(fns, lib, "the planner's derivatives")
                info["compiled_now"] = True
            try:
                fns = [[ca.external(f"{n}_{k}", str(lib)) for k in kinds] for n in names]
                break
            except RuntimeError:  # a damaged cached library: compile it again, once
                if info["compiled_now"]:
                    raise
                lib.unlink()
        info["library"] = str(lib)
        return fns, info
    return [_derivatives(b.fn, n) for b, n in zip(blocks, names)], info


def _assembly(n_out: int, targets: np.ndarray) -> ca.DM:
    """Sparse 0/1 matrix (n_out, len(targets)) that adds source entry i into output ``targets[i]``."""
    cols = np.arange(len(targets))
    return ca.DM(ca.Sparsity.triplet(n_out, len(targets), targets.tolist(), cols.tolist()), np.ones(len(targets)))


def build_nlp(blocks: list[Block], n_w: int, n_p: int, keep: np.ndarray, compiled: bool = True):
    """The NLP {x, p, f, g} and nlpsol options with assembled exact derivatives.

    Parameters
    ----------
    blocks : list of Block
        g of the NLP is the blocks' g, block after block, repetition after repetition.
    n_w, n_p : int
        Number of NLP variables and parameters.
    keep : ndarray of bool, shape (n_g_all,)
        Which of those rows are constraints of the NLP (the others are dropped).
    compiled : bool
        Compile the block derivatives to C (cached) or evaluate them interpreted.

    Returns
    -------
    nlp : dict, options : dict, info : dict
    """
    fns, info = block_functions(blocks, compiled)
    w = ca.MX.sym("w", n_w)
    p = ca.MX.sym("p", n_p)
    lam_f = ca.MX.sym("lam_f")
    kept = np.flatnonzero(keep)
    n_all = keep.size
    lam_g = ca.MX.sym("lam_g", kept.size)
    lam_all = ca.mtimes(_assembly(n_all, kept), lam_g)  # dropped rows get zero multipliers

    gs, f, jac_nz, jac_rows, jac_cols, grads, grad_to, hess = [], 0, [], [], [], [], [], []
    gs_jac, f_grad = [], 0  # g and f as the Jacobian and gradient kernels return them beside their derivatives
    hess_r, hess_c = [], []
    row0 = 0
    for b, (fg, jac, grad, hs) in zip(blocks, fns):
        n_rep, n_loc = b.index.shape
        W = ca.reshape(w[b.index.ravel().tolist()], n_loc, n_rep)
        G, F = fg.map(n_rep, "serial")(W, p)
        ng = G.shape[0]
        gs.append(ca.vec(G))
        f = f + ca.sum2(F)
        # Jacobian: every local entry lands on its own global entry
        G_jac, J = jac.map(n_rep, "serial")(W, p)
        gs_jac.append(ca.vec(G_jac))
        jsp = jac.sparsity_out(1)
        r, c = (np.asarray(v) for v in jsp.get_triplet())
        reps = np.repeat(np.arange(n_rep), r.size)
        jac_rows.append(row0 + reps * ng + np.tile(r, n_rep))
        jac_cols.append(b.index[reps, np.tile(c, n_rep)])
        jac_nz.append(J.nz[:])
        # gradient and Hessian: local entries add up into global ones
        F_grad, dF = grad.map(n_rep, "serial")(W, p)
        f_grad = f_grad + ca.sum2(F_grad)
        grads.append(dF)
        grad_to.append(b.index.ravel())
        L = ca.reshape(lam_all[row0:row0 + ng * n_rep], ng, n_rep)
        H = hs.map(n_rep, "serial")(W, p, lam_f, L)
        hsp = hs.sparsity_out(0)
        hr, hc = (np.asarray(v) for v in hsp.get_triplet())
        reps = np.repeat(np.arange(n_rep), hr.size)
        gr, gc = b.index[reps, np.tile(hr, n_rep)], b.index[reps, np.tile(hc, n_rep)]
        hess_r.append(np.minimum(gr, gc))
        hess_c.append(np.maximum(gr, gc))
        hess.append(H.nz[:])
        row0 += ng * n_rep
    if row0 != n_all:
        raise ValueError(f"the blocks give {row0} rows, keep has {n_all}")
    g = ca.vertcat(*gs)[kept.tolist()]
    g_jac = ca.vertcat(*gs_jac)[kept.tolist()]

    # Jacobian of the kept rows
    jr, jc, jv = np.concatenate(jac_rows), np.concatenate(jac_cols), ca.vertcat(*jac_nz)
    new_row = np.full(n_all, -1)
    new_row[kept] = np.arange(kept.size)
    sel = np.flatnonzero(new_row[jr] >= 0)
    jsp, mapping = ca.Sparsity.triplet(kept.size, n_w, new_row[jr[sel]].tolist(), jc[sel].tolist(), True)
    order = np.argsort(np.asarray(mapping))
    jac_g = ca.MX(jsp, jv[sel[order].tolist()])
    # gradient
    gvec = ca.mtimes(_assembly(n_w, np.concatenate(grad_to)), ca.vertcat(*[ca.vec(gg) for gg in grads]))
    # Hessian (upper triangle): duplicates add up
    hr_all, hc_all = np.concatenate(hess_r), np.concatenate(hess_c)
    hsp, hmap = ca.Sparsity.triplet(n_w, n_w, hr_all.tolist(), hc_all.tolist(), True)
    hmap = np.asarray(hmap)
    hvec = ca.mtimes(_assembly(hsp.nnz(), hmap), ca.vertcat(*hess))
    hess_lag = ca.MX(hsp, hvec)

    nlp = {"x": w, "p": p, "f": f, "g": g}
    options = {
        "grad_f": ca.Function("nlp_grad_f", [w, p], [f_grad, gvec], ["x", "p"], ["f", "grad_f_x"]),
        "jac_g": ca.Function("nlp_jac_g", [w, p], [g_jac, jac_g], ["x", "p"], ["g", "jac_g_x"]),
        "hess_lag": ca.Function("nlp_hess_l", [w, p, lam_f, lam_g], [hess_lag],
                                ["x", "p", "lam_f", "lam_g"], ["hess_gamma_x_x"]),
    }
    return nlp, options, info
