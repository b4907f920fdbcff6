"""The YOLO ONNX detector: layouts of real exported models, exact decoding on constant-output models,
letterbox geometry, and refusals of bad model files."""

from pathlib import Path

import numpy as np
import onnx
import pytest
from onnx import TensorProto, helper, numpy_helper

from fruitservo.perception.yolo import Layout, ModelError, YoloOnnxDetector, detect_layout, letterbox, unletterbox

DATA = Path(__file__).resolve().parents[1] / "data"
RNG_IMAGE = np.random.default_rng(0).integers(0, 255, (480, 640, 3), dtype=np.uint8)


@pytest.mark.parametrize(
    ("name", "layout", "classes"),
    [("yolov8_layout", Layout.YOLOV8, 1), ("end2end_layout", Layout.END2END, 80), ("yolov5_layout", Layout.YOLOV5, 80)],
)
def test_real_exports_are_recognised_and_run(name, layout, classes):
    det = YoloOnnxDetector(DATA / f"{name}.onnx", score_threshold=0.0)
    assert det.layout is layout and det.num_classes == classes and det.input_hw == (160, 160)
    boxes = det.detect(RNG_IMAGE)
    assert boxes, "an untrained model at threshold 0 still proposes boxes"
    for b in boxes:
        assert 0 <= b.x0 < b.x1 <= 640 and 0 <= b.y0 < b.y1 <= 480 and 0 <= b.score <= 1
    assert [b.score for b in boxes] == sorted((b.score for b in boxes), reverse=True)


def test_class_filter_keeps_one_class():
    det = YoloOnnxDetector(DATA / "end2end_layout.onnx", score_threshold=0.0, class_id=47)
    assert all(b.class_id == 47 for b in det.detect(RNG_IMAGE))


def constant_model(path: Path, output: np.ndarray, imgsz: int = 160, metadata: dict | None = None) -> Path:
    """A real ONNX model whose output is a fixed tensor, whatever the image."""
    image = helper.make_tensor_value_info("images", TensorProto.FLOAT, [1, 3, imgsz, imgsz])
    out = helper.make_tensor_value_info("output0", TensorProto.FLOAT, list(output.shape))
    const = helper.make_node("Constant", [], ["c"], value=numpy_helper.from_array(output.astype(np.float32)))
    shape = helper.make_node("Shape", ["images"], ["s"])  # the output depends on the input graph-wise
    size = helper.make_node("ReduceSum", ["s"], ["n"], keepdims=0)
    zero = helper.make_node("Mul", ["n", "zero"], ["z"])
    cast = helper.make_node("Cast", ["z"], ["zf"], to=TensorProto.FLOAT)
    add = helper.make_node("Add", ["c", "zf"], ["output0"])
    graph = helper.make_graph([const, shape, size, zero, cast, add], "constant", [image], [out],
                              initializer=[numpy_helper.from_array(np.array(0, dtype=np.int64), "zero")])
    model = helper.make_model(graph, opset_imports=[helper.make_opsetid("", 17)])
    for key, value in (metadata or {}).items():
        model.metadata_props.add(key=key, value=value)
    onnx.save(model, path)
    return path


def test_v8_decoding_nms_and_letterbox_mapping(tmp_path):
    cells = 400 + 100 + 25
    out = np.zeros((1, 4 + 2, cells))
    # two overlapping class-0 boxes (NMS keeps the better), one class-1 box, the rest below threshold
    for k, (cx, cy, w, h, c0, c1) in enumerate([(80, 80, 40, 40, 0.9, 0), (82, 80, 40, 40, 0.8, 0), (40, 120, 20, 10, 0, 0.7)]):
        out[0, :, k] = [cx, cy, w, h, c0, c1]
    det = YoloOnnxDetector(constant_model(tmp_path / "v8.onnx", out), score_threshold=0.5, iou_threshold=0.5)
    assert det.layout is Layout.YOLOV8 and det.num_classes == 2
    boxes = det.detect(np.zeros((480, 640, 3), dtype=np.uint8))
    assert [(b.class_id, round(b.score, 3)) for b in boxes] == [(0, 0.9), (1, 0.7)]
    # 640 x 480 -> 160 x 120 (scale 0.25) padded by 20 px top and bottom
    assert (boxes[0].x0, boxes[0].y0, boxes[0].x1, boxes[0].y1) == pytest.approx((240, 160, 400, 320))
    assert (boxes[1].x0, boxes[1].y0, boxes[1].x1, boxes[1].y1) == pytest.approx((120, 380, 200, 420))


def test_v5_scores_are_objectness_times_class(tmp_path):
    out = np.zeros((1, 3 * 525, 5 + 3))
    out[0, 0] = [80, 80, 40, 40, 0.5, 0.1, 0.9, 0.2]  # 0.45 for class 1
    out[0, 1] = [30, 30, 10, 10, 0.3, 0.9, 0.0, 0.0]  # 0.27: below 0.4
    det = YoloOnnxDetector(constant_model(tmp_path / "v5.onnx", out), score_threshold=0.4)
    assert det.layout is Layout.YOLOV5 and det.num_classes == 3
    boxes = det.detect(np.zeros((160, 160, 3), dtype=np.uint8))
    assert len(boxes) == 1 and boxes[0].class_id == 1 and boxes[0].score == pytest.approx(0.45)


def test_end2end_rows_are_taken_as_they_are(tmp_path):
    out = np.zeros((1, 300, 6))
    out[0, 0] = [10, 20, 50, 60, 0.8, 47]
    out[0, 1] = [12, 22, 52, 62, 0.7, 47]  # overlapping, but already suppressed by the model: kept
    det = YoloOnnxDetector(constant_model(tmp_path / "e2e.onnx", out, metadata={"end2end": "True"}), score_threshold=0.5)
    boxes = det.detect(np.zeros((160, 160, 3), dtype=np.uint8))
    assert det.layout is Layout.END2END and len(boxes) == 2
    assert (boxes[0].x0, boxes[0].y0, boxes[0].x1, boxes[0].y1, boxes[0].class_id) == pytest.approx((10, 20, 50, 60, 47))


def test_letterbox_round_trip():
    img = np.zeros((480, 640, 3), dtype=np.uint8)
    img[100:200, 300:420] = 255
    padded, r, pad = letterbox(img, (416, 416))
    assert padded.shape == (416, 416, 3) and padded[0, 0, 0] == 114
    ys, xs = np.nonzero(padded[..., 0] > 200)
    back = unletterbox(np.array([[xs.min(), ys.min(), xs.max() + 1, ys.max() + 1]]), r, pad, (480, 640))[0]
    assert back == pytest.approx([300, 100, 420, 200], abs=1.5)


def test_bad_model_files_are_refused(tmp_path):
    with pytest.raises(ModelError, match="no ONNX model file"):
        YoloOnnxDetector(tmp_path / "missing.onnx")
    (tmp_path / "junk.onnx").write_bytes(b"not a model")
    with pytest.raises(ModelError, match="not a readable ONNX model"):
        YoloOnnxDetector(tmp_path / "junk.onnx")
    with pytest.raises(ModelError, match="unknown YOLO output layout"):
        YoloOnnxDetector(constant_model(tmp_path / "odd.onnx", np.zeros((1, 7, 13))))
    with pytest.raises(ModelError, match="unknown YOLO output layout"):
        detect_layout((1, 1000), (640, 640))
