"""The excavator model: compiled CasADi Functions of the paper's equations.

``Excavator(params)`` derives the symbolic model once (``dynamics``,
``stability``) and wraps it into CasADi Functions; models are cached per
parameter set, so ``Excavator.paper()`` twice costs one build. Every numeric
method accepts a single sample (shape (6,)) or, where noted, a batch.
"""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace

import casadi as ca
import numpy as np

from . import dynamics as dyn
from . import kinematics as kin
from .errors import SwingfreeError
from .params import ExcavatorParams
from .stability import body_moments, restoring_overturning

_I = list(kin.PASSIVE)
_II = list(kin.ACTUATED)


def _col(x, n: int) -> np.ndarray:
    """Time-major (N, n) or (n,) numpy input as a CasADi-friendly (n, N) array."""
    a = np.asarray(x, dtype=float)
    if a.ndim == 1:
        if a.shape[0] != n:
            raise ValueError(f"expected {n} values, got shape {a.shape}")
        return a[:, None]
    if a.shape[-1] != n:
        raise ValueError(f"expected shape (N, {n}), got {a.shape}")
    return a.T


def _out(dm, single: bool) -> np.ndarray:
    a = np.asarray(dm, dtype=float)
    return a[:, 0] if single else a.T

#: an empty hook (payload mass 0) is modelled as 1 g, which keeps M(q) regular; the sling's
#: own motion is mass-independent and its load on the machine negligible
EMPTY_HOOK_MASS = 1e-3

#: parameters a scenario changes (payload mass, sling length, support stiffness and damping);
#: ``Excavator.parametric`` takes them as a symbolic input so one NLP serves many scenarios
SCENARIO_PARAMS = ("m5", "L6x", "k", "b")


def _bind(fn: ca.Function, values) -> ca.Function:
    """``fn`` with its last input (the scenario parameters) fixed to ``values``."""
    args = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in() - 1)]
    outs = fn.call(args + [ca.DM(values)])
    return ca.Function(fn.name(), args, outs, fn.name_in()[:-1], fn.name_out())


def _cse(outputs: list) -> list:
    """Common subexpressions of several SX outputs eliminated together."""
    flat = ca.cse(ca.vertcat(*[ca.vec(o) for o in outputs]))
    out, k = [], 0
    for o in outputs:
        out.append(ca.reshape(flat[k:k + o.numel()], o.shape))
        k += o.numel()
    return out


def build_functions(params: ExcavatorParams) -> dict[str, ca.Function]:
    """Every model Function, each with the scenario parameters ``sp`` (SCENARIO_PARAMS) as last input."""
    sp = ca.SX.sym("sp", len(SCENARIO_PARAMS))
    p = SimpleNamespace(**{n: getattr(params, n) for n in params.names()})
    for i, name in enumerate(SCENARIO_PARAMS):
        setattr(p, name, sp[i])
    sym = dyn.build_symbolic(p)
    q, qd, qdd = sym.q, sym.qd, sym.qdd
    h = sym.V + sym.G
    f_raw = dyn.support_force_raw(p, sym)
    gap = dyn.contact_gap(p, sym)
    fn = {}

    def add(name, inputs, outputs, names_in=None, names_out=None):
        names_in = (names_in or [f"i{k}" for k in range(len(inputs))]) + ["sp"]
        names_out = names_out or [f"o{k}" for k in range(len(outputs))]
        fn[name] = ca.Function(name, inputs + [sp], outputs, names_in, names_out)
        return fn[name]

    add("mass_matrix", [q], [sym.M], ["q"])
    add("bias", [q, qd], [h], ["q", "qd"])
    add("support_forces", [q, qd], [f_raw, gap, sym.dy, sym.dyd], ["q", "qd"], ["f_raw", "gap", "dy", "dyd"])
    add("support_jacobian", [q], [sym.Js], ["q"])
    pk = 0.5 * p.k * ca.sumsqr(sym.dy)
    add("energy", [q, qd], [sym.T + sym.PG + pk], ["q", "qd"])
    moments = body_moments(p, sym)
    m_res, m_ov = restoring_overturning(moments)
    stab = add("stability", [q, qd, qdd], [m_res / m_ov, m_res, m_ov, moments], ["q", "qd", "qdd"],
               ["us", "m_res", "m_ov", "moments"])
    add("generalized_forces", [q, qd, qdd], [sym.M @ qdd + h], ["q", "qd", "qdd"])
    q_id = dyn.inverse_dynamics(p, sym)
    inv = add("inverse_dynamics", [q, qd, qdd], [ca.cse(q_id)], ["q", "qd", "qdd"])
    # the same M and V + G, read off the d'Alembert form (it is linear in qdd): far fewer operations
    mass_k = ca.Function("mass_kane", [q, sp], [ca.cse(ca.jacobian(q_id, qdd))])
    bias_k = ca.Function("bias_kane", [q, qd, sp], [ca.cse(inv(q, qd, ca.DM.zeros(6), sp))])

    # Passive/actuated split (16)-(17) with support forces selected by a contact mode.
    xp = ca.SX.sym("xp", 6)            # [theta1, theta5, s, theta1_d, theta5_d, s_d]
    qa = ca.SX.sym("qa", 3)
    qad = ca.SX.sym("qad", 3)
    qadd = ca.SX.sym("qadd", 3)
    mode = ca.SX.sym("mode", 2)        # 1 = support carries load, 0 = free
    fq = ca.vertcat(xp[0], qa, xp[1], xp[2])
    fqd = ca.vertcat(xp[3], qad, xp[4], xp[5])
    M_ = mass_k(fq, sp)
    f_raw_, gap_, dy_, dyd_ = fn["support_forces"](fq, fqd, sp)
    f_sup = mode * f_raw_
    gen_sup = -(fn["support_jacobian"](fq, sp).T @ f_sup)
    rhs_I = gen_sup[_I] - bias_k(fq, fqd, sp)[_I] - M_[_I, _II] @ qadd
    qdd_I = ca.solve(M_[_I, _I], rhs_I)
    xp_dot = ca.vertcat(xp[3:6], qdd_I)
    fqdd = ca.vertcat(qdd_I[0], qadd, qdd_I[1], qdd_I[2])
    dydd = ca.Function("dydd", [q, qd, qdd, sp], [ca.jtimes(sym.dyd, q, qd) + ca.jtimes(sym.dyd, qd, qdd)])
    force_rate = p.k * dyd_ + p.b * dydd(fq, fqd, fqdd, sp)
    tau_ = inv(fq, fqd, fqdd, sp)[_II]
    us_, mres_, mov_, mom_ = stab(fq, fqd, fqdd, sp)
    names_in = ["xp", "qa", "qad", "qadd", "mode"]
    args = [xp, qa, qad, qadd, mode]
    add("passive_rhs", args, _cse([xp_dot]), names_in, ["xp_dot"])
    add("passive_gaps", args, _cse([gap_, dy_, dyd_, force_rate]), names_in, ["gap", "dy", "dyd", "force_rate"])
    add("passive_outputs", args, _cse([qdd_I, tau_, us_, mres_, mov_, mom_, -f_sup, dy_, gap_]), names_in,
        ["qdd_passive", "tau", "us_dyn", "m_res", "m_ov", "moments", "normal_forces", "dy", "gap"])

    # Static stability (paper's u_s^st): undeformed base, payload vertical, at rest.
    q_st = ca.vertcat(0.0, qa, kin.theta5_vertical(p, ca.vertcat(0.0, qa)), 0.0)
    zero = ca.DM.zeros(6)
    add("static_stability", [qa], [stab(q_st, zero, zero, sp)[0]], ["qa"])

    # Equilibrium: gradient of P = P_G + P_k in z = [theta1, theta5, s] for fixed qa.
    z = ca.SX.sym("z", 3)
    pot = ca.Function("potential", [q, sp], [sym.PG + pk])(ca.vertcat(z[0], qa, z[1], z[2]), sp)
    grad = ca.gradient(pot, z)
    add("equilibrium", [z, qa], [grad, ca.jacobian(grad, z)], ["z", "qa"])
    return fn


@functools.lru_cache(maxsize=32)
def _ik_rates(geometry: ExcavatorParams) -> ca.Function:
    """``kinematics.ik_rates_function``, one per geometry: machines that differ in payload share it."""
    return kin.ik_rates_function(geometry)


class Excavator:
    """Planar 6-DOF excavator with spring-damper supports and a swinging point-mass payload.

    Parameters
    ----------
    params : ExcavatorParams
        Physical parameters (SI, radians).

    Notes
    -----
    Coordinates ``q = [theta1, theta2, theta3, theta4, theta5, s]``. The
    passive coordinates theta1, theta5, s (indices ``kinematics.PASSIVE``) are
    integrated; theta2..theta4 (``kinematics.ACTUATED``) are prescribed.
    """

    def __init__(self, params: ExcavatorParams):
        self.params = params
        self._geometry = None
        #: the same Functions with the scenario parameters SCENARIO_PARAMS as a last input ``sp``
        self.parametric = build_functions(params)
        self.scenario_values = np.array([getattr(params, n) for n in SCENARIO_PARAMS])
        f = {name: _bind(fn, self.scenario_values) for name, fn in self.parametric.items()}
        self._mass, self._bias, self._support = f["mass_matrix"], f["bias"], f["support_forces"]
        self._js, self._energy, self._stab = f["support_jacobian"], f["energy"], f["stability"]
        self._generalized, self._static, self._eq = f["generalized_forces"], f["static_stability"], f["equilibrium"]
        self.passive_rhs, self.passive_gaps, self.passive_outputs = (f["passive_rhs"], f["passive_gaps"],
                                                                     f["passive_outputs"])
        self.ik_rates = _ik_rates(self.geometry())

    # ------------------------------------------------------------------ construction
    def geometry(self) -> ExcavatorParams:
        """These parameters with SCENARIO_PARAMS at the paper's values: the key of what they do not change."""
        if self._geometry is None:
            paper = ExcavatorParams.paper()
            self._geometry = self.params.replace(**{k: getattr(paper, k) for k in SCENARIO_PARAMS})
        return self._geometry

    @classmethod
    def paper(cls, **overrides: float) -> "Excavator":
        """The paper's machine (Table 1), with parameters replaced by ``overrides`` (SI, rad)."""
        return cls.from_params(ExcavatorParams.paper(**overrides))

    @staticmethod
    @functools.lru_cache(maxsize=32)
    def from_params(params: ExcavatorParams) -> "Excavator":
        """The model for ``params``, built once per parameter set and cached."""
        return Excavator(params)

    def with_payload_fraction(self, fraction: float) -> "Excavator":
        """The same machine with ``fraction`` of its payload mass (0: an empty hook)."""
        return Excavator.from_params(self.params.replace(m5=max(fraction * self.params.m5, EMPTY_HOOK_MASS)))

    def with_sling_scaled(self, factor: float) -> "Excavator":
        """The same machine with the sling ``factor`` times as long (1.2: 20 % longer)."""
        return Excavator.from_params(self.params.replace(L6x=factor * self.params.L6x))

    def without_payload(self) -> "Excavator":
        """The same machine with an empty hook (EMPTY_HOOK_MASS)."""
        return Excavator.from_params(self.params.replace(m5=EMPTY_HOOK_MASS))

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q) -> np.ndarray:
        """Mass matrix M(q), shape (6, 6) [kg, kg m, kg m^2]."""
        return np.asarray(self._mass(np.asarray(q, dtype=float)))

    def bias(self, q, qd) -> np.ndarray:
        """V(q, qd) + G(q), shape (6,): Coriolis, centrifugal and gravity terms, no support forces."""
        return np.asarray(self._bias(np.asarray(q, float), np.asarray(qd, float))).ravel()

    def generalized_forces(self, q, qd, qdd) -> np.ndarray:
        """Left side of (15), M qdd + V + G, shape (6,): the forces needed for acceleration qdd."""
        return np.asarray(self._generalized(*(np.asarray(v, float) for v in (q, qd, qdd)))).ravel()

    def support_forces(self, q, qd, unilateral: bool = True) -> np.ndarray:
        """Spring-damper forces [F_A, F_B] [N] per (14), negative in compression.

        With ``unilateral`` a support that lifted off, or whose damper would
        pull the ground, carries zero force.
        """
        f_raw, gap, _, _ = self._support(np.asarray(q, float), np.asarray(qd, float))
        f = np.asarray(f_raw).ravel()
        if unilateral:
            f = np.where(np.asarray(gap).ravel() < 0.0, f, 0.0)
        return f

    def support_generalized_forces(self, q, qd, unilateral: bool = True) -> np.ndarray:
        """Generalized forces of the supports on q, -J_s(q)^T [F_A, F_B], shape (6,)."""
        js = np.asarray(self._js(np.asarray(q, float)))
        return -js.T @ self.support_forces(q, qd, unilateral)

    def support_deformations(self, q) -> np.ndarray:
        """[dy_A, dy_B] [m], equations (9)-(10); positive means lifted off."""
        return np.array(kin.support_deformations(self.params, np.asarray(q, float)), dtype=float)

    def energy(self, q, qd) -> float:
        """Total mechanical energy T + P_G + P_k [J] (supports as bilateral springs)."""
        return float(self._energy(np.asarray(q, float), np.asarray(qd, float)))

    def torques(self, q, qd, qdd) -> np.ndarray:
        """Driving torques [tau2, tau3, tau4] [N m] from (17), shape (3,)."""
        return self.generalized_forces(q, qd, qdd)[_II]

    # ------------------------------------------------------------------ stability
    def stability(self, q, qd, qdd) -> float:
        """Dynamic overturning stability coefficient u_s^dyn = M_res / M_ov (18)."""
        return float(self._stab(*(np.asarray(v, float) for v in (q, qd, qdd)))[0])

    def moments(self, q, qd, qdd) -> dict:
        """M_res, M_ov [N m] and the net moment of each body about B (positive restoring)."""
        _, m_res, m_ov, mom = self._stab(*(np.asarray(v, float) for v in (q, qd, qdd)))
        return {"m_res": float(m_res), "m_ov": float(m_ov),
                **{b: float(m) for b, m in zip(kin.BODIES, np.asarray(mom).ravel())}}

    def static_stability(self, q_or_qa) -> float | np.ndarray:
        """Static coefficient u_s^st for the arm pose of ``q`` (6,) or ``qa`` (3,) or a batch (N, 3).

        Base undeformed, payload hanging vertically under P, all at rest.
        """
        a = np.asarray(q_or_qa, dtype=float)
        if a.shape[-1] == 6:
            a = a[..., _II]
        single = a.ndim == 1
        return float(self._static(a)) if single else np.asarray(self._static(a.T)).ravel()

    # ------------------------------------------------------------------ kinematics
    def points(self, q) -> dict:
        """Name -> (x, y) [m] of every named point (C1, E, C2, F, C3, G, C4, H, P, R, A, B)."""
        pts = kin.points(self.params, np.asarray(q, dtype=float))
        return {k: (float(v[0]), float(v[1])) for k, v in pts.items()}

    def inverse_kinematics(self, x_H, y_H, phi) -> np.ndarray:
        """[theta2, theta3, theta4] [rad] putting H at (x_H, y_H) [m] with bucket angle phi [rad]."""
        return kin.inverse_kinematics(self.params, x_H, y_H, phi)

    # ------------------------------------------------------------------ equilibrium
    def equilibrium(self, qa) -> np.ndarray:
        """Static equilibrium q (6,) for actuated angles ``qa``: theta1, s from grad P = 0 (5), payload vertical."""
        qa = np.asarray(qa, dtype=float)
        z0 = np.array([0.0, float(kin.theta5_vertical(self.params, np.r_[0.0, qa])), 0.0])

        def fun(z):
            g, jac = self._eq(z, qa)
            return np.asarray(g).ravel(), np.asarray(jac)

        import scipy.optimize  # here, not at import: only a simulation's start needs it

        sol = scipy.optimize.root(fun, z0, jac=True, method="hybr", options={"xtol": 1e-13})
        weight = self.params.g * sum(getattr(self.params, f"m{i}") for i in range(1, 6))
        if np.max(np.abs(sol.fun)) > 1e-9 * weight:
            raise SwingfreeError(f"static equilibrium not found for qa = {qa}: {sol.message}")
        t1, t5, s = sol.x
        t5 = math.remainder(t5, 2 * math.pi)
        return np.array([t1, qa[0], qa[1], qa[2], t5, s])

    def swing_angle(self, q) -> np.ndarray | float:
        """Sling angle from the vertical [rad], wrapped to (-pi, pi]; q (6,) or (N, 6)."""
        a = np.asarray(q, dtype=float)
        ang = kin.sling_angle(self.params, a.T if a.ndim == 2 else a)
        return np.angle(np.exp(1j * ang)) if np.ndim(ang) else math.remainder(float(ang), 2 * math.pi)
