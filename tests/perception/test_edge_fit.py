"""The colour-agnostic edge fit: exact on rendered apples of any colour, the box where it cannot be trusted."""

import numpy as np
import pytest

import fruitservo.sim  # noqa: F401  (selects the offscreen GL backend before mujoco loads)
from fruitservo.config import CameraParams, PerceptionParams
from fruitservo.perception.detect import Box, ColorDetector
from fruitservo.perception.edge import EdgeParams, agrees_with_box, edge_fit
from fruitservo.perception.factory import make_box_fit
from fruitservo.perception.pipeline import fit_in_box
from fruitservo.perception.segment import CircleFit, FitParams, PinholeIntrinsics, segment_and_fit
from fruitservo.sim.views import render_view, rendered_evaluation, view_truth

CAM = CameraParams()
K = PinholeIntrinsics(CAM.f_px, CAM.u0_px, CAM.v0_px)
R = 0.045
COLOURS = {"green": (0.45, 0.7, 0.2, 1.0), "yellow": (0.85, 0.75, 0.25, 1.0), "red": (0.75, 0.08, 0.08, 1.0)}


def noisy_box(truth, rng, share=0.06):
    """A detection box around the true outline, each side off by up to ``share`` of the radius."""
    d = rng.uniform(-share, share, 4) * truth.r_px
    return Box(truth.u_px - truth.r_px + d[0], truth.v_px - truth.r_px + d[1],
               truth.u_px + truth.r_px + d[2], truth.v_px + truth.r_px + d[3], 0.9)


@pytest.mark.parametrize("colour", sorted(COLOURS))
def test_apples_of_every_colour_are_fitted_to_a_fraction_of_a_pixel(colour):
    rng = np.random.default_rng(3)
    errors = []
    for z in (0.15, 0.25, 0.4):
        c = np.array([rng.uniform(-0.03, 0.03) * z / 0.3, rng.uniform(-0.02, 0.02) * z / 0.3, z])
        image = render_view(c, R, CAM, rng, rgba=COLOURS[colour])
        truth = view_truth(c, R, CAM)
        fit = edge_fit(image, noisy_box(truth, rng), FitParams(), EdgeParams(), K)
        assert fit is not None, f"{colour} apple at {z} m not fitted"
        errors.append(np.hypot(fit.u_px - truth.u_px, fit.v_px - truth.v_px))
        assert abs(fit.r_px - truth.r_px) / truth.r_px <= 0.02
    assert np.median(errors) <= 0.3 and max(errors) <= 0.6
    if colour != "red":  # the paper's H-channel fit sees no apple there
        assert segment_and_fit(image, noisy_box(truth, rng), camera=K) is None


def test_on_rendered_views_the_unoccluded_centre_error_median_is_within_a_quarter_of_a_pixel():
    """Three seeds of views pooled: one seed's median ranges over 0.17-0.23 px (the colour-exact H-channel fit's
    over 0.05-0.07), so a single seed would decide a bound as tight as 0.2 by chance."""
    fit = make_box_fit(PerceptionParams(fit="edge"), K)
    plain = []
    for seed in range(3):
        results = rendered_evaluation(CAM, ColorDetector(), fit, seed=seed)
        assert all(e is not None for e in results), "every view gets a circle; hidden and cut fruit the box at least"
        plain += [e.centre_px for e in results[:18]]
    assert np.median(plain) <= 0.25


def test_a_fit_that_disagrees_with_its_box_gives_way_to_the_box():
    box, hw = Box(100, 100, 160, 160, 0.9), (480, 640)
    on_neighbour = CircleFit(175.0, 130.0, 30.0, 0.5, 30.0)
    kept = CircleFit(131.0, 129.5, 31.0, 0.5, 31.0)
    assert not agrees_with_box(on_neighbour, box, 0.15, hw) and agrees_with_box(kept, box, 0.15, hw)
    assert agrees_with_box(on_neighbour, box, 0.15, hw, trust_quality=0.5)  # edges all round: trusted
    cut = Box(0, 100, 40, 160, 0.9)  # a fruit going on beyond the left border
    assert agrees_with_box(CircleFit(10.0, 130.0, 30.0, 0.5, 30.0), cut, 0.15, hw)
    assert not agrees_with_box(CircleFit(30.0, 130.0, 30.0, 0.5, 30.0), cut, 0.15, hw)  # reaches past the right side


def test_the_edge_method_falls_back_to_a_small_box_and_to_the_colour_fit_for_a_close_fruit():
    rng = np.random.default_rng(8)
    far, near = np.array([0.01, 0.0, 0.4]), np.array([0.0, 0.0, 0.12])
    params, fit = EdgeParams(), FitParams()
    for c, colour in ((far, "green"), (near, "red")):
        image = render_view(c, R, CAM, rng, rgba=COLOURS[colour])
        truth = view_truth(c, R, CAM)
        poor = Box(truth.u_px - 0.6 * truth.r_px, truth.v_px - 1.1 * truth.r_px, truth.u_px + 1.3 * truth.r_px,
                   truth.v_px + 0.9 * truth.r_px, 0.4)  # shifted and squashed: the edge fit disagrees with it
        result = fit_in_box(image, poor, "edge", fit, params, K)
        assert result is not None
        if colour == "green":  # small: the box stands (quality 0, no size measurement from it)
            assert result.quality == 0.0 and result.u_px == pytest.approx((poor.x0 + poor.x1) / 2)
        else:  # close and red: the H-channel fit, not the poor box
            assert result.quality > 0.0 and np.hypot(result.u_px - truth.u_px, result.v_px - truth.v_px) <= 1.0
