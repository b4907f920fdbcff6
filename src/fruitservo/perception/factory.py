"""Build the perception chain the configuration asks for."""

from __future__ import annotations

import dataclasses
from importlib import resources
from pathlib import Path

from fruitservo.config import BUILTIN_MODELS, FruitservoConfig, PerceptionParams
from fruitservo.perception.detect import CascadeDetector, ColorDetector, Detector, HsvThresholds
from fruitservo.perception.edge import EdgeParams
from fruitservo.perception.pipeline import BoxFit, CropTracking, FruitPerception, fit_in_box
from fruitservo.perception.segment import FitParams, PinholeIntrinsics
from fruitservo.perception.track import FruitLock, LockParams


def builtin_model_path(name: str = "builtin") -> Path:
    """The apple detector shipped with the package: ``builtin`` (float) or ``builtin-int8``."""
    return Path(str(resources.files("fruitservo.perception") / "models" / BUILTIN_MODELS[name]))


def model_path(model: str) -> Path:
    """The ONNX file a ``perception.model`` value names: a shipped model's, or the path itself."""
    return builtin_model_path(model) if model in BUILTIN_MODELS else Path(model)


def thresholds(params: PerceptionParams) -> HsvThresholds:
    """The HSV thresholds of the configuration."""
    return HsvThresholds(h_low_max=params.h_low_max, h_high_min=params.h_high_min, s_min=params.s_min, v_min=params.v_min)


def make_detector(params: PerceptionParams) -> Detector:
    """The colour detector or a YOLO ONNX detector (a shipped model for ``model = "builtin"`` or ``"builtin-int8"``)."""
    if params.detector == "color":
        return ColorDetector(thresholds(params))
    from fruitservo.perception.yolo import YoloOnnxDetector

    yolo = YoloOnnxDetector(model_path(params.model), score_threshold=params.score_threshold, iou_threshold=params.iou_threshold,
                            class_id=None if params.class_id < 0 else params.class_id, device=params.device,
                            input_size=params.yolo_input_px or None)
    return CascadeDetector(yolo, ColorDetector(thresholds(params))) if params.color_fallback else yolo


def make_crop_detector(params: PerceptionParams) -> Detector | None:
    """The detector for the crop around a locked fruit (the same model at ``track_crop_input_px``), or ``None``
    where the whole frame is searched every time (the colour detector, or ``track_crop`` off)."""
    if params.detector != "yolo" or not params.track_crop:
        return None
    return make_detector(dataclasses.replace(params, yolo_input_px=params.track_crop_input_px))


def fit_params(params: PerceptionParams) -> FitParams:
    """The segmentation and robust-fit settings of the configuration."""
    return FitParams(thresholds=thresholds(params), erode_px=params.erode_px, dilate_px=params.dilate_px,
                     box_margin=params.fit_box_margin, border_px=params.fit_border_px,
                     hull_tolerance_px=params.fit_hull_tolerance_px, inlier_px=params.fit_inlier_px,
                     ransac_iterations=params.fit_ransac_iterations, min_points=params.fit_min_points,
                     max_points=params.fit_max_points, min_inlier_share=params.fit_min_inlier_share,
                     min_arc_rad=params.fit_min_arc_rad)


def edge_params(params: PerceptionParams) -> EdgeParams:
    """The edge fit's ray search settings of the configuration."""
    return EdgeParams(rays=params.edge_rays, search=params.edge_search, min_strength=params.edge_min_strength,
                      agree_share=params.edge_agree_share, trust_quality=params.edge_trust_quality,
                      box_max_share=params.edge_box_max_share)


def make_box_fit(params: PerceptionParams, camera: PinholeIntrinsics | None = None) -> BoxFit:
    """The ``perception.fit`` method as a function of (image, box); with the camera the exact cone model."""
    fit, edge = fit_params(params), edge_params(params)
    return lambda rgb, box: fit_in_box(rgb, box, params.fit, fit, edge, camera)


def make_perception(cfg: FruitservoConfig) -> FruitPerception:
    """Detector, segmentation and fit, and the fruit lock, from the configuration (the lock lets a fruit go
    after the servo's own ``limits.lost_timeout_s``)."""
    params, camera = cfg.perception, cfg.camera
    lock = FruitLock(LockParams(choose=params.lock_choose, gate_radius_share=params.lock_gate_radius_share,
                                gate_min_px=params.lock_gate_min_px, max_radius_ratio=params.lock_max_radius_ratio,
                                lost_after_s=cfg.limits.lost_timeout_s), principal_point_px=(camera.u0_px, camera.v0_px))
    return FruitPerception(make_detector(params), lock, fit_params(params),
                           camera=PinholeIntrinsics(camera.f_px, camera.u0_px, camera.v0_px),
                           fit_method=params.fit, edge_params=edge_params(params),
                           crop=CropTracking(make_crop_detector(params), params.track_crop_share,
                                             params.track_crop_min_px, params.full_frame_every))
