"""End to end over real ROS 2 (rclpy from PyPI, loopback DDS): the simulator publishes rendered images
(raw, or JPEG as CompressedImage), laser ranges and joint states; the `fruitservo ros2` node, in its
own process, sends joint velocities that drive the simulated arm.

Two benches. On the simulator's clock (``use_sim_time``, /clock from the bench) the bench steps the
simulation once per answered cycle, so the pick is the same however loaded the machine is: this one
runs in CI. In real time the bench publishes every control period on the wall clock and the arm runs
the newest command it has, like a velocity controller: a slow test, whose accuracy depends on the
machine's load (the node's latency)."""

import json
import time

import cv2
import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ROS 2 suite runs in the .venv-ros environment (scripts/test)")

from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from rosgraph_msgs.msg import Clock  # noqa: E402
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState, Range  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from fruitservo.config import FruitservoConfig  # noqa: E402
from fruitservo.runs import run_sim  # noqa: E402
from fruitservo.sim.scenarios import sim_scenario  # noqa: E402

CFG = FruitservoConfig()
PERIOD = CFG.control.period_s
# Images are published reliably, as image_transport does, and the node subscribes so (image_reliable):
# a best-effort 900 kB image is lost whole when one of its fragments is, often on a loaded machine.
RELIABLE = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)
# The bench lets its clock and small sensor messages arrive before it sends the next: on a loaded machine a
# best-effort joint state or range sent together with a 900 kB image was lost for up to 8 frames in a row,
# and the node braked for them (stale inputs), so the pick depended on the load.
SETTLE_S = 0.005


def stamp(msg, t):
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000


def _node_fixture(request, monkeypatch, *parameters):
    from conftest import _node

    compressed = getattr(request, "param", False)
    node = _node(monkeypatch, f"compressed:={str(compressed).lower()}", "image_reliable:=true", *parameters)
    proc = next(node)
    rclpy.init()
    return node, proc, compressed


@pytest.fixture
def sim_clock_node(request, monkeypatch):
    # /clock is a message too: a sensor message stamped at the new time may land just before it.
    node, proc, compressed = _node_fixture(request, monkeypatch, "use_sim_time:=true", "safety.future_tolerance_s:=0.05")
    yield proc, compressed
    rclpy.shutdown()
    next(node, None)


@pytest.fixture
def wall_clock_node(request, monkeypatch):
    node, proc, compressed = _node_fixture(request, monkeypatch, "safety.max_input_age_s:=0.5")
    yield proc, compressed
    rclpy.shutdown()
    next(node, None)


class Bench:
    """The test side: the simulated arm, camera and laser on ROS topics."""

    def __init__(self, jaka, compressed):
        self.node = rclpy.create_node("sim_bench")
        self.js = self.node.create_publisher(JointState, "/joint_states", qos_profile_sensor_data)
        self.range = self.node.create_publisher(Range, "/laser/range", qos_profile_sensor_data)
        self.compressed = compressed
        self.image = (self.node.create_publisher(CompressedImage, "/camera/image_raw/compressed", RELIABLE)
                      if compressed else self.node.create_publisher(Image, "/camera/image_raw", RELIABLE))
        self.info = self.node.create_publisher(CameraInfo, "/camera/camera_info", qos_profile_sensor_data)
        self.clock = self.node.create_publisher(Clock, "/clock", 10)
        self.commands, self.statuses = [], []
        self.node.create_subscription(Float64MultiArray, "/velocity_controller/commands",
                                      lambda m: self.commands.append(np.array(m.data)), 10)
        self.node.create_subscription(String, "/fruitservo/status", lambda m: self.statuses.append(json.loads(m.data)), 50)
        self.start = self.node.create_client(Trigger, "/fruitservo/start_pick")
        self.joint_names = jaka.joint_names

    @classmethod
    def connected(cls, jaka, compressed):
        """A bench whose node has come up (its start service answers)."""
        bench = cls(jaka, compressed)
        assert bench.start.wait_for_service(timeout_sec=30), "the fruitservo node did not come up"
        return bench

    def wall_now(self):
        return self.node.get_clock().now().nanoseconds * 1e-9

    def spin_until(self, t_monotonic):
        while time.monotonic() < t_monotonic:
            rclpy.spin_once(self.node, timeout_sec=max(0.0, min(0.002, t_monotonic - time.monotonic())))

    def set_clock(self, t):
        now = Clock()
        now.clock.sec, now.clock.nanosec = int(t), int(round((t - int(t)) * 1e9)) % 1_000_000_000
        self.clock.publish(now)
        self.spin_until(time.monotonic() + SETTLE_S)

    def publish(self, frame, now):
        """The frame's messages stamped at ``now`` (the image as old as the simulated camera's latency)."""
        cam = CFG.camera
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
        self.spin_until(time.monotonic() + SETTLE_S)
        if self.compressed:
            ok, jpeg = cv2.imencode(".jpg", cv2.cvtColor(frame.image, cv2.COLOR_RGB2BGR), [cv2.IMWRITE_JPEG_QUALITY, 95])
            img = CompressedImage(format="jpeg", data=jpeg.tobytes())
        else:
            img = Image(height=frame.image.shape[0], width=frame.image.shape[1], encoding="rgb8",
                        step=frame.image.shape[1] * 3, data=frame.image.tobytes())
        image_stamp = now - (frame.t_s - frame.image_t_s)  # a camera stamps a frame when it was taken
        stamp(img, image_stamp)
        self.image.publish(img)
        return image_stamp

    def answer(self, image_stamp, wait_s):
        """The node's status for the image stamped ``image_stamp``, or None after ``wait_s``."""
        end = time.monotonic() + wait_s
        while time.monotonic() < end:
            for s in reversed(self.statuses[-10:]):
                if s.get("image_stamp_s") is not None and abs(s["image_stamp_s"] - image_stamp) < 1e-6:
                    return s
            rclpy.spin_once(self.node, timeout_sec=0.002)
        return None

    def started(self):
        future = self.start.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(self.node, future, timeout_sec=10)
        return future.result() is not None and future.result().success


def _ended(statuses):
    return [s for s in statuses if s.get("status") not in (None, "running")]


def _check_and_report(bench, sim, jaka, final, label, compressed, bound):
    assert final is not None and final["status"] == "reached", "the node's cycles:\n" + "\n".join(
        f"{s['image_stamp_s']:.2f} s {s.get('status')} {s.get('stage')} {s.get('detail')!r} e {s.get('e_px')} "
        f"z {s.get('z_m')} dropped {s.get('dropped')} safety {s.get('safety_detail')!r}"
        for s in bench.statuses if s.get("image_stamp_s") is not None)
    for _ in range(3):
        sim.apply(np.zeros(6))
    error_ros = float(np.linalg.norm(sim.sense().fruit_cam_m * 1000 - [0, 0, CFG.control.z_star_m * 1000]))
    in_process = run_sim(jaka, CFG, "paper-nonsingular", seed=0).summary.error_mm
    latency = np.array([s["latency_ms"] for s in bench.statuses if "latency_ms" in s])
    print(f"\nROS 2 pick ({'compressed' if compressed else 'raw'} images, {label}): final error {error_ros:.2f} mm "
          f"(in-process {in_process:.2f} mm); node latency per cycle median {np.median(latency):.2f} ms, "
          f"p99 {np.percentile(latency, 99):.2f} ms; cycles braked by the safety layer "
          f"{sum(1 for s in bench.statuses if s.get('safety'))}")
    assert error_ros <= bound and abs(error_ros - in_process) <= bound - 0.5
    return error_ros


@pytest.mark.parametrize("sim_clock_node", [False, True], ids=["raw", "compressed"], indirect=True)
def test_the_ros2_node_drives_the_simulated_pick(sim_clock_node, jaka):
    proc, compressed = sim_clock_node
    bench = Bench.connected(jaka, compressed)
    with sim_scenario("paper-nonsingular", jaka, CFG, seed=0).make_sim(jaka, CFG) as sim:
        for _ in range(3):  # let the node see the arm before the pick starts
            frame = sim.sense()
            bench.set_clock(frame.t_s)
            bench.answer(bench.publish(frame, frame.t_s), 1.0)
        assert bench.started()
        final = None
        for _ in range(400):
            frame = sim.sense()
            for _ in range(10):  # a lost message is sent again: the simulated time waits for the node
                bench.set_clock(frame.t_s)
                status = bench.answer(bench.publish(frame, frame.t_s), 1.0)
                if status is not None:
                    break
            assert status is not None, f"no cycle for the frame at {frame.t_s:.2f} s"
            command = np.array(status["command"])
            assert np.all(np.isfinite(command)) and np.all(np.abs(command) <= jaka.limits.qd_max_rad_s)
            sim.apply(command)
            if status.get("status") not in (None, "running") and not np.any(command):
                final = status
                break
        # JPEG (quality 95) moves the fitted outline by a fraction of a pixel: about a millimetre at the goal.
        _check_and_report(bench, sim, jaka, final, "simulated clock", compressed, 3.0 if compressed else 2.0)
    assert proc.poll() is None
    bench.node.destroy_node()


@pytest.mark.slow
@pytest.mark.parametrize("wall_clock_node", [False, True], ids=["raw", "compressed"], indirect=True)
def test_the_ros2_node_drives_the_simulated_pick_in_real_time(wall_clock_node, jaka):
    proc, compressed = wall_clock_node
    bench = Bench.connected(jaka, compressed)
    with sim_scenario("paper-nonsingular", jaka, CFG, seed=0).make_sim(jaka, CFG) as sim:
        for _ in range(5):
            bench.publish(sim.sense(), bench.wall_now())
            bench.spin_until(time.monotonic() + PERIOD)
        assert bench.started()
        final, tick = None, time.monotonic()
        for _ in range(int(20.0 / PERIOD)):
            bench.publish(sim.sense(), bench.wall_now())
            tick = max(tick + PERIOD, time.monotonic())
            bench.spin_until(tick)
            command = bench.commands[-1] if bench.commands else np.zeros(6)
            sim.apply(command)  # the arm's controller runs the newest command for one period
            ended = _ended(bench.statuses[-5:])
            if ended and not np.any(command):
                final = ended[-1]
                break
        _check_and_report(bench, sim, jaka, final, "real time", compressed, 3.0)
    assert proc.poll() is None
    bench.node.destroy_node()
