"""Train the shipped apple detector: a small YOLO on a YOLO-format folder, split by source photo.

Needs the ``train`` extra (ultralytics, which brings PyTorch); the runtime needs only ONNX Runtime.
Tiles cut from one photo overlap, so the split keeps every tile of a photo on the same side.
"""

from __future__ import annotations

import json
import re
import shutil
from dataclasses import asdict, dataclass
from pathlib import Path

import numpy as np

ATTRIBUTION = (
    '"AppleBBCH81" dataset, 2024, kaggle.com/datasets/projectlzp201910094/applebbch81, CC BY 4.0. '
    "Model trained by fruitservo on its training part."
)
MODEL_LICENCE = (
    "AGPL-3.0: trained and exported with Ultralytics YOLO, whose licence extends to the models it trains "
    "(see NOTICE); fruitservo's code is Apache-2.0"
)
MODEL_AUTHOR = "fruitservo contributors (trained with Ultralytics YOLO)"
_PHOTO_ID = re.compile(r"^(DSC_\d+)_")


@dataclass(frozen=True, slots=True)
class TrainSettings:
    """Training settings recorded beside the model."""

    model: str = "yolov8n.yaml"   # architecture, trained from scratch (no downloaded weights)
    imgsz: int = 416
    epochs: int = 300
    time_h: float | None = None   # wall-time budget; ultralytics fits its schedule to it
    hsv_h: float = 0.5            # hue turned by up to this share of the colour circle: ripeness colour must not decide
    scale: float = 0.75           # zoom by 1 +- this: close-up fruit as well as far
    val_imgsz: int = 320          # also scored at the servo's input (perception.yolo_input_px for a 640 x 480 frame)
    batch: int = 16
    val_fraction: float = 0.2
    split_seed: int = 0
    workers: int = 2
    device: str = "cpu"


def photo_id(image_name: str) -> str:
    """Source photo of a tile (``DSC_1042_17kv1r16k_3.jpg`` -> ``DSC_1042``), or the stem itself."""
    match = _PHOTO_ID.match(image_name)
    return match.group(1) if match else Path(image_name).stem


def split_by_photo(image_names: list[str], val_fraction: float, seed: int) -> tuple[list[str], list[str]]:
    """Seeded split of source photos into (train, validation) photo ids."""
    photos = sorted({photo_id(n) for n in image_names})
    order = np.random.default_rng(seed).permutation(len(photos))
    n_val = max(1, round(val_fraction * len(photos)))
    val = sorted(photos[i] for i in order[:n_val])
    return sorted(set(photos) - set(val)), val


def prepare_dataset(dataset_dir: Path, out_dir: Path, settings: TrainSettings) -> Path:
    """Lay out ``out_dir`` as ultralytics expects (links to the images, copied labels); returns data.yaml."""
    images = sorted(p.name for p in (dataset_dir / "images").glob("*.jpg"))
    train_ids, val_ids = split_by_photo(images, settings.val_fraction, settings.split_seed)
    sides = {pid: "train" for pid in train_ids} | {pid: "val" for pid in val_ids}
    for side in ("train", "val"):
        for kind in ("images", "labels"):
            (out_dir / kind / side).mkdir(parents=True, exist_ok=True)
    for name in images:
        side = sides[photo_id(name)]
        link = out_dir / "images" / side / name
        if not link.exists():
            link.symlink_to((dataset_dir / "images" / name).resolve())
        label = dataset_dir / "labels" / (Path(name).stem + ".txt")
        target = out_dir / "labels" / side / label.name
        if label.exists():
            shutil.copyfile(label, target)
        else:
            target.write_text("")  # a tile without a label file holds no labelled apple
    (out_dir / "split.json").write_text(json.dumps({"train": train_ids, "val": val_ids}, indent=1))
    data_yaml = out_dir / "data.yaml"
    data_yaml.write_text(f"path: {out_dir.resolve()}\ntrain: images/train\nval: images/val\nnames:\n  0: apple\n")
    return data_yaml


def train_detector(dataset_dir: Path, out_dir: Path, settings: TrainSettings, resume: bool = False) -> Path:
    """Train, validate and export to ONNX; writes model.onnx and model.json (settings, metrics, attribution).
    With ``resume`` an interrupted run in ``out_dir`` goes on from its last checkpoint, with its own settings."""
    from ultralytics import YOLO  # optional extra: imported only here

    last = out_dir / "run" / "weights" / "last.pt"
    if resume:
        if not last.is_file():
            raise FileNotFoundError(f"no {last} to resume from: start the run without --resume")
        YOLO(str(last)).train(resume=True)
        return export_detector(out_dir, settings)
    data_yaml = prepare_dataset(dataset_dir, out_dir / "data", settings)
    YOLO(settings.model).train(
        data=str(data_yaml), imgsz=settings.imgsz, epochs=settings.epochs, time=settings.time_h,
        batch=settings.batch, workers=settings.workers, device=settings.device, project=str(out_dir),
        name="run", exist_ok=True, plots=False, seed=settings.split_seed, deterministic=True, verbose=False,
        hsv_h=settings.hsv_h, scale=settings.scale,
    )
    return export_detector(out_dir, settings)


def export_detector(out_dir: Path, settings: TrainSettings) -> Path:
    """Validate the best checkpoint of a run in ``out_dir`` on the held-out photos, export it to ONNX
    and write its card (settings, epochs, metrics, validation photos, attribution)."""
    checkpoint, data_yaml = out_dir / "run" / "weights" / "best.pt", out_dir / "data" / "data.yaml"
    for needed in (checkpoint, data_yaml):
        if not needed.is_file():
            raise FileNotFoundError(f"no {needed}: --out must be the folder of a train-detector run")
    from ultralytics import YOLO

    best = YOLO(str(checkpoint))
    metrics = best.val(data=str(data_yaml), imgsz=settings.imgsz, device=settings.device, plots=False, verbose=False)
    at_servo = best.val(data=str(data_yaml), imgsz=settings.val_imgsz, device=settings.device, plots=False, verbose=False)
    onnx_path = Path(best.export(format="onnx", imgsz=settings.imgsz, simplify=True, dynamic=True))
    shutil.copyfile(onnx_path, out_dir / "model.onnx")
    clean_metadata(out_dir / "model.onnx", "YOLOv8n apple detector (one class), trained by fruitservo on AppleBBCH81")
    split = json.loads((out_dir / "data" / "split.json").read_text())
    results = (out_dir / "run" / "results.csv").read_text().splitlines()
    card = {
        "settings": asdict(settings),
        "epochs_trained": len(results) - 1,
        "validation_photos": split["val"],
        "metrics_on_validation_photos": {
            "precision": float(metrics.box.mp), "recall": float(metrics.box.mr),
            "map50": float(metrics.box.map50), "map50_95": float(metrics.box.map),
        },
        f"metrics_on_validation_photos_at_{settings.val_imgsz}": {
            "map50": float(at_servo.box.map50), "map50_95": float(at_servo.box.map),
        },
        "attribution": ATTRIBUTION,
        "licence": MODEL_LICENCE,
    }
    (out_dir / "model.json").write_text(json.dumps(card, indent=2))
    return out_dir / "model.onnx"


def clean_metadata(onnx_path: Path, description: str) -> None:
    """Rewrite an export's metadata in place: the exporter records the training machine's dataset path in
    ``description`` and itself as ``author``. Both are replaced; ``license`` states the model's licence."""
    import onnx  # the ``train`` and ``dev`` extras

    model = onnx.load(str(onnx_path))
    fields = {p.key: p.value for p in model.metadata_props}
    fields.update(description=description, author=MODEL_AUTHOR, license=MODEL_LICENCE)
    del model.metadata_props[:]
    for key, value in fields.items():
        model.metadata_props.add(key=key, value=value)
    onnx.save(model, str(onnx_path))
