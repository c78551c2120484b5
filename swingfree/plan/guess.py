"""Initial guesses of the collocation NLP: the paper's quintic, or a previous plan for a re-plan."""

from __future__ import annotations

import numpy as np

from ..errors import SwingfreeError
from ..trajectories import Quintic


def quintic_profile(p0, pf, t_f: float, ts):
    """The paper's quintic (1) per task coordinate from p0 to pf (3,): (p, p_d, p_dd, p_ddd), each (N, 3)."""
    profiles = [Quintic(float(a), float(b), t_f) for a, b in zip(p0, pf)]
    p, v, a = (np.column_stack(c) for c in zip(*(q.values(ts) for q in profiles)))
    return p, v, a, np.column_stack([q.jerk(ts) for q in profiles])


def waypoint_profile(waypoints, t_f: float, ts):
    """Rest-to-rest quintics through ``waypoints`` (k, 3), each leg's time proportional to its length:
    (p, p_d, p_dd, p_ddd), each (N, 3), at times ``ts``."""
    wp = np.asarray(waypoints, dtype=float)
    lengths = np.linalg.norm(np.diff(wp[:, :2], axis=0), axis=1) + np.abs(np.diff(wp[:, 2]))
    ends = np.r_[0.0, np.cumsum(lengths / lengths.sum() * t_f)]
    ts = np.asarray(ts, dtype=float)
    out = [np.zeros((ts.size, 3)) for _ in range(4)]
    for k in range(len(wp) - 1):
        inside = (ts >= ends[k]) & ((ts < ends[k + 1]) | (k == len(wp) - 2))
        leg = quintic_profile(wp[k], wp[k + 1], ends[k + 1] - ends[k], ts[inside] - ends[k])
        for o, v in zip(out, leg):
            o[inside] = v
    return tuple(out)


def clear_waypoints(model, req, margin: float = 0.3) -> np.ndarray:
    """Lift, traverse, lower: the start, the start raised and the end raised to a height where the hanging
    payload clears the scene by ``req.clearance + margin`` (as far as the machine reaches), the end."""
    start, end = np.asarray(req.start_pose), np.asarray(req.end_pose)
    q = model.equilibrium(model.inverse_kinematics(*start))
    pts = model.points(q)
    below = pts["H"][1] - pts["R"][1]  # how far the payload hangs below H
    lo, hi = min(start[0], end[0]) - 2.0, max(start[0], end[0]) + 2.0
    tops = [v[1] for poly in req.scene.polygons for v in poly.vertices if lo <= v[0] <= hi]
    safe = max(tops, default=-np.inf) + req.clearance + req.payload_radius + margin + below
    raised = []
    for pose in (start, end):
        y = max(pose[1], safe)
        while y > pose[1] and not _reachable(model, pose[0], y, pose[2]):
            y -= 0.1
        raised.append([pose[0], max(y, pose[1]), pose[2]])
    wp = [start, *raised, end]
    return np.array([p for i, p in enumerate(wp) if i == 0 or np.linalg.norm(np.subtract(p, wp[i - 1])) > 1e-6])


def _reachable(model, x, y, phi) -> bool:
    try:
        model.inverse_kinematics(x, y, phi)
    except SwingfreeError:
        return False
    return True


def theta5_rest(model, end) -> float:
    """theta5 of the payload hanging at rest with the cutting edge at ``end`` (x_H, y_H, phi)."""
    q = model.equilibrium(model.inverse_kinematics(*end[:3]))
    return float(q[4])


def _cold(model, x0, end, t_f: float, ts, waypoints=None):
    """The quintic along the straight line (or through ``waypoints``), with the passive state moving linearly
    from the start to rest in the end pose (a simulated quintic as the guess took more iterations)."""
    prof = quintic_profile(x0[:3], end[:3], t_f, ts) if waypoints is None else waypoint_profile(waypoints, t_f, ts)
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


def initial_guess(model, tau, n: int, t_f: float, x0, end, previous=None, t0: float = 0.0,
                  waypoints=None) -> dict:
    """A guess of the nominal solution on a grid of ``n`` intervals over ``t_f`` [s].

    ``tau`` are the local collocation times (d + 1,), ``x0`` the start state (15,),
    ``end`` the end state (9,), ``previous`` a ``PlanResult`` to warm-start from
    (its time ``t0`` onwards); without one, ``waypoints`` (k, 3) replace the straight
    line (``clear_waypoints``: a guess that does not start inside an obstacle).
    Returns ``xs`` (n + 1, 15), ``ac`` (n d, 3),
    ``us`` (n, 3), ``z`` and ``t_f``, as ``Layout.pack`` takes them.
    """
    x0 = np.asarray(x0, dtype=float)
    t_nodes = np.arange(n + 1) / n * t_f
    t_coll = np.concatenate([(k + tau[1:]) / n * t_f for k in range(n)])
    guess = (lambda ts: _warm(previous, t0, ts)) if previous is not None else \
        (lambda ts: _cold(model, x0, end, t_f, ts, waypoints))
    xs = guess(t_nodes)[0]
    ac = guess(t_coll)[1]
    xs[0] = x0
    if previous is not None:
        tm = t0 + (np.arange(n) + 0.5) / n * t_f
        h_prev = previous.t_f / previous.us.shape[0]
        k = np.minimum(((tm - previous.t0) / h_prev).astype(int), previous.us.shape[0] - 1)
        us, z0 = previous.us[np.clip(k, 0, None)], previous.z
    else:
        tm = (np.arange(n) + 0.5) / n * t_f
        us = (quintic_profile(x0[:3], end[:3], t_f, tm) if waypoints is None else
              waypoint_profile(waypoints, t_f, tm))[3]
        z0 = 1.0
    return {"xs": xs, "ac": ac, "us": us, "z": z0, "t_f": t_f}
