"""A camera through OpenCV's ``VideoCapture`` (device index, video file or stream URL), with
intrinsics and distortion from an OpenCV calibration file, undistortion and frame time stamps."""

from __future__ import annotations

import logging
import time
from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from fruitservo.backends.protocols import CameraFrame
from fruitservo.config import CameraParams
from fruitservo.geometry import Array

LOG = logging.getLogger(__name__)


@dataclass(frozen=True, slots=True)
class Intrinsics:
    """Camera matrix K (3 x 3, px), distortion coefficients (OpenCV order) and image size (px)."""

    K: Array
    dist: Array
    width_px: int
    height_px: int

    def camera_params(self) -> CameraParams:
        """The servo's pinhole (one focal length: the mean of fx and fy)."""
        fx, fy = float(self.K[0, 0]), float(self.K[1, 1])
        if abs(fx - fy) > 0.01 * fx:
            LOG.warning("fx = %.2f and fy = %.2f differ by more than 1 %%: the servo uses their mean", fx, fy)
        return CameraParams(width_px=self.width_px, height_px=self.height_px, f_px=(fx + fy) / 2.0,
                            u0_px=float(self.K[0, 2]), v0_px=float(self.K[1, 2]))


def save_intrinsics(path: str | Path, intrinsics: Intrinsics, rms_px: float | None = None) -> None:
    """Write an OpenCV calibration file (YAML, XML or JSON by the suffix), readable by OpenCV and ROS tools."""
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_WRITE)
    fs.write("image_width", intrinsics.width_px)
    fs.write("image_height", intrinsics.height_px)
    fs.write("camera_matrix", np.asarray(intrinsics.K, dtype=float))
    fs.write("distortion_coefficients", np.asarray(intrinsics.dist, dtype=float).reshape(1, -1))
    if rms_px is not None:
        fs.write("rms_reprojection_error_px", float(rms_px))
    fs.release()


def load_intrinsics(path: str | Path) -> Intrinsics:
    """Read an OpenCV calibration file; a missing file or missing field is refused by name."""
    if not Path(path).is_file():
        raise FileNotFoundError(f"no calibration file at {path}")
    fs = cv2.FileStorage(str(path), cv2.FILE_STORAGE_READ)
    try:
        K = fs.getNode("camera_matrix").mat()
        dist = fs.getNode("distortion_coefficients").mat()
        width, height = fs.getNode("image_width").real(), fs.getNode("image_height").real()
    finally:
        fs.release()
    if K is None or K.shape != (3, 3) or dist is None or not width or not height:
        raise ValueError(f"{path} lacks camera_matrix (3 x 3), distortion_coefficients, image_width or image_height")
    return Intrinsics(K, dist.reshape(-1), int(width), int(height))


class OpenCVCamera:
    """Frames from ``cv2.VideoCapture``, undistorted to the same camera matrix (implements ``Camera``)."""

    def __init__(self, source: int | str, intrinsics: Intrinsics | None = None) -> None:
        self._capture = cv2.VideoCapture(source)
        if not self._capture.isOpened():
            raise OSError(f"cannot open the camera or stream {source!r}")
        self.intrinsics = intrinsics
        self._maps = None
        if intrinsics is not None and np.any(intrinsics.dist):
            size = (intrinsics.width_px, intrinsics.height_px)
            self._maps = cv2.initUndistortRectifyMap(intrinsics.K, intrinsics.dist, None, intrinsics.K, size, cv2.CV_32FC1)

    def read(self) -> CameraFrame | None:
        """The next frame (RGB), stamped with the monotonic time it was grabbed; ``None`` at the end or on an error."""
        ok = self._capture.grab()
        stamp = time.monotonic()
        if not ok:
            return None
        ok, bgr = self._capture.retrieve()
        if not ok or bgr is None:
            return None
        if self.intrinsics is not None and bgr.shape[:2] != (self.intrinsics.height_px, self.intrinsics.width_px):
            LOG.warning("frame is %s, the calibration is for %d x %d: frame dropped", bgr.shape[1::-1],
                        self.intrinsics.width_px, self.intrinsics.height_px)
            return None
        if self._maps is not None:
            bgr = cv2.remap(bgr, *self._maps, cv2.INTER_LINEAR)
        return CameraFrame(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), stamp)

    def close(self) -> None:
        """Release the device."""
        self._capture.release()
