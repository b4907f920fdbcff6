"""The paper's segmentation and circle fit inside a detection box (the paper's perception, steps 2-3).

HSV threshold of the H channel (with S and V floors), erode then dilate, the outer contour of the
largest region, then a robust fit: contour points on the image border or in concave stretches (an
occluding leaf bites into the silhouette) are dropped, and a seeded RANSAC over the rest keeps a
straight occluding edge from dragging the circle. Pixel coordinates follow OpenCV: pixel (i, j)
has its centre at (j, i).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fruitservo.config import perception_default as default
from fruitservo.geometry import Array
from fruitservo.perception.detect import Box, HsvThresholds, red_mask


@dataclass(frozen=True, slots=True, kw_only=True)
class FitParams:
    """Segmentation and fit settings (pixels); the defaults and meanings are ``[perception]``'s ``fit_*``."""

    thresholds: HsvThresholds = HsvThresholds()
    erode_px: int = default("erode_px")
    dilate_px: int = default("dilate_px")
    box_margin: float = default("fit_box_margin")
    border_px: float = default("fit_border_px")
    hull_tolerance_px: float = default("fit_hull_tolerance_px")
    inlier_px: float = default("fit_inlier_px")
    ransac_iterations: int = default("fit_ransac_iterations")
    min_points: int = default("fit_min_points")
    max_points: int = default("fit_max_points")
    min_inlier_share: float = default("fit_min_inlier_share")
    min_arc_rad: float = default("fit_min_arc_rad")


@dataclass(frozen=True, slots=True)
class CircleFit:
    """Fitted fruit: centre (u, v) and radius r in px (the one eq. 7 needs), quality in [0, 1], and
    ``edge_r_px``, the radius of its outline as drawn on the image (larger than r up close)."""

    u_px: float
    v_px: float
    r_px: float
    quality: float
    edge_r_px: float = float("nan")


@dataclass(frozen=True, slots=True)
class PinholeIntrinsics:
    """What the sphere fit needs of the camera: focal length and principal point, px."""

    f_px: float
    u0_px: float
    v0_px: float


def _circle_design(points: Array, _: PinholeIntrinsics | None) -> tuple[Array, Array]:
    """Kasa's linear circle model: [x, y, 1] . theta = x^2 + y^2."""
    x, y = points[:, 0], points[:, 1]
    return np.column_stack([x, y, np.ones_like(x)]), x * x + y * y


def _circle_residuals(theta: Array, design: Array, _: PinholeIntrinsics | None) -> tuple[Array, Array]:
    """Distances (K x N, px) of the points (the design's first two columns) from each of K circles, and the
    circles' (u, v, r)."""
    u, v = theta[:, 0] / 2.0, theta[:, 1] / 2.0
    with np.errstate(invalid="ignore"):
        r = np.sqrt(theta[:, 2] + u * u + v * v)
    d = np.hypot(design[None, :, 0] - u[:, None], design[None, :, 1] - v[:, None])
    return np.abs(d - r[:, None]), np.column_stack([u, v, r, r])


def _rays(points: Array, cam: PinholeIntrinsics) -> Array:
    rays = np.column_stack([(points[:, 0] - cam.u0_px) / cam.f_px, (points[:, 1] - cam.v0_px) / cam.f_px,
                            np.ones(len(points))])
    return rays / np.linalg.norm(rays, axis=1, keepdims=True)


def _cone_design(points: Array, cam: PinholeIntrinsics | None) -> tuple[Array, Array]:
    """Rays tangent to a sphere make one angle alpha with its centre direction c: ray . (c / cos alpha) = 1."""
    assert cam is not None  # the cone model is chosen only with the camera's intrinsics
    return _rays(points, cam), np.ones(len(points))


def _cone_residuals(theta: Array, rays: Array, cam: PinholeIntrinsics | None) -> tuple[Array, Array]:
    """Angular distances (K x N, in px at the focal length) of the edge rays (the design) from each of K cones, and
    each cone's fruit centre (u, v) and the radius r that makes eq. 7 exact for it (r = f sin(alpha) / c_z)."""
    assert cam is not None  # the cone model is chosen only with the camera's intrinsics
    norm = np.linalg.norm(theta, axis=1)
    with np.errstate(invalid="ignore", divide="ignore"):
        c = theta / norm[:, None]
        alpha = np.arccos(np.where(norm > 1.0, 1.0 / norm, np.nan))
        angle = np.arccos(np.clip(rays @ c.T, -1.0, 1.0)).T
        u = cam.f_px * c[:, 0] / c[:, 2] + cam.u0_px
        v = cam.f_px * c[:, 1] / c[:, 2] + cam.v0_px
        r = np.where(c[:, 2] > 0, cam.f_px * np.sin(alpha) / c[:, 2], np.nan)
    return cam.f_px * np.abs(angle - alpha[:, None]), np.column_stack([u, v, r, cam.f_px * np.tan(alpha)])


def robust_circle(points: Array, params: FitParams, camera: PinholeIntrinsics | None = None) -> CircleFit | None:
    """Seeded RANSAC over edge points, refined by least squares on the inliers; ``None`` if untrustworthy.

    With the camera's intrinsics the model is exact for a sphere under perspective: the edge rays form
    a cone around the fruit centre's direction, so (u, v) is the projection of the fruit's centre
    even far off the optical axis or cut by the border, where the silhouette is an ellipse. Without
    them (images of unknown cameras) it is a circle in the image plane.
    """
    n = len(points)
    if n < params.min_points:
        return None
    design, residuals = (_cone_design, _cone_residuals) if camera is not None else (_circle_design, _circle_residuals)
    A, b = design(points, camera)
    rng = np.random.default_rng(n)  # seeded by the input: the same contour always gives the same circle
    picks = rng.integers(0, n, size=(params.ransac_iterations, 3))
    with np.errstate(all="ignore"):
        dets = np.linalg.det(A[picks])
        ok = np.abs(dets) > 1e-12
        theta = np.full((len(picks), 3), np.nan)
        theta[ok] = np.linalg.solve(A[picks[ok]], b[picks[ok]][..., None])[..., 0]
    dist, circles = residuals(theta, A, camera)
    band = params.inlier_px + 0.01 * circles[:, 2]
    counts = np.where(np.isfinite(circles[:, 2]), (dist <= band[:, None]).sum(1), -1)
    best = int(np.argmax(counts))
    inliers = dist[best] <= band[best]
    if inliers.sum() < max(params.min_points, params.min_inlier_share * n):
        return None
    for _ in range(2):  # least squares on the inliers, then again on the refined circle's inliers
        A_in, b_in = A[inliers], b[inliers]
        try:
            refined = np.linalg.solve(A_in.T @ A_in, A_in.T @ b_in)[None]  # the normal equations: 3 x 3
        except np.linalg.LinAlgError:  # inliers on one line (or one point): no circle
            return None
        dist_r, circle = residuals(refined, A, camera)
        if not np.isfinite(circle[0, 2]):
            return None
        inliers = dist_r[0] <= params.inlier_px + 0.01 * circle[0, 2]
        if inliers.sum() < params.min_points:
            return None
    u, v, r, edge = (float(x) for x in circle[0])
    kept = points[inliers]
    angles = np.sort(np.arctan2(kept[:, 1] - v, kept[:, 0] - u))
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2.0 * np.pi]))
    arc = 2.0 * np.pi - float(gaps.max())
    if arc < params.min_arc_rad:
        return None
    quality = (len(kept) / n) * min(1.0, arc / (2.0 * np.pi))
    return CircleFit(u, v, r, float(quality), edge)


def fruit_edge_points(mask: Array, offset: tuple[int, int], image_shape: tuple[int, int], params: FitParams) -> Array:
    """Outer-contour points of the largest region that can be fruit edge (image coordinates, px)."""
    contours, _ = cv2.findContours(mask, cv2.RETR_EXTERNAL, cv2.CHAIN_APPROX_NONE)
    if not contours:
        return np.zeros((0, 2))
    contour = max(contours, key=cv2.contourArea)
    pts = contour[:, 0, :].astype(float)
    keep = np.ones(len(pts), dtype=bool)
    if len(contour) >= 4:
        hull = cv2.convexHull(contour, returnPoints=False)
        defects = cv2.convexityDefects(contour, hull) if len(hull) >= 3 else None
        for start, end, _, depth in (() if defects is None else defects.reshape(-1, 4)):
            if depth / 256.0 > params.hull_tolerance_px:  # a concavity: its inner stretch is not fruit edge
                if start < end:
                    keep[start + 1:end] = False
                else:
                    keep[start + 1:] = False
                    keep[:end] = False
    pts = pts[keep] + offset
    if len(pts) > params.max_points:
        pts = pts[:: int(np.ceil(len(pts) / params.max_points))]
    h, w = image_shape
    b = params.border_px
    keep = (pts[:, 0] > b) & (pts[:, 0] < w - 1 - b) & (pts[:, 1] > b) & (pts[:, 1] < h - 1 - b)
    return pts[keep]


def segment_box(rgb: Array, box: Box, params: FitParams) -> tuple[Array, tuple[int, int]] | None:
    """The paper's segmentation inside ``box`` grown by a margin: HSV threshold, erode, dilate.

    Returns the binary mask and its (x, y) offset in the image, or ``None`` for a degenerate box.
    """
    h, w = rgb.shape[:2]
    mx, my = params.box_margin * (box.x1 - box.x0), params.box_margin * (box.y1 - box.y0)
    x0, y0 = max(0, int(box.x0 - mx)), max(0, int(box.y0 - my))
    x1, y1 = min(w, int(np.ceil(box.x1 + mx))), min(h, int(np.ceil(box.y1 + my)))
    if x1 - x0 < 3 or y1 - y0 < 3:
        return None
    hsv = cv2.cvtColor(np.ascontiguousarray(rgb[y0:y1, x0:x1]), cv2.COLOR_RGB2HSV)
    mask = red_mask(hsv, params.thresholds)
    mask = cv2.erode(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (params.erode_px, params.erode_px)))
    mask = cv2.dilate(mask, cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (params.dilate_px, params.dilate_px)))
    return mask, (x0, y0)


def fit_mask(
    mask: Array, offset: tuple[int, int], image_hw: tuple[int, int], params: FitParams,
    camera: PinholeIntrinsics | None = None,
) -> CircleFit | None:
    """The fruit's circle from a segmented mask, or ``None`` when no trustworthy fit."""
    return robust_circle(fruit_edge_points(mask, offset, image_hw, params), params, camera)


def segment_and_fit(
    rgb: Array, box: Box, params: FitParams | None = None, camera: PinholeIntrinsics | None = None
) -> CircleFit | None:
    """The fruit's circle inside ``box`` (grown by a margin), or ``None`` when no trustworthy fit."""
    params = params or FitParams()
    segmented = segment_box(rgb, box, params)
    if segmented is None:
        return None
    return fit_mask(*segmented, rgb.shape[:2], params, camera)
