"""Image messages of every supported encoding become the same RGB array; bad encodings are refused."""

import numpy as np
import pytest

pytest.importorskip("rclpy", reason="the ROS 2 suite runs in the .venv-ros environment (scripts/test)")

import cv2  # noqa: E402
from sensor_msgs.msg import Image  # noqa: E402

from fruitservo.backends.ros_messages import MessageRefused, image_to_rgb  # noqa: E402
from fruitservo.config import CameraParams  # noqa: E402

RGB = np.random.default_rng(0).integers(0, 255, (16, 20, 3), dtype=np.uint8)
CAMERA = CameraParams(width_px=20, height_px=16, u0_px=9.5, v0_px=7.5)


def message(encoding, array, pad=0):
    h, w = array.shape[:2]
    channels = 1 if array.ndim == 2 else array.shape[2]
    rows = np.zeros((h, w * channels + pad), np.uint8)
    rows[:, : w * channels] = array.reshape(h, -1)
    return Image(height=h, width=w, encoding=encoding, step=w * channels + pad, data=rows.tobytes())


@pytest.mark.parametrize(
    ("encoding", "array"),
    [("rgb8", RGB), ("bgr8", RGB[..., ::-1]), ("rgba8", np.dstack([RGB, np.full(RGB.shape[:2], 255, np.uint8)])),
     ("bgra8", np.dstack([RGB[..., ::-1], np.zeros(RGB.shape[:2], np.uint8)]))],
)
def test_encodings_give_rgb(encoding, array):
    assert np.array_equal(image_to_rgb(message(encoding, np.ascontiguousarray(array), pad=3), CAMERA), RGB)


def test_mono_and_unknown_encodings():
    gray = cv2.cvtColor(RGB, cv2.COLOR_RGB2GRAY)
    assert np.array_equal(image_to_rgb(message("mono8", gray), CAMERA)[..., 1], gray)
    with pytest.raises(MessageRefused, match="16UC1"):
        image_to_rgb(message("16UC1", gray), CAMERA)
