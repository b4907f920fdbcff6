"""Arm kinematics from a URDF through Pinocchio: forward kinematics, base-frame Jacobian, limits, and
whether the arm's own links (their URDF collision geometry, through Coal) block a line of sight."""

from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import coal
import numpy as np
import pinocchio as pin

from fruitservo.geometry import Array, skew

BUILTIN_ARMS = ("jaka_zu3", "ur5e")
_EE_FRAME_NAMES = ("flange", "tool0", "ee_link")


class ArmModelError(ValueError):
    """A URDF that cannot serve as a 6-DOF servo arm."""


@dataclass(frozen=True, slots=True)
class ArmLimits:
    """Joint position (rad) and speed (rad/s) limits, one entry per joint."""

    q_min_rad: Array
    q_max_rad: Array
    qd_max_rad_s: Array


class Arm:
    """A serial arm: an immutable Pinocchio model and its own scratch data.

    Not thread-safe (the scratch data is shared by the calls); give each worker its own ``Arm``.
    """

    def __init__(self, urdf_path: str | Path, ee_frame: str | None = None) -> None:
        path = Path(urdf_path)
        if not path.is_file():
            raise ArmModelError(f"no URDF file at {path}")
        try:
            self._model = pin.buildModelFromUrdf(str(path))
        except (RuntimeError, ValueError) as exc:
            raise ArmModelError(f"{path} is not a readable URDF: {exc}") from exc
        if self._model.nq != 6 or self._model.nv != 6:
            raise ArmModelError(f"{path}: the servo needs 6 revolute joints, the model has nq={self._model.nq}")
        self._data = self._model.createData()
        self.name = self._model.name
        self.urdf_path = path
        self.ee_frame = ee_frame or _default_ee_frame(self._model)
        if not self._model.existFrame(self.ee_frame):
            raise ArmModelError(f"{path}: no frame named {self.ee_frame!r}")
        self._ee_id = self._model.getFrameId(self.ee_frame)
        self._ee_placement = self._data.oMf[self._ee_id]  # a live view of the data: read after each pass
        self.joint_names = tuple(self._model.names[1:])
        speed = np.array(self._model.velocityLimit, dtype=float)
        if not np.all(np.isfinite(speed)) or np.any(speed <= 0):
            raise ArmModelError(f"{path}: every joint needs a positive velocity limit, got {speed}")
        self.limits = ArmLimits(
            q_min_rad=np.array(self._model.lowerPositionLimit, dtype=float),
            q_max_rad=np.array(self._model.upperPositionLimit, dtype=float),
            qd_max_rad_s=speed,
        )
        try:  # links without collision geometry (or meshes that cannot be found) block no sight line
            self._geometry = pin.buildGeomFromUrdf(self._model, str(path), pin.GeometryType.COLLISION)
        except (RuntimeError, ValueError):
            self._geometry = pin.GeometryModel()
        self._geometry_data = self._geometry.createData()
        self._geometry_placements = [self._geometry_data.oMg[k] for k in range(self._geometry.ngeoms)]  # live views
        # each link's geometry lies inside a sphere of this radius about its placement, squared (checked first: cheap)
        self._geometry_bound_sq = [_bounding_radius(g.geometry) ** 2 for g in self._geometry.geometryObjects]
        # the chain's offsets past the first joint (each joint's origin from the last, the flange from the last one's)
        placements = self._model.jointPlacements
        offsets = [placements[j].translation for j in range(2, self._model.njoints)]
        offsets.append(self._model.frames[self._ee_id].placement.translation)
        self._chain_m = float(sum(np.linalg.norm(t) for t in offsets))
        self._first_joint_m = np.array(placements[1].translation)

    def reach_m(self, p_ee_m: Array) -> tuple[Array, float]:
        """The first joint's origin (base frame, m), fixed whatever the joint angles, and a distance from it that the
        point ``p_ee_m`` (flange frame, m) never exceeds at any joint angles: the sum of the chain's offsets past it
        and the point's from the flange, by the triangle inequality whatever the rotations between them, m."""
        return self._first_joint_m.copy(), self._chain_m + float(np.linalg.norm(np.asarray(p_ee_m, dtype=float)))

    @property
    def n_joints(self) -> int:
        """Number of joints (always 6)."""
        return int(self._model.nq)

    def T_base_ee(self, q_rad: Array) -> Array:
        """Pose of the end-effector (flange) frame in the base frame, 4 x 4 (m)."""
        pin.framesForwardKinematics(self._model, self._data, np.asarray(q_rad, dtype=float))
        return self._ee_placement.homogeneous

    def jacobian_base(self, q_rad: Array, p_ee_m: Array | None = None) -> Array:
        """6 x n Jacobian in the base frame, linear rows first (m/rad, then rad/rad).

        It maps joint speeds to the velocity of the point ``p_ee_m`` (given in the flange frame,
        the flange origin by default) and the angular velocity of the flange, both expressed
        in the base frame.
        """
        return self.kinematics(q_rad, p_ee_m)[1]

    def kinematics(self, q_rad: Array, p_ee_m: Array | None = None) -> tuple[Array, Array]:
        """``(T_base_ee, J_base)`` from one pass of the kinematics (see ``T_base_ee``, ``jacobian_base``)."""
        q = np.asarray(q_rad, dtype=float)
        J = np.array(
            pin.computeFrameJacobian(self._model, self._data, q, self._ee_id, pin.ReferenceFrame.LOCAL_WORLD_ALIGNED)
        )
        T = self._ee_placement.homogeneous
        if p_ee_m is not None:
            J[:3] -= skew(T[:3, :3] @ np.asarray(p_ee_m, dtype=float)) @ J[3:]
        return T, J

    def sight_blocked(self, q_rad: Array, from_m: Array, to_m: Array) -> str | None:
        """The name of the first link whose collision geometry the straight line ``from_m`` -> ``to_m``
        (base frame, m) passes through at ``q_rad``, or ``None`` when the line is clear."""
        a, b = np.asarray(from_m, dtype=float), np.asarray(to_m, dtype=float)
        length = float(np.linalg.norm(b - a))
        if not self._geometry.ngeoms or not length > 0.0:
            return None
        pin.updateGeometryPlacements(self._model, self._data, self._geometry, self._geometry_data,
                                     np.asarray(q_rad, dtype=float))
        z = (b - a) / length
        near = self._links_near(a.tolist(), z.tolist(), length)
        if not near:
            return None
        line = coal.Capsule(0.0, length)  # a capsule of no radius along its z axis: the segment itself
        helper = np.eye(3)[int(np.argmin(np.abs(z)))]
        x = np.cross(z, helper)
        x /= np.linalg.norm(x)
        pose = coal.Transform3s(np.column_stack([x, np.cross(z, x), z]), (a + b) / 2.0)
        for k in near:
            obj, placement = self._geometry.geometryObjects[k], self._geometry_placements[k]
            result = coal.CollisionResult()
            if coal.collide(line, pose, obj.geometry, coal.Transform3s(placement.rotation, placement.translation),
                            coal.CollisionRequest(), result):
                return str(self._model.frames[obj.parentFrame].name)
        return None

    def link_inside(self, q_rad: Array, spheres: list[tuple[Array, float]]) -> str | None:
        """The name of the first link whose collision geometry at ``q_rad`` reaches inside one of ``spheres``
        ((centre, base frame, m; radius, m)), or ``None`` when every link keeps out of all of them."""
        if not self._geometry.ngeoms:
            return None
        pin.updateGeometryPlacements(self._model, self._data, self._geometry, self._geometry_data,
                                     np.asarray(q_rad, dtype=float))
        for centre, radius in spheres:
            cx, cy, cz = np.asarray(centre, dtype=float).tolist()
            for k, placement in enumerate(self._geometry_placements):
                px, py, pz = placement.translation.tolist()
                if (px - cx) ** 2 + (py - cy) ** 2 + (pz - cz) ** 2 > (math.sqrt(self._geometry_bound_sq[k]) + radius) ** 2:
                    continue  # the link's bounding sphere keeps out of this one
                obj, result = self._geometry.geometryObjects[k], coal.CollisionResult()
                if coal.collide(coal.Sphere(radius), coal.Transform3s(np.eye(3), np.array([cx, cy, cz])), obj.geometry,
                                coal.Transform3s(placement.rotation, placement.translation), coal.CollisionRequest(),
                                result):
                    return str(self._model.frames[obj.parentFrame].name)
        return None

    def _links_near(self, a: list[float], z: list[float], length: float) -> list[int]:
        """The links (geometry indices, in order) whose bounding sphere the segment from ``a`` along the unit vector
        ``z`` for ``length`` m meets: the cheap first test of ``sight_blocked`` (plain floats: six links, where numpy's
        per-call cost is most of the work)."""
        ax, ay, az = a
        zx, zy, zz = z
        near = []
        for k, placement in enumerate(self._geometry_placements):
            cx, cy, cz = placement.translation.tolist()
            along = min(max((cx - ax) * zx + (cy - ay) * zy + (cz - az) * zz, 0.0), length)
            ox, oy, oz = ax + along * zx - cx, ay + along * zy - cy, az + along * zz - cz
            if ox * ox + oy * oy + oz * oz <= self._geometry_bound_sq[k]:
                near.append(k)
        return near

    def hides(self, q_rad: Array, camera_m: Array, centre_m: Array, radius_m: float) -> bool:
        """Whether one of the arm's links at ``q_rad`` hides a fruit (centre ``centre_m``, base frame) from the camera:
        it crosses the sight line from ``camera_m`` to the fruit's near surface (a fruit partly hidden still counts as
        seen)."""
        sight = np.asarray(centre_m, dtype=float) - np.asarray(camera_m, dtype=float)
        near = centre_m - radius_m * sight / max(float(np.linalg.norm(sight)), 1e-9)
        return self.sight_blocked(q_rad, camera_m, near) is not None


def _bounding_radius(shape: object) -> float:
    """Radius of a sphere about a collision shape's origin that holds all of it, m (infinite for shapes
    without a simple bound: always checked exactly)."""
    if isinstance(shape, coal.Cylinder):
        return float(np.hypot(shape.radius, shape.halfLength))
    if isinstance(shape, coal.Capsule):
        return float(shape.halfLength + shape.radius)
    if isinstance(shape, coal.Sphere):
        return float(shape.radius)
    if isinstance(shape, coal.Box):
        return float(np.linalg.norm(shape.halfSide))
    return math.inf


def _default_ee_frame(model: pin.Model) -> str:
    """The flange-like frame if the URDF names one, else the last link of the chain."""
    names = [f.name for f in model.frames]
    for candidate in _EE_FRAME_NAMES:
        if candidate in names:
            return candidate
    bodies = [f.name for f in model.frames if f.type == pin.FrameType.BODY]
    return bodies[-1]


def builtin_urdf(name: str) -> Path:
    """Path of a URDF shipped with the package (``jaka_zu3`` or ``ur5e``)."""
    if name not in BUILTIN_ARMS:
        raise ArmModelError(f"unknown arm {name!r}: one of {', '.join(BUILTIN_ARMS)} or a path to a .urdf file")
    return Path(str(resources.files("fruitservo.robot") / "models" / f"{name}.urdf"))


def load_arm(name_or_path: str | Path, ee_frame: str | None = None) -> Arm:
    """Load a built-in arm by name (``jaka_zu3``, ``ur5e``) or any 6-DOF URDF by path."""
    path = Path(name_or_path)
    if isinstance(name_or_path, str) and path.suffix != ".urdf":
        return Arm(builtin_urdf(name_or_path), ee_frame)
    return Arm(path, ee_frame)
