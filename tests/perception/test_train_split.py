"""The detector's training split: whole source photos on one side, seeded, with labels carried over."""

from pathlib import Path

from fruitservo.perception.train import TrainSettings, photo_id, prepare_dataset, split_by_photo

DATASET = Path(__file__).resolve().parents[1] / "data" / "apple-bbch81-sample"  # see its README


def test_photo_ids_and_a_seeded_split():
    names = [f"DSC_{1000 + p}_x_{t}.jpg" for p in range(20) for t in range(5)]
    assert photo_id(names[7]) == "DSC_1001"
    train, val = split_by_photo(names, 0.2, seed=3)
    assert len(val) == 4 and len(train) == 16 and not set(train) & set(val)
    assert split_by_photo(names, 0.2, seed=3) == (train, val)
    assert split_by_photo(names, 0.2, seed=4) != (train, val)


def test_prepared_dataset_keeps_each_photo_on_one_side(tmp_path):
    data_yaml = prepare_dataset(DATASET, tmp_path, TrainSettings())
    assert "train: images/train" in data_yaml.read_text()
    sides = {side: {photo_id(p.name) for p in (tmp_path / "images" / side).iterdir()} for side in ("train", "val")}
    assert sides["train"] and sides["val"] and not sides["train"] & sides["val"]
    images = sorted((tmp_path / "images" / "val").iterdir())
    labels = {p.stem for p in (tmp_path / "labels" / "val").iterdir()}
    assert {p.stem for p in images} == labels  # tiles without a label file get an empty one
