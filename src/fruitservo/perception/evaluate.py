"""Perception measured on a YOLO-format labelled folder: detection precision, recall and mAP@0.5;
for matched fruit the fitted circle against the labelled box; time per stage per image."""

from __future__ import annotations

import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from fruitservo.geometry import Array
from fruitservo.perception.detect import Box, Detector
from fruitservo.perception.segment import FitParams, fit_mask, segment_box

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")


@dataclass(frozen=True, slots=True)
class PerceptionReport:
    """Figures of one evaluation. Errors in px (centre) and % of the box radius (radius); times in ms."""

    images: int
    labelled_fruit: int
    detections: int
    precision: float
    recall: float
    map50: float
    fitted: int
    centre_error_median_px: float
    centre_error_p90_px: float
    radius_error_median_pct: float
    radius_error_p90_pct: float
    detect_ms: float
    segment_ms: float
    fit_ms: float
    total_ms: float

    def as_dict(self) -> dict:
        """Plain dict for JSON."""
        return asdict(self)


def read_yolo_labels(path: Path, width: int, height: int) -> Array:
    """Boxes (x1, y1, x2, y2) in pixels from a YOLO label file (``class cx cy w h``, normalised)."""
    if not path.exists():
        return np.zeros((0, 4))
    rows = [line.split() for line in path.read_text().splitlines() if line.strip()]
    boxes = []
    for row in rows:
        cx, cy, w, h = (float(v) for v in row[1:5])
        boxes.append([(cx - w / 2) * width, (cy - h / 2) * height, (cx + w / 2) * width, (cy + h / 2) * height])
    return np.array(boxes).reshape(-1, 4)


def iou(box: Array, others: Array) -> Array:
    """Intersection over union of one box with each of ``others`` (x1, y1, x2, y2)."""
    x1 = np.maximum(box[0], others[:, 0])
    y1 = np.maximum(box[1], others[:, 1])
    x2 = np.minimum(box[2], others[:, 2])
    y2 = np.minimum(box[3], others[:, 3])
    inter = np.clip(x2 - x1, 0, None) * np.clip(y2 - y1, 0, None)
    area = (box[2] - box[0]) * (box[3] - box[1])
    areas = (others[:, 2] - others[:, 0]) * (others[:, 3] - others[:, 1])
    return inter / np.maximum(area + areas - inter, 1e-9)


def average_precision(scores: Array, is_tp: Array, n_truth: int) -> float:
    """All-point interpolated AP (VOC 2010+) from detections' scores and whether each matched a truth."""
    if n_truth == 0:
        return float("nan")
    order = np.argsort(-scores)
    tp = np.cumsum(is_tp[order])
    fp = np.cumsum(~is_tp[order])
    recall = tp / n_truth
    precision = tp / np.maximum(tp + fp, 1e-9)
    r = np.concatenate([[0.0], recall, [1.0]])
    p = np.concatenate([[1.0], precision, [0.0]])
    p = np.maximum.accumulate(p[::-1])[::-1]
    steps = np.flatnonzero(r[1:] != r[:-1])
    return float(np.sum((r[steps + 1] - r[steps]) * p[steps + 1]))


def match(detections: list[Box], truth: Array, threshold: float = 0.5) -> list[int]:
    """For each detection (best first), the index of the truth it matches at IoU >= threshold, or -1."""
    taken = np.zeros(len(truth), dtype=bool)
    result = []
    for det in sorted(detections, key=lambda b: -b.score):
        if len(truth) == 0:
            result.append(-1)
            continue
        overlaps = iou(np.array([det.x0, det.y0, det.x1, det.y1]), truth)
        overlaps[taken] = -1.0
        best = int(np.argmax(overlaps))
        if overlaps[best] >= threshold:
            taken[best] = True
            result.append(best)
        else:
            result.append(-1)
    return result


def evaluate(images_dir: Path, labels_dir: Path, detector: Detector, fit_params: FitParams | None = None) -> PerceptionReport:
    """Run detector, segmentation and circle fit over every labelled image of a folder."""
    fit_params = fit_params or FitParams()
    paths = sorted(p for p in Path(images_dir).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise FileNotFoundError(f"no images in {images_dir}")
    all_scores, all_tp, n_truth = [], [], 0
    centre_err, radius_err = [], []
    t_detect, t_segment, t_fit = [], [], []
    for path in paths:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot read image {path}")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        h, w = rgb.shape[:2]
        truth = read_yolo_labels(Path(labels_dir) / (path.stem + ".txt"), w, h)
        n_truth += len(truth)
        t0 = time.perf_counter()
        detections = sorted(detector.detect(rgb), key=lambda b: -b.score)
        t1 = time.perf_counter()
        matches = match(detections, truth)
        seg_s = fit_s = 0.0
        for det, m in zip(detections, matches):
            all_scores.append(det.score)
            all_tp.append(m >= 0)
            s0 = time.perf_counter()
            segmented = segment_box(rgb, det, fit_params)
            s1 = time.perf_counter()
            fit = fit_mask(*segmented, (h, w), fit_params) if segmented is not None else None
            s2 = time.perf_counter()
            seg_s, fit_s = seg_s + s1 - s0, fit_s + s2 - s1
            if m >= 0 and fit is not None:
                x1, y1, x2, y2 = truth[m]
                r_box = ((x2 - x1) + (y2 - y1)) / 4.0
                centre_err.append(float(np.hypot(fit.u_px - (x1 + x2) / 2, fit.v_px - (y1 + y2) / 2)))
                radius_err.append(float(abs(fit.r_px - r_box) / r_box * 100.0))
        t_detect.append(t1 - t0)
        t_segment.append(seg_s)
        t_fit.append(fit_s)
    scores, tp = np.array(all_scores), np.array(all_tp, dtype=bool)
    n_tp = int(tp.sum())

    def stat(values: list[float], q: float) -> float:
        return float(np.percentile(values, q)) if values else float("nan")

    ms = lambda xs: float(np.mean(xs) * 1000.0)  # noqa: E731
    return PerceptionReport(
        images=len(paths), labelled_fruit=n_truth, detections=len(scores),
        precision=n_tp / max(len(scores), 1), recall=n_tp / max(n_truth, 1),
        map50=average_precision(scores, tp, n_truth), fitted=len(centre_err),
        centre_error_median_px=stat(centre_err, 50), centre_error_p90_px=stat(centre_err, 90),
        radius_error_median_pct=stat(radius_err, 50), radius_error_p90_pct=stat(radius_err, 90),
        detect_ms=ms(t_detect), segment_ms=ms(t_segment), fit_ms=ms(t_fit),
        total_ms=ms(np.array(t_detect) + np.array(t_segment) + np.array(t_fit)),
    )
