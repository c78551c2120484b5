"""Parameters of the slewing (3-D) machine: the paper's Table 1 plus the data it does not give.

``SlewingParams.paper()`` reads ``swingfree/data/paper_table1.toml`` (the planar
machine) and ``swingfree/data/slewing_machine.toml`` (track, slew axis, the upper
structure's mass and 3x3 inertia tensor, the links' out-of-plane inertias; the
file states each choice). The undercarriage is derived so that, at slew angle 0,
undercarriage and upper structure together are exactly the planar base body
(mass m1, centre C1, pitch inertia J1). Axes of every frame: x forward in the
boom plane, y up, z = x cross y (to the right). SI units, radians.
"""

from __future__ import annotations

import dataclasses
import tomllib
from dataclasses import dataclass, field
from importlib import resources

import numpy as np

from ..errors import ParameterError
from ..params import ExcavatorParams, check_numbers

_DATA = "slewing_machine.toml"

#: (section, key in the data file) -> field name
_KEYS = {
    ("supports", "track"): "track", ("slew", "slew_axis_x"): "slew_axis_x",
    ("slew", "rate_max"): "slew_rate_max", ("slew", "acc_max"): "slew_acc_max",
    ("upper", "m"): "m_up", ("upper", "x"): "x_up", ("upper", "y"): "y_up",
    **{("upper", k): f"up_{k}" for k in ("Ixx", "Iyy", "Izz", "Ixy", "Ixz", "Iyz")},
    ("undercarriage", "Ixx"): "uc_Ixx", ("undercarriage", "Iyy"): "uc_Iyy",
    **{("links", f"{b}_{a}"): f"{b}_{a}" for b in ("boom", "stick", "bucket") for a in ("Ixx", "Iyy")},
}
_POSITIVE = ("track", "slew_rate_max", "slew_acc_max", "m_up", "up_Ixx", "up_Iyy", "up_Izz", "uc_Ixx",
             "uc_Iyy", "boom_Ixx", "boom_Iyy", "stick_Ixx", "stick_Iyy", "bucket_Ixx", "bucket_Iyy")


def _check_tensor(name: str, tensor: np.ndarray) -> None:
    """A physical inertia tensor: symmetric positive definite with the triangle inequality of its eigenvalues."""
    ev = np.linalg.eigvalsh(tensor)
    if ev.min() <= 0.0 or 2.0 * ev.max() > ev.sum() * (1.0 + 1e-12):
        raise ParameterError(f"{name} inertia tensor {tensor.tolist()} kg m^2 is not physical: its principal "
                             f"moments {ev.round(3).tolist()} must be > 0 and each <= the sum of the other two")


@dataclass(frozen=True)
class SlewingParams:
    """The 3-D machine: the planar paper machine, its four tyres, slew joint and 3-D inertias."""

    planar: ExcavatorParams = field(metadata={"doc": "the planar machine (Table 1); k, b per axle [N/m, Ns/m]"})
    track: float = field(metadata={"doc": "left-right distance of the tyres of an axle [m]"})
    slew_axis_x: float = field(metadata={"doc": "x of the vertical slew axis in the base frame [m]"})
    slew_rate_max: float = field(metadata={"doc": "slew rate limit for planning [rad/s]"})
    slew_acc_max: float = field(metadata={"doc": "slew acceleration limit for planning [rad/s^2]"})
    m_up: float = field(metadata={"doc": "upper structure mass, part of m1 [kg]"})
    x_up: float = field(metadata={"doc": "upper structure mass centre x, base frame at slew 0 [m]"})
    y_up: float = field(metadata={"doc": "upper structure mass centre y, base frame [m]"})
    up_Ixx: float = field(metadata={"doc": "upper structure inertia about its centre, roll axis x [kg m^2]"})
    up_Iyy: float = field(metadata={"doc": "upper structure inertia, yaw axis y [kg m^2]"})
    up_Izz: float = field(metadata={"doc": "upper structure inertia, pitch axis z [kg m^2]"})
    up_Ixy: float = field(metadata={"doc": "upper structure product of inertia xy (tensor entry) [kg m^2]"})
    up_Ixz: float = field(metadata={"doc": "upper structure product of inertia xz [kg m^2]"})
    up_Iyz: float = field(metadata={"doc": "upper structure product of inertia yz [kg m^2]"})
    uc_Ixx: float = field(metadata={"doc": "undercarriage roll inertia about its centre [kg m^2]"})
    uc_Iyy: float = field(metadata={"doc": "undercarriage yaw inertia about its centre [kg m^2]"})
    boom_Ixx: float = field(metadata={"doc": "boom inertia about its own axis x [kg m^2]"})
    boom_Iyy: float = field(metadata={"doc": "boom inertia about the in-plane normal y [kg m^2]"})
    stick_Ixx: float = field(metadata={"doc": "stick inertia about its own axis x [kg m^2]"})
    stick_Iyy: float = field(metadata={"doc": "stick inertia about the in-plane normal y [kg m^2]"})
    bucket_Ixx: float = field(metadata={"doc": "bucket inertia about its axis x [kg m^2]"})
    bucket_Iyy: float = field(metadata={"doc": "bucket inertia about the in-plane normal y [kg m^2]"})

    def __post_init__(self) -> None:
        if not isinstance(self.planar, ExcavatorParams):
            raise ParameterError(f"parameter 'planar' must be an ExcavatorParams, got {type(self.planar).__name__}")
        check_numbers(self, dataclasses.fields(self)[1:], _POSITIVE)
        if self.m_up >= self.planar.m1:
            raise ParameterError(f"parameter 'm_up' ({self.doc('m_up')}) must be < m1 = {self.planar.m1} kg, "
                                 f"got {self.m_up}")
        if self.uc_inertia()[2, 2] <= 0.0:
            raise ParameterError(f"the upper structure (Izz {self.up_Izz}, centre ({self.x_up}, {self.y_up}) m) "
                                 f"leaves no pitch inertia to the undercarriage: J1 = {self.planar.J1} kg m^2 is "
                                 f"smaller than its share")
        _check_tensor("upper structure", self.up_inertia())
        _check_tensor("undercarriage", self.uc_inertia())
        if not self.planar.xA < self.slew_axis_x < self.planar.xB:
            raise ParameterError(f"parameter 'slew_axis_x' must lie between the axles ({self.planar.xA}, "
                                 f"{self.planar.xB}) m, got {self.slew_axis_x}")

    # ------------------------------------------------------------------ derived
    @property
    def m_uc(self) -> float:
        """Undercarriage mass m1 - m_up [kg]."""
        return self.planar.m1 - self.m_up

    def uc_centre(self) -> np.ndarray:
        """Undercarriage mass centre in the base frame, shape (3,) [m]: the base's common centre is C1."""
        return -(self.m_up / self.m_uc) * np.array([self.x_up, self.y_up, 0.0])

    def up_inertia(self) -> np.ndarray:
        """Upper structure inertia tensor about its centre, upper-structure axes, shape (3, 3) [kg m^2]."""
        return np.array([[self.up_Ixx, self.up_Ixy, self.up_Ixz],
                         [self.up_Ixy, self.up_Iyy, self.up_Iyz],
                         [self.up_Ixz, self.up_Iyz, self.up_Izz]])

    def uc_inertia(self) -> np.ndarray:
        """Undercarriage inertia about its centre, base axes, shape (3, 3); Izz makes the base's pitch inertia J1."""
        c_uc = self.uc_centre()
        share = self.up_Izz + self.m_up * (self.x_up**2 + self.y_up**2) + self.m_uc * (c_uc[0]**2 + c_uc[1]**2)
        return np.diag([self.uc_Ixx, self.uc_Iyy, self.planar.J1 - share])

    def link_inertia(self, body: str) -> np.ndarray:
        """Inertia tensor of ``body`` in ("boom", "stick", "bucket") about its centre, link axes, (3, 3)."""
        jz = {"boom": self.planar.J2, "stick": self.planar.J3, "bucket": self.planar.J4}[body]
        return np.diag([getattr(self, f"{body}_Ixx"), getattr(self, f"{body}_Iyy"), jz])

    def supports(self) -> dict:
        """Support name -> (x, y, z) in the base frame [m]: A rear, B front axle; L left (z < 0), R right."""
        p, h = self.planar, 0.5 * self.track
        return {"AL": (p.xA, p.yA, -h), "AR": (p.xA, p.yA, h), "BL": (p.xB, p.yB, -h), "BR": (p.xB, p.yB, h)}

    # ------------------------------------------------------------------ construction
    @classmethod
    def doc(cls, name: str) -> str:
        """One-line description with unit of field ``name``."""
        return {f.name: f.metadata["doc"] for f in dataclasses.fields(cls)}[name]

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """All field names except ``planar``, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))[1:]

    @classmethod
    def paper(cls, planar: ExcavatorParams | None = None, **overrides: float) -> "SlewingParams":
        """The paper's machine made 3-D (``slewing_machine.toml``), fields replaced by ``overrides`` (SI, rad)."""
        data = tomllib.loads(resources.files("swingfree.data").joinpath(_DATA).read_text())
        values = {}
        for (section, key), name in _KEYS.items():
            try:
                values[name] = data[section][key]
            except KeyError as exc:
                raise ParameterError(f"{_DATA}: missing [{section}] {key}") from exc
        unknown = sorted(set(overrides) - set(cls.names()))
        if unknown:
            raise ParameterError(f"unknown parameter(s) {unknown}; allowed: {list(cls.names())}")
        values.update(overrides)
        return cls(planar=planar if planar is not None else ExcavatorParams.paper(), **values)

    def replace(self, **changes) -> "SlewingParams":
        """A copy with some fields changed (validated again); ``planar`` may be among them."""
        unknown = sorted(set(changes) - {"planar", *self.names()})
        if unknown:
            raise ParameterError(f"unknown parameter(s) {unknown}; allowed: {['planar', *self.names()]}")
        return dataclasses.replace(self, **changes)
