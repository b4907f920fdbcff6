"""Camera and hand-eye calibration from images of a chessboard or a ChArUco board (OpenCV), with
residuals to judge them.

A chessboard must be seen whole in a view. A ChArUco board (a chessboard with an ArUco marker in
each white square) identifies every corner by the markers around it, so a view that shows only
part of the board, or a board partly hidden, still gives its corners and calibrates.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fruitservo.backends.camera import Intrinsics
from fruitservo.geometry import Array, invert_T, make_T

CRITERIA = (cv2.TERM_CRITERIA_EPS + cv2.TERM_CRITERIA_MAX_ITER, 50, 1e-4)
MIN_CORNERS = 6  # fewer corners in a view fix no pose


@dataclass(frozen=True, slots=True)
class Board:
    """A calibration target. ``kind`` chessboard: ``cols`` x ``rows`` inner corners; charuco: ``cols`` x ``rows``
    squares with ArUco markers of ``marker_m`` from OpenCV's predefined ``dictionary``. Squares of ``square_m``."""

    kind: str
    cols: int
    rows: int
    square_m: float
    marker_m: float = 0.0
    dictionary: str = "DICT_5X5_100"

    def __post_init__(self) -> None:
        if self.kind not in ("chessboard", "charuco"):
            raise ValueError(f"board kind {self.kind!r}: chessboard or charuco")
        if self.cols < 2 or self.rows < 2 or not self.square_m > 0:
            raise ValueError(f"board of {self.cols} x {self.rows} with {self.square_m} m squares: at least 2 x 2, "
                             "squares larger than 0")
        if self.kind == "charuco":
            if not 0 < self.marker_m < self.square_m:
                raise ValueError(f"ChArUco marker of {self.marker_m} m: larger than 0, smaller than the square "
                                 f"({self.square_m} m)")
            if not hasattr(cv2.aruco, self.dictionary):
                raise ValueError(f"ArUco dictionary {self.dictionary!r} is not one of OpenCV's (e.g. DICT_5X5_100)")

    def charuco(self) -> cv2.aruco.CharucoBoard:
        """The OpenCV board object (charuco boards only)."""
        dictionary = cv2.aruco.getPredefinedDictionary(getattr(cv2.aruco, self.dictionary))
        return cv2.aruco.CharucoBoard((self.cols, self.rows), self.square_m, self.marker_m, dictionary)


def board_points(board: Board) -> Array:
    """A chessboard's inner corners in its own frame (z = 0), in OpenCV's detection order, m."""
    grid = np.mgrid[0:board.cols, 0:board.rows].T.reshape(-1, 2)
    return np.column_stack([grid * board.square_m, np.zeros(len(grid))]).astype(np.float32)


def find_corners(rgb: Array, board: Board) -> tuple[Array, Array] | None:
    """The board's corners found in an image: (points in the board's frame N x 3, sub-pixel image points
    N x 1 x 2), or ``None`` when too few are seen (a chessboard: not all of it)."""
    gray = cv2.cvtColor(np.asarray(rgb, dtype=np.uint8), cv2.COLOR_RGB2GRAY)
    if board.kind == "chessboard":
        found, corners = cv2.findChessboardCorners(gray, (board.cols, board.rows),
                                                   flags=cv2.CALIB_CB_ADAPTIVE_THRESH + cv2.CALIB_CB_NORMALIZE_IMAGE)
        if not found:
            return None
        return board_points(board), cv2.cornerSubPix(gray, corners, (5, 5), (-1, -1), CRITERIA)
    charuco = board.charuco()
    corners, ids, _, _ = cv2.aruco.CharucoDetector(charuco).detectBoard(gray)
    if corners is None or ids is None or len(ids) < MIN_CORNERS:
        return None
    objects = np.asarray(charuco.getChessboardCorners(), dtype=np.float32)[np.asarray(ids, dtype=np.intp).reshape(-1)]
    return objects, np.asarray(corners, dtype=np.float32).reshape(-1, 1, 2)


@dataclass(frozen=True, slots=True)
class CameraCalibration:
    """Intrinsics with the RMS reprojection error (px), the views used and those rejected as misdetected."""

    intrinsics: Intrinsics
    rms_px: float
    views: int
    rejected: int = 0


def calibrate_camera(images: list[Array], board: Board) -> CameraCalibration:
    """Intrinsics from views of the board (at least 3 in which it is found)."""
    objects, corners_all = [], []
    for rgb in images:
        found = find_corners(rgb, board)
        if found is not None:
            objects.append(found[0])
            corners_all.append(found[1])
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


def board_pose(rgb: Array, intrinsics: Intrinsics, board: Board, max_error_px: float = 1.0) -> Array | None:
    """``T_cam_board`` from one image, or ``None`` if the board is not found or a corner is misdetected
    (a reprojection error over ``max_error_px``)."""
    found = find_corners(rgb, board)
    if found is None:
        return None
    points, corners = found
    ok, rvec, tvec = cv2.solvePnP(points, corners, intrinsics.K, intrinsics.dist)
    if not ok:
        return None
    projected = cv2.projectPoints(points, rvec, tvec, intrinsics.K, intrinsics.dist)[0].reshape(-1, 2)
    if np.max(np.linalg.norm(projected - corners.reshape(-1, 2), axis=1)) > max_error_px:
        return None
    return make_T(cv2.Rodrigues(rvec)[0], tvec.reshape(3))


def calibrate_hand_eye(
    T_base_ee: list[Array], images: list[Array], intrinsics: Intrinsics, board: Board,
    method: int = cv2.CALIB_HAND_EYE_PARK,
) -> HandEyeCalibration:
    """``T_ee_cam`` (eye in hand) from flange poses and the board seen from each (OpenCV's calibrateHandEye)."""
    poses, boards = [], []
    for T, rgb in zip(T_base_ee, images, strict=True):
        T_cam_board = board_pose(rgb, intrinsics, board)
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
