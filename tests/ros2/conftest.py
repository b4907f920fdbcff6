"""The fruitservo node in its own process, on a ROS domain of this test run's own, over loopback DDS."""

import os
import subprocess
import sys

import pytest


@pytest.fixture
def node_process(monkeypatch):
    """Start ``fruitservo ros2`` (watchdog 0.5 s, for loaded machines); print its output when done."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(40 + os.getpid() % 50))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    proc = subprocess.Popen([sys.executable, "-m", "fruitservo.cli", "ros2", "--ros-args", "-p", "max_input_age_s:=0.5"],
                            env=os.environ.copy(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    yield proc
    if proc.poll() is None:
        proc.terminate()
    try:
        out, _ = proc.communicate(timeout=10)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    print(out[-3000:])
