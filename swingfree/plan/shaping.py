"""Input shaping of the paper's quintic: ZV, ZVD and EI shapers tuned to the sling pendulum.

A shaper is a train of impulses (amplitudes A_i summing to 1 at times t_i);
the shaped height profile is y(t) = sum_i A_i y_ref(t - t_i), with y_ref the
paper's quintic. Shapers are designed for the undamped pendulum of the sling,
omega = sqrt(g / L), period T = 2 pi / omega. Two effects detune them on the
excavator: the hook's vertical acceleration changes the effective gravity to
g + y_P_dd, and the base's pitch and heave add their own modes; the robustness
study (``robustness``) shows how much that matters next to a sling-length error.

To keep the duration honest the reference quintic is shortened by the shaper's
length, so the shaped motion ends at the same t_f as the quintic it replaces.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..errors import SwingfreeError
from ..trajectories import Quintic

SHAPERS = ("ZV", "ZVD", "EI")


@dataclass(frozen=True)
class Shaper:
    """Impulse train: amplitudes (sum 1) at times [s]."""

    name: str
    amplitudes: tuple
    times: tuple

    @property
    def length(self) -> float:
        """Duration the shaper adds to a command [s]."""
        return float(self.times[-1])


def design(name: str, omega: float, tolerance: float = 0.05) -> Shaper:
    """ZV, ZVD or EI shaper for an undamped mode at ``omega`` [rad/s]; EI keeps residual
    vibration below ``tolerance`` at the design frequency."""
    if not omega > 0:
        raise SwingfreeError(f"shaper frequency must be > 0 rad/s, got {omega!r}")
    half = math.pi / omega
    if name == "ZV":
        return Shaper(name, (0.5, 0.5), (0.0, half))
    if name == "ZVD":
        return Shaper(name, (0.25, 0.5, 0.25), (0.0, half, 2 * half))
    if name == "EI":
        v = tolerance
        return Shaper(name, ((1 + v) / 4, (1 - v) / 2, (1 + v) / 4), (0.0, half, 2 * half))
    raise SwingfreeError(f"unknown shaper {name!r}; allowed: {list(SHAPERS)}")


def pendulum_frequency(g: float, sling_length: float) -> float:
    """omega = sqrt(g / L) [rad/s] of the sling."""
    return math.sqrt(g / sling_length)


@dataclass(frozen=True)
class ShapedProfile:
    """y(t) = sum_i A_i q(t - t_i) for a quintic q; C2, rest-to-rest, duration ``t_f``."""

    reference: Quintic
    shaper: Shaper

    @property
    def t_f(self) -> float:
        return self.reference.t_f + self.shaper.length

    @classmethod
    def over(cls, y_s: float, y_f: float, t_f: float, shaper: Shaper) -> "ShapedProfile":
        """Shaped quintic from y_s to y_f ending at ``t_f`` (the reference is shortened by the shaper)."""
        base = t_f - shaper.length
        if base <= 0:
            raise SwingfreeError(f"the {shaper.name} shaper lasts {shaper.length:.2f} s, longer than t_f = {t_f} s")
        return cls(Quintic(y_s, y_f, base), shaper)

    def values(self, t, lib=np):
        """(y, y_d, y_dd) at t (numpy, or CasADi expressions with lib=casadi)."""
        y = yd = ydd = 0.0
        for a, ti in zip(self.shaper.amplitudes, self.shaper.times):
            v = self.reference.values(t - ti, lib)
            y, yd, ydd = y + a * v[0], yd + a * v[1], ydd + a * v[2]
        return y, yd, ydd
