"""The true machine's plant: the nominal model extended with coordinates of its own.

``PlantModel`` simulates what the closed loop's controller does not model. One
mechanism serves every extension: an ``Extension`` (hashable, the key of the
compiled integrator) appends its states after the passive six
``[theta1, theta5, s, theta1_d, theta5_d, s_d]``, writes the right-hand side
and the output rows (``outputs.ROWS`` with the *actual* joints, then its own
series) under the set-points ``(q_set, q_set_d, q_set_dd)`` of the trajectory,
and takes its numbers (time constant, stiffness, forces) as values appended to
the motion's parameters. ``engines.CvodesEngine`` integrates it on the shared,
compiled ``CvodesMachine`` of the geometry, the kind of motion and the
extension: one compile per process, reused by every period and every drawn
machine. The hybrid loop (contact modes, lift-off, overturn) is ``simulate``'s.

Extensions (each off by default; all off = exactly ``simulate``):

actuators (``ActuatorModel``)
    Each of theta2..theta4 is a position servo without feed-forward,
    ``q_d = clip((q_set - q) / tau, -limit, limit)``: as a hydraulic arm on a
    proportional valve it lags its set-point by about ``tau q_set_d`` on a
    ramp. The joints become 3 states; their acceleration is
    ``(q_set_d - q_d) / tau`` where the speed is not clipped, 0 where it is.
elastic sling (``sling_stiffness`` k_s)
    A coordinate eps (2 states with its rate): the payload hangs at
    ``L6x + eps`` from the lifting point (L6x is the unstretched length), a
    Lagrangian coordinate of ``dynamics.build_symbolic(stretch=True)`` with
    the spring potential k_s eps^2 / 2 and a light damper
    ``c_s = 2 zeta sqrt(k_s m5)``, zeta = ``SLING_DAMPING_RATIO`` = 2 %: the
    axial mode (5.7 Hz at 2e6 N/m with 2.5 t on the paper's machine) rings
    down within seconds, as a steel rope's internal friction does, far from
    the 0.4 Hz pendulum. The rope only pulls: at eps <= 0 it is slack and
    carries nothing (the payload flies freely); each change is logged as
    ``ContactEvent(t, "sling", "slack" | "taut")``. Supports, u_s^dyn and
    torques follow from the actual payload position and acceleration.
payload forces (``PayloadForce``)
    A horizontal force on the payload, the generalized force
    ``Q = J_R(q)^T [F, 0]``, rising linearly over ``FORCE_RAMP`` from ``t0``
    and falling over ``FORCE_RAMP`` from ``t0 + duration`` (impulse exactly
    ``F duration``; the right-hand side stays continuous, its kinks are piece
    bounds). It enters u_s^dyn as a load on the payload and the torques.

``h_cmd`` of a result is the set-point's cutting edge, ``h`` the actual one.
See docs/plant.md for what is verified and measured.
"""

from __future__ import annotations

import functools
import math
from dataclasses import dataclass
from types import SimpleNamespace

import casadi as ca
import numpy as np

from . import dynamics as dyn
from . import kinematics as kin
from . import outputs as out
from .engines import CvodesEngine, NoClosedForm, ScipyEngine
from .errors import ParameterError, SimulationError
from .fastcall import BufferedFunction, MappedFunction
from .model import SCENARIO_PARAMS, Excavator
from .simulate import ContactEvent, SimulationResult, SimulationSettings, simulate
from .simulate import initial_state as passive_initial_state
from .stability import body_moments, restoring_overturning
from .trajectories import jerk_segment

SLING_DAMPING_RATIO = 0.02  #: damping of the sling's axial mode, fraction of critical
FORCE_RAMP = 0.01  #: rise and fall time of a payload force [s]
_K, _B = SCENARIO_PARAMS.index("k"), SCENARIO_PARAMS.index("b")


@dataclass(frozen=True)
class ActuatorModel:
    """Servo lag and speed clip of the actuated joints theta2..theta4; the defaults are ideal joints."""

    time_constant: float = 0.0  #: tau [s] of the position servo q_d = (q_set - q) / tau; 0: ideal
    speed_limit: tuple[float, float, float] | None = None  #: |q_d| limits of theta2..theta4 [rad/s]; None: none

    def __post_init__(self):
        if not (math.isfinite(self.time_constant) and self.time_constant >= 0):
            raise ParameterError(f"ActuatorModel.time_constant must be >= 0 s, got {self.time_constant!r}")
        if self.speed_limit is not None:
            lim = tuple(float(v) for v in self.speed_limit)
            if len(lim) != 3 or not all(math.isfinite(v) and v > 0 for v in lim):
                raise ParameterError(f"ActuatorModel.speed_limit must be 3 speeds > 0 rad/s, got {self.speed_limit!r}")
            if self.time_constant == 0:
                raise ParameterError("ActuatorModel.speed_limit needs a time_constant > 0 s (ideal joints follow "
                                     "their set-points exactly)")
            object.__setattr__(self, "speed_limit", lim)


@dataclass(frozen=True)
class PayloadForce:
    """A horizontal force on the payload from ``t0`` for ``duration`` (ramped over ``FORCE_RAMP``)."""

    t0: float        #: start [s]
    duration: float  #: duration [s], > 0
    force: float     #: force [N], + along x

    def __post_init__(self):
        if not (math.isfinite(self.t0) and math.isfinite(self.force) and math.isfinite(self.duration)
                and self.duration > 0):
            raise ParameterError(f"PayloadForce needs a finite t0, force and a duration > 0 s, got {self}")

    def corners(self) -> tuple:
        """Times [s] where the force's ramp starts or ends."""
        a, b = self.t0, self.t0 + self.duration
        return (a, a + FORCE_RAMP, b, b + FORCE_RAMP)


@functools.lru_cache(maxsize=8)
def _core(geometry: Excavator, stretch: bool) -> SimpleNamespace:
    """Functions of (q, qd[, qdd], sp) of the model in 6 or 7 coordinates (stretch last), scenario values sp."""
    params, sp = geometry.params, ca.SX.sym("sp", len(SCENARIO_PARAMS))
    p = SimpleNamespace(**{n: getattr(params, n) for n in params.names()})
    for i, name in enumerate(SCENARIO_PARAMS):
        setattr(p, name, sp[i])
    sym = dyn.build_symbolic(p, stretch=stretch)
    q, qd, qdd = sym.q, sym.qd, sym.qdd
    q_id = ca.cse(dyn.inverse_dynamics(p, sym))
    inv = ca.Function("inv", [q, qd, qdd, sp], [q_id])
    rx, ry = sym.centres["payload"]
    dydd = ca.jtimes(sym.dyd, q, qd) + ca.jtimes(sym.dyd, qd, qdd)
    return SimpleNamespace(
        inv=inv, mass=ca.Function("mass", [q, sp], [ca.cse(ca.jacobian(q_id, qdd))]),
        bias=ca.Function("bias", [q, qd, sp], [ca.cse(inv(q, qd, ca.DM.zeros(q.numel()), sp))]),
        kin=ca.Function("kin", [q, qd, sp], [sym.dy, sym.dyd, sym.Js, ca.jacobian(rx, q), ry - sym.points["B"][1]]),
        acc=ca.Function("acc", [q, qd, qdd, sp], [dydd, body_moments(p, sym)]),
        energy=ca.Function("energy", [q, qd, sp], [sym.T + sym.PG + 0.5 * sp[_K] * ca.sumsqr(sym.dy)]))


def _force(values, t):
    """Sum of the ramped payload forces [N] at time t; ``values`` = (F, t0, duration) per force."""
    total = 0.0
    for i in range(0, values.numel(), 3):
        f, a, d = values[i], values[i + 1], values[i + 2]
        total += f * (ca.fmin(ca.fmax((t - a) / FORCE_RAMP, 0), 1) - ca.fmin(ca.fmax((t - a - d) / FORCE_RAMP, 0), 1))
    return total


@dataclass(frozen=True)
class Extension:
    """Which coordinates a plant adds to the nominal model (the cache key of its compiled integrator).

    State ``[theta1, theta5, s, theta1_d, theta5_d, s_d, (theta2..4 if lag), (eps, eps_d if stretch)]``;
    values ``[(tau, 3 speed limits) if lag, (k_s, c_s) if stretch, (F, t0, duration) per force]``.
    """

    lag: bool = False      #: the joints are servo states
    stretch: bool = False  #: an elastic sling
    n_forces: int = 0      #: payload forces

    @property
    def n_x(self) -> int:
        return 6 + 3 * self.lag + 2 * self.stretch

    @property
    def n_values(self) -> int:
        return 4 * self.lag + 2 * self.stretch + 3 * self.n_forces

    @property
    def extra_names(self) -> tuple:
        """Series appended to ``outputs.ROWS`` (``SimulationResult.extra``)."""
        names = ("theta2_set", "theta3_set", "theta4_set") if self.lag else ()
        names += ("sling_stretch", "sling_stretch_rate", "sling_tension") if self.stretch else ()
        return names + (("payload_force",) if self.n_forces else ())

    def equations(self, geometry: Excavator, t, x, mode, sp, values, qs, qsd, qsdd) -> tuple:
        """(x_dot (n_x,), rows) as SX in the state x, contact mode, scenario values sp, the extension's
        values and the set-points (qs, qsd, qsdd) at time t."""
        core, i = _core(geometry, self.stretch), 0
        if self.lag:
            tau, limit = values[0], values[1:4]
            v = (qs - x[6:9]) / tau
            qa, qad = x[6:9], ca.fmin(ca.fmax(v, -limit), limit)
            qadd, i = ca.if_else(ca.fabs(v) < limit, (qsd - qad) / tau, 0.0), 4
        else:
            qa, qad, qadd = qs, qsd, qsdd
        j = 6 + 3 * self.lag
        fq = ca.vertcat(x[0], qa, x[1], x[2], *([x[j]] if self.stretch else []))
        fqd = ca.vertcat(x[3], qad, x[4], x[5], *([x[j + 1]] if self.stretch else []))
        n = fq.numel()
        dy, dyd, js, jr, arm = core.kin(fq, fqd, sp)
        f_sup = mode * (sp[_K] * dy + sp[_B] * dyd)
        force = _force(values[i + 2 * self.stretch:], t) if self.n_forces else ca.SX(0)
        q_force = jr.T * force
        gen = -(js.T @ f_sup) + q_force
        tension = ca.SX(0)
        if self.stretch:
            k_s, c_s = values[i], values[i + 1]
            tension = ca.if_else(x[j] > 0, ca.fmax(0, k_s * x[j] + c_s * x[j + 1]), 0.0)
            gen[n - 1] -= tension
        passive, actuated = [0, 4, 5] + ([6] if self.stretch else []), [1, 2, 3]
        m = core.mass(fq, sp)
        rhs = gen[passive] - core.bias(fq, fqd, sp)[passive] - m[passive, actuated] @ qadd
        qdd_p = ca.solve(m[passive, passive], rhs)
        fqdd = ca.vertcat(qdd_p[0], qadd, qdd_p[1], qdd_p[2], *([qdd_p[3]] if self.stretch else []))
        x_dot = ca.vertcat(x[3:6], qdd_p[0:3], *([qad] if self.lag else []),
                           *([x[j + 1], qdd_p[3]] if self.stretch else []))
        dydd, moments = core.acc(fq, fqd, fqdd, sp)
        moments[4] -= arm * force  # the force's moment about B, carried by the payload's load on the sling
        m_res, m_ov = restoring_overturning(moments)
        tau_a = core.inv(fq, fqd, fqdd, sp)[actuated] - q_force[actuated]
        pr, pts = geometry.params, kin.points(geometry.params, fq, kin.CA)
        cmd = kin.task_pose(pr, qs, kin.CA)
        extra = [qs] if self.lag else []
        extra += [x[j], x[j + 1], tension] if self.stretch else []
        extra += [force] if self.n_forces else []
        rows = ca.vertcat(qa, qad, qadd, qdd_p[0:3], tau_a, m_res / m_ov, -f_sup, dy,
                          ca.fmax(dy, dy + (sp[_B] / sp[_K]) * dyd), dyd, sp[_K] * dyd + sp[_B] * dydd,
                          geometry.parametric["static_stability"](qa, sp), kin.sling_angle(pr, fq), *pts["H"],
                          cmd[0], cmd[1], *pts["P"], *extra)
        return ca.cse(x_dot), ca.cse(rows)


@functools.lru_cache(maxsize=8)
def _sampled_functions(extension: Extension, geometry: Excavator) -> tuple:
    """The extension's (x_dot, rows) as Functions of (t, x, mode, sp, values, q_set, q_set_d, q_set_dd)."""
    t, x, mode = ca.SX.sym("t"), ca.SX.sym("x", extension.n_x), ca.SX.sym("mode", 2)
    sp, values = ca.SX.sym("sp", len(SCENARIO_PARAMS)), ca.SX.sym("values", extension.n_values)
    qs, qsd, qsdd = (ca.SX.sym(n, 3) for n in ("qs", "qsd", "qsdd"))
    args = [t, x, mode, sp, values, qs, qsd, qsdd]
    x_dot, rows = extension.equations(geometry, *args)
    return ca.Function("plant_rhs", args, [x_dot]), ca.Function("plant_rows", args, [rows])


class _SampledEngine(ScipyEngine):
    """scipy's ``solve_ivp`` on an extended plant, the set-points from ``trajectory.evaluate`` at every call
    (any trajectory: sampled ones, e.g. an executed.csv, or another method than CVODES)."""

    def __init__(self, model: Excavator, trajectory, method: str, rtol: float, atol: float, extension: Extension,
                 values):
        self.model, self.trajectory = model, trajectory
        self.method, self.rtol, self.atol = method, rtol, atol
        rhs, rows = _sampled_functions(extension, Excavator.from_params(model.geometry()))
        self._rhs, self._rows_map = BufferedFunction(rhs), MappedFunction(rows)
        self.extra_names, self.n_rows = extension.extra_names, len(out.ROWS) + len(extension.extra_names)
        self._sp, self._values = np.asarray(model.scenario_values, float), np.asarray(values, float)
        self._dyn, self._key, self._gaps = self, None, None

    def rhs(self, t, x, mode) -> np.ndarray:
        qs, qsd, qsdd = (v[0] for v in self.trajectory.evaluate([t]))
        return self._rhs(t, x, mode, self._sp, self._values, qs, qsd, qsdd)[0].copy()

    def gaps(self, t, x, mode) -> tuple:
        """(gap [m], dy [m], dy_d, force_rate) per support, each (2,), as ``engines._Dynamics.gaps``."""
        key = (t, np.asarray(x).tobytes(), tuple(mode))
        if key != self._key:
            row = self.rows_one(t, x, mode)
            self._key, self._gaps = key, (row[out.GAP], row[out.DY], row[out.DYD], row[out.FORCE_RATE])
        return self._gaps

    def rows(self, ts, xs, mode) -> np.ndarray:
        """Output rows (n, n_rows) of n samples in one contact mode."""
        ts = np.atleast_1d(np.asarray(ts, dtype=float))
        n = ts.size
        qs, qsd, qsdd = self.trajectory.evaluate(ts)
        return self._rows_map(ts, xs, np.broadcast_to(np.asarray(mode, float), (n, 2)),
                              np.broadcast_to(self._sp, (n, self._sp.size)),
                              np.broadcast_to(self._values, (n, self._values.size)), qs, qsd, qsdd)


class _SetPoints:
    """A trajectory seen by the plant: the same motion, with ``parametric()`` wherever one is known.

    A closed-loop ``Command`` (attributes t0, task, jerk, ik_rates) becomes a ``jerk_segment``, so
    every period runs on one compiled integrator.
    """

    def __init__(self, trajectory):
        self.trajectory, self.t_motion = trajectory, trajectory.t_motion
        self.breakpoints = tuple(trajectory.breakpoints)

    def evaluate(self, ts):
        return self.trajectory.evaluate(ts)

    def symbolic(self, t):
        return getattr(self.trajectory, "symbolic", lambda _: None)(t)

    def parametric(self):
        own = getattr(self.trajectory, "parametric", lambda: None)()
        if own is not None:
            return own
        tr = self.trajectory
        if all(hasattr(tr, a) for a in ("t0", "task", "jerk", "ik_rates")):
            return jerk_segment(tr.ik_rates), np.r_[tr.t0, np.asarray(tr.task, float), np.asarray(tr.jerk, float)]
        return None


class PlantModel:
    """The true machine of the closed loop (see the module docstring).

    Parameters
    ----------
    model : Excavator
        The true machine's rigid model (its scenario values are the plant's).
    actuators : ActuatorModel, optional
        Servo lag and speed clip; None: ideal joints.
    sling_stiffness : float, optional
        k_s [N/m] of an elastic sling; None: rigid.
    forces : tuple of PayloadForce
        Horizontal forces on the payload.
    settings : SimulationSettings, optional
        The integrator's: CVODES on set-points with a closed form (compiled once and shared), else scipy.
    sling_damping_ratio : float
        Damping of the sling's axial mode, fraction of critical (0: undamped).
    """

    def __init__(self, model: Excavator, actuators: ActuatorModel | None = None,
                 sling_stiffness: float | None = None, forces: tuple = (),
                 settings: SimulationSettings | None = None, sling_damping_ratio: float = SLING_DAMPING_RATIO):
        self.model, self.actuators = model, actuators or ActuatorModel()
        self.settings = settings or SimulationSettings()
        if sling_stiffness is not None and not (math.isfinite(sling_stiffness) and sling_stiffness > 0):
            raise ParameterError(f"sling_stiffness must be > 0 N/m (or None: rigid), got {sling_stiffness!r}")
        if not (math.isfinite(sling_damping_ratio) and sling_damping_ratio >= 0):
            raise ParameterError(f"sling_damping_ratio must be >= 0, got {sling_damping_ratio!r}")
        self.forces = tuple(forces)
        if not all(isinstance(f, PayloadForce) for f in self.forces):
            raise ParameterError(f"forces must be PayloadForce objects, got {self.forces!r}")
        self.sling_stiffness = None if sling_stiffness is None else float(sling_stiffness)
        lag, stretch = self.actuators.time_constant > 0, self.sling_stiffness is not None
        ext = Extension(lag, stretch, len(self.forces))
        self.extension = ext if ext != Extension() else None  #: None: the nominal passive model
        values = []
        if lag:
            values += [self.actuators.time_constant, *(self.actuators.speed_limit or (math.inf,) * 3)]
        if stretch:
            #: sling damper [N s/m]
            self.sling_damping = 2 * sling_damping_ratio * math.sqrt(self.sling_stiffness * model.params.m5)
            values += [self.sling_stiffness, self.sling_damping]
        for f in self.forces:
            values += [f.force, f.t0, f.duration]
        self._values = np.array(values, dtype=float)
        self._bounds = tuple(sorted({c for f in self.forces for c in f.corners()}))
        self.n_state = 6 if self.extension is None else self.extension.n_x  #: entries of a plant state

    # ------------------------------------------------------------------ states
    def initial_state(self, qa0, swing: float = 0.0, swing_rate: float = 0.0) -> np.ndarray:
        """State (n_state,) at rest in static equilibrium with the joints at ``qa0`` (3,) [rad], the payload
        deflected by ``swing`` [rad] and swinging at ``swing_rate`` [rad/s] (the sling stretched by the
        quasi-static tension m5 (g cos(swing) + L6x swing_rate^2))."""
        qa0 = np.asarray(qa0, dtype=float)
        x = [passive_initial_state(self.model, qa0, swing, swing_rate)]
        if self.extension is not None and self.extension.lag:
            x.append(qa0)
        if self.sling_stiffness is not None:
            p = self.model.params
            x.append([p.m5 * (p.g * math.cos(swing) + p.L6x * swing_rate**2) / self.sling_stiffness, 0.0])
        return np.concatenate([np.ravel(v) for v in x])

    def passive(self, x) -> np.ndarray:
        """The passive state (6,) [theta1, theta5, s, theta1_d, theta5_d, s_d] of a plant state."""
        return np.asarray(x, dtype=float)[:6].copy()

    def with_passive(self, x, xp) -> np.ndarray:
        """A copy of plant state ``x`` with its passive part replaced by ``xp`` (6,)."""
        y = np.asarray(x, dtype=float).copy()
        y[:6] = xp
        return y

    def state_at_end(self, result: SimulationResult) -> np.ndarray:
        """The plant state (n_state,) at a result's last sample (exact: the samples hold the states)."""
        x = [result.q[-1, [0, 4, 5]], result.qd[-1, [0, 4, 5]]]
        if self.extension is not None and self.extension.lag:
            x.append(result.q[-1, 1:4])
        if self.sling_stiffness is not None:
            x.append([result.extra["sling_stretch"][-1], result.extra["sling_stretch_rate"][-1]])
        return np.concatenate(x)

    # ------------------------------------------------------------------ simulation
    def _engine(self, model, trajectory, settings, h):
        """CVODES on set-points with a closed form, else scipy (DOP853 unless the settings name a method)."""
        method = "DOP853" if settings.method == "cvodes" else settings.method
        if settings.method == "cvodes":
            try:
                return CvodesEngine(model, trajectory, settings.rtol, settings.atol * settings.cvodes_atol_factor, h,
                                    settings.cvodes_chunk, settings.compiled, self.extension, self._values)
            except NoClosedForm:
                pass
        if self.extension is None:
            return ScipyEngine(model, trajectory, method, settings.rtol, settings.atol)
        return _SampledEngine(model, trajectory, method, settings.rtol, settings.atol, self.extension, self._values)

    def advance(self, set_points, t0: float, t1: float, x) -> tuple[SimulationResult, np.ndarray]:
        """Simulate from plant state ``x`` (n_state,) at ``t0`` to ``t1`` [s] under the trajectory ``set_points``.

        Returns the piece's result (actual joints in q, qd, qdd; the extension's series in ``extra``;
        a slack sling's changes among the events) and the plant state at ``t1`` (or where it overturned).
        """
        x = np.asarray(x, dtype=float)
        if x.shape != (self.n_state,):
            raise SimulationError(f"plant state must have shape ({self.n_state},), got {x.shape}")
        result = simulate(self.model, _SetPoints(set_points), t1, x0=x, t0=t0, settings=self.settings,
                          engine_factory=self._engine, bounds=self._bounds)
        if self.sling_stiffness is not None:
            result.events = sorted(result.events + _slack_events(result), key=lambda e: e.t)
        return result, self.state_at_end(result)

    def energy(self, result: SimulationResult) -> np.ndarray:
        """Mechanical energy (N,) [J] of a result's samples: T + P_G + the supports' (bilateral) and the
        sling's springs."""
        core = _core(Excavator.from_params(self.model.geometry()), self.sling_stiffness is not None)
        q, qd = result.q, result.qd
        if self.sling_stiffness is not None:
            q = np.column_stack([q, result.extra["sling_stretch"]])
            qd = np.column_stack([qd, result.extra["sling_stretch_rate"]])
        e = np.asarray(core.energy(q.T, qd.T, self.model.scenario_values)).ravel()
        if self.sling_stiffness is not None:
            e = e + 0.5 * self.sling_stiffness * result.extra["sling_stretch"] ** 2
        return e


def _slack_events(result: SimulationResult) -> list:
    """"slack" / "taut" events where the sling's stretch crosses 0 between samples (interpolated)."""
    eps, ts, events = result.extra["sling_stretch"], result.ts, []
    for i in np.flatnonzero((eps[1:] > 0) != (eps[:-1] > 0)):
        t = ts[i] + (ts[i + 1] - ts[i]) * eps[i] / (eps[i] - eps[i + 1])
        events.append(ContactEvent(float(t), "sling", "slack" if eps[i] > 0 else "taut"))
    return events
