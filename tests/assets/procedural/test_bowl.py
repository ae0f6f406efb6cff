"""Bowl conventions: an open shell with its opening toward +y, closed as a mesh."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import RAY_TESTED, axis_ray_hits, instances

pytestmark = pytest.mark.xdist_group("bowl")


def test_opening_toward_plus_y():
    for model in instances("bowl")[:RAY_TESTED]:
        lo, hi = model.mesh.bounds[:, 1]
        from_above = axis_ray_hits(model.mesh, from_above=True)
        from_below = axis_ray_hits(model.mesh, from_above=False)
        # From above the axis first meets the inner bottom, deep down; from below the outer one.
        assert len(from_above) == 2
        assert from_above[0] < lo + 0.5 * (hi - lo), model.name
        np.testing.assert_allclose(from_above[::-1], from_below, atol=1e-9)
        ring = model.params["foot_ring_height"] if model.params["has_foot_ring"] else 0.0
        np.testing.assert_allclose(from_below[0] - lo, ring, atol=1e-9)
        np.testing.assert_allclose(
            from_below[1] - from_below[0], model.params["bottom_thickness"], atol=1e-9
        )


def test_cavity_is_air_and_wall_is_material():
    for model in instances("bowl")[:RAY_TESTED]:
        mesh = model.mesh
        lo, hi = mesh.bounds[:, 1]
        inner_bottom = axis_ray_hits(mesh, from_above=True)[0]
        column = np.array([[0.0, y, 0.0] for y in np.linspace(inner_bottom + 1e-3, hi + 1e-3, 8)])
        assert not mesh.contains(column).any(), model.name
        # Just below the rim, between outer and inner wall (rim centre line), is material.
        radius = model.params["radius"] - 0.5 * model.params["wall_thickness"]
        height = model.params["height_ratio"] * model.params["radius"]
        rim = np.array(
            [[radius * np.cos(a), lo + height - 1e-4, radius * np.sin(a)] for a in (0.3, 2.0, 4.0)]
        )
        assert mesh.contains(rim).all(), model.name


def test_inner_wall_faces_up():
    # The wall faces that look toward the axis line the cavity; for a bowl open toward +y they
    # look upward, and their centroid lies above the outer wall's.
    for model in instances("bowl"):
        mesh = model.mesh
        centres, normals, areas = mesh.triangles_center, mesh.face_normals, mesh.area_faces
        radial = np.einsum("ij,ij->i", normals[:, [0, 2]], centres[:, [0, 2]])
        inner, outer = radial < -1e-9, radial > 1e-9
        assert np.average(normals[inner, 1], weights=areas[inner]) > 0.3, model.name
        inner_height = np.average(centres[inner, 1], weights=areas[inner])
        outer_height = np.average(centres[outer, 1], weights=areas[outer])
        assert inner_height > outer_height, model.name
