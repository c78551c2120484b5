"""The slewing (3-D) machine: its reduction to the paper's planar model, stability over the polygon, physics checks."""

import math

import casadi as ca
import numpy as np
import pytest
import scipy.optimize
from scipy.integrate import solve_ivp

from swingfree import Excavator
from swingfree.errors import ParameterError
from swingfree.params import ExcavatorParams
from swingfree.slewing import kinematics as kin3
from swingfree.slewing.model import SlewingExcavator
from swingfree.slewing.params import SlewingParams

from .conftest import random_state

N_REDUCED = 1000
#: the mirror z -> -z: roll, slew and out-of-plane swing change sign
MIRROR = np.diag([1.0] * 6 + [-1.0] * 3)


@pytest.fixture(scope="module")
def m3():
    return SlewingExcavator.paper()


def _close(a, b, tol=1e-10):
    """|a - b| <= tol relative to the largest entry of b (entries of a quantity span decades of magnitude)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    assert np.all(np.isfinite(a)) and np.all(np.isfinite(b))
    scale = max(1.0, float(np.max(np.abs(b[np.isfinite(b)]))))
    err = np.max(np.abs(a - b))
    assert err <= tol * scale, f"max deviation {err:.3e} > {tol:.0e} x {scale:.3e}"


def _batch(fn: ca.Function, *cols):
    """Evaluate ``fn`` at the columns of each input (n_i, N) in one mapped call; outputs as numpy arrays."""
    n = cols[0].shape[1]
    out = fn.map(n)(*cols)
    return [np.asarray(o) for o in (out if isinstance(out, (list, tuple)) else [out])]


def _random_full_state(rng):
    q6, qd6, qdd6 = random_state(rng)
    q = np.r_[q6, rng.uniform(-0.03, 0.03), rng.uniform(-math.pi, math.pi), rng.uniform(-0.6, 0.6)]
    return q, np.r_[qd6, rng.normal(0.0, 0.3, 3)], np.r_[qdd6, rng.normal(0.0, 1.0, 3)]


@pytest.fixture(scope="module")
def reduced():
    """N_REDUCED random planar states (columns) and their 3-D embeddings (theta0 = phi = psi = 0 and rates 0)."""
    rng = np.random.default_rng(20)
    states = [random_state(rng) for _ in range(N_REDUCED)]
    q6, qd6, qdd6 = (np.array([s[i] for s in states]).T for i in range(3))
    pad = np.zeros((3, N_REDUCED))
    return (q6, qd6, qdd6), tuple(np.vstack([a, pad]) for a in (q6, qd6, qdd6))


def test_reduction_mass_matrix_and_bias(m3, model, reduced):
    """theta0 = 0, no roll, swing in the boom plane: M, V + G are the planar model's; the planar motion is invariant."""
    (q6, qd6, _), (q9, qd9, _) = reduced
    sp = model.scenario_values
    m_pl, = _batch(model.parametric["mass_matrix"], q6, np.tile(sp[:, None], N_REDUCED))
    m_3d, = _batch(m3.functions["mass_matrix"], q9)
    m_pl = m_pl.reshape(6, N_REDUCED, 6).transpose(1, 0, 2)
    m_3d = m_3d.reshape(9, N_REDUCED, 9).transpose(1, 0, 2)
    _close(m_3d[:, :6, :6], m_pl)
    _close(m_3d[:, :6, 6:], np.zeros((N_REDUCED, 6, 3)), 1e-10 * np.abs(m_pl).max())
    h_pl, = _batch(model.parametric["bias"], q6, qd6, np.tile(sp[:, None], N_REDUCED))
    h_3d, = _batch(m3.functions["bias"], q9, qd9)
    _close(h_3d[:6], h_pl)
    _close(h_3d[6:], np.zeros((3, N_REDUCED)), 1e-10 * np.abs(h_pl).max())
    e_pl, = _batch(model.parametric["energy"], q6, qd6, np.tile(sp[:, None], N_REDUCED))
    e_3d, _ = _batch(m3.functions["energy"], q9, qd9)
    _close(e_3d, e_pl)


def test_reduction_support_forces_and_stability(m3, model, reduced):
    """Each tyre carries half its axle's planar force; the front edge's u_s is the planar u_s; passive rhs agree."""
    (q6, qd6, qdd6), (q9, qd9, qdd9) = reduced
    sp = np.tile(model.scenario_values[:, None], N_REDUCED)
    f_pl, gap_pl, dy_pl, _ = _batch(model.parametric["support_forces"], q6, qd6, sp)
    f_3d, gap_3d, dy_3d, _ = _batch(m3.functions["support_forces"], q9, qd9)
    order = [1, 1, 0, 0]  # BL, BR -> B (index 1); AR, AL -> A (index 0)
    _close(f_3d, 0.5 * f_pl[order])
    _close(gap_3d, gap_pl[order])
    _close(dy_3d, dy_pl[order])
    js_pl, = _batch(model.parametric["support_jacobian"], q6, sp)
    js_3d, = _batch(m3.functions["support_jacobian"], q9)
    gen_pl = np.einsum("inj,in->jn", js_pl.reshape(2, N_REDUCED, 6), f_pl)
    gen_3d = np.einsum("inj,in->jn", js_3d.reshape(4, N_REDUCED, 9), f_3d)
    _close(gen_3d[:6], gen_pl)
    _close(gen_3d[6:], np.zeros((3, N_REDUCED)), 1e-10 * np.abs(gen_pl).max())

    us_pl, mres_pl, mov_pl, mom_pl = _batch(model.parametric["stability"], q6, qd6, qdd6, sp)
    us_dyn, us_e, mres, mov, mom = _batch(m3.functions["stability"], q9, qd9, qdd9)
    np.testing.assert_allclose(us_e[0], us_pl.ravel(), rtol=1e-10, atol=0)  # inf where nothing overturns
    _close(mres[0], mres_pl.ravel())
    _close(mov[0], mov_pl.ravel())
    _close(mom.reshape(4, N_REDUCED, 5)[0].T, mom_pl)
    assert np.array_equal(us_dyn.ravel(), us_e.min(axis=0))

    # the simulator's right-hand side with the tyres in contact in every mode of the planar one
    modes_pl = np.array([[1, 1], [1, 0], [0, 1]], float)
    k = N_REDUCED // 3
    mode_pl = np.repeat(modes_pl, [k, k, N_REDUCED - 2 * k], axis=0).T
    xp6 = np.vstack([q6[[0, 4, 5]], qd6[[0, 4, 5]]])
    xp9 = np.vstack([q9[[0, 4, 5, 6, 8]], qd9[[0, 4, 5, 6, 8]]])
    qa3, qad3, qadd3 = q6[1:4], qd6[1:4], qdd6[1:4]
    qa4, qad4, qadd4 = (np.vstack([a, np.zeros((1, N_REDUCED))]) for a in (qa3, qad3, qadd3))
    rhs_pl, = _batch(model.parametric["passive_rhs"], xp6, qa3, qad3, qadd3, mode_pl, sp)
    rhs_3d, = _batch(m3.passive_rhs, xp9, qa4, qad4, qadd4, mode_pl[order])
    _close(rhs_3d[[0, 1, 2, 5, 6, 7]], rhs_pl)
    _close(rhs_3d[[3, 4, 8, 9]], np.zeros((4, N_REDUCED)), 1e-10 * np.abs(rhs_pl).max())


def test_lagrangian_equals_dalembert_form_and_mass_matrix_is_spd(m3):
    """Away from the reduction (slewed, rolled, swung out): M qdd + V + G by Lagrange is the Kane form."""
    rng = np.random.default_rng(3)
    for _ in range(50):
        q, qd, qdd = _random_full_state(rng)
        mm = m3.mass_matrix(q)
        _close(mm @ qdd + m3.bias(q, qd), m3.generalized_forces(q, qd, qdd))
        _close(mm, mm.T, 1e-13)
        assert np.linalg.eigvalsh(mm).min() > 0.0


def test_mirror_symmetry(m3):
    """Symmetric about the boom plane: mirroring z flips roll, slew and psi, and swaps left and right."""
    rng = np.random.default_rng(4)
    swap = [0, 3, 2, 1]  # front, right, rear, left -> front, left, rear, right
    for _ in range(20):
        q, qd, qdd = _random_full_state(rng)
        qm, qdm, qddm = MIRROR @ q, MIRROR @ qd, MIRROR @ qdd
        _close(m3.mass_matrix(qm), MIRROR @ m3.mass_matrix(q) @ MIRROR)
        _close(m3.bias(qm, qdm), MIRROR @ m3.bias(q, qd))
        np.testing.assert_allclose(m3.edge_stability(qm, qdm, qddm)["us"], m3.edge_stability(q, qd, qdd)["us"][swap],
                                   rtol=1e-10, atol=0)


def test_the_sling_coordinates_are_regular_at_the_vertical(m3):
    """At rest the payload hangs vertically; theta5 and psi move it along orthogonal horizontals at L6x per rad."""
    p = m3.params.planar
    rng = np.random.default_rng(5)
    for _ in range(5):
        qa = np.r_[rng.uniform(0.2, 1.3), rng.uniform(-2.6, -0.6), rng.uniform(2.0, 4.5)]
        t5 = -math.pi / 2 - p.delta - qa.sum()
        q = np.r_[0.0, qa, t5, 0.0, 0.0, rng.uniform(-math.pi, math.pi), 0.0]
        pts = m3.points(q)
        assert np.allclose(pts["R"] - pts["P"], [0.0, -p.L6x, 0.0], atol=1e-12)
        h = 1e-6
        cols = []
        for i in (4, 8):
            dq = np.zeros(9)
            dq[i] = h
            cols.append((m3.points(q + dq)["R"] - m3.points(q - dq)["R"]) / (2 * h))
        jac = np.array(cols)
        assert np.allclose(jac[:, 1], 0.0, atol=1e-8)
        assert np.allclose(jac @ jac.T, p.L6x**2 * np.eye(2), atol=1e-7)
        # gravity does not push the hanging payload either way
        assert np.allclose(m3.bias(q, np.zeros(9))[[4, 8]], 0.0, atol=1e-8)


def test_energy_is_conserved_in_free_3d_vibration():
    """Undamped bilateral tyres, arm and slew held: base rocking, spherical swing, constant energy."""
    m0 = SlewingExcavator.from_params(SlewingParams.paper(planar=ExcavatorParams.paper(b=0.0)))
    qa = np.array([0.8, -1.6, 3.2, 0.7])
    p = m0.params.planar
    t5 = -math.pi / 2 - p.delta - qa[:3].sum()
    xp0 = np.array([0.004, t5 + 0.15, -0.01, 0.003, 0.2, 0.0, 0.0, 0.0, 0.0, 0.1])
    zeros, mode = np.zeros(4), np.ones(4)

    def rhs(_t, xp):
        return np.asarray(m0.passive_rhs(xp, qa, zeros, zeros, mode)).ravel()

    def energy(xp):
        q = np.zeros(9)
        qd = np.zeros(9)
        q[list(kin3.PASSIVE)], qd[list(kin3.PASSIVE)] = xp[:5], xp[5:]
        q[list(kin3.ACTUATED)] = qa
        return m0.energy(q, qd)

    sol = solve_ivp(rhs, (0.0, 3.0), xp0, method="DOP853", rtol=1e-11, atol=1e-12, dense_output=True)
    assert sol.success
    es = np.array([energy(x) for x in sol.y.T])
    swing = float(np.ptp(sol.y[4]))
    assert swing > 0.2  # the out-of-plane swing really moved
    assert np.ptp(es) < 1e-9 * abs(es[0])


def test_stability_over_the_side_is_below_over_the_front(m3):
    """A slewed boom tips the machine over its side: same arm pose, u_s^st smaller at 90 deg, critical edge left."""
    qa = np.array([0.6, -1.2, 2.4])
    front = m3.functions["static_stability"](np.r_[qa, 0.0])
    left = m3.functions["static_stability"](np.r_[qa, math.pi / 2])
    right = m3.functions["static_stability"](np.r_[qa, -math.pi / 2])
    us_front, edges_front = float(front[0]), np.asarray(front[1]).ravel()
    us_left, edges_left = float(left[0]), np.asarray(left[1]).ravel()
    assert kin3.EDGES[int(np.argmin(edges_front))] == "front"
    assert kin3.EDGES[int(np.argmin(edges_left))] == "left"
    assert us_left < us_front
    assert float(right[0]) == pytest.approx(us_left, rel=1e-12)
    # the planar u_s^st is the front edge's
    assert us_front == pytest.approx(Excavator.paper().static_stability(qa), rel=1e-12)


def test_at_equilibrium_the_edge_moments_balance_the_tyre_reactions(m3):
    """Static equilibrium on the tyres (found by root finding): about each edge, M_res - M_ov = the far tyres'
    reaction moment, so u_s = 1 exactly where the tyres off that edge unload (the planar paper's property, per edge)."""
    p = m3.params
    qa = np.array([0.5, -1.0, 2.0, 0.5])
    t5 = -math.pi / 2 - p.planar.delta - qa[:3].sum()
    passive, zeros = list(kin3.PASSIVE), np.zeros(9)

    def state(z):
        q = np.zeros(9)
        q[passive], q[list(kin3.ACTUATED)] = z, qa
        return q

    def residual(z):
        q = state(z)
        return (m3.support_generalized_forces(q, zeros, unilateral=False) - m3.bias(q, zeros))[passive]

    sol = scipy.optimize.root(residual, np.array([0.0, t5, -0.01, 0.0, 0.0]), method="hybr",
                              options={"xtol": 1e-14})
    q = state(sol.x)
    weight = p.planar.g * (p.planar.m1 + p.planar.m2 + p.planar.m3 + p.planar.m4 + p.planar.m5)
    assert np.max(np.abs(residual(sol.x))) < 1e-9 * weight
    forces = m3.support_forces(q, zeros, unilateral=False)
    assert -forces.sum() == pytest.approx(weight, rel=1e-9)  # (bilateral: a diagonal tyre may pull here)
    res = m3.edge_stability(q, zeros, zeros)
    pts = m3.points(q)
    for i, name in enumerate(kin3.EDGES):
        a, b = pts[kin3.SUPPORTS[i]], pts[kin3.SUPPORTS[(i + 1) % 4]]
        e = (b - a) / np.linalg.norm(b - a)
        reactions = sum(e @ np.cross(pts[s] - a, [0.0, -f, 0.0]) for s, f in zip(kin3.SUPPORTS, forces))
        assert res["m_res"][i] - res["m_ov"][i] == pytest.approx(-reactions, rel=1e-9), name


def test_tipping_loads_over_the_polygon(m3):
    """The static tipping load of an edge makes its u_s^st exactly 1; over the side it is below over the front."""
    p = m3.params.planar
    qa = Excavator.paper().inverse_kinematics(5.0, 0.0, math.pi)
    front = m3.tipping_loads(np.r_[qa, 0.0])
    side = m3.tipping_loads(np.r_[qa, math.pi / 2])
    assert np.isfinite(front[0]) and np.all(np.isinf(front[1:]))      # only the front edge has the load outside
    assert kin3.EDGES[int(np.argmin(side))] == "left" and side.min() < front.min()
    heavy = SlewingExcavator.from_params(m3.params.replace(planar=p.replace(m5=float(side.min()))))
    assert heavy.static_stability(np.r_[qa, math.pi / 2]) == pytest.approx(1.0, abs=1e-12)
    for x_h, y_h in ((4.0, 0.0), (5.0, 2.0), (6.0, 0.0)):
        qa = Excavator.paper().inverse_kinematics(x_h, y_h, math.pi)
        assert m3.tipping_loads(np.r_[qa, math.pi / 2]).min() < m3.tipping_loads(np.r_[qa, 0.0]).min()


def _outputs(result) -> list:
    return list(result) if isinstance(result, (list, tuple)) else [result]


def test_the_parametric_functions_are_the_model_of_their_scenario(m3):
    """``parametric`` with (m5, L6x, k, b) as an input equals the model built with those values."""
    values = dict(m5=4300.0, L6x=1.8, k=3.0e6, b=30.0e3)
    other = SlewingExcavator.from_params(m3.params.replace(planar=m3.params.planar.replace(**values)))
    sp = np.array([values[n] for n in ("m5", "L6x", "k", "b")])
    assert np.array_equal(other.scenario_values, sp)
    rng = np.random.default_rng(8)
    for _ in range(10):
        q, qd, qdd = _random_full_state(rng)
        for name, args in (("mass_matrix", (q,)), ("bias", (q, qd)), ("support_forces", (q, qd)),
                           ("stability", (q, qd, qdd)), ("energy", (q, qd))):
            for a, b in zip(_outputs(m3.parametric[name](*args, sp)), _outputs(other.functions[name](*args))):
                np.testing.assert_allclose(np.asarray(a), np.asarray(b), rtol=1e-12, atol=1e-9)
        xp, qa = np.r_[q[list(kin3.PASSIVE)], qd[list(kin3.PASSIVE)]], q[list(kin3.ACTUATED)]
        rest = (qd[list(kin3.ACTUATED)], qdd[list(kin3.ACTUATED)], np.array([1.0, 0.0, 1.0, 1.0]))
        np.testing.assert_allclose(np.asarray(m3.parametric["passive_rhs"](xp, qa, *rest, sp)),
                                   np.asarray(other.passive_rhs(xp, qa, *rest)), rtol=1e-10, atol=1e-9)


def test_bad_parameters_are_refused():
    with pytest.raises(ParameterError, match="m_up"):
        SlewingParams.paper(m_up=18.0e3)
    with pytest.raises(ParameterError, match="not physical"):
        SlewingParams.paper(up_Ixx=100.0)
    with pytest.raises(ParameterError, match="track"):
        SlewingParams.paper(track=0.0)
    with pytest.raises(ParameterError, match="unknown parameter"):
        SlewingParams.paper(wheelbase=3.0)
    with pytest.raises(ParameterError, match="pitch inertia"):
        SlewingParams.paper(x_up=-1.0)
