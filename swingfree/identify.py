"""Tyre stiffness and damping from a free-decay test, equations (19)-(25) of the paper.

The machine with its arm fixed is one rigid body (mass m, inertia J about its
mass centre C) on two spring-damper supports at distances L_A, L_B from C,
model (23). A boom-stop impulse starts a free decay, measured by a two-axis
accelerometer at M = (x_M, y_M) relative to C:

1. ``heave_acceleration``: s_dd of C from the accelerometer, (19);
2. ``fit_free_decay``: two damped modes (20) fitted by least squares. The
   amplitudes and phases enter linearly once the decay rates and frequencies
   are fixed, so they are eliminated (variable projection) and only
   (B_k, omega_dk) are searched, from several starts taken off the spectrum:
   the fit does not depend on a good initial guess;
3. ``characteristic_coefficients``: the polynomial (22) with roots (21);
4. ``stiffness_damping``: k and b from a_0 and a_3, (24)-(25);
5. ``theoretical_coefficients``: a_j^t of model (23), to compare with a_j^e.
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import scipy.integrate
import scipy.optimize

from .csvio import read_columns
from .errors import SwingfreeError

MIN_SAMPLES = 50


class IdentificationError(SwingfreeError, ValueError):
    """The data cannot be identified (too short, malformed, no decay)."""


@dataclass(frozen=True)
class ModalFit:
    """Fitted free decay s_dd(t) = sum_k A_k exp(-B_k t) cos(omega_dk t - psi_k), equation (20)."""

    amplitudes: np.ndarray    #: A_k [m/s^2], shape (n,)
    decay_rates: np.ndarray   #: B_k [1/s], shape (n,)
    frequencies: np.ndarray   #: omega_dk [rad/s], shape (n,), descending
    phases: np.ndarray        #: psi_k [rad], shape (n,)
    r2: float                 #: coefficient of multiple determination

    def __call__(self, ts) -> np.ndarray:
        ts = np.asarray(ts, dtype=float)[:, None]
        return np.sum(self.amplitudes * np.exp(-self.decay_rates * ts)
                      * np.cos(self.frequencies * ts - self.phases), axis=1)


@dataclass(frozen=True)
class TyreIdentification:
    """Result of the whole pipeline."""

    k: float                  #: support stiffness [N/m]
    b: float                  #: support damping [Ns/m]
    fit: ModalFit             #: the fitted modes
    coefficients_measured: np.ndarray     #: a_j^e, j = 0..4
    coefficients_model: np.ndarray        #: a_j^t of model (23) with the identified k, b
    ts: np.ndarray            #: sample times [s]
    heave: np.ndarray         #: s_dd from (19) [m/s^2]

    def as_dict(self) -> dict:
        f = self.fit
        return {
            "k": self.k, "b": self.b, "r2": f.r2,
            "modes": [{"A": float(a), "B": float(bb), "omega_d": float(w), "psi": float(p)}
                      for a, bb, w, p in zip(f.amplitudes, f.decay_rates, f.frequencies, f.phases)],
            "a_measured": self.coefficients_measured.tolist(), "a_model": self.coefficients_model.tolist(),
        }


def heave_acceleration(a_x, a_y, x_m: float, y_m: float) -> np.ndarray:
    """Vertical acceleration of the mass centre, s_dd = (a_x x_M + a_y y_M) / y_M, equation (19)."""
    if y_m == 0:
        raise IdentificationError("the accelerometer height y_M must not be 0 (equation (19) divides by it)")
    return (np.asarray(a_x, float) * x_m + np.asarray(a_y, float) * y_m) / y_m


def _basis(ts, rates, freqs):
    cols = []
    for b, w in zip(rates, freqs):
        e = np.exp(-b * ts)
        cols += [e * np.cos(w * ts), e * np.sin(w * ts)]
    return np.column_stack(cols)


def _projected_residual(theta, ts, y, n):
    rates, freqs = theta[:n], theta[n:]
    basis = _basis(ts, rates, freqs)
    coef, *_ = np.linalg.lstsq(basis, y, rcond=None)
    return basis @ coef - y, coef


def _spectral_guesses(ts, y, n: int) -> list[float]:
    """Frequencies [rad/s] of the n strongest separated peaks of the zero-padded spectrum."""
    dt = float(np.median(np.diff(ts)))
    nfft = 8 * int(2 ** math.ceil(math.log2(y.size)))
    spec = np.abs(np.fft.rfft(y * np.hanning(y.size), nfft))
    freqs = 2 * math.pi * np.fft.rfftfreq(nfft, dt)
    spec[freqs < 2 * math.pi / (ts[-1] - ts[0])] = 0.0
    peaks = []
    for i in np.argsort(spec)[::-1]:
        if all(abs(freqs[i] - p) > 0.15 * max(p, freqs[i]) for p in peaks):
            peaks.append(float(freqs[i]))
        if len(peaks) == n:
            break
    return sorted(peaks, reverse=True)


def fit_free_decay(ts, sdd, n_modes: int = 2, guess: tuple | None = None) -> ModalFit:
    """Least-squares fit of ``n_modes`` damped modes (20) to samples of s_dd.

    Parameters
    ----------
    ts, sdd : arrays, shape (N,)
        Sample times [s] (increasing) and accelerations [m/s^2].
    guess : (rates, frequencies), optional
        Start values; by default taken from the spectrum, with a spread of
        decay rates, keeping the best of all starts.
    """
    ts = np.asarray(ts, float) - float(ts[0])
    y = np.asarray(sdd, float)
    if not np.ptp(y) > 0:
        raise IdentificationError("the heave acceleration s_dd is constant: no free decay to fit "
                                  "(is the accelerometer record flat?)")
    starts = []
    if guess is not None:
        starts.append(np.r_[guess[0], guess[1]])
    peaks = _spectral_guesses(ts, y, n_modes)
    if len(peaks) == n_modes:
        for rate in (0.2, 1.0, 3.0):
            starts.append(np.r_[np.full(n_modes, rate), peaks])
    if not starts:
        raise IdentificationError("no oscillation found in the signal: is it a free decay?")
    nyquist = math.pi / float(np.median(np.diff(ts)))
    lo = np.r_[np.zeros(n_modes), np.full(n_modes, 1e-3)]
    hi = np.r_[np.full(n_modes, 50.0), np.full(n_modes, nyquist)]
    best = None
    for x0 in starts:
        sol = scipy.optimize.least_squares(lambda th: _projected_residual(th, ts, y, n_modes)[0],
                                           np.clip(x0, lo + 1e-9, hi - 1e-9), bounds=(lo, hi),
                                           x_scale="jac", xtol=1e-12, ftol=1e-12)
        if best is None or sol.cost < best.cost:
            best = sol
    rates, freqs = best.x[:n_modes], best.x[n_modes:]
    res, coef = _projected_residual(best.x, ts, y, n_modes)
    c, s = coef[0::2], coef[1::2]
    order = np.argsort(freqs)[::-1]
    r2 = 1.0 - float(np.sum(res**2)) / float(np.sum((y - y.mean()) ** 2))
    return ModalFit(amplitudes=np.hypot(c, s)[order], decay_rates=rates[order], frequencies=freqs[order],
                    phases=np.arctan2(s, c)[order], r2=r2)


def characteristic_coefficients(decay_rates, damped_frequencies) -> np.ndarray:
    """a_j^e, j = 0..4 (ascending powers), of prod_k (lambda - lambda_1^k)(lambda - lambda_2^k), (21)-(22)."""
    poly = np.array([1.0])
    for b, w in zip(decay_rates, damped_frequencies):
        poly = np.polymul(poly, [1.0, 2.0 * b, b * b + w * w])
    return poly[::-1].copy()


def theoretical_coefficients(k: float, b: float, mass: float, inertia: float, la: float, lb: float) -> np.ndarray:
    """a_j^t, j = 0..4, of the characteristic polynomial of model (23) (normalised, a_4 = 1)."""
    l1, l2 = lb - la, la**2 + lb**2
    jm = inertia * mass
    return np.array([
        k**2 * (2 * l2 - l1**2) / jm,
        2 * b * k * (2 * l2 - l1**2) / jm,
        (k * (mass * l2 + 2 * inertia) - b**2 * (l1**2 - 2 * l2)) / jm,
        b * (2 * inertia + l2 * mass) / jm,
        1.0,
    ])


def stiffness_damping(decay_rates, damped_frequencies, mass: float, inertia: float,
                      la: float, lb: float) -> tuple[float, float]:
    """Support stiffness k [N/m] and damping b [Ns/m] from the fitted modes, equations (24)-(25)."""
    for name, v in (("mass", mass), ("inertia", inertia)):
        if not v > 0:
            raise IdentificationError(f"{name} must be > 0, got {v!r}")
    l1, l2 = lb - la, la**2 + lb**2
    if not 2 * l2 - l1**2 > 0:
        raise IdentificationError(f"L_A = {la}, L_B = {lb} give 2 L2 - L1^2 <= 0: the supports must straddle C")
    a = characteristic_coefficients(decay_rates, damped_frequencies)
    k = math.sqrt(a[0] * inertia * mass / (2 * l2 - l1**2))
    b = a[3] * inertia * mass / (2 * inertia + l2 * mass)
    return k, b


def identify(ts, a_x, a_y, *, mass, inertia, la, lb, x_m, y_m, n_modes: int = 2) -> TyreIdentification:
    """The whole pipeline from accelerometer samples to k and b."""
    ts = np.asarray(ts, float)
    _check_samples(ts, {"a_x": a_x, "a_y": a_y})
    sdd = heave_acceleration(a_x, a_y, x_m, y_m)
    fit = fit_free_decay(ts, sdd, n_modes)
    k, b = stiffness_damping(fit.decay_rates, fit.frequencies, mass, inertia, la, lb)
    return TyreIdentification(k=k, b=b, fit=fit,
                              coefficients_measured=characteristic_coefficients(fit.decay_rates, fit.frequencies),
                              coefficients_model=theoretical_coefficients(k, b, mass, inertia, la, lb),
                              ts=ts, heave=sdd)


def _check_samples(ts, series: dict) -> None:
    if ts.ndim != 1 or ts.size < MIN_SAMPLES:
        raise IdentificationError(f"need at least {MIN_SAMPLES} samples, got {ts.size}")
    if not np.all(np.isfinite(ts)) or not np.all(np.diff(ts) > 0):
        raise IdentificationError("the time column must be finite and strictly increasing")
    for name, v in series.items():
        v = np.asarray(v, float)
        if v.shape != ts.shape:
            raise IdentificationError(f"column {name} has {v.size} values for {ts.size} times")
        if not np.all(np.isfinite(v)):
            i = int(np.flatnonzero(~np.isfinite(v))[0])
            raise IdentificationError(f"column {name} has a NaN or infinite value at row {i + 1}")


def read_accelerometer_csv(path: str | Path) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Columns ``t, a_x, a_y`` (s, m/s^2) of a CSV file, validated."""
    data = read_columns(path, ("t", "a_x", "a_y"), IdentificationError, "accelerometer file")
    ts, ax, ay = data.T
    _check_samples(ts, {"a_x": ax, "a_y": ay})
    return ts, ax, ay


def simulate_decay(k: float, b: float, *, mass, inertia, la, lb, x_m, y_m, v0: float = -0.05,
                   w0: float = 0.02, t_end: float = 4.0, rate: float = 200.0, noise: float = 0.0,
                   seed: int = 0) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Accelerometer samples (t, a_x, a_y) of model (23) after a boom-stop impulse.

    The impulse gives the body a heave rate ``v0`` [m/s] and a pitch rate
    ``w0`` [rad/s] at rest position; ``noise`` is the standard deviation
    [m/s^2] of white noise added to each axis.
    """
    l1, l2 = lb - la, la**2 + lb**2
    M = np.diag([mass, inertia])
    K = k * np.array([[2.0, l1], [l1, l2]])
    B = b * np.array([[2.0, l1], [l1, l2]])
    Minv = np.linalg.inv(M)

    def rhs(t, x):
        q, qd = x[:2], x[2:]
        return np.r_[qd, -Minv @ (B @ qd + K @ q)]

    ts = np.arange(0.0, t_end, 1.0 / rate)
    sol = scipy.integrate.solve_ivp(rhs, (0.0, ts[-1]), [0.0, 0.0, v0, w0], t_eval=ts, rtol=1e-10, atol=1e-12)
    qdd = np.array([rhs(0.0, x)[2:] for x in sol.y.T])
    sdd, thdd = qdd[:, 0], qdd[:, 1]
    rng = np.random.default_rng(seed)
    a_x = -y_m * thdd + noise * rng.standard_normal(ts.size)
    a_y = sdd + x_m * thdd + noise * rng.standard_normal(ts.size)
    return ts, a_x, a_y


def noise_for_r2(ts, a_x, a_y, x_m: float, y_m: float, r2: float) -> float:
    """Standard deviation [m/s^2] of white accelerometer noise (on each axis) that brings the
    fit's R^2 of a clean decay down to about ``r2`` (noise enters s_dd with gain sqrt(1 + (x_M/y_M)^2))."""
    sdd = heave_acceleration(a_x, a_y, x_m, y_m)
    gain = math.sqrt(1.0 + (x_m / y_m) ** 2)
    return math.sqrt((1.0 - r2) * float(np.var(sdd)) / r2) / gain
