import numpy as np
import pytest
import trimesh
from trimesh.ray.ray_triangle import RayMeshIntersector

from posenet.grasp.raycast import MeshRaycaster


@pytest.fixture(scope="module")
def sphere():
    return trimesh.creation.icosphere(subdivisions=2, radius=0.04)


def _rays(count: int, seed: int):
    rng = np.random.default_rng(seed)
    origins = rng.uniform(-0.08, 0.08, (count, 3))
    targets = rng.uniform(-0.03, 0.03, (count, 3))
    return origins, targets - origins


def test_all_hits_match_trimesh_intersector(sphere):
    origins, directions = _rays(200, seed=0)
    hits = MeshRaycaster(sphere).all_hits(origins, directions)
    oracle = RayMeshIntersector(sphere)
    locations, ray_index, _ = oracle.intersects_location(origins, directions, multiple_hits=True)
    assert np.array_equal(
        np.bincount(hits.ray, minlength=200), np.bincount(ray_index, minlength=200)
    )
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    for r in range(200):
        expected = np.sort(np.einsum("ij,j->i", locations[ray_index == r] - origins[r], unit[r]))
        np.testing.assert_allclose(hits.distance[hits.ray == r], expected, atol=1e-6)
    # Sorted by ray then distance; entering where the direction opposes the outward normal.
    order = np.lexsort((hits.distance, hits.ray))
    assert np.array_equal(order, np.arange(len(hits)))
    np.testing.assert_array_equal(hits.entering, np.sum(hits.normal * unit[hits.ray], axis=1) < 0)


def test_first_hit_matches_trimesh_and_max_distance(sphere):
    origins, directions = _rays(200, seed=1)
    caster = MeshRaycaster(sphere)
    distance, face = caster.first_hit(origins, directions)
    oracle = RayMeshIntersector(sphere)
    locations, ray_index, tri = oracle.intersects_location(origins, directions, multiple_hits=False)
    unit = directions / np.linalg.norm(directions, axis=1, keepdims=True)
    assert set(ray_index) == set(np.flatnonzero(np.isfinite(distance)))
    expected = np.einsum("ij,ij->i", locations - origins[ray_index], unit[ray_index])
    np.testing.assert_allclose(distance[ray_index], expected, atol=1e-6)
    np.testing.assert_array_equal(face[ray_index], tri)
    assert np.all(face[~np.isfinite(distance)] == -1)
    limited, _ = caster.first_hit(origins, directions, max_distance=0.05)
    assert np.all(np.isinf(limited[distance > 0.05]))


def test_a_ray_across_a_shared_edge_crosses_each_face_once():
    box = trimesh.creation.box(extents=(0.02, 0.02, 0.02))
    # The edge the two triangles of the bottom face share: a ray through its midpoint touches
    # both triangles there.
    bottom = np.flatnonzero(box.face_normals[:, 2] < -0.5)
    shared = np.intersect1d(box.faces[bottom[0]], box.faces[bottom[1]])
    assert len(shared) == 2
    midpoint = box.vertices[shared].mean(axis=0)
    origin = (midpoint - [0.0, 0.0, 0.04])[None]
    hits = MeshRaycaster(box).all_hits(origin, np.array([[0.0, 0.0, 1.0]]))
    np.testing.assert_allclose(hits.distance, [0.04, 0.06], atol=1e-6)
    assert hits.entering.tolist() == [True, False]


def test_contains_matches_trimesh():
    mesh = trimesh.creation.annulus(r_min=0.02, r_max=0.04, height=0.03)
    rng = np.random.default_rng(2)
    points = rng.uniform(-0.05, 0.05, (500, 3))
    inside = MeshRaycaster(mesh).contains(points)
    np.testing.assert_array_equal(inside, mesh.contains(points))
    assert 0 < inside.sum() < len(points)


def test_bad_inputs():
    with pytest.raises(
        ValueError, match="mesh: expected a trimesh.Trimesh with at least one triangle"
    ):
        MeshRaycaster(trimesh.Trimesh())
    caster = MeshRaycaster(trimesh.creation.box())
    with pytest.raises(ValueError, match="directions: expected non-zero"):
        caster.first_hit(np.zeros((1, 3)), np.zeros((1, 3)))
    with pytest.raises(ValueError, match="origins, directions: expected equal shapes"):
        caster.all_hits(np.zeros((2, 3)), np.ones((1, 3)))
