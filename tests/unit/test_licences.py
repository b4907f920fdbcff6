"""The wheel carries the licences of what it contains: the code's, the shipped model's and the notice."""

import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

ROOT = Path(__file__).resolve().parents[2]


def test_the_wheel_contains_licence_notice_and_the_models_licence(tmp_path):
    tracked = subprocess.run(["git", "ls-files"], cwd=ROOT, capture_output=True, text=True, check=True).stdout.split()
    src = tmp_path / "src-tree"
    for name in tracked:
        if (ROOT / name).is_file() and not name.startswith(("tests/", "docs/", "benchmarks/")):
            (src / name).parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(ROOT / name, src / name)
    for name in ("LICENSE", "NOTICE", "LICENSES/AGPL-3.0.txt", "LICENSES/CC-BY-4.0.txt"):
        assert (src / name).is_file(), f"{name} is not committed"
    build = ("import sys, setuptools.build_meta as b; print(b.build_wheel(sys.argv[1]))")
    out = tmp_path / "dist"
    out.mkdir()
    name = subprocess.run([sys.executable, "-c", build, str(out)], cwd=src, capture_output=True, text=True,
                          check=True).stdout.split()[-1]
    with zipfile.ZipFile(out / name) as wheel:
        files = wheel.namelist()
        metadata = wheel.read(next(f for f in files if f.endswith(".dist-info/METADATA"))).decode()
    licences = {f.split(".dist-info/licenses/")[1] for f in files if ".dist-info/licenses/" in f}
    assert {"LICENSE", "NOTICE", "LICENSES/AGPL-3.0.txt", "LICENSES/CC-BY-4.0.txt"} <= licences
    assert "fruitservo/perception/models/apple_yolov8n.onnx" in files
    assert "License-Expression: Apache-2.0 AND AGPL-3.0-only AND CC-BY-4.0" in metadata
    notice = (ROOT / "NOTICE").read_text()
    assert "AGPL-3.0" in notice and "AppleBBCH81" in notice
    models = [f for f in files if f.endswith(".onnx")] + [str(p.relative_to(ROOT)) for p in (ROOT / "tests").rglob("*.onnx")]
    assert models and all(m.rsplit("/", 1)[-1] in notice for m in models), "every model file is named in NOTICE"
    assert "GNU AFFERO GENERAL PUBLIC LICENSE" in (ROOT / "LICENSES/AGPL-3.0.txt").read_text()
    assert "Apache License" in (ROOT / "LICENSE").read_text()
