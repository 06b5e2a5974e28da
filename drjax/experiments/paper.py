"""The paper's comparisons on a sealed test set: `drjax experiment paper --out DIR`.

One recipe (configs/synthetic_paper.py, the paper's network with GroupNorm in its U-Net, and
the schedule of the shipped refiner's first stage: RECIPE_OVERRIDES), five arms, all on one
learned backbone (its weights hash recorded):
- M: the paper's refiner (multiplicative residual; inputs Z_a, I_l, I_r warped; no clamp);
- A: the paper's naive additive, Z = Z_a + f with f in metres (model.mode "additive_naive");
- A_s: drjax's calibration-equivariant additive (model.mode "additive");
- O: one-step, the backbone itself fine-tuned with the depth loss (drjax.experiments.onestep),
  its learning rate chosen on validation scenes among ONE_STEP_LEARNING_RATES, each candidate
  trained for a quarter of the budget (Sizes.sweep_fraction; docs/PAPER_RUNS.md, "O's learning
  rate");
- O+M: M trained on O's disparities.
Every arm trains on the same scenes (seeds.PAPER_TRAINING_SEEDS) for the same steps and batch,
from the same initialisation per training seed, and is scored on the sealed scenes
(seeds.SEALED_TEST_SEEDS; the arms of the comparisons 600 pairs cannot measure precisely also
on more sealed scenes, drjax.experiments.paper_more). The step budget is a number, or "auto": M
trained once with checkpoints and scored on validation scenes, the budget the first step where
the last quarter of the steps gained less than 1 % (drjax.experiments.paper_report.choose_budget).

Layout under OUT: data/<name> (prepared data sets), runs/<arm>/seed<k>/ (recipe.json, run.json,
train/ the workdir, sealed.json its per-image scores), budget/ (the curve), paper/ (figures),
crosscal/,
PAPER.md and paper_comparisons.json. Every step is skipped when its output exists, so rerunning
the same command resumes; a run folder made with another recipe is refused, naming the change.

Records (RECORDS, by default DOCS/paper_runs with --publish, or --records DIR; written and read
by drjax.experiments.paper_records): the small, portable, committed result of every finished
run, so that the grid can be spread over sessions that keep nothing but the git repository:
budget/ (curve.json, recipe.json, run.json), backbone/ (the backbone alone on the sealed set),
<arm>/seed<k>/ (recipe.json, run.json, sealed.json: its per-image sealed scores as columns),
O/lr<rate>/ (each learning-rate candidate's validation.json, so the choice can be spread over
sessions), O/learning_rate.json, M/figures.json, ship/ (arm M against the shipped refiner on
validation scenes: decision.json).
A run whose record exists is skipped (a record of another recipe or backbone is refused, naming
the difference); `--runs M:0,A:1` trains only those runs; the tables cover the whole grid, a
missing (arm, seed) stated as "not run yet". `--status` says where the grid stands without
training (drjax.experiments.paper_status).
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import pathlib
import time
from collections.abc import Mapping, Sequence
from typing import Any

from drjax import evaluate
from drjax.errors import ConfigError, InputError
from drjax.experiments import _common, paper_more, seeds
from drjax.experiments.paper_args import ARMS, DEFAULT_TRAINING_SEEDS, parse_training_seeds
from drjax.experiments.paper_arm_m import m_figures, recorded_figures, ship_check
from drjax.experiments.paper_records import (
    plain,
    portable,
    read_record,
    recipe_difference,
    require_recipe,
    write_record,
)
from drjax.experiments.paper_report import SMOKE_LABEL
from drjax.experiments.paper_scores import backbone_scores, sealed_scores

REFINER_MODES = {"M": "multiplicative", "A": "additive_naive", "A_s": "additive",
                 "O+M": "multiplicative"}
REFINER_CONFIG = "synthetic_paper"
# The schedule of configs/refiner_pretrain.py's first stage (the shipped refiner's start), and
# GroupNorm in the U-Net: without it M from random weights gained 3.4 % in 8000 steps on the
# stage-21 backbone, with it 7.1 % in 1000 (validation seed 100; docs/PAPER_RUNS.md,
# "Normalisation").
RECIPE_OVERRIDES = ("train.warmup_steps=100", "train.log_every=50", "train.checkpoint_every=250",
                    "model.normalization=group")
ONE_STEP_LEARNING_RATES = (3e-5, 1e-4, 3e-4)
# O's learning-rate candidates train budget // SWEEP_FRACTION steps (a cosine of their own):
# at full length one O candidate is 3.6 h on two CPU cores, the three together longer than the
# whole rest of the grid. Decided 2026-12-23, before any O run (docs/PAPER_RUNS.md).
SWEEP_FRACTION = 4
RECORDS_NAME = "paper_runs"  # DOCS/paper_runs: the committed records (--publish's default)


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
    sweep_fraction: int = SWEEP_FRACTION
    # Pairs of each seed of seeds.SEALED_MORE_SEEDS, in order (drjax.experiments.paper_more).
    more_pairs: tuple[int, ...] = ()


FULL = Sizes(192, 384, train_pairs=1200, validation_pairs=200, sealed_pairs=seeds.SEALED_PAIRS,
             crosscal_pairs=200, max_budget=8000, curve_points=16,
             more_pairs=tuple(pairs for _, pairs in seeds.SEALED_MORE_SETS))
# Seconds of CPU: a tiny U-Net on a handful of small scenes (a smoke run, never results). One
# learning rate for O, trained at the whole budget so that it is O:0 too: each candidate
# compiles its own fine-tuning step, the run's largest cost.
QUICK = Sizes(64, 128, train_pairs=8, validation_pairs=3, sealed_pairs=4, crosscal_pairs=3,
              max_budget=8, curve_points=4, overrides=(
                  "data.crop_size=(32, 64)", "model.features=(8, 16)", "train.batch_size=4",
                  "train.warmup_steps=2", "train.log_every=2"), learning_rates=(1e-4,),
              sweep_fraction=1, more_pairs=(3, 2))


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
    training_seeds: int | str | Mapping[str, int] = DEFAULT_TRAINING_SEEDS
    backbone_checkpoint: str | None = None
    overrides: Sequence[str] = ()
    height: int | None = None
    width: int | None = None
    max_depth: float = 100.0
    command: str = "drjax experiment paper"
    progress: bool = True
    runs: Sequence[tuple[str, int]] | None = None
    records: pathlib.Path | None = None

    def __post_init__(self):
        self.out = pathlib.Path(self.out)
        self.records = None if self.records is None else pathlib.Path(self.records)
        self.seed_counts = parse_training_seeds(self.training_seeds)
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

    def more_sets(self) -> list[tuple[int, int]]:
        """(seed, pairs) of each set of more sealed pairs (drjax.experiments.paper_more)."""
        return [(int(seed), int(pairs)) for seed, pairs in
                zip(seeds.SEALED_MORE_SEEDS, self.sizes.more_pairs, strict=True)
                if pairs > 0]

    def sealed_more(self, checkpoint: str | None = None, tag: str = "",
                    seed: int = seeds.SEALED_MORE_SEED) -> str:
        """OUT/data/sealed-more[<seed>]<tag>: the more sealed pairs of `seed` (the first
        seed's folder has no seed in its name, as before there were more)."""
        name = "sealed-more" if seed == seeds.SEALED_MORE_SEED else f"sealed-more{seed}"
        return self.data(f"{name}{tag}", seed=seed, pairs=dict(self.more_sets())[seed],
                         checkpoint=checkpoint)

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
        checkpoint); run_dir/run.json keeps the command, steps, wall time and machine of every
        session, a killed one's too (close_killed_sessions)."""
        require_recipe(run_dir, recipe)
        workdir = run_dir / "train"
        record_path = run_dir / "run.json"
        record = json.loads(record_path.read_text()) if record_path.is_file() else {
            "wall_seconds": 0.0, "sessions": []}
        if close_killed_sessions(record, workdir):
            evaluate.write_json(record_path, record)
        if _common.finished(workdir, config.train.steps) is None:
            from drjax.experiments.results import hardware

            # Written before training starts, so that a session killed without a chance to
            # write (SIGKILL, the machine's end) is still on record for the next one to close.
            session = {"command": self.command, "machine": hardware(),
                       "started": round(time.time(), 1), "seconds": None, "finished": False}
            record["sessions"].append(session)
            record.update(steps=int(config.train.steps), command=self.command)
            evaluate.write_json(record_path, record)
            start, finished = time.perf_counter(), False
            try:
                _common.train(config, workdir)
                finished = True
            finally:  # an interrupted session's time counts too: the rerun resumes its steps
                seconds = time.perf_counter() - start
                record["wall_seconds"] = round(float(record["wall_seconds"]) + seconds, 1)
                session.update(seconds=round(seconds, 1), finished=finished)
                evaluate.write_json(record_path, record)
        return workdir

    def run_dir(self, arm: str, seed: int) -> pathlib.Path:
        return self.out / "runs" / arm.replace("+", "_plus_") / f"seed{seed}"

    def record_dir(self, arm: str, seed: int) -> pathlib.Path | None:
        if self.records is None:
            return None
        return self.records / arm.replace("+", "_plus_") / f"seed{seed}"

    def grid(self) -> list[tuple[str, int]]:
        return [(arm, seed) for arm in ARMS for seed in range(self.seed_counts[arm])]

    def selected(self) -> set[tuple[str, int]]:
        """The runs this invocation trains when they are not recorded yet (O+M:k trains on O:k's
        disparities, so it brings O:k along)."""
        if self.runs is not None:
            runs = set(self.runs)
        else:
            runs = {(arm, seed) for arm in self.arms for seed in range(self.seed_counts[arm])}
        return runs | {("O", seed) for arm, seed in runs if arm == "O+M"}

    def sealed_key(self) -> dict[str, Any]:
        return {"seed": seeds.SEALED_TEST_SEEDS[0], "pairs": self.sizes.sealed_pairs,
                "max_depth": float(self.max_depth)}

    def more_key(self, seed: int = seeds.SEALED_MORE_SEED) -> dict[str, Any]:
        return {"seed": int(seed), "pairs": dict(self.more_sets())[seed],
                "max_depth": float(self.max_depth)}

    def arm_recipe(self, arm: str, seed: int, steps: int) -> dict[str, Any] | None:
        """The recipe run (arm, seed) trains with, computed without training or preparing data
        (None for O and O+M while O's learning rate is not chosen yet)."""
        if arm in ("M", "A", "A_s"):
            config = self.refiner_config(REFINER_MODES[arm], seed=seed, steps=steps, data_dir="")
            return plain(self.recipe(config, arm=arm, seed=seed))
        choice = self.known_rate(steps)
        if choice is None:
            return None
        rate = float(choice["chosen"])
        one_step = plain(self.recipe(self.one_step_config(seed, steps, rate, data_dir=""),
                                      arm="O", seed=seed, learning_rate=rate))
        if arm == "O":
            return one_step
        config = self.refiner_config(REFINER_MODES[arm], seed=seed, steps=steps, data_dir="")
        return plain(self.recipe(config, arm=arm, seed=seed, one_step=one_step))

    def sweep_steps(self, steps: int) -> int:
        """The steps each of O's learning-rate candidates trains for a budget of `steps`."""
        return max(1, int(steps) // self.sizes.sweep_fraction)

    def rate_key(self, steps: int) -> dict[str, Any]:
        return {"steps": int(steps), "sweep_steps": self.sweep_steps(steps),
                "backbone_weights": self.weights(),
                "candidates": list(self.sizes.learning_rates)}

    def known_rate(self, steps: int) -> dict[str, Any] | None:
        """O's learning-rate choice for `steps` from OUT or the records (None: not chosen); a
        recorded choice of another budget or backbone is refused, naming the difference."""
        wanted = self.rate_key(steps)
        paths = [self.out / "runs" / "O" / "learning_rate.json"]
        if self.records is not None:
            paths.insert(0, self.records / "O" / "learning_rate.json")
        for path in paths:
            if path.is_file():
                choice = json.loads(path.read_text())
                changed = recipe_difference({k: choice.get(k) for k in wanted}, wanted)
                if not changed:
                    return choice
                if self.records is not None and path == self.records / "O" / "learning_rate.json":
                    raise InputError("holds O's learning-rate choice made with another recipe ("
                                     + "; ".join(changed) + "); use another --records folder "
                                     "or delete this record", path)
        return None

    def _budget_run(self) -> tuple[list[str], dict[str, Any]]:
        """(the config overrides, the recipe) of the auto budget's curve: M to max_budget."""
        longest, points = self.sizes.max_budget, self.sizes.curve_points
        every = max(1, longest // points)
        extra = [f"train.checkpoint_every={every}",
                 f"train.keep_checkpoints={longest // every + 1}"]
        recipe = plain(self.recipe(
            self.refiner_config(REFINER_MODES["M"], seed=0, steps=longest, data_dir="",
                                extra=extra),
            arm="M (budget curve)", seed=0, validation_seed=seeds.BUDGET_VALIDATION_SEED))
        return extra, recipe

    def _recorded_curve(self, recipe: dict[str, Any]) -> dict[str, Any] | None:
        record = None if self.records is None else self.records / "budget"
        if record is not None and read_record(record, recipe) is not None:
            return json.loads((record / "curve.json").read_text())
        return None

    def known_budget(self) -> tuple[int, dict[str, Any] | None] | None:
        """budget_steps() when it needs no training: a given budget, or the auto budget's
        recorded curve (RECORDS/budget, else OUT/budget/curve.json); None: not decided yet."""
        if self.budget != "auto":
            return int(self.budget), None
        _, recipe = self._budget_run()
        curve = self._recorded_curve(recipe)
        if curve is not None:
            return int(curve["budget"]), curve
        path, made_with = self.out / "budget" / "curve.json", self.out / "budget" / "recipe.json"
        if path.is_file() and made_with.is_file() and not recipe_difference(
                json.loads(made_with.read_text()), recipe):
            curve = json.loads(path.read_text())
            return int(curve["budget"]), curve
        return None

    def budget_steps(self) -> tuple[int, dict[str, Any] | None]:
        """(the step budget, the validation curve it came from or None for a given budget)."""
        if self.budget != "auto":
            return int(self.budget), None
        from drjax.experiments import paper_report

        path = self.out / "budget" / "curve.json"
        longest = self.sizes.max_budget
        extra, recipe = self._budget_run()
        curve = self._recorded_curve(recipe)
        if curve is not None:
            return int(curve["budget"]), curve
        record = None if self.records is None else self.records / "budget"
        config = self.refiner_config(REFINER_MODES["M"], seed=0, steps=longest,
                                     data_dir=self.training_data(), extra=extra)
        run_dir = self.out / "budget"
        workdir = self.train(run_dir, config, recipe)
        if path.is_file():
            curve = json.loads(path.read_text())
            if record is not None:
                write_record(record, recipe=recipe, run_dir=run_dir, paper=self,
                             files={"curve.json": curve})
            return int(curve["budget"]), curve
        from drjax import checkpoints, loading
        from drjax.data import pipeline

        validation = self.validation(seeds.BUDGET_VALIDATION_SEED)
        steps, errors, backbone_error = [], [], None
        for step in checkpoints.kept_steps(workdir):
            params, saved = checkpoints.restore_params(workdir, step=step)
            result = evaluate.evaluate(loading.build_model(saved), params,
                                       pipeline.iterate_examples(validation, split="all"),
                                       max_depth=self.max_depth, progress=self.progress)
            steps.append(int(step))
            errors.append(float(result.summary["refined"]["depth_error"]))
            backbone_error = float(result.summary["backbone"]["depth_error"])
        curve = paper_report.choose_budget(steps, errors)
        curve["backbone_depth_error"] = backbone_error  # the same pairs without DR
        curve["validation"] = {"seed": seeds.BUDGET_VALIDATION_SEED,
                               "pairs": self.sizes.validation_pairs}
        evaluate.write_json(path, curve)
        if record is not None:
            write_record(record, recipe=recipe, run_dir=run_dir, paper=self,
                         files={"curve.json": curve})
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

    def trained_run(self, arm: str, seed: int, steps: int) -> tuple[pathlib.Path, str]:
        """(workdir, its sealed data set) of any arm's run, trained unless finished in OUT (O's
        sealed data set is the sealed scenes through its own fine-tuned weights)."""
        if arm == "O":
            workdir = self.one_step(seed, steps)
            return workdir, self.sealed(str(workdir), tag=f"-O-seed{seed}")
        return self.refiner_arm(arm, seed, steps)

    def one_step_config(self, seed: int, steps: int, learning_rate: float,
                        data_dir: str | None = None):
        from drjax.experiments import embedded, onestep

        setup = embedded.Setup(out=self.out, config=REFINER_CONFIG,
                               overrides=[*self.sizes.overrides, *self.overrides],
                               backbone="learned", backbone_checkpoint=self.backbone_checkpoint,
                               seed=seed, max_depth=self.max_depth)
        batch = _common.load_config(REFINER_CONFIG, [*RECIPE_OVERRIDES, *self.sizes.overrides,
                                                     *self.overrides])
        return onestep.finetune_config(
            setup, self.training_data() if data_dir is None else data_dir, steps=steps,
            learning_rate=learning_rate,
            overrides=[f"train.batch_size={int(batch.train.batch_size)}",
                       f"train.checkpoint_every={min(250, steps)}"])

    def learning_rate(self, steps: int) -> tuple[float, dict[str, Any]]:
        """O's learning rate: each of sizes.learning_rates trains O's first training seed for
        sweep_steps(steps), the lowest backbone depth error on validation scenes wins
        (OUT/runs/O/learning_rate.json)."""
        path = self.out / "runs" / "O" / "learning_rate.json"
        known = self.known_rate(steps)
        if known is not None:
            self._record_rate(known)
            return float(known["chosen"]), known
        scores = {f"{rate:g}": self.candidate_score(steps, rate)
                  for rate in self.sizes.learning_rates}
        chosen = min(self.sizes.learning_rates, key=lambda r: scores[f"{r:g}"]["depth_error"])
        choice = {"chosen": chosen, "steps": steps, "sweep_steps": self.sweep_steps(steps),
                  "backbone_weights": self.weights(),
                  "candidates": list(self.sizes.learning_rates),
                  "validation": {"seed": seeds.LEARNING_RATE_VALIDATION_SEED,
                                 "pairs": self.sizes.validation_pairs},
                  "metrics": scores}
        evaluate.write_json(path, choice)
        self._record_rate(choice)
        return chosen, choice

    def candidate(self, steps: int, rate: float
                  ) -> tuple[dict[str, Any], pathlib.Path | None, str]:
        """(recipe, record folder or None, run name under OUT/runs) of O's learning-rate
        candidate `rate` for a budget of `steps`."""
        sweep = self.sweep_steps(steps)
        validation = {"seed": seeds.LEARNING_RATE_VALIDATION_SEED,
                      "pairs": self.sizes.validation_pairs, "max_depth": float(self.max_depth)}
        recipe = {**plain(self.recipe(self.one_step_config(0, sweep, rate, data_dir=""),
                                       arm="O", seed=0, learning_rate=rate)),
                  "validation": validation}
        record = None if self.records is None else self.records / "O" / f"lr{rate:g}"
        # At the whole budget the candidate is O:0 itself (one_step reuses its folder).
        name = f"O_lr{rate:g}" if sweep == steps else f"O_sweep_lr{rate:g}"
        return recipe, record, name

    def recorded_candidate(self, steps: int, rate: float) -> dict[str, float] | None:
        """The candidate's recorded validation scores (None: not recorded; a record of
        another recipe is refused, naming the difference)."""
        recipe, record, _ = self.candidate(steps, rate)
        if record is not None and read_record(record, recipe) is not None:
            return json.loads((record / "validation.json").read_text())
        return None

    def arm_run_name(self, arm: str, recipe: dict[str, Any] | None) -> str:
        """The folder name under OUT/runs of an arm's run (O's names its learning rate)."""
        return arm if arm != "O" or recipe is None else f"O_lr{recipe['learning_rate']:g}"

    def candidate_score(self, steps: int, rate: float) -> dict[str, float]:
        """O's validation scores (the fine-tuned backbone's summary) at learning rate `rate`,
        training seed 0, sweep_steps(steps) steps: from its record (RECORDS/O/lr<rate>/), so that
        the candidates can be spread over sessions, else trained, scored and recorded."""
        score = self.recorded_candidate(steps, rate)
        if score is not None:
            return score
        sweep = self.sweep_steps(steps)
        recipe, record, name = self.candidate(steps, rate)
        workdir = self.one_step_run(0, sweep, rate, name)
        data = self.validation(seeds.LEARNING_RATE_VALIDATION_SEED, str(workdir),
                               tag="-" + name.replace("_", "-"))
        score = backbone_scores(data, self.max_depth, self.progress).summary["backbone"]
        if record is not None:
            write_record(record, recipe=recipe, run_dir=workdir.parent, paper=self,
                         files={"validation.json": score})
        return score

    def _record_rate(self, choice: dict[str, Any]) -> None:
        if self.records is not None and not (self.records / "O" / "learning_rate.json"
                                             ).is_file():
            evaluate.write_json(self.records / "O" / "learning_rate.json", portable(choice))

    def one_step_run(self, seed: int, steps: int, rate: float, name: str) -> pathlib.Path:
        config = self.one_step_config(seed, steps, rate)
        return self.train(self.run_dir(name, seed), config,
                          self.recipe(config, arm="O", seed=seed, learning_rate=rate))

    def one_step(self, seed: int, steps: int) -> pathlib.Path:
        """Arm O's fine-tuned backbone of training seed `seed`: the learning rate is chosen
        first (seed 0 of the chosen rate is the run the choice trained when the candidates
        train the whole budget, sweep_fraction 1)."""
        rate, _ = self.learning_rate(steps)
        return self.one_step_run(seed, steps, rate, f"O_lr{rate:g}")


def close_killed_sessions(record: dict[str, Any], workdir: pathlib.Path) -> bool:
    """Gives each session of `record` (a run.json) that never wrote its end, because it was
    killed, the seconds from its start to the last write of anything under `workdir` (its
    last log line or checkpoint; the steps after that are trained again by the next session,
    whose time counts them), adds them to "wall_seconds" and marks the session "killed".
    Returns whether it changed anything."""
    sessions = record.get("sessions", [])
    open_sessions = [i for i, s in enumerate(sessions)
                     if s.get("seconds") is None and "started" in s]
    if not open_sessions:
        return False
    workdir = pathlib.Path(workdir)
    writes = [path.stat().st_mtime for path in workdir.rglob("*") if path.is_file()] \
        if workdir.is_dir() else []
    last = max(writes, default=None)
    for i in open_sessions:
        session, later = sessions[i], sessions[i + 1:]
        end = last if not later or "started" not in later[0] else \
            min(last or 0.0, float(later[0]["started"]))
        seconds = 0.0 if end is None else max(0.0, end - float(session["started"]))
        session.update(seconds=round(seconds, 1), finished=False,
                       killed="its time runs to the last write in the workdir")
        record["wall_seconds"] = round(float(record.get("wall_seconds", 0.0)) + seconds, 1)
    return True


def _wall_seconds(run_dir: pathlib.Path) -> float:
    path = run_dir / "run.json"
    return float(json.loads(path.read_text())["wall_seconds"]) if path.is_file() else 0.0


def collect_run(paper: Paper, arm: str, seed: int, steps: int) -> dict[str, Any] | None:
    """(arm, seed)'s {"rows", "wall_seconds", "workdir" (None when only recorded), "machine"}:
    its record, else the run finished under OUT or (when selected) trained now, recorded;
    None: not run yet."""
    recipe = paper.arm_recipe(arm, seed, steps)
    record_dir = paper.record_dir(arm, seed)
    if recipe is not None and record_dir is not None:
        wanted = {**recipe, "sealed": paper.sealed_key()}
        record = read_record(record_dir, wanted)
        if record is not None and "rows" in record:
            return {"rows": record["rows"], "wall_seconds": record["run"]["wall_seconds"],
                    "workdir": None, "machine": record["run"].get("machine")}
    if (arm, seed) not in paper.selected():
        folder = paper.run_dir(paper.arm_run_name(arm, recipe), seed)
        if recipe is None or not (folder / "sealed.json").is_file() or recipe_difference(
                json.loads((folder / "recipe.json").read_text()), recipe):
            return None
    workdir, data = paper.trained_run(arm, seed, steps)
    refiner = None if arm == "O" else workdir
    rows = sealed_scores(workdir.parent, data, workdir=refiner, max_depth=paper.max_depth,
                         progress=paper.progress)
    if record_dir is not None:
        recipe = json.loads((workdir.parent / "recipe.json").read_text())
        write_record(record_dir, recipe={**recipe, "sealed": paper.sealed_key()},
                     run_dir=workdir.parent, paper=paper, rows=rows)
        rows = read_record(record_dir, {**recipe, "sealed": paper.sealed_key()})["rows"]
    return {"rows": rows, "wall_seconds": _wall_seconds(workdir.parent), "workdir": workdir,
            "machine": None}


def run_arms(paper: Paper, steps: int) -> tuple[dict[str, Any], dict[str, Any] | None,
                                                dict[str, list[int]], dict[str, Any]]:
    """Every (arm, seed) of the grid from its record, OUT or training (the selected ones):
    ({arm: {"rows", "more_rows", "training_seeds", "steps", "wall_seconds", "workdirs"}} of
    the arms with at least one finished seed ("more_rows": per seed, its rows on the more
    sealed pairs or None; drjax.experiments.paper_more), O's rate choice, {arm: seeds not run
    yet}, {(arm, seed): run})."""
    arms, missing, found = {}, {}, {}
    for arm, seed in paper.grid():  # O:k before O+M:k, which trains on its weights
        result = collect_run(paper, arm, seed, steps)
        if result is None:
            missing.setdefault(arm, []).append(seed)
        else:
            result["more_rows"] = paper_more.run_rows(paper, arm, seed, steps, result)
            found[(arm, seed)] = result
    for arm in ARMS:
        done = [seed for a, seed in found if a == arm]
        if done:
            runs = [found[(arm, seed)] for seed in done]
            arms[arm] = {"rows": [r["rows"] for r in runs],
                         "more_rows": [r["more_rows"] for r in runs], "training_seeds": done,
                         "steps": steps,
                         "wall_seconds": sum(r["wall_seconds"] for r in runs) / len(runs),
                         "workdirs": [str(r["workdir"]) if r["workdir"] else None
                                      for r in runs]}
    choice = paper.known_rate(steps) if "O" in arms else None
    return arms, choice, missing, found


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
    backbone_rows = None
    recipe = {"arm": "backbone", "backbone_weights": paper.weights(),
              "sealed": paper.sealed_key()}
    if paper.records is not None:
        record = read_record(paper.records / "backbone", recipe)
        backbone_rows = None if record is None else record.get("rows")
    if backbone_rows is None:
        backbone_rows = sealed_scores(paper.out / "runs" / "backbone", paper.sealed(),
                                      max_depth=paper.max_depth, progress=paper.progress)
        if paper.records is not None:
            write_record(paper.records / "backbone", recipe=recipe, run_dir=None, paper=paper,
                         rows=backbone_rows)
            backbone_rows = read_record(paper.records / "backbone", recipe)["rows"]
    arms, choice, missing, found = run_arms(paper, steps)
    first = found.get(("M", 0))
    if first is not None and first["workdir"] is not None:
        figures = m_figures(paper, pathlib.Path(first["workdir"]))
    else:
        figures = recorded_figures(paper, steps) if first is not None else {}
    ship = ship_check(paper, steps, found)
    more = None
    if paper.more_sets():
        more = {"sets": [{"seed": seed, "pairs": pairs} for seed, pairs in paper.more_sets()],
                "backbone_rows": paper_more.backbone_rows(paper),
                "arms": {name: arm["more_rows"] for name, arm in arms.items()}}
    report = paper_report.comparisons_json(
        sealed={"seeds": seeds.SEALED_TEST_SEEDS, "pairs": paper.sizes.sealed_pairs},
        backbone_rows=backbone_rows, arms=arms, missing=missing, more=more)
    machines = sorted({r["machine"] or hardware() for r in found.values()} or {hardware()})
    details = {"command": paper.command, "machine": "; ".join(machines),
               "quick": paper.quick,
               "budget": curve, "learning_rate": choice, "backbone_weights": paper.weights(),
               "seeds": {"training": seeds.PAPER_TRAINING_SEEDS[0],
                         "validation": [seeds.BUDGET_VALIDATION_SEED,
                                        seeds.LEARNING_RATE_VALIDATION_SEED]},
               "ship": ship, **{k: v for k, v in figures.items() if k != "key"}}
    if ship is not None:
        report["shipping"] = ship
    found_targets = paper_report.targets(backbone_rows, arms, report["comparisons"], figures)
    if found_targets:
        report["targets"] = found_targets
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
