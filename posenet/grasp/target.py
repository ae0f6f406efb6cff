"""The object to grasp, prepared once for the many queries of grasp labelling.

A :class:`GraspTarget` holds a mesh (object frame, metres), a ray caster for contact search, and a
dense, seeded surface sample with normals that the fast collision check and the emptiness test
use. Building one costs milliseconds; build it once per mesh and pass it to the labelling,
synthesis and evaluation functions when you query the same mesh many times.
"""

from __future__ import annotations

import math

import numpy as np
import trimesh

from posenet.assets.model import ObjectModel
from posenet.grasp.raycast import MeshRaycaster

__all__ = ["GraspTarget", "as_grasp_target"]


class GraspTarget:
    """A mesh with a ray caster and a dense surface sample.

    Args:
        mesh: the object's mesh in its frame, metres, faces oriented outward.
        point_spacing: mean spacing of the dense surface sample, metres (default 3 mm: a 1 cm
            finger crossing the surface covers about ten sample points).
        min_points: fewest points in the dense sample.
        max_points: most points in the dense sample (large objects get a coarser spacing; at
            20,000 points a 40 cm laptop is sampled every 4.6 mm).
        seed: seed of the dense sample.
        name: a label for messages.

    Attributes:
        mesh: the mesh.
        raycaster: its :class:`~posenet.grasp.raycast.MeshRaycaster`.
        points: the dense surface sample, (P, 3).
        point_normals: outward face normals at the sample points, (P, 3).
        point_spacing: the sample's actual mean spacing, ``sqrt(area / P)``, metres.
        watertight: whether the mesh is watertight (inside tests by ray parity apply).
        extent: the bounding-box diagonal, metres.

    Raises:
        ValueError: an empty mesh, non-finite vertices, a mesh of zero area, bad sample sizes.
    """

    def __init__(
        self,
        mesh: trimesh.Trimesh,
        point_spacing: float = 0.003,
        min_points: int = 1000,
        max_points: int = 20000,
        seed: int = 0,
        name: str = "model",
    ):
        if not isinstance(mesh, trimesh.Trimesh):
            raise ValueError(
                f"{name}: expected a trimesh.Trimesh or an ObjectModel, got {type(mesh).__name__}"
            )
        if len(mesh.faces) == 0 or len(mesh.vertices) < 3:
            raise ValueError(f"{name}: the mesh is empty (no triangles)")
        if not np.all(np.isfinite(mesh.vertices)):
            raise ValueError(f"{name}: mesh vertices contain NaN or infinite values")
        area = float(mesh.area)
        if not area > 0:
            raise ValueError(f"{name}: the mesh has zero surface area")
        if not (math.isfinite(point_spacing) and point_spacing > 0):
            raise ValueError(f"point_spacing: expected a positive length, got {point_spacing!r}")
        if not (1 <= min_points <= max_points):
            raise ValueError(
                "min_points, max_points: expected 1 <= min_points <= max_points, "
                f"got {min_points}, {max_points}"
            )
        self.mesh = mesh
        self.name = name
        self.raycaster = MeshRaycaster(mesh)
        count = int(np.clip(round(area / point_spacing**2), min_points, max_points))
        points, faces = trimesh.sample.sample_surface(mesh, count, seed=seed)
        self.point_spacing = math.sqrt(area / count)
        self.points = np.asarray(points, dtype=np.float64)
        self.point_normals = np.asarray(mesh.face_normals[faces], dtype=np.float64)
        self.watertight = bool(mesh.is_watertight)
        bounds = np.asarray(mesh.bounds, dtype=np.float64)
        self.extent = float(np.linalg.norm(bounds[1] - bounds[0]))
        self._manager = None
        self._tree = None

    @property
    def center_of_mass(self) -> np.ndarray:
        """Centre of mass of the solid (watertight meshes) or of the surface, (3,)."""
        if self.watertight and abs(float(self.mesh.volume)) > 1e-12:
            return np.asarray(self.mesh.center_mass, dtype=np.float64)
        return self.points.mean(axis=0)

    @property
    def point_tree(self):
        """A scipy cKDTree over the dense surface sample (built once)."""
        if self._tree is None:
            from scipy.spatial import cKDTree

            self._tree = cKDTree(self.points)
        return self._tree

    def collision_manager(self):
        """A trimesh CollisionManager holding the mesh under the name ``"object"`` (built once)."""
        if self._manager is None:
            from trimesh.collision import CollisionManager

            self._manager = CollisionManager()
            self._manager.add_object("object", self.mesh)
        return self._manager


def as_grasp_target(
    model: ObjectModel | trimesh.Trimesh | GraspTarget, name: str = "model"
) -> GraspTarget:
    """A :class:`GraspTarget` from an object model, a mesh, or a target (returned as is).

    Args:
        model: what to grasp.
        name: the argument's name, used in error messages.
    """
    if isinstance(model, GraspTarget):
        return model
    if isinstance(model, ObjectModel):
        return GraspTarget(model.mesh, name=f"{name} {model.name!r}")
    if isinstance(model, trimesh.Trimesh):
        return GraspTarget(model, name=name)
    raise ValueError(
        f"{name}: expected an ObjectModel, a trimesh.Trimesh or a GraspTarget, "
        f"got {type(model).__name__}"
    )
