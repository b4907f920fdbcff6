"""The harvest simulator: the MuJoCo engine with a gripper to command, stems that break, and a record of
every force on the fruit and every touch of a branch.

After each physics step it reads:

- each stem's load, from the force f and moment m its weld carries at the fruit's end of the stem:
  load = |f| / F_pull + |m| / (F_pull L), with the stem's pull-off force F_pull and the lever L
  (``harvest.tree.DETACH_LEVER_M``); at load >= 1 the weld is removed and the fruit falls free;
- the contacts: the largest normal force on each fruit (the bruise proxy) and from the fingers
  (the grip force), which fingers touch which fruit, and each first touch of the arm or gripper
  with a branch, the trunk or the bin (a collision, kept with its time).
"""

from __future__ import annotations

import copy
import math
from dataclasses import dataclass

import mujoco  # fruitservo.sim (imported first, as this module's package's dependency) chose the GL backend
import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.geometry import Array
from fruitservo.harvest.scene import (
    FINGER_CLOSED_RAD, FINGER_KP_N_M_RAD, FINGER_OPEN_RAD, FINGER_PAD_M, FINGER_RELEASE_RAD, FINGER_RIM_M, OBSTACLE,
    HarvestHandles,
)
from fruitservo.harvest.tree import DETACH_LEVER_M, Tree
from fruitservo.sim.sensors import LaserNoise
from fruitservo.sim.world import MujocoSim

SETTLED_RAD_S = 0.05  # fingers slower than this have closed (on the fruit, or on nothing)
NOISE_FRAMES = 8  # the camera's sensor noise: one of these patterns of 0/1 levels on each frame
HOLD_TORQUE_N_M = 6.0   # what a locked finger's gear holds before it gives: a self-locking worm holds many times its
                        # motor's torque (at 2 N m the finger below, which carries the fruit, gave way in the carry)
HOLD_KP_N_M_RAD = 30.0  # and how stiffly
RELEASE_RAD_S = 1.5  # how fast a release runs the fingers' targets out (``release``)
PRESHAPE_CLEARANCE_M = 0.01  # a preshaped finger's pad passes this far outside the fruit's skin
PLAN_CLEARANCE_M = 0.01  # a planned pose counts as touching the tree or the bin this near them (the arm, a period
                         # late and jerk-limited, follows its planned joint line only to within a few millimetres)


@dataclass(frozen=True, slots=True)
class Collision:
    """A first touch of the arm or the gripper (``part``) with an obstacle, at ``t_s``."""

    t_s: float
    part: str
    obstacle: str


class HarvestSim(MujocoSim):
    """One compiled harvest scene, stepped at the control period."""

    def __init__(self, model: mujoco.MjModel, handles: HarvestHandles, cfg: FruitservoConfig, q0_rad: Array,
                 tree: Tree, laser: LaserNoise, rng: np.random.Generator, render: bool = True) -> None:
        super().__init__(model, handles, cfg, q0_rad, laser, (), rng, render=False)
        self.tree = tree
        n = len(tree.apples)
        self._finger_qadr = np.array([model.joint(j).qposadr[0] for j in handles.finger_joints])
        self._finger_vadr = np.array([model.joint(j).dofadr[0] for j in handles.finger_joints])
        self._actuators = np.array([model.actuator(a).id for a in handles.finger_actuators])
        self._fingers = frozenset(model.geom(g).id for g in handles.finger_geoms)
        self._gripper = self._fingers | {model.geom("palm").id}
        self._apples = np.array([model.geom(g).id for g in handles.apple_geoms])
        self._apple_bodies = np.array([model.body(b).id for b in handles.apple_bodies])
        self._welds = np.array([model.equality(w).id for w in handles.stem_welds])
        self._pull_off_n = np.array([a.pull_off_n for a in tree.apples])
        self._grip_torque = cfg.harvest.grip_torque_n_m
        self._obstacles = {model.geom(g).id for g in handles.obstacle_geoms}
        self._parts = {g for g in range(model.ngeom) if model.geom_contype[g] & OBSTACLE}
        self._apple_of_geom = {int(g): k for k, g in enumerate(self._apples)}
        self.peak_force_n = np.zeros(n)       # largest contact force on each fruit, any contact
        self.peak_grip_n = np.zeros(n)        # largest force of one finger on each fruit
        self.peak_load = np.zeros(n)          # largest stem load (1: it gives way)
        self.collisions: list[Collision] = []
        self._touching: list[set[int]] = [set() for _ in range(n)]
        self._touched_pairs: set[tuple[int, int]] = set()
        self.data.qpos[self._finger_qadr] = FINGER_OPEN_RAD
        self.data.ctrl[self._actuators] = FINGER_OPEN_RAD
        self.closing = False  # whether the fingers were last told to close on the fruit
        self.locked = False   # whether their drives are locked on it (``lock_fingers``)
        self.releasing = False  # whether they are letting it go (``release``)
        mujoco.mj_forward(model, self.data)
        self._plan_model = copy.deepcopy(model)  # the planning checks' model: obstacles PLAN_CLEARANCE_M thicker
        self._plan_model.geom_margin[sorted(self._obstacles)] = PLAN_CLEARANCE_M
        self._scratch = mujoco.MjData(self._plan_model)
        self._noise: Array | None = None
        self._frames = 0
        if render:  # the first frame shows the fingers open
            self._start_camera()

    def render(self) -> Array:
        """The camera's image with sensor noise (a real camera never gives the same picture twice: a fruit held
        against the lens is not a frozen camera), H x W x 3 uint8."""
        image = super().render()
        if self._noise is None:
            self._noise = self.rng.integers(0, 2, (NOISE_FRAMES, *image.shape), dtype=np.uint8)
        self._frames += 1
        return image + self._noise[self._frames % NOISE_FRAMES] * (image < 255)

    # --- the gripper ----------------------------------------------------------------------------
    def grip(self, close: bool) -> None:
        """Close the fingers (each pressing with at most ``harvest.grip_torque_n_m``) or open them."""
        self._drive(FINGER_KP_N_M_RAD, self._grip_torque)
        self.data.ctrl[self._actuators] = FINGER_CLOSED_RAD if close else FINGER_OPEN_RAD
        self.closing, self.locked, self.releasing = close, False, False

    def release(self) -> None:
        """Let the fruit go into the bin: the locked drives run their targets out at RELEASE_RAD_S to
        FINGER_RELEASE_RAD (``_unwind``), so that the squeeze eases off over some 50 ms before the fingers part
        and the fruit drops, rather than springing it out of the hand (opened at once, a fruit squeezed between
        pads that touch it behind its equator shot forwards out of the bin at about 0.5 m/s)."""
        self.closing, self.locked, self.releasing = False, False, True

    def _unwind(self) -> None:
        a = self._actuators
        self.data.ctrl[a] = np.maximum(self.data.ctrl[a] - RELEASE_RAD_S * self.model.opt.timestep, FINGER_RELEASE_RAD)

    def preshape(self, radius_m: float, depth_m: float) -> None:
        """Open the fingers only as wide as a fruit of ``radius_m`` whose centre lies ``depth_m`` ahead of their
        hinges needs, their pads PRESHAPE_CLEARANCE_M outside its skin there (never wider than open): the tips
        spread no wider than the fruit asks, and reach round it less far into the branches and the trunk."""
        room = FINGER_RIM_M - FINGER_PAD_M - radius_m - PRESHAPE_CLEARANCE_M  # a finger at angle t passes rim - d tan t
        self._drive(FINGER_KP_N_M_RAD, self._grip_torque)
        self.data.ctrl[self._actuators] = float(np.clip(math.atan2(room, depth_m), FINGER_OPEN_RAD, FINGER_CLOSED_RAD))
        self.closing, self.locked, self.releasing = False, False, False

    def lock_fingers(self) -> None:
        """Hold the fingers on the fruit as a self-locking drive (a worm or a lead screw) whose motor stays on at
        the grip torque does: a finger goes on closing with ``harvest.grip_torque_n_m`` wherever the fruit gives
        way (it shifts, or settles in the hand), and a pull or a swing of the fruit cannot open it (the gear holds
        up to HOLD_TORQUE_N_M). Modelled as a stiff position drive whose target ratchets inwards after every
        physics step (``_ratchet``), never outwards."""
        self._drive(HOLD_KP_N_M_RAD, HOLD_TORQUE_N_M)
        self.data.ctrl[self._actuators] = self.data.qpos[self._finger_qadr]
        self.locked = True
        self._ratchet()

    def _ratchet(self) -> None:
        """A locked finger's target: where it stands plus the grip torque's worth of stiffness, or the target it
        had, whichever is further closed."""
        squeeze = self.data.qpos[self._finger_qadr] + self._grip_torque / HOLD_KP_N_M_RAD
        a = self._actuators
        self.data.ctrl[a] = np.minimum(np.maximum(self.data.ctrl[a], squeeze), FINGER_CLOSED_RAD)

    def _drive(self, kp: float, torque_n_m: float) -> None:
        """The fingers' position drives: stiffness (N m/rad) and torque limit (N m)."""
        m, a = self.model, self._actuators
        m.actuator_gainprm[a, 0], m.actuator_biasprm[a, 1] = kp, -kp
        m.actuator_forcerange[a] = [-torque_n_m, torque_n_m]

    @property
    def finger_angles_rad(self) -> Array:
        """The fingers' hinge angles (what their encoders read), rad: 0 straight ahead, positive closed in."""
        return self.data.qpos[self._finger_qadr].copy()

    @property
    def finger_torques_n_m(self) -> Array:
        """What each finger's drive exerts (its motor current tells), N m: positive closing."""
        return self.data.actuator_force[self._actuators].copy()

    @property
    def fingers_settled(self) -> bool:
        """Whether the fingers have stopped moving."""
        return bool(np.all(np.abs(self.data.qvel[self._finger_vadr]) < SETTLED_RAD_S))

    @property
    def fingers_open(self) -> bool:
        """Whether every finger is back at its open angle (within 0.05 rad)."""
        return bool(np.all(self.data.qpos[self._finger_qadr] <= FINGER_OPEN_RAD + 0.05))

    def fingers_on(self, k: int) -> int:
        """How many fingers touch apple ``k`` (after the last physics step)."""
        return len(self._touching[k])

    # --- the fruit ------------------------------------------------------------------------------
    def set_target(self, k: int) -> None:
        """Apple ``k`` is the one the ground truth of ``sense`` (the fruit in the camera frame) follows."""
        self._target_geom = int(self._apples[k])

    def attached(self, k: int) -> bool:
        """Whether apple ``k`` still hangs on its stem."""
        return bool(self.data.eq_active[self._welds[k]])

    def apple_m(self, k: int) -> Array:
        """Apple ``k``'s centre in the world now, m."""
        return self.data.xpos[self._apple_bodies[k]].copy()

    def apple_speed_m_s(self, k: int) -> float:
        """Apple ``k``'s speed now, m/s."""
        dof = self.model.body_dofadr[self._apple_bodies[k]]
        return float(np.linalg.norm(self.data.qvel[dof:dof + 3]))

    # --- planning help --------------------------------------------------------------------------
    def contacts_at(self, q_rad: Array, holding: int | None = None) -> set[str]:
        """What the arm or the gripper would touch at the arm pose ``q_rad``, the rest of the scene as it is now:
        obstacles (branches, trunk, bin) with any part, or nearer them than PLAN_CLEARANCE_M, apples (other than
        ``holding``, the one in the hand) with the gripper; each as 'part with what'."""
        m, s = self._plan_model, self._scratch
        s.qpos[:] = self.data.qpos
        s.qpos[self._qadr] = q_rad
        mujoco.mj_kinematics(m, s)
        mujoco.mj_collision(m, s)
        apples = {int(g) for k, g in enumerate(self._apples) if k != holding}
        out = set()
        for g1, g2 in s.contact.geom[: s.ncon]:
            a, b = (int(g1), int(g2)) if int(g1) in self._parts else (int(g2), int(g1))
            if a in self._parts and (b in self._obstacles or (b in apples and a in self._gripper)):
                out.add(f"{_name(m, a)} with {_name(m, b)}")
        return out

    # --- physics watch --------------------------------------------------------------------------
    def _after_substep(self) -> None:
        if self.locked:
            self._ratchet()
        elif self.releasing:
            self._unwind()
        self._watch_contacts()
        self._watch_stems()

    def _watch_contacts(self) -> None:
        m, d = self.model, self.data
        for touching in self._touching:
            touching.clear()
        force = np.zeros(6)
        for i in range(d.ncon):
            g1, g2 = int(d.contact.geom[i][0]), int(d.contact.geom[i][1])
            k = self._apple_of_geom.get(g1, self._apple_of_geom.get(g2))
            if k is not None:
                mujoco.mj_contactForce(m, d, i, force)
                normal = abs(float(force[0]))
                self.peak_force_n[k] = max(self.peak_force_n[k], normal)
                other = g2 if self._apple_of_geom.get(g1) == k else g1
                if other in self._fingers:
                    self._touching[k].add(other)
                    self.peak_grip_n[k] = max(self.peak_grip_n[k], normal)
                continue
            a, b = (g1, g2) if g1 in self._parts else (g2, g1)
            if a in self._parts and b in self._obstacles and (a, b) not in self._touched_pairs:
                self._touched_pairs.add((a, b))
                self.collisions.append(Collision(self.t_s, _name(m, a), _name(m, b)))

    def _watch_stems(self) -> None:
        d = self.data
        rows = np.flatnonzero(d.efc_type[: d.nefc] == mujoco.mjtConstraint.mjCNSTR_EQUALITY)
        for k, weld in enumerate(self._welds):
            if not d.eq_active[weld]:
                continue
            mine = rows[d.efc_id[rows] == weld]
            if mine.size < 6:
                continue
            f, moment = d.efc_force[mine[:3]], d.efc_force[mine[3:6]]
            pull = self._pull_off_n[k]
            load = float(np.linalg.norm(f)) / pull + float(np.linalg.norm(moment)) / (pull * DETACH_LEVER_M)
            self.peak_load[k] = max(self.peak_load[k], load)
            if load >= 1.0:
                d.eq_active[weld] = 0


def _name(model: mujoco.MjModel, geom: int) -> str:
    """A geom's name, or its body's when it has none (the URDF's link geoms)."""
    name = model.geom(geom).name
    return name or model.body(model.geom_bodyid[geom]).name
