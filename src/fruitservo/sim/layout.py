"""What stands in the simulated orchard, as plain data (no MuJoCo here), and its seeded generator."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fruitservo.geometry import Array, distance_to_path, transform_point

@dataclass(frozen=True, slots=True)
class AppleSpec:
    """One apple: centre at rest (world, m), radius (m), colour, stem length (m)."""

    centre_m: tuple[float, float, float]
    radius_m: float
    rgba: tuple[float, float, float, float]
    stem_m: float = 0.03

    @property
    def stem_top_m(self) -> Array:
        """Where the stem meets the branch (world, m)."""
        return np.array(self.centre_m) + [0.0, 0.0, self.radius_m + self.stem_m]


@dataclass(frozen=True, slots=True)
class LeafSpec:
    """A leaf: a flat ellipsoid at ``pos_m`` (world) with half-sizes (m), turned by ``euler_rad``."""

    pos_m: tuple[float, float, float]
    half_size_m: tuple[float, float, float]
    euler_rad: tuple[float, float, float]
    rgba: tuple[float, float, float, float]


@dataclass(frozen=True, slots=True)
class SceneLayout:
    """Everything placed in the world besides the arm. ``apples[0]`` is the target."""

    apples: tuple[AppleSpec, ...]
    leaves: tuple[LeafSpec, ...] = ()
    trunk_xy_m: tuple[float, float] = (0.8, 0.5)
    trunk_height_m: float = 1.3
    light_dir: tuple[float, float, float] = (-0.3, 0.2, -1.0)
    light_diffuse: float = 0.7
    ambient: float = 0.35
    sky_rgb: tuple[tuple[float, float, float], tuple[float, float, float]] = ((0.55, 0.7, 0.9), (0.9, 0.95, 1.0))
    ground_rgb: tuple[tuple[float, float, float], tuple[float, float, float]] = ((0.35, 0.3, 0.2), (0.28, 0.4, 0.2))
    stem_stiffness: float = 0.05    # N m / rad, per stem axis
    stem_damping: float = 0.02      # N m s / rad: a swing dies out in about a second


def _xyz(v: object) -> tuple[float, float, float]:
    """Three numbers as a tuple of floats (a place, a size, angles)."""
    x, y, z = (float(a) for a in np.asarray(v, dtype=float))
    return x, y, z


def apple_colour(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A ripe red with some variation."""
    return (float(rng.uniform(0.62, 0.85)), float(rng.uniform(0.04, 0.14)), float(rng.uniform(0.04, 0.12)), 1.0)


def leaf_colour(rng: np.random.Generator) -> tuple[float, float, float, float]:
    """A leaf green with some variation."""
    return (float(rng.uniform(0.15, 0.3)), float(rng.uniform(0.4, 0.6)), float(rng.uniform(0.1, 0.22)), 1.0)


def tree_layout(
    T_world_cam_start: Array, target_m: Array, target_radius_m: float, rng: np.random.Generator, *,
    n_other_apples: int = 2, n_leaves: int = 25, occlude: bool = False, f_px: float = 437.8666,
) -> SceneLayout:
    """A tree around a target apple placed at ``target_m`` (world), seen from the start camera pose.

    The trunk stands behind the target; the other apples hang around it, farther from the image
    centre than the target at the start so the lock picks the target; leaves keep clear of the
    line from the camera to the target unless ``occlude`` asks that some partly hide apples
    (the target included, by about a fifth of its disc).
    """
    cam_pos, R = T_world_cam_start[:3, 3], T_world_cam_start[:3, :3]
    view = R[:, 2]
    behind = target_m + 0.35 * view
    trunk_xy = (float(behind[0] + rng.uniform(-0.08, 0.08)), float(behind[1] + rng.uniform(-0.08, 0.08)))
    target = AppleSpec(_xyz(target_m), target_radius_m, apple_colour(rng), float(rng.uniform(0.02, 0.04)))
    target_cam = transform_point(np.linalg.inv(T_world_cam_start), target_m)
    target_offset = np.hypot(*target_cam[:2]) / target_cam[2]
    apples = [target]
    for _ in range(200 * max(n_other_apples, 1)):
        if len(apples) > n_other_apples:
            break
        c_cam = target_cam + [rng.uniform(-0.3, 0.3), rng.uniform(-0.25, 0.25), rng.uniform(-0.05, 0.2)]
        if c_cam[2] < 0.25 or np.hypot(*c_cam[:2]) / c_cam[2] <= target_offset + 0.05:
            continue  # behind the camera or nearer the image centre than the target
        if abs(c_cam[0] / c_cam[2]) * f_px > 300 or abs(c_cam[1] / c_cam[2]) * f_px > 220:
            continue  # keep them in view, where they can confuse a careless lock
        c = transform_point(T_world_cam_start, c_cam)
        if all(np.linalg.norm(c - a.centre_m) > 0.13 for a in apples) and c[2] > 0.1:
            apples.append(AppleSpec(_xyz(c), float(rng.normal(0.047, 0.002)), apple_colour(rng),
                                    float(rng.uniform(0.02, 0.04))))
    leaves: list[LeafSpec] = []
    for _ in range(20 * n_leaves):
        if len(leaves) >= n_leaves:
            break
        anchor = apples[int(rng.integers(len(apples)))].stem_top_m
        pos = anchor + rng.normal(0, [0.09, 0.09, 0.06])
        half = (float(rng.uniform(0.03, 0.045)), float(rng.uniform(0.015, 0.022)), 0.0015)
        clear = distance_to_path(pos, [cam_pos, target_m]) > target_radius_m + half[0] + 0.04
        if clear and all(np.linalg.norm(pos - a.centre_m) > a.radius_m + half[0] for a in apples):
            leaves.append(LeafSpec(_xyz(pos), half, _xyz(rng.uniform(-1.5, 1.5, 3)),
                                   leaf_colour(rng)))
    if occlude:
        for apple in apples:
            side = R @ np.array([*rng.normal(0, 1, 2), 0.0])
            side /= np.linalg.norm(side)
            share = 0.55 if apple is target else 0.35  # leaf centre this many radii off the apple's centre
            pos = np.array(apple.centre_m) - view * (apple.radius_m + 0.004) + side * apple.radius_m * (1.0 + share)
            leaves.append(LeafSpec(_xyz(pos), (0.045, 0.03, 0.0015), (0.0, 0.0, float(rng.uniform(0, 3))),
                                   leaf_colour(rng)))
    light = rng.normal([-0.3, 0.2, -1.0], [0.3, 0.3, 0.1])
    return SceneLayout(
        apples=tuple(apples), leaves=tuple(leaves), trunk_xy_m=trunk_xy,
        light_dir=_xyz(light), light_diffuse=float(rng.uniform(0.5, 0.85)),
        ambient=float(rng.uniform(0.25, 0.45)),
    )
