"""Primitives shared by the synthetic worlds (drjax.data.synthetic's classic world and
drjax.data.world_surfaces' rich one): periodic procedural textures, rectangles, boxes and
spheres intersected analytically with rays (dx, dy, 1) from a camera centre.

They lived in drjax.data.synthetic, which still exports them under the same names."""

from __future__ import annotations

import dataclasses

import numpy as np

TEXTURE_SIZE = 128
_TEXTURE_KINDS = ("noise", "blobs", "stripes", "checker", "flat")


def _periodic_noise(rng: np.random.Generator, count: int, beta: float) -> np.ndarray:
    """`count` periodic 1/f^beta noise fields (count, S, S), each scaled to [0, 1]."""
    size = TEXTURE_SIZE
    spectrum = np.fft.rfft2(rng.standard_normal((count, size, size)))
    fy = np.fft.fftfreq(size)[:, None]
    fx = np.fft.rfftfreq(size)[None, :]
    radius = np.hypot(fx, fy)
    radius[0, 0] = 1.0
    gain = radius**-beta
    gain[0, 0] = 0.0
    fields = np.fft.irfft2(spectrum * gain, s=(size, size))
    lo = fields.min(axis=(1, 2), keepdims=True)
    hi = fields.max(axis=(1, 2), keepdims=True)
    return (fields - lo) / np.maximum(hi - lo, 1e-9)


def _random_colour(rng: np.random.Generator) -> np.ndarray:
    return rng.uniform(0.05, 1.0, 3) * rng.uniform(0.4, 1.0)


def make_texture(rng: np.random.Generator, kind: str) -> np.ndarray:
    """A periodic albedo texture (S, S, 3) float32 in [0, 1] of the given kind."""
    size = TEXTURE_SIZE
    c0, c1 = _random_colour(rng), _random_colour(rng)
    noise, detail = _periodic_noise(rng, 2, rng.uniform(0.6, 1.6))
    y, x = np.ogrid[0:size, 0:size]
    if kind == "noise":
        mix = noise
    elif kind == "blobs":
        mix = (noise > rng.uniform(0.35, 0.65)).astype(np.float64)
    elif kind == "stripes":
        kx, ky = rng.integers(-12, 13, 2)
        kx = kx if (kx, ky) != (0, 0) else 4
        wave = np.sin(2 * np.pi * (kx * x + ky * y) / size)
        mix = 0.5 + 0.5 * np.tanh(rng.uniform(1.0, 6.0) * wave)
    elif kind == "checker":
        period = int(rng.choice([4, 8, 16, 32]))
        mix = ((x // period + y // period) % 2).astype(np.float64)
    elif kind == "flat":
        # Low texture on purpose: +-1-3 % variation, where matching is hard.
        mix = 0.5 + rng.uniform(0.01, 0.03) * (noise - 0.5)
        c1 = c0
    else:
        raise ValueError(f"unknown texture kind {kind!r}; known: {_TEXTURE_KINDS}")
    albedo = c0 + (c1 - c0) * mix[..., None]
    if kind != "flat":
        albedo = albedo * (0.8 + 0.4 * detail[..., None])
    return np.clip(albedo, 0.0, 1.0).astype(np.float32)


@dataclasses.dataclass(frozen=True)
class _Rectangle:
    centre: np.ndarray
    axis1: np.ndarray
    axis2: np.ndarray
    half1: float
    half2: float
    normal: np.ndarray = dataclasses.field(init=False)

    def __post_init__(self):
        object.__setattr__(self, "normal", np.cross(self.axis1, self.axis2))


def _rotation(rng: np.random.Generator, max_tilt: float) -> np.ndarray:
    """A random rotation: yaw in [-pi, pi], pitch and roll within +-max_tilt radians."""
    yaw = rng.uniform(-np.pi, np.pi)
    pitch, roll = rng.uniform(-max_tilt, max_tilt, 2)
    cy, sy, cp, sp, cr, sr = (
        np.cos(yaw),
        np.sin(yaw),
        np.cos(pitch),
        np.sin(pitch),
        np.cos(roll),
        np.sin(roll),
    )
    rot_y = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    rot_x = np.array([[1, 0, 0], [0, cp, -sp], [0, sp, cp]])
    rot_z = np.array([[cr, -sr, 0], [sr, cr, 0], [0, 0, 1]])
    return rot_y @ rot_x @ rot_z


def _box_faces(centre, rotation, halves) -> tuple[_Rectangle, ...]:
    """The six faces of a box, each with axis1 x axis2 = its outward normal."""
    faces = []
    for k, (i, j) in enumerate(((1, 2), (2, 0), (0, 1))):  # e_i x e_j = e_k
        for sign in (1.0, -1.0):
            first, second = (i, j) if sign > 0 else (j, i)
            faces.append(
                _Rectangle(
                    centre + sign * halves[k] * rotation[:, k],
                    rotation[:, first],
                    rotation[:, second],
                    halves[first],
                    halves[second],
                )
            )
    return tuple(faces)


def _intersect_rectangle(face: _Rectangle, origin, dx, dy):
    """Depth (inf on a miss) and surface coordinates of rays (dx, dy, 1) from `origin`.

    Scalars are Python floats so that float32 ray arrays stay float32 (NumPy 2 promotion)."""
    nx, ny, nz = face.normal.tolist()
    ox, oy, oz = (face.centre - origin).tolist()
    a1x, a1y, a1z = face.axis1.tolist()
    a2x, a2y, a2z = face.axis2.tolist()
    denom = nx * dx + ny * dy + nz
    # Rays parallel to the face give t = inf and inf - inf = NaN below; `hit` is False there.
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (nx * ox + ny * oy + nz * oz) / denom
        rel_x, rel_y, rel_z = t * dx - ox, t * dy - oy, t - oz
        s1 = rel_x * a1x + rel_y * a1y + rel_z * a1z
        s2 = rel_x * a2x + rel_y * a2y + rel_z * a2z
    hit = (t > 0) & (np.abs(s1) <= face.half1) & (np.abs(s2) <= face.half2)
    return np.where(hit, t, np.float32(np.inf)), s1, s2


def _intersect_sphere(obj, origin, dx, dy):
    """Depth (inf on a miss), texture coordinates (m) and unit normals of rays (dx, dy, 1) from
    `origin` on the sphere `obj` (anything with centre, radius and a texture-frame rotation)."""
    ocx, ocy, ocz = (origin - obj.centre).tolist()
    radius = float(obj.radius)
    a = dx * dx + dy * dy + 1.0
    b = 2.0 * (dx * ocx + dy * ocy + ocz)
    c = ocx * ocx + ocy * ocy + ocz * ocz - radius**2
    disc = b * b - 4.0 * a * c
    t = (-b - np.sqrt(np.maximum(disc, 0.0))) / (2.0 * a)
    hit = (disc >= 0) & (t > 0)
    depth = np.where(hit, t, np.float32(np.inf))
    # Unit normal = (hit point - centre) / radius.
    normal = np.stack([(t * dx + ocx), (t * dy + ocy), (t + ocz)], -1) / radius
    local = normal @ obj.rotation.astype(np.float32)  # the texture frame
    lon = np.arctan2(local[..., 0], -local[..., 2])
    lat = np.arcsin(np.clip(local[..., 1], -1.0, 1.0))
    return depth, lon * radius, lat * radius, normal


def sphere_pixel_box(centre, radius: float, origin_x: float, cx: float, cy: float, config):
    """The image rectangle (v0, v1, u0, u1), in pixels, that holds a sphere of `radius` metres at
    `centre` (camera frame of the camera at x = `origin_x`, metres) wholly in front of it; None
    when it projects outside the image. `config` gives focal (px), height and width (px)."""
    xs = centre[0] - origin_x + np.array([-1, 1]) * radius
    ys = centre[1] + np.array([-1, 1]) * radius
    zs = np.array([centre[2] - radius, centre[2] + radius])
    us = config.focal * xs[:, None] / zs[None, :] + cx
    vs = config.focal * ys[:, None] / zs[None, :] + cy
    u0, u1 = max(int(np.floor(us.min())), 0), min(int(np.ceil(us.max())) + 1, config.width)
    v0, v1 = max(int(np.floor(vs.min())), 0), min(int(np.ceil(vs.max())) + 1, config.height)
    return None if u0 >= u1 or v0 >= v1 else (v0, v1, u0, u1)
