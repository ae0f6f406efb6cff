"""Meshes and poses shared by the grasp tests (all small, built in milliseconds)."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from posenet.grasp.target import GraspTarget


def _random_pose(seed: int, distance: float = 0.6) -> np.ndarray:
    rng = np.random.default_rng(seed)
    T = np.eye(4)
    T[:3, :3] = Rotation.random(random_state=seed).as_matrix()
    T[:3, 3] = rng.uniform(-0.1, 0.1, 3) + [0.0, 0.0, distance]
    return T


@pytest.fixture(scope="session")
def random_pose():
    """``random_pose(seed, distance=0.6)``: a random object-to-camera pose in front of the
    camera, (4, 4)."""
    return _random_pose


@pytest.fixture(scope="session")
def box_mesh() -> trimesh.Trimesh:
    """A 4 x 6 x 3 cm box centred at the origin."""
    return trimesh.creation.box(extents=(0.04, 0.06, 0.03))


@pytest.fixture(scope="session")
def box_target(box_mesh) -> GraspTarget:
    return GraspTarget(box_mesh)


@pytest.fixture(scope="session")
def asymmetric_mesh() -> trimesh.Trimesh:
    """A convex polyhedron without symmetry: the hull of a skewed point set, about 6 cm."""
    rng = np.random.default_rng(3)
    points = rng.normal(size=(40, 3)) * [0.025, 0.018, 0.012] + [0.01, 0.0, 0.0]
    points[0] = [0.05, 0.02, 0.0]
    return trimesh.convex.convex_hull(points)
