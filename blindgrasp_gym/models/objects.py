"""Grasped objects: shapes, mass properties and the thesis presets.

An :class:`ObjectSpec` is data; :mod:`blindgrasp_gym.models.scene` turns it into a MuJoCo body.
Sizes are full side lengths / radii in metres, masses in kg, inertia in kg·m² about the centre of
mass in the object frame 𝒪. The centre of mass may be offset from the geometric centre
(``com_offset``, metres in 𝒪), which is how the thesis's "grasp offset from the centre of mass"
(§4.4.1) is expressed.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = ["ObjectSpec", "OBJECT_PRESETS", "object_spec", "SHAPES"]

SHAPES = ("box", "sphere", "cylinder")


@dataclass(frozen=True)
class ObjectSpec:
    """A rigid convex object (§3.1).

    shape      ``"box"`` (``size`` = (x, y, z) side lengths), ``"sphere"`` (``size`` = (radius,)),
               ``"cylinder"`` (``size`` = (radius, length), axis along 𝒪's z).
    mass       kg.
    inertia    principal moments (kg·m²) about the COM in 𝒪; ``None`` = uniform solid (or thin
               shell for ``hollow`` spheres) of ``mass``.
    com_offset COM position relative to the geometric centre, in 𝒪 (m).
    friction   Coulomb coefficient μ of the fingertip–object contact.
    hollow     spheres only: a thin shell, I = 2/3 m r².
    """

    shape: str = "box"
    size: tuple[float, ...] = (0.26, 0.26, 0.26)
    mass: float = 0.11
    inertia: tuple[float, float, float] | None = None
    com_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)
    friction: float = 0.9
    hollow: bool = False
    name: str = "custom"

    def __post_init__(self) -> None:
        if self.shape not in SHAPES:
            raise ValueError(f"object shape {self.shape!r} is unknown; use one of {list(SHAPES)}")
        n = {"box": 3, "sphere": 1, "cylinder": 2}[self.shape]
        if len(self.size) != n or not all(np.isfinite(s) and s > 0 for s in self.size):
            raise ValueError(f"object size for a {self.shape} must be {n} positive numbers, "
                             f"got {self.size!r}")
        if not (np.isfinite(self.mass) and self.mass > 0):
            raise ValueError(f"object mass must be a positive number of kg, got {self.mass!r}")
        if not (np.isfinite(self.friction) and self.friction > 0):
            raise ValueError(f"object friction must be positive, got {self.friction!r}")
        if self.hollow and self.shape != "sphere":
            raise ValueError("hollow=True is only defined for spheres")

    def principal_inertia(self) -> np.ndarray:
        """Principal moments about the COM (kg·m²)."""
        if self.inertia is not None:
            return np.asarray(self.inertia, dtype=float)
        m = self.mass
        if self.shape == "box":
            x, y, z = self.size
            return m / 12.0 * np.array([y * y + z * z, x * x + z * z, x * x + y * y])
        if self.shape == "sphere":
            r = self.size[0]
            k = 2.0 / 3.0 if self.hollow else 2.0 / 5.0
            return np.full(3, k * m * r * r)
        r, h = self.size
        ixx = m * (3 * r * r + h * h) / 12.0
        return np.array([ixx, ixx, 0.5 * m * r * r])

    def half_extent(self) -> np.ndarray:
        """Half extents of the axis-aligned bounding box in 𝒪 (m)."""
        if self.shape == "box":
            return 0.5 * np.asarray(self.size, dtype=float)
        if self.shape == "sphere":
            return np.full(3, self.size[0])
        r, h = self.size
        return np.array([r, r, 0.5 * h])


OBJECT_PRESETS: dict[str, ObjectSpec] = {
    # §6.5.1, table 6.1: 0.26 m cube, 0.11 kg, μ = 0.9 (inertia as listed in the table).
    "cube_026": ObjectSpec("box", (0.26, 0.26, 0.26), 0.11, (0.0058, 0.0214, 0.0214),
                           friction=0.9, name="cube_026"),
    # §4.6, table 4.3: 0.26 × 0.66 × 0.26 m box, 0.51 kg.
    "box_026x066x026": ObjectSpec("box", (0.26, 0.66, 0.26), 0.51, (0.0058, 0.0214, 0.0214),
                                  friction=0.9, name="box_026x066x026"),
    # §4.4.1, table 4.1: 2.0 × 0.34 × 0.34 m box (mass 0.1, 0.5 or 1.0 kg in the study).
    "box_200x034x034": ObjectSpec("box", (2.0, 0.34, 0.34), 0.5, (0.019, 0.343, 0.343),
                                  friction=0.9, name="box_200x034x034"),
    # §5.4.1, table 5.1: 2.0 × 0.33 × 0.33 m box, 0.05 kg, μ = 0.9.
    "box_200x033x033": ObjectSpec("box", (2.0, 0.33, 0.33), 0.05,
                                  (0.0009e-3, 0.0171e-3, 0.0171e-3), friction=0.9,
                                  name="box_200x033x033"),
    # §4.4.2 hardware objects at real scale: a 0.0375 m sphere and a 0.06 m cube.
    "sphere_00375": ObjectSpec("sphere", (0.0375 / 2,), 0.05, friction=0.9, name="sphere_00375"),
    "cube_006": ObjectSpec("box", (0.06, 0.06, 0.06), 0.05, friction=0.9, name="cube_006"),
    # §6.5.3 hardware: the true object of the safety-filter demonstrations, a sphere of radius
    # 0.0375 m and 0.09 kg.
    "sphere_0075": ObjectSpec("sphere", (0.0375,), 0.09, friction=0.9, name="sphere_0075"),
    # Generic shapes at Hand Model 1 scale for randomised tasks.
    "sphere_026": ObjectSpec("sphere", (0.13,), 0.11, friction=0.9, name="sphere_026"),
    "hollow_sphere_026": ObjectSpec("sphere", (0.13,), 0.11, friction=0.9, hollow=True,
                                    name="hollow_sphere_026"),
    "cylinder_026": ObjectSpec("cylinder", (0.13, 0.30), 0.11, friction=0.9,
                               name="cylinder_026"),
    # Allegro-scale shapes: 10× (Allegro10x) and real scale.
    "cube_034": ObjectSpec("box", (0.34, 0.34, 0.34), 0.05, friction=0.9, name="cube_034"),
    "sphere_034": ObjectSpec("sphere", (0.17,), 0.05, friction=0.9, name="sphere_034"),
    "cylinder_034": ObjectSpec("cylinder", (0.17, 0.5), 0.05, friction=0.9, name="cylinder_034"),
    "cube_0034": ObjectSpec("box", (0.034, 0.034, 0.034), 0.02, friction=0.9, name="cube_0034"),
    "sphere_0034": ObjectSpec("sphere", (0.017,), 0.02, friction=0.9, name="sphere_0034"),
    "cylinder_0034": ObjectSpec("cylinder", (0.017, 0.05), 0.02, friction=0.9,
                                name="cylinder_0034"),
}


def object_spec(obj: str | ObjectSpec | dict, scale: float = 1.0) -> ObjectSpec:
    """Resolve ``obj`` — a preset name, an :class:`ObjectSpec` or a dict of its fields.

    ``scale`` multiplies the size of a preset (used to fit a preset to a hand's scale); a dict or
    spec is taken as given.
    """
    if isinstance(obj, ObjectSpec):
        return obj
    if isinstance(obj, dict):
        unknown = set(obj) - set(ObjectSpec.__dataclass_fields__)
        if unknown:
            raise ValueError(f"unknown object field(s) {sorted(unknown)}; accepted: "
                             f"{sorted(ObjectSpec.__dataclass_fields__)}")
        fields = dict(obj)
        if "size" in fields:
            fields["size"] = tuple(float(s) for s in np.atleast_1d(fields["size"]))
        return ObjectSpec(**fields)
    if isinstance(obj, str):
        try:
            spec = OBJECT_PRESETS[obj]
        except KeyError:
            raise ValueError(f"unknown object preset {obj!r}; choose one of "
                             f"{sorted(OBJECT_PRESETS)} or pass a dict/ObjectSpec") from None
        if scale != 1.0:
            spec = replace(spec, size=tuple(s * scale for s in spec.size), inertia=None)
        return spec
    raise TypeError(f"object must be a preset name, a dict or an ObjectSpec, got "
                    f"{type(obj).__name__}")
