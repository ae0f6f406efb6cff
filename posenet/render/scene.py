"""What a rendered scene is made of: placed objects, materials, lights, a table and a background.

A :class:`SceneDescription` is plain data, independent of pyrender, so that samplers build it, the
renderer draws it and the label code reads the same poses from it.

Convention:
    Everything is expressed in the OpenCV camera frame (x right, y down, z forward, metres). An
    object's pose maps a point ``p`` of its CAD frame to ``x = R p + t``. ``K`` is the OpenCV
    intrinsic matrix: the centre of pixel column ``u`` is at ``x = u``.
"""

from __future__ import annotations

from dataclasses import dataclass, field, replace

import numpy as np

from posenet.assets.model import ObjectModel
from posenet.geometry.checks import RIGID_TOLERANCE, is_rotation_matrix

__all__ = [
    "LIGHT_KINDS",
    "Light",
    "PlacedObject",
    "SceneDescription",
    "SurfaceMaterial",
    "TablePlane",
]

LIGHT_KINDS = ("directional", "point", "spot")


def _rotation(R: np.ndarray, name: str) -> np.ndarray:
    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"{name}: expected a finite (3, 3) rotation matrix, got shape {R.shape}")
    if not is_rotation_matrix(R):
        raise ValueError(
            f"{name}: the matrix is not a rotation (R^T R != I within {RIGID_TOLERANCE:g} or "
            "det(R) <= 0)"
        )
    return R


def _vector(v: np.ndarray, name: str) -> np.ndarray:
    v = np.asarray(v, dtype=np.float64)
    if v.shape != (3,) or not np.all(np.isfinite(v)):
        raise ValueError(f"{name}: expected 3 finite numbers, got {np.asarray(v).tolist()!r}")
    return v


def _homogeneous(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = t
    return T


@dataclass
class SurfaceMaterial:
    """Appearance of a surface in the lit pass (labels never depend on it).

    Attributes:
        base_color: RGB in [0, 1] (display values, treated as sRGB by the shader).
        metallic: in [0, 1]; metals tint their highlights with the base colour.
        roughness: in [0, 1]; small values give small, sharp highlights.
        texture: optional tiled colour image (h, w, 3) uint8, multiplied with ``base_color``.
        texture_scale: texture tiles per metre on the surface.
        texture_angle: rotation of the pattern in its projection plane, radians.

    Convention:
        Texture coordinates are a planar projection of the surface's own frame (the object
        frame; the table's x-z plane), rotated by ``texture_angle`` and scaled by
        ``texture_scale``; posenet.render.renderer fixes the objects' projection plane.
    """

    base_color: tuple[float, float, float] = (0.7, 0.7, 0.7)
    metallic: float = 0.0
    roughness: float = 0.6
    texture: np.ndarray | None = None
    texture_scale: float = 10.0
    texture_angle: float = 0.0

    def __post_init__(self) -> None:
        color = np.asarray(self.base_color, dtype=np.float64)
        if color.shape != (3,) or not np.all((color >= 0) & (color <= 1)):
            raise ValueError(f"base_color: expected 3 values in [0, 1], got {self.base_color!r}")
        for name in ("metallic", "roughness"):
            value = float(getattr(self, name))
            if not 0.0 <= value <= 1.0:
                raise ValueError(f"{name}: expected a value in [0, 1], got {value}")
        if self.texture is not None:
            tex = np.asarray(self.texture)
            if tex.dtype != np.uint8 or tex.ndim != 3 or tex.shape[2] != 3:
                raise ValueError(
                    f"texture: expected an (h, w, 3) uint8 image, got {tex.dtype} {tex.shape}"
                )
        if not (np.isfinite(self.texture_scale) and self.texture_scale > 0):
            raise ValueError(
                "texture_scale: expected a finite value > 0 (tiles per metre), "
                f"got {self.texture_scale}"
            )
        if not np.isfinite(self.texture_angle):
            raise ValueError(f"texture_angle: expected a finite angle, got {self.texture_angle}")


@dataclass
class PlacedObject:
    """An object model at a pose in the camera frame.

    Attributes:
        model: the object.
        R: rotation (3, 3), object frame to camera frame.
        t: translation (3,), metres.
        instance_id: 1..N for labelled objects (their value in the instance mask), 0 for
            distractors, which occlude but are never labelled.
        material: appearance in the lit pass.
    """

    model: ObjectModel
    R: np.ndarray
    t: np.ndarray
    instance_id: int
    material: SurfaceMaterial = field(default_factory=SurfaceMaterial)

    def __post_init__(self) -> None:
        self.R = _rotation(self.R, "R")
        self.t = _vector(self.t, "t")
        if int(self.instance_id) < 0:
            raise ValueError(f"instance_id: expected >= 0, got {self.instance_id}")
        self.instance_id = int(self.instance_id)

    @property
    def pose(self) -> np.ndarray:
        """The 4x4 matrix [R t; 0 1]."""
        return _homogeneous(self.R, self.t)


@dataclass
class Light:
    """A light in the camera frame, with pyrender's photometric meaning of ``intensity``.

    Attributes:
        kind: ``"directional"``, ``"point"`` or ``"spot"``.
        color: RGB in [0, 1].
        intensity: lux for directional lights, candela for point and spot lights.
        position: (3,) metres (unused by directional lights).
        direction: (3,) the direction the light travels (unused by point lights).
        inner_cone: spot lights: half angle of full intensity, radians.
        outer_cone: spot lights: half angle where the light fades to zero, radians.
    """

    kind: str
    color: tuple[float, float, float] = (1.0, 1.0, 1.0)
    intensity: float = 3.0
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    direction: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 1.0]))
    inner_cone: float = 0.0
    outer_cone: float = np.pi / 4

    def __post_init__(self) -> None:
        if self.kind not in LIGHT_KINDS:
            raise ValueError(
                f"kind: unknown light kind {self.kind!r}; expected one of {list(LIGHT_KINDS)}"
            )
        if not (np.isfinite(self.intensity) and self.intensity >= 0):
            raise ValueError(f"intensity: expected a finite value >= 0, got {self.intensity}")
        self.position = _vector(self.position, "position")
        direction = _vector(self.direction, "direction")
        norm = np.linalg.norm(direction)
        if norm < 1e-9:
            raise ValueError("direction: expected a non-zero vector")
        self.direction = direction / norm
        if not 0.0 <= self.inner_cone < self.outer_cone <= np.pi / 2:
            raise ValueError(
                f"inner_cone, outer_cone: expected 0 <= inner < outer <= pi/2, got "
                f"{self.inner_cone}, {self.outer_cone}"
            )


@dataclass
class TablePlane:
    """A square table top that objects stand on; drawn in the lit pass and in depth.

    Attributes:
        R: rotation (3, 3) of the table frame into the camera frame; the table's y axis is its
            upward normal.
        t: (3,) the table centre in the camera frame, metres.
        half_size: half the side length of the square top, metres.
        material: appearance in the lit pass.
    """

    R: np.ndarray
    t: np.ndarray
    half_size: float = 1.5
    material: SurfaceMaterial = field(default_factory=SurfaceMaterial)

    def __post_init__(self) -> None:
        self.R = _rotation(self.R, "R")
        self.t = _vector(self.t, "t")
        if not self.half_size > 0:
            raise ValueError(f"half_size: expected > 0, got {self.half_size}")

    @property
    def normal(self) -> np.ndarray:
        """The upward unit normal in the camera frame, (3,)."""
        return self.R[:, 1].copy()

    @property
    def pose(self) -> np.ndarray:
        """The 4x4 matrix [R t; 0 1] of the table frame."""
        return _homogeneous(self.R, self.t)


@dataclass
class SceneDescription:
    """Everything the renderer draws for one image.

    Attributes:
        K: (3, 3) OpenCV intrinsics.
        image_size: (H, W) in pixels.
        objects: labelled objects (instance ids 1..N, each once) and distractors (instance id 0).
        lights: the lights; may be empty (ambient light only).
        ambient: ambient RGB light, [0, 1] each.
        background: (H, W, 3) uint8 image shown where no surface is drawn.
        table: the support plane, or None.
    """

    K: np.ndarray
    image_size: tuple[int, int]
    objects: list[PlacedObject]
    lights: list[Light] = field(default_factory=list)
    ambient: tuple[float, float, float] = (0.2, 0.2, 0.2)
    background: np.ndarray | None = None
    table: TablePlane | None = None

    def __post_init__(self) -> None:
        K = np.asarray(self.K, dtype=np.float64)
        if K.shape != (3, 3) or not np.all(np.isfinite(K)) or K[0, 0] <= 0 or K[1, 1] <= 0:
            raise ValueError(
                f"K: expected a finite (3, 3) intrinsic matrix with fx, fy > 0, got {K.tolist()}"
            )
        self.K = K
        if len(self.image_size) != 2 or min(int(v) for v in self.image_size) < 1:
            raise ValueError(
                f"image_size: expected (H, W) with positive sizes, got {self.image_size!r}"
            )
        self.image_size = (int(self.image_size[0]), int(self.image_size[1]))
        ids = [o.instance_id for o in self.objects if o.instance_id > 0]
        if sorted(ids) != list(range(1, len(ids) + 1)):
            raise ValueError(f"objects: labelled instance ids must be 1..N, each once; got {ids}")
        if len(ids) > 255:
            raise ValueError(f"objects: at most 255 labelled objects per image, got {len(ids)}")
        H, W = self.image_size
        if self.background is None:
            self.background = np.zeros((H, W, 3), dtype=np.uint8)
        bg = np.asarray(self.background)
        if bg.shape != (H, W, 3) or bg.dtype != np.uint8:
            raise ValueError(
                f"background: expected a ({H}, {W}, 3) uint8 image, got {bg.dtype} {bg.shape}"
            )

    @property
    def labelled(self) -> list[PlacedObject]:
        """The labelled objects ordered by instance id."""
        return sorted((o for o in self.objects if o.instance_id > 0), key=lambda o: o.instance_id)

    def without(self, instance_ids) -> SceneDescription:
        """A copy without the labelled objects ``instance_ids``; the rest are renumbered 1..M in
        their previous order. Distractors, lights, table and background are kept."""
        drop = {int(i) for i in instance_ids}
        objects, next_id = [], 1
        for obj in self.objects:
            if obj.instance_id in drop:
                continue
            if obj.instance_id > 0:
                obj = replace(obj, instance_id=next_id)
                next_id += 1
            objects.append(obj)
        return replace(self, objects=objects)
