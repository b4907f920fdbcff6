"""Segmentation and sphere fit on rendered frames with known truth; the fruit lock on a swinging pair."""

import math

import numpy as np
import pytest

import fruitservo.sim  # noqa: F401  (selects the offscreen GL backend before mujoco loads)
from fruitservo.config import CameraParams
from fruitservo.perception.detect import ColorDetector
from fruitservo.perception.segment import CircleFit, PinholeIntrinsics, segment_and_fit
from fruitservo.perception.track import FruitLock, LockParams, LockState
from fruitservo.sim.views import render_view, rendered_evaluation

CAM = CameraParams()
INTRINSICS = PinholeIntrinsics(CAM.f_px, CAM.u0_px, CAM.v0_px)
R = 0.047


@pytest.fixture(scope="module")
def rendered():
    return rendered_evaluation(CAM, ColorDetector(), lambda rgb, box: segment_and_fit(rgb, box, camera=INTRINSICS), seed=1)


def test_unoccluded_fruit_from_90_to_600_mm(rendered):
    plain = [e for e in rendered if e is not None and e.case == "unoccluded"]
    assert len(plain) == 18, "every unoccluded view is fitted"
    assert np.median([e.centre_px for e in plain]) <= 1.0 and np.median([e.radius_rel for e in plain]) <= 0.03
    assert max(e.centre_px for e in plain) <= 1.5 and max(e.radius_rel for e in plain) <= 0.04


def test_a_third_hidden_by_a_leaf_or_cut_by_the_border(rendered):
    hidden = rendered[18:]
    assert len(hidden) == 7 and all(e is not None for e in hidden)
    assert all(e.centre_px <= 3.0 and e.radius_rel <= 0.05 for e in hidden)


def test_the_fit_refuses_a_fruit_that_fills_the_image():
    image = render_view(np.array([0.0, 0.0, 0.065]), R, CAM, np.random.default_rng(4))
    fits = [segment_and_fit(image, b, camera=INTRINSICS) for b in ColorDetector().detect(image)]
    assert all(f is None for f in fits)


def swinging_pair(t):
    """Two neighbouring apples seen while approaching, the target swinging: (target, neighbour) circles."""
    grow = 1.0 + 0.6 * t
    target = CircleFit(320 + 25 * math.sin(5 * t), 240 + 8 * math.cos(5 * t), 45 * grow, 0.9)
    neighbour = CircleFit(320 + 105 * grow, 250, 42 * grow, 0.9)
    return target, neighbour


def test_the_lock_never_switches_to_the_neighbour_and_reports_lost():
    rng = np.random.default_rng(5)
    lock = FruitLock(LockParams(lost_after_s=0.3))
    for k in range(50):
        t = 0.04 * k
        target, neighbour = swinging_pair(t)
        candidates = [neighbour] if rng.random() < 0.15 else [target, neighbour]  # missed detections
        rng.shuffle(candidates)
        seen = lock.update(candidates, t)
        if seen is not None:
            assert seen is target, f"switched to the neighbour at t = {t:.2f} s"
    assert lock.state is LockState.LOCKED
    for k in range(50, 70):  # the target leaves the view; only the neighbour remains
        t = 0.04 * k
        assert lock.update([swinging_pair(t)[1]], t) is None
    assert lock.state is LockState.LOST
    assert lock.update([swinging_pair(3.0)[0]], 3.0) is None  # lost stays lost until reset
    lock.reset()
    assert lock.update([swinging_pair(3.0)[1]], 3.0) is not None


def test_first_choice_is_nearest_the_centre_or_largest():
    near, big = CircleFit(330, 250, 30, 1), CircleFit(100, 100, 80, 1)
    assert FruitLock().update([big, near], 0.0) is near
    assert FruitLock(LockParams(choose="largest")).update([near, big], 0.0) is big


def test_a_box_alone_places_the_fruit_but_does_not_set_its_image_speed():
    lock = FruitLock()
    lock.update([CircleFit(300.0, 200.0, 80.0, 0.8)], 0.0)
    lock.update([CircleFit(302.0, 200.0, 80.0, 0.8)], 0.04)  # 50 px/s to the right
    lock.update([CircleFit(280.0, 230.0, 70.0, 0.0)], 0.08)  # a poor box, 30 px off
    u, v = lock.predicted_px(0.12)
    assert (u, v) == pytest.approx((282.0, 230.0))  # from the box's place at the measured outlines' speed
