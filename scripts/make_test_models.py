"""Regenerate the tiny, untrained YOLO ONNX models the decoder tests run on (needs the `train` extra).

- yolov8 layout (1 x (4 + nc) x N): ultralytics YOLOv8 at a tiny width, exported by ultralytics;
- end-to-end layout (1 x K x 6): ultralytics YOLO26 (NMS-free head), exported by ultralytics;
- yolov5 layout (1 x N x (5 + nc)): ultralytics exports none (its YOLOv5u has the v8 head), so a
  small PyTorch network that emits the original YOLOv5 tensor (boxes, objectness, class scores
  from conv feature maps over a 3-scale anchor grid) is exported with torch.onnx.

Untrained models give arbitrary boxes; the tests check the layout detection, the letterbox
mapping and the refusal of bad files, not detection quality.

    python scripts/make_test_models.py tests/data
"""

import shutil
import sys
import tempfile
from pathlib import Path

import torch
from ultralytics import YOLO

from fruitservo.perception.train import clean_metadata

IMGSZ = 160


def export_ultralytics(yaml_text: str, name: str, out: Path, **export_args: object) -> None:
    with tempfile.TemporaryDirectory() as tmp:
        cfg = Path(tmp) / f"{name}.yaml"
        cfg.write_text(yaml_text)
        model = YOLO(str(cfg))
        onnx = model.export(format="onnx", imgsz=IMGSZ, simplify=True, dynamic=False, opset=17, **export_args)
        shutil.copyfile(onnx, out / f"{name}.onnx")
    layout = name.split("_")[0]
    clean_metadata(out / f"{name}.onnx", f"tiny untrained YOLO test model ({layout} layout), made by scripts/make_test_models.py")


def tiny(yaml_path: Path, nc: int) -> str:
    text = yaml_path.read_text()
    text = text.replace("nc: 80", f"nc: {nc}")
    # a single tiny scale: depth 0.33, width 0.0625, max channels 64
    head, _, rest = text.partition("scales:")
    body = rest.split("\n\n", 1)[1] if "\n\n" in rest else rest
    return head + "scales:\n  t: [0.33, 0.0625, 64]\n\n" + body


class V5Head(torch.nn.Module):
    """Feature maps at strides 8, 16, 32, three anchors each, decoded as YOLOv5 does."""

    def __init__(self, nc: int) -> None:
        super().__init__()
        self.nc = nc
        self.stem = torch.nn.Sequential(torch.nn.Conv2d(3, 8, 3, 2, 1), torch.nn.SiLU(), torch.nn.Conv2d(8, 8, 3, 2, 1), torch.nn.SiLU())
        self.down = torch.nn.ModuleList([torch.nn.Conv2d(8, 8, 3, 2, 1), torch.nn.Conv2d(8, 8, 3, 2, 1), torch.nn.Conv2d(8, 8, 3, 2, 1)])
        self.pred = torch.nn.ModuleList([torch.nn.Conv2d(8, 3 * (5 + nc), 1) for _ in range(3)])
        self.anchors = [[(10, 13), (16, 30), (33, 23)], [(30, 61), (62, 45), (59, 119)], [(116, 90), (156, 198), (373, 326)]]

    def forward(self, x):
        x = self.stem(x)
        outs = []
        for k, (down, pred) in enumerate(zip(self.down, self.pred)):
            x = down(x)
            stride = 8 * 2**k
            p = pred(x)
            b, _, h, w = p.shape
            p = p.view(b, 3, 5 + self.nc, h, w).permute(0, 1, 3, 4, 2).sigmoid()
            gy, gx = torch.meshgrid(torch.arange(h), torch.arange(w), indexing="ij")
            grid = torch.stack((gx, gy), -1).view(1, 1, h, w, 2).float()
            anchor = torch.tensor(self.anchors[k], dtype=torch.float32).view(1, 3, 1, 1, 2)
            xy = (p[..., :2] * 2 - 0.5 + grid) * stride
            wh = (p[..., 2:4] * 2) ** 2 * anchor
            outs.append(torch.cat((xy, wh, p[..., 4:]), -1).view(b, -1, 5 + self.nc))
        return torch.cat(outs, 1)


def main(out: Path) -> None:
    out.mkdir(parents=True, exist_ok=True)
    cfgs = Path(__import__("ultralytics").__file__).parent / "cfg" / "models"
    export_ultralytics(tiny(cfgs / "v8" / "yolov8.yaml", 1), "yolov8_layout", out)
    export_ultralytics(tiny(cfgs / "26" / "yolo26.yaml", 80), "end2end_layout", out, nms=False)  # keep the NMS-free head
    torch.manual_seed(0)
    model = V5Head(nc=80).eval()
    torch.onnx.export(model, torch.zeros(1, 3, IMGSZ, IMGSZ), str(out / "yolov5_layout.onnx"), opset_version=17,
                      input_names=["images"], output_names=["output0"], dynamo=False)
    for path in sorted(out.glob("*.onnx")):
        print(path, path.stat().st_size)


if __name__ == "__main__":
    main(Path(sys.argv[1] if len(sys.argv) > 1 else "tests/data"))
