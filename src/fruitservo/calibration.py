"""Camera and hand-eye calibration from chessboard images (OpenCV), with residuals to judge them."""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fruitservo.backends.camera import Intrinsics
from fruitservo.geometry import Array, invert_T, make_T

CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)


def board_points(inner_cols: int, inner_rows: int, square_m: float) -> Array:
    """The inner corners of a chessboard in its own frame (z = 0), in OpenCV's detection order, m."""
    grid = np.mgrid[0:inner_cols, 0:inner_rows].T.reshape(-1, 2)
    return np.column_stack([grid * square_m, np.zeros(len(grid))]).astype(np.float32)


def find_corners(rgb: Array, inner_cols: int, inner_rows: int) -> Array | None:
    """Sub-pixel inner corners of the chessboard in an image, or ``None`` if it is not fully seen."""
    gray = cv2.cvtColor(rgb, cv2.COLOR_RGB2GRAY)
    found, corners = cv2.findChessboardCorners(gray, (inner_cols, inner_rows),
                                               cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
    if not found:
        return None
    return cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), CRITERIA)


@dataclass(frozen=True, slots=True)
class CameraCalibration:
    """Intrinsics with the RMS reprojection error (px), the views used and those rejected as misdetected."""

    intrinsics: Intrinsics
    rms_px: float
    views: int
    rejected: int = 0


def calibrate_camera(images: list[Array], inner_cols: int, inner_rows: int, square_m: float) -> CameraCalibration:
    """Intrinsics from chessboard views (at least 3 with the whole board visible)."""
    objects, corners_all = [], []
    for rgb in images:
        corners = find_corners(rgb, inner_cols, inner_rows)
        if corners is not None:
            objects.append(board_points(inner_cols, inner_rows, square_m))
            corners_all.append(corners)
    if len(corners_all) < 3:
        raise ValueError(f"the board was found in {len(corners_all)} of {len(images)} images: at least 3 are needed")
    h, w = images[0].shape[:2]
    rms, K, dist, rvecs, tvecs = cv2.calibrateCamera(objects, corners_all, (w, h), None, None)
    # drop views with a misdetected corner (a worst reprojection error far above the others'), then refit
    worst = [float(np.max(np.linalg.norm(cv2.projectPoints(o, r, t, K, dist)[0].reshape(-1, 2) - c.reshape(-1, 2), axis=1)))
             for o, c, r, t in zip(objects, corners_all, rvecs, tvecs)]
    keep = [k for k, e in enumerate(worst) if e <= max(1.0, 3.0 * float(np.median(worst)))]
    if 3 <= len(keep) < len(worst):
        rms, K, dist, _, _ = cv2.calibrateCamera([objects[k] for k in keep], [corners_all[k] for k in keep], (w, h), None, None)
    return CameraCalibration(Intrinsics(K, dist.reshape(-1), w, h), float(rms), len(keep) if len(keep) >= 3 else len(worst),
                             len(worst) - len(keep) if len(keep) >= 3 else 0)


@dataclass(frozen=True, slots=True)
class HandEyeCalibration:
    """``T_ee_cam`` with how well the views agree: spread of the board's pose in the base frame."""

    T_ee_cam: Array
    translation_residual_mm: float   # RMS distance of each view's board origin from their mean
    rotation_residual_deg: float     # RMS angle of each view's board rotation from their mean
    views: int


def board_pose(
    rgb: Array, intrinsics: Intrinsics, inner_cols: int, inner_rows: int, square_m: float, max_error_px: float = 1.0,
) -> Array | None:
    """``T_cam_board`` from one image, or ``None`` if the board is not fully seen or a corner is misdetected
    (a reprojection error over ``max_error_px``)."""
    corners = find_corners(rgb, inner_cols, inner_rows)
    if corners is None:
        return None
    points = board_points(inner_cols, inner_rows, square_m)
    ok, rvec, tvec = cv2.solvePnP(points, corners, intrinsics.K, intrinsics.dist)
    if not ok:
        return None
    projected = cv2.projectPoints(points, rvec, tvec, intrinsics.K, intrinsics.dist)[0].reshape(-1, 2)
    if np.max(np.linalg.norm(projected - corners.reshape(-1, 2), axis=1)) > max_error_px:
        return None
    return make_T(cv2.Rodrigues(rvec)[0], tvec.reshape(3))


def calibrate_hand_eye(
    T_base_ee: list[Array], images: list[Array], intrinsics: Intrinsics, inner_cols: int, inner_rows: int,
    square_m: float, method: int = cv2.CALIB_HAND_EYE_PARK,
) -> HandEyeCalibration:
    """``T_ee_cam`` (eye in hand) from flange poses and the board seen from each (OpenCV's calibrateHandEye)."""
    poses, boards = [], []
    for T, rgb in zip(T_base_ee, images, strict=True):
        T_cam_board = board_pose(rgb, intrinsics, inner_cols, inner_rows, square_m)
        if T_cam_board is not None:
            poses.append(np.asarray(T, dtype=float))
            boards.append(T_cam_board)
    if len(poses) < 3:
        raise ValueError(f"the board was found in {len(poses)} views: hand-eye calibration needs at least 3")
    R, t = cv2.calibrateHandEye([p[:3, :3] for p in poses], [p[:3, 3] for p in poses],
                                [b[:3, :3] for b in boards], [b[:3, 3] for b in boards], method=method)
    T_ee_cam = make_T(R, t.reshape(3))
    in_base = [p @ T_ee_cam @ b for p, b in zip(poses, boards)]
    origins = np.array([T[:3, 3] for T in in_base])
    mean_origin = origins.mean(axis=0)
    R_mean = in_base[0][:3, :3]
    angles = [np.degrees(np.arccos(np.clip((np.trace(R_mean.T @ T[:3, :3]) - 1) / 2, -1, 1))) for T in in_base]
    return HandEyeCalibration(
        T_ee_cam, float(np.sqrt(np.mean(np.sum((origins - mean_origin) ** 2, axis=1))) * 1000.0),
        float(np.sqrt(np.mean(np.square(angles)))), len(poses),
    )


def hand_eye_error(T_estimated: Array, T_true: Array) -> tuple[float, float]:
    """(translation error in mm, rotation error in degrees) between two ``T_ee_cam``."""
    D = invert_T(T_true) @ T_estimated
    angle = np.degrees(np.arccos(np.clip((np.trace(D[:3, :3]) - 1) / 2, -1, 1)))
    return float(np.linalg.norm(D[:3, 3]) * 1000.0), float(angle)
