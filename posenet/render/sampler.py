"""Random scene layouts: objects upright on a table (category level) or freely rotated (instance
level), inside the view frustum, close enough to occlude each other, plus distractors.

Two layouts:

- ``"tabletop"``: a world frame with the table top in its x-z plane and y up. Objects stand on
  the table (their bounding-box bottom on the plane) with a uniformly random yaw about y, their
  footprints (the rotated x-z bounding rectangles) kept apart by ``object_gap``. The camera looks
  at a point near the table centre from a random azimuth, elevation and distance, with a small
  roll. Objects whose bounding-box centre would project outside the image are placed again.
- ``"random"``: the camera is the world frame. Each object's bounding-box centre is a random
  pixel (inside the image margin) at a random depth; rotations are uniform on SO(3); bounding
  spheres do not intersect, projections may overlap.

Placement keeps every labelled object visible enough by an estimate (projected convex hulls
painted far to near at low resolution), so that the exact rule, which needs a label render and
is enforced by ``posenet.data.synthesis``, rarely rejects a scene.

Convention:
    The returned poses are in the OpenCV camera frame, ``x = R p + t`` with ``p`` in the CAD
    frame. For tabletop scenes every labelled object's ``R @ [0, 1, 0]`` equals the table normal.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import cv2
import numpy as np
import trimesh
from scipy.spatial.transform import Rotation

from posenet.assets.model import ObjectModel
from posenet.render.randomization import (
    BackgroundImages,
    RandomizationConfig,
    procedural_background,
    sample_lights,
    sample_material,
)
from posenet.render.scene import PlacedObject, SceneDescription, TablePlane

__all__ = ["LAYOUTS", "SceneSamplerConfig", "distractor_model", "sample_scene"]

LAYOUTS = ("tabletop", "random")
_PLACEMENT_TRIES = 50
_DISTRACTOR_SHAPES = ("box", "cylinder", "sphere", "capsule", "cone")


def _pair(
    value, name: str, low: float = -np.inf, high: float = np.inf, integer: bool = False
) -> tuple:
    try:
        a, b = (float(v) for v in value)
    except (TypeError, ValueError):
        raise ValueError(f"{name}: expected a [min, max] pair, got {value!r}") from None
    if not low <= a <= b <= high:
        raise ValueError(f"{name}: expected {low} <= min <= max <= {high}, got [{a}, {b}]")
    if integer:
        if a != int(a) or b != int(b):
            raise ValueError(f"{name}: expected integers, got [{a}, {b}]")
        return int(a), int(b)
    return a, b


@dataclass
class SceneSamplerConfig:
    """Layout parameters; ranges are [min, max], sampled uniformly.

    Attributes:
        layout: ``"tabletop"`` or ``"random"`` (see the module docstring).
        num_objects: labelled objects per image (inclusive integers).
        num_distractors: unlabelled occluders per image (inclusive integers).
        camera_distance: tabletop: camera to look-at point, metres.
        camera_elevation_deg: tabletop: camera angle above the table plane.
        camera_roll_deg: tabletop: largest roll about the optical axis.
        placement_radius: tabletop: objects stand within this distance of the look-at point, m.
        table_half_size: tabletop: half the side of the square table top, metres.
        object_depth: random layout: depth of the objects' bounding-box centres, metres.
        image_margin: fraction of the width/height kept clear of projected object centres.
        object_gap: smallest clearance between footprints or bounding spheres, metres.
        min_visible_fraction: labelled objects less visible than this are placed again
            (estimated while placing, enforced after rendering by posenet.data.synthesis).
        min_visible_pixels: ... as are objects with fewer visible pixels.
        max_attempts: layout (and render) re-samplings before giving up on reaching
            ``num_objects[0]``.
        distractor_size: largest dimension of distractor primitives, metres.
    """

    layout: str = "tabletop"
    num_objects: tuple[int, int] = (3, 6)
    num_distractors: tuple[int, int] = (0, 2)
    camera_distance: tuple[float, float] = (0.55, 1.1)
    camera_elevation_deg: tuple[float, float] = (25.0, 75.0)
    camera_roll_deg: float = 5.0
    placement_radius: float = 0.25
    table_half_size: tuple[float, float] = (1.0, 2.0)
    object_depth: tuple[float, float] = (0.5, 1.2)
    image_margin: float = 0.05
    object_gap: float = 0.005
    min_visible_fraction: float = 0.1
    min_visible_pixels: int = 30
    max_attempts: int = 10
    distractor_size: tuple[float, float] = (0.03, 0.12)

    def __post_init__(self) -> None:
        if self.layout not in LAYOUTS:
            raise ValueError(
                f"layout: unknown layout {self.layout!r}; expected one of {list(LAYOUTS)}"
            )
        self.num_objects = _pair(self.num_objects, "num_objects", 1, 255, integer=True)
        self.num_distractors = _pair(self.num_distractors, "num_distractors", 0, integer=True)
        self.camera_distance = _pair(self.camera_distance, "camera_distance", 1e-3)
        self.camera_elevation_deg = _pair(
            self.camera_elevation_deg, "camera_elevation_deg", 1.0, 85.0
        )
        self.table_half_size = _pair(self.table_half_size, "table_half_size", 1e-3)
        self.object_depth = _pair(self.object_depth, "object_depth", 1e-3)
        self.distractor_size = _pair(self.distractor_size, "distractor_size", 1e-4)
        for name, low, high in (
            ("camera_roll_deg", 0.0, 180.0),
            ("placement_radius", 0.0, np.inf),
            ("image_margin", 0.0, 0.49),
            ("object_gap", 0.0, np.inf),
            ("min_visible_fraction", 0.0, 1.0),
        ):
            value = float(getattr(self, name))
            if not low <= value <= high:
                raise ValueError(f"{name}: expected a value in [{low}, {high}], got {value}")
        if int(self.min_visible_pixels) < 1:
            raise ValueError(f"min_visible_pixels: expected >= 1, got {self.min_visible_pixels}")
        if int(self.max_attempts) < 1:
            raise ValueError(f"max_attempts: expected >= 1, got {self.max_attempts}")


def distractor_model(rng: np.random.Generator, size: tuple[float, float]) -> ObjectModel:
    """A random primitive (box, cylinder, sphere, capsule or cone) whose largest dimension is in
    ``size`` metres, with its bounding-box bottom at y = 0 after :func:`sample_scene` places it."""
    shape = _DISTRACTOR_SHAPES[int(rng.integers(len(_DISTRACTOR_SHAPES)))]
    largest = rng.uniform(*size)
    dims = largest * rng.uniform(0.3, 1.0, size=3)
    dims[int(rng.integers(3))] = largest
    if shape == "box":
        mesh = trimesh.creation.box(extents=dims)
    elif shape == "cylinder":
        mesh = trimesh.creation.cylinder(radius=dims[0] / 2, height=dims[1], sections=24)
    elif shape == "sphere":
        mesh = trimesh.creation.icosphere(subdivisions=2, radius=largest / 2)
    elif shape == "capsule":
        radius = min(dims[0], dims[1]) / 2
        mesh = trimesh.creation.capsule(
            height=max(dims[1] - 2 * radius, 1e-3), radius=radius, count=[12, 12]
        )
    else:
        mesh = trimesh.creation.cone(radius=dims[0] / 2, height=dims[1], sections=24)
    if shape in ("cylinder", "capsule", "cone"):
        # trimesh builds these along z; stand them along y like the table's up axis.
        mesh.apply_transform(trimesh.transformations.rotation_matrix(-np.pi / 2, [1, 0, 0]))
    return ObjectModel(name=f"distractor_{shape}", obj_id=1, mesh=mesh)


def _yaw(angle: float) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def _footprint(model: ObjectModel, yaw: float, x: float, z: float) -> tuple:
    """The rotated x-z bounding rectangle as (centre x, centre z, half sizes, axis cos/sin)."""
    center, extents = model.center, model.extents
    c, s = math.cos(yaw), math.sin(yaw)
    # (x, z) -> Ry(yaw) applied to (x, 0, z): x' = c x + s z, z' = -s x + c z.
    cx, cz = float(center[0]), float(center[2])
    return (
        x + c * cx + s * cz,
        z - s * cx + c * cz,
        float(extents[0]) / 2,
        float(extents[2]) / 2,
        c,
        s,
    )


def _rectangles_overlap(a: tuple, b: tuple, gap: float) -> bool:
    """Separating-axis test of two footprints from :func:`_footprint` (plain floats: this runs
    hundreds of times per scene)."""
    dx, dz = b[0] - a[0], b[1] - a[1]
    # Each rectangle's local axes in (x, z): u = (c, -s), w = (s, c).
    for c, s in ((a[4], a[5]), (b[4], b[5])):
        for ax, az in ((c, -s), (s, c)):
            ra = a[2] * abs(a[4] * ax - a[5] * az) + a[3] * abs(a[5] * ax + a[4] * az)
            rb = b[2] * abs(b[4] * ax - b[5] * az) + b[3] * abs(b[5] * ax + b[4] * az)
            if abs(dx * ax + dz * az) > ra + rb + gap:
                return False
    return True


def _inside_image(
    point: np.ndarray, K: np.ndarray, image_size: tuple[int, int], margin: float
) -> bool:
    if point[2] <= 0.05:
        return False
    u, v, _ = K @ (point / point[2])
    H, W = image_size
    return margin * W <= u <= (1 - margin) * W - 1 and margin * H <= v <= (1 - margin) * H - 1


def _look_at(camera: np.ndarray, target: np.ndarray, roll: float) -> tuple[np.ndarray, np.ndarray]:
    """World-to-camera rotation and translation of an OpenCV camera at ``camera`` looking at
    ``target`` with the world's +y up in the image (y down), rolled by ``roll`` radians."""
    z = target - camera
    z /= np.linalg.norm(z)
    x = np.cross(z, np.array([0.0, 1.0, 0.0]))
    x /= np.linalg.norm(x)
    y = np.cross(z, x)
    c, s = np.cos(roll), np.sin(roll)
    x, y = c * x + s * y, -s * x + c * y
    R_wc = np.stack([x, y, z])
    return R_wc, -R_wc @ camera


class _VisibilityEstimate:
    """Visible fractions of the objects placed so far, estimated without rendering: the convex
    hulls of their projected vertices painted far to near (by bounding-box centre depth) into a
    canvas about 160 pixels wide. Hulls cover at least the silhouettes, so the estimate errs on
    the side of occlusion; the exact rule is applied after the label render."""

    def __init__(
        self, K: np.ndarray, image_size: tuple[int, int], config: SceneSamplerConfig
    ) -> None:
        H, W = image_size
        self.scale = min(1.0, 160.0 / max(H, W))
        self.shape = (max(1, math.ceil(H * self.scale)), max(1, math.ceil(W * self.scale)))
        self.K = K
        self.min_fraction = config.min_visible_fraction
        self.min_pixels = config.min_visible_pixels * self.scale**2
        self.entries: list[tuple[np.ndarray, float, bool, int]] = []

    def _entry(self, model: ObjectModel, R: np.ndarray, t: np.ndarray, labelled: bool):
        # The projected hull is that of the 3D hull's vertices.
        camera = model.hull_vertices @ R.T + t
        if np.any(camera[:, 2] <= 0.01):
            return None
        uv = ((camera[:, :2] / camera[:, 2:]) @ self.K[:2, :2].T + self.K[:2, 2]) * self.scale
        hull = np.round(cv2.convexHull(uv.astype(np.float32))).astype(np.int32)
        alone = np.zeros(self.shape, np.uint8)
        cv2.fillConvexPoly(alone, hull, 1)
        depth = float((R @ model.center + t)[2])
        return hull, depth, labelled, int(alone.sum())

    def accepts(self, model: ObjectModel, R: np.ndarray, t: np.ndarray, labelled: bool) -> bool:
        """Whether every labelled object stays visible enough with this one added; if so, add it."""
        entry = self._entry(model, R, t, labelled)
        if entry is None or (labelled and entry[3] == 0):
            return False
        entries = self.entries + [entry]
        canvas = np.zeros(self.shape, np.int32)
        for index in sorted(range(len(entries)), key=lambda k: -entries[k][1]):
            cv2.fillConvexPoly(canvas, entries[index][0], index + 1)
        visible = np.bincount(canvas.ravel(), minlength=len(entries) + 1)[1:]
        for (_, _, is_labelled, alone), shown in zip(entries, visible):
            if is_labelled and (shown < self.min_fraction * alone or shown < self.min_pixels):
                return False
        self.entries.append(entry)
        return True


def _tabletop(models, config, K, image_size, rng):
    azimuth = rng.uniform(0, 2 * np.pi)
    elevation = np.deg2rad(rng.uniform(*config.camera_elevation_deg))
    distance = rng.uniform(*config.camera_distance)
    target = np.array([rng.uniform(-0.05, 0.05), rng.uniform(0.0, 0.08), rng.uniform(-0.05, 0.05)])
    camera = target + distance * np.array(
        [
            np.cos(elevation) * np.sin(azimuth),
            np.sin(elevation),
            np.cos(elevation) * np.cos(azimuth),
        ]
    )
    R_wc, t_wc = _look_at(camera, target, np.deg2rad(rng.uniform(-1, 1) * config.camera_roll_deg))
    visibility = _VisibilityEstimate(K, image_size, config)
    placed, footprints = [], []
    for model, labelled in models:
        for _ in range(_PLACEMENT_TRIES):
            yaw = rng.uniform(0, 2 * np.pi)
            radius = config.placement_radius * np.sqrt(rng.uniform())
            angle = rng.uniform(0, 2 * np.pi)
            x = target[0] + radius * math.cos(angle)
            z = target[2] + radius * math.sin(angle)
            footprint = _footprint(model, yaw, x, z)
            if any(
                _rectangles_overlap(footprint, other, config.object_gap) for other in footprints
            ):
                continue
            R_ow = _yaw(yaw)
            bottom = model.center[1] - model.extents[1] / 2
            t_ow = np.array([x, -bottom, z])
            R = R_wc @ R_ow
            t = R_wc @ t_ow + t_wc
            if labelled and not _inside_image(
                R @ model.center + t, K, image_size, config.image_margin
            ):
                continue
            if not visibility.accepts(model, R, t, labelled):
                continue
            footprints.append(footprint)
            placed.append((model, labelled, R, t))
            break
    table_frame = (R_wc, t_wc)
    return placed, table_frame, R_wc @ target + t_wc, R_wc[:, 1]


def _sphere_radius(model: ObjectModel) -> float:
    return float(np.linalg.norm(model.hull_vertices - model.center, axis=1).max())


def _random(models, config, K, image_size, rng):
    H, W = image_size
    K_inv = np.linalg.inv(K)
    visibility = _VisibilityEstimate(K, image_size, config)
    placed, spheres = [], []
    for model, labelled in models:
        radius = _sphere_radius(model)
        for _ in range(_PLACEMENT_TRIES):
            u = rng.uniform(config.image_margin * W, (1 - config.image_margin) * W - 1)
            v = rng.uniform(config.image_margin * H, (1 - config.image_margin) * H - 1)
            centre = rng.uniform(*config.object_depth) * (K_inv @ np.array([u, v, 1.0]))
            if any(np.linalg.norm(centre - c) < radius + r + config.object_gap for c, r in spheres):
                continue
            R = Rotation.from_quat(rng.normal(size=4)).as_matrix()
            t = centre - R @ model.center
            if not visibility.accepts(model, R, t, labelled):
                continue
            spheres.append((centre, radius))
            placed.append((model, labelled, R, t))
            break
    target = np.mean([c for c, _ in spheres], axis=0) if spheres else np.array([0.0, 0.0, 1.0])
    return placed, None, target, np.array([0.0, -1.0, 0.0])


def sample_scene(
    models: Sequence[ObjectModel],
    config: SceneSamplerConfig,
    randomization: RandomizationConfig,
    K: np.ndarray,
    image_size: tuple[int, int],
    rng: np.random.Generator,
    backgrounds: BackgroundImages | None = None,
) -> SceneDescription:
    """A random scene of objects drawn from ``models``.

    Args:
        models: the pool of labelled objects; each image draws ``config.num_objects`` of them,
            without replacement while the pool allows.
        config: layout parameters.
        randomization: appearance ranges.
        K: (3, 3) OpenCV intrinsics.
        image_size: (H, W).
        rng: random generator (the only source of randomness).
        backgrounds: user images for the background; procedural backgrounds when None.

    Returns:
        the scene. An object that finds no free place in ``_PLACEMENT_TRIES`` tries, or whose
        every place would hide a labelled object below the visible fraction (estimated), is left
        out; a layout with fewer than ``config.num_objects[0]`` objects is drawn again, up to
        ``config.max_attempts`` times, keeping the fullest one.
    """
    if len(models) == 0:
        raise ValueError("models: expected at least one object model, got none")
    K = np.asarray(K, dtype=np.float64)
    layout = _tabletop if config.layout == "tabletop" else _random
    best = None
    for _ in range(config.max_attempts):
        count = int(rng.integers(config.num_objects[0], config.num_objects[1] + 1))
        chosen = rng.choice(len(models), size=count, replace=len(models) < count)
        candidates = [(models[int(i)], True) for i in chosen]
        n_distractors = int(rng.integers(config.num_distractors[0], config.num_distractors[1] + 1))
        candidates += [
            (distractor_model(rng, config.distractor_size), False) for _ in range(n_distractors)
        ]
        attempt = layout(candidates, config, K, image_size, rng)
        placed_labelled = sum(labelled for _, labelled, _, _ in attempt[0])
        if best is None or placed_labelled > best[0]:
            best = (placed_labelled, attempt)
        if placed_labelled >= config.num_objects[0]:
            break
    placed, table_frame, target, up = best[1]
    objects, next_id = [], 1
    for model, labelled, R, t in placed:
        objects.append(
            PlacedObject(
                model, R, t, next_id if labelled else 0, sample_material(randomization, rng)
            )
        )
        next_id += int(labelled)
    table = None
    if table_frame is not None:
        table = TablePlane(
            R=table_frame[0],
            t=table_frame[1],
            half_size=rng.uniform(*config.table_half_size),
            material=sample_material(randomization, rng, table=True),
        )
    lights = sample_lights(randomization, rng, target, up)
    ambient = (float(rng.uniform(*randomization.ambient)),) * 3
    if backgrounds is not None:
        background = backgrounds.sample(rng, image_size)
    else:
        kind = randomization.background_kinds[
            int(rng.integers(len(randomization.background_kinds)))
        ]
        background = procedural_background(kind, rng, image_size)
    return SceneDescription(
        K=K,
        image_size=tuple(image_size),
        objects=objects,
        lights=lights,
        ambient=ambient,
        background=background,
        table=table,
    )
