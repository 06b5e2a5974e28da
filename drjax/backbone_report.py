"""How good a backbone is: disparity and depth metrics of the learned backbone beside the
prepared data set's own backbone (e.g. SGBM), on the same pixels, image by image.

Protocol (the demo's): per-image means over pixels with ground truth, depth <= max_depth metres
and true disparity below the data set's backbone max disparity; EPE in pixels, D1-1px / D1-3px
as fractions, depth error in metres. Timings are wall-clock seconds per pair of the learned
backbone on this machine (compilation excluded).
"""

from __future__ import annotations

import time
from collections.abc import Iterable, Mapping

import numpy as np
from tqdm import tqdm

from drjax import pixel_regions
from drjax.evaluate import evaluation_mask_for
from drjax.tasks.backbone import disparity_scores

METRICS = ("depth_error", "epe", "d1_1px", "d1_3px")
# True-disparity ranges (px) of the breakdown: far (small disparity) to near. The far ones hold
# most pixels and, since depth error grows as Z^2 eps_d / (f b), most of the metres.
DISPARITY_EDGES = (0.0, 8.0, 16.0, 32.0, 64.0, float("inf"))


def disparity_ranges(disparity, example, mask, edges=DISPARITY_EDGES) -> list[dict]:
    """Pixel sums per true-disparity range [edges[i], edges[i+1]) of one image.

    Args:
      disparity: (H, W) predicted disparity, px. example: "disparity_gt" (H, W) px,
        "depth_gt" (H, W) m and optionally "doffs" (px, default 0). mask: (H, W) bool, the
        pixels scored.

    Returns:
      one dict per range: "pixels", "abs_error" (sum of |d - d_gt|, px), "bad_3px" (count of
      errors > 3 px), "depth_abs_error" (sum of |Z - Z_gt|, m).
    """
    gt = np.asarray(example["disparity_gt"], np.float64)
    mask = np.asarray(mask, bool)
    return pixel_regions.error_sums(disparity, example, [
        mask & (gt >= low) & (gt < high) for low, high in zip(edges[:-1], edges[1:], strict=True)])


def _pooled_ranges(per_image: list[list[dict]], edges=DISPARITY_EDGES) -> list[dict]:
    """Pixel-pooled EPE, D1-3px and depth error per range, with each range's pixel share."""
    pooled = pixel_regions.pool(per_image) or [dict(pixel_regions.EMPTY_PART)
                                               for _ in edges[1:]]
    for row, low, high in zip(pooled, edges[:-1], edges[1:], strict=True):
        row.update(low=low, high=None if np.isinf(high) else high)
    return pooled


def image_metrics(disparity, example, mask) -> dict[str, float]:
    """The backbone task's scores (drjax.tasks.backbone.disparity_scores) of one image."""
    batch = {key: np.asarray(example[key], np.float32)[None]
             for key in ("disparity_gt", "depth_gt", "focal", "baseline", "doffs")}
    scores = disparity_scores(np.asarray(disparity, np.float32)[None], batch, mask[None])
    return {name: float(scores[name]) for name in METRICS}


def per_image_spread(rows: list[Mapping], method: str, *, metric: str = "d1_3px",
                     worst_fraction: float = 0.1) -> dict:
    """How a per-image mean of `metric` is spread over the images, for `method`'s scores.

    Args:
      rows: compare_backbones' "rows" (images without counted pixels are skipped).
      method: the key of the scores in each row ("learned" or the reference's name).
      worst_fraction: the share of images (at least one) listed as the worst.

    Returns:
      {"metric", "median", "p90", "max", "worst_share_of_mean" (fraction of the sum of `metric`
       over the images that the worst ones hold), "worst": [{"id", metric, "num_pixels"}],
       worst first}; the values are in `metric`'s units (fractions for D1).
    """
    counted = [row for row in rows if row["num_pixels"] > 0]
    if not counted:
        return {"metric": metric, "median": float("nan"), "p90": float("nan"),
                "max": float("nan"), "worst_share_of_mean": float("nan"), "worst": []}
    values = np.array([row[method][metric] for row in counted], np.float64)
    order = np.argsort(-values, kind="stable")
    count = max(1, int(round(worst_fraction * len(counted))))
    total = float(values.sum())
    return {
        "metric": metric, "median": float(np.median(values)),
        "p90": float(np.percentile(values, 90)), "max": float(values.max()),
        "worst_share_of_mean": float(values[order[:count]].sum() / total) if total > 0 else 0.0,
        "worst": [{"id": counted[i]["id"], metric: float(values[i]),
                   "num_pixels": int(counted[i]["num_pixels"])} for i in order[:count]],
    }


def compare_backbones(backbone, examples: Iterable[Mapping], *, max_depth: float = 100.0,
                      reference: str = "reference", progress: bool = True,
                      visit=None) -> dict:
    """Scores `backbone` (a drjax backbone callable) and the examples' own
    "disparity_backbone" (named `reference`) on full-size prepared examples.

    `visit(example, disparity, labels, mask)`, when given, sees each image's learned
    disparity (H, W) px, its region labels (drjax.pixel_regions) and its scored mask, e.g. to
    draw them (`region_panels`).

    Returns:
      {"rows": [{"id", "num_pixels", "learned": {metric}, reference: {metric}, "seconds"}],
       "learned": {metric: mean}, reference: {metric: mean}, "num_images": N,
       "seconds_per_pair": median, "protocol": {...}, "by_disparity", "by_region",
       "per_image": {method: per_image_spread}}; images without counted pixels are listed and
      left out of the means.
    """
    rows, ranges, regions = [], {"learned": [], reference: []}, {"learned": [], reference: []}
    for example in tqdm(examples, desc="backbones", unit="img", disable=None if progress else True):
        mask, used = evaluation_mask_for(example, max_depth=max_depth, max_disparity=None)
        started = time.perf_counter()
        disparity, _ = backbone(np.asarray(example["left"]), np.asarray(example["right"]), None)
        seconds = time.perf_counter() - started
        name = example["id"].decode() if isinstance(example["id"], bytes) else str(example["id"])
        ranges["learned"].append(disparity_ranges(disparity, example, mask))
        ranges[reference].append(disparity_ranges(example["disparity_backbone"], example, mask))
        labels = pixel_regions.region_labels(example["disparity_gt"], example.get("valid"))
        regions["learned"].append(pixel_regions.region_sums(disparity, example, mask, labels))
        regions[reference].append(pixel_regions.region_sums(example["disparity_backbone"],
                                                            example, mask, labels))
        if visit is not None:
            visit(example, disparity, labels, mask)
        rows.append({
            "id": name, "num_pixels": int(mask.sum()), "max_disparity": used,
            "seconds": seconds,
            "learned": image_metrics(np.asarray(disparity, np.float32), example, mask),
            reference: image_metrics(np.asarray(example["disparity_backbone"], np.float32),
                                      example, mask),
        })
    counted = [row for row in rows if row["num_pixels"] > 0]
    result = {"rows": rows, "num_images": len(counted),
              "protocol": {"max_depth": float(max_depth), "per_image_means": True}}
    for method in ("learned", reference):
        result[method] = {m: float(np.mean([row[method][m] for row in counted])) if counted
                          else float("nan") for m in METRICS}
    result["by_disparity"] = {method: _pooled_ranges(images) for method, images in ranges.items()}
    result["by_region"] = {method: pixel_regions.pooled_regions(images)
                           for method, images in regions.items()}
    result["per_image"] = {method: per_image_spread(rows, method) for method in regions}
    # The first call compiles the network for the image size; later calls are the speed.
    steady = [row["seconds"] for row in rows[1:]] or [row["seconds"] for row in rows]
    result["seconds_per_pair"] = float(np.median(steady)) if steady else float("nan")
    return result


def markdown(result: Mapping, *, reference: str = "reference", title: str = "") -> str:
    """A table: one row per backbone, EPE, D1-1px, D1-3px (percent) and depth error."""
    lines = [f"**{title}**", ""] if title else []
    lines += ["| Backbone | EPE (px) | D1-1px | D1-3px | depth error (m) |",
              "|---|---|---|---|---|"]
    for method, label in (("learned", "learned (DrStereo)"), (reference, reference)):
        values = result[method]
        lines.append(f"| {label} | {values['epe']:.3f} | {100 * values['d1_1px']:.1f} % | "
                     f"{100 * values['d1_3px']:.1f} % | {values['depth_error']:.3f} |")
    if "by_disparity" in result:
        lines += ["", "By true disparity (pixels pooled over the images; EPE px / D1-3px / depth "
                  "error m):", "", f"| disparity (px) | share of pixels | learned | {reference} |",
                  "|---|---|---|---|"]
        for ours, theirs in zip(result["by_disparity"]["learned"],
                                result["by_disparity"][reference], strict=False):
            span = (f">= {ours['low']:g}" if ours["high"] is None
                    else f"{ours['low']:g}-{ours['high']:g}")
            cell = lambda v: "-" if v["pixel_share"] == 0 else (  # noqa: E731
                f"{v['epe']:.2f} / {100 * v['d1_3px']:.1f} % / {v['depth_error']:.2f}")
            lines.append(f"| {span} | {100 * ours['pixel_share']:.1f} % | {cell(ours)} | "
                         f"{cell(theirs)} |")
    if "by_region" in result:
        lines += [""] + pixel_regions.markdown_lines(
            result["by_region"], (("learned", "learned"), (reference, reference)))
    lines += _spread_lines(result)
    return "\n".join(lines) + "\n"


def _spread_lines(result: Mapping) -> list[str]:
    """A blank line and the learned backbone's spread_sentence, when `result` has one to say."""
    spread = result.get("per_image", {}).get("learned", {})
    return ["", spread_sentence(spread, "learned")] if spread.get("worst") else []


def spread_sentence(spread: Mapping, label: str) -> str:
    """One line on how the per-image D1 of `label` spreads (per_image_spread's dict of a D1
    metric, "d1_1px" or "d1_3px", printed in percent)."""
    name = {"d1_1px": "D1-1px", "d1_3px": "D1-3px"}[spread["metric"]]
    worst = spread["worst"]
    fewest = min(image["num_pixels"] for image in worst)
    return (f"Per image, {label} {name}: median {100 * spread['median']:.1f} %, 90th percentile "
            f"{100 * spread['p90']:.1f} %, worst {100 * spread['max']:.1f} %; the worst "
            f"{len(worst)} image(s) hold {100 * spread['worst_share_of_mean']:.0f} % of the mean "
            f"({', '.join(image['id'] for image in worst[:5])}{', ...' if len(worst) > 5 else ''};"
            f" fewest scored pixels among them: {fewest}).")


# Display colours (RGB in [0, 1]) of the regions, in drjax.pixel_regions.REGIONS order.
REGION_COLOURS = ((0.55, 0.55, 0.55), (1.0, 0.85, 0.1), (0.2, 0.45, 1.0), (0.9, 0.15, 0.15))
ERROR_DISPLAY_MAX = 5.0  # px: an error map is white at this disparity error and above


def region_panels(example, disparity, labels, mask) -> list[np.ndarray]:
    """One image's panels for `drjax.figures.shading_panel`: the left image, its regions in
    REGION_COLOURS (black where nothing is scored), and the |error| maps of the learned
    disparity and of the example's "disparity_backbone" (grey, 0 to ERROR_DISPLAY_MAX px)."""
    mask = np.asarray(mask, bool)
    gt = np.asarray(example["disparity_gt"], np.float32)
    colours = np.asarray(REGION_COLOURS, np.float32)[np.asarray(labels)] * mask[..., None]
    errors = [np.where(mask, np.abs(np.asarray(d, np.float32) - gt), 0.0) / ERROR_DISPLAY_MAX
              for d in (disparity, example["disparity_backbone"])]
    return [np.asarray(example["left"]), colours] + [np.clip(e, 0.0, 1.0) for e in errors]


# The learned backbone's targets: accuracy relative to SGBM on the same held-out pairs, speed
# and memory absolute (seconds per pair, MiB) on the machine the benchmark ran on.
ACCURACY_TARGETS = {"epe": 1 / 3, "d1_3px": 1 / 2}
SECTION_START = "<!-- drjax backbone targets: start (drjax backbone evaluate --publish) -->"
SECTION_END = "<!-- drjax backbone targets: end -->"


def targets_markdown(heldout: Mapping, bench: Mapping | None = None, *,
                     reference: str = "sgbm", source: str = "") -> str:
    """The learned backbone against its targets, as a markdown section.

    Args:
      heldout: `drjax backbone evaluate`'s JSON (or a manifest's "heldout"): its "synthetic"
        part is scored against ACCURACY_TARGETS x the reference backbone's numbers.
      bench: `drjax bench --only backbone`'s JSON, or None (then no speed rows).
      source: where the numbers come from (a command or a file), printed under the table.
    """
    synthetic = heldout["synthetic"]
    learned, ref = synthetic["learned"], synthetic[reference]
    lines = ["## The learned backbone against its targets", "",
             f"Held-out synthetic split: {synthetic['num_images']} pairs "
             + ("{}x{}".format(*synthetic["data"]["size"]) if "data" in synthetic else "")
             + f", per-image means, depth <= {synthetic['protocol']['max_depth']:g} m; "
             f"{reference.upper()} measured in the same run.", "",
             "| | learned (DrStereo) | target | met |", "|---|---|---|---|"]
    for metric, share in ACCURACY_TARGETS.items():
        goal = share * ref[metric]
        scale, unit = (1.0, " px") if metric == "epe" else (100.0, " %")
        label = {"epe": "EPE", "d1_3px": "D1-3px"}[metric]
        lines.append(f"| {label} | {scale * learned[metric]:.3f}{unit} | <= "
                     f"{scale * goal:.3f}{unit} ({share:.2g} x {reference.upper()}'s "
                     f"{scale * ref[metric]:.3f}) | {'yes' if learned[metric] <= goal else 'no'} |")
    lines.append(f"| depth error | {learned['depth_error']:.3f} m | (none; "
                 f"{reference.upper()} {ref['depth_error']:.3f} m) | |")
    if bench is not None and "backbone" in bench:
        part = bench["backbone"]
        targets, met = part.get("targets", {}), part.get("meets_targets", {})
        for key in ("192x384_s", "375x1242_s"):
            if key in part.get("learned", {}) and key in targets:
                lines.append(f"| {key[:-2]} pair | {part['learned'][key]:.3f} s | <= "
                             f"{targets[key]:g} s (SGBM {part['sgbm'][key]:.3f} s) | "
                             f"{'yes' if met.get(key) else 'no'} |")
        rss = part.get("learned", {}).get("peak_rss_mib_375x1242")
        if rss is not None and "peak_rss_mib" in targets:
            lines.append(f"| peak memory 375x1242 | {rss:.0f} MiB | <= "
                         f"{targets['peak_rss_mib']:g} MiB | "
                         f"{'yes' if met.get('peak_rss_mib') else 'no'} |")
        lines += ["", f"Speed: `drjax bench --only backbone` on {bench.get('cpu', '?')}, "
                  f"{bench.get('cpu_count', '?')} cores, {bench.get('timestamp', '')}."]
    if source:
        lines += ["", f"Accuracy: {source}."]
    if "by_region" in synthetic:
        lines += ["", "Where the bad pixels are, on the same split:", ""]
        lines += pixel_regions.markdown_lines(
            synthetic["by_region"], (("learned", "learned"), (reference, reference)))
    lines += _spread_lines(synthetic)
    lines += real_scene_lines(heldout, reference)
    return "\n".join(lines) + "\n"


# On real scenes the learned backbone must do at least as well as SGBM on average and never
# much worse on one scene: mean EPE and mean D1-3px at most SGBM's, each scene's EPE at most
# REAL_SCENE_WORST_RATIO x SGBM's.
REAL_SCENE_WORST_RATIO = 1.5


def real_scene_verdict(part: Mapping, reference: str = "sgbm") -> dict:
    """One real-scene part of `drjax backbone evaluate`'s JSON ("middlebury", "middlebury_x2",
    ...: means under "learned" / `reference` and one row per scene) against the real-scene
    targets: {"epe", "d1_3px", "worst_ratio"} each {"value", "goal", "met"}, and "met" (all)."""
    learned, ref = part["learned"], part[reference]
    ratios = [row["learned"]["epe"] / row[reference]["epe"] for row in part["rows"]
              if row[reference]["epe"] > 0]
    worst = max(ratios) if ratios else float("nan")
    verdict = {metric: {"value": learned[metric], "goal": ref[metric],
                        "met": bool(learned[metric] <= ref[metric])}
               for metric in ("epe", "d1_3px")}
    verdict["worst_ratio"] = {"value": worst, "goal": REAL_SCENE_WORST_RATIO,
                              "met": bool(worst <= REAL_SCENE_WORST_RATIO)}
    verdict["met"] = all(v["met"] for v in verdict.values())
    return verdict


def real_scene_lines(heldout: Mapping, reference: str = "sgbm") -> list[str]:
    """The real-scene targets table and one row per scene, for every "middlebury*" part of
    `heldout` (none: no lines)."""
    parts = sorted(k for k in heldout if k.startswith("middlebury") and "rows" in heldout[k])
    if not parts:
        return []
    name = reference.upper()
    lines = ["", f"Real scenes, zero-shot (Middlebury 2001/2003; xK: enlarged K times, the "
             f"disparities with them); {name} in the same run; targets: mean EPE and mean "
             f"D1-3px at most {name}'s, no scene's EPE above {REAL_SCENE_WORST_RATIO:g} x "
             f"{name}'s.", "",
             f"| scenes | EPE learned / {name} | D1-3px learned / {name} | worst scene EPE / "
             f"{name}'s | met |", "|---|---|---|---|---|"]
    for key in parts:
        v = real_scene_verdict(heldout[key], reference)
        label = "x1" if key == "middlebury" else key.removeprefix("middlebury_")
        lines.append(f"| {label} | {v['epe']['value']:.3f} / {v['epe']['goal']:.3f} px | "
                     f"{100 * v['d1_3px']['value']:.2f} / {100 * v['d1_3px']['goal']:.2f} % | "
                     f"{v['worst_ratio']['value']:.2f} | {'yes' if v['met'] else 'no'} |")
    lines += ["", "| scene | " + " | ".join(
        f"EPE {('x1' if k == 'middlebury' else k.removeprefix('middlebury_'))} learned / {name}"
        for k in parts) + " |", "|---|" + "---|" * len(parts)]
    scenes = [row["id"] for row in heldout[parts[0]]["rows"]]
    for scene in scenes:
        cells = []
        for key in parts:
            row = next((r for r in heldout[key]["rows"] if r["id"] == scene), None)
            cells.append("-" if row is None else
                         f"{row['learned']['epe']:.2f} / {row[reference]['epe']:.2f}")
        lines.append(f"| {scene} | " + " | ".join(cells) + " |")
    return lines


def published_section(text: str) -> str | None:
    """The block between SECTION_START and SECTION_END in `text`, or None when it has none."""
    start, end = text.find(SECTION_START), text.find(SECTION_END)
    return text[start + len(SECTION_START):end] if 0 <= start < end else None


def replace_section(text: str, section: str) -> str:
    """`text` with the block between SECTION_START and SECTION_END replaced by `section`
    (appended at the end when `text` has no such block)."""
    body = section.strip("\n")  # published_section's own newlines: none added per regeneration
    block = f"{SECTION_START}\n{body}\n{SECTION_END}\n"
    start, end = text.find(SECTION_START), text.find(SECTION_END)
    if start >= 0 and end > start:
        return text[:start] + block + text[end + len(SECTION_END):].lstrip("\n")
    return text.rstrip("\n") + "\n\n" + block
