"""Where the closing fingers of a parallel-jaw grasp first touch a mesh.

Convention:
    As Dex-Net's and GraspNet's labelling, each finger closes along the closing line through the
    grasp centre: the left finger from ``centre - (width / 2) y`` along +y, the right finger from
    ``centre + (width / 2) y`` along -y. A finger's contact is the first surface it meets on that
    line within the opening (at most ``width`` of travel). A finger whose start lies inside the
    object (its first crossing leaves the surface) or that meets nothing has no contact.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from posenet.grasp.target import GraspTarget

__all__ = ["FingerContacts", "finger_contacts"]


@dataclass(frozen=True)
class FingerContacts:
    """Finger contacts of G grasps.

    Attributes:
        points: contact points, (G, 2, 3) (left, right finger), NaN where ``found`` is False.
        normals: outward unit surface normals at the contacts, (G, 2, 3), NaN where not found.
        found: both fingers touch the surface at two distinct points, (G,) bool.
    """

    points: np.ndarray
    normals: np.ndarray
    found: np.ndarray


def finger_contacts(target: GraspTarget, poses: np.ndarray, widths: np.ndarray) -> FingerContacts:
    """Cast both fingers' closing rays of each grasp onto the target's mesh.

    Args:
        target: the object, in the frame of the poses.
        poses: grasp poses, shape (G, 4, 4).
        widths: openings, shape (G,).

    Returns:
        the contacts (see the module docstring for the convention).
    """
    poses = np.asarray(poses, dtype=np.float64)
    widths = np.asarray(widths, dtype=np.float64)
    if poses.ndim != 3 or poses.shape[1:] != (4, 4):
        raise ValueError(f"poses: expected shape (G, 4, 4), got {poses.shape}")
    if widths.shape != (poses.shape[0],):
        raise ValueError(f"widths: expected shape ({poses.shape[0]},), got {widths.shape}")
    count = poses.shape[0]
    centers = poses[:, :3, 3]
    closing = poses[:, :3, 1]
    half = 0.5 * widths[:, None]
    origins = np.concatenate([centers - half * closing, centers + half * closing])
    directions = np.concatenate([closing, -closing])
    travel = np.concatenate([widths, widths])
    distance, face = target.raycaster.first_hit(origins, directions)
    hit = np.isfinite(distance) & (distance <= travel)
    normals = np.full((2 * count, 3), np.nan)
    normals[hit] = target.raycaster.face_normals[face[hit]]
    entering = np.zeros(2 * count, bool)
    entering[hit] = np.sum(normals[hit] * directions[hit], axis=1) < 0
    points = np.where(
        hit[:, None], origins + np.where(hit, distance, 0.0)[:, None] * directions, np.nan
    )
    left, right = slice(0, count), slice(count, 2 * count)
    found = entering[left] & entering[right]
    # Positions along the closing axis: the left contact must come before the right one.
    gap = np.full(count, -np.inf)
    gap[found] = (widths - distance[left] - distance[right])[found]
    found &= gap > 1e-7 * max(target.extent, 1e-3)
    contact_points = np.stack([points[left], points[right]], axis=1)
    contact_normals = np.stack([normals[left], normals[right]], axis=1)
    contact_points[~found] = np.nan
    contact_normals[~found] = np.nan
    return FingerContacts(points=contact_points, normals=contact_normals, found=found)
