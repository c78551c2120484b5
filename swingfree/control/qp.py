"""A QP declared by name from CasADi expressions, and a fixed-iteration interior point method that solves it
inside a Function.

``NamedQP`` is how the generated controller (``update``) states its tracking QP, as do-mpc and acados
state theirs: named blocks of decision variables, named quadratic cost terms (a weight and a residual
affine in the variables) and named rows ``lo <= G v + c <= hi`` (the box bounds are rows too). The
matrices are assembled from those expressions (CasADi MX), so every row of the QP is found by its name
(``NamedQP.row_slices``) and nothing is placed by hand-counted index arithmetic.

``ipm`` solves it by a primal-dual interior point method with a *fixed* number of Newton steps (fixed
centering, the step cut at 99 % of the way to the boundary), written as CasADi expressions: a bounded
piece of straight-line code that CasADi generates as C, with static memory. Chosen by measurement
(``docs/generated_controller.md``): IPOPT and qpOASES cannot be generated; CasADi's ``qrqp`` can, but on
this controller's QPs it took 112 and 1000+ iterations without converging on two of four (where qpOASES
succeeded) and its generated code returns an error for any QP it does not solve, which would fail the
whole update; a fixed-iteration ADMM (the OSQP iteration) was still 0.3-1.5 off qpOASES' solution after
400 iterations (the condensed Hessian's condition number is ~2e8). The IPM's 25 steps reach qpOASES'
solution to 1e-10 on the same QPs. The variables are scaled to a unit Hessian diagonal and the rows to unit
norm first.
"""

from __future__ import annotations

import contextlib
import os
import sys
from dataclasses import dataclass

import casadi as ca
import numpy as np

#: a bound beyond this is no bound (finite, so that the iteration's arithmetic stays finite)
BIG = 1e20


class Layout:
    """Named slices of one flat vector (CasADi or numpy): ``fields`` is a sequence of (name, shape)."""

    def __init__(self, fields):
        self.fields = {}
        off = 0
        for name, shape in fields:
            shape = (shape,) if isinstance(shape, int) else tuple(shape)
            n = int(np.prod(shape))
            self.fields[name] = (off, shape, n)
            off += n
        self.size = off

    def get(self, vec, name: str):
        """The named part of ``vec`` (a column for 1-D fields, a matrix column-major for 2-D ones)."""
        off, shape, n = self.fields[name]
        part = vec[off:off + n]
        if len(shape) == 1:
            return part
        if isinstance(part, np.ndarray):
            return part.reshape(shape, order="F")
        return ca.reshape(part, shape[0], shape[1])

    def pack(self, values: dict, module=ca):
        """One flat vector of every field from ``values`` (name -> array or expression) in the layout's order."""
        parts = []
        for name, (_, _shape, n) in self.fields.items():
            v = values[name]
            if module is ca:
                part = ca.vec(v) if not isinstance(v, (float, int)) else ca.DM([v])
                if part.numel() != n:
                    raise ValueError(f"Layout field {name}: expected {n} values, got {part.numel()}")
                parts.append(part)
            else:
                parts.append(np.asarray(v, float).reshape(n, order="F"))
        return ca.vertcat(*parts) if module is ca else np.concatenate(parts)

    def names(self) -> list:
        """Every field's name, in order."""
        return list(self.fields)


@dataclass
class _Rows:
    name: str
    G: object      # (m, nv) MX
    lo: object     # (m,) MX or DM: lower bounds of G v (the constant moved to the bounds)
    hi: object
    kind: str      # "eq", "lo", "hi" or "both": which bounds exist (known when the QP is declared)


def _kind(lo, hi) -> str:
    """Which sides of ``lo <= . <= hi`` are bounds (scalars +-BIG are none; anything else is one)."""
    free_lo = np.isscalar(lo) and lo <= -BIG
    free_hi = np.isscalar(hi) and hi >= BIG
    if np.isscalar(lo) and np.isscalar(hi) and lo == hi:
        return "eq"
    return "both" if not (free_lo or free_hi) else ("hi" if free_lo else "lo")


class NamedQP:
    """``min 1/2 v' H v + g' v  s.t.  lo <= A v <= hi, lbx <= v <= ubx`` built from named pieces.

    Parameters
    ----------
    variables : sequence of (name, size)
        The decision variables' blocks, in order.
    """

    def __init__(self, variables):
        self.layout = Layout(variables)
        self.nv = self.layout.size
        self.H = ca.MX(self.nv, self.nv)
        self.g = ca.MX(self.nv, 1)
        self.costs: list[str] = []
        self.rows: list[_Rows] = []

    def index(self, name: str) -> slice:
        """The variables of block ``name``."""
        off, _, n = self.layout.fields[name]
        return slice(off, off + n)

    def add_cost(self, name: str, weight, M, c) -> None:
        """A cost term ``weight * |M v + c|^2`` (M (m, nv), c (m,))."""
        self.H += 2 * weight * ca.mtimes(M.T, M)
        self.g += 2 * weight * ca.mtimes(M.T, c)
        self.costs.append(name)

    def add_quadratic(self, name: str, H, g) -> None:
        """A cost term ``1/2 v' H v + g' v`` given as its Hessian (nv, nv) and gradient (nv,)."""
        self.H += H
        self.g += g
        self.costs.append(name)

    def _select(self, var: str) -> ca.DM:
        sl = self.index(var)
        e = ca.DM.zeros(sl.stop - sl.start, self.nv)
        for i in range(sl.stop - sl.start):
            e[i, sl.start + i] = 1.0
        return e

    def add_linear(self, name: str, weight, var: str) -> None:
        """A cost term ``weight * sum(v_var) + |v_var|^2 / 2`` on a block (an L1 penalty with a quadratic
        regularisation, for slacks >= 0)."""
        e = self._select(var)
        self.H += ca.mtimes(e.T, e)
        self.g += weight * ca.mtimes(e.T, ca.DM.ones(e.shape[0]))
        self.costs.append(name)

    def add_rows(self, name: str, G, c, lo, hi) -> None:
        """Rows ``lo <= G v + c <= hi`` (G (m, nv); lo, hi (m,) or scalars; the scalars +-BIG: no bound)."""
        m = G.shape[0]
        kind = _kind(lo, hi)
        lo_v = lo * ca.DM.ones(m) if np.isscalar(lo) else lo
        hi_v = hi * ca.DM.ones(m) if np.isscalar(hi) else hi
        self.rows.append(_Rows(name, G, lo_v - c, hi_v - c, kind))

    def bound(self, var: str, lo, hi) -> None:
        """Box bounds of a block (lo, hi: its size, or scalars; +-BIG: none), as rows named ``var``."""
        e = self._select(var)
        self.add_rows(var, ca.MX(e), 0.0, lo, hi)

    def row_slices(self) -> dict:
        """name -> the rows' slice in ``matrices()``'s A."""
        out, off = {}, 0
        for r in self.rows:
            out[r.name] = slice(off, off + r.G.shape[0])
            off += r.G.shape[0]
        return out

    def matrices(self) -> dict:
        """H, g, A, lba, uba (the box bounds are rows) as MX, for any QP solver."""
        return {"h": self.H, "g": self.g, "a": ca.vertcat(*[r.G for r in self.rows]),
                "lba": ca.vertcat(*[r.lo for r in self.rows]), "uba": ca.vertcat(*[r.hi for r in self.rows])}

    def standard(self) -> dict:
        """The QP as ``min 1/2 v'Hv + g'v s.t. E v = b, G v <= w``: only the rows' existing sides."""
        E, b, G, w = [], [], [], []
        for r in self.rows:
            if r.kind == "eq":
                E.append(r.G)
                b.append(r.lo)
            if r.kind in ("hi", "both"):
                G.append(r.G)
                w.append(r.hi)
            if r.kind in ("lo", "both"):
                G.append(-r.G)
                w.append(-r.lo)
        E, b = (ca.vertcat(*E), ca.vertcat(*b)) if E else (ca.MX(0, self.nv), ca.MX(0, 1))
        return {"h": self.H, "g": self.g, "E": E, "b": b, "G": ca.vertcat(*G),
                "w": ca.vertcat(*w)}


@dataclass(frozen=True)
class IPMSettings:
    """The fixed-iteration primal-dual interior point method (dimensionless after the scaling)."""

    iterations: int = 25    #: Newton iterations per update (fixed: the solve is bounded)
    mehrotra: bool = False  #: Mehrotra's predictor-corrector (False: a fixed centering; measured slower here)
    centering: float = 0.1  #: the barrier's reduction per step without Mehrotra's (sigma)
    to_boundary: float = 0.99  #: fraction of the step to the boundary of s, z >= 0
    #: the duality measure (scaled) below which the iterate is kept: a converged iterate's z / s overflows and its
    #: next step is nan (measured: 0 of 4 of a corner's end-phase QPs finite after 25 steps without it)
    mu_floor: float = 1e-14

    def __post_init__(self):
        from ..errors import SwingfreeError

        if not (isinstance(self.iterations, int) and not isinstance(self.iterations, bool)
                and 1 <= self.iterations <= 1000):
            raise SwingfreeError(f"IPMSettings.iterations = {self.iterations!r}: expected a whole number in "
                                 "[1, 1000]")
        if not isinstance(self.mehrotra, bool):
            raise SwingfreeError(f"IPMSettings.mehrotra = {self.mehrotra!r}: expected true or false")
        if not (isinstance(self.mu_floor, (int, float)) and 0 <= self.mu_floor < 1):
            raise SwingfreeError(f"IPMSettings.mu_floor = {self.mu_floor!r}: expected a number in [0, 1)")
        for name in ("centering", "to_boundary"):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and 0 < v < 1):
                raise SwingfreeError(f"IPMSettings.{name} = {v!r}: expected a number in (0, 1)")


def _newton_step(sp_H, sp_E, sp_G, settings: IPMSettings) -> ca.Function:
    """One Mehrotra predictor-corrector step of the primal-dual IPM as an SX Function (straight-line code that
    exploits the rows' sparsity): (H, g, E, b, G, w, x, y, s, z) -> (x, y, s, z)."""
    H, E, G = ca.SX.sym("H", sp_H), ca.SX.sym("E", sp_E), ca.SX.sym("G", sp_G)
    nv, ne, ni = sp_H.size1(), sp_E.size1(), sp_G.size1()
    g, b, w = ca.SX.sym("g", nv), ca.SX.sym("b", ne), ca.SX.sym("w", ni)
    x, y, s, z = ca.SX.sym("x", nv), ca.SX.sym("y", ne), ca.SX.sym("s", ni), ca.SX.sym("z", ni)
    mu = ca.dot(s, z) / ni
    r_d = ca.mtimes(H, x) + g + ca.mtimes(E.T, y) + ca.mtimes(G.T, z)
    r_e = ca.mtimes(E, x) - b
    r_i = ca.mtimes(G, x) + s - w
    Hb = H + ca.mtimes(G.T, ca.mtimes(ca.diag(z / s), G))
    if ne:
        K = ca.blockcat([[Hb, E.T], [E, -1e-10 * ca.SX.eye(ne)]])  # regularised: rank-deficient rows solvable

        def solve(rhs):
            return ca.solve(K, rhs)
    else:
        L = ca.chol(Hb).T  # Hb = L L' (positive definite)

        def solve(rhs):
            return ca.solve(L.T, ca.solve(L, rhs))

    def direction(rc):
        q = (rc + z * r_i) / s
        d = solve(ca.vertcat(-r_d - ca.mtimes(G.T, q), -r_e)) if ne else solve(-r_d - ca.mtimes(G.T, q))
        dx, dy = d[:nv], d[nv:]
        ds = -r_i - ca.mtimes(G, dx)
        dz = (rc - z * ds) / s
        a_s = ca.mmin(ca.if_else(ds < 0, -s / ds, 1e20))
        a_z = ca.mmin(ca.if_else(dz < 0, -z / dz, 1e20))
        return dx, dy, ds, dz, ca.fmin(a_s, a_z)

    _, _, ds_a, dz_a, a_a = direction(-s * z)  # the affine (predictor) direction
    a_a = ca.fmin(1.0, a_a)
    mu_a = ca.dot(s + a_a * ds_a, z + a_a * dz_a) / ni
    sigma = ca.fmin(ca.fmax((mu_a / mu) ** 3, 0.0), 1.0) if settings.mehrotra else settings.centering
    corr = ds_a * dz_a if settings.mehrotra else 0
    dx, dy, ds, dz, a_max = direction(sigma * mu - s * z - corr)
    a = ca.fmin(1.0, settings.to_boundary * a_max)
    new = [x + a * dx, y + a * dy, s + a * ds, z + a * dz]
    # converged (mu at the floor: z / s would overflow to nan in the next step) or not finite: keep the iterate
    finite = ca.fabs(sum(ca.sum1(ca.fabs(v)) for v in new)) < 1e300  # (false for nan)
    go = ca.logic_and(mu > settings.mu_floor, finite)
    old = [x, y, s, z]
    return ca.Function("sf_ipm_step", [H, g, E, b, G, w, x, y, s, z],
                       [ca.if_else(go, n, o) for n, o in zip(new, old)])


def ipm(qp: dict, settings: IPMSettings) -> dict:
    """The QP ``qp`` (``NamedQP.standard()``) solved by ``settings.iterations`` primal-dual Newton steps.

    A cold start every time (v = 0, slacks >= 1, unit multipliers), a fixed centering, the step cut to
    ``to_boundary`` of the way to s, z = 0; the variables scaled to a unit Hessian diagonal, the rows to unit
    norm. Returns v (nv,), the largest violation of the rows (their units), the duality measure mu and the
    dual residual.
    """
    H, g, E, b, G, w = (qp[n] for n in ("h", "g", "E", "b", "G", "w"))
    nv, ne, ni = H.shape[0], E.shape[0], G.shape[0]
    d = 1.0 / ca.sqrt(ca.fmax(ca.diag(H), 1e-8))
    c = 1.0 / ca.fmax(ca.sum1(ca.diag(H) * d * d) / nv, 1e-12)
    Hs, gs = H * ca.mtimes(d, d.T) * c, g * d * c

    def rows(M, rhs):
        Ms = M * ca.repmat(d.T, M.shape[0], 1)
        nrm = ca.sqrt(ca.sum2(Ms * Ms))
        nrm = ca.if_else(nrm > 1e-12, nrm, 1.0)
        return Ms / ca.repmat(nrm, 1, nv), rhs / nrm

    Es, bs = rows(E, b) if ne else (E, b)
    Gs, ws = rows(G, w)
    step = _newton_step(Hs.sparsity(), Es.sparsity(), Gs.sparsity(), settings)
    x, y = ca.MX.zeros(nv), ca.MX.zeros(ne)
    s, z = ca.fmax(ws, 1.0), ca.MX.ones(ni)
    for _ in range(settings.iterations):
        x, y, s, z = step(Hs, gs, Es, bs, Gs, ws, x, y, s, z)
    v = x * d
    viol = ca.mmax(ca.fmax(ca.mtimes(Gs, x) - ws, 0))
    if ne:
        viol = ca.fmax(viol, ca.mmax(ca.fabs(ca.mtimes(Es, x) - bs)))
    dual = ca.mmax(ca.fabs(ca.mtimes(Hs, x) + gs + ca.mtimes(Es.T, y) + ca.mtimes(Gs.T, z)))
    return {"v": v, "primal": viol, "mu": ca.dot(s, z) / ni, "dual": dual}


@contextlib.contextmanager
def quiet_stdout():
    """Silence the C library's standard output (file descriptor 1) for a moment."""
    sys.stdout.flush()
    try:
        saved = os.dup(1)
    except OSError:  # no file descriptor 1 (embedded use): nothing to silence
        yield
        return
    try:
        with open(os.devnull, "w") as null:
            os.dup2(null.fileno(), 1)
            yield
    finally:
        os.dup2(saved, 1)
        os.close(saved)
