"""What a simulated engine's sensors give each cycle, and the laser's imperfections (engine-independent)."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from fruitservo.control.servo import FruitObservation
from fruitservo.geometry import Array


@dataclass(frozen=True, slots=True)
class SensorFrame:
    """What the sensors give at one instant, plus the ground truth for scoring."""

    t_s: float
    observation: FruitObservation | None  # engines that project analytically fill this ...
    laser_range_m: float | None
    q_rad: Array
    fruit_cam_m: Array  # ground truth: target fruit centre in the camera frame, m
    image: Array | None = None  # ... engines that render give an RGB frame instead
    image_t_s: float = float("nan")  # when that frame was taken (NaN: at t_s)


@dataclass(frozen=True, slots=True, kw_only=True)
class LaserNoise:
    """A range sensor's imperfections: Gaussian noise (m), chance of a missing reading, longest range (m)."""

    sigma_m: float = 0.0
    dropout: float = 0.0
    max_range_m: float = 2.0

    def corrupt(self, distance_m: float | None, rng: np.random.Generator) -> float | None:
        """The reading for a true distance (``None``: nothing in the beam): noisy, dropped or out of range."""
        if distance_m is None or (self.dropout > 0.0 and rng.random() < self.dropout):
            return None
        reading = distance_m + self.sigma_m * rng.standard_normal()
        return reading if 0.0 < reading <= self.max_range_m else None
