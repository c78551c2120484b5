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
from .fastcall import BufferedFunction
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
    overturn_pitch: float = 0.35    #: |theta1| [rad] at which the machine counts as overturned and the run stops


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
        t = ca.SX.sym("t")
        xp = ca.SX.sym("xp", 6)
        mode = ca.SX.sym("mode", 2)
        sym = trajectory.symbolic(t)
        if sym is not None:  # closed-form motion: one fused function of (t, x, mode)
            qa, qad, qadd = sym
            self._rhs = BufferedFunction(ca.Function("rhs", [t, xp, mode], [model.passive_rhs(xp, qa, qad, qadd, mode)]))
            self._gaps = BufferedFunction(ca.Function("gaps", [t, xp, mode], list(model.passive_gaps(xp, qa, qad, qadd, mode))))
            self._fused = True
        else:
            self._rhs = BufferedFunction(model.passive_rhs)
            self._gaps = BufferedFunction(model.passive_gaps)
            self._fused = False
        self._cache_key = None
        self._cache_val = None

    def _joint(self, t):
        qa, qad, qadd = self.trajectory.evaluate([t])
        return qa[0], qad[0], qadd[0]

    def rhs(self, t, x, mode):
        if self._fused:
            return self._rhs(t, x, mode)[0].copy()
        return self._rhs(x, *self._joint(t), mode)[0].copy()

    def gaps(self, t, x, mode):
        """(gap [m], dy [m], dy_d, force_rate) per support, each shape (2,)."""
        key = (t, x.tobytes(), tuple(mode))
        if key != self._cache_key:
            if self._fused:
                out = self._gaps(t, x, mode)
            else:
                out = self._gaps(x, *self._joint(t), mode)
            self._cache_key, self._cache_val = key, tuple(v.copy() for v in out)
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
                rate = dyd[i] if dyd[i] <= 0.0 else frate[i] / self.model.params.k
                mode[i] = 1.0 if rate < 0 else 0.0
        return mode


def _never(t, x):
    return 1.0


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


@dataclass(frozen=True)
class MassChange:
    """At time ``t`` [s] the payload mass becomes ``fraction`` of its value (spillage, a failed
    sling or hanging element; 0 = the whole load is lost). The state is continuous."""

    t: float
    fraction: float

    def __post_init__(self):
        if not 0.0 <= self.fraction or not math.isfinite(self.t):
            raise SimulationError(f"MassChange needs fraction >= 0 and a finite time, got {self}")


@dataclass(frozen=True)
class SlackSling:
    """The payload starts resting on the ground with its sling slack by ``slack`` [m].

    It lies at R0, ``L - slack`` below the lifting point's start position, and
    carries no load until the distance |P - R0| reaches the sling length L.
    Then the rigid sling tightens in an inelastic impact: the passive
    generalized momentum of the machine is conserved (the prescribed joints
    keep their rates, their actuators supply the impulse), and the payload
    leaves the ground with the velocity the taut sling gives it.
    """

    slack: float

    def __post_init__(self):
        if not self.slack > 0:
            raise SimulationError(f"SlackSling needs slack > 0 m, got {self.slack!r}")


def sling_tightening(loaded: Excavator, q, qd) -> np.ndarray:
    """Generalized velocities just after a slack sling tightens at configuration ``q``.

    ``q[4]`` must already point the sling at the resting payload; ``qd`` are the
    velocities just before (the payload at rest). Rows theta1, s and theta5 of
    the generalized momentum are conserved: M(q)[I, :] qd+ = p-_I, where p- is
    the momentum of the machine alone and qd+_II = qd_II.
    """
    empty = loaded.without_payload()
    qd_before = np.array(qd, dtype=float)
    qd_before[4] = 0.0
    p_before = empty.mass_matrix(q) @ qd_before
    m = loaded.mass_matrix(q)
    i, ii = list(kin.PASSIVE), list(kin.ACTUATED)
    qd_after = qd_before.copy()
    qd_after[i] = np.linalg.solve(m[np.ix_(i, i)], p_before[i] - m[np.ix_(i, ii)] @ qd_before[ii])
    return qd_after


def simulate(model_or_problem, trajectory=None, t_end: float | None = None, *,
             x0=None, initial_swing: float = 0.0, initial_swing_rate: float = 0.0,
             settings: SimulationSettings | None = None, t0: float = 0.0, events=()) -> SimulationResult:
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
    events : sequence of MassChange and at most one SlackSling
        Hybrid events of the payload.

    Returns
    -------
    SimulationResult
    """
    if trajectory is None:
        problem = model_or_problem
        return simulate(problem.model, problem.trajectory, problem.t_end,
                        x0=x0, initial_swing=problem.initial_swing,
                        initial_swing_rate=problem.initial_swing_rate, settings=settings or problem.simulation,
                        events=problem.events)
    loaded: Excavator = model_or_problem
    settings = settings or SimulationSettings()
    if t_end is None or not t_end > t0:
        raise SimulationError(f"t_end must be > t0 = {t0} s, got {t_end!r}")
    slack = [e for e in events if isinstance(e, SlackSling)]
    changes = sorted((e for e in events if isinstance(e, MassChange)), key=lambda e: e.t)
    if len(slack) > 1:
        raise SimulationError("at most one SlackSling event")
    model = loaded.without_payload() if slack else loaded
    qa0 = trajectory.evaluate([t0])[0][0]
    if x0 is None:
        x0 = initial_state(model, qa0, 0.0 if slack else initial_swing, 0.0 if slack else initial_swing_rate)
    rest = None
    if slack:
        p0 = kin.points(loaded.params, np.r_[x0[0], qa0, x0[1], x0[2]])["P"]
        rest = np.array([p0[0], p0[1] - (loaded.params.L6x - slack[0].slack)])
    dynamics = _Dynamics(model, trajectory)
    x = np.asarray(x0, dtype=float).copy()
    t = float(t0)
    bounds = sorted({b for b in trajectory.breakpoints if t0 < b < t_end}
                    | {c.t for c in changes if t0 < c.t < t_end} | {float(t_end)})
    mode = dynamics.decide_mode(t, x, np.ones(2)) if settings.unilateral else np.ones(2)
    pieces = []     # (t0, t1, dense solution, mode, model, sling taut)
    log: list[ContactEvent] = []
    n_rhs = 0
    while t < t_end:
        if len(pieces) > settings.max_segments:
            raise SimulationError(f"more than {settings.max_segments} contact changes before t = {t:.3f} s (chattering)")
        t_stop = next(b for b in bounds if b > t)
        evs = _segment_events(dynamics, mode) if settings.unilateral else [_never, _never, _never, _never]
        evs.append(_overturn_event(settings.overturn_pitch))
        if rest is not None:
            evs.append(_sling_event(loaded.params, trajectory, rest))
        sol = scipy.integrate.solve_ivp(
            lambda tt, xx, m=mode: dynamics.rhs(tt, xx, m), (t, t_stop), x,
            method=settings.method, rtol=settings.rtol, atol=settings.atol,
            events=evs or None, dense_output=True,
        )
        n_rhs += sol.nfev
        if sol.status < 0:
            raise SimulationError(f"integration failed at t = {sol.t[-1]:.4f} s: {sol.message}")
        t_new = float(sol.t[-1])
        pieces.append((t, t_new, sol.sol, mode.copy(), dynamics.model, rest is None))
        if settings.unilateral:
            for i, name in enumerate(SUPPORTS):
                for te in sol.t_events[2 + i]:
                    if te > t and dynamics.gaps(te, sol.sol(te), mode)[2][i] > 0:
                        log.append(ContactEvent(float(te), name, "liftoff"))
        x = sol.y[:, -1].copy()
        if sol.status == 1 and sol.t_events[4].size:
            log.append(ContactEvent(t_new, "machine", "overturned"))
            t_end = t_new
            break
        if sol.status == 1 and rest is not None and sol.t_events[-1].size:
            x = _tighten(loaded, trajectory, t_new, x, rest)
            rest = None
            dynamics = _Dynamics(loaded, trajectory)
            log.append(ContactEvent(t_new, "sling", "tightening"))
        elif sol.status == 1:  # a contact change: flip the mode of each support whose gap crossed
            dy = dynamics.gaps(t_new, x, mode)[1]
            for i, name in enumerate(SUPPORTS):
                if sol.t_events[i].size:
                    mode = mode.copy()
                    mode[i] = 1.0 - mode[i]
                    if not mode[i]:
                        log.append(ContactEvent(t_new, name, "release"))
                    else:
                        log.append(ContactEvent(t_new, name, "engage" if dy[i] < -1e-9 else "touchdown"))
        for change in changes:
            if change.t == t_new and sol.status == 0:
                loaded = loaded.with_payload_fraction(change.fraction)
                if rest is None:
                    dynamics = _Dynamics(loaded, trajectory)
                log.append(ContactEvent(t_new, "payload", f"mass x {change.fraction:g}"))
        t = t_new
    log.sort(key=lambda e: e.t)
    return _assemble(trajectory, pieces, float(t0), float(t_end), settings, log, n_rhs)


def _overturn_event(limit: float):
    """Terminal event: the base pitch |theta1| reaches ``limit``: the machine has tipped over."""
    def event(t, x):
        return abs(x[0]) - limit
    event.terminal = True
    event.direction = 1.0
    return event


def _sling_event(params, trajectory, rest):
    """Terminal event: |P - R0| - L crosses zero upwards (the slack sling becomes taut)."""
    def event(t, x):
        qa = trajectory.evaluate([t])[0][0]
        px, py = kin.points(params, np.r_[x[0], qa, x[1], x[2]])["P"]
        return math.hypot(px - rest[0], py - rest[1]) - params.L6x
    event.terminal = True
    event.direction = 1.0
    return event


def _tighten(loaded: Excavator, trajectory, t, x, rest) -> np.ndarray:
    qa, qad, _ = (v[0] for v in trajectory.evaluate([t]))
    q = np.r_[x[0], qa, 0.0, x[2]]
    px, py = kin.points(loaded.params, q)["P"]
    q[4] = math.atan2(rest[1] - py, rest[0] - px) - (q[0] + q[1] + q[2] + q[3] + loaded.params.delta)
    q[4] = math.remainder(q[4], 2 * math.pi)
    qd = sling_tightening(loaded, q, np.r_[x[3], qad, 0.0, x[5]])
    return np.array([q[0], q[4], q[5], qd[0], qd[4], qd[5]])


def _assemble(trajectory, pieces, t0, t_end, settings, events, n_rhs) -> SimulationResult:
    n = int(math.floor((t_end - t0) * settings.output_rate + 1e-9)) + 1
    ts = t0 + np.arange(n) / settings.output_rate
    if ts[-1] < t_end - 1e-12:
        ts = np.append(ts, t_end)
    xs = np.empty((ts.size, 6))
    modes = np.empty((ts.size, 2))
    starts = np.array([p[0] for p in pieces])
    idx = np.clip(np.searchsorted(starts, ts, side="right") - 1, 0, len(pieces) - 1)
    for k, (pt0, pt1, dense, mode, _, _) in enumerate(pieces):
        sel = idx == k
        if np.any(sel):
            xs[sel] = dense(np.clip(ts[sel], pt0, pt1)).T
            modes[sel] = mode
    qa, qad, qadd = trajectory.evaluate(ts)
    qdd_p, tau, us = np.empty((ts.size, 3)), np.empty((ts.size, 3)), np.empty(ts.size)
    nf, dy, us_st = np.empty((ts.size, 2)), np.empty((ts.size, 2)), np.empty(ts.size)
    taut = np.ones(ts.size, dtype=bool)
    models = {}
    for k, piece in enumerate(pieces):
        models.setdefault(id(piece[4]), (piece[4], []))[1].append(k)
        if not piece[5]:
            taut[idx == k] = False
    for model, ks in models.values():
        sel = np.isin(idx, ks)
        out = model.passive_outputs(xs[sel].T, qa[sel].T, qad[sel].T, qadd[sel].T, modes[sel].T)
        qdd_p[sel], tau[sel], u, _, _, _, nf[sel], dy[sel], _ = (np.asarray(v, dtype=float).T for v in out)
        us[sel] = u.ravel()
        us_st[sel] = np.atleast_1d(model.static_stability(qa[sel]))
    q = np.column_stack([xs[:, 0], qa, xs[:, 1], xs[:, 2]])
    qd = np.column_stack([xs[:, 3], qad, xs[:, 4], xs[:, 5]])
    qdd = np.column_stack([qdd_p[:, 0], qadd, qdd_p[:, 1], qdd_p[:, 2]])
    model = pieces[-1][4]
    pts = kin.points(model.params, q.T)
    cmd = kin.task_pose(model.params, qa.T)
    swing = np.where(taut, np.asarray(model.swing_angle(q)), np.nan)
    return SimulationResult(
        ts=ts, q=q, qd=qd, qdd=qdd, us_dyn=us, us_static=us_st,
        normal_forces=nf, dy=dy, tau=tau, swing=swing,
        h=np.column_stack(pts["H"]), h_cmd=np.column_stack(cmd[:2]), t_motion=float(trajectory.t_motion), events=events,
        stats={"segments": len(pieces), "rhs_evaluations": int(n_rhs)},
    )
