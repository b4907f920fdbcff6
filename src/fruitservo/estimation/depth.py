"""Depth of the fruit centre along the optical axis from the image radius and from the laser (eq. 7 and the beam's geometry)."""

from __future__ import annotations

import math


def radius_depth(r_px: float, f_px: float, fruit_radius_m: float) -> float:
    """Depth from the fruit's image radius, z_c = f r_a / r, m (paper eq. 7).

    Exact for a fruit of radius ``fruit_radius_m`` seen on the axis from far away; the error
    grows with the fruit's true radius minus r_a and as the fruit comes close.
    """
    return f_px * fruit_radius_m / r_px


def laser_centre_depth(
    range_m: float, du_px: float, dv_px: float, z_guess_m: float, f_px: float,
    laser_offset_m: tuple[float, float], fruit_radius_m: float,
) -> float | None:
    """Depth of the fruit centre from a laser range to the fruit's surface, m.

    The laser runs parallel to the optical axis through ``laser_offset_m`` (x, y in the camera
    frame). The fruit centre sits at (du, dv) z / f laterally; the beam meets the sphere
    sqrt(r_a^2 - rho^2) before the centre's depth, rho being the lateral distance from the beam to
    the centre (computed at ``z_guess_m``). Returns ``None`` when the beam would miss a fruit of
    radius r_a, i.e. the reading cannot be on the fruit.
    """
    x_m = du_px * z_guess_m / f_px - laser_offset_m[0]
    y_m = dv_px * z_guess_m / f_px - laser_offset_m[1]
    rho_sq = x_m * x_m + y_m * y_m
    if rho_sq >= fruit_radius_m * fruit_radius_m:
        return None
    return range_m + math.sqrt(fruit_radius_m * fruit_radius_m - rho_sq)
