"""``Servo.step``: one control cycle of the continuous two-stage visual servo.

From what the sensors say (a fruit observation or none, a laser range or none, joint angles and
a time stamp) it returns a joint-velocity command and a telemetry record. It never knows whether
it drives a simulated arm or a real one. Whatever the input, the command is finite and inside
the arm's speed and acceleration limits; on a fault, or once the goal is reached, it brakes to
rest inside the acceleration limit and says why through ``Status``.
"""

from __future__ import annotations

import enum
import math
from collections import deque
from collections.abc import Iterable, Iterator
from dataclasses import dataclass, field

import numpy as np

from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.control.approach import ApproachProfile, stopping_distance, view_keeping_depth
from fruitservo.control.dls import DampedJacobian
from fruitservo.control.ibvs import (
    filtered_derivative, finishing_gain, image_error, interaction_matrix, pd_camera_velocity, retreat_speed,
)
from fruitservo.control.inputs import ObservationCheck, check_observation, joint_vector, real_number
from fruitservo.control.limiter import JointLimiter
from fruitservo.control.nullspace import (
    feature_jacobian, joints_to_lock, orientation_drift, prioritized_joint_velocity, secondary_joint_velocity,
)
from fruitservo.control.reposition import JointMove, paced_joint_move, plan_joint_move
from fruitservo.control.stages import DepthPlan, Method, Stage, plan_depth_and_speed
from fruitservo.estimation.depth import laser_centre_depth, radius_depth
from fruitservo.estimation.kalman import LaserDepthFilter, Refusal
from fruitservo.estimation.size import FruitSize, measure_size
from fruitservo.estimation.steadiness import FruitSteadiness
from fruitservo.geometry import Array, distance_to_path, rot_about, tilted_about, transform_point
from fruitservo.robot.arm import Arm
from fruitservo.robot.reach import Reach, goal_pose, view_pose

NAN = math.nan
DT_RANGE = (0.25, 2.0)  # the measured interval a command lasts, in control periods, is held inside this
POSE_HISTORY = 8  # camera poses kept, to know where the camera was when an image was taken
BEAM_PAST_M = 0.005  # a link this far past a laser range still counts as what the beam met
BEAM_INSIDE = 0.85  # a radius measurement wants the laser spot within this share of the radius from the centre
HOLD_EDGE_PX = 10.0  # the hold depth keeps the whole fruit this far inside the image
HOLD_BAND_M = 0.03   # the hold starts counting this far before the hold depth
VIEW_GLOBAL_STARTS = 6  # viewing poses are also searched from this many seeded starts over the joint range
VIEW_TILT_RAD = math.radians(25.0)  # a measured fruit is also viewed along lines this far off its line of sight,
VIEW_TILT_AZIMUTHS = 6  # tilted towards this many directions around it
VIEW_MARGIN_PX = 60.0  # fast: the approach keeps the fruit's centre this far inside the image
STALL_REST_M_S = 0.005  # converge: a stalled depth ends the approach only with the camera slower than this
REST_WAIT_CYCLES = 10  # converge: the stop waits for the camera to come nearly to rest this many cycles at most (an
# arm near a singular pose, its null-space motion leaking into the image, may not)
HOLD_GAIN_S = 3.0    # approach to the hold depth as v_z = this x (z - z_hold), 1/s
REACH_LOOSENING = 0.8  # "unreachable" is decided with margins and sigma x this and drift / this
PRIORITY_DAMPING = 0.1  # damping of the task-priority solve, as a share of each matrix's largest singular value
CAMERA_SPEED_CHECKED = 0.8  # fast: a command is checked where it acts once over this share of the limit where the arm is now
CAMERA_SPEED_AHEAD = 2.0  # the wanted velocity is held inside the limit this many intervals further on as well
CAMERA_SPEED_TRIES = 3  # a command over the limit is taken again at most this many times
CAMERA_SPEED_MARGIN = 0.99  # each time aiming this far under the limit
BEND_STEP_M = 0.005  # fast: the approach path's bend is taken by steps of this length along it, m
RECHECK_DEPTH_SHARE = 0.05  # the fruit's two depths agree to this share of the laser's: its place is measured
MEASURED_LINE_M = 0.1  # a measured fruit's viewing line: through it and this far beyond it, away from the camera, m
MOVE_SAMPLE_S = 0.02  # a planned joint move is checked against the workspace box this often along its way, s


class Status(enum.StrEnum):
    """Why the servo is (or stopped) moving. Everything but RUNNING is final until ``reset``."""

    RUNNING = "running"
    REACHED = "reached"
    TARGET_LOST = "target lost"
    SENSOR_FAULT = "sensor fault"
    LIMIT = "limit"  # a joint, or the camera nearing the fruit, cannot stop inside its margin
    TIMEOUT = "timeout"
    UNREACHABLE = "unreachable"  # decided before moving: no allowed pose puts the camera at the goal
    BLOCKED = "blocked"  # the goal is in reach, the path to it is not (before moving, or once the fruit is measured)


@dataclass(frozen=True, slots=True)
class FruitObservation:
    """The locked fruit in the image: centre (u, v) and radius r in pixels, fit quality in [0, 1]."""

    u_px: float
    v_px: float
    r_px: float
    quality: float = 1.0
    t_s: float = NAN  # when the image was taken, on the servo's clock (NaN: at the step's own stamp)


@dataclass(frozen=True, slots=True)
class Telemetry:
    """One cycle's record. Depths in m, speeds in m/s, pixels in px; NaN where not computed."""

    t_s: float
    status: Status
    detail: str
    stage: Stage | None = None
    du_px: float = NAN
    dv_px: float = NAN
    e_px: float = NAN
    r_px: float = NAN
    z_radius_m: float = NAN
    z_laser_raw_m: float = NAN
    z_laser_m: float = NAN
    z_m: float = NAN            # depth the law used, predicted to when the command acts
    weight: float = NAN
    v_z_radius_m_s: float = NAN
    v_z_laser_m_s: float = NAN
    laser_refusal: Refusal = Refusal.MISSING
    v_cam_m_s: tuple[float, float, float] = (NAN, NAN, NAN)      # the law's camera velocity (eq. 4, 8)
    v_cam_cmd_m_s: tuple[float, float, float] = (NAN, NAN, NAN)  # what the limited joint command gives
    qd_rad_s: tuple[float, ...] = ()
    sigma_min: float = NAN
    lam: float = NAN
    radius_m: float = NAN        # fruit radius in use (R-hat, or r_a when fixed)
    radius_sigma_m: float = NAN  # its standard deviation (the prior's until measured)


@dataclass(slots=True)
class _ErrorMemory:
    """PD derivative memory: last image error s~ (px), its filtered rate (px/s) and stamp (s)."""

    error_px: Array | None = None
    rate_px_s: Array = field(default_factory=lambda: np.zeros(2))
    t_s: float = NAN


@dataclass(slots=True)
class _Wait:
    """A wait of the approach at a depth, for at most a given time from when the camera first comes within
    HOLD_BAND_M of it."""

    since_s: float = NAN

    def holds(self, z_m: float, z_wait_m: float, t_s: float, limit_s: float) -> bool:
        """Whether the approach still waits at ``z_wait_m``, the camera now at ``z_m`` (starting the clock there)."""
        if z_m <= z_wait_m + HOLD_BAND_M and math.isnan(self.since_s):
            self.since_s = t_s
        return not t_s - self.since_s > limit_s


@dataclass(slots=True)
class _Supervision:
    """Run bookkeeping: start, last sighting and laser, stall detection, final status."""

    t_start_s: float = NAN
    t_last_seen_s: float = NAN
    t_laser_missing_since_s: float = NAN
    z_best_m: float = math.inf
    stall_count: int = 0
    last_e_px: float = math.inf  # image error when the fruit was last seen
    lateral_best_m: float = math.inf  # smallest lateral error since the depth arrived
    depth_ok_count: int = 0  # cycles in a row with the depth within tolerance of z*
    radius_wait: _Wait = field(default_factory=_Wait)  # the approach waiting for the radius to be measured
    outline_wait: _Wait = field(default_factory=_Wait)  # fast: and for the laser's spot to reach the fruit
    steady_wait: _Wait = field(default_factory=_Wait)  # and for a swinging fruit to hold still
    lateral_stall_count: int = 0
    dropped_in_row: int = 0  # inputs refused in a row (stamps, joint vectors)
    moving_count: int = 0  # cycles the depth met the stop rule with the camera still moving
    status: Status = Status.RUNNING
    detail: str = ""


def _advance_joint_speeds(damped: DampedJacobian, axis_base: Array) -> Array:
    """u: the joint speeds (eq. 15 with eq. 16's damping) that 1 m/s of camera advance along ``axis_base`` (its optical
    axis in the base frame) takes, rad/s per m/s."""
    return damped.solve(np.concatenate([axis_base, np.zeros(3)])).qd_rad_s


def _fruit_span(places: list[tuple[Array, float]]) -> list[tuple[Array, float]]:
    """The fruit as spheres (centre, base frame, m; radius, m) wherever its size may put it on the line it was seen on:
    its ``places`` (centre, radius) for some radii and, between each two, places so close (at most half the smaller
    radius apart) that the spheres cover the cone the fruit's image spans."""
    places = sorted(places, key=lambda place: place[1])
    spheres = [places[0]]
    for (a, r_a), (b, r_b) in zip(places, places[1:]):
        steps = max(1, math.ceil(2.0 * float(np.linalg.norm(b - a)) / min(r_a, r_b)))
        spheres += [(a + (b - a) * k / steps, r_a + (r_b - r_a) * k / steps) for k in range(1, steps + 1)]
    return spheres


def _seen_in_base(T_base_cam: Array, du_px: float, dv_px: float, z_m: float, f_px: float) -> Array:
    """The point seen at (du, dv) px from the principal point at depth ``z_m``, in the base frame, m."""
    return transform_point(T_base_cam, np.array([du_px * z_m / f_px, dv_px * z_m / f_px, z_m]))


class Servo:
    """The paper's servo loop around one arm model and one configuration."""

    def __init__(self, arm: Arm, cfg: FruitservoConfig) -> None:
        self.arm, self.cfg = arm, cfg
        self.method = Method(cfg.control.method)
        self.T_ee_cam = cfg.hand_eye.T_ee_cam
        self._qd_max = arm.limits.qd_max_rad_s * cfg.limits.joint_speed_fraction
        self._limiter = JointLimiter(self._qd_max, cfg.limits.joint_accel_rad_s2, cfg.limits.joint_jerk_rad_s3)
        self._profile = ApproachProfile(cfg.fast, cfg.control.stop_tolerance_m)
        margin = cfg.limits.joint_margin_rad  # where a joint may come to rest: inside its limits by the margin
        self._rest_bounds = ((arm.limits.q_min_rad + margin).tolist(), (arm.limits.q_max_rad - margin).tolist())
        self.reset()

    def reset(self) -> None:
        """Forget everything: a new pick starts from rest."""
        d = self.cfg.depth
        self._laser = LaserDepthFilter(d.laser_sigma_m, d.process_sigma_m_s, d.gate_sigmas)
        self._size = FruitSize(d.fruit_radius_m, d.radius_prior_sigma_m, d.radius_gate_sigmas)
        self._poses: deque[tuple[float, Array]] = deque(maxlen=POSE_HISTORY)
        self._steadiness = FruitSteadiness(self.cfg.control.steady_window_s)
        self._memory = _ErrorMemory()
        self._sup = _Supervision()
        self._limiter.reset()
        self._profile.reset()
        self._t_prev_s = NAN
        self._dt_s = self.cfg.control.period_s  # the interval the present command lasts, measured
        self._T_base_cam_prev: Array | None = None
        self._R_start: Array | None = None  # the camera's orientation when the pick began (the drift's reference)
        self._reach: Reach | None = None  # the reachability decision, taken at the first sighting
        self._reach_confirmed = False  # and checked again once the fruit's size is measured
        self._reach_at_rest = False  # that check found no goal from the moving arm's pose: braking to search at rest
        self._fruit_base_m: Array | None = None  # fruit centre where it was last seen, base frame: dead reckoning
        self._seen_from_m: Array | None = None  # and the camera's place then
        self._move: JointMove | None = None  # the joint move to a viewing pose under way, if any
        self._view_to_measure = False  # that viewing pose's path is rehearsed again once the fruit is measured
        self._replan_why = ""  # why the rest of the path fails for the fruit as measured: braking to replan
        self._path_rechecked = False  # the rest of the path has been rehearsed for the fruit as measured

    @property
    def status(self) -> Status:
        """Current status (RUNNING until the run ends)."""
        return self._sup.status

    @property
    def fruit_radius_m(self) -> float:
        """The radius the laws use: the online estimate R-hat, or r_a with ``depth.radius_mode = "fixed"``."""
        return self._size.radius_m if self.cfg.depth.radius_mode == "estimate" else self.cfg.depth.fruit_radius_m

    @property
    def fruit_radius_sigma_m(self) -> float:
        """Standard deviation of ``fruit_radius_m`` (0 when fixed)."""
        return self._size.sigma_m if self.cfg.depth.radius_mode == "estimate" else 0.0

    @property
    def repositioning(self) -> bool:
        """Whether a joint move to a viewing pose is under way: the view sweeps, and a lock on the fruit does
        not survive it (the perception chain starts afresh; the viewing pose puts the fruit straight ahead)."""
        return self._move is not None

    @property
    def last_command(self) -> Array:
        """The last joint-velocity command, rad/s."""
        return self._limiter.qd_rad_s

    @property
    def _qd(self) -> Array:
        return self._limiter.state.qd_rad_s

    def step(
        self, observation: FruitObservation | None, laser_range_m: float | None, q_rad: Array, t_s: float
    ) -> tuple[Array, Telemetry]:
        """One control cycle: the joint-velocity command (rad/s) and its telemetry.

        Every argument is checked first (``control.inputs``): whatever is handed in, the call
        returns a finite command inside the limits and never raises.
        """
        t = real_number(t_s)
        q, why = joint_vector(q_rad, self.arm.n_joints)
        if t is None or (math.isfinite(self._t_prev_s) and t <= self._t_prev_s):
            why = f"time stamp {t_s!r} not finite or not after the last one"
        if t is None or q is None or why:
            return self._drop(why)
        self._sup.dropped_in_row = 0
        t_s = t
        period = self.cfg.control.period_s
        dt = t_s - self._t_prev_s if math.isfinite(self._t_prev_s) else period
        # The interval the command will last, as measured (a camera need not run at control.period_s):
        # speed steps, braking, the lead and the profiles all use it, held within DT_RANGE periods.
        self._dt_s = min(max(dt, DT_RANGE[0] * period), DT_RANGE[1] * period)
        self._t_prev_s = t_s
        if math.isnan(self._sup.t_start_s):
            self._sup.t_start_s = self._sup.t_last_seen_s = t_s

        T_base_ee, J = self.arm.kinematics(q, self.T_ee_cam[:3, 3])
        T_base_cam = T_base_ee @ self.T_ee_cam
        self._poses.append((t_s, T_base_cam))
        if self._R_start is None:
            self._R_start = T_base_cam[:3, :3].copy()
        prev = self._T_base_cam_prev
        motion_cam = np.zeros(3) if prev is None else prev[:3, :3].T @ (T_base_cam[:3, 3] - prev[:3, 3])
        self._T_base_cam_prev = T_base_cam
        self._laser.predict(float(motion_cam[2]), dt)

        if self._sup.status is not Status.RUNNING:
            return self._brake(t_s, Status.RUNNING, "")
        if t_s - self._sup.t_start_s > self.cfg.limits.max_duration_s:
            return self._brake(t_s, Status.TIMEOUT, f"no arrival within {self.cfg.limits.max_duration_s:g} s")
        joint = self._joint_near_limit(self._rest_joints(q))
        if joint is not None:
            return self._limit_stop(t_s, joint)
        if self._move is not None:
            if not self._move.done:
                return self._follow_move(t_s)
            self._end_move(t_s, T_base_cam)
        if self._replan_why:
            return self._replan(t_s, q, T_base_cam)
        if self._reach_at_rest:
            return self._search_reach_at_rest(t_s, q)
        cam = self.cfg.camera
        seen = None if observation is None else check_observation(observation, cam.width_px, cam.height_px, cam.f_px)
        cut = seen is not None and seen.ok and self._cut_by_arm(seen, t_s, q, T_base_cam)
        if seen is None or not seen.ok or cut:
            if self._fills_image(t_s):
                return self._servo(None, laser_range_m, t_s, q, T_base_cam, J)
            if cut or self._hidden_by_arm(t_s, q, T_base_cam):
                return self._servo(None, laser_range_m, t_s, q, T_base_cam, J, hidden=True)
            return self._not_seen(t_s, "target not seen" if seen is None else seen.reason)
        if self._reach is None and self.cfg.limits.reach_check:
            refusal = self._first_sighting(seen, q, T_base_cam)
            if refusal is not None:
                return self._brake(t_s, *refusal)
            if self._move is not None:
                return self._follow_move(t_s)
        return self._servo(seen, laser_range_m, t_s, q, T_base_cam, J)

    def _drop(self, why: str) -> tuple[Array, Telemetry]:
        """An input refused before any law (a stamp not after the last, joints that are no joint vector):
        the last command stands, with the reason; ``limits.max_dropped_inputs`` in a row is a sensor fault."""
        self._sup.dropped_in_row += 1
        if self._sup.dropped_in_row > self.cfg.limits.max_dropped_inputs or self._sup.status is not Status.RUNNING:
            return self._brake(self._t_prev_s, Status.SENSOR_FAULT, f"{self._sup.dropped_in_row} inputs refused in a "
                               f"row ({why})")
        return self._command_record(self._t_prev_s, Status.RUNNING, f"input dropped: {why}")

    def _first_sighting(self, seen: ObservationCheck, q: Array, T_base_cam: Array) -> tuple[Status, str] | None:
        """Before moving: None when the servo may go (straight on, or after the joint move it planned to a
        viewing pose), else why not (``UNREACHABLE`` or ``BLOCKED``). The straight path is kept when the
        rehearsal gets there for every plausible radius; a viewing pose that does is preferred to a
        straight path that fails for some of them; the pick is blocked only when the straight path fails
        for every plausible radius and no viewing pose will do (the rehearsal's fruit is where the first
        sighting puts it for each radius: a path that fails for the larger radii's deeper places gets
        there for the true fruit as often as not: in 7 of 8 `wide` picks once blocked for two of three). Where
        the straight path fails for every plausible radius and so does every viewing pose for all but one,
        ``limits.measure_at_view`` moves to the viewing pose whose path fails for fewest (the fruit straight
        ahead, where the laser measures its size at once) and the pick is rehearsed again there for the
        measured fruit (``_measured_path_fails``)."""
        try:
            self._reach = self._decide_reach(seen, q, T_base_cam)
        except np.linalg.LinAlgError as exc:  # a numerical failure must not end the process
            self._reach = Reach(False, f"the reachability search failed ({exc}): not moving")
        reposition = self.cfg.limits.reposition
        if not self._reach.reachable:
            self._move = self._plan_reposition(seen, q, T_base_cam, 1, anywhere=True) if reposition else None
            if self._move is None:
                return (Status.BLOCKED if self._reach.elsewhere else Status.UNREACHABLE), self._reach.reason
            return None
        blocked = self._blocked_paths(q, seen, T_base_cam)
        every_size = len(blocked) == len(self.cfg.depth.plausible_radii_m)
        if blocked and reposition:
            self._move = self._plan_reposition(seen, q, T_base_cam, 0 if len(blocked) == 1 else 1, len(blocked) > 1,
                                               measure=every_size and self.cfg.limits.measure_at_view)
        if self._move is None and every_size:  # whatever its size
            return Status.BLOCKED, blocked[0]
        return None

    def _blocked_paths(self, q_from: Array, seen: ObservationCheck | None, T_base_cam: Array) -> list[str]:
        """For each place the fruit may be at (``_candidate_places``): why the servo's path from ``q_from`` would
        not get there (none: an empty list)."""
        return [why for place, radius in self._candidate_places(seen, T_base_cam)
                if (why := self._rehearse(q_from, place, radius))]

    def _candidate_places(self, seen: ObservationCheck | None, T_base_cam: Array) -> list[tuple[Array, float]]:
        """(place in the base frame, m; radius, m) of the fruit: where ``seen`` from ``T_base_cam`` puts it for each
        plausible radius, or, once its size is measured, where it is measured to be."""
        if self._size_known():
            assert self._fruit_base_m is not None
            return [(self._fruit_base_m, self.fruit_radius_m)]
        assert seen is not None
        return [(self._fruit_base(seen, T_base_cam, radius), radius) for radius in self.cfg.depth.plausible_radii_m]

    def _plan_reposition(self, seen: ObservationCheck | None, q: Array, T_base_cam: Array, tolerated: int,
                         anywhere: bool, measure: bool = False) -> JointMove | None:
        """A joint move to a viewing pose (``limits.reposition``) from which the servo's path gets to the goal
        (rehearsed for each plausible radius, failing for at most ``tolerated`` of them), or None when no
        candidate does. The candidates, nearest first: the camera on the fruit's line of sight at the
        standoff from its nearest plausible place (the fruit straight ahead whatever its size), as the
        goal's roll and turned half a turn, searched from the present pose and the goal pose; the goal
        pose backed off along its optical axis to that standoff (the servo's path from there is the
        goal's); and only when none of those will do and the straight path is blocked (``anywhere``: for
        more sizes than one, or for the fruit as measured), line-of-sight poses searched from seeded starts over the
        whole joint range (other arm configurations: a long joint move past whatever is around the arm). Within each
        group the first that fails for no radius is taken, else the one that fails for fewest. With ``measure``, when none is within
        ``tolerated``, the candidate that fails for fewest radii (not all) is taken all the same, to be
        rehearsed again once the fruit is measured there."""
        lim, reach = self.cfg.limits, self._reach
        if reach is None or reach.q_goal_rad is None:
            return None
        chosen, q_view = None, None
        closest: tuple[int, JointMove, Array] | None = None  # the candidate that fails for fewest radii
        for group in (self._viewing_poses(seen, q, T_base_cam, reach.q_goal_rad, nearby=True),
                      self._viewing_poses(seen, q, T_base_cam, reach.q_goal_rad, nearby=False) if anywhere else ()):
            fewest = tolerated + 1
            for view in group:
                if not view.reachable or view.q_goal_rad is None:
                    continue
                move = plan_joint_move(q, self._qd, self._limiter.state.qdd_rad_s2, view.q_goal_rad, self._qd_max,
                                       lim.joint_accel_rad_s2, lim.joint_jerk_rad_s3)
                if move is None or self._move_fails(move, seen, T_base_cam):
                    continue
                failures = len(self._blocked_paths(view.q_goal_rad, seen, T_base_cam))
                if closest is None or failures < closest[0]:
                    closest = (failures, move, view.q_goal_rad)
                if failures < fewest:
                    chosen, q_view, fewest = move, view.q_goal_rad, failures
                if fewest == 0:
                    break
            if chosen is not None:
                break
        if chosen is None and measure and closest is not None and closest[0] < len(self.cfg.depth.plausible_radii_m):
            _, chosen, q_view = closest
            self._view_to_measure = True
        if q_view is not None and self.method is Method.FAST:  # the camera inside fast.speed_m_s on the way too
            chosen = paced_joint_move(q, self._qd, self._limiter.state.qdd_rad_s2, q_view, self._qd_max,
                                      lim.joint_accel_rad_s2, lim.joint_jerk_rad_s3, self._camera_speed,
                                      self.cfg.fast.speed_m_s, MOVE_SAMPLE_S)
        if chosen is not None:
            self._reach = Reach(True, "", reach.q_goal_rad, reach.drift_rad)
        return chosen

    def _viewing_poses(self, seen: ObservationCheck | None, q: Array, T_base_cam: Array, q_goal: Array,
                       nearby: bool) -> Iterator[Reach]:
        """The candidate viewing poses of ``_plan_reposition``, searched one at a time as they are asked for:
        ``nearby``, from the present pose and the goal pose (and the goal pose backed off), else from seeded
        starts over the whole joint range. The line they look along: through the fruit's places for the smallest and
        the largest plausible radius, or, once its size is measured, from the camera through its place and then (the
        fruit's place known, it need not be seen along the line it was seen on) lines through it VIEW_TILT_RAD off that
        one: the approach from another side, where the arm's links keep clear of the fruit or its joints of their
        limits."""
        lim, length_scale = self.cfg.limits, self.cfg.singularity.length_scale
        places = sorted(self._candidate_places(seen, T_base_cam), key=lambda place: place[1])
        near, far = places[0][0], places[-1][0]
        if len(places) == 1:
            line = near - T_base_cam[:3, 3]
            far = near + MEASURED_LINE_M * line / np.linalg.norm(line)
        axis = (far - near) / np.linalg.norm(far - near)
        R_goal = (self.arm.T_base_ee(q_goal) @ self.T_ee_cam)[:3, :3]
        tilts = [np.eye(3)] + (tilted_about(axis, VIEW_TILT_RAD, VIEW_TILT_AZIMUTHS) if len(places) == 1 else [])
        rng = np.random.default_rng(0)  # the same candidates for the same sighting: the decision is repeatable
        starts = [q, q_goal] if nearby else [rng.uniform(self.arm.limits.q_min_rad, self.arm.limits.q_max_rad)
                                             for _ in range(VIEW_GLOBAL_STARTS)]
        for R_tilt in tilts:
            for start in starts:
                for roll in (0.0, math.pi):
                    yield view_pose(self.arm, self.T_ee_cam, [start], near, near + R_tilt @ (far - near),
                                    lim.reposition_standoff_m, rot_about(R_tilt @ axis, roll) @ R_tilt @ R_goal,
                                    lim.reach_margin_rad, lim.reach_min_sigma, length_scale)
        if nearby:
            yield goal_pose(self.arm, self.T_ee_cam, q_goal, near, lim.reposition_standoff_m, lim.reach_margin_rad,
                            self.cfg.reach_drift_rad, lim.reach_min_sigma, length_scale)

    def _follow_move(self, t_s: float) -> tuple[Array, Telemetry]:
        """One cycle of the joint move to the viewing pose: its speed, inside the same limits as every command."""
        assert self._move is not None
        ctl = self.cfg.control
        self._limiter.follow(*self._move.next_command(self._dt_s, ctl.actuation_delay_cycles * self._dt_s))
        left = self._move.duration_s - self._move.elapsed_s
        return self._command_record(t_s, Status.RUNNING, f"moving to a viewing pose, {left:.2f} s left",
                                    {"stage": Stage.REPOSITION})

    def _end_move(self, t_s: float, T_base_cam: Array) -> None:
        """At the viewing pose the servo starts afresh: the orientation drift counts from here, and the fruit
        has ``lost_timeout_s`` to show up."""
        self._move = None
        self._R_start = T_base_cam[:3, :3].copy()
        self._sup.t_last_seen_s = t_s
        self._memory = _ErrorMemory()
        self._steadiness.reset()

    def _fruit_base(self, seen: ObservationCheck, T_base_cam: Array, radius_m: float) -> Array:
        """Where a sighting puts a fruit of ``radius_m`` (eq. 7 for its depth), in the base frame, m."""
        cam = self.cfg.camera
        return _seen_in_base(T_base_cam, seen.u_px - cam.u0_px, seen.v_px - cam.v0_px,
                             radius_depth(seen.r_px, cam.f_px, radius_m), cam.f_px)

    def _decide_reach(self, seen: ObservationCheck, q: Array, T_base_cam: Array) -> Reach:
        """Whether any allowed pose puts the camera at the goal, for the fruit where its first sighting
        puts it with any plausible radius: unreachable only when none does."""
        lim, max_drift = self.cfg.limits, self.cfg.reach_drift_rad
        places = [self._fruit_base(seen, T_base_cam, radius) for radius in self.cfg.depth.plausible_radii_m]
        decisions = []
        for fruit_base in places:
            reach = goal_pose(self.arm, self.T_ee_cam, q, fruit_base, self.cfg.control.z_star_m, lim.reach_margin_rad,
                              max_drift, lim.reach_min_sigma, self.cfg.singularity.length_scale)
            if reach.reachable:
                return reach
            decisions.append(reach)
        elsewhere = next((d for d in decisions if d.elsewhere), None)
        if elsewhere is not None:
            return elsewhere
        # Out of reach only when even looser bounds reach none of the fruit's plausible places: the
        # sighting is noisy, and a goal at the edge of the allowed set is one the servo should not try.
        for fruit_base in places:
            loose = goal_pose(self.arm, self.T_ee_cam, q, fruit_base, self.cfg.control.z_star_m,
                              REACH_LOOSENING * lim.reach_margin_rad, max_drift / REACH_LOOSENING,
                              REACH_LOOSENING * lim.reach_min_sigma, self.cfg.singularity.length_scale)
            if loose.reachable or loose.elsewhere:
                return Reach(False, f"the goal is at the edge of the allowed poses ({decisions[0].reason})", None,
                             loose.drift_rad, elsewhere=True)
        return decisions[0]

    def _size_known(self) -> bool:
        """Whether the fruit's size is known well: ``FruitSize.min_samples`` measurements taken; with a fixed radius,
        once a filtered laser depth has placed the fruit of that radius."""
        return (self._size.samples >= self._size.min_samples if self.cfg.depth.radius_mode == "estimate"
                else self._laser.belief is not None)

    def _size_just_measured(self) -> bool:
        """True once, in the cycle the fruit's size is first known well (``_size_known``), on a pick the reach check
        let go."""
        known = self._size_known()
        if not known or self._reach is None or not self._reach.reachable or self._reach_confirmed:
            return False
        self._reach_confirmed = True
        return True

    def _measured_out_of_reach(self, q: Array, restarts: bool = True) -> str:
        """Why the goal for the fruit where it is now measured to be (its size known) is out of reach even by the
        loosened bounds, or ''. The first sighting let the pick go if any plausible size put the goal in reach;
        a fruit at the edge of the arm's reach can turn out to be out of it once its size, and so its depth, is
        measured, and the servo would go on to the edge and lose it there. Without ``restarts``, from the present
        pose only (``goal_pose``): the search a cycle can afford while the arm moves."""
        assert self._fruit_base_m is not None
        lim = self.cfg.limits
        loose = goal_pose(self.arm, self.T_ee_cam, q, self._fruit_base_m, self.cfg.control.z_star_m,
                          REACH_LOOSENING * lim.reach_margin_rad, self.cfg.reach_drift_rad / REACH_LOOSENING,
                          REACH_LOOSENING * lim.reach_min_sigma, self.cfg.singularity.length_scale, restarts)
        if loose.reachable or loose.elsewhere:
            return ""
        return (f"measured at {self.fruit_radius_m * 1000:.0f} mm radius, the fruit is out of reach: {loose.reason} "
                "(stopped after moving)")

    def _search_reach_at_rest(self, t_s: float, q: Array, record: dict | None = None) -> tuple[Array, Telemetry]:
        """The search from the moving arm's pose found no goal for the fruit as measured: brake to rest, then
        search from every start (``_measured_out_of_reach``; 0.3-1.0 s on the picks timed on a 2-core machine, many
        control periods, during which a moving arm would go on unwatched on its last command) and end the pick out of
        reach, or go on with it from rest."""
        if np.any(self._qd):
            return self._brake(t_s, Status.RUNNING, "the goal for the fruit as measured is not found from here: "
                               "braking to search for it at rest", record)
        self._reach_at_rest = False
        why = self._measured_out_of_reach(q)
        if why:
            return self._brake(t_s, Status.UNREACHABLE, why, record)
        return self._brake(t_s, Status.RUNNING, "the goal for the fruit as measured is in reach: on with the pick",
                           record)

    def _path_to_recheck(self, obs: ObservationCheck | None, z_radius_m: float, z_laser_m: float | None) -> bool:
        """True once, on a pick the reach check let go, in the first cycle with the fruit seen, its size known
        (``_size_known``) and its place not in doubt: where the filtered laser gives a depth, the image's depth for the
        measured radius agrees with it within RECHECK_DEPTH_SHARE (a laser filter that took a hit beyond the fruit
        places it where it is not: on rendered images once 564 mm against the image's 256, the true depth 253)."""
        if (self._path_rechecked or self._reach is None or not self._reach.reachable or obs is None
                or not self._size_known()
                or (z_laser_m is not None and abs(z_radius_m - z_laser_m) > RECHECK_DEPTH_SHARE * z_laser_m)):
            return False
        self._path_rechecked = True
        return True

    def _measured_path_fails(self, q: Array, at_view: bool) -> str:
        """Once the fruit's size is measured: why the rest of the servo's path from here would not get to the fruit
        where, and as large as, it is now measured (a rehearsal), or ''. Rehearsed after a move to a viewing pose made
        to measure the fruit (``at_view``, ``limits.measure_at_view``: the path from there failed for some plausible
        sizes only), and on every pick with ``limits.recheck_when_measured`` and ``limits.reposition`` (the first
        sighting's rehearsals were for the plausible sizes, at the places the first sighting put them)."""
        lim = self.cfg.limits
        if not (at_view or (lim.recheck_when_measured and lim.reposition)):
            return ""
        assert self._fruit_base_m is not None
        why = self._rehearse(q, self._fruit_base_m, self.fruit_radius_m)
        where = " from the viewing pose" if at_view else ""
        return f"measured at {self.fruit_radius_m * 1000:.0f} mm radius{where}, {why}" if why else ""

    def _replan(self, t_s: float, q: Array, T_base_cam: Array, record: dict | None = None) -> tuple[Array, Telemetry]:
        """The rest of the path fails for the fruit as measured, or a link would come to rest inside it
        (``_replan_why``): brake to rest, then look for a viewing pose from there for the fruit as measured, as at the
        first sighting but over the whole joint range and along lines tilted off its line of sight as well
        (``_viewing_poses``; the searches take as long as there, and the arm is not to move on meanwhile), and move to
        it; none found: blocked, after moving."""
        why = self._replan_why
        if np.any(self._qd):
            return self._brake(t_s, Status.RUNNING, f"{why}: braking to look for a viewing pose", record)
        self._replan_why = ""
        self._move = self._plan_reposition(None, q, T_base_cam, 0, anywhere=True)
        if self._move is None:
            return self._brake(t_s, Status.BLOCKED, f"{why}, and no viewing pose gets there (stopped after moving)",
                               record)
        return self._follow_move(t_s)

    def _rehearse(self, q: Array, fruit_base_m: Array, radius_m: float) -> str:
        """Run this pick on the arm model first (point engine, ideal sensors, the fruit where it was first
        seen): why its path would not get there (a joint limit, the fruit out of view, no arrival in time, one of the
        arm's links into the fruit, the camera near the workspace's edge), or '' when it does."""
        from fruitservo.loop import run_trial
        from fruitservo.metrics import link_in_fruit
        from fruitservo.sim.point import PointSensorNoise, PointSim

        cfg = from_dict({"limits": {"reach_check": False}}, self.cfg)
        model = PointSim(self.arm, cfg, q, fruit_base_m, radius_m, PointSensorNoise(), np.random.default_rng(0))
        rehearsal = Servo(self.arm, cfg)
        record = run_trial(model, rehearsal, max_cycles=int(cfg.limits.max_duration_s / cfg.control.period_s) + 1,
                           settle_cycles=0)
        if rehearsal.status is Status.LIMIT:
            return f"the path to the goal would stop at a joint limit ({record.telemetry[-1].detail})"
        if rehearsal.status is Status.TARGET_LOST:
            return f"the path to the goal would lose the fruit from view ({record.telemetry[-1].detail})"
        if rehearsal.status is Status.TIMEOUT:  # stuck: near a singular pose the arm can damp its motion to nothing
            return f"the path to the goal would not get there ({record.telemetry[-1].detail})"
        # a folded arm's upper arm or forearm can stand where the fruit is while the camera sits at z* in front of it
        link = link_in_fruit(self.arm, self.T_ee_cam, record, radius_m + self.cfg.limits.fruit_clearance_m)
        if link:
            return f"the path to the goal would take {link} into the fruit"
        return self.leaves_workspace(T[:3, 3] for T in record.T_world_cam)  # the point engine's world is the base

    def leaves_workspace(self, cameras_m: Iterable[Array]) -> str:
        """Where the first of these camera positions (base frame, m) comes closer than ``limits.workspace_margin_m``
        to the edge of the safety layer's workspace box, or '' when none does: the servo's own paths stay clear
        of the layer's stop (and a task sequence's planned moves with them)."""
        margin, box = self.cfg.limits.workspace_margin_m, self.cfg.safety
        low, high = np.array(box.workspace_min_m) + margin, np.array(box.workspace_max_m) - margin
        for p in cameras_m:
            if np.any(p < low) or np.any(p > high):
                return (f"the path would take the camera to ({p[0]:.3f}, {p[1]:.3f}, {p[2]:.3f}) m, within "
                        f"{margin:g} m of the workspace's edge")
        return ""

    def _move_fails(self, move: JointMove, seen: ObservationCheck | None, T_base_cam: Array) -> str:
        """Why a planned joint move, sampled every MOVE_SAMPLE_S, is not to be taken, or '': it takes the camera near
        the workspace's edge (``leaves_workspace``), or the camera (its path between the samples) or a link (at the
        samples) nearer than ``limits.fruit_clearance_m`` to the fruit wherever its size may put it (``_fruit_span``):
        a viewing pose on the far side of the fruit is reached past it, not through it."""
        joints = [q for q, _ in move.samples(MOVE_SAMPLE_S)]
        cameras = np.array([(self.arm.T_base_ee(q) @ self.T_ee_cam)[:3, 3] for q in joints])
        if why := self.leaves_workspace(cameras):
            return why
        clearance = self.cfg.limits.fruit_clearance_m
        spheres = [(centre, radius + clearance) for centre, radius in
                   _fruit_span(self._candidate_places(seen, T_base_cam))]
        if any(distance_to_path(centre, cameras) < radius for centre, radius in spheres):
            return "the move would take the camera into the fruit"
        link = next((name for q in joints if (name := self.arm.link_inside(q, spheres)) is not None), None)
        return "" if link is None else f"the move would take {link} into the fruit"

    def _camera_speed(self, q: Array, qd: Array) -> float:
        """The camera's speed at joint angles ``q`` under joint speeds ``qd``, m/s."""
        return float(np.linalg.norm(self.arm.kinematics(q, self.T_ee_cam[:3, 3])[1][:3] @ qd))

    def _not_seen(self, t_s: float, why: str) -> tuple[Array, Telemetry]:
        """No usable observation this cycle: slow down, and after ``lost_timeout_s`` stop for good."""
        if t_s - self._sup.t_last_seen_s > self.cfg.limits.lost_timeout_s:
            return self._brake(t_s, Status.TARGET_LOST, f"no fruit seen for {t_s - self._sup.t_last_seen_s:.2f} s ({why})")
        self._memory = _ErrorMemory()
        return self._brake(t_s, Status.RUNNING, f"{why}: slowing down")

    def _fills_image(self, t_s: float) -> bool:
        """Last seen with the laser spot on the fruit (e <= delta_n), and now so close (by a fresh laser
        depth) that the fruit overfills the image (below ~75 mm with this lens)."""
        z = self._laser.depth_m(t_s, self.cfg.depth.laser_timeout_s)
        cam = self.cfg.camera
        return (self._sup.last_e_px <= self.cfg.control.delta_n_px and z is not None and z > 0.0
                and self._fruit_base_m is not None
                and cam.f_px * self.fruit_radius_m / z >= 0.45 * min(cam.width_px, cam.height_px))

    def _hidden_by_arm(self, t_s: float, q: Array, T_base_cam: Array) -> bool:
        """Seen within ``limits.hidden_by_arm_s``, and now, by the arm model, behind one of the arm's own links: the
        line from the camera to the near side of the fruit's dead-reckoned place crosses one (a perception gap the
        arm itself causes, and one its motion ends). Until the fruit's size is measured its place is known along
        the line it was seen on only as far as its size is: then a fruit at any of its places for the plausible
        radii counts (a small fruit taken for one of the prior's size lies nearer, and where the camera has moved
        sideways since, the line to the prior's place can clear a link while the fruit's own is still behind it)."""
        fruit, seen_from = self._fruit_base_m, self._seen_from_m
        if fruit is None or seen_from is None or t_s - self._sup.t_last_seen_s > self.cfg.limits.hidden_by_arm_s:
            return False
        radius, camera = self.fruit_radius_m, T_base_cam[:3, 3]
        sizes = (radius,) if self._size_known() else self.cfg.depth.plausible_radii_m
        for size in sizes:  # the place of a fruit of this size, on the line it was seen on
            place = seen_from + (fruit - seen_from) * (size / radius)
            if float(T_base_cam[:3, 2] @ (place - camera)) > size and self.arm.hides(q, camera, place, size):
                return True  # ahead of the lens, and behind a link
        return False

    def _cut_by_arm(self, seen: ObservationCheck, t_s: float, q: Array, T_base_cam: Array) -> bool:
        """A poor fit (quality under ``depth.radius_min_quality``) while, by the arm model, one of the arm's links
        stands between the camera and the fruit's last-seen place (``_hidden_by_arm``): the link cuts the outline,
        and the circle fitted to what is left of it is off in place and size (on rendered images 18 px in u and 9 in
        v, a fifth too small, the cycle a link came across: the depth from its radius 385 mm against the true 299).
        The fruit is dead-reckoned from where it was last seen instead, as when the link hides it whole."""
        return seen.quality < self.cfg.depth.radius_min_quality and self._hidden_by_arm(t_s, q, T_base_cam)

    def _beam_on_arm(self, q: Array, T_base_cam: Array, range_m: float) -> bool:
        """Whether, by the arm model, the laser's beam meets one of the arm's own links within ``range_m`` (and
        BEAM_PAST_M): a range that is the distance to the arm, not to the fruit seen past it."""
        R = T_base_cam[:3, :3]
        ox, oy = self.cfg.depth.laser_offset_m
        origin = T_base_cam[:3, 3] + R @ np.array([ox, oy, 0.0])
        return self.arm.sight_blocked(q, origin, origin + (range_m + BEAM_PAST_M) * R[:, 2]) is not None

    def _servo(
        self, obs: ObservationCheck | None, laser_range_m: object, t_s: float, q: Array, T_base_cam: Array, J: Array,
        hidden: bool = False,
    ) -> tuple[Array, Telemetry]:
        """The law of one cycle. Without an observation the fruit's place is dead-reckoned from the camera's
        own motion (translation and rotation) since it was last seen: where the fruit fills the image the laser
        carries the last stretch, as in the paper, for the depth; where the arm's own links hide it (``hidden``),
        the dead-reckoned place gives the depth as well and the stages go on as with an image."""
        cam, ctl, dep = self.cfg.camera, self.cfg.control, self.cfg.depth
        if obs is None:
            assert self._fruit_base_m is not None  # _fills_image and _hidden_by_arm checked it
            fruit_cam = T_base_cam[:3, :3].T @ (self._fruit_base_m - T_base_cam[:3, 3])
            z_now = float(fruit_cam[2]) if hidden else self._laser.depth_m(t_s, dep.laser_timeout_s)
            assert z_now is not None  # _fills_image checked it
            du, dv = cam.f_px * fruit_cam[:2] / z_now
            r_px, z_radius = NAN, z_now if hidden else NAN
        else:
            du, dv, r_px = obs.u_px - cam.u0_px, obs.v_px - cam.v0_px, obs.r_px
        e = image_error(du, dv)
        if obs is not None:
            if dep.radius_mode == "estimate":
                self._measure_size(obs, du, dv, laser_range_m, T_base_cam)
            z_radius = radius_depth(obs.r_px, cam.f_px, self.fruit_radius_m)

        z_laser_raw, refusal = self._fold_in_laser(laser_range_m, du, dv, e, z_radius, t_s, q, T_base_cam)
        # The arm executes each command one period late: the command already sent will still carry
        # the camera this far along z_c, so both depths are taken at the time this one acts.
        R_base_cam = T_base_cam[:3, :3]
        v_base_now = J[:3] @ self._qd  # the camera's velocity under the command already sent
        lead = ctl.actuation_delay_cycles * self._dt_s * float((R_base_cam.T @ v_base_now)[2])
        z_filtered = self._laser.depth_m(t_s, dep.laser_timeout_s)
        z_laser = None if z_filtered is None else z_filtered - lead
        if z_laser is None and (hidden or refusal is Refusal.ON_ARM):  # the arm's links stop the beam short of the
            z_laser = z_radius - lead  # fruit: the image's (or the dead-reckoned) depth stands in for the laser's
        stage_e = e if obs is not None or hidden else 0.0  # the fruit filling the image: approach stage
        plan = plan_depth_and_speed(
            self.method, stage_e, z_radius - lead, z_laser, ctl.delta_m_px, ctl.delta_n_px, ctl.z_star_m, ctl.approach_gain
        )
        if not plan.z_m > 0.0:  # eq. 2 holds for a point in front of the camera only
            return self._not_seen(t_s, f"depth {plan.z_m:.4g} m for the law is not positive")
        if obs is not None:
            self._sup.t_last_seen_s = t_s
            self._sup.last_e_px = e
            self._fruit_base_m = _seen_in_base(T_base_cam, du, dv, plan.z_m + lead, cam.f_px)
            self._seen_from_m = T_base_cam[:3, 3].copy()
            if z_filtered is not None and self._size_known():  # the place to within the laser's noise: no drift of
                t_image = t_s if math.isnan(obs.t_s) else obs.t_s  # the depth estimate along the line of sight
                z_image = plan.z_m + lead + self._advance_since(obs.t_s, T_base_cam)
                self._steadiness.add(t_image, _seen_in_base(self._pose_at(t_image, T_base_cam), du, dv, z_image,
                                                            cam.f_px))
        record = dict(
            stage=plan.stage, du_px=du, dv_px=dv, e_px=e, r_px=r_px, z_radius_m=z_radius,
            z_laser_raw_m=z_laser_raw, z_laser_m=NAN if z_filtered is None else z_filtered,
            z_m=plan.z_m, weight=plan.weight, laser_refusal=refusal,
            v_z_radius_m_s=NAN if plan.v_z_radius_m_s is None else plan.v_z_radius_m_s,
            v_z_laser_m_s=NAN if plan.v_z_laser_m_s is None else plan.v_z_laser_m_s,
        )
        if self._size_just_measured() and self._measured_out_of_reach(q, restarts=False):
            self._reach_at_rest = True
            return self._search_reach_at_rest(t_s, q, record)
        if self._path_to_recheck(obs, z_radius, z_filtered):
            at_view, self._view_to_measure = self._view_to_measure, False
            why = self._measured_path_fails(q, at_view)
            if why:
                self._replan_why = why
                return self._replan(t_s, q, T_base_cam, record)
        if plan.laser_missing and plan.stage is Stage.APPROACH:
            if math.isnan(self._sup.t_laser_missing_since_s):
                self._sup.t_laser_missing_since_s = t_s
            if t_s - self._sup.t_laser_missing_since_s > dep.laser_timeout_s:
                return self._brake(t_s, Status.SENSOR_FAULT, f"no laser depth for {dep.laser_timeout_s:g} s while approaching", record)
        else:
            self._sup.t_laser_missing_since_s = NAN
        arrival = self._arrival(plan.stage, plan.z_m, plan.laser_missing, e, float(np.linalg.norm(v_base_now)), t_s)
        if arrival:
            return self._brake(t_s, Status.REACHED, arrival, record)

        damped = self._damped(J)  # one SVD for every solve of this cycle
        v_z, heading_m = self._approach_speed(plan, du, dv, r_px, damped, R_base_cam, q, t_s)
        if hidden:  # on the dead-reckoned depth no faster than eq. 8, whose speed falls with the depth (fast's profile
            v_z = min(v_z, plan.v_z_m_s)  # would carry the camera on at full speed)
        error = np.array([-du, -dv])
        rate = self._error_rate(error, t_s)
        kp = ctl.kp
        if ctl.lateral_finish == "converge":
            g = finishing_gain(v_z, plan.z_m, heading_m, ctl.finish_gain_max_s)
            kp = (max(kp[0], g), max(kp[1], g), kp[2])
        v_cam = pd_camera_velocity(error, rate, plan.z_m, v_z, cam.f_px, kp, ctl.kd, du, dv)
        detail = ("" if obs is not None else "hidden by the arm's own links: dead-reckoned place" if hidden
                  else "fruit fills the image: laser depth, dead-reckoned lateral place")
        twist_base = np.concatenate([R_base_cam @ v_cam, np.zeros(3)])
        sol = damped.solve(twist_base)
        qd_wanted = sol.qd_rad_s
        ns = self.cfg.null_space
        A = feature_jacobian(J, R_base_cam, du, dv, plan.z_m, cam.f_px) if ns.enabled else None
        if A is not None and sol.lam > 0.0 and self.method is Method.FAST:
            # fast, where eq. 16 damps: the damped 6-D solve gives up the features and the orientation alike, and
            # the camera turns off the fruit; the features keep priority instead, the orientation gives way.
            features = interaction_matrix(du, dv, plan.z_m, cam.f_px) @ v_cam
            qd_wanted = prioritized_joint_velocity(A, J[3:], features, np.ones(J.shape[1], dtype=bool), PRIORITY_DAMPING)
        if A is not None and self._R_start is not None:
            lim = self.arm.limits
            drift = orientation_drift(self._R_start, R_base_cam)
            qd_wanted = qd_wanted + secondary_joint_velocity(
                A, J, q, lim.q_min_rad, lim.q_max_rad, drift, ns.band_rad, ns.gain_s, ns.max_drift_rad, ns.max_speed_rad_s,
                None if self._reach is None else self._reach.q_goal_rad, ns.goal_gain_s)
            zone = self.cfg.limits.joint_margin_rad + ns.lock_zone_rad
            accel = self.cfg.limits.joint_accel_rad_s2
            moving_in = np.sign(qd_wanted) == np.sign(self._qd)  # the arm's own speed still carries it on
            locked = (joints_to_lock(q, qd_wanted, lim.q_min_rad, lim.q_max_rad, accel, zone)
                      | (moving_in & joints_to_lock(q, self._qd, lim.q_min_rad, lim.q_max_rad, accel, zone)))
            if locked.any() and float(np.linalg.norm(drift)) < ns.max_drift_rad:
                qd_wanted = prioritized_joint_velocity(A, J[3:], A @ qd_wanted, ~locked, PRIORITY_DAMPING)
        if not np.isfinite(qd_wanted).all():
            return self._brake(t_s, Status.SENSOR_FAULT, "non-finite command computed", record)
        qd_sent = self._qd
        if self.method is Method.FAST:  # the camera's speed, null-space motion included, inside fast.speed_m_s here
            qd_wanted = qd_wanted * min(1.0, self.cfg.fast.speed_m_s / max(float(np.linalg.norm(J[:3] @ qd_wanted)), 1e-12))
        qd = self._limiter.step(qd_wanted, self._dt_s)
        if self.method is Method.FAST:
            qd = self._hold_camera_speed(qd_wanted, qd, qd_sent, q, J)
        rest = self._rest_joints(q)  # after the command about to be sent, not only the last one
        joint = self._joint_near_limit(rest)
        if joint is not None:
            self._limiter.undo()
            return self._limit_stop(t_s, joint, record)
        near_m = self._rest_too_near_the_fruit(rest)
        if near_m is not None:
            self._limiter.undo()
            return self._brake(t_s, Status.LIMIT, f"the camera cannot stop short of the fruit: braking after this command, "
                               f"it would come to rest {near_m * 1000:.0f} mm from its centre", record)
        link = self._link_at_rest_in_fruit(rest)
        if link is not None:
            self._limiter.undo()
            why = f"{link} would run into the fruit: braking after this command, it would come to rest inside it"
            if self.cfg.limits.reposition:
                self._replan_why = why
                return self._replan(t_s, q, T_base_cam, record)
            return self._brake(t_s, Status.BLOCKED, f"{why} (stopped after moving)", record)
        return qd.copy(), Telemetry(
            t_s, Status.RUNNING, detail, v_cam_m_s=tuple(v_cam), v_cam_cmd_m_s=tuple(R_base_cam.T @ (J[:3] @ qd)), qd_rad_s=tuple(qd),
            sigma_min=sol.sigma_min, lam=sol.lam, radius_m=self.fruit_radius_m, radius_sigma_m=self.fruit_radius_sigma_m,
            **record,
        )

    def _hold_camera_speed(self, qd_wanted: Array, qd: Array, qd_sent: Array, q: Array, J: Array) -> Array:
        """``fast``: the command ``qd`` (the limiter's step towards ``qd_wanted``, already inside the limit in the
        present pose) with the camera's speed inside ``fast.speed_m_s`` where the command acts: the command
        already sent carries the arm on first, and the Jacobian changes on the way, so the speed is taken half
        an interval into the command's own.

        Once the command comes near the limit, the wanted velocity is held inside it in the acting pose and
        CAMERA_SPEED_AHEAD intervals beyond it (the limiter takes a few intervals to reach it, and a swinging
        arm's Jacobian grows by several per cent an interval). A command still over it there is taken again
        with the wanted velocity scaled further, by the secant through the last two tries (the proportional
        cut at least), at most CAMERA_SPEED_TRIES times, and the slowest kept: jerk-limited, the limiter cannot
        always stop accelerating within one interval, so a little may be left."""
        limit, dt = self.cfg.fast.speed_m_s, self._dt_s
        if float(np.linalg.norm(J[:3] @ qd)) < CAMERA_SPEED_CHECKED * limit:
            return qd
        acting = q + qd_sent * (self.cfg.control.actuation_delay_cycles * dt) + 0.5 * qd * dt
        J_v = self.arm.kinematics(acting, self.T_ee_cam[:3, 3])[1][:3]
        J_ahead = self.arm.kinematics(acting + CAMERA_SPEED_AHEAD * qd * dt, self.T_ee_cam[:3, 3])[1][:3]
        wanted_speed = max(float(np.linalg.norm(J_v @ qd_wanted)), float(np.linalg.norm(J_ahead @ qd_wanted)), 1e-12)
        scale = min(1.0, limit / wanted_speed)
        if scale < 1.0:
            qd = self._limiter.retake(scale * qd_wanted, dt)
        speed = float(np.linalg.norm(J_v @ qd))
        best, tried = (speed, scale), None
        for _ in range(CAMERA_SPEED_TRIES):
            if speed <= limit:
                return qd
            aim = CAMERA_SPEED_MARGIN * limit
            next_scale = scale * aim / speed  # the proportional cut
            if tried is not None and speed < tried[1]:  # the secant through this try and the last
                next_scale = min(next_scale, scale + (aim - speed) * (scale - tried[0]) / (speed - tried[1]))
            tried, scale = (scale, speed), max(0.0, next_scale)
            qd = self._limiter.retake(scale * qd_wanted, dt)
            speed = float(np.linalg.norm(J_v @ qd))
            best = min(best, (speed, scale))
        return qd if speed <= best[0] else self._limiter.retake(best[1] * qd_wanted, dt)

    def _whole_fruit_depth(self, radius_m: float) -> float:
        """The nearest depth at which a fruit of ``radius_m`` straight ahead still fits the image whole, HOLD_EDGE_PX
        inside its short side: its outline's cone, r = f R / sqrt(Z^2 - R^2), meets that r at
        Z = R sqrt(1 + (f / r)^2), m."""
        cam = self.cfg.camera
        fits_px = 0.5 * min(cam.width_px, cam.height_px) - HOLD_EDGE_PX
        return radius_m * math.sqrt(1.0 + (cam.f_px / fits_px) ** 2)

    def _hold_depth(self, z_m: float, t_s: float) -> float | None:
        """Where the approach waits while the radius is still unmeasured (None: no wait): as close as the
        camera can come while the whole fruit (of a large prior radius, r_a + 2 sigma) fits the image;
        closer, the outline is cut and the radius cannot be measured before the end (a camera that
        starts closer, after a joint move, backs off to it). After ``radius_hold_s`` within
        HOLD_BAND_M of it, or with a fixed radius, there is no wait."""
        dep = self.cfg.depth
        if dep.radius_mode != "estimate" or self._size.samples > 0:
            return None
        z_hold = self._whole_fruit_depth(dep.fruit_radius_m + 2.0 * dep.radius_prior_sigma_m)
        return z_hold if self._sup.radius_wait.holds(z_m, z_hold, t_s, dep.radius_hold_s) else None

    def _steady_depth(self, z_m: float, t_s: float, R_base_cam: Array) -> float | None:
        """Where the approach waits for a fruit that moves to hold still (None: no wait): as close as the camera can
        come while the whole fruit (of the radius in use) fits the image, where its place is still seen; nearer, it
        overfills the image and the last stretch dead-reckons its place as if it stood still. A fruit moves while it
        moved more than ``control.steady_motion_m`` across the line of sight over ``control.steady_window_s``
        (``FruitSteadiness``, from the places the laser's depth put, the fruit's size known); that is asked only
        within HOLD_BAND_M of the depth (``fast``: and the profile's stopping distance), where the wait can change
        the approach. The wait lasts ``control.steady_wait_s`` at most from when the camera first comes within
        HOLD_BAND_M of that depth (a fruit in a steady wind never holds still)."""
        ctl, fast = self.cfg.control, self.cfg.fast
        if ctl.steady_wait_s <= 0.0:
            return None
        z_fit = self._whole_fruit_depth(self.fruit_radius_m)
        ahead_m = HOLD_BAND_M + (stopping_distance(self._profile.v_m_s, fast.accel_m_s2, fast.jerk_m_s3)
                                 if self.method is Method.FAST else 0.0)
        if z_m > z_fit + ahead_m:  # too far off for the wait to change the approach yet: not asked
            return None
        if self._steadiness.motion_m(t_s, R_base_cam[:, 2]) <= ctl.steady_motion_m:
            return None
        return z_fit if self._sup.steady_wait.holds(z_m, z_fit, t_s, ctl.steady_wait_s) else None

    def _outline_depth(self, du: float, dv: float, r_px: float, z_m: float, t_s: float) -> float:
        """``fast``: while the laser's spot cannot be on the fruit (e > delta_n), the nearest depth at which the whole
        fruit stays in the image (0: no wait); nearer, it would overfill the image with no laser depth to go on. The
        approach waits there for the lateral alignment, which falls behind it where the arm damps (eq. 16), at most
        ``depth.radius_hold_s`` from when it first comes within HOLD_BAND_M of it (an arm stuck at a singular pose
        does not close the error by waiting)."""
        cam = self.cfg.camera
        if math.hypot(du, dv) <= self.cfg.control.delta_n_px:
            return 0.0
        z_fit = view_keeping_depth(du, dv, z_m, cam.width_px / 2, cam.height_px / 2, HOLD_EDGE_PX, r_px)
        return z_fit if self._sup.outline_wait.holds(z_m, z_fit, t_s, self.cfg.depth.radius_hold_s) else 0.0

    def _approach_share(self, damped: DampedJacobian, R_base_cam: Array, q: Array, remaining_m: float) -> tuple[float, float]:
        """The largest share of a joint's speed limit that 1 m/s of approach along the optical axis takes in this
        pose, and of its acceleration limit that 1 m/s^2 takes (the paper's damped solution of eq. 15).

        The speed share also keeps the approach path's bend inside ``fast.bend_accel_share`` of the joints'
        acceleration limit a: with u(s) the joint speeds that 1 m/s of approach takes at s metres along the path,
        a camera at constant speed v needs joint accelerations u'(s) v^2, so v <= sqrt(share a / max|u'|) (the
        velocity limit of time-optimal path parametrisation). Near a singular pose u' grows like 1 / sigma^2: at
        full speed the joints cannot follow, the lateral motion is lost and the fruit leaves the view. u' is taken
        where the camera could still stop (``_path_bend``), so the profile slows before it gets there."""
        fast, lim = self.cfg.fast, self.cfg.limits
        unit = _advance_joint_speeds(damped, R_base_cam[:, 2])
        size = np.abs(unit)
        speed_share = float((size / self._qd_max).max())
        if fast.bend_accel_share > 0.0:
            ahead_m = min(max(remaining_m, 0.0), stopping_distance(self._profile.v_m_s, fast.accel_m_s2, fast.jerk_m_s3))
            bend = self._path_bend(q, unit, ahead_m)
            speed_share = max(speed_share, math.sqrt(bend / (fast.bend_accel_share * lim.joint_accel_rad_s2)))
        return speed_share, float(size.max()) / lim.joint_accel_rad_s2

    def _approach_joint_speeds(self, q: Array) -> Array:
        """u at ``q``: ``_advance_joint_speeds`` in that pose."""
        T_base_ee, J = self.arm.kinematics(q, self.T_ee_cam[:3, 3])
        return _advance_joint_speeds(self._damped(J), T_base_ee[:3, :3] @ self.T_ee_cam[:3, 2])

    def _damped(self, J: Array) -> DampedJacobian:
        """The SVD of ``J`` and its eq. 16 damping (``[singularity]``)."""
        sing = self.cfg.singularity
        return DampedJacobian(J, sing.lambda0, sing.w0, sing.length_scale)

    def _path_bend(self, q: Array, unit: Array, ahead_m: float) -> float:
        """max_j |du_j/ds| of the approach path from ``q`` (``unit`` = u there), rad per m^2: the larger of its mean
        over the next ``ahead_m`` (one step of that length, when longer than BEND_STEP_M) and its value there (a step
        of BEND_STEP_M on). The path is followed to first order, q + u ds."""
        q_ahead, u_ahead, mean = q, unit, 0.0
        if ahead_m > BEND_STEP_M:
            q_ahead = q + unit * ahead_m
            u_ahead = self._approach_joint_speeds(q_ahead)
            mean = float(np.max(np.abs(u_ahead - unit))) / ahead_m
        there = float(np.max(np.abs(self._approach_joint_speeds(q_ahead + u_ahead * BEND_STEP_M) - u_ahead))) / BEND_STEP_M
        return max(mean, there)

    def _approach_speed(self, plan: DepthPlan, du: float, dv: float, r_px: float, damped: DampedJacobian, R: Array,
                        q: Array, t_s: float) -> tuple[float, float]:
        """v_z of the cycle and the depth the approach is heading for, m: eq. 8's speed towards z* (the plan's), or
        with ``fast`` the time-optimal profile's towards the nearest depth where the fruit's centre stays in view,
        and its whole outline while the laser cannot be on it; either way held at the depth where the radius can
        still be measured (``_hold_depth``) and where a fruit that moves is still seen whole (``_steady_depth``).
        The converging finish closes the lateral error by the time the camera gets there (``finishing_gain``):
        heading for z* while the outline must stay whole, the error would still be over delta_n where the
        approach has to wait for it."""
        ctl, cam = self.cfg.control, self.cfg.camera
        holds = [z for z in (self._hold_depth(plan.z_m, t_s), self._steady_depth(plan.z_m, t_s, R)) if z is not None]
        hold = max(holds) if holds else None
        if self.method is Method.FAST:
            if plan.laser_missing and plan.stage is Stage.APPROACH:
                return self._profile.brake(self._dt_s), ctl.z_star_m
            view = max(view_keeping_depth(du, dv, plan.z_m, cam.width_px / 2, cam.height_px / 2, VIEW_MARGIN_PX),
                       self._outline_depth(du, dv, r_px, plan.z_m, t_s))
            target = max(ctl.z_star_m if hold is None else hold, view)
            final = target == ctl.z_star_m
            return self._profile.speed(plan.z_m - target, self._dt_s, final,
                                       self._approach_share(damped, R, q, plan.z_m - ctl.z_star_m),
                                       self._stop_band_m(t_s) if final else None), target
        v_z = plan.v_z_m_s
        if hold is not None and plan.z_m <= hold + HOLD_BAND_M:
            v_z = min(v_z, HOLD_GAIN_S * (plan.z_m - hold))
        if ctl.lateral_finish == "converge" and plan.stage is Stage.APPROACH and not plan.laser_missing:
            v_z += retreat_speed(plan.z_m, ctl.z_star_m, ctl.approach_gain)
        return v_z, ctl.z_star_m

    def _measure_size(self, obs: ObservationCheck, du: float, dv: float, laser_range_m: object, T_base_cam: Array) -> None:
        """One radius measurement from the image radius and the laser, when both see the whole fruit:
        a good fit of an outline inside the image, a valid range, and the spot within BEAM_INSIDE of the
        radius from the centre (by the radius depth first, then on the solved sphere). The range is taken
        back to when the image was taken (the camera's own advance since)."""
        cam, dep = self.cfg.camera, self.cfg.depth
        range_m = real_number(laser_range_m)
        if range_m is None or not dep.laser_min_m <= range_m <= dep.laser_max_m:
            return
        radius = self.fruit_radius_m  # a first, cheap look with the radius depth before solving for the sphere
        z_guess = cam.f_px * radius / obs.r_px
        ox, oy = dep.laser_offset_m
        if (du * z_guess / cam.f_px - ox) ** 2 + (dv * z_guess / cam.f_px - oy) ** 2 > (BEAM_INSIDE * radius) ** 2:
            return
        outline_px = obs.r_px / math.sqrt(max(1e-9, 1.0 - (obs.r_px / cam.f_px) ** 2))
        inside = (outline_px <= obs.u_px <= cam.width_px - 1 - outline_px
                  and outline_px <= obs.v_px <= cam.height_px - 1 - outline_px)
        if obs.quality < dep.radius_min_quality or not inside:
            return
        m = measure_size(obs.r_px, range_m + self._advance_since(obs.t_s, T_base_cam), du, dv, cam.f_px,
                         dep.laser_offset_m, dep.radius_sigma_px, dep.laser_sigma_m, BEAM_INSIDE)
        before = self._size.radius_m
        if m is None or not self._size.update(m):
            return
        belief = self._laser.belief
        if belief is not None:  # the filtered centre depth was converted with the old radius
            ox, oy = dep.laser_offset_m
            rho_sq = (du * belief.z_m / cam.f_px - ox) ** 2 + (dv * belief.z_m / cam.f_px - oy) ** 2
            after = self._size.radius_m
            if rho_sq < min(before, after) ** 2:
                self._laser.shift(math.sqrt(after * after - rho_sq) - math.sqrt(before * before - rho_sq))

    def _advance_since(self, t_image_s: float, T_base_cam: Array) -> float:
        """How far the camera has moved along its optical axis since ``t_image_s``, m (0 if not known)."""
        if math.isnan(t_image_s):
            return 0.0
        T = self._pose_at(t_image_s, T_base_cam)
        return float((T_base_cam[:3, :3].T @ (T_base_cam[:3, 3] - T[:3, 3]))[2])

    def _pose_at(self, t_image_s: float, T_base_cam: Array) -> Array:
        """The camera's pose when the image of ``t_image_s`` was taken: the last one kept at or before it, else
        ``T_base_cam`` (the pose now)."""
        for t, T in reversed(self._poses):
            if t <= t_image_s + 1e-9:
                return T
        return T_base_cam

    def _fold_in_laser(
        self, range_m: object, du: float, dv: float, e: float, z_radius: float, t_s: float, q: Array, T_base_cam: Array
    ) -> tuple[float, Refusal]:
        """Convert a laser range to a centre depth and update the filter; (depth or NaN, refusal)."""
        dep, ctl, cam = self.cfg.depth, self.cfg.control, self.cfg.camera
        if range_m is None:
            return NAN, Refusal.MISSING
        range_m = real_number(range_m)
        if range_m is None:
            return NAN, Refusal.NOT_FINITE
        if not dep.laser_min_m <= range_m <= dep.laser_max_m:
            return NAN, Refusal.OUT_OF_RANGE
        if e > ctl.delta_n_px:
            return NAN, Refusal.OFF_FRUIT
        if self._beam_on_arm(q, T_base_cam, range_m):
            return NAN, Refusal.ON_ARM
        z_guess = self._laser.depth_m(t_s, dep.laser_timeout_s)
        z_guess = z_radius if z_guess is None else z_guess
        z = laser_centre_depth(range_m, du, dv, z_guess, cam.f_px, dep.laser_offset_m, self.fruit_radius_m)
        if z is None:
            return NAN, Refusal.OFF_FRUIT
        return z, self._laser.update(z, t_s)

    def _stop_band_m(self, t_s: float) -> float:
        """How near z* the depth counts as there, m: ``control.stop_tolerance_m``, widened to ``control.stop_sigmas``
        standard deviations of the filtered laser depth."""
        ctl, belief = self.cfg.control, self._laser.belief
        if belief is None or self._laser.depth_m(t_s, self.cfg.depth.laser_timeout_s) is None:
            return ctl.stop_tolerance_m
        return max(ctl.stop_tolerance_m, ctl.stop_sigmas * math.sqrt(belief.var_m2))

    def _arrival(self, stage: Stage, z_m: float, laser_missing: bool, e_px: float, camera_speed_m_s: float,
                 t_s: float) -> str:
        """The stop rule: depth within the stop band of z* (``_stop_band_m``), or no longer falling near it; with the converging
        finish also the lateral error (e z / f) under its tolerance, or no longer falling, and the camera slower
        than ``control.stop_speed_m_s`` (the arm brakes after the stop, one period late and inside its limits, and
        a camera stopped at speed ends past the goal; waited for REST_WAIT_CYCLES at most); a depth that stopped
        falling counts only with the camera nearly at rest (STALL_REST_M_S: an arm swinging about a singular pose
        near the goal is not there)."""
        ctl, sup = self.cfg.control, self._sup
        if stage is not Stage.APPROACH or laser_missing:
            return ""
        band = self._stop_band_m(t_s)
        past = ctl.lateral_finish == "converge" and z_m < ctl.z_star_m - band  # carried past z*
        sup.depth_ok_count = sup.depth_ok_count + 1 if z_m <= ctl.z_star_m + band and not past else 0
        if sup.depth_ok_count >= ctl.settle_cycles:
            depth = f"depth within {band * 1000:.2g} mm of z*"
        else:
            if z_m < sup.z_best_m - ctl.stall_epsilon_m:
                sup.z_best_m, sup.stall_count = z_m, 0
            else:
                sup.stall_count += 1
            if past or not (sup.stall_count >= ctl.stall_cycles and z_m <= ctl.z_star_m + ctl.stall_window_m):
                return ""
            if ctl.lateral_finish == "converge" and camera_speed_m_s > STALL_REST_M_S:
                return ""
            depth = f"depth stopped falling for {ctl.stall_cycles} cycles"
        if ctl.lateral_finish == "paper":
            return depth
        if camera_speed_m_s > ctl.stop_speed_m_s and sup.moving_count < REST_WAIT_CYCLES:
            sup.moving_count += 1  # the arm's braking would carry the camera on past the goal
            return ""
        lateral_m = e_px * z_m / self.cfg.camera.f_px
        if lateral_m <= ctl.lateral_tolerance_m:
            return f"{depth}, lateral error {lateral_m * 1000:.2f} mm"
        if lateral_m < sup.lateral_best_m - ctl.stall_epsilon_m:
            sup.lateral_best_m, sup.lateral_stall_count = lateral_m, 0
        else:
            sup.lateral_stall_count += 1
        if sup.lateral_stall_count >= ctl.stall_cycles:
            return f"{depth}; lateral error stopped falling at {lateral_m * 1000:.2f} mm"
        return ""

    def _error_rate(self, error: Array, t_s: float) -> Array:
        mem = self._memory
        if mem.error_px is None:
            rate = np.zeros(2)
        else:
            rate = filtered_derivative(mem.error_px, mem.rate_px_s, error, t_s - mem.t_s, self.cfg.control.derivative_tau_s)
        self._memory = _ErrorMemory(error, rate, t_s)
        return rate

    def _limit_stop(self, t_s: float, joint: int, record: dict | None = None) -> tuple[Array, Telemetry]:
        """Brake for good: ``joint``'s braking path reaches its position margin."""
        return self._brake(t_s, Status.LIMIT, f"{self.arm.joint_names[joint]} cannot stop inside its position margin",
                           record)

    def _rest_joints(self, q: Array) -> Array:
        """The joint angles at which the arm comes to rest if it brakes after the command about to be sent: the
        command already sent runs its actuation delay first, then the limiter's own braking travel."""
        return q + self._qd * (self.cfg.control.actuation_delay_cycles * self._dt_s) + self._limiter.stopping_travel()

    def _joint_near_limit(self, rest_rad: Array) -> int | None:
        """First joint whose place of rest (``_rest_joints``) lies inside its position margin."""
        for k, (rest, low, high) in enumerate(zip(rest_rad.tolist(), *self._rest_bounds)):  # six joints: plain floats
            if rest < low or rest > high:
                return k
        return None

    def _link_at_rest_in_fruit(self, rest_rad: Array) -> str | None:
        """Once the fruit's size is measured, the first of the arm's links that would come to rest (at ``rest_rad``,
        ``_rest_joints``) inside the fruit where it was last seen, or None. The rehearsals keep the links
        ``limits.fruit_clearance_m`` off the fruit on the servo's path; this holds on every cycle of the real one.
        (Before the size is measured the fruit may be anywhere along its line of sight: guarding that whole stretch
        stopped picks whose links kept clear of the fruit, 13 of 45 picks near the arm reached with it against 25
        without, and is left to the rehearsals.)"""
        if self._fruit_base_m is None or not self._size_known():
            return None
        return self.arm.link_inside(rest_rad, [(self._fruit_base_m, self.fruit_radius_m)])

    def _rest_too_near_the_fruit(self, rest_rad: Array) -> float | None:
        """Where the camera would come to rest braking after the command about to be sent (at ``rest_rad``): its
        distance from the fruit's centre as last seen, m, if that is nearer than the fruit's radius plus
        ``limits.fruit_clearance_m`` or z* less it (for a fruit nearly as large as z*), else None. An arm that
        cannot follow the approach's deceleration (the lateral motion taking its share of the joints'
        acceleration) would otherwise carry the camera on past z* into the fruit."""
        if self._fruit_base_m is None:
            return None
        ctl, clearance = self.cfg.control, self.cfg.limits.fruit_clearance_m
        camera_m = (self.arm.T_base_ee(rest_rad) @ self.T_ee_cam)[:3, 3]
        distance = float(np.linalg.norm(self._fruit_base_m - camera_m))
        return distance if distance < min(self.fruit_radius_m + clearance, ctl.z_star_m - clearance) else None

    def _brake(self, t_s: float, status: Status, detail: str, record: dict | None = None) -> tuple[Array, Telemetry]:
        """Brake towards rest inside the acceleration limit; a final status sticks until reset."""
        if status is not Status.RUNNING and self._sup.status is Status.RUNNING:
            self._sup.status, self._sup.detail = status, detail
        if self._sup.status is not Status.RUNNING:  # the first reason to stop is the one reported
            status, detail = self._sup.status, self._sup.detail
        self._limiter.brake(self._dt_s)
        return self._command_record(t_s, status, detail, record)

    def _command_record(self, t_s: float, status: Status, detail: str, record: dict | None = None) -> tuple[Array, Telemetry]:
        """The present command (a copy) and its telemetry, for a cycle no law computed."""
        qd = self._limiter.qd_rad_s
        return qd, Telemetry(t_s, status, detail, qd_rad_s=tuple(qd), radius_m=self.fruit_radius_m,
                             radius_sigma_m=self.fruit_radius_sigma_m, **(record or {}))
