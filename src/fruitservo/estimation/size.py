"""The fruit's radius estimated online from the image radius and the laser together.

Eq. 7 (z = f r_a / r) and the laser's surface-to-centre conversion both assume the mean radius
r_a, so a fruit of another size is reached off in depth by about its radius minus r_a. Once the
laser spot is on the fruit the two sensors see the same sphere in two ways:

    r = f R / Z                            (the cone fit's radius, px)
    d = Z - sqrt(R^2 - rho(Z)^2)           (the beam's range to the surface, m)

with rho(Z)^2 = (du Z / f - o_x)^2 + (dv Z / f - o_y)^2 the beam's distance from the centre
(beam parallel to the optical axis through (o_x, o_y)). Substituting R = (r / f) Z and squaring
gives a quadratic in Z, so each cycle yields one measurement of R and of Z. ``FruitSize`` fuses
the R measurements of many cycles (inverse-variance weights, starting from the prior r_a) and
gates out those that disagree with it (a leaf in the beam, a poor fit).
"""

from __future__ import annotations

import math
from dataclasses import dataclass

PLAUSIBLE_RADIUS_M = (0.015, 0.10)  # no apple (or other tree fruit a servo would pick) outside this


@dataclass(frozen=True, slots=True)
class SizeMeasurement:
    """One cycle's radius R and centre depth Z (m), with the radius's standard deviation (m)."""

    radius_m: float
    depth_m: float
    sigma_m: float


def sphere_from_radius_and_range(
    r_px: float, range_m: float, du_px: float, dv_px: float, f_px: float, laser_offset_m: tuple[float, float],
) -> tuple[float, float] | None:
    """(R, Z) of the sphere whose image radius is ``r_px`` and whose surface the beam meets at ``range_m``.

    Solves (1 - k^2 + a^2 + b^2) Z^2 - 2 (d + a o_x + b o_y) Z + (d^2 + o_x^2 + o_y^2) = 0 with
    k = r / f, a = du / f, b = dv / f, and keeps the root on the near side of the sphere
    (Z >= d, beam inside the outline). ``None`` when no sphere fits both readings.
    """
    k, a, b = r_px / f_px, du_px / f_px, dv_px / f_px
    ox, oy = laser_offset_m
    d = range_m
    qa = 1.0 - k * k + a * a + b * b
    qb = d + a * ox + b * oy
    qc = d * d + ox * ox + oy * oy
    disc = qb * qb - qa * qc
    if not (qa > 0.0 and disc >= 0.0):
        return None
    for z in ((qb - math.sqrt(disc)) / qa, (qb + math.sqrt(disc)) / qa):
        radius = k * z
        rho_sq = (a * z - ox) ** 2 + (b * z - oy) ** 2
        if z >= d and rho_sq <= radius * radius and abs(z - d - math.sqrt(radius * radius - rho_sq)) <= 1e-9 + 1e-6 * z:
            return radius, z
    return None


def measure_size(
    r_px: float, range_m: float, du_px: float, dv_px: float, f_px: float, laser_offset_m: tuple[float, float],
    r_sigma_px: float, range_sigma_m: float, beam_inside: float = 0.7,
) -> SizeMeasurement | None:
    """One measurement of the fruit's radius, its standard deviation propagated from the image radius's
    and the range's (central differences of ``sphere_from_radius_and_range``).

    ``None`` unless the solved sphere is plausible and has the beam within ``beam_inside`` of its
    radius from the centre: near the outline the range changes steeply with the beam's place, and
    a small error in the centre becomes a large one in R.
    """
    solved = sphere_from_radius_and_range(r_px, range_m, du_px, dv_px, f_px, laser_offset_m)
    if solved is None:
        return None
    radius, z = solved
    if not PLAUSIBLE_RADIUS_M[0] <= radius <= PLAUSIBLE_RADIUS_M[1]:
        return None
    rho = math.hypot(du_px * z / f_px - laser_offset_m[0], dv_px * z / f_px - laser_offset_m[1])
    if rho > beam_inside * radius:
        return None
    variance = 0.0
    for dr, dd in ((r_sigma_px, 0.0), (0.0, range_sigma_m)):
        hi = sphere_from_radius_and_range(r_px + dr, range_m + dd, du_px, dv_px, f_px, laser_offset_m)
        lo = sphere_from_radius_and_range(r_px - dr, range_m - dd, du_px, dv_px, f_px, laser_offset_m)
        if hi is None or lo is None:
            return None  # too close to the edge of the solvable region to trust
        variance += ((hi[0] - lo[0]) / 2.0) ** 2
    return SizeMeasurement(radius, z, math.sqrt(variance))


class FruitSize:
    """The fused radius of the fruit being picked: the prior r_a until measurements arrive.

    Gaussian fusion of a constant: the estimate is the inverse-variance weighted mean of the prior
    and the accepted measurements. A measurement more than ``gate_sigmas`` from the estimate is
    refused once ``min_samples`` have been accepted (before that the prior is too wide to gate).
    """

    def __init__(self, prior_m: float, prior_sigma_m: float, gate_sigmas: float, min_samples: int = 3) -> None:
        self.prior_m, self.prior_sigma_m = prior_m, prior_sigma_m
        self.gate_sigmas, self.min_samples = gate_sigmas, min_samples
        self._weight = 1.0 / (prior_sigma_m * prior_sigma_m)  # sum of 1 / sigma^2
        self._weighted_sum = prior_m * self._weight
        self.samples = 0
        self.refused = 0

    @property
    def radius_m(self) -> float:
        """The current estimate, m."""
        return self._weighted_sum / self._weight

    @property
    def sigma_m(self) -> float:
        """Its standard deviation, m."""
        return 1.0 / math.sqrt(self._weight)

    def update(self, m: SizeMeasurement) -> bool:
        """Fold in one measurement; False when it was gated out."""
        if self.samples >= self.min_samples:
            spread = math.sqrt(m.sigma_m * m.sigma_m + self.sigma_m * self.sigma_m)
            if abs(m.radius_m - self.radius_m) > self.gate_sigmas * spread:
                self.refused += 1
                return False
        w = 1.0 / max(m.sigma_m, 1e-6) ** 2
        self._weight += w
        self._weighted_sum += w * m.radius_m
        self.samples += 1
        return True
