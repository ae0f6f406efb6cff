"""Per-image labels from a label render: object coordinates, visibility, boxes, handle visibility.

Convention:
    - Object coordinates are exact floats: the label-pass depth at each pixel centre is
      back-projected with the OpenCV ``K`` (pixel ``(u, v)`` -> ``z K^-1 [u, v, 1]``) and mapped
      through the inverse pose, ``p = R^T (x - t)``, as float32 metres (see object_coordinates).
    - Boxes are BOP's ``(x, y, w, h)`` in pixels over the mask's pixels, clipped to the image
      (``w = x_max - x_min + 1``); ``[-1, -1, 0, 0]`` for an empty mask. ``bbox_visib`` comes from
      the visible mask, ``bbox_obj`` from the amodal mask.
    - ``visib_fract`` = visible pixels / amodal pixels (BOP's ``px_count_visib / px_count_all``).
    - A mug's handle is visible when its visible pixels farther than
      ``params["body_outer_radius"]`` (plus ``HANDLE_RADIUS_MARGIN``) from the object's y axis
      number at least ``min(handle_min_pixels, max(3, handle_min_fraction * visible pixels))``:
      20 pixels are always enough, and a small or distant mug needs 0.5% of its pixels (but never
      fewer than 3, so a stray pixel does not count). Other categories get None.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np
from scipy import ndimage

from posenet.assets.model import ObjectModel

if TYPE_CHECKING:  # the renderer's types only: reading labels never loads pyrender
    from posenet.render.renderer import LabelRender
    from posenet.render.scene import SceneDescription

__all__ = [
    "HANDLE_RADIUS_MARGIN",
    "ObjectLabel",
    "SceneLabels",
    "bounding_box",
    "compute_labels",
    "handle_visible",
    "object_coordinates",
]

HANDLE_RADIUS_MARGIN = 1e-3


def bounding_box(mask: np.ndarray) -> list[int]:
    """BOP box ``[x, y, w, h]`` of the True pixels of an (H, W) mask; ``[-1, -1, 0, 0]`` if none."""
    rows = np.flatnonzero(mask.any(axis=1))
    if rows.size == 0:
        return [-1, -1, 0, 0]
    cols = np.flatnonzero(mask.any(axis=0))
    return [int(cols[0]), int(rows[0]), int(cols[-1] - cols[0] + 1), int(rows[-1] - rows[0] + 1)]


def _slices_box(extent: tuple[slice, slice] | None) -> list[int]:
    """:func:`bounding_box` of an instance from its ``scipy.ndimage.find_objects`` slices."""
    if extent is None:
        return [-1, -1, 0, 0]
    rows, cols = extent
    return [
        int(cols.start),
        int(rows.start),
        int(cols.stop - cols.start),
        int(rows.stop - rows.start),
    ]


def _pixel_coordinates(
    depth: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    rotations: np.ndarray,
    translations: np.ndarray,
) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """Rows, columns, instance ids and (F, 3) float32 object coordinates of the pixels with
    ``mask > 0``, in row-major order; see :func:`object_coordinates`."""
    depth = np.asarray(depth)
    mask = np.asarray(mask)
    if depth.shape != mask.shape or depth.ndim != 2:
        raise ValueError(
            f"depth, mask: expected equal (H, W) shapes, got {depth.shape} and {mask.shape}"
        )
    rotations = np.asarray(rotations, dtype=np.float64).reshape(-1, 3, 3)
    translations = np.asarray(translations, dtype=np.float64).reshape(-1, 3)
    K = np.asarray(K, dtype=np.float64)
    if mask.dtype == np.uint8:
        # The same row-major scan as np.nonzero, a ninth of its time on a 640x480 mask.
        found = cv2.findNonZero(np.ascontiguousarray(mask))
        u, v = (np.empty(0, np.int32),) * 2 if found is None else found.reshape(-1, 2).T
    else:
        v, u = np.nonzero(mask)
    ids = mask[v, u].astype(np.int64)
    if ids.size and ids.max() > len(rotations):
        raise ValueError(f"mask: instance id {ids.max()} has no pose ({len(rotations)} given)")
    z = depth[v, u].astype(np.float32)
    if np.any(z <= 0):
        raise ValueError(
            "depth: expected depth > 0 on every pixel of the mask, "
            f"got {np.count_nonzero(z <= 0)} without"
        )
    # p = R^T (z K^-1 [u, v, 1] - t) = z (ray_u R[0] + ray_v R[1] + R[2]) - R^T t, with the rows
    # R[i] of each pixel's rotation looked up by instance id (0 is a dummy for the table).
    table = np.concatenate(
        [
            np.zeros((1, 4, 3)),
            np.concatenate(
                [rotations, np.einsum("kij,ki->kj", rotations, translations)[:, None]], axis=1
            ),
        ],
        axis=0,
    ).astype(np.float32)
    rows = table[ids]  # (F, 4, 3): R[0], R[1], R[2], R^T t
    ray_u = ((u - K[0, 2]) / K[0, 0]).astype(np.float32)
    ray_v = ((v - K[1, 2]) / K[1, 1]).astype(np.float32)
    direction = ray_u[:, None] * rows[:, 0] + ray_v[:, None] * rows[:, 1] + rows[:, 2]
    return v, u, ids, z[:, None] * direction - rows[:, 3]


def object_coordinates(
    depth: np.ndarray,
    mask: np.ndarray,
    K: np.ndarray,
    rotations: np.ndarray,
    translations: np.ndarray,
) -> np.ndarray:
    """CAD-frame coordinates of every pixel of an instance-id mask.

    Args:
        depth: (H, W) depth, metres; must be > 0 wherever ``mask > 0``.
        mask: (H, W) integer instance ids, 0 for pixels to skip, ``k`` for the pose ``k - 1``.
        K: (3, 3) OpenCV intrinsics.
        rotations: (N, 3, 3) object-to-camera rotations, one per instance id 1..N.
        translations: (N, 3) translations, metres.

    Returns:
        (H, W, 3) float32 object coordinates, metres; 0 where ``mask == 0``.

    Convention:
        ``x = z K^-1 [u, v, 1]`` at integer pixel centres, then ``p = R^T (x - t)``, evaluated
        as ``p = z (R^T K^-1 [u, v, 1]) - R^T t`` in float32 (relative error ~1e-7: a tenth of
        a micrometre at a metre).
    """
    v, u, _, points = _pixel_coordinates(depth, mask, K, rotations, translations)
    out = np.zeros((*np.shape(mask), 3), dtype=np.float32)
    out[v, u] = points
    return out


def handle_visible(
    model: ObjectModel, coords: np.ndarray, min_pixels: int = 20, min_fraction: float = 0.005
) -> bool | None:
    """Whether a mug's handle shows among its visible pixels; None for other objects.

    Args:
        model: the object; mugs must carry ``params["body_outer_radius"]``.
        coords: (M, 3) object coordinates of the object's visible pixels, metres.
        min_pixels: pixel count that is always enough.
        min_fraction: share of the visible pixels that is enough for small mugs.

    Returns:
        True/False for mugs, None otherwise. See the module's convention.
    """
    if model.category != "mug":
        return None
    radius = model.params.get("body_outer_radius")
    if radius is None:
        raise ValueError(
            f"model {model.name!r}: a mug needs params['body_outer_radius'] for handle visibility"
        )
    distance = np.hypot(coords[:, 0], coords[:, 2])
    count = int(np.count_nonzero(distance > float(radius) + HANDLE_RADIUS_MARGIN))
    needed = min(float(min_pixels), max(3.0, min_fraction * len(coords)))
    return count >= needed


@dataclass
class ObjectLabel:
    """Labels of one instance (see the module's convention).

    Attributes:
        instance_id: value in the instance mask, 1..N.
        model: the object.
        R: (3, 3) rotation, object to camera.
        t: (3,) translation, metres.
        px_count_visib: visible pixels.
        px_count_all: amodal pixels (inside the image).
        visib_fract: ``px_count_visib / px_count_all`` (0 when both are 0).
        bbox_visib: BOP box of the visible mask.
        bbox_obj: BOP box of the amodal mask.
        handle_visible: mugs: whether the handle shows; None otherwise.
    """

    instance_id: int
    model: ObjectModel
    R: np.ndarray
    t: np.ndarray
    px_count_visib: int
    px_count_all: int
    visib_fract: float
    bbox_visib: list[int]
    bbox_obj: list[int]
    handle_visible: bool | None

    def to_json(self) -> dict[str, Any]:
        """The meta.json entry: pose, model identity, NOCS normalisation, symmetry, visibility."""
        m = self.model
        return {
            "instance_id": self.instance_id,
            "obj_id": int(m.obj_id),
            "name": m.name,
            "category": m.category,
            "R": [[float(v) for v in row] for row in self.R],
            "t": [float(v) for v in self.t],
            "scale": m.diagonal,
            "size": [float(v) for v in m.extents],
            "center": [float(v) for v in m.center],
            "symmetry": m.symmetry.to_dict(),
            "handle_visible": self.handle_visible,
            "visib_fract": self.visib_fract,
            "px_count_visib": self.px_count_visib,
            "px_count_all": self.px_count_all,
            "bbox_visib": self.bbox_visib,
            "bbox_obj": self.bbox_obj,
        }


@dataclass
class SceneLabels:
    """All labels of one image.

    Attributes:
        K: (3, 3) OpenCV intrinsics.
        mask: (H, W) uint8 instance ids, 0 for background, table and distractors.
        depth: (H, W) float32 depth the network sees, metres (noisy when a sensor model is on).
        depth_clean: (H, W) float32 label-pass depth, metres; the coordinates come from it.
        coords: (F, 3) float32 object coordinates of the F pixels with ``mask > 0``, in
            row-major pixel order (``coords_image`` scatters them).
        amodal: (N, H, W) bool amodal masks in instance-id order.
        objects: per-instance labels in instance-id order.
        table_normal: (3,) the table's upward normal in the camera frame, or None.
    """

    K: np.ndarray
    mask: np.ndarray
    depth: np.ndarray
    depth_clean: np.ndarray
    coords: np.ndarray
    amodal: np.ndarray
    objects: list[ObjectLabel]
    table_normal: np.ndarray | None

    def coords_image(self) -> np.ndarray:
        """(H, W, 3) float32 object coordinates, 0 off the instances."""
        out = np.zeros((*self.mask.shape, 3), dtype=np.float32)
        out[self.mask > 0] = self.coords
        return out


def compute_labels(
    scene: SceneDescription,
    render: LabelRender,
    handle_min_pixels: int = 20,
    handle_min_fraction: float = 0.005,
) -> SceneLabels:
    """Labels of a rendered scene.

    Args:
        scene: the scene that was rendered.
        render: its label render.
        handle_min_pixels, handle_min_fraction: the handle-visibility rule (module convention).

    Returns:
        the labels, with ``depth`` equal to the clean depth (a sensor model may replace it).
    """
    instance_map = render.instance_map
    objects = scene.labelled
    if render.amodal.shape[0] != len(objects):
        raise ValueError(
            f"render: expected {len(objects)} amodal masks for the scene's labelled objects, "
            f"got {render.amodal.shape[0]}"
        )
    mask = instance_map.astype(np.uint8)
    _, _, ids, coords = _pixel_coordinates(
        render.depth,
        mask,
        scene.K,
        np.array([o.R for o in objects]).reshape(-1, 3, 3),
        np.array([o.t for o in objects]).reshape(-1, 3),
    )
    # Pixel counts and visible boxes of every instance in one pass each, rather than a
    # full-image comparison and three reductions per object.
    counts = np.bincount(ids, minlength=256)
    extents = ndimage.find_objects(mask)
    labels = []
    for k, obj in enumerate(objects):
        px_visib = int(counts[obj.instance_id])
        px_all = int(render.amodal[k].sum())
        extent = extents[obj.instance_id - 1] if obj.instance_id <= len(extents) else None
        labels.append(
            ObjectLabel(
                instance_id=obj.instance_id,
                model=obj.model,
                R=obj.R,
                t=obj.t,
                px_count_visib=px_visib,
                px_count_all=px_all,
                visib_fract=px_visib / px_all if px_all else 0.0,
                bbox_visib=_slices_box(extent),
                bbox_obj=bounding_box(render.amodal[k]),
                handle_visible=None
                if obj.model.category != "mug"
                else handle_visible(
                    obj.model,
                    coords[ids == obj.instance_id],
                    handle_min_pixels,
                    handle_min_fraction,
                ),
            )
        )
    depth = render.depth.astype(np.float32)
    return SceneLabels(
        K=scene.K.copy(),
        mask=mask,
        depth=depth,
        depth_clean=depth,
        coords=coords,
        amodal=render.amodal,
        objects=labels,
        table_normal=None if scene.table is None else scene.table.normal,
    )
