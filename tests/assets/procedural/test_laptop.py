"""Laptop conventions: base in the x-z plane, lid hinged along x at the back, opened upward."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import instance_parts, instances

pytestmark = pytest.mark.xdist_group("laptop")


def _plate_normal(part) -> np.ndarray:
    """Direction of least spread of a plate's vertices (its thickness), unit (3,)."""
    vertices = np.asarray(part.vertices)
    _, _, vt = np.linalg.svd(vertices - vertices.mean(axis=0), full_matrices=False)
    return vt[-1]


def _base_and_lid(parts):
    assert len(parts) == 2
    base = min(parts, key=lambda part: part.bounds[0, 1])
    lid = parts[1] if base is parts[0] else parts[0]
    return base, lid


def test_base_in_xz_plane_and_lid_hinged_along_x():
    for model, parts in zip(instances("laptop"), instance_parts("laptop"), strict=True):
        base, lid = _base_and_lid(parts)
        assert abs(_plate_normal(base)[1]) > 1 - 1e-12, model.name
        lid_normal = _plate_normal(lid)
        # The hinge is along x: the lid's plane contains the x axis.
        assert abs(lid_normal[0]) < 1e-9, model.name
        angle = np.arccos(abs(lid_normal[1]))
        expected = model.params["lid_angle"]
        np.testing.assert_allclose(angle, min(expected, np.pi - expected), atol=1e-9)
        # Base and lid span the same width, so the hinge runs along the whole back edge.
        np.testing.assert_allclose(base.extents[0], model.params["width"], rtol=1e-12)
        np.testing.assert_allclose(lid.extents[0], model.params["width"], rtol=1e-12)


def test_lid_rises_from_the_back_edge():
    for model, parts in zip(instances("laptop"), instance_parts("laptop"), strict=True):
        base, lid = _base_and_lid(parts)
        lid_vertices = np.asarray(lid.vertices)
        lowest = lid_vertices[lid_vertices[:, 1] < lid.bounds[0, 1] + 1e-3]
        # The lid's lowest edge is at the back (-z) of the base and the lid stands above it.
        assert lowest[:, 2].max() < base.bounds[0, 2] + 0.1 * base.extents[2], model.name
        assert lid.bounds[1, 1] > base.bounds[1, 1] + 0.5 * lid.extents.max() * 0.9, model.name
        # The screen (the lid's face toward the keyboard when closed) faces forward, +z, or up.
        base_top = base.bounds[1, 1]
        assert lid.bounds[0, 1] > base_top - model.params["lid_thickness"], model.name


def test_lid_angles_span_the_range():
    angles = np.array([m.params["lid_angle"] for m in instances("laptop")])
    assert np.degrees(angles.min()) < 80 and np.degrees(angles.max()) > 120
