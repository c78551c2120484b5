"""``GeneratedController``: the generated update (``update.build_update``) behind the ``Controller`` interface.

The closed-loop bench (``closedloop.run_closed_loop``, ``run_summary``, ``judge``) runs it as it runs the
Python controller; each update is one call of the compiled Function (``jitcache``: compiled once, cached in
``~/.cache/swingfree``) through ``fastcall.DirectBuffer``, plus the ``Command`` it returns.
"""

from __future__ import annotations

import numpy as np

from ..errors import SwingfreeError
from .command import Command
from .generated import CMD, DIAG, STATUS, GeneratedSettings
from .limiter import warn_episodes
from .update import REASONS, build_update


class _Count:
    """What ``closedloop.run_summary`` reads of the Python controller's MPC and lag identifier."""

    def __init__(self, **values):
        self.__dict__.update(values)


class GeneratedController:
    """The closed-loop controller whose whole update is the generated Function (``build_update``), called
    compiled through ``fastcall.DirectBuffer``; the interface of ``controller.Controller`` that the bench
    (``closedloop.run_closed_loop``, ``run_summary``) uses.

    Parameters
    ----------
    base : Controller
        The Python controller of the same problem: its nominal plan, reference, model and settings.
    delay : float
        The sensors' fixed delay [s] (``[sensors] delay_s``), in [0, period].
    settings : GeneratedSettings, optional
    compiled : bool
        Compile the Function to C (cached in ``jitcache.cache_dir()``); False: CasADi's virtual machine.
    """

    def __init__(self, base, delay: float = 0.0, settings: GeneratedSettings | None = None, compiled: bool = True):
        from ..fastcall import DirectBuffer
        from ..jitcache import compiled_functions

        self.base = base
        self.model, self.request, self.plan, self.reference = base.model, base.request, base.plan, base.reference
        self.settings, self.limits, self.delay = base.settings, base.limits, float(delay)
        self.plan_settings = base.plan_settings  #: the planner settings of the nominal plan
        self.generated_settings = settings or GeneratedSettings(mpc=base.settings.mpc)
        fn, self.layout, self.memory0, self.table, self.info = build_update(base, delay, self.generated_settings)
        self.function = fn
        lib = compiled_functions([fn], compiled, what="the generated controller", prefix="controller")[0]
        self._update = DirectBuffer(lib)
        self.theta_nominal = np.asarray(self.model.scenario_values, float)
        self.reset()

    def reset(self) -> None:
        """Back to the state before the first update (memory, commands, history, counts): a lift from the start,
        with the same compiled Function (a study's samples reuse one controller per worker)."""
        self.memory = self.memory0.copy()
        self.commands = [self.base.first_command]
        self.history = []     #: one dict per update: t, theta, sigma, bias, xp, status, slack, ...
        self.guarded = 0      #: commands changed by the last guard
        self.failure: str | None = None
        self.lag = _Count(tau=float(self.base.settings.lag.prior))
        self.mpc = _Count(failures=0, soft=0)

    @property
    def period(self) -> float:
        return self.settings.period

    @property
    def first_command(self):
        return self.commands[0]

    @property
    def theta(self) -> np.ndarray:
        """The current estimate of (m5 [kg], L6x [m], k [N/m], b [Ns/m])."""
        return self.history[-1]["theta"] if self.history else self.theta_nominal

    @property
    def bias(self) -> float:
        return float(self.history[-1]["bias"]) if self.history else 0.0

    @property
    def landed(self) -> bool:
        """The last command starts at rest and stays there (the landing, or the brake after a stop, has ended)."""
        c = self.commands[-1]
        return bool(np.max(np.abs(c.task[3:9])) <= 1e-6 and np.max(np.abs(c.jerk)) <= 1e-9)

    @property
    def aborted(self) -> bool:
        """The monitor stopped the lift (the arm was braked to rest)."""
        return bool(self.history) and self.history[-1]["stop"]

    def limiter_report(self) -> dict:
        """The limiter's record in ``Controller.limiter_report``'s keys (warn: the ceiling's lower bound at
        ``confidence`` standard deviations or the predicted min u_s within ``warn_margin``; no manoeuvre: a stop
        brakes the arm to rest where it is)."""
        levels = [h["limiter"] for h in self.history]
        first = next((h for h in self.history if h["stop"]), None)
        warned = next((h for h in self.history if h["limiter"] == "warn"), None)
        grace = self.settings.limiter.grace - 1e-9
        judged = [h["ceiling"] for h in self.history if h["t"] >= grace]
        lows = [h["ceiling_low"] for h in self.history if h["t"] >= grace]
        reason = ""
        if first is not None:
            u_min, mass = self.reference.u_min, first["theta"][0]
            bits = int(round(first["reasons"]))
            ls = self.settings.limiter
            said = {0: f"{REASONS[0]} {first['us_min']:.3f} < u_min {u_min:g} + {ls.stop_margin:g}",
                    1: f"{REASONS[1]} {first['ceiling']:.3f} < u_min {u_min:g} + {ls.ceiling_margin:g}",
                    2: f"{REASONS[2]} {first['n_min']:.0f} N", 3: REASONS[3]}
            reason = "; ".join(said[i] for i in range(4) if bits & (1 << i)) + f" with payload {mass:.0f} kg"
        return {"level": levels[-1] if levels else "ok", "first_warn_t": warned["t"] if warned is not None else None,
                "first_stop_t": first["t"] if first is not None else None, "reason": reason,
                "warn_count": levels.count("warn"), "warn_episodes": warn_episodes(levels),
                "min_ceiling_estimate": min(judged, default=None),
                "min_ceiling_lower_bound": min(lows, default=None), "levels": levels, "aborted": self.aborted,
                "manoeuvre": None,
                "soft_qps": int(self.mpc.soft)}

    def step(self, k: int, values) -> tuple:
        """One call of the generated update: (command (14,), diagnostics) for the measurement ``values`` (6,)."""
        cmd, mem, diag = self._update(float(k), values, self.memory)
        self.memory = mem.copy()
        return cmd.copy(), diag.copy()

    def update(self, measurement):
        """One control update at t_k = k h; returns the command of period k + 1 (a ``Command``)."""
        h, k = self.period, len(self.history)
        if not measurement.t <= k * h + 1e-9:
            raise SwingfreeError(f"measurement from t = {measurement.t} s at the update of t = {k * h} s: "
                                 "a measurement cannot come from the future")
        if self.failure is None:
            self.failure = measurement.problem()
        values = np.r_[measurement.values, np.asarray(measurement.joints, float).ravel()]
        cmd, diag = self.step(k, values)
        status = STATUS[int(round(float(DIAG.get(diag, "status")[0])))]
        guarded = bool(DIAG.get(diag, "guarded")[0] > 0.5)
        self.guarded += int(guarded)
        self.lag.tau = float(DIAG.get(diag, "lag")[0])
        self.mpc.failures += int(status == "inaccurate")
        self.mpc.soft += int(status == "soft")
        command = Command((k + 1) * h, (k + 2) * h, CMD.get(cmd, "task").copy(), CMD.get(cmd, "jerk").copy(),
                          self.model.ik_rates, guarded, float(CMD.get(cmd, "lead")[0]),
                          float(CMD.get(cmd, "lead_rate")[0]))
        self.commands.append(command)
        entry = {name: (DIAG.get(diag, name).copy() if DIAG.fields[name][2] > 1 else float(DIAG.get(diag, name)[0]))
                 for name in DIAG.names()}
        entry.update(t=k * h, status=status, stop=entry["stop"] > 0.5, learn=entry["learn"] > 0.5,
                     gust=entry["gust"] > 0.5, slack=float(entry["slack"][0]),
                     limiter="stop" if entry["stop"] > 0.5 else ("warn" if entry["warn"] > 0.5 else "ok"))
        self.history.append(entry)
        return command
