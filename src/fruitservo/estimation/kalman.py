"""Kalman filter of the fruit-centre depth from laser ranges.

State: the depth z (m) of the fruit centre along the optical axis. Prediction uses the camera's
own displacement along z_c since the last cycle (control input, from forward kinematics);
process noise covers the fruit's own motion. Measurements are laser-derived centre depths;
a measurement is refused (the filter only predicts) when it is not finite or fails the
innovation gate.
"""

from __future__ import annotations

import enum
import math
from dataclasses import dataclass


class Refusal(enum.StrEnum):
    """Why a laser measurement was not used."""

    NONE = "none"
    MISSING = "missing"
    NOT_FINITE = "not finite"
    OUT_OF_RANGE = "out of range"
    OFF_FRUIT = "off fruit"
    ON_ARM = "on the arm's own links"
    GATED = "innovation gate"


@dataclass(frozen=True, slots=True)
class DepthBelief:
    """Gaussian belief of the depth: mean (m) and variance (m^2)."""

    z_m: float
    var_m2: float


def predict(belief: DepthBelief, camera_advance_m: float, dt_s: float, process_sigma_m_s: float) -> DepthBelief:
    """Prediction: the depth falls by how far the camera moved along z_c; variance grows by q^2 dt."""
    return DepthBelief(belief.z_m - camera_advance_m, belief.var_m2 + process_sigma_m_s**2 * dt_s)


def update(belief: DepthBelief, z_measured_m: float, sigma_m: float, gate_sigmas: float) -> tuple[DepthBelief, Refusal]:
    """Measurement update with a Mahalanobis gate; returns the belief and why a reading was refused."""
    if not math.isfinite(z_measured_m):
        return belief, Refusal.NOT_FINITE
    innovation = z_measured_m - belief.z_m
    s = belief.var_m2 + sigma_m**2
    if innovation * innovation > gate_sigmas**2 * s:
        return belief, Refusal.GATED
    gain = belief.var_m2 / s
    return DepthBelief(belief.z_m + gain * innovation, (1.0 - gain) * belief.var_m2), Refusal.NONE


class LaserDepthFilter:
    """The filter's state across cycles: the belief (``None`` until a first reading) and a re-seed rule.

    After ``reseed_after`` consecutive gated readings (the fruit was pushed, or the belief drifted)
    the next valid reading re-seeds the filter instead of being refused forever.
    """

    def __init__(self, sigma_m: float, process_sigma_m_s: float, gate_sigmas: float, reseed_after: int = 5) -> None:
        self.sigma_m, self.process_sigma_m_s, self.gate_sigmas = sigma_m, process_sigma_m_s, gate_sigmas
        self.reseed_after = reseed_after
        self.belief: DepthBelief | None = None
        self.t_updated_s = math.nan  # stamp of the last accepted reading
        self._gated_in_row = 0

    def predict(self, camera_advance_m: float, dt_s: float) -> None:
        """Move the belief by the camera's own advance along z_c (m) over ``dt_s``."""
        if self.belief is not None:
            self.belief = predict(self.belief, camera_advance_m, dt_s, self.process_sigma_m_s)

    def shift(self, dz_m: float) -> None:
        """Move the belief by ``dz_m`` without changing its variance (the depth's reference moved)."""
        if self.belief is not None:
            self.belief = DepthBelief(self.belief.z_m + dz_m, self.belief.var_m2)

    def update(self, z_measured_m: float, t_s: float) -> Refusal:
        """Fold in one laser-derived centre depth (m) taken at ``t_s``; returns why it was refused, if it was."""
        if not math.isfinite(z_measured_m):
            return Refusal.NOT_FINITE
        if self.belief is None or self._gated_in_row >= self.reseed_after:
            self.belief, self._gated_in_row = DepthBelief(z_measured_m, self.sigma_m**2), 0
            self.t_updated_s = t_s
            return Refusal.NONE
        self.belief, refusal = update(self.belief, z_measured_m, self.sigma_m, self.gate_sigmas)
        if refusal is Refusal.GATED:
            self._gated_in_row += 1
        else:
            self._gated_in_row, self.t_updated_s = 0, t_s
        return refusal

    def depth_m(self, t_s: float, max_age_s: float) -> float | None:
        """Filtered depth, m, or ``None`` before the first reading or when the last one is older than ``max_age_s``."""
        if self.belief is None or not t_s - self.t_updated_s <= max_age_s:
            return None
        return self.belief.z_m
