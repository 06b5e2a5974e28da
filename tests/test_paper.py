"""`drjax experiment paper`: the statistics and verdicts on known numbers, the naive additive
arm's model, the bad-input errors, and the quick mode end to end (with its resume)."""

import copy
import json
import math
import pathlib

import jax
import numpy as np
import pytest
from _tiny_backbone import write_tiny_weights

from drjax import cli, evaluate
from drjax.errors import ConfigError, InputError
from drjax.experiments import (
    _common,
    analysis,
    paper,
    paper_args,
    paper_more,
    paper_records,
    paper_report,
)
from drjax.models import build_model


def rows(values, *, metric="depth_error", ids=None):
    """evaluate-style per-image rows whose refined `metric` is `values` (others 1.0)."""
    ids = ids or [f"img{i}" for i in range(len(values))]
    return [{"id": i, "num_pixels": 10, **{f"refined_{m}": 1.0 for m in evaluate.METRIC_NAMES},
             f"refined_{metric}": float(v)} for i, v in zip(ids, values, strict=True)]


# --- numbers ------------------------------------------------------------------------------------

def test_the_budget_is_the_first_step_whose_last_quarter_gained_under_one_percent():
    steps = [1000, 2000, 3000, 4000, 5000, 6000, 7000, 8000]
    errors = [3.0, 2.5, 2.2, 2.0, 1.99, 1.985, 1.984, 1.984]
    curve = paper_report.choose_budget(steps, errors)
    # 4000: 3000 -> 4000 gained 9 %; 5000: 3750 (2.05) -> 1.99 gained 2.9 %; 6000: 4500 (1.995)
    # -> 1.985 gained 0.5 %.
    assert curve["budget"] == 6000 and curve["converged"]
    assert curve["quarter_gain"]["4000"] == pytest.approx((2.2 - 2.0) / 2.2)
    still_falling = paper_report.choose_budget([100, 200, 300, 400], [4.0, 3.0, 2.0, 1.0])
    assert still_falling["budget"] == 400 and not still_falling["converged"]
    with pytest.raises(ValueError, match="2 checkpoints"):
        paper_report.choose_budget([100], [1.0])


def test_a_curve_that_sits_flat_before_it_falls_is_not_converged_at_its_start():
    # The shape of M's first 8000-step curve (docs/PAPER_RUNS.md): flat to 4000, then falling as
    # the learning rate decays. Every quarter up to 4000 gained < 1 %, but only from 6000 on is
    # the error within 1 % of the lowest (2.125 * 1.01 = 2.146).
    steps = list(range(500, 8001, 500))
    errors = [2.181, 2.184, 2.179, 2.181, 2.168, 2.166, 2.174, 2.169, 2.151, 2.149, 2.147, 2.143,
              2.143, 2.126, 2.128, 2.125]
    curve = paper_report.choose_budget(steps, errors)
    assert curve["quarter_gain"]["1000"] < 0.01  # the last-quarter test alone would stop here
    assert curve["budget"] == 6000 and curve["converged"]


def test_arm_metrics_are_the_mean_and_standard_error_over_training_seeds():
    result = paper_report.arm_metrics([rows([1.0, 3.0]), rows([3.0, 5.0])])
    # Seed means 2 and 4: mean 3, SE = std(ddof=1) / sqrt(2) = sqrt(2) / sqrt(2) = 1.
    assert result["depth_error"] == pytest.approx({"mean": 3.0, "se": 1.0})
    one_seed = paper_report.arm_metrics([rows([1.0, 3.0])])["depth_error"]
    assert one_seed == pytest.approx({"mean": 2.0, "se": math.sqrt(2.0) / math.sqrt(2.0)})


def test_a_comparison_is_the_paired_difference_with_image_and_seed_noise():
    x = [rows([1.0, 2.0, 3.0, 4.0]), rows([1.2, 2.2, 3.2, 4.2])]
    y = [rows([2.0, 3.0, 4.0, 5.0]), rows([2.0, 3.0, 4.0, 5.0])]
    result = paper_report.compare(x, y)
    # Every image: X's seed mean is 0.9 below Y's; the seeds differ by 0.2 (SE 0.1), the images
    # not at all. Two seeds give that SE one degree of freedom: t(0.975, 1) = 12.706.
    assert result["difference"] == pytest.approx(-0.9)
    assert result["se"] == pytest.approx(0.1) and result["dof"] == pytest.approx(1.0)
    assert result["ci95"] == pytest.approx([-0.9 - 1.2706, -0.9 + 1.2706], abs=1e-4)
    assert result["verdict"] == "undecided at this budget" and result["metric"] == "depth_error"
    # Seeds that agree, images that vary: per-image differences -1, -1, -1, -1.2 (SE 0.05,
    # 3 degrees of freedom, t = 3.182).
    x = [rows([1.0, 2.0, 3.0, 4.0])] * 2
    y = [rows([2.0, 3.0, 4.0, 5.2])] * 2
    result = paper_report.compare(x, y)
    assert result["difference"] == pytest.approx(-1.05) and result["dof"] == pytest.approx(3.0)
    assert result["ci95"] == pytest.approx([-1.05 - 0.1591, -1.05 + 0.1591], abs=1e-4)
    assert result["verdict"] == "reproduces"
    assert paper_report.compare(y, x)["verdict"] == "does not reproduce"
    noisy = paper_report.compare([rows([1.0, 5.0, 1.0, 5.0])], [rows([3.0, 3.0, 3.0, 3.0])])
    assert noisy["difference"] == 0.0 and noisy["verdict"] == "undecided at this budget"


def test_a_comparison_pairs_seed_k_with_seed_k_when_the_arms_have_different_seeds():
    # X has seeds 0, 1, 2; Y has 0 and 2 (its seed 1 not run): only seeds 0 and 2 pair, so the
    # seeds' share comes from X0 - Y0 = -1.0 and X2 - Y2 = -0.8 (SE 0.1, one degree of freedom),
    # never from X1 against Y2. The difference is over each arm's mean of all its seeds.
    x = [rows([1.0] * 4), rows([5.0] * 4), rows([1.2] * 4)]
    y = [rows([2.0] * 4), rows([2.0] * 4)]
    result = paper_report.compare(x, y, x_seeds=[0, 1, 2], y_seeds=[0, 2])
    assert result["difference"] == pytest.approx(7.2 / 3 - 2.0)
    assert result["se"] == pytest.approx(0.1) and result["dof"] == pytest.approx(1.0)
    by_position = paper_report.compare(x, y)  # seeds 0, 1 against 0, 1: X1 - Y1 = +3.0
    assert by_position["se"] == pytest.approx(2.0)


def test_the_surface_number_is_zero_on_a_true_plane_and_grows_with_texture():
    rows_, cols = np.mgrid[0:20, 0:30].astype(np.float64)
    plane = 1.0 / (0.05 + 0.001 * rows_ + 0.0005 * cols)  # a plane: 1/Z linear in the image
    pixels = analysis.planar_pixels(plane)
    assert pixels.sum() == 18 * 28  # every pixel with four neighbours
    assert analysis.surface_error(plane, plane, pixels) == (0.0, 18 * 28)
    grid = plane * (1.0 + 0.01 * ((rows_ + cols) % 2))  # a checkerboard texture of 1 %
    total, count = analysis.surface_error(grid, plane, pixels)
    assert total / count == pytest.approx(0.04, rel=0.1)
    bent = plane.copy()
    bent[:, 15:] = plane[:, 15:] * 1.3  # a depth step: not planar around it
    assert not analysis.planar_pixels(bent)[5, 14:16].any()


def test_the_surface_pool_keeps_each_images_number_for_an_interval_over_images():
    rows_, cols = np.mgrid[0:20, 0:30].astype(np.float64)
    plane = 1.0 / (0.05 + 0.001 * rows_ + 0.0005 * cols)
    pool = analysis.SurfacePool()
    for amplitude in (0.01, 0.02, 0.03, 0.04, 0.05):  # DR halves a checkerboard texture
        texture = 1.0 + amplitude * ((rows_ + cols) % 2)
        pool({"depth_gt": plane}, {"depth_backbone": plane * texture,
                                   "depth": plane * (1.0 + (texture - 1.0) / 2)},
             np.ones(plane.shape, bool))
    summary = pool.summary()
    change = summary["per_image"]
    assert change["items"] == 5
    assert change["relative"] == pytest.approx(-0.5, rel=0.05)
    assert change["ci95"][1] < 0 < change["before"]
    assert summary["refined"] == pytest.approx(summary["backbone"] / 2, rel=0.05)
    with pytest.raises(ValueError, match="N >= 2"):
        analysis.paired_change(np.ones(1), np.ones(1))


def test_the_targets_say_met_or_not_and_the_claim_behind_each_with_its_verdict():
    backbone = [{**row, "refined_epe": 1.0, "refined_d1_3px": 0.06}
                for row in rows([2.0, 2.2, 1.8, 2.0, 2.1, 1.9])]
    m = [[{**row, "refined_epe": 1.0 + 0.01 * k, "refined_d1_3px": 0.06}
          for k, row in enumerate(rows(values))]
         for values in ([1.8, 2.0, 1.6, 1.8, 1.9, 1.7], [1.81, 1.99, 1.61, 1.8, 1.9, 1.69])]
    arms = {"M": {"rows": m, "training_seeds": [0, 1], "steps": 1, "wall_seconds": 1.0}}
    comparisons = {"M vs A": {"ci95_half_width_fraction": 0.008},
                   "M vs A_s": {"ci95_half_width_fraction": 0.004}}
    figures = {"quadratic": {"far_bins": {"beyond_m": 50.0, "bins": 50,
                                          "bins_lower_after": 42},
                             "coefficients": {"backbone": {"a": -3.7e-4},
                                              "refined": {"a": -4.2e-4}}},
               "surface": {"backbone": 0.0258, "refined": 0.0261, "planar_pixels": 100,
                           "per_image": analysis.paired_change(np.array([1.0, 1.1, 0.9]),
                                                               np.array([1.05, 1.14, 0.96]))}}
    found = paper_report.targets(backbone, arms, comparisons, figures)
    error = found["depth_error"]
    assert error["relative"] == pytest.approx(-0.1, abs=1e-3)  # -0.2 m of 2.0 m
    assert error["verdict"] == "reproduces" and error["met"] is False  # not -15.5 %
    assert found["epe"]["difference"] > 0 and found["epe"]["met"] is False  # worse everywhere
    assert found["d1_3px"]["met"] is True  # equal: not worse
    far = found["far_bins"]
    assert far["share"] == pytest.approx(0.84) and far["met"] is False  # below 90 %
    assert far["ci95"][0] > 0.5 and far["verdict"] == "reproduces"  # but most bins
    assert found["surface"]["met"] is False and found["surface"]["verdict"] == (
        "does not reproduce")
    assert found["precision"] == {"widest": 0.008, "target": 0.02, "met": True}
    assert found["quadratic"]["verdict"].startswith("does not apply")  # a concave fit
    assert paper_report._quadratic_verdict(2e-3, 1e-3) == "lower after DR (no interval)"
    assert paper_report.targets(backbone, {}, comparisons, figures) == {}
    text = "\n".join(paper_report._target_lines(found))
    assert "| Table 1: depth error | -0.200 m (-10.0 %" in text
    assert "| 42 of 50 (84 %" in text and "**not met**" in text


def test_the_naive_additive_residual_is_metres_not_rescaled_per_image():
    inputs = dict(left=np.full((1, 8, 8, 3), 0.5, np.float32),
                  right=np.full((1, 8, 8, 3), 0.5, np.float32),
                  disparity_backbone=np.full((1, 8, 8), 4.0, np.float32),
                  focal=np.array([100.0], np.float32), baseline=np.array([0.4], np.float32))
    depth = {}
    for mode in ("additive_naive", "additive"):
        model = build_model({"features": (4, 8), "mode": mode})
        params = jax.jit(model.init)(jax.random.key(0, impl="rbg"), **inputs)
        params = jax.tree_util.tree_map_with_path(  # the head outputs 0.5 everywhere
            lambda path, v: v + 0.5 if "residual_head" in str(path) and "bias" in str(path)
            else v, params)
        depth[mode] = {k: float(jax.jit(model.apply)(params, **dict(inputs, baseline=b))["depth"]
                                .mean()) for k, b in (("1x", inputs["baseline"]),
                                                      ("2x", 2 * inputs["baseline"]))}
    # Z_a = 100 * 0.4 / 4 = 10 m: naive adds 0.5 m on both cameras, the rescaled one 0.5 Z_a.
    assert depth["additive_naive"] == pytest.approx({"1x": 10.5, "2x": 20.5})
    assert depth["additive"] == pytest.approx({"1x": 15.0, "2x": 30.0})


# --- bad input ----------------------------------------------------------------------------------

@pytest.mark.parametrize("argv, message", [
    (["--budget", "lots"], "neither a positive step count nor 'auto'; choose N"),
    (["--budget", "0"], "choose N (optimizer steps, e.g. 4000) or auto"),
    (["--arms", "M,B"], "--arms: no arm named 'B'; choose from M, A, A_s, O, O+M"),
    (["--quick", "--publish", "docs"], "smoke run of the pipeline, not results; it does not"),
    (["--training-seeds", "0"], "--training-seeds must be >= 1"),
    (["--training-seeds", "2,B=3"], "--training-seeds: 'B=3' is not K or ARM=K"),
    (["--training-seeds", "2,M=3", "--runs", "A:2"], "SEED from 0 to the arm's seeds - 1"),
    (["--runs", "M:2"], "--runs: 'M:2' is not ARM:SEED; choose ARM from M, A, A_s, O, O+M and "
     "SEED from 0 to 1"),
    (["--runs", "B:0,A:1"], "--runs: 'B:0' is not ARM:SEED"),
    (["--runs", "M:0", "--arms", "M"], "--runs and --arms both choose what trains"),
])
def test_bad_input_is_one_clear_error_listing_the_choices(tmp_path, capsys, argv, message):
    code = cli.main(["experiment", "paper", "--out", str(tmp_path / "out"), *argv])
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.startswith("drjax experiment: error:")
    assert not (tmp_path / "out" / "runs").exists()  # refused before any work


def test_parse_runs_keeps_the_grid_order():
    assert paper_args.parse_runs("O+M:1, M:0,A:1", 2) == (("M", 0), ("A", 1), ("O+M", 1))
    assert paper_args.parse_runs("budget", 2) == () and paper_args.parse_runs(None, 2) is None
    # O+M:1 trains on O:1's disparities: asking for it trains (and records) O:1 too.
    setup = paper.Paper(out="unused", runs=paper_args.parse_runs("O+M:1,A:0", 2))
    assert setup.selected() == {("A", 0), ("O+M", 1), ("O", 1)}


def test_training_seeds_grow_per_arm_where_a_comparison_needs_them():
    assert paper_args.parse_training_seeds("2") == dict.fromkeys(paper.ARMS, 2)
    assert paper_args.parse_training_seeds(3) == dict.fromkeys(paper.ARMS, 3)
    counts = paper_args.parse_training_seeds("2,M=3,A=3")
    assert counts == {"M": 3, "A": 3, "A_s": 2, "O": 2, "O+M": 2}
    assert paper_args.parse_training_seeds("M=3") == {**dict.fromkeys(paper.ARMS, 2), "M": 3}
    assert paper_args.parse_training_seeds(counts) == counts
    for bad, message in (("2,B=3", "'B=3' is not K or ARM=K"), ("M=3,2", "'2' is not K"),
                         ("x", "ARM among M, A, A_s, O, O+M"), ("2,M=0", "must be >= 1"),
                         ("O+M=3", "O+M:k trains on O:k's disparities")):
        with pytest.raises(ConfigError) as caught:
            paper_args.parse_training_seeds(bad)
        assert message in str(caught.value), (bad, str(caught.value))
    # The grid holds each arm's own seeds; --runs accepts seed 2 of M and A only.
    setup = paper.Paper(out="unused", training_seeds="2,M=3,A=3")
    assert ("M", 2) in setup.grid() and ("A", 2) in setup.grid()
    assert ("A_s", 2) not in setup.grid() and len(setup.grid()) == 12
    assert paper_args.parse_runs("A:2,M:2", "2,M=3,A=3") == (("M", 2), ("A", 2))
    with pytest.raises(ConfigError, match="A_s 2"):
        paper_args.parse_runs("A_s:2", "2,M=3,A=3")


def test_records_name_no_machine_path_and_keep_the_rows():
    rows_ = rows([1.0, 2.5])
    assert paper_records.expand_rows(paper_records.compact_rows(rows_)) == rows_
    elsewhere = "/" + "/".join(("elsewhere", "me", "w"))  # built from parts: no path in a file
    text = paper_records.portable({"command": "drjax experiment paper --out /tmp/x/out --arms M",
                            "n": [1.5, elsewhere]})
    assert text == {"command": "drjax experiment paper --out out --arms M", "n": [1.5, "w"]}


def test_parse_arms_keeps_the_arm_order_and_the_budget_takes_auto():
    assert paper_args.parse_arms("O+M, M") == ("M", "O+M")
    assert paper_args.parse_arms(None) == paper.ARMS
    assert paper_args.parse_budget("auto") == "auto" and paper_args.parse_budget("4000") == 4000
    with pytest.raises(ConfigError):
        paper_args.parse_budget("4000.5")


def test_a_run_folder_of_another_recipe_is_refused_naming_the_difference(tmp_path):
    recipe = {"arm": "M", "steps": 4000, "backbone_weights": "abc", "config_hash": "1"}
    paper_records.require_recipe(tmp_path, recipe)
    paper_records.require_recipe(tmp_path, dict(recipe))  # the same recipe: accepted
    with pytest.raises(InputError) as caught:
        paper_records.require_recipe(tmp_path,
                                     {**recipe, "backbone_weights": "def", "steps": 2000})
    text = str(caught.value)
    assert "backbone_weights: 'abc' there, 'def' now" in text
    assert "steps: 4000 there, 2000 now" in text
    assert str(tmp_path) in text and "config_hash" not in text


def test_every_refiner_arm_trains_a_group_normalised_unet_and_the_shipped_network_keeps_none():
    setup = paper.Paper(out="unused")
    for arm, mode in paper.REFINER_MODES.items():
        config = setup.refiner_config(mode, seed=0, steps=100, data_dir="")
        assert config.model.normalization == "group", arm
        assert config.model.mode == mode
    # The recipe's hash moves with it, so a run folder of the old recipe is refused, not mixed in.
    old = setup.refiner_config("multiplicative", seed=0, steps=100, data_dir="",
                               extra=["model.normalization=none"])
    assert paper.config_hash(old) != paper.config_hash(config)
    # The shipped refiner's network (configs/synthetic_paper.py itself) keeps its own.
    assert _common.load_config(paper.REFINER_CONFIG).model.normalization == "none"


# --- the quick mode end to end ------------------------------------------------------------------

@pytest.fixture(scope="module")
def quick(tmp_path_factory):
    """The whole pipeline, every arm and the auto budget, on a tiny random backbone at 48x96."""
    root = tmp_path_factory.mktemp("paper")
    weights = write_tiny_weights(root / "weights")
    argv = ["experiment", "paper", "--out", str(root / "out"), "--quick", "--height", "48",
            "--width", "96", "--backbone-checkpoint", str(weights)]
    assert cli.main(argv) == 0
    return {"root": root, "out": root / "out", "argv": argv,
            "report": json.loads((root / "out" / "paper_comparisons.json").read_text())}


def test_a_comparison_is_precise_enough_when_its_interval_is_within_two_percent_of_the_backbone():
    comparison = {"ci95": [-0.10, -0.02]}  # half-width 0.04 m
    assert paper_report.precision(comparison, 2.0) == {"ci95_half_width_fraction":
                                                       pytest.approx(0.02), "precise": True}
    assert paper_report.precision(comparison, 1.0)["precise"] is False
    # In the report: one image set, M 0.3 below A on average with a wide spread, backbone 2 m.
    backbone = rows([2.0] * 4)
    wide = paper_report.comparisons_json(
        sealed={"seeds": [1000], "pairs": 4}, backbone_rows=backbone,
        arms={arm: {"rows": [rows(values)], "training_seeds": [0], "steps": 1,
                    "wall_seconds": 1.0}
              for arm, values in (("M", [1.0, 2.4, 1.0, 2.4]), ("A", [2.0, 2.0, 2.0, 2.0]))})
    result = wide["comparisons"]["M vs A"]
    assert result["difference"] == pytest.approx(-0.3)
    assert result["ci95_half_width_fraction"] > paper_report.PRECISION
    assert result["precise"] is False
    details = {"command": "drjax experiment paper", "machine": "test", "quick": False,
               "budget": None, "learning_rate": None, "seeds": {"training": 110,
                                                                 "validation": [100]},
               "backbone_weights": "0"}
    assert "**Not met** by M vs A" in paper_report.markdown(wide, details)


def test_a_comparison_with_an_arm_short_of_seeds_is_provisional():
    backbone = rows([2.0] * 4)
    arm = {"steps": 1, "wall_seconds": 1.0}
    arms = {"M": {**arm, "rows": [rows([1.0, 1.1, 0.9, 1.0]), rows([1.1, 1.2, 1.0, 1.1])],
                  "training_seeds": [0, 1]},
            "A": {**arm, "rows": [rows([1.5, 1.6, 1.4, 1.5])], "training_seeds": [0]},
            "A_s": {**arm, "rows": [rows([1.5, 1.6, 1.4, 1.5]), rows([1.6, 1.5, 1.5, 1.4])],
                    "training_seeds": [0, 1]}}
    report = paper_report.comparisons_json(sealed={"seeds": [1000], "pairs": 4},
                                           backbone_rows=backbone, arms=arms,
                                           missing={"A": [1], "O": [0, 1]})
    assert report["comparisons"]["M vs A"]["provisional"] == {"A": {"training_seeds": 1,
                                                                    "of": 2}}
    assert "provisional" not in report["comparisons"]["M vs A_s"]
    details = {"command": "c", "machine": "m", "quick": False, "budget": None,
               "learning_rate": None, "seeds": {"training": 110, "validation": [100]},
               "backbone_weights": "0"}
    text = paper_report.markdown(report, details)
    assert "reproduces (provisional: A has 1 of 2 training seeds) |" in text
    assert "A provisional verdict may still move" in text


def test_m_ships_when_it_is_within_noise_of_the_shipped_refiner_or_better():
    shipped = rows([1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    for name, values, ships in (
            ("better", [0.9, 1.9, 2.9, 3.9, 4.9, 5.9], True),
            ("a tie in the noise", [1.2, 1.8, 3.2, 3.8, 5.2, 5.8], True),
            ("worse beyond noise", [1.3, 2.2, 3.3, 4.2, 5.3, 6.2], False)):
        m_rows = [{**row, "backbone_depth_error": 7.0} for row in rows(values)]
        decision = paper_report.ship_decision(m_rows, shipped)
        assert decision["ship"] is ships, name
        assert decision["means"]["M"] == pytest.approx(np.mean(values))
        assert decision["means"]["shipped"] == pytest.approx(3.5)
        assert decision["means"]["backbone"] == pytest.approx(7.0)
    details = {"command": "c", "machine": "m", "quick": False, "budget": None,
               "learning_rate": None, "seeds": {"training": 110, "validation": [100]},
               "backbone_weights": "0",
               "ship": {**decision, "m_seed": 1, "validation": {"seed": 100, "pairs": 6}}}
    report = paper_report.comparisons_json(sealed={"seeds": [1000], "pairs": 6},
                                           backbone_rows=shipped, arms={})
    text = paper_report.markdown(report, details)
    assert "arm M seed 1 " in text and "**the shipped refiner stays**" in text


def numbers(tree):
    if isinstance(tree, dict):
        return [v for value in tree.values() for v in numbers(value)]
    if isinstance(tree, list):
        return [v for value in tree for v in numbers(value)]
    return [tree]


@pytest.mark.slow
def test_quick_mode_writes_the_json_with_exactly_the_issue_keys(quick):
    report = copy.deepcopy(quick["report"])
    assert set(report) == {"sealed", "backbone", "arms", "comparisons", "shipping", "targets"}
    found = report.pop("targets")  # drjax's extension: the issue's targets, met or not
    assert {"depth_error", "epe", "d1_3px", "precision"} <= set(found)
    assert all(isinstance(target["met"], bool) for name, target in found.items()
               if name != "quadratic")  # a claim of the paper's, not one of the issue's targets
    assert found["depth_error"]["verdict"] in paper_report.VERDICTS
    shipping = report.pop("shipping")  # drjax's extension: item 4's decision, on validation
    assert set(shipping) == {"comparison", "means", "ship", "m_seed", "validation"}
    assert isinstance(shipping.pop("ship"), bool) and shipping["m_seed"] == 0
    more = report["sealed"].pop("more")  # drjax's extension: the more sealed pairs' use
    assert more == {"sets": [{"seed": 1001, "pairs": 3}, {"seed": 1002, "pairs": 2}],
                    "pairs": sum(paper.QUICK.more_pairs), "comparisons": ["M vs O"]}
    assert report["sealed"] == {"seeds": [1000], "pairs": paper.QUICK.sealed_pairs}
    assert set(report["arms"]) == set(paper.ARMS)
    for arm in report["arms"].values():
        assert set(arm) == {"training_seeds", "steps", "wall_seconds", "metrics"}
        assert arm["training_seeds"] == [0, 1] and arm["steps"] >= 1
        assert set(arm["metrics"]) == set(evaluate.METRIC_NAMES)
        assert all(set(m) == {"mean", "se"} for m in arm["metrics"].values())
    assert set(report["backbone"]) == {"metrics"}
    assert set(report["comparisons"]) == {"M vs A", "M vs A_s", "M vs O", "O+M vs O"}
    on_more = report["comparisons"]["M vs O"]
    alone = on_more.pop("sealed_only")  # M vs O on the sealed set and the more pairs together
    assert on_more["pairs"] == paper.QUICK.sealed_pairs + sum(paper.QUICK.more_pairs)
    assert alone["pairs"] == paper.QUICK.sealed_pairs
    assert on_more["sealed_seeds"] == [1000, 1001, 1002]
    for comparison in report["comparisons"].values():
        assert set(comparison) == {"metric", "difference", "se", "ci95", "verdict",
                                   "ci95_half_width_fraction", "precise", "dof", "pairs",
                                   "sealed_seeds"}
        assert comparison["verdict"] in paper_report.VERDICTS
        assert isinstance(comparison.pop("precise"), bool)
        low, high = comparison["ci95"]
        assert low <= comparison["difference"] <= high
        del comparison["verdict"], comparison["metric"]
    values = numbers(report)
    assert values and all(isinstance(v, int | float) and math.isfinite(v) for v in values)


@pytest.mark.slow
def test_quick_mode_says_it_is_a_smoke_run_and_draws_the_figures(quick):
    text = (quick["out"] / "PAPER.md").read_text()
    assert paper.SMOKE_LABEL in text
    for line in ("| M vs A:", "Budget:", "O's learning rate:", "Fig. 2", "Surface number",
                 "Cross-calibration", "Shipping (validation seed 100"):
        assert line in text
    for name in ("quadratic.png", "shading.png"):
        assert (quick["out"] / "paper" / name).read_bytes()[:4] == b"\x89PNG"
    record = json.loads((quick["out"] / "runs" / "M" / "seed0" / "run.json").read_text())
    assert record["steps"] >= 1 and record["wall_seconds"] > 0 and record["sessions"][0]["machine"]


@pytest.mark.slow
def test_the_same_command_again_resumes_without_training(quick, monkeypatch):
    from drjax.experiments import _common

    def no_training(*args, **kwargs):
        raise AssertionError("the rerun trained")

    monkeypatch.setattr(_common, "train", no_training)
    assert cli.main(quick["argv"]) == 0
    again = json.loads((quick["out"] / "paper_comparisons.json").read_text())
    assert again == quick["report"]


@pytest.mark.slow
def test_a_rerun_with_another_budget_is_refused_naming_the_run(quick, capsys):
    argv = [a for a in quick["argv"]] + ["--budget", "3", "--arms", "A"]
    assert cli.main(argv) == 2
    err = capsys.readouterr().err
    assert "holds a run made with another recipe" in err and "steps:" in err
    assert "A" in err and "seed0" in err


@pytest.fixture(scope="module")
def recorded(quick):
    """The quick run's finished runs recorded (--records) from its --out, without training."""
    records = quick["root"] / "records"
    assert cli.main([*quick["argv"], "--records", str(records)]) == 0
    return {"records": records,
            "report": json.loads((quick["out"] / "paper_comparisons.json").read_text())}


def no_training(monkeypatch):
    from drjax.experiments import _common

    def refuse(*args, **kwargs):
        raise AssertionError("trained although the run is recorded")

    monkeypatch.setattr(_common, "train", refuse)


def fresh(quick, records, out, *more):
    argv = [*quick["argv"], "--records", str(records), *more]
    argv[argv.index("--out") + 1] = str(out)
    return argv


@pytest.mark.slow
def test_a_finished_run_leaves_a_small_portable_record(quick, recorded):
    records = recorded["records"]
    for arm in ("M", "A", "A_s", "O", "O_plus_M"):
        for seed in (0, 1):
            folder = records / arm / f"seed{seed}"
            run = json.loads((folder / "run.json").read_text())
            assert run["steps"] >= 1 and run["wall_seconds"] > 0 and run["machine"]
            assert run["recipe_hash"] and run["backbone_weights"] and run["quick"]
            table = json.loads((folder / "sealed.json").read_text())["table"]
            assert len(table["ids"]) == paper.QUICK.sealed_pairs
    for name in ("budget/curve.json", "backbone/sealed.json", "O/learning_rate.json",
                 "M/figures.json"):
        assert (records / name).is_file()
    for path in records.rglob("*"):
        if path.is_file():
            assert path.stat().st_size < 300_000, path
            assert str(quick["root"]) not in path.read_text(), path  # no machine's path
    # The tables now come from the records (scores to 7 digits): the same numbers.
    def floats(report):
        return [v for v in numbers(report) if isinstance(v, float)]

    assert floats(recorded["report"]) == pytest.approx(floats(quick["report"]), rel=1e-5,
                                                     abs=1e-5)


@pytest.mark.slow
def test_a_fresh_out_with_the_same_records_skips_every_recorded_run(quick, recorded,
                                                                    tmp_path, monkeypatch):
    no_training(monkeypatch)
    out = tmp_path / "new-session"
    assert cli.main(fresh(quick, recorded["records"], out, "--runs", "M:1,O+M:0")) == 0
    report = json.loads((out / "paper_comparisons.json").read_text())
    assert report == recorded["report"] and "not_run_yet" not in report
    assert not (out / "runs" / "M").exists() and not (out / "data").exists()
    assert "Fig. 2" in (out / "PAPER.md").read_text()


@pytest.mark.slow
def test_m_and_o_are_recorded_on_the_more_sealed_pairs_and_a_remade_run_is_checked(
        quick, recorded, tmp_path):
    import shutil

    records = tmp_path / "records"
    shutil.copytree(recorded["records"], records)
    sets = list(zip((1001, 1002), paper.QUICK.more_pairs, strict=True))
    for more_seed, pairs in sets:
        key = {"seed": more_seed, "pairs": pairs, "max_depth": 100.0}
        for arm, scored in (("M", True), ("O", True), ("A", False), ("O_plus_M", False)):
            for seed in (0, 1):
                rows = paper_more.recorded_rows(records / arm / f"seed{seed}", key)
                assert (rows is not None and len(rows) == pairs) is scored, arm
        assert len(paper_more.recorded_rows(records / "backbone", key)) == pairs
    assert paper_more.more_file(1001) == paper_more.MORE_FILE != paper_more.more_file(1002)
    # M:1's weights gone (a new session keeps only the records), the second set of more pairs
    # added after it was recorded: --runs M:1 trains it again from its recipe, checks it
    # against its record and scores that set alone, the first set's scores kept as they were.
    first = (records / "M" / "seed1" / paper_more.MORE_FILE).read_text()
    (records / "M" / "seed1" / paper_more.more_file(1002)).unlink()
    out = tmp_path / "out"
    assert cli.main(fresh(quick, records, out, "--runs", "M:1")) == 0
    assert (out / "runs" / "M" / "seed1" / "train").is_dir() and not (out / "runs" / "A").exists()
    assert (records / "M" / "seed1" / paper_more.MORE_FILE).read_text() == first
    text = (records / "M" / "seed1" / paper_more.more_file(1002)).read_text()
    assert len(text.splitlines()) < 20  # one line per column, as sealed.json
    written = json.loads(text)
    assert written["remade"]["images"] == paper.QUICK.sealed_pairs
    assert written["remade"]["max_abs_difference"] < 1e-3  # the same recipe, the same seeds
    report = json.loads((out / "paper_comparisons.json").read_text())
    again, before = (r["comparisons"]["M vs O"] for r in (report, recorded["report"]))
    assert again["pairs"] == before["pairs"] == \
        paper.QUICK.sealed_pairs + sum(paper.QUICK.more_pairs)
    assert again["difference"] == pytest.approx(before["difference"], abs=1e-4)


def test_a_comparison_on_more_sealed_pairs_merges_the_sets_or_says_not_scored():
    backbone = rows([2.0] * 4)
    arms = {arm: {"rows": [rows(values)], "training_seeds": [0], "steps": 1,
                  "wall_seconds": 1.0}
            for arm, values in (("M", [1.0, 2.0, 1.0, 2.0]), ("O", [1.5, 1.5, 1.5, 1.5]))}

    def two_sets(first, second):
        return paper_more.joined([(1001, rows(first)), (1002, rows(second))])

    more = {"sets": [{"seed": 1001, "pairs": 4}, {"seed": 1002, "pairs": 2}],
            "backbone_rows": two_sets([4.0] * 4, [4.0] * 2),
            "arms": {"M": [two_sets([1.0] * 4, [1.0, 1.0])],
                     "O": [two_sets([2.0] * 4, [2.0, 2.0])]}}
    report = paper_report.comparisons_json(sealed={"seeds": [1000], "pairs": 4},
                                           backbone_rows=backbone, arms=arms, more=more)
    both = report["comparisons"]["M vs O"]
    # The same ids in all three sets, told apart: 10 images, differences -.5 +.5 -.5 +.5 on
    # the sealed set, then -1 x 6.
    assert both["pairs"] == 10 and both["sealed_seeds"] == [1000, 1001, 1002]
    assert both["difference"] == pytest.approx(-0.6)
    assert both["sealed_only"]["difference"] == pytest.approx(0.0)
    assert both["sealed_only"]["pairs"] == 4
    # The precision's reference is the backbone on the same 10 images: 3.2 m, not 2.
    half = 0.5 * (both["ci95"][1] - both["ci95"][0])
    assert both["ci95_half_width_fraction"] == pytest.approx(half / 3.2)
    assert report["sealed"]["more"] == {
        "sets": [{"seed": 1001, "pairs": 4}, {"seed": 1002, "pairs": 2}], "pairs": 6,
        "comparisons": ["M vs O"]}
    text = paper_report.markdown(report, {"command": "c", "machine": "m", "quick": False,
                                          "budget": None, "learning_rate": None,
                                          "seeds": {"training": 110, "validation": [100]},
                                          "backbone_weights": "0", "ship": None})
    assert "| M vs O: " in text and "(10 pairs)" in text and "On the 4 alone: +0.000 m" in text
    assert "6 more, 4 of seed 1001 and 2 of seed 1002" in text
    # A set not scored: joined says so, whatever the others.
    assert paper_more.joined([(1001, rows([1.0])), (1002, None)]) is None
    # O not scored on them yet: the sealed set alone, said so.
    more["arms"]["O"] = [None]
    report = paper_report.comparisons_json(sealed={"seeds": [1000], "pairs": 4},
                                           backbone_rows=backbone, arms=arms, more=more)
    alone = report["comparisons"]["M vs O"]
    assert alone["pairs"] == 4 and alone["more_pairs"] == "not scored yet"
    assert alone["difference"] == pytest.approx(0.0) and "sealed_only" not in alone


@pytest.mark.slow
def test_a_record_of_other_backbone_weights_is_refused_naming_it(quick, recorded, tmp_path,
                                                                 capsys):
    import shutil

    records = tmp_path / "records"
    shutil.copytree(recorded["records"], records)
    path = records / "A" / "seed1" / "recipe.json"
    recipe = json.loads(path.read_text())
    weights, recipe["backbone_weights"] = recipe["backbone_weights"], "0000"
    path.write_text(json.dumps(recipe))
    assert cli.main(fresh(quick, records, tmp_path / "out", "--runs", "M:0")) == 2
    err = capsys.readouterr().err
    assert "holds a record made with another recipe" in err
    assert f"backbone_weights: '0000' there, '{weights}' now" in err
    assert str(records / "A" / "seed1") in err


@pytest.mark.slow
def test_an_unfinished_grid_says_not_run_yet(quick, recorded, tmp_path, monkeypatch):
    import shutil

    records = tmp_path / "records"
    shutil.copytree(recorded["records"], records)
    shutil.rmtree(records / "A" / "seed1")
    shutil.rmtree(records / "O_plus_M")
    no_training(monkeypatch)
    out = tmp_path / "out"
    assert cli.main(fresh(quick, records, out, "--runs", "M:0")) == 0
    report = json.loads((out / "paper_comparisons.json").read_text())
    assert report["not_run_yet"] == {"runs": {"A": [1], "O+M": [0, 1]},
                                     "comparisons": ["O+M vs O"]}
    assert report["arms"]["A"]["training_seeds"] == [0] and "O+M" not in report["arms"]
    assert report["comparisons"]["M vs A"]["provisional"] == {"A": {"training_seeds": 1,
                                                                    "of": 2}}
    text = (out / "PAPER.md").read_text()
    assert "| O+M (not run yet: seeds 0, 1) |" in text and "seed 1 not run yet" in text
    assert "| O+M vs O: " in text and "| not run yet | | | not run yet |" in text
    assert "**The grid is not finished**" in text


@pytest.mark.slow
def test_status_reads_where_the_grid_stands_without_training_or_writing(
        quick, recorded, tmp_path, monkeypatch, capsys):
    import shutil

    records = tmp_path / "records"
    shutil.copytree(recorded["records"], records)
    shutil.rmtree(records / "A" / "seed1")
    shutil.rmtree(records / "O_plus_M")
    no_training(monkeypatch)
    steps = recorded["report"]["arms"]["M"]["steps"]
    elsewhere = tmp_path / "elsewhere"  # a session's --out with A:1 half trained
    checkpoints = elsewhere / "runs" / "A" / "seed1" / "train" / "checkpoints"
    (checkpoints / "1").mkdir(parents=True)
    (checkpoints / "2.orbax-checkpoint-tmp-1").mkdir()  # a save in progress is not a step
    (checkpoints.parent / "metrics.jsonl").write_text('{"step": 1}\n{"step": 2}\n{"st')
    started = elsewhere / "runs" / "O_plus_M" / "seed1"  # trained, no checkpoint saved yet
    started.mkdir(parents=True)
    (started / "run.json").write_text("{}")
    capsys.readouterr()
    assert cli.main(fresh(quick, records, elsewhere, "--status")) == 0
    text = capsys.readouterr().out
    table = json.loads((records / "M" / "seed0" / "sealed.json").read_text())["table"]
    m0 = sum(table["columns"]["refined_depth_error"]) / len(table["ids"])
    assert f"| M:0 | recorded: {m0:.3f} m, " in text
    assert steps > 2
    assert f"| A:1 | training: checkpoint 1 of {steps} steps, logged step 2 |" in text
    assert "| O+M:0 | not started |" in text
    assert f"| O+M:1 | training: no checkpoint yet of {steps} steps |" in text
    assert text.startswith(f"budget: {steps} steps (recorded)\nO's learning rate: ")
    # It wrote nothing, not even the folder lock a training takes.
    assert sorted(p.name for p in elsewhere.rglob("*")) == sorted(
        ["runs", "A", "seed1", "train", "checkpoints", "1", "2.orbax-checkpoint-tmp-1",
         "metrics.jsonl", "O_plus_M", "seed1", "run.json"])


def test_status_gives_a_training_runs_pace_from_two_checkpoints_of_its_open_session(tmp_path):
    import os

    from drjax.experiments import paper_status

    run = tmp_path / "O_lr0.0001" / "seed0"
    for step in (250, 500):
        (run / "train" / "checkpoints" / str(step)).mkdir(parents=True)
    os.utime(run / "train" / "checkpoints" / "250", (1000.0, 1000.0))
    os.utime(run / "train" / "checkpoints" / "500", (1500.0, 1500.0))
    session = {"started": 900.0, "seconds": None, "finished": False}
    (run / "run.json").write_text(json.dumps({"sessions": [session]}))
    entry = paper_status._run_state(run, 1000, now=1600.0)
    assert entry["seconds_per_step"] == pytest.approx(2.0)  # 500 s over 250 steps
    assert entry["seconds_left"] == pytest.approx(500 * 2.0 - 100.0)
    assert paper_status._describe(entry) == (
        "training: checkpoint 500 of 1000 steps, 2.0 s/step, about 15 min left")
    # The first checkpoint from an earlier session: the gap would count the time between them.
    (run / "run.json").write_text(json.dumps({"sessions": [{**session, "started": 1200.0}]}))
    assert "seconds_per_step" not in paper_status._run_state(run, 1000, now=1600.0)


def test_regenerated_results_pages_keep_the_paper_section_and_the_seeds(tmp_path):
    from drjax.experiments import results

    page = tmp_path / "RESULTS.md"
    section = "## The paper's comparisons\n\n| M vs A | reproduces |"
    page.write_text(paper_report.replace_section("# old\n\n## Seeds\n\n| sealed | 1000 |\n",
                                                 section))
    assert paper_report.published_section(page.read_text()) == section
    text = results._keep_targets(page, "# drjax results\n\nnew numbers\n")
    assert text.startswith("# drjax results\n\nnew numbers")
    assert paper_report.published_section(text) == section
    assert "## Seeds\n\n| sealed | 1000 |" in text
    again = paper_report.replace_section(text, "## The paper's comparisons\n\nnew")
    assert again.count(paper_report.START) == 1 and "| M vs A |" not in again


def test_the_old_module_name_is_an_alias_of_the_renamed_one():
    from drjax.experiments import default, embedded
    from drjax.experiments.default import Setup

    assert default is embedded and Setup is embedded.Setup


@pytest.mark.slow
def test_learning_rate_candidates_are_recorded_one_by_one_so_a_killed_choice_resumes(
        quick, tmp_path, monkeypatch, capsys):
    import dataclasses

    monkeypatch.setattr(paper, "QUICK", dataclasses.replace(paper.QUICK,
                                                            learning_rates=(1e-4, 3e-4)))
    trained, real_train = [], _common.train

    def killed_at_the_second_candidate(config, workdir, *args, **kwargs):
        trained.append(str(workdir))
        if "O_lr0.0003" in str(workdir):
            raise KeyboardInterrupt  # the session ends while the second candidate trains
        return real_train(config, workdir, *args, **kwargs)

    monkeypatch.setattr(_common, "train", killed_at_the_second_candidate)
    records = tmp_path / "records"
    assert cli.main(fresh(quick, records, tmp_path / "first", "--runs", "O:0")) == 130
    first = json.loads((records / "O" / "lr0.0001" / "validation.json").read_text())
    assert math.isfinite(first["depth_error"])
    assert not (records / "O" / "lr0.0003").exists()
    assert not (records / "O" / "learning_rate.json").exists()

    trained.clear()
    monkeypatch.setattr(_common, "train", lambda config, workdir, *a, **k: (
        trained.append(str(workdir)), real_train(config, workdir, *a, **k))[1])
    assert cli.main(fresh(quick, records, tmp_path / "next-session", "--runs", "O:0")) == 0
    # The next session trains the second candidate, and the first only again if it won (O:0 is
    # seed 0 of the chosen rate, and its weights did not survive the session).
    choice = json.loads((records / "O" / "learning_rate.json").read_text())
    assert choice["metrics"]["0.0001"] == pytest.approx(first)
    assert any("O_lr0.0003" in path for path in trained)
    assert any("O_lr0.0001" in path for path in trained) == (choice["chosen"] == 1e-4)


def test_the_learning_rate_candidates_train_a_quarter_of_the_budget_and_o0_the_whole(
        tmp_path):
    full = paper.Paper(out=tmp_path / "full")
    assert full.sweep_steps(6500) == 1625 and full.rate_key(6500)["sweep_steps"] == 1625
    assert paper.Paper(out=tmp_path / "quick", quick=True).sweep_steps(8) == 8


@pytest.mark.slow
def test_a_shortened_sweep_trains_o0_again_at_the_whole_budget(quick, tmp_path, monkeypatch):
    import dataclasses

    monkeypatch.setattr(paper, "QUICK", dataclasses.replace(paper.QUICK, sweep_fraction=2))
    trained, real_train = [], _common.train
    monkeypatch.setattr(_common, "train", lambda config, workdir, *a, **k: (
        trained.append((pathlib.Path(workdir).parent.parent.name, int(config.train.steps))),
        real_train(config, workdir, *a, **k))[1])
    records = tmp_path / "records"
    assert cli.main(fresh(quick, records, tmp_path / "out", "--runs", "O:0")) == 0
    budget = json.loads((records / "O" / "seed0" / "run.json").read_text())["steps"]
    assert ("O_sweep_lr0.0001", budget // 2) in trained
    assert ("O_lr0.0001", budget) in trained
    choice = json.loads((records / "O" / "learning_rate.json").read_text())
    assert choice["sweep_steps"] == budget // 2 and choice["steps"] == budget
    assert json.loads((records / "O" / "lr0.0001" / "run.json").read_text())["steps"] == \
        budget // 2


def test_the_page_shows_the_whole_grid_command_without_runs():
    shown = paper_report.whole_grid_command(
        "drjax experiment paper --out ../runs/paper/out --publish docs/learned --budget auto "
        "--runs A:1")
    assert shown == ("drjax experiment paper --out ../runs/paper/out --publish docs/learned "
                     "--budget auto")
    assert paper_report.whole_grid_command("drjax experiment paper --runs=M:0 --quick") == \
        "drjax experiment paper --quick"


def test_the_precision_line_names_the_comparisons_not_run_yet():
    from drjax import evaluate

    one = {"mean": 2.0, "se": 0.05}
    report = {"sealed": {"pairs": 4, "seeds": [1000]}, "arms": {},
              "backbone": {"metrics": {name: one for name in evaluate.METRIC_NAMES}},
              "comparisons": {"M vs A": {"difference": -0.02, "se": 0.005,
                                         "ci95": [-0.03, -0.01], "verdict": "reproduces",
                                         "ci95_half_width_fraction": 0.005, "precise": True}}}
    details = {"quick": True, "command": "drjax experiment paper --quick", "machine": "m",
               "seeds": {"training": 110, "validation": [100, 101]}, "backbone_weights": "x",
               "budget": None, "learning_rate": None, "ship": None}
    line = next(line for line in paper_report.markdown(report, details).splitlines()
                if line.startswith("Precision target"))
    assert line.endswith("Met by every comparison run so far; M vs A_s, M vs O, O+M vs O "
                         "not run yet.")


def test_a_killed_session_counts_up_to_the_last_write_in_its_workdir(tmp_path):
    import os
    import time

    workdir = tmp_path / "train"
    (workdir / "checkpoints").mkdir(parents=True)
    started = time.time() - 1000.0
    last = workdir / "checkpoints" / "step_250"
    last.write_text("x")
    os.utime(last, (started + 600.0, started + 600.0))
    record = {"wall_seconds": 50.0, "sessions": [
        {"seconds": 50.0, "finished": False},                        # closed by its own finally
        {"started": started, "seconds": None, "finished": False}]}   # killed (SIGKILL)
    assert paper.close_killed_sessions(record, workdir)
    assert record["sessions"][1]["seconds"] == pytest.approx(600.0, abs=1.0)
    assert record["sessions"][1]["killed"] and record["sessions"][0]["seconds"] == 50.0
    assert record["wall_seconds"] == pytest.approx(650.0, abs=1.0)
    assert not paper.close_killed_sessions(record, workdir)  # nothing open any more
    # a session killed before it wrote anything adds nothing
    fresh = {"wall_seconds": 0.0, "sessions": [{"started": time.time(), "seconds": None}]}
    assert paper.close_killed_sessions(fresh, workdir) and fresh["wall_seconds"] == 0.0


def test_a_session_is_on_record_before_it_trains_so_a_kill_leaves_it_open(tmp_path, monkeypatch):
    import types

    seen = {}

    def train(config, workdir):  # what a SIGKILL during training would leave on disk
        seen["record"] = json.loads((tmp_path / "run" / "run.json").read_text())

    monkeypatch.setattr(_common, "train", train)
    monkeypatch.setattr(_common, "finished", lambda workdir, steps: None)
    setup = paper.Paper(out=tmp_path, command="drjax experiment paper --runs M:0")
    config = types.SimpleNamespace(train=types.SimpleNamespace(steps=5))
    setup.train(tmp_path / "run", config, {"arm": "M", "steps": 5})
    (open_session,) = seen["record"]["sessions"]
    assert open_session["seconds"] is None and open_session["started"] > 0
    done = json.loads((tmp_path / "run" / "run.json").read_text())
    (session,) = done["sessions"]
    assert session["finished"] and session["seconds"] >= 0 and done["steps"] == 5
