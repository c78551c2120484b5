"""Forward simulation of the passive coordinates for prescribed actuated motions.

The passive state ``xp = [theta1, theta5, s, theta1_d, theta5_d, s_d]`` is
integrated with scipy's ``solve_ivp`` (DOP853 at tight tolerance by default)
on the split (16) with unilateral supports: a support carries the
spring-damper force (14) only while it is compressed *and* the force presses
(``gap = max(dy, dy + b/k dy_d) < 0``). Contact changes are located as
terminal events and the integration restarts in the new contact mode, so the
right-hand side is smooth inside every integrated piece; touchdown with a
closing speed applies the damper's impact force at once.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import casadi as ca
import numpy as np
import scipy.integrate

from . import kinematics as kin
from .errors import SimulationError
from .model import Excavator

SUPPORTS = ("A", "B")


@dataclass(frozen=True)
class SimulationSettings:
    """Options of the integrator."""

    method: str = "DOP853"          #: scipy solve_ivp method
    rtol: float = 1e-9              #: relative tolerance
    atol: float = 1e-10             #: absolute tolerance (rad, m, rad/s, m/s)
    output_rate: float = 200.0      #: samples per second of the returned time series [Hz]
    unilateral: bool = True         #: supports can lift off (False: bilateral springs, as in an energy check)
    max_segments: int = 2000        #: contact changes allowed before giving up


@dataclass(frozen=True)
class ContactEvent:
    """A contact change of one support."""

    t: float        #: time [s]
    support: str    #: "A" or "B"
    kind: str       #: "liftoff" (dy crosses 0 upwards), "touchdown", "release" or "engage" (force crosses 0)


@dataclass
class SimulationResult:
    """Time series of a simulation; arrays are time-major.

    Attributes
    ----------
    ts : (N,) s
    q, qd, qdd : (N, 6) coordinates q = [theta1..theta5, s] and rates (rad, m)
    us_dyn : (N,) dynamic stability coefficient
    us_static : (N,) static stability coefficient of the same arm pose
    normal_forces : (N, 2) ground reactions N_A, N_B [N], >= 0
    dy : (N, 2) support deformations dy_A, dy_B [m]
    tau : (N, 3) driving torques tau2..tau4 [N m]
    swing : (N,) sling angle from the vertical [rad]
    h : (N, 2) cutting edge H position [m] (global: the deformed base moves it a few cm)
    h_cmd : (N, 2) cutting edge H in the undeformed base frame: the commanded path [m]
    t_motion : end of the prescribed motion [s]
    events : contact changes, in time order
    """

    ts: np.ndarray
    q: np.ndarray
    qd: np.ndarray
    qdd: np.ndarray
    us_dyn: np.ndarray
    us_static: np.ndarray
    normal_forces: np.ndarray
    dy: np.ndarray
    tau: np.ndarray
    swing: np.ndarray
    h: np.ndarray
    h_cmd: np.ndarray
    t_motion: float
    events: list = field(default_factory=list)
    stats: dict = field(default_factory=dict)

    def columns(self) -> dict:
        """Name -> (N,) array of every series, SI and radians (for CSV output)."""
        cols = {"t": self.ts}
        for i, name in enumerate(kin.Q_NAMES):
            cols[name] = self.q[:, i]
        for i, name in enumerate(kin.Q_NAMES):
            cols[name + "_d"] = self.qd[:, i]
        for i, name in enumerate(kin.Q_NAMES):
            cols[name + "_dd"] = self.qdd[:, i]
        cols.update({
            "x_H": self.h[:, 0], "y_H": self.h[:, 1], "x_H_cmd": self.h_cmd[:, 0], "y_H_cmd": self.h_cmd[:, 1],
            "us_dyn": self.us_dyn, "us_static": self.us_static,
            "N_A": self.normal_forces[:, 0], "N_B": self.normal_forces[:, 1],
            "dy_A": self.dy[:, 0], "dy_B": self.dy[:, 1],
            "tau2": self.tau[:, 0], "tau3": self.tau[:, 1], "tau4": self.tau[:, 2],
            "swing_deg": np.degrees(self.swing),
        })
        return cols


def initial_state(model: Excavator, qa0, swing: float = 0.0, swing_rate: float = 0.0) -> np.ndarray:
    """Passive state at static equilibrium for arm pose ``qa0``, payload deflected by ``swing`` [rad]
    from the vertical with rate ``swing_rate`` [rad/s]. Shape (6,)."""
    q = model.equilibrium(qa0)
    return np.array([q[0], q[4] + swing, q[5], 0.0, swing_rate, 0.0])


class _Dynamics:
    """Compiled right-hand side and contact functions for one model and trajectory."""

    def __init__(self, model: Excavator, trajectory):
        self.model = model
        self.trajectory = trajectory
        self.ratio = model.params.b / model.params.k
        t = ca.SX.sym("t")
        xp = ca.SX.sym("xp", 6)
        mode = ca.SX.sym("mode", 2)
        sym = trajectory.symbolic(t)
        if sym is not None:
            qa, qad, qadd = sym
            rhs = model.passive_rhs(xp, qa, qad, qadd, mode)
            gaps = model.passive_gaps(xp, qa, qad, qadd, mode)
            self._rhs = ca.Function("rhs", [t, xp, mode], [rhs])
            self._gaps = ca.Function("gaps", [t, xp, mode], list(gaps))
            self._fused = True
        else:
            self._fused = False
        self._cache_key = None
        self._cache_val = None

    def _joint(self, t):
        qa, qad, qadd = self.trajectory.evaluate([t])
        return qa[0], qad[0], qadd[0]

    def rhs(self, t, x, mode):
        if self._fused:
            return np.asarray(self._rhs(t, x, mode)).ravel()
        return np.asarray(self.model.passive_rhs(x, *self._joint(t), mode)).ravel()

    def gaps(self, t, x, mode):
        """(gap [m], dy [m], dy_d, force_rate) per support, each shape (2,)."""
        key = (t, x.tobytes(), tuple(mode))
        if key != self._cache_key:
            if self._fused:
                out = self._gaps(t, x, mode)
            else:
                out = self.model.passive_gaps(x, *self._joint(t), mode)
            gap, dy, dyd, frate = (np.asarray(v).ravel() for v in out)
            self._cache_key, self._cache_val = key, (np.maximum(dy, dy + self.ratio * dyd), dy, dyd, frate)
        return self._cache_val

    def decide_mode(self, t, x, mode_hint, tol=1e-10) -> np.ndarray:
        """Contact mode consistent with the state; ties at gap = 0 go by the gap's rate."""
        gap, dy, dyd, frate = self.gaps(t, x, mode_hint)
        mode = np.zeros(2)
        for i in range(2):
            if abs(gap[i]) > tol:
                mode[i] = 1.0 if gap[i] < 0 else 0.0
            else:
                # force_rate / k is the rate of dy + b/k dy_d; equal in both modes at a zero force
                rate = dyd[i] if dy[i] >= dy[i] + self.ratio * dyd[i] else frate[i] / self.model.params.k
                mode[i] = 1.0 if rate < 0 else 0.0
        return mode


def _segment_events(dynamics: _Dynamics, mode):
    events = []
    for i in range(2):
        def gap_event(t, x, i=i):
            return dynamics.gaps(t, x, mode)[0][i]
        gap_event.terminal = True
        gap_event.direction = 1.0 if mode[i] else -1.0
        events.append(gap_event)
    for i in range(2):
        def dy_event(t, x, i=i):
            return dynamics.gaps(t, x, mode)[1][i]
        dy_event.terminal = False
        dy_event.direction = 1.0  # lift-off; touchdown is the gap event
        events.append(dy_event)
    return events


def simulate(model_or_problem, trajectory=None, t_end: float | None = None, *,
             x0=None, initial_swing: float = 0.0, initial_swing_rate: float = 0.0,
             settings: SimulationSettings | None = None, t0: float = 0.0) -> SimulationResult:
    """Simulate the excavator for a prescribed motion of theta2..theta4.

    Call as ``simulate(problem)`` with a ``problem.Problem``, or as
    ``simulate(model, trajectory, t_end, ...)``.

    Parameters
    ----------
    model_or_problem : Excavator or Problem
    trajectory : object with ``evaluate(ts)`` (and optionally ``symbolic(t)``), ``t_motion``, ``breakpoints``
    t_end : float
        End time [s] of the simulation, which starts at ``t0`` (default 0).
    x0 : array (6,), optional
        Passive state [theta1, theta5, s, rates]; default: equilibrium at the
        trajectory's start with the payload deflected by ``initial_swing`` [rad]
        from the vertical, swinging at ``initial_swing_rate`` [rad/s].
    settings : SimulationSettings

    Returns
    -------
    SimulationResult
    """
    if trajectory is None:
        problem = model_or_problem
        return simulate(problem.model, problem.trajectory, problem.t_end,
                        x0=x0, initial_swing=problem.initial_swing,
                        initial_swing_rate=problem.initial_swing_rate, settings=settings or problem.simulation)
    model: Excavator = model_or_problem
    settings = settings or SimulationSettings()
    if t_end is None or not t_end > t0:
        raise SimulationError(f"t_end must be > t0 = {t0} s, got {t_end!r}")
    dynamics = _Dynamics(model, trajectory)
    if x0 is None:
        qa0 = trajectory.evaluate([t0])[0][0]
        x0 = initial_state(model, qa0, initial_swing, initial_swing_rate)
    x = np.asarray(x0, dtype=float).copy()
    t = float(t0)
    bounds = sorted({b for b in trajectory.breakpoints if t0 < b < t_end} | {float(t_end)})
    mode = dynamics.decide_mode(t, x, np.ones(2)) if settings.unilateral else np.ones(2)
    pieces = []     # (t0, t1, dense solution, mode)
    events: list[ContactEvent] = []
    n_rhs = 0
    while t < t_end:
        if len(pieces) > settings.max_segments:
            raise SimulationError(f"more than {settings.max_segments} contact changes before t = {t:.3f} s (chattering)")
        t_stop = next(b for b in bounds if b > t)
        evs = _segment_events(dynamics, mode) if settings.unilateral else None
        sol = scipy.integrate.solve_ivp(
            lambda tt, xx, m=mode: dynamics.rhs(tt, xx, m), (t, t_stop), x,
            method=settings.method, rtol=settings.rtol, atol=settings.atol,
            events=evs, dense_output=True,
        )
        n_rhs += sol.nfev
        if sol.status < 0:
            raise SimulationError(f"integration failed at t = {sol.t[-1]:.4f} s: {sol.message}")
        t_new = float(sol.t[-1])
        pieces.append((t, t_new, sol.sol, mode.copy()))
        if settings.unilateral:
            for i, name in enumerate(SUPPORTS):
                for te in sol.t_events[2 + i]:
                    if te > t:
                        if dynamics.gaps(te, sol.sol(te), mode)[2][i] > 0:
                            events.append(ContactEvent(float(te), name, "liftoff"))
        x = sol.y[:, -1].copy()
        if sol.status == 1:  # a contact change: flip the mode of each support whose gap crossed
            dy = dynamics.gaps(t_new, x, mode)[1]
            for i, name in enumerate(SUPPORTS):
                if sol.t_events[i].size:
                    mode = mode.copy()
                    mode[i] = 1.0 - mode[i]
                    if not mode[i]:
                        events.append(ContactEvent(t_new, name, "release"))
                    else:
                        events.append(ContactEvent(t_new, name, "engage" if dy[i] < -1e-9 else "touchdown"))
        t = t_new
    events.sort(key=lambda e: e.t)
    return _assemble(model, trajectory, pieces, float(t0), float(t_end), settings, events, n_rhs)


def _assemble(model, trajectory, pieces, t0, t_end, settings, events, n_rhs) -> SimulationResult:
    n = int(math.floor((t_end - t0) * settings.output_rate + 1e-9)) + 1
    ts = t0 + np.arange(n) / settings.output_rate
    if ts[-1] < t_end - 1e-12:
        ts = np.append(ts, t_end)
    xs = np.empty((ts.size, 6))
    modes = np.empty((ts.size, 2))
    starts = np.array([p[0] for p in pieces])
    idx = np.clip(np.searchsorted(starts, ts, side="right") - 1, 0, len(pieces) - 1)
    for k, (t0, t1, dense, mode) in enumerate(pieces):
        sel = idx == k
        if np.any(sel):
            xs[sel] = dense(np.clip(ts[sel], t0, t1)).T
            modes[sel] = mode
    qa, qad, qadd = trajectory.evaluate(ts)
    out = model.passive_outputs(xs.T, qa.T, qad.T, qadd.T, modes.T)
    qdd_p, tau, us, _, _, _, nf, dy, _ = (np.asarray(v, dtype=float).T for v in out)
    q = np.column_stack([xs[:, 0], qa, xs[:, 1], xs[:, 2]])
    qd = np.column_stack([xs[:, 3], qad, xs[:, 4], xs[:, 5]])
    qdd = np.column_stack([qdd_p[:, 0], qadd, qdd_p[:, 1], qdd_p[:, 2]])
    pts = kin.points(model.params, q.T)
    cmd = kin.task_pose(model.params, qa.T)
    return SimulationResult(
        ts=ts, q=q, qd=qd, qdd=qdd, us_dyn=us.ravel(), us_static=np.atleast_1d(model.static_stability(qa)),
        normal_forces=nf, dy=dy, tau=tau, swing=np.asarray(model.swing_angle(q)),
        h=np.column_stack(pts["H"]), h_cmd=np.column_stack(cmd[:2]), t_motion=float(trajectory.t_motion), events=events,
        stats={"segments": len(pieces), "rhs_evaluations": int(n_rhs)},
    )
