"""NOCS coordinates from object coordinates, through each instance's normalisation.

A scene records, per object instance, the centre of its bounding box (CAD frame, metres) and its
``scale`` (the box diagonal, metres): ``nocs = (p - center) / scale + 0.5`` maps the object into
the unit cube centred at 0.5, as NOCS (Wang et al. 2019) normalises it.
"""

from __future__ import annotations

from typing import Any

import numpy as np

__all__ = ["nocs_from_coords", "nocs_points"]


def _normalization(objects: list[dict[str, Any]], top: int) -> tuple[np.ndarray, np.ndarray]:
    top = max([int(o["instance_id"]) for o in objects] + [int(top)])
    centers = np.zeros((top + 1, 3))
    scales = np.ones(top + 1)
    for o in objects:
        centers[o["instance_id"]] = o["center"]
        scales[o["instance_id"]] = o["scale"]
    return centers, scales


def nocs_from_coords(
    coords: np.ndarray, mask: np.ndarray, objects: list[dict[str, Any]]
) -> np.ndarray:
    """NOCS image from an object-coordinate image through each instance's recorded normalisation.

    Args:
        coords: (H, W, 3) object coordinates, metres.
        mask: (H, W) instance ids.
        objects: dicts with ``instance_id``, ``center`` (3,) and ``scale``.

    Returns:
        (H, W, 3) float32 NOCS coordinates, 0 where ``mask == 0``.
    """
    fg = mask > 0
    out = np.zeros(coords.shape, dtype=np.float32)
    out[fg] = nocs_points(coords[fg], mask[fg], objects)
    return out


def nocs_points(points: np.ndarray, ids: np.ndarray, objects: list[dict[str, Any]]) -> np.ndarray:
    """NOCS coordinates of object-frame points (N, 3), metres, of instances ``ids`` (N,)."""
    centers, scales = _normalization(objects, ids.max(initial=0))
    return (points - centers[ids]) / scales[ids, None] + 0.5
