"""An object model: a mesh in its canonical frame with the information pose code needs.

Every mesh in posenet, procedural or imported, becomes an :class:`ObjectModel`. It fixes the
frame in which poses, object coordinates, NOCS coordinates, symmetries and grasps are expressed.

Convention:
    - Units are metres. The mesh is in the object (CAD) frame; a pose maps it to the camera frame
      as ``x = R p + t``.
    - NOCS: with ``center`` the centre of the tight axis-aligned bounding box and ``diagonal`` its
      diagonal length, a point ``p`` has NOCS coordinate ``(p - center) / diagonal + 0.5``, which
      lies in [0, 1]^3. The category-level pose of an object with CAD pose ``(R, t)`` is
      ``x = s R q + t_nocs`` with ``q = nocs - 0.5``, ``s = diagonal`` and
      ``t_nocs = R center + t`` (:meth:`ObjectModel.nocs_pose`).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np
import trimesh

from posenet.geometry.symmetry import Symmetry

__all__ = ["ObjectModel"]


@dataclass(eq=False)
class ObjectModel:
    """A mesh with its identity, category, symmetry and bounding box.

    Attributes:
        name: unique name, used in file names and results (for example ``"mug_0007"``).
        obj_id: positive integer id, as BOP's ``obj_id``.
        mesh: triangle mesh in the object frame, metres.
        symmetry: the object's symmetry.
        category: NOCS category name, or None for instance-level objects.
        split: ``"train"`` or ``"test"`` for procedural instances (held-out shapes), ``"all"`` for
            instance-level objects.
        params: the parameters that generated the shape (procedural) or its source (imported).
        known_diameter: the diameter stated by the model's source (BOP's models_info.json),
            metres; None computes it from the vertices.
    """

    name: str
    obj_id: int
    mesh: trimesh.Trimesh
    symmetry: Symmetry = field(default_factory=Symmetry.none)
    category: str | None = None
    split: str = "all"
    params: dict[str, Any] = field(default_factory=dict)
    known_diameter: float | None = None

    def __post_init__(self) -> None:
        if not isinstance(self.mesh, trimesh.Trimesh):
            raise ValueError(
                f"mesh of {self.name!r}: expected a trimesh.Trimesh, got {type(self.mesh).__name__}"
            )
        if len(self.mesh.faces) == 0 or len(self.mesh.vertices) < 3:
            raise ValueError(f"mesh of {self.name!r}: the mesh has no triangles")
        if not np.all(np.isfinite(self.mesh.vertices)):
            raise ValueError(f"mesh of {self.name!r}: vertices contain NaN or infinite values")
        if int(self.obj_id) < 1:
            raise ValueError(
                f"obj_id of {self.name!r}: expected a positive integer, got {self.obj_id}"
            )
        if self.split not in ("train", "test", "all"):
            raise ValueError(
                f"split of {self.name!r}: expected 'train', 'test' or 'all', got {self.split!r}"
            )
        bounds = np.asarray(self.mesh.bounds, dtype=np.float64)
        self._center = 0.5 * (bounds[0] + bounds[1])
        self._extents = bounds[1] - bounds[0]
        if np.linalg.norm(self._extents) <= 0:
            raise ValueError(f"mesh of {self.name!r}: the mesh has zero extent")
        if self.known_diameter is not None:
            if not (np.isfinite(self.known_diameter) and self.known_diameter > 0):
                raise ValueError(
                    f"known_diameter of {self.name!r}: expected a positive length, "
                    f"got {self.known_diameter}"
                )
            self._diameter = float(self.known_diameter)

    @property
    def center(self) -> np.ndarray:
        """Centre of the tight axis-aligned bounding box, metres, shape (3,)."""
        return self._center.copy()

    @property
    def extents(self) -> np.ndarray:
        """Size of the tight axis-aligned bounding box along x, y, z, metres, shape (3,)."""
        return self._extents.copy()

    @property
    def diagonal(self) -> float:
        """Bounding-box diagonal, metres: the NOCS scale of this object."""
        return float(np.linalg.norm(self._extents))

    @property
    def diameter(self) -> float:
        """Largest distance between two vertices, metres (BOP's diameter)."""
        if not hasattr(self, "_diameter"):
            self._diameter = _diameter(self.hull_vertices)
        return self._diameter

    @property
    def hull_vertices(self) -> np.ndarray:
        """The vertices on the convex hull, metres, shape (M, 3), float64 (read-only).

        Extremes of the model under any rigid or perspective map (farthest pairs, the
        silhouette's hull, the largest depth) are attained here, at a fraction of the vertices.
        All vertices when they span no volume.
        """
        if not hasattr(self, "_hull_vertices"):
            vertices = np.asarray(self.mesh.vertices, dtype=np.float64)
            try:
                from scipy.spatial import ConvexHull

                vertices = vertices[ConvexHull(vertices).vertices]
            except Exception:  # noqa: BLE001 - flat or tiny vertex sets have no 3D hull; use them all
                pass
            vertices.flags.writeable = False
            self._hull_vertices = vertices
        return self._hull_vertices

    def to_nocs(self, points: np.ndarray) -> np.ndarray:
        """Object-frame points (..., 3), metres, to NOCS coordinates (..., 3) in [0, 1]^3."""
        return (np.asarray(points) - self._center) / self.diagonal + 0.5

    def from_nocs(self, nocs: np.ndarray) -> np.ndarray:
        """NOCS coordinates (..., 3) to object-frame points (..., 3), metres."""
        return (np.asarray(nocs) - 0.5) * self.diagonal + self._center

    def nocs_pose(self, R: np.ndarray, t: np.ndarray) -> tuple[float, np.ndarray, np.ndarray]:
        """The category-level similarity pose ``(s, R, t_nocs)`` of the CAD pose ``(R, t)``."""
        R = np.asarray(R, dtype=np.float64)
        return self.diagonal, R, R @ self._center + np.asarray(t, dtype=np.float64)

    def sample_points(self, count: int, seed: int = 0) -> np.ndarray:
        """``count`` points sampled uniformly on the surface, reproducible for a seed,
        (count, 3)."""
        if count < 1:
            raise ValueError(f"count: expected a positive number of points, got {count}")
        points, _ = trimesh.sample.sample_surface(self.mesh, count, seed=seed)
        return np.asarray(points, dtype=np.float64)

    def info(self) -> dict[str, Any]:
        """A BOP models_info.json entry in metres (multiply lengths by 1000 for BOP files)."""
        lo = self._center - 0.5 * self._extents
        entry: dict[str, Any] = {
            "diameter": self.diameter,
            "min_x": float(lo[0]),
            "min_y": float(lo[1]),
            "min_z": float(lo[2]),
            "size_x": float(self._extents[0]),
            "size_y": float(self._extents[1]),
            "size_z": float(self._extents[2]),
        }
        entry.update(self.symmetry.to_dict())
        return entry


def _diameter(vertices: np.ndarray) -> float:
    # The farthest pair lies on the convex hull (``vertices``); the hull is small even for
    # dense scans.
    best = 0.0
    for start in range(0, len(vertices), 2048):
        chunk = vertices[start : start + 2048]
        d = np.linalg.norm(chunk[:, None, :] - vertices[None, :, :], axis=-1)
        best = max(best, float(d.max()))
    return best
