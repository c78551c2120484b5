"""Initial guesses of the collocation NLP: the paper's quintic, or a previous plan for a re-plan."""

from __future__ import annotations

import numpy as np

from ..trajectories import Quintic


def quintic_profile(p0, pf, t_f: float, ts):
    """The paper's quintic (1) per task coordinate from p0 to pf (3,): (p, p_d, p_dd, p_ddd), each (N, 3)."""
    profiles = [Quintic(float(a), float(b), t_f) for a, b in zip(p0, pf)]
    p, v, a = (np.column_stack(c) for c in zip(*(q.values(ts) for q in profiles)))
    return p, v, a, np.column_stack([q.jerk(ts) for q in profiles])


def theta5_rest(model, end) -> float:
    """theta5 of the payload hanging at rest with the cutting edge at ``end`` (x_H, y_H, phi)."""
    q = model.equilibrium(model.inverse_kinematics(*end[:3]))
    return float(q[4])


def _cold(model, x0, end, t_f: float, ts):
    """The quintic along the straight line, with the passive state moving linearly from the start to rest
    in the end pose (a simulated quintic as the guess took more iterations)."""
    prof = quintic_profile(x0[:3], end[:3], t_f, ts)
    frac = np.clip(ts / t_f, 0, 1)[:, None]
    xp = x0[9:15] * (1 - frac) + frac * np.r_[x0[9], theta5_rest(model, end), x0[11], 0, 0, 0]
    xp[:, [0, 2]] = x0[[9, 11]]
    return np.hstack([*prof[:3], xp]), np.zeros((ts.size, 3))


def _warm(previous, t0: float, ts):
    """The previous plan from ``t0`` on, with the passive motion and its accelerations from its
    verifying re-simulation where it has one."""
    p, v, a = previous.task(t0 + ts)
    if previous.resim is not None:
        sim = previous.resim
        cols = [c[:, i] for c in (sim.q, sim.qd, sim.qdd) for i in (0, 4, 5)]
        xa = np.column_stack([np.interp(t0 + ts, sim.ts, c) for c in cols])
        return np.hstack([p, v, a, xa[:, :6]]), xa[:, 6:]
    t_nodes = previous.t0 + np.linspace(0, previous.t_f, previous.xs.shape[0])
    xp = np.array([np.interp(t0 + ts, t_nodes, previous.xs[:, 9 + i]) for i in range(6)]).T
    return np.hstack([p, v, a, xp]), np.zeros((ts.size, 3))


def initial_guess(model, tau, n: int, t_f: float, x0, end, previous=None, t0: float = 0.0) -> dict:
    """A guess of the nominal solution on a grid of ``n`` intervals over ``t_f`` [s].

    ``tau`` are the local collocation times (d + 1,), ``x0`` the start state (15,),
    ``end`` the end state (9,), ``previous`` a ``PlanResult`` to warm-start from
    (its time ``t0`` onwards). Returns ``xs`` (n + 1, 15), ``ac`` (n d, 3),
    ``us`` (n, 3), ``z`` and ``t_f``, as ``Layout.pack`` takes them.
    """
    x0 = np.asarray(x0, dtype=float)
    t_nodes = np.arange(n + 1) / n * t_f
    t_coll = np.concatenate([(k + tau[1:]) / n * t_f for k in range(n)])
    guess = (lambda ts: _warm(previous, t0, ts)) if previous is not None else \
        (lambda ts: _cold(model, x0, end, t_f, ts))
    xs = guess(t_nodes)[0]
    ac = guess(t_coll)[1]
    xs[0] = x0
    if previous is not None:
        tm = t0 + (np.arange(n) + 0.5) / n * t_f
        h_prev = previous.t_f / previous.us.shape[0]
        k = np.minimum(((tm - previous.t0) / h_prev).astype(int), previous.us.shape[0] - 1)
        us, z0 = previous.us[np.clip(k, 0, None)], previous.z
    else:
        us = quintic_profile(x0[:3], end[:3], t_f, (np.arange(n) + 0.5) / n * t_f)[3]
        z0 = 1.0
    return {"xs": xs, "ac": ac, "us": us, "z": z0, "t_f": t_f}
