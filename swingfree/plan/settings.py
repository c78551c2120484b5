"""Settings of the planners: limits, transcription, weights, verification and solver options.

Every settings object is a frozen dataclass with its units on each field; a
bad value is rejected when the object is made, with the field named and the
allowed values listed (as acados' option setters do). ``PlannerSettings``
composes them and is hashable, so a planner is built once per settings.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

from ..errors import SwingfreeError
from ..hydraulics import Hydraulics

#: IPOPT's linear solvers; CasADi bundles MUMPS (and SPRAL), the HSL ones need a licence
LINEAR_SOLVERS = ("mumps", "spral", "ma27", "ma57", "ma77", "ma86", "ma97", "pardiso", "pardisomkl")
#: IPOPT's barrier-parameter updates
MU_STRATEGIES = ("monotone", "adaptive")
#: NLP solvers of CasADi that the planner supports
SOLVERS = ("ipopt",)
#: collocation schemes of ``casadi.collocation_points``
SCHEMES = ("radau", "legendre")


def _require(ok: bool, owner: str, name: str, value, allowed: str) -> None:
    if not ok:
        raise SwingfreeError(f"{owner}.{name} = {value!r}: expected {allowed}")


def _positive(owner: str, obj, names) -> None:
    for name in names:
        value = getattr(obj, name)
        _require(isinstance(value, (int, float)) and not isinstance(value, bool) and math.isfinite(value)
                 and value > 0, owner, name, value, "a finite number > 0")


@dataclass(frozen=True)
class Limits:
    """Motion limits shared by every planner; defaults suit the paper's 25-t machine."""

    task_speed: float = 2.0              #: |x_H_d|, |y_H_d| [m/s]
    task_accel: float = 3.0              #: |x_H_dd|, |y_H_dd| [m/s^2]
    task_jerk: float = 5.0               #: |x_H_ddd|, |y_H_ddd| [m/s^3]
    phi_speed: float = 0.3               #: |phi_d| [rad/s]
    phi_accel: float = 0.5               #: |phi_dd| [rad/s^2]
    phi_jerk: float = 1.0                #: |phi_ddd| [rad/s^3]
    joint_speed: float = 0.8             #: |theta2..4_d| [rad/s]
    joint_accel: float = 1.0             #: |theta2..4_dd| [rad/s^2] (TOPP-RA; the OCP limits the task jerk instead)
    torque: tuple = (1.5e6, 6.0e5, 2.0e5)  #: |tau2|, |tau3|, |tau4| [N m]
    reach_margin: float = 0.05           #: keep |EG| this far inside the boom+stick annulus [m]
    #: the machine's cylinders and supply (a ``hydraulics.Hydraulics``); given, the cylinder rows (forces within
    #: relief, cylinder speeds, pump flow, pump power) replace the torque limits; None: ``torque`` limits
    hydraulics: Hydraulics | None = None

    def __post_init__(self):
        _positive("Limits", self, ("task_speed", "task_accel", "task_jerk", "phi_speed", "phi_accel", "phi_jerk",
                                   "joint_speed", "joint_accel"))
        try:
            torque = tuple(float(t) for t in self.torque)
        except (TypeError, ValueError):
            torque = ()
        _require(len(torque) == 3 and all(math.isfinite(t) and t > 0 for t in torque), "Limits", "torque",
                 self.torque, "three finite torques > 0 [N m] for tau2, tau3, tau4")
        object.__setattr__(self, "torque", torque)
        _require(isinstance(self.reach_margin, (int, float)) and 0 <= self.reach_margin < 1, "Limits",
                 "reach_margin", self.reach_margin, "a margin in [0, 1) m")
        _require(self.hydraulics is None or isinstance(self.hydraulics, Hydraulics), "Limits", "hydraulics",
                 self.hydraulics, "None or a swingfree.hydraulics.Hydraulics")


@dataclass(frozen=True)
class DirectCollocation:
    """How the continuous problem is transcribed."""

    N: int = 60               #: number of intervals
    degree: int = 3           #: collocation polynomial degree (>= 3 keeps the task states exactly cubic)
    scheme: str = "radau"     #: "radau" or "legendre"
    smoothing: float = 100.0  #: smooth-max width of the body moments in the stability rows [N m]

    def __post_init__(self):
        _require(isinstance(self.N, int) and not isinstance(self.N, bool) and 2 <= self.N <= 2000,
                 "DirectCollocation", "N", self.N, "a whole number of intervals in [2, 2000]")
        _require(isinstance(self.degree, int) and not isinstance(self.degree, bool) and 3 <= self.degree <= 9,
                 "DirectCollocation", "degree", self.degree, "a whole number in [3, 9]")
        _require(self.scheme in SCHEMES, "DirectCollocation", "scheme", self.scheme, f"one of {list(SCHEMES)}")
        _positive("DirectCollocation", self, ("smoothing",))


@dataclass(frozen=True)
class Weights:
    """Weights of the objective (they are NLP parameters: changing them never rebuilds)."""

    stability: float = 100.0  #: weight of -z, z the floor of u_s^dyn
    swing: float = 1.0        #: weight of the mean squared swing [1/rad^2]
    jerk: float = 1e-2        #: weight of the mean squared normalised jerk
    time: float = 1.0         #: weight of t_f [1/s] when the duration is free

    def __post_init__(self):
        _positive("Weights", self, ("stability", "swing", "jerk", "time"))


@dataclass(frozen=True)
class Verification:
    """How a plan is checked by re-simulation on the full unilateral model."""

    us_tol: float = 0.005  #: allowed |predicted - re-simulated| min u_s, and the slack below the floor u_min
    rest: float = 3.0      #: time simulated after t_f [s]

    def __post_init__(self):
        _positive("Verification", self, ("us_tol", "rest"))


@dataclass(frozen=True)
class SolverOptions:
    """The NLP solver and its options; ``extra`` passes any other IPOPT option through."""

    solver: str = "ipopt"           #: NLP solver plugin of CasADi (only IPOPT is supported)
    linear_solver: str = "mumps"    #: IPOPT's linear solver (CasADi bundles "mumps")
    compiled: bool | None = None    #: compile the NLP derivatives to C (cached on disk); None: if a compiler exists
    max_iter: int = 400             #: iteration limit
    max_cpu_time: float = 60.0      #: time limit [s]
    tol: float = 1e-5               #: scaled optimality tolerance (at 1e-4 IPOPT stopped before the swing was minimal)
    constr_viol_tol: float = 1e-6   #: tolerance of the constraint violation (scaled variables)
    mu_strategy: str = "monotone"   #: barrier update ("monotone" took 48 iterations on Fig. 5b, "adaptive" 69)
    mu_init: float = 0.01           #: initial barrier parameter
    print_level: int = 0            #: IPOPT print level, 0 to 12
    extra: tuple = ()               #: further IPOPT options, (name, value) pairs or a dict: {"acceptable_tol": 1e-3}

    def __post_init__(self):
        owner = "SolverOptions"
        _require(self.solver in SOLVERS, owner, "solver", self.solver, f"one of {list(SOLVERS)}")
        _require(self.linear_solver in LINEAR_SOLVERS, owner, "linear_solver", self.linear_solver,
                 f"one of {list(LINEAR_SOLVERS)}")
        _require(self.mu_strategy in MU_STRATEGIES, owner, "mu_strategy", self.mu_strategy,
                 f"one of {list(MU_STRATEGIES)}")
        _require(self.compiled in (None, True, False), owner, "compiled", self.compiled, "None, True or False")
        _require(isinstance(self.max_iter, int) and not isinstance(self.max_iter, bool) and self.max_iter >= 1,
                 owner, "max_iter", self.max_iter, "a whole number >= 1")
        _require(isinstance(self.print_level, int) and 0 <= self.print_level <= 12, owner, "print_level",
                 self.print_level, "a whole number in [0, 12]")
        _positive(owner, self, ("max_cpu_time", "tol", "constr_viol_tol", "mu_init"))
        extra = dict(self.extra) if isinstance(self.extra, dict) else dict(tuple(p) for p in self.extra)
        for name in extra:
            _require(isinstance(name, str) and not name.startswith("ipopt."), owner, "extra", name,
                     "IPOPT option names without the 'ipopt.' prefix")
        object.__setattr__(self, "extra", tuple(sorted(extra.items())))

    def ipopt_options(self) -> dict:
        """The options given to ``casadi.nlpsol``: ours, then ``extra`` (which wins)."""
        ours = {
            "print_level": self.print_level, "sb": "yes", "max_iter": self.max_iter, "tol": self.tol,
            "constr_viol_tol": self.constr_viol_tol, "acceptable_tol": 1e-4, "acceptable_iter": 5,
            "linear_solver": self.linear_solver, "mu_strategy": self.mu_strategy, "mu_init": self.mu_init,
            "max_cpu_time": self.max_cpu_time,
        }
        return {f"ipopt.{k}": v for k, v in {**ours, **dict(self.extra)}.items()}


def _sling_errors(value, name: str = "robust_sling") -> tuple:
    """``value`` as a tuple of distinct non-zero relative errors > -0.9, or an error naming the field."""
    try:
        errors = tuple(float(e) for e in value)
    except (TypeError, ValueError):
        errors = None
    if errors is None or any(not e > -0.9 or e == 0.0 or not math.isfinite(e) for e in errors) \
            or len(set(errors)) != len(errors):
        raise SwingfreeError(f"PlannerSettings.{name} must hold distinct non-zero relative errors > -0.9; "
                             f"got {value!r}")
    return errors


@dataclass(frozen=True)
class PlannerSettings:
    """Everything the optimal-control planner is built from (hashable: one planner per settings)."""

    transcription: DirectCollocation = field(default_factory=DirectCollocation)  #: grid and scheme
    weights: Weights = field(default_factory=Weights)                            #: objective weights
    verification: Verification = field(default_factory=Verification)             #: re-simulation checks
    solver: SolverOptions = field(default_factory=SolverOptions)                 #: NLP solver and its options
    limits: Limits = field(default_factory=Limits)                               #: motion limits
    robust_sling: tuple = ()  #: relative sling-length errors the plan must also bring to rest, e.g. (-0.2, 0.2)
    scene_slots: int = 0      #: convex scene pieces the clearance rows have room for (0: no clearance rows)
    refine: int = 1           #: re-solves on a 1.5x finer grid after a resimulation_mismatch, warm-started
    robust_mass: tuple = ()   #: relative payload-mass errors the plan must also hold (floor, supports, rest)

    def __post_init__(self):
        for name, kind in (("transcription", DirectCollocation), ("weights", Weights),
                           ("verification", Verification), ("solver", SolverOptions), ("limits", Limits)):
            _require(isinstance(getattr(self, name), kind), "PlannerSettings", name, getattr(self, name),
                     f"a {kind.__name__}")
        object.__setattr__(self, "robust_sling", _sling_errors(self.robust_sling))
        for name, hi in (("scene_slots", 32), ("refine", 5)):
            value = getattr(self, name)
            _require(isinstance(value, int) and not isinstance(value, bool) and 0 <= value <= hi, "PlannerSettings",
                     name, value, f"a whole number in [0, {hi}]")
        object.__setattr__(self, "robust_mass", _sling_errors(self.robust_mass, "robust_mass"))
