"""A procedural stereo world with exact ground truth: the embedded default data set.

Each scene is a rectified pinhole pair looking at a far textured background plane (60-150 m)
and a random number of textured objects (rectangles, fronto-parallel or slanted, boxes and
spheres) at 4-80 m. Both views are ray-cast in vectorised numpy with a z-buffer, so occlusions
are correct and the left-view disparity d = f b / Z - doffs is exact.

Camera and size. The default camera is KITTI-like (focal 720 px, baseline 0.54 m) and the
focal length is *not* scaled with the image size: a 256x512 image is a central crop of a
KITTI-like sensor, not a downscaled frame. This keeps the far background at 2.6-6.5 px of
disparity (where the quadratic depth error bites) and the nearest objects (4 m) at 97 px,
inside SGBM's 128-pixel search. Pass `focal=720 * width / 1242` to emulate a resized KITTI frame
instead (the far plane then sits at about 1 px).

Textures live on the surfaces (in metres), so both cameras see the same albedo; they are
periodic images (multi-scale 1/f noise, stripes, checkers, blobs and flat low-texture patches)
sampled bilinearly with a texel of 1.5-4 px at the object's distance, so they do not alias.
Lighting is Lambertian (view-independent, hence identical in both views); sensor noise and a
small gain/bias difference of the right camera are added last, and both are configurable.

Worlds. The above is `world="classic"` (the default; every earlier config renders the same
bytes). `world="rich"` renders drjax.data.world_surfaces instead: floors and roads to the
horizon, walls, tables, stairs and objects standing on them, photographed and weak textures,
a highlight, and two unequal cameras; `world="mixed"` draws each scene from one or the other
(`mix_fraction` rich), a mixed scene being byte for byte the classic or rich scene of its seed.
"""

from __future__ import annotations

import dataclasses
from collections.abc import Sequence

import cv2
import numpy as np

from drjax.data.example import StereoExample
from drjax.data.primitives import (  # noqa: F401 - public here since before primitives.py
    _TEXTURE_KINDS,
    TEXTURE_SIZE,
    _box_faces,
    _intersect_rectangle,
    _intersect_sphere,
    _Rectangle,
    _rotation,
    make_texture,
    sphere_pixel_box,
)
from drjax.geometry import Calibration

_TEXTURE_WEIGHTS = (0.35, 0.2, 0.15, 0.1, 0.2)
WORLDS = ("classic", "rich", "mixed")
_MIX_SALT = 0x5EED  # the mixed world's per-scene choice uses its own stream, not the scene's


@dataclasses.dataclass(frozen=True)
class SyntheticConfig:
    """Scene and camera parameters of the synthetic world (lengths in metres, pixels as px).

    Attributes:
      height, width: image size in pixels.
      focal: focal length, px (not scaled with `width`; see the module docstring).
      baseline: metres.
      doffs: principal-point offset of the right camera, px (Middlebury convention).
      background_depth: range of the background plane's depth at the image centre, m.
      background_tilt_deg: largest tilt of the background plane away from fronto-parallel.
      object_depth: range of object-centre depths, m (sampled log-uniformly).
      num_objects: inclusive range of the number of objects.
      object_size: range of an object's size as a fraction of the image width.
      noise_std: sensor noise, grey levels (of 255), independent per camera.
      photometric: largest relative gain difference of the right camera (bias up to half of it,
        in units of full scale); 0 gives photometrically identical cameras.
      sky: cut the background plane at a random horizon (15-40 % of the height from the top);
        above it rays hit nothing: a smooth sky at infinity, with ground truth undefined there
        (valid 0, depth and disparity 0).
      world: "classic" (the scene above), "rich" (drjax.data.world_surfaces) or "mixed".
      mix_fraction: world "mixed": the share of rich scenes.
      texture_dir: rich world: photographs to texture with (default: scikit-image's).
      rich_max_disparity: rich world: the nearest surface's disparity is drawn between 20 % and
        100 % of this, px.
      camera_mismatch: rich world: scale of the two cameras' differences (exposure +-12 %,
        colour balance +-6 %, blur up to 1 px, noise -50 % to +100 % of noise_std); 0 gives
        equal cameras.
    """

    height: int = 256
    width: int = 512
    focal: float = 720.0
    baseline: float = 0.54
    doffs: float = 0.0
    background_depth: tuple[float, float] = (60.0, 150.0)
    background_tilt_deg: float = 8.0
    object_depth: tuple[float, float] = (4.0, 80.0)
    num_objects: tuple[int, int] = (6, 16)
    object_size: tuple[float, float] = (0.06, 0.35)
    noise_std: float = 1.5
    photometric: float = 0.03
    sky: bool = False
    world: str = "classic"
    mix_fraction: float = 0.5
    texture_dir: str | None = None
    rich_max_disparity: float = 184.0
    camera_mismatch: float = 1.0

    def __post_init__(self):
        if self.height < 8 or self.width < 8:
            raise ValueError(f"image size must be at least 8x8, got {self.height}x{self.width}")
        Calibration(self.focal, self.baseline, self.doffs)
        lo, hi = self.object_depth
        if not 0.5 < lo <= hi:
            raise ValueError(f"object_depth must satisfy 0.5 < min <= max, got {self.object_depth}")
        if not 0 < self.background_depth[0] <= self.background_depth[1]:
            raise ValueError(f"background_depth must be positive, got {self.background_depth}")
        if self.noise_std < 0 or self.photometric < 0:
            raise ValueError("noise_std and photometric must be >= 0")
        if self.world not in WORLDS:
            raise ValueError(f"world must be one of {', '.join(WORLDS)}, got {self.world!r}")
        if not 0.0 <= self.mix_fraction <= 1.0:
            raise ValueError(f"mix_fraction must be in [0, 1], got {self.mix_fraction}")
        if not self.rich_max_disparity > 0 or self.camera_mismatch < 0:
            raise ValueError("rich_max_disparity must be > 0 and camera_mismatch >= 0")

    @property
    def calibration(self) -> Calibration:
        return Calibration(self.focal, self.baseline, self.doffs)

    @property
    def max_disparity(self) -> float:
        """An upper bound of the scene's disparity, px (object surfaces can come closer than
        the nearest centre depth, hence the 0.6 factor); the rich world's is its own bound."""
        classic = self.focal * self.baseline / (0.6 * self.object_depth[0]) - self.doffs
        if self.world == "classic":
            return classic
        rich = float(self.rich_max_disparity)
        return rich if self.world == "rich" else max(classic, rich)


@dataclasses.dataclass(frozen=True)
class SyntheticScene:
    """Both rendered views: images uint8 (H, W, 3), depths float32 (H, W) in metres."""

    left: np.ndarray
    right: np.ndarray
    depth_left: np.ndarray
    depth_right: np.ndarray
    calibration: Calibration


# --- textures ---------------------------------------------------------------------------------


def _sample_texture(texture: np.ndarray, s: np.ndarray, t: np.ndarray, texel: float) -> np.ndarray:
    """Bilinear, wrapping lookup at surface coordinates (s, t) in metres -> (..., 3)."""
    # cv2 wraps any coordinate itself, but stores it as a 16-bit integer part: clip, not mod
    # (100x faster); clipped values only occur where the ray misses, which is masked anyway.
    scale = np.float32(1.0 / texel)
    map_x = np.clip(s * scale, -30000.0, 30000.0).astype(np.float32, copy=False)
    map_y = np.clip(t * scale, -30000.0, 30000.0).astype(np.float32, copy=False)
    return cv2.remap(
        texture, map_x, map_y, interpolation=cv2.INTER_LINEAR, borderMode=cv2.BORDER_WRAP
    )


# --- geometry of the primitives ---------------------------------------------------------------


@dataclasses.dataclass(frozen=True)
class _Object:
    kind: str  # "rectangle", "box" or "sphere"
    centre: np.ndarray
    radius: float  # bounding-sphere radius, m
    texture: np.ndarray
    texel: float  # metres per texel
    faces: tuple[_Rectangle, ...] = ()  # rectangle / box faces
    rotation: np.ndarray | None = None  # sphere texture frame


def _random_object(rng, config: SyntheticConfig, kind_texture: str) -> _Object:
    lo, hi = config.object_depth
    depth = float(np.exp(rng.uniform(np.log(lo), np.log(hi))))
    # Metres spanned by the image at this depth; objects may hang over the border.
    span_x = config.width * depth / config.focal
    span_y = config.height * depth / config.focal
    size = min(rng.uniform(*config.object_size) * span_x, 0.5 * depth)
    centre = np.array([rng.uniform(-0.6, 0.6) * span_x, rng.uniform(-0.6, 0.6) * span_y, depth])
    texture = make_texture(rng, kind_texture)
    texel = depth / config.focal * rng.uniform(1.5, 4.0)
    kind = str(rng.choice(["rectangle", "box", "sphere"], p=[0.45, 0.35, 0.2]))
    if kind == "sphere":
        radius = 0.5 * size
        return _Object(kind, centre, radius, texture, texel, rotation=_rotation(rng, np.pi))
    if kind == "box":
        halves = 0.5 * size * rng.uniform(0.3, 1.0, 3)
        faces = _box_faces(centre, _rotation(rng, 0.5), halves)
        return _Object(kind, centre, float(np.linalg.norm(halves)), texture, texel, faces)
    # A rectangle, fronto-parallel or slanted up to 60 degrees, facing the cameras.
    tilted = rng.random() >= 0.4
    rotation = _rotation(rng, 1.05) if tilted else np.eye(3)
    a1, a2 = rotation[:, 0], rotation[:, 1]
    if abs(np.cross(a1, a2)[2]) < 0.5:  # too edge-on to see: keep it fronto-parallel
        a1, a2 = np.array([1.0, 0, 0]), np.array([0, 1.0, 0])
    halves = 0.5 * size * rng.uniform(0.4, 1.0, 2)
    face = _Rectangle(centre, a1, a2, halves[0], halves[1])
    return _Object("rectangle", centre, float(np.linalg.norm(halves)), texture, texel, (face,))


# --- ray casting ------------------------------------------------------------------------------


def _pixel_box(obj: _Object, origin_x: float, cx: float, cy: float, config) -> tuple | None:
    """The image rectangle (v0, v1, u0, u1) that contains the object's bounding sphere."""
    if obj.centre[2] - obj.radius <= 0.05:
        return None
    return sphere_pixel_box(obj.centre, obj.radius, origin_x, cx, cy, config)


def _shade(albedo, normal, light, ambient):
    """Lambertian shading; `normal` (..., 3) or (3,), `light` points towards the light."""
    ambient = float(ambient)
    if np.ndim(normal) == 1:
        diffuse = max(float(np.dot(normal, -light)), 0.0)
        return albedo * np.float32(ambient + (1.0 - ambient) * diffuse)
    diffuse = np.clip(normal @ (-light).astype(np.float32), 0.0, None)
    return albedo * (ambient + (1.0 - ambient) * diffuse)[..., None]


def _render_view(objects, background: _Object, light, ambient, origin, cx, cy, config):
    """Ray-casts one camera: returns (image float32 (H, W, 3) in [0, 1], depth (H, W) m)."""
    height, width, focal = config.height, config.width, config.focal
    # float32 throughout: the ground truth is stored as float32 anyway, and it halves the time.
    us = ((np.arange(width) - cx) / focal).astype(np.float32)
    vs = ((np.arange(height) - cy) / focal).astype(np.float32)
    dx_full, dy_full = np.meshgrid(us, vs)
    # The background plane covers every pixel.
    face = background.faces[0]
    depth, s1, s2 = _intersect_rectangle(face, origin, dx_full, dy_full)
    image = _sample_texture(background.texture, s1, s2, background.texel)
    image = _shade(image, _facing(face.normal, face.centre), light, ambient)
    zbuf = depth.astype(np.float32)
    sky = ~np.isfinite(zbuf)
    if sky.any():
        # At infinity both views see the same thing at the same pixel: a smooth gradient.
        rows = np.linspace(0.0, 1.0, height, dtype=np.float32)[:, None, None]
        gradient = (1.0 - rows) * np.float32([0.45, 0.6, 0.9]) + rows * np.float32([0.8, 0.85, 0.9])
        image = np.where(sky[..., None], np.broadcast_to(gradient, image.shape), image)
    for obj in objects:
        box = _pixel_box(obj, origin[0], cx, cy, config)
        if box is None:
            continue
        v0, v1, u0, u1 = box
        dx, dy = dx_full[v0:v1, u0:u1], dy_full[v0:v1, u0:u1]
        if obj.kind == "sphere":
            z, s, t, normal = _intersect_sphere(obj, origin, dx, dy)
            front = z < zbuf[v0:v1, u0:u1]
            if not front.any():
                continue
            colour = _shade(_sample_texture(obj.texture, s, t, obj.texel), normal, light, ambient)
            _composite(zbuf, image, (v0, v1, u0, u1), z, colour, front)
            continue
        for face in obj.faces:
            # Back-face culling per camera (outward normals); rectangles are two-sided.
            if obj.kind == "box" and face.normal @ (origin - face.centre) <= 0:
                continue
            z, s, t = _intersect_rectangle(face, origin, dx, dy)
            front = z < zbuf[v0:v1, u0:u1]
            if not front.any():
                continue
            normal = face.normal if obj.kind == "box" else _facing(face.normal, face.centre)
            colour = _shade(_sample_texture(obj.texture, s, t, obj.texel), normal, light, ambient)
            _composite(zbuf, image, (v0, v1, u0, u1), z, colour, front)
    return image.astype(np.float32), zbuf.astype(np.float32)


def _facing(normal, point):
    """The normal flipped to face the left camera (at the origin), so both views shade alike."""
    return normal if normal @ (-point) > 0 else -normal


def _composite(zbuf, image, box, depth, colour, front):
    v0, v1, u0, u1 = box
    zview, iview = zbuf[v0:v1, u0:u1], image[v0:v1, u0:u1]
    np.copyto(zview, depth, where=front)
    np.copyto(iview, colour, where=front[..., None])


def _build_scene(rng: np.random.Generator, config: SyntheticConfig):
    bg_depth = rng.uniform(*config.background_depth)
    tilt = np.deg2rad(config.background_tilt_deg)
    rotation = _rotation(rng, tilt) if tilt > 0 else np.eye(3)
    # Only tilt the background: drop the yaw part so it stays nearly fronto-parallel.
    yaw_angle = np.arctan2(rotation[0, 2], rotation[2, 2])
    c, s = np.cos(-yaw_angle), np.sin(-yaw_angle)
    rotation = np.array([[c, 0, s], [0, 1, 0], [-s, 0, c]]) @ rotation
    centre, half2 = np.array([0.0, 0.0, bg_depth]), 1e7
    if config.sky:
        # The plane's top edge projects near image row `horizon` (y points down).
        horizon = rng.uniform(0.15, 0.4) * config.height
        top = bg_depth * (horizon - (config.height - 1) / 2.0) / config.focal
        half2 = 1e6
        centre = centre + rotation[:, 1] * (top + half2)
    face = _Rectangle(centre, rotation[:, 0], rotation[:, 1], 1e7, half2)
    bg_kind = str(rng.choice(["noise", "blobs", "stripes", "checker"], p=[0.5, 0.3, 0.1, 0.1]))
    background = _Object(
        "rectangle",
        face.centre,
        1e7,
        make_texture(rng, bg_kind),
        bg_depth / config.focal * rng.uniform(1.5, 3.0),
        (face,),
    )
    count = int(rng.integers(config.num_objects[0], config.num_objects[1] + 1))
    kinds = rng.choice(_TEXTURE_KINDS, size=count, p=_TEXTURE_WEIGHTS)
    objects = [_random_object(rng, config, str(k)) for k in kinds]
    light = rng.normal(size=3)
    light[2] = abs(light[2]) + 0.5  # light travels into the scene, from the cameras' side
    light /= np.linalg.norm(light)
    ambient = rng.uniform(0.3, 0.6)
    exposure = rng.uniform(0.8, 1.2)
    return background, objects, light, ambient, exposure


def render_scene(
    seed: int | Sequence[int], *, config: SyntheticConfig = SyntheticConfig()
) -> SyntheticScene:
    """Renders one scene, deterministically from `seed` (an int or a sequence of ints).

    Returns:
      A SyntheticScene: left/right uint8 (H, W, 3); depth_left/depth_right float32 (H, W) in
      metres (classic world: every pixel hits the background plane, so depth is finite
      everywhere; the sky, when there is one, has depth inf).
    """
    rng = np.random.default_rng(seed)
    if config.world != "classic" and is_rich(seed, config):
        return _render_rich(rng, config)
    background, objects, light, ambient, exposure = _build_scene(rng, config)
    cx, cy = (config.width - 1) / 2.0, (config.height - 1) / 2.0
    left, depth_left = _render_view(
        objects, background, light, ambient, np.zeros(3), cx, cy, config
    )
    origin_right = np.array([config.baseline, 0.0, 0.0])
    right, depth_right = _render_view(
        objects, background, light, ambient, origin_right, cx + config.doffs, cy, config
    )
    left, right = left * np.float32(exposure), right * np.float32(exposure)
    if config.photometric > 0:
        gain = 1.0 + rng.uniform(-1, 1, 3) * config.photometric
        bias = rng.uniform(-0.5, 0.5) * config.photometric
        right = right * gain.astype(np.float32) + np.float32(bias)
    if config.noise_std > 0:
        sigma = config.noise_std / 255.0
        left = left + np.float32(sigma) * rng.standard_normal(left.shape, dtype=np.float32)
        right = right + np.float32(sigma) * rng.standard_normal(right.shape, dtype=np.float32)
    return SyntheticScene(
        left=_to_uint8(left),
        right=_to_uint8(right),
        depth_left=depth_left,
        depth_right=depth_right,
        calibration=config.calibration,
    )


def is_rich(seed: int | Sequence[int], config: SyntheticConfig) -> bool:
    """Whether scene `seed` of `config`'s world is a rich one (always for "rich", never for
    "classic", a seeded draw of probability mix_fraction for "mixed")."""
    if config.world != "mixed":
        return config.world == "rich"
    salted = [*np.atleast_1d(seed).tolist(), _MIX_SALT]
    return bool(np.random.default_rng(salted).random() < config.mix_fraction)


def _render_rich(rng: np.random.Generator, config: SyntheticConfig) -> SyntheticScene:
    from drjax.data.world_surfaces import render_world

    scene = render_world(rng, config)
    return SyntheticScene(left=_to_uint8(scene.left), right=_to_uint8(scene.right),
                          depth_left=scene.depth_left, depth_right=scene.depth_right,
                          calibration=config.calibration)


def _to_uint8(image: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(image * 255.0), 0, 255).astype(np.uint8)


def synthetic_example(
    seed: int | Sequence[int], *, config: SyntheticConfig = SyntheticConfig(), id: str | None = None
) -> StereoExample:
    """One synthetic StereoExample: disparity_gt = f b / depth - doffs (px); valid everywhere
    except the sky (when `config.sky`), where depth and disparity are 0."""
    scene = render_scene(seed, config=config)
    calib = scene.calibration
    depth = scene.depth_left
    disparity = (calib.focal_baseline / depth.astype(np.float64) - calib.doffs).astype(np.float32)
    valid = (np.isfinite(depth) & (disparity > 0)).astype(np.uint8)
    name = id if id is not None else "synthetic-" + "-".join(map(str, np.atleast_1d(seed)))
    return StereoExample(
        id=name,
        left=scene.left,
        right=scene.right,
        calibration=calib,
        disparity_gt=np.where(valid, disparity, 0).astype(np.float32),
        depth_gt=np.where(valid, depth, 0).astype(np.float32),
        valid=valid,
        max_disparity=float(config.max_disparity),
        source="synthetic",
    )
