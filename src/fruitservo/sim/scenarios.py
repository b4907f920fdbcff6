"""Named, seeded scenarios for the point engine and the MuJoCo engine.

A scenario fixes the start pose and where the target fruit hangs. With ``randomize`` a trial draws
what the scenario lets vary from its seed (fruit true radius around r_a, the fruit's place around
the nominal start, sensor noise, push timing and strength); the draws are kept in ``draws`` so a
campaign table can show them.
"""

from __future__ import annotations

import functools
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.geometry import Array, T_from_xyz_rpy, transform_point
from fruitservo.robot.arm import Arm
from fruitservo.sim.disturbance import Push
from fruitservo.sim.layout import SceneLayout, tree_layout
from fruitservo.sim.point import PointSensorNoise, PointSim
from fruitservo.sim.sensors import LaserNoise

if TYPE_CHECKING:
    from fruitservo.sim.world import MujocoSim

# A JAKA Zu 3 start far from its singularities (smallest singular value 0.63 in mm units, and no
# lower on the way to the fruit): elbow folded back, the camera 0.23 m up looking forward along ~+x.
PAPER_START_Q_DEG = (0.0, 163.8, 56.2, -28.0, 106.5, 0.0)
JAKA = "jaka_zu3"  # the arm the scenarios' joint angles are given for; other arms start where its camera is
START_SEARCHES = 30     # seeded starts of the search for another arm's start pose
START_MARGIN_RAD = 0.3  # another arm's start keeps its joints this far inside their limits
START_MIN_SIGMA = 0.3   # and this far from singular poses (smallest singular value, mm units)
# The paper's scenario: the fruit centre in the start camera frame (du ~ +64 px, dv ~ -48 px, r ~ 61 px).
PAPER_FRUIT_IN_CAM_M = (0.050, -0.037, 0.340)
# A start whose servo path crosses the wrist singularity (q5 passes 0) on the way to the fruit.
SINGULAR_START_Q_DEG = (-8.21, 78.16, -113.88, 35.71, 39.48, 29.87)
SINGULAR_FRUIT_IN_CAM_M = (0.050, 0.0003, 0.360)

SIM_SCENARIOS = ("paper-nonsingular", "paper-singular", "disturbed", "orchard", "wide")
POINT_SCENARIOS = ("paper-nonsingular", "paper-singular", "disturbed", "wide")  # orchard needs images
SIM_LASER = LaserNoise(sigma_m=0.0005, dropout=0.02, max_range_m=1.0)  # an RS485 laser of the bench's class
FRUIT_JITTER_M = (0.008, 0.008, 0.015)  # spread of the fruit's place in the start camera frame when randomised


# --- the wide scenario: picks drawn over the arm's useful workspace --------------------------------
# Start poses: joints drawn around the paper's start (degrees either way, per joint), kept when the
# camera looks at a canopy (its axis within WIDE_ELEVATION_DEG of horizontal, WIDE_MIN_HEIGHT_M up),
# away from singular regions and joint limits.
WIDE_JOINT_SPREAD_DEG = (60.0, 30.0, 30.0, 40.0, 30.0, 90.0)
WIDE_ELEVATION_DEG = 35.0
WIDE_MIN_HEIGHT_M = 0.10
WIDE_MIN_SIGMA = 0.3        # smallest singular value of the camera Jacobian, mm units
WIDE_MIN_MARGIN_RAD = 0.3
# The fruit: depth uniform over 200-550 mm (where the detector finds apples, out to the reach of a
# picking arm's camera); radius normal around 42 mm, sd 5 mm, within 30-55 mm (apples of 60-110 mm
# diameter, the spread of dessert varieties from small Gala to large Honeycrisp); its outline
# anywhere in the image with WIDE_EDGE_PX to spare, above the ground, not hidden by the arm's links and clear of them.
WIDE_DEPTH_M = (0.20, 0.55)
WIDE_MIN_FRUIT_HEIGHT_M = 0.15  # apples hang above the ground: a draw below this is drawn again
WIDE_RADIUS_M = (0.042, 0.005, 0.030, 0.055)  # mean, sd, lowest, highest
WIDE_EDGE_PX = 5.0


def _wide_start(arm: Arm, cfg: FruitservoConfig, rng: np.random.Generator) -> Array:
    """A start pose of the wide scenario (rejection sampling with the trial's generator)."""
    from fruitservo.control.dls import camera_sigma_min

    centre = start_pose(arm, cfg, PAPER_START_Q_DEG)
    spread = np.deg2rad(WIDE_JOINT_SPREAD_DEG)
    lim = arm.limits
    for _ in range(10_000):
        q = centre + rng.uniform(-1.0, 1.0, arm.n_joints) * spread
        if min(np.min(q - lim.q_min_rad), np.min(lim.q_max_rad - q)) < WIDE_MIN_MARGIN_RAD:
            continue
        T = T_world_cam_at(arm, cfg, q)
        if abs(np.degrees(np.arcsin(T[2, 2]))) > WIDE_ELEVATION_DEG or T[2, 3] < WIDE_MIN_HEIGHT_M:
            continue
        if camera_sigma_min(arm, np.asarray(cfg.hand_eye.xyz_m), q, cfg.singularity.length_scale) >= WIDE_MIN_SIGMA:
            return q
    raise RuntimeError("no wide start pose found in 10,000 draws: is the arm's model a usual 6-DOF arm?")


def _wide_fruit(cfg: FruitservoConfig, rng: np.random.Generator) -> tuple[Array, float, dict]:
    """(fruit centre in the start camera frame, radius, draws) of the wide scenario."""
    cam = cfg.camera
    mean, sd, lo, hi = WIDE_RADIUS_M
    radius = float(np.clip(rng.normal(mean, sd), lo, hi))
    depth = float(rng.uniform(*WIDE_DEPTH_M))
    outline_px = cam.f_px * radius / np.sqrt(depth * depth - radius * radius) + WIDE_EDGE_PX
    u = float(rng.uniform(outline_px, cam.width_px - 1 - outline_px))
    v = float(rng.uniform(outline_px, cam.height_px - 1 - outline_px))
    centre = np.array([(u - cam.u0_px) * depth / cam.f_px, (v - cam.v0_px) * depth / cam.f_px, depth])
    return centre, radius, {"fruit_radius_m": radius, "fruit_depth_m": depth, "fruit_u_px": u, "fruit_v_px": v}


def _pick(name: str, valid: tuple[str, ...], arm: Arm, cfg: FruitservoConfig, rng: np.random.Generator,
          randomize: bool) -> tuple[Array, Array, float, dict]:
    """(start pose, fruit centre in the start camera frame, fruit radius, draws) of a named scenario;
    ``wide`` draws every pick, whatever ``randomize`` says."""
    if name == "wide":
        for _ in range(1000):
            q0 = _wide_start(arm, cfg, rng)
            T_world_cam = T_world_cam_at(arm, cfg, q0)
            for _ in range(20):
                fruit_cam, radius, draws = _wide_fruit(cfg, rng)
                fruit = transform_point(T_world_cam, fruit_cam)
                if (fruit[2] >= WIDE_MIN_FRUIT_HEIGHT_M + radius
                        and not arm.hides(q0, T_world_cam[:3, 3], fruit, radius)
                        and arm.link_inside(q0, [(fruit, radius)]) is None):  # nor where the arm's links stand
                    return q0, fruit_cam, radius, draws | {f"q0_{k + 1}_rad": float(x) for k, x in enumerate(q0)}
        raise RuntimeError("no wide pick with the fruit above the ground and in view in 1,000 start poses")
    q0, fruit_cam = _start(name, valid, arm, cfg)
    return (q0, *_draw_fruit(cfg, fruit_cam, rng, randomize))


def _start(name: str, valid: tuple[str, ...], arm: Arm, cfg: FruitservoConfig) -> tuple[Array, Array]:
    if name not in valid:
        raise ValueError(f"unknown scenario {name!r}: one of {', '.join(valid)}")
    if name == "paper-singular":
        return start_pose(arm, cfg, SINGULAR_START_Q_DEG), np.array(SINGULAR_FRUIT_IN_CAM_M)
    return start_pose(arm, cfg, PAPER_START_Q_DEG), np.array(PAPER_FRUIT_IN_CAM_M)


def start_pose(arm: Arm, cfg: FruitservoConfig, jaka_q_deg: tuple[float, ...]) -> Array:
    """The scenario's start for ``arm``: the JAKA Zu 3's joints on the JAKA, else joints that put this arm's
    camera where the JAKA's is (the same base frame), found by inverse kinematics (``StartPoseError`` if
    this arm cannot)."""
    if arm.name == JAKA and arm.n_joints == len(jaka_q_deg):
        return np.deg2rad(jaka_q_deg)
    return _matched_start(arm, cfg.hand_eye.xyz_m, cfg.hand_eye.rpy_rad, jaka_q_deg).copy()


class StartPoseError(ValueError):
    """An arm that cannot put its camera where a scenario starts."""


@functools.lru_cache(maxsize=16)
def _matched_start(arm: Arm, xyz_m: tuple[float, ...], rpy_rad: tuple[float, ...], jaka_q_deg: tuple[float, ...]) -> Array:
    from fruitservo.robot.arm import load_arm
    from fruitservo.robot.reach import pose_ik

    T_ee_cam = T_from_xyz_rpy(xyz_m, rpy_rad)
    T_target = load_arm(JAKA).T_base_ee(np.deg2rad(jaka_q_deg)) @ T_ee_cam
    rng = np.random.default_rng(0)
    lim = arm.limits
    starts = [np.zeros(arm.n_joints)] + [rng.uniform(lim.q_min_rad, lim.q_max_rad) for _ in range(START_SEARCHES)]
    q = pose_ik(arm, T_ee_cam, T_target, starts, START_MARGIN_RAD, START_MIN_SIGMA, 1000.0)
    if q is None:
        raise StartPoseError(f"{arm.name}: no joint angles {START_MARGIN_RAD} rad inside the limits, off singular "
                             f"poses, put the camera where the scenario starts ({T_target[:3, 3].round(3)} m)")
    return q


def T_world_cam_at(arm: Arm, cfg: FruitservoConfig, q_rad: Array) -> Array:
    """Camera pose in the world (the arm's base frame) at joint angles ``q_rad``."""
    return arm.T_base_ee(q_rad) @ cfg.hand_eye.T_ee_cam


def fruit_ahead_of_camera(arm: Arm, cfg: FruitservoConfig, q0_rad: Array, fruit_cam_m: Array) -> Array:
    """World position of a fruit placed at ``fruit_cam_m`` in the camera frame of pose ``q0_rad``."""
    return transform_point(T_world_cam_at(arm, cfg, q0_rad), fruit_cam_m)


def _draw_fruit(cfg: FruitservoConfig, fruit_cam: Array, rng: np.random.Generator, randomize: bool) -> tuple[Array, float, dict]:
    """(fruit place in the start camera frame, true radius, draws)."""
    r_a = cfg.depth.fruit_radius_m
    radius = float(np.clip(rng.normal(r_a, 0.002), r_a - 0.005, r_a + 0.005))
    jitter = rng.normal(0.0, FRUIT_JITTER_M) if randomize else np.zeros(3)
    draws = {"fruit_radius_m": radius, "fruit_dx_m": jitter[0], "fruit_dy_m": jitter[1], "fruit_dz_m": jitter[2]}
    return fruit_cam + jitter, radius, draws


def _random_pushes(rng: np.random.Generator, body: str) -> tuple[Push, ...]:
    """One slow push during alignment and one during approach, random direction and strength."""
    pushes = []
    for start_range, duration_range in (((0.3, 1.0), (0.8, 1.4)), ((1.5, 2.0), (0.6, 1.0))):
        angle = rng.uniform(0.0, 2.0 * np.pi)
        force = rng.uniform(0.1, 0.25)
        pushes.append(Push(body, float(rng.uniform(*start_range)), float(rng.uniform(*duration_range)),
                           (float(force * np.cos(angle)), float(force * np.sin(angle)), 0.0)))
    return tuple(pushes)


def _push_draws(pushes: tuple[Push, ...]) -> dict:
    draws = {}
    for k, push in enumerate(pushes):
        draws[f"push{k}_start_s"] = push.start_s
        draws[f"push{k}_duration_s"] = push.duration_s
        draws[f"push{k}_force_n"] = float(np.linalg.norm(push.force_n))
    return draws


# --- point engine ---------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class Scenario:
    """A point-engine trial: start, fruit, sensor noise, pushes, seed, and what was drawn."""

    name: str
    q0_rad: Array
    fruit_world_m: Array
    fruit_radius_m: float
    noise: PointSensorNoise = field(default_factory=PointSensorNoise)
    seed: int = 0
    pushes: tuple[Push, ...] = ()
    draws: dict = field(default_factory=dict)

    def point_sim(self, arm: Arm, cfg: FruitservoConfig) -> PointSim:
        """A fresh point engine for this scenario, its generator seeded by ``seed``."""
        return PointSim(arm, cfg, self.q0_rad, self.fruit_world_m, self.fruit_radius_m, self.noise,
                        np.random.default_rng([self.seed, 1]), self.pushes)


def point_scenario(
    name: str, arm: Arm, cfg: FruitservoConfig, seed: int = 0, *, randomize: bool = False,
    fruit_radius_m: float | None = None, noise: PointSensorNoise | None = None,
) -> Scenario:
    """A named point-engine scenario. Without ``randomize`` the fruit has radius r_a (or
    ``fruit_radius_m``) at its nominal place and the sensors are ideal (or ``noise``)."""
    rng = np.random.default_rng([seed, 0])
    q0, fruit_cam, radius, draws = _pick(name, POINT_SCENARIOS, arm, cfg, rng, randomize)
    randomize = randomize or name == "wide"
    if not randomize:
        radius, draws = cfg.depth.fruit_radius_m if fruit_radius_m is None else fruit_radius_m, {}
    if randomize and noise is None:
        laser = LaserNoise(sigma_m=float(rng.uniform(0.0003, 0.0015)), dropout=0.02, max_range_m=1.0)
        noise = PointSensorNoise(pixel_sigma_px=float(rng.uniform(0.2, 1.0)), radius_sigma_px=float(rng.uniform(0.2, 1.0)),
                                 laser=laser)
        draws |= {"pixel_sigma_px": noise.pixel_sigma_px, "radius_sigma_px": noise.radius_sigma_px,
                  "laser_sigma_m": laser.sigma_m}
    pushes = _random_pushes(rng, "apple0") if name == "disturbed" else ()
    return Scenario(name, q0, fruit_ahead_of_camera(arm, cfg, q0, fruit_cam), radius, noise or PointSensorNoise(),
                    seed, pushes, draws | _push_draws(pushes))


def paper_nonsingular(
    arm: Arm, cfg: FruitservoConfig, *, seed: int = 0, fruit_radius_m: float | None = None,
    noise: PointSensorNoise | None = None,
) -> Scenario:
    """The paper's scenario on the point engine: the fruit at (50, -37, 340) mm in the start camera frame."""
    return point_scenario("paper-nonsingular", arm, cfg, seed, fruit_radius_m=fruit_radius_m, noise=noise)


# --- MuJoCo engine --------------------------------------------------------------------------------

@dataclass(frozen=True, slots=True)
class SimScenario:
    """A MuJoCo trial: start pose, orchard layout (``apples[0]`` is the target), pushes, laser, seed."""

    name: str
    q0_rad: Array
    layout: SceneLayout
    pushes: tuple[Push, ...]
    laser: LaserNoise
    seed: int
    draws: dict = field(default_factory=dict)

    def make_sim(self, arm: Arm, cfg: FruitservoConfig, render: bool = True) -> MujocoSim:
        """Build, compile and start the scene; close the returned simulator when done."""
        from fruitservo.sim.scene import build_scene
        from fruitservo.sim.world import MujocoSim

        spec, handles = build_scene(arm.urdf_path, arm.ee_frame, cfg, self.layout)
        return MujocoSim(spec.compile(), handles, cfg, self.q0_rad, self.laser, self.pushes,
                         np.random.default_rng([self.seed, 1]), render)


def sim_scenario(name: str, arm: Arm, cfg: FruitservoConfig, seed: int = 0, *, randomize: bool = False) -> SimScenario:
    """A named MuJoCo scenario. The seed always draws the orchard (fruit radius, colours, leaves,
    light, pushes); ``randomize`` also moves the fruit around its nominal place."""
    rng = np.random.default_rng([seed, 0])
    q0, fruit_cam, radius, draws = _pick(name, SIM_SCENARIOS, arm, cfg, rng, randomize)
    T_world_cam = T_world_cam_at(arm, cfg, q0)
    orchard = name == "orchard"
    layout = tree_layout(T_world_cam, transform_point(T_world_cam, fruit_cam), radius, rng,
                         n_other_apples=5 if orchard else 2, n_leaves=45 if orchard else 25, occlude=orchard,
                         f_px=cfg.camera.f_px)
    pushes = _random_pushes(rng, "apple0") if name == "disturbed" else ()
    return SimScenario(name, q0, layout, pushes, SIM_LASER, seed, draws | _push_draws(pushes))
