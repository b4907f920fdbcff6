"""``fruitservo ros2``: the servo as a ROS 2 node (rclpy), driving a ros2_control velocity controller.

Subscribes ``sensor_msgs/Image`` (or ``CompressedImage``), ``sensor_msgs/CameraInfo``,
``sensor_msgs/Range`` and ``sensor_msgs/JointState``; publishes joint velocities as
``std_msgs/Float64MultiArray`` in the order of the ``joint_names`` parameter, and a JSON status
(``std_msgs/String``) with the servo's stage, errors, status, the safety layer's reasons and the
cycle latency. Services ``~/start_pick``, ``~/stop`` and ``~/reset`` (``std_srvs/Trigger``).

Each image runs one cycle: perception, ``Servo.step`` and the safety layer. A wall-clock watchdog
timer at the control period keeps publishing decelerating commands when the images stop, so a
velocity controller never keeps an old command.

No message can stop the node: each is checked (``backends.ros_messages``) and a bad one is
refused with its reason on the status topic, while the node goes on commanding rest or the pick.
An error inside a callback latches the safety layer's stop instead of leaving ``spin``. On
SIGINT or SIGTERM, and after a fatal error, the node brakes to rest inside the acceleration
limit and sends a zero command before it exits. Import this module only where rclpy is installed.
"""

from __future__ import annotations

import dataclasses
import functools
import json
import math
import signal
import sys
import threading
import time
import traceback
from collections import Counter
from collections.abc import Callable
from typing import Any

import numpy as np
import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState, Range
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from fruitservo.backends.ros_messages import (
    MessageRefused, StampCheck, camera_from_info, compressed_to_rgb, image_to_rgb, joint_positions, range_m, stamp_s,
)
from fruitservo.backends.safety import SafetyLayer, SafetyParams, SafetyStatus, never
from fruitservo.config import FruitservoConfig, load_config
from fruitservo.robot import DEFAULT_ARM
from fruitservo.control.servo import Servo, Status
from fruitservo.perception.factory import make_perception
from fruitservo.robot.arm import load_arm


# A joint state this far outside the arm's position limits is a garbled message, not the arm.
JOINT_LIMIT_TOLERANCE_RAD = 0.1
# New intrinsics are taken after this many identical CameraInfo messages in a row (drivers send one a frame).
INTRINSICS_CONFIRMATIONS = 3


def guarded(callback: Callable[..., Any]) -> Callable[..., Any]:
    """A topic or timer callback that can never take the node down: a refused message is counted and
    reported; any other error latches the safety stop (the arm brakes) and is reported."""

    @functools.wraps(callback)
    def run(node: FruitservoNode, *args: Any) -> None:
        try:
            callback(node, *args)
        except MessageRefused as exc:
            node.refuse(callback.__name__, str(exc))
        except Exception as exc:  # noqa: BLE001 - whatever it was, the arm must brake and the node live on
            node.internal_error(callback.__name__, exc)

    return run


def guarded_service(callback: Callable[..., Any]) -> Callable[..., Any]:
    """A service callback that answers ``success = False`` instead of raising."""

    @functools.wraps(callback)
    def run(node: FruitservoNode, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        try:
            return callback(node, request, response)
        except Exception as exc:  # noqa: BLE001
            node.internal_error(callback.__name__, exc)
            response.success, response.message = False, f"internal error: {exc}"
            return response

    return run


class FruitservoNode(Node):
    """The same ``Servo`` as the simulator, between ROS topics."""

    def __init__(self, cfg: FruitservoConfig | None = None, context: rclpy.context.Context | None = None) -> None:
        super().__init__("fruitservo", context=context)
        p = {
            "config_file": "", "arm": DEFAULT_ARM, "image_topic": "/camera/image_raw", "compressed": False,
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
        self.safety = SafetyLayer(self.arm, self.cfg, self.safety_params)  # built once: only ~/reset clears it
        self._build_servo()
        self.active = bool(get("autostart"))
        self._q: np.ndarray | None = None
        self._t_joints_s = -math.inf   # stamp of the newest joint state (its header)
        self._stamps = {"image": StampCheck(self.safety_params.max_input_age_s),
                        "joints": StampCheck(self.safety_params.max_input_age_s)}
        self._range: float | None = None
        self._rx = {"image": never(), "range": never(), "joints": never()}  # receipt times, monotonic
        self._last_cycle_s = never()
        self._intrinsics_seen = (self.cfg.camera, 0)  # last CameraInfo intrinsics and how often in a row
        self.refusals: Counter[str] = Counter()
        self.last_refusal = ""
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
        """A fresh servo and perception chain for the current intrinsics (never a fresh safety layer)."""
        self.servo = Servo(self.arm, self.cfg)
        self.perception = make_perception(self.cfg.perception, self.cfg.camera)

    def refuse(self, source: str, reason: str) -> None:
        """A message that could not be used: counted, reported in the status, logged now and then."""
        self.refusals[source] += 1
        self.last_refusal = f"{source}: {reason}"
        if self.refusals[source] in (1, 10, 100) or self.refusals[source] % 1000 == 0:
            self.get_logger().warning(f"refused ({self.refusals[source]} so far): {self.last_refusal}")
        self._publish_status({"active": self.active, "refused": self.last_refusal, "refusals": dict(self.refusals)})

    def internal_error(self, source: str, exc: BaseException) -> None:
        """An error of our own inside a callback: stop the pick (latched until reset), keep the node alive."""
        self.safety.estop(f"internal error in {source}: {type(exc).__name__}: {exc}")
        self.active = False
        self.get_logger().error(f"{source}: {''.join(traceback.format_exception(exc))}")
        self._publish_status({"active": False, "error": f"{source}: {type(exc).__name__}: {exc}"})

    def brake_to_rest(self, why: str) -> None:
        """Latch a stop and publish decelerating commands at the control period until the arm is at rest,
        then a zero command: what the node leaves on the controller's topic when it exits."""
        self.safety.estop(why)
        self.active = False
        q = self._q if self._q is not None else np.zeros(self.arm.n_joints)
        for _ in range(1000):
            if not self.safety.output.any():
                break
            out, _ = self.safety.filter(np.zeros(self.arm.n_joints), q, time.monotonic(), self._rx["image"],
                                        self._rx["range"], self._rx["joints"])
            self._publish(out)
            time.sleep(self.cfg.control.period_s)
        self._publish(np.zeros(self.arm.n_joints))

    # --- inputs -----------------------------------------------------------------------------------
    @guarded
    def _on_camera_info(self, msg: CameraInfo) -> None:
        camera = camera_from_info(msg, self.cfg.camera)
        if camera == self.cfg.camera:
            self._intrinsics_seen = (camera, 0)
            return
        if self.active or self.safety.output.any():
            raise MessageRefused("new intrinsics are taken only while idle and at rest")
        seen, count = self._intrinsics_seen
        count = count + 1 if seen == camera else 1
        self._intrinsics_seen = (camera, count)
        if count < INTRINSICS_CONFIRMATIONS:
            return  # one garbled message must not replace the intrinsics: wait for the same ones again
        self.cfg = dataclasses.replace(self.cfg, camera=camera)
        self._build_servo()
        self.get_logger().info(f"intrinsics from CameraInfo: f {camera.f_px:.2f} px, principal point "
                               f"({camera.u0_px:.1f}, {camera.v0_px:.1f}), {camera.width_px} x {camera.height_px}")

    @guarded
    def _on_range(self, msg: Range) -> None:
        self._range = None
        self._range = range_m(msg)
        self._rx["range"] = time.monotonic()

    @guarded
    def _on_joints(self, msg: JointState) -> None:
        received = time.monotonic()
        lim = self.arm.limits
        q = joint_positions(msg, self.joint_names, lim.q_min_rad, lim.q_max_rad, JOINT_LIMIT_TOLERANCE_RAD)
        t = stamp_s(msg.header)
        self._stamps["joints"].check(t, received)
        self._q, self._t_joints_s = q, t
        self._rx["joints"] = received

    @guarded
    def _on_image(self, msg: Image | CompressedImage) -> None:
        received = time.monotonic()
        t = stamp_s(msg.header)
        decode = compressed_to_rgb if isinstance(msg, CompressedImage) else image_to_rgb
        rgb = decode(msg, self.cfg.camera)
        self._stamps["image"].check(t, received)
        self._rx["image"] = received
        self._cycle(rgb, t, received)

    # --- the cycle --------------------------------------------------------------------------------
    def _cycle(self, rgb: np.ndarray, image_stamp_s: float, received_s: float) -> None:
        """One servo cycle on a new image."""
        if self._q is None:
            self._publish(np.zeros(self.arm.n_joints))
            self._publish_status({"active": self.active, "waiting": "no joint state received yet"})
            return
        qd, telemetry = np.zeros(self.arm.n_joints), None
        if self.active:
            observation = self.perception.observe(rgb, image_stamp_s)
            qd, telemetry = self.servo.step(observation, self._range, self._q, max(self._t_joints_s, image_stamp_s))
        out, safety = self._send(qd)
        latency_ms = (time.monotonic() - received_s) * 1e3
        self.latencies_ms.append(latency_ms)
        status = {"active": self.active, "image_stamp_s": image_stamp_s, "latency_ms": latency_ms,
                  "safety": [str(r) for r in safety.reasons], "safety_detail": safety.detail,
                  "command": [float(x) for x in out], "refusals": dict(self.refusals)}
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

    @guarded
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
    @guarded_service
    def _srv_start(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.safety.output.any():
            response.success, response.message = False, "the arm is still moving"
        elif self.safety.latched:
            response.success, response.message = False, f"stopped and latched ({self.safety.latched}): call ~/reset first"
        else:
            self._build_servo()
            self.active = True
            response.success, response.message = True, "pick started"
        return response

    @guarded_service
    def _srv_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.safety.estop("stop service")
        self.active = False
        response.success, response.message = True, "stopping: decelerating to rest, latched until reset"
        return response

    @guarded_service
    def _srv_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        if self.safety.output.any():
            response.success, response.message = False, "the arm is still moving"
            return response
        self.active = False
        self.safety.reset()
        for check in self._stamps.values():
            check.reset()
        self._build_servo()
        response.success, response.message = True, "reset: idle, safety latches cleared"
        return response


def main(argv: list[str] | None = None) -> int:
    """Run the node until SIGINT or SIGTERM (ROS arguments after ``--ros-args``); brake to rest on the way out."""
    rclpy.init(args=argv if argv is not None else sys.argv, signal_handler_options=SignalHandlerOptions.NO)
    stop = threading.Event()
    for signum in (signal.SIGINT, signal.SIGTERM):
        signal.signal(signum, lambda *_: stop.set())
    node = FruitservoNode()
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    code, why = 0, "node shutting down"
    try:
        while not stop.is_set() and rclpy.ok():
            executor.spin_once(timeout_sec=0.05)
    except ExternalShutdownException:
        pass
    except Exception as exc:  # noqa: BLE001 - a fatal error: the arm still gets its brake and zero command
        node.get_logger().fatal(f"fatal: {''.join(traceback.format_exception(exc))}")
        code, why = 1, f"fatal error: {type(exc).__name__}: {exc}"
    finally:
        node.brake_to_rest(why)
        if node.latencies_ms:
            lat = np.array(node.latencies_ms)
            node.get_logger().info(f"cycle latency median {np.median(lat):.2f} ms, p99 {np.percentile(lat, 99):.2f} ms")
        executor.remove_node(node)
        node.destroy_node()
        rclpy.try_shutdown()
    return code
