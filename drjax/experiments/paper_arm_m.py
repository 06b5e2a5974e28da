"""What arm M gives beyond its sealed scores: Figs 1 and 2 with the surface number, the
cross-calibration (trained at one f·b, tested at OTHER_CAMERA), and the shipping decision (M
against the shipped refiner on the budget's validation scenes, the issue's item 4). Each takes
`paper`, a drjax.experiments.paper.Paper (not imported here: paper.py imports this module)."""

from __future__ import annotations

import json
import pathlib
from typing import Any

from drjax import evaluate
from drjax.experiments import _common, seeds
from drjax.experiments.paper_records import portable, read_record, recipe_difference, write_record

OTHER_CAMERA = {"focal": 1000.0, "baseline": 0.25}
# Bumped when m_figures measures more: OUT/paper/figures.json of an older format is remade.
# 2: the surface number per image (its "per_image" interval).
FIGURES_FORMAT = 2


def m_figures(paper, workdir: pathlib.Path) -> dict[str, Any]:
    """Figs 1 and 2 and the surface number from arm M's first seed on the sealed set
    (OUT/paper/, reused while M's recipe is the same), and its cross-calibration."""
    from drjax.experiments import analysis, crosscal

    path = paper.out / "paper" / "figures.json"
    key = json.loads((workdir.parent / "recipe.json").read_text())
    cached = json.loads(path.read_text()) if path.is_file() else {}
    if cached.get("key") == key and cached.get("format") == FIGURES_FORMAT:
        figures = cached
        if paper.records is not None:
            evaluate.write_json(paper.records / "M" / "figures.json", portable(figures))
        return figures
    sealed = paper.sealed()
    pool, rows, surface = analysis.PixelPool(), analysis.ShadingRows(3), analysis.SurfacePool()

    def on_image(example, prediction, mask):
        for hook in (pool, rows, surface):
            hook(example, prediction, mask)

    _common.evaluate_checkpoint(workdir, sealed, split="all", max_depth=paper.max_depth,
                                on_image=on_image, progress=paper.progress)
    pixels = pool.arrays()
    quadratic = analysis.quadratic_analysis(pixels["gt"], pixels["backbone"], pixels["refined"],
                                            max_depth=paper.max_depth,
                                            min_count=20 if not paper.quick else 1)
    analysis.write_quadratic(quadratic, paper.out / "paper", label="learned")
    analysis.write_shading(rows, paper.out / "paper", label="learned")
    trained = _common.dataset_camera(sealed, split="all")
    trained.pop("num_test")
    other = paper.data("crosscal", seed=seeds.CROSS_CALIBRATION_SEED,
                       pairs=paper.sizes.crosscal_pairs, **OTHER_CAMERA)
    cross = crosscal.run_cross_calibration(
        workdir=workdir, out_dir=paper.out / "crosscal", max_depth=paper.max_depth,
        progress=paper.progress, cameras={
            "trained camera": {"data_dir": sealed, "split": "all", **trained},
            "other camera": {"data_dir": other, "split": "all", **OTHER_CAMERA}})
    figures = {"key": key, "format": FIGURES_FORMAT, "quadratic": quadratic,
               "surface": surface.summary(), "crosscal": cross}
    evaluate.write_json(path, figures)
    if paper.records is not None:
        evaluate.write_json(paper.records / "M" / "figures.json", portable(figures))
    return figures


def recorded_figures(paper, steps: int) -> dict[str, Any]:
    """M's figures from the records when M's first seed was trained in an earlier session
    ({} when there are none of this recipe)."""
    path = None if paper.records is None else paper.records / "M" / "figures.json"
    if path is None or not path.is_file():
        return {}
    figures = json.loads(path.read_text())
    return figures if figures["key"] == paper.arm_recipe("M", 0, steps) else {}


def ship_recipe(paper, seed: int, steps: int) -> dict[str, Any]:
    """What the shipping decision compares: arm M seed `seed`'s recipe, the shipped refiner's
    weights hash and the validation scenes (the budget curve's)."""
    from drjax import weights_folder
    from drjax.models import pretrained

    shipped = weights_folder.fingerprint(pretrained.load_for_inference(pretrained.WEIGHTS_DIR)[1])
    return {"arm": "ship", "m": paper.arm_recipe("M", seed, steps), "shipped_refiner": shipped,
            "validation": {"seed": seeds.BUDGET_VALIDATION_SEED,
                           "pairs": paper.sizes.validation_pairs,
                           "max_depth": float(paper.max_depth)}}


def _finished_m(paper, seed: int, steps: int, found: dict) -> pathlib.Path | None:
    """The workdir of M seed `seed` finished under OUT (trained now, or earlier in this OUT with
    the same recipe), else None (a recorded run keeps no weights)."""
    run = found.get(("M", seed))
    if run is not None and run["workdir"] is not None:
        return pathlib.Path(run["workdir"])
    run_dir = paper.run_dir("M", seed)
    recipe = run_dir / "recipe.json"
    if recipe.is_file() and not recipe_difference(json.loads(recipe.read_text()),
                                                  paper.arm_recipe("M", seed, steps)) \
            and _common.finished(run_dir / "train", steps):
        return run_dir / "train"
    return None


def ship_check(paper, steps: int, found: dict) -> dict[str, Any] | None:
    """The issue's item 4: arm M against the shipped refiner on the budget's validation scenes
    (paper_report.ship_decision), from its record (RECORDS/ship/) or scored now with the first
    M seed whose finished weights are under OUT; None when there is neither (a record of
    another recipe or shipped refiner is refused)."""
    from drjax.experiments import paper_report
    from drjax.models import pretrained

    folder = None if paper.records is None else paper.records / "ship"
    if folder is not None and (folder / "recipe.json").is_file():
        seed = int(json.loads((folder / "recipe.json").read_text())["m"]["training_seed"])
        if read_record(folder, ship_recipe(paper, seed, steps)) is not None:
            return json.loads((folder / "decision.json").read_text())
    finished = ((seed, _finished_m(paper, seed, steps, found))
                for seed in range(paper.seed_counts["M"]))
    seed, workdir = next(((s, w) for s, w in finished if w is not None), (None, None))
    if workdir is None:
        return None
    data = paper.validation(seeds.BUDGET_VALIDATION_SEED)
    rows = {name: _common.evaluate_checkpoint(source, data, split="all",
                                              max_depth=paper.max_depth,
                                              progress=paper.progress).rows
            for name, source in (("M", workdir), ("shipped", pretrained.SHIPPED))}
    recipe = ship_recipe(paper, seed, steps)
    decision = {**paper_report.ship_decision(rows["M"], rows["shipped"]), "m_seed": seed,
                "validation": recipe["validation"]}
    evaluate.write_json(paper.out / "ship" / "decision.json", decision)
    if folder is not None:
        write_record(folder, recipe=recipe, run_dir=None, paper=paper,
                     files={"decision.json": decision})
    return decision
