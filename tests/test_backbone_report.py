"""The learned backbone's targets table (drjax.backbone_report) and `drjax backbone evaluate
--publish`, which writes it into a markdown page such as docs/RESULTS.md."""

import contextlib
import io
import json

import cv2
import pytest
from _tiny_backbone import write_tiny_weights

from drjax import backbone_report as report
from drjax import cli
from drjax.experiments.results import _keep_targets


def heldout(learned_epe, learned_d1, sgbm_epe=4.5, sgbm_d1=0.12):
    return {"synthetic": {
        "num_images": 40, "data": {"size": [192, 384]},
        "protocol": {"max_depth": 100.0, "per_image_means": True},
        "learned": {"epe": learned_epe, "d1_3px": learned_d1, "d1_1px": 0.2, "depth_error": 4.0},
        "sgbm": {"epe": sgbm_epe, "d1_3px": sgbm_d1, "d1_1px": 0.18, "depth_error": 7.6}}}


BENCH = {"cpu": "Test CPU", "cpu_count": 2, "timestamp": "2026-12-16T05:00:00+00:00",
         "backbone": {"learned": {"192x384_s": 0.08, "375x1242_s": 2.5,
                                  "peak_rss_mib_375x1242": 800.0},
                      "sgbm": {"192x384_s": 0.03, "375x1242_s": 0.12},
                      "targets": {"192x384_s": 0.25, "375x1242_s": 2.0, "peak_rss_mib": 2048},
                      "meets_targets": {"192x384_s": True, "375x1242_s": False,
                                        "peak_rss_mib": True}}}


def test_targets_table_compares_with_a_share_of_sgbm():
    text = report.targets_markdown(heldout(1.4, 0.07), BENCH, source="a test")
    rows = {line.split("|")[1].strip(): line for line in text.splitlines()
            if line.startswith("| ") and not line.startswith("| |")}
    assert "| 1.400 px | <= 1.500 px (0.33 x SGBM's 4.500) | yes |" in rows["EPE"]
    assert "| 7.000 % | <= 6.000 % (0.5 x SGBM's 12.000) | no |" in rows["D1-3px"]
    assert "| 0.080 s | <= 0.25 s (SGBM 0.030 s) | yes |" in rows["192x384 pair"]
    assert "| 2.500 s | <= 2 s (SGBM 0.120 s) | no |" in rows["375x1242 pair"]
    assert "| 800 MiB | <= 2048 MiB | yes |" in rows["peak memory 375x1242"]
    assert "40 pairs 192x384" in text and "Test CPU, 2 cores" in text
    assert text.rstrip().endswith("Accuracy: a test.")
    # Without a benchmark: the accuracy rows only.
    assert "pair |" not in report.targets_markdown(heldout(1.0, 0.05))


def _scene(name, learned_epe, sgbm_epe, learned_d1=0.05, sgbm_d1=0.05):
    return {"id": name, "learned": {"epe": learned_epe, "d1_3px": learned_d1},
            "sgbm": {"epe": sgbm_epe, "d1_3px": sgbm_d1}}


def _real(rows):
    mean = {b: {m: sum(r[b][m] for r in rows) / len(rows) for m in ("epe", "d1_3px")}
            for b in ("learned", "sgbm")}
    return {"rows": rows, **mean}


def test_real_scene_targets_need_the_means_and_every_scene():
    fine = _real([_scene("cones", 1.0, 1.2), _scene("venus", 0.4, 0.35)])
    assert report.real_scene_verdict(fine)["met"]
    # Better on average, but one scene 1.6x SGBM's EPE: not met.
    one_bad = _real([_scene("cones", 0.5, 2.0), _scene("venus", 0.8, 0.5)])
    verdict = report.real_scene_verdict(one_bad)
    assert verdict["epe"]["met"] and not verdict["worst_ratio"]["met"] and not verdict["met"]
    assert verdict["worst_ratio"]["value"] == pytest.approx(1.6)
    worse_d1 = _real([_scene("cones", 1.0, 1.2, learned_d1=0.06)])
    assert not report.real_scene_verdict(worse_d1)["met"]
    text = report.targets_markdown({**heldout(1.0, 0.05), "middlebury": fine,
                                    "middlebury_x2": one_bad})
    assert "| x1 | 0.700 / 0.775 px | 5.00 / 5.00 % | 1.14 | yes |" in text
    assert "| x2 | 0.650 / 1.250 px | 5.00 / 5.00 % | 1.60 | no |" in text
    assert "| cones | 1.00 / 1.20 | 0.50 / 2.00 |" in text
    assert "Real scenes" not in report.targets_markdown(heldout(1.0, 0.05))


def test_replace_section_appends_once_then_replaces():
    page = "# Results\n\nsome text\n"
    first = report.replace_section(page, "table one\n")
    assert first.startswith(page.rstrip("\n") + "\n\n" + report.SECTION_START)
    second = report.replace_section(first + "tail\n", "table two")
    assert second.count(report.SECTION_START) == second.count(report.SECTION_END) == 1
    assert "table two" in second and "table one" not in second
    assert second.endswith(report.SECTION_END + "\ntail\n")
    # Carried over from the page it replaces, again and again: the page stays the same.
    carried = second
    for _ in range(3):
        carried = report.replace_section(carried, report.published_section(carried))
    assert carried == second


def test_regenerated_results_page_keeps_the_published_targets(tmp_path):
    page = tmp_path / "RESULTS.md"
    page.write_text(report.replace_section("# old page\n", "the targets"))
    kept = _keep_targets(page, "# new page\n")
    assert kept.startswith("# new page") and "old page" not in kept
    assert kept.count("the targets") == 1 and report.SECTION_END in kept
    assert _keep_targets(tmp_path / "missing.md", "# new page\n") == "# new page\n"


def test_evaluate_publishes_the_targets_table(tmp_path):
    weights = write_tiny_weights(tmp_path / "weights")
    page = tmp_path / "RESULTS.md"
    page.write_text(report.replace_section("# results\n", "stale table"))
    bench = tmp_path / "bench.json"
    bench.write_text(json.dumps(BENCH))
    out = io.StringIO()
    with contextlib.redirect_stdout(out):
        code = cli.main(["backbone", "evaluate", "--out", str(tmp_path / "eval"),
                         "--backbone-checkpoint", str(weights), "--num-examples", "10",
                         "--height", "48", "--width", "96", "--publish", str(page),
                         "--bench", str(bench)])
    assert code == 0, out.getvalue()
    scores = json.loads((tmp_path / "eval" / "backbone_eval.json").read_text())
    assert scores["synthetic"]["num_images"] >= 1
    shares = [r["pixel_share"] for r in scores["synthetic"]["by_disparity"]["learned"]]
    assert len(shares) == 5 and sum(shares) == pytest.approx(1.0)
    regions = scores["synthetic"]["by_region"]["sgbm"]
    assert [r["region"] for r in regions] == ["interior", "edge", "occluded", "out_of_view"]
    assert sum(r["pixel_share"] for r in regions) == pytest.approx(1.0)
    written = (tmp_path / "eval" / "backbone_eval.md").read_text()
    assert "| disparity (px) | share of pixels |" in written
    assert "| out of view |" in written
    spread = scores["synthetic"]["per_image"]["learned"]
    assert spread["metric"] == "d1_3px" and len(spread["worst"]) == 1
    assert spread["max"] == max(r["learned"]["d1_3px"] for r in scores["synthetic"]["rows"])
    assert "Per image, learned D1-3px: median" in written
    figure = cv2.imread(str(tmp_path / "eval" / "backbone_regions.png"))
    assert figure is not None and figure.shape[1] > figure.shape[0] > 0
    assert "backbone_regions.png" in written
    text = page.read_text()
    assert text.startswith("# results") and "stale table" not in text
    assert text.count(report.SECTION_START) == 1
    epe = scores["synthetic"]["learned"]["epe"]
    assert f"| EPE | {epe:.3f} px |" in text
    assert "Where the bad pixels are" in text and "D1-3px on the matchable pixels" in text
    assert "| 375x1242 pair | 2.500 s |" in text
    assert f"of {weights} on" in text


def test_per_image_spread_names_the_images_that_carry_the_mean():
    rows = [{"id": f"img{i}", "num_pixels": 100 * (i + 1), "learned": {"d1_3px": value}}
            for i, value in enumerate([0.02, 0.30, 0.04, 0.0, 0.10, 0.06, 0.01, 0.03, 0.05,
                                       0.08, 0.01, 0.00, 0.02, 0.05, 0.03, 0.20, 0.04, 0.01,
                                       0.02, 0.03])]
    rows.append({"id": "empty", "num_pixels": 0, "learned": {"d1_3px": 0.9}})
    spread = report.per_image_spread(rows, "learned")
    assert [image["id"] for image in spread["worst"]] == ["img1", "img15"]
    assert spread["worst_share_of_mean"] == pytest.approx(0.50 / 1.10)
    assert spread["max"] == 0.30 and spread["median"] == pytest.approx(0.03)
    sentence = report.spread_sentence(spread, "learned")
    assert "worst 2 image(s) hold 45 % of the mean (img1, img15;" in sentence
    assert "fewest scored pixels among them: 200" in sentence
    nothing = report.per_image_spread(rows[-1:], "learned")
    assert nothing["worst"] == [] and nothing["median"] != nothing["median"]  # NaN


def test_evaluate_refuses_an_unreadable_bench_before_any_work(tmp_path):
    bench = tmp_path / "bench.json"
    bench.write_text("{not json")
    err = io.StringIO()
    with contextlib.redirect_stderr(err):
        code = cli.main(["backbone", "evaluate", "--out", str(tmp_path / "eval"),
                         "--bench", str(bench), "--publish", str(tmp_path / "R.md")])
    assert code != 0
    assert f"{bench}: --bench: not a readable JSON file" in err.getvalue()
    assert not (tmp_path / "eval").exists()


def test_disparity_ranges_pool_pixels_per_true_disparity():
    import numpy as np

    gt = np.array([[4.0, 6.0, 20.0, 70.0]], np.float32)
    example = {"disparity_gt": gt, "depth_gt": 100.0 / gt, "doffs": 0.0}
    predicted = gt + np.array([[0.5, -0.5, 4.0, 0.0]], np.float32)
    mask = np.array([[True, True, True, False]])
    rows = report.disparity_ranges(predicted, example, mask)
    assert [row["pixels"] for row in rows] == [2, 0, 1, 0, 0]
    assert rows[0]["abs_error"] == pytest.approx(1.0) and rows[0]["bad_3px"] == 0
    assert rows[2]["abs_error"] == pytest.approx(4.0) and rows[2]["bad_3px"] == 1
    # Z = f b / d with f b = 100: |100/4.5 - 25| + |100/5.5 - 100/6|.
    assert rows[0]["depth_abs_error"] == pytest.approx(
        abs(100 / 4.5 - 25) + abs(100 / 5.5 - 100 / 6), rel=1e-5)
    pooled = report._pooled_ranges([rows, rows])
    assert pooled[0]["pixel_share"] == pytest.approx(2 / 3)
    assert pooled[0]["epe"] == pytest.approx(0.5)
    assert pooled[2]["d1_3px"] == 1.0 and np.isnan(pooled[1]["epe"])
    assert pooled[-1]["high"] is None and pooled[-1]["low"] == 64.0


def test_the_old_import_path_is_the_same_module():
    from drjax.backbones import report as old

    assert old is report and old.image_metrics is report.image_metrics
