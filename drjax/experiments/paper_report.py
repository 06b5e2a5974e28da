"""The numbers and words of `drjax experiment paper`: pure functions of the per-image scores.

- `choose_budget`: the step budget from M's validation curve.
- `arm_metrics`: an arm's mean +- standard error over training seeds.
- `compare`: the paired per-image difference of two arms with its 95 % interval and verdict.
- `ship_decision`: whether arm M's weights replace the shipped refiner (on validation scenes).
- `targets`: the issue's targets on arm M (Table 1's gain, EPE and D1-3px not worse, Fig. 2's
  far bins, Fig. 1's surface number, the precision), each met or not and the paper's claim
  behind it with its verdict.
- `comparisons_json`: docs/learned/paper_comparisons.json; `markdown`: the RESULTS.md section;
  `whole_grid_command`: the command it shows, without `--runs`.
"""

from __future__ import annotations

import math
import shlex
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import scipy.stats

from drjax import evaluate

SMOKE_LABEL = "a smoke run of the pipeline, not results"
VERDICTS = ("reproduces", "does not reproduce", "undecided at this budget")
# (name, arm X, arm Y, the paper's claim that X has the lower depth error than Y)
COMPARISONS = (
    ("M vs A", "M", "A", "Table 4: the multiplicative residual beats the naive additive one"),
    ("M vs A_s", "M", "A_s", "Table 4 (drjax's additive): multiplicative beats the "
     "calibration-equivariant additive"),
    ("M vs O", "M", "O", "Table 3: two-step (backbone + DR) beats one-step (the backbone "
     "fine-tuned on depth)"),
    ("O+M vs O", "O+M", "O", "Table 3: DR still helps a backbone fine-tuned on depth"),
)
# Measured on the sealed set and more pairs of seeds.SEALED_MORE_SEED together
# (drjax.experiments.paper_more): at the per-image spread of two very different models, +-2 %
# needs thousands of images, whatever the training seeds (docs/PAPER_RUNS.md, "O+M seed 0").
MORE_PAIRS_COMPARISONS = ("M vs O",)
QUARTER_GAIN = 0.01
# The precision: a comparison's 95 % interval no wider than +-2 % of the backbone's
# depth error (the paper's Table 4 gaps are 1.9-5.8 points), else add seeds or sealed pairs.
PRECISION = 0.02
DEPTH_GAIN_TARGET = -0.155  # the paper's lowest Table 1 gain, relative to the backbone
FAR_BINS_TARGET = 0.9  # beyond 50 m, the share of 1-m bins whose median error DR lowers
NOT_WORSE = ("epe", "d1_3px")
START, END = "<!-- drjax experiment paper: start -->", "<!-- drjax experiment paper: end -->"


def choose_budget(steps: Sequence[int], errors: Sequence[float], *,
                  quarter_gain: float = QUARTER_GAIN) -> dict[str, Any]:
    """The first checkpointed step B at which the last quarter of the steps (3B/4 to B) lowered
    the validation depth error by less than `quarter_gain` (relative) and B's error is within
    `quarter_gain` of the curve's lowest; the last step when none is ("converged" False).
    errors: metres at `steps`, interpolated linearly at 3B/4.

    The second condition is there because a curve can sit flat before it falls: M's first
    8000-step curve on the stage-21 backbone gained under 1 % in every quarter up to step 4000
    and fell only as the learning rate decayed, so the last-quarter test alone chose step 1000,
    where the refiner had not moved (docs/PAPER_RUNS.md, "The first budget curve")."""
    steps = [int(s) for s in steps]
    errors = [float(e) for e in errors]
    if len(steps) < 2:
        raise ValueError(f"the budget curve needs at least 2 checkpoints, got {len(steps)}")
    lowest = min(errors)
    budget, converged, gains = steps[-1], False, {}
    for step, error in zip(steps, errors, strict=True):
        if 0.75 * step < steps[0]:
            continue
        before = float(np.interp(0.75 * step, steps, errors))
        gains[step] = (before - error) / before if before > 0 else 0.0
        near_lowest = error <= lowest * (1.0 + quarter_gain)
        if not converged and gains[step] < quarter_gain and near_lowest:
            budget, converged = step, True
    return {"steps": steps, "depth_error": errors, "budget": budget, "converged": converged,
            "quarter_gain": {str(k): v for k, v in gains.items()},
            "rule": f"first step whose last quarter gained < {100 * quarter_gain:g} % and whose "
                    f"error is within {100 * quarter_gain:g} % of the curve's lowest"}


def _counted(rows) -> dict[str, Mapping[str, Any]]:
    return {row["id"]: row for row in rows if row["num_pixels"] > 0}


def _matrix(seed_rows: Sequence[Sequence[Mapping]], ids, metric: str) -> np.ndarray:
    """(seeds, images) of `refined_<metric>` for `ids`."""
    return np.array([[_counted(rows)[i][f"refined_{metric}"] for i in ids] for rows in seed_rows],
                    np.float64)


def _common_ids(*arms) -> list[str]:
    ids = None
    for seed_rows in arms:
        for rows in seed_rows:
            found = set(_counted(rows))
            ids = found if ids is None else ids & found
    return sorted(ids or ())


def arm_metrics(seed_rows: Sequence[Sequence[Mapping]]) -> dict[str, dict[str, float]]:
    """Per metric {"mean", "se"} over training seeds (each seed's per-image mean); with one
    seed the standard error over images instead (no seed spread to measure)."""
    ids = _common_ids(seed_rows)
    result = {}
    for metric in evaluate.METRIC_NAMES:
        values = _matrix(seed_rows, ids, metric)
        per_seed = values.mean(axis=1)
        if len(per_seed) >= 2:
            se = per_seed.std(ddof=1) / math.sqrt(len(per_seed))
        else:
            se = values[0].std(ddof=1) / math.sqrt(values.shape[1]) if values.shape[1] > 1 else 0.0
        result[metric] = {"mean": float(per_seed.mean()), "se": float(se)}
    return result


def verdict(ci95: Sequence[float]) -> str:
    """For a claim "X lower than Y" and the interval of X - Y: below 0 reproduces it, above 0
    contradicts it, across 0 decides nothing."""
    low, high = ci95
    if high < 0:
        return VERDICTS[0]
    if low > 0:
        return VERDICTS[1]
    return VERDICTS[2]


def compare(x_rows, y_rows, *, metric: str = "depth_error", x_seeds: Sequence[int] | None = None,
            y_seeds: Sequence[int] | None = None) -> dict[str, Any]:
    """Arm X minus arm Y on the images both scored: per image, each arm's mean over its
    training seeds. The standard error adds the images' (paired differences) and the training
    seeds' (the spread of the differences of seed k of X and seed k of Y over the seeds both
    have, when there are >= 2); the 95 % interval is Student's t at their Welch-Satterthwaite
    degrees of freedom ("dof"). x_seeds, y_seeds: the training seed of each list of rows
    (default 0, 1, ...), so that arms with different seeds pair the same initialisations."""
    ids = _common_ids(x_rows, y_rows)
    if len(ids) < 2:
        raise ValueError(f"a comparison needs at least 2 common images, got {len(ids)}")
    x, y = _matrix(x_rows, ids, metric), _matrix(y_rows, ids, metric)
    per_image = x.mean(axis=0) - y.mean(axis=0)
    se_images = per_image.std(ddof=1) / math.sqrt(len(ids))
    x_seeds = list(range(len(x))) if x_seeds is None else [int(s) for s in x_seeds]
    y_seeds = list(range(len(y))) if y_seeds is None else [int(s) for s in y_seeds]
    common = [seed for seed in x_seeds if seed in y_seeds]
    paired = len(common)
    by_seed = np.array([(x[x_seeds.index(s)] - y[y_seeds.index(s)]).mean() for s in common])
    se_seeds = by_seed.std(ddof=1) / math.sqrt(paired) if paired >= 2 else 0.0
    difference, se = float(per_image.mean()), float(math.hypot(se_images, se_seeds))
    dof = degrees_of_freedom(se_images, len(ids) - 1, se_seeds, paired - 1)
    half = float(scipy.stats.t.ppf(0.975, dof)) * se
    ci95 = [difference - half, difference + half]
    return {"metric": metric, "difference": difference, "se": se, "ci95": ci95,
            "verdict": verdict(ci95), "dof": dof, "pairs": len(ids)}


def degrees_of_freedom(se_a: float, dof_a: int, se_b: float, dof_b: int) -> float:
    """Welch-Satterthwaite degrees of freedom of the sum of two independent variance estimates
    se_a^2 (dof_a) and se_b^2 (dof_b): with two training seeds the seeds' share has one degree
    of freedom, so a 95 % interval is up to 12.7 standard errors wide, not 1.96."""
    a, b = se_a ** 2, se_b ** 2
    if b == 0.0 or dof_b < 1:
        return float(max(dof_a, 1))
    if a == 0.0 or dof_a < 1:
        return float(dof_b)
    return float((a + b) ** 2 / (a ** 2 / dof_a + b ** 2 / dof_b))


def precision(comparison: Mapping[str, Any], reference: float) -> dict[str, Any]:
    """The comparison's 95 % half-width as a fraction of `reference` (the backbone's mean
    depth error, m) and whether it meets PRECISION: {"ci95_half_width_fraction", "precise"}."""
    low, high = comparison["ci95"]
    fraction = 0.5 * (high - low) / reference
    return {"ci95_half_width_fraction": float(fraction), "precise": bool(fraction <= PRECISION)}


def ship_decision(m_rows, shipped_rows) -> dict[str, Any]:
    """The issue's shipping rule on validation scenes: arm M's weights replace the shipped
    refiner when M scores within noise of it or better, i.e. when the 95 % interval of
    M - shipped (per-image depth error, m) does not lie wholly above 0. m_rows, shipped_rows:
    per-image rows of one M seed and the shipped refiner on the same images.
    {"comparison": compare's result, "means": {"M", "shipped", "backbone"} depth error (m),
    "ship": bool}."""
    comparison = compare([m_rows], [shipped_rows])
    ids = _common_ids([m_rows], [shipped_rows])
    means = {name: float(np.mean([_counted(rows)[i][key] for i in ids]))
             for name, rows, key in (("M", m_rows, "refined_depth_error"),
                                     ("shipped", shipped_rows, "refined_depth_error"),
                                     ("backbone", m_rows, "backbone_depth_error"))}
    return {"comparison": comparison, "means": means, "ship": comparison["ci95"][0] <= 0.0}


def backbone_metrics(rows) -> dict[str, dict[str, float]]:
    """The backbone's {"mean", "se"} per metric on its images (SE over images)."""
    return arm_metrics([rows])


NOT_RUN = "not run yet"


def with_more(rows, more_rows) -> list[dict[str, Any]]:
    """A run's sealed rows and its rows on the more sealed pairs, whose ids
    (paper_more.joined: "<seed>/<id>") tell them apart."""
    return [*rows, *more_rows]


def more_seeds_text(sets: Sequence[Mapping[str, Any]]) -> str:
    """"3400 of seed 1001 and 2000 of seed 1002": the sets of more sealed pairs."""
    parts = [f"{int(s['pairs'])} of seed {int(s['seed'])}" for s in sets]
    return parts[0] if len(parts) == 1 else ", ".join(parts[:-1]) + " and " + parts[-1]


def comparisons_json(*, sealed: Mapping[str, Any], backbone_rows, arms: Mapping[str, Any],
                     missing: Mapping[str, Sequence[int]] | None = None,
                     more: Mapping[str, Any] | None = None) -> dict[str, Any]:
    """paper_comparisons.json. arms: name -> {"rows": per-seed rows, "training_seeds",
    "steps", "wall_seconds"} (the arms with at least one finished training seed); missing:
    arm -> its training seeds not run yet, kept as "not_run_yet" when there are any (a
    comparison of an arm without any seed is left out of "comparisons" and named there; one
    of an arm short of seeds carries "provisional": arm -> {"training_seeds", "of"}).
    more: the more sealed pairs, {"sets": [{"seed", "pairs"}], "backbone_rows", "arms": name
    -> per-seed rows on all the sets joined (None where a seed is not scored on every set)}:
    a comparison of MORE_PAIRS_COMPARISONS whose arms and backbone are all scored on them is
    measured on the sealed and the more pairs together ("pairs",
    "sealed_seeds"; the sealed set alone under "sealed_only"), else on the sealed set with
    "more_pairs": "not scored yet"."""
    out_arms = {name: {"training_seeds": list(arm["training_seeds"]), "steps": int(arm["steps"]),
                       "wall_seconds": float(arm["wall_seconds"]),
                       "metrics": arm_metrics(arm["rows"])} for name, arm in arms.items()}
    base = backbone_metrics(backbone_rows)
    comparisons = {name: compare(arms[x]["rows"], arms[y]["rows"],
                                 x_seeds=arms[x]["training_seeds"],
                                 y_seeds=arms[y]["training_seeds"])
                   for name, x, y, _ in COMPARISONS if x in arms and y in arms}
    missing = {arm: [int(s) for s in seeds] for arm, seeds in (missing or {}).items() if seeds}
    for name, x, y, _ in COMPARISONS:
        if name not in comparisons:
            continue
        comparisons[name].update(precision(comparisons[name], base["depth_error"]["mean"]))
        comparisons[name]["sealed_seeds"] = [int(s) for s in sealed["seeds"]]
        if name in MORE_PAIRS_COMPARISONS and more:
            comparisons[name] = _on_more_pairs(comparisons[name], backbone_rows, arms, x, y,
                                               more)
        short = [arm for arm in (x, y) if arm in missing]
        if short:
            # An arm short of seeds leaves the seeds' share out of the interval (compare pairs
            # seed k with seed k), so the verdict may still move when the grid is finished.
            comparisons[name]["provisional"] = {
                arm: {"training_seeds": len(arms[arm]["training_seeds"]),
                      "of": len(arms[arm]["training_seeds"]) + len(missing[arm])}
                for arm in short}
    report = {"sealed": {"seeds": list(sealed["seeds"]), "pairs": int(sealed["pairs"])},
              "backbone": {"metrics": base},
              "arms": out_arms, "comparisons": comparisons}
    if more:
        sets = [{"seed": int(s["seed"]), "pairs": int(s["pairs"])} for s in more["sets"]]
        report["sealed"]["more"] = {"sets": sets, "pairs": sum(s["pairs"] for s in sets),
                                    "comparisons": [n for n in MORE_PAIRS_COMPARISONS
                                                    if n in comparisons]}
    if missing:
        report["not_run_yet"] = {
            "runs": missing,
            "comparisons": [name for name, x, y, _ in COMPARISONS if name not in comparisons]}
    return report


def _on_more_pairs(on_sealed: dict[str, Any], backbone_rows, arms: Mapping[str, Any], x: str,
                   y: str, more: Mapping[str, Any]) -> dict[str, Any]:
    """comparisons_json's comparison of X and Y on the sealed and the more sealed pairs
    together, or `on_sealed` marked "more_pairs": "not scored yet"."""
    by_arm = more.get("arms", {})
    scored = [by_arm.get(arm) for arm in (x, y)]
    if more.get("backbone_rows") is None or any(
            found is None or len(found) != len(arms[arm]["rows"]) or None in found
            for arm, found in zip((x, y), scored, strict=True)):
        return {**on_sealed, "more_pairs": "not scored yet"}
    merged = [[with_more(rows, extra) for rows, extra in
               zip(arms[arm]["rows"], found, strict=True)]
              for arm, found in zip((x, y), scored, strict=True)]
    result = compare(*merged, x_seeds=arms[x]["training_seeds"],
                     y_seeds=arms[y]["training_seeds"])
    reference = backbone_metrics(with_more(backbone_rows, more["backbone_rows"]))
    result.update(precision(result, reference["depth_error"]["mean"]))
    more_seeds = [int(s["seed"]) for s in more["sets"]]
    result["sealed_seeds"] = [*on_sealed["sealed_seeds"], *more_seeds]
    result["sealed_only"] = {k: v for k, v in on_sealed.items() if k != "provisional"}
    if "provisional" in on_sealed:
        result["provisional"] = on_sealed["provisional"]
    return result


def targets(backbone_rows, arms: Mapping[str, Any], comparisons: Mapping[str, Any],
            figures: Mapping[str, Any]) -> dict[str, Any]:
    """The issue's targets on arm M ({} before M has a seed). Each: what was measured, the
    target, "met", and for those that test one of the paper's claims the claim and its verdict.
    - "depth_error": M - backbone (compare, the backbone's rows standing in for every training
      seed), "relative" to the backbone's mean with "relative_ci95"; the claim "DR lowers the
      depth error" and the target DEPTH_GAIN_TARGET.
    - "epe", "d1_3px": M - backbone; met when the interval does not lie wholly above 0.
    - "far_bins" (figures' quadratic, M's first seed): bins beyond 50 m whose median error DR
      lowers, the share with its exact binomial 95 % interval; the claim "in most far bins"
      (share > 1/2) and the target FAR_BINS_TARGET.
    - "surface" (figures' surface number, M's first seed): pooled before and after, and the
      per-image change with its interval when measured; the claim "DR makes planar surfaces
      smoother" and the target "lower".
    - "precision": the widest comparison interval as a fraction of the backbone's error."""
    if "M" not in arms:
        return {}
    m, seeds_m = arms["M"]["rows"], list(arms["M"]["training_seeds"])
    base = backbone_metrics(backbone_rows)
    out: dict[str, Any] = {}
    for metric in ("depth_error", *NOT_WORSE):
        c = compare(m, [backbone_rows] * len(m), metric=metric, x_seeds=seeds_m,
                    y_seeds=seeds_m)
        out[metric] = {**c, "met": bool(c["ci95"][0] <= 0.0)}
    error = out["depth_error"]
    reference = base["depth_error"]["mean"]
    error.update({"relative": error["difference"] / reference,
                  "relative_ci95": [v / reference for v in error["ci95"]],
                  "claim": "Table 1: DR lowers the depth error", "target": DEPTH_GAIN_TARGET,
                  "met": bool(error["difference"] / reference <= DEPTH_GAIN_TARGET)})
    for metric in NOT_WORSE:
        out[metric]["target"] = "not worse: the interval not wholly above 0"
    quadratic = (figures or {}).get("quadratic")
    if quadratic is not None and quadratic["far_bins"]["bins"]:
        far = quadratic["far_bins"]
        share = far["bins_lower_after"] / far["bins"]
        interval = scipy.stats.binomtest(far["bins_lower_after"], far["bins"]).proportion_ci()
        out["far_bins"] = {
            "beyond_m": far["beyond_m"], "bins": far["bins"], "lower": far["bins_lower_after"],
            "share": share, "ci95": [float(interval.low), float(interval.high)],
            "claim": f"Fig. 2: beyond {far['beyond_m']:g} m DR lowers the median error in most "
                     "1-m bins",
            # "most" is a share above 1/2: the claim holds where 1/2 - share is below 0.
            "verdict": verdict([0.5 - float(interval.high), 0.5 - float(interval.low)]),
            "target": FAR_BINS_TARGET, "met": bool(share >= FAR_BINS_TARGET)}
    if quadratic is not None:
        a = {k: quadratic["coefficients"][k]["a"] for k in ("backbone", "refined")}
        if a["backbone"] is not None and a["refined"] is not None:
            out["quadratic"] = {
                "backbone": a["backbone"], "refined": a["refined"],
                "claim": "Fig. 2: DR shrinks the quadratic component of the fitted polynomial",
                "verdict": _quadratic_verdict(a["backbone"], a["refined"]), "met": None}
    surface = (figures or {}).get("surface")
    if surface is not None and surface.get("planar_pixels"):
        per_image = surface.get("per_image")
        out["surface"] = {
            "backbone": surface["backbone"], "refined": surface["refined"],
            "relative": evaluate.relative_change(surface["backbone"], surface["refined"]),
            "per_image": per_image,
            "claim": "Fig. 1: DR makes planar surfaces smoother (a lower surface number)",
            "verdict": None if per_image is None else verdict(per_image["ci95"]),
            "target": "lower after DR",
            "met": bool(surface["refined"] < surface["backbone"])}
    if comparisons:
        widest = max(c["ci95_half_width_fraction"] for c in comparisons.values())
        out["precision"] = {"widest": widest, "target": PRECISION,
                            "met": bool(widest <= PRECISION)}
    return out


def _quadratic_verdict(backbone: float, refined: float) -> str:
    """The paper's Fig. 2 reading of the fitted a (median error = a z^2 + b z + c): one fit a
    side, so there is no interval to give."""
    if backbone <= 0:
        return "does not apply: the backbone's fitted quadratic is not convex (no interval)"
    return f"{'lower' if refined < backbone else 'not lower'} after DR (no interval)"


def _target_lines(found: Mapping[str, Any]) -> list[str]:
    """The targets table: target, measured, the target's value, met, the claim, its verdict."""
    if not found:
        return []
    met = {True: "met", False: "**not met**", None: ""}

    def row(name, measured, wanted, key, claim="", said=""):
        return f"| {name} | {measured} | {wanted} | {met[found[key]['met']]} | {claim} | {said} |"

    error = found["depth_error"]
    low, high = (100 * v for v in error["relative_ci95"])
    lines = ["The issue's targets, on arm M (mean over its training seeds against the backbone, "
             "paired per image, 95 % intervals):", "",
             "| Target | measured | target | | the paper's claim | verdict |",
             "|---|---|---|---|---|---|",
             row("Table 1: depth error", f"{error['difference']:+.3f} m "
                 f"({100 * error['relative']:+.1f} %, [{low:+.1f}, {high:+.1f}] %)",
                 f"{100 * DEPTH_GAIN_TARGET:+.1f} %", "depth_error",
                 "DR lowers the depth error", error["verdict"])]
    for metric in NOT_WORSE:
        c = found[metric]
        cell = (lambda v: f"{v:+.3f} px") if metric == "epe" else (
            lambda v: f"{100 * v:+.2f} points")
        lines.append(row(f"{evaluate.METRIC_TITLES[metric]} not worse",
                         f"{cell(c['difference'])} [{cell(c['ci95'][0])}, {cell(c['ci95'][1])}]",
                         "not above 0", metric))
    far = found.get("far_bins")
    if far is not None:
        lines.append(row(
            f"Fig. 2: bins beyond {far['beyond_m']:g} m with a lower median error (first seed)",
            f"{far['lower']} of {far['bins']} ({100 * far['share']:.0f} %, "
            f"[{100 * far['ci95'][0]:.0f}, {100 * far['ci95'][1]:.0f}] %)",
            f"≥ {100 * FAR_BINS_TARGET:.0f} %", "far_bins",
            "DR lowers the far error in most bins", far["verdict"]))
    if "quadratic" in found:
        quadratic = found["quadratic"]
        lines.append(row("Fig. 2: the fitted quadratic's z² coefficient a (first seed)",
                         f"{quadratic['backbone']:.3e} → {quadratic['refined']:.3e} 1/m", "",
                         "quadratic", "DR shrinks the quadratic component",
                         quadratic["verdict"]))
    surface = found.get("surface")
    if surface is not None:
        per_image = surface["per_image"]
        spread = "no per-image interval recorded" if per_image is None else (
            f"per image {100 * per_image['relative']:+.1f} %, "
            f"[{100 * per_image['ci95'][0] / per_image['before']:+.1f}, "
            f"{100 * per_image['ci95'][1] / per_image['before']:+.1f}] %")
        lines.append(row("Fig. 1: surface number on planar truth (first seed)",
                         f"{surface['backbone']:.4f} → {surface['refined']:.4f} "
                         f"({100 * surface['relative']:+.1f} %; {spread})", "lower", "surface",
                         "DR makes surfaces smoother", surface["verdict"] or "no interval"))
    if "precision" in found:
        lines.append(row("Precision: the widest comparison interval",
                         f"±{100 * found['precision']['widest']:.1f} % of the backbone",
                         f"±{100 * PRECISION:.0f} %", "precision"))
    return lines + [""]


def _cell(name: str, value: Mapping[str, float]) -> str:
    return evaluate.format_value(name, value["mean"], value["se"])


def markdown(report: Mapping[str, Any], details: Mapping[str, Any]) -> str:
    """The RESULTS.md section: arms, comparisons with verdicts, the curve, Figs 1 and 2, the
    surface number and the cross-calibration. details: "command", "machine", "quick", "budget"
    (curve or None), "learning_rate" (O's choice or None), "quadratic", "surface", "crosscal",
    "seeds" (validation and training seeds), "backbone_weights", "ship" (ship_decision's
    result with "m_seed" and "validation", or None)."""
    names = evaluate.METRIC_NAMES
    header = "| | " + " | ".join(evaluate.METRIC_TITLES[n] for n in names) + " |"
    rule = "|---" * (len(names) + 1) + "|"
    base = report["backbone"]["metrics"]
    lines = ["## The paper's comparisons on the sealed test set (Tables 1, 3, 4; Figs 1, 2)", ""]
    if details["quick"]:
        lines += [f"**This is {SMOKE_LABEL}**: tiny images, data and steps (`--quick`), so that "
                  "CI runs every step; no number here says anything about the paper.", ""]
    sealed = report["sealed"]
    lines += [
        "Regenerate (finished runs are reused from their records; every run of the grid not "
        "finished yet trains, resuming from its checkpoints; add `--runs ARM:SEED,...` to train "
        "only those, e.g. one a session, docs/PAPER_RUNS.md):", "", "```",
        whole_grid_command(details["command"]), "```", "",
        f"Sealed test set: {sealed['pairs']} synthetic pairs of seed(s) "
        f"{', '.join(map(str, sealed['seeds']))} (used for these tables only; docs/RESULTS.md "
        f"§ Seeds). Training scenes: seed {details['seeds']['training']}; choices (budget, O's "
        f"learning rate) on validation seeds {details['seeds']['validation']}. Backbone weights "
        f"{details['backbone_weights']}. Machine: {details['machine']}. Mean ± standard error "
        "over training seeds (over the sealed images for the backbone and for an arm with one "
        "seed); per-image means over pixels <= 100 m.", "",
        header, rule, "| backbone | " + " | ".join(_cell(n, base[n]) for n in names) + " |"]
    not_run = report.get("not_run_yet", {}).get("runs", {})
    order = ("M", "A", "A_s", "O", "O+M")
    arm_names = sorted({*report["arms"], *not_run},
                       key=lambda a: (order.index(a) if a in order else len(order), a))
    for name in arm_names:
        arm, absent = report["arms"].get(name), not_run.get(name, [])
        later = (f"; seed{'s' if len(absent) > 1 else ''} {', '.join(map(str, absent))} "
                 f"{NOT_RUN}") if absent else ""
        if arm is None:
            lines.append(f"| {name} ({NOT_RUN}: seeds {', '.join(map(str, absent))}) | "
                         + " | ".join("—" for _ in names) + " |")
            continue
        count = len(arm["training_seeds"])
        lines.append(f"| {name} ({count} seed{'s' if count > 1 else ''}, {arm['steps']} steps, "
                     f"{arm['wall_seconds']:.0f} s/run{later}) | "
                     + " | ".join(_cell(n, arm["metrics"][n]) for n in names) + " |")
    if not_run:
        lines += ["", "**The grid is not finished**: " + "; ".join(
            f"{arm} seed{'s' if len(s) > 1 else ''} {', '.join(map(str, s))}"
            for arm, s in not_run.items()) + f" {NOT_RUN} (their rows and comparisons say so)."]
    lines += ["", "| Claim | X − Y depth error (m) | 95 % interval | ± of backbone | verdict |",
              "|---|---|---|---|---|"]
    claims = {name: claim for name, _, _, claim in COMPARISONS}
    for name, _, _, _ in COMPARISONS:
        c = report["comparisons"].get(name)
        if c is None:
            lines.append(f"| {name}: {claims[name]} | {NOT_RUN} | | | {NOT_RUN} |")
            continue
        width = c.get("ci95_half_width_fraction")
        shown = "" if width is None else f"±{100 * width:.1f} %"
        short = "; ".join(f"{arm} has {n['training_seeds']} of {n['of']} training seeds"
                          for arm, n in c.get("provisional", {}).items())
        said = c["verdict"] if not short else f"{c['verdict']} (provisional: {short})"
        pairs = f" ({c['pairs']} pairs)" if "sealed_only" in c else ""
        lines.append(f"| {name}: {claims[name]}{pairs} | {c['difference']:+.3f} ± {c['se']:.3f} | "
                     f"[{c['ci95'][0]:+.3f}, {c['ci95'][1]:+.3f}] | {shown} | {said} |")
    lines += _more_lines(report)
    if any("provisional" in c for c in report["comparisons"].values()):
        lines += ["", "A provisional verdict may still move when the grid is finished: the "
                  "seeds' share of an interval pairs seed k of one arm with seed k of the other, "
                  "so with one seed in an arm the interval holds the images' noise only."]
    wide = [name for name, c in report["comparisons"].items() if c.get("precise") is False]
    unmeasured = [name for name, _, _, _ in COMPARISONS if name not in report["comparisons"]]
    if wide:
        met = f"**Not met** by {', '.join(wide)}: add training seeds or sealed pairs."
    elif unmeasured:
        met = f"Met by every comparison run so far; {', '.join(unmeasured)} {NOT_RUN}."
    else:
        met = "Met by every comparison above."
    if report["comparisons"]:
        lines += ["", f"Precision target: every 95 % interval within ±{100 * PRECISION:.0f} % of "
                  f"the backbone's depth error. {met}"]
    lines += [""] + _target_lines(report.get("targets", {}))
    lines += _budget_lines(details.get("budget")) + _rate_lines(details.get("learning_rate"))
    lines += _ship_lines(details.get("ship"))
    lines += _figure_lines(details)
    return "\n".join(lines) + "\n"


def _more_lines(report: Mapping[str, Any]) -> list[str]:
    more = report["sealed"].get("more")
    if not more:
        return []
    lines = []
    for name in more["comparisons"]:
        c = report["comparisons"][name]
        if "sealed_only" in c:
            alone = c["sealed_only"]
            lines.append(
                f"{name} is measured on the sealed pairs and {more['pairs']} more, "
                f"{more_seeds_text(more['sets'])} ({c['pairs']} in all): its per-image "
                f"differences spread too widely for {alone['pairs']} (docs/PAPER_RUNS.md). "
                f"On the {alone['pairs']} alone: {alone['difference']:+.3f} m, "
                f"95 % [{alone['ci95'][0]:+.3f}, {alone['ci95'][1]:+.3f}], {alone['verdict']}.")
        elif c.get("more_pairs"):
            lines.append(f"{name}'s {more['pairs']} more sealed pairs "
                         f"({more_seeds_text(more['sets'])}) are {c['more_pairs']}: it is "
                         "measured on the sealed set alone so far.")
    return ["", *lines] if lines else []


def _budget_lines(curve) -> list[str]:
    if curve is None:
        return ["Budget: given on the command line (`--budget`).", ""]
    steps = " | ".join(str(s) for s in curve["steps"])
    errors = " | ".join(f"{e:.3f}" for e in curve["depth_error"])
    return [f"Budget: {curve['budget']} steps, M's validation curve ({curve['rule']}; "
            f"{'met' if curve['converged'] else 'not met by the longest run'}), validation seed "
            f"{curve['validation']['seed']}, {curve['validation']['pairs']} pairs:", "",
            f"| step | {steps} |", "|---" * (len(curve["steps"]) + 1) + "|",
            f"| depth error (m) | {errors} |", "",
            *([f"The backbone alone on the same pairs: {curve['backbone_depth_error']:.3f} m.", ""]
              if curve.get("backbone_depth_error") is not None else [])]


def _rate_lines(choice) -> list[str]:
    if choice is None:
        return []
    cells = ", ".join(f"{rate}: {m['depth_error']:.3f} m" for rate, m in choice["metrics"].items())
    sweep = choice.get("sweep_steps", choice["steps"])
    trained = (f"each candidate trained {sweep} of the {choice['steps']} steps"
               if sweep != choice["steps"] else "each candidate trained the whole budget")
    return [f"O's learning rate: {choice['chosen']:g}, the lowest backbone depth error on "
            f"validation seed {choice['validation']['seed']} ({cells}; {trained}).", ""]


def _ship_lines(ship) -> list[str]:
    if ship is None:
        return ["Shipping: not decided yet (it needs the weights of a finished M seed under "
                "OUT).", ""]
    c, means, where = ship["comparison"], ship["means"], ship["validation"]
    if ship["ship"]:
        outcome = ("within noise of the shipped refiner or better: **M's weights ship** "
                   "(`drjax refiner package`), so the shipped refiner comes from this recipe")
    else:
        outcome = ("worse than the shipped refiner beyond noise: **the shipped refiner stays**, "
                   "and it is not reproduced by one command")
    return [f"Shipping (validation seed {where['seed']}, {where['pairs']} pairs): arm M seed "
            f"{ship['m_seed']} {means['M']:.3f} m, the shipped refiner {means['shipped']:.3f} m "
            f"(backbone {means['backbone']:.3f} m); M − shipped {c['difference']:+.3f} m, 95 % "
            f"interval [{c['ci95'][0]:+.3f}, {c['ci95'][1]:+.3f}]: M is {outcome}.", ""]


def _figure_lines(details) -> list[str]:
    lines = []
    quadratic = details.get("quadratic")
    if quadratic is not None:
        a = {k: quadratic["coefficients"][k]["a"] for k in ("backbone", "refined")}
        far = quadratic["far_bins"]
        lines += ["Fig. 2 (arm M, first training seed): median error per 1 m bin of true depth "
                  f"with the fitted quadratic; a {a['backbone']:.3e} -> {a['refined']:.3e} 1/m; "
                  f"beyond {far['beyond_m']:g} m the median error is lower after DR in "
                  f"{far['bins_lower_after']} of {far['bins']} bins.", "",
                  "![quadratic](paper/quadratic.png)", ""]
    surface = details.get("surface")
    if surface is not None and surface["planar_pixels"]:
        lines += ["Fig. 1 (arm M): shading images of the backbone, DR and the ground truth. "
                  "Surface number, mean |ΔZ − ΔZ_gt| / Z_gt on the "
                  f"{surface['planar_pixels']} evaluated pixels whose truth is planar: "
                  f"{surface['backbone']:.4f} before DR, {surface['refined']:.4f} after "
                  f"({100 * evaluate.relative_change(surface['backbone'], surface['refined']):+.1f}"
                  " %). How much of it is the backbone's grid ripple, and which refiner removes "
                  "what: `drjax experiment ripple` on validation scenes (docs/PAPER_RUNS.md, "
                  "\"Fig. 1's grid\").", "", "![shading](paper/shading.png)", ""]
    cross = details.get("crosscal")
    if cross is not None:
        from drjax.experiments.crosscal import crosscal_markdown

        lines += ["Cross-calibration (arm M, trained on the default camera, no retraining):", "",
                  crosscal_markdown(cross).rstrip(), ""]
    return lines


def replace_section(text: str, section: str) -> str:
    """`text` with its paper section (between START and END) replaced, or appended."""
    block = f"{START}\n{section.rstrip()}\n{END}\n"
    start, end = text.find(START), text.find(END)
    if 0 <= start < end:
        return text[:start] + block + text[end + len(END):].lstrip("\n")
    return text.rstrip("\n") + "\n\n" + block


def published_section(text: str) -> str | None:
    start, end = text.find(START), text.find(END)
    return text[start + len(START):end].strip("\n") if 0 <= start < end else None


def whole_grid_command(command: str) -> str:
    """`command` (a `drjax experiment paper` command line) without its `--runs` option: the
    command that regenerates the tables and finishes the whole grid."""
    words, kept = shlex.split(command), []
    skip = False
    for word in words:
        if skip:
            skip = False
        elif word == "--runs":
            skip = True
        elif not word.startswith("--runs="):
            kept.append(word)
    return shlex.join(kept)


def carry_over(old: str, text: str) -> str:
    """`text` (a regenerated RESULTS.md) with the paper section and the hand-written "## Seeds"
    section of the page it replaces, `old`, kept."""
    paper = published_section(old)
    text = text if paper is None else replace_section(text, paper)
    start = old.find("\n## Seeds\n")
    if start < 0:
        return text
    ends = [i for i in (old.find("\n## ", start + 1), old.find("\n<!-- ", start + 1)) if i >= 0]
    seeds = old[start + 1:min(ends, default=len(old))].rstrip("\n") + "\n"
    return text if seeds in text else text.rstrip("\n") + "\n\n" + seeds
