"""Forward simulation of the passive coordinates for prescribed actuated motions.

The passive state ``xp = [theta1, theta5, s, theta1_d, theta5_d, s_d]`` is
integrated on the split (16) with unilateral supports: a support carries the
spring-damper force (14) only while it is compressed *and* the force presses
(``gap = max(dy, dy + b/k dy_d) < 0``). Contact changes are located as
terminal events and the integration restarts in the new contact mode, so the
right-hand side is smooth inside every integrated piece; touchdown with a
closing speed applies the damper's impact force at once.

The pieces are integrated by ``engines.CvodesEngine`` (CasADi's CVODES,
method ``"cvodes"``, the default, for trajectories with a closed form) or
``engines.ScipyEngine`` (scipy's ``solve_ivp``, e.g. ``"DOP853"``; also used
for sampled trajectories). Every output of a sample comes from one compiled
Function evaluated over all samples at once (``outputs.ROWS``).
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from . import kinematics as kin
from . import outputs as out
from .engines import CvodesEngine, EventSpec, NoClosedForm, ScipyEngine
from .errors import SimulationError
from .model import Excavator

SUPPORTS = ("A", "B")


@dataclass(frozen=True)
class SimulationSettings:
    """Options of the integrator."""

    #: "cvodes" (CasADi's CVODES; DOP853 for a sampled trajectory) or a scipy solve_ivp method
    method: str = "cvodes"
    rtol: float = 1e-9              #: relative tolerance
    atol: float = 1e-10             #: absolute tolerance (rad, m, rad/s, m/s)
    cvodes_atol_factor: float = 1e-2  #: CVODES runs at atol x this: it then matches DOP853's error at (rtol, atol)
    cvodes_chunk: int = 256         #: output samples per CVODES call
    #: CVODES: compile right-hand side and outputs to C once per geometry and kind of motion
    #: (None: if a C compiler is found)
    compiled: bool | None = None
    check_rate: float = 200.0       #: CVODES: contact functions are checked for sign changes at least this often [Hz]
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
    extra : name -> (N,) series of an extended plant (``plantmodel.PlantModel``), e.g. "sling_stretch" [m]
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
    #: name -> (N,) series of an extended plant's own coordinates and outputs (``plantmodel``), else empty
    extra: dict = field(default_factory=dict)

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
        cols.update(self.extra)
        return cols


def initial_state(model: Excavator, qa0, swing: float = 0.0, swing_rate: float = 0.0) -> np.ndarray:
    """Passive state at static equilibrium for arm pose ``qa0``, payload deflected by ``swing`` [rad]
    from the vertical with rate ``swing_rate`` [rad/s]. Shape (6,)."""
    q = model.equilibrium(qa0)
    return np.array([q[0], q[4] + swing, q[5], 0.0, swing_rate, 0.0])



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



def _engine(model: Excavator, trajectory, settings: SimulationSettings, h: float):
    """The integrator of the pieces: CVODES for a closed-form trajectory, else scipy (DOP853 unless told)."""
    if settings.method == "cvodes":
        try:
            return CvodesEngine(model, trajectory, settings.rtol, settings.atol * settings.cvodes_atol_factor, h,
                                settings.cvodes_chunk, settings.compiled)
        except NoClosedForm:
            return ScipyEngine(model, trajectory, "DOP853", settings.rtol, settings.atol)
    return ScipyEngine(model, trajectory, settings.method, settings.rtol, settings.atol)


def _decide_mode(engine, t, x, hint, k: float, tol: float = 1e-10) -> np.ndarray:
    """Contact mode consistent with the state; ties at gap = 0 go by the gap's rate."""
    row = engine.rows_one(t, x, hint)
    gap, dyd, frate = row[out.GAP], row[out.DYD], row[out.FORCE_RATE]
    mode = np.zeros(2)
    for i in range(2):
        if abs(gap[i]) > tol:
            mode[i] = 1.0 if gap[i] < 0 else 0.0
        else:
            # force_rate / k is the rate of dy + b/k dy_d; equal in both modes at a zero force
            rate = dyd[i] if dyd[i] <= 0.0 else frate[i] / k
            mode[i] = 1.0 if rate < 0 else 0.0
    return mode


def _output_grid(t0: float, t_end: float, rate: float) -> np.ndarray:
    n = int(math.floor((t_end - t0) * rate + 1e-9)) + 1
    ts = t0 + np.arange(n) / rate
    return np.append(ts, t_end) if ts[-1] < t_end - 1e-12 else ts


def simulate(model_or_problem, trajectory=None, t_end: float | None = None, *,
             x0=None, initial_swing: float = 0.0, initial_swing_rate: float = 0.0,
             settings: SimulationSettings | None = None, t0: float = 0.0, events=(), engine_factory=None,
             bounds=()) -> SimulationResult:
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
    engine_factory : callable (model, trajectory, settings, h) -> engine, optional
        The integrator of the pieces (``plantmodel`` passes an extended plant's; its state
        then has ``engine.n_x`` entries, the passive six first). Default: CVODES or scipy.
    bounds : sequence of float
        Further times [s] where a piece must end (a discontinuity of the right-hand side).

    Returns
    -------
    SimulationResult
    """
    if trajectory is None:
        problem = model_or_problem
        if getattr(problem, "machine", "planar") != "planar":
            raise SimulationError(f"problem {problem.name!r} has [machine] model = {problem.machine!r}, which the "
                                  "planar simulator does not run: use swingfree.slewing.simulate.simulate_problem")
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
    # CVODES checks events between samples: below check_rate, samples are computed finer and thinned at the end
    fine = max(1, math.ceil(settings.check_rate / settings.output_rate - 1e-9)) if settings.method == "cvodes" else 1
    h = 1.0 / (settings.output_rate * fine)
    grid = _output_grid(float(t0), float(t_end), settings.output_rate * fine)
    make = engine_factory or _engine
    engine = make(model, trajectory, settings, h)
    x = np.asarray(x0, dtype=float).copy()
    t = float(t0)
    bounds = sorted({b for b in (*trajectory.breakpoints, *bounds) if t0 < b < t_end}
                    | {c.t for c in changes if t0 < c.t < t_end} | {float(t_end)})
    mode = _decide_mode(engine, t, x, np.ones(2), model.params.k) if settings.unilateral else np.ones(2)
    samples = []    # (times, states, rows, sling taut) per piece
    log: list[ContactEvent] = []
    n_pieces, n_rhs = 0, 0
    while t < t_end:
        if n_pieces > settings.max_segments:
            raise SimulationError(f"more than {settings.max_segments} contact changes "
                                  f"before t = {t:.3f} s (chattering)")
        t_stop = next(b for b in bounds if b > t)
        spec = EventSpec(tuple(mode), settings.unilateral, settings.overturn_pitch,
                         None if rest is None else (rest[0], rest[1], loaded.params.L6x))
        k = int(np.searchsorted(grid, t - 1e-9))
        if k < grid.size and abs(grid[k] - t) <= 1e-9:  # the piece owns the sample at its start
            samples.append((grid[k:k + 1], x[None, :].copy(), engine.rows_one(t, x, mode)[None, :], rest is None))
        piece = engine.piece(t, x, t_stop, grid[(grid > t + 1e-9) & (grid < t_stop - 1e-9)], spec)
        n_pieces += 1
        n_rhs += piece.nfev
        samples.append((piece.ts, piece.xs, piece.rows, rest is None))
        log += [ContactEvent(te, SUPPORTS[i], "liftoff") for te, i in piece.liftoffs]
        t_new, x = piece.t_end, piece.x_end.copy()
        if piece.stop == "overturn":
            log.append(ContactEvent(t_new, "machine", "overturned"))
            t_end = t_new
            t = t_new
            break
        if piece.stop == "sling":
            x = _tighten(loaded, trajectory, t_new, x, rest)
            rest = None
            engine = make(loaded, trajectory, settings, h)
            log.append(ContactEvent(t_new, "sling", "tightening"))
        elif piece.stop == "contact":  # flip the mode of each support whose gap crossed
            dy = engine.rows_one(t_new, x, mode)[out.DY]
            mode = mode.copy()
            for i in piece.flips:
                mode[i] = 1.0 - mode[i]
                if not mode[i]:
                    log.append(ContactEvent(t_new, SUPPORTS[i], "release"))
                else:
                    log.append(ContactEvent(t_new, SUPPORTS[i], "engage" if dy[i] < -1e-9 else "touchdown"))
        for change in changes:
            if change.t == t_new and piece.stop == "bound":
                loaded = loaded.with_payload_fraction(change.fraction)
                if rest is None:
                    engine = make(loaded, trajectory, settings, h)
                log.append(ContactEvent(t_new, "payload", f"mass x {change.fraction:g}"))
        t = t_new
    samples.append((np.array([t_end]), x[None, :].copy(), engine.rows_one(t_end, x, mode)[None, :], rest is None))
    log.sort(key=lambda e: e.t)
    result = _assemble(trajectory, samples, float(t_end), log, n_pieces, n_rhs, getattr(engine, "extra_names", ()))
    return result if fine == 1 else _thin(result, float(t0), settings.output_rate)


def _tighten(loaded: Excavator, trajectory, t, x, rest) -> np.ndarray:
    qa, qad, _ = (v[0] for v in trajectory.evaluate([t]))
    q = np.r_[x[0], qa, 0.0, x[2]]
    px, py = kin.points(loaded.params, q)["P"]
    q[4] = math.atan2(rest[1] - py, rest[0] - px) - (q[0] + q[1] + q[2] + q[3] + loaded.params.delta)
    q[4] = math.remainder(q[4], 2 * math.pi)
    qd = sling_tightening(loaded, q, np.r_[x[3], qad, 0.0, x[5]])
    return np.array([q[0], q[4], q[5], qd[0], qd[4], qd[5]])



def _assemble(trajectory, samples, t_end, events, n_pieces, n_rhs, extra_names=()) -> SimulationResult:
    """The result from the samples of every piece (times, states, output rows, sling taut); the rows after
    ``outputs.ROWS`` are the series ``extra_names``."""
    ts = np.concatenate([s[0] for s in samples])
    xs = np.vstack([s[1] for s in samples])
    rows = np.vstack([s[2] for s in samples])
    taut = np.concatenate([np.full(s[0].size, s[3]) for s in samples])
    qa, qad, qadd = rows[:, out.QA], rows[:, out.QAD], rows[:, out.QADD]
    qdd_p = rows[:, out.QDD_PASSIVE]
    q = np.column_stack([xs[:, 0], qa, xs[:, 1], xs[:, 2]])
    qd = np.column_stack([xs[:, 3], qad, xs[:, 4], xs[:, 5]])
    qdd = np.column_stack([qdd_p[:, 0], qadd, qdd_p[:, 1], qdd_p[:, 2]])
    swing = np.where(taut, np.angle(np.exp(1j * rows[:, out.SLING])), np.nan)
    return SimulationResult(
        ts=ts, q=q, qd=qd, qdd=qdd, us_dyn=rows[:, out.US].copy(), us_static=rows[:, out.US_STATIC].copy(),
        normal_forces=rows[:, out.NORMAL], dy=rows[:, out.DY], tau=rows[:, out.TAU], swing=swing,
        h=rows[:, out.H], h_cmd=rows[:, out.H_CMD], t_motion=float(trajectory.t_motion), events=events,
        stats={"segments": n_pieces, "rhs_evaluations": int(n_rhs)},
        extra={name: rows[:, len(out.ROWS) + i].copy() for i, name in enumerate(extra_names)},
    )


def _thin(result: SimulationResult, t0: float, rate: float) -> SimulationResult:
    """Keep the samples on the output grid t0 + k / rate (and the last one)."""
    k = (result.ts - t0) * rate
    keep = np.abs(k - np.round(k)) < 1e-6
    keep[-1] = True
    arrays = {f: getattr(result, f)[keep] for f in ("ts", "q", "qd", "qdd", "us_dyn", "us_static", "normal_forces",
                                                     "dy", "tau", "swing", "h", "h_cmd")}
    return dataclasses.replace(result, **arrays, extra={k: v[keep] for k, v in result.extra.items()})
