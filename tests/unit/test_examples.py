"""The examples run as a user would run them."""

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
