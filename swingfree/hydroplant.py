"""The plant's hydraulics: valves, pump flow sharing and relief valves on the cylinders (issue 18, part 4).

``HydraulicPlant`` is a ``plantmodel.PlantModel`` whose actuated joints are driven by their cylinders, through
``HydraulicExtension`` (the plant's one mechanism: an extension with states of its own after the passive six,
and the elastic sling's two where there is one). Per cylinder i (boom, stick, bucket) three states:

theta_i
    the joint; its rate is the cylinder's actual speed over its arm, ``theta_d = L_d / (dL/dtheta)``.
valve v_i [m/s]
    the cylinder speed the valve's spool commands, a first-order lag (time constant T_v) on the set-point's
    demand ``L_d_set + k_p (L_set - L)``: the set-point's cylinder speed ``dL/dtheta(q_set) q_set_d`` and the
    machine control's position loop on the cylinder length, ``k_p = POSITION_GAIN_RATIO / T_v``
    (critically damped: the length follows a ramp with a lag of 2 T_v and no steady error).
relief z_i [m/s]
    the cylinder speed its port relief lets the load take, a first-order lag (``RELIEF_TIME_CONSTANT``) on
    ``z* = sign(F_i) (Q / A_i) clip((p_i - p_port) / dP, 0, 1)``.

stall sigma_i
    the share of the pump's flow to cylinder i that its main relief returns to tank, the same lag on
    ``clip((p_i - p_main) / dP, 0, 1)`` for a lifting cylinder (F_i v_i > 0), 0 otherwise.

The actual speed is ``L_d = s v (1 - sigma) - z``. ``s`` is the pump's flow sharing (post-compensated valves: every
cylinder gets the same share), ``s = min(1, Q / D, s_P)`` with the demand ``D = sum A_i |v_i|`` (cap area
extending, annulus retracting) and, with a pump power P, the power regulator's share s_P, a state lagging (the same
lag) ``P / max(P, W)``, ``W = sum max(0, F_i v_i)``. ``p_i`` is the loaded chamber's pressure of the holding force
F_i (the cylinder's force with the actuated joints not accelerating, the passive ones as they do): a lifting
cylinder (F_i v_i > 0) whose pressure reaches the main relief stalls over the relief's override dP
(``RELIEF_OVERRIDE``); a cylinder whose load exceeds its port relief (``PORT_RELIEF_RATIO`` x the main one) yields
at the relief's flow, Q at +dP, and the load drops: a ``ContactEvent(t, cylinder, "relief")``, an unsafe outcome
(at most at the relief's full flow Q, whatever the overload). The speed is a function of the extension's own
states, so the joints' accelerations are its exact derivatives and supports, u_s^dyn and torques follow from the
actual motion.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import casadi as ca
import numpy as np

from . import kinematics as kin
from . import outputs as out
from .errors import ParameterError, SimulationError
from .hydraulics import CYLINDERS, L_MIN, Hydraulics, Supply
from .model import Excavator
from .plantmodel import _B, _K, Extension, PlantModel, _core, _force, _sampled_functions
from .simulate import ContactEvent, SimulationResult

POSITION_GAIN_RATIO = 0.25   #: k_p T_v of the machine control's position loop (0.25: critically damped)
RELIEF_OVERRIDE = 1.0e6      #: dP [Pa]: a relief valve passes its full flow this far above its setting
PORT_RELIEF_RATIO = 1.1      #: port relief / main relief (port reliefs sit about 10 % above the main one)
DEAD_VOLUME = 2.0e-3         #: V_0 [m^3]: oil in hoses and valve on each side of a cylinder (about 2 l)
RELIEF_TIME_CONSTANT = 0.05  #: lag [s] of the relief valves (poppet, the load taking up the speed) and regulator
_N_HYD = 13                  #: the extension's own values: T_v, k_p, Q, P, 3 main, 3 port reliefs, dP, T_r, lead


def pump_demand(v, cap_areas, rod_areas, lib=np):
    """Flow [m^3/s] the valves ask of the pump for cylinder speeds ``v`` (..., 3) [m/s]: sum A_i |v_i|."""
    if lib is np:
        v = np.asarray(v, dtype=float)
        return np.sum(np.where(v > 0, cap_areas * v, -rod_areas * v), axis=-1)
    return sum(ca.if_else(v[i] > 0, cap_areas[i] * v[i], -rod_areas[i] * v[i]) for i in range(3))


def sharing_factor(demand, pump_flow, power=0.0, pump_power=None, lib=np):
    """The common speed factor s in (0, 1] of flow sharing: min(1, Q / D, P / W) (``lib`` np or ca)."""
    if lib is np:
        s = pump_flow / np.maximum(pump_flow, demand)
        return s if pump_power is None else np.minimum(s, pump_power / np.maximum(pump_power, power))
    s = pump_flow / ca.fmax(pump_flow, demand)
    return s if pump_power is None else ca.fmin(s, pump_power / ca.fmax(pump_power, power))


@dataclass(frozen=True)
class HydraulicExtension:
    """The hydraulic plant's coordinates (the cache key of its compiled integrator; see the module docstring).

    State ``[passive six, (eps, eps_d if stretch), theta2..4, v (3), z (3), stall (3), (pump share if power)]``;
    values ``[(k_s, c_s) if stretch, (F, t0, duration) per force, T_v, k_p, Q, P, 3 main reliefs,
    3 port reliefs, dP, T_r, valve lead]``.
    """

    cylinders: Hydraulics  #: the cylinders (their supply is not used: it comes in the values)
    stretch: bool = False  #: an elastic sling
    n_forces: int = 0      #: payload forces
    power: bool = False    #: the pump's power limits the flow
    compliance: bool = False  #: the cylinders are oil springs (bulk modulus, dead volumes)

    lag = False  #: the joints are not the servo states of ``plantmodel.Extension``

    @property
    def base(self) -> Extension:
        return Extension(False, self.stretch, self.n_forces)

    @property
    def n_x(self) -> int:
        return self.base.n_x + 12 + self.power + 9 * self.compliance

    @property
    def n_values(self) -> int:
        return self.base.n_values + _N_HYD + 4 * self.compliance

    @property
    def extra_names(self) -> tuple:
        per = [f"{k}_{c}" for k in ("valve", "relief", "stall", "force", "yield") for c in CYLINDERS]
        return self.base.extra_names + ("theta2_set", "theta3_set", "theta4_set", *per, "pump_flow", "flow_share",
                                                    *(("pump_share",) if self.power else ()),
                                                    *((f"{k}_{c}" for k in ("oil", "oil_zero") for c in CYLINDERS)
                                                      if self.compliance else ()))

    def equations(self, geometry: Excavator, t, x, mode, sp, values, qs, qsd, qsdd) -> tuple:
        """(x_dot (n_x,), rows) as SX, as ``plantmodel.Extension.equations``."""
        if self.compliance:
            return self._compliant(geometry, t, x, mode, sp, values, qs, qsd, qsdd)
        base, hyd = self.base, self.cylinders
        nb, nv = base.n_x, base.n_values
        xb, qa, v, z, stall = x[:nb], x[nb:nb + 3], x[nb + 3:nb + 6], x[nb + 6:nb + 9], x[nb + 9:nb + 12]
        h = values[nv:]
        t_v, k_p, flow, power, main, port, d_p, t_r = h[0], h[1], h[2], h[3], h[4:7], h[7:10], h[10], h[11]
        cap, rod = hyd.cap_areas, hyd.rod_areas
        length, arm = hyd.function(qa)
        length_set = hyd.function(qs)[0]
        # the rigid model under actuated speeds w and accelerations a (placeholders)
        w, a, zero = ca.SX.sym("w", 3), ca.SX.sym("a", 3), ca.SX.zeros(3)
        xb_dot_wa, rows_wa = base.equations(geometry, t, xb, mode, sp, values[:nv], qa, w, a)
        tau_wa = ca.vertcat(*[rows_wa[i] for i in out.TAU])
        demand = pump_demand(v, cap, rod, ca)
        s = sharing_factor(demand, flow, lib=ca)
        # the holding force F_i (at the flow-shared speeds, before any stall) and its loaded chamber's pressure
        f_hold = ca.substitute(tau_wa, ca.vertcat(w, a), ca.vertcat((s * v - z) / arm, zero)) / arm
        own_dot = []
        if self.power:  # the pump's power regulator: its share follows P / W (W: the work at the valves' speeds)
            share = x[nb + 12]
            work = sum(ca.fmax(0, f_hold[i] * v[i]) for i in range(3))
            own_dot = [(power / ca.fmax(power, work) - share) / t_r]
            s = ca.fmin(s, share)
        f = ca.vertsplit(f_hold)
        p_hold = ca.vertcat(*[ca.if_else(f[i] > 0, f[i] / cap[i], -f[i] / rod[i]) for i in range(3)])
        area = ca.vertcat(*[ca.if_else(f[i] > 0, cap[i], rod[i]) for i in range(3)])
        lifting = ca.vertcat(*[f[i] * v[i] > 0 for i in range(3)])
        stall_target = lifting * ca.fmin(ca.fmax((p_hold - main) / d_p, 0), 1)  # a lifting cylinder at relief
        yield_speed = ca.sign(f_hold) * flow / area * ca.fmin(ca.fmax((p_hold - port) / d_p, 0), 1)
        qad = (s * v * (1 - stall) - z) / arm
        xb_dot_a, rows_a = (ca.substitute(e, w, qad) for e in (xb_dot_wa, rows_wa))
        v_dot = (self._command(qs, qsd, qsdd, h[12]) + k_p * (length_set - length) - v) / t_v
        # qad is a function of the extension's own states: qadd = d(qad)/dt exactly
        own = x[nb:]
        own_dot = ca.vertcat(qad, v_dot, (yield_speed - z) / t_r, (stall_target - stall) / t_r, *own_dot)
        qadd = ca.jacobian(qad, own) @ own_dot
        x_dot = ca.vertcat(ca.substitute(xb_dot_a, a, qadd), own_dot)
        rows = ca.vertsplit(ca.substitute(rows_a, a, qadd))
        cmd = kin.task_pose(geometry.params, qs, kin.CA)
        rows[out.H_CMD[0]], rows[out.H_CMD[1]] = cmd[0], cmd[1]
        force = ca.vertcat(*[rows[i] for i in out.TAU]) / arm
        extra = [qs, v, z, stall, force, yield_speed, pump_demand(s * v, cap, rod, ca), s]
        extra += [x[nb + 12]] if self.power else []
        return ca.cse(x_dot), ca.cse(ca.vertcat(*rows, *extra))


    def _command(self, qs, qsd, qsdd, lead):
        """The valves' speed command (3,) SX [m/s] before the position loop: the set-point's cylinder speed
        L_d_set = dL/dtheta(q_set) q_set_d led by ``lead`` [s] times its rate, L_d_set + lead L_dd_set with
        L_dd_set = dL/dtheta q_set_dd + d2L/dtheta2 q_set_d^2 (exact feed-forward of a first-order valve lag
        T_v = lead: the valve then delivers L_d_set without delay)."""
        arm, curvature = self.cylinders.function(qs)[1], self.cylinders.curvature_function(qs)
        return arm * qsd + lead * (arm * qsdd + curvature * qsd**2)

    def _laws(self, h, force, v, length, length_set, qs, qsd, qsdd, share):
        """The valves, the pump's sharing and the reliefs for cylinder forces ``force`` (3,) SX: (s, stall target,
        yield speed, v_dot, power regulator's rate or None)."""
        hyd = self.cylinders
        cap, rod = hyd.cap_areas, hyd.rod_areas
        t_v, k_p, flow, power, main, port, d_p, t_r = h[0], h[1], h[2], h[3], h[4:7], h[7:10], h[10], h[11]
        s, share_dot = sharing_factor(pump_demand(v, cap, rod, ca), flow, lib=ca), None
        f = ca.vertsplit(force)
        if self.power:
            work = sum(ca.fmax(0, f[i] * v[i]) for i in range(3))
            share_dot, s = (power / ca.fmax(power, work) - share) / t_r, ca.fmin(s, share)
        p = ca.vertcat(*[ca.if_else(f[i] > 0, f[i] / cap[i], -f[i] / rod[i]) for i in range(3)])
        area = ca.vertcat(*[ca.if_else(f[i] > 0, cap[i], rod[i]) for i in range(3)])
        lifting = ca.vertcat(*[f[i] * v[i] > 0 for i in range(3)])
        stall_target = lifting * ca.fmin(ca.fmax((p - main) / d_p, 0), 1)
        yield_speed = ca.sign(force) * flow / area * ca.fmin(ca.fmax((p - port) / d_p, 0), 1)
        v_dot = (self._command(qs, qsd, qsdd, h[12]) + k_p * (length_set - length) - v) / t_v
        return s, stall_target, yield_speed, v_dot, share_dot

    def _compliant(self, geometry: Excavator, t, x, mode, sp, values, qs, qsd, qsdd) -> tuple:
        """The equations with oil springs: the joints are dynamic coordinates, each driven by its cylinder's force
        k (L_oil - L), k = beta (A_cap^2 / V_cap + A_rod^2 / V_rod) (``oil_stiffness``)."""
        base, hyd = self.base, self.cylinders
        nb, nv = base.n_x, base.n_values
        qa, qad, oil, oil_zero = x[nb:nb + 3], x[nb + 3:nb + 6], x[nb + 6:nb + 9], x[nb + 9:nb + 12]
        v, z, stall = x[nb + 12:nb + 15], x[nb + 15:nb + 18], x[nb + 18:nb + 21]
        share = x[nb + 21] if self.power else None
        h = values[nv:]
        length, arm = hyd.function(qa)
        length_set = hyd.function(qs)[0]
        force = oil_stiffness(hyd, length, h[_N_HYD], h[_N_HYD + 1:_N_HYD + 4], ca) * (oil - length)
        # the position loop closes on the oil's length (the flow metered, less its compression at rest when the run
        # began, oil_zero): on the actual length it destabilises the machine's rocking (docs/hydraulics.md)
        s, stall_target, yield_speed, v_dot, share_dot = self._laws(h, force, v, oil - oil_zero, length_set,
                                                                    qs, qsd, qsdd, share)
        # the rigid model's accelerations with the cylinders' torques arm F on the actuated joints
        core = _core(geometry, self.stretch)
        ext = [x[6]] if self.stretch else []
        fq = ca.vertcat(x[0], qa, x[1], x[2], *ext)
        fqd = ca.vertcat(x[3], qad, x[4], x[5], *([x[7]] if self.stretch else []))
        dy, dyd, js, jr, _ = core.kin(fq, fqd, sp)
        gen = -(js.T @ (mode * (sp[_K] * dy + sp[_B] * dyd)))
        if self.n_forces:
            gen += jr.T * _force(values[2 * self.stretch:nv], t)
        if self.stretch:
            gen[6] -= ca.if_else(x[6] > 0, ca.fmax(0, values[0] * x[6] + values[1] * x[7]), 0.0)
        gen[1:4] += arm * force
        qadd = ca.solve(core.mass(fq, sp), gen - core.bias(fq, fqd, sp))[1:4]
        xb_dot, rows = base.equations(geometry, t, x[:nb], mode, sp, values[:nv], qa, qad, qadd)
        t_r, zero3 = h[11], ca.SX.zeros(3)
        x_dot = ca.vertcat(xb_dot, qad, qadd, s * v * (1 - stall) - z, zero3, v_dot, (yield_speed - z) / t_r,
                           (stall_target - stall) / t_r, *([share_dot] if self.power else []))
        rows = ca.vertsplit(rows)
        cmd = kin.task_pose(geometry.params, qs, kin.CA)
        rows[out.H_CMD[0]], rows[out.H_CMD[1]] = cmd[0], cmd[1]
        extra = [qs, v, z, stall, force, yield_speed, pump_demand(s * v, hyd.cap_areas, hyd.rod_areas, ca), s]
        extra += [share] if self.power else []
        return ca.cse(x_dot), ca.cse(ca.vertcat(*rows, *extra, oil, oil_zero))


def oil_stiffness(hyd: Hydraulics, length, bulk_modulus, dead_volume, lib=np):
    """Oil-spring stiffness (3,) [N/m] of the cylinders at lengths ``length`` (3,) [m]: beta (A_cap^2 / V_cap +
    A_rod^2 / V_rod), V_cap = A_cap (L - L_retracted) + V_0, V_rod = A_rod (L_extended - L) + V_0."""
    ret = np.array([c.retracted for c in hyd.cylinders])
    ext = np.array([c.extended for c in hyd.cylinders])
    cap, rod = hyd.cap_areas, hyd.rod_areas
    if lib is np:
        length, dead_volume = np.asarray(length, float), np.asarray(dead_volume, float)
    else:
        ret, ext, cap, rod = (ca.DM(a) for a in (ret, ext, cap, rod))
    v_cap, v_rod = cap * (length - ret) + dead_volume, rod * (ext - length) + dead_volume
    return bulk_modulus * (cap**2 / v_cap + rod**2 / v_rod)


class HydraulicPlant(PlantModel):
    """The true machine on its cylinders (``HydraulicExtension``); the interface of ``PlantModel``.

    Parameters
    ----------
    model : Excavator
        The true machine's rigid model.
    hydraulics : Hydraulics
        The cylinders and the true supply (relief, pump flow, valve lag, pump power).
    sling_stiffness, forces, settings, sling_damping_ratio
        As ``PlantModel``.
    port_relief_ratio : float
        Port relief / main relief, >= 1.
    bulk_modulus : float, optional
        beta [Pa] of the oil: the cylinders become oil springs; None: rigid cylinders.
    dead_volume : float or (3,), optional
        V_0 [m^3] of oil between valve and piston on each side of each cylinder (``DEAD_VOLUME`` if None).
    valve_lead : float
        The lag [s] the machine control's valve command leads the set-points' cylinder speed by, L_d_set +
        lead L_dd_set (``HydraulicExtension._command``): the told ``valve_time_constant_s`` for a planned
        motion (``valve_lead_for``), 0 for set-points that lead on their own (the closed loop's ``Command``).
    """

    def __init__(self, model: Excavator, hydraulics: Hydraulics, sling_stiffness: float | None = None,
                 forces: tuple = (), settings=None, port_relief_ratio: float = PORT_RELIEF_RATIO,
                 bulk_modulus: float | None = None, dead_volume=None, valve_lead: float = 0.0, **kwargs):
        super().__init__(model, None, sling_stiffness, forces, settings, **kwargs)
        if not isinstance(hydraulics, Hydraulics):
            raise ParameterError(f"HydraulicPlant needs a Hydraulics, got {hydraulics!r}")
        if not (np.isfinite(port_relief_ratio) and port_relief_ratio >= 1):
            raise ParameterError(f"port_relief_ratio must be >= 1, got {port_relief_ratio!r}")
        self.hydraulics = hydraulics
        sup = hydraulics.supply
        if bulk_modulus is not None and not (np.isfinite(bulk_modulus) and bulk_modulus > 0):
            raise ParameterError(f"bulk_modulus must be > 0 Pa (or None: rigid cylinders), got {bulk_modulus!r}")
        if not (np.isfinite(valve_lead) and valve_lead >= 0):
            raise ParameterError(f"valve_lead must be >= 0 s, got {valve_lead!r}")
        self.valve_lead = float(valve_lead)  #: the lag [s] the valves' speed command leads the set-points by
        if dead_volume is not None and bulk_modulus is None:
            raise ParameterError("dead_volume needs a bulk_modulus (the cylinders' compliance)")
        v0 = np.broadcast_to(np.asarray(DEAD_VOLUME if dead_volume is None else dead_volume, float), 3).copy()
        if not np.all(np.isfinite(v0) & (v0 > 0)):
            raise ParameterError(f"dead_volume must be one volume > 0 m^3 or three, got {dead_volume!r}")
        self.bulk_modulus, self.dead_volume = bulk_modulus, v0  #: beta [Pa] (None: rigid), V_0 (3,) [m^3]
        self.extension = HydraulicExtension(hydraulics.with_supply(Supply()), self.sling_stiffness is not None,
                                            len(self.forces), sup.pump_power is not None, bulk_modulus is not None)
        main = np.asarray(sup.relief, dtype=float)
        own = [sup.valve_time_constant, POSITION_GAIN_RATIO / sup.valve_time_constant, sup.pump_flow,
               sup.pump_power or 0.0, *main, *(port_relief_ratio * main), RELIEF_OVERRIDE, RELIEF_TIME_CONSTANT,
               self.valve_lead]
        own += [bulk_modulus, *v0] if bulk_modulus is not None else []
        self._values = np.r_[self._values, own]
        self.n_state = self.extension.n_x

    def initial_state(self, qa0, swing: float = 0.0, swing_rate: float = 0.0) -> np.ndarray:
        """At rest (valves closed, reliefs shut) with the joints at ``qa0`` (3,) [rad]; see ``PlantModel``."""
        qa0 = np.asarray(qa0, float)
        xb = super().initial_state(qa0, swing, swing_rate)
        if not self.extension.compliance:
            return np.r_[xb, qa0, np.zeros(9), [1.0] * self.extension.power]
        # the oil springs compressed by the static holding forces
        core = _core(Excavator.from_params(self.model.geometry()), self.sling_stiffness is not None)
        fq = np.r_[xb[0], qa0, xb[1], xb[2], xb[6:7]]
        tau = np.asarray(core.inv(fq, np.zeros(fq.size), np.zeros(fq.size), self.model.scenario_values)).ravel()
        length, arm = (np.asarray(v).ravel() for v in self.hydraulics.function(qa0))
        oil = length + tau[1:4] / arm / oil_stiffness(self.hydraulics, length, self.bulk_modulus, self.dead_volume)
        return np.r_[xb, qa0, np.zeros(3), oil, oil - length, np.zeros(9), [1.0] * self.extension.power]

    def state_at_end(self, result: SimulationResult) -> np.ndarray:
        """The plant state (n_state,) at a result's last sample."""
        e = result.extra
        own = [result.q[-1, 1:4]]
        if self.extension.compliance:
            own += [result.qd[-1, 1:4]] + [[e[f"{k}_{c}"][-1] for c in CYLINDERS] for k in ("oil", "oil_zero")]
        own += [[e[f"{k}_{c}"][-1] for c in CYLINDERS] for k in ("valve", "relief", "stall")]
        own += [[e["pump_share"][-1]]] if self.extension.power else []
        return np.r_[super().state_at_end(result), np.concatenate(own)]

    def advance(self, set_points, t0: float, t1: float, x) -> tuple[SimulationResult, np.ndarray]:
        """As ``PlantModel.advance``; a cylinder that yields at its port relief is logged as
        ``ContactEvent(t, cylinder, "relief")``."""
        result, x_end = super().advance(set_points, t0, t1, x)
        result.events = sorted(result.events + relief_events(result), key=lambda e: e.t)
        return result, x_end

    def modes(self, x, qa_set) -> list:
        """The linearised plant's oscillatory modes at state ``x`` (n_state,) under the constant set-point
        ``qa_set`` (3,) [rad], both supports in contact: dicts (frequency_hz, damping_ratio, coordinate: the
        mechanical coordinate theta1..theta5, s that moves most, in rad or m; damped_hz; the eigenvector), slowest
        first."""
        rhs, _ = _sampled_functions(self.extension, Excavator.from_params(self.model.geometry()))
        xs = ca.MX.sym("x", self.n_state)
        f = ca.Function("j", [xs], [ca.jacobian(rhs(0.0, xs, [1.0, 1.0], self.model.scenario_values, self._values,
                                                      qa_set, np.zeros(3), np.zeros(3)), xs)])
        eig, vec = np.linalg.eig(np.asarray(f(np.asarray(x, float))))
        names = ("theta1", "theta5", "s", "theta2", "theta3", "theta4")
        nb = self.extension.base.n_x
        out_modes = []
        for lam, u in zip(eig, vec.T):
            if lam.imag <= 1e-9:
                continue
            zeta = -lam.real / abs(lam)
            if zeta > 0.999:  # real, or a critically damped valve loop's (numerical) pair
                continue
            mech = np.abs(np.r_[u[0:3], u[nb:nb + 3]])
            out_modes.append({"frequency_hz": float(abs(lam) / (2 * np.pi)), "damping_ratio": float(zeta),
                              "damped_hz": float(lam.imag / (2 * np.pi)), "coordinate": names[int(np.argmax(mech))],
                              "vector": u})
        return sorted(out_modes, key=lambda m: m["frequency_hz"])

    def summary(self, result: SimulationResult) -> dict:
        """``plant_summary`` of a result on this plant."""
        return plant_summary(result, self.hydraulics)


def plant_summary(result: SimulationResult, hydraulics: Hydraulics) -> dict:
    """The hydraulic keys of a result on a ``HydraulicPlant``: ``peak_pressure_MPa`` (per cylinder: value, t, side,
    relief; from the actual forces), ``peak_pump_flow_l_min`` (value, t, pump: the flow the pump delivered) and
    ``peak_pump_demand_l_min`` (value, t, pump: what the valves asked, sum A_i |v_i|; above the pump the flow
    sharing slowed every cylinder)."""
    rep = hydraulics.report(result.ts, result.q[:, 1:4], result.qd[:, 1:4], result.tau)
    pump = hydraulics.supply.pump_flow / L_MIN
    for key, flows in (("peak_pump_flow_l_min", result.extra["pump_flow"]),
                       ("peak_pump_demand_l_min", valve_demand(result, hydraulics))):
        i = int(np.argmax(flows))
        rep[key] = {"value": float(flows[i] / L_MIN), "t": float(result.ts[i]), "pump": pump}
    return rep


def valve_demand(result: SimulationResult, hydraulics: Hydraulics) -> np.ndarray:
    """What the valves of a ``HydraulicPlant`` result ask of the pump (N,) [m^3/s]: sum A_i |v_i|."""
    v = np.column_stack([result.extra[f"valve_{c}"] for c in CYLINDERS])
    return pump_demand(v, hydraulics.cap_areas, hydraulics.rod_areas)


def run_on_cylinders(model: Excavator, hydraulics: Hydraulics, trajectory, t_end: float, *, t0: float = 0.0,
                     x0=None, initial_swing: float = 0.0, initial_swing_rate: float = 0.0, settings=None,
                     **plant) -> SimulationResult:
    """A motion's set-points executed open loop on the hydraulic plant, the valves led by the told lag.

    The machine control's valve command is the set-point's cylinder speed led by ``hydraulics``'
    ``valve_time_constant`` (``HydraulicPlant`` ``valve_lead``): exact for the plant's first-order valves when
    the true lag is the told one, so that a motion within the pump and the reliefs is executed as planned.

    Parameters
    ----------
    model : Excavator
    hydraulics : Hydraulics
        The cylinders and the supply the motion was planned for (the lead is its valve time constant).
    trajectory : object with ``evaluate`` (and ``symbolic`` or ``parametric``), ``t_motion``, ``breakpoints``
    t_end, t0 : float
        Start and end [s].
    x0 : (6,) array, optional
        The passive state at ``t0``; default: at rest with ``initial_swing`` [rad] and ``initial_swing_rate``
        [rad/s]. The valves start at the set-point's cylinder speeds.
    settings : SimulationSettings, optional
    **plant
        ``HydraulicPlant`` keywords of the true machine: ``true_supply`` (a ``Supply``: relief, pump, valve lag,
        power where they differ from the told), ``bulk_modulus``, ``dead_volume``.
    """
    true_supply = plant.pop("true_supply", None)
    hyd = hydraulics if true_supply is None else hydraulics.with_supply(true_supply)
    machine = HydraulicPlant(model, hyd, settings=settings, valve_lead=hydraulics.supply.valve_time_constant,
                             **plant)
    q, qd, _ = (np.asarray(a, float)[0] for a in trajectory.evaluate([t0]))
    x = machine.initial_state(q, initial_swing, initial_swing_rate)
    if x0 is not None:
        x = machine.with_passive(x, x0)
    nb = machine.extension.base.n_x + 3 + 9 * machine.extension.compliance  # the valves' states
    x[nb:nb + 3] = hyd.arms(q) * qd
    return machine.advance(trajectory, t0, t_end, x)[0]


def relief_events(result: SimulationResult) -> list:
    """ContactEvent(t, cylinder, "relief") where a cylinder starts to yield (its yield speed leaves 0)."""
    events = []
    for name in CYLINDERS:
        y = np.abs(result.extra[f"yield_{name}"]) > 0
        for i in np.flatnonzero(y[1:] & ~y[:-1]):
            events.append(ContactEvent(float(result.ts[i + 1]), name, "relief"))
        if y[0]:
            events.append(ContactEvent(float(result.ts[0]), name, "relief"))
    return events


def simulate_problem(problem, trajectory=None) -> SimulationResult:
    """``simulate`` of a problem with ``[hydraulics]``: its motion (or ``trajectory``, to at least its end) on the
    hydraulic plant (``run_on_cylinders``), the true machine's supply and oil from its hydraulic ``[plant]`` keys
    (relief, pump flow, valve lag, pump power, bulk modulus, dead volume), the rest as told."""
    if problem.hydraulics is None:
        raise SimulationError(f"problem {problem.name!r} has no [hydraulics]: simulate it with simulate.simulate")
    if problem.events:
        raise SimulationError(f"problem {problem.name!r}: [events] (a payload on the ground, mass changes) are not "
                              "simulated on the hydraulic plant; remove [events] or [hydraulics]")
    traj = problem.trajectory if trajectory is None else trajectory
    t_end = problem.t_end if trajectory is None else max(problem.t_end, traj.t_motion)
    spec = problem.closed_loop
    plant = spec.plant if spec is not None else None
    keys = {}
    if plant is not None:
        keys["true_supply"] = replace(problem.hydraulics.supply, **plant.supply_overrides())
        if plant.bulk_modulus is not None:
            keys.update(bulk_modulus=plant.bulk_modulus, dead_volume=plant.dead_volume)
    return run_on_cylinders(problem.model, problem.hydraulics, traj, t_end, initial_swing=problem.initial_swing,
                            initial_swing_rate=problem.initial_swing_rate, settings=problem.simulation, **keys)
