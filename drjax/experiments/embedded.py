"""The experiments on the embedded default (hence the name; `drjax.experiments.default` is its
old one): the synthetic world seen through a backbone
(the config's data.auto_prepare.backbone, SGBM in configs/synthetic.py, or --backbone learned).

Every experiment command runs from nothing: without --data-dir it prepares the synthetic data set
(sizes from the config's data.auto_prepare unless given), without --checkpoint it trains the
config's model. Outputs share one layout under OUT so that experiments reuse each other's work:

  OUT/data/<name>          prepared data sets
  OUT/runs/<mode>          trained workdirs (runs/multiplicative is "the" model)
  OUT/<experiment>/        each experiment's tables and figures
"""

from __future__ import annotations

import dataclasses
import os
import pathlib
from collections.abc import Sequence
from typing import Any

from drjax import evaluate
from drjax.experiments import _common, analysis


@dataclasses.dataclass
class Setup:
    """Where an experiment reads and writes, and with what budget.

    Attributes:
      out: the output folder.
      config: config file (path or configs/ name); default configs/synthetic.py.
      overrides: "a.b=value" config overrides (e.g. "train.steps=200").
      data_dir: a prepared data set to use instead of preparing the synthetic one.
      checkpoint: a trained workdir to use instead of training one.
      num_examples, height, width: size of the synthetic data set (None: the config's
        data.auto_prepare values).
      seed: data seed.
      backbone: the backbone the synthetic data set is prepared with ("sgbm", "learned");
        None = the config's data.auto_prepare.backbone.
      backbone_checkpoint: the learned backbone's weights (None = shipped).
      max_depth, max_disparity: the evaluation protocol (metres, pixels; None = backbone's).
      progress: progress bars.
    """

    out: pathlib.Path
    config: str | os.PathLike | None = None
    overrides: Sequence[str] = ()
    data_dir: str | None = None
    checkpoint: str | None = None
    num_examples: int | None = None
    height: int | None = None
    width: int | None = None
    seed: int = 0
    backbone: str | None = None
    backbone_checkpoint: str | None = None
    max_depth: float = 100.0
    max_disparity: float | None = None
    progress: bool = True

    def __post_init__(self):
        self.out = pathlib.Path(self.out)
        self.timer = _common.Timer(self.out)

    def config_for(self, extra: Sequence[str] = ()):
        return _common.load_config(self.config, list(self.overrides) + list(extra))

    def synthetic_options(self, **camera) -> dict[str, Any]:
        spec = self.config_for().data.auto_prepare
        options = dict(
            num_examples=int(self.num_examples or spec.num_examples),
            height=int(self.height or spec.height), width=int(self.width or spec.width),
            seed=self.seed, backbone=self.backbone_name(), **camera)
        if self.backbone_name() == "learned":
            options["backbone_options"] = {"checkpoint": self.backbone_checkpoint}
        return options

    def backbone_name(self) -> str:
        return str(self.backbone or self.config_for().data.auto_prepare.backbone)

    def synthetic_name(self) -> str:
        """OUT/data/<this>: "synthetic" for SGBM, "synthetic-<backbone>" for another."""
        name = self.backbone_name()
        return "synthetic" if name == "sgbm" else f"synthetic-{name}"

    def data(self) -> str:
        """The data set everything trains and evaluates on."""
        if self.data_dir:
            return self.data_dir
        folder = self.out / "data" / self.synthetic_name()
        reused = (folder / _common.PREPARED_MARKER).is_file()
        with self.timer.stage("prepare synthetic", skip=reused):
            return _common.prepare_once(folder, source="synthetic", **self.synthetic_options())

    def model(self, mode: str = "multiplicative", *, variant: str | None = None,
              extra: Sequence[str] = ()) -> str:
        """A trained workdir: --checkpoint, or the config trained on `data()` in
        OUT/runs/<variant or mode> (`extra`: overrides of this variant only)."""
        if self.checkpoint and variant is None:
            return self.checkpoint
        config = self.config_for([f"model.mode={mode}", *extra])
        config.data.dir = self.data()
        name = variant or mode
        workdir = self.out / "runs" / name
        reused = _common.finished(workdir, config.train.steps) is not None
        with self.timer.stage(f"train {name}", skip=reused):
            _common.train(config, workdir)
        return str(workdir)


def run_eval(setup: Setup, *, split: str = "test") -> dict[str, Any]:
    """Table 1 on the data set: OUT/eval/{metrics.json, per_image.csv, table.md}."""
    workdir, data_dir = setup.model(), setup.data()
    with setup.timer.stage("evaluate"):
        result = _common.evaluate_checkpoint(
            workdir, data_dir, split=split, max_depth=setup.max_depth,
            max_disparity=setup.max_disparity, progress=setup.progress)
        evaluate.write_evaluation(result, setup.out / "eval",
                                  label=_common.backbone_label(data_dir))
    return result.summary


PAPER_FAITHFUL = ("model.extra_inputs=()", "model.max_input_depth=None",
                  "model.gate_residual=False")


def run_paper_faithful(setup: Setup) -> dict[str, Any] | None:
    """The config with every extension beyond the paper switched off, same budget, evaluated
    like the main model (OUT/paper_faithful); None when the config is paper-faithful already."""
    model = setup.config_for().model
    if not (tuple(model.extra_inputs) or model.max_input_depth is not None
            or model.gate_residual):
        return None
    workdir = setup.model(variant="paper_faithful", extra=PAPER_FAITHFUL)
    data_dir = setup.data()
    with setup.timer.stage("evaluate paper-faithful"):
        result = _common.evaluate_checkpoint(
            workdir, data_dir, split="test", max_depth=setup.max_depth,
            max_disparity=setup.max_disparity, progress=setup.progress)
        evaluate.write_evaluation(result, setup.out / "paper_faithful",
                                  label=_common.backbone_label(data_dir))
    return result.summary


def pretrained_fits(data_dir, model_config) -> bool:
    """Whether the shipped pretrained refiner (drjax/models/weights/) was trained on the
    backbone of `data_dir` and has the network of `model_config`; it learnt that backbone's
    errors, so it is scored on no other."""
    import ml_collections

    from drjax import checkpoints, loading
    from drjax.data import pipeline
    from drjax.errors import CheckpointError
    from drjax.models import pretrained

    if not (pretrained.WEIGHTS_DIR / "manifest.json").is_file():
        return False
    info = pipeline.dataset_info(str(data_dir))
    manifest = pretrained.read_manifest(pretrained.WEIGHTS_DIR)
    made_on = manifest.get("backbone") or {}
    try:
        loading.require_same_model(
            ml_collections.ConfigDict({"task": "refiner", "model": manifest["model"]}),
            ml_collections.ConfigDict({"task": "refiner", "model": model_config}),
            where=str(pretrained.WEIGHTS_DIR))
    except CheckpointError:  # another network
        return False
    return (info.get("backbone") == made_on.get("name") == "learned"
            and checkpoints.same_backbone_weights(
                info.get("backbone_checkpoint"), made_on.get("checkpoint"),
                fingerprints=(info.get("backbone_weights"), made_on.get("weights"))))


def run_pretrained(setup: Setup, *, min_count: int = 20) -> dict[str, Any] | None:
    """The shipped pretrained refiner as it is (no fine-tuning) on the held-out split, scored
    like the main model with its Fig. 2 quadratic (OUT/pretrained/); None when it does not fit
    the data set's backbone or the config's network (see `pretrained_fits`)."""
    from drjax.models import pretrained

    data_dir = setup.data()
    if not pretrained_fits(data_dir, setup.config_for().model):
        return None
    pool = analysis.PixelPool()
    label = _common.backbone_label(data_dir)
    with setup.timer.stage("evaluate pretrained"):
        result = _common.evaluate_checkpoint(
            pretrained.SHIPPED, data_dir, split="test", max_depth=setup.max_depth,
            max_disparity=setup.max_disparity, on_image=pool, progress=setup.progress)
        evaluate.write_evaluation(result, setup.out / "pretrained", label=label)
        pixels = pool.arrays()
        quadratic = analysis.quadratic_analysis(
            pixels["gt"], pixels["backbone"], pixels["refined"], max_depth=setup.max_depth,
            min_count=min_count)
        analysis.write_quadratic(quadratic, setup.out / "pretrained" / "quadratic", label=label)
    return {"summary": result.summary, "quadratic": quadratic,
            "manifest": pretrained.read_manifest(pretrained.WEIGHTS_DIR)}


def run_quadratic(setup: Setup, *, min_count: int = 20) -> dict[str, Any]:
    """Fig. 2: OUT/quadratic/{quadratic.json, quadratic.png}."""
    workdir, data_dir = setup.model(), setup.data()
    pool = analysis.PixelPool()
    with setup.timer.stage("quadratic"):
        _common.evaluate_checkpoint(workdir, data_dir, split="test", max_depth=setup.max_depth,
                                    max_disparity=setup.max_disparity, on_image=pool,
                                    progress=setup.progress)
        pixels = pool.arrays()
        result = analysis.quadratic_analysis(pixels["gt"], pixels["backbone"], pixels["refined"],
                                             max_depth=setup.max_depth, min_count=min_count)
        result["by_backbone_validity"] = analysis.error_by_backbone_validity(
            pixels["gt"], pixels["backbone"], pixels["refined"], pixels["matched"])
        analysis.write_quadratic(result, setup.out / "quadratic",
                                 label=_common.backbone_label(data_dir))
    return result


def run_shading(setup: Setup, *, count: int = 3, epsilon: float = 0.05) -> pathlib.Path:
    """Fig. 1: OUT/shading/shading.png for the first `count` held-out images."""
    from drjax import loading
    from drjax.data import pipeline

    if count < 1:
        raise ValueError(f"the shading figure needs at least one image, got count={count}")
    workdir, data_dir = setup.model(), setup.data()
    rows = analysis.ShadingRows(count, epsilon=epsilon)
    with setup.timer.stage("shading"):
        model, params, _ = loading.load_for_inference(workdir)
        examples = pipeline.iterate_examples(data_dir, split="test")
        for example, prediction in evaluate.predict_examples(model, params, examples):
            rows(example, prediction, None)
            if len(rows.rows) >= count:
                break
        if not rows.rows:
            raise evaluate.InputError("no test example to draw", data_dir)
        return analysis.write_shading(rows, setup.out / "shading",
                                      label=_common.backbone_label(data_dir))


def run_ripple(setup: Setup, *, images: int = 60, split: str = "test") -> str:
    """OUT/ripple/{ripple.json, ripple.md}: the grid ripple's share of the depth error and of
    the surface number (drjax.experiments.ripple); returns the markdown."""
    from drjax.experiments import ripple

    workdir, data_dir = setup.model(), setup.data()
    with setup.timer.stage("ripple"):
        report = ripple.run(workdir, data_dir, images=images, split=split,
                            max_depth=setup.max_depth)
    text = ripple.markdown(report)
    evaluate.write_json(setup.out / "ripple" / "ripple.json", report)
    evaluate.write_text_atomic(setup.out / "ripple" / "ripple.md", text)
    return text


def run_ablation(setup: Setup) -> dict[str, Any]:
    """Table 4: OUT/ablation/{ablation.json, ablation.md, ablation.png}."""
    from drjax.experiments.ablation import MODES
    from drjax.experiments.ablation import run_ablation as ablate

    if setup.checkpoint:
        raise evaluate.InputError("the ablation trains both residual forms itself; drop "
                                  "--checkpoint", setup.checkpoint)
    data_dir = setup.data()
    for mode in MODES:  # trained (or reused) here, so the timer sees each run
        setup.model(mode)
    with setup.timer.stage("ablation evaluate"):
        return ablate(data_dir=data_dir, out_dir=setup.out / "ablation", config=setup.config,
                      overrides=setup.overrides, runs_dir=setup.out / "runs",
                      max_depth=setup.max_depth, max_disparity=setup.max_disparity,
                      progress=setup.progress)


def run_cross_calibration(setup: Setup, *, focal: float = 1000.0, baseline: float = 0.25,
                          workdir: str | None = None, name: str = "crosscal") -> dict[str, Any]:
    """OUT/<name>: the model trained on the default camera (default: the main model), tested on
    a camera with (focal px, baseline m)."""
    from drjax.experiments.crosscal import run_cross_calibration as cross

    workdir, data_dir = workdir or setup.model(), setup.data()
    trained = _common.dataset_camera(data_dir)
    options = setup.synthetic_options(focal=float(focal), baseline=float(baseline))
    # Only evaluated on: as many scenes as the trained camera's test split, other seeds.
    options.update(num_examples=max(trained.pop("num_test"), 2), seed=setup.seed + 1)
    other = f"{setup.synthetic_name()}_f{focal:g}_b{baseline:g}"
    reused = (setup.out / "data" / other / _common.PREPARED_MARKER).is_file()
    with setup.timer.stage("prepare other camera", skip=reused):
        other_dir = _common.prepare_once(setup.out / "data" / other, source="synthetic",
                                         **options)
    with setup.timer.stage(f"{name} evaluate"):
        return cross(workdir=workdir, out_dir=setup.out / name, max_depth=setup.max_depth,
                     progress=setup.progress, cameras={
                         "trained camera": {"data_dir": data_dir, "split": "test", **trained},
                         "other camera": {"data_dir": other_dir, "split": "all", "focal": focal,
                                          "baseline": baseline}})
