"""The slewing excavator: compiled CasADi Functions of the 3-D model, behind the planar model's interface.

``SlewingExcavator(params)`` derives the symbolic model once (``slewing.dynamics``,
``slewing.stability``) and wraps it into CasADi SX Functions (common
subexpressions eliminated); ``SlewingExcavator.paper()`` caches the paper's
machine. Coordinates ``q = [theta1..theta5, s, phi, theta0, psi]``
(``slewing.kinematics``); numeric methods take single samples, shape (9,).
"""

from __future__ import annotations

import functools
import math
from types import SimpleNamespace

import casadi as ca
import numpy as np
import scipy.optimize

from ..errors import SwingfreeError
from ..model import SCENARIO_PARAMS
from ..params import ExcavatorParams
from . import dynamics as dyn3
from . import kinematics as kin3
from .params import SlewingParams
from .stability import STABILITY_BODIES, edge_moments, restoring_overturning

_I = list(kin3.PASSIVE)
_II = list(kin3.ACTUATED)


def full_coordinates(passive, active) -> ca.SX:
    """q (kinematics.N,) from its passive (kinematics.PASSIVE order) and actuated (ACTUATED) parts."""
    out = [None] * kin3.N
    for k, i in enumerate(_I):
        out[i] = passive[k]
    for k, i in enumerate(_II):
        out[i] = active[k]
    return ca.vertcat(*out)


def _cse(outputs: list) -> list:
    """Common subexpressions of several SX outputs eliminated together."""
    flat = ca.cse(ca.vertcat(*[ca.vec(o) for o in outputs]))
    out, k = [], 0
    for o in outputs:
        out.append(ca.reshape(flat[k:k + o.numel()], o.shape))
        k += o.numel()
    return out


class _ScenarioView:
    """``params`` with the planar scenario parameters (``model.SCENARIO_PARAMS``) replaced by CasADi symbols."""

    def __init__(self, params: SlewingParams, symbols: ca.SX):
        self._params = params
        self.planar = SimpleNamespace(**{n: getattr(params.planar, n) for n in params.planar.names()})
        for i, name in enumerate(SCENARIO_PARAMS):
            setattr(self.planar, name, symbols[i])

    def __getattr__(self, name):
        return getattr(self._params, name)


def _bind(fn: ca.Function, values) -> ca.Function:
    """``fn`` with its last input (the scenario parameters) fixed to ``values``."""
    args = [ca.SX.sym(fn.name_in(i), fn.sparsity_in(i)) for i in range(fn.n_in() - 1)]
    return ca.Function(fn.name(), args, fn.call(args + [ca.DM(values)]), fn.name_in()[:-1], fn.name_out())


def build_functions(params: SlewingParams) -> dict[str, ca.Function]:
    """Every Function of the 3-D model, by name, each with the scenario parameters ``sp`` (m5, L6x, k, b
    of ``model.SCENARIO_PARAMS``) as its last input; the other parameters are constants."""
    spv = ca.SX.sym("sp", len(SCENARIO_PARAMS))
    sp = _ScenarioView(params, spv)
    sym = dyn3.build_symbolic(sp)
    q, qd, qdd = sym.q, sym.qd, sym.qdd
    fn = {}

    def add(name, inputs, names_in, outputs, names_out):
        fn[name] = ca.Function(name, [*inputs, spv], _cse(outputs), [*names_in, "sp"], names_out)
        return lambda *args: fn[name](*args, spv)

    add("mass_matrix", [q], ["q"], [sym.M], ["M"])
    add("bias", [q, qd], ["q", "qd"], [sym.V + sym.G], ["h"])
    f_raw = dyn3.support_force_raw(sp, sym)
    add("support_forces", [q, qd], ["q", "qd"], [f_raw, dyn3.contact_gap(sp, sym), sym.dy, sym.dyd],
        ["f_raw", "gap", "dy", "dyd"])
    add("support_jacobian", [q], ["q"], [sym.Js], ["Js"])
    dydd = ca.jtimes(sym.dyd, q, qd) + ca.jtimes(sym.dyd, qd, qdd)
    add("support_rates", [q, qd, qdd], ["q", "qd", "qdd"], [sym.dyd, dydd, 0.5 * sp.planar.k * sym.dyd +
        0.5 * sp.planar.b * dydd], ["dyd", "dydd", "force_rate"])
    pk = 0.25 * sp.planar.k * ca.sumsqr(sym.dy)
    add("energy", [q, qd], ["q", "qd"], [sym.T + sym.PG + pk, sym.T], ["E", "T"])
    q_id = dyn3.inverse_dynamics(sp, sym)
    inv = add("inverse_dynamics", [q, qd, qdd], ["q", "qd", "qdd"], [q_id], ["tau"])
    moments = edge_moments(sp, sym)
    m_res, m_ov = restoring_overturning(moments)
    us = m_res / m_ov
    stab = add("stability", [q, qd, qdd], ["q", "qd", "qdd"], [ca.mmin(us), us, m_res, m_ov, moments],
               ["us_dyn", "us_edges", "m_res", "m_ov", "moments"])
    pts = ca.horzcat(*[sym.points[n] for n in kin3.POINTS]).T
    add("points", [q], ["q"], [pts], ["points"])

    # Passive/actuated split with the tyre forces selected by a contact mode (1 = carries load).
    npas = len(_I)
    xp = ca.SX.sym("xp", 2 * npas)      # [theta1, theta5, s, phi, psi, and their rates]
    qa, qad, qadd = (ca.SX.sym(n, len(_II)) for n in ("qa", "qad", "qadd"))
    mode = ca.SX.sym("mode", len(kin3.SUPPORTS))

    fq, fqd = full_coordinates(xp[:npas], qa), full_coordinates(xp[npas:], qad)
    mass_k = ca.Function("mass_kane", [q, spv], [ca.cse(ca.jacobian(q_id, qdd))])(fq, spv)
    bias_k = inv(fq, fqd, ca.DM.zeros(kin3.N))
    f_sup = mode * ca.Function("f", [q, qd, spv], [f_raw])(fq, fqd, spv)
    gen_sup = -(ca.Function("js", [q, spv], [sym.Js])(fq, spv).T @ f_sup)
    qdd_I = ca.solve(mass_k[_I, _I], gen_sup[_I] - bias_k[_I] - mass_k[_I, _II] @ qadd)
    fqdd = full_coordinates(qdd_I, qadd)
    us_, _, _, _, _ = stab(fq, fqd, fqdd)
    args, names = [xp, qa, qad, qadd, mode], ["xp", "qa", "qad", "qadd", "mode"]
    add("passive_rhs", args, names, [ca.vertcat(xp[npas:], qdd_I)], ["xp_dot"])
    add("passive_outputs", args, names, [qdd_I, inv(fq, fqd, fqdd)[_II], us_, -f_sup],
        ["qdd_passive", "tau", "us_dyn", "normal_forces"])

    # Static stability: level undeformed base, payload hanging vertically, all at rest.
    qa_s = ca.SX.sym("qa", len(_II))
    t5 = -math.pi / 2 - sp.planar.delta - (qa_s[0] + qa_s[1] + qa_s[2])
    q_st = full_coordinates(ca.vertcat(0.0, t5, 0.0, 0.0, 0.0), qa_s)
    zero = ca.DM.zeros(kin3.N)
    out = stab(q_st, zero, zero)
    add("static_stability", [qa_s], ["qa"], [out[0], out[1], out[4]], ["us_st", "us_edges", "moments"])
    return fn


class SlewingExcavator:
    """The 9-DOF slewing excavator on four tyres with a spherical-pendulum payload.

    Parameters
    ----------
    params : SlewingParams
        Physical parameters (SI, radians).

    Notes
    -----
    ``q = [theta1, theta2, theta3, theta4, theta5, s, phi, theta0, psi]``; passive
    ``kinematics.PASSIVE`` (pitch, in-plane swing, heave, roll, out-of-plane swing),
    actuated ``kinematics.ACTUATED`` (boom, stick, bucket, slew).
    """

    def __init__(self, params: SlewingParams):
        self.params = params
        #: every Function with the scenario parameters (m5, L6x, k, b) as a last input ``sp``
        self.parametric = build_functions(params)
        self.scenario_values = np.array([getattr(params.planar, n) for n in SCENARIO_PARAMS])
        #: the same Functions for these parameters, by name
        self.functions = {name: _bind(fn, self.scenario_values) for name, fn in self.parametric.items()}
        f = self.functions
        self.passive_rhs, self.passive_outputs = f["passive_rhs"], f["passive_outputs"]

    @classmethod
    def paper(cls, **overrides: float) -> "SlewingExcavator":
        """The paper's machine made 3-D (``slewing_machine.toml``), with 3-D fields replaced by ``overrides``."""
        return cls.from_params(SlewingParams.paper(**overrides))

    @staticmethod
    @functools.lru_cache(maxsize=8)
    def from_params(params: SlewingParams) -> "SlewingExcavator":
        """The model for ``params``, built once per parameter set and cached."""
        return SlewingExcavator(params)

    @staticmethod
    def embed(q_planar, theta0: float = 0.0, phi: float = 0.0, psi: float = 0.0) -> np.ndarray:
        """The 3-D coordinates (9,) of planar coordinates (6,) with slew, roll and out-of-plane swing [rad]."""
        return np.r_[np.asarray(q_planar, float), phi, theta0, psi]

    @property
    def planar_params(self) -> ExcavatorParams:
        """The planar machine these parameters extend."""
        return self.params.planar

    def _call(self, name, *args):
        return self.functions[name](*(np.asarray(a, dtype=float) for a in args))

    # ------------------------------------------------------------------ dynamics
    def mass_matrix(self, q) -> np.ndarray:
        """Mass matrix M(q), shape (9, 9) [kg, kg m, kg m^2]."""
        return np.asarray(self._call("mass_matrix", q))

    def bias(self, q, qd) -> np.ndarray:
        """V(q, qd) + G(q), shape (9,): Coriolis, centrifugal and gravity terms, no support forces."""
        return np.asarray(self._call("bias", q, qd)).ravel()

    def generalized_forces(self, q, qd, qdd) -> np.ndarray:
        """M qdd + V + G, shape (9,), by the d'Alembert form (the forces needed for acceleration qdd)."""
        return np.asarray(self._call("inverse_dynamics", q, qd, qdd)).ravel()

    def torques(self, q, qd, qdd) -> np.ndarray:
        """Driving torques [tau2, tau3, tau4, tau0] [N m] of the actuated joints, shape (4,)."""
        return self.generalized_forces(q, qd, qdd)[_II]

    def support_forces(self, q, qd, unilateral: bool = True) -> np.ndarray:
        """Tyre forces (4,) [N], order ``kinematics.SUPPORTS``, negative in compression (zero if lifted off)."""
        f_raw, gap, _, _ = self._call("support_forces", q, qd)
        f = np.asarray(f_raw).ravel()
        return np.where(np.asarray(gap).ravel() < 0.0, f, 0.0) if unilateral else f

    def support_jacobian(self, q) -> np.ndarray:
        """d dy / dq of the four tyre deformations, shape (4, 9)."""
        return np.asarray(self._call("support_jacobian", q))

    def support_generalized_forces(self, q, qd, unilateral: bool = True) -> np.ndarray:
        """Generalized forces of the tyres on q, -J_s(q)^T F_s, shape (9,)."""
        return -self.support_jacobian(q).T @ self.support_forces(q, qd, unilateral)

    def support_deformations(self, q) -> np.ndarray:
        """Tyre deformations dy (4,) [m], order ``kinematics.SUPPORTS``; positive means lifted off."""
        return np.asarray(self._call("support_forces", q, np.zeros(kin3.N))[2]).ravel()

    def energy(self, q, qd) -> float:
        """Total mechanical energy T + P_G + P_k [J] (tyres as bilateral springs)."""
        return float(self._call("energy", q, qd)[0])

    def kinetic_energy(self, q, qd) -> float:
        """Kinetic energy T [J]."""
        return float(self._call("energy", q, qd)[1])

    # ------------------------------------------------------------------ stability
    def stability(self, q, qd, qdd) -> float:
        """Dynamic overturning coefficient u_s^dyn [-]: the minimum of M_res / M_ov over the four edges."""
        return float(self._call("stability", q, qd, qdd)[0])

    def edge_stability(self, q, qd, qdd) -> dict:
        """Per edge u_s, M_res, M_ov (each (4,), order ``kinematics.EDGES``), body moments (4, 5), critical edge."""
        _, us, m_res, m_ov, mom = self._call("stability", q, qd, qdd)
        us = np.asarray(us).ravel()
        return {"us": us, "m_res": np.asarray(m_res).ravel(), "m_ov": np.asarray(m_ov).ravel(),
                "moments": np.asarray(mom), "bodies": STABILITY_BODIES,
                "critical": kin3.EDGES[int(np.argmin(us))]}

    def static_stability(self, qa) -> float:
        """Static u_s^st for qa = [theta2, theta3, theta4, theta0]: level base, payload vertical, at rest."""
        return float(self._call("static_stability", qa)[0])

    # ------------------------------------------------------------------ equilibrium
    def full_q(self, passive, qa) -> np.ndarray:
        """q (9,) from the passive [theta1, theta5, s, phi, psi] and actuated [theta2, theta3, theta4, theta0]."""
        q = np.zeros(kin3.N)
        q[_I], q[_II] = passive, qa
        return q

    def equilibrium(self, qa) -> np.ndarray:
        """Static equilibrium q (9,) on the (bilateral) tyres for qa = [theta2, theta3, theta4, theta0], at rest."""
        qa = np.asarray(qa, dtype=float)
        p, zeros = self.params.planar, np.zeros(kin3.N)

        def residual(z):
            q = self.full_q(z, qa)
            return (self.support_generalized_forces(q, zeros, unilateral=False) - self.bias(q, zeros))[_I]

        z0 = np.array([0.0, -math.pi / 2 - p.delta - qa[:3].sum(), 0.0, 0.0, 0.0])
        sol = scipy.optimize.root(residual, z0, method="hybr", options={"xtol": 1e-14})
        weight = p.g * (p.m1 + p.m2 + p.m3 + p.m4 + p.m5)
        if np.max(np.abs(residual(sol.x))) > 1e-9 * weight:
            raise SwingfreeError(f"static equilibrium of the slewing machine not found for qa = {qa}: {sol.message}")
        z = sol.x.copy()
        z[1] = math.remainder(z[1], 2 * math.pi)
        return self.full_q(z, qa)

    def tipping_loads(self, qa) -> np.ndarray:
        """Static tipping load per edge (4,) [kg]: the payload mass at which u_s^st of that edge is 1.

        qa = [theta2, theta3, theta4, theta0]; level undeformed base, payload hanging vertically, at rest.
        The payload's moment about an edge is -m5 g l (l its lever beyond the edge), the other bodies' do not
        depend on m5, so the load is (M_res - M_ov of the others) / (g l); inf where the payload hangs inside
        the polygon, 0 where the machine tips without it. (Rated loads are 75 % of it for excavators, ISO 10567.)
        """
        moments = np.asarray(self._call("static_stability", qa)[2])
        payload = STABILITY_BODIES.index("payload")
        others = np.delete(moments, payload, axis=1)
        balance = np.clip(others, 0.0, None).sum(axis=1) - np.clip(-others, 0.0, None).sum(axis=1)
        lever = -moments[:, payload] / (self.params.planar.m5 * self.params.planar.g)
        with np.errstate(divide="ignore"):
            load = balance / (self.params.planar.g * np.where(lever > 0, lever, 1.0))
        return np.where(lever > 0.0, np.clip(load, 0.0, None), np.inf)

    # ------------------------------------------------------------------ kinematics
    def points(self, q) -> dict:
        """Name -> (x, y, z) [m] of C1, S, E, F, G, H, P, R and the four tyres (world axes)."""
        arr = np.asarray(self._call("points", q))
        return {n: arr[i] for i, n in enumerate(kin3.POINTS)}
