"""Albedo textures of the rich synthetic world: photographs, weak procedural ones, mip-mapped.

A texture is a periodic float32 image (S, S, 3) in [0, 1] plus its mip pyramid (each level half
the size, 2x2 box-averaged, so it stays periodic). Photographs are not periodic: a random crop is
mirrored into a 2S x 2S tile (continuous across every tile edge, so no seam where the texture
repeats or where the image border falls). Sampling picks the pyramid level from the texel
footprint of each pixel, so a floor receding to the horizon blurs to its mean as a camera's
would, instead of aliasing into noise that differs between the two views.

Photographs: scikit-image's sample photographs only (never its motorcycle stereo pair, nor any
scene used for validation), or the images of a user-given folder.
"""

from __future__ import annotations

import dataclasses
import functools
import pathlib

import cv2
import numpy as np

from drjax.errors import InputError

# Photographs shipped in scikit-image's wheel (skimage.data). The motorcycle stereo pair is left
# out on purpose: a stereo scene is validation material, not texture.
SKIMAGE_PHOTOS = (
    "astronaut", "brick", "camera", "chelsea", "coffee", "grass", "gravel", "hubble_deep_field",
    "rocket", "moon", "coins", "page", "text", "retina",
)
PROCEDURAL_KINDS = ("wood", "plaster", "stripes", "tiles")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")
PHOTO_SIZE = 384  # photographs are box-downsampled to at most this many pixels per side
TILE = 128  # size of a procedural texture, texels


@dataclasses.dataclass(frozen=True)
class Texture:
    """A periodic albedo and its mip pyramid; levels[k] is (S / 2^k, S / 2^k, 3) float32."""

    levels: tuple[np.ndarray, ...]


def pyramid(image: np.ndarray, min_size: int = 4) -> Texture:
    """The mip pyramid of a periodic (S, S, 3) float32 image (S even at every level kept)."""
    levels = [np.ascontiguousarray(image, dtype=np.float32)]
    while min(levels[-1].shape[:2]) >= 2 * min_size and levels[-1].shape[0] % 2 == 0 \
            and levels[-1].shape[1] % 2 == 0:
        top = levels[-1]
        half = 0.25 * (top[0::2, 0::2] + top[1::2, 0::2] + top[0::2, 1::2] + top[1::2, 1::2])
        levels.append(np.ascontiguousarray(half, dtype=np.float32))
    return Texture(tuple(levels))


def mirror_tile(image: np.ndarray) -> np.ndarray:
    """(h, w, 3) -> (2h, 2w, 3): the image and its mirror images, periodic without a seam."""
    top = np.concatenate([image, image[:, ::-1]], axis=1)
    return np.ascontiguousarray(np.concatenate([top, top[::-1]], axis=0))


# --- photographs ------------------------------------------------------------------------------


def _as_rgb_float(array: np.ndarray) -> np.ndarray:
    array = np.asarray(array)
    if array.dtype == bool:
        array = array.astype(np.uint8) * 255
    if array.ndim == 2:
        array = np.repeat(array[..., None], 3, axis=-1)
    array = array[..., :3]
    scale = 65535.0 if array.dtype == np.uint16 else 255.0 if array.dtype.kind in "ui" else 1.0
    image = np.clip(array.astype(np.float32) / np.float32(scale), 0.0, 1.0)
    side = max(image.shape[:2])
    if side > PHOTO_SIZE:
        factor = PHOTO_SIZE / side
        size = (max(8, round(image.shape[1] * factor)), max(8, round(image.shape[0] * factor)))
        image = cv2.resize(image, size, interpolation=cv2.INTER_AREA)
    return image


@functools.lru_cache(maxsize=4)
def photographs(texture_dir: str | None = None) -> tuple[np.ndarray, ...]:
    """The source photographs as float32 (h, w, 3) in [0, 1], loaded once per process:
    scikit-image's, or every readable image of `texture_dir` (InputError if none is)."""
    if texture_dir is not None:
        return _folder_photographs(texture_dir)
    import skimage.data

    return tuple(_as_rgb_float(getattr(skimage.data, name)()) for name in SKIMAGE_PHOTOS)


def _folder_photographs(texture_dir: str) -> tuple[np.ndarray, ...]:
    folder = pathlib.Path(texture_dir).expanduser()
    if not folder.is_dir():
        raise InputError("texture folder does not exist or is not a folder", folder)
    images = []
    for path in sorted(folder.iterdir()):
        if path.suffix.lower() not in IMAGE_SUFFIXES or not path.is_file():
            continue
        array = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
        if array is None or array.size == 0 or min(array.shape[:2]) < 8:
            continue
        if array.ndim == 3:
            array = cv2.cvtColor(array[..., :3], cv2.COLOR_BGR2RGB)
        images.append(_as_rgb_float(array))
    if not images:
        raise InputError(
            f"texture folder holds no readable image (of {', '.join(IMAGE_SUFFIXES)}, at least "
            "8x8 pixels)", folder)
    return tuple(images)


def photo_texture(rng: np.random.Generator, photos, *, contrast: float) -> Texture:
    """A random crop of a random photograph, flipped/rotated, tinted, its contrast scaled by
    `contrast` (1 keeps it, 0.1 is a weak texture) and mirror-tiled."""
    photo = photos[int(rng.integers(len(photos)))]
    h, w = photo.shape[:2]
    side = int(rng.integers(min(48, h, w), min(h, w) + 1))
    side -= side % 2
    y0, x0 = int(rng.integers(0, h - side + 1)), int(rng.integers(0, w - side + 1))
    crop = np.rot90(photo[y0:y0 + side, x0:x0 + side], int(rng.integers(4)))
    # Box-resize to half a power of two (the mirrored tile doubles it) so that the pyramid
    # goes down to a few texels.
    half = 128 if side >= 96 else 64
    crop = cv2.resize(np.ascontiguousarray(crop), (half, half), interpolation=cv2.INTER_AREA)
    mean = crop.mean(axis=(0, 1), keepdims=True)
    tint = rng.uniform(0.6, 1.15, 3).astype(np.float32) * np.float32(rng.uniform(0.5, 1.1))
    crop = (mean + np.float32(contrast) * (crop - mean)) * tint
    return pyramid(mirror_tile(np.clip(crop, 0.0, 1.0)))


# --- weak procedural textures -----------------------------------------------------------------


def _noise(rng: np.random.Generator, beta: float, size: int = TILE) -> np.ndarray:
    """A periodic 1/f^beta noise field (S, S) scaled to [-1, 1]."""
    spectrum = np.fft.rfft2(rng.standard_normal((size, size)))
    fy, fx = np.fft.fftfreq(size)[:, None], np.fft.rfftfreq(size)[None, :]
    radius = np.hypot(fx, fy)
    radius[0, 0] = 1.0
    gain = radius**-beta
    gain[0, 0] = 0.0
    field = np.fft.irfft2(spectrum * gain, s=(size, size))
    return (field / max(np.abs(field).max(), 1e-9)).astype(np.float32)


def procedural_texture(rng: np.random.Generator, kind: str, *, contrast: float) -> Texture:
    """Low-contrast periodic texture: wood grain, plaster, stripes or tiles; `contrast` is the
    relative amplitude of its pattern (0.02-0.3 typical)."""
    size = TILE
    y, x = np.mgrid[0:size, 0:size].astype(np.float32) / np.float32(size)
    if kind == "wood":
        rings = int(rng.integers(3, 12))
        warp = _noise(rng, 1.8) * np.float32(rng.uniform(0.3, 1.2))
        pattern = np.sin(2 * np.pi * (rings * y + warp)) + 0.3 * _noise(rng, 0.9)
    elif kind == "plaster":
        pattern = _noise(rng, rng.uniform(1.0, 1.6)) + 0.5 * _noise(rng, 0.5)
    elif kind == "stripes":
        period = int(rng.choice([2, 4, 8, 16]))
        pattern = np.tanh(rng.uniform(1, 5) * np.sin(2 * np.pi * period * x)) \
            + 0.2 * _noise(rng, 1.2)
    elif kind == "tiles":
        count = int(rng.choice([2, 4, 8]))
        grout = (np.minimum((x * count) % 1.0, (y * count) % 1.0) < 0.06).astype(np.float32)
        pattern = 0.2 * _noise(rng, 1.3) - 1.5 * grout
    else:
        raise ValueError(f"unknown procedural texture {kind!r}; known: {PROCEDURAL_KINDS}")
    pattern = pattern / max(float(np.abs(pattern).max()), 1e-6)
    colour = rng.uniform(0.15, 0.95, 3).astype(np.float32)
    albedo = colour * (1.0 + np.float32(contrast) * pattern[..., None])
    return pyramid(np.clip(albedo, 0.0, 1.0).astype(np.float32))


def random_texture(rng: np.random.Generator, photos, *, weak: float = 0.4) -> Texture:
    """A photograph (strong or weakened) or a procedural texture; `weak` is the chance of a
    low-contrast one (contrast 3-30 %)."""
    if rng.random() < weak:
        contrast = float(np.exp(rng.uniform(np.log(0.03), np.log(0.3))))
        if rng.random() < 0.5:
            return procedural_texture(rng, str(rng.choice(PROCEDURAL_KINDS)), contrast=contrast)
        return photo_texture(rng, photos, contrast=contrast)
    return photo_texture(rng, photos, contrast=float(rng.uniform(0.5, 1.0)))


# --- sampling ---------------------------------------------------------------------------------


def sample(texture: Texture, s: np.ndarray, t: np.ndarray, texel: float) -> np.ndarray:
    """Trilinear (mip-mapped), wrapping lookup at surface coordinates (s, t) in metres.

    Args:
      texture: the Texture; `texel` metres per texel of its level 0.
      s, t: (H, W) float32 surface coordinates of neighbouring pixels (the footprint comes from
        their finite differences, so they must be an image, not a scattered set).

    Returns:
      (H, W, 3) float32 albedo; garbage where s, t are not finite (mask those).
    """
    scale = np.float32(1.0 / texel)
    size = texture.levels[0].shape[0]
    with np.errstate(invalid="ignore", over="ignore"):
        u = np.nan_to_num(s * scale, nan=0.0, posinf=0.0, neginf=0.0)
        v = np.nan_to_num(t * scale, nan=0.0, posinf=0.0, neginf=0.0)
        # Texels per pixel (a pixel's footprint): per axis the smaller of the one-sided
        # differences, so a pixel on a surface's silhouette does not take its neighbour's jump.
        footprint = np.maximum(_step(u, 0), _step(u, 1))
        footprint = np.maximum(footprint, np.maximum(_step(v, 0), _step(v, 1)))
        # Periodic: reduce in float64 so far texels keep their fraction.
        u = np.mod(u.astype(np.float64), size).astype(np.float32)
        v = np.mod(v.astype(np.float64), size).astype(np.float32)
    top = len(texture.levels) - 1
    level = np.clip(np.log2(np.maximum(footprint, 1e-6)), 0.0, float(top)).astype(np.float32)
    out = np.zeros(u.shape + (3,), np.float32)
    low, high = int(np.floor(level.min())), int(np.ceil(level.max()))
    for k in range(low, high + 1):
        weight = np.clip(1.0 - np.abs(level - np.float32(k)), 0.0, 1.0)
        if not weight.any():
            continue
        factor = np.float32(0.5**k)
        # Level k's texel centres sit between level 0's: shift by half a texel.
        sampled = cv2.remap(texture.levels[k], (u + 0.5) * factor - 0.5,
                            (v + 0.5) * factor - 0.5, interpolation=cv2.INTER_LINEAR,
                            borderMode=cv2.BORDER_WRAP)
        out += sampled * weight[..., None]
    return out


def _step(field: np.ndarray, axis: int) -> np.ndarray:
    """min(|forward difference|, |backward difference|) along `axis`, same shape."""
    if field.shape[axis] < 2:
        return np.zeros_like(field)
    diff = np.abs(np.diff(field, axis=axis))
    pad = [(0, 0), (0, 0)]
    pad[axis] = (1, 0)
    backward = np.pad(diff, pad, mode="edge")
    pad[axis] = (0, 1)
    forward = np.pad(diff, pad, mode="edge")
    return np.minimum(backward, forward)
