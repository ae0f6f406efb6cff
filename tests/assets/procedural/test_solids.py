"""Closed mesh builders checked against closed-form volumes and orientations."""

from __future__ import annotations

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from posenet.assets.procedural.solids import (
    assemble,
    loft,
    revolve,
    rotation_about_x,
    rounded_rectangle,
    sweep_tube,
    transformed,
)


def _closed_and_outward(mesh: trimesh.Trimesh) -> None:
    assert mesh.is_watertight and mesh.is_winding_consistent and mesh.volume > 0


def _polygon_area(xy: np.ndarray) -> float:
    x, y = xy[:, 0], xy[:, 1]
    return 0.5 * abs(np.dot(x, np.roll(y, -1)) - np.dot(y, np.roll(x, -1)))


@pytest.mark.parametrize("segments", [3, 8, 40])
def test_revolved_rectangle_is_a_prism_over_a_regular_polygon(segments):
    radius, height = 0.03, 0.1
    mesh = revolve(np.array([[0.0, 0.0], [radius, 0.0], [radius, height], [0.0, height]]), segments)
    _closed_and_outward(mesh)
    polygon = 0.5 * segments * radius**2 * np.sin(2 * np.pi / segments)
    np.testing.assert_allclose(mesh.volume, polygon * height, rtol=1e-12)
    assert len(mesh.faces) == 2 * segments * 2


def test_revolve_conventions():
    mesh = revolve(np.array([[0.0, -0.01], [0.02, -0.01], [0.02, 0.05], [0.0, 0.05]]), 40)
    lo, hi = mesh.bounds
    # About +y, symmetric in x and z for a multiple of four segments.
    np.testing.assert_array_equal(lo[[0, 2]], -hi[[0, 2]])
    np.testing.assert_allclose(hi[[0, 2]], 0.02, rtol=1e-15)
    np.testing.assert_allclose([lo[1], hi[1]], [-0.01, 0.05])
    # Profiles may run either way along the axis; the result is always wound outward.
    _closed_and_outward(revolve(np.array([[0.0, 0.05], [0.02, 0.05], [0.02, 0.0], [0.0, 0.0]])))


def test_revolved_semicircle_approaches_a_sphere():
    angle = np.linspace(-np.pi / 2, np.pi / 2, 65)
    profile = np.stack([np.cos(angle), np.sin(angle)], axis=1)
    profile[[0, -1], 0] = 0.0
    mesh = revolve(profile, 64)
    _closed_and_outward(mesh)
    np.testing.assert_allclose(mesh.volume, 4 / 3 * np.pi, rtol=5e-3)


def test_revolve_rejects_bad_profiles_and_segments():
    with pytest.raises(ValueError, match="axis"):
        revolve(np.array([[0.1, 0.0], [1.0, 0.0], [0.0, 1.0]]))
    with pytest.raises(ValueError, match="segments"):
        revolve(np.array([[0.0, 0.0], [1.0, 0.0], [0.0, 1.0]]), 2)


def test_straight_tube_volume_is_the_polygon_prism():
    half_thickness, half_width, length, segments = 0.004, 0.007, 0.05, 12
    path = np.array([[0.0, 0.0, 0.0], [0.02, 0.0, 0.0], [length, 0.0, 0.0]])
    tube = sweep_tube(path, (0.0, 0.0, 1.0), half_thickness, half_width, segments)
    _closed_and_outward(tube)
    # The section is the affine image of a regular polygon: area scales by the two semi-axes.
    area = 0.5 * segments * half_thickness * half_width * np.sin(2 * np.pi / segments)
    np.testing.assert_allclose(tube.volume, area * length, rtol=1e-12)
    np.testing.assert_allclose(
        tube.extents, [length, 2 * half_thickness, 2 * half_width], rtol=1e-12
    )


def test_tube_caps_are_perpendicular_to_the_end_segments():
    path = np.array([[0.0, 0.0, 0.0], [0.03, 0.0, 0.0], [0.03, 0.03, 0.0]])
    tube = sweep_tube(path, (0.0, 0.0, 1.0), 0.003, 0.003, 12)
    _closed_and_outward(tube)
    vertices = np.asarray(tube.vertices)
    start = vertices[np.abs(vertices[:, 0]) < 1e-12]
    end = vertices[np.abs(vertices[:, 1] - 0.03) < 1e-12]
    assert len(start) == 13 and len(end) == 13  # ring plus cap centre


@pytest.mark.parametrize(
    ("path", "binormal", "message"),
    [
        (np.zeros((1, 3)), (0.0, 0.0, 1.0), "path"),
        (np.array([[0.0, 0, 0], [0.0, 0, 0]]), (0.0, 0.0, 1.0), "coincide"),
        (np.array([[0.0, 0, 0], [1.0, 0, 0], [1.0, 0, 1]]), (0.0, 0.0, 1.0), "planar"),
        (np.array([[0.0, 0, 0], [1.0, 0, 0]]), (0.0, 0.0, 2.0), "binormal"),
    ],
)
def test_sweep_tube_bad_input(path, binormal, message):
    with pytest.raises(ValueError, match=message):
        sweep_tube(path, binormal, 0.01, 0.01)


def test_loft_prism_volume_and_rounded_rectangle():
    outline = rounded_rectangle(0.05, 0.03, 0.01, corner_samples=6)
    # It turns from +x toward +z (positive signed area) and spans the half sizes exactly.
    x, z = outline[:, 0], outline[:, 1]
    assert np.dot(x, np.roll(z, -1)) - np.dot(z, np.roll(x, -1)) > 0
    np.testing.assert_allclose(outline.max(axis=0), [0.05, 0.03])
    np.testing.assert_allclose(outline.min(axis=0), [-0.05, -0.03])
    np.testing.assert_allclose(
        _polygon_area(outline), 4 * 0.05 * 0.03 - (4 - np.pi) * 0.01**2, rtol=1e-2
    )
    prism = loft([(0.0, 0.05, 0.03, 0.01), (0.02, 0.05, 0.03, 0.01)], corner_samples=6)
    _closed_and_outward(prism)
    np.testing.assert_allclose(prism.volume, _polygon_area(outline) * 0.02, rtol=1e-12)


def test_loft_frustum_volume():
    # Two similar rounded rectangles: the volume of a frustum, (h / 3) (A1 + A2 + sqrt(A1 A2)).
    layers = [(0.0, 0.04, 0.02, 0.008), (0.03, 0.02, 0.01, 0.004)]
    mesh = loft(layers, corner_samples=5)
    _closed_and_outward(mesh)
    a1 = _polygon_area(rounded_rectangle(*layers[0][1:], corner_samples=5))
    a2 = _polygon_area(rounded_rectangle(*layers[1][1:], corner_samples=5))
    np.testing.assert_allclose(mesh.volume, 0.03 / 3 * (a1 + a2 + np.sqrt(a1 * a2)), rtol=1e-12)


def test_loft_and_rounded_rectangle_bad_input():
    with pytest.raises(ValueError, match="increasing"):
        loft([(0.0, 0.05, 0.03, 0.01), (0.0, 0.05, 0.03, 0.01)])
    with pytest.raises(ValueError, match="at least 2"):
        loft([(0.0, 0.05, 0.03, 0.01)])
    with pytest.raises(ValueError, match="corner_radius"):
        rounded_rectangle(0.05, 0.03, 0.03)


def test_rotation_about_x_matches_scipy_and_turns_y_into_z():
    for angle in (-2.0, 0.3, np.pi / 2):
        np.testing.assert_allclose(
            rotation_about_x(angle), Rotation.from_euler("x", angle).as_matrix(), atol=1e-15
        )
    np.testing.assert_allclose(
        rotation_about_x(np.pi / 2) @ [0.0, 1.0, 0.0], [0.0, 0.0, 1.0], atol=1e-15
    )


def test_transformed_keeps_topology_and_volume():
    box = loft([(0.0, 0.05, 0.03, 0.01), (0.02, 0.05, 0.03, 0.01)])
    rotation = Rotation.from_euler("xyz", [0.3, -1.0, 2.0]).as_matrix()
    moved = transformed(box, rotation, (1.0, 2.0, 3.0))
    np.testing.assert_allclose(moved.vertices, box.vertices @ rotation.T + [1.0, 2.0, 3.0])
    np.testing.assert_array_equal(moved.faces, box.faces)
    np.testing.assert_allclose(moved.volume, box.volume, rtol=1e-12)


def test_assemble_keeps_touching_parts_separate_and_centres():
    first = loft([(0.0, 0.05, 0.03, 0.01), (0.02, 0.05, 0.03, 0.01)])
    # Shares the face y = 0.02 with the first part, vertex for vertex.
    second = transformed(first, translation=(0.0, 0.02, 0.0))
    whole = assemble([first, second])
    assert whole.is_watertight
    assert len(whole.split(only_watertight=False)) == 2
    np.testing.assert_allclose(whole.bounds.mean(axis=0), 0.0, atol=1e-15)
    kept = assemble([first, second], center_axes="xz")
    np.testing.assert_allclose(kept.bounds[:, 1], [0.0, 0.04])
    with pytest.raises(ValueError, match="center_axes"):
        assemble([first], center_axes="w")
    with pytest.raises(ValueError, match="parts"):
        assemble([])
