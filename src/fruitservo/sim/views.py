"""Rendered views of one apple with known truth, for measuring the perception chain.

The camera sits at the world origin with its optical frame as the world frame (z forward, x right,
y down); the apple hangs at a chosen place in that frame, optionally a third hidden by a leaf or
cut by the image border. Off the optical axis a sphere's silhouette is an ellipse whose centre is
not the projection of the sphere's centre; the truth given is the latter, which the sphere fit of
``perception.segment`` recovers and the servo needs.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import mujoco
import numpy as np

from fruitservo.config import CameraParams
from fruitservo.geometry import Array
from fruitservo.perception.detect import Detector
from fruitservo.perception.pipeline import BoxFit
from fruitservo.sim.layout import apple_colour, leaf_colour
from fruitservo.sim.scene import vertical_fov_deg


@dataclass(frozen=True, slots=True)
class ViewTruth:
    """What the perception chain should report: the fruit centre's projection and f R / z, px."""

    u_px: float
    v_px: float
    r_px: float


def view_truth(c_cam_m: Array, radius_m: float, cam: CameraParams) -> ViewTruth:
    """The projection of the sphere's centre and the radius that makes eq. 7 exact (f R / z)."""
    x, y, z = (float(a) for a in c_cam_m)
    return ViewTruth(cam.f_px * x / z + cam.u0_px, cam.f_px * y / z + cam.v0_px, cam.f_px * radius_m / z)


def render_view(
    c_cam_m: Array, radius_m: float, cam: CameraParams, rng: np.random.Generator, leaf_third: bool = False,
    rgba: tuple[float, float, float, float] | None = None,
) -> Array:
    """RGB image of an apple at ``c_cam_m`` (optical frame, m); ``leaf_third`` hides its top third behind a leaf;
    ``rgba`` colours the apple (default: a ripe red)."""
    spec = mujoco.MjSpec()
    spec.visual.quality.offsamples = 0
    spec.visual.map.znear = 0.001
    spec.stat.extent = 2.0
    spec.add_texture(name="sky", type=mujoco.mjtTexture.mjTEXTURE_SKYBOX, builtin=mujoco.mjtBuiltin.mjBUILTIN_GRADIENT,
                     rgb1=[0.55, 0.7, 0.9], rgb2=[0.9, 0.95, 1.0], width=128, height=128)
    world = spec.worldbody
    world.add_light(pos=[0.3, -1.0, -0.5], dir=[-0.2, 0.8, 1.0], diffuse=[0.75] * 3, castshadow=False)
    spec.visual.headlight.ambient = [0.35] * 3
    # foliage and ground behind the apple
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[3, 3, 0.01], pos=[0, 0, 2.5], rgba=[0.22, 0.42, 0.16, 1])
    world.add_geom(type=mujoco.mjtGeom.mjGEOM_SPHERE, size=[radius_m, 0, 0], pos=c_cam_m,
                   rgba=apple_colour(rng) if rgba is None else rgba)
    if leaf_third:
        top = np.array(c_cam_m) - [0.0, radius_m / 3.0, 0.0]   # the leaf's lower edge: a third of the diameter down
        depth = float(c_cam_m[2]) - radius_m - 0.004
        scale = depth / float(c_cam_m[2])                       # keep the edge on the same ray
        edge = np.array([top[0] * scale, top[1] * scale, depth])
        world.add_geom(type=mujoco.mjtGeom.mjGEOM_BOX, size=[2 * radius_m, radius_m, 0.0005],
                       pos=edge - [0.0, radius_m, 0.0], rgba=leaf_colour(rng))
    quat = np.zeros(4)
    mujoco.mju_axisAngle2Quat(quat, np.array([1.0, 0.0, 0.0]), math.pi)  # MuJoCo cameras look along -z
    world.add_camera(name="cam", pos=[0, 0, 0], quat=quat, fovy=vertical_fov_deg(cam.f_px, cam.height_px))
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    with mujoco.Renderer(model, cam.height_px, cam.width_px) as renderer:
        renderer.update_scene(data, camera="cam")
        return renderer.render().copy()


@dataclass(frozen=True, slots=True)
class ViewError:
    """One rendered view's fit against the truth: centre error (px) and relative radius error."""

    case: str
    z_m: float
    centre_px: float
    radius_rel: float


def fit_error(c_cam_m: Array, radius_m: float, cam: CameraParams, detector: Detector, fit: BoxFit,
              rng: np.random.Generator, case: str = "unoccluded") -> ViewError | None:
    """Render a view of ``case`` (unoccluded or leaf), run the detector and ``fit`` in each box, and compare
    the circle nearest the truth with it; ``None`` when nothing was fitted."""
    image = render_view(np.asarray(c_cam_m), radius_m, cam, rng, leaf_third=case == "leaf")
    truth = view_truth(np.asarray(c_cam_m), radius_m, cam)
    fits = [f for f in (fit(image, b) for b in detector.detect(image)) if f is not None]
    if not fits:
        return None
    best = min(fits, key=lambda f: math.hypot(f.u_px - truth.u_px, f.v_px - truth.v_px))
    return ViewError(case, float(c_cam_m[2]), math.hypot(best.u_px - truth.u_px, best.v_px - truth.v_px),
                     abs(best.r_px - truth.r_px) / truth.r_px)


def border_place(z_m: float, radius_m: float, cam: CameraParams, edge: str) -> Array:
    """A fruit place at depth ``z_m`` with a third of its diameter beyond the image ``edge``."""
    r_px = cam.f_px * radius_m / z_m
    u = {"right": cam.width_px - r_px / 3, "left": r_px / 3}.get(edge, cam.u0_px)
    v = cam.height_px - r_px / 3 if edge == "bottom" else cam.v0_px
    return np.array([(u - cam.u0_px) * z_m / cam.f_px, (v - cam.v0_px) * z_m / cam.f_px, z_m])


def rendered_evaluation(cam: CameraParams, detector: Detector, fit: BoxFit, seed: int = 0,
                        per_depth: int = 3) -> list[ViewError | None]:
    """Unoccluded fruit from 90 to 600 mm at random places inside the image, a third hidden by a
    leaf, and a third cut by each border; ``fit`` gives the circle in a box."""
    rng = np.random.default_rng(seed)
    radius = 0.047
    results = []
    for z in (0.09, 0.12, 0.2, 0.3, 0.45, 0.6):
        room = max(0.0, 230.0 - cam.f_px * radius / z) * z / cam.f_px
        for _ in range(per_depth):
            results.append(fit_error(np.array([rng.uniform(-room, room), rng.uniform(-room, room), z]), radius, cam,
                                     detector, fit, rng))
    for z in (0.15, 0.3, 0.5):
        results.append(fit_error(np.array([0.01 * z / 0.3, -0.01 * z / 0.3, z]), radius, cam, detector, fit, rng, "leaf"))
    for z, edge in ((0.15, "right"), (0.3, "left"), (0.3, "bottom"), (0.5, "right")):
        error = fit_error(border_place(z, radius, cam, edge), radius, cam, detector, fit, rng)
        results.append(None if error is None else ViewError(f"border {edge}", error.z_m, error.centre_px, error.radius_rel))
    return results
