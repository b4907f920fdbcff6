"""Whole harvests in MuJoCo on small trees: the outcome of every apple, each with its reason.

The trees are drawn by seed; the one-apple tree of seed 9 is one this harvest picks (a grasp that
holds, a stem that gives way, a fruit that lands in the bin), so each test changes one thing of it.
The joint-path planner (OMPL) draws its random numbers from one generator per process: the first
harvest of a process (the first test here) repeats exactly, later ones can take other paths where the
straight one is blocked, so the later tests assert what does not hang on the path taken.
"""

import dataclasses

import numpy as np
import pytest

from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.harvest.run import harvest, harvest_config, tree_for
from fruitservo.harvest.sequence import Outcome, Phase
from fruitservo.harvest.tree import TreeApple
from fruitservo.sim.devices import EngineDevices
from fruitservo.sim.layout import AppleSpec

PICKED_SEED = 9


@pytest.fixture(scope="module")
def cfg():
    return harvest_config(FruitservoConfig())


def _one_apple(cfg, **changes):
    tree = tree_for(cfg, PICKED_SEED, n_apples=1)
    return dataclasses.replace(tree, apples=(dataclasses.replace(tree.apples[0], **changes),))


def _accounted(result):
    assert len(result.records) == len(result.tree.apples)
    assert all(r.outcome is not None and r.reason for r in result.records)


def test_one_apple_is_picked_and_lands_in_the_bin(jaka, cfg):
    result = harvest(jaka, cfg, _one_apple(cfg))
    _accounted(result)
    (record,) = result.records
    assert record.outcome is Outcome.PICKED, record.reason
    assert record.phase_s[Phase.SERVO] > 0 and record.phase_s[Phase.PLACE] > 0
    assert 0 < record.t_released_s - record.t_start_s < 20
    assert record.servo_error_mm < 3.0
    assert not any(result.final_command_rad_s)


def test_the_grasps_advance_stops_short_of_the_fruit_and_leaves_it_on_its_stem(jaka, cfg):
    """The gripper's advance onto the fruit slows as it arrives: the lens stays clear of the skin (the arm, one
    period late and jerk-limited, used to carry it on into the fruit and push it off its stem before the
    fingers closed), and the fruit is still on its stem when they start to close."""
    tree = _one_apple(cfg)
    radius = tree.apples[0].spec.radius_m
    gaps, attached_at_close = [], []

    def watch(cell, _cycle):
        if cell.phase is Phase.GRASP and not cell.sim.closing:
            T = cell.devices.T_world_cam
            gaps.append(float((T[:3, :3].T @ (cell.sim.apple_m(0) - T[:3, 3]))[2]) - radius)
            attached_at_close.append(cell.sim.attached(0))

    harvest(jaka, cfg, tree, on_cycle=watch)
    assert gaps and min(gaps) > 0.003, min(gaps)
    assert all(attached_at_close)


@pytest.mark.parametrize("radius_m", [0.034, 0.045])
def test_the_fingers_open_only_as_wide_as_the_fruit_needs(jaka, cfg, radius_m):
    """Before they close, the fingers stand open round the fruit by the servo's estimate of its size: clear of its
    skin, and their tips nearer the optical axis than fully open ones (which reach round it further, into the
    branches and the trunk behind it): the smaller the fruit, the nearer."""
    from fruitservo.harvest.scene import FINGER_LENGTH_M, FINGER_OPEN_RAD, FINGER_RIM_M
    from fruitservo.harvest.world import PRESHAPE_CLEARANCE_M

    tree = _one_apple(cfg)
    tree = _one_apple(cfg, spec=dataclasses.replace(tree.apples[0].spec, radius_m=radius_m))
    tree = dataclasses.replace(tree, layout=dataclasses.replace(tree.layout, apples=(tree.apples[0].spec,)))
    gaps, tips = [], []

    def watch(cell, _cycle):
        sim = cell.sim
        if cell.phase is not Phase.GRASP or sim.closing or not sim.fingers_settled:
            return
        T = cell.devices.T_world_cam
        centre = T[:3, :3].T @ (sim.apple_m(0) - T[:3, 3])
        for name in sim.handles.finger_geoms:
            g = sim.model.geom(name).id
            axis, half = sim.data.geom_xmat[g].reshape(3, 3)[:, 2], sim.model.geom_size[g][1]
            ends = [T[:3, :3].T @ (sim.data.geom_xpos[g] + k * half * axis - T[:3, 3]) for k in (-1.0, 1.0)]
            a, b = ends
            t = np.clip((centre - a) @ (b - a) / ((b - a) @ (b - a)), 0.0, 1.0)
            gaps.append(float(np.linalg.norm(centre - (a + t * (b - a)))) - sim.model.geom_size[g][0] - radius_m)
            tips.append(float(np.hypot(*max(ends, key=lambda e: e[2])[:2])))

    harvest(jaka, cfg, tree, on_cycle=watch)
    open_tip = FINGER_RIM_M + FINGER_LENGTH_M * np.sin(-FINGER_OPEN_RAD)
    assert gaps and min(gaps) > 0.4 * PRESHAPE_CLEARANCE_M, min(gaps)
    assert max(tips) < open_tip - (0.015 if radius_m < 0.04 else 0.005), (max(tips), open_tip)


def test_locked_fingers_keep_the_squeeze_they_closed_with(jaka, cfg):
    """Once closed, the fingers' drives lock as a non-backdrivable drive does, holding the torque they were wound
    to: in the first cycle of the pull, every finger on the fruit still presses with the grip torque (a lock that
    held the fingers' angles alone let the squeeze fall to what the fruit's push gave back, about 0.4 N m)."""
    pressing = []

    def watch(cell, _cycle):
        if cell.phase is Phase.DETACH and not pressing:  # the strongest of as many fingers as touch the fruit
            pressing.extend(sorted(cell.sim.finger_torques_n_m)[-cell.sim.fingers_on(0):])

    harvest(jaka, cfg, _one_apple(cfg), on_cycle=watch)
    assert len(pressing) >= 2
    assert min(pressing) >= 0.95 * cfg.harvest.grip_torque_n_m, pressing


def test_locked_fingers_go_on_pressing_where_the_fruit_gives_way(jaka, cfg):
    """On the way to the bin the fruit shifts in the hand; a locked finger goes on closing with the grip torque
    wherever it gives way (a self-locking drive whose motor stays on), so that no finger on the fruit ever presses
    with less (a lock that held the angles the fingers closed at let a finger's squeeze fall to nothing as soon as
    the fruit moved off it, and the fruit fell out of the other two on the way). Carried at half the joints' limits:
    at full speed the fruit shakes in the hand, and a finger closing in after it presses less while it moves, by
    its drive's damping (down to 0.41 N m for a moment on this apple)."""
    least = []
    half_speed = from_dict({"harvest": {"carry_speed_share": 0.5}}, cfg)

    def watch(cell, _cycle):
        sim = cell.sim
        if cell.phase is Phase.PLACE and sim.fingers_on(0):
            least.append(min(sorted(sim.finger_torques_n_m)[-sim.fingers_on(0):]))

    result = harvest(jaka, half_speed, _one_apple(cfg), on_cycle=watch)
    assert result.records[0].outcome is Outcome.PICKED, result.records[0].reason
    assert least and min(least) >= 0.95 * cfg.harvest.grip_torque_n_m, min(least)


def test_a_locked_finger_does_not_give_way_under_the_fruit_on_the_way_to_the_bin(jaka, cfg):
    """The finger below carries the fruit, and on the way to the bin the swing presses the fruit into it; its
    self-locking gear holds (it opens no further than its drive's stiffness yields at the holding torque). A 45 mm
    apple of seed 9's tree, harvested alone: with a gear that gave at 2 N m, the finger below was pressed 0.38 rad
    open on the way and the fruit hung on the two fingers above."""
    from fruitservo.harvest.world import HOLD_KP_N_M_RAD, HOLD_TORQUE_N_M

    tree = tree_for(cfg, PICKED_SEED)
    apple = tree.apples[3]
    tree = dataclasses.replace(tree, apples=(apple,), layout=dataclasses.replace(tree.layout, apples=(apple.spec,)))
    angles = []

    def watch(cell, _cycle):
        if cell.sim.locked and cell.phase in (Phase.DETACH, Phase.PLACE):
            angles.append(cell.sim.finger_angles_rad)

    result = harvest(jaka, cfg, tree, on_cycle=watch)
    assert result.records[0].outcome is Outcome.PICKED, result.records[0].reason
    opened = np.max(angles[0] - np.min(angles, axis=0))
    assert opened <= HOLD_TORQUE_N_M / HOLD_KP_N_M_RAD, opened


def test_the_released_fruit_drops_into_the_bin_and_is_clear_of_the_fingers_before_the_arm_moves_on(jaka, cfg):
    """Over the bin the fingers ease off their squeeze and open wide, and the arm stays still until the fruit has
    left them: it drops out of the hand moving less sideways (opened at once to the servo's angle, the squeeze
    sprang it forwards at about 0.5 m/s, off the finger below as off a ramp, and the arm's next move could bat it on
    its way), and it touches no
    finger once the arm moves on."""
    released, falling, touching_when_moving = [], [], []

    def watch(cell, _cycle):
        sim = cell.sim
        released.extend([cell.t_s] if cell.phase is Phase.RELEASE and not released else [])
        if released:
            p = sim.apple_m(0)
            if not sim.fingers_on(0) and p[2] > sim.tree.bin.centre_m[2] + sim.tree.bin.height_m:
                falling.append((cell.t_s, p))  # free of the fingers, above the bin's rim
            if falling and np.any(cell.safety.output):
                touching_when_moving.append(sim.fingers_on(0))

    result = harvest(jaka, cfg, _one_apple(cfg), on_cycle=watch)
    assert result.records[0].outcome is Outcome.PICKED, result.records[0].reason
    (t0, p0), (t1, p1) = falling[0], falling[-1]
    sideways_m_s = float(np.linalg.norm((p1 - p0)[:2])) / (t1 - t0)
    assert sideways_m_s < 0.4, sideways_m_s  # 0.33 m/s on this apple; 0.52 opened at once and left at once
    assert touching_when_moving and not any(touching_when_moving)


def test_a_fruit_that_falls_out_on_the_way_to_the_bin_is_told_from_one_released_beside_it(jaka, cfg):
    """The score says whether a fruit outside the bin fell out of the hand on the way (no finger touched it as the
    release began) or was released and landed beside the bin; here it is taken out of the hand half way."""
    moved = []

    def watch(cell, _cycle):
        sim = cell.sim
        if cell.phase is Phase.PLACE and not moved and sim.fingers_on(0):
            joint = sim.model.joint("apple0_free")
            sim.data.qpos[joint.qposadr[0]:joint.qposadr[0] + 3] = [0.3, 0.6, 0.1]  # on the ground, away from the bin
            sim.data.qvel[joint.dofadr[0]:joint.dofadr[0] + 6] = 0.0
            moved.append(cell.t_s)

    result = harvest(jaka, cfg, _one_apple(cfg), on_cycle=watch)
    _accounted(result)
    (record,) = result.records
    assert moved and record.outcome is Outcome.DROPPED, record.reason
    assert record.reason.startswith("fell out of the hand on the way to the bin"), record.reason


def test_a_stem_stronger_than_the_grip_is_held_and_the_arm_ends_at_rest(jaka, cfg):
    result = harvest(jaka, cfg, _one_apple(cfg, pull_off_n=500.0))
    _accounted(result)
    (record,) = result.records
    assert record.outcome is Outcome.STEM_HELD, record.reason
    assert result.peak_load[0] < 1.0  # the stem never gave
    assert not any(result.final_command_rad_s)


def test_an_apple_out_of_reach_is_skipped_with_its_reason(jaka, cfg):
    """A 45 mm apple 1.2 m from the scan camera, out of reach. Seen from the scan it may as well be a 30 mm apple at
    0.8 m, within reach (``harvest.fruit_radius_range_m`` reaches down to 30 mm): the arm goes to look at it from its
    viewing pose, where the servo refuses it before moving on. Harvesting apples known to be no smaller than the
    plausible radii (35-59 mm), it is refused from the scan, before the arm moves for it."""
    tree = _one_apple(cfg)
    far = TreeApple(AppleSpec((0.95, 0.1, 0.42), 0.045, (0.75, 0.08, 0.08, 1.0), 0.03), 20.0, (0.97, 0.1, 0.5))
    tree = dataclasses.replace(tree, apples=(*tree.apples, far),
                               layout=dataclasses.replace(tree.layout, apples=(*tree.layout.apples, far.spec)))
    result = harvest(jaka, cfg, tree)
    _accounted(result)
    out = result.records[1]
    assert not result.reachable[1]
    assert out.outcome is Outcome.UNREACHABLE and "put the fruit on the optical axis at z*" in out.reason, out.reason
    assert Phase.GRASP not in out.phase_s and out.reason.startswith("servo: unreachable")

    sized = from_dict({"harvest": {"fruit_radius_range_m": [0.035, 0.059]}}, cfg)
    result = harvest(jaka, sized, tree)
    _accounted(result)
    out = result.records[1]
    assert out.outcome is Outcome.UNREACHABLE and "put the fruit on the optical axis at z*" in out.reason, out.reason
    assert not out.phase_s  # decided before the arm moved for it


def test_an_apple_knocked_off_its_stem_before_its_turn_ends_dropped_with_how(jaka, cfg):
    """A stem that gives way while its apple is not the one in hand (the arm, the gripper or the fruit in it knocked
    it off; here its weld is broken while the first apple is servoed) is the harvest's doing: that apple ends
    dropped, saying when and during what, whatever the harvest then tried on it (it had been scored "lost" or
    "unreachable" by that later try)."""
    tree = tree_for(cfg, PICKED_SEED, n_apples=2)
    knocked = []

    def watch(cell, _cycle):
        if cell.phase is Phase.SERVO and not knocked:
            other = 1 - cell.current.apple
            cell.sim.data.eq_active[cell.sim.model.equality(f"stem{other}_weld").id] = 0
            knocked.append(other)

    result = harvest(jaka, cfg, tree, on_cycle=watch)
    _accounted(result)
    (other,) = knocked
    record = result.records[other]
    assert record.outcome is Outcome.DROPPED, (record.outcome, record.reason)
    assert record.reason.startswith("knocked off its stem") and f"apple {1 - other}'s servo" in record.reason, record.reason


class _BlindSpell(EngineDevices):
    """For ``length_s`` once the servo has run ``after_s`` the camera sees no fruit: a grey frame with its sensor
    noise (a frame that changes, as a camera's does: not a frozen camera)."""

    def __init__(self, sim, after_s=0.4, length_s=0.6):
        super().__init__(sim)
        self.after_s, self.length_s, self.servo_since = after_s, length_s, None
        self.rng = np.random.default_rng(3)

    def camera_frame(self):
        frame = super().camera_frame()
        t = self.time_s()
        if self.servo_since is not None and self.after_s <= t - self.servo_since < self.after_s + self.length_s:
            grey = 120 + self.rng.integers(0, 3, frame.rgb.shape, dtype=np.uint8)
            return dataclasses.replace(frame, rgb=grey)
        return frame


def test_a_detection_lost_mid_servo_is_tried_again_never_forgotten(jaka, cfg):
    spells = []

    def devices(sim):
        spells.append(_BlindSpell(sim))
        return spells[0]

    def watch(cell, cycle):
        if cell.phase is Phase.SERVO and spells[0].servo_since is None:
            spells[0].servo_since = cell.t_s

    result = harvest(jaka, cfg, _one_apple(cfg), on_cycle=watch, devices=devices)
    _accounted(result)
    (record,) = result.records
    assert record.attempts >= 2  # lost, then tried again from its viewing pose (its outcome is whatever came next)
