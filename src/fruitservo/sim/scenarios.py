"""Named, seeded scenarios for the point engine (SPEC section 11)."""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.geometry import Array, T_from_xyz_rpy, transform_point
from fruitservo.robot.arm import Arm
from fruitservo.sim.point import PointSensorNoise, PointSim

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
