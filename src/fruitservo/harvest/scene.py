"""The harvest scene in MuJoCo (``MjSpec``): the arm with an actuated three-finger gripper, a tree whose
apples hang on stems that can break, and a padded bin.

The gripper: three fingers round the camera, 120 deg apart: one below it, one at each upper side, none
straight above it, where the stem, its spur and the branch are in the way. Three rather than two because
the finger below carries the fruit's weight once it is off its stem; spread evenly because fingers at
the sides alone (left, right, below: an earlier design) squeeze a fruit that sits a little low further
down, harder than the finger below holds, and it pushed that finger fully open; fingers
rather than suction because a suction cup needs a clean patch of skin, which a leaf or the stem's
cavity often denies it.
Each finger hinges at the palm's rim; opened, it splays outside the camera's view; a position
actuator closes it with its torque held to ``harvest.grip_torque_n_m`` (the grip-force limit).
Rubber pads grip the skin with a friction coefficient of 1.0.

An apple is a free body welded to the tip of its stem; the stem hangs from its branch on two
hinges (it swings, stiffly, within +-0.6 rad). The simulator breaks the weld once the stem's load
reaches its pull-off force (``harvest.world``); the apple then falls under gravity.

Contacts are only those that matter: fingers and palm with apples, apples with apples, the bin and
the ground; the arm and the gripper with branches, the trunk and the bin are contacts too, counted
as collisions (the arm is driven on its joint positions, so they cannot push it). Leaves touch
nothing (they bend out of the way).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path

import mujoco
import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.harvest.tree import BIN_PAD_M, Tree
from fruitservo.sim.scene import APPLE_DENSITY_KG_M3, SceneHandles, add_environment, arm_spec, quat_of

# collision bits: fingers with fruit; arm with obstacles; fruit with fruit, bin and ground
GRIP, OBSTACLE, FRUIT = 1, 2, 4
FINGER_ANGLES_RAD = (-math.pi / 6, math.pi / 2, 7 * math.pi / 6)  # about the optical axis (image x right, y
# down): upper right, below and upper left of the lens, 120 deg apart, none straight above it
FINGER_LENGTH_M = 0.075       # from the hinge: past where the pad meets a centred fruit of 30-55 mm (51-57 mm along the
                              # finger), not much further; 100 mm fingers reached round the fruit into the spur, the
                              # branch and the next apple behind it (``docs/harvest.md``)
FINGER_PAD_M = 0.008          # the rubber pad's radius (a capsule round the finger's axis)
FINGER_RIM_M = 0.055          # the hinges' distance from the optical axis
FINGER_OPEN_RAD = -0.25       # finger angle when open (negative: outwards): the tips 74 mm off the axis, at the
                              # image's corners
FINGER_RELEASE_RAD = -0.9     # over the bin they open this wide: the finger below, which carries the fruit's
                              # weight, drops away steeply (opened only to FINGER_OPEN_RAD it was a ramp the fruit
                              # rolled down and off, out over the bin's far wall); its tip stays ~30 mm above the rim
FINGER_CLOSED_RAD = 0.9       # the actuator's target when closing (the fruit stops it first)
FINGER_KP_N_M_RAD = 4.0
STEM_SWING_RAD = 0.6
SKIN_FRICTION = 1.0


@dataclass(frozen=True, slots=True)
class HarvestHandles(SceneHandles):
    """``SceneHandles`` plus what the harvest looks up: fingers, stems, obstacles, the overview camera."""

    finger_joints: tuple[str, ...] = ()
    finger_actuators: tuple[str, ...] = ()
    finger_geoms: tuple[str, ...] = ()
    stem_welds: tuple[str, ...] = ()
    obstacle_geoms: tuple[str, ...] = ()
    overview_camera: str = "overview"


def _set_collision(geom: mujoco.MjsGeom, contype: int, conaffinity: int) -> None:
    geom.contype, geom.conaffinity = contype, conaffinity


def _add_gripper(flange: mujoco.MjsBody, cfg: FruitservoConfig, grip_torque_n_m: float,
                 spec: mujoco.MjSpec) -> tuple[list[str], list[str], list[str]]:
    """Palm and three hinged fingers (gripper frame = camera frame); returns (joints, actuators, geoms)."""
    T_ee_cam = cfg.hand_eye.T_ee_cam
    grip = flange.add_body(name="gripper", pos=T_ee_cam[:3, 3], quat=quat_of(T_ee_cam[:3, :3]), gravcomp=1.0)
    palm = grip.add_geom(name="palm", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.05, 0.012, 0], pos=[0, 0, -0.014],
                         rgba=[0.2, 0.2, 0.22, 1.0])
    _set_collision(palm, GRIP | OBSTACLE, 0)
    joints, actuators, geoms = [], [], []
    for k, a in enumerate(FINGER_ANGLES_RAD):
        radial = np.array([math.cos(a), math.sin(a), 0.0])
        finger = grip.add_body(name=f"finger{k}", pos=FINGER_RIM_M * radial, gravcomp=1.0)
        name = f"finger{k}_hinge"
        finger.add_joint(name=name, type=mujoco.mjtJoint.mjJNT_HINGE, axis=np.cross(radial, [0.0, 0.0, 1.0]),
                         range=[FINGER_RELEASE_RAD - 0.05, FINGER_CLOSED_RAD + 0.05], limited=mujoco.mjtLimited.mjLIMITED_TRUE,
                         damping=0.05, armature=1e-4, ref=0.0)
        geom = finger.add_geom(name=f"finger{k}_pad", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                               fromto=[0, 0, 0, 0, 0, FINGER_LENGTH_M], size=[FINGER_PAD_M, 0, 0], rgba=[0.15, 0.35, 0.75, 1.0],
                               friction=[SKIN_FRICTION, 0.005, 0.0001], condim=4, density=600)
        _set_collision(geom, GRIP | OBSTACLE, 0)
        actuator = spec.add_actuator(name=f"finger{k}_motor", target=name, trntype=mujoco.mjtTrn.mjTRN_JOINT)
        actuator.set_to_position(kp=FINGER_KP_N_M_RAD, kv=0.05)
        actuator.forcelimited = mujoco.mjtLimited.mjLIMITED_TRUE
        actuator.forcerange = [-grip_torque_n_m, grip_torque_n_m]
        actuator.ctrlrange = [FINGER_RELEASE_RAD, FINGER_CLOSED_RAD]
        joints.append(name)
        actuators.append(actuator.name)
        geoms.append(geom.name)
    return joints, actuators, geoms


def _add_tree(spec: mujoco.MjSpec, tree: Tree) -> tuple[list[str], list[str], list[str], list[str]]:
    """Trunk, branches, a spur to each stem, stems on hinges, apples welded to them, leaves. Returns (apple bodies,
    apple geoms, welds, obstacle geoms)."""
    layout, world = tree.layout, spec.worldbody
    bark, leafy = [0.36, 0.25, 0.15, 1.0], [0.25, 0.5, 0.18, 1.0]
    tx, ty = layout.trunk_xy_m
    trunk = world.add_geom(name="trunk", type=mujoco.mjtGeom.mjGEOM_CYLINDER, size=[0.05, layout.trunk_height_m / 2, 0],
                           pos=[tx, ty, layout.trunk_height_m / 2], rgba=bark)
    _set_collision(trunk, 0, OBSTACLE)
    obstacles = ["trunk"]
    for j, (start, end) in enumerate(tree.branches):
        branch = world.add_geom(name=f"branch{j}", type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[*start, *end],
                                size=[0.015, 0, 0], rgba=bark)
        _set_collision(branch, 0, OBSTACLE)
        obstacles.append(branch.name)
    bodies, geoms, welds = [], [], []
    for i, apple in enumerate(tree.apples):
        a = apple.spec
        top = a.stem_top_m
        spur = world.add_geom(name=f"spur{i}", type=mujoco.mjtGeom.mjGEOM_CAPSULE,
                              fromto=[*apple.spur_base_m, *(top + [0, 0, 0.004])], size=[0.006, 0, 0], rgba=bark)
        _set_collision(spur, 0, OBSTACLE)
        obstacles.append(spur.name)
        stem = world.add_body(name=f"stem{i}", pos=top)
        for axis, name in (([1, 0, 0], "x"), ([0, 1, 0], "y")):
            stem.add_joint(name=f"stem{i}_{name}", type=mujoco.mjtJoint.mjJNT_HINGE, axis=axis, stiffness=layout.stem_stiffness,
                           damping=layout.stem_damping, armature=1e-4, range=[-STEM_SWING_RAD, STEM_SWING_RAD],
                           limited=mujoco.mjtLimited.mjLIMITED_TRUE)
        stalk = stem.add_geom(type=mujoco.mjtGeom.mjGEOM_CAPSULE, fromto=[0, 0, 0, 0, 0, -a.stem_m], size=[0.0025, 0, 0],
                              rgba=[0.3, 0.22, 0.1, 1], density=300)
        _set_collision(stalk, 0, 0)
        body = world.add_body(name=f"apple{i}", pos=np.array(a.centre_m))
        body.add_freejoint(name=f"apple{i}_free")
        fruit = body.add_geom(name=f"apple{i}_fruit", type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[a.radius_m, 0, 0],
                              rgba=a.rgba, density=APPLE_DENSITY_KG_M3, friction=[SKIN_FRICTION, 0.005, 0.0001], condim=4)
        _set_collision(fruit, FRUIT, GRIP | FRUIT)
        weld = spec.add_equality(name=f"stem{i}_weld", type=mujoco.mjtEq.mjEQ_WELD, objtype=mujoco.mjtObj.mjOBJ_BODY,
                                 name1=f"apple{i}", name2=f"stem{i}")
        # the weld point is the stem's end at the fruit (the abscission); the relative pose is the model's as
        # built (a zero quaternion); torque scale 1
        weld.data = np.array([0.0, 0.0, -a.stem_m] + [0.0] * 7 + [1.0, 0.0])
        weld.solref = [0.01, 1.0]
        bodies.append(body.name)
        geoms.append(fruit.name)
        welds.append(weld.name)
    for leaf in layout.leaves:
        quat = np.zeros(4)
        mujoco.mju_euler2Quat(quat, np.array(leaf.euler_rad), "xyz")
        g = world.add_geom(type=mujoco.mjtGeom.mjGEOM_ELLIPSOID, size=leaf.half_size_m, pos=leaf.pos_m, quat=quat,
                           rgba=leaf.rgba if leaf.rgba else leafy)
        _set_collision(g, 0, 0)
    return bodies, geoms, welds, obstacles


def _add_bin(spec: mujoco.MjSpec, tree: Tree) -> list[str]:
    """A box open at the top: a padded floor (soft contact) and four walls. Returns its geoms (obstacles)."""
    b = tree.bin
    cx, cy, cz = b.centre_m
    hx, hy = b.half_m
    wall, colour, names = 0.01, [0.45, 0.3, 0.15, 1.0], []
    floor = spec.worldbody.add_geom(name="bin_floor", type=mujoco.mjtGeom.mjGEOM_BOX, size=[hx, hy, BIN_PAD_M / 2],
                                    pos=[cx, cy, cz + BIN_PAD_M / 2], rgba=[0.3, 0.3, 0.32, 1.0])
    floor.solref = [0.05, 1.0]  # foam padding: a soft landing
    _set_collision(floor, 0, FRUIT | OBSTACLE)
    names.append(floor.name)
    h = b.height_m / 2
    for k, (size, offset) in enumerate((([wall, hy + wall, h], [hx + wall, 0]), ([wall, hy + wall, h], [-hx - wall, 0]),
                                        ([hx, wall, h], [0, hy + wall]), ([hx, wall, h], [0, -hy - wall]))):
        g = spec.worldbody.add_geom(name=f"bin_wall{k}", type=mujoco.mjtGeom.mjGEOM_BOX, size=size,
                                    pos=[cx + offset[0], cy + offset[1], cz + h], rgba=colour)
        _set_collision(g, 0, FRUIT | OBSTACLE)
        names.append(g.name)
    return names


def _add_overview(spec: mujoco.MjSpec) -> None:
    """A camera that sees the arm, the tree and the bin from the side and above (for the run's video)."""
    target = np.array([0.3, -0.1, 0.3])
    eye = np.array([0.35, 1.25, 0.95])
    back = (eye - target) / np.linalg.norm(eye - target)  # MuJoCo cameras look along their -z
    right = np.cross([0.0, 0.0, 1.0], back)
    right /= np.linalg.norm(right)
    R = np.column_stack([right, np.cross(back, right), back])
    spec.worldbody.add_camera(name="overview", pos=eye, quat=quat_of(R), fovy=55.0)


def build_harvest_scene(urdf_path: str | Path, ee_frame: str, cfg: FruitservoConfig,
                        tree: Tree) -> tuple[mujoco.MjSpec, HarvestHandles]:
    """The harvest scene as an ``MjSpec`` (compile it with ``spec.compile()``) and the names to look up."""
    spec, flange, arm_joints = arm_spec(urdf_path, ee_frame, cfg)
    spec.option.cone = mujoco.mjtCone.mjCONE_ELLIPTIC
    spec.option.impratio = 10.0  # firm friction: a held fruit does not creep out of the fingers
    arm_geoms = [g for g in spec.geoms]
    for g in arm_geoms:
        _set_collision(g, OBSTACLE, 0)
    joints, actuators, finger_geoms = _add_gripper(flange, cfg, cfg.harvest.grip_torque_n_m, spec)
    ground = add_environment(spec, tree.layout)
    _set_collision(ground, 0, FRUIT)
    ground.condim, ground.friction = 6, [1.0, 0.005, 0.002]  # grass: a dropped apple rolls a little and stops
    bodies, geoms, welds, obstacles = _add_tree(spec, tree)
    obstacles += _add_bin(spec, tree)
    _add_overview(spec)
    return spec, HarvestHandles(
        arm_joints=arm_joints, apple_bodies=tuple(bodies), apple_geoms=tuple(geoms), finger_joints=tuple(joints),
        finger_actuators=tuple(actuators), finger_geoms=tuple(finger_geoms), stem_welds=tuple(welds),
        obstacle_geoms=tuple(obstacles))
