"""Named, seeded scenarios for the point engine and the MuJoCo engine (SPEC section 11)."""

from __future__ import annotations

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

SIM_LASER = LaserNoise(sigma_m=0.0005, dropout=0.02, max_range_m=1.0)  # an RS485 laser of the bench's class

# A JAKA Zu 3 start far from its singularities (smallest singular value 0.63 in mm units, and no
# lower on the way to the fruit): elbow folded back, the camera 0.23 m up looking forward along ~+x.
PAPER_START_Q_DEG = (0.0, 163.8, 56.2, -28.0, 106.5, 0.0)
# SPEC section 11: the fruit centre in the start camera frame (du ~ +64 px, dv ~ -48 px, r ~ 61 px).
PAPER_FRUIT_IN_CAM_M = (0.050, -0.037, 0.340)


@dataclass(frozen=True, slots=True)
class Scenario:
    """Everything a trial needs besides the servo: start, fruit, sensor noise, seed."""

    name: str
    q0_rad: Array
    fruit_world_m: Array
    fruit_radius_m: float
    noise: PointSensorNoise = field(default_factory=PointSensorNoise)
    seed: int = 0

    def point_sim(self, arm: Arm, cfg: FruitservoConfig) -> PointSim:
        """A fresh point engine for this scenario, its generator seeded by ``seed``."""
        return PointSim(arm, cfg, self.q0_rad, self.fruit_world_m, self.fruit_radius_m, self.noise,
                        np.random.default_rng(self.seed))


def fruit_ahead_of_camera(arm: Arm, cfg: FruitservoConfig, q0_rad: Array, fruit_cam_m: Array) -> Array:
    """World position of a fruit placed at ``fruit_cam_m`` in the camera frame of pose ``q0_rad``."""
    T_world_cam = arm.T_base_ee(q0_rad) @ T_from_xyz_rpy(cfg.hand_eye.xyz_m, cfg.hand_eye.rpy_rad)
    return transform_point(T_world_cam, fruit_cam_m)


def paper_nonsingular(
    arm: Arm, cfg: FruitservoConfig, *, seed: int = 0, fruit_radius_m: float | None = None,
    noise: PointSensorNoise | None = None,
) -> Scenario:
    """SPEC section 11: the fruit at (50, -37, 340) mm in the start camera frame, static, ideal sensors.

    ``fruit_radius_m`` defaults to r_a (the radius the servo assumes); pass another to test eq. 7's
    sensitivity to it.
    """
    q0 = np.deg2rad(PAPER_START_Q_DEG)
    return Scenario(
        "paper-nonsingular", q0, fruit_ahead_of_camera(arm, cfg, q0, np.array(PAPER_FRUIT_IN_CAM_M)),
        cfg.depth.fruit_radius_m if fruit_radius_m is None else fruit_radius_m,
        noise or PointSensorNoise(), seed,
    )


POINT_SCENARIOS = {"paper-nonsingular": paper_nonsingular}


# --- MuJoCo scenarios -----------------------------------------------------------------------------

# A start whose servo path crosses the wrist singularity (q5 passes 0) halfway to the fruit.
SINGULAR_START_Q_DEG = (-8.21, 78.16, -113.88, 35.71, 39.48, 29.87)
SINGULAR_FRUIT_IN_CAM_M = (0.0561, 0.0003, 0.340)


@dataclass(frozen=True, slots=True)
class SimScenario:
    """A MuJoCo trial: start pose, orchard layout (``apples[0]`` is the target), pushes, laser, seed."""

    name: str
    q0_rad: Array
    layout: SceneLayout
    pushes: tuple[Push, ...]
    laser: LaserNoise
    seed: int

    def make_sim(self, arm: Arm, cfg: FruitservoConfig, render: bool = True) -> MujocoSim:
        """Build, compile and start the scene; close the returned simulator when done."""
        from fruitservo.sim.scene import build_scene
        from fruitservo.sim.world import MujocoSim

        spec, handles = build_scene(arm.urdf_path, cfg, self.layout)
        return MujocoSim(spec.compile(), handles, cfg, self.q0_rad, self.laser, self.pushes,
                         np.random.default_rng([self.seed, 1]), render)


def _random_pushes(rng: np.random.Generator, body: str) -> tuple[Push, ...]:
    """One slow push during alignment and one during approach, random direction and strength."""
    pushes = []
    for start_range, duration_range in (((0.3, 1.0), (0.8, 1.4)), ((1.5, 2.0), (0.6, 1.0))):
        angle = rng.uniform(0.0, 2.0 * np.pi)
        force = rng.uniform(0.1, 0.25)
        pushes.append(Push(body, float(rng.uniform(*start_range)), float(rng.uniform(*duration_range)),
                           (float(force * np.cos(angle)), float(force * np.sin(angle)), 0.0)))
    return tuple(pushes)


def sim_scenario(name: str, arm: Arm, cfg: FruitservoConfig, seed: int = 0) -> SimScenario:
    """A named MuJoCo scenario, randomised by ``seed`` (fruit radius, colours, leaves, light, pushes)."""
    rng = np.random.default_rng([seed, 0])
    singular = name == "paper-singular"
    q0 = np.deg2rad(SINGULAR_START_Q_DEG if singular else PAPER_START_Q_DEG)
    fruit_cam = np.array(SINGULAR_FRUIT_IN_CAM_M if singular else PAPER_FRUIT_IN_CAM_M)
    if name not in SIM_SCENARIOS:
        raise ValueError(f"unknown scenario {name!r}: one of {', '.join(SIM_SCENARIOS)}")
    T_world_cam = arm.T_base_ee(q0) @ T_from_xyz_rpy(cfg.hand_eye.xyz_m, cfg.hand_eye.rpy_rad)
    radius = float(np.clip(rng.normal(cfg.depth.fruit_radius_m, 0.002), cfg.depth.fruit_radius_m - 0.005,
                           cfg.depth.fruit_radius_m + 0.005))
    orchard = name == "orchard"
    layout = tree_layout(T_world_cam, transform_point(T_world_cam, fruit_cam), radius, rng,
                         n_other_apples=5 if orchard else 2, n_leaves=45 if orchard else 25, occlude=orchard,
                         f_px=cfg.camera.f_px)
    pushes = _random_pushes(rng, "apple0") if name == "disturbed" else ()
    return SimScenario(name, q0, layout, pushes, SIM_LASER, seed)


SIM_SCENARIOS = ("paper-nonsingular", "paper-singular", "disturbed", "orchard")
