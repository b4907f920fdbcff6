"""Perception measured on a YOLO-format labelled folder: detection mAP@0.5 and @0.5:0.95 over all
scores, precision and recall at the operating threshold; for every matched apple the fitted circle
(failures counted) and the detection box itself against the labelled box; a per-photo breakdown and
the time per stage per image."""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path

import cv2
import numpy as np

from fruitservo.geometry import Array
from fruitservo.perception.detect import Box, Detector
from fruitservo.perception.edge import box_circle
from fruitservo.perception.pipeline import BoxFit
from fruitservo.perception.train import photo_id

IMAGE_SUFFIXES = (".jpg", ".jpeg", ".png", ".bmp")


@dataclass(frozen=True, slots=True)
class PhotoRow:
    """One source photo's share of an evaluation (its tiles overlap: one apple can be labelled in several)."""

    photo: str
    tiles: int
    labelled_fruit: int
    matched: int
    fit_failures: int
    centre_error_median_px: float


@dataclass(frozen=True, slots=True)
class PerceptionReport:
    """Figures of one evaluation. Errors in px (centre) and % of the labelled box's radius (w + h) / 4;
    times in ms per image.

    mAP is scored over all of the detector's boxes (every score); ``score_threshold`` sets only the
    operating point (precision, recall, and which matched apples the fit is scored on). The fit's errors
    count every matched apple: a fit failure is an infinite error, so a median is finite only while
    fewer than half fail. The box's own errors (its centre and (w + h) / 4) are the baseline."""

    images: int
    labelled_fruit: int
    detections: int
    score_threshold: float
    precision: float
    recall: float
    map50: float
    map50_95: float
    fit: str
    matched: int
    fit_failures: int
    fit_failure_rate: float
    centre_error_median_px: float
    centre_error_p90_px: float
    radius_error_median_pct: float
    radius_error_p90_pct: float
    box_centre_error_median_px: float
    box_radius_error_median_pct: float
    detect_ms: float
    fit_ms: float
    total_ms: float
    photos: list[PhotoRow]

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


EVAL_MIN_SCORE = 0.001  # the detector keeps boxes down to this score for mAP, as the usual COCO-style evaluation
IOU_THRESHOLDS = tuple(0.5 + 0.05 * k for k in range(10))  # mAP@0.5:0.95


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


def shift_hue(rgb: Array, degrees: float) -> Array:
    """The image with every hue turned by ``degrees`` (red apples become yellow-green near +60)."""
    hsv = cv2.cvtColor(rgb, cv2.COLOR_RGB2HSV)
    hsv[..., 0] = ((hsv[..., 0].astype(int) + int(round(degrees / 2.0))) % 180).astype(np.uint8)  # OpenCV: H in 0-179
    return cv2.cvtColor(hsv, cv2.COLOR_HSV2RGB)


def _percentile(values: list[float], q: float = 50) -> float:
    return float(np.percentile(values, q, method="nearest")) if values else float("nan")  # no interpolation: inf stays inf


def evaluate(
    images_dir: Path, labels_dir: Path, detector: Detector, fit: BoxFit, *, fit_name: str = "",
    score_threshold: float = 0.25, hue_shift_deg: float = 0.0,
) -> PerceptionReport:
    """Score ``detector`` (which should keep boxes of every score) and ``fit`` over a labelled folder."""
    paths = sorted(p for p in Path(images_dir).iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
    if not paths:
        raise FileNotFoundError(f"no images in {images_dir}")
    scores: list[float] = []
    hits: list[list[bool]] = [[] for _ in IOU_THRESHOLDS]
    n_truth = 0
    centre_err, radius_err, box_centre, box_radius = [], [], [], []
    per_photo: dict[str, list] = {}
    t_detect, t_fit = [], []
    for path in paths:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot read image {path}")
        rgb = cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        if hue_shift_deg:
            rgb = shift_hue(rgb, hue_shift_deg)
        h, w = rgb.shape[:2]
        truth = read_yolo_labels(Path(labels_dir) / (path.stem + ".txt"), w, h)
        n_truth += len(truth)
        t0 = time.perf_counter()
        detections = sorted(detector.detect(rgb), key=lambda b: -b.score)
        t_detect.append(time.perf_counter() - t0)
        scores.extend(d.score for d in detections)
        for k, threshold in enumerate(IOU_THRESHOLDS):
            hits[k].extend(m >= 0 for m in match(detections, truth, threshold))
        operating = [d for d in detections if d.score >= score_threshold]
        photo = per_photo.setdefault(photo_id(path.name), [0, 0, 0, 0, []])
        photo[0] += 1
        photo[1] += len(truth)
        fit_s = 0.0
        for det, m in zip(operating, match(operating, truth)):
            if m < 0:
                continue
            x1, y1, x2, y2 = truth[m]
            u, v, r = (x1 + x2) / 2, (y1 + y2) / 2, ((x2 - x1) + (y2 - y1)) / 4.0
            own = box_circle(det)
            box_centre.append(float(np.hypot(own.u_px - u, own.v_px - v)))
            box_radius.append(float(abs(own.r_px - r) / r * 100.0))
            s0 = time.perf_counter()
            circle = fit(rgb, det)
            fit_s += time.perf_counter() - s0
            photo[2] += 1
            if circle is None:
                photo[3] += 1
                centre_err.append(math.inf)
                radius_err.append(math.inf)
            else:
                centre_err.append(float(np.hypot(circle.u_px - u, circle.v_px - v)))
                radius_err.append(float(abs(circle.r_px - r) / r * 100.0))
            photo[4].append(centre_err[-1])
        t_fit.append(fit_s)
    all_scores = np.array(scores)
    aps = [average_precision(all_scores, np.array(flags, dtype=bool), n_truth) for flags in hits]
    at_op = all_scores >= score_threshold
    n_tp = int(np.array(hits[0], dtype=bool)[at_op].sum()) if len(all_scores) else 0
    failures = sum(math.isinf(e) for e in centre_err)
    ms = lambda xs: float(np.mean(xs) * 1000.0)  # noqa: E731
    return PerceptionReport(
        images=len(paths), labelled_fruit=n_truth, detections=len(all_scores), score_threshold=score_threshold,
        precision=n_tp / max(int(at_op.sum()), 1), recall=n_tp / max(n_truth, 1),
        map50=aps[0], map50_95=float(np.mean(aps)), fit=fit_name, matched=len(centre_err), fit_failures=failures,
        fit_failure_rate=failures / max(len(centre_err), 1),
        centre_error_median_px=_percentile(centre_err), centre_error_p90_px=_percentile(centre_err, 90),
        radius_error_median_pct=_percentile(radius_err), radius_error_p90_pct=_percentile(radius_err, 90),
        box_centre_error_median_px=_percentile(box_centre), box_radius_error_median_pct=_percentile(box_radius),
        detect_ms=ms(t_detect), fit_ms=ms(t_fit), total_ms=ms(np.array(t_detect) + np.array(t_fit)),
        photos=[PhotoRow(pid, row[0], row[1], row[2], row[3], _percentile(row[4])) for pid, row in sorted(per_photo.items())],
    )
