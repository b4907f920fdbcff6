"""A pick on your own arm, camera and laser through fruitservo's pick loop, in plain Python.

The loop is the one every simulator and the ROS 2 node use (``fruitservo.loop``): each control
period it reads the arm's joint state, the camera and the laser, runs perception, ``Servo.step``
and the safety layer, and commands the arm. Devices are anything with the methods of
``fruitservo.backends.protocols`` (``Camera``, ``RangeSensor``, ``ArmInterface``, ``Clock``).

Try it on the simulator's devices (no hardware needed)::

    python examples/hardware_loop.py --sim

On hardware: an OpenCV camera (device index or stream URL, with its calibration from
``fruitservo calibrate camera``), the RS485 Modbus laser, and your arm's driver: a class with
``joint_state() -> JointReading | None`` (angles in rad, stamped with ``time.monotonic()``) and
``command(qd_rad_s)`` (joint velocities in rad/s), named as ``module:Class``::

    python examples/hardware_loop.py --camera 0 --calibration camera.yaml \\
        --laser-port /dev/ttyUSB0 --arm-driver my_arm:MyArm --config my.toml

Ctrl-C latches a stop: the loop brakes the arm to rest inside the acceleration limit before exiting.
"""

from __future__ import annotations

import argparse
import importlib
import time

import numpy as np

from fruitservo.backends.safety import SafetyLayer
from fruitservo.config import load_config
from fruitservo.control.servo import Servo
from fruitservo.loop import Cycle, Inputs, PickLoop, run_devices
from fruitservo.perception.factory import make_perception
from fruitservo.robot import DEFAULT_ARM
from fruitservo.robot.arm import load_arm


class MonotonicClock:
    """The loop's clock on hardware: ``time.monotonic``, and a sleep to the next period."""

    def now(self) -> float:
        return time.monotonic()

    def wait_until(self, t_s: float) -> None:
        time.sleep(max(0.0, t_s - time.monotonic()))


def report(cycle: Cycle) -> None:
    """One line per cycle: stage, image error, depth, status and any safety reason."""
    t = cycle.telemetry
    line = "idle" if t is None else f"{t.stage or '-':10s} e {t.e_px:6.1f} px  z {t.z_m * 1e3:6.1f} mm  {t.status}"
    if cycle.safety.reasons:
        line += f"  safety: {cycle.safety.detail}"
    print(line)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--sim", action="store_true", help="the point simulator's devices instead of hardware")
    parser.add_argument("--config", help="TOML configuration (the defaults otherwise)")
    parser.add_argument("--arm", default=DEFAULT_ARM, help="arm model: jaka_zu3, ur5e or a URDF path")
    parser.add_argument("--camera", default="0", help="OpenCV device index or stream URL")
    parser.add_argument("--calibration", help="camera calibration (OpenCV YAML from fruitservo calibrate camera)")
    parser.add_argument("--laser-port", default="/dev/ttyUSB0", help="RS485 port of the Modbus laser")
    parser.add_argument("--arm-driver", help="your ArmInterface class as module:Class")
    args = parser.parse_args()

    cfg, arm = load_config(args.config), load_arm(args.arm)
    servo, safety = Servo(arm, cfg), SafetyLayer(arm, cfg)
    if args.sim:
        from fruitservo.sim.devices import EngineDevices
        from fruitservo.sim.scenarios import paper_nonsingular

        engine = paper_nonsingular(arm, cfg).point_sim(arm, cfg)
        devices = EngineDevices(engine)
        camera, laser, driver, clock = devices.camera, devices.laser, devices.arm, devices.clock
        loop = PickLoop(servo, safety)  # the simulator hands over the fruit's observation itself
    else:
        from fruitservo.backends.camera import OpenCVCamera, load_intrinsics
        from fruitservo.backends.laser import ModbusLaser, ModbusLaserParams

        if not args.arm_driver:
            parser.error("on hardware, --arm-driver module:Class names your arm's driver")
        module, _, name = args.arm_driver.partition(":")
        driver = getattr(importlib.import_module(module), name)()
        source = int(args.camera) if args.camera.isdigit() else args.camera
        camera = OpenCVCamera(source, load_intrinsics(args.calibration) if args.calibration else None)
        laser = ModbusLaser(ModbusLaserParams(port=args.laser_port))
        clock = MonotonicClock()
        loop = PickLoop(servo, safety, make_perception(cfg))
    try:
        cycles = run_devices(loop, camera, laser, driver, clock, cfg.control.period_s, report,
                             send_clock=None if args.sim else clock.now)  # a command is judged when it goes out
    except KeyboardInterrupt:
        loop.stop("Ctrl-C")
        while safety.output.any():  # brake to rest through the same loop, then leave a zero command
            start = clock.now()
            driver.command(loop.cycle(Inputs(start, driver.joint_state())).command_rad_s)
            clock.wait_until(start + cfg.control.period_s)
        driver.command(np.zeros(arm.n_joints))
        print("stopped by Ctrl-C: the arm is at rest")
        return 130
    finally:
        camera.close()
        laser.close()
    print(f"{cycles} cycles: {servo.status} ({safety.latched or 'no safety stop'})")
    return 0 if str(servo.status) == "reached" else 1


if __name__ == "__main__":
    raise SystemExit(main())
