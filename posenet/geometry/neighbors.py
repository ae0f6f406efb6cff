"""Nearest-neighbour search in batches of point clouds.

Two engines answer the same questions:

- ``"kdtree"``: one :class:`scipy.spatial.cKDTree` per cloud, built once over the cloud's valid
  points and queried with as many threads as torch uses (``torch.get_num_threads()``, so that
  ``torch.set_num_threads`` governs the whole search). The choice on the CPU.
- ``"brute_force"``: batched squared distances on the tensor's device, computed for a chunk of
  query points of every cloud at a time so that at most ``max(chunk_elements, B * M)`` distances
  exist at once (B clouds of M points; default ``2**24``, 64 MiB in float32). The choice on GPUs,
  where it needs no transfer to the host.

``"auto"`` picks ``"kdtree"`` for CPU tensors and ``"brute_force"`` otherwise.

Convention:
    Clouds are batched as ``(B, M, 3)`` with a boolean ``mask`` ``(B, M)`` marking valid points,
    so that clouds of different sizes share one padded tensor. Where no neighbour exists (outside
    ``max_distance``, or fewer valid points than ``k``) the index is -1 and the distance inf.
    Returned distances are Euclidean: the KD-tree's, computed in float64, or recomputed from the
    chosen pair by the brute force, so that they do not carry the cancellation error of the
    ``|a|^2 - 2 a.b + |b|^2`` form it ranks candidates with.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
import torch
from scipy.spatial import cKDTree
from torch import Tensor

__all__ = [
    "DEFAULT_CHUNK_ELEMENTS",
    "NEIGHBOR_SEARCH_METHODS",
    "NearestNeighbors",
    "knn",
    "resolve_neighbor_search",
    "spatially_coherent_order",
]

DEFAULT_CHUNK_ELEMENTS = 2**24
NEIGHBOR_SEARCH_METHODS = ("auto", "kdtree", "brute_force")
# Tracking searches two neighbours per stale query (about 15% more than one) plus bookkeeping:
# above this share of stale queries a plain search is cheaper.
_TRACK_STALE_SHARE = 0.5


def resolve_neighbor_search(method: str, device: torch.device) -> str:
    """The engine ``method`` stands for on ``device``.

    Args:
        method: one of ``"auto"``, ``"kdtree"``, ``"brute_force"``.
        device: device of the points.

    Returns:
        ``"kdtree"`` or ``"brute_force"``.
    """
    if method not in NEIGHBOR_SEARCH_METHODS:
        raise ValueError(
            f"neighbor_search: expected one of {', '.join(NEIGHBOR_SEARCH_METHODS)}, got {method!r}"
        )
    if method == "auto":
        return "kdtree" if device.type == "cpu" else "brute_force"
    return method


def _check_cloud(name: str, points: Tensor, mask: Tensor | None) -> Tensor:
    if not isinstance(points, Tensor) or points.ndim != 3 or points.shape[-1] != 3:
        shape = tuple(points.shape) if isinstance(points, Tensor) else type(points).__name__
        raise ValueError(f"{name}: expected a tensor of shape (B, M, 3), got {shape}")
    if not points.is_floating_point():
        raise ValueError(f"{name}: expected a floating point tensor, got {points.dtype}")
    if mask is None:
        return torch.ones(points.shape[:2], dtype=torch.bool, device=points.device)
    if mask.shape != points.shape[:2] or mask.dtype != torch.bool:
        raise ValueError(
            f"{name} mask: expected a bool tensor of shape {tuple(points.shape[:2])}, "
            f"got {mask.dtype} {tuple(mask.shape)}"
        )
    return mask


def _check_chunk(chunk_elements: int) -> int:
    if int(chunk_elements) < 1:
        raise ValueError(f"chunk_elements: expected a positive integer, got {chunk_elements}")
    return int(chunk_elements)


def _squared_norms(points: Tensor, valid: Tensor) -> Tensor:
    """``|p|^2`` per point, inf where the point is not valid so that it never ranks first."""
    norms = (points * points).sum(-1)
    return norms.masked_fill(~valid, math.inf)


def _centred(points: Tensor, valid: Tensor) -> tuple[Tensor, Tensor, Tensor]:
    """Each cloud's valid centroid (B, 1, 3), the points around it and their ranking norms.

    Ranking in a frame centred on each cloud keeps ``|a|^2 - 2 a.b + |b|^2`` accurate for clouds
    far from the origin (objects a metre in front of the camera).
    """
    count = valid.sum(-1, keepdim=True).clamp(min=1).unsqueeze(-1)
    centre = (points * valid.unsqueeze(-1)).sum(-2, keepdim=True) / count
    centred = points - centre
    return centre, centred, _squared_norms(centred, valid)


def _ranking_distances(queries: Tensor, points: Tensor, point_norms: Tensor) -> Tensor:
    """Squared distances up to the per-query constant ``|q|^2`` (enough to rank candidates)."""
    return point_norms.unsqueeze(-2) - 2.0 * queries @ points.transpose(-1, -2)


@dataclass
class _Tracks:
    """What the last searches of the tracked queries proved (see ``query(track=True)``), for all
    B clouds in one set of arrays, so that checking them costs a few batched operations and no
    Python work for the clouds with nothing to search.

    ``nearest`` is -1 where unknown (nothing within the max distance, or not searched with two
    neighbours); ``margin`` is half the gap between the nearest and any other target point, at
    the ``reference`` positions (metres, float64). ``plain_calls`` counts per cloud the calls
    left to search plainly since tracking did not pay, ``backoff`` how many the last back-off
    lasted.
    """

    reference: Tensor  # (B, N, 3) float64, CPU
    nearest: Tensor  # (B, N) int64 indices into the cloud
    margin: Tensor  # (B, N) float64
    plain_calls: np.ndarray  # (B,) int64
    backoff: np.ndarray  # (B,) int64

    @classmethod
    def empty(cls, clouds: int, queries: int) -> _Tracks:
        return cls(
            torch.zeros(clouds, queries, 3, dtype=torch.float64),
            torch.full((clouds, queries), -1, dtype=torch.int64),
            torch.zeros(clouds, queries, dtype=torch.float64),
            np.zeros(clouds, dtype=np.int64),
            np.zeros(clouds, dtype=np.int64),
        )


def _search(
    tree: cKDTree, points: np.ndarray, k: int, bound: float, max_distance: float
) -> tuple[np.ndarray, np.ndarray]:
    """The ``k`` nearest tree points within ``max_distance``, searched within ``bound`` first.

    Returns distances and tree indices, (N,) for k = 1 and (N, k) otherwise; missing neighbours
    have index ``tree.n`` and distance inf (cKDTree's convention). A first neighbour found within
    the tighter bound is the nearest overall; only the queries without one are searched again.
    """
    workers = torch.get_num_threads()
    distance, index = tree.query(points, k=k, distance_upper_bound=bound, workers=workers)
    if bound < max_distance:
        first = index if k == 1 else index[:, 0]
        retry = np.flatnonzero(first >= tree.n)
        if len(retry):
            distance[retry], index[retry] = tree.query(
                points[retry], k=k, distance_upper_bound=max_distance, workers=workers
            )
    return distance, index


def _plain_nearest(
    tree: cKDTree, points: np.ndarray, bound: float, max_distance: float
) -> np.ndarray:
    """Tree indices (N,) of the nearest point within ``max_distance``, -1 where none."""
    _, found = _search(tree, points, 1, bound, max_distance)
    return np.where(found < tree.n, found, -1)


class NearestNeighbors:
    """Nearest neighbour in each of a batch of target clouds, built once and queried many times.

    Args:
        points: target clouds, shape (B, M, 3).
        mask: valid points, shape (B, M), bool; None means all points are valid.
        method: ``"auto"``, ``"kdtree"`` or ``"brute_force"`` (see the module docstring).
        chunk_elements: the most query-to-target distances the brute force holds at once.

    Example:
        >>> targets = torch.rand(2, 100, 3)
        >>> search = NearestNeighbors(targets)
        >>> distance, index = search.query(targets[:, :5] + 1e-3)
        >>> index.shape
        torch.Size([2, 5])
    """

    def __init__(
        self,
        points: Tensor,
        mask: Tensor | None = None,
        method: str = "auto",
        chunk_elements: int = DEFAULT_CHUNK_ELEMENTS,
    ) -> None:
        self.valid = _check_cloud("points", points, mask)
        # Padding may hold anything (NaN included); zeros keep it out of every product.
        self.points = torch.where(self.valid.unsqueeze(-1), points, 0.0)
        points = self.points
        self.method = resolve_neighbor_search(method, points.device)
        self.chunk_elements = _check_chunk(chunk_elements)
        if self.method == "kdtree":
            points_np = points.detach().cpu().double().numpy()
            valid_np = self.valid.cpu().numpy()
            self._valid_indices = [np.flatnonzero(v) for v in valid_np]
            self._trees = [
                cKDTree(cloud[keep], balanced_tree=False, compact_nodes=False)
                if keep.size
                else None
                for cloud, keep in zip(points_np, self._valid_indices)
            ]
            # Float64 on the CPU: the tracked distances and margins are proofs, computed as
            # precisely as the tree's own.
            self._points64 = torch.from_numpy(points_np)
            self._tracks: _Tracks | None = None
        else:
            self._centre, self._centred, self._norms = _centred(points, self.valid)

    def query(
        self,
        queries: Tensor,
        max_distance: float = math.inf,
        clouds: Tensor | None = None,
        typical_distance: Tensor | None = None,
        track: bool = False,
    ) -> tuple[Tensor, Tensor]:
        """The nearest target point of every query point, in the query's own cloud.

        Args:
            queries: query points, shape (B', N, 3), one set per cloud in ``clouds``.
            max_distance: neighbours farther than this are reported as missing.
            clouds: indices (B',) of the target clouds to search; None means all B in order.
            typical_distance: a guess of most neighbours' distance per cloud, shape (B',), or
                None. The KD-tree then searches within it first and only the queries it leaves
                without a neighbour within ``max_distance``: the same result, and faster when
                the guess holds for most queries, as a tight bound prunes most of the tree (ICP
                passes twice the previous iteration's rmse). Ignored by the brute force.
            track: the queries of each cloud are the same points as at the cloud's previous
                tracked query, moved (ICP's source under the next transform). The KD-tree then
                searches again only the points that moved by at least half the gap between
                their nearest and second-nearest target point at their last search: for the
                others, the nearest point cannot have changed (triangle inequality). The same
                result, and near convergence almost no search. Ignored by the brute force.

        Returns:
            - distance: Euclidean distance to the neighbour, shape (B', N), inf where missing.
            - index: index of the neighbour in its cloud, shape (B', N), int64, -1 where missing.
        """
        cloud_ids = (
            torch.arange(self.points.shape[0], device=self.points.device)
            if clouds is None
            else clouds
        )
        if queries.ndim != 3 or queries.shape[-1] != 3 or queries.shape[0] != cloud_ids.numel():
            raise ValueError(
                f"queries: expected shape ({cloud_ids.numel()}, N, 3), got {tuple(queries.shape)}"
            )
        if self.method == "kdtree":
            return self._query_kdtree(queries, max_distance, cloud_ids, typical_distance, track)
        index = self._query_brute_force(queries, cloud_ids)
        targets = self.points[cloud_ids.unsqueeze(-1), index.clamp(min=0)]
        distance = torch.linalg.vector_norm(queries - targets, dim=-1)
        missing = (index < 0) | (distance > max_distance)
        return distance.masked_fill(missing, math.inf), index.masked_fill(missing, -1)

    def _query_kdtree(
        self,
        queries: Tensor,
        max_distance: float,
        clouds: Tensor,
        typical_distance: Tensor | None,
        track: bool,
    ) -> tuple[Tensor, Tensor]:
        queries64 = queries.detach().to(device="cpu", dtype=torch.float64)
        guesses = (
            np.full(len(queries64), np.inf)
            if typical_distance is None
            else typical_distance.detach().cpu().double().numpy()
        )
        bounds = np.where((guesses > 0.0) & (guesses < max_distance), guesses, max_distance)
        if track:
            distance, index = self._tracked_query(queries64, max_distance, clouds.cpu(), bounds)
        else:
            distance = np.full(queries.shape[:2], np.inf)
            index = np.full(queries.shape[:2], -1, dtype=np.int64)
            queries_np = queries64.numpy()
            for row, cloud in enumerate(clouds.tolist()):
                tree = self._trees[cloud]
                if tree is None:
                    continue
                found_distance, found = _search(tree, queries_np[row], 1, bounds[row], max_distance)
                hit = found < tree.n
                index[row, hit] = self._valid_indices[cloud][found[hit]]
                distance[row, hit] = found_distance[hit]
            distance, index = torch.from_numpy(distance), torch.from_numpy(index)
        return (
            distance.to(device=queries.device, dtype=queries.dtype),
            index.to(queries.device),
        )

    def _tracked_query(
        self, queries: Tensor, max_distance: float, clouds: Tensor, bounds: np.ndarray
    ) -> tuple[Tensor, Tensor]:
        """Distances and cloud indices (A, N) of the nearest target point of float64 CPU
        queries (A, N, 3), searching only the queries whose last search no longer proves it.

        A tracked search costs two neighbours per query; when most queries of a cloud move too
        far between calls for it to pay (point-to-point ICP converges slowly), its following
        calls search plainly for one neighbour, for twice as many calls each time, before
        trying again.
        """
        count = queries.shape[1]
        if self._tracks is None or self._tracks.nearest.shape[1] != count:
            self._tracks = _Tracks.empty(self.points.shape[0], count)
        tracks = self._tracks
        every = clouds.numel() == tracks.nearest.shape[0] and bool(
            (clouds == torch.arange(clouds.numel())).all()
        )
        pick = (lambda value: value) if every else (lambda value: value.index_select(0, clouds))
        nearest = pick(tracks.nearest).clone()
        moved = torch.linalg.vector_norm(queries - pick(tracks.reference), dim=-1)
        known = nearest >= 0
        stale = ~known | ~(moved < pick(tracks.margin))
        stale_counts = stale.sum(-1).tolist()
        any_known = known.any(-1).tolist()
        queries_np, nearest_np, stale_np = queries.numpy(), nearest.numpy(), stale.numpy()
        reference_np, margin_np = tracks.reference.numpy(), tracks.margin.numpy()
        tracked_np = tracks.nearest.numpy()
        for row, cloud in enumerate(clouds.tolist()):
            tree = self._trees[cloud]
            if stale_counts[row] == 0 or tree is None:
                continue
            points, bound = queries_np[row], bounds[row]
            plain = tracks.plain_calls[cloud] > 0
            if plain:
                tracks.plain_calls[cloud] -= 1
            elif any_known[row] and stale_counts[row] > _TRACK_STALE_SHARE * count:
                tracks.backoff[cloud] = max(1, 2 * tracks.backoff[cloud])
                tracks.plain_calls[cloud] = tracks.backoff[cloud] - 1
                tracked_np[cloud] = -1
                plain = True
            if plain:
                found = _plain_nearest(tree, points, bound, max_distance)
                nearest_np[row] = np.where(found >= 0, self._valid_indices[cloud][found], -1)
                continue
            if any_known[row]:
                tracks.backoff[cloud] = 0
            searched = np.flatnonzero(stale_np[row])
            found_distance, found = _search(tree, points[searched], 2, bound, max_distance)
            first = found[:, 0] < tree.n
            # Every other point is at least the second distance away, or the search bound when
            # no second point was found within it.
            reach = np.where(found_distance[:, 0] < bound, bound, max_distance)
            second = np.where(found[:, 1] < tree.n, found_distance[:, 1], reach)
            cloud_index = np.where(first, self._valid_indices[cloud][found[:, 0] % tree.n], -1)
            reference_np[cloud, searched] = points[searched]
            tracked_np[cloud, searched] = cloud_index
            margin_np[cloud, searched] = np.where(first, 0.5 * (second - found_distance[:, 0]), 0.0)
            nearest_np[row, searched] = cloud_index
        size = self._points64.shape[1]
        rows = (clouds.unsqueeze(-1) * size + nearest.clamp(min=0)).reshape(-1)
        paired = self._points64.reshape(-1, 3).index_select(0, rows).view_as(queries)
        distance = torch.linalg.vector_norm(queries - paired, dim=-1)
        hit = (nearest >= 0) & (distance < max_distance)  # cKDTree's bound is strict too
        return distance.masked_fill(~hit, math.inf), nearest.masked_fill(~hit, -1)

    def _query_brute_force(self, queries: Tensor, clouds: Tensor) -> Tensor:
        centred = queries - self._centre[clouds]
        points, norms = self._centred[clouds], self._norms[clouds]
        rows = max(1, self.chunk_elements // max(1, points.shape[0] * points.shape[1]))
        index = torch.cat(
            [
                _ranking_distances(chunk, points, norms).argmin(-1)
                for chunk in centred.split(rows, dim=1)
            ],
            dim=1,
        )
        has_points = self.valid[clouds].any(-1, keepdim=True)
        return index.masked_fill(~has_points, -1)


def spatially_coherent_order(points: Tensor, mask: Tensor | None = None) -> Tensor:
    """A permutation of each cloud that lists nearby points next to each other.

    KD-tree queries issued in this order walk the same branches one after another, which keeps
    them in cache: about a quarter faster for 10,000 points than a random order.

    Args:
        points: clouds, shape (B, N, 3).
        mask: valid points, shape (B, N), bool; invalid points go last. None means all valid.

    Returns:
        Indices, shape (B, N), int64: ``points[b, order[b]]`` is cloud b reordered.
    """
    valid = _check_cloud("points", points, mask)
    points_np = points.detach().cpu().double().numpy()
    order = np.empty(points.shape[:2], dtype=np.int64)
    for row, (cloud, keep) in enumerate(zip(points_np, valid.cpu().numpy())):
        kept = np.flatnonzero(keep)
        leaves = cKDTree(cloud[kept]).indices if kept.size else kept
        order[row] = np.concatenate([kept[leaves], np.flatnonzero(~keep)])
    return torch.from_numpy(order).to(points.device)


def knn(
    points: Tensor,
    k: int,
    mask: Tensor | None = None,
    method: str = "auto",
    chunk_elements: int = DEFAULT_CHUNK_ELEMENTS,
) -> tuple[Tensor, Tensor]:
    """The ``k`` nearest neighbours of every point within its own cloud, the point itself included.

    Args:
        points: clouds, shape (..., N, 3).
        k: number of neighbours, at least 1.
        mask: valid points, shape (..., N), bool; invalid points are never neighbours and get no
            neighbours themselves. None means all points are valid.
        method: ``"auto"``, ``"kdtree"`` or ``"brute_force"``.
        chunk_elements: the most distances the brute force holds at once.

    Returns:
        - distance: shape (..., N, k), ascending, inf where fewer than ``k`` valid points exist.
        - index: shape (..., N, k), int64 indices into the cloud, -1 where missing.

    Convention:
        As open3d's KNN search, a point is its own first neighbour (distance 0).
    """
    if not isinstance(points, Tensor) or points.ndim < 2 or points.shape[-1] != 3:
        shape = tuple(points.shape) if isinstance(points, Tensor) else type(points).__name__
        raise ValueError(f"points: expected a tensor of shape (..., N, 3), got {shape}")
    if int(k) < 1:
        raise ValueError(f"k: expected a positive integer, got {k}")
    k = int(k)
    lead, count = points.shape[:-2], points.shape[-2]
    if mask is not None and mask.shape != points.shape[:-1]:
        raise ValueError(
            f"mask: expected shape {tuple(points.shape[:-1])}, got {tuple(mask.shape)}"
        )
    flat = points.reshape(-1, count, 3)
    flat_mask = None if mask is None else mask.reshape(-1, count)
    valid = _check_cloud("points", flat, flat_mask)
    flat = torch.where(valid.unsqueeze(-1), flat, 0.0)
    engine = resolve_neighbor_search(method, points.device)
    if engine == "kdtree":
        index = _knn_kdtree(flat, valid, k)
    else:
        index = _knn_brute_force(flat, valid, k, _check_chunk(chunk_elements))
    index = index.masked_fill(~valid.unsqueeze(-1), -1)
    found = index >= 0
    batch = torch.arange(flat.shape[0], device=points.device).view(-1, 1, 1)
    neighbours = flat[batch, index.clamp(min=0)]
    distance = torch.linalg.vector_norm(flat.unsqueeze(-2) - neighbours, dim=-1)
    distance = distance.masked_fill(~found, math.inf)
    distance, order = distance.sort(dim=-1)
    index = index.gather(-1, order)
    return distance.reshape(*lead, count, k), index.reshape(*lead, count, k)


def _knn_kdtree(points: Tensor, valid: Tensor, k: int) -> Tensor:
    points_np = points.detach().cpu().double().numpy()
    valid_np = valid.cpu().numpy()
    index = np.full((*points.shape[:2], k), -1, dtype=np.int64)
    for row, (cloud, keep) in enumerate(zip(points_np, valid_np)):
        kept = np.flatnonzero(keep)
        if kept.size == 0:
            continue
        tree = cKDTree(cloud[kept], balanced_tree=False, compact_nodes=False)
        _, found = tree.query(cloud[kept], k=k, workers=torch.get_num_threads())
        found = np.asarray(found).reshape(kept.size, k)
        hit = found < tree.n
        rows = np.full((kept.size, k), -1, dtype=np.int64)
        rows[hit] = kept[found[hit]]
        index[row, kept] = rows
    return torch.from_numpy(index).to(points.device)


def _knn_brute_force(points: Tensor, valid: Tensor, k: int, chunk_elements: int) -> Tensor:
    _, centred, norms = _centred(points, valid)
    width = min(k, points.shape[1])
    rows = max(1, chunk_elements // max(1, points.shape[0] * points.shape[1]))
    chunks = []
    for chunk in centred.split(rows, dim=1):
        ranking = _ranking_distances(chunk, centred, norms)
        score, index = ranking.topk(width, dim=-1, largest=False)
        chunks.append(index.masked_fill(torch.isinf(score), -1))
    index = torch.cat(chunks, dim=1)
    if width < k:
        index = torch.nn.functional.pad(index, (0, k - width), value=-1)
    return index
