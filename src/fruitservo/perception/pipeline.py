"""Image to fruit observation: detector, segmentation and circle fit per box, then the lock."""

from __future__ import annotations

from fruitservo.control.servo import FruitObservation
from fruitservo.geometry import Array
from fruitservo.perception.detect import Box, Detector
from fruitservo.perception.segment import CircleFit, FitParams, PinholeIntrinsics, segment_and_fit
from fruitservo.perception.track import FruitLock


class FruitPerception:
    """The paper's perception chain with a swappable detector."""

    def __init__(
        self, detector: Detector, lock: FruitLock, fit_params: FitParams | None = None, max_boxes: int = 8,
        camera: PinholeIntrinsics | None = None,
    ) -> None:
        self.detector, self.lock, self.camera = detector, lock, camera
        self.fit_params = fit_params or FitParams()
        self.max_boxes = max_boxes
        self.last_boxes: list[Box] = []
        self.last_fit: CircleFit | None = None

    def reset(self) -> None:
        """A new pick: no fruit locked."""
        self.lock.reset()
        self.last_boxes, self.last_fit = [], None

    def observe(self, rgb: Array, t_s: float) -> FruitObservation | None:
        """The locked fruit's circle in this frame, or ``None``."""
        self.last_boxes = self.detector.detect(rgb)[: self.max_boxes]
        region = self.lock.search_region_px(t_s)
        boxes = self.last_boxes if region is None else [b for b in self.last_boxes if _overlaps(b, region)]
        fits = [f for f in (segment_and_fit(rgb, b, self.fit_params, self.camera) for b in boxes) if f is not None]
        self.last_fit = self.lock.update(fits, t_s)
        if self.last_fit is None:
            return None
        return FruitObservation(self.last_fit.u_px, self.last_fit.v_px, self.last_fit.r_px, self.last_fit.quality, t_s)


def _overlaps(box: Box, region: tuple[float, float, float]) -> bool:
    """Whether a box touches a circle (u, v, radius), px: only such boxes can hold the locked fruit."""
    u, v, radius = region
    nearest_u, nearest_v = min(max(u, box.x0), box.x1), min(max(v, box.y0), box.y1)
    return (nearest_u - u) ** 2 + (nearest_v - v) ** 2 <= radius * radius
