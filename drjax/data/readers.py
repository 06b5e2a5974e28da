"""Readers of stereo data sets: each lists example ids cheaply and loads one StereoExample by id.

A reader is picklable (plain paths and options), so worker processes can rebuild examples.
Sources: synthetic, sceneflow, kitti2015, middlebury2014, middlebury-v2, folder.
"""

from __future__ import annotations

import dataclasses
import glob
import pathlib

import cv2
import numpy as np

from drjax.data import formats
from drjax.data.example import StereoExample
from drjax.data.synthetic import SyntheticConfig, synthetic_example
from drjax.errors import ConfigError, InputError
from drjax.geometry import Calibration

SOURCES = ("synthetic", "sceneflow", "kitti2015", "middlebury2014", "middlebury-v2", "folder")

# Middlebury 2001/2003 ship without metric calibration: nominal KITTI-like camera (state it with
# any depth figure).
MIDDLEBURY_V2_FOCAL = 720.0
MIDDLEBURY_V2_BASELINE = 0.54
# SceneFlow: focal 1050 px (450 px for Driving's 15 mm sequences); its baseline is 1 scene unit,
# and depths come out in scene units, reported as metres.
SCENEFLOW_FOCAL = 1050.0
SCENEFLOW_FOCAL_15MM = 450.0
SCENEFLOW_BASELINE = 1.0


def _require_dir(root, what: str) -> pathlib.Path:
    if root is None:
        raise ConfigError(f"source {what!r} needs --root (the folder holding the data set)")
    root = pathlib.Path(root)
    if not root.is_dir():
        raise InputError(f"the --root folder of source {what!r} does not exist", root)
    return root


def _require_file(path: pathlib.Path, what: str) -> pathlib.Path:
    if not path.is_file():
        raise InputError(f"{what} is missing", path)
    return path


def _complete(example: StereoExample) -> StereoExample:
    return example.check().with_ground_truth_completed()


def _calibration(focal, baseline, doffs=0.0, where=None) -> Calibration:
    try:
        return Calibration(float(focal), float(baseline), float(doffs))
    except (TypeError, ValueError) as err:
        raise ConfigError(
            f"invalid calibration{' for ' + str(where) if where else ''}: {err}"
        ) from None


@dataclasses.dataclass(frozen=True)
class SyntheticReader:
    """`num_examples` procedural scenes; example i is rendered from the seed (seed, i)."""

    num_examples: int = 200
    seed: int = 0
    height: int = 256
    width: int = 512
    scene_options: tuple = ()  # (name, value) pairs for SyntheticConfig

    def __post_init__(self):
        if self.num_examples < 1:
            raise ConfigError(f"num_examples must be >= 1, got {self.num_examples}")
        try:
            config = self.config()
        except ValueError as err:
            raise ConfigError(f"synthetic world: {err}") from None
        if config.texture_dir is not None and config.world != "classic":
            from drjax.data.textures import photographs

            photographs(config.texture_dir)  # a folder without a readable image fails here

    def config(self):
        return SyntheticConfig(height=self.height, width=self.width, **dict(self.scene_options))

    def ids(self) -> list[str]:
        return [f"synthetic-{i:06d}" for i in range(self.num_examples)]

    def load(self, example_id: str) -> StereoExample:
        index = int(example_id.rsplit("-", 1)[1])
        return synthetic_example((self.seed, index), config=self.config(), id=example_id)


@dataclasses.dataclass(frozen=True)
class MiddleburyV2Reader:
    """Middlebury 2001/2003: <root>/<scene>/{imL,imR,groundtruth,nonocc}.png and info.txt.

    groundtruth.png holds disparity * scale (scale = first number of info.txt; 0 = unknown); the
    second number is the maximum disparity. mask="nonocc" keeps only non-occluded pixels valid.
    upsample=k (an integer >= 1) enlarges the scenes k times: images bicubic, ground truth
    nearest and multiplied by k, focal k times longer (depths unchanged), so that real scenes
    test disparities k times larger.
    """

    root: str
    focal: float = MIDDLEBURY_V2_FOCAL
    baseline: float = MIDDLEBURY_V2_BASELINE
    mask: str = "all"
    upsample: int = 1

    def __post_init__(self):
        if int(self.upsample) != self.upsample or int(self.upsample) < 1:
            raise ConfigError(f"upsample must be an integer >= 1, got {self.upsample!r}")

    def ids(self) -> list[str]:
        root = _require_dir(self.root, "middlebury-v2")
        scenes = sorted(p.parent.name for p in root.glob("*/imL.png"))
        if not scenes:
            raise InputError("no scene folders with imL.png found", root)
        return scenes

    def _info(self, scene: pathlib.Path) -> tuple[float, float]:
        path = _require_file(scene / "info.txt", "info.txt")
        words = path.read_text(errors="replace").split()
        try:
            scale, max_disparity = float(words[0]), float(words[1])
        except (IndexError, ValueError):
            raise InputError(
                "info.txt must hold two numbers: scale and max disparity", path
            ) from None
        if not (scale > 0 and max_disparity > 0):
            raise InputError(f"scale {scale} and max disparity {max_disparity} must be > 0", path)
        return scale, max_disparity

    def load(self, example_id: str) -> StereoExample:
        scene = pathlib.Path(self.root) / example_id
        scale, max_disparity = self._info(scene)
        gt_path = _require_file(scene / "groundtruth.png", "groundtruth.png")
        raw = formats.read_gray8(gt_path)
        valid = raw > 0
        if self.mask == "nonocc":
            valid &= formats.read_gray8(_require_file(scene / "nonocc.png", "nonocc.png")) > 127
        elif self.mask != "all":
            raise ConfigError(f"mask must be 'all' or 'nonocc', got {self.mask!r}")
        left = formats.read_rgb(_require_file(scene / "imL.png", "left image"))
        right = formats.read_rgb(_require_file(scene / "imR.png", "right image"))
        disparity = np.where(valid, raw.astype(np.float32) / scale, 0).astype(np.float32)
        k = int(self.upsample)
        if k > 1:
            left, right = (_enlarge_image(image, k) for image in (left, right))
            disparity = np.repeat(np.repeat(disparity, k, 0), k, 1) * np.float32(k)
            valid = np.repeat(np.repeat(valid, k, 0), k, 1)
        return _complete(
            StereoExample(
                id=example_id,
                left=left,
                right=right,
                calibration=_calibration(self.focal * k, self.baseline, 0.0, scene),
                disparity_gt=disparity,
                valid=valid.astype(np.uint8),
                max_disparity=max_disparity * k,
                source=str(scene),
            )
        )


def _enlarge_image(image: np.ndarray, factor: int) -> np.ndarray:
    """(H, W, 3) uint8 -> (k H, k W, 3) uint8, bicubic (pixel centres kept: cv2's convention,
    so a disparity d becomes exactly k d)."""
    height, width = image.shape[:2]
    big = cv2.resize(image.astype(np.float32), (width * factor, height * factor),
                     interpolation=cv2.INTER_CUBIC)
    return np.clip(np.rint(big), 0, 255).astype(np.uint8)


@dataclasses.dataclass(frozen=True)
class Middlebury2014Reader:
    """Middlebury 2014 / MiddEval3: any folder under root with im0.png, im1.png and calib.txt;
    disp0GT.pfm (inf = unknown) and mask0nocc.png (255 non-occluded, 128 occluded) optional.
    calib.txt's width/height are checked against the images, ndisp becomes max_disparity."""

    root: str
    mask: str = "all"

    def ids(self) -> list[str]:
        root = _require_dir(self.root, "middlebury2014")
        scenes = sorted(
            str(p.parent.relative_to(root))
            for p in root.rglob("calib.txt")
            if (p.parent / "im0.png").is_file()
        )
        if not scenes:
            raise InputError("no scene folders with im0.png and calib.txt found", root)
        return scenes

    def load(self, example_id: str) -> StereoExample:
        scene = pathlib.Path(self.root) / example_id
        calib_path = _require_file(scene / "calib.txt", "calib.txt")
        calib = formats.read_middlebury_calibration(calib_path)
        left = formats.read_rgb(_require_file(scene / "im0.png", "left image"))
        right = formats.read_rgb(_require_file(scene / "im1.png", "right image"))
        height, width = left.shape[:2]
        if (calib.width or width, calib.height or height) != (width, height):
            raise InputError(
                f"calib.txt says {calib.width}x{calib.height} but im0.png is {width}x{height}",
                calib_path,
            )
        disparity = valid = None
        gt_path = scene / "disp0GT.pfm"
        if gt_path.is_file():
            disparity = formats.read_pfm(gt_path)
            if disparity.ndim != 2:
                raise InputError("disparity PFM must be single-channel ('Pf')", gt_path)
            valid = np.isfinite(disparity) & (disparity > 0)
            mask_path = scene / "mask0nocc.png"
            if self.mask == "nonocc":
                valid &= formats.read_gray8(_require_file(mask_path, "mask0nocc.png")) == 255
            disparity = np.where(valid, disparity, 0).astype(np.float32)
            valid = valid.astype(np.uint8)
        return _complete(
            StereoExample(
                id=example_id.replace("\\", "/"),
                left=left,
                right=right,
                calibration=calib.calibration,
                disparity_gt=disparity,
                valid=valid,
                max_disparity=None if calib.ndisp is None else float(calib.ndisp),
                source=str(scene),
            )
        )


@dataclasses.dataclass(frozen=True)
class Kitti2015Reader:
    """KITTI 2015: <root>/<split>/image_2|image_3/NNNNNN_10.png, disp_occ_0|disp_noc_0 (uint16
    PNG, value / 256, 0 invalid) and calib_cam_to_cam/NNNNNN.txt (from data_scene_flow_calib;
    also looked for under <root>/calib_cam_to_cam and <root>/<split>/calib)."""

    root: str
    split: str = "training"
    disparity: str = "occ"

    def _base(self) -> pathlib.Path:
        return _require_dir(self.root, "kitti2015") / self.split

    def ids(self) -> list[str]:
        base = self._base()
        ids = sorted(p.stem for p in (base / "image_2").glob("*_10.png"))
        if not ids:
            raise InputError("no image_2/*_10.png files found", base)
        return ids

    def _calib_path(self, frame: str) -> pathlib.Path:
        base, root = self._base(), pathlib.Path(self.root)
        candidates = [
            base / "calib_cam_to_cam" / f"{frame}.txt",
            root / "calib_cam_to_cam" / f"{frame}.txt",
            base / "calib" / f"{frame}.txt",
        ]
        for path in candidates:
            if path.is_file():
                return path
        raise InputError(f"calib_cam_to_cam file for frame {frame} is missing", candidates[0])

    def load(self, example_id: str) -> StereoExample:
        base = self._base()
        frame = example_id.split("_")[0]
        disparity = valid = None
        gt = base / f"disp_{self.disparity}_0" / f"{example_id}.png"
        if gt.is_file():
            disparity, valid = formats.read_kitti_disparity(gt)
        return _complete(
            StereoExample(
                id=example_id,
                left=formats.read_rgb(
                    _require_file(base / "image_2" / f"{example_id}.png", "left image")
                ),
                right=formats.read_rgb(
                    _require_file(base / "image_3" / f"{example_id}.png", "right image")
                ),
                calibration=formats.read_kitti_calibration(self._calib_path(frame)),
                disparity_gt=disparity,
                valid=valid,
                max_disparity=None,
                source=str(base / "image_2" / example_id),
            )
        )


@dataclasses.dataclass(frozen=True)
class SceneFlowReader:
    """SceneFlow (FlyingThings3D, Monkaa, Driving): frames_<pass>/.../left/NNNN.png with
    .../right/NNNN.png and disparity/.../left/NNNN.pfm beside frames_<pass>. Focal 1050 px, or
    450 px on paths containing '15mm_focallength'; baseline in scene units (default 1)."""

    root: str
    image_pass: str = "cleanpass"
    baseline: float = SCENEFLOW_BASELINE

    def ids(self) -> list[str]:
        root = _require_dir(self.root, "sceneflow")
        ids = []
        for frames in sorted(root.rglob(f"frames_{self.image_pass}")):
            for left in sorted(frames.rglob("left/*.png")):
                ids.append(str(left.relative_to(root).with_suffix("")))
        if not ids:
            raise InputError(f"no frames_{self.image_pass}/**/left/*.png found", root)
        return ids

    def load(self, example_id: str) -> StereoExample:
        root = pathlib.Path(self.root)
        left_path = root / f"{example_id}.png"
        parts = pathlib.PurePath(example_id).parts
        marker = parts.index(f"frames_{self.image_pass}")
        right_parts = list(parts)
        right_parts[len(parts) - 2] = "right"
        right_path = root.joinpath(*right_parts).with_suffix(".png")
        disp_parts = list(parts)
        disp_parts[marker] = "disparity"
        disp_path = root.joinpath(*disp_parts).with_suffix(".pfm")
        disparity = None
        if disp_path.is_file():
            disparity = formats.read_pfm(disp_path)
            if disparity.ndim == 3:
                disparity = disparity[..., 0]
            disparity = np.where(np.isfinite(disparity) & (disparity > 0), disparity, 0).astype(
                np.float32
            )
        focal = SCENEFLOW_FOCAL_15MM if "15mm_focallength" in parts else SCENEFLOW_FOCAL
        return _complete(
            StereoExample(
                id=example_id,
                left=formats.read_rgb(_require_file(left_path, "left image")),
                right=formats.read_rgb(_require_file(right_path, "right image")),
                calibration=_calibration(focal, self.baseline, 0.0, left_path),
                disparity_gt=disparity,
                source=str(left_path),
            )
        )


@dataclasses.dataclass(frozen=True)
class FolderReader:
    """The user's own pairs: left/right globs (relative to root, paired in sorted order) or a
    list file of lines 'left right [disparity]'; calibration from focal/baseline/doffs or a KITTI
    or Middlebury calib file; optional ground-truth disparity (.pfm, .npy, KITTI .png)."""

    root: str
    left_glob: str = "left/*.png"
    right_glob: str = "right/*.png"
    disparity_glob: str | None = None
    list_file: str | None = None
    calib: str | None = None
    focal: float | None = None
    baseline: float | None = None
    doffs: float = 0.0

    def _pairs(self) -> list[tuple[pathlib.Path, pathlib.Path, pathlib.Path | None]]:
        root = _require_dir(self.root, "folder")
        if self.list_file:
            list_path = _require_file(root / self.list_file, "list file")
            pairs = []
            for number, line in enumerate(list_path.read_text(errors="replace").splitlines(), 1):
                fields = line.split("\t") if "\t" in line else line.split()
                if not fields or line.lstrip().startswith("#"):
                    continue
                if len(fields) not in (2, 3):
                    raise InputError(f"line {number}: expected 'left right [disparity]'", list_path)
                paths = [root / f.strip() for f in fields]
                pairs.append((paths[0], paths[1], paths[2] if len(paths) == 3 else None))
        else:
            lefts = sorted(pathlib.Path(p) for p in glob.glob(str(root / self.left_glob)))
            rights = sorted(pathlib.Path(p) for p in glob.glob(str(root / self.right_glob)))
            if len(lefts) != len(rights):
                raise InputError(
                    f"{len(lefts)} left images ({self.left_glob}) but {len(rights)} right images "
                    f"({self.right_glob})",
                    root,
                )
            disps = [None] * len(lefts)
            if self.disparity_glob:
                disps = sorted(pathlib.Path(p) for p in glob.glob(str(root / self.disparity_glob)))
                if len(disps) != len(lefts):
                    raise InputError(f"{len(disps)} disparity files for {len(lefts)} pairs", root)
            pairs = list(zip(lefts, rights, disps, strict=True))
        if not pairs:
            raise InputError(
                f"no stereo pairs found (left glob {self.left_glob!r}, list file "
                f"{self.list_file!r}); is the folder empty?",
                root,
            )
        return pairs

    def calibration(self) -> Calibration:
        if self.calib:
            return formats.read_calibration_file(
                _require_file(pathlib.Path(self.root) / self.calib, "calib file")
            )
        if self.focal is None or self.baseline is None:
            raise ConfigError("source 'folder' needs --focal and --baseline, or --calib FILE")
        return _calibration(self.focal, self.baseline, self.doffs)

    def ids(self) -> list[str]:
        root = pathlib.Path(self.root)
        ids = [str(left.relative_to(root).with_suffix("")) for left, _, _ in self._pairs()]
        if len(set(ids)) != len(ids):
            raise InputError("two left images share a name", root)
        return ids

    def load(self, example_id: str) -> StereoExample:
        root = pathlib.Path(self.root)
        by_id = {str(p[0].relative_to(root).with_suffix("")): p for p in self._pairs()}
        if example_id not in by_id:
            raise InputError(f"no pair with id {example_id!r}", root)
        left, right, disp_path = by_id[example_id]
        disparity = None
        if disp_path is not None:
            from drjax.backbones.files import read_disparity_file

            disparity = read_disparity_file(_require_file(disp_path, "disparity file"))
            disparity = np.where(np.isfinite(disparity) & (disparity > 0), disparity, 0).astype(
                np.float32
            )
        return _complete(
            StereoExample(
                id=example_id,
                left=formats.read_rgb(_require_file(left, "left image")),
                right=formats.read_rgb(_require_file(right, "right image")),
                calibration=self.calibration(),
                disparity_gt=disparity,
                source=str(left),
            )
        )


def open_reader(
    source: str, *, root=None, num_examples=None, height=None, width=None, seed=0, **options
):
    """The reader of `source` (one of SOURCES); options are the reader's own fields."""
    options = {k: v for k, v in options.items() if v is not None}
    if source == "synthetic":
        scene = {k: options.pop(k) for k in list(options) if k in _SCENE_OPTIONS}
        _refuse_unknown(source, options)
        return SyntheticReader(
            num_examples=int(num_examples or 200),
            seed=int(seed),
            height=int(height or 256),
            width=int(width or 512),
            scene_options=tuple(sorted(scene.items())),
        )
    readers = {
        "sceneflow": SceneFlowReader,
        "kitti2015": Kitti2015Reader,
        "middlebury2014": Middlebury2014Reader,
        "middlebury-v2": MiddleburyV2Reader,
        "folder": FolderReader,
    }
    if source not in readers:
        raise ConfigError(f"unknown source {source!r}; choose one of {', '.join(SOURCES)}")
    cls = readers[source]
    known = {f.name for f in dataclasses.fields(cls)} - {"root"}
    _refuse_unknown(source, {k: v for k, v in options.items() if k not in known})
    _require_dir(root, source)
    return cls(root=str(root), **options)


_SCENE_OPTIONS = {
    "focal",
    "baseline",
    "doffs",
    "background_depth",
    "object_depth",
    "num_objects",
    "object_size",
    "noise_std",
    "photometric",
    "sky",
    "background_tilt_deg",
    "world",
    "mix_fraction",
    "texture_dir",
    "rich_max_disparity",
    "camera_mismatch",
}


def _refuse_unknown(source, options):
    options = {k: v for k, v in options.items() if v is not None}
    if options:
        raise ConfigError(f"source {source!r} does not take option(s) {', '.join(sorted(options))}")
