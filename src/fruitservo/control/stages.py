"""The three variants of the two-stage servo compared in the paper (its Fig. 10), and our ``fast``.

Each variant decides, from the image error, which depth feeds the interaction matrix and what
the approach speed v_z is. ``plan_depth_and_speed`` is a pure function of explicit inputs.
"""

from __future__ import annotations

import enum
from dataclasses import dataclass

from fruitservo.control.ibvs import approach_speed, transition_weight


class Method(enum.StrEnum):
    """The servo variants the paper compares."""

    TRADITIONAL = "traditional"      # no z motion until aligned, then laser approach
    DISCONTINUOUS = "discontinuous"  # z motion from radius depth, hard switch to laser at delta_m
    CONTINUOUS = "continuous"        # the paper's method: blended switch over the transition zone
    FAST = "fast"                    # ours: as continuous, with a time-optimal approach (control/approach.py)


class Stage(enum.StrEnum):
    """Where the image error puts the servo."""

    ALIGN = "align"            # e > delta_n (continuous) or e > delta_m (the others)
    TRANSITION = "transition"  # delta_m <= e <= delta_n, continuous variant only
    APPROACH = "approach"      # e < delta_m
    REPOSITION = "reposition"  # our addition: a joint move to a viewing pose before the servo proper starts


@dataclass(frozen=True, slots=True)
class DepthPlan:
    """Depth for the interaction matrix and approach speed for one cycle (m, m/s).

    ``v_z_radius_m_s`` and ``v_z_laser_m_s`` are eq. 8 on each depth source (``None`` where the
    source is not used or not available); ``weight`` is eq. 12's w (1 = all radius depth).
    ``laser_missing`` is true when the stage needs the laser and no estimate exists, in which case
    the plan holds v_z at 0 rather than approach blind.
    """

    stage: Stage
    z_m: float
    v_z_m_s: float
    weight: float
    v_z_radius_m_s: float | None
    v_z_laser_m_s: float | None
    laser_missing: bool


def classify_stage(method: Method, e_px: float, delta_m_px: float, delta_n_px: float) -> Stage:
    """Stage from the image error: the transition zone exists only in the continuous variant."""
    if e_px < delta_m_px:
        return Stage.APPROACH
    if method in (Method.CONTINUOUS, Method.FAST) and e_px <= delta_n_px:
        return Stage.TRANSITION
    return Stage.ALIGN


def plan_depth_and_speed(
    method: Method, e_px: float, z_radius_m: float, z_laser_m: float | None,
    delta_m_px: float, delta_n_px: float, z_star_m: float, gain_mm_s: float,
) -> DepthPlan:
    """Depth and v_z of one cycle for the chosen variant (paper eq. 7, 8, 9-12).

    - traditional: aligning uses the radius depth with v_z = 0; approaching uses the laser.
    - discontinuous: aligning moves in z on the radius depth; a hard switch to the laser at delta_m.
    - continuous: as discontinuous, plus the transition zone (eq. 10) where v_z = w v_z1 + (1 - w) v_z2
      (eq. 11, w from eq. 12) and the depth is blended with the same weight.
    - fast: the continuous plan; the servo replaces its v_z with the time-optimal profile's on the
      plan's depth (``control.approach``).

    The stage is a function of this cycle's image error alone, with no memory (the paper switches
    stages on e and names no hysteresis). So when the error grows past delta_m during the approach
    (the fruit pushed aside), the traditional variant is aligning again: v_z = 0 until e is back
    under delta_m, then it approaches on. The continuous variant goes back into its transition zone
    and keeps approaching at the blended speed instead.
    """
    stage = classify_stage(method, e_px, delta_m_px, delta_n_px)
    v_radius = approach_speed(z_radius_m, z_star_m, gain_mm_s)
    v_laser = None if z_laser_m is None else approach_speed(z_laser_m, z_star_m, gain_mm_s)
    if stage is Stage.ALIGN:
        v_z = 0.0 if method is Method.TRADITIONAL else v_radius
        return DepthPlan(stage, z_radius_m, v_z, 1.0, v_radius, v_laser, False)
    if z_laser_m is None or v_laser is None:
        # The laser is needed but has no estimate yet: keep aligning on the radius depth, no z motion
        # in the approach stage, the radius speed alone in the transition zone.
        v_z = v_radius if stage is Stage.TRANSITION else 0.0
        return DepthPlan(stage, z_radius_m, v_z, 1.0, v_radius, None, True)
    if stage is Stage.APPROACH:
        return DepthPlan(stage, z_laser_m, v_laser, 0.0, v_radius, v_laser, False)
    w = transition_weight(e_px, delta_m_px, delta_n_px)
    z = w * z_radius_m + (1.0 - w) * z_laser_m
    return DepthPlan(stage, z, w * v_radius + (1.0 - w) * v_laser, w, v_radius, v_laser, False)
