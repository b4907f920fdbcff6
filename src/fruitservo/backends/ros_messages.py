"""ROS 2 sensor messages into checked values for the servo, refused with a reason when they make no sense.

Each function reads a message's fields (it needs no rclpy itself) and returns plain values, or
raises ``MessageRefused`` saying what is wrong. Nothing else may escape: the node turns a
refusal into a line of its status topic and carries on.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fruitservo.config import CameraParams, ConfigError
from fruitservo.geometry import Array

NANOSECONDS_PER_SECOND = 1_000_000_000
IMAGE_CHANNELS = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}


class MessageRefused(ValueError):
    """A message whose content cannot be used; the text says why."""


def stamp_s(header: object) -> float:
    """A header's stamp in seconds; refused when its nanoseconds are not below one second."""
    stamp = getattr(header, "stamp", None)
    sec, nanosec = getattr(stamp, "sec", None), getattr(stamp, "nanosec", None)
    if not isinstance(sec, int) or not isinstance(nanosec, int) or not 0 <= nanosec < NANOSECONDS_PER_SECOND:
        raise MessageRefused(f"stamp sec={sec!r} nanosec={nanosec!r} is not a time")
    return sec + nanosec * 1e-9


def _expect_size(width: int, height: int, camera: CameraParams) -> None:
    if (width, height) != (camera.width_px, camera.height_px):
        raise MessageRefused(f"image of {width} x {height} px, the camera's intrinsics are for "
                             f"{camera.width_px} x {camera.height_px} px")


def image_to_rgb(msg: object, camera: CameraParams) -> Array:
    """An uncompressed image (rgb8, bgr8, rgba8, bgra8, mono8) as H x W x 3 RGB uint8 of the camera's size."""
    import cv2

    encoding = getattr(msg, "encoding", None)
    if encoding not in IMAGE_CHANNELS:
        raise MessageRefused(f"image encoding {encoding!r} is not supported: one of {', '.join(IMAGE_CHANNELS)}")
    width, height, step = (getattr(msg, k, None) for k in ("width", "height", "step"))
    if not (isinstance(width, int) and isinstance(height, int) and isinstance(step, int)):
        raise MessageRefused("image width, height and step must be integers")
    _expect_size(width, height, camera)
    n = IMAGE_CHANNELS[encoding]
    if step < width * n:
        raise MessageRefused(f"image step {step} is shorter than a row of {width} x {n} bytes")
    data = bytes(getattr(msg, "data", b""))
    if len(data) != step * height:
        raise MessageRefused(f"image data of {len(data)} bytes, step x height = {step * height}")
    rows = np.frombuffer(data, dtype=np.uint8).reshape(height, step)[:, : width * n]
    img = rows.reshape(height, width, n)
    conversion = {"bgr8": cv2.COLOR_BGR2RGB, "rgba8": cv2.COLOR_RGBA2RGB, "bgra8": cv2.COLOR_BGRA2RGB,
                  "mono8": cv2.COLOR_GRAY2RGB}.get(encoding)
    return cv2.cvtColor(img, conversion) if conversion is not None else np.ascontiguousarray(img)


def compressed_to_rgb(msg: object, camera: CameraParams) -> Array:
    """A JPEG or PNG ``CompressedImage`` as RGB uint8 of the camera's size."""
    import cv2

    data = bytes(getattr(msg, "data", b""))
    if not data:
        raise MessageRefused("compressed image without data")
    try:
        bgr = cv2.imdecode(np.frombuffer(data, np.uint8), cv2.IMREAD_COLOR)
    except cv2.error as exc:
        raise MessageRefused(f"compressed image could not be decoded ({str(exc).strip()[:120]})") from exc
    if bgr is None:
        raise MessageRefused(f"compressed image ({getattr(msg, 'format', '')!r}, {len(data)} bytes) could not be decoded")
    _expect_size(bgr.shape[1], bgr.shape[0], camera)
    return cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)


def joint_positions(msg: object, joint_names: tuple[str, ...], q_min: Array, q_max: Array, tolerance_rad: float) -> Array:
    """The positions of ``joint_names``, in that order, picked by name from a ``JointState``; refused
    when a joint is further than ``tolerance_rad`` outside the arm's position limits."""
    names, positions = list(getattr(msg, "name", [])), list(getattr(msg, "position", []))
    if len(positions) != len(names):
        raise MessageRefused(f"joint state with {len(names)} names and {len(positions)} positions")
    if len(set(names)) != len(names):
        raise MessageRefused("joint state names a joint twice")
    index = {name: i for i, name in enumerate(names)}
    missing = [name for name in joint_names if name not in index]
    if missing:
        raise MessageRefused(f"joint state without {', '.join(missing)}")
    q = np.array([positions[index[name]] for name in joint_names], dtype=float)
    if not np.all(np.isfinite(q)):
        raise MessageRefused("joint state with a non-finite position")
    outside = np.flatnonzero((q < q_min - tolerance_rad) | (q > q_max + tolerance_rad))
    if outside.size:
        i = int(outside[0])
        raise MessageRefused(f"joint state puts {joint_names[i]} at {q[i]:.4g} rad, outside its limits "
                             f"[{q_min[i]:.3f}, {q_max[i]:.3f}] rad")
    return q


def range_m(msg: object) -> float | None:
    """A ``Range`` reading in m, or ``None`` for no reading (outside [min_range, max_range], or +-inf as
    REP 117 says); refused when its limits themselves make no sense."""
    lo, hi, r = (getattr(msg, k, math.nan) for k in ("min_range", "max_range", "range"))
    if not (math.isfinite(lo) and math.isfinite(hi) and 0.0 <= lo < hi):
        raise MessageRefused(f"range limits [{lo!r}, {hi!r}] m make no sense")
    return r if math.isfinite(r) and lo <= r <= hi else None


# Field of view a camera for fruit picking can have: narrower is a telescope, wider a fisheye the
# pinhole model does not describe.
FIELD_OF_VIEW_DEG = (5.0, 170.0)


def camera_from_info(msg: object, camera: CameraParams) -> CameraParams:
    """The intrinsics a ``CameraInfo`` gives (fx, cx, cy, width, height), checked like the config file's
    and for a horizontal field of view inside ``FIELD_OF_VIEW_DEG``."""
    k, width, height = list(getattr(msg, "k", [])), getattr(msg, "width", None), getattr(msg, "height", None)
    if len(k) != 9:
        raise MessageRefused(f"camera matrix K has {len(k)} entries, not 9")
    if not (isinstance(width, int) and isinstance(height, int)):
        raise MessageRefused(f"camera info width {width!r} and height {height!r} must be integers")
    try:
        new = dataclasses.replace(camera, f_px=float(k[0]), u0_px=float(k[2]), v0_px=float(k[5]),
                                  width_px=width, height_px=height)
    except ConfigError as exc:
        raise MessageRefused(f"camera info refused: {exc}") from exc
    fov_deg = math.degrees(2.0 * math.atan(new.width_px / (2.0 * new.f_px)))
    if not FIELD_OF_VIEW_DEG[0] <= fov_deg <= FIELD_OF_VIEW_DEG[1]:
        raise MessageRefused(f"camera info gives a {fov_deg:.3g} deg field of view, outside {FIELD_OF_VIEW_DEG} deg")
    return new
