"""Free decay of the base (heave s, pitch theta1) of the full simulator against the two-mode oracle.

The arm is held still, the hook is empty (``Excavator.without_payload``: 1 g,
whose inertia is 4e-8 of the machine's and is left out of the dynamics), so
the machine is one rigid body on two spring-damper tyres: the paper's model
(23). The oracle is built here from the paper's Table 1 as parsed from its
text (``tests/seed_table.py``), *not* from swingfree's parameters, so a changed
Table 1 data file or a changed model both show:

    M = diag(m, J),  K = k [[2, L1], [L1, L2]] + [[0, 0], [0, kappa]],  B = b [[2, L1], [L1, L2]]

in the coordinates (s_C, theta): vertical motion of the mass centre C and
pitch, with L1 = l_B - l_A, L2 = l_A^2 + l_B^2 and l_A, l_B the horizontal
distances from C to the supports at the equilibrium. Two terms the paper's
free body does not have, because swingfree's base cannot surge (its origin
C1 stays on a vertical line), are included and derived below: J = J_C + m c^2
(C, a height c above C1, moves sideways by -c theta) and the geometric
stiffness kappa = sum_i F_i d^2(dy_i)/d theta^2 - m g c of the preloaded tyres
and the raised mass centre. Without them the time series is 10 % off (the
pitch-dominated mode 3.5 % too fast): measured when the test was written.

Tolerances (measured on this machine with the default integrator, rtol 1e-9):
the time series agree to 1.5e-4 of their amplitude, a first-order effect of
the amplitude (8.4e-5 at half of it, 2.6e-4 at twice); the fitted damped
frequencies to 6.5e-6 and the decay rates to 4.2e-5 (relative); the rest
state to 0 m and 5e-18 rad. Halving the tyre
damping b moves the decay rates by 50 % and the time series by 0.37 of the
amplitude; moving support B by 10 cm (xB 1.5 -> 1.6) moves the equilibrium
pitch by 1.2e-3 rad and the time series by 1.9 amplitudes.
"""

import math

import numpy as np
import pytest
import scipy.optimize

from swingfree import Excavator
from swingfree.identify import fit_free_decay
from swingfree.simulate import simulate
from swingfree.trajectories import Quintic, TaskSpaceTrajectory

from .seed_table import TABLE1

G = 9.81                       #: the paper gives no g; swingfree's default
POSE = (4.0, 0.0, math.pi)     #: cutting edge H (x_H, y_H) [m] and bucket angle phi [rad] held still
V0, W0 = -5e-3, 2e-3           #: initial heave rate of C1 [m/s] and pitch rate [rad/s] (a small boom-stop impulse)
T_END = 4.0                    #: [s]: the slower mode decays to 6 %

TOL_SERIES = 1e-3              # of the amplitude; measured 1.5e-4 (nonlinearity, first order in the amplitude)
TOL_FREQ = 1e-4                # relative; measured 6.5e-6 (fast mode), 6e-8 (slow)
TOL_RATE = 1e-3                # relative; measured 4.2e-5 (slow mode), 9e-6 (fast)
# model.equilibrium accepts a residual of 1e-9 of the weight, 2.2e-4 N: 2.4e-11 m on the heave
# stiffness 2k and 1.2e-11 rad on the pitch stiffness k L2; measured 0 m and 5e-18 rad
TOL_EQ_S, TOL_EQ_TH = 5e-11, 5e-11   # [m], [rad]


def _rot(angle: float, x: float, y: float) -> np.ndarray:
    """Vector (x, y) rotated by ``angle`` [rad]."""
    c, s = math.cos(angle), math.sin(angle)
    return np.array([x * c - y * s, x * s + y * c])


def rigid_machine(p: dict, qa) -> dict:
    """Mass, mass centre and inertia of base and arm locked in pose ``qa``, from Table 1 alone.

    Parameters
    ----------
    p : dict
        Table 1 as ExcavatorParams field -> SI value (``seed_table.TABLE1``).
    qa : array (3,)
        theta2, theta3, theta4 [rad] (relative joint angles, as in the paper's Fig. 2).

    Returns
    -------
    dict
        ``m`` [kg], ``r`` (2,) mass centre C in the base frame (origin C1) [m],
        ``J_C`` [kg m^2] about C, ``P`` (2,) the lifting point in the base frame [m].
    """
    a2 = qa[0]
    a3 = a2 + qa[1]
    a4 = a3 + qa[2]
    e = np.array([p["L1x"], p["L1y"]])
    f = e + _rot(a2, p["L2x"], 0.0)
    g = f + _rot(a3, p["L3x"], 0.0)
    centres = np.array([[0.0, 0.0], e + _rot(a2, p["LC2x"], p["LC2y"]), f + _rot(a3, p["LC3x"], p["LC3y"]),
                        g + _rot(a4, p["LC4x"], p["LC4y"])])
    masses = np.array([p["m1"], p["m2"], p["m3"], p["m4"]])
    inertias = np.array([p["J1"], p["J2"], p["J3"], p["J4"]])
    m = masses.sum()
    r = masses @ centres / m
    j_c = inertias.sum() + masses @ np.sum((centres - r) ** 2, axis=1)
    return {"m": m, "r": r, "J_C": j_c, "P": g + _rot(a4 + p["delta"], p["L5x"], 0.0)}


def two_support_oracle(p: dict, qa, hook_mass: float) -> dict:
    """Equilibrium and linearised two-mode model (23) of the rigid machine on its two tyres.

    Parameters
    ----------
    p : dict
        Table 1 (``seed_table.TABLE1``).
    qa : array (3,)
        Arm pose [rad].
    hook_mass : float
        Mass [kg] hanging at rest under P: its weight enters the statics only.

    Returns
    -------
    dict
        ``s0``, ``th0``: heave of C1 [m] and pitch [rad] at equilibrium; ``a``: abscissa of C
        relative to C1 there [m] (s_C = s + a theta); ``M``, ``K``, ``B`` (2, 2) in (s_C, theta);
        ``A`` (4, 4) the first-order system; ``eig`` its eigenvalues.
    """
    body = rigid_machine(p, qa)
    m, (rx, ry), k, b = body["m"], body["r"], p["k"], p["b"]
    xs, ys = np.array([p["xA"], p["xB"]]), np.array([p["yA"], p["yB"]])
    hook_w = hook_mass * G

    def dy(s, th):  # support deformations, paper (9)-(10)
        return s + ys * (math.cos(th) - 1.0) + xs * math.sin(th)

    def lever(th):  # d dy_i / d theta: world abscissa of the supports relative to C1
        return -ys * math.sin(th) + xs * math.cos(th)

    def gradient(z):  # of P = m g y_C + w_hook y_P + k/2 sum dy_i^2 (the hook hangs: its weight acts at x_P)
        s, th = z
        d = dy(s, th)
        x_c = _rot(th, rx, ry)[0]
        x_p = _rot(th, *body["P"])[0]
        return [m * G + hook_w + k * d.sum(), m * G * x_c + hook_w * x_p + k * (d * lever(th)).sum()]

    s0, th0 = scipy.optimize.fsolve(gradient, [0.0, 0.0], xtol=1e-14)
    l_sup = lever(th0)
    a = rx * math.cos(th0) - ry * math.sin(th0)       # C relative to C1, world frame
    c = rx * math.sin(th0) + ry * math.cos(th0)
    la, lb = a - l_sup[0], l_sup[1] - a
    forces = k * dy(s0, th0)                           # spring forces at rest, negative in compression
    curvature = -ys * math.cos(th0) - xs * math.sin(th0)   # d^2 dy_i / d theta^2
    kappa = forces @ curvature - m * G * c
    l1, l2 = lb - la, la**2 + lb**2
    mm = np.diag([m, body["J_C"] + m * c**2])
    kk = k * np.array([[2.0, l1], [l1, l2]]) + np.array([[0.0, 0.0], [0.0, kappa]])
    bb = b * np.array([[2.0, l1], [l1, l2]])
    minv = np.linalg.inv(mm)
    big_a = np.block([[np.zeros((2, 2)), np.eye(2)], [-minv @ kk, -minv @ bb]])
    return {"s0": s0, "th0": th0, "a": a, "M": mm, "K": kk, "B": bb, "A": big_a, "eig": np.linalg.eigvals(big_a)}


def linear_response(big_a: np.ndarray, z0: np.ndarray, ts: np.ndarray) -> np.ndarray:
    """exp(A t) z0 for every t, by the eigen-decomposition of A; shape (N, 4), real."""
    lam, vec = np.linalg.eig(big_a)
    coef = np.linalg.solve(vec, z0)
    return np.real(np.exp(np.outer(ts, lam)) * coef @ vec.T)


@pytest.fixture(scope="module")
def decay():
    """The free decay of the simulator and the oracle, once per module."""
    model = Excavator.paper().without_payload()
    qa = model.inverse_kinematics(*POSE)
    oracle = two_support_oracle(TABLE1, qa, model.params.m5)
    q_eq = model.equilibrium(qa)
    hold = TaskSpaceTrajectory(model.ik_rates, POSE[0], Quintic(POSE[1], POSE[1], 1.0), POSE[2])
    # heave and pitch rates of the base; theta5_d = -W0 keeps the empty hook's sling still
    x0 = np.array([q_eq[0], q_eq[4], q_eq[5], W0, -W0, V0])
    result = simulate(model, hold, T_END, x0=x0)
    return {"model": model, "oracle": oracle, "q_eq": q_eq, "result": result}


def test_equilibrium_is_the_two_support_statics(decay):
    """The simulator's rest state (model.equilibrium) against the oracle's statics from Table 1."""
    o, q_eq = decay["oracle"], decay["q_eq"]
    assert q_eq[5] == pytest.approx(o["s0"], abs=TOL_EQ_S)
    assert q_eq[0] == pytest.approx(o["th0"], abs=TOL_EQ_TH)


def test_free_decay_follows_the_linearised_two_mode_solution(decay):
    """s_C(t) and theta(t) against exp(A t) z0, started from the same state, over 4 s."""
    o, r = decay["oracle"], decay["result"]
    assert r.events == [] and np.all(r.dy < 0.0)  # both tyres loaded throughout: no contact change
    ds, dth = r.q[:, 5] - o["s0"], r.q[:, 0] - o["th0"]
    s_c = ds + o["a"] * dth
    z0 = np.array([s_c[0], dth[0], V0 + o["a"] * W0, W0])
    lin = linear_response(o["A"], z0, r.ts)
    amp = np.abs(lin[:, :2]).max(axis=0)
    assert np.abs(s_c - lin[:, 0]).max() < TOL_SERIES * amp[0]
    assert np.abs(dth - lin[:, 1]).max() < TOL_SERIES * amp[1]
    # it is a decay, not a rest state: the response is 100 times the tolerance
    assert amp[0] > 1e-4 and amp[1] > 1e-4


def test_fitted_modes_are_the_eigenvalues(decay):
    """Damped frequencies and decay rates fitted to the simulated heave of C, against eig(A)."""
    o, r, q_eq = decay["oracle"], decay["result"], decay["q_eq"]
    s_c = (r.q[:, 5] - q_eq[5]) + o["a"] * (r.q[:, 0] - q_eq[0])  # about the simulator's own rest state
    fit = fit_free_decay(r.ts, s_c, n_modes=2)
    lam = o["eig"][np.imag(o["eig"]) > 0]
    lam = lam[np.argsort(-np.imag(lam))]  # descending frequency, as the fit
    assert fit.r2 > 0.9999
    assert fit.frequencies == pytest.approx(np.imag(lam), rel=TOL_FREQ)
    assert fit.decay_rates == pytest.approx(-np.real(lam), rel=TOL_RATE)
