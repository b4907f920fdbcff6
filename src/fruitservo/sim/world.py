"""The MuJoCo engine: arm tracking, rendered camera with latency, rangefinder laser, pushes, ground truth.

It implements the ``sim.devices.Engine`` protocol like the point engine. The arm is streamed joint
positions the way an industrial arm's position interface takes them: a command received at one
control period is executed over the next (one period of delay), the servo having already held it
inside the joint speed and acceleration limits. The fruit and branches run at the finer physics
step underneath.
"""

from __future__ import annotations

import mujoco  # fruitservo.sim (imported first, as this module's package) chose the offscreen GL backend
import numpy as np

from fruitservo.config import FruitservoConfig
from fruitservo.geometry import Array, invert_T, make_T, transform_point
from fruitservo.sim.disturbance import Push, push_force
from fruitservo.sim.scene import SceneHandles
from fruitservo.sim.sensors import LaserNoise, SensorFrame


class MujocoSim:
    """One compiled scene, stepped at the control period with rendering and sensors."""

    def __init__(
        self, model: mujoco.MjModel, handles: SceneHandles, cfg: FruitservoConfig, q0_rad: Array,
        laser: LaserNoise, pushes: tuple[Push, ...], rng: np.random.Generator, render: bool = True,
    ) -> None:
        cam = cfg.camera
        if abs(cam.u0_px - (cam.width_px - 1) / 2) > 1e-9 or abs(cam.v0_px - (cam.height_px - 1) / 2) > 1e-9:
            raise ValueError("the MuJoCo camera renders with the principal point at the image centre")
        self.model, self.handles, self.cfg, self.laser, self.pushes, self.rng = model, handles, cfg, laser, pushes, rng
        self.data = mujoco.MjData(model)
        self._qadr = np.array([model.joint(j).qposadr[0] for j in handles.arm_joints])
        self._vadr = np.array([model.joint(j).dofadr[0] for j in handles.arm_joints])
        self._substeps = max(1, round(cfg.control.period_s / model.opt.timestep))
        self._laser_id = model.sensor(handles.laser_sensor).adr[0]
        self._laser_site = model.site(handles.laser_site).id
        self._fruit_geoms = np.array([model.geom(g).id for g in handles.apple_geoms])
        self._target_geom = model.geom(handles.apple_geoms[0]).id
        self._push_bodies = {name: model.body(name).id for name in handles.apple_bodies}
        self._cam_site = model.site(handles.camera_site).id
        self._qd_pending = np.zeros(len(self._qadr))
        self.data.qpos[self._qadr] = q0_rad
        mujoco.mj_forward(model, self.data)
        self.t_s = 0.0
        self._renderer = None
        self._frame: tuple[float, Array] | None = None
        if render:
            self._start_camera()

    def _start_camera(self) -> None:
        """The renderer of the hand camera, and its first frame (the one the first ``sense`` reports)."""
        cam = self.cfg.camera
        self._renderer = mujoco.Renderer(self.model, cam.height_px, cam.width_px)
        self._vis = mujoco.MjvOption()
        self._vis.flags[mujoco.mjtVisFlag.mjVIS_RANGEFINDER] = 0
        self._frame = (self.t_s, self.render())

    def close(self) -> None:
        """Free the renderer (OSMesa and EGL contexts are not collected on their own)."""
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None

    def __enter__(self) -> MujocoSim:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def render(self) -> Array:
        """The camera's RGB image now, H x W x 3 uint8."""
        if self._renderer is None:
            raise RuntimeError("this simulator was built without rendering (render=False)")
        self._renderer.update_scene(self.data, camera=self.handles.camera, scene_option=self._vis)
        flags = self._renderer.scene.flags
        for flag in (mujoco.mjtRndFlag.mjRND_SHADOW, mujoco.mjtRndFlag.mjRND_REFLECTION,
                     mujoco.mjtRndFlag.mjRND_FOG, mujoco.mjtRndFlag.mjRND_HAZE):
            flags[flag] = 0  # each costs milliseconds per frame on a CPU renderer
        return self._renderer.render().copy()

    def T_world_cam(self) -> Array:
        """Camera optical frame in the world (z forward, x right, y down)."""
        return make_T(self.data.site_xmat[self._cam_site].reshape(3, 3), self.data.site_xpos[self._cam_site])

    def fruit_world_m(self) -> Array:
        """Target apple centre in the world now, m."""
        return self.data.geom_xpos[self._target_geom].copy()

    def sense(self) -> SensorFrame:
        """Joint angles and laser now; the camera frame rendered one period ago (its latency)."""
        image, image_t = None, float("nan")
        if self._renderer is not None and self._frame is not None:
            image_t, image = self._frame
            self._frame = (self.t_s, self.render())
        q = self.data.qpos[self._qadr].copy()
        fruit_cam = transform_point(invert_T(self.T_world_cam()), self.fruit_world_m())
        return SensorFrame(self.t_s, None, self._laser_reading(), q, fruit_cam, image, image_t)

    def _laser_reading(self) -> float | None:
        """The rangefinder's reading; none while a fruit is pressed against its window (MuJoCo's ray, starting
        inside the fruit, would find the fruit's far side from within: a real rangefinder reads nothing so near)."""
        d = self.data
        gap = np.linalg.norm(d.geom_xpos[self._fruit_geoms] - d.site_xpos[self._laser_site], axis=1)
        if np.any(gap <= self.model.geom_size[self._fruit_geoms, 0]):
            return self.laser.corrupt(None, self.rng)
        distance = float(d.sensordata[self._laser_id])  # -1: the ray hit nothing
        return self.laser.corrupt(distance if distance >= 0.0 else None, self.rng)

    def apply(self, qd_command_rad_s: Array) -> None:
        """Execute the previous command for one period (fruit physics at the fine step), then take this one."""
        d, dt = self.data, self.model.opt.timestep
        q_start = d.qpos[self._qadr].copy()
        for k in range(1, self._substeps + 1):
            t = self.t_s + (k - 1) * dt
            d.xfrc_applied[:] = 0.0
            for push in self.pushes:
                d.xfrc_applied[self._push_bodies[push.body], :3] += push_force(push, t)
            mujoco.mj_step(self.model, d)
            d.qpos[self._qadr] = q_start + self._qd_pending * k * dt
            d.qvel[self._vadr] = self._qd_pending
            self._after_substep()
        mujoco.mj_forward(self.model, d)
        self._qd_pending = np.asarray(qd_command_rad_s, dtype=float).copy()
        self.t_s += self._substeps * dt

    def _after_substep(self) -> None:
        """Called after each physics step (a subclass watches the physics here)."""

    @property
    def at_rest(self) -> bool:
        """True when the arm has no motion left to execute."""
        return not np.any(self._qd_pending)
