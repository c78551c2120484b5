"""Problem (scenario) files: what is wanted, validated at the boundary.

A problem is a TOML file in ``problems/``; degrees appear only here and are
converted to radians on loading. Every key is checked: an unknown key, a
value of the wrong type or out of range raises ``ProblemError`` naming the
file, the field and what is allowed.

Layout (all sections optional but [motion], or [task], or a [chart])::

    name = "paper_fig5a"
    description = "..."
    [payload]     mass [kg], sling_length [m]
    [supports]    stiffness [N/m], damping [Ns/m], unilateral (bool), track [m] (slewing machine)
    [machine]     model = "planar" (default) or "slewing" (the 3-D machine, ``swingfree.slewing``)
    [motion]      x_H, y_H_start, y_H_end [m], phi_deg, duration [s], slew_deg_start, slew_deg_end (slewing)
    [initial]     swing_deg, swing_rate_deg_s (from the vertical, counter-clockwise +)
    [simulation]  t_end [s], rtol, atol, output_rate [Hz], method
    [parameters]  any other ExcavatorParams field, SI (e.g. m1 = 18000.0)
    [events]      sling_slack [m] or sling_slack_time [s] (payload on the ground, loose slings),
                  mass_change_time [s] and mass_fraction (sudden loss of payload)
    [plan]        options of the planners (``PlanOptions``; see swingfree.plan)
    [chart]       radii, heights [m], phi_deg, drop [m], duration [s], swing_deg, slew_deg of a load chart
                  (swingfree.chart)
    [plant], [disturbance], [sensors]  the closed loop's true machine, gust and sensors (``plant``)
    [hydraulics]  relief_pressure_MPa, pump_flow_l_min, valve_time_constant_s, pump_power_kW (``hydraulics``)
"""

from __future__ import annotations

import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from .errors import ParameterError, ProblemError, SwingfreeError
from .hydraulics import Hydraulics, Supply
from .model import EMPTY_HOOK_MASS, Excavator
from .params import ExcavatorParams
from .plant import ClosedLoopSpec, closed_loop_spec
from .scene import FACES, SLOTS, Scene, check_pose
from .schema import _NUM
from .schema import SCHEMA as _SCHEMA
from .schema import TOP as _TOP
from .simulate import MassChange, SimulationSettings, SlackSling
from .trajectories import LineTrajectory, Quintic, TaskSpaceTrajectory


@dataclass(frozen=True)
class PlanOptions:
    """The [plan] section, parsed once (SI, radians): the defaults of ``swingfree plan``."""

    mode: str = "line"                     #: path mode: paper, line, corridor or free
    dphi: float = math.radians(20.0)       #: bucket angle freedom +-dphi [rad]
    corridor_width: float = 0.5            #: half width of the corridor around x_H [m]
    u_min: float | None = None             #: floor on u_s^dyn (None: no floor)
    free_time: bool = False                #: minimise the duration instead of fixing it
    t_f_min: float = 1.0                   #: lower bound of a free duration [s]
    t_f_max: float = 60.0                  #: upper bound of a free duration [s]
    residual_swing: float | None = None    #: largest re-simulated swing allowed after the motion [rad]
    clearance: float = 0.0                 #: min distance of payload, sling and bucket from terrain and obstacles [m]
    robust_sling: tuple = ()               #: relative sling-length errors the plan must also bring to rest
    robust_mass: tuple = ()                #: relative payload-mass errors the plan must also hold

    @classmethod
    def from_section(cls, section: dict, where: str = "") -> "PlanOptions":
        """From a validated [plan] table (degrees converted here)."""
        values = dict(section)
        if "dphi_deg" in values:
            values["dphi"] = math.radians(values.pop("dphi_deg"))
        if "residual_swing_deg" in values:
            values["residual_swing"] = math.radians(values.pop("residual_swing_deg"))
        for key in ("robust_sling", "robust_mass"):
            if key in values:
                values[key] = tuple(float(e) for e in values[key])
        opts = cls(**values)
        if opts.t_f_min >= opts.t_f_max:
            raise ProblemError(f"{where}[plan] t_f_min = {opts.t_f_min} must be below t_f_max = {opts.t_f_max}")
        return opts


@dataclass(frozen=True)
class Problem:
    """A validated scenario: the machine, the paper's quintic motion, the initial state and run length."""

    name: str                      #: scenario name
    description: str               #: free text
    model: Excavator               #: machine with this scenario's payload and supports
    x_h: float | None              #: abscissa of the vertical line of H [m] (None for a [task] or a chart)
    y_start: float | None          #: start height of H [m] (None for a [task])
    y_end: float | None            #: end height of H [m] (None for a [task])
    phi: float | None              #: absolute bucket angle [rad] (None for a [task])
    t_f: float                     #: motion duration [s]
    t_end: float                   #: simulated time [s]
    initial_swing: float = 0.0     #: sling angle from the vertical at t = 0 [rad]
    initial_swing_rate: float = 0.0  #: its rate [rad/s]
    simulation: SimulationSettings = field(default_factory=SimulationSettings)
    plan: PlanOptions = field(default_factory=PlanOptions)  #: the [plan] options (SI, rad)
    chart: dict = field(default_factory=dict)  #: [chart] grid and motion (SI, rad), read by swingfree.chart
    uncertainty: dict = field(default_factory=dict)  #: [uncertainty] half-widths (swing in rad) and seed
    events: tuple = ()             #: hybrid events of the payload (simulate.MassChange, simulate.SlackSling)
    source: str | None = None      #: file the problem came from
    task: tuple | None = None      #: a [task]: (start, end) poses (x_H, y_H, phi) [m, m, rad]; None for a [motion]
    scene: Scene | None = None     #: ground and obstacles to keep clear of (a [task] without [terrain]: flat ground)
    payload_radius: float = 0.0    #: bounding circle of the payload [m]
    closed_loop: ClosedLoopSpec | None = None  #: [plant], [disturbance], [sensors] (None: none of them)
    hydraulics: Hydraulics | None = None  #: the cylinders and the [hydraulics] supply (None: no [hydraulics])
    machine: str = "planar"        #: [machine] model: "planar" or "slewing" (``swingfree.slewing``)
    track: float | None = None     #: [supports] track of the slewing machine [m] (None: its data file's)
    slew: tuple = (0.0, 0.0)       #: [motion] slew angle at the start and end of the motion [rad] (slewing)

    def require_planar(self, what: str) -> None:
        """Raise ProblemError (one line) if this problem is not for the planar machine: ``what`` cannot run it yet."""
        if self.machine != "planar":
            raise ProblemError(f"{self.source or self.name}: {what} runs the planar machine only; this problem has "
                               f"[machine] model = {self.machine!r} (simulate it with "
                               "swingfree.slewing.simulate.simulate_problem)")

    @property
    def start_pose(self) -> tuple:
        """(x_H, y_H, phi) at t = 0 [m, m, rad]."""
        return self.task[0] if self.task else (self.x_h, self.y_start, self.phi)

    @property
    def end_pose(self) -> tuple:
        """(x_H, y_H, phi) at the end of the motion [m, m, rad]."""
        return self.task[1] if self.task else (self.x_h, self.y_end, self.phi)

    @property
    def trajectory(self):
        """The baseline motion: the paper's quintic (1) on the vertical line for a [motion]; for a [task]
        H on the straight line between the poses (x, y and phi together) with the same quintic timing."""
        if self.task:
            return LineTrajectory(self.model.ik_rates, *self.task, Quintic(0.0, 1.0, self.t_f))
        return TaskSpaceTrajectory(self.model.ik_rates, self.x_h, Quintic(self.y_start, self.y_end, self.t_f),
                                   self.phi)


def _check(where: str, key: str, value, spec) -> None:
    types, ok, doc = spec
    if isinstance(value, bool) and types is not bool:
        raise ProblemError(f"{where}{key} = {value!r}: expected {doc}")
    if not isinstance(value, types):
        raise ProblemError(f"{where}{key} = {value!r}: wrong type, expected {doc}")
    if not ok(value):
        raise ProblemError(f"{where}{key} = {value!r} is out of range: expected {doc}")


def _sections(data: dict, where: str) -> dict:
    """Every known section of ``data``, each key checked against the schema."""
    for key in data:
        if key not in _TOP and key not in _SCHEMA and key not in ("parameters", "obstacles"):
            allowed = sorted(_TOP) + sorted(_SCHEMA) + ["obstacles", "parameters"]
            raise ProblemError(f"{where}unknown key or section {key!r}; allowed: {allowed}")
    for key, spec in _TOP.items():
        if key in data:
            _check(where, key, data[key], spec)
    sections = {}
    for section, schema in _SCHEMA.items():
        values = data.get(section, {})
        if not isinstance(values, dict):
            raise ProblemError(f"{where}[{section}] must be a table")
        for key, value in values.items():
            if key not in schema:
                raise ProblemError(f"{where}unknown key [{section}] {key!r}; allowed: {sorted(schema)}")
            _check(f"{where}[{section}] ", key, value, schema[key])
        sections[section] = values
    return sections


def _machine(data: dict, sections: dict, where: str) -> ExcavatorParams:
    """Table 1 with the [parameters], [payload] and [supports] overrides."""
    overrides = dict(data.get("parameters", {}))
    for key, value in overrides.items():
        if key not in ExcavatorParams.names():
            raise ProblemError(f"{where}unknown key [parameters] {key!r}; allowed: {list(ExcavatorParams.names())}")
        if isinstance(value, bool) or not isinstance(value, _NUM):
            raise ProblemError(f"{where}[parameters] {key} = {value!r}: "
                               f"expected a number ({ExcavatorParams.doc(key)})")
    payload, supports = sections["payload"], sections["supports"]
    for src, dst in (("mass", "m5"), ("sling_length", "L6x")):
        if src in payload:
            overrides[dst] = float(payload[src])
    for src, dst in (("stiffness", "k"), ("damping", "b")):
        if src in supports:
            overrides[dst] = float(supports[src])
    if overrides.get("m5", 1.0) == 0.0:
        overrides["m5"] = EMPTY_HOOK_MASS
    try:
        return ExcavatorParams.paper(**{k: float(v) for k, v in overrides.items()})
    except ParameterError as exc:
        raise ProblemError(f"{where}{exc}") from exc


def _motion(sections: dict, where: str) -> dict:
    """The motion of a [motion] (the paper's vertical line) or of a [task] (a transfer between poses)."""
    motion, task = sections["motion"], sections["task"]
    if motion and task:
        raise ProblemError(f"{where}give [motion] (the paper's vertical line) or [task] (a transfer), not both")
    if task:
        missing = [k for k in ("start", "end", "duration") if k not in task]
        if missing:
            raise ProblemError(f"{where}[task] lacks {missing}; required: start, end, duration")
        poses = tuple((float(x), float(y), math.radians(phi)) for x, y, phi, *_ in (task["start"], task["end"]))
        return {"x_h": None, "y_start": None, "y_end": None, "phi": None, "t_f": float(task["duration"]),
                "task": poses}
    missing = [k for k in ("x_H", "y_H_start", "y_H_end", "phi_deg", "duration") if k not in motion]
    if not motion and sections["chart"]:  # a load chart: its cells are its motions
        return {"x_h": None, "y_start": None, "y_end": None, "phi": None,
                "t_f": float(sections["chart"].get("duration", 4.0)), "task": None}
    if missing:
        raise ProblemError(f"{where}[motion] lacks {missing}; required: x_H, y_H_start, y_H_end, phi_deg, duration "
                           "(or give a [task] instead)")
    return {"x_h": float(motion["x_H"]), "y_start": float(motion["y_H_start"]), "y_end": float(motion["y_H_end"]),
            "phi": math.radians(motion["phi_deg"]), "t_f": float(motion["duration"]), "task": None}


def _scene(data: dict, sections: dict, task, where: str) -> Scene | None:
    """The work site; None for the paper's line with no [terrain] and no [[obstacles]] (its pit is implied)."""
    obstacles = data.get("obstacles", [])
    if not task and not obstacles and not sections["terrain"]:
        return None
    if not isinstance(obstacles, list) or not all(isinstance(o, dict) for o in obstacles):
        raise ProblemError(f"{where}[[obstacles]] must be an array of tables, each with a polygon")
    polygons = []
    for i, obstacle in enumerate(obstacles, 1):
        if set(obstacle) != {"polygon"}:
            raise ProblemError(f"{where}[[obstacles]] {i}: expected exactly the key 'polygon', got {sorted(obstacle)}")
        polygons.append(obstacle["polygon"])
    scene = Scene.of(sections["terrain"].get("profile"), polygons, where)
    if len(scene.polygons) > SLOTS:
        raise ProblemError(f"{where}the terrain and obstacles make {len(scene.polygons)} convex pieces; "
                           f"at most {SLOTS} are allowed")
    for poly in scene.obstacles:
        if len(poly.offsets) > FACES:
            raise ProblemError(f"{where}{poly.name} has {len(poly.offsets)} vertices; at most {FACES} are allowed")
    return scene


def problem_from_dict(data: dict, source: str | None = None) -> Problem:
    """Validate a problem given as a dictionary (the parsed TOML) and build it."""
    where0 = f"{source}: " if source else ""
    sections = _sections(data, where0)
    motion = _motion(sections, where0)
    params = _machine(data, sections, where0)
    sim = sections["simulation"]
    t_end = float(sim.get("t_end", motion["t_f"] + 3.0))
    settings = SimulationSettings(
        method=sim.get("method", SimulationSettings.method),
        rtol=float(sim.get("rtol", SimulationSettings.rtol)),
        atol=float(sim.get("atol", SimulationSettings.atol)),
        output_rate=float(sim.get("output_rate", SimulationSettings.output_rate)),
        unilateral=bool(sections["supports"].get("unilateral", True)),
    )
    plan_section = dict(sections["plan"])
    if motion["task"]:
        plan_section.setdefault("mode", "free")
    plan = PlanOptions.from_section(plan_section, where0)
    model = Excavator.from_params(params)
    if motion["x_h"] is None and not motion["task"] and "sling_slack_time" in sections["events"]:
        raise ProblemError(f"{where0}[events] sling_slack_time needs a [motion]")
    if motion["task"] and "sling_slack_time" in sections["events"]:
        raise ProblemError(f"{where0}[events] sling_slack_time needs a [motion]; give sling_slack [m] for a [task]")
    events = _events(sections["events"], sections["motion"], where0)
    slewing = _slewing(sections, where0)
    problem = Problem(
        name=data.get("name", Path(source).stem if source else "problem"),
        description=data.get("description", ""),
        model=model, **motion, t_end=t_end,
        initial_swing=math.radians(sections["initial"].get("swing_deg", 0.0)),
        initial_swing_rate=math.radians(sections["initial"].get("swing_rate_deg_s", 0.0)),
        simulation=settings, plan=plan, events=events, source=source,
        scene=_scene(data, sections, motion["task"], where0),
        payload_radius=float(sections["payload"].get("radius", 0.0)),
        chart=_chart(sections["chart"]),
        uncertainty=_uncertainty(sections["uncertainty"]),
        closed_loop=closed_loop_spec({k: v for k, v in sections.items() if k in data}, motion["t_f"], t_end, where0),
        hydraulics=Hydraulics.paper(params, Supply.from_section(sections["hydraulics"]))
        if "hydraulics" in data else None,
        **slewing,
    )
    if problem.x_h is not None or problem.task:
        _check_reach_and_clearance(problem, where0)
    return problem


def _check_reach_and_clearance(problem: Problem, where: str) -> None:
    """Both ends and the straight path between them reachable, both ends clear: fail now, naming the point."""
    section = "[task]" if problem.task else "[motion]"
    start, end = np.asarray(problem.start_pose), np.asarray(problem.end_pose)
    path = start[:, None] + np.linspace(0.0, 1.0, 41)[None, :] * (end - start)[:, None]
    for what, poses in (("start pose: ", start), ("end pose: ", end), ("", path)):
        try:
            problem.model.inverse_kinematics(*poses)
        except SwingfreeError as exc:
            raise ProblemError(f"{where}{section} {what}{exc}") from exc
    if problem.scene is None:
        return
    m = problem.model
    for pose, what, swing in ((problem.start_pose, "start", problem.initial_swing), (problem.end_pose, "end", 0.0)):
        q = m.equilibrium(m.inverse_kinematics(*pose))
        q[4] += swing
        points = {k: np.array(v) for k, v in m.points(q).items()}
        check_pose(problem.scene, points, problem.payload_radius, problem.plan.clearance,
                   f"{where}{section} {what} pose")


def _slewing(sections: dict, where: str) -> dict:
    """[machine] model, [supports] track and the [motion] slew angles (radians); the last two need model = slewing."""
    machine = sections["machine"].get("model", "planar")
    given = [f"[supports] {k}" for k in ("track",) if k in sections["supports"]]
    given += [f"[motion] {k}" for k in ("slew_deg_start", "slew_deg_end") if k in sections["motion"]]
    if machine != "slewing" and given:
        raise ProblemError(f"{where}{', '.join(given)} needs [machine] model = \"slewing\" (the planar machine "
                           "has no track and no slew joint)")
    start = float(sections["motion"].get("slew_deg_start", 0.0))
    end = float(sections["motion"].get("slew_deg_end", start))
    task = sections["task"]
    sizes = {len(task[k]) for k in ("start", "end") if k in task}
    if 4 in sizes:
        if sizes != {4}:
            raise ProblemError(f"{where}[task] start and end must both have a slew angle (4 entries) or neither")
        if machine != "slewing":
            raise ProblemError(f"{where}[task] poses with a slew angle (4th entry) need [machine] model = "
                               "\"slewing\" (the planar machine has no slew joint)")
        start, end = float(task["start"][3]), float(task["end"][3])
        if max(abs(start), abs(end)) > 720:
            raise ProblemError(f"{where}[task] slew angle (4th entry) {start if abs(start) > 720 else end} is out of "
                               "range: expected [-720, 720] deg")
    track = sections["supports"].get("track")
    return {"machine": machine, "track": None if track is None else float(track),
            "slew": (math.radians(start), math.radians(end))}


def _uncertainty(section: dict) -> dict:
    """[uncertainty] with defaults: relative half-widths, the swing's in radians, and the seed."""
    if not section:
        return {}
    out = {k: float(section.get(k, 0.0)) for k in ("mass", "sling_length", "stiffness", "damping")}
    return {**out, "swing": math.radians(section.get("swing_deg", 0.0)), "seed": int(section.get("seed", 0))}


def _chart(chart: dict) -> dict:
    """[chart] in SI and radians: radii, heights [m], phi [rad], drop [m], duration [s], swing, slews [rad]
    (with defaults)."""
    if not chart:
        return {}
    return {"radii": tuple(float(v) for v in chart.get("radii", ())),
            "heights": tuple(float(v) for v in chart.get("heights", ())),
            "phi": math.radians(chart.get("phi_deg", 180.0)), "drop": float(chart.get("drop", 1.0)),
            "duration": float(chart.get("duration", 4.0)), "swing": math.radians(chart.get("swing_deg", 5.0)),
            "slews": tuple(math.radians(float(a)) for a in chart.get("slew_deg", (0.0,)))}


def _events(ev: dict, motion: dict, where: str) -> tuple:
    out = []
    if "sling_slack" in ev and "sling_slack_time" in ev:
        raise ProblemError(f"{where}[events] give sling_slack or sling_slack_time, not both")
    if "sling_slack_time" in ev:
        rise = motion["y_H_end"] - motion["y_H_start"]
        if rise <= 0:
            raise ProblemError(f"{where}[events] sling_slack_time needs a raising motion (y_H_end > y_H_start)")
        t = float(ev["sling_slack_time"])
        if t >= motion["duration"]:
            raise ProblemError(f"{where}[events] sling_slack_time = {t} must be shorter than the motion "
                               f"({motion['duration']} s)")
        y, _, _ = Quintic(motion["y_H_start"], motion["y_H_end"], float(motion["duration"])).values(np.array([t]))
        out.append(SlackSling(float(y[0] - motion["y_H_start"])))
    elif "sling_slack" in ev:
        out.append(SlackSling(float(ev["sling_slack"])))
    if ("mass_change_time" in ev) != ("mass_fraction" in ev):
        raise ProblemError(f"{where}[events] mass_change_time and mass_fraction go together")
    if "mass_change_time" in ev:
        out.append(MassChange(float(ev["mass_change_time"]), float(ev["mass_fraction"])))
    return tuple(out)


def load_problem(path: str | Path) -> Problem:
    """Read and validate a problem file (TOML)."""
    path = Path(path)
    try:
        text = path.read_text()
    except OSError as exc:
        raise ProblemError(f"cannot read problem file {path}: {exc.strerror}") from exc
    try:
        data = tomllib.loads(text)
    except tomllib.TOMLDecodeError as exc:
        raise ProblemError(f"{path}: not valid TOML: {exc}") from exc
    return problem_from_dict(data, source=str(path))
