"""Fruit detectors behind one protocol: an RGB image in, scored boxes out (the paper's perception, step 1)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Protocol

import cv2
import numpy as np

from fruitservo.config import perception_default as default
from fruitservo.geometry import Array


@dataclass(frozen=True, slots=True)
class Box:
    """An axis-aligned detection in image pixels: corners (x0, y0) - (x1, y1), score in [0, 1], class id."""

    x0: float
    y0: float
    x1: float
    y1: float
    score: float
    class_id: int = 0

    @property
    def centre_px(self) -> tuple[float, float]:
        """Box centre (u, v), px."""
        return (self.x0 + self.x1) / 2.0, (self.y0 + self.y1) / 2.0


class Detector(Protocol):
    """Anything that finds fruit in an RGB image (H x W x 3, uint8)."""

    def detect(self, rgb: Array) -> list[Box]: ...


@dataclass(frozen=True, slots=True, kw_only=True)
class HsvThresholds:
    """Red fruit in OpenCV's HSV (H in 0-179, red wraps around 0/180): H <= h_low_max or H >= h_high_min."""

    h_low_max: int = default("h_low_max")
    h_high_min: int = default("h_high_min")
    s_min: int = default("s_min")
    v_min: int = default("v_min")


def red_mask(hsv: Array, thr: HsvThresholds) -> Array:
    """Binary mask (uint8 0/255) of the pixels whose hue is red enough, with S and V floors."""
    low = cv2.inRange(hsv, (0, thr.s_min, thr.v_min), (thr.h_low_max, 255, 255))
    high = cv2.inRange(hsv, (thr.h_high_min, thr.s_min, thr.v_min), (179, 255, 255))
    return cv2.bitwise_or(low, high)


class ColorDetector:
    """HSV colour blobs: boxes around connected red regions, scored by how full and large they are."""

    def __init__(
        self, thresholds: HsvThresholds | None = None, min_area_px: int = 60, kernel_px: int = 3, scale: float = 0.5
    ) -> None:
        self.thresholds = thresholds or HsvThresholds()
        self.min_area_px = min_area_px  # in full-resolution pixels
        self.scale = scale              # blobs are found on an image resized by this factor (boxes need no more)
        self._kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (kernel_px, kernel_px))

    def detect(self, rgb: Array) -> list[Box]:
        """Boxes of red blobs in full-resolution pixels, best first."""
        small = rgb if self.scale == 1.0 else cv2.resize(rgb, None, fx=self.scale, fy=self.scale, interpolation=cv2.INTER_AREA)
        mask = red_mask(cv2.cvtColor(small, cv2.COLOR_RGB2HSV), self.thresholds)
        mask = cv2.morphologyEx(mask, cv2.MORPH_OPEN, self._kernel)
        count, _, stats, _ = cv2.connectedComponentsWithStats(mask, connectivity=8)
        boxes, k = [], 1.0 / self.scale
        for x, y, w, h, area in stats[1:count]:
            area_full = area * k * k
            if area_full < self.min_area_px:
                continue
            fill = area / float(w * h)  # a disc fills pi/4 of its box
            score = float(min(1.0, fill / (np.pi / 4.0)) * min(1.0, area_full / (4.0 * self.min_area_px)))
            boxes.append(Box(x * k, y * k, (x + w) * k, (y + h) * k, score))
        return sorted(boxes, key=lambda b: -b.score)


def box_iou(a: Box, b: Box) -> float:
    """Intersection over union of two boxes."""
    w = min(a.x1, b.x1) - max(a.x0, b.x0)
    h = min(a.y1, b.y1) - max(a.y0, b.y0)
    if w <= 0 or h <= 0:
        return 0.0
    inter = w * h
    return inter / ((a.x1 - a.x0) * (a.y1 - a.y0) + (b.x1 - b.x0) * (b.y1 - b.y0) - inter)


class CascadeDetector:
    """A primary detector, completed by a fallback's boxes where the primary found nothing.

    The shipped YOLO model learned apples 20-150 px across; the last stretch of an approach sees
    one 200-400 px across, which the colour detector still finds. Boxes of the fallback that
    overlap a primary box (IoU >= ``overlap``) are dropped, so a fruit is proposed once.
    """

    def __init__(self, primary: Detector, fallback: Detector, overlap: float = 0.3) -> None:
        self.primary, self.fallback, self.overlap = primary, fallback, overlap

    def detect(self, rgb: Array) -> list[Box]:
        """The primary's boxes, then the fallback's new ones (scores halved: they rank after)."""
        boxes = self.primary.detect(rgb)
        extra = [Box(b.x0, b.y0, b.x1, b.y1, b.score * 0.5, b.class_id) for b in self.fallback.detect(rgb)
                 if all(box_iou(b, p) < self.overlap for p in boxes)]
        return boxes + extra
