"""Bottle conventions: y up with the neck toward +y, closed, symmetric about y."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import RAY_TESTED, axis_ray_hits, instances

pytestmark = pytest.mark.xdist_group("bottle")


def _radius(points: np.ndarray) -> np.ndarray:
    return np.hypot(points[:, 0], points[:, 2])


def test_neck_toward_plus_y():
    for model in instances("bottle"):
        vertices = np.asarray(model.mesh.vertices)
        lo, hi = model.mesh.bounds[:, 1]
        top = vertices[vertices[:, 1] > hi - 0.1 * (hi - lo)]
        bottom = vertices[vertices[:, 1] < lo + 0.1 * (hi - lo)]
        widest = _radius(vertices).max()
        assert _radius(top).max() < 0.65 * widest, model.name
        assert _radius(bottom).max() > 0.8 * widest, model.name


def test_closed_top_and_bottom():
    # The axis crosses the surface exactly twice: the bottle is one closed solid with no hole.
    for model in instances("bottle")[:RAY_TESTED]:
        hits = axis_ray_hits(model.mesh, from_above=True)
        assert len(hits) == 2, (model.name, hits)


def test_caps_vary_and_punt_rises_from_the_foot():
    params = [m.params for m in instances("bottle")]
    assert 0 < sum(p["has_cap"] for p in params) < len(params)
    for model in instances("bottle")[:RAY_TESTED]:
        # Seen from below, the axis meets the bottom punt_depth above the lowest point.
        first = axis_ray_hits(model.mesh, from_above=False)[0]
        np.testing.assert_allclose(
            first - model.mesh.bounds[0, 1], model.params["punt_depth"], atol=1e-4
        )
