import json

import numpy as np
import pytest

from swingfree import identify as ident
from swingfree.cli import main
from swingfree.report import write_csv

PAPER = dict(mass=22890.0, inertia=154320.0, la=2.5, lb=0.5)
GEO = dict(PAPER, x_m=1.0, y_m=0.8)


def test_paper_fitted_modes_give_the_paper_k_and_b():
    k, b = ident.stiffness_damping([2.37, 0.55], [21.9, 10.55], **PAPER)
    assert k == pytest.approx(4610e3, rel=1e-3)
    assert b == pytest.approx(45098.0, rel=1e-3)


def test_theoretical_polynomial_has_the_model_eigenvalues():
    """a_j^t of (23) against the eigenvalues of the state matrix, independently."""
    k, b = 4.61e6, 45098.0
    m, J, la, lb = PAPER["mass"], PAPER["inertia"], PAPER["la"], PAPER["lb"]
    l1, l2 = lb - la, la**2 + lb**2
    K = k * np.array([[2, l1], [l1, l2]])
    B = b * np.array([[2, l1], [l1, l2]])
    Minv = np.diag([1 / m, 1 / J])
    A = np.block([[np.zeros((2, 2)), np.eye(2)], [-Minv @ K, -Minv @ B]])
    assert ident.theoretical_coefficients(k, b, m, J, la, lb)[::-1] == pytest.approx(np.poly(A), rel=1e-9)


def test_accelerometer_equation_19_recovers_the_heave():
    ts, ax, ay = ident.simulate_decay(4.61e6, 45098.0, **GEO)
    sdd = ident.heave_acceleration(ax, ay, GEO["x_m"], GEO["y_m"])
    # a_y alone is polluted by the pitch; (19) removes it
    assert np.abs(sdd - ay).max() > 0.05 * np.abs(sdd).max()
    fit = ident.fit_free_decay(ts, sdd)
    assert fit.r2 > 0.999999


# Spread of the estimator with noise giving R^2 ~ 0.97, from the 20 seeds of scripts/bench_identify.py
# (results/bench/identify.json): relative errors of k with std 0.60 % (max 1.10 %), of b with std
# 2.32 % (max 5.04 %); R^2 between 0.9685 and 0.9735. Seeds 0-2 give k 0.16-0.64 %, b 0.9-2.5 %.
K_STD, B_STD, N_BENCH = 0.0060, 0.0232, 20


def _noisy_decay(seed):
    ts, ax, ay = ident.simulate_decay(4.61e6, 45098.0, **GEO)
    sigma = ident.noise_for_r2(ts, ax, ay, GEO["x_m"], GEO["y_m"], 0.97)
    return ident.simulate_decay(4.61e6, 45098.0, **GEO, noise=sigma, seed=seed)


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_end_to_end_recovery_with_paper_like_noise(tmp_path, seed):
    ts, ax, ay = _noisy_decay(seed)
    path = tmp_path / "decay.csv"
    write_csv(path, {"t": ts, "a_x": ax, "a_y": ay})
    ts2, ax2, ay2 = ident.read_accelerometer_csv(path)
    res = ident.identify(ts2, ax2, ay2, **GEO)
    assert res.fit.r2 == pytest.approx(0.97, abs=0.005)   # bench range 0.9685-0.9735
    assert res.k == pytest.approx(4.61e6, rel=3 * K_STD)   # 3 standard deviations: 1.8 %
    assert res.b == pytest.approx(45098.0, rel=3 * B_STD)  # 7.0 %


def test_noisy_identification_is_unbiased_over_the_bench_seeds():
    """Mean error over the benchmark's 20 seeds within 3 standard errors (k 0.40 %, b 1.56 %), spread as measured.

    One seed cannot see a bias smaller than the noise; 20 can: a 1 % bias of k or 2 % of b fails.
    Measured: mean errors +0.06 % (k) and +0.92 % (b).
    """
    errors = []
    for seed in range(N_BENCH):
        res = ident.identify(*_noisy_decay(seed), **GEO)
        errors.append((res.k / 4.61e6 - 1, res.b / 45098.0 - 1))
    ek, eb = np.array(errors).T
    assert abs(ek.mean()) < 3 * K_STD / np.sqrt(N_BENCH)
    assert abs(eb.mean()) < 3 * B_STD / np.sqrt(N_BENCH)
    assert ek.std(ddof=1) < 1.5 * K_STD and eb.std(ddof=1) < 1.5 * B_STD


def test_fit_does_not_need_a_good_start():
    ts, ax, ay = ident.simulate_decay(4.61e6, 45098.0, **GEO)
    sdd = ident.heave_acceleration(ax, ay, GEO["x_m"], GEO["y_m"])
    fit = ident.fit_free_decay(ts, sdd, guess=([10.0, 10.0], [40.0, 3.0]))
    k, b = ident.stiffness_damping(fit.decay_rates, fit.frequencies, **PAPER)
    assert k == pytest.approx(4.61e6, rel=1e-4) and b == pytest.approx(45098.0, rel=1e-3)


def test_cli_json_and_plot(tmp_path, capsys):
    ts, ax, ay = ident.simulate_decay(3.0e6, 30000.0, **GEO)
    write_csv(tmp_path / "d.csv", {"t": ts, "a_x": ax, "a_y": ay})
    args = ["identify-tyres", str(tmp_path / "d.csv"), "--mass", "22890", "--inertia", "154320", "--la", "2.5",
            "--lb", "0.5", "--xm", "1.0", "--ym", "0.8"]
    assert main(args + ["--json", "--plot", str(tmp_path / "fit.png")]) == 0
    out = json.loads(capsys.readouterr().out)
    assert out["k"] == pytest.approx(3.0e6, rel=1e-4) and out["b"] == pytest.approx(30000.0, rel=1e-3)
    assert out["r2"] > 0.9999
    assert (tmp_path / "fit.png").stat().st_size > 5000
    assert main(args) == 0
    assert "k = 3000.0 kN/m" in capsys.readouterr().out


@pytest.mark.parametrize("content, message", [
    ("t,a_x\n0,1\n", r"lacks column\(s\) \['a_y'\]; required: \['t', 'a_x', 'a_y'\]"),
    ("t,a_x,a_y\n" + "".join(f"{i * 0.01},0,{'nan' if i == 5 else 0}\n" for i in range(100)), "NaN .* row 6"),
    ("t,a_x,a_y\n0,0,0\n0.01,0,0\n", "at least 50 samples"),
    ("t,a_x,a_y\n" + "".join(f"{(i % 50) * 0.01},0,0\n" for i in range(100)), "strictly increasing"),
])
def test_malformed_csv_gets_a_clear_error(tmp_path, capsys, content, message):
    (tmp_path / "bad.csv").write_text(content)
    assert main(["identify-tyres", str(tmp_path / "bad.csv"), "--mass", "1", "--inertia", "1", "--la", "1",
                 "--lb", "1", "--xm", "0", "--ym", "1"]) == 2
    err = capsys.readouterr().err
    assert err.startswith("swingfree: error:")
    import re
    assert re.search(message, err)
