"""The laser depth filter: prediction from the camera's own motion, gating, re-seeding."""

import math

import pytest

from fruitservo.estimation.kalman import DepthBelief, LaserDepthFilter, Refusal, predict, update


def test_prediction_uses_the_camera_advance():
    b = predict(DepthBelief(0.30, 1e-6), 0.005, 0.04, 0.02)
    assert b.z_m == pytest.approx(0.295)
    assert b.var_m2 == pytest.approx(1e-6 + 0.02**2 * 0.04)


def test_update_pulls_towards_the_measurement_and_shrinks_variance():
    b, refusal = update(DepthBelief(0.30, 1e-6), 0.301, 1e-3, 5.0)
    assert refusal is Refusal.NONE
    assert b.z_m == pytest.approx(0.3005)
    assert b.var_m2 == pytest.approx(0.5e-6)


def test_outlier_is_gated_and_nan_refused():
    b0 = DepthBelief(0.30, 1e-6)
    b, refusal = update(b0, 0.40, 1e-3, 5.0)
    assert refusal is Refusal.GATED and b == b0
    assert update(b0, math.nan, 1e-3, 5.0)[1] is Refusal.NOT_FINITE


def test_filter_seeds_then_reseeds_after_repeated_gating():
    f = LaserDepthFilter(1e-3, 0.0, 3.0, reseed_after=3)
    assert f.depth_m(0.0, 1.0) is None
    assert f.update(0.30, 0.0) is Refusal.NONE and f.depth_m(0.0, 1.0) == 0.30
    for k in range(3):
        assert f.update(0.20, 0.04 * (k + 1)) is Refusal.GATED
    assert f.update(0.20, 0.16) is Refusal.NONE and f.depth_m(0.16, 1.0) == 0.20
    f.predict(0.01, 0.04)
    assert f.depth_m(0.2, 1.0) == pytest.approx(0.19)


def test_a_stale_belief_is_no_depth():
    f = LaserDepthFilter(1e-3, 0.0, 3.0)
    f.update(0.30, 1.0)
    assert f.depth_m(1.3, 0.4) == 0.30
    assert f.depth_m(1.5, 0.4) is None
