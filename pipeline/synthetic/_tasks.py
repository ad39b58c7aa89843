"""The five example tasks: their parts, joints, grasps and the demonstrated motion.

Every part frame has its origin at the bottom centre of the part (or on the
joint, for a child part); its pose at scan time is ``T_world_part_scan``. Time ``t`` runs
over [0, 1] through the demo; the hand approaches, closes, carries the part
(or drives the joint), opens and withdraws on a fixed minimum-jerk timeline.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, field
from functools import cached_property

import numpy as np
from scipy.spatial.transform import Rotation

from ..geometry.poses import compose, invert, pose, transform_points
from ._hand import HandPose
from ._meshes import PartMesh, box, cylinder, sphere, textured_part, torus
from ._meshes import compose as merge
from ._motion import FloatArray, blend, phase, quat_from_axes, rot_z
from ._scene import HandSpec
from ._textures import object_texture

# The demo timeline, as fractions of the video.
T_APPROACH = (0.04, 0.22)
T_REACH = (0.22, 0.30)
T_CLOSE = (0.30, 0.37)
T_CARRY = (0.37, 0.72)
T_OPEN = (0.72, 0.78)
T_BACK = (0.78, 0.86)
T_LEAVE = (0.86, 0.98)


@dataclass(frozen=True)
class Joint:
    """A joint between two parts at scan time: world axis and origin, range in rad or m."""

    parent: str
    child: str
    type: str
    axis_world: tuple[float, float, float]
    origin_world: tuple[float, float, float]
    range: tuple[float, float]


@dataclass(frozen=True)
class Grasp:
    """Where one hand holds its part: palm centre, finger direction and palm normal in the part frame."""

    hand: str
    part: str
    centre: tuple[float, float, float]
    fingers: tuple[float, float, float]
    normal: tuple[float, float, float]
    curl: float = 1.0

    def T_part_hand(self) -> FloatArray:
        return pose(quat_from_axes(self.fingers, self.normal), self.centre)


@dataclass(frozen=True)
class TaskScene:
    """One example task, ready to render.

    Attributes:
        moved: The grasped part's pose over the carry phase, ``s`` in [0, 1] -> ``T_world_part``.
        children: For articulated tasks, how a child follows the carry phase
            (a joint value ``q(s)``); rigid tasks leave it empty.
    """

    name: str
    instruction: str
    parts: list[PartMesh]
    parents: dict[str, str | None]
    T_world_part_scan: dict[str, FloatArray]
    grasps: list[Grasp]
    moved: Callable[[float], FloatArray]
    moved_part: str
    target: tuple[float, float, float]
    demo_distance: float = 0.65
    demo_elevation_deg: float = 42.0
    scan_distance: float = 0.55
    joints: list[Joint] = field(default_factory=list)
    joint_values: tuple[float, float] | None = None

    @property
    def bimanual(self) -> bool:
        return len(self.grasps) > 1

    @property
    def hands(self) -> list[HandSpec]:
        return [HandSpec(g.hand, g.curl) for g in self.grasps]

    @property
    def part_names(self) -> list[str]:
        return [p.name for p in self.parts]

    def root_of(self, part: str) -> str:
        """The top-level object a part belongs to (itself when it has no parent)."""
        while (parent := self.parents[part]) is not None:
            part = parent
        return part

    def largest_extent(self) -> float:
        """Bounding-box diagonal (metres) of the largest object, its parts included, in its own axes.

        What a person would measure with a ruler and type in as the scale hint.
        """
        corners: dict[str, list[np.ndarray]] = {}
        for p in self.parts:
            root = self.root_of(p.name)
            T_root_part = compose(
                invert(self.T_world_part_scan[root]), self.T_world_part_scan[p.name]
            )
            corners.setdefault(root, []).append(transform_points(T_root_part, p.vertices))
        return max(
            float(np.linalg.norm(np.ptp(np.concatenate(v), axis=0))) for v in corners.values()
        )

    def carry_fraction(self, t: float) -> float:
        return phase(t, *T_CARRY)

    def part_poses(self, t: float) -> FloatArray:
        """``(P, 7)`` ``T_world_part`` of every part at demo time ``t``."""
        out = np.stack([self.T_world_part_scan[p.name] for p in self.parts])
        out[self.part_names.index(self.moved_part)] = self.moved(self.carry_fraction(t))
        return out

    @cached_property
    def _hand_keyframes(self) -> list[tuple[FloatArray, ...]]:
        """Per grasp: ``T_part_hand`` and the palm poses the timeline blends between."""
        start, end = self.moved(0.0), self.moved(1.0)
        out = []
        for g in self.grasps:
            T_ph = g.T_part_hand()
            G0, G1 = compose(start, T_ph), compose(end, T_ph)
            back0 = pose(G0[:4], G0[4:] - 0.07 * _z_axis(G0) + np.array([0, 0, 0.04]))
            back1 = pose(G1[:4], G1[4:] - 0.07 * _z_axis(G1) + np.array([0, 0, 0.05]))
            # Out of reach: back along the forearm, towards the person.
            away0 = pose(G0[:4], G0[4:] - 0.42 * _x_axis(G0) + np.array([0, 0, 0.12]))
            away1 = pose(G1[:4], G1[4:] - 0.45 * _x_axis(G1) + np.array([0, 0, 0.15]))
            out.append((T_ph, G0, G1, back0, back1, away0, away1))
        return out

    def hand_poses(self, t: float) -> list[HandPose]:
        """Every hand's palm pose and closure at demo time ``t``."""
        out = []
        carried = self.moved(self.carry_fraction(t)) if T_CARRY[0] <= t < T_OPEN[0] else None
        for T_ph, G0, G1, back0, back1, away0, away1 in self._hand_keyframes:
            closure = 0.0
            if t < T_REACH[0]:
                T = blend(away0, back0, phase(t, *T_APPROACH), lift=0.03)
            elif t < T_CLOSE[0]:
                T = blend(back0, G0, phase(t, *T_REACH))
            elif t < T_CARRY[0]:
                T, closure = G0, phase(t, *T_CLOSE)
            elif carried is not None:
                T, closure = compose(carried, T_ph), 1.0
            elif t < T_BACK[0]:
                T, closure = G1, 1.0 - phase(t, *T_OPEN)
            elif t < T_LEAVE[0]:
                T = blend(G1, back1, phase(t, *T_BACK))
            else:
                T = blend(back1, away1, phase(t, *T_LEAVE), lift=0.02)
            out.append(HandPose(T, closure))
        return out


def _xyz(v: FloatArray) -> tuple[float, float, float]:
    return (float(v[0]), float(v[1]), float(v[2]))


def _x_axis(T: FloatArray) -> FloatArray:
    return Rotation.from_quat(T[:4], scalar_first=True).apply([1.0, 0.0, 0.0])


def _z_axis(T: FloatArray) -> FloatArray:
    return Rotation.from_quat(T[:4], scalar_first=True).apply([0.0, 0.0, 1.0])


def _rigid_carry(
    T0: FloatArray,
    T1: FloatArray,
    lift: float,
    tilt_axis: tuple[float, float, float],
    tilt_deg: float,
) -> Callable[[float], FloatArray]:
    axis = np.asarray(tilt_axis, float) / np.linalg.norm(tilt_axis)
    return lambda s: blend(T0, T1, s, lift=lift, tilt_axis=axis, tilt_deg=tilt_deg)


def _tex(rng: np.random.Generator, size: int, *palette: tuple[float, float, float]):
    return object_texture(rng, list(palette), size=size)


# --- the five tasks -------------------------------------------------------------------------


def pick_toy(rng: np.random.Generator, tex: int) -> TaskScene:
    toy = merge(
        [
            sphere(0.034, (0, 0, 0.045), scale=(1.0, 0.85, 1.25)),
            sphere(0.027, (0, 0, 0.108)),
            sphere(0.010, (0.0, 0.020, 0.132)),
            sphere(0.010, (0.0, -0.020, 0.132)),
            box((0.030, 0.022, 0.012), (0.008, 0.016, 0.006)),
            box((0.030, 0.022, 0.012), (0.008, -0.016, 0.006)),
            sphere(0.008, (0.026, 0.0, 0.106)),
        ]
    )
    parts = [
        textured_part(
            "toy", toy, _tex(rng, tex, (0.9, 0.45, 0.1), (0.95, 0.8, 0.2), (0.3, 0.55, 0.85))
        )
    ]
    T0 = pose(rot_z(10), (0.06, -0.04, 0.0))
    T1 = pose(rot_z(70), (-0.13, 0.07, 0.0))
    # A claw grasp from above, the person at the table's right (+x).
    grasp = Grasp("right", "toy", (0.01, 0.0, 0.152), (-1.0, 0.0, 0.0), (0.0, 0.0, -1.0), curl=1.0)
    return TaskScene(
        name="pick_toy",
        instruction="pick up the toy and put it on the left side of the table",
        parts=parts,
        parents={"toy": None},
        T_world_part_scan={"toy": T0},
        grasps=[grasp],
        moved=_rigid_carry(T0, T1, 0.14, (1, 1, 0), 12.0),
        moved_part="toy",
        target=(-0.03, 0.01, 0.06),
        demo_distance=0.55,
        scan_distance=0.36,
    )


def mug_coffee_maker(rng: np.random.Generator, tex: int) -> TaskScene:
    mug = merge(
        [
            cylinder(0.040, 0.095, (0, 0, 0.0475)),
            torus(0.027, 0.008, (0.0, 0.047, 0.050), axis=(1.0, 0.0, 0.0)),
        ]
    )
    # The coffee maker faces +x: tray and spout in front, water tower at the back (-x).
    maker = merge(
        [
            box((0.20, 0.20, 0.025), (0.0, 0.0, 0.0125)),
            box((0.08, 0.20, 0.30), (-0.06, 0.0, 0.15)),
            box((0.15, 0.20, 0.06), (0.015, 0.0, 0.27)),
            cylinder(0.013, 0.025, (0.04, 0.0, 0.228)),
            box((0.12, 0.12, 0.006), (0.04, 0.0, 0.028)),
            box((0.045, 0.15, 0.18), (-0.118, 0.0, 0.14)),
        ]
    )
    parts = [
        textured_part(
            "mug", mug, _tex(rng, tex, (0.85, 0.2, 0.15), (0.95, 0.9, 0.8), (0.2, 0.3, 0.6))
        ),
        textured_part(
            "coffee_maker",
            maker,
            _tex(rng, tex, (0.15, 0.15, 0.17), (0.55, 0.55, 0.6), (0.8, 0.5, 0.2)),
        ),
    ]
    maker_at = pose(xyz=(-0.10, 0.06, 0.0))
    T0 = pose(rot_z(-20), (0.14, -0.07, 0.0))
    T1 = pose(rot_z(25), (-0.06, 0.06, 0.031))
    # A claw grasp over the rim by a person across the table, fingers towards the camera.
    grasp = Grasp("right", "mug", (0.0, 0.015, 0.115), (0.0, -1.0, 0.0), (0.0, 0.0, -1.0), curl=1.0)
    return TaskScene(
        name="mug_coffee_maker",
        instruction="put the mug on the coffee maker",
        parts=parts,
        parents={"mug": None, "coffee_maker": None},
        T_world_part_scan={"mug": T0, "coffee_maker": maker_at},
        grasps=[grasp],
        moved=_rigid_carry(T0, T1, 0.11, (0, 1, 0), 10.0),
        moved_part="mug",
        target=(0.0, 0.0, 0.10),
        demo_distance=0.65,
        scan_distance=0.55,
    )


def open_drawer(rng: np.random.Generator, tex: int) -> TaskScene:
    t = 0.015
    D, W, H = 0.30, 0.34, 0.26  # depth (x), width (y), height (z); the front faces +x
    cabinet = merge(
        [
            box((D, W, t), (0, 0, t / 2)),
            box((D, W, t), (0, 0, H - t / 2)),
            box((t, W, H), (-D / 2 + t / 2, 0, H / 2)),
            box((D, t, H), (0, W / 2 - t / 2, H / 2)),
            box((D, t, H), (0, -W / 2 + t / 2, H / 2)),
            box((0.02, W + 0.02, 0.02), (D / 2 - 0.01, 0, H + 0.01)),
        ]
    )
    # Drawer frame: the front face's bottom centre when closed.
    dd, dw, dh = 0.26, W - 2 * t - 0.006, 0.15
    drawer = merge(
        [
            # The front stands 4 mm proud of the cabinet, so no face of one lies in a face of the other.
            box((0.018, W - 0.01, H - 2 * t - 0.01), (-0.005, 0, (H - 2 * t - 0.01) / 2)),
            box((dd, dw, 0.01), (-dd / 2, 0, 0.005)),
            box((dd, 0.01, dh), (-dd / 2, dw / 2 - 0.005, dh / 2)),
            box((dd, 0.01, dh), (-dd / 2, -dw / 2 + 0.005, dh / 2)),
            box((0.01, dw, dh), (-dd + 0.005, 0, dh / 2)),
            cylinder(0.008, 0.13, (0.035, 0, 0.12), axis=(0, 1, 0), sections=16),
            box((0.035, 0.012, 0.012), (0.018, 0.05, 0.12)),
            box((0.035, 0.012, 0.012), (0.018, -0.05, 0.12)),
        ]
    )
    parts = [
        textured_part(
            "cabinet",
            cabinet,
            _tex(rng, tex, (0.35, 0.55, 0.35), (0.85, 0.85, 0.75), (0.55, 0.35, 0.25)),
        ),
        textured_part(
            "drawer", drawer, _tex(rng, tex, (0.9, 0.75, 0.3), (0.3, 0.3, 0.5), (0.85, 0.4, 0.35))
        ),
    ]
    # The cabinet is turned so its front (+x in the part frame) faces the camera's right-front.
    yaw = -35.0
    R = Rotation.from_rotvec([0.0, 0.0, np.radians(yaw)])
    centre = np.array([-0.06, 0.07, 0.0])
    cab_at = pose(rot_z(yaw), centre)
    drawer_at = pose(rot_z(yaw), centre + R.apply([D / 2, 0.0, t + 0.005]))
    axis = R.apply([1.0, 0.0, 0.0])
    q0, q1 = 0.0, 0.16

    def moved(s: float) -> FloatArray:
        q = q0 + (q1 - q0) * s
        return pose(drawer_at[:4], drawer_at[4:] + q * axis)

    joint = Joint(
        "cabinet",
        "drawer",
        "prismatic",
        _xyz(axis),
        _xyz(drawer_at[4:]),
        (0.0, 0.22),
    )
    # Overhand: palm down over the bar, fingers curling down behind it, forearm level.
    grasp = Grasp(
        "right", "drawer", (0.082, 0.0, 0.145), (-1.0, 0.0, 0.12), (-0.25, 0.0, -0.97), curl=0.9
    )
    return TaskScene(
        name="open_drawer",
        instruction="open the drawer",
        parts=parts,
        parents={"cabinet": None, "drawer": "cabinet"},
        T_world_part_scan={"cabinet": cab_at, "drawer": drawer_at},
        grasps=[grasp],
        moved=moved,
        moved_part="drawer",
        target=(0.0, 0.05, 0.12),
        demo_distance=0.75,
        scan_distance=0.72,
        joints=[joint],
        joint_values=(q0, q1),
    )


def turn_faucet(rng: np.random.Generator, tex: int) -> TaskScene:
    body = merge(
        [
            cylinder(0.05, 0.03, (0, 0, 0.015)),
            cylinder(0.026, 0.20, (0, 0, 0.13)),
            cylinder(0.016, 0.15, (0.08, 0, 0.205), axis=(1, 0, 0), sections=20),
            cylinder(0.016, 0.05, (0.15, 0, 0.18), sections=20),
            sphere(0.027, (0, 0, 0.23)),
        ]
    )
    # Handle frame: on the hinge (top of the column), lever pointing back along -x.
    handle = merge(
        [
            cylinder(0.022, 0.03, (0, 0, 0.015), sections=24),
            box((0.11, 0.024, 0.014), (-0.065, 0, 0.026)),
            sphere(0.014, (-0.12, 0, 0.028)),
        ]
    )
    parts = [
        textured_part(
            "faucet", body, _tex(rng, tex, (0.7, 0.72, 0.78), (0.25, 0.35, 0.6), (0.9, 0.6, 0.3))
        ),
        textured_part(
            "handle", handle, _tex(rng, tex, (0.8, 0.15, 0.2), (0.95, 0.85, 0.75), (0.2, 0.2, 0.25))
        ),
    ]
    faucet_at = pose(rot_z(0), (0.0, 0.04, 0.0))
    hinge = np.array([0.0, 0.04, 0.245])
    handle_at = pose(xyz=hinge)
    q0, q1 = 0.0, 1.0

    def moved(s: float) -> FloatArray:
        q = q0 + (q1 - q0) * s
        return pose(rot_z(np.degrees(q)), hinge)

    joint = Joint("faucet", "handle", "revolute", (0.0, 0.0, 1.0), _xyz(hinge), (-1.4, 1.4))
    grasp = Grasp(
        "right", "handle", (-0.10, 0.0, 0.058), (0.0, -1.0, -0.2), (0.0, 0.2, -1.0), curl=0.7
    )
    return TaskScene(
        name="turn_faucet",
        instruction="turn the faucet handle",
        parts=parts,
        parents={"faucet": None, "handle": "faucet"},
        T_world_part_scan={"faucet": faucet_at, "handle": handle_at},
        grasps=[grasp],
        moved=moved,
        moved_part="handle",
        target=(0.0, 0.03, 0.14),
        demo_distance=0.6,
        scan_distance=0.45,
        joints=[joint],
        joint_values=(q0, q1),
    )


def lift_box_bimanual(rng: np.random.Generator, tex: int) -> TaskScene:
    bx = merge([box((0.26, 0.18, 0.15), (0, 0, 0.075)), box((0.265, 0.05, 0.02), (0, 0, 0.152))])
    parts = [
        textured_part(
            "box", bx, _tex(rng, tex, (0.7, 0.5, 0.3), (0.2, 0.45, 0.4), (0.9, 0.85, 0.7))
        )
    ]
    T0 = pose(rot_z(5), (0.0, 0.02, 0.0))
    T1 = pose(rot_z(-12), (-0.04, 0.07, 0.0))
    # The person faces the camera from across the table: their right hand is on world -x.
    # Palms press down and in on the top side edges, fingers wrapping down the sides.
    right = Grasp(
        "right", "box", (-0.142, 0.0, 0.158), (0.0, -0.8, -0.6), (0.7, 0.0, -0.7), curl=0.6
    )
    left = Grasp("left", "box", (0.142, 0.0, 0.158), (0.0, -0.8, -0.6), (-0.7, 0.0, -0.7), curl=0.6)
    return TaskScene(
        name="lift_box_bimanual",
        instruction="lift the box with both hands and set it down further back",
        parts=parts,
        parents={"box": None},
        T_world_part_scan={"box": T0},
        grasps=[left, right],
        moved=_rigid_carry(T0, T1, 0.16, (1, 0, 0), 6.0),
        moved_part="box",
        target=(0.0, 0.04, 0.08),
        demo_distance=0.8,
        demo_elevation_deg=50.0,
        scan_distance=0.62,
    )


BUILDERS: dict[str, Callable[[np.random.Generator, int], TaskScene]] = {
    "pick_toy": pick_toy,
    "mug_coffee_maker": mug_coffee_maker,
    "open_drawer": open_drawer,
    "turn_faucet": turn_faucet,
    "lift_box_bimanual": lift_box_bimanual,
}
