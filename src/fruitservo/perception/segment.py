"""The paper's segmentation and circle fit inside a detection box (SPEC section 2, steps 2-3).

HSV threshold of the H channel (with S and V floors), erode then dilate, the outer contour of the
largest region, then a robust circle fit: contour points on the image border or in concave
stretches (an occluding leaf bites into the silhouette) are dropped, and a seeded RANSAC over the
rest keeps a straight occluding edge from dragging the circle.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fruitservo.geometry import Array
from fruitservo.perception.detect import Box, HsvThresholds, red_mask


@dataclass(frozen=True, slots=True, kw_only=True)
class FitParams:
    """Segmentation and fit settings (pixels)."""

    thresholds: HsvThresholds = HsvThresholds()
    erode_px: int = 3
    dilate_px: int = 3
    box_margin: float = 0.15           # grow the box by this share of its size before segmenting
    border_px: float = 2.0             # contour points this close to the image edge are not fruit edge
    hull_tolerance_px: float = 1.5     # points farther inside the convex hull are in a concavity
    inlier_px: float = 1.5             # RANSAC inlier band: this plus 1 % of the radius
    ransac_iterations: int = 64
    min_points: int = 12
    max_points: int = 400              # longer contours are thinned evenly before the fit
    min_inlier_share: float = 0.5
    min_arc_rad: float = 2.0           # inliers must cover at least this much of the circle


@dataclass(frozen=True, slots=True)
class CircleFit:
    """Fitted fruit circle: centre (u, v) and radius r in px; quality in [0, 1]."""

    u_px: float
    v_px: float
    r_px: float
    quality: float


def fit_circle_lsq(points: Array) -> tuple[float, float, float]:
    """Algebraic least-squares circle (Kasa): (u, v, r) in px for an N x 2 array of points."""
    x, y = points[:, 0], points[:, 1]
    A = np.column_stack([x, y, np.ones_like(x)])
    sol, *_ = np.linalg.lstsq(A, x * x + y * y, rcond=None)
    u, v = sol[0] / 2.0, sol[1] / 2.0
    return float(u), float(v), float(np.sqrt(max(sol[2] + u * u + v * v, 0.0)))


def _circle_through(p: Array) -> tuple[Array, Array]:
    """Centres and radii of the circles through each triple of points, p of shape K x 3 x 2."""
    a, b, c = p[:, 0], p[:, 1], p[:, 2]
    d = 2.0 * (a[:, 0] * (b[:, 1] - c[:, 1]) + b[:, 0] * (c[:, 1] - a[:, 1]) + c[:, 0] * (a[:, 1] - b[:, 1]))
    d = np.where(np.abs(d) < 1e-9, np.nan, d)
    sa, sb, sc = (a * a).sum(1), (b * b).sum(1), (c * c).sum(1)
    ux = (sa * (b[:, 1] - c[:, 1]) + sb * (c[:, 1] - a[:, 1]) + sc * (a[:, 1] - b[:, 1])) / d
    uy = (sa * (c[:, 0] - b[:, 0]) + sb * (a[:, 0] - c[:, 0]) + sc * (b[:, 0] - a[:, 0])) / d
    centres = np.column_stack([ux, uy])
    return centres, np.linalg.norm(a - centres, axis=1)


def robust_circle(points: Array, params: FitParams) -> CircleFit | None:
    """RANSAC circle over edge points, refined by least squares on the inliers; ``None`` if untrustworthy."""
    n = len(points)
    if n < params.min_points:
        return None
    rng = np.random.default_rng(n)  # seeded by the input: the same contour always gives the same circle
    triples = points[rng.integers(0, n, size=(params.ransac_iterations, 3))]
    centres, radii = _circle_through(triples)
    dist = np.linalg.norm(points[None, :, :] - centres[:, None, :], axis=2)
    band = params.inlier_px + 0.01 * radii
    counts = np.where(np.isfinite(radii), (np.abs(dist - radii[:, None]) <= band[:, None]).sum(1), -1)
    best = int(np.argmax(counts))
    inliers = points[np.abs(dist[best] - radii[best]) <= band[best]]
    if len(inliers) < max(params.min_points, params.min_inlier_share * n):
        return None
    u, v, r = fit_circle_lsq(inliers)
    residual = np.abs(np.linalg.norm(inliers - [u, v], axis=1) - r)
    inliers = inliers[residual <= params.inlier_px + 0.01 * r]
    if len(inliers) < params.min_points:
        return None
    u, v, r = fit_circle_lsq(inliers)
    angles = np.sort(np.arctan2(inliers[:, 1] - v, inliers[:, 0] - u))
    gaps = np.diff(np.concatenate([angles, angles[:1] + 2.0 * np.pi]))
    arc = 2.0 * np.pi - float(gaps.max())
    if arc < params.min_arc_rad:
        return None
    quality = (len(inliers) / n) * min(1.0, arc / (2.0 * np.pi))
    return CircleFit(u, v, r, float(quality))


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


def segment_and_fit(rgb: Array, box: Box, params: FitParams | None = None) -> CircleFit | None:
    """The fruit's circle inside ``box`` (grown by a margin), or ``None`` when no trustworthy fit."""
    params = params or FitParams()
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
    return robust_circle(fruit_edge_points(mask, (x0, y0), (h, w), params), params)
