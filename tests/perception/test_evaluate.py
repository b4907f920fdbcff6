"""The perception evaluation: mAP over every score, failures counted, the box as baseline, per photo."""

import math
from pathlib import Path

import numpy as np
import pytest

from fruitservo.config import PerceptionParams
from fruitservo.perception.detect import Box
from fruitservo.perception.edge import box_circle
from fruitservo.perception.evaluate import EVAL_MIN_SCORE, average_precision, evaluate, shift_hue
from fruitservo.perception.factory import make_box_fit, make_detector

DATASET = Path(__file__).resolve().parents[1] / "data" / "apple-bbch81-sample"  # see its README


def test_average_precision_by_hand():
    # three apples; detections by score: hit, miss, hit. Precision 1 at recall 1/3, 2/3 at recall 2/3, nothing beyond
    ap = average_precision(np.array([0.9, 0.8, 0.7]), np.array([True, False, True]), 3)
    assert ap == pytest.approx(1 / 3 * 1.0 + 1 / 3 * 2 / 3)
    assert average_precision(np.array([0.9, 0.8]), np.array([True, True]), 2) == pytest.approx(1.0)


def test_hue_shift_turns_red_to_yellow_green_and_back():
    red = np.zeros((4, 4, 3), np.uint8)
    red[..., 0] = 200
    red[..., 1] = 30
    turned = shift_hue(red, 60.0)
    assert turned[0, 0, 1] > turned[0, 0, 2] and turned[0, 0, 1] > 100  # green channel up: yellow-green
    assert np.abs(shift_hue(turned, -60.0).astype(int) - red).max() <= 3


@pytest.fixture(scope="module")
def folder(tmp_path_factory):
    images = tmp_path_factory.mktemp("eval") / "images"
    images.mkdir()
    for image in sorted((DATASET / "images").glob("*.jpg")):
        (images / image.name).symlink_to(image)
    return images


def _report(folder, fit, threshold=0.25, min_score=EVAL_MIN_SCORE, **kw):
    params = PerceptionParams(detector="yolo", color_fallback=False, fit=fit, score_threshold=min_score)
    return evaluate(folder, DATASET / "labels", make_detector(params), make_box_fit(params), fit_name=fit,
                    score_threshold=threshold, **kw)


def test_every_matched_apple_is_counted_and_the_box_is_the_baseline(folder):
    hsv, box = _report(folder, "hsv"), _report(folder, "box")
    assert hsv.images == 14 and hsv.labelled_fruit == 46 and hsv.matched == box.matched > 0
    assert box.fit_failures == 0 and box.centre_error_median_px == box.box_centre_error_median_px
    assert hsv.fit_failures > 0, "the H-channel fit fails on some real apples and says so"
    assert sum(p.matched for p in hsv.photos) == hsv.matched and sum(p.labelled_fruit for p in hsv.photos) == hsv.labelled_fruit
    assert {p.photo for p in hsv.photos} == {"DSC_1042", "DSC_1043", "DSC_1047", "DSC_1048", "DSC_1052"}
    assert 0.5 <= hsv.map50 <= 1.0 and 0.0 < hsv.map50_95 < hsv.map50
    assert hsv.recall <= hsv.matched / hsv.labelled_fruit + 1e-9


def test_map_is_over_every_score_whatever_the_operating_point(folder):
    low, high = _report(folder, "box", threshold=0.1), _report(folder, "box", threshold=0.6)
    assert low.map50 == high.map50 and high.recall < low.recall and high.precision >= low.precision
    truncated = _report(folder, "box", min_score=0.6, threshold=0.6)  # a detector that drops low scores
    assert truncated.map50 < high.map50


def test_a_hue_shift_changes_what_the_detector_sees(folder):
    plain, turned = _report(folder, "box"), _report(folder, "box", hue_shift_deg=60.0)
    assert turned.labelled_fruit == plain.labelled_fruit and not math.isclose(turned.map50, plain.map50)


def test_the_box_circle_is_the_box():
    c = box_circle(Box(10, 20, 50, 70, 0.9))
    assert (c.u_px, c.v_px, c.r_px, c.quality) == (30, 45, 22.5, 0.0)
