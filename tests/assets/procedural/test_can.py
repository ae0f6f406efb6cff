"""Can conventions: a closed cylinder about y with its recessed lid toward +y."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import RAY_TESTED, axis_ray_hits, instances

pytestmark = pytest.mark.xdist_group("can")


def test_closed_cylinder_volume():
    # A closed solid close to the cylinder of its radius and height (lips, dome and lid recess
    # remove a little).
    for model in instances("can"):
        p = model.params
        cylinder = np.pi * p["radius"] ** 2 * p["height"]
        assert 0.75 * cylinder < model.mesh.volume < cylinder, model.name
        np.testing.assert_allclose(model.extents[[0, 2]], 2 * p["radius"], rtol=1e-12)
        # Rounding the foot lifts the lowest point by a fraction of a millimetre.
        assert p["height"] - 5e-4 < model.extents[1] <= p["height"] + 1e-12, model.name


def test_lid_recessed_at_plus_y():
    for model in instances("can")[:RAY_TESTED]:
        lo, hi = model.mesh.bounds[:, 1]
        hits = axis_ray_hits(model.mesh, from_above=True)
        assert len(hits) == 2
        np.testing.assert_allclose(hi - hits[0], model.params["lid_recess"], atol=1e-6)
        np.testing.assert_allclose(hits[1] - lo, model.params["dome_depth"], atol=5e-4)


def test_lips_narrow_the_ends():
    for model in instances("can"):
        p = model.params
        vertices = np.asarray(model.mesh.vertices)
        radius = np.hypot(vertices[:, 0], vertices[:, 2])
        hi = model.mesh.bounds[1, 1]
        top = radius[vertices[:, 1] > hi - 1e-9].max()
        expected = p["radius"] * (p["top_radius_ratio"] if p["has_top_lip"] else 1.0)
        # The rim's outer edge is rounded over a little less than rim_width / 2.
        assert expected - 0.5 * p["rim_width"] <= top < expected + 1e-12, model.name
