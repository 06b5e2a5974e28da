"""Batch inference: refined depth for stereo pairs on disk, from a checkpoint.

The flow per pair: match files (left, right, optional disparity and calibration) -> read and check
them -> backbone disparity (SGBM or a file, holes filled) -> batch with pairs of the same
*bucket* shape -> the refiner on every local device -> crop back -> write each output format.

Bucketing: a jitted function compiles once per input shape, so images are padded up to one of a
few sizes (about four per octave: a side n in [2^k, 2^(k+1)) is rounded up to a multiple of
2^(k-2)) and the batch is always full (the last pair repeated), so a folder of mixed sizes costs
a handful of compilations. Padding repeats the image edge and marks the padded disparity
invalid (0), so padded pixels are left out of the network's per-image normalisation.

A pair that cannot be used (a left without its right, unreadable image, mismatched sizes, bad
disparity or calibration) is reported by name and skipped; `fail_fast` stops at the first one.
Outputs are written atomically (see `drjax.writers`), so a killed run leaves no file that looks
complete but is not, and a rerun simply rewrites (or with `skip_existing` keeps) finished pairs.
"""

from __future__ import annotations

import dataclasses
import functools
import glob
import os
import pathlib
import re
import tempfile
from collections.abc import Callable, Sequence

import jax
import numpy as np
from jax.sharding import Mesh, NamedSharding, PartitionSpec

from drjax import folder_lock, geometry, writers
from drjax.backbones import fill_invalid_along_rows, make_backbone
from drjax.backbones.files import check_disparity_values, read_disparity_file
from drjax.data import formats
from drjax.errors import DrjaxError, InputError, WriteFault
from drjax.geometry import Calibration

IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg")
DEFAULT_MAX_DISPARITY = 128


# --- matching files into pairs ----------------------------------------------------------------


def _glob_to_regex(pattern: str) -> re.Pattern:
    """A regex matching what glob(pattern) matches, with one capture group per wildcard."""
    parts, i = [], 0
    while i < len(pattern):
        if pattern.startswith("**", i):
            parts.append("(.*)")
            i += 2
            continue
        char = pattern[i]
        if char == "*":
            parts.append("([^/]*)")
        elif char == "?":
            parts.append("([^/])")
        elif char == "[" and "]" in pattern[i + 2 :]:
            end = pattern.index("]", i + 2)
            body = pattern[i + 1 : end]
            body = "^" + body[1:] if body.startswith("!") else body
            parts.append(f"([{body}])")
            i = end
        else:
            parts.append(re.escape(char))
        i += 1
    return re.compile("".join(parts) + r"\Z")


def _output_stem(pattern: str, path: str) -> str:
    """The path components the pattern's wildcards matched ("*/imL.png" -> the scene folder),
    without a file suffix, joined by "_"; the file stem when the pattern has no wildcard."""
    pattern_parts, path_parts = pathlib.PurePath(pattern).parts, pathlib.PurePath(path).parts
    magic = [i for i, part in enumerate(pattern_parts) if glob.has_magic(part)]
    if not magic:
        return pathlib.PurePath(path).stem
    fixed_tail = len(pattern_parts) - 1 - magic[-1]
    parts = list(path_parts[magic[0] : len(path_parts) - fixed_tail])
    if parts and fixed_tail == 0:
        parts[-1] = os.path.splitext(parts[-1])[0]
    return "_".join(p for p in parts if p) or pathlib.PurePath(path).stem


def _expand(pattern: str, what: str) -> dict[str, tuple[pathlib.Path, str]]:
    """Files matching `pattern` as {key: (path, output stem)}; the key is what the wildcards
    matched ("left_*.png" and "right_*.png" both key "left_007.png" and "right_007.png" by 007)."""
    paths = sorted(p for p in glob.glob(pattern, recursive=True) if os.path.isfile(p))
    if not paths:
        raise InputError(f"no {what} files match this pattern", pattern)
    regex = _glob_to_regex(pattern)
    keys = {}
    for path in paths:
        match = regex.match(path)
        captured = "_".join(g for g in match.groups() if g) if match else ""
        key = captured.replace(os.sep, "_") or pathlib.Path(path).stem
        if key.lower().endswith(IMAGE_SUFFIXES + (".pfm", ".npy", ".txt")):
            key = os.path.splitext(key)[0]
        keys[key] = (pathlib.Path(path), _output_stem(pattern, path))
    if len(keys) < len(paths) or len({stem for _, stem in keys.values()}) < len(paths):
        # Wildcards did not tell the files apart: key and name them by their whole path.
        whole = lambda p: str(pathlib.Path(p).with_suffix("")).strip(os.sep).replace(os.sep, "_")  # noqa: E731
        keys = {whole(p): (pathlib.Path(p), whole(p)) for p in paths}
    return keys


def _align(keys: dict, other: dict) -> dict:
    """`other` re-keyed to `keys`: by equal keys, or by sorted order when no key is shared."""
    if set(keys) & set(other) or len(keys) != len(other):
        return other
    return dict(zip(sorted(keys), (other[k] for k in sorted(other)), strict=True))


@dataclasses.dataclass(frozen=True)
class PairFiles:
    """The files of one stereo pair; `stem` names its outputs."""

    stem: str
    left: pathlib.Path
    right: pathlib.Path
    disparity: pathlib.Path | None = None
    calibration: pathlib.Path | None = None


@dataclasses.dataclass(frozen=True)
class Skipped:
    name: str
    reason: str


def match_pairs(
    left: str, right: str, *, disparity: str | None = None, calibration: str | None = None
) -> tuple[list[PairFiles], list[Skipped]]:
    """Matches the files of the glob patterns into pairs.

    Files are keyed by what the patterns' wildcards matched ("scenes/*/im0.png" keys by scene,
    "left/*.png" by file name); left and right with equal keys pair up, and when the two sets
    share no key at all but have equal sizes they pair in sorted order. The disparity and
    calibration patterns are matched to the left images the same way; a calibration pattern
    without wildcards is one file for every pair (it is then not returned per pair).

    Returns:
      (pairs, skipped): the complete pairs in sorted order, and the files that have no partner
      (e.g. "left without its right") by name.
    """
    lefts = _expand(left, "left image")
    rights = _align(lefts, _expand(right, "right image"))
    extras = {}
    for name, pattern in (("disparity", disparity), ("calibration", calibration)):
        if pattern and not (name == "calibration" and not glob.has_magic(pattern)):
            extras[name] = _align(lefts, _expand(pattern, name))
    pairs, skipped = [], []
    for key in sorted(lefts, key=lambda k: lefts[k][1]):
        path, stem = lefts[key]
        missing = [n for n, files in [("right image", rights), *extras.items()] if key not in files]
        if missing:
            skipped.append(Skipped(stem, f"{path}: left image without its {' and '.join(missing)}"))
            continue
        found = {n: files[key][0] for n, files in extras.items()}
        pairs.append(PairFiles(stem, path, rights[key][0], **found))
    for key in sorted(set(rights) - set(lefts)):
        path, stem = rights[key]
        skipped.append(Skipped(stem, f"{path}: right image without its left image"))
    return pairs, skipped


# --- reading one pair ---------------------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class CameraInfo:
    """A calibration plus what the point cloud and the backbone need from the file."""

    calibration: Calibration
    principal_point: tuple[float, float] | None = None
    max_disparity: float | None = None
    size: tuple[int, int] | None = None  # (height, width) the calibration was made for


def read_camera(path) -> CameraInfo:
    """KITTI calib_cam_to_cam.txt or Middlebury calib.txt, detected from the content."""
    text = (pathlib.Path(path).read_bytes().decode("utf-8", errors="replace")
            if os.path.isfile(path) else "")
    if "cam0" in text and "P_rect_" not in text:
        calib = formats.read_middlebury_calibration(path)
        size = (calib.height, calib.width) if calib.height and calib.width else None
        return CameraInfo(
            calib.calibration, (float(calib.cam0[0, 2]), float(calib.cam0[1, 2])), calib.ndisp, size
        )
    return CameraInfo(formats.read_calibration_file(path))


@dataclasses.dataclass
class PreparedPair:
    """Arrays of one pair, ready for the network (all (H, W[, 3]), images uint8 RGB)."""

    stem: str
    left: np.ndarray
    right: np.ndarray
    disparity: np.ndarray  # px, filled: > 0 everywhere
    backbone_valid: np.ndarray  # uint8
    camera: CameraInfo


def read_disparity(path) -> np.ndarray:
    """A backbone disparity map (H, W) float32 px from .pfm, .npy or KITTI 16-bit .png."""
    disparity = read_disparity_file(path)
    if not (np.isfinite(disparity) & (disparity > 0)).any():
        raise InputError("disparity has no positive finite value", path)
    return disparity


def prepare_pair(files: PairFiles, camera: CameraInfo | None, *, backbone=None) -> PreparedPair:
    """Reads and checks one pair; raises InputError naming the file and the problem."""
    left, right = formats.read_rgb(files.left), formats.read_rgb(files.right)
    if left.shape != right.shape:
        raise InputError(
            f"left is {left.shape[1]}x{left.shape[0]} but right {files.right} is "
            f"{right.shape[1]}x{right.shape[0]} (W x H); a rectified pair has one size",
            files.left,
        )
    if files.calibration is not None:
        camera = read_camera(files.calibration)
    if camera is None:
        raise InputError("no calibration for this pair", files.left)
    if camera.size is not None and camera.size != left.shape[:2]:
        raise InputError(
            f"calibration is for {camera.size[1]}x{camera.size[0]} images, the pair is "
            f"{left.shape[1]}x{left.shape[0]}",
            files.calibration or files.left,
        )
    if files.disparity is not None:
        raw = read_disparity(files.disparity)
        if raw.shape != left.shape[:2]:
            raise InputError(f"disparity is {raw.shape[1]}x{raw.shape[0]}, the images are "
                             f"{left.shape[1]}x{left.shape[0]} (W x H)", files.disparity)
        check_disparity_values(raw, files.disparity)
        valid = np.isfinite(raw) & (raw > 0)
        disparity = fill_invalid_along_rows(raw, valid)
    else:
        if backbone is None:
            limit = camera.max_disparity or DEFAULT_MAX_DISPARITY
            backbone = make_backbone("sgbm", num_disparities=int(-(-limit // 16) * 16))
        try:
            disparity, valid = backbone(left, right, camera.calibration)
        except ValueError as err:  # the backbone's own check (size, format): name the file
            raise InputError(str(err), files.left) from None
    return PreparedPair(files.stem, left, right, disparity, np.asarray(valid, np.uint8), camera)


# --- the batched network ----------------------------------------------------------------------


def bucket_size(n: int, *, multiple: int = 1) -> int:
    """n rounded up to a multiple of 2^(floor(log2 n) - 2) (and of `multiple`): ~4 sizes/octave."""
    step = max(multiple, 2 ** max(0, n.bit_length() - 3))
    step = int(np.lcm(step, multiple))
    return -(-n // step) * step


def _refine(model, params, batch):
    """(refined depth, backbone depth) (B, H, W) metres; the backbone depth is not clamped."""
    out = model.apply(
        {"params": params}, batch["left"], batch["right"], batch["disparity"], batch["focal"],
        batch["baseline"], batch["doffs"], backbone_valid=batch["backbone_valid"],
    )
    per_image = lambda v: v[:, None, None]  # noqa: E731
    backbone_depth = geometry.disparity_to_depth(
        batch["disparity"], focal=per_image(batch["focal"]), baseline=per_image(batch["baseline"]),
        doffs=per_image(batch["doffs"]),
    )
    return out["depth"], backbone_depth


class BatchRefiner:
    """A DepthRefiner and its parameters on every local device, fed batches of a fixed size.

    The batch is split over a one-axis device mesh; `batch_size` is rounded up to a multiple of
    the device count (default: one pair per device).
    """

    def __init__(self, model, params, *, batch_size: int | None = None):
        """`params` is the parameter tree as `drjax.loading.load_for_inference` returns it
        (without the outer {"params": ...})."""
        devices = jax.local_devices()
        mesh = Mesh(np.asarray(devices), ("data",))
        count = len(devices)
        self.batch_size = -(-(batch_size or count) // count) * count
        replicated = NamedSharding(mesh, PartitionSpec())
        batched = NamedSharding(mesh, PartitionSpec("data"))
        self.params = jax.device_put(params, replicated)
        self.multiple = 2 ** (len(model.features) - 1)
        self._apply = jax.jit(
            functools.partial(_refine, model), in_shardings=(replicated, batched),
            out_shardings=batched,
        )

    def bucket(self, shape: tuple[int, int]) -> tuple[int, int]:
        return tuple(bucket_size(int(n), multiple=self.multiple) for n in shape)

    def __call__(self, pairs: Sequence[PreparedPair]) -> list[tuple[np.ndarray, np.ndarray]]:
        """(refined depth, backbone depth), each (H, W) metres, for up to `batch_size` pairs."""
        if not 0 < len(pairs) <= self.batch_size:
            raise ValueError(f"give 1 to {self.batch_size} pairs, got {len(pairs)}")
        height, width = self.bucket(max(p.left.shape[:2] for p in pairs))
        if any(self.bucket(p.left.shape[:2]) != (height, width) for p in pairs):
            raise ValueError("all pairs of a batch must share a bucket shape")
        filled = list(pairs) + [pairs[-1]] * (self.batch_size - len(pairs))

        def padded(name, mode, scale=1.0):
            arrays = []
            for p in filled:
                value = np.asarray(getattr(p, name), np.float32) * scale
                pad = [(0, height - value.shape[0]), (0, width - value.shape[1])]
                pad += [(0, 0)] * (value.ndim - 2)
                arrays.append(np.pad(value, pad, mode=mode))
            return np.stack(arrays)

        def per_pair(field):
            return np.asarray([getattr(p.camera.calibration, field) for p in filled], np.float32)

        batch = {
            "left": padded("left", "edge", 1 / 255),
            "right": padded("right", "edge", 1 / 255),
            "disparity": padded("disparity", "constant"),
            "backbone_valid": padded("backbone_valid", "constant"),
            "focal": per_pair("focal"), "baseline": per_pair("baseline"),
            "doffs": per_pair("doffs"),
        }
        depth, backbone_depth = (np.asarray(a) for a in self._apply(self.params, batch))
        return [
            (depth[i, :h, :w], backbone_depth[i, :h, :w])
            for i, (h, w) in enumerate(p.left.shape[:2] for p in pairs)
        ]


# --- the whole run ----------------------------------------------------------------------------


@dataclasses.dataclass
class InferenceReport:
    out_dir: pathlib.Path
    written: list[str] = dataclasses.field(default_factory=list)
    skipped: list[Skipped] = dataclasses.field(default_factory=list)
    kept: list[str] = dataclasses.field(default_factory=list)  # finished by an earlier run


def prepare_output_dir(out_dir) -> pathlib.Path:
    """Creates `out_dir`, checks it is writable and removes a killed run's temporaries."""
    out_dir = check_output_dir(out_dir)
    writers.remove_stale_temporaries(out_dir)
    return out_dir


def check_output_dir(out_dir) -> pathlib.Path:
    """Creates `out_dir` and checks it is writable (InputError naming it otherwise)."""
    out_dir = pathlib.Path(out_dir)
    try:
        out_dir.mkdir(parents=True, exist_ok=True)
        handle, probe = tempfile.mkstemp(prefix=".drjax-write-test.", suffix=".tmp", dir=out_dir)
        os.close(handle)
        os.unlink(probe)
    except OSError as err:
        raise InputError(f"output folder is not writable ({err.strerror or err})",
                         out_dir) from None
    return out_dir


def infer_files(pairs: Sequence[PairFiles], *, out_dir, **options) -> InferenceReport:
    # One writer per output folder (drjax.folder_lock): a second run is refused at once.
    with folder_lock.hold(check_output_dir(out_dir), "drjax infer"):
        return _infer_files(pairs, out_dir=out_dir, **options)


def _stopped_by(fault: WriteFault, report: InferenceReport, total: int) -> WriteFault:
    """`fault` (a full disk, say) with what was done: a write fault is not a bad pair, so the
    run stops and says which pairs are complete."""
    done = report.written
    names = ", ".join(done if len(done) <= 3 else [done[0], done[1], "...", done[-1]])
    return WriteFault(fault.path, fault.errno, (
        f"{fault.reason}; stopped after writing {len(done)} of {total} pair(s)"
        f"{f' ({names})' if done else ''}; free space and rerun with --skip-existing"))


def _infer_files(
    pairs: Sequence[PairFiles],
    *,
    refiner: BatchRefiner,
    camera: CameraInfo | None,
    out_dir,
    formats_: Sequence[str] = writers.FORMATS,
    save_backbone: bool = False,
    backbone=None,
    fail_fast: bool = False,
    skip_existing: bool = False,
    skipped: Sequence[Skipped] = (),
    on_progress: Callable[[int], None] | None = None,
) -> InferenceReport:
    """Refines every pair and writes `formats_` into `out_dir` (see `drjax.writers`).

    Args:
      pairs: from `match_pairs`.
      refiner: the network on the devices.
      camera: the calibration for pairs without their own calibration file.
      backbone: a `drjax.backbones` callable for pairs without a disparity file (SGBM sized
        from the calibration's max disparity when None).
      fail_fast: raise at the first unusable pair instead of skipping it.
      skip_existing: keep pairs whose every output already exists (resume a killed run).
      skipped: problems found earlier (by `match_pairs`), carried into the report.

    Returns:
      The report: stems written, kept, and skipped with the reason.
    """
    formats_ = writers.check_formats(formats_)
    if fail_fast and skipped:
        raise InputError(skipped[0].reason)
    report = InferenceReport(prepare_output_dir(out_dir), skipped=list(skipped))
    pending: dict[tuple[int, int], list[PreparedPair]] = {}
    tick = on_progress or (lambda n: None)

    def flush(shape):
        group = pending.pop(shape)
        for pair, (depth, backbone_depth) in zip(group, refiner(group), strict=True):
            try:
                writers.write_depth_outputs(
                    report.out_dir, pair.stem, depth, formats=formats_, image=pair.left,
                    focal=pair.camera.calibration.focal,
                    principal_point=pair.camera.principal_point,
                    backbone_depth=backbone_depth if save_backbone else None,
                )
            except WriteFault as fault:
                raise _stopped_by(fault, report, len(pairs)) from fault
            report.written.append(pair.stem)
        tick(len(group))

    for files in pairs:
        wanted = writers.output_paths(report.out_dir, files.stem, formats_)
        if skip_existing and all(p.exists() for p in wanted):
            report.kept.append(files.stem)
            tick(1)
            continue
        try:
            pair = prepare_pair(files, camera, backbone=backbone)
        except (DrjaxError, ValueError, OSError) as err:
            if fail_fast:
                raise
            report.skipped.append(Skipped(files.stem, str(err)))
            tick(1)
            continue
        shape = refiner.bucket(pair.left.shape[:2])
        pending.setdefault(shape, []).append(pair)
        if len(pending[shape]) == refiner.batch_size:
            flush(shape)
    for shape in list(pending):
        flush(shape)
    return report


def infer_folder(
    left: str,
    right: str,
    *,
    checkpoint,
    out_dir,
    calib: str | None = None,
    camera: CameraInfo | None = None,
    disparity: str | None = None,
    backbone=None,
    formats_: Sequence[str] = writers.FORMATS,
    batch_size: int | None = None,
    fail_fast: bool = True,
) -> InferenceReport:
    """`drjax infer` as a function, for a backbone that is Python rather than files.

    Args:
      left, right: glob patterns of the pairs' images (matched as `match_pairs` does).
      checkpoint: a training workdir, a refiner weights folder, or "shipped".
      out_dir: the output folder (created).
      calib: a KITTI or Middlebury calibration file, or a glob of one per pair; else `camera`.
      disparity: a glob of precomputed disparity files (the `--disparity` of the command).
      backbone: for pairs without a disparity file, a drjax backbone callable, e.g.
        `drjax.backbones.custom.from_callable(my_network, max_disparity=192)`; None: SGBM.
      fail_fast: raise at the first unusable pair (default here) instead of skipping it.

    Returns:
      The report (stems written, skipped with the reason).
    """
    try:
        from drjax.loading import load_for_inference
    except ImportError:  # drjax before loading.py split out of checkpoints.py
        from drjax.checkpoints import load_for_inference

    if calib is not None and not glob.has_magic(calib):
        camera = read_camera(calib)
    if camera is None and calib is None:
        raise InputError("a calibration is needed: calib=FILE or camera=CameraInfo(...)")
    pairs, skipped = match_pairs(left, right, disparity=disparity,
                                 calibration=calib if calib and glob.has_magic(calib) else None)
    prepare_output_dir(out_dir)  # fail before the model loads
    model, params, _ = load_for_inference(checkpoint)
    refiner = BatchRefiner(model, params, batch_size=batch_size)
    return infer_files(pairs, refiner=refiner, camera=camera, out_dir=out_dir, formats_=formats_,
                       backbone=backbone, fail_fast=fail_fast, skipped=skipped)


infer_files.__doc__ = _infer_files.__doc__
