"""Mug conventions: origin on the body axis, opening toward +y, handle toward -x."""

from __future__ import annotations

import numpy as np
import pytest

from posenet.assets.procedural import build_mesh
from posenet.assets.procedural.mug import PARAMETERS

from .conftest import (
    RAY_TESTED,
    axis_ray_hits,
    components,
    instance_parts,
    instances,
    winding_numbers,
)

pytestmark = pytest.mark.xdist_group("mug")


def _radius(points: np.ndarray) -> np.ndarray:
    return np.hypot(points[:, 0], points[:, 2])


def test_body_within_body_outer_radius_and_handle_beyond_it_toward_minus_x():
    for model, (body, handle) in zip(instances("mug"), instance_parts("mug"), strict=True):
        limit = model.params["body_outer_radius"]
        body_radius = _radius(np.asarray(body.vertices))
        assert body_radius.max() <= limit + 1e-12, model.name
        # The bound is the wider end's radius; rounding that end keeps the body just inside it.
        assert body_radius.max() > limit - 1e-3, model.name
        points = model.sample_points(3000, seed=2)
        beyond = points[_radius(points) > limit]
        assert len(beyond) > 30, model.name
        assert np.all(beyond[:, 0] < 0), model.name
        # The handle lies in the x-y plane, centred on z = 0.
        handle_vertices = np.asarray(handle.vertices)
        np.testing.assert_allclose(
            handle_vertices[:, 2].max(), -handle_vertices[:, 2].min(), atol=1e-12
        )


def test_origin_on_body_axis():
    for model, (body, _) in zip(instances("mug"), instance_parts("mug"), strict=True):
        lo, hi = body.bounds
        np.testing.assert_allclose(0.5 * (lo + hi)[[0, 2]], 0.0, atol=1e-12)
        assert model.center[0] < 0


def test_cavity_opens_toward_plus_y():
    for model, (body, _) in zip(
        instances("mug")[:RAY_TESTED], instance_parts("mug")[:RAY_TESTED], strict=True
    ):
        lo, hi = body.bounds[:, 1]
        hits = axis_ray_hits(body, from_above=True)
        # From above the axis falls through the open top to the inner bottom.
        assert len(hits) == 2, model.name
        np.testing.assert_allclose(hits[0] - lo, model.params["bottom_thickness"], atol=1e-9)
        np.testing.assert_allclose(hits[1], lo, atol=1e-9)
        assert not body.contains([[0.0, hi - 1e-3, 0.0]])[0]


def test_handle_ends_hidden_in_the_wall():
    # Every handle vertex is either inside the body's material or outside its convex hull: the
    # handle never pokes into the cavity or out of the wall's inner face.
    for model, (body, handle) in zip(
        instances("mug")[:RAY_TESTED], instance_parts("mug")[:RAY_TESTED], strict=True
    ):
        vertices = np.asarray(handle.vertices)
        in_material = body.contains(vertices)
        in_hull = body.convex_hull.contains(vertices)
        assert np.all(in_material | ~in_hull), model.name
        assert in_material.sum() >= 2 * 12, model.name


def test_handle_tube_does_not_fold():
    # Where a swept tube bends tighter than its thickness its surface crosses itself: points
    # just outside some faces are enclosed by the surface (winding number 1, not 0). The
    # tightest corners come with the lowest roundness; those instances are checked.
    pairs = sorted(
        zip(instances("mug"), instance_parts("mug"), strict=True),
        key=lambda p: p[0].params["handle_roundness"],
    )
    for model, (_, handle) in pairs[:8]:
        centres, normals = handle.triangles_center, handle.face_normals
        outside = winding_numbers(handle, centres + 1e-4 * normals)
        inside = winding_numbers(handle, centres - 1e-4 * normals)
        np.testing.assert_allclose(outside, 0.0, atol=1e-6, err_msg=model.name)
        np.testing.assert_allclose(inside, 1.0, atol=1e-6, err_msg=model.name)


def test_handle_tube_does_not_fold_at_parameter_extremes():
    space = PARAMETERS
    rng = np.random.default_rng(6)
    for roundness in (0.25, 1.0, 0.25, 1.0, 0.25, 1.0):
        params = {n: (lo, hi)[rng.integers(2)] for n, (lo, hi) in space.ranges.items()}
        # Short, thick handles are the hardest to sweep, at both ends of the roundness range.
        params.update(
            handle_top=0.7,
            handle_bottom=0.4,
            handle_half_thickness=0.0055,
            handle_roundness=roundness,
        )
        _, handle = components(build_mesh("mug", params))
        centres, normals = handle.triangles_center, handle.face_normals
        np.testing.assert_allclose(
            winding_numbers(handle, centres + 1e-4 * normals), 0.0, atol=1e-6
        )


def test_handle_shapes_vary():
    reach = []
    for model, (_, handle) in zip(instances("mug"), instance_parts("mug"), strict=True):
        reach.append(-handle.bounds[0, 0] - model.params["body_outer_radius"])
    assert max(reach) > 1.8 * min(reach)
