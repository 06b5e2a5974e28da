"""The grid-ripple diagnostic (drjax.experiments.ripple): its filter, its spectrum ratios and
its per-image accounting, on planted ripples."""

import numpy as np
import pytest

from drjax.experiments import ripple

H, W = 48, 96
Y, X = np.mgrid[0:H, 0:W].astype(np.float64)
PLANE = 20.0 + 0.05 * X - 0.03 * Y  # disparity of a tilted plane, px


def planted(amplitude=0.5):
    """The plane with a period-4 ripple along x and a period-2 one along y."""
    return PLANE + amplitude * (np.cos(2 * np.pi * X / 4) + 0.5 * np.cos(np.pi * Y))


def test_ripple_free_removes_periods_4_and_2_and_keeps_a_plane():
    inner = (slice(2, -2), slice(2, -2))
    np.testing.assert_allclose(ripple.ripple_free(PLANE)[inner], PLANE[inner], atol=1e-9)
    np.testing.assert_allclose(ripple.ripple_free(planted())[inner], PLANE[inner], atol=1e-9)
    slower = PLANE + 0.5 * np.cos(2 * np.pi * X / 12)  # a period of 12 px is mostly kept
    kept = ripple.ripple_free(slower)[inner] - PLANE[inner]
    assert np.abs(kept).max() > 0.3
    with pytest.raises(ValueError, match="disparity must be"):
        ripple.ripple_free(np.zeros((2, 5)))


def test_grid_power_stands_out_for_a_grid_and_not_for_noise():
    everywhere = np.ones((H, W), bool)
    grid = ripple.grid_power(planted() - PLANE, everywhere)
    noise = ripple.grid_power(np.random.default_rng(0).normal(size=(H, W)), everywhere)
    assert grid["x=1/4"] > 30 and grid["y=1/2"] > 30  # the ring holds the peak too
    assert grid["y=1/4"] < 2  # nothing was planted there
    assert all(noise[key] < 6 for key in ("x=1/4", "y=1/4", "x=1/2", "y=1/2"))
    assert ripple.grid_power(np.zeros((H, W)), np.zeros((H, W), bool)) == {}


def example(disparity_backbone, refined_depth=None):
    scale = 720.0 * 0.54
    depth_gt = scale / PLANE
    backbone = scale / disparity_backbone
    return ({"depth_gt": depth_gt, "disparity_gt": PLANE, "focal": 720.0, "baseline": 0.54},
            {"depth_backbone": backbone,
             "depth": backbone if refined_depth is None else refined_depth},
            np.ones((H, W), bool))


def test_the_hook_credits_a_planted_ripple_to_the_oracle_and_a_perfect_dr():
    hook = ripple.RippleHook()
    truth = example(PLANE)[0]["depth_gt"]
    hook(*example(planted(), refined_depth=truth))          # DR removes everything
    hook(*example(planted(0.25)))                           # DR changes nothing
    empty = example(planted())
    empty[0]["depth_gt"] = np.zeros((H, W))                 # no planar truth: skipped
    hook(*empty)
    assert len(hook.rows) == 2 and hook.skipped == 1
    report = ripple.summary(hook.rows)
    means, against = report["means"], report["against backbone"]
    assert means["backbone depth_error"] > 0.1
    oracle = against["backbone, ripple filtered (oracle) depth_error"]
    assert oracle["percent"] < -80  # all the error was ripple; the border keeps the backbone
    # the image DR made perfect had twice the ripple of the other: two thirds of the error
    assert -70 < against["DR depth_error"]["percent"] < -63
    assert means["backbone grid x=1/4"] > 30 and report["images"] == 2
    assert against["DR surface"]["se"] is not None
    text = ripple.markdown(report)
    assert "| backbone, ripple filtered (oracle) |" in text and "x=1/4" in text
