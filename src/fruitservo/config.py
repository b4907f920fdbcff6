"""Every parameter of the servo as validated frozen dataclasses (the paper's values by default).

One TOML file can override any value: each section of ``FruitservoConfig`` is a TOML table of
the same name (``[control]``, ``[camera]``, ...). A bad value is refused with a
``ConfigError`` that names the key, the value and what is allowed.
"""

from __future__ import annotations

import dataclasses
import math
import tomllib
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, ClassVar

from fruitservo.estimation.steadiness import MIN_PLACES as STEADY_MIN_PLACES

METHODS = ("continuous", "discontinuous", "traditional", "fast")
RADIUS_MODES = ("estimate", "fixed")
LATERAL_FINISHES = ("converge", "paper")
LENGTH_UNITS = {"mm": 1000.0, "m": 1.0}


class ConfigError(ValueError):
    """A configuration value that is out of range, of the wrong type or unknown."""

    def __init__(self, key: str, value: Any, allowed: str) -> None:
        super().__init__(f"config {key} = {_shown(value)} is not allowed: {allowed}")
        self.key, self.value, self.allowed = key, value, allowed


def _shown(value: Any) -> str:
    """A value as the refusal prints it: its repr, cut short (an integer of 5,000 digits has no repr)."""
    if isinstance(value, int) and not isinstance(value, bool) and abs(value) >= 10**30:
        return f"<an integer of {len(format(abs(value), 'x')) * 4} bits>"
    text = repr(value)
    return text if len(text) <= 80 else text[:77] + "..."


@dataclass(frozen=True, slots=True)
class Range:
    """Allowed interval of a numeric parameter (inclusive unless told otherwise)."""

    lo: float = -math.inf
    hi: float = math.inf
    lo_open: bool = False
    hi_open: bool = False

    def contains(self, x: float) -> bool:
        try:
            x = float(x)
        except OverflowError:  # an integer too large for a float is outside every range
            return False
        above = x > self.lo if self.lo_open else x >= self.lo
        below = x < self.hi if self.hi_open else x <= self.hi
        return math.isfinite(x) and above and below

    def describe(self) -> str:
        lo = f"{'(' if self.lo_open else '['}{self.lo:g}"
        hi = f"{self.hi:g}{')' if self.hi_open else ']'}"
        return f"a finite number in {lo}, {hi}"


POSITIVE = Range(0.0, lo_open=True)
NON_NEGATIVE = Range(0.0)
FRACTION = Range(0.0, 1.0, lo_open=True)


def _p(default: Any, rng: Range | None = None, doc: str = "") -> Any:
    """A dataclass field with an allowed range and a one-line description (units included)."""
    return field(default=default, metadata={"range": rng, "doc": doc})


class _Validated:
    """Mixin: checks every field against the type of its default and its range after init."""

    __slots__ = ()
    _section: ClassVar[str]

    def __post_init__(self) -> None:
        for f in dataclasses.fields(self):  # type: ignore[arg-type]
            _check_value(f"{self._section}.{f.name}", getattr(self, f.name), f.default, f.metadata.get("range"))
        self._check_relations()

    def _check_relations(self) -> None:
        """Cross-field rules; sections that have some override this."""


def _check_value(key: str, value: Any, default: Any, rng: Range | None) -> None:
    if isinstance(default, tuple):
        if not isinstance(value, tuple) or len(value) != len(default):
            raise ConfigError(key, value, f"a list of {len(default)} numbers")
        for x in value:
            _check_number(key, x, rng)
    elif isinstance(default, bool):
        if not isinstance(value, bool):
            raise ConfigError(key, value, "true or false")
    elif isinstance(default, int):
        if isinstance(value, bool) or not isinstance(value, int) or (rng is not None and not rng.contains(value)):
            raise ConfigError(key, value, "an integer" + (f", {rng.describe()}" if rng else ""))
    elif isinstance(default, float):
        _check_number(key, value, rng)
    elif isinstance(default, str) and not isinstance(value, str):
        raise ConfigError(key, value, "a string")


def _check_number(key: str, x: Any, rng: Range | None) -> None:
    if isinstance(x, bool) or not isinstance(x, (int, float)):
        raise ConfigError(key, x, rng.describe() if rng else "a number")
    if rng is not None and not rng.contains(x):
        raise ConfigError(key, x, rng.describe())


@dataclass(frozen=True, slots=True, kw_only=True)
class CameraParams(_Validated):
    """Pinhole camera (the paper's 640 x 480 camera). Pixel coordinates follow OpenCV (pixel (i, j) has its centre at
    (j, i)), so the image centre, the default principal point, is ((width - 1) / 2, (height - 1) / 2)."""

    _section: ClassVar[str] = "camera"

    width_px: int = _p(640, Range(16, 16384), "image width, px")
    height_px: int = _p(480, Range(16, 16384), "image height, px")
    f_px: float = _p(437.8666, POSITIVE, "focal length, px (both axes)")
    u0_px: float = _p(319.5, NON_NEGATIVE, "principal point u, px (OpenCV pixel-centre convention)")
    v0_px: float = _p(239.5, NON_NEGATIVE, "principal point v, px")

    def _check_relations(self) -> None:
        if self.u0_px >= self.width_px:
            raise ConfigError("camera.u0_px", self.u0_px, f"inside the image, < width_px = {self.width_px}")
        if self.v0_px >= self.height_px:
            raise ConfigError("camera.v0_px", self.v0_px, f"inside the image, < height_px = {self.height_px}")


@dataclass(frozen=True, slots=True, kw_only=True)
class ControlParams(_Validated):
    """The image-based law (eq. 4, 8, 12) and the stop rule."""

    _section: ClassVar[str] = "control"

    method: str = _p("continuous", None, f"one of {', '.join(METHODS)}")
    period_s: float = _p(0.04, Range(0.001, 1.0), "control period, s")
    kp: tuple[float, float, float] = _p((0.85, 0.82, 0.0), NON_NEGATIVE, "proportional gains on [du, dv, z], 1/s")
    kd: tuple[float, float, float] = _p((0.05, 0.05, 0.0), NON_NEGATIVE, "derivative gains on [du, dv, z], -")
    derivative_tau_s: float = _p(0.08, NON_NEGATIVE, "low-pass time constant of the error derivative, s (0 = raw)")
    approach_gain: float = _p(25.0, POSITIVE, "a of eq. 8, mm/s")
    z_star_m: float = _p(0.060, POSITIVE, "desired fruit depth z_c*, m")
    delta_n_px: float = _p(40.0, POSITIVE, "outer edge of the transition zone, px")
    delta_m_px: float = _p(15.0, POSITIVE, "inner edge of the transition zone, px")
    actuation_delay_cycles: int = _p(1, Range(0, 10), "periods between a command and its motion; depths are predicted this far ahead")
    stop_tolerance_m: float = _p(0.0005, NON_NEGATIVE, "stop when z_c <= z_c* + this, m")
    stall_cycles: int = _p(5, Range(1, 1000), "stop when z_c has not decreased for this many cycles")
    stall_epsilon_m: float = _p(0.0001, NON_NEGATIVE, "a decrease smaller than this counts as none, m")
    stall_window_m: float = _p(0.005, NON_NEGATIVE, "the stall rule applies only this close to z_c*, m")
    lateral_finish: str = _p("converge", None, "converge (the lateral error closes with the depth error and the stop "
                             "rule checks it) or paper (eq. 4's gains, stop on depth alone)")
    finish_gain_max_s: float = _p(8.0, POSITIVE, "largest lateral gain of the converging finish, 1/s")
    lateral_tolerance_m: float = _p(0.0003, POSITIVE, "converge: stop only once the lateral error is under this, m")
    stop_speed_m_s: float = _p(0.03, POSITIVE, "converge: with the depth in its band, stop only with the camera "
                               "slower than this (waited for 10 cycles at most), m/s: the arm brakes after the stop, "
                               "one period late and inside its limits, and carries the camera on")
    settle_cycles: int = _p(2, Range(1, 100), "the depth must be within stop_tolerance_m this many cycles in a row "
                            "(one noisy laser reading must not end the approach)")
    steady_wait_s: float = _p(1.5, NON_NEGATIVE, "a fruit that moves (more than steady_motion_m over steady_window_s) is "
                              "waited for where the whole fruit still fits the image, this long at most: nearer, it "
                              "overfills the image and its place is dead-reckoned as if it stood still, s (0 = no wait, "
                              "the paper)")
    steady_window_s: float = _p(0.6, Range(0.05, 10.0), "the fruit's places seen over this long tell whether it moves, s")
    steady_motion_m: float = _p(0.0015, POSITIVE, "a fruit that moved less than this over steady_window_s (across the "
                                "line of sight, its places smoothed by a quadratic in time) holds still, m")
    stop_sigmas: float = _p(1.0, NON_NEGATIVE, "the stop band about z_c* is at least this many standard deviations of "
                            "the filtered laser depth wide (a band under the sensor's own noise is met only by chance, "
                            "and the approach hunts for it), -")

    def _check_relations(self) -> None:
        if self.method not in METHODS:
            raise ConfigError("control.method", self.method, f"one of {', '.join(METHODS)}")
        if self.delta_m_px >= self.delta_n_px:
            raise ConfigError("control.delta_m_px", self.delta_m_px, f"smaller than delta_n_px = {self.delta_n_px}")
        if self.lateral_finish not in LATERAL_FINISHES:
            raise ConfigError("control.lateral_finish", self.lateral_finish, " or ".join(LATERAL_FINISHES))
        if self.steady_wait_s > 0.0 and self.steady_window_s < (STEADY_MIN_PLACES - 1) * self.period_s:
            raise ConfigError("control.steady_window_s", self.steady_window_s,
                              f"at least {STEADY_MIN_PLACES - 1} periods, {(STEADY_MIN_PLACES - 1) * self.period_s:g} s "
                              f"(the fruit's motion is fitted through {STEADY_MIN_PLACES} places or more), with "
                              "steady_wait_s > 0")
        if self.finish_gain_max_s * self.period_s > 0.5:
            raise ConfigError("control.finish_gain_max_s", self.finish_gain_max_s,
                              f"at most 0.5 / period_s = {0.5 / self.period_s:g} 1/s (with one period of delay a "
                              "larger discrete gain rings)")


@dataclass(frozen=True, slots=True, kw_only=True)
class DepthParams(_Validated):
    """Radius depth (eq. 7) and the laser Kalman filter."""

    _section: ClassVar[str] = "depth"

    fruit_radius_m: float = _p(0.047, POSITIVE, "mean fruit radius r_a, m (the prior when the radius is estimated)")
    radius_mode: str = _p("estimate", None, "estimate (fuse image radius and laser, then use R-hat) or fixed (the paper: r_a)")
    radius_prior_sigma_m: float = _p(0.006, POSITIVE, "spread of fruit radii around r_a, m (the estimate's prior)")
    radius_sigma_px: float = _p(1.0, POSITIVE, "noise of the fitted image radius, px (weights the radius measurements)")
    radius_gate_sigmas: float = _p(4.0, POSITIVE, "a radius measurement this many sigmas from the estimate is refused")
    radius_min_quality: float = _p(0.35, Range(0.0, 1.0), "fits of lower quality (hidden or cut outline) measure no radius")
    radius_hold_s: float = _p(1.5, NON_NEGATIVE, "estimate: until the radius is measured, the approach waits this long "
                              "at most where the whole fruit still fits the image (fast: so does the approach of a fruit "
                              "off the laser's reach, e > delta_n, where it still fits with its offset), s")
    laser_offset_m: tuple[float, float] = _p((0.020, 0.0), Range(-0.2, 0.2), "laser axis (x, y) in the camera frame, m")
    laser_min_m: float = _p(0.005, NON_NEGATIVE, "shortest valid laser range, m")
    laser_max_m: float = _p(1.0, POSITIVE, "longest valid laser range, m")
    laser_sigma_m: float = _p(0.001, POSITIVE, "laser noise standard deviation, m")
    process_sigma_m_s: float = _p(0.005, NON_NEGATIVE, "fruit motion along z_c per sqrt(s), m/sqrt(s)")
    gate_sigmas: float = _p(5.0, POSITIVE, "innovation gate in standard deviations")
    laser_timeout_s: float = _p(0.4, POSITIVE, "approach stage without a laser estimate this long is a sensor fault, s")

    def _check_relations(self) -> None:
        if self.laser_min_m >= self.laser_max_m:
            raise ConfigError("depth.laser_min_m", self.laser_min_m, f"smaller than laser_max_m = {self.laser_max_m}")
        if self.radius_mode not in RADIUS_MODES:
            raise ConfigError("depth.radius_mode", self.radius_mode, " or ".join(RADIUS_MODES))

    @property
    def plausible_radii_m(self) -> tuple[float, float, float]:
        """The fruit's radius as the prior has it: r_a, and r_a -+ 2 sigma (smaller or larger fruit)."""
        return (self.fruit_radius_m, self.fruit_radius_m - 2 * self.radius_prior_sigma_m,
                self.fruit_radius_m + 2 * self.radius_prior_sigma_m)


@dataclass(frozen=True, slots=True, kw_only=True)
class SingularityParams(_Validated):
    """Dynamic damped least squares (eq. 15-16) and the unit its thresholds are in."""

    _section: ClassVar[str] = "singularity"

    lambda0: float = _p(0.25, NON_NEGATIVE, "largest damping lambda_0, in Jacobian units")
    w0: float = _p(0.30, POSITIVE, "singular-value threshold w_0, in Jacobian units")
    jacobian_length_unit: str = _p("mm", None, "length unit of the Jacobian's linear rows: mm or m")

    def _check_relations(self) -> None:
        if self.jacobian_length_unit not in LENGTH_UNITS:
            raise ConfigError("singularity.jacobian_length_unit", self.jacobian_length_unit, "'mm' or 'm'")

    @property
    def length_scale(self) -> float:
        """Factor from metres to the Jacobian's length unit."""
        return LENGTH_UNITS[self.jacobian_length_unit]


@dataclass(frozen=True, slots=True, kw_only=True)
class LimitParams(_Validated):
    """Joint and supervision limits that every command is held inside."""

    _section: ClassVar[str] = "limits"

    joint_speed_fraction: float = _p(1.0, FRACTION, "share of the arm's joint speed limits the servo may use")
    joint_accel_rad_s2: float = _p(6.0, POSITIVE, "joint acceleration limit, rad/s^2 (all joints)")
    joint_jerk_rad_s3: float = _p(150.0, POSITIVE, "joint jerk limit of every command, rad/s^3 (all joints; JAKA "
                                  "publishes speeds only: full acceleration within one 40 ms cycle)")
    joint_margin_rad: float = _p(0.05, NON_NEGATIVE, "stop this close to a joint position limit, rad")
    fruit_clearance_m: float = _p(0.005, NON_NEGATIVE, "stop where the camera, braking, would come to rest nearer "
                                  "the fruit's surface than this (or past z* by more), m")
    lost_timeout_s: float = _p(0.3, POSITIVE, "no fruit observation this long means the target is lost, s")
    hidden_by_arm_s: float = _p(1.0, NON_NEGATIVE, "while the arm model says the arm's own links hide the fruit, the "
                                "servo goes on towards where it was last seen for at most this long, s (0: it slows "
                                "down and stops as for any lost view)")
    max_dropped_inputs: int = _p(5, Range(0, 1000), "inputs refused in a row (a stamp not after the last, a malformed "
                                 "joint vector) before a sensor fault; each one keeps the last command")
    max_duration_s: float = _p(15.0, POSITIVE, "a servo run longer than this times out, s")
    reach_check: bool = _p(True, None, "decide before moving whether the goal can be reached (else: unreachable) and "
                           "whether the servo's own path gets there (a rehearsal on the arm model; else: blocked)")
    reach_min_sigma: float = _p(0.05, NON_NEGATIVE, "a goal pose whose smallest singular value (Jacobian units) is "
                                "below this is at the edge of the reach: unreachable")
    fixed_drift_rad: float = _p(0.05, NON_NEGATIVE, "orientation drift a goal may need when the null space is off, rad")
    reach_drift_rad: float = _p(0.45, NON_NEGATIVE, "orientation drift a reachable goal may need with the null space "
                                "on (null_space.max_drift_rad above it leaves the path room), rad")
    reach_margin_rad: float = _p(0.15, NON_NEGATIVE, "a reachable goal keeps every joint this far inside its limits "
                                 "(room to arrive at speed and brake), rad")
    reposition: bool = _p(True, None, "when the servo's own path is blocked, first move the joints to a viewing pose "
                          "in the goal's configuration (else: blocked)")
    measure_at_view: bool = _p(True, None, "when every viewing pose's path fails for more plausible fruit sizes than "
                               "one, move to the one that fails for fewest and rehearse the pick again there once the "
                               "fruit's size is measured (else: blocked before moving)")
    recheck_when_measured: bool = _p(True, None, "once the fruit's size is measured, rehearse the rest of the pick "
                                     "for the fruit as measured; where that path fails, brake to rest and move to a "
                                     "viewing pose first (with limits.reposition; none found: blocked, after moving)")
    reposition_standoff_m: float = _p(0.25, POSITIVE, "the viewing pose sees the fruit on its optical axis this far "
                                      "away, m")
    workspace_margin_m: float = _p(0.03, NON_NEGATIVE, "the servo's paths (rehearsed picks, joint moves) keep the camera "
                                   "this far inside the safety layer's workspace box, m")


@dataclass(frozen=True, slots=True, kw_only=True)
class NullSpaceParams(_Validated):
    """The secondary task in the features' null space: joint-limit avoidance with a bounded orientation drift."""

    _section: ClassVar[str] = "null_space"

    enabled: bool = _p(True, None, "use the freedom [du, dv, z] leaves to keep the joints off their limits")
    band_rad: float = _p(0.4, POSITIVE, "a joint this close to a limit is pushed away, rad")
    gain_s: float = _p(2.0, POSITIVE, "gain of the push (and of the pull back on drift), 1/s")
    max_drift_rad: float = _p(0.6, NON_NEGATIVE, "orientation drift from the start allowed before the pull back, rad")
    lock_zone_rad: float = _p(0.3, NON_NEGATIVE, "a joint whose braking stop would come this much closer than "
                              "limits.joint_margin_rad to a limit is held still, the orientation giving way, rad")
    max_speed_rad_s: float = _p(0.5, POSITIVE, "fastest joint speed the secondary task may add, rad/s")
    goal_gain_s: float = _p(0.0, NON_NEGATIVE, "pull of the redundancy towards the goal pose the reachability check found, 1/s")


@dataclass(frozen=True, slots=True, kw_only=True)
class FastParams(_Validated):
    """The ``fast`` method's approach: a time-optimal profile under Cartesian limits, gentle at the end."""

    _section: ClassVar[str] = "fast"

    speed_m_s: float = _p(0.3, POSITIVE, "largest camera speed, lateral motion included, m/s")
    accel_m_s2: float = _p(1.5, POSITIVE, "largest approach acceleration along the optical axis, m/s^2")
    jerk_m_s3: float = _p(15.0, POSITIVE, "largest approach jerk along the optical axis, m/s^3 (full acceleration in 0.1 s)")
    final_stretch_m: float = _p(0.02, NON_NEGATIVE, "the last this much before z* is taken slowly, m")
    final_speed_m_s: float = _p(0.06, POSITIVE, "approach speed over the final stretch, m/s")
    bend_accel_share: float = _p(0.5, Range(0.0, 1.0), "share of the joints' acceleration limit that the approach "
                                 "path's bend (the joint speeds it takes changing along it, steeply near a singular pose) "
                                 "may take at the approach's speed; 0: not limited")

    def _check_relations(self) -> None:
        if self.final_speed_m_s > self.speed_m_s:
            raise ConfigError("fast.final_speed_m_s", self.final_speed_m_s, f"at most speed_m_s = {self.speed_m_s:g}")


@dataclass(frozen=True, slots=True, kw_only=True)
class SafetyParams(_Validated):
    """The safety layer between the servo and the arm (``backends.safety``): its own limits, on its own code path."""

    _section: ClassVar[str] = "safety"

    max_input_age_s: float = _p(0.1, POSITIVE, "an input (image, range, joint state) whose newest stamp is older than "
                                "this stops the arm until it is fresh again, s")
    future_tolerance_s: float = _p(0.02, NON_NEGATIVE, "a stamp this far ahead of the loop's clock is refused (clocks "
                                   "out of step or a garbled stamp), s")
    joint_margin_rad: float = _p(0.01, NON_NEGATIVE, "the arm is stopped (latched) before its braking path comes this "
                                 "close to a hard joint limit, rad")
    workspace_min_m: tuple[float, float, float] = _p((-0.8, -0.8, 0.02), Range(-10.0, 10.0),
                                                     "lower corner of the box the camera may not leave, base frame, m")
    workspace_max_m: tuple[float, float, float] = _p((0.8, 0.8, 1.2), Range(-10.0, 10.0),
                                                     "upper corner of that box, base frame, m")
    moving_rad_s: float = _p(0.02, POSITIVE, "above this joint speed the arm counts as moving: an unchanged image "
                             "for max_input_age_s is then a frozen camera (latched), rad/s")
    watch_range: bool = _p(True, None, "watch the laser's freshness (off only for a rig without a laser)")

    def _check_relations(self) -> None:
        for axis, (lo, hi) in enumerate(zip(self.workspace_min_m, self.workspace_max_m)):
            if lo >= hi:
                raise ConfigError("safety.workspace_max_m", list(self.workspace_max_m),
                                  f"above workspace_min_m = {list(self.workspace_min_m)} on every axis (axis {axis})")


@dataclass(frozen=True, slots=True, kw_only=True)
class HandEyeParams(_Validated):
    """Pose of the camera in the flange frame, T_ee_cam (from hand-eye calibration)."""

    _section: ClassVar[str] = "hand_eye"

    xyz_m: tuple[float, float, float] = _p((0.0, 0.0, 0.08), Range(-1.0, 1.0), "camera origin in the flange frame, m")
    rpy_rad: tuple[float, float, float] = _p((0.0, 0.0, 0.0), Range(-math.pi, math.pi), "camera roll-pitch-yaw in the flange frame, rad")

    @property
    def T_ee_cam(self) -> Any:
        """The camera's pose in the flange frame as a 4 x 4 homogeneous matrix (numpy)."""
        from fruitservo.geometry import T_from_xyz_rpy

        return T_from_xyz_rpy(self.xyz_m, self.rpy_rad)



FIT_METHODS = ("hsv", "edge", "box")
BUILTIN_MODELS = {"builtin": "apple_yolov8n.onnx", "builtin-int8": "apple_yolov8n_int8.onnx"}


@dataclass(frozen=True, slots=True, kw_only=True)
class PerceptionParams(_Validated):
    """Detector choice, YOLO thresholds and the paper's HSV segmentation."""

    _section: ClassVar[str] = "perception"
    detector: str = _p("color", None, "color (HSV blobs) or yolo (ONNX model)")
    model: str = _p("builtin-int8", None, "YOLO ONNX file, or builtin-int8 / builtin for the shipped apple model "
                    "(int8, or float)")
    class_id: int = _p(-1, Range(-1, 10000), "YOLO class to keep (-1: any; 47 is apple in COCO)")
    score_threshold: float = _p(0.25, Range(0.0, 1.0), "YOLO score threshold")
    iou_threshold: float = _p(0.45, Range(0.0, 1.0), "YOLO non-maximum suppression IoU threshold")
    device: str = _p("cpu", None, "cpu or cuda (falls back to cpu when ONNX Runtime has no CUDA)")
    yolo_input_px: int = _p(320, Range(0, 4096), "long side of the input for dynamic-size YOLO exports, px (0: as trained)")
    color_fallback: bool = _p(True, None, "with yolo, also propose colour blobs the model missed (close-up fruit)")
    track_crop: bool = _p(True, None, "with yolo and a fruit locked, detect on a crop around it; the whole frame while "
                          "the lock is unsure, when the crop finds nothing, and every full_frame_every frames")
    track_crop_share: float = _p(2.5, Range(1.0), "the crop's side in diameters of the locked fruit")
    track_crop_min_px: int = _p(96, Range(16, 4096), "the crop's smallest side, px")
    track_crop_input_px: int = _p(128, Range(32, 4096), "YOLO input for the crop (long side, a multiple of 32), px")
    full_frame_every: int = _p(10, Range(1, 100000), "while tracking, every this many frames the whole frame again")
    h_low_max: int = _p(12, Range(0, 179), "red hue: H <= this (OpenCV's 0-179 scale) ...")
    h_high_min: int = _p(165, Range(0, 179), "... or H >= this (red wraps around 0/180)")
    s_min: int = _p(90, Range(0, 255), "saturation floor")
    v_min: int = _p(50, Range(0, 255), "value floor")
    fit: str = _p("hsv", None, "the fruit's circle in a box: hsv (the paper's H-channel segmentation), edge "
                  "(colour-agnostic radial edges, kept where they agree with the box) or box ((w + h) / 4)")
    edge_rays: int = _p(72, Range(8, 4096), "edge fit: rays from the box centre")
    edge_search: float = _p(0.3, Range(0.0, 0.9, lo_open=True), "edge fit: the rays search radii within this share "
                            "of the box radius")
    edge_min_strength: float = _p(0.3, FRACTION, "edge fit: a ray's edge weaker than this share of the median is "
                                  "dropped")
    edge_agree_share: float = _p(0.15, POSITIVE, "edge fit: kept only if each side of its outline is within this share "
                                "of the box's longer half side of the same side of the box (or beyond a side the "
                                "image border cuts); else the box")
    edge_trust_quality: float = _p(0.9, FRACTION, "edge fit: a fit of this quality or more (edges all round) is kept "
                                   "whatever its box says")
    edge_box_max_share: float = _p(0.5, FRACTION, "edge fit: where fit and box disagree, the box stands while its "
                                   "long side is at most this share of the image's short side; a larger (close) "
                                   "fruit gets the H-channel fit")
    erode_px: int = _p(3, Range(1, 31), "erosion kernel, px")
    dilate_px: int = _p(3, Range(1, 31), "dilation kernel, px")
    fit_box_margin: float = _p(0.15, Range(0.0, 1.0), "each detection box grows by this share of its size before "
                               "segmenting")
    fit_border_px: float = _p(2.0, NON_NEGATIVE, "contour points this close to the image edge are not fruit edge, px")
    fit_hull_tolerance_px: float = _p(1.5, NON_NEGATIVE, "contour points farther inside the convex hull are in a "
                                      "concavity (a leaf biting in), px")
    fit_inlier_px: float = _p(1.5, POSITIVE, "RANSAC inlier band: this plus 1 % of the radius, px")
    fit_ransac_iterations: int = _p(64, Range(1, 100000), "RANSAC draws of the fit")
    fit_min_points: int = _p(12, Range(3, 100000), "fewer edge points (or inliers) give no fit")
    fit_max_points: int = _p(400, Range(3, 1000000), "longer contours are thinned evenly before the fit")
    fit_min_inlier_share: float = _p(0.5, FRACTION, "a fit needs at least this share of the edge points as inliers")
    fit_min_arc_rad: float = _p(2.0, Range(0.0, 2.0 * math.pi), "the inliers must cover at least this much of the "
                                "outline, rad")
    lock_choose: str = _p("nearest", None, "first target: nearest (to the principal point) or largest")
    lock_gate_radius_share: float = _p(0.5, POSITIVE, "the lock accepts a fruit within this share of its radius of "
                                       "the predicted centre ...")
    lock_gate_min_px: float = _p(12.0, POSITIVE, "... but never less than this, px")
    lock_max_radius_ratio: float = _p(1.35, Range(1.0, lo_open=True), "the radius may change by at most this factor "
                                      "between sightings")

    def _check_relations(self) -> None:
        if self.lock_choose not in ("nearest", "largest"):
            raise ConfigError("perception.lock_choose", self.lock_choose, "nearest or largest")
        if self.fit_max_points < self.fit_min_points:
            raise ConfigError("perception.fit_max_points", self.fit_max_points,
                              f"at least fit_min_points = {self.fit_min_points}")
        if self.detector not in ("color", "yolo"):
            raise ConfigError("perception.detector", self.detector, "color or yolo")
        if self.fit not in FIT_METHODS:
            raise ConfigError("perception.fit", self.fit, " or ".join(FIT_METHODS))
        if self.device not in ("cpu", "cuda"):
            raise ConfigError("perception.device", self.device, "cpu or cuda")
        if self.h_low_max >= self.h_high_min:
            raise ConfigError("perception.h_low_max", self.h_low_max,
                              f"below h_high_min = {self.h_high_min} (the two red hue bands may not cross)")
        if self.track_crop_input_px % 32:
            raise ConfigError("perception.track_crop_input_px", self.track_crop_input_px,
                              "a multiple of 32 (the YOLO networks' stride)")
        if self.yolo_input_px != 0 and (self.yolo_input_px < 32 or self.yolo_input_px % 32):
            raise ConfigError("perception.yolo_input_px", self.yolo_input_px,
                              "0 (as trained) or a multiple of 32 from 32 up (the YOLO networks' stride)")
        if self.model not in BUILTIN_MODELS and not Path(self.model).is_file():
            raise ConfigError("perception.model", self.model, "builtin-int8, builtin, or the path of an existing ONNX file")


DETACH_PATTERNS = ("pull", "bend-then-pull", "twist")


@dataclass(frozen=True, slots=True, kw_only=True)
class HarvestParams(_Validated):
    """The harvest sequence (``fruitservo harvest``): scan pose, gripper, pick pattern, bin (our addition)."""

    _section: ClassVar[str] = "harvest"

    scan_xyz_m: tuple[float, float, float] = _p((-0.25, 0.0, 0.40), Range(-10.0, 10.0),
                                                "camera position of the scan pose, looking along the base's +x, m")
    bin_xyz_m: tuple[float, float, float] = _p((0.0, -0.40, 0.32), Range(-10.0, 10.0),
                                               "camera position of the release pose, looking along the base's +x "
                                               "with the fruit in the hand z* ahead, over the bin, m")
    grip_torque_n_m: float = _p(0.6, POSITIVE, "torque limit of each finger's actuator, N m (the pads meet a "
                                "centred fruit 51-57 mm from their hinges: about 11 N of grip per finger)")
    grasp_advance_m: float = _p(0.02, NON_NEGATIVE, "from the servo's goal the gripper moves this much further onto "
                                "the fruit before it closes, so that the fingertips close behind its equator, m")
    grip_close_s: float = _p(0.4, POSITIVE, "time allowed to close the fingers on the fruit, s")
    grip_open_s: float = _p(0.3, POSITIVE, "time allowed to open them (the release), s")
    min_fingers: int = _p(2, Range(1, 3), "a grasp holds only with at least this many fingers touching the fruit")
    pattern: str = _p("pull", None, "detach pattern: pull (straight back along the optical axis), "
                      "bend-then-pull (tilt the fruit about its centre, then pull) or twist (turn about the optical "
                      "axis, then pull)")
    bend_rad: float = _p(0.5, Range(0.0, 1.5), "bend-then-pull: tilt of the fruit, rad")
    twist_rad: float = _p(1.2, Range(0.0, 3.2), "twist: turn about the optical axis, rad")
    turn_speed_rad_s: float = _p(1.0, POSITIVE, "angular speed of the bend or twist, rad/s")
    pull_speed_m_s: float = _p(0.3, POSITIVE, "speed of the pull, m/s")
    pull_distance_m: float = _p(0.06, POSITIVE, "the pull gives up (stem held) after this much travel, m")
    retreat_m: float = _p(0.04, NON_NEGATIVE, "after the stem gives, the camera backs off this much more, m")
    view_standoff_m: float = _p(0.22, POSITIVE, "the viewing pose, square to the row, this far short of the apple's "
                                "scanned place, m (the servo finishes from there)")
    carry_speed_share: float = _p(1.0, FRACTION, "the move to the bin, a fruit in the hand, runs at this share of the "
                                  "joints' speed, acceleration and jerk limits (lower it for a grip that holds less "
                                  "firmly than the simulated one)")
    retries: int = _p(1, Range(0, 10), "a target lost during the servo is tried again this many times")
    plan_checks: int = _p(15000, Range(1, 10**8), "pose checks the planner may spend searching for a collision-free "
                          "joint path (RRT-Connect) when the straight one is blocked: a budget of work, not of time, so "
                          "that a harvest plans alike on any machine (15000 take about 1.3 s on a 2-core AMD EPYC)")
    bruise_force_n: float = _p(28.0, POSITIVE, "a contact force on a fruit above this counts as a bruise, N")
    fruit_radius_range_m: tuple[float, float] = _p((0.030, 0.055), POSITIVE, "the radii of the apples harvested, "
                                                   "smallest and largest, m: an apple seen in the scan is refused as out "
                                                   "of reach only if no place on its line of sight for these radii (or "
                                                   "the plausible ones) can be reached")

    def _check_relations(self) -> None:
        if self.pattern not in DETACH_PATTERNS:
            raise ConfigError("harvest.pattern", self.pattern, " or ".join(DETACH_PATTERNS))
        smallest, largest = self.fruit_radius_range_m
        if smallest >= largest:
            raise ConfigError("harvest.fruit_radius_range_m", list(self.fruit_radius_range_m),
                              "the smallest radius first, below the largest")


@dataclass(frozen=True, slots=True, kw_only=True)
class FruitservoConfig:
    """All parameters, one section per TOML table."""

    camera: CameraParams = field(default_factory=CameraParams)
    control: ControlParams = field(default_factory=ControlParams)
    depth: DepthParams = field(default_factory=DepthParams)
    singularity: SingularityParams = field(default_factory=SingularityParams)
    limits: LimitParams = field(default_factory=LimitParams)
    null_space: NullSpaceParams = field(default_factory=NullSpaceParams)
    fast: FastParams = field(default_factory=FastParams)
    safety: SafetyParams = field(default_factory=SafetyParams)
    hand_eye: HandEyeParams = field(default_factory=HandEyeParams)
    perception: PerceptionParams = field(default_factory=PerceptionParams)
    harvest: HarvestParams = field(default_factory=HarvestParams)

    @property
    def reach_drift_rad(self) -> float:
        """Orientation drift a reachable goal may need: with the null space on, or holding the orientation."""
        return self.limits.reach_drift_rad if self.null_space.enabled else self.limits.fixed_drift_rad

    def __post_init__(self) -> None:
        """Rules across sections: a goal outside the fruit and in the laser's range, timeouts of a period or more."""
        ctl, dep, lim = self.control, self.depth, self.limits
        if ctl.z_star_m <= dep.fruit_radius_m:
            raise ConfigError("control.z_star_m", ctl.z_star_m,
                              f"larger than depth.fruit_radius_m = {dep.fruit_radius_m:g} (a goal outside the fruit)")
        surface_m = ctl.z_star_m - dep.fruit_radius_m
        if not dep.laser_min_m <= surface_m <= dep.laser_max_m:
            raise ConfigError("control.z_star_m", ctl.z_star_m,
                              f"a goal whose laser range z* - r_a = {surface_m:g} m is inside "
                              f"[depth.laser_min_m, depth.laser_max_m] = [{dep.laser_min_m:g}, {dep.laser_max_m:g}] m")
        if math.hypot(*dep.laser_offset_m) >= dep.fruit_radius_m:
            raise ConfigError("depth.laser_offset_m", list(dep.laser_offset_m),
                              f"closer to the optical axis than depth.fruit_radius_m = {dep.fruit_radius_m:g} "
                              "(else the beam misses a centred fruit)")
        if lim.reposition_standoff_m <= ctl.z_star_m:
            raise ConfigError("limits.reposition_standoff_m", lim.reposition_standoff_m,
                              f"farther than control.z_star_m = {ctl.z_star_m:g} m (the servo finishes from there)")
        for key, value in (("depth.laser_timeout_s", dep.laser_timeout_s), ("limits.lost_timeout_s", lim.lost_timeout_s),
                           ("limits.max_duration_s", lim.max_duration_s),
                           ("safety.max_input_age_s", self.safety.max_input_age_s)):
            if value < ctl.period_s:
                raise ConfigError(key, value, f"at least one control period, control.period_s = {ctl.period_s:g} s")


def perception_default(name: str) -> Any:
    """The default of ``[perception]``'s ``name``: the perception modules' own parameter classes take theirs here."""
    return next(f.default for f in dataclasses.fields(PerceptionParams) if f.name == name)


# The paper's method exactly: eq. 7 and the laser conversion with the fixed mean radius r_a, eq. 4's
# gains to the end and the stop rule on depth alone, no wait for a swinging fruit. The defaults add the
# online radius estimate, the converging lateral finish and the wait.
PAPER_METHOD = {"depth": {"radius_mode": "fixed", "process_sigma_m_s": 0.02},
                "control": {"lateral_finish": "paper", "settle_cycles": 1, "stop_sigmas": 0.0, "steady_wait_s": 0.0},
                "null_space": {"enabled": False}, "limits": {"reach_check": False}}


def paper_method(cfg: FruitservoConfig) -> FruitservoConfig:
    """``cfg`` with the paper's own method switched on (``PAPER_METHOD``), every other value kept."""
    return from_dict(PAPER_METHOD, cfg)


def from_dict(data: dict[str, Any], base: FruitservoConfig | None = None) -> FruitservoConfig:
    """Override ``base`` (paper defaults) with a nested dict ``{section: {key: value}}``."""
    base = base or FruitservoConfig()
    sections = {f.name: getattr(base, f.name) for f in dataclasses.fields(base)}
    for name, table in data.items():
        if name not in sections:
            raise ConfigError(name, table, f"a section among {', '.join(sections)}")
        if not isinstance(table, dict):
            raise ConfigError(name, table, "a table of keys")
        current = sections[name]
        defaults = {f.name: f.default for f in dataclasses.fields(current)}
        updates = {}
        for key, value in table.items():
            if key not in defaults:
                raise ConfigError(f"{name}.{key}", value, f"a key among {', '.join(sorted(defaults))}")
            updates[key] = _coerce(value, defaults[key])
        sections[name] = dataclasses.replace(current, **updates)
    return FruitservoConfig(**sections)


def _coerce(value: Any, default: Any) -> Any:
    """TOML lists become tuples and integers become floats where the parameter is a float."""
    if isinstance(value, list):
        return tuple(_coerce(v, default[0] if isinstance(default, tuple) and default else 0.0) for v in value)
    if isinstance(default, float) and isinstance(value, int) and not isinstance(value, bool) and abs(value) < 2**1000:
        return float(value)
    return value  # anything else is checked, and refused if it does not fit, by the section


def _read_toml(path: str | Path) -> dict[str, Any]:
    try:
        with open(path, "rb") as fh:
            return tomllib.load(fh)
    except OSError as exc:
        raise ConfigError(str(path), "<file>", f"a readable file ({exc.strerror or exc})") from exc
    except (tomllib.TOMLDecodeError, UnicodeDecodeError, ValueError, RecursionError) as exc:
        raise ConfigError(str(path), "<file>", f"valid UTF-8 TOML ({type(exc).__name__}: {str(exc)[:200]})") from exc


def load_config(path: str | Path | None = None) -> FruitservoConfig:
    """Paper defaults, overridden by the TOML file at ``path`` if one is given."""
    return FruitservoConfig() if path is None else from_dict(_read_toml(path))


def read_overrides(path: str | Path) -> dict[str, Any]:
    """The tables of the TOML file at ``path`` as plain values (for campaigns that ship them to workers), read once (a
    pipe, as bash's <(...), can be read only once) and checked: a bad value is refused with its key and the reason."""
    data = _read_toml(path)
    from_dict(data)
    return data


def to_dict(cfg: FruitservoConfig) -> dict[str, dict[str, Any]]:
    """The resolved configuration as plain TOML-ready tables."""
    out: dict[str, dict[str, Any]] = {}
    for section in dataclasses.fields(cfg):
        params = getattr(cfg, section.name)
        out[section.name] = {
            f.name: list(v) if isinstance(v := getattr(params, f.name), tuple) else v
            for f in dataclasses.fields(params)
        }
    return out


def describe(cfg: FruitservoConfig) -> list[tuple[str, Any, str]]:
    """(key, value, description with unit) for every parameter, for ``fruitservo config show``."""
    rows = []
    for section in dataclasses.fields(cfg):
        params = getattr(cfg, section.name)
        for f in dataclasses.fields(params):
            rows.append((f"{section.name}.{f.name}", getattr(params, f.name), f.metadata.get("doc", "")))
    return rows


__all__ = [
    "CameraParams", "ConfigError", "ControlParams", "DepthParams", "FruitservoConfig", "HandEyeParams", "HarvestParams",
    "LimitParams", "METHODS", "PerceptionParams", "SafetyParams", "SingularityParams", "describe", "from_dict", "load_config", "to_dict",
]
