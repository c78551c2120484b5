"""The closed-loop bench: the controller against the full unilateral model of the true machine.

The plant is the machine of the problem's ``[plant]`` section (the controller is built
from the nominal sections only): its scenario values, its initial swing, and what the
model lacks — joints that lag and saturate, an elastic sling — simulated period by
period from its current state with the command of that period as the servos' set-points.

Sensors (``[sensors]``): at each update the bench reads the plant at ``t_k - delay``
(interpolated in the simulator's 200 Hz samples) as a machine's sensors would: the base's
pitch and pitch rate (IMU), the sling angle with its bias, the three joint encoders, each
with its white noise (one generator, seeded). The update's wall time is measured; with
``latency = "fixed"`` its command is executed in the next period whatever it took, with
``"measured"`` at the first period boundary after its compute time (the last ready jerk
is continued until then). An update longer than its period is an overrun (counted).

The ``[disturbance]``: the sling's rate jumps at its time (the period is split there), and
a horizontal force acts on the payload over its interval (in the plant). After the motion
and the controller's landing (at rest at the end pose, within the jerk limits; a safe manoeuvre's hold pose
after a stop) that pose is held to the end of the run.
A run on which the machine overturns, or whose plant integration or controller fails,
ends there with what was executed up to then.

With ``[hydraulics]`` the plant is ``hydroplant.HydraulicPlant`` (the told cylinders, the ``[plant]``'s supply):
its machine control leads the valves by the told ``valve_time_constant_s`` and the controller's set-points carry
no servo lead (``make_controller``); the nominal plan and the MPC keep the cylinder rows; ``summary.json`` gains
``HYDRAULIC_SUMMARY_KEYS`` (docs/hydraulics.md).

Outcomes (``STATUSES``): ``ok``; ``aborted`` (stopped safely by the limiter); ``unsafe``
(a lift-off or the floor u_min violated); ``overturned``; ``plant_failed``;
``controller_failed``.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, replace

import numpy as np

from . import metrics
from .control import Command, Controller, ControllerSettings, LagSettings, Measurement
from .errors import SimulationError, SwingfreeError
from .model import Excavator
from .plan.registry import with_hydraulics
from .plan.request import PlanRequest
from .plan.settings import PlannerSettings
from .plant import Sensors
from .plantmodel import ActuatorModel, PayloadForce, PlantModel
from .simulate import SimulationResult
from .trajectories import PLAN_COLUMNS

#: outcome -> exit status of ``swingfree closed-loop``
STATUSES = {"ok": 0, "aborted": 3, "unsafe": 4, "overturned": 4, "plant_failed": 5, "controller_failed": 5}
#: the keys of summary.json
SUMMARY_KEYS = ("status", "message", "min_us_dyn", "t_min_us_dyn", "residual_swing_deg", "max_dy_A", "liftoff_time",
                "update_ms_median", "update_ms_p99", "update_ms_max", "updates", "overruns", "qp_failures",
                "guarded", "estimates", "limiter")
#: the keys summary.json gains with [hydraulics] (``hydroplant.plant_summary`` of the plant's run)
HYDRAULIC_SUMMARY_KEYS = ("peak_pressure_MPa", "peak_pump_flow_l_min", "peak_pump_demand_l_min")
EXECUTED_RATE = 200.0  #: samples per second of executed.csv and commanded.csv [Hz]
LANDING_LIMIT = 10.0  #: the loop runs at most this long after the plan's end to land its motion [s]


def plant_model(problem) -> Excavator:
    """The true machine's rigid-body model: the problem's model with the [plant] scenario values."""
    spec = problem.closed_loop
    changes = spec.plant.overrides() if spec is not None and spec.plant is not None else {}
    return Excavator.from_params(problem.model.params.replace(**changes)) if changes else problem.model


def _spec(problem):
    from .plant import ClosedLoopSpec

    return problem.closed_loop if problem.closed_loop is not None else ClosedLoopSpec()


def true_plant(problem, valve_lead: float | None = None) -> PlantModel:
    """The plant of a problem: its true machine with the [plant]'s actuators (as told in [actuators] where
    [plant] says nothing) and sling and the [disturbance]'s force on the payload (``plantmodel.PlantModel``).

    With [hydraulics] the ``hydroplant.HydraulicPlant`` of the told cylinders with the [plant]'s supply, its
    machine control leading the valves by ``valve_lead`` [s] (None: the TOLD ``valve_time_constant_s``; the
    true lag is the plant's own)."""
    spec = _spec(problem)
    plant, dist = spec.plant, spec.disturbance
    sling = plant.sling_stiffness if plant is not None else None
    forces = (PayloadForce(dist.time, dist.duration, dist.force),) if dist is not None and dist.force else ()
    if problem.hydraulics is not None:  # the hydraulic plant: the told cylinders with the [plant]'s supply
        from .hydroplant import HydraulicPlant

        supply = replace(problem.hydraulics.supply, **(plant.supply_overrides() if plant is not None else {}))
        oil = {"bulk_modulus": plant.bulk_modulus, "dead_volume": plant.dead_volume} if plant is not None else {}
        # the machine control leads the valves by the TOLD lag (the controller's set-points carry no lead)
        lead = problem.hydraulics.supply.valve_time_constant if valve_lead is None else valve_lead
        return HydraulicPlant(plant_model(problem), problem.hydraulics.with_supply(supply), sling, forces,
                              problem.simulation, valve_lead=lead, **oil)
    tau = spec.actuator_time_constant
    if plant is not None and plant.actuator_time_constant is not None:
        tau = plant.actuator_time_constant
    limit = plant.joint_speed_limit if plant is not None else None
    actuators = ActuatorModel(tau, limit) if tau > 0 else None
    return PlantModel(plant_model(problem), actuators, sling, forces, problem.simulation)


def true_initial_swing(problem) -> float:
    """The plant's initial swing [rad]: [plant] swing_deg, else the problem's [initial] one."""
    plant = _spec(problem).plant
    return plant.swing if plant is not None and plant.swing is not None else problem.initial_swing


def advance(plant, trajectory, t0: float, t1: float, x, disturbance) -> tuple:
    """The plant from ``t0`` to ``t1`` [s]; the disturbance's rate jump is applied when its time falls in
    (t0, t1]. Returns (results, plant state at t1)."""
    out, t = [], t0
    jump = disturbance is not None and disturbance.swing_rate != 0.0
    cuts = [disturbance.time] if jump and t0 < disturbance.time < t1 else []
    for t_stop in [*cuts, t1]:
        r, x = plant.advance(trajectory, t, t_stop, x)
        out.append(r)
        if jump and abs(t_stop - disturbance.time) < 1e-12:
            xp = plant.passive(x)
            xp[4] += disturbance.swing_rate
            x = plant.with_passive(x, xp)
        if any(e.kind == "overturned" for e in r.events):
            break
        t = t_stop
    return out, x


def concatenate(results: list, t_motion: float) -> SimulationResult:
    """One result from consecutive pieces (a sample shared by two pieces is kept once)."""
    keep = [np.r_[True, r.ts[1:] > r.ts[0]] if i == 0 else r.ts > results[i - 1].ts[-1] + 1e-12
            for i, r in enumerate(results)]
    cat = {name: np.concatenate([getattr(r, name)[k] for r, k in zip(results, keep)])
           for name in ("ts", "q", "qd", "qdd", "us_dyn", "us_static", "normal_forces", "dy", "tau", "swing", "h",
                        "h_cmd")}
    events = sorted([e for r in results for e in r.events], key=lambda e: e.t)
    extra = {n: np.concatenate([r.extra[n][k] for r, k in zip(results, keep)]) for n in results[0].extra}
    return SimulationResult(**cat, t_motion=float(t_motion), events=events, extra=extra)


def simulate_on_plant(problem, trajectory, t_end: float, plant=None) -> SimulationResult:
    """A trajectory (the servos' set-points) on the true machine from rest with its initial swing, disturbed."""
    plant = plant or true_plant(problem)
    qa0 = trajectory.evaluate([0.0])[0][0]
    x0 = plant.initial_state(qa0, true_initial_swing(problem), problem.initial_swing_rate)
    results, _ = advance(plant, trajectory, 0.0, t_end, x0, _spec(problem).disturbance)
    return concatenate(results, trajectory.t_motion)


class SensorBench:
    """The machine's sensors on the simulated plant (see the module docstring)."""

    def __init__(self, sensors: Sensors, seed: int):
        self.sensors = sensors
        self.rng = np.random.default_rng(seed)

    def read(self, results: list, t: float, first: SimulationResult | None = None) -> Measurement:
        """The measurement of time ``t`` [s] from the simulated pieces (``first``: the state before any)."""
        r = next((r for r in reversed(results) if r.ts[0] <= t + 1e-12), results[0] if results else first)
        q = np.array([np.interp(t, r.ts, r.q[:, i]) for i in range(6)])
        pitch_rate = float(np.interp(t, r.ts, r.qd[:, 0]))
        s, n = self.sensors, self.rng.normal
        load = None
        if s.boom_torque_noise is not None:  # the boom cylinders' pressure as a torque
            load = float(np.interp(t, r.ts, r.tau[:, 0])) + n(0.0, s.boom_torque_noise)
        return Measurement(t, q[0] + n(0.0, s.pitch_noise) if s.pitch_noise else q[0],
                           pitch_rate + n(0.0, s.pitch_rate_noise) if s.pitch_rate_noise else pitch_rate,
                           q[4] + s.swing_bias + (n(0.0, s.swing_noise) if s.swing_noise else 0.0),
                           q[1:4] + (n(0.0, s.joint_noise, 3) if s.joint_noise else 0.0), load)


def _at_rest(plant, qa0, x) -> SimulationResult:
    """A one-sample result of the plant's state x (what the sensors see before the first period)."""
    xp = plant.passive(x)
    q = np.r_[xp[0], qa0, xp[1], xp[2]][None, :]
    qd = np.r_[xp[3], 0.0, 0.0, 0.0, xp[4], xp[5]][None, :]
    z = np.zeros((1, 2))
    tau = np.asarray(plant.model.torques(q[0], qd[0], np.zeros(6)), float).reshape(1, 3)  # holding the arm at rest
    return SimulationResult(np.zeros(1), q, qd, np.zeros_like(qd), np.ones(1), np.ones(1), z, z, tau,
                            np.zeros(1), z, z, t_motion=0.0, events=[])


@dataclass
class ClosedLoopRun:
    """One closed-loop lift."""

    result: SimulationResult    #: the plant's motion (t_motion: the plan's end t_f), to where it ended
    controller: Controller      #: the controller, with its history of estimates
    commands: list              #: every executed ``Command`` (the servos' set-points)
    update_s: np.ndarray        #: wall time of each update [s]
    plant: object               #: the true machine (``true_plant``)
    status: str = "ok"          #: the outcome (``STATUSES``)
    message: str = ""           #: why, for any status but ok
    overruns: int = 0           #: updates that took longer than their period


def make_controller(problem, settings: ControllerSettings | None = None) -> Controller:
    """The controller of a problem, from its nominal sections only: the told machine, its request (with the
    told initial swing), the told servo lag ([actuators]) and the [sensors]' rate and noise levels (not their
    bias)."""
    spec = _spec(problem)
    sensors = spec.sensors
    base = settings or ControllerSettings()
    est = replace(base.estimator, swing_noise=max(sensors.swing_noise, 1e-9),  # (the estimator applies its floors)
                  pitch_noise=max(sensors.pitch_noise, 1e-9), pitch_rate_noise=max(sensors.pitch_rate_noise, 1e-9),
                  load_noise=sensors.boom_torque_noise)
    lag: LagSettings = replace(base.lag, joint_noise=sensors.joint_noise, prior=spec.actuator_time_constant)
    planner = None
    if problem.hydraulics is not None:  # the valves are led by the machine control (``true_plant``): no servo lag
        lag, planner = replace(lag, identify=False, prior=0.0), with_hydraulics(PlannerSettings(), problem)
    return Controller(problem.model, PlanRequest.from_problem(problem),
                      replace(base, period=sensors.period, estimator=est, lag=lag), planner)


#: the controllers a study can run (``--controller``): the Python one, or its whole update as one generated Function
CONTROLLERS = ("python", "generated")


def generated_refusal(problem) -> str | None:
    """Why the generated controller (``control.generated_controller``) cannot run ``problem`` (None: it can)."""
    spec, name = _spec(problem), problem.source or problem.name
    if problem.machine == "slewing":
        return f"{name} has [machine] model = 'slewing' (the generated update is the planar machine's)"
    if problem.hydraulics is not None:
        return f"{name} has a [hydraulics] section (the generated QP has no cylinder rows yet)"
    if spec.sensors.boom_torque_noise is not None:
        return f"{name} has a load sensor ([sensors] boom_torque_noise_kNm; the generated filter takes no load)"
    if spec.sensors.delay > spec.sensors.period + 1e-12:
        return (f"{name} has [sensors] delay_s = {spec.sensors.delay} s, more than one control period "
                f"({spec.sensors.period} s)")
    return None


def choose_controller(problem, kind: str = "python", compiled: bool = True, base: Controller | None = None):
    """The controller of ``kind`` (``CONTROLLERS``) for ``problem``: ``make_controller``'s, or the generated one
    built on it (``compiled`` False: CasADi's virtual machine instead of C). ``base``: that Python controller,
    if already made. Raises ``SwingfreeError`` for an unknown kind or a problem the generated one cannot run."""
    if kind not in CONTROLLERS:
        raise SwingfreeError(f"controller = {kind!r}: expected one of {', '.join(CONTROLLERS)}")
    why = generated_refusal(problem) if kind == "generated" else None
    if why is not None:
        raise SwingfreeError(f"the generated controller cannot run this problem: {why}; use --controller python")
    base = base or make_controller(problem)
    if kind == "python":
        return base
    from .control.generated_controller import GeneratedController

    return GeneratedController(base, _spec(problem).sensors.delay, compiled=compiled)


def _executed(latency: str, ctl: Controller, commands: list, ready: list, k: int) -> Command:
    """The command the servos execute in period k + 1: the controller's (fixed latency), or the last one
    ready by then (measured latency), continued from where period k ends if it was made for another period."""
    if latency == "fixed":
        return ctl.commands[k + 1]
    made = max(i for i, r in enumerate(ready) if r <= k + 1)
    c, prev = ctl.commands[made], commands[-1]
    if made == k + 1 and np.allclose(c.task, prev.end_task, rtol=0.0, atol=1e-12):
        return c
    late = Command(prev.t1, prev.t1 + ctl.period, prev.end_task, c.jerk, c.ik_rates, c.guarded, prev.end_lead)
    ctl.commands[k + 1] = late  # the servo interface reports what it executed: the controller's chain follows
    return late


def run_closed_loop(problem, controller: Controller | None = None, seed: int | None = None,
                    clock=time.perf_counter, plant: PlantModel | None = None) -> ClosedLoopRun:
    """The closed loop of ``problem`` on its true plant (see the module docstring).

    ``seed`` overrides the [sensors] seed of the noise; ``clock() -> s`` times the updates; ``plant`` replaces
    ``true_plant(problem)`` (a study's variant of the machine).
    """
    spec = _spec(problem)
    plant = plant or true_plant(problem)
    ctl = controller or make_controller(problem)
    sensors, dist = spec.sensors, spec.disturbance
    bench = SensorBench(sensors, sensors.seed if seed is None else seed)
    h, K = ctl.period, ctl.reference.K
    qa0 = ctl.first_command.sample([0.0])[0][0]
    x = plant.initial_state(qa0, true_initial_swing(problem), problem.initial_swing_rate)
    first = _at_rest(plant, qa0, x)
    results, walls, commands, ready = [], [], [ctl.first_command], [0]
    status, message, executed = "ok", "", 0
    for k in range(K + 3 + int(round(LANDING_LIMIT / h))):
        t_m = max(k * h - sensors.delay, 0.0)
        t = clock()
        try:
            ctl.update(bench.read(results, t_m, first))
        except Exception as exc:  # noqa: BLE001 - any failure of the controller is an outcome of the run
            status, message = "controller_failed", f"the controller failed at t = {k * h:.2f} s: {exc}"
            break
        walls.append(clock() - t)
        ready.append(k + max(1, math.ceil(walls[-1] / h - 1e-9)))
        cmd = commands[k]
        executed += 1
        try:
            pieces, x = advance(plant, cmd, cmd.t0, cmd.t1, x, dist)
        except SimulationError as exc:
            status, message = "plant_failed", f"the plant's simulation failed at t = {cmd.t0:.2f} s: {exc}"
            break
        results += pieces
        if any(e.kind == "overturned" for r in pieces for e in r.events):
            status, message = "overturned", f"the machine overturned at t = {results[-1].ts[-1]:.2f} s"
            break
        commands.append(_executed(sensors.latency, ctl, commands, ready, k))
        if k >= K + 2 and ctl.landed:  # the motion (or the safe manoeuvre) has landed at rest: hold there
            break
    if status == "ok":
        last = commands[-1]
        t_end = max(problem.t_end, last.t0 + 1e-3)
        hold = Command(last.t0, t_end, last.task, np.zeros(3), last.ik_rates, lead=last.lead)  # lead held
        commands[-1] = hold
        executed += 1
        try:
            pieces, _ = advance(plant, hold, hold.t0, t_end, x, dist)
            results += pieces
        except SimulationError as exc:
            status, message = "plant_failed", f"the plant's simulation failed at t = {hold.t0:.2f} s: {exc}"
    result = concatenate(results or [first], K * h)
    walls = np.array(walls)
    if status == "ok":
        status, message = judge(result, ctl)
    return ClosedLoopRun(result, ctl, commands[:max(executed, 1)], walls, plant, status, message,
                         int(np.sum(walls > h)))


def judge(result: SimulationResult, ctl: Controller) -> tuple:
    """The outcome of a run that went to its end: (status, message)."""
    if ctl.failure is not None:
        return "controller_failed", ctl.failure
    liftoffs = [e for e in result.events if e.kind == "liftoff"]
    if getattr(ctl, "aborted", False):
        if liftoffs:
            lift = liftoffs[0]
            return "unsafe", f"aborted by the limiter, but support {lift.support} lifted at {lift.t:.2f} s"
        reason = ctl.limiter_report()["reason"]
        return "aborted", f"stopped safely by the stability limiter: {reason}"
    if liftoffs:
        return "unsafe", f"support {liftoffs[0].support} lifted off at t = {liftoffs[0].t:.2f} s"
    reliefs = [e for e in result.events if e.kind == "relief"]
    if reliefs:
        return "unsafe", f"the {reliefs[0].support} cylinder yielded at its port relief at t = {reliefs[0].t:.2f} s"
    i = int(np.argmin(result.us_dyn))
    if result.us_dyn[i] < ctl.reference.u_min - 1e-9:
        return "unsafe", (f"u_s^dyn = {result.us_dyn[i]:.4f} at t = {result.ts[i]:.2f} s is below the floor "
                          f"u_min = {ctl.reference.u_min}")
    return "ok", ""


def summarize_run(result: SimulationResult, t_f: float) -> dict:
    """The metrics of the summary that depend on the motion only (residual swing after ``t_f``)."""
    s = metrics.summarize(replace(result, t_motion=t_f))
    return {k: s[k] for k in ("min_us_dyn", "t_min_us_dyn", "residual_swing_deg", "max_dy_A", "liftoff_time")}


def run_summary(run: ClosedLoopRun) -> dict:
    """summary.json: the motion's metrics, the outcome, the update times and the final estimates."""
    ctl = run.controller
    theta = ctl.theta
    ms = run.update_s * 1e3 if run.update_s.size else np.full(1, np.nan)
    return {"status": run.status, "message": run.message,
            **summarize_run(run.result, ctl.reference.K * ctl.period),
            "update_ms_median": float(np.median(ms)), "update_ms_p99": float(np.percentile(ms, 99)),
            "update_ms_max": float(np.max(ms)), "updates": int(run.update_s.size), "overruns": run.overruns,
            "qp_failures": int(ctl.mpc.failures), "guarded": int(ctl.guarded),
            "estimates": {"sling_length": float(theta[1]), "mass": float(theta[0]), "stiffness": float(theta[2]),
                          "damping": float(theta[3]), "sensor_bias_deg": math.degrees(ctl.bias),
                          "actuator_lag_s": float(ctl.lag.tau)},
            "limiter": {k: v for k, v in ctl.limiter_report().items() if k != "levels"},
            **(run.plant.summary(run.result) if hasattr(run.plant, "summary") else {})}


def _columns(ts, q, qd, qdd) -> dict:
    return dict(zip(PLAN_COLUMNS, np.column_stack([ts, q, qd, qdd]).T))


def commanded_columns(commands: list, rate: float = EXECUTED_RATE) -> dict:
    """The servos' set-points sampled at ``rate`` [Hz] over every executed command (PLAN_COLUMNS)."""
    t1 = commands[-1].t1
    ts = np.arange(int(math.floor(t1 * rate + 1e-9)) + 1) / rate
    idx = np.minimum(np.searchsorted([c.t1 for c in commands], ts - 1e-12), len(commands) - 1)
    q, qd, qdd = (np.empty((ts.size, 3)) for _ in range(3))
    for i in np.unique(idx):
        sel = idx == i
        q[sel], qd[sel], qdd[sel] = commands[i].sample(ts[sel])
    return _columns(ts, q, qd, qdd)


def executed_columns(result: SimulationResult) -> dict:
    """The plant's actual joint motion (PLAN_COLUMNS) at the simulator's samples."""
    return _columns(result.ts, result.q[:, 1:4], result.qd[:, 1:4], result.qdd[:, 1:4])
