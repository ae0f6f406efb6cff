"""Batched ray casting against one triangle mesh, for contact search and inside tests.

The rays go to open3d's RaycastingScene (Embree BVH). trimesh's own intersector without embree
took 1.2 s for 2,000 rays on a 5,120-face sphere and 6-7 s on 20,480 faces on the 2-core
machine; open3d takes 5 ms and 55 ms for the same rays (all hits per ray), which is what makes
a thousand labelled grasps per mesh in a few seconds possible.

Convention:
    Rays and meshes are in the same frame (metres); directions are normalised here, so hit
    distances are metres along the ray. open3d works in float32: distances carry an error of
    about 1e-7 of the coordinates' magnitude, far below a millimetre for objects near the origin.
"""

from __future__ import annotations

import numpy as np
import trimesh

__all__ = ["MeshRaycaster", "RayHits"]

_INVALID = np.iinfo(np.uint32).max


class RayHits:
    """All intersections of a batch of rays, sorted by ray then distance.

    Attributes:
        ray: ray index of each hit, shape (H,), int64.
        distance: distance from the ray's origin, metres, shape (H,).
        face: index of the hit triangle, shape (H,), int64.
        normal: outward face normal at the hit, shape (H, 3).
        entering: the ray enters the surface there (direction against the outward normal), (H,).
    """

    def __init__(
        self,
        ray: np.ndarray,
        distance: np.ndarray,
        face: np.ndarray,
        normal: np.ndarray,
        entering: np.ndarray,
    ):
        self.ray = ray
        self.distance = distance
        self.face = face
        self.normal = normal
        self.entering = entering

    def __len__(self) -> int:
        return self.ray.shape[0]


class MeshRaycaster:
    """Ray queries against a fixed triangle mesh.

    Args:
        mesh: the mesh; its face normals are taken as outward.

    Raises:
        ValueError: the mesh has no triangles or non-finite vertices.
    """

    def __init__(self, mesh: trimesh.Trimesh):
        import open3d as o3d

        if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
            raise ValueError("mesh: expected a trimesh.Trimesh with at least one triangle")
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        if not np.all(np.isfinite(vertices)):
            raise ValueError("mesh: vertices contain NaN or infinite values")
        self.face_normals = np.asarray(mesh.face_normals, dtype=np.float64)
        self._o3d = o3d
        self._scene = o3d.t.geometry.RaycastingScene()
        self._scene.add_triangles(
            o3d.core.Tensor(vertices.astype(np.float32)),
            o3d.core.Tensor(np.asarray(mesh.faces, dtype=np.uint32)),
        )
        self.scale = float(np.linalg.norm(np.ptp(vertices, axis=0)))

    def _rays(self, origins: np.ndarray, directions: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        origins = np.asarray(origins, dtype=np.float64).reshape(-1, 3)
        directions = np.asarray(directions, dtype=np.float64).reshape(-1, 3)
        if origins.shape != directions.shape:
            raise ValueError(
                "origins, directions: expected equal shapes (R, 3), "
                f"got {origins.shape} and {directions.shape}"
            )
        if not (np.all(np.isfinite(origins)) and np.all(np.isfinite(directions))):
            raise ValueError("origins, directions: contain NaN or infinite values")
        norm = np.linalg.norm(directions, axis=1, keepdims=True)
        if np.any(norm < 1e-12):
            raise ValueError("directions: expected non-zero ray directions")
        return origins, directions / norm

    def all_hits(
        self, origins: np.ndarray, directions: np.ndarray, max_distance: float = np.inf
    ) -> RayHits:
        """Every intersection along each ray up to ``max_distance``.

        Hits on a shared edge or vertex, reported once per touching triangle, are merged into one.

        Args:
            origins: ray origins, shape (R, 3).
            directions: ray directions (any length), shape (R, 3).
            max_distance: ignore hits farther than this, metres.

        Returns:
            the hits, sorted by ray and distance.
        """
        origins, directions = self._rays(origins, directions)
        if origins.shape[0] == 0:
            return RayHits(
                np.zeros(0, np.int64),
                np.zeros(0),
                np.zeros(0, np.int64),
                np.zeros((0, 3)),
                np.zeros(0, bool),
            )
        rays = self._o3d.core.Tensor(
            np.concatenate([origins, directions], axis=1).astype(np.float32)
        )
        result = self._scene.list_intersections(rays)
        ray = result["ray_ids"].numpy().astype(np.int64)
        distance = result["t_hit"].numpy().astype(np.float64)
        face = result["primitive_ids"].numpy().astype(np.int64)
        keep = (distance <= max_distance) & (distance >= 0)
        ray, distance, face = ray[keep], distance[keep], face[keep]
        order = np.lexsort((distance, ray))
        ray, distance, face = ray[order], distance[order], face[order]
        normal = self.face_normals[face]
        entering = np.sum(normal * directions[ray], axis=1) < 0
        if len(ray) > 1:
            # Duplicates: same ray, same side of the surface, (almost) the same distance.
            same = (ray[1:] == ray[:-1]) & (entering[1:] == entering[:-1])
            same &= np.abs(distance[1:] - distance[:-1]) <= 1e-6 * max(self.scale, 1e-3)
            keep = np.concatenate([[True], ~same])
            ray, distance, face, normal, entering = (
                ray[keep],
                distance[keep],
                face[keep],
                normal[keep],
                entering[keep],
            )
        return RayHits(ray, distance, face, normal, entering)

    def first_hit(
        self, origins: np.ndarray, directions: np.ndarray, max_distance: float = np.inf
    ) -> tuple[np.ndarray, np.ndarray]:
        """The nearest intersection of each ray.

        Args:
            origins: ray origins, shape (R, 3).
            directions: ray directions, shape (R, 3).
            max_distance: hits farther than this count as misses, metres.

        Returns:
            ``distance`` (R,), metres, ``inf`` for a miss, and ``face`` (R,), -1 for a miss.
        """
        origins, directions = self._rays(origins, directions)
        if origins.shape[0] == 0:
            return np.zeros(0), np.zeros(0, np.int64)
        rays = self._o3d.core.Tensor(
            np.concatenate([origins, directions], axis=1).astype(np.float32)
        )
        result = self._scene.cast_rays(rays)
        distance = result["t_hit"].numpy().astype(np.float64)
        face = result["primitive_ids"].numpy().astype(np.int64)
        miss = ~np.isfinite(distance) | (distance > max_distance) | (face == _INVALID)
        distance[miss] = np.inf
        face[miss] = -1
        return distance, face

    def contains(self, points: np.ndarray) -> np.ndarray:
        """Whether points lie inside the mesh, by the parity of crossings (watertight meshes).

        Args:
            points: query points, shape (P, 3).

        Returns:
            (P,) bool.
        """
        points = np.asarray(points, dtype=np.float64).reshape(-1, 3)
        if points.shape[0] == 0:
            return np.zeros(0, bool)
        # Three ray directions and a majority vote, so that a ray grazing an edge cannot flip it.
        votes = np.zeros(points.shape[0], np.int64)
        for direction in ((0.5773, 0.5774, 0.5775), (-0.6, 0.28, 0.75), (0.31, -0.85, -0.42)):
            d = np.broadcast_to(np.asarray(direction, dtype=np.float64), points.shape)
            hits = self.all_hits(points, d)
            crossings = np.bincount(hits.ray, minlength=points.shape[0])
            votes += crossings % 2
        return votes >= 2
