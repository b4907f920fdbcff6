"""YOLO detection through ONNX Runtime, for any export of the YOLOv5, YOLOv8/11 or end-to-end layout.

The layout is read off the model's output shape (and the exporter's metadata where it says so):

- YOLOv5: 1 x N x (5 + classes), rows [cx, cy, w, h, objectness, class scores...], N = 3 anchors per cell;
- YOLOv8 / YOLO11: 1 x (4 + classes) x N, columns [cx, cy, w, h, class scores...], N = one per cell;
- end-to-end (YOLOv10, YOLO26, exports with NMS): 1 x K x 6, rows [x1, y1, x2, y2, score, class].

Images are letterboxed as the exporters expect (aspect kept, grey 114 padding, RGB, /255); boxes
are mapped back to the camera image; non-maximum suppression runs for the first two layouts.
"""

from __future__ import annotations

import ast
import enum
import logging
import math
from pathlib import Path

import cv2
import numpy as np

from fruitservo.geometry import Array
from fruitservo.perception.detect import Box

LOG = logging.getLogger(__name__)
STRIDES = (8, 16, 32)


class Layout(enum.StrEnum):
    """How a YOLO export lays out its predictions."""

    YOLOV5 = "yolov5"
    YOLOV8 = "yolov8"
    END2END = "end2end"


class ModelError(ValueError):
    """A model file that cannot serve as a YOLO detector."""


def detect_layout(output_shape: tuple[int, ...], input_hw: tuple[int, int], end2end_hint: bool = False) -> tuple[Layout, int]:
    """(layout, number of classes) from the output shape ``(1, A, B)`` and the model's input size."""
    if len(output_shape) != 3 or output_shape[0] not in (1, -1) or not all(isinstance(d, int) for d in output_shape[1:]):
        raise ModelError(f"unknown YOLO output layout {output_shape}: expected (1, A, B) with fixed A and B")
    _, a, b = output_shape
    cells = sum((input_hw[0] // s) * (input_hw[1] // s) for s in STRIDES)
    if end2end_hint and b == 6:
        return Layout.END2END, 0
    if b == cells and a > 4:
        return Layout.YOLOV8, a - 4
    if a == 3 * cells and b > 5:
        return Layout.YOLOV5, b - 5
    if b == 6 and a != cells and a != 3 * cells:
        return Layout.END2END, 0
    raise ModelError(
        f"unknown YOLO output layout {output_shape} for a {input_hw[1]} x {input_hw[0]} input: expected "
        f"(1, 4 + classes, {cells}) for YOLOv8/11, (1, {3 * cells}, 5 + classes) for YOLOv5 or (1, K, 6) end-to-end"
    )


def letterbox(rgb: Array, size_hw: tuple[int, int]) -> tuple[Array, float, tuple[float, float]]:
    """Resize keeping the aspect ratio and pad with 114 grey to ``size_hw``; returns (image, scale, (left, top))."""
    h, w = rgb.shape[:2]
    r = min(size_hw[0] / h, size_hw[1] / w)
    new_w, new_h = int(round(w * r)), int(round(h * r))
    dw, dh = (size_hw[1] - new_w) / 2.0, (size_hw[0] - new_h) / 2.0
    resized = cv2.resize(rgb, (new_w, new_h), interpolation=cv2.INTER_LINEAR) if (new_w, new_h) != (w, h) else rgb
    top, bottom = int(round(dh - 0.1)), int(round(dh + 0.1))
    left, right = int(round(dw - 0.1)), int(round(dw + 0.1))
    padded = cv2.copyMakeBorder(resized, top, bottom, left, right, cv2.BORDER_CONSTANT, value=(114, 114, 114))
    return padded, r, (float(left), float(top))


def _trained_size(meta: dict[str, str]) -> int:
    """The training image size ultralytics records in an export's metadata (416 if absent)."""
    try:
        size = ast.literal_eval(meta.get("imgsz", "416"))
    except (ValueError, SyntaxError):
        return 416
    return int(max(size)) if isinstance(size, (list, tuple)) else int(size)


def unletterbox(boxes: Array, scale: float, pad: tuple[float, float], image_hw: tuple[int, int]) -> Array:
    """Boxes (x1, y1, x2, y2) from letterboxed model-input pixels back to the camera image, clipped to it."""
    out = (np.asarray(boxes, dtype=float).reshape(-1, 4) - [pad[0], pad[1], pad[0], pad[1]]) / scale
    out[:, [0, 2]] = np.clip(out[:, [0, 2]], 0, image_hw[1])
    out[:, [1, 3]] = np.clip(out[:, [1, 3]], 0, image_hw[0])
    return out


class YoloOnnxDetector:
    """Any YOLO ONNX export as a ``Detector``; CPU by default, CUDA when asked for and available."""

    def __init__(
        self, model_path: str | Path, *, score_threshold: float = 0.25, iou_threshold: float = 0.45,
        class_id: int | None = None, device: str = "cpu", threads: int = 0, max_detections: int = 100,
        input_size: int | None = None,
    ) -> None:
        import onnxruntime as ort

        path = Path(model_path)
        if not path.is_file():
            raise ModelError(f"no ONNX model file at {path}")
        providers = ["CPUExecutionProvider"]
        if device == "cuda":
            if "CUDAExecutionProvider" in ort.get_available_providers():
                providers.insert(0, "CUDAExecutionProvider")
            else:
                LOG.warning("CUDA was asked for but ONNX Runtime has no CUDA provider here: running on the CPU")
        options = ort.SessionOptions()
        options.intra_op_num_threads = threads
        options.log_severity_level = 3
        try:
            self._session = ort.InferenceSession(str(path), sess_options=options, providers=providers)
        except Exception as exc:  # ONNX Runtime raises its own exception types for unreadable files
            raise ModelError(f"{path} is not a readable ONNX model: {exc}") from exc
        inputs = self._session.get_inputs()
        if len(inputs) != 1 or len(inputs[0].shape) != 4:
            raise ModelError(f"{path}: expected one image input (1, 3, H, W), got {[i.shape for i in inputs]}")
        self._input_name = inputs[0].name
        meta = self._session.get_modelmeta().custom_metadata_map
        fixed = all(isinstance(d, int) for d in inputs[0].shape[2:])
        # a fixed-size export runs at its size; a dynamic one at ``input_size`` on the long side (else its
        # training size), the short side cut to what the image needs, as ultralytics' rectangular inference
        self.dynamic = not fixed
        self.input_size = input_size or _trained_size(meta)
        self.input_hw = (int(inputs[0].shape[2]), int(inputs[0].shape[3])) if fixed else (self.input_size, self.input_size)
        probe = np.zeros((1, 3, *self.input_hw), dtype=np.float32)
        try:
            output_shape = self._session.run(None, {self._input_name: probe})[0].shape
        except Exception as exc:  # a graph that cannot run on an image of its own input size
            raise ModelError(f"{path} does not run on a {self.input_hw} image: {exc}") from exc
        self.layout, self.num_classes = detect_layout(tuple(int(d) for d in output_shape), self.input_hw,
                                                      meta.get("end2end") == "True")
        if "names" in meta:  # ultralytics records the class names; the end-to-end layout needs them for a count
            self.num_classes = len(ast.literal_eval(meta["names"]))
        self.score_threshold, self.iou_threshold = score_threshold, iou_threshold
        self.class_id, self.max_detections = class_id, max_detections
        self.path = path

    def _size_for(self, image_hw: tuple[int, int]) -> tuple[int, int]:
        """Model input (H, W) for an image: the export's own, or the long side scaled to ``input_size``
        and the short side rounded up to the network's stride (32)."""
        if not self.dynamic:
            return self.input_hw
        r = self.input_size / max(image_hw)
        return tuple(int(math.ceil(d * r / 32.0) * 32) for d in image_hw)  # type: ignore[return-value]

    def _preprocess(self, rgb: Array) -> tuple[Array, float, tuple[float, float]]:
        padded, r, pad = letterbox(rgb, self._size_for(rgb.shape[:2]))
        blob = np.ascontiguousarray(padded.transpose(2, 0, 1)[None], dtype=np.float32) / 255.0
        return blob, r, pad

    def _decode(self, out: Array) -> tuple[Array, Array, Array]:
        if self.layout is Layout.END2END:
            return out[:, :4], out[:, 4], out[:, 5].astype(int)
        if self.layout is Layout.YOLOV8:
            pred = out.T
            class_scores = pred[:, 4:]
        else:
            pred = out
            class_scores = pred[:, 5:] * pred[:, 4:5]  # objectness times class score
        classes = np.argmax(class_scores, axis=1)
        scores = class_scores[np.arange(len(classes)), classes]
        cx, cy, w, h = pred[:, 0], pred[:, 1], pred[:, 2], pred[:, 3]
        return np.stack([cx - w / 2, cy - h / 2, cx + w / 2, cy + h / 2], axis=1), scores, classes

    def detect(self, rgb: Array) -> list[Box]:
        """Boxes in camera-image pixels, best first."""
        blob, r, (left, top) = self._preprocess(rgb)
        boxes, scores, classes = self._decode(self._session.run(None, {self._input_name: blob})[0][0])
        keep = scores >= self.score_threshold
        if self.class_id is not None:
            keep &= classes == self.class_id
        boxes, scores, classes = boxes[keep], scores[keep], classes[keep]
        if self.layout is not Layout.END2END and len(boxes):
            offset = classes[:, None] * 4096.0  # class-aware NMS: boxes of different classes never overlap
            shifted = boxes + offset
            xywh = np.column_stack([shifted[:, :2], shifted[:, 2:] - shifted[:, :2]])
            kept = cv2.dnn.NMSBoxes(xywh.tolist(), scores.tolist(), self.score_threshold, self.iou_threshold)
            idx = np.array(kept, dtype=int).reshape(-1)
            boxes, scores, classes = boxes[idx], scores[idx], classes[idx]
        order = np.argsort(-scores)[: self.max_detections]
        image_boxes = unletterbox(boxes[order], r, (left, top), rgb.shape[:2])
        return [Box(float(b[0]), float(b[1]), float(b[2]), float(b[3]), float(scores[i]), int(classes[i]))
                for b, i in zip(image_boxes, order) if b[2] - b[0] >= 1 and b[3] - b[1] >= 1]
