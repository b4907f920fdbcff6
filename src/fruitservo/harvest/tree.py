"""Seeded trees to harvest, as plain data (no MuJoCo here): apples on stems, branches, leaves, a bin.

The tree is a fruiting wall, the planar canopy that modern apple orchards are trained to (and that
the field harvesters work on): a vertical trunk, two to four horizontal branches (tiers) in a plane
``WALL_X_M`` ahead of the arm's base, and apples hanging from short spurs in front of them. The
canopy fills the view of the scan pose (the camera at ``harvest.scan_xyz_m`` looking along the
base's +x); apples at its sides and top lie beyond the arm's reach. Its 6-12 apples hang in
clusters along the tiers; radii, colours and stems are drawn as in the orchard scenario (radius
normal around 42 mm, sd 5 mm, within 30-55 mm). Leaves hang around the spurs, some in front of an
apple (occlusion). Each apple's stem gives way at its own pull-off force, drawn over 10-30 N (the
range reported for ripe dessert apples pulled straight off the spur); bending or twisting the fruit
loads the same abscission zone through a lever (``DETACH_LEVER_M``), so a bent or twisted fruit
comes off with less pull.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fruitservo.geometry import Array, invert_T, transform_point
from fruitservo.sim.layout import AppleSpec, LeafSpec, SceneLayout, apple_colour, leaf_colour

APPLES = (6, 12)               # apples per tree, both included
TIERS = (2, 4)                 # horizontal branches, both included
WALL_X_M = (0.50, 0.60)        # the canopy's plane (the branches' front), drawn per tree, base frame
TIER_Z_M = (0.25, 0.70)        # the branches' heights
SPAN_Y_M = 0.45                # the branches reach this far either side of the trunk
SPUR_M = (0.02, 0.05)          # a spur holds the stem this far in front of its branch
RADIUS_M = (0.042, 0.005, 0.030, 0.055)  # mean, sd, lowest, highest (the orchard scenario's apples)
PULL_OFF_N = (10.0, 30.0)      # a stem's pull-off force is drawn uniformly over this range
DETACH_LEVER_M = 0.02          # a bending or twisting moment counts as that moment / this of pull
MIN_GAP_M = 0.03               # between two apples' surfaces at rest (thinned fruit: room for a finger)
MIN_HEIGHT_M = 0.10            # apple centres above the ground
VIEW_MARGIN_PX = 20.0          # apple centres this far inside the scan image
LEAVES = (30, 50)
OCCLUDED_SHARE = 0.3           # about this share of the apples get a leaf partly in front of them
BIN_HALF_M = (0.13, 0.13)      # the bin's inner half sizes along x, y
BIN_HEIGHT_M = 0.15
BIN_PAD_M = 0.02               # the padded floor's thickness
DROP_M = 0.12                  # the release leaves the lowest point of the largest fruit this far above the bin's rim


@dataclass(frozen=True, slots=True)
class TreeApple:
    """An apple of the tree, the force at which its stem gives way when pulled straight (N), and where its spur
    leaves its branch (world, m)."""

    spec: AppleSpec
    pull_off_n: float
    spur_base_m: tuple[float, float, float]


@dataclass(frozen=True, slots=True)
class Bin:
    """The bin: centre of its floor (world, m), inner half sizes along x and y and wall height (m)."""

    centre_m: tuple[float, float, float]
    half_m: tuple[float, float] = BIN_HALF_M
    height_m: float = BIN_HEIGHT_M

    def holds(self, p_m: Array) -> bool:
        """Whether a point (world, m) lies inside the bin (over its floor, below its rim)."""
        x, y, z = (float(v) for v in np.asarray(p_m) - self.centre_m)
        return abs(x) <= self.half_m[0] and abs(y) <= self.half_m[1] and -0.01 <= z <= self.height_m


@dataclass(frozen=True, slots=True)
class Tree:
    """One tree: its apples, the scene they hang in (trunk, leaves, light), the bin and the seed."""

    apples: tuple[TreeApple, ...]
    layout: SceneLayout
    bin: Bin
    seed: int
    branches: tuple[tuple[tuple[float, float, float], tuple[float, float, float]], ...] = ()  # capsule ends, m


def bin_under_fruit(camera_xyz_m: tuple[float, float, float], z_star_m: float,
                    apple_radius_m: float = RADIUS_M[3]) -> Bin:
    """The bin under the fruit that the release pose's camera (looking along the base's +x) holds at the goal depth
    ``z_star_m`` ahead of it, its rim ``DROP_M`` below the lowest point of a fruit of ``apple_radius_m``."""
    x, y, z = camera_xyz_m
    return Bin((x + z_star_m, y, max(0.0, z - apple_radius_m - DROP_M - BIN_HEIGHT_M)))


def _xyz(p: Array) -> tuple[float, float, float]:
    return float(p[0]), float(p[1]), float(p[2])


def _in_view(T_cam_world: Array, p_m: Array, f_px: float, half_w_px: float, half_h_px: float) -> bool:
    c = transform_point(T_cam_world, p_m)
    return bool(c[2] > 0.1 and abs(c[0] / c[2]) * f_px <= half_w_px - VIEW_MARGIN_PX
                and abs(c[1] / c[2]) * f_px <= half_h_px - VIEW_MARGIN_PX)


def draw_tree(seed: int, T_world_scan_cam: Array, bin_: Bin, f_px: float, image_wh_px: tuple[int, int],
              n_apples: int | None = None) -> Tree:
    """A seeded fruiting wall in front of the scan camera ``T_world_scan_cam`` (``n_apples`` fixes the count)."""
    rng = np.random.default_rng([seed, 14])
    T_cam_world = invert_T(T_world_scan_cam)
    half_w, half_h = image_wh_px[0] / 2.0, image_wh_px[1] / 2.0
    count = int(rng.integers(APPLES[0], APPLES[1] + 1)) if n_apples is None else n_apples
    wall_x = float(rng.uniform(*WALL_X_M))
    trunk_y = float(rng.uniform(-0.05, 0.05))
    tiers = np.sort(rng.uniform(*TIER_Z_M, int(rng.integers(TIERS[0], TIERS[1] + 1))))
    apples: list[TreeApple] = []
    for _ in range(400 * max(count, 1)):
        if len(apples) >= count:
            break
        radius = float(np.clip(rng.normal(RADIUS_M[0], RADIUS_M[1]), RADIUS_M[2], RADIUS_M[3]))
        stem = float(rng.uniform(0.02, 0.04))
        tier = float(tiers[int(rng.integers(tiers.size))])
        base = np.array([wall_x + 0.01, trunk_y + rng.uniform(-SPAN_Y_M, SPAN_Y_M), tier])
        top = base + [-rng.uniform(*SPUR_M), 0.0, -0.01]
        c = top - [0.0, 0.0, stem + radius]
        clear = all(np.linalg.norm(c - a.spec.centre_m) >= radius + a.spec.radius_m + MIN_GAP_M for a in apples)
        if clear and c[2] >= MIN_HEIGHT_M and _in_view(T_cam_world, c, f_px, half_w, half_h):
            apples.append(TreeApple(AppleSpec(_xyz(c), radius, apple_colour(rng), stem), float(rng.uniform(*PULL_OFF_N)),
                                    _xyz(base)))
    branch_x = wall_x + 0.02
    branches = tuple(((branch_x, trunk_y - SPAN_Y_M, float(z)), (branch_x, trunk_y + SPAN_Y_M, float(z))) for z in tiers)
    light = rng.normal([-0.3, 0.2, -1.0], [0.3, 0.3, 0.1])
    layout = SceneLayout(
        apples=tuple(a.spec for a in apples), leaves=tuple(_leaves(rng, apples, T_world_scan_cam)),
        trunk_xy_m=(branch_x + 0.04, trunk_y), trunk_height_m=float(tiers[-1]) + 0.15, light_dir=_xyz(light),
        light_diffuse=float(rng.uniform(0.5, 0.85)), ambient=float(rng.uniform(0.25, 0.45)),
    )
    return Tree(tuple(apples), layout, bin_, seed, branches)


def _leaves(rng: np.random.Generator, apples: list[TreeApple], T_world_scan_cam: Array) -> list[LeafSpec]:
    """Leaves about the stems (none inside a fruit), and one partly in front of some apples."""
    leaves: list[LeafSpec] = []
    if not apples:
        return leaves
    target = int(rng.integers(LEAVES[0], LEAVES[1] + 1))
    for _ in range(20 * target):
        if len(leaves) >= target:
            break
        anchor = np.array(apples[int(rng.integers(len(apples)))].spur_base_m)
        pos = anchor + rng.normal(0.0, [0.03, 0.08, 0.05])
        half = (float(rng.uniform(0.03, 0.045)), float(rng.uniform(0.015, 0.022)), 0.0015)
        if all(np.linalg.norm(pos - a.spec.centre_m) > a.spec.radius_m + half[0] + 0.01 for a in apples):
            turn = rng.uniform(-1.5, 1.5, 3)
            leaves.append(LeafSpec(_xyz(pos), half, _xyz(turn), leaf_colour(rng)))
    cam = T_world_scan_cam[:3, 3]
    for apple in apples:
        if rng.uniform() >= OCCLUDED_SHARE:
            continue
        centre = np.array(apple.spec.centre_m)
        view = (centre - cam) / np.linalg.norm(centre - cam)
        side = np.cross(view, rng.normal(0.0, 1.0, 3))
        side /= np.linalg.norm(side)
        pos = centre - view * (apple.spec.radius_m + 0.006) + side * apple.spec.radius_m * 1.5
        # facing the scan camera (it looks along +x): the leaf's flat side turned to it, spun in its plane
        leaves.append(LeafSpec(_xyz(pos), (0.045, 0.03, 0.0015),
                               (0.0, 0.5 * np.pi, float(rng.uniform(0.0, 3.0))), leaf_colour(rng)))
    return leaves
