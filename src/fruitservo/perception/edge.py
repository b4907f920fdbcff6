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
rays when the camera is known). ``agrees_with_box`` says whether the fit can be taken over its box.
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
    """Ray search and fusion settings; the defaults and meanings are ``[perception]``'s ``edge_*``."""

    rays: int = default("edge_rays")
    search: float = default("edge_search")
    min_strength: float = default("edge_min_strength")
    agree_share: float = default("edge_agree_share")
    trust_quality: float = default("edge_trust_quality")
    box_max_share: float = default("edge_box_max_share")


def box_circle(box: Box) -> CircleFit:
    """The box's own estimate: centre, r = (w + h) / 4. Quality 0: a box places the fruit, it does not
    measure its outline (the servo takes no radius measurement from it)."""
    u, v = box.centre_px
    r = ((box.x1 - box.x0) + (box.y1 - box.y0)) / 4.0
    return CircleFit(u, v, r, 0.0, r)


def edge_points(rgb: Array, box: Box, edge: EdgeParams, border_px: float) -> Array:
    """The strongest radial colour edge on each ray from the box centre (image coordinates, px)."""
    u_b, v_b = box.centre_px
    h, w = rgb.shape[:2]
    # a box cut by the image border keeps the fruit's diameter in its longest side at best
    r_b = max(box.x1 - box.x0, box.y1 - box.y0) / 2.0 if any(cut_sides(box, (h, w))) else box_circle(box).r_px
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


def cut_sides(box: Box, image_hw: tuple[int, int], margin_px: float = 1.0) -> tuple[bool, bool, bool, bool]:
    """Which sides of ``box`` (left, top, right, bottom) lie on the image border: the fruit goes on beyond them."""
    h, w = image_hw
    return box.x0 <= margin_px, box.y0 <= margin_px, box.x1 >= w - 1 - margin_px, box.y1 >= h - 1 - margin_px


def outline_box(fit: CircleFit, camera: PinholeIntrinsics | None) -> tuple[float, float, float, float]:
    """(x0, y0, x1, y1) of the fitted outline as drawn: a circle, or with the camera the ellipse in which the
    cone of rays tangent to the sphere (axis through (u, v), half-angle atan(edge_r / f)) meets the image."""
    if camera is None or not np.isfinite(fit.edge_r_px):
        return fit.u_px - fit.r_px, fit.v_px - fit.r_px, fit.u_px + fit.r_px, fit.v_px + fit.r_px
    axis = np.array([(fit.u_px - camera.u0_px) / camera.f_px, (fit.v_px - camera.v0_px) / camera.f_px, 1.0])
    axis /= np.linalg.norm(axis)
    e1 = np.cross(axis, [0.0, 1.0, 0.0])
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(axis, e1)
    alpha = np.arctan(fit.edge_r_px / camera.f_px)
    phi = np.linspace(0.0, 2.0 * np.pi, 90, endpoint=False)[:, None]
    rays = np.cos(alpha) * axis + np.sin(alpha) * (np.cos(phi) * e1 + np.sin(phi) * e2)
    rays = rays[rays[:, 2] > 1e-6]
    u = camera.f_px * rays[:, 0] / rays[:, 2] + camera.u0_px
    v = camera.f_px * rays[:, 1] / rays[:, 2] + camera.v0_px
    return float(u.min()), float(v.min()), float(u.max()), float(v.max())


def agrees_with_box(fit: CircleFit, box: Box, agree_share: float, image_hw: tuple[int, int],
                    camera: PinholeIntrinsics | None = None, trust_quality: float = 1.0) -> bool:
    """Whether a fit can be taken over the box that proposed it: each side of its outline within
    ``agree_share`` x (the box's longer half side) of the same side of the box, or anywhere beyond a side the
    image border cuts; or a fit of ``trust_quality`` or more (edges all round the outline), whatever the box
    says. A fit pulled onto a neighbour, a leaf edge or the blush disagrees."""
    if fit.quality >= trust_quality:
        return True
    tol = agree_share * max(box.x1 - box.x0, box.y1 - box.y0) / 2.0
    outward = (-1.0, -1.0, 1.0, 1.0)
    for side, edge, is_cut, sign in zip(outline_box(fit, camera), (box.x0, box.y0, box.x1, box.y1),
                                        cut_sides(box, image_hw), outward):
        beyond = sign * (side - edge)  # how far the fit reaches past this side of the box
        if beyond < -tol or (not is_cut and beyond > tol):
            return False
    return True

