"""Domain randomisation: lights, materials, procedural textures and backgrounds.

Every sampler takes a ``numpy.random.Generator``; the same generator state gives the same output.

Convention:
    Lights are placed in the camera frame (OpenCV) around a scene ``target`` with an ``up``
    direction (the table normal for tabletop scenes). ``light_intensity`` is the total
    illuminance reaching the target (pyrender's lux), shared evenly by the image's lights, so
    that several lights do not wash the image out; point and spot lights get
    ``illuminance * distance**2`` candela, so every kind lights the scene alike.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np

from posenet.render.scene import LIGHT_KINDS, Light, SurfaceMaterial

__all__ = [
    "BACKGROUND_KINDS",
    "TEXTURE_BANK_SIZE",
    "TEXTURE_KINDS",
    "BackgroundImages",
    "RandomizationConfig",
    "procedural_background",
    "procedural_texture",
    "random_color",
    "sample_lights",
    "sample_material",
    "texture_bank",
]

TEXTURE_KINDS = ("stripes", "checker", "noise")
BACKGROUND_KINDS = ("gradient", "noise", "shapes")
IMAGE_SUFFIXES = (".png", ".jpg", ".jpeg", ".bmp", ".tif", ".tiff", ".webp")


def _range(value, name: str, low: float = -np.inf, high: float = np.inf) -> tuple[float, float]:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a [min, max] pair of numbers, got {value!r}") from None
    if not (low <= a <= b <= high):
        raise ValueError(f"{name}: expected {low} <= min <= max <= {high}, got [{a}, {b}]")
    return a, b


def _kinds(value, valid: tuple[str, ...], name: str) -> tuple[str, ...]:
    kinds = tuple(str(v) for v in value)
    unknown = [k for k in kinds if k not in valid]
    if unknown or not kinds:
        raise ValueError(f"{name}: expected a non-empty list from {list(valid)}, got {list(kinds)}")
    return kinds


@dataclass
class RandomizationConfig:
    """Ranges of the randomised appearance. Ranges are [min, max] and sampled uniformly.

    Attributes:
        light_count: number of lights per image (integers, inclusive).
        light_kinds: kinds to draw from, uniformly.
        light_intensity: total illuminance at the scene target (see the module's convention).
        light_elevation_deg: angle of the light above the plane orthogonal to ``up``.
        light_distance: distance of point and spot lights to the target, metres.
        light_color_jitter: each RGB channel of a light is drawn in [1 - jitter, 1].
        spot_outer_cone_deg: half angle of spot light cones.
        ambient: ambient light level (grey).
        metallic: metallic factor range of objects.
        roughness: roughness range of objects.
        texture_probability: chance that an object gets a procedural texture.
        texture_kinds: texture patterns to draw from.
        texture_period: size of one texture tile on the surface, metres.
        table_texture_period: the same for the table, which is always textured.
        background_kinds: procedural background kinds to draw from.
        background_dir: a folder of images to use as backgrounds instead, or None.
    """

    light_count: tuple[int, int] = (1, 3)
    light_kinds: tuple[str, ...] = LIGHT_KINDS
    light_intensity: tuple[float, float] = (1.5, 4.0)
    light_elevation_deg: tuple[float, float] = (25.0, 90.0)
    light_distance: tuple[float, float] = (0.8, 2.5)
    light_color_jitter: float = 0.25
    spot_outer_cone_deg: tuple[float, float] = (20.0, 45.0)
    ambient: tuple[float, float] = (0.05, 0.35)
    metallic: tuple[float, float] = (0.0, 0.6)
    roughness: tuple[float, float] = (0.15, 1.0)
    texture_probability: float = 0.5
    texture_kinds: tuple[str, ...] = TEXTURE_KINDS
    texture_period: tuple[float, float] = (0.02, 0.12)
    table_texture_period: tuple[float, float] = (0.15, 0.8)
    background_kinds: tuple[str, ...] = BACKGROUND_KINDS
    background_dir: str | None = None

    def __post_init__(self) -> None:
        lo, hi = _range(self.light_count, "light_count", 0)
        if lo != int(lo) or hi != int(hi):
            raise ValueError(f"light_count: expected integers, got {self.light_count!r}")
        self.light_count = (int(lo), int(hi))
        self.light_kinds = _kinds(self.light_kinds, LIGHT_KINDS, "light_kinds")
        self.light_intensity = _range(self.light_intensity, "light_intensity", 0)
        self.light_elevation_deg = _range(self.light_elevation_deg, "light_elevation_deg", 0, 90)
        self.light_distance = _range(self.light_distance, "light_distance", 1e-3)
        if not 0 <= float(self.light_color_jitter) <= 1:
            raise ValueError(
                f"light_color_jitter: expected a value in [0, 1], got {self.light_color_jitter}"
            )
        self.spot_outer_cone_deg = _range(self.spot_outer_cone_deg, "spot_outer_cone_deg", 1, 89)
        self.ambient = _range(self.ambient, "ambient", 0, 1)
        self.metallic = _range(self.metallic, "metallic", 0, 1)
        self.roughness = _range(self.roughness, "roughness", 0, 1)
        if not 0 <= float(self.texture_probability) <= 1:
            raise ValueError(
                f"texture_probability: expected a value in [0, 1], got {self.texture_probability}"
            )
        self.texture_kinds = _kinds(self.texture_kinds, TEXTURE_KINDS, "texture_kinds")
        self.texture_period = _range(self.texture_period, "texture_period", 1e-4)
        self.table_texture_period = _range(self.table_texture_period, "table_texture_period", 1e-4)
        self.background_kinds = _kinds(self.background_kinds, BACKGROUND_KINDS, "background_kinds")


def random_color(
    rng: np.random.Generator,
    saturation: tuple[float, float] = (0.2, 0.9),
    value: tuple[float, float] = (0.25, 1.0),
) -> np.ndarray:
    """An RGB colour in [0, 1]^3 drawn uniformly in hue and in the given saturation/value ranges."""
    h = rng.uniform(0.0, 1.0)
    s = rng.uniform(*saturation)
    v = rng.uniform(*value)
    i = int(h * 6.0) % 6
    f = h * 6.0 - int(h * 6.0)
    p, q, t = v * (1 - s), v * (1 - f * s), v * (1 - (1 - f) * s)
    rgb = [(v, t, p), (q, v, p), (p, v, t), (p, q, v), (t, p, v), (v, p, q)][i]
    return np.clip(np.array(rgb, dtype=np.float64), 0.0, 1.0)


def _to_uint8(colors: np.ndarray) -> np.ndarray:
    return np.clip(np.rint(colors * 255.0), 0, 255).astype(np.uint8)


def procedural_texture(kind: str, rng: np.random.Generator, size: int = 128) -> np.ndarray:
    """A seamlessly tileable texture image.

    Args:
        kind: ``"stripes"`` (two colours, integer number of periods per tile, random direction),
            ``"checker"`` (an even number of cells per tile) or ``"noise"`` (smooth blotches
            from integer-frequency waves, mapped between two or three colours).
        rng: random generator.
        size: side length in pixels.

    Returns:
        (size, size, 3) uint8 RGB image.
    """
    if kind not in TEXTURE_KINDS:
        raise ValueError(
            f"kind: unknown texture kind {kind!r}; expected one of {list(TEXTURE_KINDS)}"
        )
    if size < 8:
        raise ValueError(f"size: expected at least 8 pixels, got {size}")
    coords = np.arange(size, dtype=np.float64) / size
    x, y = np.meshgrid(coords, coords)
    a, b = random_color(rng), random_color(rng)
    if kind == "stripes":
        while True:
            kx, ky = rng.integers(-4, 5, size=2)
            if kx or ky:
                break
        phase = rng.uniform(0, 2 * np.pi)
        duty = rng.uniform(-0.5, 0.5)
        weight = (np.sin(2 * np.pi * (kx * x + ky * y) + phase) > duty).astype(np.float64)
    elif kind == "checker":
        cells = 2 * int(rng.integers(1, 5))
        weight = ((np.floor(x * cells) + np.floor(y * cells)) % 2).astype(np.float64)
    else:
        field = np.zeros_like(x)
        for _ in range(6):
            kx, ky = rng.integers(-5, 6, size=2)
            amplitude = 1.0 / (1.0 + np.hypot(kx, ky))
            field += amplitude * np.sin(2 * np.pi * (kx * x + ky * y) + rng.uniform(0, 2 * np.pi))
        weight = (field - field.min()) / max(float(np.ptp(field)), 1e-9)
        if rng.uniform() < 0.5:
            c = random_color(rng)
            lower = weight < 0.5
            img = np.where(
                lower[..., None],
                a + (c - a) * (2 * weight)[..., None],
                c + (b - c) * (2 * weight - 1)[..., None],
            )
            return _to_uint8(img)
    return _to_uint8(a + (b - a) * weight[..., None])


TEXTURE_BANK_SIZE = 64
_BANKS: dict[str, tuple[np.ndarray, ...]] = {}


def texture_bank(kind: str) -> tuple[np.ndarray, ...]:
    """``TEXTURE_BANK_SIZE`` textures of ``kind`` (128x128), the same in every process.

    Materials draw their pattern from this bank instead of generating one per surface: the
    bank is built once per process from a fixed seed (about 0.1 s per kind), which takes the
    texture synthesis out of every image's cost without losing determinism.
    """
    if kind not in _BANKS:
        if kind not in TEXTURE_KINDS:
            raise ValueError(
                f"kind: unknown texture kind {kind!r}; expected one of {list(TEXTURE_KINDS)}"
            )
        rng = np.random.default_rng([0x7E47, TEXTURE_KINDS.index(kind)])
        _BANKS[kind] = tuple(procedural_texture(kind, rng) for _ in range(TEXTURE_BANK_SIZE))
    return _BANKS[kind]


def procedural_background(
    kind: str, rng: np.random.Generator, image_size: tuple[int, int]
) -> np.ndarray:
    """A synthetic background image.

    Args:
        kind: ``"gradient"`` (linear blend of two colours at a random angle), ``"noise"``
            (smooth colour noise) or ``"shapes"`` (random filled circles, rectangles and lines).
        rng: random generator.
        image_size: (H, W).

    Returns:
        (H, W, 3) uint8 RGB image.
    """
    if kind not in BACKGROUND_KINDS:
        raise ValueError(
            f"kind: unknown background kind {kind!r}; expected one of {list(BACKGROUND_KINDS)}"
        )
    H, W = (int(v) for v in image_size)
    if kind == "gradient":
        # A linear ramp is exact under bilinear resizing: compute it on a coarse grid.
        angle = rng.uniform(0, 2 * np.pi)
        ys, xs = np.mgrid[0:9, 0:9].astype(np.float32) / 8
        proj = (xs - 0.5) * W * np.cos(angle) + (ys - 0.5) * H * np.sin(angle)
        w = (proj - proj.min()) / max(float(np.ptp(proj)), 1e-6)
        a, b = random_color(rng).astype(np.float32), random_color(rng).astype(np.float32)
        coarse = _to_uint8(a + (b - a) * w[..., None])
        return cv2.resize(coarse, (W, H), interpolation=cv2.INTER_LINEAR)
    if kind == "noise":
        # Two octaves of smooth colour noise, combined at a quarter of the size and enlarged
        # once: coarse blotches plus finer, fainter detail.
        h, w = max(2, H // 4), max(2, W // 4)
        cells = int(rng.integers(3, 12))
        coarse = _to_uint8(rng.uniform(0, 1, size=(cells, max(2, cells * W // max(H, 1)), 3)))
        fine = _to_uint8(
            rng.uniform(0.4, 0.6, size=(cells * 6, max(2, cells * 6 * W // max(H, 1)), 3))
        )
        small = cv2.addWeighted(
            cv2.resize(coarse, (w, h), interpolation=cv2.INTER_CUBIC),
            1.0,
            cv2.resize(fine, (w, h), interpolation=cv2.INTER_LINEAR),
            0.5,
            -0.5 * 127.5,
        )
        return cv2.resize(small, (W, H), interpolation=cv2.INTER_LINEAR)
    img = np.empty((H, W, 3), dtype=np.uint8)
    img[:] = _to_uint8(random_color(rng))
    scale = max(H, W)
    for _ in range(int(rng.integers(8, 30))):
        color = tuple(int(c) for c in _to_uint8(random_color(rng)))
        shape = rng.integers(0, 3)
        cx, cy = int(rng.integers(0, W)), int(rng.integers(0, H))
        if shape == 0:
            cv2.circle(img, (cx, cy), int(rng.uniform(0.02, 0.2) * scale), color, -1, cv2.LINE_AA)
        elif shape == 1:
            w, h = (int(v) for v in rng.uniform(0.03, 0.3, size=2) * scale)
            cv2.rectangle(img, (cx, cy), (cx + w, cy + h), color, -1)
        else:
            ex, ey = int(rng.integers(0, W)), int(rng.integers(0, H))
            cv2.line(
                img,
                (cx, cy),
                (ex, ey),
                color,
                max(1, int(rng.uniform(0.003, 0.02) * scale)),
                cv2.LINE_AA,
            )
    return img


class BackgroundImages:
    """Backgrounds taken from a folder of the user's images (random crops, resized).

    Args:
        folder: a directory holding .png/.jpg/.jpeg/.bmp/.tif/.tiff/.webp files (not recursive).

    Raises:
        ValueError: when the folder is missing or holds no image.
    """

    def __init__(self, folder: str | Path) -> None:
        self.folder = Path(folder)
        if not self.folder.is_dir():
            raise ValueError(f"background_dir: {str(self.folder)!r} is not a directory")
        self.paths = sorted(p for p in self.folder.iterdir() if p.suffix.lower() in IMAGE_SUFFIXES)
        if not self.paths:
            raise ValueError(
                f"background_dir: {str(self.folder)!r} holds no image ({', '.join(IMAGE_SUFFIXES)})"
            )

    def sample(self, rng: np.random.Generator, image_size: tuple[int, int]) -> np.ndarray:
        """A random crop of a random image, resized to (H, W), as (H, W, 3) uint8 RGB."""
        path = self.paths[int(rng.integers(len(self.paths)))]
        img = cv2.imread(str(path), cv2.IMREAD_COLOR)
        if img is None:
            raise ValueError(f"background_dir: cannot read image {str(path)!r}")
        H, W = image_size
        h, w = img.shape[:2]
        scale = rng.uniform(0.5, 1.0)
        ch = max(1, min(h, int(round(min(h, w * H / W) * scale))))
        cw = max(1, min(w, int(round(ch * W / H))))
        y0 = int(rng.integers(0, h - ch + 1))
        x0 = int(rng.integers(0, w - cw + 1))
        crop = img[y0 : y0 + ch, x0 : x0 + cw]
        crop = cv2.resize(crop, (W, H), interpolation=cv2.INTER_AREA)
        return np.ascontiguousarray(crop[..., ::-1])


def _unit(v: np.ndarray) -> np.ndarray:
    return v / np.linalg.norm(v)


def _hemisphere_direction(
    rng: np.random.Generator, up: np.ndarray, elevation_deg: tuple[float, float]
) -> np.ndarray:
    up = _unit(np.asarray(up, dtype=np.float64))
    helper = np.array([1.0, 0.0, 0.0]) if abs(up[0]) < 0.9 else np.array([0.0, 0.0, 1.0])
    e1 = _unit(np.cross(up, helper))
    e2 = np.cross(up, e1)
    azimuth = rng.uniform(0, 2 * np.pi)
    elevation = np.deg2rad(rng.uniform(*elevation_deg))
    return (
        np.cos(elevation) * (np.cos(azimuth) * e1 + np.sin(azimuth) * e2) + np.sin(elevation) * up
    )


def sample_lights(
    config: RandomizationConfig, rng: np.random.Generator, target: np.ndarray, up: np.ndarray
) -> list[Light]:
    """Lights above the scene.

    Args:
        config: ranges.
        rng: random generator.
        target: (3,) the point the lights aim at, camera frame, metres.
        up: (3,) the scene's up direction in the camera frame.

    Returns:
        between ``config.light_count`` lights.
    """
    target = np.asarray(target, dtype=np.float64)
    lights = []
    count = int(rng.integers(config.light_count[0], config.light_count[1] + 1))
    for _ in range(count):
        kind = config.light_kinds[int(rng.integers(len(config.light_kinds)))]
        toward_light = _hemisphere_direction(rng, up, config.light_elevation_deg)
        illuminance = rng.uniform(*config.light_intensity) / count
        color = tuple(float(c) for c in 1.0 - rng.uniform(0, config.light_color_jitter, size=3))
        if kind == "directional":
            lights.append(Light(kind, color=color, intensity=illuminance, direction=-toward_light))
            continue
        distance = rng.uniform(*config.light_distance)
        position = target + distance * toward_light
        intensity = illuminance * distance**2
        if kind == "point":
            lights.append(Light(kind, color=color, intensity=intensity, position=position))
            continue
        outer = np.deg2rad(rng.uniform(*config.spot_outer_cone_deg))
        aim = target + rng.normal(0, 0.05, size=3)
        lights.append(
            Light(
                kind,
                color=color,
                intensity=intensity,
                position=position,
                direction=aim - position,
                inner_cone=outer * rng.uniform(0.2, 0.9),
                outer_cone=outer,
            )
        )
    return lights


def sample_material(
    config: RandomizationConfig, rng: np.random.Generator, table: bool = False
) -> SurfaceMaterial:
    """A random colour, metallic and roughness factor, and with some probability a texture.

    Args:
        config: ranges.
        rng: random generator.
        table: a table top: always textured, with ``config.table_texture_period``.

    Returns:
        the material; a texture is one of :func:`texture_bank`'s patterns under a light random
        tint, at a random angle, with a period in ``config.texture_period`` (or
        ``table_texture_period``).
    """
    probability = 1.0 if table else config.texture_probability
    period = config.table_texture_period if table else config.texture_period
    color = random_color(rng)
    metallic = float(rng.uniform(*config.metallic))
    roughness = float(rng.uniform(*config.roughness))
    texture, scale, angle = None, 10.0, 0.0
    if rng.uniform() < probability:
        kind = config.texture_kinds[int(rng.integers(len(config.texture_kinds)))]
        texture = texture_bank(kind)[int(rng.integers(TEXTURE_BANK_SIZE))]
        scale = 1.0 / rng.uniform(*period)
        angle = rng.uniform(0, 2 * np.pi)
        # A light tint multiplies the pattern, so a bank of patterns gives many looks.
        color = random_color(rng, saturation=(0.0, 0.4), value=(0.7, 1.0))
    return SurfaceMaterial(
        base_color=tuple(float(c) for c in color),
        metallic=metallic,
        roughness=roughness,
        texture=texture,
        texture_scale=float(scale),
        texture_angle=float(angle),
    )
