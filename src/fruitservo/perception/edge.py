"""A colour-agnostic outline of the fruit in a detection box: the strongest colour edge along rays.

The paper's H-channel threshold (``segment.py``) finds red skin; on real photos it circles the blush of
a red apple and misses yellow and green ones. This search needs no colour model. From the box centre
(u_b, v_b) with the box radius r_b = (w + h) / 4 it samples ``edge_rays`` rays at radii
[(1 - s) r_b, (1 + s) r_b] (s = ``edge_search``) on a lightly smoothed CIE Lab image and takes, on
each ray, the radius where the radial colour derivative is largest,

    rho_k = argmax_rho || d/drho Lab(u_b + rho cos(theta_k), v_b + rho sin(theta_k)) ||,

refined to a fraction of a pixel by a parabola through the peak and its neighbours. Peaks weaker
than ``edge_min_strength`` of the median peak (a ray through foliage of the fruit's own shade) and
peaks on the image border are dropped. The points go to the same robust fit as the segmented
contour (``segment.robust_circle``: RANSAC, then least squares on the inliers; the exact cone of
rays when the camera is known). ``fuse_with_box`` keeps the fit only where it agrees with the box.
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from fruitservo.config import perception_default as default
from fruitservo.geometry import Array
from fruitservo.perception.detect import Box
from fruitservo.perception.segment import CircleFit, FitParams, PinholeIntrinsics, robust_circle


@dataclass(frozen=True, slots=True, kw_only=True)
class EdgeParams:
    """Ray search settings; the defaults and meanings are ``[perception]``'s ``edge_*`` and ``fit_agree_share``."""

    rays: int = default("edge_rays")
    search: float = default("edge_search")
    min_strength: float = default("edge_min_strength")
    agree_share: float = default("fit_agree_share")


def box_circle(box: Box) -> CircleFit:
    """The box's own estimate: centre, r = (w + h) / 4. Quality 0: a box places the fruit, it does not
    measure its outline (the servo takes no radius measurement from it)."""
    u, v = box.centre_px
    r = ((box.x1 - box.x0) + (box.y1 - box.y0)) / 4.0
    return CircleFit(u, v, r, 0.0, r)


def edge_points(rgb: Array, box: Box, edge: EdgeParams, border_px: float) -> Array:
    """The strongest radial colour edge on each ray from the box centre (image coordinates, px)."""
    u_b, v_b = box.centre_px
    r_b = ((box.x1 - box.x0) + (box.y1 - box.y0)) / 4.0
    h, w = rgb.shape[:2]
    reach = (1.0 + edge.search) * r_b + 2.0
    x0, y0 = max(0, int(u_b - reach)), max(0, int(v_b - reach))
    x1, y1 = min(w, int(np.ceil(u_b + reach)) + 1), min(h, int(np.ceil(v_b + reach)) + 1)
    if r_b < 2.0 or x1 - x0 < 4 or y1 - y0 < 4:
        return np.zeros((0, 2))
    crop = cv2.GaussianBlur(np.ascontiguousarray(rgb[y0:y1, x0:x1]).astype(np.float32) / 255.0, (0, 0),
                            max(0.7, r_b / 40.0))
    lab = cv2.cvtColor(crop, cv2.COLOR_RGB2Lab)
    gx, gy = cv2.Sobel(lab, cv2.CV_32F, 1, 0, ksize=3), cv2.Sobel(lab, cv2.CV_32F, 0, 1, ksize=3)
    theta = np.linspace(0.0, 2.0 * np.pi, edge.rays, endpoint=False)
    step = 0.5
    radii = np.arange((1.0 - edge.search) * r_b, (1.0 + edge.search) * r_b + step, step)
    cos, sin = np.cos(theta)[:, None], np.sin(theta)[:, None]
    X = (u_b - x0 + cos * radii).astype(np.float32)
    Y = (v_b - y0 + sin * radii).astype(np.float32)
    sx = cv2.remap(gx, X, Y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    sy = cv2.remap(gy, X, Y, cv2.INTER_LINEAR, borderMode=cv2.BORDER_CONSTANT, borderValue=0)
    radial = sx * cos[..., None] + sy * sin[..., None]          # rays x radii x Lab channels
    strength = np.sqrt((radial * radial).sum(-1))
    k = np.clip(np.argmax(strength, axis=1), 1, len(radii) - 2)
    rows = np.arange(edge.rays)
    left, peak, right = strength[rows, k - 1], strength[rows, k], strength[rows, k + 1]
    curvature = left - 2.0 * peak + right
    with np.errstate(invalid="ignore", divide="ignore"):
        offset = np.where(curvature < 0, 0.5 * (left - right) / curvature, 0.0)
    rho = radii[k] + np.clip(offset, -0.5, 0.5) * step
    pts = np.column_stack([u_b + np.cos(theta) * rho, v_b + np.sin(theta) * rho])
    strong = peak >= edge.min_strength * float(np.median(peak)) if peak.any() else np.zeros(len(peak), bool)
    inside = (pts[:, 0] > border_px) & (pts[:, 0] < w - 1 - border_px) & (pts[:, 1] > border_px) & (pts[:, 1] < h - 1 - border_px)
    return pts[strong & inside & (peak > 0)]


def edge_fit(rgb: Array, box: Box, fit: FitParams, edge: EdgeParams, camera: PinholeIntrinsics | None = None) -> CircleFit | None:
    """The fruit's outline from radial edges in ``box``, fitted robustly, or ``None`` when untrustworthy."""
    return robust_circle(edge_points(rgb, box, edge, fit.border_px), fit, camera)


def fuse_with_box(fit: CircleFit | None, box: Box, agree_share: float) -> CircleFit:
    """The fit where it agrees with the box (centre within ``agree_share`` r_b of the box centre, radius
    within that share of r_b), else the box itself: a fit pulled onto a neighbour, a leaf edge or the
    blush is worse than the box that proposed it."""
    boxed = box_circle(box)
    if fit is None:
        return boxed
    tol = agree_share * boxed.r_px
    outline_px = fit.edge_r_px if np.isfinite(fit.edge_r_px) else fit.r_px  # the cone's r is not the drawn radius
    if np.hypot(fit.u_px - boxed.u_px, fit.v_px - boxed.v_px) > tol or abs(outline_px - boxed.r_px) > tol:
        return boxed
    return fit
