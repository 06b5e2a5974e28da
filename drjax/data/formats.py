"""File formats of stereo data sets: PFM, 8/16-bit PNG, KITTI and Middlebury calibration files.

Every reader checks what it reads and raises `InputError(problem, path)` naming the file; every
writer writes to a temporary name in the same folder and renames, so a crash never leaves a
half-written file under the final name.
"""

from __future__ import annotations

import contextlib
import dataclasses
import pathlib
import re

import cv2
import numpy as np

from drjax.atomic_files import atomic_write
from drjax.errors import InputError
from drjax.geometry import Calibration

# Largest image side accepted from a file header (pixels); real stereo data is far smaller.
MAX_SIDE = 65536


@contextlib.contextmanager
def opencv_single_threaded():
    """OpenCV without its thread pool inside the block: code that runs in the process that forks
    `drjax prepare`'s workers must not start the pool, or the forked workers hang in their first
    OpenCV call (the pool's threads do not survive the fork)."""
    threads = cv2.getNumThreads()
    cv2.setNumThreads(1)
    try:
        yield
    finally:
        cv2.setNumThreads(threads)


def atomic_write_bytes(path, data: bytes) -> pathlib.Path:
    """Writes `data` to a temporary file beside `path`, then renames it onto `path`."""
    return atomic_write(path, data)


def _read_bytes(path) -> bytes:
    path = pathlib.Path(path)
    if not path.exists():
        raise InputError("file not found", path)
    if path.is_dir():
        raise InputError("is a folder, expected a file", path)
    data = path.read_bytes()
    if not data:
        raise InputError("file is empty (0 bytes)", path)
    return data


# --- PFM --------------------------------------------------------------------------------------

_PFM_HEADER = re.compile(rb"\A(P[Ff])\s+(\S+)\s+(\S+)\s+(\S+)\s")


def read_pfm(path) -> np.ndarray:
    """Reads a PFM image: (H, W) for 'Pf', (H, W, 3) for 'PF', float32, top row first.

    A negative scale in the header means little-endian data; rows are stored bottom-up. The
    header's size is checked against the file's length before any pixel buffer is allocated.
    """
    data = _read_bytes(path)
    match = _PFM_HEADER.match(data[:256])
    if match is None:
        raise InputError("not a PFM file (expected a 'PF' or 'Pf' header)", path)
    magic, width, height, scale = match.groups()
    try:
        width, height, scale = int(width), int(height), float(scale)
    except ValueError:
        raise InputError(
            f"bad PFM header: size {width!r} x {height!r}, scale {scale!r}", path
        ) from None
    if not (0 < width <= MAX_SIDE and 0 < height <= MAX_SIDE):
        raise InputError(
            f"PFM header claims {width} x {height} pixels (each side must be 1..{MAX_SIDE})", path
        )
    if scale == 0 or not np.isfinite(scale):
        raise InputError(f"bad PFM scale {scale!r} (must be non-zero)", path)
    channels = 3 if magic == b"PF" else 1
    expected = width * height * channels * 4
    body = data[match.end() :]
    if len(body) < expected:
        raise InputError(
            f"truncated PFM: header says {width} x {height} x {channels} float32 "
            f"({expected} bytes) but only {len(body)} bytes follow",
            path,
        )
    dtype = "<f4" if scale < 0 else ">f4"
    values = np.frombuffer(body, dtype=dtype, count=width * height * channels)
    shape = (height, width, 3) if channels == 3 else (height, width)
    return np.ascontiguousarray(np.flipud(values.reshape(shape))).astype(np.float32)


def encode_pfm(array, *, little_endian: bool = True) -> bytes:
    """PFM bytes of a (H, W) or (H, W, 3) float array (rows written bottom-up)."""
    array = np.asarray(array, dtype=np.float32)
    if array.ndim == 2:
        magic = b"Pf"
    elif array.ndim == 3 and array.shape[2] == 3:
        magic = b"PF"
    else:
        raise ValueError(f"PFM holds (H, W) or (H, W, 3) arrays, got shape {array.shape}")
    height, width = array.shape[:2]
    scale = -1.0 if little_endian else 1.0
    header = magic + f"\n{width} {height}\n{scale}\n".encode()
    body = np.flipud(array).astype("<f4" if little_endian else ">f4").tobytes()
    return header + body


def write_pfm(path, array, *, little_endian: bool = True) -> pathlib.Path:
    return atomic_write_bytes(path, encode_pfm(array, little_endian=little_endian))


# --- PNG --------------------------------------------------------------------------------------


def _decode_png(path, flags=cv2.IMREAD_UNCHANGED) -> np.ndarray:
    # np.frombuffer + imdecode: no trouble with unicode or spaces in the path.
    data = _read_bytes(path)
    if not data.startswith(b"\x89PNG") and not data.startswith(b"\xff\xd8"):
        raise InputError("not a PNG (or JPEG) image", path)
    if data.startswith(b"\x89PNG") and b"IEND\xaeB`\x82" not in data[-4096:]:
        raise InputError("truncated PNG (no IEND chunk at the end)", path)
    image = cv2.imdecode(np.frombuffer(data, np.uint8), flags)
    if image is None:
        raise InputError("cannot decode the image (truncated or corrupt)", path)
    return image


def read_rgb(path) -> np.ndarray:
    """An 8-bit colour image as (H, W, 3) uint8 RGB (an alpha channel is dropped)."""
    image = _decode_png(path)
    if image.dtype != np.uint8:
        raise InputError(
            f"is a {8 * image.dtype.itemsize}-bit image, expected an 8-bit RGB image "
            "(is this a disparity map?)",
            path,
        )
    if image.ndim == 2 or image.shape[2] == 1:
        raise InputError("is a grayscale image, expected RGB (3 channels)", path)
    code = cv2.COLOR_BGRA2RGB if image.shape[2] == 4 else cv2.COLOR_BGR2RGB
    return cv2.cvtColor(image, code)


def read_gray8(path) -> np.ndarray:
    """An 8-bit single-channel image (H, W) uint8; palette images map through their palette."""
    image = _decode_png(path)
    if image.dtype != np.uint8:
        raise InputError(
            f"is a {8 * image.dtype.itemsize}-bit image, expected 8-bit (scaled disparity/mask)",
            path,
        )
    if image.ndim == 3:
        colour = image[..., :3]
        if np.array_equal(colour[..., 0], colour[..., 1]) and np.array_equal(
            colour[..., 0], colour[..., 2]
        ):
            return np.ascontiguousarray(colour[..., 0])  # a grey palette: exact values
        image = cv2.cvtColor(colour, cv2.COLOR_BGR2GRAY)
    return image


def read_png16(path) -> np.ndarray:
    """A 16-bit single-channel PNG (H, W) uint16, e.g. KITTI disparity (value / 256)."""
    image = _decode_png(path)
    if image.dtype != np.uint16:
        raise InputError(
            "is an 8-bit image, expected a 16-bit single-channel PNG (KITTI disparity = value/256)",
            path,
        )
    if image.ndim != 2:
        raise InputError(
            f"has {image.shape[2]} channels, expected a single-channel 16-bit PNG", path
        )
    return image


def read_kitti_disparity(path) -> tuple[np.ndarray, np.ndarray]:
    """KITTI 16-bit disparity: (disparity float32 px, valid uint8), 0 = invalid."""
    raw = read_png16(path)
    return (raw.astype(np.float32) / 256.0), (raw > 0).astype(np.uint8)


def encode_png(image) -> bytes:
    """PNG bytes of a uint8 RGB (H, W, 3), uint8 (H, W) or uint16 (H, W) array."""
    image = np.asarray(image)
    if image.ndim == 3:
        image = cv2.cvtColor(image, cv2.COLOR_RGB2BGR)
    ok, encoded = cv2.imencode(".png", image)
    if not ok:  # pragma: no cover - cv2 only fails on unsupported dtypes
        raise ValueError(f"cannot encode {image.dtype} {image.shape} as PNG")
    return encoded.tobytes()


def write_png(path, image) -> pathlib.Path:
    return atomic_write_bytes(path, encode_png(image))


def write_kitti_disparity(path, disparity) -> pathlib.Path:
    """Writes disparity (px) as KITTI 16-bit PNG; values <= 0 or non-finite become 0 (invalid)."""
    disparity = np.asarray(disparity, np.float64)
    clean = np.where(np.isfinite(disparity) & (disparity > 0), disparity, 0.0)
    raw = np.clip(np.rint(clean * 256.0), 0, 65535).astype(np.uint16)
    return write_png(path, raw)


# --- calibration files ------------------------------------------------------------------------


def _parse_key_values(path, separator: str) -> dict[str, str]:
    text = _read_bytes(path).decode("utf-8", errors="replace")
    fields = {}
    for line in text.splitlines():
        if separator in line:
            key, value = line.split(separator, 1)
            fields[key.strip()] = value.strip()
    return fields


def _numbers(path, key: str, text: str, count: int | None = None) -> np.ndarray:
    try:
        values = np.array(
            [float(v) for v in text.replace("[", " ").replace("]", " ").replace(";", " ").split()]
        )
    except ValueError:
        raise InputError(f"field {key!r} is not a list of numbers: {text[:60]!r}", path) from None
    if count is not None and values.size != count:
        raise InputError(f"field {key!r} has {values.size} numbers, expected {count}", path)
    return values


def _calibration(path, focal, baseline, doffs) -> Calibration:
    try:
        return Calibration(float(focal), float(baseline), float(doffs))
    except ValueError as err:
        raise InputError(f"invalid calibration: {err}", path) from None


def read_kitti_calibration(path, *, left: str = "02", right: str = "03") -> Calibration:
    """Calibration of KITTI's rectified colour pair from calib_cam_to_cam.txt.

    focal = P_rect_02[0, 0]; P_rect_0k[0, 3] = -focal * x_k with x_k the camera's x position
    in the rectified frame, so baseline = (P_rect_02[0, 3] - P_rect_03[0, 3]) / focal (positive,
    about 0.54 m); doffs = P_rect_03[0, 2] - P_rect_02[0, 2] (0 for KITTI).
    """
    fields = _parse_key_values(path, ":")
    projections = {}
    for cam in (left, right):
        key = f"P_rect_{cam}"
        if key not in fields:
            raise InputError(f"calibration field {key!r} is missing", path)
        projections[cam] = _numbers(path, key, fields[key], 12).reshape(3, 4)
    p_left, p_right = projections[left], projections[right]
    focal = p_left[0, 0]
    if not focal > 0:
        raise InputError(f"P_rect_{left} has focal {focal}, must be positive", path)
    baseline = (p_left[0, 3] - p_right[0, 3]) / focal
    return _calibration(path, focal, baseline, p_right[0, 2] - p_left[0, 2])


@dataclasses.dataclass(frozen=True)
class MiddleburyCalib:
    """Every field of a Middlebury 2014 calib.txt (lengths: baseline converted to metres)."""

    calibration: Calibration
    cam0: np.ndarray
    cam1: np.ndarray
    width: int | None
    height: int | None
    ndisp: int | None
    isint: int | None
    vmin: float | None
    vmax: float | None
    dyavg: float | None
    dymax: float | None


def read_middlebury_calibration(path) -> MiddleburyCalib:
    """Parses Middlebury calib.txt: cam0/cam1 = [f 0 cx; 0 f cy; 0 0 1], doffs (px), baseline (mm),
    width, height, ndisp, isint, vmin, vmax, dyavg, dymax. Depth = baseline f / (d + doffs).

    doffs defaults to cam1's cx minus cam0's cx when the field is absent.
    """
    fields = _parse_key_values(path, "=")
    for key in ("cam0", "cam1", "baseline"):
        if key not in fields:
            raise InputError(f"calibration field {key!r} is missing", path)
    cam0 = _numbers(path, "cam0", fields["cam0"], 9).reshape(3, 3)
    cam1 = _numbers(path, "cam1", fields["cam1"], 9).reshape(3, 3)
    baseline_mm = _numbers(path, "baseline", fields["baseline"], 1)[0]
    if "doffs" in fields:
        doffs = _numbers(path, "doffs", fields["doffs"], 1)[0]
    else:
        doffs = cam1[0, 2] - cam0[0, 2]

    def optional(key, kind):
        return kind(_numbers(path, key, fields[key], 1)[0]) if key in fields else None

    return MiddleburyCalib(
        calibration=_calibration(path, cam0[0, 0], baseline_mm / 1000.0, doffs),
        cam0=cam0,
        cam1=cam1,
        width=optional("width", int),
        height=optional("height", int),
        ndisp=optional("ndisp", int),
        isint=optional("isint", int),
        vmin=optional("vmin", float),
        vmax=optional("vmax", float),
        dyavg=optional("dyavg", float),
        dymax=optional("dymax", float),
    )


def read_calibration_file(path) -> Calibration:
    """A KITTI (P_rect_02/03) or Middlebury (cam0=, baseline=) calibration file, by its content."""
    text = _read_bytes(path).decode("utf-8", errors="replace")
    if "P_rect_" in text:
        return read_kitti_calibration(path)
    if "cam0" in text or "baseline" in text:
        return read_middlebury_calibration(path).calibration
    raise InputError(
        "unknown calibration format (expected KITTI P_rect_02/P_rect_03 or Middlebury cam0=, "
        "baseline=)",
        path,
    )
