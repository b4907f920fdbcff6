"""Build the perception chain the configuration asks for."""

from __future__ import annotations

from importlib import resources
from pathlib import Path

from fruitservo.config import FruitservoConfig, PerceptionParams
from fruitservo.perception.detect import CascadeDetector, ColorDetector, Detector, HsvThresholds
from fruitservo.perception.pipeline import FruitPerception
from fruitservo.perception.segment import FitParams, PinholeIntrinsics
from fruitservo.perception.track import FruitLock, LockParams

BUILTIN_MODEL = "apple_yolov8n.onnx"


def builtin_model_path() -> Path:
    """The apple detector shipped with the package."""
    return Path(str(resources.files("fruitservo.perception") / "models" / BUILTIN_MODEL))


def thresholds(params: PerceptionParams) -> HsvThresholds:
    """The HSV thresholds of the configuration."""
    return HsvThresholds(h_low_max=params.h_low_max, h_high_min=params.h_high_min, s_min=params.s_min, v_min=params.v_min)


def make_detector(params: PerceptionParams) -> Detector:
    """The colour detector or a YOLO ONNX detector (the shipped model for ``model = "builtin"``)."""
    if params.detector == "color":
        return ColorDetector(thresholds(params))
    from fruitservo.perception.yolo import YoloOnnxDetector

    model = builtin_model_path() if params.model == "builtin" else Path(params.model)
    yolo = YoloOnnxDetector(model, score_threshold=params.score_threshold, iou_threshold=params.iou_threshold,
                            class_id=None if params.class_id < 0 else params.class_id, device=params.device,
                            input_size=params.yolo_input_px or None)
    return CascadeDetector(yolo, ColorDetector(thresholds(params))) if params.color_fallback else yolo


def make_perception(cfg: FruitservoConfig) -> FruitPerception:
    """Detector, segmentation and fit, and the fruit lock, from the configuration (the lock lets a fruit go
    after the servo's own ``limits.lost_timeout_s``)."""
    params, camera = cfg.perception, cfg.camera
    fit = FitParams(thresholds=thresholds(params), erode_px=params.erode_px, dilate_px=params.dilate_px,
                    box_margin=params.fit_box_margin, border_px=params.fit_border_px,
                    hull_tolerance_px=params.fit_hull_tolerance_px, inlier_px=params.fit_inlier_px,
                    ransac_iterations=params.fit_ransac_iterations, min_points=params.fit_min_points,
                    max_points=params.fit_max_points, min_inlier_share=params.fit_min_inlier_share,
                    min_arc_rad=params.fit_min_arc_rad)
    lock = FruitLock(LockParams(choose=params.lock_choose, gate_radius_share=params.lock_gate_radius_share,
                                gate_min_px=params.lock_gate_min_px, max_radius_ratio=params.lock_max_radius_ratio,
                                lost_after_s=cfg.limits.lost_timeout_s), principal_point_px=(camera.u0_px, camera.v0_px))
    return FruitPerception(make_detector(params), lock, fit, camera=PinholeIntrinsics(camera.f_px, camera.u0_px, camera.v0_px))
