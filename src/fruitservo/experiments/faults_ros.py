"""The fault table through the ROS 2 node: its own callbacks fed messages built from a MuJoCo pick
(joint state, range, raw image, stamped on the simulated clock, which the node is given as its
own), its commands captured from its publisher. Import only where rclpy is installed."""

from __future__ import annotations

import functools
import json
import math

import numpy as np
import rclpy
from sensor_msgs.msg import Image, JointState, Range

from fruitservo.backends.ros2 import FruitservoNode
from fruitservo.backends.safety import SafetyLayer
from fruitservo.config import FruitservoConfig
from fruitservo.control.servo import Servo
from fruitservo.experiments.faults import AFTER_S, FaultyDevices, Trace
from fruitservo.loop import PickLoop
from fruitservo.perception.factory import make_perception


@functools.lru_cache(maxsize=1)
def _context() -> rclpy.context.Context:
    context = rclpy.Context()
    rclpy.init(context=context)
    return context


def _stamp(msg, t: float):  # type: ignore[no-untyped-def]
    sec = math.floor(t)
    msg.header.stamp.sec, msg.header.stamp.nanosec = int(sec), min(int(round((t - sec) * 1e9)), 999_999_999)
    return msg


def drive_node(sim, arm, cfg: FruitservoConfig, servo: Servo, safety: SafetyLayer, fault: str, onset: float) -> Trace:  # type: ignore[no-untyped-def]
    """One fault trial through a fresh in-process node; the trace like ``faults._drive``'s."""
    node = FruitservoNode(cfg=cfg, context=_context())
    try:
        node.loop = PickLoop(servo, safety, make_perception(cfg))
        devices = FaultyDevices(sim, fault, onset, safety)
        commands: list[np.ndarray] = []
        statuses: list[dict] = []
        node._publish = lambda qd: commands.append(np.array(qd, dtype=float))  # type: ignore[method-assign]
        node._publish_status = lambda status: statuses.append(json.loads(json.dumps(status)))  # type: ignore[method-assign]
        node.now_s = lambda: devices.frame.t_s  # type: ignore[method-assign]
        trace, period = Trace(), cfg.control.period_s
        names = list(node.joint_names)
        for k in range(int((onset + AFTER_S) / period)):
            if k:
                devices.sense()
            joints, frame, reading = devices.joint_reading(), devices.camera_frame(), devices.range_reading()
            node._on_joints(_stamp(JointState(name=names, position=[float(x) for x in joints.q_rad]), joints.stamp_s))
            if reading.answered:
                value = math.inf if reading.range_m is None else reading.range_m
                node._on_range(_stamp(Range(min_range=0.005, max_range=1.0, range=value), reading.stamp_s))
            rgb = frame.rgb
            assert rgb is not None  # MuJoCo renders every frame
            n_before = len(commands)
            node._on_image(_stamp(Image(height=rgb.shape[0], width=rgb.shape[1], encoding="rgb8", step=rgb.shape[1] * 3,
                                        data=rgb.tobytes()), frame.stamp_s))
            command = commands[-1] if len(commands) > n_before else np.zeros(arm.n_joints)
            status = statuses[-1] if statuses else {}
            trace.t_s.append(devices.frame.t_s)
            trace.commands.append(command)
            trace.q_rad.append(devices.frame.q_rad)
            trace.camera_m.append(devices.T_world_cam[:3, 3].copy())
            trace.reasons.append(tuple(status.get("safety", ())))
            sim.apply(command)
            if (not node.loop.active or safety.latched) and not np.any(command) and sim.at_rest:
                break
        return trace.finish(sim, servo)
    finally:
        node.destroy_node()
