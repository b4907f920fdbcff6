"""``fruitservo ros2``: the servo as a ROS 2 node (rclpy), driving a ros2_control velocity controller.

Subscribes ``sensor_msgs/Image`` (or ``CompressedImage``), ``sensor_msgs/CameraInfo``,
``sensor_msgs/Range`` and ``sensor_msgs/JointState``; publishes joint velocities as
``std_msgs/Float64MultiArray`` in the order of the ``joint_names`` parameter, and a JSON status
(``std_msgs/String``) with the servo's stage, errors, status, the safety layer's reasons and the
cycle latency. Services ``~/start_pick``, ``~/stop`` and ``~/reset`` (``std_srvs/Trigger``).

Each image runs one cycle: perception, ``Servo.step`` and the safety layer. A wall-clock watchdog
timer at the control period keeps publishing decelerating commands when the images stop, so a
velocity controller never keeps an old command. Import this module only where rclpy is installed.
"""

from __future__ import annotations

import json
import math
import sys
import time
from dataclasses import replace

import cv2
import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.node import Node
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState, Range
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from fruitservo.backends.safety import SafetyLayer, SafetyParams, SafetyStatus, never
from fruitservo.config import FruitservoConfig, load_config
from fruitservo.control.servo import Servo, Status
from fruitservo.perception.factory import make_perception
from fruitservo.robot.arm import load_arm


def _stamp_s(header) -> float:
    return header.stamp.sec + header.stamp.nanosec * 1e-9


def image_to_rgb(msg: Image) -> np.ndarray:
    """An uncompressed ROS image as RGB uint8 (rgb8, bgr8, rgba8, bgra8 and mono8 encodings)."""
    channels = {"rgb8": 3, "bgr8": 3, "rgba8": 4, "bgra8": 4, "mono8": 1}
    if msg.encoding not in channels:
        raise ValueError(f"image encoding {msg.encoding!r} is not supported: one of {', '.join(channels)}")
    n = channels[msg.encoding]
    data = np.frombuffer(bytes(msg.data), dtype=np.uint8).reshape(msg.height, msg.step)[:, : msg.width * n]
    img = data.reshape(msg.height, msg.width, n)
    conversion = {"bgr8": cv2.COLOR_BGR2RGB, "rgba8": cv2.COLOR_RGBA2RGB, "bgra8": cv2.COLOR_BGRA2RGB,
                  "mono8": cv2.COLOR_GRAY2RGB}.get(msg.encoding)
    return cv2.cvtColor(img, conversion) if conversion is not None else img


class FruitservoNode(Node):
    """The same ``Servo`` as the simulator, between ROS topics."""

    def __init__(self, cfg: FruitservoConfig | None = None) -> None:
        super().__init__("fruitservo")
        p = {
            "config_file": "", "arm": "jaka_zu3", "image_topic": "/camera/image_raw", "compressed": False,
            "camera_info_topic": "/camera/camera_info", "range_topic": "/laser/range",
            "joint_state_topic": "/joint_states", "command_topic": "/velocity_controller/commands",
            "joint_names": [""], "max_input_age_s": 0.1, "watch_range": True, "autostart": False,
        }
        for name, default in p.items():
            self.declare_parameter(name, default)
        get = lambda name: self.get_parameter(name).value  # noqa: E731
        self.cfg = cfg or load_config(get("config_file") or None)
        self.arm = load_arm(get("arm"))
        names = [n for n in get("joint_names") if n]
        self.joint_names = tuple(names) if names else self.arm.joint_names
        self.safety_params = SafetyParams(max_input_age_s=get("max_input_age_s"), watch_range=get("watch_range"))
        self._build_servo()
        self.active = bool(get("autostart"))
        self._q: np.ndarray | None = None
        self._t_joints_s = -math.inf   # stamp of the newest joint state (its header)
        self._range: float | None = None
        self._rx = {"image": never(), "range": never(), "joints": never()}  # receipt times, monotonic
        self._last_cycle_s = never()
        self.latencies_ms: list[float] = []

        image_type = CompressedImage if get("compressed") else Image
        topic = get("image_topic") + ("/compressed" if get("compressed") and not get("image_topic").endswith("compressed") else "")
        self.create_subscription(image_type, topic, self._on_image, qos_profile_sensor_data)
        self.create_subscription(CameraInfo, get("camera_info_topic"), self._on_camera_info, qos_profile_sensor_data)
        self.create_subscription(Range, get("range_topic"), self._on_range, qos_profile_sensor_data)
        self.create_subscription(JointState, get("joint_state_topic"), self._on_joints, qos_profile_sensor_data)
        self._cmd_pub = self.create_publisher(Float64MultiArray, get("command_topic"), 10)
        self._status_pub = self.create_publisher(String, "~/status", 10)
        self.create_service(Trigger, "~/start_pick", self._srv_start)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.create_service(Trigger, "~/reset", self._srv_reset)
        self.create_timer(self.cfg.control.period_s, self._watchdog)
        self.get_logger().info(f"fruitservo ready: {self.arm.name}, method {self.cfg.control.method}, "
                               f"commands on {get('command_topic')} for {list(self.joint_names)}")

    def _build_servo(self) -> None:
        self.servo = Servo(self.arm, self.cfg)
        self.safety = SafetyLayer(self.arm, self.cfg, self.safety_params)
        self.perception = make_perception(self.cfg.perception, self.cfg.camera)

    # --- inputs -----------------------------------------------------------------------------------
    def _on_camera_info(self, msg: CameraInfo) -> None:
        fx, cx, cy = float(msg.k[0]), float(msg.k[2]), float(msg.k[5])
        cam = self.cfg.camera
        if fx > 0 and not self.active and (fx, cx, cy, msg.width, msg.height) != (cam.f_px, cam.u0_px, cam.v0_px, cam.width_px, cam.height_px):
            camera = replace(cam, f_px=fx, u0_px=cx, v0_px=cy, width_px=int(msg.width), height_px=int(msg.height))
            self.cfg = replace(self.cfg, camera=camera)
            self._build_servo()
            self.get_logger().info(f"intrinsics from CameraInfo: f {fx:.2f} px, principal point ({cx:.1f}, {cy:.1f})")

    def _on_range(self, msg: Range) -> None:
        self._rx["range"] = time.monotonic()
        r = float(msg.range)
        self._range = r if math.isfinite(r) and msg.min_range <= r <= msg.max_range else None

    def _on_joints(self, msg: JointState) -> None:
        index = {name: i for i, name in enumerate(msg.name)}
        if not all(name in index for name in self.joint_names):
            return
        self._q = np.array([msg.position[index[name]] for name in self.joint_names], dtype=float)
        self._t_joints_s = _stamp_s(msg.header)
        self._rx["joints"] = time.monotonic()

    def _on_image(self, msg: Image | CompressedImage) -> None:
        received = time.monotonic()
        self._rx["image"] = received
        if isinstance(msg, CompressedImage):
            bgr = cv2.imdecode(np.frombuffer(bytes(msg.data), np.uint8), cv2.IMREAD_COLOR)
            rgb = None if bgr is None else cv2.cvtColor(bgr, cv2.COLOR_BGR2RGB)
        else:
            rgb = image_to_rgb(msg)
        self._cycle(rgb, _stamp_s(msg.header), received)

    # --- the cycle --------------------------------------------------------------------------------
    def _cycle(self, rgb: np.ndarray | None, image_stamp_s: float, received_s: float) -> None:
        """One servo cycle on a new image (``rgb`` None: the image could not be decoded)."""
        if self._q is None:
            self._publish(np.zeros(self.arm.n_joints))
            self._publish_status({"active": self.active, "waiting": "no joint state received yet"})
            return
        qd, telemetry = np.zeros(self.arm.n_joints), None
        if self.active:
            observation = self.perception.observe(rgb, image_stamp_s) if rgb is not None else None
            qd, telemetry = self.servo.step(observation, self._range, self._q, max(self._t_joints_s, image_stamp_s))
        out, safety = self._send(qd)
        latency_ms = (time.monotonic() - received_s) * 1e3
        self.latencies_ms.append(latency_ms)
        status = {"active": self.active, "image_stamp_s": image_stamp_s, "latency_ms": latency_ms,
                  "safety": [str(r) for r in safety.reasons], "safety_detail": safety.detail,
                  "command": [float(x) for x in out]}
        if telemetry is not None:
            status |= {"status": str(telemetry.status), "detail": telemetry.detail, "stage": str(telemetry.stage or ""),
                       "du_px": telemetry.du_px, "dv_px": telemetry.dv_px, "e_px": telemetry.e_px, "z_m": telemetry.z_m}
            if telemetry.status is not Status.RUNNING and not np.any(out):
                self.active = False
        self._publish_status(status)

    def _send(self, qd: np.ndarray) -> tuple[np.ndarray, SafetyStatus]:
        """The command through the safety layer to the controller."""
        out, safety = self.safety.filter(qd, self._q, time.monotonic(), self._rx["image"], self._rx["range"],
                                         self._rx["joints"])
        self._publish(out)
        self._last_cycle_s = time.monotonic()
        return out, safety

    def _watchdog(self) -> None:
        """No cycle for a while (images stopped): brake through the safety layer and keep publishing, so
        the controller never runs on an old command."""
        if self._q is not None and time.monotonic() - self._last_cycle_s > self.safety_params.max_input_age_s:
            out, safety = self._send(np.zeros(self.arm.n_joints))
            self._publish_status({"active": self.active, "safety": [str(r) for r in safety.reasons],
                                  "safety_detail": safety.detail, "command": [float(x) for x in out]})

    def _publish_status(self, status: dict) -> None:
        msg = String()
        msg.data = json.dumps(status, allow_nan=True)
        self._status_pub.publish(msg)

    def _publish(self, qd: np.ndarray) -> None:
        msg = Float64MultiArray()
        msg.data = [float(x) for x in qd]
        self._cmd_pub.publish(msg)

    # --- services ---------------------------------------------------------------------------------
    def _srv_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.safety.output.any():
            response.success, response.message = False, "the arm is still moving"
            return response
        self._build_servo()
        self.active = True
        response.success, response.message = True, "pick started"
        return response

    def _srv_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.safety.estop("stop service")
        self.active = False
        response.success, response.message = True, "stopping: decelerating to rest, latched until reset"
        return response

    def _srv_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.safety.output.any():
            response.success, response.message = False, "the arm is still moving"
            return response
        self.active = False
        self._build_servo()
        response.success, response.message = True, "reset: idle, safety latches cleared"
        return response


def main(argv: list[str] | None = None) -> int:
    """Run the node until interrupted (ROS arguments after ``--ros-args``)."""
    rclpy.init(args=argv if argv is not None else sys.argv)
    node = FruitservoNode()
    try:
        rclpy.spin(node)
    except (KeyboardInterrupt, ExternalShutdownException):  # Ctrl-C, or SIGTERM caught by rclpy
        pass
    finally:
        if node.latencies_ms:
            lat = np.array(node.latencies_ms)
            node.get_logger().info(f"cycle latency median {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms")
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
