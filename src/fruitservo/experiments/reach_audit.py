"""An independent check of the picks a campaign declared unreachable: are they really out of reach?

The servo decides with its own Gauss-Newton search (``robot.reach``). This audit rebuilds each
sampled pick from the campaign table (start pose and fruit from the draws) and searches again with
another method: SciPy's bounded trust-region least squares over the joint angles, from the start
pose and many random starts inside the limits, on residuals that hold the fruit at (0, 0, z*) in
the camera frame and penalise orientation drift beyond the allowed bound. The allowed set is the
servo's: joints ``limits.reach_margin_rad`` inside their limits, drift at most
``limits.reach_drift_rad``, smallest singular value at least ``limits.reach_min_sigma``, none of the arm's links
(by their collision geometry) inside the fruit, for any
fruit radius the prior admits (r_a -+ 2 sigma moves the goal along the line of sight) for a pick refused before
moving; for one refused after moving (the servo measured the fruit's size on the way and found it out of reach), for
the true radius.

``audit_outcomes`` grades a whole table against that search instead of against the servo's own
decisions: a pick counts as reachable when it was reached or when the search finds a goal pose for
the true fruit (its true radius, its true place), whatever status the servo gave it; a pick reached with one of the
arm's links through the fruit on the way (the table's ``link_in_fruit``) counts as not reached. A campaign's
summary takes the servo's word for which picks are out of reach (``unreachable``) and counts every
``blocked`` pick as a failure; this grading does neither.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.control.dls import camera_sigma_min
from fruitservo.control.nullspace import orientation_drift
from fruitservo.robot.arm import Arm

AUDIT_STARTS = 60          # random starts per pick and fruit size, besides the start pose
AUDIT_TOLERANCE_M = 0.001  # a solution puts the fruit within this of its goal place


@dataclass(frozen=True, slots=True)
class AuditResult:
    """How many sampled unreachable picks the independent search found a goal pose for."""

    sampled: int
    found_reachable: int
    seeds_found: tuple[int, ...]


def audit_unreachable(rows: list[dict], arm: Arm, cfg: FruitservoConfig, sample: int, seed: int = 0) -> AuditResult:
    """Search again, independently, for a goal pose of ``sample`` picks the table declares unreachable."""
    from fruitservo.experiments.campaign import moved
    from fruitservo.sim.scenarios import point_scenario

    unreachable = [r for r in rows if r["status"] == "unreachable"]
    rng = np.random.default_rng(seed)
    chosen = [unreachable[i] for i in sorted(rng.choice(len(unreachable), min(sample, len(unreachable)), replace=False))]
    found = []
    for row in chosen:
        scenario = point_scenario(str(row.get("scenario", "wide")), arm, cfg, int(row["seed"]), randomize=True)
        # refused before moving: on the first sighting, any plausible size; after moving: the size measured by then
        radii = (scenario.fruit_radius_m,) if moved(row) else cfg.depth.plausible_radii_m
        if _independent_goal_exists(arm, cfg, scenario.q0_rad, scenario.fruit_world_m, scenario.fruit_radius_m, radii,
                                    rng):
            found.append(int(row["seed"]))
    return AuditResult(len(chosen), len(found), tuple(found))


@dataclass(frozen=True, slots=True)
class OutcomeAudit:
    """A campaign table graded against the independent search: which picks it finds reachable, and how they ended."""

    picks: int
    reached_under_3mm: int
    failed_reachable: tuple[tuple[int, str], ...]     # (trial, status): not reached, the true goal reachable
    failed_out_of_reach: tuple[tuple[int, str], ...]  # (trial, status): not reached, no goal pose found either

    @property
    def reachable(self) -> int:
        """The picks reached, or not reached with a goal pose the search finds for the true fruit."""
        return self.picks - len(self.failed_out_of_reach)

    @property
    def share_reached_under_3mm(self) -> float:
        """Of the picks the search finds reachable, the share reached with an error under 3 mm."""
        return self.reached_under_3mm / self.reachable if self.reachable else float("nan")


def audit_outcomes(rows: list[dict], arm: Arm, cfg: FruitservoConfig, seed: int = 0) -> OutcomeAudit:
    """Every pick of a table that was not reached searched again for a goal pose of the true fruit; a reached
    pick is reachable by what it did."""
    from fruitservo.experiments.campaign import REACHED_WITHIN_MM
    from fruitservo.sim.scenarios import point_scenario

    rng = np.random.default_rng(seed)
    under = 0
    failed: list[tuple[int, str]] = []
    out: list[tuple[int, str]] = []
    for row in rows:
        if row["status"] == "reached" and not row.get("link_in_fruit"):
            under += float(row["error_mm"]) < REACHED_WITHIN_MM
            continue
        scenario = point_scenario(str(row.get("scenario", "wide")), arm, cfg, int(row["seed"]), randomize=True)
        radius = scenario.fruit_radius_m
        found = _independent_goal_exists(arm, cfg, scenario.q0_rad, scenario.fruit_world_m, radius, (radius,), rng)
        status = "reached with a link through the fruit" if row["status"] == "reached" else str(row["status"])
        (failed if found else out).append((int(row["trial"]), status))
    return OutcomeAudit(len(rows), under, tuple(failed), tuple(out))


def _independent_goal_exists(arm: Arm, cfg: FruitservoConfig, q0: np.ndarray, fruit_base: np.ndarray,
                             true_radius_m: float, radii_m: tuple[float, ...], rng: np.random.Generator) -> bool:
    """A goal pose for the fruit at any place the servo's first sighting puts it with one of ``radii_m`` (its depth
    scaled by that radius over the true one: eq. 7 with that radius), inside the allowed set."""
    from scipy.optimize import least_squares

    lim = cfg.limits
    T_ee_cam = cfg.hand_eye.T_ee_cam
    lo, hi = arm.limits.q_min_rad + lim.reach_margin_rad, arm.limits.q_max_rad - lim.reach_margin_rad
    max_drift = cfg.reach_drift_rad
    T0 = arm.T_base_ee(q0) @ T_ee_cam
    R0, p0 = T0[:3, :3], T0[:3, 3]
    sighting = R0.T @ (fruit_base - p0)
    goal = np.array([0.0, 0.0, cfg.control.z_star_m])

    def residual(q: np.ndarray, target: np.ndarray) -> np.ndarray:
        T = arm.T_base_ee(q) @ T_ee_cam
        cam = T[:3, :3].T @ (target - T[:3, 3])
        drift = float(np.linalg.norm(orientation_drift(R0, T[:3, :3])))
        return np.r_[cam - goal, 0.1 * max(0.0, drift - max_drift)]

    for radius in radii_m:
        target = p0 + R0 @ (sighting * radius / true_radius_m)
        for start in [np.clip(q0, lo, hi)] + [rng.uniform(lo, hi) for _ in range(AUDIT_STARTS)]:
            sol = least_squares(residual, start, bounds=(lo, hi), args=(target,), xtol=1e-10, ftol=1e-10, max_nfev=400)
            r = residual(sol.x, target)
            if (np.linalg.norm(r[:3]) < AUDIT_TOLERANCE_M and r[3] == 0.0
                    and camera_sigma_min(arm, T_ee_cam[:3, 3], sol.x, cfg.singularity.length_scale) >= lim.reach_min_sigma
                    and arm.link_inside(sol.x, [(target, radius)]) is None):
                return True
    return False


def audit_campaign(folder: Path, arm: Arm, cfg: FruitservoConfig, sample: int) -> AuditResult:
    """``audit_unreachable`` on the table of a campaign folder."""
    from fruitservo.experiments.campaign import read_table

    return audit_unreachable(read_table(folder / "trials.csv"), arm, cfg, sample)
