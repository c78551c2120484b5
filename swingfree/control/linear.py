"""The linear time-varying model of the rest of a motion, on which the tracking MPC and the limiter predict.

``Linearisation`` holds the period model's Jacobians along a rollout (``step_jacobians``),
its outputs and their Jacobians, and the free motion after t_f (``tail_weight``: the
residual swing's quadratic form and the safety outputs at rest). ``safety_sensitivities``
are the rollout's d(u_s, N_A, N_B)/dtheta, ``sigma`` a first-order standard deviation
from them: the limiter's lower bounds and the MPC's robust rows use both.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .stepmodel import NTH, NZ, StepModel


@dataclass
class Linearisation:
    """The time-varying linear model of the periods k0 .. K - 1."""

    k0: int
    theta: np.ndarray
    zs: np.ndarray      #: linearisation states (n + 1, 15)
    us: np.ndarray      #: linearisation jerks (n, 3)
    A: np.ndarray       #: (n, 15, 15)
    B: np.ndarray       #: (n, 15, 3)
    y: np.ndarray       #: outputs at zs (n + 1, NY)
    C: np.ndarray       #: their Jacobians (n + 1, NY, 15)
    xp_rest: np.ndarray  #: passive rest state at the end pose for theta (6,)
    W: np.ndarray       #: tail weight (6, 6)
    tail_y: np.ndarray  #: (u_s, N_A, N_B) at rest in the end pose (3,) ...
    tail_T: np.ndarray  #: ... and their change with the passive deviation at t_f after the motion (m, 3, 6)
    P: np.ndarray       #: dz+/dtheta (n, 15, 4)
    sens: np.ndarray | None = None  #: d(u_s, N_A, N_B)/dtheta along zs (n + 1, 3, 4) (``safety_sensitivities``)
    cylinders: tuple | None = None  #: the cylinder rows g (n + 1, 5), dg/dz (n + 1, 5, 15) along zs (``hydrorows``)


def tail_weight(step_model: StepModel, z_rest, theta, h: float, tail: float, safety: float = 0.0,
                every: int = 1) -> tuple:
    """The free motion after t_f, linear about the rest state ``z_rest`` in the passive deviation e (6,) at t_f.

    Returns W (6, 6), y_rest (3,) and T (m, 3, 6): the mean square swing over ``tail`` seconds is e^T W e, and
    (u_s, N_A, N_B) at every ``every``-th period of the first ``safety`` seconds are y_rest + T e (m = 0 if none).
    """
    _, A, _, _ = step_model.step_jac(z_rest, np.zeros(3), theta, h)
    y_rest, C = step_model.outputs_jac(z_rest, theta)
    Ap, C = np.asarray(A)[9:, 9:], np.asarray(C)[:, 9:]
    W = np.zeros((6, 6))
    m, m_safe = max(1, int(round(tail / h))), int(round(safety / h))
    power, T = np.eye(6), []
    for i in range(1, max(m, m_safe) + 1):
        power = power @ Ap
        if i <= m:
            row = C[6] @ power
            W += np.outer(row, row)
        if i <= m_safe and i % every == 0:
            T.append(C[0:3] @ power)
    return W / m, np.asarray(y_rest).ravel()[0:3], np.asarray(T).reshape(-1, 3, 6)


def step_jacobians(sm: StepModel, zs, us, theta, h: float) -> tuple:
    """Per period of a trajectory: A (n, 15, 15), B (n, 15, 3) and dz+/dtheta (n, 15, 4)."""
    n = zs.shape[0]
    _, A, B, P = sm.step_jac.map(n)(zs.T, us.T, np.asarray(theta, float), h)
    return tuple(np.asarray(M).reshape(NZ, n, c).transpose(1, 0, 2) for M, c in ((A, NZ), (B, 3), (P, NTH)))


def safety_sensitivities(sm: StepModel, lin, rel: float = 1e-6) -> np.ndarray:
    """d(u_s, N_A, N_B)/dtheta (n + 1, 3, 4) [1/SI unit of theta] along the rollout of a linearisation ``lin``
    (``mpc.Linearisation``) with fixed jerks: through the state (dz/dtheta propagated by its period Jacobians A
    and dz+/dtheta P) and directly (forward differences of the outputs)."""
    zs, A, P, C, theta = lin.zs, lin.A, lin.P, lin.C, np.asarray(lin.theta, float)
    n1 = zs.shape[0]
    Z = np.zeros((n1, NZ, NTH))
    for i in range(n1 - 1):
        Z[i + 1] = A[i] @ Z[i] + P[i]
    out = sm.outputs.map(n1)
    y0 = np.asarray(out(zs.T, theta))[0:3]
    direct = np.empty((n1, 3, NTH))
    for j in range(NTH):
        step = rel * max(abs(theta[j]), 1e-9)
        th = theta.copy()
        th[j] += step
        with np.errstate(invalid="ignore", over="ignore"):  # a diverged rollout: nan, as its outputs
            direct[:, :, j] = ((np.asarray(out(zs.T, th))[0:3] - y0) / step).T
    return np.einsum("nij,njp->nip", C[:, 0:3, :], Z) + direct


def sigma(grad, cov) -> np.ndarray:
    """Standard deviation of g . e for gradients ``grad`` (..., 4) and the covariance of e (4, 4)."""
    return np.sqrt(np.maximum(np.einsum("...i,ij,...j->...", grad, cov, grad), 0.0))


def two_sided(G, y, lo: float, hi: float, scale: float) -> list:
    """Soft rows lo <= y + G v <= hi on the limit slack (column -1), each side with its own margin."""
    out = []
    if np.isfinite(lo):
        a = G.copy()
        a[:, -1] = 1.0
        out.append((a, lo - y, np.full(y.size, np.inf), (y - lo) / scale))
    if np.isfinite(hi):
        a = G.copy()
        a[:, -1] = -1.0
        out.append((a, np.full(y.size, -np.inf), hi - y, (hi - y) / scale))
    return out
