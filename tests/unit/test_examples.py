"""The examples run as a user would run them."""

import json
import subprocess
import sys
from pathlib import Path

EXAMPLES = Path(__file__).resolve().parents[2] / "examples"


def test_the_hardware_loop_example_picks_on_the_simulators_devices():
    done = subprocess.run([sys.executable, str(EXAMPLES / "hardware_loop.py"), "--sim"], capture_output=True, text=True,
                          timeout=300)
    assert done.returncode == 0, done.stderr[-2000:]
    assert "cycles: reached (no safety stop)" in done.stdout


def test_the_hardware_loop_example_asks_for_an_arm_driver_on_hardware():
    done = subprocess.run([sys.executable, str(EXAMPLES / "hardware_loop.py")], capture_output=True, text=True, timeout=60)
    assert done.returncode == 2 and "--arm-driver" in done.stderr


def test_the_one_apple_trees_example_accounts_for_every_tree(tmp_path):
    out = tmp_path / "rows.jsonl"
    done = subprocess.run([sys.executable, str(EXAMPLES / "one_apple_trees.py"), "--trees", "1", "--out", str(out)],
                          capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    rows = [json.loads(line) for line in out.read_text().splitlines()]
    assert rows and all(30.0 <= r["radius_mm"] <= 55.0 and r["outcome"] and r["reason"] for r in rows)
    assert f"{len(rows)} one-apple trees" in done.stdout
    bad = subprocess.run([sys.executable, str(EXAMPLES / "one_apple_trees.py"), "--radius-mm", "50", "40"],
                         capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "0 < LO < HI" in bad.stderr
