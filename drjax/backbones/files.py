"""Disparities precomputed by any network (RAFT-Stereo, PSMNet, ...), read from files by name.

Example `<id>` reads `<directory>/<id>.npy|.pfm|.png` (or the id's last path part when that
names one file only); `FilesBackbone.match` pairs every example with its file before any work
starts and refuses missing, extra and ambiguous files at once.
"""

from __future__ import annotations

import pathlib

import numpy as np

from drjax.backbones.fill import MIN_DISPARITY, fill_invalid_along_rows
from drjax.data import formats
from drjax.errors import InputError

SUFFIXES = (".npy", ".pfm", ".png")
DISPARITY_SCALES = ("none", "auto")
PFM_ROWS = ("bottom-up", "top-down")
# A PFM whose upside-down copy explains the pair this much better (mean photometric error of the
# right image warped onto the left, flipped / as read) is refused as written top row first.
FLIPPED_RATIO = 0.75


def read_disparity_file(path, *, pfm_rows: str = "bottom-up") -> np.ndarray:
    """A disparity map (H, W) float32 px from .npy, .pfm or KITTI 16-bit .png (0 = invalid).

    pfm_rows="top-down" reads a PFM whose writer stored the top row first (against the format,
    which stores rows bottom-up)."""
    path = pathlib.Path(path)
    suffix = path.suffix.lower()
    if suffix == ".npy":
        try:
            array = np.load(path, allow_pickle=False)
        except (ValueError, OSError, EOFError) as err:
            raise InputError(f"cannot read .npy disparity ({err})", path) from None
    elif suffix == ".pfm":
        array = formats.read_pfm(path)
        if pfm_rows == "top-down":
            array = np.flipud(array)
    elif suffix == ".png":
        array = formats.read_kitti_disparity(path)[0]
    else:
        raise InputError(
            f"unsupported disparity file type {suffix!r} (use {', '.join(SUFFIXES)})", path
        )
    array = np.squeeze(np.asarray(array))
    if array.ndim != 2 or not np.issubdtype(array.dtype, np.number):
        raise InputError(
            f"disparity must be a 2-D numeric map, got {array.dtype} {array.shape}", path
        )
    return array.astype(np.float32)


def check_disparity_values(disparity: np.ndarray, path) -> None:
    """Refuses values no network means: NaN, or negative disparity (a left-view disparity is >= 0).

    0 and +inf stay allowed: they are the KITTI and Middlebury markers of "no estimate".
    """
    nan = int(np.isnan(disparity).sum())
    if nan:
        raise InputError(
            f"disparity has {nan} NaN pixel(s); mark pixels without an estimate with 0 or inf", path
        )
    negative = int((disparity < 0).sum())
    if negative:
        raise InputError(
            f"disparity has {negative} negative pixel(s) (min {float(np.min(disparity)):.3g}); a "
            "left-view disparity is >= 0, with 0 or inf marking no estimate",
            path,
        )


def rescale_disparity(disparity: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    """A disparity map (h, w) px resized to `shape` (H, W), its values multiplied by W / w.

    Disparity is a horizontal distance in pixels, so it scales with the width. Interpolation is
    bilinear over the valid pixels only (finite and > 0); a pixel with no valid neighbour stays
    0 (invalid). Raises ValueError when the two sizes have different aspect ratios (more than a
    pixel of rounding apart), which no resizing of a network's output explains.
    """
    import cv2

    disparity = np.asarray(disparity, np.float32)
    (h, w), (height, width) = disparity.shape, tuple(int(n) for n in shape)
    if abs(h * width / w - height) > max(1.0, width / w):
        raise ValueError(f"a {w}x{h} disparity does not scale to {width}x{height} images (other "
                         "aspect ratio): was it cropped or padded?")
    valid = (np.isfinite(disparity) & (disparity > 0)).astype(np.float32)
    values = np.where(valid > 0, disparity, 0).astype(np.float32)
    size = (width, height)
    with formats.opencv_single_threaded():
        weight = cv2.resize(valid, size, interpolation=cv2.INTER_LINEAR)
        total = cv2.resize(values, size, interpolation=cv2.INTER_LINEAR)
        keep = cv2.resize(valid, size, interpolation=cv2.INTER_NEAREST) > 0
    mean = np.divide(total, weight, out=np.zeros_like(total), where=weight > 1e-3)
    return np.where(keep, mean * (width / w), 0).astype(np.float32)


def photometric_error(left, right, disparity, valid) -> float:
    """Mean |left - right warped by disparity| (grey levels 0..255) over valid in-view pixels;
    inf when fewer than 5 % of the pixels can be compared."""
    import cv2

    def grey(image):
        return cv2.cvtColor(np.asarray(image, np.uint8), cv2.COLOR_RGB2GRAY).astype(np.float32)

    height, width = disparity.shape
    xs = np.arange(width, dtype=np.float32)[None, :] - disparity.astype(np.float32)
    ys = np.broadcast_to(np.arange(height, dtype=np.float32)[:, None], (height, width))
    with formats.opencv_single_threaded():
        left, warped = grey(left), cv2.remap(grey(right), np.ascontiguousarray(xs),
                                             np.ascontiguousarray(ys), cv2.INTER_LINEAR)
    mask = np.asarray(valid, bool) & (xs >= 0)
    if mask.sum() < 0.05 * mask.size:
        return float("inf")
    return float(np.abs(left - warped)[mask].mean())


def looks_upside_down(left, right, disparity) -> tuple[bool, float, float]:
    """(flipped?, error as read, error flipped): whether the map turned upside down explains the
    pair clearly better (`FLIPPED_RATIO`). Undecidable (False) on a scene whose disparity is
    nearly symmetric top to bottom or whose images lack texture."""
    valid = np.isfinite(disparity) & (disparity > 0)
    as_read = photometric_error(left, right, np.where(valid, disparity, 0), valid)
    flipped_disparity = np.flipud(disparity)
    flipped_valid = np.flipud(valid)
    flipped = photometric_error(left, right, np.where(flipped_valid, flipped_disparity, 0),
                                flipped_valid)
    return bool(flipped < FLIPPED_RATIO * as_read), as_read, flipped


class FilesBackbone:
    """Reads `<directory>/<example id><suffix>` (or the id's last path part) for each example.

    0 and +inf are the network's "no estimate": they are marked invalid in backbone_valid and
    filled along rows, like SGBM's holes. NaN or negative values are refused (`InputError`).

    Args:
      directory: the folder of disparity files (sub-folders allowed: an id with "/" in it).
      max_disparity: the network's largest disparity, pixels.
      disparity_scale: "none" refuses a map of another size than its image; "auto" resizes it
        to the image and multiplies it by the width ratio (a network run at half size).
      pfm_rows: "bottom-up" (the PFM standard) or "top-down" (a writer that stored the top row
        first); a PFM that looks upside down against its images is refused either way.
    """

    needs_example_id = True

    def __init__(
        self, directory, *, max_disparity: float = 192.0, min_disparity: float = MIN_DISPARITY,
        disparity_scale: str = "none", pfm_rows: str = "bottom-up",
    ):
        self.directory = pathlib.Path(directory)
        if not self.directory.is_dir():
            raise InputError("backbone folder does not exist or is not a folder", self.directory)
        if not max_disparity > 0:
            raise ValueError(f"max_disparity must be > 0, got {max_disparity}")
        if disparity_scale not in DISPARITY_SCALES:
            raise ValueError(f"disparity_scale must be one of {DISPARITY_SCALES}, got "
                             f"{disparity_scale!r}")
        if pfm_rows not in PFM_ROWS:
            raise ValueError(f"pfm_rows must be one of {PFM_ROWS}, got {pfm_rows!r}")
        self.max_disparity = float(max_disparity)
        self.min_disparity = float(min_disparity)
        self.disparity_scale = disparity_scale
        self.pfm_rows = pfm_rows

    def candidates(self, example_id: str) -> list[pathlib.Path]:
        stems = [example_id]
        tail = pathlib.PurePosixPath(example_id).name
        if tail != example_id:
            stems.append(tail)
        return [self.directory / f"{stem}{suffix}" for stem in stems for suffix in SUFFIXES]

    def expected(self, example_id: str) -> str:
        """The file name an example's disparity should have, for messages."""
        return f"{self.directory / example_id}{{{'|'.join(SUFFIXES)}}}"

    def find(self, example_id: str) -> pathlib.Path:
        for path in self.candidates(example_id):
            if path.is_file():
                return path
        tried = ", ".join(p.name for p in self.candidates(example_id))
        raise InputError(
            f"no disparity file for example {example_id!r} (looked for {tried})", self.directory
        )

    def files(self) -> list[pathlib.Path]:
        """Every disparity file under the folder (hidden files and folders left out)."""
        found = []
        for path in sorted(self.directory.rglob("*")):
            relative = path.relative_to(self.directory).parts
            if (path.suffix.lower() in SUFFIXES and path.is_file()
                    and not any(part.startswith(".") for part in relative)):
                found.append(path)
        return found

    def match(self, ids, *, all_ids=None) -> dict[str, pathlib.Path]:
        """{example id: its disparity file} for `ids`, checked before any work starts.

        InputError (one, naming the expected path and the example id) when an example has no
        file, two files (e.g. a .npy and a .png), shares a file with another example (two ids
        ending in the same name), or when a file under the folder belongs to no example of
        `all_ids` (default `ids`), as a file of another data set or a misspelt id would.
        """
        ids = list(ids)
        everyone = list(ids if all_ids is None else all_ids)
        present = {p.resolve(): p for p in self.files()}
        claimed: dict[pathlib.Path, str] = {}
        chosen: dict[str, pathlib.Path] = {}
        missing = []
        for example_id in everyone:
            hits = [p for p in self.candidates(example_id) if p.resolve() in present]
            by_whole_id = [p for p in hits if p.with_suffix("") == self.directory / example_id]
            hits = by_whole_id or hits
            if len(hits) > 1:
                raise InputError(f"example {example_id!r} has {len(hits)} disparity files "
                                 f"({', '.join(p.name for p in hits)}); keep one", hits[0].parent)
            if not hits:
                missing.append(example_id)
                continue
            key = hits[0].resolve()
            if key in claimed:
                raise InputError(
                    f"examples {claimed[key]!r} and {example_id!r} both find this file (their "
                    f"ids end in the same name); name each file by the whole id: "
                    f"{self.expected(example_id)}", hits[0])
            claimed[key] = example_id
            chosen[example_id] = hits[0]
        wanted = set(ids)
        missing_wanted = [i for i in missing if i in wanted]
        if missing_wanted:
            first = missing_wanted[0]
            raise InputError(
                f"no disparity file for {len(missing_wanted)} of {len(ids)} examples; example "
                f"{first!r} expects {self.expected(first)}"
                + (f" (others: {', '.join(map(repr, missing_wanted[1:4]))}"
                   f"{', ...' if len(missing_wanted) > 4 else ''})" if len(missing_wanted) > 1
                   else ""),
                self.directory)
        extra = [p for key, p in present.items() if key not in claimed]
        if extra:
            example = everyone[0] if everyone else "?"
            raise InputError(
                f"{len(extra)} disparity file(s) belong to no example of the source, first "
                f"{extra[0].relative_to(self.directory)}; ids look like {example!r} (file "
                f"{self.expected(example)}); move other files out of the folder",
                self.directory)
        return {i: chosen[i] for i in ids}

    def __call__(
        self, left, right, calibration=None, *, example_id: str
    ) -> tuple[np.ndarray, np.ndarray]:
        path = self.find(example_id)
        try:
            disparity = read_disparity_file(path, pfm_rows=self.pfm_rows)
        except InputError as err:
            raise InputError(f"example {example_id!r}: {err}") from None
        image = tuple(np.shape(left)[:2])
        if disparity.shape != image:
            if self.disparity_scale != "auto":
                raise InputError(
                    f"disparity map is {disparity.shape[1]}x{disparity.shape[0]} but the image is "
                    f"{image[1]}x{image[0]} (W x H), example {example_id!r}; a network run at "
                    "another size: pass --disparity-scale auto (resizes the map and multiplies it "
                    "by the width ratio)",
                    path,
                )
            check_disparity_values(disparity, path)
            try:
                disparity = rescale_disparity(disparity, image)
            except ValueError as err:
                raise InputError(f"example {example_id!r}: {err}", path) from None
        check_disparity_values(disparity, path)
        valid = np.isfinite(disparity) & (disparity > 0)
        if path.suffix.lower() == ".pfm" and right is not None:
            flipped, as_read, upside_down = looks_upside_down(left, right, disparity)
            if flipped:
                other = PFM_ROWS[1 - PFM_ROWS.index(self.pfm_rows)]
                raise InputError(
                    f"example {example_id!r}: this PFM looks upside down (the right image warped "
                    f"by it misses the left by {as_read:.1f} grey levels, by {upside_down:.1f} "
                    f"when flipped); was it written top row first? pass --pfm-rows {other}",
                    path)
        filled = fill_invalid_along_rows(disparity, valid, min_disparity=self.min_disparity)
        return filled, valid.astype(np.uint8)
