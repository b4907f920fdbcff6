"""Point simulator: the fast closed-loop engine for tests and campaigns.

A spherical fruit in the world (slow pushes hold it off its rest place quasi-statically); the arm integrates the commanded joint velocities with one
control period of delay (a command computed at cycle k moves the arm during cycle k + 1); the
camera sees the sphere analytically, unless one of the arm's own links hides it (URDF collision
geometry); the laser measures the distance along its beam to the
sphere's surface. Randomness comes from the caller's seeded generator only.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.control.servo import FruitObservation
from fruitservo.geometry import Array, invert_T, transform_point
from fruitservo.robot.arm import Arm
from fruitservo.sim.disturbance import Push, quasi_static_offset
from fruitservo.sim.sensors import LaserNoise, SensorFrame

# A 0.35 kg apple on an 8 cm stem-and-fruit lever resists a slow sideways push like a spring of m g / L.
FRUIT_STIFFNESS_N_M = 45.0


@dataclass(frozen=True, slots=True, kw_only=True)
class PointSensorNoise:
    """Sensor imperfections of the point engine (all off by default)."""

    pixel_sigma_px: float = 0.0      # Gaussian noise on u, v
    radius_sigma_px: float = 0.0     # Gaussian noise on r
    laser: LaserNoise = LaserNoise()
    laser_background_m: float | None = None  # what a beam that misses the fruit reads (None: nothing)


def project_sphere(c_cam_m: Array, radius_m: float, f_px: float, u0_px: float, v0_px: float) -> tuple[float, float, float] | None:
    """What the perception chain reports for a sphere, px; ``None`` when the camera is behind or inside it.

    The sphere fit (``perception.segment``) recovers the projection of the fruit's centre and the
    radius for which eq. 7 is exact, f R / z; the point engine gives the same, so the two engines
    differ only by what rendering and segmentation add.
    """
    x, y, z = (float(a) for a in c_cam_m)
    if z <= radius_m or x * x + y * y + z * z <= radius_m * radius_m:
        return None
    return f_px * x / z + u0_px, f_px * y / z + v0_px, f_px * radius_m / z


def laser_range_to_sphere(c_cam_m: Array, radius_m: float, laser_offset_m: tuple[float, float]) -> float | None:
    """Distance along a beam parallel to z_c through ``laser_offset_m`` to the sphere's surface, m."""
    dx, dy = float(c_cam_m[0]) - laser_offset_m[0], float(c_cam_m[1]) - laser_offset_m[1]
    rho_sq = dx * dx + dy * dy
    if rho_sq >= radius_m * radius_m:
        return None
    distance = float(c_cam_m[2]) - math.sqrt(radius_m * radius_m - rho_sq)
    return distance if distance > 0.0 else None


class PointSim:
    """Closed-loop point engine around one arm, one fruit and one seeded generator."""

    def __init__(
        self, arm: Arm, cfg: FruitservoConfig, q0_rad: Array, fruit_world_m: Array, fruit_radius_m: float,
        noise: PointSensorNoise, rng: np.random.Generator, pushes: tuple[Push, ...] = (),
        fruit_stiffness_n_m: float = FRUIT_STIFFNESS_N_M,
    ) -> None:
        self.arm, self.cfg, self.noise, self.rng = arm, cfg, noise, rng
        self.pushes, self.fruit_stiffness_n_m = pushes, fruit_stiffness_n_m
        self.T_ee_cam = cfg.hand_eye.T_ee_cam
        self.fruit_world_m = np.asarray(fruit_world_m, dtype=float)
        self.fruit_radius_m = fruit_radius_m
        self.q = np.asarray(q0_rad, dtype=float).copy()
        self.t_s = 0.0
        self._qd_pending = np.zeros(arm.n_joints)

    def T_world_cam(self) -> Array:
        """Camera pose in the world (the arm base is the world here)."""
        return self.arm.T_base_ee(self.q) @ self.T_ee_cam

    def sense(self) -> SensorFrame:
        """Camera observation, laser range and joint angles now, with the truth."""
        cam = self.cfg.camera
        fruit = self.fruit_world_m + quasi_static_offset(self.pushes, self.t_s, self.fruit_stiffness_n_m)
        T_world_cam = self.T_world_cam()
        c_cam = transform_point(invert_T(T_world_cam), fruit)
        observation = None
        projected = project_sphere(c_cam, self.fruit_radius_m, cam.f_px, cam.u0_px, cam.v0_px)
        if projected is not None and not self.arm.hides(self.q, T_world_cam[:3, 3], fruit, self.fruit_radius_m):
            u, v, r = projected
            u += self.noise.pixel_sigma_px * self.rng.standard_normal()
            v += self.noise.pixel_sigma_px * self.rng.standard_normal()
            r += self.noise.radius_sigma_px * self.rng.standard_normal()
            if 0.0 <= u < cam.width_px and 0.0 <= v < cam.height_px and r > 0.0:
                observation = FruitObservation(u, v, r)
        return SensorFrame(self.t_s, observation, self._laser(c_cam), self.q.copy(), c_cam)

    def _laser(self, c_cam: Array) -> float | None:
        distance = laser_range_to_sphere(c_cam, self.fruit_radius_m, self.cfg.depth.laser_offset_m)
        return self.noise.laser.corrupt(self.noise.laser_background_m if distance is None else distance, self.rng)

    def apply(self, qd_command_rad_s: Array) -> None:
        """Send a command: the arm moves one period on the previous command, then takes this one."""
        dt = self.cfg.control.period_s
        self.q = self.q + self._qd_pending * dt
        self._qd_pending = np.asarray(qd_command_rad_s, dtype=float).copy()
        self.t_s += dt

    @property
    def at_rest(self) -> bool:
        """True when the arm has no motion left to execute."""
        return not np.any(self._qd_pending)
