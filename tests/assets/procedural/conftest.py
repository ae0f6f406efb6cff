"""Shared fixtures: every standard procedural instance, built once per test process."""

from __future__ import annotations

import functools

import numpy as np
import pytest
import trimesh

from posenet.assets.categories import CATEGORIES
from posenet.assets.model import ObjectModel
from posenet.assets.procedural import NUM_INSTANCES, make_instance

# Ray casts build a search tree per mesh; tests that cast rays use the first instances only.
RAY_TESTED = 15


@functools.cache
def instances(category: str) -> tuple[ObjectModel, ...]:
    """All NUM_INSTANCES models of a category (cached: building all six takes a few seconds)."""
    return tuple(make_instance(category, i) for i in range(NUM_INSTANCES))


def components(mesh: trimesh.Trimesh) -> list[trimesh.Trimesh]:
    """The connected parts of an assembled mesh, largest volume first."""
    parts = mesh.split(only_watertight=False)
    return sorted(parts, key=lambda part: -part.volume)


@functools.cache
def instance_parts(category: str) -> tuple[tuple[trimesh.Trimesh, ...], ...]:
    """:func:`components` of every instance of a category (cached; treat as read-only)."""
    return tuple(tuple(components(model.mesh)) for model in instances(category))


def axis_ray_hits(mesh: trimesh.Trimesh, from_above: bool) -> np.ndarray:
    """Heights at which a vertical line next to the y axis crosses the surface, in travel order
    from above (or below)."""
    lo, hi = mesh.bounds[:, 1]
    margin = hi - lo
    # Revolved meshes have a vertex exactly on the axis; a ray through a vertex may count it
    # several times, so the line passes 0.2 mm beside it, away from the fan edges.
    x, z = 2e-4 * np.cos(0.1), 2e-4 * np.sin(0.1)
    origin = np.array([[x, hi + margin if from_above else lo - margin, z]])
    direction = np.array([[0.0, -1.0 if from_above else 1.0, 0.0]])
    locations, _, _ = mesh.ray.intersects_location(origin, direction, multiple_hits=True)
    heights = np.sort(locations[:, 1])
    return heights[::-1] if from_above else heights


def winding_numbers(mesh: trimesh.Trimesh, points: np.ndarray) -> np.ndarray:
    """Generalised winding numbers of ``points`` (P, 3) with respect to a closed mesh: 1 inside,
    0 outside, more where the surface overlaps itself (Van Oosterom-Strackee solid angles)."""
    corners = mesh.triangles[None, :, :, :] - points[:, None, None, :]  # (P, F, 3, 3)
    a, b, c = corners[..., 0, :], corners[..., 1, :], corners[..., 2, :]
    la, lb, lc = (np.linalg.norm(v, axis=-1) for v in (a, b, c))
    numerator = np.einsum("pfi,pfi->pf", a, np.cross(b, c))
    denominator = (
        la * lb * lc
        + np.einsum("pfi,pfi->pf", a, b) * lc
        + np.einsum("pfi,pfi->pf", b, c) * la
        + np.einsum("pfi,pfi->pf", c, a) * lb
    )
    return np.arctan2(numerator, denominator).sum(axis=1) / (2.0 * np.pi)


# Each category's tests share one xdist worker (make test runs --dist loadgroup), so its
# instances are built once.
@pytest.fixture(
    params=[pytest.param(c, marks=pytest.mark.xdist_group(c)) for c in sorted(CATEGORIES.values())]
)
def category(request: pytest.FixtureRequest) -> str:
    return request.param
