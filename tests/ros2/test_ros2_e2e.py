"""End to end over real ROS 2 (rclpy from PyPI, loopback DDS), in real time: the simulator publishes
rendered images (raw or JPEG-compressed), laser ranges and joint states every control period,
stamped on the ROS clock; the `fruitservo ros2` node, in its own process, sends joint velocities,
and the simulated arm moves each period by the newest command it has, like a velocity controller."""

import json
import time

import cv2
import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ROS 2 suite runs in the .venv-ros environment (scripts/test)")

from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState, Range  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from fruitservo.config import FruitservoConfig  # noqa: E402
from fruitservo.runs import run_sim  # noqa: E402
from fruitservo.sim.scenarios import sim_scenario  # noqa: E402


def stamp(msg, t):
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000


@pytest.fixture
def ros_env(request, monkeypatch):
    from conftest import _node

    compressed = getattr(request, "param", False)
    node = _node(monkeypatch, "safety.max_input_age_s:=0.5", f"compressed:={str(compressed).lower()}")
    proc = next(node)
    rclpy.init()
    yield proc, compressed
    rclpy.shutdown()
    next(node, None)


class Bench:
    """The test side: the simulated arm, camera and laser on ROS topics, in real time."""

    def __init__(self, jaka, cfg, compressed):
        self.node = rclpy.create_node("sim_bench")
        self.js = self.node.create_publisher(JointState, "/joint_states", qos_profile_sensor_data)
        self.range = self.node.create_publisher(Range, "/laser/range", qos_profile_sensor_data)
        self.compressed = compressed
        self.image = (self.node.create_publisher(CompressedImage, "/camera/image_raw/compressed", qos_profile_sensor_data)
                      if compressed else self.node.create_publisher(Image, "/camera/image_raw", qos_profile_sensor_data))
        self.info = self.node.create_publisher(CameraInfo, "/camera/camera_info", qos_profile_sensor_data)
        self.commands, self.statuses = [], []
        self.node.create_subscription(Float64MultiArray, "/velocity_controller/commands",
                                      lambda m: self.commands.append(np.array(m.data)), 10)
        self.node.create_subscription(String, "/fruitservo/status", lambda m: self.statuses.append(json.loads(m.data)), 10)
        self.start = self.node.create_client(Trigger, "/fruitservo/start_pick")
        self.joint_names, self.cfg = jaka.joint_names, cfg

    def now(self):
        return self.node.get_clock().now().nanoseconds * 1e-9

    def spin_until(self, t_monotonic):
        while time.monotonic() < t_monotonic:
            rclpy.spin_once(self.node, timeout_sec=max(0.0, min(0.002, t_monotonic - time.monotonic())))

    def publish(self, frame):
        """The frame's messages stamped on the ROS clock now (the image as old as the simulated camera's latency)."""
        cam, now = self.cfg.camera, self.now()
        js = JointState(name=list(self.joint_names), position=[float(x) for x in frame.q_rad])
        stamp(js, now)
        self.js.publish(js)
        r = Range(min_range=0.005, max_range=1.0, range=float("inf") if frame.laser_range_m is None else frame.laser_range_m)
        stamp(r, now)
        self.range.publish(r)
        info = CameraInfo(width=cam.width_px, height=cam.height_px,
                          k=[cam.f_px, 0.0, cam.u0_px, 0.0, cam.f_px, cam.v0_px, 0.0, 0.0, 1.0])
        stamp(info, now)
        self.info.publish(info)
        if self.compressed:
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
            img = CompressedImage(format="jpeg", data=jpeg.tobytes())
        else:
            img = Image(height=frame.image.shape[0], width=frame.image.shape[1], encoding="rgb8",
                        step=frame.image.shape[1] * 3, data=frame.image.tobytes())
        stamp(img, now - (frame.t_s - frame.image_t_s))  # a camera stamps a frame when it was taken
        self.image.publish(img)


@pytest.mark.parametrize("ros_env", [False, True], ids=["raw", "compressed"], indirect=True)
def test_the_ros2_node_drives_the_simulated_pick(ros_env, jaka):
    proc, compressed = ros_env
    cfg = FruitservoConfig()
    bench = Bench(jaka, cfg, compressed)
    assert bench.start.wait_for_service(timeout_sec=30), "the fruitservo node did not come up"
    scenario = sim_scenario("paper-nonsingular", jaka, cfg, seed=0)
    period = cfg.control.period_s
    with scenario.make_sim(jaka, cfg) as sim:
        for _ in range(5):  # let the node see the arm before the pick starts
            bench.publish(sim.sense())
            bench.spin_until(time.monotonic() + period)
        future = bench.start.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(bench.node, future, timeout_sec=10)
        assert future.result().success
        final, late, tick = None, 0, time.monotonic()
        for _ in range(int(20.0 / period)):
            bench.publish(sim.sense())
            tick += period
            if time.monotonic() > tick:  # the bench itself fell behind (a loaded machine): catch up, count it
                late, tick = late + 1, time.monotonic()
            bench.spin_until(tick)
            command = bench.commands[-1] if bench.commands else np.zeros(6)
            assert np.all(np.isfinite(command)) and np.all(np.abs(command) <= jaka.limits.qd_max_rad_s)
            sim.apply(command)  # the arm's controller runs the newest command for one period
            ended = [s for s in bench.statuses[-5:] if s.get("status") not in (None, "running")]
            if ended and not np.any(command):
                final = ended[-1]
                break
        assert final is not None and final["status"] == "reached", [
            {k: s.get(k) for k in ("image_stamp_s", "latency_ms", "status", "detail", "stage", "e_px", "z_m", "dropped",
                                   "safety")} for s in bench.statuses[-12:]]
        for _ in range(3):
            sim.apply(np.zeros(6))
        error_ros = np.linalg.norm(sim.sense().fruit_cam_m * 1000 - [0, 0, cfg.control.z_star_m * 1000])
    assert proc.poll() is None
    in_process = run_sim(jaka, cfg, "paper-nonsingular", seed=0).summary.error_mm
    latency = np.array([s["latency_ms"] for s in bench.statuses if "latency_ms" in s])
    print(f"\nROS 2 pick ({'compressed' if compressed else 'raw'} images, real time): final error {error_ros:.2f} mm "
          f"(in-process {in_process:.2f} mm); node latency per cycle median {np.median(latency):.2f} ms, "
          f"p99 {np.percentile(latency, 99):.2f} ms; {late} bench periods late")
    # In real time the node's cycle and DDS add a varying delay the in-process run does not have; the pick
    # must still end at rendered-loop accuracy. JPEG (quality 95) moves the fitted outline by a fraction of
    # a pixel, worth about a millimetre at the goal: compressed picks ended 1.96-2.32 mm off, raw ones 1.2.
    bound = 3.0 if compressed else 2.0
    assert error_ros <= bound and abs(error_ros - in_process) <= bound - 0.5
    bench.node.destroy_node()
