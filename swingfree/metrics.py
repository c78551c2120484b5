"""Small pure metrics of a simulated motion, each building on the time series.

Every function takes plain arrays (time-major) so planners, tests and the
comparison use the same definitions; ``summarize`` assembles them into a
frozen ``RunSummary`` whose ``as_dict()`` is the JSON summary written by the command line.
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, fields

import numpy as np

from .hydraulics import CYLINDERS
from .hydroplant import plant_summary


def min_with_time(ts, values) -> tuple[float, float]:
    """Minimum of ``values`` (N,) and the time [s] at which it occurs."""
    i = int(np.argmin(values))
    return float(values[i]), float(ts[i])


def after(ts, t0: float) -> np.ndarray:
    """Boolean mask of the samples at or after ``t0``."""
    return np.asarray(ts) >= t0 - 1e-12


def residual_swing(ts, swing, t_motion: float) -> float:
    """Largest |sling angle from the vertical| [rad] once the prescribed motion has ended
    (NaN when the run ended before the motion did, e.g. because the machine overturned)."""
    mask = after(ts, t_motion)
    return float(np.nanmax(np.abs(swing[mask]))) if np.any(mask) else float("nan")


def max_swing(swing) -> float:
    """Largest |sling angle from the vertical| [rad] over the run (NaN samples: sling slack)."""
    return float(np.nanmax(np.abs(swing)))


def rms(values) -> float:
    """Root mean square of samples (uniform grid assumed; NaN samples ignored)."""
    return float(np.sqrt(np.nanmean(np.square(values))))


def liftoff_intervals(events, t_end: float) -> list[dict]:
    """Intervals during which a support is off the ground (dy > 0), from the contact events.

    Returns a list of ``{"support", "start", "end"}`` [s]; an interval still
    open at the end of the run ends at ``t_end``.
    """
    open_at: dict[str, float] = {}
    intervals = []
    for ev in sorted(events, key=lambda e: e.t):
        if ev.kind == "liftoff" and ev.support not in open_at:
            open_at[ev.support] = ev.t
        elif ev.kind == "touchdown" and ev.support in open_at:
            intervals.append({"support": ev.support, "start": open_at.pop(ev.support), "end": ev.t})
    for support, start in open_at.items():
        intervals.append({"support": support, "start": start, "end": float(t_end)})
    return sorted(intervals, key=lambda iv: iv["start"])


def peak_abs(values) -> np.ndarray:
    """Per column, the largest absolute value of a (N, k) array."""
    return np.max(np.abs(np.asarray(values)), axis=0)


@dataclass(frozen=True)
class RunSummary(Mapping):
    """Metrics of one simulated run (SI units, angles in degrees), frozen.

    ``as_dict()`` gives the JSON summary; the summary is also a read-only
    mapping with the same keys (``summary["min_us_dyn"]``).
    """

    min_us_dyn: float              #: smallest u_s^dyn
    t_min_us_dyn: float            #: its time [s]
    y_H_at_min_us_dyn: float       #: commanded height of H then [m]
    min_us_static: float           #: smallest u_s^st during the motion
    residual_swing_deg: float      #: largest |swing| after the motion [deg] (NaN if the run ended before)
    max_swing_deg: float           #: largest |swing| [deg]
    rms_swing_deg: float           #: root mean square swing [deg]
    max_dy_A: float                #: largest deflection of support A [m] (> 0: lifted)
    max_dy_B: float                #: largest deflection of support B [m]
    min_N_A: float                 #: smallest normal force at A [N]
    liftoff_intervals: tuple       #: ({"support", "start", "end"} [s], ...)
    liftoff_time: float            #: total time off the ground [s]
    peak_torques: dict             #: {"tau2": ..} largest |tau| [N m]
    peak_joint_speeds: dict        #: {"theta2_d": ..} largest |rate| [rad/s]
    overturned: bool               #: the run stopped because the machine tipped over
    events: tuple                  #: ({"t", "what", "kind"}, ...) contact and payload events
    duration: float                #: end of the prescribed motion [s]
    t_end: float                   #: end of the run [s]

    def as_dict(self) -> dict:
        """JSON-ready dictionary (lists for the sequences)."""
        out = {f.name: getattr(self, f.name) for f in fields(self)}
        out["liftoff_intervals"] = [dict(iv) for iv in self.liftoff_intervals]
        out["events"] = [dict(e) for e in self.events]
        out["peak_torques"] = dict(self.peak_torques)
        out["peak_joint_speeds"] = dict(self.peak_joint_speeds)
        return out

    def __getitem__(self, key: str):
        if key not in self._keys():
            raise KeyError(key)
        return getattr(self, key)

    def __iter__(self):
        return iter(self._keys())

    def __len__(self) -> int:
        return len(self._keys())

    @classmethod
    def _keys(cls) -> tuple:
        return tuple(f.name for f in fields(cls))


def summarize(result) -> RunSummary:
    """Summary of a ``SimulationResult`` (SI units, angles in degrees)."""
    ts = result.ts
    us_min, t_us = min_with_time(ts, result.us_dyn)
    motion = ts <= result.t_motion + 1e-12
    y_h_at_min = float(result.h_cmd[int(np.argmin(result.us_dyn)), 1])
    torques = peak_abs(result.tau)
    intervals = liftoff_intervals(result.events, float(ts[-1]))
    return RunSummary(
        min_us_dyn=us_min,
        t_min_us_dyn=t_us,
        y_H_at_min_us_dyn=y_h_at_min,
        min_us_static=float(np.min(result.us_static[motion])),
        residual_swing_deg=math.degrees(residual_swing(ts, result.swing, result.t_motion)),
        max_swing_deg=math.degrees(max_swing(result.swing)),
        rms_swing_deg=math.degrees(rms(result.swing)),
        max_dy_A=float(np.max(result.dy[:, 0])),
        max_dy_B=float(np.max(result.dy[:, 1])),
        min_N_A=float(np.min(result.normal_forces[:, 0])),
        liftoff_intervals=tuple(intervals),
        liftoff_time=float(sum(iv["end"] - iv["start"] for iv in intervals)),
        peak_torques={f"tau{j + 2}": float(v) for j, v in enumerate(torques)},
        peak_joint_speeds={f"theta{j + 2}_d": float(v) for j, v in enumerate(peak_abs(result.qd[:, 1:4]))},
        overturned=any(e.kind == "overturned" for e in result.events),
        events=tuple({"t": e.t, "what": e.support, "kind": e.kind} for e in result.events),
        duration=float(result.t_motion),
        t_end=float(ts[-1]),
    )


def hydraulic_summary(result, hydraulics) -> dict:
    """The run's ``peak_pressure_MPa`` per cylinder (value, t, side, relief) and ``peak_pump_flow_l_min``
    (value, t, pump) from its torques and joint rates; empty without ``hydraulics`` (a ``Hydraulics``). A run on
    the hydraulic plant also gives ``peak_pump_demand_l_min``, what its valves asked (``hydroplant.plant_summary``)."""
    if hydraulics is None:
        return {}
    if "valve_boom" in result.extra:
        return plant_summary(result, hydraulics)
    return hydraulics.report(result.ts, result.q[:, 1:4], result.qd[:, 1:4], result.tau)


def cylinder_forces(result, hydraulics, ts) -> dict:
    """Columns ``F_boom``, ``F_stick``, ``F_bucket`` [N] (positive pushing) of a run, interpolated at ``ts`` (N,)."""
    forces = hydraulics.forces(result.q[:, 1:4], result.tau)
    return {f"F_{name}": np.interp(ts, result.ts, forces[:, j]) for j, name in enumerate(CYLINDERS)}
