"""The ROS 2 node under malformed and garbage messages: it refuses them with a reason, never dies, and
keeps commanding rest or the pick inside the limits; killed mid-move it leaves a zero command."""

from __future__ import annotations

import dataclasses
import json
import math
import os
import signal
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy", reason="the ROS 2 suite runs in the .venv-ros environment (scripts/test)")

from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.qos import QoSProfile, ReliabilityPolicy, qos_profile_sensor_data  # noqa: E402
from sensor_msgs.msg import CameraInfo, CompressedImage, Image, JointState, Range  # noqa: E402
from std_msgs.msg import Float64MultiArray, String  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from fruitservo.backends.ros2 import FruitservoNode  # noqa: E402
from fruitservo.config import FruitservoConfig  # noqa: E402
from fruitservo.sim.scenarios import sim_scenario  # noqa: E402

CFG = FruitservoConfig()
DOMAIN = str(100 + os.getpid() % 50)


def _stamp(msg, t: float):
    msg.header.stamp.sec = int(t)
    msg.header.stamp.nanosec = int(round((t - int(t)) * 1e9)) % 1_000_000_000
    return msg


def good_messages(frame, joint_names, t: float) -> dict:
    """The sensor messages of one simulated frame."""
    cam = CFG.camera
    js = _stamp(JointState(name=list(joint_names), position=[float(x) for x in frame.q_rad]), t)
    rng = _stamp(Range(min_range=0.005, max_range=1.0,
                       range=math.inf if frame.laser_range_m is None else frame.laser_range_m), t)
    img = _stamp(Image(height=cam.height_px, width=cam.width_px, encoding="rgb8", step=cam.width_px * 3,
                       data=frame.image.tobytes()), t)
    return {"joints": js, "range": rng, "image": img}


def with_sensor_noise(frame, rng):
    """The frame with one level of noise on one pixel, as a real camera's frames have (the rendered view is the same
    image again wherever the arm has not moved by a pixel's worth)."""
    image = frame.image.copy()
    image.flat[rng.integers(image.size)] ^= 1
    return dataclasses.replace(frame, image=image)


def malformed_messages(joint_names) -> list[tuple[str, object]]:
    """The messages that made the node exit (17 of 40 in an audit), and their neighbours."""
    n = len(joint_names)
    cam = CFG.camera
    out: list[tuple[str, object]] = [
        ("joints", JointState(name=list(joint_names), position=[0.1] * (n - 2))),          # positions shorter than names
        ("joints", JointState(name=list(joint_names), position=[0.1] * (n + 3))),
        ("joints", JointState(name=list(joint_names)[:3], position=[0.1] * 3)),            # joints missing
        ("joints", JointState(name=[joint_names[0]] * n, position=[0.1] * n)),             # a joint named twice
        ("joints", JointState(name=list(joint_names), position=[math.nan] * n)),
        ("joints", JointState(name=list(joint_names), position=[math.inf] * n)),
        ("joints", JointState()),
    ]
    for encoding in ("16UC1", "yuv422", "", "rgb16", "32FC1", "bayer_rggb8"):
        out.append(("image", Image(height=cam.height_px, width=cam.width_px, encoding=encoding, step=cam.width_px * 3,
                                   data=bytes(cam.width_px * cam.height_px * 3))))
    for w, h, step, size in ((cam.width_px, cam.height_px, cam.width_px * 3, 100),          # data short of step x height
                             (cam.width_px, cam.height_px, cam.width_px * 3, cam.width_px * cam.height_px * 3 + 7),
                             (cam.width_px, cam.height_px, 5, cam.height_px * 5),            # step shorter than a row
                             (0, 0, 0, 0), (1, 1, 3, 3), (2, 2, 6, 12),                      # 0 x 0, 1 x 1, tiny
                             (cam.width_px * 2, cam.height_px, cam.width_px * 6, cam.width_px * cam.height_px * 6)):
        out.append(("image", Image(height=h, width=w, encoding="rgb8", step=step, data=bytes(size))))
    out += [("compressed", CompressedImage(format="jpeg", data=b"")),
            ("compressed", CompressedImage(format="jpeg", data=b"\xff\xd8\xff\xe0" + bytes(50))),
            ("compressed", CompressedImage(format="png", data=os.urandom(500)))]
    for fx, cx, cy, w, h in ((math.inf, 319.5, 239.5, 640, 480), (437.0, 319.5, 239.5, 0, 0),
                             (437.0, math.nan, 239.5, 640, 480), (437.0, 900.0, 239.5, 640, 480),
                             (-437.0, 319.5, 239.5, 640, 480), (437.0, 319.5, 239.5, 640, 0), (0.0, 0.0, 0.0, 0, 0)):
        out.append(("info", CameraInfo(width=w, height=h, k=[fx, 0.0, cx, 0.0, fx, cy, 0.0, 0.0, 1.0])))
    out += [("range", Range(min_range=math.nan, max_range=1.0, range=0.3)),
            ("range", Range(min_range=1.0, max_range=0.1, range=0.3)),
            ("range", Range(min_range=0.005, max_range=math.inf, range=0.3)),
            ("range", Range(min_range=0.005, max_range=1.0, range=math.nan)),
            ("range", Range(min_range=-1.0, max_range=1.0, range=-0.5))]
    return out


def frame_messages(sim, joint_names, t0: float):
    """The stamp and good messages of each next simulated frame, stamped one control period apart."""
    t = t0
    while True:
        t += CFG.control.period_s
        yield t, good_messages(sim.sense(), joint_names, t)


class Garbage:
    """Seeded messages with garbage in every field, of the types the node subscribes to."""

    FLOATS = (math.nan, math.inf, -math.inf, 0.0, -0.0, 1e308, -1e308, 5e-324, -1.0, 1e9)

    def __init__(self, seed: int, joint_names) -> None:
        self.rng = np.random.default_rng(seed)
        self.joint_names = list(joint_names)

    def _float(self) -> float:
        return float(self.FLOATS[self.rng.integers(len(self.FLOATS))]) if self.rng.random() < 0.5 else float(self.rng.normal(0, 100))

    def _uint(self, hi: int = 5000) -> int:
        return int(self.rng.integers(0, hi))

    def _text(self) -> str:
        return "".join(chr(int(c)) for c in self.rng.integers(32, 127, self._uint(12)))

    def _stamp(self, msg):
        msg.header.stamp.sec = int(self.rng.integers(-2**31, 2**31 - 1))
        msg.header.stamp.nanosec = int(self.rng.integers(0, 2**32 - 1))
        msg.header.frame_id = self._text()
        return msg

    def message(self) -> tuple[str, object]:
        kind = ("joints", "image", "compressed", "info", "range")[self.rng.integers(5)]
        if kind == "joints":
            names = [self.joint_names[i] if self.rng.random() < 0.7 else self._text()
                     for i in self.rng.integers(0, len(self.joint_names), self._uint(9))]
            return kind, self._stamp(JointState(name=names, position=[self._float() for _ in range(self._uint(9))],
                                                velocity=[self._float() for _ in range(self._uint(3))]))
        if kind == "image":
            w, h = (640, 480) if self.rng.random() < 0.3 else (self._uint(700), self._uint(500))
            channels = int(self.rng.integers(1, 5))
            step = w * channels + (self._uint(8) if self.rng.random() < 0.5 else -self._uint(8))
            size = max(0, step * h) if self.rng.random() < 0.5 else self._uint(20000)
            encoding = ("rgb8", "bgr8", "mono8", "rgba8", "bgra8", "16UC1", "")[self.rng.integers(7)]
            return kind, self._stamp(Image(width=w, height=h, step=max(step, 0), encoding=encoding,
                                           data=self.rng.integers(0, 256, min(size, 1_000_000), dtype=np.uint8).tobytes()))
        if kind == "compressed":
            return kind, self._stamp(CompressedImage(format=self._text(),
                                                     data=self.rng.integers(0, 256, self._uint(3000), dtype=np.uint8).tobytes()))
        if kind == "info":
            return kind, self._stamp(CameraInfo(width=self._uint(), height=self._uint(), k=[self._float() for _ in range(9)]))
        return kind, self._stamp(Range(min_range=self._float(), max_range=self._float(), range=self._float(),
                                       field_of_view=self._float()))


@pytest.fixture(scope="module")
def ros_context():
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=int(DOMAIN))
    yield context
    rclpy.shutdown(context=context)


class InProcessNode:
    """The real node, its callbacks called directly, on a clock the test sets (``t``, s: the simulated
    time, on which the messages are stamped); every command it publishes is recorded."""

    def __init__(self, context) -> None:
        self.node = FruitservoNode(cfg=CFG, context=context)
        self.t = 0.0
        self.node.now_s = lambda: self.t
        self.commands: list[np.ndarray] = []
        self.errors: list[str] = []
        publish = self.node._cmd_pub.publish
        self.node._cmd_pub.publish = lambda msg: (self.commands.append(np.array(msg.data)), publish(msg))[1]
        internal = self.node.internal_error
        self.node.internal_error = lambda source, exc: (self.errors.append(f"{source}: {exc!r}"), internal(source, exc))[1]

    def feed(self, kind: str, msg) -> None:
        callback = {"joints": self.node._on_joints, "image": self.node._on_image, "compressed": self.node._on_image,
                    "info": self.node._on_camera_info, "range": self.node._on_range}[kind]
        callback(msg)

    def start(self) -> bool:
        return self.node._srv_start(Trigger.Request(), Trigger.Response()).success

    def close(self) -> None:
        self.node.destroy_node()


def _check_commands(commands: list[np.ndarray], qd_max: np.ndarray) -> None:
    step = CFG.limits.joint_accel_rad_s2 * CFG.control.period_s
    previous = np.zeros(len(qd_max))
    for qd in commands:
        assert qd.shape == qd_max.shape and np.all(np.isfinite(qd))
        assert np.all(np.abs(qd) <= qd_max + 1e-9)
        assert np.max(np.abs(qd - previous)) <= step + 1e-9
        previous = qd


def test_malformed_and_garbage_messages_idle_and_moving(ros_context, jaka):
    node = InProcessNode(ros_context)
    malformed = malformed_messages(jaka.joint_names)
    garbage = Garbage(11, jaka.joint_names)
    scenario = sim_scenario("paper-nonsingular", jaka, CFG, seed=0)
    fed = 0
    with scenario.make_sim(jaka, CFG) as sim:
        for kind, msg in malformed:      # idle, before any valid message
            node.feed(kind, msg)
            fed += 1
        for _ in range(300):
            node.feed(*garbage.message())
            fed += 1
        t = node.t = 1000.0
        for _ in range(3):
            frame = sim.sense()
            t = node.t = t + CFG.control.period_s
            for kind, msg in good_messages(frame, jaka.joint_names, t).items():
                node.feed(kind, msg)
        assert node.start()
        moving = False
        for cycle in range(60):          # moving: a pick with garbage and malformed messages between frames
            frame = sim.sense()
            t = node.t = t + CFG.control.period_s
            for kind, msg in good_messages(frame, jaka.joint_names, t).items():
                node.feed(kind, msg)
            sim.apply(node.commands[-1])
            moving = moving or bool(np.any(node.commands[-1]))
            for _ in range(12):
                node.feed(*garbage.message())
                fed += 1
            kind, msg = malformed[cycle % len(malformed)]
            node.feed(kind, msg)
            fed += 1
    assert fed >= 1000
    assert node.errors == []  # every bad message was refused with a reason, none reached an internal error
    assert moving and node.node.loop.servo.status.value in ("running", "reached")
    assert sum(node.node.refusals.values()) >= 900 and node.node.last_refusal
    _check_commands(node.commands, jaka.limits.qd_max_rad_s)
    print(f"\n{fed} bad messages ({len(malformed)} malformed kinds, the rest seeded garbage), idle and moving: "
          f"{sum(node.node.refusals.values())} refused with a reason {dict(node.node.refusals)}, 0 internal errors; "
          f"{len(node.commands)} commands, all finite and inside the limits, peak {np.max(np.abs(node.commands)):.3f} rad/s")
    node.close()


def test_stop_then_start_does_not_move_and_camera_info_while_braking_changes_nothing(ros_context, jaka):
    node = InProcessNode(ros_context)
    scenario = sim_scenario("paper-nonsingular", jaka, CFG, seed=0)
    with scenario.make_sim(jaka, CFG) as sim:
        stream = frame_messages(sim, jaka.joint_names, 2000.0)

        def cycle():
            node.t, messages = next(stream)
            for kind, msg in messages.items():
                node.feed(kind, msg)
            sim.apply(node.commands[-1])

        cycle()
        assert node.start()
        for _ in range(15):
            cycle()
        assert np.any(node.commands[-1])
        assert node.node._srv_stop(Trigger.Request(), Trigger.Response()).success
        other = CameraInfo(width=640, height=480, k=[500.0, 0.0, 320.0, 0.0, 500.0, 240.0, 0.0, 0.0, 1.0])
        node.feed("info", other)  # while braking: refused, nothing rebuilt
        for _ in range(30):
            cycle()
        assert not np.any(node.commands[-1])
        assert not node.start()  # latched: a start does not move the arm
        for _ in range(10):
            cycle()
            assert not np.any(node.commands[-1])
        assert node.node.cfg.camera == CFG.camera
        assert node.node._srv_reset(Trigger.Request(), Trigger.Response()).success and node.start()
    _check_commands(node.commands, jaka.limits.qd_max_rad_s)
    node.close()


def test_after_a_long_first_cycle_the_node_brakes_for_its_old_readings_then_picks(ros_context, jaka):
    """A pick's first cycle with the fruit in view takes the reach decision (up to a second on a slow machine).
    Its command goes out on readings that old, so the safety layer brakes it; the executor then runs the overdue
    watchdog timer before the images that queued meanwhile, and the watchdog must count from when that command
    went out (counted from the cycle's start, it ran a cycle without an image, whose servo found the fruit unseen
    for longer than ``limits.lost_timeout_s`` and ended the pick as lost). The queued images show the arm at rest
    (a noise-free render, the same image again): no frozen camera, since the arm has not moved."""
    node = InProcessNode(ros_context)
    period, slow_s = CFG.control.period_s, 2.0 * CFG.limits.lost_timeout_s
    scenario = sim_scenario("paper-nonsingular", jaka, CFG, seed=0)
    with scenario.make_sim(jaka, CFG) as sim:
        def frame():
            node.t += period
            for kind, msg in good_messages(sim.sense(), jaka.joint_names, node.t).items():
                node.feed(kind, msg)
            sim.apply(node.commands[-1])

        node.t = 3000.0
        frame()
        assert node.start()
        cycle = node.node.loop.cycle

        def slow_cycle(*args, **kwargs):  # the reach decision takes slow_s on the node's clock
            node.t += slow_s
            node.node.loop.cycle = cycle
            return cycle(*args, **kwargs)

        node.node.loop.cycle = slow_cycle
        frame()
        sent = len(node.commands)
        assert not np.any(node.commands[-1]), "a command went out on readings older than safety.max_input_age_s"
        node.node._watchdog()
        assert len(node.commands) == sent, "the watchdog ran a cycle right after the long one"
        for _ in range(15):
            frame()
        assert node.node.loop.servo.status.value == "running" and not node.node.loop.safety.latched
        assert np.any(node.commands[-1])
    node.close()


@pytest.fixture
def bench_context(node_process):
    context = rclpy.Context()
    rclpy.init(context=context)
    yield node_process, context
    rclpy.shutdown(context=context)


@pytest.mark.parametrize("signum", [signal.SIGTERM, signal.SIGINT], ids=["SIGTERM", "SIGINT"])
def test_killed_mid_move_the_node_brakes_and_leaves_a_zero_command(bench_context, jaka, signum):
    proc, context = bench_context
    bench = rclpy.create_node("hostile_bench", context=context)
    pubs = {"joints": bench.create_publisher(JointState, "/joint_states", qos_profile_sensor_data),
            "range": bench.create_publisher(Range, "/laser/range", qos_profile_sensor_data),
            "image": bench.create_publisher(Image, "/camera/image_raw", QoSProfile(depth=2, reliability=ReliabilityPolicy.RELIABLE)),
            "info": bench.create_publisher(CameraInfo, "/camera/camera_info", qos_profile_sensor_data)}
    commands, statuses = [], []
    received = []  # when each command arrived, monotonic s
    bench.create_subscription(Float64MultiArray, "/velocity_controller/commands",
                              lambda m: (commands.append(np.array(m.data)), received.append(time.monotonic())), 50)
    bench.create_subscription(String, "/fruitservo/status", lambda m: statuses.append(json.loads(m.data)), 50)
    start = bench.create_client(Trigger, "/fruitservo/start_pick")
    executor = SingleThreadedExecutor(context=context)
    executor.add_node(bench)
    assert start.wait_for_service(timeout_sec=30)

    def spin(seconds: float) -> None:
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.002)

    scenario = sim_scenario("paper-nonsingular", jaka, CFG, seed=0)
    with scenario.make_sim(jaka, CFG) as sim:
        applied, noise = [time.monotonic()], np.random.default_rng(0)

        def publish_frame():  # stamped on the node's clock: the wall clock
            # The arm runs the newest command for every control period that has passed, as a velocity controller
            # does: on a loaded machine a frame can take several.
            periods = min(25, max(1, round((time.monotonic() - applied[0]) / CFG.control.period_s)))
            applied[0] = time.monotonic()
            for _ in range(periods if commands else 0):
                sim.apply(commands[-1])
            msgs = good_messages(with_sensor_noise(sim.sense(), noise), jaka.joint_names,
                                 bench.get_clock().now().nanoseconds * 1e-9)
            pubs["joints"].publish(msgs["joints"])
            pubs["range"].publish(msgs["range"])
            spin(0.005)
            pubs["image"].publish(msgs["image"])
            spin(0.06)

        for _ in range(3):
            publish_frame()
        future = start.call_async(Trigger.Request())
        executor.spin_until_future_complete(future, timeout_sec=10)
        assert future.result().success
        for cycle in range(40):
            publish_frame()
            for kind, msg in malformed_messages(jaka.joint_names)[cycle % 7::7][:2]:  # malformed, over DDS
                if kind in pubs:
                    pubs[kind].publish(msg)
            if commands and np.max(np.abs(commands[-1])) > 0.05 and cycle > 10:
                break
        assert proc.poll() is None, "the node died on a malformed message"
        moving = commands[-1].copy()
        assert np.max(np.abs(moving)) > 0.05, [{k: s.get(k) for k in ("status", "detail", "safety", "safety_detail",
                                                                      "dropped", "waiting")} for s in statuses[-4:]]
        n_before = len(commands)
        proc.send_signal(signum)
        proc.wait(timeout=20)
        spin(1.0)
    after = commands[n_before:]
    assert after and not np.any(after[-1]), "the last command on the topic is not zero"
    # Braked inside the acceleration limit over the time between commands (the node steps over its
    # measured interval: up to two periods), with 10 ms for the delivery's jitter.
    accel, period = CFG.limits.joint_accel_rad_s2, CFG.control.period_s
    previous, t_previous = moving, received[n_before - 1]
    for qd, t in zip(after, received[n_before:]):
        allowed = accel * min(max(t - t_previous + 0.01, period), 2.0 * period)
        assert np.max(np.abs(qd - previous)) <= allowed + 1e-9
        previous, t_previous = qd, t
    assert any(s.get("refused") for s in statuses)
    print(f"\n{signal.Signals(signum).name} at {np.max(np.abs(moving)):.3f} rad/s: {len(after)} braking commands, last {after[-1].tolist()}")
    executor.remove_node(bench)
    bench.destroy_node()
