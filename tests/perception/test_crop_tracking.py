"""Tracking the locked fruit on a crop: the same fruit as on the whole frame, the whole frame when unsure."""

import numpy as np
import pytest

import fruitservo.sim  # noqa: F401  (selects the offscreen GL backend before mujoco loads)
from fruitservo.config import FruitservoConfig, from_dict
from fruitservo.perception.factory import make_perception
from fruitservo.perception.pipeline import crop_around
from fruitservo.sim.scenarios import sim_scenario


@pytest.fixture(scope="module")
def frame(jaka):
    cfg = FruitservoConfig()
    with sim_scenario("orchard", jaka, cfg).make_sim(jaka, cfg) as sim:
        return sim.render()


def test_the_crop_is_a_square_of_diameters_clipped_to_the_image():
    assert crop_around(320, 240, 20, (480, 640), 2.5, 96) == (270, 190, 370, 290)
    assert crop_around(320, 240, 10, (480, 640), 2.5, 96) == (272, 192, 368, 288)  # at least min_px
    assert crop_around(10, 470, 40, (480, 640), 2.5, 96) == (0, 370, 110, 480)


def test_tracking_on_the_crop_sees_the_fruit_the_whole_frame_sees(frame):
    cfg = from_dict({"perception": {"detector": "yolo", "full_frame_every": 5}})
    tracked, whole = make_perception(cfg), make_perception(from_dict({"perception": {"track_crop": False}}, cfg))
    crops = []
    for k in range(12):
        a, b = tracked.observe(frame, 0.04 * k), whole.observe(frame, 0.04 * k)
        assert a is not None and b is not None
        assert np.hypot(a.u_px - b.u_px, a.v_px - b.v_px) <= 0.15 * b.r_px and abs(a.r_px / b.r_px - 1.0) <= 0.1
        crops.append((tracked.last_crop, a.r_px))
        assert whole.last_crop is None
    assert [c is None for c, _ in crops] == [True, False, False, False, False] * 2 + [True, False]
    (x0, y0, x1, y1), r = crops[1]
    assert abs((x1 - x0) - 5.0 * r) <= 0.1 * r and abs((y1 - y0) - 5.0 * r) <= 0.1 * r  # 2.5 diameters


def test_a_crop_without_the_fruit_falls_back_to_the_whole_frame(frame):
    perception = make_perception(from_dict({"perception": {"detector": "yolo"}}))
    assert perception.observe(frame, 0.0) is not None and perception.observe(frame, 0.04) is not None
    assert perception.last_crop is not None
    blank = np.full_like(frame, 128)
    assert perception.observe(blank, 0.08) is None and perception.last_crop is None
    # the lock is unsure (missing): the whole frame finds the fruit again, then the crop takes over
    assert perception.observe(frame, 0.12) is not None and perception.last_crop is None
    assert perception.observe(frame, 0.16) is not None and perception.last_crop is not None
