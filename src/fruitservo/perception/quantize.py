"""Static int8 quantization of a YOLO detector with ONNX Runtime, calibrated on training images.

The convolutions run in int8 (the CPU's VNNI instructions); the detection head's decoding stays in
float. That head concatenates box coordinates in pixels with class scores in [0, 1] into one
tensor, and one int8 scale for both rounds every score to zero. It is every node of the head's
module (the module that produces the output, ``/model.N/`` in ultralytics exports) outside its
convolution branches (``cv2``, ``cv3``). Check the quantized model with ``fruitservo
eval-perception`` before using it: the shipped one kept mAP@0.5 within 0.01 of the float model.
"""

from __future__ import annotations

import re
import tempfile
from collections.abc import Iterator
from pathlib import Path

import cv2
import numpy as np

from fruitservo.perception.yolo import letterbox

_MODULE = re.compile(r"^(/model\.\d+/)")


def head_nodes(graph_nodes: list, output_name: str) -> list[str]:
    """Names of the decoding nodes of the module that produces ``output_name``: kept in float."""
    producer = next((n for n in graph_nodes if output_name in n.output), None)
    prefix = _MODULE.match(producer.name) if producer is not None else None
    if prefix is None:
        return []
    return [n.name for n in graph_nodes
            if n.name.startswith(prefix.group(1)) and "/cv2." not in n.name and "/cv3." not in n.name]


def _blobs(images: list[Path], input_px: int) -> Iterator[dict[str, np.ndarray]]:
    for path in images:
        bgr = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if bgr is None:
            raise ValueError(f"cannot read calibration image {path}")
        padded, _, _ = letterbox(cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB), (input_px, input_px))
        yield {"images": np.ascontiguousarray(padded.transpose(2, 0, 1)[None], dtype=np.float32) / 255.0}


def quantize_detector(model: Path, calibration_images: list[Path], out: Path, input_px: int = 320) -> Path:
    """Write an int8 copy of ``model`` to ``out``, calibrated on ``calibration_images`` at ``input_px``."""
    import onnx
    from onnxruntime.quantization import CalibrationDataReader, QuantFormat, QuantType, quant_pre_process, quantize_static

    if not calibration_images:
        raise ValueError("quantization needs calibration images (a few dozen training tiles)")

    class Reader(CalibrationDataReader):
        def __init__(self) -> None:
            self._blobs = _blobs(calibration_images, input_px)

        def get_next(self) -> dict[str, np.ndarray] | None:
            return next(self._blobs, None)

    with tempfile.TemporaryDirectory() as tmp:
        prepared = Path(tmp) / "prepared.onnx"
        quant_pre_process(str(model), str(prepared), skip_symbolic_shape=True)
        graph = onnx.load(str(prepared)).graph
        input_name = graph.input[0].name
        if input_name != "images":
            raise ValueError(f"{model}: expected the YOLO exports' input 'images', got {input_name!r}")
        quantize_static(str(prepared), str(out), Reader(), quant_format=QuantFormat.QDQ, per_channel=True,
                        activation_type=QuantType.QUInt8, weight_type=QuantType.QInt8,
                        nodes_to_exclude=head_nodes(list(graph.node), graph.output[0].name))
    return out
