"""The image-based laws of the paper as pure functions (eq. 2, 4, 7, 8, 12).

Units: pixel quantities end in ``_px``; depths and speeds are SI (m, m/s) at every edge. The z
law (eq. 8) is defined in mm inside ``approach_speed`` only.
"""

from __future__ import annotations

import math

import numpy as np

from fruitservo.geometry import Array


def interaction_matrix(du_px: float, dv_px: float, z_m: float, f_px: float) -> Array:
    """Interaction matrix of s = [du, dv, z] for the camera's linear velocity (paper eq. 2).

    ``L @ [v_x, v_y, v_z]`` gives [du_dot (px/s), dv_dot (px/s), approach rate (m/s)] for a
    static point at depth ``z_m``. Rows 1-2 are the standard point-feature rows; the third row
    is the paper's ``+1``: its third feature rate is the approach speed, so positive ``v_z``
    moves the camera towards the fruit and the depth itself falls as ``dz/dt = -v_z``.
    """
    return np.array(
        [
            [-f_px / z_m, 0.0, du_px / z_m],
            [0.0, -f_px / z_m, dv_px / z_m],
            [0.0, 0.0, 1.0],
        ]
    )


def pd_camera_velocity(
    error_px: Array, error_rate_px_s: Array, z_m: float, v_z_m_s: float, f_px: float,
    kp: tuple[float, float, float], kd: tuple[float, float, float], du_px: float, dv_px: float,
) -> Array:
    """Camera linear velocity v_c = L^-1 (Kp s~ + Kd ds~/dt) in the camera frame, m/s (paper eq. 4).

    ``error_px`` is the image part of s~ = s* - s (so [-du, -dv] for s* = 0) and
    ``error_rate_px_s`` its time derivative. The z row carries the approach speed ``v_z_m_s``
    from eq. 8 (the z gains of Kp and Kd are zero in the paper), and solving the full system
    makes v_x, v_y cancel the image drift that this approach causes (the du/z, dv/z terms).
    """
    rate_u = kp[0] * error_px[0] + kd[0] * error_rate_px_s[0]
    rate_v = kp[1] * error_px[1] + kd[1] * error_rate_px_s[1]
    # L is triangular: back-substitution gives L^-1 [rate_u, rate_v, v_z] exactly.
    return np.array([
        -(z_m / f_px) * (rate_u - du_px / z_m * v_z_m_s),
        -(z_m / f_px) * (rate_v - dv_px / z_m * v_z_m_s),
        v_z_m_s,
    ])


def approach_speed(z_m: float, z_star_m: float, gain_mm_s: float) -> float:
    """Approach speed v_z = a ln(z - z* + 1) with z in mm, returned in m/s (paper eq. 8).

    At or inside ``z_star_m`` the speed is 0: the law never drives the camera past the goal.
    """
    dz_mm = (z_m - z_star_m) * 1000.0
    if not dz_mm > 0.0:
        return 0.0
    return gain_mm_s * math.log(dz_mm + 1.0) / 1000.0


def finishing_gain(v_z_m_s: float, z_m: float, z_to_m: float, gain_max_s: float) -> float:
    """Lateral gain that closes the image error as fast, relatively, as the depth error to ``z_to_m`` closes, 1/s.

    g = v_z / (z - z_to), capped at ``gain_max_s``; once the depth is at z_to, the cap. Used as
    max(K_p, g) on the du, dv rows of eq. 4 (our addition): with the paper's gains alone the
    lateral error decays at K_p ~ 0.8 /s while the log law (eq. 8) closes the last millimetres of
    depth at ~a /mm, so about 1 mm of lateral error is left when z reaches z*. With g the two
    errors shrink in proportion and reach zero together; far from the fruit g < K_p and eq. 4 is
    unchanged. z_to is z*, or with ``fast`` the depth its profile heads for (z*, or a depth where it
    waits: the whole outline kept while the laser cannot be on the fruit, the radius hold, ...).
    """
    dz = z_m - z_to_m
    if not dz > 0.0:
        return gain_max_s
    return min(gain_max_s, max(0.0, v_z_m_s) / dz)


def retreat_speed(z_m: float, z_star_m: float, gain_mm_s: float) -> float:
    """Inside z* the speed that backs the camera out again, m/s (negative), 0 outside (our addition).

    Eq. 8 never pulls back, so a camera carried past z* (by a damped, near-singular solution that
    couples the lateral motion into z, or by braking) stays there. This continues the log law
    through z* with its own slope there, v_z = a (z - z*) (a per mm, z in mm).
    """
    dz_mm = (z_m - z_star_m) * 1000.0
    return gain_mm_s * dz_mm / 1000.0 if dz_mm < 0.0 else 0.0


def image_error(du_px: float, dv_px: float) -> float:
    """Image error e = sqrt(du^2 + dv^2), px (the error that decides the stage)."""
    return math.hypot(du_px, dv_px)


def transition_weight(e_px: float, delta_m_px: float, delta_n_px: float) -> float:
    """Dynamic weight w = (e - delta_m) / (delta_n - delta_m), clipped to [0, 1] (paper eq. 12).

    1 at the outer edge of the transition zone (all radius depth), 0 at the inner edge (all laser).
    """
    return min(1.0, max(0.0, (e_px - delta_m_px) / (delta_n_px - delta_m_px)))


def filtered_derivative(
    previous_value: Array, previous_rate: Array, value: Array, dt_s: float, tau_s: float
) -> Array:
    """Backward difference of ``value`` through a first-order low-pass of time constant ``tau_s``.

    Used for the D term of eq. 4: frame-to-frame pixel noise is amplified by 1/dt in a raw
    difference; the filter keeps its bandwidth near 1/tau. ``tau_s = 0`` gives the raw difference.
    """
    raw = (np.asarray(value) - np.asarray(previous_value)) / dt_s
    alpha = tau_s / (tau_s + dt_s)
    return alpha * np.asarray(previous_rate) + (1.0 - alpha) * raw
