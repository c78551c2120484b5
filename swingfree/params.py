"""Physical parameters of the excavator (Table 1 of the seed paper).

Everything inside is SI with angles in radians; the data file
``swingfree/data/paper_table1.toml`` holds the paper's values with the one
angle (delta) in degrees, converted here at the boundary.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from importlib import resources

from .errors import ParameterError

_TABLE1 = "paper_table1.toml"

#: Fields that must be strictly positive (masses, inertias, link lengths, g).
def check_numbers(params, fields, positive) -> None:
    """Every field of ``fields`` of the parameter dataclass ``params`` a finite number, those named in
    ``positive`` > 0; else ParameterError naming the parameter and its doc."""
    for f in fields:
        value = getattr(params, f.name)
        if not isinstance(value, (int, float)) or isinstance(value, bool) or not math.isfinite(value):
            raise ParameterError(f"parameter {f.name!r} ({f.metadata['doc']}) must be a finite number, "
                                 f"got {value!r}")
    for name in positive:
        if getattr(params, name) <= 0.0:
            raise ParameterError(f"parameter {name!r} ({params.doc(name)}) must be > 0, got {getattr(params, name)!r}")


_POSITIVE = (
    "m1", "J1", "m2", "J2", "L2x", "m3", "J3", "L3x", "m4", "J4", "L4x",
    "L5x", "m5", "L6x", "k", "g",
)


@dataclass(frozen=True)
class ExcavatorParams:
    """Inertia, geometry and support data of the planar 6-DOF excavator model.

    Names follow Table 1 and Figure 2 of the paper. Local coordinates are
    expressed in the frame of the body they belong to; the base frame has its
    origin at the base mass centre C1.
    """

    m1: float = field(metadata={"doc": "base body mass [kg]"})
    J1: float = field(metadata={"doc": "base body inertia about C1 [kg m^2]"})
    L1x: float = field(metadata={"doc": "boom pivot E, x in base frame [m]"})
    L1y: float = field(metadata={"doc": "boom pivot E, y in base frame [m]"})
    xB: float = field(metadata={"doc": "front support (tipping point) B, x in base frame [m]"})
    yB: float = field(metadata={"doc": "front support B, y in base frame [m]"})
    xA: float = field(metadata={"doc": "rear support A, x in base frame [m]"})
    yA: float = field(metadata={"doc": "rear support A, y in base frame [m]"})
    m2: float = field(metadata={"doc": "boom mass [kg]"})
    J2: float = field(metadata={"doc": "boom inertia about its mass centre [kg m^2]"})
    L2x: float = field(metadata={"doc": "boom length E->F [m]"})
    LC2x: float = field(metadata={"doc": "boom mass centre, x in boom frame [m]"})
    LC2y: float = field(metadata={"doc": "boom mass centre, y in boom frame [m]"})
    m3: float = field(metadata={"doc": "stick mass [kg]"})
    J3: float = field(metadata={"doc": "stick inertia about its mass centre [kg m^2]"})
    L3x: float = field(metadata={"doc": "stick length F->G [m]"})
    LC3x: float = field(metadata={"doc": "stick mass centre, x in stick frame [m]"})
    LC3y: float = field(metadata={"doc": "stick mass centre, y in stick frame [m]"})
    m4: float = field(metadata={"doc": "bucket mass [kg]"})
    J4: float = field(metadata={"doc": "bucket inertia about its mass centre [kg m^2]"})
    L4x: float = field(metadata={"doc": "bucket length G->H (cutting edge) [m]"})
    L5x: float = field(metadata={"doc": "lifting point distance G->P [m]"})
    LC4x: float = field(metadata={"doc": "bucket mass centre, x in bucket frame [m]"})
    LC4y: float = field(metadata={"doc": "bucket mass centre, y in bucket frame [m]"})
    delta: float = field(metadata={"doc": "angle of G->P from the bucket axis G->H [rad]"})
    m5: float = field(metadata={"doc": "payload (point) mass [kg]"})
    L6x: float = field(metadata={"doc": "sling length P->R [m]"})
    k: float = field(metadata={"doc": "support stiffness, each of A and B [N/m]"})
    b: float = field(metadata={"doc": "support damping, each of A and B [Ns/m]"})
    g: float = field(default=9.81, metadata={"doc": "gravitational acceleration [m/s^2]"})

    def __post_init__(self) -> None:
        check_numbers(self, dataclasses.fields(self), _POSITIVE)
        if self.b < 0.0:
            raise ParameterError(f"parameter 'b' ({self.doc('b')}) must be >= 0, got {self.b!r}")
        if not self.xA < self.xB:
            raise ParameterError(f"support A must lie behind the tipping point B (xA < xB), "
                                 f"got xA={self.xA}, xB={self.xB}")

    @classmethod
    def doc(cls, name: str) -> str:
        """One-line description with unit of field ``name``."""
        return {f.name: f.metadata["doc"] for f in dataclasses.fields(cls)}[name]

    @classmethod
    def names(cls) -> tuple[str, ...]:
        """All field names, in declaration order."""
        return tuple(f.name for f in dataclasses.fields(cls))

    @classmethod
    def paper(cls, **overrides: float) -> "ExcavatorParams":
        """Table 1 of the paper, with any field replaced by ``overrides`` (SI, rad)."""
        text = resources.files("swingfree.data").joinpath(_TABLE1).read_text()
        values: dict[str, float] = {}
        for section in tomllib.loads(text).values():
            values.update(section)
        values["delta"] = math.radians(values.pop("delta_deg"))
        unknown = sorted(set(overrides) - set(cls.names()))
        if unknown:
            raise ParameterError(f"unknown parameter(s) {unknown}; allowed: {list(cls.names())}")
        values.update(overrides)
        return cls(**values)

    def replace(self, **changes: float) -> "ExcavatorParams":
        """A copy with some fields changed (validated again)."""
        unknown = sorted(set(changes) - set(self.names()))
        if unknown:
            raise ParameterError(f"unknown parameter(s) {unknown}; allowed: {list(self.names())}")
        return dataclasses.replace(self, **changes)
