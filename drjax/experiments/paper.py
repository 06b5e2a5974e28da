"""The paper's comparisons on a sealed test set: `drjax experiment paper --out DIR`.

One recipe (configs/synthetic_paper.py, the paper's network, with the schedule of the shipped
refiner's first stage: RECIPE_OVERRIDES), five arms, all on one learned backbone (its weights
hash recorded):
- M: the paper's refiner (multiplicative residual; inputs Z_a, I_l, I_r warped; no clamp);
- A: the paper's naive additive, Z = Z_a + f with f in metres (model.mode "additive_naive");
- A_s: drjax's calibration-equivariant additive (model.mode "additive");
- O: one-step, the backbone itself fine-tuned with the depth loss (drjax.experiments.onestep),
  its learning rate chosen on validation scenes among ONE_STEP_LEARNING_RATES;
- O+M: M trained on O's disparities.
Every arm trains on the same scenes (seeds.PAPER_TRAINING_SEEDS) for the same steps and batch,
from the same initialisation per training seed, and is scored on the sealed scenes
(seeds.SEALED_TEST_SEEDS). The step budget is a number, or "auto": M trained once with
checkpoints and scored on validation scenes, the budget the first step where the last quarter of
the steps gained less than 1 % (drjax.experiments.paper_report.choose_budget).

Layout under OUT: data/<name> (prepared data sets), runs/<arm>/seed<k>/ (recipe.json, run.json,
train/ the workdir, sealed.json its per-image scores), budget/ (the curve), paper/ (figures),
crosscal/,
PAPER.md and paper_comparisons.json. Every step is skipped when its output exists, so rerunning
the same command resumes; a run folder made with another recipe is refused, naming the change.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib
import time
from collections.abc import Sequence
from typing import Any

from drjax import evaluate
from drjax.errors import ConfigError, InputError
from drjax.experiments import _common, seeds
from drjax.experiments.paper_report import SMOKE_LABEL

ARMS = ("M", "A", "A_s", "O", "O+M")
REFINER_MODES = {"M": "multiplicative", "A": "additive_naive", "A_s": "additive",
                 "O+M": "multiplicative"}
REFINER_CONFIG = "synthetic_paper"
# The schedule of configs/refiner_pretrain.py's first stage (the shipped refiner's start).
RECIPE_OVERRIDES = ("train.warmup_steps=100", "train.log_every=50", "train.checkpoint_every=250")
ONE_STEP_LEARNING_RATES = (3e-5, 1e-4, 3e-4)
OTHER_CAMERA = {"focal": 1000.0, "baseline": 0.25}


@dataclasses.dataclass(frozen=True)
class Sizes:
    """Pairs per data set (all height x width px), the auto budget's longest run and its
    checkpoints, and the overrides of every refiner config."""

    height: int
    width: int
    train_pairs: int
    validation_pairs: int
    sealed_pairs: int
    crosscal_pairs: int
    max_budget: int
    curve_points: int
    overrides: tuple[str, ...] = ()
    learning_rates: tuple[float, ...] = ONE_STEP_LEARNING_RATES


FULL = Sizes(192, 384, train_pairs=1200, validation_pairs=200, sealed_pairs=seeds.SEALED_PAIRS,
             crosscal_pairs=200, max_budget=8000, curve_points=16)
# Seconds of CPU: a tiny U-Net on a handful of small scenes (a smoke run, never results). One
# learning rate for O: each candidate compiles its own fine-tuning step, the run's largest cost.
QUICK = Sizes(64, 128, train_pairs=8, validation_pairs=3, sealed_pairs=4, crosscal_pairs=3,
              max_budget=8, curve_points=4, overrides=(
                  "data.crop_size=(32, 64)", "model.features=(8, 16)", "train.batch_size=4",
                  "train.warmup_steps=2", "train.log_every=2"), learning_rates=(1e-4,))


def parse_arms(text: str | None) -> tuple[str, ...]:
    """"M,A,..." as arm names in ARMS order; ConfigError naming the choices for another name."""
    if not text:
        return ARMS
    asked = [name.strip() for name in text.split(",") if name.strip()]
    unknown = [name for name in asked if name not in ARMS]
    if unknown or not asked:
        raise ConfigError(f"--arms: no arm named {', '.join(map(repr, unknown)) or repr(text)}; "
                          f"choose from {', '.join(ARMS)}")
    return tuple(arm for arm in ARMS if arm in asked)


def parse_budget(text: str | int | None) -> int | str:
    """A positive step count or "auto"; ConfigError naming both choices otherwise."""
    if text is None or text == "auto":
        return "auto"
    try:
        value = int(text)
    except (TypeError, ValueError):
        value = 0
    if value < 1 or str(text).strip() != str(value):
        raise ConfigError(f"--budget: {text!r} is neither a positive step count nor 'auto'; "
                          "choose N (optimizer steps, e.g. 4000) or auto")
    return value


def recipe_difference(recorded: dict, wanted: dict) -> list[str]:
    """The keys on which two recipes differ, as "key: X there, Y now" (empty: the same)."""
    return [f"{key}: {recorded.get(key)!r} there, {wanted.get(key)!r} now"
            for key in sorted(set(recorded) | set(wanted)) if recorded.get(key) != wanted.get(key)]


def config_hash(config) -> str:
    """A hash of everything a config trains with except where it reads from (data.dir,
    train.init_from: paths, pinned by the recipe's data and backbone hashes instead)."""
    values = config.to_dict()
    values.get("data", {}).pop("dir", None)
    values.get("train", {}).pop("init_from", None)
    text = json.dumps(values, sort_keys=True, default=str)
    return hashlib.sha256(text.encode()).hexdigest()[:16]


@dataclasses.dataclass
class Paper:
    """Where the experiment writes, with what: see the module docstring."""

    out: pathlib.Path
    quick: bool = False
    arms: Sequence[str] = ARMS
    budget: int | str = "auto"
    training_seeds: int = 2
    backbone_checkpoint: str | None = None
    overrides: Sequence[str] = ()
    height: int | None = None
    width: int | None = None
    max_depth: float = 100.0
    command: str = "drjax experiment paper"
    progress: bool = True

    def __post_init__(self):
        self.out = pathlib.Path(self.out)
        if self.training_seeds < 1:
            raise ConfigError(f"--training-seeds must be >= 1, got {self.training_seeds}")
        base = QUICK if self.quick else FULL
        self.sizes = dataclasses.replace(base, height=int(self.height or base.height),
                                         width=int(self.width or base.width))
        self._weights: dict[str | None, str] = {}

    # --- data ---------------------------------------------------------------------------

    def weights(self, checkpoint: str | None = None) -> str:
        """The content hash of a learned backbone's weights (None: this experiment's)."""
        from drjax.backbones.learned import weights_fingerprint

        key = checkpoint or self.backbone_checkpoint
        if key not in self._weights:
            self._weights[key] = weights_fingerprint(key)
        return self._weights[key]

    def data(self, name: str, *, seed: int, pairs: int, checkpoint: str | None = None,
             **camera) -> str:
        """OUT/data/<name>: `pairs` scenes of `seed` through the backbone (all in one split)."""
        options = dict(num_examples=int(pairs), height=self.sizes.height,
                       width=self.sizes.width, seed=int(seed), backbone="learned",
                       backbone_options={"checkpoint": checkpoint or self.backbone_checkpoint},
                       test_fraction=0.0, num_folds=1, **camera)
        return _common.prepare_once(self.out / "data" / name, source="synthetic", **options)

    def sealed(self, checkpoint: str | None = None, tag: str = "") -> str:
        return self.data(f"sealed{tag}", seed=seeds.SEALED_TEST_SEEDS[0],
                         pairs=self.sizes.sealed_pairs, checkpoint=checkpoint)

    def training_data(self, checkpoint: str | None = None, tag: str = "") -> str:
        return self.data(f"train{tag}", seed=seeds.PAPER_TRAINING_SEEDS[0],
                         pairs=self.sizes.train_pairs, checkpoint=checkpoint)

    def validation(self, seed: int, checkpoint: str | None = None, tag: str = "") -> str:
        return self.data(f"validation{seed}{tag}", seed=seed, pairs=self.sizes.validation_pairs,
                         checkpoint=checkpoint)

    # --- runs ---------------------------------------------------------------------------

    def refiner_config(self, mode: str, *, seed: int, steps: int, data_dir: str,
                       extra: Sequence[str] = ()):
        config = _common.load_config(REFINER_CONFIG, [
            *RECIPE_OVERRIDES, *self.sizes.overrides, *self.overrides, f"model.mode={mode}",
            f"seed={seed}", f"train.steps={steps}", "train.init_from=", "eval.max_examples=0",
            *extra])
        config.train.warmup_steps = min(int(config.train.warmup_steps), max(1, steps // 10))
        config.train.checkpoint_every = min(int(config.train.checkpoint_every), steps)
        config.data.dir = str(data_dir)
        return config

    def recipe(self, config, *, arm: str, seed: int, **more) -> dict[str, Any]:
        return {"arm": arm, "training_seed": int(seed), "config_hash": config_hash(config),
                "backbone_weights": self.weights(), "steps": int(config.train.steps),
                "training_scenes": {"seed": seeds.PAPER_TRAINING_SEEDS[0],
                                    "pairs": self.sizes.train_pairs,
                                    "size": [self.sizes.height, self.sizes.width]}, **more}

    def train(self, run_dir: pathlib.Path, config, recipe: dict[str, Any]) -> pathlib.Path:
        """Trains `config` in run_dir/train unless done (an interrupted run resumes from its
        checkpoint); run_dir/run.json keeps the command, steps, wall time and machine."""
        require_recipe(run_dir, recipe)
        workdir = run_dir / "train"
        record_path = run_dir / "run.json"
        record = json.loads(record_path.read_text()) if record_path.is_file() else {
            "wall_seconds": 0.0, "sessions": []}
        if _common.finished(workdir, config.train.steps) is None:
            from drjax.experiments.results import hardware

            start, finished = time.perf_counter(), False
            try:
                _common.train(config, workdir)
                finished = True
            finally:  # an interrupted session's time counts too: the rerun resumes its steps
                seconds = time.perf_counter() - start
                record["wall_seconds"] = round(float(record["wall_seconds"]) + seconds, 1)
                record["sessions"].append({"command": self.command, "machine": hardware(),
                                           "seconds": round(seconds, 1), "finished": finished})
                record.update(steps=int(config.train.steps), command=self.command)
                evaluate.write_json(record_path, record)
        return workdir

    def run_dir(self, arm: str, seed: int) -> pathlib.Path:
        return self.out / "runs" / arm.replace("+", "_plus_") / f"seed{seed}"

    def budget_steps(self) -> tuple[int, dict[str, Any] | None]:
        """(the step budget, the validation curve it came from or None for a given budget)."""
        if self.budget != "auto":
            return int(self.budget), None
        from drjax.experiments import paper_report

        path = self.out / "budget" / "curve.json"
        longest, points = self.sizes.max_budget, self.sizes.curve_points
        every = max(1, longest // points)
        config = self.refiner_config(
            REFINER_MODES["M"], seed=0, steps=longest, data_dir=self.training_data(),
            extra=[f"train.checkpoint_every={every}",
                   f"train.keep_checkpoints={longest // every + 1}"])
        recipe = self.recipe(config, arm="M (budget curve)", seed=0,
                             validation_seed=seeds.BUDGET_VALIDATION_SEED)
        run_dir = self.out / "budget"
        workdir = self.train(run_dir, config, recipe)
        if path.is_file():
            return int(json.loads(path.read_text())["budget"]), json.loads(path.read_text())
        from drjax import checkpoints, loading
        from drjax.data import pipeline

        validation = self.validation(seeds.BUDGET_VALIDATION_SEED)
        steps, errors = [], []
        for step in checkpoints.kept_steps(workdir):
            params, saved = checkpoints.restore_params(workdir, step=step)
            result = evaluate.evaluate(loading.build_model(saved), params,
                                       pipeline.iterate_examples(validation, split="all"),
                                       max_depth=self.max_depth, progress=self.progress)
            steps.append(int(step))
            errors.append(float(result.summary["refined"]["depth_error"]))
        curve = paper_report.choose_budget(steps, errors)
        curve["validation"] = {"seed": seeds.BUDGET_VALIDATION_SEED,
                               "pairs": self.sizes.validation_pairs}
        evaluate.write_json(path, curve)
        return int(curve["budget"]), curve

    def refiner_arm(self, arm: str, seed: int, steps: int) -> tuple[pathlib.Path, str]:
        """(workdir, its sealed data set) of refiner arm M, A, A_s or O+M."""
        extra: dict[str, Any] = {}
        if arm == "O+M":
            backbone = str(self.one_step(seed, steps))
            train_data = self.training_data(backbone, tag=f"-O-seed{seed}")
            sealed = self.sealed(backbone, tag=f"-O-seed{seed}")
            extra["one_step"] = json.loads((pathlib.Path(backbone).parent / "recipe.json"
                                            ).read_text())
        else:
            train_data, sealed = self.training_data(), self.sealed()
        config = self.refiner_config(REFINER_MODES[arm], seed=seed, steps=steps,
                                     data_dir=train_data)
        run_dir = self.run_dir(arm, seed)
        return self.train(run_dir, config, self.recipe(config, arm=arm, seed=seed, **extra)), \
            sealed

    def one_step_config(self, seed: int, steps: int, learning_rate: float):
        from drjax.experiments import embedded, onestep

        setup = embedded.Setup(out=self.out, config=REFINER_CONFIG,
                               overrides=[*self.sizes.overrides, *self.overrides],
                               backbone="learned", backbone_checkpoint=self.backbone_checkpoint,
                               seed=seed, max_depth=self.max_depth)
        batch = _common.load_config(REFINER_CONFIG, [*RECIPE_OVERRIDES, *self.sizes.overrides,
                                                     *self.overrides])
        return onestep.finetune_config(
            setup, self.training_data(), steps=steps, learning_rate=learning_rate,
            overrides=[f"train.batch_size={int(batch.train.batch_size)}",
                       f"train.checkpoint_every={min(250, steps)}"])

    def learning_rate(self, steps: int) -> tuple[float, dict[str, Any]]:
        """O's learning rate: each of sizes.learning_rates trains O's first training seed,
        the lowest backbone depth error on validation scenes wins
        (OUT/runs/O/learning_rate.json)."""
        path = self.out / "runs" / "O" / "learning_rate.json"
        if path.is_file():
            choice = json.loads(path.read_text())
            if (choice["steps"], choice["backbone_weights"], choice["candidates"]) == (
                    steps, self.weights(), list(self.sizes.learning_rates)):
                return float(choice["chosen"]), choice
        scores = {}
        for rate in self.sizes.learning_rates:
            workdir = self.one_step_run(0, steps, rate, f"O_lr{rate:g}")
            validation = self.validation(seeds.LEARNING_RATE_VALIDATION_SEED, str(workdir),
                                         tag=f"-O-lr{rate:g}")
            scores[f"{rate:g}"] = backbone_scores(validation, self.max_depth,
                                                  self.progress).summary["backbone"]
        chosen = min(self.sizes.learning_rates, key=lambda r: scores[f"{r:g}"]["depth_error"])
        choice = {"chosen": chosen, "steps": steps, "backbone_weights": self.weights(),
                  "candidates": list(self.sizes.learning_rates),
                  "validation": {"seed": seeds.LEARNING_RATE_VALIDATION_SEED,
                                 "pairs": self.sizes.validation_pairs},
                  "metrics": scores}
        evaluate.write_json(path, choice)
        return chosen, choice

    def one_step_run(self, seed: int, steps: int, rate: float, name: str) -> pathlib.Path:
        config = self.one_step_config(seed, steps, rate)
        return self.train(self.run_dir(name, seed), config,
                          self.recipe(config, arm="O", seed=seed, learning_rate=rate))

    def one_step(self, seed: int, steps: int) -> pathlib.Path:
        """Arm O's fine-tuned backbone of training seed `seed`: the learning rate is chosen
        first, and seed 0 of the chosen rate is the run the choice trained."""
        rate, _ = self.learning_rate(steps)
        return self.one_step_run(seed, steps, rate, f"O_lr{rate:g}")


def require_recipe(run_dir: pathlib.Path, recipe: dict[str, Any]) -> None:
    """Writes run_dir/recipe.json, or refuses (InputError naming what changed) a run folder
    made with another recipe or backbone, so it is never mixed into a table."""
    path = pathlib.Path(run_dir) / "recipe.json"
    wanted = json.loads(json.dumps(recipe))
    if path.is_file():
        recorded = json.loads(path.read_text())
        changed = recipe_difference(recorded, wanted)
        if changed:
            raise InputError("holds a run made with another recipe (" + "; ".join(changed)
                             + "); use another --out or delete this folder", run_dir)
        return
    evaluate.write_json(path, wanted)


def backbone_scores(data_dir, max_depth: float, progress: bool = True, on_image=None):
    """evaluate's result for the data set's backbone alone (its "refined" = its "backbone")."""
    import numpy as np

    from drjax.data import pipeline

    pairs = ((example, evaluate.clamped_backbone(example, max_input_depth=np.inf))
             for example in pipeline.iterate_examples(str(data_dir), split="all"))
    return evaluate.evaluate_predictions(pairs, max_depth=max_depth, on_image=on_image,
                                         progress=progress)


def sealed_scores(run_dir: pathlib.Path, data_dir: str, *, workdir=None, max_depth: float,
                  progress: bool = True) -> list[dict[str, Any]]:
    """Per-image rows of a run on the sealed set (cached in run_dir/sealed.json): the refiner in
    `workdir`, or with workdir None the data set's backbone alone."""
    from drjax.data import pipeline

    path = pathlib.Path(run_dir) / "sealed.json"
    info = pipeline.dataset_info(data_dir)
    key = {"weights": info.get("backbone_weights"), "pairs": info.get("num_examples"),
           "seed": info.get("seed"), "max_depth": float(max_depth)}
    if path.is_file():
        cached = json.loads(path.read_text())
        if cached["key"] == key:
            return cached["rows"]
    if workdir is None:
        result = backbone_scores(data_dir, max_depth, progress)
    else:
        result = _common.evaluate_checkpoint(workdir, data_dir, split="all",
                                             max_depth=max_depth, progress=progress)
    evaluate.write_json(path, {"key": key, "rows": result.rows})
    return result.rows


def _wall_seconds(run_dir: pathlib.Path) -> float:
    path = run_dir / "run.json"
    return float(json.loads(path.read_text())["wall_seconds"]) if path.is_file() else 0.0


def run_arms(paper: Paper, steps: int) -> tuple[dict[str, Any], dict[str, Any] | None]:
    """Trains (or reuses) every arm's training seeds and scores them on the sealed set:
    ({arm: {"rows", "training_seeds", "steps", "wall_seconds", "workdirs"}}, O's rate choice)."""
    arms, choice = {}, None
    for arm in paper.arms:
        rows, walls, workdirs = [], [], []
        for seed in range(paper.training_seeds):
            if arm == "O":
                workdir = paper.one_step(seed, steps)
                data, refiner = paper.sealed(str(workdir), tag=f"-O-seed{seed}"), None
            else:
                workdir, data = paper.refiner_arm(arm, seed, steps)
                refiner = workdir
            rows.append(sealed_scores(workdir.parent, data, workdir=refiner,
                                      max_depth=paper.max_depth, progress=paper.progress))
            walls.append(_wall_seconds(workdir.parent))
            workdirs.append(str(workdir))
        if arm == "O":
            choice = paper.learning_rate(steps)[1]
        arms[arm] = {"rows": rows, "training_seeds": list(range(paper.training_seeds)),
                     "steps": steps, "wall_seconds": sum(walls) / len(walls),
                     "workdirs": workdirs}
    return arms, choice


def m_figures(paper: Paper, workdir: pathlib.Path) -> dict[str, Any]:
    """Figs 1 and 2 and the surface number from arm M's first seed on the sealed set
    (OUT/paper/, reused while M's recipe is the same), and its cross-calibration."""
    from drjax.experiments import analysis, crosscal

    path = paper.out / "paper" / "figures.json"
    key = json.loads((workdir.parent / "recipe.json").read_text())
    if path.is_file() and json.loads(path.read_text())["key"] == key:
        return json.loads(path.read_text())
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
    figures = {"key": key, "quadratic": quadratic, "surface": surface.summary(),
               "crosscal": cross}
    evaluate.write_json(path, figures)
    return figures


def run_paper(paper: Paper, *, publish: str | None = None) -> dict[str, Any]:
    """Runs (or resumes) everything and writes OUT/paper_comparisons.json and OUT/PAPER.md
    (with `publish`: also DOCS/paper_comparisons.json, DOCS/paper/*.png and the section in
    DOCS/RESULTS.md). Returns the paper_comparisons.json content."""
    import shutil

    from drjax.experiments import paper_report
    from drjax.experiments.results import hardware

    if paper.quick and publish:
        raise ConfigError(f"--quick is {SMOKE_LABEL}; it does not --publish (drop one)")
    steps, curve = paper.budget_steps()
    backbone_rows = sealed_scores(paper.out / "runs" / "backbone", paper.sealed(),
                                  max_depth=paper.max_depth, progress=paper.progress)
    arms, choice = run_arms(paper, steps)
    figures = m_figures(paper, pathlib.Path(arms["M"]["workdirs"][0])) if "M" in arms else {}
    report = paper_report.comparisons_json(
        sealed={"seeds": seeds.SEALED_TEST_SEEDS, "pairs": paper.sizes.sealed_pairs},
        backbone_rows=backbone_rows, arms=arms)
    details = {"command": paper.command, "machine": hardware(), "quick": paper.quick,
               "budget": curve, "learning_rate": choice, "backbone_weights": paper.weights(),
               "seeds": {"training": seeds.PAPER_TRAINING_SEEDS[0],
                         "validation": [seeds.BUDGET_VALIDATION_SEED,
                                        seeds.LEARNING_RATE_VALIDATION_SEED]},
               **{k: v for k, v in figures.items() if k != "key"}}
    section = paper_report.markdown(report, details)
    evaluate.write_json(paper.out / "paper_comparisons.json", report)
    evaluate.write_json(paper.out / "paper_details.json", details)
    evaluate.write_text_atomic(paper.out / "PAPER.md", section)
    if publish:
        docs = pathlib.Path(publish)
        evaluate.write_json(docs / "paper_comparisons.json", report)
        (docs / "paper").mkdir(parents=True, exist_ok=True)
        for name in ("quadratic", "shading"):
            if (paper.out / "paper" / f"{name}.png").is_file():
                shutil.copyfile(paper.out / "paper" / f"{name}.png",
                                docs / "paper" / f"{name}.png")
        page = docs / "RESULTS.md"
        text = page.read_text() if page.is_file() else "# drjax results\n"
        evaluate.write_text_atomic(page, paper_report.replace_section(text, section))
    return report
