"""The shipped apple detector: present with its card, finds the rendered apples, drives the pick."""

import json

import numpy as np

import fruitservo.sim  # noqa: F401  (selects the offscreen GL backend before mujoco loads)
from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.perception.detect import Box, CascadeDetector, ColorDetector, box_iou
from fruitservo.perception.factory import builtin_model_path, make_detector
from fruitservo.perception.yolo import Layout, YoloOnnxDetector
from fruitservo.runs import run_sim
from fruitservo.sim.scenarios import sim_scenario


def test_the_model_ships_with_its_card():
    model = builtin_model_path()
    card = json.loads(model.with_name("apple_yolov8n.json").read_text())
    assert "CC BY 4.0" in card["attribution"] and card["validation_photos"]
    assert card["metrics_on_validation_photos"]["map50"] > 0.5
    detector = YoloOnnxDetector(model)
    assert detector.layout is Layout.YOLOV8 and detector.num_classes == 1 and detector.dynamic
    assert detector._size_for((640, 640)) == (416, 416) and detector._size_for((480, 640)) == (320, 416)  # as trained
    assert YoloOnnxDetector(model, input_size=320)._size_for((480, 640)) == (256, 320)


def test_the_models_carry_their_licence_and_no_build_paths():
    import onnx

    card = json.loads(builtin_model_path().with_name("apple_yolov8n.json").read_text())
    assert card["licence"].startswith("AGPL-3.0")
    for name in ("builtin", "builtin-int8"):
        meta = {p.key: p.value for p in onnx.load(str(builtin_model_path(name))).metadata_props}
        assert meta["license"].startswith("AGPL-3.0") and "fruitservo" in meta["author"]
        assert "/" not in meta["description"], "the training machine's paths stay out of the model"


def test_the_int8_model_keeps_its_head_in_float_and_finds_what_the_float_one_finds(jaka):
    import onnx

    from fruitservo.perception.quantize import head_nodes

    graph = onnx.load(str(builtin_model_path())).graph
    head = head_nodes(list(graph.node), graph.output[0].name)
    assert head and all(name.startswith("/model.22/") and "/cv" not in name for name in head)
    quantized = onnx.load(str(builtin_model_path("builtin-int8"))).graph
    ops = {n.op_type for n in quantized.node}
    assert {"QuantizeLinear", "DequantizeLinear"} <= ops
    assert not any(n.op_type == "QuantizeLinear" and n.name.startswith("/model.22/") and "/cv" not in n.name
                   for n in quantized.node)
    cfg = FruitservoConfig()
    with sim_scenario("orchard", jaka, cfg).make_sim(jaka, cfg) as sim:
        frame = sim.render()
    floats = YoloOnnxDetector(builtin_model_path(), input_size=320).detect(frame)
    ints = YoloOnnxDetector(builtin_model_path("builtin-int8"), input_size=320).detect(frame)
    assert floats and ints and box_iou(floats[0], ints[0]) >= 0.85 and abs(floats[0].score - ints[0].score) <= 0.1


def test_it_finds_the_target_apple_in_a_rendered_frame(jaka):
    cfg = FruitservoConfig()
    with sim_scenario("paper-nonsingular", jaka, cfg).make_sim(jaka, cfg) as sim:
        frame = sim.render()
        fruit = sim.fruit_world_m()
        T = sim.T_world_cam()
    c = np.linalg.solve(T[:3, :3], fruit - T[:3, 3])
    u, v = cfg.camera.f_px * c[0] / c[2] + cfg.camera.u0_px, cfg.camera.f_px * c[1] / c[2] + cfg.camera.v0_px
    boxes = YoloOnnxDetector(builtin_model_path()).detect(frame)
    assert any(b.x0 < u < b.x1 and b.y0 < v < b.y1 and b.score > 0.5 for b in boxes)


def test_the_cascade_adds_only_what_the_primary_missed():
    class Fixed:
        def __init__(self, boxes):
            self.boxes = boxes

        def detect(self, rgb):
            return self.boxes

    a, a_again, b = Box(0, 0, 10, 10, 0.9), Box(1, 1, 11, 11, 0.8), Box(50, 50, 80, 80, 0.7)
    boxes = CascadeDetector(Fixed([a]), Fixed([a_again, b])).detect(None)
    assert boxes[0] is a and len(boxes) == 2 and box_iou(boxes[1], b) == 1.0 and boxes[1].score == 0.35
    assert isinstance(make_detector(from_dict({"perception": {"detector": "yolo"}}).perception), CascadeDetector)
    assert isinstance(make_detector(FruitservoConfig().perception), ColorDetector)
    assert FruitservoConfig().perception.model == "builtin-int8"


def test_the_pick_with_the_yolo_detector(jaka):
    run = run_sim(jaka, from_dict({"perception": {"detector": "yolo"}}), "paper-nonsingular", seed=0)
    assert run.summary.success and run.summary.error_mm <= 2.0


def test_quantize_detector_writes_an_int8_model_that_loads(tmp_path):
    from pathlib import Path

    from fruitservo.cli import main

    sample = Path(__file__).resolve().parents[1] / "data" / "apple-bbch81-sample" / "images"
    out = tmp_path / "tiny_int8.onnx"
    tiny = Path(__file__).resolve().parents[1] / "data" / "yolov8_layout.onnx"
    assert main(["quantize-detector", str(sample), "--model", str(tiny), "--out", str(out), "--max-images", "4",
                 "--input-size", "160"]) == 0
    detector = YoloOnnxDetector(out)
    assert detector.layout is Layout.YOLOV8 and out.stat().st_size < tiny.stat().st_size
