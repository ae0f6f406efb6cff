"""Camera conventions: lens toward +z, grip on the -x side, bump on top."""

from __future__ import annotations

import numpy as np
import pytest

from .conftest import instance_parts, instances

pytestmark = pytest.mark.xdist_group("camera")


def _lens(parts):
    return max(parts, key=lambda part: part.bounds[1, 2])


def test_lens_reaches_farthest_toward_plus_z():
    for model, parts in zip(instances("camera"), instance_parts("camera"), strict=True):
        lens = _lens(parts)
        others = [part.bounds[1, 2] for part in parts if part is not lens]
        assert lens.bounds[1, 2] > max(others) + 0.005, model.name
        np.testing.assert_allclose(lens.bounds[1, 2], model.mesh.bounds[1, 2])


def test_lens_is_revolved_about_an_axis_parallel_to_z():
    for model, parts in zip(instances("camera"), instance_parts("camera"), strict=True):
        lens = _lens(parts)
        vertices = np.asarray(lens.vertices)
        centre = 0.5 * (lens.bounds[0] + lens.bounds[1])
        radius = np.hypot(vertices[:, 0] - centre[0], vertices[:, 1] - centre[1])
        # The vertices at one z form at most two rings (a step of the lens is a flat annulus),
        # each at a single radius about the axis.
        for z in np.unique(np.round(vertices[:, 2], 12)):
            ring = radius[np.abs(vertices[:, 2] - z) < 1e-12]
            assert len(np.unique(np.round(ring, 9))) <= 2, model.name
        np.testing.assert_allclose(lens.extents[0], lens.extents[1], rtol=1e-12)
        assert lens.extents[2] > lens.extents[0] * 0.2


def test_grip_on_minus_x_and_bump_on_top():
    grips = bumps = 0
    for model, parts in zip(instances("camera"), instance_parts("camera"), strict=True):
        lens = _lens(parts)
        body = max((part for part in parts if part is not lens), key=lambda part: part.extents[0])
        extra = [part for part in parts if part is not body and part is not lens]
        assert len(extra) == model.params["has_grip"] + model.params["has_bump"], model.name
        for part in extra:
            centre = 0.5 * (part.bounds[0] + part.bounds[1])
            if part.bounds[1, 1] > body.bounds[1, 1] + 1e-6:
                bumps += 1
                assert part.extents[0] < body.extents[0], model.name
            else:
                grips += 1
                assert centre[0] < body.bounds[0, 0] + 0.2 * body.extents[0], model.name
                assert part.bounds[1, 2] > body.bounds[1, 2], model.name
    assert grips > 10 and bumps > 10
