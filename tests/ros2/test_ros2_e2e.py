"""End to end over real ROS 2 (rclpy from PyPI, loopback DDS): the simulator publishes rendered
images, laser ranges and joint states; the `fruitservo ros2` node, in its own process, sends joint
velocities that drive the simulated arm."""

import json
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ROS 2 suite runs in the .venv-ros environment (scripts/test)")

from rclpy.qos import qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image, JointState, Range  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from fruitservo.config import FruitservoConfig  # noqa: E402
from fruitservo.runs import run_sim  # noqa: E402
from fruitservo.sim.scenarios import sim_scenario  # noqa: E402

def stamp(msg, t):
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9))


@pytest.fixture
def ros_env(node_process):
    rclpy.init()
    yield node_process
    rclpy.shutdown()


class Bench:
    """The test side: the simulated arm, camera and laser on ROS topics."""

    def __init__(self, jaka, cfg):
        self.node = rclpy.create_node("sim_bench")
        self.js = self.node.create_publisher(JointState, "/joint_states", qos_profile_sensor_data)
        self.range = self.node.create_publisher(Range, "/laser/range", qos_profile_sensor_data)
        self.image = self.node.create_publisher(Image, "/camera/image_raw", qos_profile_sensor_data)
        self.info = self.node.create_publisher(CameraInfo, "/camera/camera_info", qos_profile_sensor_data)
        self.commands, self.statuses = [], []
        self.node.create_subscription(Float64MultiArray, "/velocity_controller/commands",
                                      lambda m: self.commands.append(np.array(m.data)), 10)
        self.node.create_subscription(String, "/fruitservo/status", lambda m: self.statuses.append(json.loads(m.data)), 10)
        self.start = self.node.create_client(Trigger, "/fruitservo/start_pick")
        self.joint_names, self.cfg = jaka.joint_names, cfg

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            rclpy.spin_once(self.node, timeout_sec=0.002)

    def publish(self, frame):
        cam = self.cfg.camera
        js = JointState(name=list(self.joint_names), position=[float(x) for x in frame.q_rad])
        stamp(js, frame.t_s)
        self.js.publish(js)
        r = Range(min_range=0.005, max_range=1.0, range=float("inf") if frame.laser_range_m is None else frame.laser_range_m)
        stamp(r, frame.t_s)
        self.range.publish(r)
        info = CameraInfo(width=cam.width_px, height=cam.height_px,
                          k=[cam.f_px, 0.0, cam.u0_px, 0.0, cam.f_px, cam.v0_px, 0.0, 0.0, 1.0])
        stamp(info, frame.t_s)
        self.info.publish(info)
        self.spin(0.02)  # joint state and range land before the image that triggers the cycle (DDS on a loaded machine: ms)
        img = Image(height=frame.image.shape[0], width=frame.image.shape[1], encoding="rgb8",
                    step=frame.image.shape[1] * 3, data=frame.image.tobytes())
        stamp(img, frame.image_t_s)  # a camera stamps a frame when it was taken: one period before the joints
        self.image.publish(img)

    def cycle(self, frame, tries=6, wait_s=0.5):
        """Publish one frame and wait for the node's cycle on it; a camera's best-effort QoS may drop a
        large image on a loaded machine, so a frame without an answer is sent again."""
        for _ in range(tries):
            self.publish(frame)
            end = time.monotonic() + wait_s
            while time.monotonic() < end:
                for s in self.statuses:
                    if s.get("image_stamp_s") is not None and abs(s["image_stamp_s"] - frame.image_t_s) < 1e-6:
                        return s
                rclpy.spin_once(self.node, timeout_sec=0.002)
        raise TimeoutError(f"no cycle for the image stamped {frame.image_t_s}")


def test_the_ros2_node_drives_the_simulated_pick(ros_env, jaka):
    cfg = FruitservoConfig()
    bench = Bench(jaka, cfg)
    assert bench.start.wait_for_service(timeout_sec=30), "the fruitservo node did not come up"
    scenario = sim_scenario("paper-nonsingular", jaka, cfg, seed=0)
    round_trip = []
    with scenario.make_sim(jaka, cfg) as sim:
        for _ in range(5):  # let the node see the arm before the pick starts
            bench.publish(sim.sense())
            bench.spin(0.05)
        future = bench.start.call_async(Trigger.Request())
        rclpy.spin_until_future_complete(bench.node, future, timeout_sec=10)
        assert future.result().success
        final = None
        for _ in range(300):
            frame = sim.sense()
            t0 = time.monotonic()
            status = bench.cycle(frame)
            round_trip.append((time.monotonic() - t0) * 1e3)
            command = np.array(status["command"])
            assert np.all(np.isfinite(command)) and np.all(np.abs(command) <= jaka.limits.qd_max_rad_s)
            sim.apply(command)
            if status.get("status") not in (None, "running") and not np.any(command):
                final = status
                break
        assert final is not None and final["status"] == "reached", bench.statuses[-1]
        for _ in range(3):
            sim.apply(np.zeros(6))
        error_ros = np.linalg.norm(sim.sense().fruit_cam_m * 1000 - [0, 0, cfg.control.z_star_m * 1000])
    in_process = run_sim(jaka, cfg, "paper-nonsingular", seed=0).summary.error_mm
    latency = np.array([s["latency_ms"] for s in bench.statuses if "latency_ms" in s])
    print(f"\nROS 2 pick: final error {error_ros:.2f} mm (in-process {in_process:.2f} mm); node latency per cycle "
          f"median {np.median(latency):.2f} ms, p99 {np.percentile(latency, 99):.2f} ms; round trip through DDS "
          f"median {np.median(round_trip):.1f} ms over {len(round_trip)} cycles")
    # Over DDS a frame can be dropped and resent, and the laser can land a period late: the ROS picks
    # ended 0.27-1.76 mm off over six runs (in-process 1.02 mm). Both must be rendered-loop accurate.
    assert error_ros <= 2.0 and abs(error_ros - in_process) <= 1.5
    bench.node.destroy_node()
