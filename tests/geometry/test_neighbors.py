"""Nearest-neighbour search against a numpy brute force over all pairs."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch

from posenet.geometry import neighbors
from posenet.geometry.neighbors import (
    NEIGHBOR_SEARCH_METHODS,
    NearestNeighbors,
    knn,
    spatially_coherent_order,
)

ENGINES = ("kdtree", "brute_force")


def _pairwise(queries: np.ndarray, points: np.ndarray) -> np.ndarray:
    return np.linalg.norm(queries[:, None, :] - points[None, :, :], axis=-1)


@pytest.mark.parametrize("engine", ENGINES)
@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_query_matches_brute_force_with_mask_and_max_distance(engine, dtype):
    generator = torch.Generator().manual_seed(0)
    targets = torch.rand(3, 200, 3, generator=generator, dtype=torch.float64)
    queries = torch.rand(3, 150, 3, generator=generator, dtype=torch.float64)
    mask = torch.rand(3, 200, generator=generator) > 0.3
    max_distance = 0.08
    search = NearestNeighbors(targets.to(dtype), mask, engine, chunk_elements=20_000)
    distance, index = search.query(queries.to(dtype), max_distance)
    for b in range(3):
        valid = np.flatnonzero(mask[b].numpy())
        pairwise = _pairwise(queries[b].numpy(), targets[b].numpy()[valid])
        nearest = pairwise.argmin(-1)
        expected_distance = pairwise.min(-1)
        within = expected_distance <= max_distance
        assert np.array_equal(index[b].numpy() >= 0, within)
        assert np.array_equal(index[b].numpy()[within], valid[nearest[within]])
        tol = 1e-6 if dtype == torch.float32 else 1e-12
        np.testing.assert_allclose(distance[b].numpy()[within], expected_distance[within], atol=tol)
        assert np.all(np.isinf(distance[b].numpy()[~within]))


@pytest.mark.parametrize("engine", ENGINES)
def test_query_subset_of_clouds(engine):
    generator = torch.Generator().manual_seed(1)
    targets = torch.rand(4, 50, 3, generator=generator, dtype=torch.float64)
    search = NearestNeighbors(targets, method=engine)
    clouds = torch.tensor([2, 0])
    distance, index = search.query(targets[clouds, :10] + 1e-4, clouds=clouds)
    assert torch.equal(index, torch.arange(10).expand(2, 10))
    np.testing.assert_allclose(distance.numpy(), math.sqrt(3) * 1e-4, rtol=1e-6)


def test_brute_force_precise_far_from_origin():
    generator = torch.Generator().manual_seed(2)
    # Objects a metre or more from the camera, neighbours a fraction of a millimetre apart.
    targets = (torch.rand(1, 500, 3, generator=generator) * 0.05 + 1000.0).float()
    queries = targets + 2e-5
    kdtree = NearestNeighbors(targets, method="kdtree").query(queries)[1]
    brute = NearestNeighbors(targets, method="brute_force").query(queries)[1]
    assert torch.equal(brute, kdtree)


@pytest.mark.parametrize("engine", ENGINES)
def test_knn_matches_sorted_distances(engine):
    generator = torch.Generator().manual_seed(3)
    points = torch.rand(2, 3, 60, 3, generator=generator, dtype=torch.float64)
    distance, index = knn(points, 7, method=engine, chunk_elements=500)
    assert distance.shape == index.shape == (2, 3, 60, 7)
    for cloud, d, i in zip(
        points.reshape(-1, 60, 3), distance.reshape(-1, 60, 7), index.reshape(-1, 60, 7)
    ):
        pairwise = _pairwise(cloud.numpy(), cloud.numpy())
        np.testing.assert_allclose(d.numpy(), np.sort(pairwise, axis=-1)[:, :7], atol=1e-12)
        assert np.array_equal(i[:, 0].numpy(), np.arange(60))
        np.testing.assert_allclose(
            np.take_along_axis(pairwise, i.numpy(), -1), d.numpy(), atol=1e-12
        )


@pytest.mark.parametrize("engine", ENGINES)
def test_knn_fewer_valid_points_than_k(engine):
    points = torch.rand(1, 10, 3, dtype=torch.float64)
    mask = torch.zeros(1, 10, dtype=torch.bool)
    mask[0, [1, 4, 7]] = True
    distance, index = knn(points, 5, mask, method=engine)
    assert set(index[0, 4, :3].tolist()) == {1, 4, 7}
    assert index[0, 4, 0] == 4
    assert torch.all(index[0, :, 3:] == -1) and torch.all(torch.isinf(distance[0, :, 3:]))
    assert torch.all(index[0, 0] == -1)


def test_bad_inputs():
    with pytest.raises(
        ValueError, match="neighbor_search: expected one of auto, kdtree, brute_force"
    ):
        NearestNeighbors(torch.rand(1, 5, 3), method="octree")
    with pytest.raises(ValueError, match=r"points: expected a tensor of shape \(B, M, 3\)"):
        NearestNeighbors(torch.rand(5, 3))
    with pytest.raises(ValueError, match="points mask"):
        NearestNeighbors(torch.rand(1, 5, 3), torch.ones(1, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="queries"):
        NearestNeighbors(torch.rand(2, 5, 3)).query(torch.rand(1, 5, 3))
    with pytest.raises(ValueError, match=r"mask: expected shape \(2, 5\)"):
        knn(torch.rand(2, 5, 3), 2, torch.ones(2, 4, dtype=torch.bool))
    with pytest.raises(ValueError, match="k: expected a positive integer"):
        knn(torch.rand(5, 3), 0)
    with pytest.raises(ValueError, match="chunk_elements"):
        knn(torch.rand(5, 3), 2, method="brute_force", chunk_elements=0)
    assert NEIGHBOR_SEARCH_METHODS == ("auto", "kdtree", "brute_force")


def test_spatially_coherent_order_is_a_permutation_with_padding_last():
    generator = torch.Generator().manual_seed(4)
    points = torch.rand(2, 300, 3, generator=generator, dtype=torch.float64)
    mask = torch.ones(2, 300, dtype=torch.bool)
    mask[1, ::3] = False
    order = spatially_coherent_order(points, mask)
    assert order.shape == (2, 300) and order.dtype == torch.int64
    for b in range(2):
        assert torch.equal(order[b].sort().values, torch.arange(300))
        valid_count = int(mask[b].sum())
        assert bool(mask[b, order[b, :valid_count]].all())
    # Neighbours in the order are closer than random pairs.
    steps = (points[0, order[0, 1:]] - points[0, order[0, :-1]]).norm(dim=-1).mean()
    assert steps < 0.5 * (points[0, 1:] - points[0, :-1]).norm(dim=-1).mean()


@pytest.mark.parametrize("engine", ENGINES)
def test_nan_padding_is_ignored(engine):
    points = torch.rand(1, 40, 3, dtype=torch.float64)
    mask = torch.ones(1, 40, dtype=torch.bool)
    mask[0, 30:] = False
    padded = points.clone()
    padded[0, 30:] = float("nan")
    distance, index = knn(padded, 4, mask, method=engine)
    expected_distance, expected_index = knn(points[:, :30], 4, method=engine)
    assert torch.equal(index[:, :30], expected_index)
    torch.testing.assert_close(distance[:, :30], expected_distance)
    found_distance, found = NearestNeighbors(padded, mask, engine).query(points[:, :5] + 1e-6)
    assert torch.equal(found, torch.arange(5)[None])
    assert bool(torch.isfinite(found_distance).all())


@pytest.mark.parametrize("engine", ENGINES)
def test_typical_distance_guess_never_changes_the_result(engine):
    generator = torch.Generator().manual_seed(11)
    targets = torch.rand(3, 300, 3, generator=generator, dtype=torch.float64)
    queries = torch.rand(3, 200, 3, generator=generator, dtype=torch.float64)
    max_distance = 0.1
    search = NearestNeighbors(targets, method=engine)
    # Per cloud: far too small (almost every query searched again), about right, too large.
    guess = torch.tensor([1e-4, 0.04, 5.0], dtype=torch.float64)
    distance, index = search.query(queries, max_distance, typical_distance=guess)
    for b in range(3):
        pairwise = _pairwise(queries[b].numpy(), targets[b].numpy())
        within = pairwise.min(-1) <= max_distance
        np.testing.assert_array_equal(index[b].numpy(), np.where(within, pairwise.argmin(-1), -1))
        np.testing.assert_allclose(
            distance[b].numpy(), np.where(within, pairwise.min(-1), np.inf), rtol=1e-12
        )
    assert 0.2 < float((index[0] >= 0).double().mean()) < 1.0


def test_tracked_queries_of_moving_points_equal_fresh_searches(monkeypatch):
    generator = torch.Generator().manual_seed(12)
    targets = torch.rand(2, 400, 3, generator=generator, dtype=torch.float64)
    mask = torch.rand(2, 400, generator=generator) > 0.2
    noise = torch.randn(2, 300, 3, generator=generator, dtype=torch.float64)
    queries = targets[:, :300] + 0.003 * noise
    max_distance = 0.08
    search = NearestNeighbors(targets, mask, "kdtree")
    searches = []
    search_tree = neighbors._search

    def counted(tree, points, k, *bounds):
        searches.append((k, len(points)))
        return search_tree(tree, points, k, *bounds)

    monkeypatch.setattr(neighbors, "_search", counted)
    # Large steps (every query stale: a plain search while backing off), steps shrinking to
    # 1e-7 (almost every neighbour proven unchanged), a large step again; one call skips cloud 0.
    steps = [0.01, 0.01, 0.01, 1e-4, 1e-4, 1e-5, 1e-5, 1e-6, 1e-7, 1e-7, 1e-2, 1e-6]
    for step_number, step in enumerate(steps):
        noise = torch.randn(queries.shape, generator=generator, dtype=torch.float64)
        queries = queries + step * noise
        clouds = torch.tensor([1]) if step_number == 6 else torch.tensor([0, 1])
        distance, index = search.query(queries[clouds], max_distance, clouds, track=True)
        for row, b in enumerate(clouds.tolist()):
            valid = np.flatnonzero(mask[b].numpy())
            pairwise = _pairwise(queries[b].numpy(), targets[b].numpy()[valid])
            within = pairwise.min(-1) < max_distance
            expected = np.where(within, valid[pairwise.argmin(-1)], -1)
            np.testing.assert_array_equal(index[row].numpy(), expected, err_msg=f"step {step}")
            np.testing.assert_allclose(
                distance[row].numpy(), np.where(within, pairwise.min(-1), np.inf), rtol=1e-12
            )
    # Every kind of call happened: full two-neighbour searches, a plain one-neighbour search
    # while backing off, and searches of the few stale queries (those without a neighbour
    # within the max distance are searched every time).
    assert (1, 300) in searches and (2, 300) in searches
    assert sum(k == 2 and n < 50 for k, n in searches) >= 10
