"""The harvest sequence as a behaviour tree (py-trees), one tick per control cycle.

    harvest (sequence)
    |- scan pose, scan                 detect every visible apple, place each in 3D (image radius)
    |- until none left: pick or recover
    |     pick (sequence): choose -> viewing pose -> servo -> grasp -> detach -> bin -> release
    |     recover: open the gripper and back off to the viewing pose (the failing step gave the reason)
    |- scan pose, scan again           apples hidden behind those picked may show now
    |- until none left: pick or recover
    |- park, finish                    apples never seen end "hidden"

Each behaviour that moves the arm sends exactly one command per tick through the pick loop
(``loop.PickLoop``): the servo's own, or one planned here (a jerk-limited joint move, checked for
collisions with the scene before it starts; a pull or a turn of the gripper through the damped
least squares and the joint limiter), always through the same safety layer. The robot decides on
what its sensors say (the camera, the gripper's finger angles); the ground truth of the simulator
only keeps the score: every apple of the tree ends with an outcome and its reason.
"""

from __future__ import annotations

import dataclasses
import enum
import math
from collections.abc import Callable
from dataclasses import dataclass, field

import numpy as np
import py_trees
from py_trees.common import Status as BT

from fruitservo.backends.safety import SafetyLayer
from fruitservo.config import FruitservoConfig
from fruitservo.control.dls import camera_sigma_min, dls_joint_velocity
from fruitservo.control.limiter import JointLimiter
from fruitservo.control.reposition import JointMove, plan_joint_move
from fruitservo.control.servo import Servo, Status
from fruitservo.estimation.depth import radius_depth
from fruitservo.geometry import Array, distance_to_path, invert_T, make_T, transform_point
from fruitservo.harvest.planner import plan_path, segment_clear
from fruitservo.harvest.scene import FINGER_CLOSED_RAD
from fruitservo.harvest.world import HarvestSim
from fruitservo.loop import Cycle, PickLoop, device_cycle
from fruitservo.perception.factory import make_perception
from fruitservo.perception.segment import CircleFit
from fruitservo.robot.arm import Arm
from fruitservo.robot.reach import goal_pose, pose_ik
from fruitservo.sim.devices import EngineDevices

BLOCKED_SHORT_RAD = 0.15  # a finger stopped this far short of its closed angle is held open by something
POSE_STARTS = 60          # seeded starts of the scan and bin pose searches
POSE_MARGIN_RAD = 0.2
POSE_MIN_SIGMA = 0.1
VIEW_PROBE_M = 0.6        # the scan pose must see this far along its image's corners past the arm's own links
MAX_SECONDS_PER_APPLE = 30.0  # a harvest that runs longer than this per apple is stopped
SETTLE_MIN_S, SETTLE_MAX_S = 0.2, 3.0  # a released apple is scored once at rest, after 0.2 s and within 3 s
SETTLED_M_S = 0.02
REACH_STEP_M = 0.03  # an apple's reach is tried along its line of sight this often before it is refused
CANOPY_DEPTH_M = 0.12  # a sighting's places are held within this of the median depth of the scan's sightings
VIEW_STANDOFF_MIN_SHARE = 0.7  # a viewing pose comes this share of harvest.view_standoff_m nearer where it must
SHOULDER_M = np.array([0.0, 0.0, 0.15])  # about where the arm's shoulder is, base frame: the second approach
VIEW_SOLUTIONS = 6            # joint solutions gathered for a viewing pose, the nearest the present pose taken
APPROACH_STEP_M = 0.02        # a viewing pose's approach to the goal is checked for singular poses this often
GRASP_CLEARANCE_M = 0.008  # the grasp's advance leaves at least this between the lens and the fruit
ADVANCE_GAIN_S = 5.0       # the advance's speed is this times the distance left, 1/s (at most harvest.pull_speed_m_s)
ADVANCE_DONE_M = 0.001     # and it ends this near its end
BACK_OFF_M = 0.08  # a move that starts wedged against the scene first backs the camera this far out along its axis
LASER_WAIT_S = 0.2  # a grasp check waits this long for a laser reading before it takes none as nothing in the beam
WINDOW_M = 0.01     # no laser reading just after one nearer than this: a fruit on the laser's window
RELEASE_CLEAR_S = 0.12  # the release waits until the laser has seen no fruit for this long (from leaving the beam,
                        # a fruit falls some 70 mm more in this time, past the open fingers' tips)
RELEASE_WAIT_S = 1.0    # and this long at most past harvest.grip_open_s


class Outcome(enum.StrEnum):
    """How an apple of the tree ended."""

    PICKED = "picked"            # in the bin
    DROPPED = "dropped"          # off its stem, not in the bin
    GRASP_MISSED = "grasp missed"
    STEM_HELD = "stem held"      # still on the tree after the pull
    UNREACHABLE = "unreachable"
    HIDDEN = "hidden"            # never seen from the scan pose
    LOST = "lost"                # lost from view, or the servo stopped for another reason


class Phase(enum.StrEnum):
    """What the arm is doing; each cycle's time is booked to the phase and the apple in hand."""

    SCAN = "scan"
    VIEW = "view"        # the joint move to the apple's viewing pose (from the scan pose or the bin)
    SERVO = "servo"
    GRASP = "grasp"
    DETACH = "detach"
    PLACE = "place"      # the joint move to the bin
    RELEASE = "release"
    RECOVER = "recover"


@dataclass(slots=True)
class Sighting:
    """An apple seen in a scan: its circle (px), where it is for each plausible radius (base frame, m; nearest
    first), the tree's apple it is (the score keeper's match, None for something that is no apple), its depth and
    its line of sight."""

    circle: CircleFit
    places_m: list[Array]
    apple: int | None
    z_m: float  # its depth in the scan camera for the middle plausible radius, m
    ray: Array  # its line of sight from the scan camera, a unit vector (base frame)
    span_m: tuple[Array, Array]  # its places for the smallest and the largest radius it may have (the plausible ones
    # and ``harvest.fruit_radius_range_m``), not held to the canopy

    @property
    def place_m(self) -> Array:
        """Where it is for the middle plausible radius, m."""
        return self.places_m[len(self.places_m) // 2]


@dataclass(slots=True)
class AppleRecord:
    """One apple of the tree, as the harvest went for it."""

    index: int
    radius_m: float
    pull_off_n: float
    outcome: Outcome | None = None
    reason: str = ""
    seen: bool = False
    attempts: int = 0
    phase_s: dict[str, float] = field(default_factory=dict)
    t_start_s: float = math.nan     # when the harvest turned to it (left the previous apple)
    t_released_s: float = math.nan  # when the fingers had opened over the bin
    t_end_s: float = math.nan       # when its outcome was decided
    servo_error_mm: float = math.nan  # the fruit's offset from the goal when the servo stopped
    knocked_off: str = ""  # how its stem gave way while it was not the apple in hand ('' if it did not)
    in_hand_at_release: bool = True  # the score keeper's: whether a finger touched it as the release began


def camera_looking_x() -> Array:
    """Rotation of a camera looking along the base's +x, image x to -y and image y down (-z)."""
    return np.column_stack([[0.0, -1.0, 0.0], [0.0, 0.0, -1.0], [1.0, 0.0, 0.0]])


def _pose_starts(arm: Arm, near: list[Array]) -> list[Array]:
    """``near`` and seeded perturbations of each (the same arm configuration first), then seeded starts over the
    whole joint range: the same list every run."""
    lo, hi = arm.limits.q_min_rad + 0.3, arm.limits.q_max_rad - 0.3
    rng = np.random.default_rng(0)
    nearby = [np.clip(q + rng.uniform(-0.5, 0.5, q.size), lo, hi) for q in near for _ in range(POSE_STARTS // 2)]
    return near + nearby + [rng.uniform(lo, hi) for _ in range(POSE_STARTS)]


def scan_pose(arm: Arm, cfg: FruitservoConfig, starts: list[Array] | None = None) -> Array | None:
    """Joint angles of the scan pose (``harvest.scan_xyz_m``, looking along +x) whose view no link of the arm
    blocks (the image's corners, edges and centre seen ``VIEW_PROBE_M`` out), or None."""
    T_ee_cam, cam = cfg.hand_eye.T_ee_cam, cfg.camera
    T = make_T(camera_looking_x(), np.array(cfg.harvest.scan_xyz_m))
    for start in _pose_starts(arm, starts or []):
        q = pose_ik(arm, T_ee_cam, T, [start], POSE_MARGIN_RAD, POSE_MIN_SIGMA, cfg.singularity.length_scale)
        if q is None:
            continue
        Tc = arm.T_base_ee(q) @ T_ee_cam
        probes = [transform_point(Tc, np.array([u * VIEW_PROBE_M / cam.f_px, v * VIEW_PROBE_M / cam.f_px, VIEW_PROBE_M]))
                  for u in (-cam.u0_px, 0.0, cam.u0_px) for v in (-cam.v0_px, 0.0, cam.v0_px)]
        lens = Tc[:3, 3] + 0.02 * Tc[:3, 2]
        if all(arm.sight_blocked(q, lens, p) is None for p in probes):
            return q
    return None


def bin_pose(arm: Arm, cfg: FruitservoConfig, q_from: Array) -> Array | None:
    """Joint angles of the release pose (``harvest.bin_xyz_m``, looking along +x as the scan pose does: the fruit in
    the hand over the bin, held as it was picked) nearest ``q_from`` (the largest joint change smallest, so that the
    moves between the tree and the bin are short), or None. (A release pose looking down turns the fruit in the
    fingers on the way, its weight drawing it towards their tips, and out.)"""
    T = make_T(camera_looking_x(), np.array(cfg.harvest.bin_xyz_m))
    found = [q for start in _pose_starts(arm, [q_from])
             if (q := pose_ik(arm, cfg.hand_eye.T_ee_cam, T, [start], POSE_MARGIN_RAD, POSE_MIN_SIGMA,
                              cfg.singularity.length_scale)) is not None]
    return min(found, key=lambda q: float(np.max(np.abs(q - q_from))), default=None)


class HarvestCell:
    """The robot and its world for one harvest: the simulator behind the hardware protocols, the pick loop
    (servo, perception, safety layer), the joint limiter for the planned pulls, and the score."""

    def __init__(self, arm: Arm, cfg: FruitservoConfig, sim: HarvestSim, q_scan: Array, q_bin: Array,
                 devices: EngineDevices | None = None, on_cycle: Callable[[HarvestCell, Cycle], None] | None = None) -> None:
        self.arm, self.cfg, self.sim = arm, cfg, sim
        self.q_scan, self.q_bin = q_scan, q_bin
        self.devices = devices if devices is not None else EngineDevices(sim)
        self.servo = Servo(arm, cfg)
        self.loop = PickLoop(self.servo, SafetyLayer(arm, cfg), make_perception(cfg), active=False)
        lim = cfg.limits
        self.qd_max = arm.limits.qd_max_rad_s * lim.joint_speed_fraction
        self.limiter = JointLimiter(self.qd_max, lim.joint_accel_rad_s2, lim.joint_jerk_rad_s3)
        self.records = [AppleRecord(k, a.spec.radius_m, a.pull_off_n) for k, a in enumerate(sim.tree.apples)]
        self.queue: list[Sighting] = []
        self.current: Sighting | None = None
        self.q_view: Array | None = None  # the current apple's viewing pose
        self.phase = Phase.SCAN
        self.phantoms: list[str] = []  # what was tried on sightings that were no apple
        self.on_cycle = on_cycle
        self.commanded = False
        self.last_cycle: Cycle | None = None
        self.falling: list[tuple[int, float]] = []  # apples released and the time, until they come to rest
        self.last_range_m = math.inf  # the laser's last reading
        self._on_stem = [sim.attached(k) for k in range(len(self.records))]  # the score keeper's view of the stems

    # --- time and the arm -------------------------------------------------------------------------
    @property
    def t_s(self) -> float:
        return self.devices.time_s()

    @property
    def q(self) -> Array:
        return np.asarray(self.devices.frame.q_rad, dtype=float)

    @property
    def safety(self) -> SafetyLayer:
        assert self.loop.safety is not None
        return self.loop.safety

    @property
    def record(self) -> AppleRecord | None:
        """The record of the apple in hand (None between apples, or for a sighting that is no apple)."""
        return None if self.current is None or self.current.apple is None else self.records[self.current.apple]

    def step(self, planned: Array | None) -> Cycle:
        """One control cycle: the servo's command (``planned`` None while a pick is active) or ``planned``."""
        start = self.devices.clock.now()
        cycle = device_cycle(self.loop, self.devices.camera, self.devices.laser, self.devices.arm, start, planned)
        record = self.record
        if record is not None:
            record.phase_s[self.phase] = record.phase_s.get(self.phase, 0.0) + self.cfg.control.period_s
        self.commanded, self.last_cycle = True, cycle
        range_m = self.devices.frame.laser_range_m
        self.last_range_m = self.last_range_m if range_m is None else range_m
        self._note_knocked_off()
        self._score_falling()
        if self.on_cycle is not None:
            self.on_cycle(self, cycle)
        return cycle

    def _note_knocked_off(self) -> None:
        """An apple whose stem gives way while it is not the apple in hand was knocked off the tree (by the arm, the
        gripper or the fruit in it): the score keeper notes it, and it ends dropped unless it is picked after all (one
        caught in the canopy can be). The robot does not know: it may still go for it, as it saw it in the scan."""
        held = None if self.current is None else self.current.apple
        for k, on_stem in enumerate(self._on_stem):
            if on_stem and not self.sim.attached(k):
                self._on_stem[k] = False
                if k != held:
                    during = f"apple {held}'s {self.phase}" if held is not None else str(self.phase)
                    self.records[k].knocked_off = f"knocked off its stem at {self.t_s:.2f} s, during {during}"

    def _score_falling(self) -> None:
        """Apples released over the bin are scored once they have come to rest: in the bin picked, else dropped."""
        for k, t_release in list(self.falling):
            elapsed = self.t_s - t_release
            if elapsed < SETTLE_MIN_S or (self.sim.apple_speed_m_s(k) > SETTLED_M_S and elapsed < SETTLE_MAX_S):
                continue
            self.falling.remove((k, t_release))
            p = self.sim.apple_m(k)
            if self.sim.tree.bin.holds(p):
                self.decide_apple(k, Outcome.PICKED, "in the bin")
            else:
                how = "released" if self.records[k].in_hand_at_release else "fell out of the hand on the way to the bin"
                self.decide_apple(k, Outcome.DROPPED, f"{how}, came to rest outside the bin at ({p[0]:.2f}, "
                                                      f"{p[1]:.2f}, {p[2]:.2f}) m")

    def follow(self, move: JointMove) -> Cycle:
        """One cycle of a planned joint move: its speed when the command acts (one actuation delay on)."""
        delay = self.cfg.control.actuation_delay_cycles * self.cfg.control.period_s
        qd, qdd = move.next_command(self.cfg.control.period_s, delay)
        self.limiter.follow(qd, qdd)
        return self.step(qd)

    def hold(self) -> Cycle:
        """A cycle at rest: braking inside the speed, acceleration and jerk limits while the arm still moves."""
        return self.step(self.limiter.brake(self.cfg.control.period_s))

    @property
    def at_rest(self) -> bool:
        return not np.any(self.safety.output) and self.sim.at_rest

    def decide(self, outcome: Outcome, reason: str) -> None:
        """The apple in hand ends as ``outcome`` (a sighting that is no apple is noted among the phantoms)."""
        if self.current is not None and self.current.apple is not None:
            self.decide_apple(self.current.apple, outcome, reason)
        elif self.current is not None:
            self.phantoms.append(f"{outcome}: {reason}")

    def decide_apple(self, k: int, outcome: Outcome, reason: str) -> None:
        """Apple ``k`` ends as ``outcome`` (once: the first decision stands); one knocked off its stem ends dropped
        unless it was picked after all, the harvest's own reason kept after how it came off."""
        record = self.records[k]
        if record.knocked_off and outcome is not Outcome.PICKED:
            outcome, reason = Outcome.DROPPED, f"{record.knocked_off}; then {reason}"
        if record.outcome is None:
            record.outcome, record.reason, record.t_end_s = outcome, reason, self.t_s

    # --- seeing --------------------------------------------------------------------------------------
    def aim_px(self) -> tuple[float, float] | None:
        """The centre of the fruit in the present image that lies nearest the apple in hand's line of sight from the
        scan (the segment between its nearest and farthest plausible places, projected), px; None if none is seen."""
        frame = self.devices.frame
        if self.current is None or frame.image is None:
            return None
        cam = self.cfg.camera
        T = invert_T(self.devices.T_world_cam)
        ends = [transform_point(T, p) for p in (self.current.places_m[0], self.current.places_m[-1])]
        if min(e[2] for e in ends) <= 0.0:
            return None
        a, b = (np.array([cam.u0_px + cam.f_px * e[0] / e[2], cam.v0_px + cam.f_px * e[1] / e[2]]) for e in ends)
        circles = self.loop.perception.circles(frame.image)  # type: ignore[union-attr]
        best = min(circles, key=lambda c: distance_to_path((c.u_px, c.v_px), [a, b]), default=None)
        return None if best is None else (best.u_px, best.v_px)

    def sightings(self) -> list[Sighting]:
        """The apples in the newest image, placed for each plausible radius, matched to the tree's apples."""
        frame = self.devices.frame
        if frame.image is None:
            return []
        cam = self.cfg.camera
        T_world_cam = self.devices.T_world_cam
        T_cam_world = invert_T(T_world_cam)
        truth = [transform_point(T_cam_world, self.sim.apple_m(k)) for k in range(len(self.records))]
        return [sighting(c, T_world_cam, self.cfg, _match(c, truth, cam.f_px, cam.u0_px, cam.v0_px))
                for c in self.loop.perception.circles(frame.image)]  # type: ignore[union-attr]


def sighting(c: CircleFit, T_world_cam: Array, cfg: FruitservoConfig, apple: int | None) -> Sighting:
    """The apple seen as circle ``c`` by the camera at ``T_world_cam``, placed on its line of sight for each plausible
    radius, and the stretch of that line its radii span (the plausible ones and ``harvest.fruit_radius_range_m``)."""
    cam = cfg.camera
    du, dv = c.u_px - cam.u0_px, c.v_px - cam.v0_px

    def place(radius_m: float) -> Array:
        z = radius_depth(c.r_px, cam.f_px, radius_m)
        return transform_point(T_world_cam, np.array([du * z / cam.f_px, dv * z / cam.f_px, z]))

    radii = sorted(cfg.depth.plausible_radii_m)
    smallest, largest = cfg.harvest.fruit_radius_range_m
    ray = T_world_cam[:3, :3] @ np.array([du / cam.f_px, dv / cam.f_px, 1.0])
    return Sighting(c, [place(r) for r in radii], apple, radius_depth(c.r_px, cam.f_px, radii[1]),
                    ray / np.linalg.norm(ray), (place(min(smallest, radii[0])), place(max(largest, radii[-1]))))


def _match(c: CircleFit, truth_cam_m: list[Array], f_px: float, u0_px: float, v0_px: float) -> int | None:
    """The tree's apple whose centre projects nearest the circle's, within its radius (the score keeper's match)."""
    best, best_d = None, c.r_px
    for k, p in enumerate(truth_cam_m):
        if p[2] <= 0.0:
            continue
        d = math.hypot(f_px * p[0] / p[2] + u0_px - c.u_px, f_px * p[1] / p[2] + v0_px - c.v_px)
        if d < best_d:
            best, best_d = k, d
    return best


# --- behaviours -------------------------------------------------------------------------------------
class _Step(py_trees.behaviour.Behaviour):
    """A behaviour of the harvest, with the cell it acts on."""

    def __init__(self, name: str, cell: HarvestCell) -> None:
        super().__init__(name)
        self.cell = cell


class Scan(_Step):
    """Detect every apple in view and queue those not yet known (one cycle, at rest)."""

    def update(self) -> BT:
        cell = self.cell
        cell.phase = Phase.SCAN
        cell.hold()
        known = {s.apple for s in cell.queue} | {r.index for r in cell.records if r.outcome is not None}
        for s in _within_canopy(cell.sightings(), cell.devices.T_world_cam):
            if s.apple is not None:
                if s.apple in known:
                    continue
                cell.records[s.apple].seen = True
                known.add(s.apple)
            cell.queue.append(s)
        return BT.SUCCESS


def _within_canopy(sightings: list[Sighting], T_world_cam: Array) -> list[Sighting]:
    """The sightings with their places held to the canopy: a fruiting wall is nearly flat, so an apple is
    nowhere farther than CANOPY_DEPTH_M beyond the median depth of those seen, nor nearer by more than that
    (a fruit half hidden by a leaf looks small, and so too far, for any plausible radius)."""
    if len(sightings) < 3:
        return sightings
    median = float(np.median([s.z_m for s in sightings]))
    cam = T_world_cam[:3, 3]
    out = []
    for s in sightings:
        along = float(s.ray @ T_world_cam[:3, 2])  # depth per metre along the line of sight
        depths = [float(np.clip((p - cam) @ T_world_cam[:3, 2], median - CANOPY_DEPTH_M, median + CANOPY_DEPTH_M))
                  for p in s.places_m]
        out.append(dataclasses.replace(s, places_m=[cam + s.ray * (z / along) for z in depths],
                                       z_m=float(np.clip(s.z_m, median - CANOPY_DEPTH_M, median + CANOPY_DEPTH_M))))
    return out


class Choose(_Step):
    """The next apple: nearest the camera first, an apple whose disc another still queued and nearer one
    overlaps after that one; those no pose of the arm reaches end here as unreachable."""

    def update(self) -> BT:
        cell = self.cell
        cell.current = None
        T_cam = cell.devices.T_world_cam
        while cell.queue:
            order = sorted(cell.queue, key=lambda s: float(np.linalg.norm(s.place_m - T_cam[:3, 3])))
            pick = next((s for s in order if not _behind_another(s, cell.queue)), order[0])
            cell.queue.remove(pick)
            cell.current = pick
            record = cell.record
            if record is not None:
                record.attempts += 1
                record.t_start_s = cell.t_s if math.isnan(record.t_start_s) else record.t_start_s
            why = _unreachable(cell, pick)
            if not why:
                return BT.SUCCESS
            cell.decide(Outcome.UNREACHABLE, why)
        cell.current = None
        return BT.FAILURE


def _behind_another(s: Sighting, queue: list[Sighting]) -> bool:
    """Whether another queued sighting, nearer the scan camera, overlaps this one's disc in the scan image."""
    c = s.circle
    return any(o is not s and o.z_m < s.z_m
               and math.hypot(o.circle.u_px - c.u_px, o.circle.v_px - c.v_px) < o.circle.r_px + c.r_px for o in queue)


def goal_unreachable(arm: Arm, cfg: FruitservoConfig, q_start: Array, fruit_m: Array) -> str:
    """Why no pose of the arm puts the camera at the goal for a fruit at ``fruit_m`` (base frame), in the
    configuration of ``q_start`` or another ('' when one does): the servo's own reachability search."""
    lim = cfg.limits
    reach = goal_pose(arm, cfg.hand_eye.T_ee_cam, q_start, fruit_m, cfg.control.z_star_m, lim.reach_margin_rad,
                      cfg.reach_drift_rad, lim.reach_min_sigma, cfg.singularity.length_scale)
    return "" if reach.reachable or reach.elsewhere else reach.reason


def _unreachable(cell: HarvestCell, s: Sighting) -> str:
    """Why no pose of the arm puts the camera at the goal anywhere the sighting may be ('' if one does): its places
    for the plausible radii held to the canopy, then the whole stretch of its line of sight its radii span, every
    REACH_STEP_M (the reachable part of a line of sight is an interval, which three places can straddle, and the
    canopy's hold can put them all beyond it)."""
    near, far = s.span_m
    steps = np.linspace(0.0, 1.0, max(2, int(np.ceil(float(np.linalg.norm(far - near)) / REACH_STEP_M)) + 1))
    reason = ""
    for place in [*s.places_m, *(near + t * (far - near) for t in steps)]:
        why = goal_unreachable(cell.arm, cell.cfg, cell.q_scan, place)
        if not why:
            return ""
        reason = reason or why
    return reason


class MoveTo(_Step):
    """A collision-free move to ``target(cell)``: waypoints from the planner (``harvest.planner``: the straight
    joint path when clear, else RRT-Connect), each reached by a jerk-limited straight joint move; it fails, with
    the reason, when no path is found."""

    def __init__(self, name: str, cell: HarvestCell, phase: Phase, target: Callable[[HarvestCell], Array | None]) -> None:
        super().__init__(name, cell)
        self.phase, self.target = phase, target
        self.legs: list[Array] = []
        self.move: JointMove | None = None
        self.why = ""

    def initialise(self) -> None:
        cell = self.cell
        self.move, self.legs, self.why = None, [], ""
        goal = self.target(cell)
        if goal is None:
            self.why = "no pose of the arm for it"
            return
        # the apple in hand may touch the gripper only once it is held (the way to the bin)
        holding = cell.current.apple if cell.current is not None and self.phase is Phase.PLACE else None
        lim, margin = cell.arm.limits, cell.cfg.limits.joint_margin_rad
        touching = cell.sim.contacts_at(cell.q, holding)  # what it touches now it may leave, not touch anew

        def in_box(q: Array) -> bool:  # the camera inside the safety layer's box, by the servo's own rule
            return not cell.servo.leaves_workspace([(cell.arm.T_base_ee(q) @ cell.cfg.hand_eye.T_ee_cam)[:3, 3]])

        def valid(q: Array) -> bool:
            return in_box(q) and not (cell.sim.contacts_at(q, holding) - touching)

        lo, hi, budget = lim.q_min_rad + margin, lim.q_max_rad - margin, cell.cfg.harvest.plan_checks
        path = plan_path(cell.q, goal, valid, lo, hi, budget)
        if path is None and touching:  # wedged against the scene: back out the way the gripper came in, then plan
            q_back = backed_off(cell, valid)
            rest = None if q_back is None else plan_path(q_back, goal, valid, lo, hi, budget)
            path = None if q_back is None or rest is None else [q_back, *rest]
        if path is not None:
            self.legs = path
        elif not in_box(goal):
            self.why = "the pose would take the camera out of the safety layer's workspace box"
        elif hits := sorted(cell.sim.contacts_at(goal, holding) - touching):
            self.why = f"the pose itself touches the scene ({', '.join(hits)})"
        else:
            self.why = (f"no collision-free joint path to it within {budget} pose checks of planning (the arm or the "
                        "gripper would touch the tree, the bin or another apple)")

    def update(self) -> BT:
        cell = self.cell
        cell.phase = self.phase
        if self.move is None and self.legs:
            carrying = self.phase is Phase.PLACE  # a fruit in the hand is swung no harder than it can be held
            self.move = _plan(cell, cell.q, self.legs.pop(0), cell.cfg.harvest.carry_speed_share if carrying else 1.0)
        if self.move is None:
            if self.why:
                cell.decide(Outcome.UNREACHABLE, f"{self.name}: {self.why}")
                return BT.FAILURE
            cell.hold()
            return BT.SUCCESS if cell.at_rest else BT.RUNNING
        if self.move.done:
            self.move = None
            cell.hold()
            return BT.RUNNING
        cell.follow(self.move)
        return BT.RUNNING


def backed_off(cell: HarvestCell, valid: Callable[[Array], bool]) -> Array | None:
    """Joint angles with the camera BACK_OFF_M straight back along its optical axis, the way the servo and the grasp
    came in, reached from the present pose by a straight joint path of valid poses; None if there is none."""
    cfg = cell.cfg
    T = cell.arm.T_base_ee(cell.q) @ cfg.hand_eye.T_ee_cam
    T[:3, 3] -= BACK_OFF_M * T[:3, 2]
    q = pose_ik(cell.arm, cfg.hand_eye.T_ee_cam, T, [cell.q], cfg.limits.joint_margin_rad, 0.0,
                cfg.singularity.length_scale)
    return q if q is not None and segment_clear(cell.q, q, valid) else None


def _plan(cell: HarvestCell, q_from: Array, q_to: Array, share: float = 1.0) -> JointMove | None:
    """A straight, jerk-limited joint move from rest to rest, at ``share`` of the speed, acceleration and jerk limits."""
    lim = cell.cfg.limits
    return plan_joint_move(q_from, np.zeros_like(q_from), np.zeros_like(q_from), q_to, share * cell.qd_max,
                           share * lim.joint_accel_rad_s2, share * lim.joint_jerk_rad_s3, straight=True)


def view_target(cell: HarvestCell) -> Array | None:
    """The apple in hand's viewing pose: on the scan's line of sight to it, looking along it with the scan's roll
    (a finger below, one at each upper side), ``harvest.view_standoff_m`` short of its nearest plausible place (less,
    down to VIEW_STANDOFF_MIN_SHARE of it, where the arm cannot), so that it is straight ahead whatever its size;
    of the joint solutions found that touch nothing (the tree, the bin, other apples), the nearest the present pose
    whose approach keeps clear of singular poses (``clear_approach``); else the scan pose (the servo then starts
    from there)."""
    s, cfg = cell.current, cell.cfg
    if s is None:
        return None
    T_ee_cam = cfg.hand_eye.T_ee_cam
    R_scan = (cell.arm.T_base_ee(cell.q_scan) @ T_ee_cam)[:3, :3]
    starts = _pose_starts(cell.arm, [cell.q, cell.q_scan])
    touching = cell.sim.contacts_at(cell.q)  # what the arm touches now it may go on touching
    # along the scan's line of sight first (the apple straight ahead whatever its size), else along the line
    # from the arm's shoulder (a pose the arm reaches more easily); either way short of its nearest place
    for axis in (s.ray, s.place_m - SHOULDER_M):
        R = _looking_along(axis, R_scan[:, 0])
        for share in np.linspace(1.0, VIEW_STANDOFF_MIN_SHARE, 3):
            T_view = make_T(R, s.places_m[0] - share * cfg.harvest.view_standoff_m * R[:, 2])
            found = [q for q in _solutions(cell, T_view, starts) if not cell.sim.contacts_at(q) - touching]
            if found:
                ahead = float(np.linalg.norm(s.place_m - T_view[:3, 3])) - cfg.control.z_star_m
                cell.q_view = clear_approach(cell.arm, cfg, cell.q, found, T_view, ahead)
                return cell.q_view
    cell.q_view = cell.q_scan
    return cell.q_view


def clear_approach(arm: Arm, cfg: FruitservoConfig, q_now: Array, found: list[Array], T_view: Array,
                   distance_m: float) -> Array:
    """Of the joint solutions ``found`` for the viewing pose ``T_view``, the nearest ``q_now`` whose approach (the
    camera straight on ``distance_m`` along its optical axis, to the goal) keeps off the poses where eq. 16 damps
    (every smallest singular value at least ``singularity.w0``); else the one whose approach comes least near them.
    Near a singular pose the servo gives up the orientation to keep the image features, and the camera can swing
    round the fruit rather than towards it: from a viewing pose whose approach crossed the wrist's singularity,
    the camera swung off a fruit it had straight ahead."""
    by_distance = sorted(found, key=lambda q: float(np.max(np.abs(q - q_now))))
    clearance = [approach_sigma(arm, cfg, q, T_view, distance_m) for q in by_distance]
    return next((q for q, sigma in zip(by_distance, clearance) if sigma >= cfg.singularity.w0),
                by_distance[int(np.argmax(clearance))])


def approach_sigma(arm: Arm, cfg: FruitservoConfig, q_view: Array, T_view: Array, distance_m: float) -> float:
    """The smallest singular value (eq. 16's s_n) along the camera's straight path from ``T_view`` ``distance_m`` on
    along its optical axis, the arm's joints followed from ``q_view`` every APPROACH_STEP_M (0 where they cannot
    follow it inside their limits)."""
    T_ee_cam, scale = cfg.hand_eye.T_ee_cam, cfg.singularity.length_scale
    q, lowest = q_view, camera_sigma_min(arm, T_ee_cam[:3, 3], q_view, scale)
    for d in np.arange(APPROACH_STEP_M, max(distance_m, 0.0) + 1e-9, APPROACH_STEP_M):
        T = T_view.copy()
        T[:3, 3] = T_view[:3, 3] + d * T_view[:3, 2]
        followed = pose_ik(arm, T_ee_cam, T, [q], cfg.limits.joint_margin_rad, 0.0, scale)
        if followed is None:
            return 0.0
        q, lowest = followed, min(lowest, camera_sigma_min(arm, T_ee_cam[:3, 3], followed, scale))
    return lowest


def _looking_along(axis: Array, x_ref: Array) -> Array:
    """A camera rotation whose optical axis is ``axis`` and whose image x is as near ``x_ref`` as it can be."""
    z = axis / np.linalg.norm(axis)
    x = x_ref - z * float(x_ref @ z)
    x /= np.linalg.norm(x)
    return np.column_stack([x, np.cross(z, x), z])


def _solutions(cell: HarvestCell, T_base_cam: Array, starts: list[Array]) -> list[Array]:
    """Up to VIEW_SOLUTIONS joint solutions for the camera pose, from the seeded starts in turn."""
    cfg, lim, found = cell.cfg, cell.cfg.limits, []
    for start in starts:
        q = pose_ik(cell.arm, cfg.hand_eye.T_ee_cam, T_base_cam, [start], lim.reach_margin_rad, lim.reach_min_sigma,
                    cfg.singularity.length_scale)
        if q is not None:
            found.append(q)
            if len(found) >= VIEW_SOLUTIONS:
                break
    return found


class ServoTo(_Step):
    """The project's servo to the apple in hand; a target lost from view is tried again (``harvest.retries``)
    from its viewing pose, reached by a checked move like any other."""

    def initialise(self) -> None:
        self.back: MoveTo | None = None
        self._start()

    def _start(self) -> None:
        cell = self.cell
        if cell.current is not None and cell.current.apple is not None:
            cell.sim.set_target(cell.current.apple)
        cell.limiter.reset()  # the servo starts from rest, with its own limiter
        self.why_not = cell.loop.start(cell.aim_px())

    def update(self) -> BT:
        cell = self.cell
        cell.phase = Phase.SERVO
        if self.why_not:
            cell.decide(Outcome.LOST, f"the servo could not start: {self.why_not}")
            return BT.FAILURE
        if self.back is not None:
            return self._back_to_view()
        cycle = cell.step(None)
        if cell.loop.active:
            return BT.RUNNING
        status, detail = cell.servo.status, (cycle.telemetry.detail if cycle.telemetry else "")
        fruit = cell.devices.frame.fruit_cam_m
        if cell.record is not None and fruit is not None:
            cell.record.servo_error_mm = 1000.0 * float(np.linalg.norm(fruit - [0.0, 0.0, cell.cfg.control.z_star_m]))
        if status is Status.REACHED:
            return BT.SUCCESS
        record = cell.record
        tries = 0 if record is None else record.attempts
        if status is Status.TARGET_LOST and tries <= cell.cfg.harvest.retries and cell.q_view is not None:
            if record is not None:
                record.attempts += 1
            self.back = MoveTo("back to the viewing pose", cell, Phase.SERVO, lambda c: c.q_view)
            self.back.initialise()
            return self._back_to_view()
        outcome = Outcome.UNREACHABLE if status in (Status.UNREACHABLE, Status.BLOCKED) else Outcome.LOST
        cell.decide(outcome, f"servo: {status} ({detail})")
        return BT.FAILURE

    def _back_to_view(self) -> BT:
        assert self.back is not None
        status = self.back.update()
        if status is BT.RUNNING:
            return status
        self.back = None
        if status is BT.FAILURE:  # MoveTo gave its reason
            return BT.FAILURE
        self._start()
        return BT.RUNNING


def grasp_advance_m(cfg: FruitservoConfig, radius_m: float) -> float:
    """How much further than the servo's goal the gripper moves onto a fruit of ``radius_m`` before it closes:
    ``harvest.grasp_advance_m``, less where that would bring the lens within GRASP_CLEARANCE_M of the skin, m."""
    return max(0.0, min(cfg.harvest.grasp_advance_m, cfg.control.z_star_m - radius_m - GRASP_CLEARANCE_M))


def holds_fruit(cell: HarvestCell) -> str | None:
    """'' when the gripper holds a fruit, by what the robot senses: at least ``harvest.min_fingers`` fingers held open
    short of their closed angle by something, and the laser's range to something within the goal depth (a fruit
    between the fingers, not a branch), or no reading just after one nearer than WINDOW_M (a fruit the fingers
    drew back against the laser's window, nearer than it reads); else why not; None while the laser gives no
    reading to tell."""
    fingers = cell.sim.finger_angles_rad
    blocked = int(np.sum(fingers < FINGER_CLOSED_RAD - BLOCKED_SHORT_RAD))
    if blocked < cell.cfg.harvest.min_fingers:
        return f"{blocked} finger(s) closed on something, {cell.cfg.harvest.min_fingers} needed"
    range_m = cell.devices.frame.laser_range_m
    if range_m is None:  # a fruit on the window, nothing in the beam, or a dropped reading
        return "" if cell.last_range_m <= WINDOW_M else None
    if range_m > cell.cfg.control.z_star_m:
        return f"the fingers closed on something, but the laser sees nothing nearer than {range_m * 1000:.0f} mm"
    return ""


class Grasp(_Step):
    """Move the gripper ``harvest.grasp_advance_m`` further onto the fruit, then close the fingers at rest; the
    grasp holds when the gripper senses a fruit between its fingers (``holds_fruit``)."""

    def initialise(self) -> None:
        cell = self.cell
        self.T0 = cell.devices.T_world_cam.copy()
        self.t0 = math.nan
        radius = cell.servo.fruit_radius_m
        self.advance_m = grasp_advance_m(cell.cfg, radius)
        # the fingers opened only as wide as the fruit needs where they will close on it, so that they reach round it
        # less far into the branches and close from nearer; not during the servo, where they would stand in the view
        cell.sim.preshape(radius, cell.cfg.control.z_star_m - self.advance_m)
        cell.limiter.reset()

    def update(self) -> BT:
        cell, h = self.cell, self.cell.cfg.harvest
        cell.phase = Phase.GRASP
        if math.isnan(self.t0):
            # the advance slows as it arrives (v = gain x what is left), so that the arm, one period late and
            # braking inside its jerk limit, does not carry the lens on into the fruit and push it off its stem
            left = self.advance_m - float((cell.devices.T_world_cam[:3, 3] - self.T0[:3, 3]) @ self.T0[:3, 2])
            speed = min(h.pull_speed_m_s, ADVANCE_GAIN_S * left)
            if left > ADVANCE_DONE_M and camera_move(cell, np.array([0.0, 0.0, speed]), np.zeros(3)):
                return BT.RUNNING
            cell.hold()
            if not cell.at_rest:
                return BT.RUNNING
            self.t0 = cell.t_s
            cell.sim.grip(True)
            return BT.RUNNING
        cell.hold()
        elapsed = cell.t_s - self.t0
        if elapsed < 2 * cell.cfg.control.period_s or (not cell.sim.fingers_settled and elapsed < h.grip_close_s):
            return BT.RUNNING
        why = holds_fruit(cell)
        if why is None and elapsed < h.grip_close_s + LASER_WAIT_S:  # a dropped reading: wait for the next
            return BT.RUNNING
        if why == "":
            cell.sim.lock_fingers()
            return BT.SUCCESS
        cell.decide(Outcome.GRASP_MISSED, why or "the laser sees nothing between the fingers")
        return BT.FAILURE


def camera_move(cell: HarvestCell, v_cam_m_s: Array, w_cam_rad_s: Array) -> bool:
    """One cycle of the camera twist (v, w), camera frame, through the damped least squares and the joint limiter;
    False (nothing sent) when that command would bring a joint near its limit (the servo's own rule)."""
    R = cell.devices.T_world_cam[:3, :3]
    J = cell.arm.kinematics(cell.q, cell.cfg.hand_eye.T_ee_cam[:3, 3])[1]
    sing, period = cell.cfg.singularity, cell.cfg.control.period_s
    qd = dls_joint_velocity(J, np.concatenate([R @ v_cam_m_s, R @ w_cam_rad_s]), sing.lambda0, sing.w0,
                            sing.length_scale).qd_rad_s
    before = cell.limiter.state
    command = cell.limiter.step(qd, period)
    if _near_limit(cell, command):
        cell.limiter.state = before
        return False
    cell.step(command)
    return True


class Detach(_Step):
    """The pick pattern (``harvest.pattern``): a bend about the fruit's centre or a twist about the optical axis,
    then a pull straight back along it, each a camera twist through the damped least squares and the joint
    limiter; then the gripper tells whether it still holds the fruit."""

    def initialise(self) -> None:
        cell, h = self.cell, self.cell.cfg.harvest
        turn = {"pull": [], "bend-then-pull": [("bend", h.bend_rad)], "twist": [("twist", h.twist_rad)]}[h.pattern]
        self.moves = turn + [("pull", h.pull_distance_m + h.retreat_m)]
        self.T0 = cell.devices.T_world_cam.copy()
        self.t_rest = cell.t_s
        cell.limiter.reset()

    def update(self) -> BT:
        cell, h, ctl = self.cell, self.cell.cfg.harvest, self.cell.cfg.control
        cell.phase = Phase.DETACH
        T = cell.devices.T_world_cam
        while self.moves:
            kind, amount = self.moves[0]
            done = (_turned(self.T0, T) if kind != "pull" else float((self.T0[:3, 3] - T[:3, 3]) @ self.T0[:3, 2]))
            if done < amount:
                break
            self.moves.pop(0)
            self.T0 = T.copy()
        if not self.moves:
            cell.hold()
            held = holds_fruit(cell)
            if not cell.at_rest:
                self.t_rest = cell.t_s
                return BT.RUNNING
            if held is None and cell.t_s - self.t_rest < LASER_WAIT_S:  # a dropped reading: wait for the next
                return BT.RUNNING
            if held == "":
                return BT.SUCCESS
            k = None if cell.current is None else cell.current.apple
            on_tree = k is not None and cell.sim.attached(k)
            cell.decide(Outcome.STEM_HELD if on_tree else Outcome.DROPPED,
                        "the fruit slipped out of the grip during the pull" + (" and stayed on its stem" if on_tree else ""))
            return BT.FAILURE
        kind, _ = self.moves[0]
        if kind == "pull":
            v, w = np.array([0.0, 0.0, -h.pull_speed_m_s]), np.zeros(3)
        else:
            w = h.turn_speed_rad_s * np.array([1.0, 0.0, 0.0] if kind == "bend" else [0.0, 0.0, 1.0])
            v = -np.cross(w, [0.0, 0.0, ctl.z_star_m - h.grasp_advance_m])  # turn about the fruit's centre
        if not camera_move(cell, v, w):  # a joint near its limit: the pattern ends here, the gripper tells the rest
            self.moves = []
            cell.hold()
        return BT.RUNNING


def _near_limit(cell: HarvestCell, qd: Array) -> bool:
    """Whether the arm, sent ``qd`` for one more period and then braked, would come within ``limits.joint_margin_rad``
    of a joint limit (the servo's own rule for its path)."""
    lim, margin, period = cell.arm.limits, cell.cfg.limits.joint_margin_rad, cell.cfg.control.period_s
    ahead = cell.q + qd * cell.cfg.control.actuation_delay_cycles * period
    stop_at = ahead + np.where(np.abs(cell.limiter.stopping_travel()) > np.abs(cell.safety.braking_travel(qd, period)),
                               cell.limiter.stopping_travel(), cell.safety.braking_travel(qd, period))
    return bool(np.any(stop_at < lim.q_min_rad + margin) or np.any(stop_at > lim.q_max_rad - margin))


def _turned(T0: Array, T: Array) -> float:
    """The angle between two camera orientations, rad."""
    cos = (np.trace(T0[:3, :3].T @ T[:3, :3]) - 1.0) / 2.0
    return float(np.arccos(np.clip(cos, -1.0, 1.0)))


class Release(_Step):
    """Open the fingers over the bin (``HarvestSim.release``: the squeeze eased off, then wide open) and stay still
    until the fruit has fallen clear of them: the fingers open and the laser seeing nothing within the goal depth
    for RELEASE_CLEAR_S (the fruit has left its beam, and falls on past the finger tips meanwhile), for at most
    ``harvest.grip_open_s`` + RELEASE_WAIT_S. The fruit is scored once it has come to rest (the arm goes on
    meanwhile). Going on as soon as the fingers stood open, the arm's next move could bat a fruit still falling
    between them out over the tree."""

    def initialise(self) -> None:
        cell = self.cell
        self.t0 = cell.t_s
        self.t_clear = math.nan  # since when the laser has seen nothing within the goal depth
        if cell.record is not None:  # for the score: a fruit no finger touches now fell out on the way
            cell.record.in_hand_at_release = cell.sim.fingers_on(cell.record.index) > 0
        cell.sim.release()

    def update(self) -> BT:
        cell = self.cell
        cell.phase = Phase.RELEASE
        cell.hold()
        range_m = cell.devices.frame.laser_range_m
        if not cell.sim.fingers_open or (range_m is not None and range_m <= cell.cfg.control.z_star_m):
            self.t_clear = math.nan
        elif math.isnan(self.t_clear):
            self.t_clear = cell.t_s
        waited = cell.t_s - self.t0 >= cell.cfg.harvest.grip_open_s + RELEASE_WAIT_S
        if (math.isnan(self.t_clear) or cell.t_s - self.t_clear < RELEASE_CLEAR_S) and not waited:
            return BT.RUNNING
        cell.sim.grip(False)  # back to the open angle, nearer the gripper, for the moves ahead
        s = cell.current
        if s is not None and s.apple is not None:
            cell.records[s.apple].t_released_s = cell.t_s
            cell.falling.append((s.apple, cell.t_s))
        elif s is not None:
            cell.phantoms.append("released: something that was no apple of the tree")
        cell.current, cell.q_view = None, None
        return BT.SUCCESS


class Recover(_Step):
    """After a failed step: open the gripper, back off to the viewing pose (else the scan pose), go on."""

    def initialise(self) -> None:
        self.t0 = self.cell.t_s
        self.cell.sim.grip(False)
        self.back: MoveTo | None = None

    def update(self) -> BT:
        cell = self.cell
        cell.phase = Phase.RECOVER
        if cell.current is None:
            return BT.SUCCESS
        if self.back is None:
            cell.hold()
            if cell.t_s - self.t0 < cell.cfg.harvest.grip_open_s or not cell.at_rest:
                return BT.RUNNING
            self.back = MoveTo("back off", cell, Phase.RECOVER,
                               lambda c: c.q_view if c.q_view is not None else c.q_scan)
            self.back.initialise()
        status = self.back.update()
        if status is BT.RUNNING:
            return status
        if status is BT.FAILURE:  # nowhere checked to go: stay at rest here
            cell.hold()
        cell.current, cell.q_view = None, None
        return BT.SUCCESS


class Finish(_Step):
    """The harvest's end: once the last released apple has come to rest, every apple without an outcome was
    never seen (hidden) or never tried (dropped, if it was knocked off its stem)."""

    def update(self) -> BT:
        cell = self.cell
        cell.hold()
        if cell.falling:
            return BT.RUNNING
        for r in cell.records:
            if r.outcome is None:
                cell.decide_apple(r.index, Outcome.HIDDEN if not r.seen else Outcome.LOST,
                                  "never seen from the scan pose" if not r.seen else "seen but never tried")
        return BT.SUCCESS


class UntilNoneLeft(py_trees.decorators.Decorator):
    """Run the child once per queued apple, until the queue is empty."""

    def __init__(self, name: str, child: py_trees.behaviour.Behaviour, cell: HarvestCell) -> None:
        super().__init__(name=name, child=child)
        self.cell = cell

    def update(self) -> BT:
        if self.decorated.status is BT.RUNNING:
            return BT.RUNNING
        return BT.SUCCESS if not self.cell.queue else BT.RUNNING


def _apples(cell: HarvestCell, name: str) -> py_trees.behaviour.Behaviour:
    pick = py_trees.composites.Sequence("pick", memory=True, children=[
        Choose("choose", cell),
        MoveTo("viewing pose", cell, Phase.VIEW, view_target),
        ServoTo("servo", cell),
        Grasp("grasp", cell),
        Detach("detach", cell),
        MoveTo("to the bin", cell, Phase.PLACE, lambda c: c.q_bin),
        Release("release", cell),
    ])
    return UntilNoneLeft(name, py_trees.composites.Selector("pick or recover", memory=True,
                                                            children=[pick, Recover("recover", cell)]), cell)


def harvest_tree(cell: HarvestCell) -> py_trees.behaviour.Behaviour:
    """The whole harvest (see the module's docstring)."""
    def scan_pose_of(c: HarvestCell) -> Array:
        return c.q_scan

    return py_trees.composites.Sequence("harvest", memory=True, children=[
        MoveTo("scan pose", cell, Phase.SCAN, scan_pose_of), Scan("scan", cell), _apples(cell, "each apple"),
        MoveTo("scan pose again", cell, Phase.SCAN, scan_pose_of), Scan("scan again", cell),
        _apples(cell, "each apple seen now"),
        MoveTo("park", cell, Phase.SCAN, scan_pose_of), Finish("finish", cell),
    ])


def run_harvest_tree(cell: HarvestCell) -> py_trees.common.Status:
    """Tick the harvest once per control cycle until it ends (or runs ``MAX_SECONDS_PER_APPLE`` per apple);
    a tick in which no behaviour commanded holds the arm at rest."""
    root = harvest_tree(cell)
    limit_s = MAX_SECONDS_PER_APPLE * max(1, len(cell.records))
    while root.status not in (BT.SUCCESS, BT.FAILURE) and cell.t_s < limit_s:
        cell.commanded = False
        root.tick_once()
        if not cell.commanded:
            cell.hold()
        if cell.safety.latched:
            break
    for r in cell.records:
        if r.outcome is None:
            if cell.safety.latched:
                detail = cell.last_cycle.safety.detail if cell.last_cycle is not None else ""
                why = f"the safety layer stopped the harvest ({cell.safety.latched}: {detail})"
            elif root.status is BT.FAILURE:
                tip = root.tip()
                why = f"the harvest sequence failed ({tip.name if tip is not None else 'no step'})"
            else:
                why = f"the harvest ran out of time ({limit_s:g} s)"
            r.outcome, r.reason, r.t_end_s = Outcome.LOST, why, cell.t_s
    return root.status
