"""``fruitservo ros2``: the servo as a ROS 2 node (rclpy), driving a ros2_control velocity controller.

Subscribes ``sensor_msgs/Image`` (or ``CompressedImage``), ``sensor_msgs/CameraInfo``,
``sensor_msgs/Range`` and ``sensor_msgs/JointState``; publishes joint velocities as
``std_msgs/Float64MultiArray`` in the order of the ``joint_names`` parameter, and a JSON status
(``std_msgs/String``) with the servo's stage, errors, status, the safety layer's reasons and the
cycle latency. Services ``~/start_pick``, ``~/stop`` and ``~/reset`` (``std_srvs/Trigger``).

Each image runs one cycle of the pick loop (``fruitservo.loop.PickLoop``: perception, ``Servo.step``
and the safety layer) on the node's clock, with the joint state and range that arrived since the
last. Header stamps must be on that clock (ROS time; ``use_sim_time`` with a simulator): the safety
layer refuses stamps from the future, repeated or out of order, and stops the arm on a stale input.
A watchdog timer at the control period runs the loop without an image when the images stop, so
the safety layer brakes and a velocity controller never keeps an old command.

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
from rclpy.clock import Clock, ClockType
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.node import Node
from rclpy.signals import SignalHandlerOptions
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState, Range
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from fruitservo.backends.protocols import CameraFrame, JointReading, RangeReading
from fruitservo.backends.ros_messages import (
    MessageRefused, camera_from_info, compressed_to_rgb, image_to_rgb, joint_positions, range_m, stamp_s,
)
from fruitservo.backends.safety import SafetyLayer
from fruitservo.config import FruitservoConfig, from_dict, load_config
from fruitservo.control.servo import Servo
from fruitservo.loop import Inputs, PickLoop
from fruitservo.perception.factory import make_perception
from fruitservo.robot import DEFAULT_ARM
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
    """The pick loop (``fruitservo.loop.PickLoop``) between ROS topics: the same servo and safety layer as
    the simulator's."""

    def __init__(self, cfg: FruitservoConfig | None = None, context: rclpy.context.Context | None = None) -> None:
        super().__init__("fruitservo", context=context)
        p = {
            "config_file": "", "arm": DEFAULT_ARM, "image_topic": "/camera/image_raw", "compressed": False,
            "camera_info_topic": "/camera/camera_info", "range_topic": "/laser/range",
            "joint_state_topic": "/joint_states", "command_topic": "/velocity_controller/commands",
            "joint_names": [""], "autostart": False, "image_reliable": False,
        }
        for name, default in p.items():
            self.declare_parameter(name, default)
        get = lambda name: self.get_parameter(name).value  # noqa: E731
        self.cfg = with_safety_parameters(self, cfg or load_config(get("config_file") or None))
        self.arm = load_arm(get("arm"))
        names = [n for n in get("joint_names") if n]
        self.joint_names = tuple(names) if names else self.arm.joint_names
        # One safety layer for the node's life: only ~/reset clears its latches, new intrinsics keep it.
        self.loop = PickLoop(Servo(self.arm, self.cfg), SafetyLayer(self.arm, self.cfg), make_perception(self.cfg),
                             active=bool(get("autostart")))
        self._joints: JointReading | None = None  # the newest reading not yet given to a cycle
        self._range: RangeReading | None = None
        self._q_known = False
        self._last_cycle_s = -math.inf  # the node clock's time when the last cycle sent its command
        self._intrinsics_seen = (self.cfg.camera, 0)  # last CameraInfo intrinsics and how often in a row
        self.refusals: Counter[str] = Counter()
        self.last_refusal = ""
        self.latencies_ms: list[float] = []

        image_type = CompressedImage if get("compressed") else Image
        topic = get("image_topic") + ("/compressed" if get("compressed") and not get("image_topic").endswith("compressed") else "")
        # Sensor-data QoS (best effort) matches any camera driver; a reliable one loses no frame of a driver
        # that publishes reliably (image_transport's default), at the price of retransmission delays.
        image_qos = QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE) if get("image_reliable") \
            else qos_profile_sensor_data
        # The executor runs the callbacks that are ready together in the order their subscriptions were made:
        # the image's comes last, so that a cycle runs on the joint state and range that arrived with its image.
        self.create_subscription(CameraInfo, get("camera_info_topic"), self._on_camera_info, qos_profile_sensor_data)
        self.create_subscription(Range, get("range_topic"), self._on_range, qos_profile_sensor_data)
        self.create_subscription(JointState, get("joint_state_topic"), self._on_joints, qos_profile_sensor_data)
        self.create_subscription(image_type, topic, self._on_image, image_qos)
        self._cmd_pub = self.create_publisher(Float64MultiArray, get("command_topic"), 10)
        self._status_pub = self.create_publisher(String, "~/status", 10)
        self.create_service(Trigger, "~/start_pick", self._srv_start)
        self.create_service(Trigger, "~/stop", self._srv_stop)
        self.create_service(Trigger, "~/reset", self._srv_reset)
        # The watchdog's timer runs on the steady clock (a timer on simulated time waits for /clock).
        self.create_timer(self.cfg.control.period_s, self._watchdog, clock=Clock(clock_type=ClockType.STEADY_TIME))
        self.get_logger().info(f"fruitservo ready: {self.arm.name}, method {self.cfg.control.method}, "
                               f"commands on {get('command_topic')} for {list(self.joint_names)}")

    @property
    def safety(self) -> SafetyLayer:
        """The arm's safety layer."""
        assert self.loop.safety is not None
        return self.loop.safety

    def now_s(self) -> float:
        """The loop's clock: ROS time (the wall clock, or /clock with ``use_sim_time``), s; header stamps are on it."""
        return self.get_clock().now().nanoseconds * 1e-9

    def refuse(self, source: str, reason: str) -> None:
        """A message that could not be used: counted, reported in the status, logged now and then."""
        self.refusals[source] += 1
        self.last_refusal = f"{source}: {reason}"
        if self.refusals[source] in (1, 10, 100) or self.refusals[source] % 1000 == 0:
            self.get_logger().warning(f"refused ({self.refusals[source]} so far): {self.last_refusal}")
        self._publish_status({"active": self.loop.active, "refused": self.last_refusal, "refusals": dict(self.refusals)})

    def internal_error(self, source: str, exc: BaseException) -> None:
        """An error of our own inside a callback: stop the pick (latched until reset), keep the node alive."""
        self.loop.stop(f"internal error in {source}: {type(exc).__name__}: {exc}")
        self.get_logger().error(f"{source}: {''.join(traceback.format_exception(exc))}")
        self._publish_status({"active": False, "error": f"{source}: {type(exc).__name__}: {exc}"})

    def brake_to_rest(self, why: str) -> None:
        """Latch a stop and publish decelerating commands at the control period until the arm is at rest,
        then a zero command: what the node leaves on the controller's topic when it exits. The first is
        stamped now (the servo brakes over the time since its last command, however short: stamped a
        period ahead, it braked one period's worth a millisecond after that command), and the loop's clock
        is then advanced by the period slept (the node's own clock may be simulated and stopped)."""
        self.loop.stop(why)
        now, period = self.now_s(), self.cfg.control.period_s
        for _ in range(1000):
            if not self.safety.output.any():
                break
            self._publish(self.loop.cycle(Inputs(now)).command_rad_s)
            time.sleep(period)
            now += period
        self._publish(np.zeros(self.arm.n_joints))

    # --- inputs -----------------------------------------------------------------------------------
    @guarded
    def _on_camera_info(self, msg: CameraInfo) -> None:
        camera = camera_from_info(msg, self.cfg.camera)
        if camera == self.cfg.camera:
            self._intrinsics_seen = (camera, 0)
            return
        if self.loop.active or self.safety.output.any():
            raise MessageRefused("new intrinsics are taken only while idle and at rest")
        seen, count = self._intrinsics_seen
        count = count + 1 if seen == camera else 1
        self._intrinsics_seen = (camera, count)
        if count < INTRINSICS_CONFIRMATIONS:
            return  # one garbled message must not replace the intrinsics: wait for the same ones again
        self.cfg = dataclasses.replace(self.cfg, camera=camera)
        self.loop.servo, self.loop.perception = Servo(self.arm, self.cfg), make_perception(self.cfg)
        self.get_logger().info(f"intrinsics from CameraInfo: f {camera.f_px:.2f} px, principal point "
                               f"({camera.u0_px:.1f}, {camera.v0_px:.1f}), {camera.width_px} x {camera.height_px}")

    @guarded
    def _on_range(self, msg: Range) -> None:
        self._range = RangeReading(range_m(msg), stamp_s(msg.header))

    @guarded
    def _on_joints(self, msg: JointState) -> None:
        lim = self.arm.limits
        q = joint_positions(msg, self.joint_names, lim.q_min_rad, lim.q_max_rad, JOINT_LIMIT_TOLERANCE_RAD)
        self._joints = JointReading(q, stamp_s(msg.header))
        self._q_known = True

    @guarded
    def _on_image(self, msg: Image | CompressedImage) -> None:
        received = time.monotonic()
        t = stamp_s(msg.header)
        decode = compressed_to_rgb if isinstance(msg, CompressedImage) else image_to_rgb
        self._cycle(CameraFrame(decode(msg, self.cfg.camera), t), received)

    # --- the cycle --------------------------------------------------------------------------------
    def _cycle(self, frame: CameraFrame | None, received_mono_s: float) -> None:
        """One pass of the pick loop on what arrived since the last one."""
        if not self._q_known:
            self._publish(np.zeros(self.arm.n_joints))
            self._publish_status({"active": self.loop.active, "waiting": "no joint state received yet"})
            return
        inputs = Inputs(self.now_s(), self._joints, frame, self._range)
        self._joints = self._range = None
        cycle = self.loop.cycle(inputs, clock=self.now_s)
        self._publish(cycle.command_rad_s)
        # The watchdog counts from when the command went out: after a long cycle (a pick's first runs its reach
        # decision, up to a second on a slow machine) the images that queued meanwhile come next, not a cycle
        # without an image, whose servo would find the fruit unseen since before the decision and call it lost.
        self._last_cycle_s = self.now_s()
        latency_ms = (time.monotonic() - received_mono_s) * 1e3
        self.latencies_ms.append(latency_ms)
        status = {"active": self.loop.active, "image_stamp_s": None if frame is None else frame.stamp_s,
                  "latency_ms": latency_ms, "safety": [str(r) for r in cycle.safety.reasons],
                  "safety_detail": cycle.safety.detail, "command": [float(x) for x in cycle.command_rad_s],
                  "dropped": list(cycle.dropped), "refusals": dict(self.refusals)}
        t = cycle.telemetry
        if t is not None:
            status |= {"status": str(t.status), "detail": t.detail, "stage": str(t.stage or ""),
                       "du_px": t.du_px, "dv_px": t.dv_px, "e_px": t.e_px, "z_m": t.z_m}
        self._publish_status(status)

    @guarded
    def _watchdog(self) -> None:
        """No cycle for a while (images stopped): run the loop without an image, so the safety layer brakes
        and the controller never runs on an old command."""
        if self.now_s() - self._last_cycle_s > self.cfg.safety.max_input_age_s:
            self._cycle(None, time.monotonic())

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
        why = self.loop.start()
        response.success, response.message = not why, why or "pick started"
        return response

    @guarded_service
    def _srv_stop(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        self.loop.stop("stop service")
        response.success, response.message = True, "stopping: decelerating to rest, latched until reset"
        return response

    @guarded_service
    def _srv_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        why = self.loop.reset()
        response.success, response.message = not why, why or "reset: idle, safety latches cleared"
        return response


def with_safety_parameters(node: Node, cfg: FruitservoConfig) -> FruitservoConfig:
    """``cfg`` with the node's ``safety.*`` parameters (declared with the config's values as defaults),
    validated like the config file: a bad value raises ``ConfigError`` naming the key."""
    values = {}
    for f in dataclasses.fields(cfg.safety):
        default = getattr(cfg.safety, f.name)
        value = node.declare_parameter(f"safety.{f.name}", list(default) if isinstance(default, tuple) else default).value
        values[f.name] = list(value) if isinstance(value, (list, tuple)) else value
    return from_dict({"safety": values}, cfg)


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
