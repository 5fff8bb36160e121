"""Hand descriptions from the thesis parameter tables (§3.3, tables 3.1–3.3).

A hand is data: fingers made of segments, each segment a set of revolute joints at its proximal
end followed by a rigid link along the segment's local +z axis. The MuJoCo model is built from
this data in :mod:`blindgrasp_gym.models.scene`; nothing here touches MuJoCo.

Frames. The palm frame 𝒫 is the MuJoCo world frame. Each finger has a base frame given by a
position and a rotation matrix in 𝒫. The fingertip frame ℱ_i sits at the centre of the
hemispherical fingertip with +z along the distal link (outward), so the fingertip surface is the
hemisphere z ≥ 0 of ℱ_i, as in the parameterisation of §6.5.1.

Units: metres, kilograms, kg·m², radians, N·m.
"""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np

__all__ = [
    "JointSpec",
    "SegmentSpec",
    "FingerSpec",
    "HandSpec",
    "HAND_NAMES",
    "hand_spec",
    "hand_model_1",
    "allegro",
    "allegro_10x",
]


@dataclass(frozen=True)
class JointSpec:
    """A revolute joint: ``axis`` in the segment frame, ``range`` = (q_min, q_max) in rad."""

    name: str
    axis: tuple[float, float, float]
    range: tuple[float, float]


@dataclass(frozen=True)
class SegmentSpec:
    """Joints at the proximal end, then a rigid link to the next segment's origin.

    ``offset`` is the vector (m) from this segment's origin to the next one's, in this segment's
    frame; the next segment keeps this segment's orientation. ``inertia`` is the principal
    inertia (I_⊥, I_⊥, I_∥) in kg·m² about the link centre with ∥ along ``offset``; when ``None``
    the solid-box inertia of ``width × width × length`` is used.
    """

    joints: tuple[JointSpec, ...]
    offset: tuple[float, float, float]
    width: float
    mass: float
    inertia: tuple[float, float, float] | None = None

    @property
    def length(self) -> float:
        return float(np.linalg.norm(self.offset))

    def principal_inertia(self) -> np.ndarray:
        if self.inertia is not None:
            return np.asarray(self.inertia, dtype=float)
        w, h = self.width, self.length
        m = self.mass
        return np.array([m * (w * w + h * h) / 12, m * (w * w + h * h) / 12, m * 2 * w * w / 12])


@dataclass(frozen=True)
class FingerSpec:
    """One finger: base pose in 𝒫, segments from palm to tip, hemispherical tip of ``tip_radius``."""

    name: str
    base_pos: tuple[float, float, float]
    base_rot: tuple[tuple[float, float, float], ...]  # 3×3 rotation, columns = base axes in 𝒫
    segments: tuple[SegmentSpec, ...]
    tip_radius: float
    grasping: bool = True

    @property
    def joints(self) -> tuple[JointSpec, ...]:
        return tuple(j for s in self.segments for j in s.joints)


@dataclass(frozen=True)
class HandSpec:
    """A fully actuated hand (§3.1). ``torque_limit`` is |u_j| ≤ limit in N·m for every joint."""

    name: str
    fingers: tuple[FingerSpec, ...]
    torque_limit: float
    palm_half_size: tuple[float, float, float]
    palm_pos: tuple[float, float, float]
    # Direction of gravity in the palm frame (unit vector); the thesis holds w_e = (0, 0, -m g).
    gravity_dir: tuple[float, float, float] = (0.0, 0.0, -1.0)
    # Initial-grasp geometry (used by the environment's reset): the object's nominal centre in 𝒫,
    # one approach direction per grasping finger (from the object centre towards the finger's
    # contact), the palm axis the object's longest side is laid along, and the order of the
    # grasping fingers that defines the virtual frame (4.11).
    grasp_center: tuple[float, float, float] = (0.0, 0.0, 0.0)
    approach: tuple[tuple[float, float, float], ...] = ()
    long_axis: tuple[float, float, float] = (1.0, 0.0, 0.0)
    cylinder_axis: tuple[float, float, float] = (0.0, 0.0, 1.0)
    frame_order: tuple[int, int, int] = (0, 1, 2)
    length_scale: float = 1.0   # characteristic length relative to Hand Model 1 / Allegro10x
    squeeze_gain: float = 10.0  # k_f of (4.21) used by the reset's holding controller (N/m)
    joint_armature: float = 0.0  # reflected rotor inertia per joint (kg·m²), MuJoCo armature
    default_object: str = "cube_026"
    random_objects: tuple[str, ...] = ()
    notes: str = ""

    @property
    def grasping_fingers(self) -> tuple[FingerSpec, ...]:
        return tuple(f for f in self.fingers if f.grasping)

    @property
    def joint_names(self) -> list[str]:
        return [j.name for f in self.fingers for j in f.joints]

    @property
    def n_joints(self) -> int:
        return len(self.joint_names)

    @property
    def q_min(self) -> np.ndarray:
        return np.array([j.range[0] for f in self.fingers for j in f.joints])

    @property
    def q_max(self) -> np.ndarray:
        return np.array([j.range[1] for f in self.fingers for j in f.joints])

    def scaled_links(self, length_scale: np.ndarray, mass_scale: np.ndarray) -> HandSpec:
        """A copy with every segment's length and mass multiplied (one factor per segment, in order).

        Used to build the *nominal* model the controllers see (docs/design.md, 'Nominal model').
        """
        it_l = iter(np.asarray(length_scale, dtype=float).ravel())
        it_m = iter(np.asarray(mass_scale, dtype=float).ravel())
        fingers = []
        for f in self.fingers:
            segs = []
            for s in f.segments:
                kl, km = next(it_l), next(it_m)
                inertia = None if s.inertia is None else tuple(km * kl * kl * np.asarray(s.inertia))
                segs.append(replace(s, offset=tuple(kl * np.asarray(s.offset)), mass=s.mass * km,
                                    inertia=inertia))
            fingers.append(replace(f, segments=tuple(segs)))
        return replace(self, fingers=tuple(fingers))

    @property
    def n_segments(self) -> int:
        return sum(len(f.segments) for f in self.fingers)


def _rot_columns(x, y, z) -> tuple[tuple[float, float, float], ...]:
    R = np.column_stack([x, y, z]).astype(float)
    # Rows of the stored tuple are rows of R.
    return tuple(tuple(float(v) for v in row) for row in R)


def _rot_rpy(roll: float, pitch: float, yaw: float) -> np.ndarray:
    """URDF convention: R = Rz(yaw) Ry(pitch) Rx(roll)."""
    cr, sr, cp, sp, cy, sy = (np.cos(roll), np.sin(roll), np.cos(pitch), np.sin(pitch),
                              np.cos(yaw), np.sin(yaw))
    Rx = np.array([[1, 0, 0], [0, cr, -sr], [0, sr, cr]])
    Ry = np.array([[cp, 0, sp], [0, 1, 0], [-sp, 0, cp]])
    Rz = np.array([[cy, -sy, 0], [sy, cy, 0], [0, 0, 1]])
    return Rz @ Ry @ Rx


# ---------------------------------------------------------------------------------------------
# Hand Model 1 (table 3.1, §4.6, §6.5.1)
# ---------------------------------------------------------------------------------------------

def hand_model_1() -> HandSpec:
    """Hand Model 1: three identical fingers of 3 joints (two at the base, one between the links).

    Table 3.1: links 0.05 × 0.05 × 0.3 m, 0.25 kg, inertia diag(0.0019, 0.0001, 0.0019) kg·m²
    (the thesis lists the link's long axis second; here the long axis is local z, so the same
    values are stored as (0.0019, 0.0019, 0.0001)); hemispherical fingertips r = 0.06 m.
    Joint limits of §6.5.1: q_min = (0, −π/3, 0), q_max = (3π/4, π/3, 3π/4).

    Layout (not given in the thesis, chosen here): finger bases on a circle of radius 0.32 m in
    the palm plane z = 0 at azimuths 0°, 120°, 240°. At q = 0 a finger lies flat in the palm
    pointing outward; joint 1 flexes it up towards +z, joint 2 abducts it sideways, joint 3 flexes
    the distal link inward.
    """
    r_base = 0.32
    link_inertia = (0.0019, 0.0019, 0.0001)
    fingers = []
    for i, az in enumerate(np.deg2rad([0.0, 120.0, 240.0])):
        e_r = np.array([np.cos(az), np.sin(az), 0.0])
        up = np.array([0.0, 0.0, 1.0])
        rot = _rot_columns(up, np.cross(e_r, up), e_r)
        segs = (
            SegmentSpec(
                joints=(
                    JointSpec(f"f{i}_j0", (0.0, 1.0, 0.0), (0.0, 3 * np.pi / 4)),
                    JointSpec(f"f{i}_j1", (1.0, 0.0, 0.0), (-np.pi / 3, np.pi / 3)),
                ),
                offset=(0.0, 0.0, 0.3), width=0.05, mass=0.25, inertia=link_inertia,
            ),
            SegmentSpec(
                joints=(JointSpec(f"f{i}_j2", (0.0, 1.0, 0.0), (0.0, 3 * np.pi / 4)),),
                offset=(0.0, 0.0, 0.3), width=0.05, mass=0.25, inertia=link_inertia,
            ),
        )
        fingers.append(FingerSpec(f"f{i}", tuple(r_base * e_r), rot, segs, tip_radius=0.06))
    return HandSpec(
        name="HandModel1",
        fingers=tuple(fingers),
        torque_limit=10.0,
        palm_half_size=(0.36, 0.36, 0.02),
        palm_pos=(0.0, 0.0, -0.02),
        grasp_center=(0.0, 0.0, 0.41),
        approach=tuple((float(np.cos(a)), float(np.sin(a)), 0.0)
                       for a in np.deg2rad([0.0, 120.0, 240.0])),
        long_axis=(1.0, 0.0, 0.0),
        frame_order=(0, 2, 1),
        default_object="cube_026",
        random_objects=("cube_026", "sphere_026", "hollow_sphere_026", "cylinder_026",
                        "box_026x066x026"),
        notes="Table 3.1; torque limit 10 N·m is this package's choice (the thesis gives none).",
    )


# ---------------------------------------------------------------------------------------------
# Allegro Hand (table 3.3; layout and joint ranges from the public URDF, docs/can_protocol.md)
# ---------------------------------------------------------------------------------------------

_FINGER_RANGES = ((-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618))
_THUMB_RANGES = ((0.263, 1.396), (-0.105, 1.163), (-0.189, 1.644), (-0.162, 1.719))


def _allegro(scale: float, *, name: str, torque_limit: float, tip_radius: float,
             finger_links, finger_masses, thumb_links, thumb_masses, width: float,
             base_mass: float, fingers_used: tuple[str, ...]) -> HandSpec:
    """Allegro layout (docs/can_protocol.md, 'Joints and kinematics') scaled by ``scale``, link
    lengths and masses from tables 3.2/3.3. Fingers point along +z of 𝒫 at q = 0 and flex
    towards +x (the palm side); the thumb base sits below the palm and opposes the fingers."""
    s = scale
    bases = {
        "index": ((0.0, 0.0435, -0.001542), -0.0873),
        "middle": ((0.0, 0.0, 0.0007), 0.0),
        "ring": ((0.0, -0.0435, -0.001542), 0.0873),
    }
    fingers = []
    for fname in ("index", "middle", "ring"):
        if fname not in fingers_used:
            continue
        pos, roll = bases[fname]
        j = [JointSpec(f"{fname}_j{k}", ax, _FINGER_RANGES[k]) for k, ax in
             enumerate([(0, 0, 1), (0, 1, 0), (0, 1, 0), (0, 1, 0)])]
        segs = (
            SegmentSpec((j[0],), (0.0, 0.0, 0.0164 * s), width, base_mass),
            SegmentSpec((j[1],), (0.0, 0.0, finger_links[0]), width, finger_masses[0]),
            SegmentSpec((j[2],), (0.0, 0.0, finger_links[1]), width, finger_masses[1]),
            SegmentSpec((j[3],), (0.0, 0.0, finger_links[2]), width, finger_masses[2]),
        )
        R = _rot_rpy(roll, 0.0, 0.0)
        fingers.append(FingerSpec(fname, tuple(s * np.asarray(pos)), _rot_columns(*R.T), segs,
                                  tip_radius=tip_radius))
    # Thumb (docs/can_protocol.md, 'Joints and kinematics'): j12 at the given pose about -x,
    # then the offset (-0.027, 0.005, 0.0399) to j13 (about z), 0.0177 to j14, then the two
    # phalanges (about y).
    off = np.array([-0.027, 0.005, 0.0399])
    off = off / np.linalg.norm(off) * thumb_links[0]
    tj = [JointSpec(f"thumb_j{k}", ax, _THUMB_RANGES[k]) for k, ax in
          enumerate([(-1, 0, 0), (0, 0, 1), (0, 1, 0), (0, 1, 0)])]
    tsegs = (
        SegmentSpec((tj[0],), tuple(off), width, thumb_masses[0]),
        SegmentSpec((tj[1],), (0.0, 0.0, 0.0177 * s), width, base_mass),
        SegmentSpec((tj[2],), (0.0, 0.0, thumb_links[1]), width, thumb_masses[1]),
        SegmentSpec((tj[3],), (0.0, 0.0, thumb_links[2]), width, thumb_masses[2]),
    )
    R12 = _rot_rpy(0.0, -1.658, -1.571)
    thumb_pos = s * np.array([-0.0182, 0.019333, -0.045987])
    fingers.append(FingerSpec("thumb", tuple(thumb_pos), _rot_columns(*R12.T), tsegs,
                              tip_radius=tip_radius))
    return HandSpec(
        name=name,
        fingers=tuple(fingers),
        torque_limit=torque_limit,
        palm_half_size=(0.0125 * s, 0.0475 * s, 0.0475 * s),
        palm_pos=(-0.0145 * s, 0.0, -0.0475 * s),
        grasp_center=(0.05 * s, 0.025 * s, 0.025 * s),
        approach=((0.0, 0.7, 1.0), (0.0, -0.7, 1.0), (0.0, 0.0, -1.0)),
        long_axis=(0.0, 1.0, 0.0),
        cylinder_axis=(0.0, 1.0, 0.0),
        frame_order=(0, 1, 2),
        length_scale=s / 10.0,
    )


# Reflected rotor inertia per Allegro joint (kg·m²). The thesis and the public sources give no
# value. Each joint is a DC motor behind a gear train, so the joint inertia is the links' (1e-6 to
# 1e-5 kg·m² at this scale) plus J_rotor·N²; 3e-3 kg·m² is, e.g., a 1e-7 kg·m² rotor behind a
# ~170:1 gear. It is an assumption, chosen as the smallest round value at which the §6.5.3
# hardware gains — stable on the real hand at T_s = 3 ms — are stable in simulation too (with
# the bare links, ω_n T_s ≈ 2 and every controller loses the grasp within 0.05 s). Override with
# the env's ``joint_armature`` (0: bare links).
ALLEGRO_JOINT_ARMATURE = 3e-3


def allegro() -> HandSpec:
    """Allegro Hand at real scale (table 3.3): 4 fingers × 4 joints, grasp with index, middle,
    thumb; fingertip r = 0.01 m; joint torque limit 0.70 N·m (§3.3.2); joint armature
    :data:`ALLEGRO_JOINT_ARMATURE` (an assumption, see there)."""
    spec = _allegro(
        1.0, name="Allegro", torque_limit=0.70, tip_radius=0.01,
        finger_links=(0.054, 0.0384, 0.0250), finger_masses=(0.0444, 0.0325, 0.0619),
        thumb_links=(0.0554, 0.0514, 0.040), thumb_masses=(0.0176, 0.0499, 0.0556),
        width=0.0196, base_mass=0.0119, fingers_used=("index", "middle", "ring"),
    )
    fingers = tuple(replace(f, grasping=(f.name != "ring")) for f in spec.fingers)
    return replace(spec, fingers=fingers, default_object="cube_0034", squeeze_gain=60.0,
                   joint_armature=ALLEGRO_JOINT_ARMATURE,
                   random_objects=("cube_0034", "sphere_0034", "cylinder_0034"))


def allegro_10x() -> HandSpec:
    """The 10× Allegro of table 3.2: index, middle and thumb × 4 joints = 12, fingertip r = 0.1 m.

    The torque limit 70 N·m is the real hand's 0.70 N·m scaled by force × length = 10 × 10; the
    thesis gives none for this model.
    """
    spec = _allegro(
        10.0, name="Allegro10x", torque_limit=70.0, tip_radius=0.1,
        finger_links=(0.540, 0.384, 0.250), finger_masses=(0.444, 0.325, 0.619),
        thumb_links=(0.554, 0.514, 0.40), thumb_masses=(0.176, 0.499, 0.556),
        width=0.196, base_mass=0.119, fingers_used=("index", "middle"),
    )
    return replace(spec, default_object="box_200x033x033",
                   random_objects=("box_200x033x033", "cube_034", "sphere_034", "cylinder_034"))


_HANDS = {"HandModel1": hand_model_1, "Allegro10x": allegro_10x, "Allegro": allegro}
HAND_NAMES = tuple(_HANDS)


def hand_spec(name: str) -> HandSpec:
    """The :class:`HandSpec` for ``name`` (one of :data:`HAND_NAMES`)."""
    try:
        return _HANDS[name]()
    except KeyError:
        raise ValueError(f"unknown hand {name!r}; choose one of {list(HAND_NAMES)}") from None
