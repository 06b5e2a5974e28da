"""The rich synthetic world: floors and roads to the horizon, walls, tables, stairs, objects on
them, photographed and weak textures, shading with a highlight, and two unequal cameras.

What real scenes are made of and the classic world (drjax.data.synthetic) lacks: large surfaces
near the camera slanted away from it up to grazing angles. A scene is "outdoor" (a ground plane
from under the camera to a far backdrop, facades along it, objects standing on it) or "indoor"
(a floor, a back wall, side walls, a table with things on it, a flight of steps). The camera
stands `camera_height` above the ground, pitched down by `pitch`, with the classic world's
conventions: x right, y down, z forward, the right camera `baseline` metres along +x, depth Z
along z, so the left ground truth d = f b / Z - doffs is exact (rays (u, v, 1) hit planes and
spheres analytically, a z-buffer resolves occlusion).

Disparity range: the scene is built at an arbitrary scale, its nearest left-view point measured,
and the whole world (positions, sizes, texel size) scaled about the left camera so that it comes
to a random disparity between 20 % and 100 % of `config.rich_max_disparity`. Scaling about the
left camera leaves the left image unchanged and multiplies its depth, so the left view is cast
once; the backdrop's disparity falls wherever the scale puts it (about 0.5-40 px).

Rendering is deferred: one geometry pass per camera records, per pixel, the nearest surface's
depth, label, texel coordinates and normal; shading then samples each surface's mip-mapped
texture once over the pixels it owns (drjax.data.textures).
"""

from __future__ import annotations

import dataclasses

import cv2
import numpy as np

from drjax.data import textures
from drjax.data.primitives import (
    _TEXTURE_KINDS,
    _box_faces,
    _intersect_rectangle,
    _intersect_sphere,
    _Rectangle,
    _rotation,
    make_texture,
    sphere_pixel_box,
)

BIG = 1e5  # half-size of an unbounded plane, metres (before scaling)


@dataclasses.dataclass(frozen=True)
class Item:
    """One surface: a plane/rectangle (two-sided), a box (culled faces) or a sphere."""

    kind: str  # "plane", "box" or "sphere"
    centre: np.ndarray
    radius: float  # bounding-sphere radius, m (BIG: intersect every pixel)
    texture: tuple  # (seed, weak): made only if the item is seen (`make_item_texture`)
    texel: float  # metres per texel of the texture's level 0
    faces: tuple = ()
    rotation: np.ndarray | None = None  # sphere texture frame
    specular: float = 0.0  # highlight strength (of full scale)
    shininess: float = 20.0


@dataclasses.dataclass(frozen=True)
class World:
    """A built scene; lengths in metres. `light` is the direction light travels (unit)."""

    layout: str  # "outdoor" or "indoor"
    items: tuple[Item, ...]
    light: np.ndarray
    ambient: float
    camera_height: float
    pitch: float  # radians, camera pitched down
    ground: int = 0  # index of the ground plane in `items`

    def scaled(self, factor: float) -> World:
        """The same world `factor` times larger about the left camera (the origin)."""
        k = float(factor)

        def face(f):
            return _Rectangle(f.centre * k, f.axis1, f.axis2, f.half1 * k, f.half2 * k)

        items = tuple(dataclasses.replace(
            item, centre=item.centre * k, radius=item.radius * k, texel=item.texel * k,
            faces=tuple(face(f) for f in item.faces)) for item in self.items)
        return dataclasses.replace(self, items=items, camera_height=self.camera_height * k)


def camera_frame(pitch: float):
    """(right, down, forward): the ground frame's axes in camera coordinates, for a camera
    pitched down by `pitch` radians (down = world gravity, forward = horizontal ahead)."""
    c, s = np.cos(pitch), np.sin(pitch)
    return np.array([1.0, 0, 0]), np.array([0.0, c, s]), np.array([0.0, -s, c])


def ground_depth(dx, dy, camera_height: float, pitch: float):
    """Depth Z (m) where rays (dx, dy, 1) meet the ground; inf above the horizon."""
    denom = np.asarray(dy) * np.cos(pitch) + np.sin(pitch)
    with np.errstate(divide="ignore"):
        return np.where(denom > 0, camera_height / denom, np.inf)


# --- building a world -------------------------------------------------------------------------


class _Builder:
    def __init__(self, rng, config, photos, height, pitch, yaw):
        self.rng, self.config, self.photos = rng, config, photos
        self.height, self.items = height, []
        self.right, self.down, self.fwd = camera_frame(pitch)
        # The layout's own horizontal axes: yawed about the vertical.
        cy, sy = np.cos(yaw), np.sin(yaw)
        self.across = cy * self.right + sy * self.fwd
        self.along = -sy * self.right + cy * self.fwd
        self.up = -self.down

    def point(self, x, up, w):
        """Camera coordinates of the point x metres right, `up` above the ground, w ahead."""
        return x * self.right + (self.height - up) * self.down + w * self.fwd

    def texture(self, weak):
        return (int(self.rng.integers(2**62)), float(weak))

    def texel(self, distance, lo=0.7, hi=3.0):
        return max(distance, 0.3) / self.config.focal * self.rng.uniform(lo, hi)

    def shine(self):
        rng = self.rng
        specular = rng.uniform(0.0, 0.15) if rng.random() < 0.6 else 0.0
        return dict(specular=specular, shininess=float(rng.uniform(8, 60)))

    def plane(self, centre, axis1, axis2, half1, half2, *, weak, distance):
        face = _Rectangle(np.asarray(centre, float), axis1, axis2, half1, half2)
        radius = BIG if max(half1, half2) >= BIG / 10 else float(np.hypot(half1, half2))
        self.items.append(Item("plane", face.centre, radius, self.texture(weak),
                               self.texel(distance), (face,), **self.shine()))

    def box(self, x, base, w, halves, yaw, *, weak=0.3):
        """A box resting at height `base` (its bottom), yawed about the vertical."""
        c, s = np.cos(yaw), np.sin(yaw)
        a1 = c * self.across + s * self.along
        a2 = self.up
        rotation = np.stack([a1, a2, np.cross(a1, a2)], axis=1)
        centre = self.point(x, base + halves[1], w)
        self.items.append(Item("box", centre, float(np.linalg.norm(halves)), self.texture(weak),
                               self.texel(w), _box_faces(centre, rotation, halves),
                               **self.shine()))

    def sphere(self, x, base, w, radius):
        centre = self.point(x, base + radius, w)
        self.items.append(Item("sphere", centre, radius, self.texture(0.3), self.texel(w),
                               rotation=_rotation(self.rng, np.pi), **self.shine()))

    def standing(self, count, w_range, x_spread, base=0.0, size=(0.2, 1.5), region=None):
        """`count` boxes, spheres and upright panels standing at height `base`."""
        rng = self.rng
        for _ in range(count):
            w = float(np.exp(rng.uniform(*np.log(w_range))))
            if region is None:
                x = rng.uniform(-1, 1) * (x_spread + 0.3 * w)
            else:
                x = rng.uniform(region[0], region[1])
                w = rng.uniform(region[2], region[3])
            extent = rng.uniform(*size)
            kind = rng.choice(["box", "sphere", "panel"], p=[0.55, 0.2, 0.25])
            if kind == "box":
                halves = 0.5 * extent * rng.uniform(0.3, 1.0, 3)
                self.box(x, base, w, halves, rng.uniform(-np.pi, np.pi))
            elif kind == "sphere":
                self.sphere(x, base, w, 0.5 * extent * rng.uniform(0.4, 1.0))
            else:
                yaw = rng.uniform(-1.2, 1.2)
                axis = np.cos(yaw) * self.across + np.sin(yaw) * self.along
                half1, half2 = 0.5 * extent * rng.uniform(0.3, 1.0, 2)
                self.plane(self.point(x, base + half2, w), axis, self.up, half1, half2,
                           weak=0.4, distance=w)


def _outdoor(b: _Builder, rng, sky: bool):
    # The ground first: items[0] is the ground plane.
    b.plane(b.point(0, 0, 0), b.across, b.along, BIG, BIG, weak=0.4, distance=b.height * 4)
    back = float(np.exp(rng.uniform(np.log(40.0), np.log(600.0))))
    top = rng.uniform(4.0, 40.0) if sky else BIG
    b.plane(b.point(0, 0, back) + b.up * 0.5 * top, b.right, b.up, BIG, 0.5 * top,
            weak=0.3, distance=back)
    for side in (-1, 1):  # facades along the road, seen at grazing angles
        if rng.random() < 0.5:
            offset = side * rng.uniform(2.5, 10.0)
            tall = rng.uniform(3.0, 25.0)
            b.plane(b.point(0, 0, 0) + offset * b.across + b.up * 0.5 * tall, b.along, b.up,
                    BIG, 0.5 * tall, weak=0.5, distance=abs(offset) * 3)
    b.standing(int(rng.integers(2, 10)), (3.0, 60.0), 3.0, size=(0.3, 3.0))


def _indoor(b: _Builder, rng):
    b.plane(b.point(0, 0, 0), b.across, b.along, BIG, BIG, weak=0.5, distance=b.height * 3)
    back = rng.uniform(3.0, 15.0)
    b.plane(b.point(0, 0, back), b.across, b.up, BIG, BIG, weak=0.6, distance=back)
    for side in (-1, 1):
        if rng.random() < 0.5:
            offset = side * rng.uniform(1.0, 4.0)
            b.plane(b.point(0, 0, 0) + offset * b.across, b.along, b.up, BIG, BIG,
                    weak=0.6, distance=abs(offset) * 3)
    if rng.random() < 0.6:  # a table, things on it
        top_h = rng.uniform(0.45, 0.95)
        half_x, half_w = rng.uniform(0.4, 1.2), rng.uniform(0.3, 0.8)
        x, w = rng.uniform(-0.8, 0.8), rng.uniform(1.2, max(1.5, 0.7 * back))
        thick = 0.03
        b.box(x, top_h - 2 * thick, w, np.array([half_x, thick, half_w]), 0.0, weak=0.5)
        leg = np.array([0.03, 0.5 * (top_h - 2 * thick), 0.03])
        for sx in (-1, 1):
            for sw in (-1, 1):
                b.box(x + sx * (half_x - 0.05), 0.0, w + sw * (half_w - 0.05), leg, 0.0)
        b.standing(int(rng.integers(0, 5)), (1.0, 2.0), 0.0, base=top_h, size=(0.08, 0.4),
                   region=(x - 0.8 * half_x, x + 0.8 * half_x, w - 0.6 * half_w,
                           w + 0.6 * half_w))
    if rng.random() < 0.35:  # a flight of steps going up and away
        rise, run = rng.uniform(0.12, 0.2), rng.uniform(0.25, 0.4)
        width, w0, x = rng.uniform(0.8, 3.0), rng.uniform(1.5, 6.0), rng.uniform(-1.5, 1.5)
        weak = rng.random() < 0.5
        for i in range(int(rng.integers(3, 9))):
            halves = np.array([0.5 * width, 0.5 * rise * (i + 1), 0.5 * run])
            b.box(x, 0.0, w0 + (i + 0.5) * run, halves, 0.0, weak=0.8 if weak else 0.2)
    b.standing(int(rng.integers(1, 7)), (1.2, max(1.5, back)), 1.0, size=(0.1, 1.0))


def build_world(rng: np.random.Generator, config, photos) -> World:
    """A random rich world at its built scale (see the module docstring for the rescale)."""
    layout = "outdoor" if rng.random() < 0.45 else "indoor"
    if layout == "outdoor":
        height, pitch = rng.uniform(1.0, 2.2), np.deg2rad(rng.uniform(0.0, 12.0))
    else:
        height, pitch = rng.uniform(0.6, 1.8), np.deg2rad(rng.uniform(3.0, 40.0))
    b = _Builder(rng, config, photos, height, pitch, rng.uniform(-0.6, 0.6))
    if layout == "outdoor":
        _outdoor(b, rng, bool(config.sky))
    else:
        _indoor(b, rng)
    light = b.down * rng.uniform(0.3, 1.5) + b.right * rng.normal() + b.fwd * rng.uniform(-0.3, 1)
    light /= np.linalg.norm(light)
    return World(layout, tuple(b.items), light, float(rng.uniform(0.25, 0.6)), height, pitch)


def make_item_texture(spec, photos) -> textures.Texture:
    """The texture of an item's (seed, weak) spec: a classic procedural one (15 %), else a
    photograph or weak texture (drjax.data.textures.random_texture)."""
    seed, weak = spec
    rng = np.random.default_rng(seed)
    if rng.random() < 0.15:
        return textures.pyramid(make_texture(rng, str(rng.choice(_TEXTURE_KINDS))))
    return textures.random_texture(rng, photos, weak=weak)


# --- rendering --------------------------------------------------------------------------------


@dataclasses.dataclass
class GBuffer:
    """Per pixel of one camera: depth (H, W) m (inf: nothing), label (H, W) int16 (-1:
    nothing), texel coordinates u, v (H, W) and the unit normal (H, W, 3) facing the left
    camera."""

    depth: np.ndarray
    label: np.ndarray
    u: np.ndarray
    v: np.ndarray
    normal: np.ndarray


def _rays(config, cx, cy):
    us = ((np.arange(config.width) - cx) / config.focal).astype(np.float32)
    vs = ((np.arange(config.height) - cy) / config.focal).astype(np.float32)
    return np.meshgrid(us, vs)


def _pixel_box(item: Item, origin_x, cx, cy, config):
    """(v0, v1, u0, u1) holding the item's bounding sphere; the whole image when it is
    unbounded or reaches the camera plane; None when it projects outside the image."""
    full = (0, config.height, 0, config.width)
    if item.radius >= BIG / 10 or item.centre[2] - item.radius <= 0.05:
        return full if item.radius >= BIG / 10 or item.centre[2] + item.radius > 0.05 else None
    return sphere_pixel_box(item.centre, item.radius, origin_x, cx, cy, config)


def geometry_pass(world: World, origin, cx, cy, config) -> GBuffer:
    """Casts one camera's rays through every item, nearest hit wins."""
    dx_full, dy_full = _rays(config, cx, cy)
    shape = dx_full.shape
    g = GBuffer(np.full(shape, np.inf, np.float32), np.full(shape, -1, np.int16),
                np.zeros(shape, np.float32), np.zeros(shape, np.float32),
                np.zeros(shape + (3,), np.float32))
    left = np.zeros(3)
    for index, item in enumerate(world.items):
        box = _pixel_box(item, origin[0], cx, cy, config)
        if box is None:
            continue
        v0, v1, u0, u1 = box
        dx, dy = dx_full[v0:v1, u0:u1], dy_full[v0:v1, u0:u1]
        zview = g.depth[v0:v1, u0:u1]
        hits = []
        if item.kind == "sphere":
            z, s, t, normal = _intersect_sphere(item, origin, dx, dy)
            hits.append((z, s, t, normal))
        else:
            for face in item.faces:
                if item.kind == "box" and face.normal @ (origin - face.centre) <= 0:
                    continue  # back face, per camera
                z, s, t = _intersect_rectangle(face, origin, dx, dy)
                normal = face.normal if item.kind == "box" else (
                    face.normal if face.normal @ (left - face.centre) > 0 else -face.normal)
                hits.append((z, s, t, normal.astype(np.float32)))
        for z, s, t, normal in hits:
            front = z < zview
            if not front.any():
                continue
            scale = np.float32(1.0 / item.texel)
            np.copyto(zview, z, where=front)
            np.copyto(g.label[v0:v1, u0:u1], np.int16(index), where=front)
            np.copyto(g.u[v0:v1, u0:u1], s * scale, where=front)
            np.copyto(g.v[v0:v1, u0:u1], t * scale, where=front)
            np.copyto(g.normal[v0:v1, u0:u1], np.broadcast_to(normal, front.shape + (3,)),
                      where=front[..., None])
    return g


def shade(world: World, g: GBuffer, origin, cx, cy, config, photos, cache: dict) -> np.ndarray:
    """(H, W, 3) float32 linear image: albedo x (ambient + Lambert) + Blinn-Phong highlight;
    a smooth sky gradient (the same in both views) where nothing is hit. `cache` keeps the
    textures made (item index -> Texture) for the other view."""
    dx, dy = _rays(config, cx, cy)
    rows = np.linspace(0.0, 1.0, config.height, dtype=np.float32)[:, None, None]
    image = ((1.0 - rows) * np.float32([0.45, 0.6, 0.9]) + rows * np.float32([0.8, 0.85, 0.9]))
    image = np.ascontiguousarray(np.broadcast_to(image, g.normal.shape), dtype=np.float32)
    to_light = (-world.light).astype(np.float32)
    ambient = np.float32(world.ambient)
    for index, item in enumerate(world.items):
        mask = g.label == index
        if not mask.any():
            continue
        rows_hit, cols_hit = np.nonzero(mask.any(axis=1))[0], np.nonzero(mask.any(axis=0))[0]
        v0, v1, u0, u1 = rows_hit[0], rows_hit[-1] + 1, cols_hit[0], cols_hit[-1] + 1
        m = mask[v0:v1, u0:u1]
        if index not in cache:
            cache[index] = make_item_texture(item.texture, photos)
        albedo = textures.sample(cache[index], g.u[v0:v1, u0:u1], g.v[v0:v1, u0:u1], 1.0)
        normal = g.normal[v0:v1, u0:u1]
        diffuse = np.clip(normal @ to_light, 0.0, None)
        colour = albedo * (ambient + (1.0 - ambient) * diffuse)[..., None]
        if item.specular > 0:
            view = -np.stack([dx[v0:v1, u0:u1], dy[v0:v1, u0:u1],
                              np.ones_like(dx[v0:v1, u0:u1])], -1)
            half = view / np.linalg.norm(view, axis=-1, keepdims=True) + to_light
            half /= np.maximum(np.linalg.norm(half, axis=-1, keepdims=True), 1e-6)
            highlight = np.clip((normal * half).sum(-1), 0.0, 1.0) ** np.float32(item.shininess)
            colour = colour + np.float32(item.specular) * highlight[..., None]
        np.copyto(image[v0:v1, u0:u1], colour, where=m[..., None])
    return image


def _camera_response(rng, image, mismatch: float, base_noise: float, exposure: float):
    """One camera: exposure x per-channel gain (colour balance), blur, then sensor noise.
    Every draw happens whatever `mismatch` is, so the geometry never depends on it."""
    gain = np.float32(1.0 + mismatch * rng.uniform(-0.12, 0.12))
    balance = (1.0 + mismatch * rng.uniform(-0.06, 0.06, 3)).astype(np.float32)
    sigma = float(mismatch * rng.uniform(0.0, 1.0))
    noise_std = base_noise * (1.0 + mismatch * rng.uniform(-0.5, 1.0))
    out = image * (np.float32(exposure) * gain * balance)
    if sigma > 0.15:
        out = cv2.GaussianBlur(out, (0, 0), sigma, borderType=cv2.BORDER_REFLECT)
    noise = rng.standard_normal(out.shape, dtype=np.float32)
    return out + np.float32(noise_std / 255.0) * noise


@dataclasses.dataclass(frozen=True)
class RichRender:
    """left/right float32 (H, W, 3) in about [0, 1]; depth_left/right float32 (H, W) m (inf
    where nothing is hit); label_left (H, W) int16, the index in world.items (-1: sky)."""

    left: np.ndarray
    right: np.ndarray
    depth_left: np.ndarray
    depth_right: np.ndarray
    label_left: np.ndarray
    world: World


def render_world(rng: np.random.Generator, config) -> RichRender:
    """Builds, scales and renders one rich scene from `rng` (see the module docstring)."""
    photos = textures.photographs(config.texture_dir)
    world = build_world(rng, config, photos)
    target = config.rich_max_disparity * rng.uniform(0.2, 1.0)
    exposure = rng.uniform(0.7, 1.3)
    cx, cy = (config.width - 1) / 2.0, (config.height - 1) / 2.0
    g_left = geometry_pass(world, np.zeros(3), cx, cy, config)
    nearest = float(g_left.depth.min())
    fb = config.focal * config.baseline
    factor = (fb / nearest - config.doffs) / target if np.isfinite(nearest) else 1.0
    world = world.scaled(factor)
    g_left.depth *= np.float32(factor)  # texel coordinates and normals do not change
    cache = {}
    left = shade(world, g_left, np.zeros(3), cx, cy, config, photos, cache)
    origin_right = np.array([config.baseline, 0.0, 0.0])
    g_right = geometry_pass(world, origin_right, cx + config.doffs, cy, config)
    right = shade(world, g_right, origin_right, cx + config.doffs, cy, config, photos, cache)
    mismatch = float(config.camera_mismatch)
    left = _camera_response(rng, left, mismatch, config.noise_std, exposure)
    right = _camera_response(rng, right, mismatch, config.noise_std, exposure)
    return RichRender(left, right, g_left.depth, g_right.depth, g_left.label, world)
