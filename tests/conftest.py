import os
import subprocess
import sys

import importlib.util

import numpy as np
import pytest

from fruitservo.config import from_dict, paper_method
from fruitservo.control.servo import Servo
from fruitservo.loop import run_trial
from fruitservo.robot.arm import load_arm
from fruitservo.sim.scenarios import paper_nonsingular

# The ROS 2 suite needs rclpy, which lives in its own environment (.venv-ros, run by scripts/test):
# elsewhere it is not collected at all rather than skipped.
collect_ignore = [] if importlib.util.find_spec("rclpy") else ["ros2"]


@pytest.fixture(scope="session")
def jaka():
    return load_arm("jaka_zu3")


@pytest.fixture(scope="session")
def ur5e():
    return load_arm("ur5e")


@pytest.fixture
def self_occluded_q():
    """A JAKA pose reached in a wide pick on rendered images, where its upper arm (link2) crossed the
    camera's view: a fruit 0.3 m straight ahead of the camera is behind it, one 5 cm off to a side is not."""
    return np.array([1.381, 2.669, 1.97, -0.905, 0.955, -0.297])


def run_paper(arm, method="continuous", overrides=None, paper=True, **scenario_kwargs):
    """One closed-loop point-engine run of paper-nonsingular, with the paper's own method unless
    ``paper`` is False (then the defaults); returns (record, cfg)."""
    cfg = from_dict({"control": {"method": method}, **(overrides or {})})
    cfg = paper_method(cfg) if paper else cfg
    scenario = paper_nonsingular(arm, cfg, **scenario_kwargs)
    return run_trial(scenario.point_sim(arm, cfg), Servo(arm, cfg)), cfg


def commanded_vz_mm_s(record):
    return np.array([t.v_cam_cmd_m_s[2] for t in record.telemetry]) * 1000.0


def _node(monkeypatch, *parameters):
    """Start ``fruitservo ros2`` with ``parameters`` (name:=value) on a domain of this test's own; yields the
    process and prints its output when done."""
    monkeypatch.setenv("ROS_DOMAIN_ID", str(40 + os.getpid() % 50))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    args = [a for p in parameters for a in ("-p", p)]
    proc = subprocess.Popen([sys.executable, "-m", "fruitservo.cli", "ros2", "--ros-args", *args],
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


@pytest.fixture
def node_process(monkeypatch):
    """The ROS 2 suite's node on the wall clock (watchdog 0.5 s, for loaded machines), images subscribed
    reliably (a best-effort 900 kB frame is lost whole with one fragment, often on a loaded machine)."""
    yield from _node(monkeypatch, "safety.max_input_age_s:=0.5", "image_reliable:=true")
