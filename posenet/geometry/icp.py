"""Iterative closest point: point-to-point, point-to-plane and generalized ICP, batched.

:func:`icp` refines the rigid transform that maps a source cloud onto a target cloud. It runs
either a torch implementation, batched over many clouds at once (``backend="torch"``), or open3d's
``open3d.pipelines.registration`` on the same inputs (``backend="open3d"``), and both return an
:class:`IcpResult`.

Each iteration pairs every source point with its nearest target point (a KD-tree per target on
the CPU, chunked brute force on GPUs, see :mod:`posenet.geometry.neighbors`), drops pairs farther
apart than ``max_correspondence_distance`` and solves for an update of the transform. On the CPU
the search is tracked across iterations: a source point whose pair is proven unchanged (it moved
by less than half the gap to its second-nearest target point) is not searched again, which makes
the iterations near convergence almost free of search.

- ``point_to_point``: the rigid transform minimising ``sum |R p + t - q|^2`` (Kabsch, Besl and
  McKay 1992), in closed form by SVD.
- ``point_to_plane``: ``sum ((R p + t - q) . n_q)^2`` (Chen and Medioni 1992), linearised in
  the rotation and solved as 6x6 normal equations. Target normals are estimated when not given.
- ``plane_to_plane``: generalized ICP (Segal, Haehnel and Thrun 2009). Every point carries the
  covariance of a plane, ``C = I - (1 - epsilon) n n^T`` (eigenvalues ``(epsilon, 1, 1)``, with the
  small one along the normal, as open3d), and the update minimises
  ``sum d^T (C_q + R C_p R^T)^-1 d`` with ``d = R p + t - q`` by one Gauss-Newton step on se(3).

Convention:
    ``transform`` is a 4x4 ``[R t; 0 1]`` mapping source points onto the target:
    ``x_target ~ R x_source + t``. The metrics follow open3d: ``fitness`` is the share of valid
    source points paired within ``max_correspondence_distance`` and ``rmse`` the root mean square
    distance of those pairs (0 where there are none), both at the final transform. Iteration
    stops, as open3d's ``ICPConvergenceCriteria``, once both fitness and rmse change by less than
    ``tolerance`` in one iteration (open3d calls the thresholds relative_fitness and relative_rmse
    but compares absolute changes; so does posenet, so that both backends stop together).
"""

from __future__ import annotations

import functools
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from torch import Tensor

from posenet.geometry.checks import (
    RIGID_TOLERANCE,
    as_tensor,
    is_rigid_transform,
    last_row_error,
    orthogonality_error,
)
from posenet.geometry.neighbors import (
    DEFAULT_CHUNK_ELEMENTS,
    NearestNeighbors,
    knn,
    resolve_neighbor_search,
    spatially_coherent_order,
)

__all__ = ["ICP_BACKENDS", "ICP_METHODS", "IcpResult", "estimate_normals", "icp"]

ICP_METHODS = ("point_to_point", "point_to_plane", "plane_to_plane")
ICP_BACKENDS = ("torch", "open3d")

# Points a cloud needs, and pairs an update needs: a rigid fit is fixed by 3 points, while each
# point-to-plane pair constrains one of the 6 degrees of freedom only.
_MIN_POINTS = {"point_to_point": 3, "point_to_plane": 6, "plane_to_plane": 3}
# Directions of the 6x6 normal equations weaker than this share of the strongest are left
# unchanged (pseudo-inverse): a rotationally symmetric object (can, bottle, bowl) does not
# constrain the rotation about its axis, and a plain solve would spin it at random.
_RELATIVE_EIGENVALUE_FLOOR = 1e-10
# The KD-tree first looks for each pair within this many times the previous iteration's rmse.
_TYPICAL_DISTANCE_RMSE = 2.0

CloudInput = Tensor | np.ndarray | Sequence[Tensor | np.ndarray]


@dataclass(frozen=True)
class IcpResult:
    """The outcome of :func:`icp`, one entry per cloud pair.

    Attributes:
        transform: rigid transforms mapping source onto target, shape (..., 4, 4).
        rmse: root mean square distance of the kept pairs at ``transform``, metres, shape (...).
        fitness: share of valid source points with a pair within the max distance, shape (...).
        iterations: number of updates applied, shape (...), int64.
        converged: True where the stop criterion was met within ``max_iterations``; False where
            the iteration limit was reached or an update could not be computed because too few
            pairs were within the max distance (check ``fitness``), shape (...), bool.
    """

    transform: Tensor
    rmse: Tensor
    fitness: Tensor
    iterations: Tensor
    converged: Tensor


@dataclass(frozen=True)
class _Problem:
    """Validated inputs of :func:`icp`, flattened to B cloud pairs and padded to N and M points."""

    source: Tensor  # (B, N, 3)
    source_valid: Tensor  # (B, N)
    target: Tensor  # (B, M, 3)
    target_valid: Tensor  # (B, M)
    init: Tensor  # (B, 4, 4)
    source_normals: Tensor | None  # (B, N, 3), plane_to_plane only
    target_normals: Tensor | None  # (B, M, 3), point_to_plane and plane_to_plane
    method: str
    max_iterations: int
    max_distance: float
    tolerance: float
    epsilon: float


def _to_tensor(name: str, value: Tensor | np.ndarray, device: torch.device | None) -> Tensor:
    value = as_tensor(value, name)
    return value if device is None else value.to(device)


def _batch_clouds(
    name: str, value: CloudInput, mask: Tensor | None, device: torch.device | None
) -> tuple[Tensor, Tensor]:
    """Points (..., N, 3) and a valid mask (..., N); a sequence of clouds is padded to (B, N, 3)."""
    if isinstance(value, Sequence):
        clouds = [_to_tensor(f"{name}[{i}]", c, device) for i, c in enumerate(value)]
        if not clouds:
            raise ValueError(f"{name}: expected at least one cloud, got an empty sequence")
        for i, cloud in enumerate(clouds):
            if cloud.ndim != 2 or cloud.shape[-1] != 3:
                raise ValueError(f"{name}[{i}]: expected shape (N, 3), got {tuple(cloud.shape)}")
        if mask is not None:
            raise ValueError(f"{name}_mask: not accepted with a sequence of clouds (pad instead)")
        size = max(c.shape[0] for c in clouds)
        dtype = functools.reduce(torch.promote_types, (c.dtype for c in clouds))
        points = torch.zeros(len(clouds), size, 3, dtype=dtype, device=clouds[0].device)
        valid = torch.zeros(len(clouds), size, dtype=torch.bool, device=clouds[0].device)
        for i, cloud in enumerate(clouds):
            points[i, : cloud.shape[0]] = cloud.to(dtype=dtype, device=points.device)
            valid[i, : cloud.shape[0]] = True
        return points, valid
    points = _to_tensor(name, value, device)
    if points.ndim < 2 or points.shape[-1] != 3:
        raise ValueError(f"{name}: expected shape (..., N, 3), got {tuple(points.shape)}")
    if mask is None:
        return points, torch.ones(points.shape[:-1], dtype=torch.bool, device=points.device)
    mask = _to_tensor(f"{name}_mask", mask, points.device)
    if mask.dtype != torch.bool or mask.shape != points.shape[:-1]:
        raise ValueError(
            f"{name}_mask: expected a bool tensor of shape {tuple(points.shape[:-1])}, "
            f"got {mask.dtype} {tuple(mask.shape)}"
        )
    return points, mask


def _check_floating(name: str, points: Tensor) -> None:
    if not points.is_floating_point():
        raise ValueError(f"{name}: expected floating point values, got {points.dtype}")


def _check_finite(name: str, points: Tensor, valid: Tensor) -> None:
    bad = ~torch.isfinite(points).all(-1) & valid
    if bad.any():
        raise ValueError(f"{name}: contains NaN or infinite values ({int(bad.sum())} points)")


def _check_counts(name: str, valid: Tensor, minimum: int, method: str) -> None:
    counts = valid.sum(-1).reshape(-1)
    if counts.numel() == 0:
        raise ValueError(f"{name}: expected at least one cloud, got an empty batch")
    low = int(counts.argmin())
    if int(counts[low]) < minimum:
        raise ValueError(
            f"{name}: {method} needs at least {minimum} valid points per cloud, "
            f"cloud {low} has {int(counts[low])}"
        )


def _check_normals(
    name: str, normals: CloudInput | None, points: Tensor, valid: Tensor, dtype: torch.dtype
) -> Tensor | None:
    """Given normals as unit vectors shaped like their cloud (zero on padding), or None."""
    if normals is None:
        return None
    normals, _ = _batch_clouds(name, normals, None, points.device)
    if normals.shape != points.shape:
        raise ValueError(
            f"{name}: expected the shape of its cloud {tuple(points.shape)}, "
            f"got {tuple(normals.shape)}"
        )
    _check_floating(name, normals)
    _check_finite(name, normals, valid)
    normals = normals.to(dtype)
    norm = torch.linalg.vector_norm(normals, dim=-1, keepdim=True)
    if ((norm[..., 0] < 1e-12) & valid).any():
        raise ValueError(f"{name}: contains zero-length normals")
    return torch.where(valid.unsqueeze(-1), normals / norm.clamp(min=1e-12), 0.0)


def _check_init(init: Tensor) -> None:
    if init.ndim < 2 or init.shape[-2:] != (4, 4):
        raise ValueError(f"init: expected shape (..., 4, 4), got {tuple(init.shape)}")
    if not torch.isfinite(init).all():
        raise ValueError("init: contains NaN or infinite values")
    if not is_rigid_transform(init):
        raise ValueError(
            "init: expected rigid transforms [R t; 0 1] with R a rotation (orthonormal, det +1), "
            f"got rotation orthogonality error {orthogonality_error(init[..., :3, :3]):.3g} and "
            f"bottom rows up to {last_row_error(init):.3g} from [0 0 0 1] (tolerance "
            f"{RIGID_TOLERANCE:g})"
        )


def estimate_normals(
    points: Tensor,
    k: int = 20,
    mask: Tensor | None = None,
    neighbor_search: str = "auto",
) -> Tensor:
    """Unit surface normals by principal component analysis of the ``k`` nearest neighbours.

    The normal of a point is the eigenvector of the smallest eigenvalue of the covariance of its
    ``k`` nearest neighbours (itself included), as open3d's ``estimate_normals`` with
    ``KDTreeSearchParamKNN(k)``.

    Args:
        points: clouds, shape (..., N, 3).
        k: neighbourhood size, at least 3; clouds with fewer valid points use all of them.
        mask: valid points, shape (..., N), bool; None means all points are valid. Masked
            points get a zero normal.
        neighbor_search: ``"auto"``, ``"kdtree"`` or ``"brute_force"``.

    Returns:
        Unit normals, shape (..., N, 3), in the dtype of ``points``.

    Convention:
        The sign of each normal is arbitrary (normals are not oriented): point-to-plane distances
        and plane covariances do not depend on it.
    """
    if not isinstance(points, Tensor):
        raise ValueError(f"points: expected a tensor, got {type(points).__name__}")
    points, valid = _batch_clouds("points", points, mask, None)
    _check_floating("points", points)
    _check_finite("points", points, valid)
    points = torch.where(valid.unsqueeze(-1), points, 0.0)
    if int(k) < 3:
        raise ValueError(f"k: expected at least 3 neighbours, got {k}")
    _check_counts("points", valid, 3, "normal estimation")
    _, index = knn(points, min(int(k), points.shape[-2]), valid, neighbor_search)
    found = (index >= 0).unsqueeze(-1)
    flat = points.reshape(-1, points.shape[-2], 3)
    batch = torch.arange(flat.shape[0], device=points.device).view(-1, 1, 1)
    neighbours = flat[batch, index.reshape(flat.shape[0], -1, index.shape[-1]).clamp(min=0)]
    # Offsets from the query point are small, so the covariance keeps its precision in float32.
    offsets = (neighbours.reshape(*index.shape, 3) - points.unsqueeze(-2)) * found
    count = found.sum(-2).clamp(min=1)
    mean = offsets.sum(-2) / count
    scatter = torch.einsum("...ki,...kj->...ij", offsets, offsets) / count.unsqueeze(-1)
    covariance = scatter.double() - mean.double().unsqueeze(-1) * mean.double().unsqueeze(-2)
    _, eigenvectors = torch.linalg.eigh(covariance)
    return torch.where(valid.unsqueeze(-1), eigenvectors[..., 0].to(points.dtype), 0.0)


def _plane_covariances(normals: Tensor, epsilon: float) -> Tensor:
    """``I - (1 - epsilon) n n^T``: the covariance of a plane with normal n, shape (..., 3, 3)."""
    identity = torch.eye(3, dtype=normals.dtype, device=normals.device)
    return identity - (1.0 - epsilon) * normals.unsqueeze(-1) * normals.unsqueeze(-2)


def _skew(vectors: Tensor) -> Tensor:
    x, y, z = vectors.unbind(-1)
    zero = torch.zeros_like(x)
    rows = (zero, -z, y, z, zero, -x, -y, x, zero)
    return torch.stack(rows, dim=-1).reshape(*vectors.shape, 3)


def _rotvec_to_rotmat(rotvec: Tensor) -> Tensor:
    """Rodrigues' formula for rotation vectors (..., 3), float64, shape (..., 3, 3).

    A few fused operations instead of a general conversion: ICP calls it once per iteration, and
    for one cloud its cost is all per-call overhead. Below 1e-4 rad the second order Taylor
    coefficients are exact to float64 precision.
    """
    angle = torch.linalg.vector_norm(rotvec, dim=-1, keepdim=True).unsqueeze(-1)
    small = angle < 1e-4
    squared = angle * angle
    safe = torch.where(small, 1.0, angle)
    sine = torch.where(small, 1.0 - squared / 6.0, torch.sin(safe) / safe)
    cosine = torch.where(small, 0.5 - squared / 24.0, (1.0 - torch.cos(safe)) / (safe * safe))
    skew = _skew(rotvec)
    identity = torch.eye(3, dtype=rotvec.dtype, device=rotvec.device)
    return identity + sine * skew + cosine * (skew @ skew)


def _rigid_from_twist(twist: Tensor) -> Tensor:
    """``[exp([w]x) v; 0 1]`` from a twist ``(w, v)`` of shape (..., 6)."""
    transform = torch.zeros(*twist.shape[:-1], 4, 4, dtype=twist.dtype, device=twist.device)
    transform[..., :3, :3] = _rotvec_to_rotmat(twist[..., :3])
    transform[..., :3, 3] = twist[..., 3:]
    transform[..., 3, 3] = 1.0
    return transform


def _solve_twist(hessian: Tensor, gradient: Tensor) -> Tensor:
    """The least-norm twist solving ``hessian x = -gradient``, shapes (A, 6, 6), (A, 6)."""
    eigenvalues, eigenvectors = torch.linalg.eigh(hessian)
    floor = _RELATIVE_EIGENVALUE_FLOOR * eigenvalues[..., -1:].clamp(min=0.0)
    inverse = torch.where(eigenvalues > floor, 1.0 / eigenvalues.clamp(min=1e-300), 0.0)
    along = (eigenvectors.transpose(-1, -2) @ gradient.unsqueeze(-1)).squeeze(-1)
    return -(eigenvectors @ (inverse * along).unsqueeze(-1)).squeeze(-1)


def _kabsch_update(moved: Tensor, matched: Tensor, weights: Tensor) -> Tensor:
    """Rigid transform minimising ``sum w |R p + t - q|^2``, shape (A, 4, 4).

    A lean closed-form weighted Kabsch: :func:`posenet.geometry.procrustes.umeyama` solves the
    same problem with a differentiable solver and degeneracy checks that cost about seven times
    as much, and ICP calls this once per iteration on every cloud. Collinear pairs do not fix
    the rotation about their line; the SVD then returns one of the equally good rotations.
    """
    total = weights.sum(-1)
    weighted = weights.unsqueeze(-1) * moved
    sum_p, sum_q = weighted.sum(-2), (weights.unsqueeze(-1) * matched).sum(-2)
    cross = (
        weighted.transpose(-1, -2) @ matched
        - sum_p.unsqueeze(-1) * sum_q.unsqueeze(-2) / (total[..., None, None])
    )
    u, _, vh = torch.linalg.svd(cross)
    # The reflection fix: flip the weakest axis when the best orthogonal map is improper.
    improper = torch.linalg.det(u @ vh) < 0
    flip = torch.ones(*cross.shape[:-2], 3, dtype=cross.dtype, device=cross.device)
    flip[..., 2] = torch.where(improper, -1.0, 1.0)
    rotation = (vh.transpose(-1, -2) * flip.unsqueeze(-2)) @ u.transpose(-1, -2)
    transform = torch.zeros(*cross.shape[:-2], 4, 4, dtype=cross.dtype, device=cross.device)
    transform[..., :3, :3] = rotation
    transform[..., :3, 3] = (sum_q - (rotation @ sum_p.unsqueeze(-1)).squeeze(-1)) / total[
        ..., None
    ]
    transform[..., 3, 3] = 1.0
    return transform


def _point_to_plane_update(moved: Tensor, matched: Tensor, normals: Tensor, kept: Tensor) -> Tensor:
    """The linearised point-to-plane step for pairs (A, N, 3) where ``kept`` (A, N), (A, 4, 4).

    Per pair the Jacobian row [p x n, n] and the residual (p - q) . n side by side: one product
    then gives the normal equations (6x6) and the gradient (last column) together. The rows are
    computed in the dtype of the points (float32 halves the cost of the per-pair work, and each
    row is as precise as the points it comes from); their sums, where thousands of terms cancel
    near convergence, are accumulated in float64.
    """
    residual = torch.linalg.vecdot(moved - matched, normals).unsqueeze(-1)
    system = torch.cat([torch.linalg.cross(moved, normals, dim=-1), normals, residual], dim=-1)
    # Rejected pairs contribute nothing: a zero row is their weight of 0.
    system = system.masked_fill(~kept.unsqueeze(-1), 0.0).double()
    products = system.transpose(-1, -2) @ system
    return _rigid_from_twist(_solve_twist(products[..., :6, :6], products[..., :6, 6]))


def _plane_to_plane_update(
    moved: Tensor,
    matched: Tensor,
    source_covariances: Tensor,
    target_covariances: Tensor,
    weights: Tensor,
) -> Tensor:
    information = torch.linalg.inv(source_covariances + target_covariances)
    identity = torch.eye(3, dtype=moved.dtype, device=moved.device).expand(*moved.shape, 3)
    # d(R p + t) / d(w, v) at the identity is [-[p]x, I].
    jacobian = torch.cat([-_skew(moved), identity], dim=-1)
    weighted = information @ jacobian * weights[..., None, None]
    hessian = torch.einsum("anki,ankj->aij", jacobian, weighted)
    gradient = torch.einsum("anki,ank->ai", weighted, moved - matched)
    return _rigid_from_twist(_solve_twist(hessian, gradient))


def _transform_points(transform: Tensor, points: Tensor) -> Tensor:
    # One fused product and sum: on the CPU a batched product with 3-wide matrices costs several
    # elementwise passes' worth.
    return torch.baddbmm(
        transform[..., None, :3, 3], points, transform[..., :3, :3].transpose(-1, -2)
    )


def _gather_points(values: Tensor, clouds: Tensor, index: Tensor) -> Tensor:
    """``values[clouds[a], index[a, n]]`` for values (B, M, C), clouds (A,), index (A, N) >= 0.

    One row selection on the flattened values, cheaper than advanced indexing over two
    dimensions.
    """
    rows = clouds.unsqueeze(-1) * values.shape[-2] + index
    flat = values.reshape(-1, values.shape[-1]).index_select(0, rows.reshape(-1))
    return flat.view(*index.shape, values.shape[-1])


@dataclass(frozen=True)
class _Pairing:
    """Nearest-neighbour pairs of A active clouds at their current transforms."""

    moved: Tensor  # (A, N, 3) source points under the current transform
    index: Tensor  # (A, N) nearest target point, -1 where none within the max distance
    kept: Tensor  # (A, N) valid source points with a pair
    fitness: Tensor  # (A,)
    rmse: Tensor  # (A,)

    def subset(self, keep: Tensor) -> _Pairing:
        if bool(keep.all()):
            return self
        fields = (self.moved, self.index, self.kept, self.fitness, self.rmse)
        return _Pairing(*(field[keep] for field in fields))


def _icp_torch(
    problem: _Problem, neighbor_search: str, chunk_elements: int
) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    source, source_valid = problem.source, problem.source_valid
    target, target_normals = problem.target, problem.target_normals
    source_normals = problem.source_normals
    method, epsilon = problem.method, problem.epsilon
    batch, device = source.shape[0], source.device
    search = NearestNeighbors(target, problem.target_valid, neighbor_search, chunk_elements)
    if search.method == "kdtree":
        # The results are sums over points, so the source order is free; a coherent one makes
        # every KD-tree query cheaper.
        order = spatially_coherent_order(source, source_valid)
        rows = torch.arange(batch, device=device).unsqueeze(-1)
        source, source_valid = source[rows, order], source_valid[rows, order]
        if source_normals is not None:
            source_normals = source_normals[rows, order]
    source_count = source_valid.sum(-1)
    accumulate = torch.float64
    if method == "plane_to_plane":
        target_covariances = _plane_covariances(target_normals.to(accumulate), epsilon)
        source_normals = source_normals.to(accumulate)

    def pair(clouds: Tensor, transform: Tensor, typical_distance: Tensor | None = None) -> _Pairing:
        points = source if clouds.numel() == batch else source.index_select(0, clouds)
        moved = _transform_points(transform.to(source.dtype), points)
        distance, index = search.query(
            moved, problem.max_distance, clouds, typical_distance, track=True
        )
        kept = (index >= 0) & source_valid[clouds]
        pairs = kept.sum(-1)
        squared = torch.where(kept, distance.to(accumulate) ** 2, 0.0).sum(-1)
        rmse = torch.where(pairs > 0, (squared / pairs.clamp(min=1)).sqrt(), 0.0)
        fitness = pairs / source_count[clouds].to(accumulate)
        return _Pairing(moved, index, kept, fitness, rmse)

    def update(clouds: Tensor, rotation: Tensor, pairing: _Pairing) -> Tensor:
        rows, safe = clouds.unsqueeze(-1), pairing.index.clamp(min=0)
        if method == "point_to_plane":
            return _point_to_plane_update(
                pairing.moved,
                _gather_points(target, clouds, safe),
                _gather_points(target_normals, clouds, safe),
                pairing.kept,
            )
        moved = pairing.moved.to(accumulate)
        matched = _gather_points(target, clouds, safe).to(accumulate)
        weights = pairing.kept.to(accumulate)
        if method == "point_to_point":
            return _kabsch_update(moved, matched, weights)
        rotated = source_normals[clouds] @ rotation.transpose(-1, -2)
        return _plane_to_plane_update(
            moved,
            matched,
            _plane_covariances(rotated, epsilon),
            target_covariances[rows, safe],
            weights,
        )

    transform = problem.init.to(accumulate).clone()
    clouds = torch.arange(batch, device=device)
    pairing = pair(clouds, transform)
    fitness, rmse = pairing.fitness.clone(), pairing.rmse.clone()
    iterations = torch.zeros(batch, dtype=torch.int64, device=device)
    converged = torch.zeros(batch, dtype=torch.bool, device=device)
    for _ in range(problem.max_iterations):
        # Clouds left with too few pairs stop where they are, reported as not converged.
        enough = pairing.kept.sum(-1) >= _MIN_POINTS[method]
        clouds, pairing = clouds[enough], pairing.subset(enough)
        if clouds.numel() == 0:
            break
        step = update(clouds, transform[clouds, :3, :3], pairing)
        transform[clouds] = step @ transform[clouds]
        # Most pairs stay within twice the last rmse: a tight first bound for the KD-tree.
        paired = pair(clouds, transform[clouds], _TYPICAL_DISTANCE_RMSE * pairing.rmse)
        done = ((paired.fitness - pairing.fitness).abs() < problem.tolerance) & (
            (paired.rmse - pairing.rmse).abs() < problem.tolerance
        )
        fitness[clouds], rmse[clouds] = paired.fitness, paired.rmse
        iterations[clouds] += 1
        converged[clouds] = done
        clouds, pairing = clouds[~done], paired.subset(~done)
    return transform, rmse, fitness, iterations, converged


def _open3d_registration():
    try:
        from open3d.pipelines import registration
    except (ImportError, OSError) as error:
        raise ImportError(
            "backend='open3d' needs the open3d package and, on Debian, the system library "
            f"libusb-1.0-0: {error}"
        ) from error
    return registration


def _float64_numpy(value: Tensor) -> np.ndarray:
    return value.detach().cpu().double().numpy()


def _open3d_cloud(points: np.ndarray, normals: np.ndarray | None):
    import open3d

    cloud = open3d.geometry.PointCloud(open3d.utility.Vector3dVector(points))
    if normals is not None:
        cloud.normals = open3d.utility.Vector3dVector(normals)
    return cloud


def _icp_open3d(problem: _Problem) -> tuple[Tensor, Tensor, Tensor, Tensor, Tensor]:
    method, tolerance, max_distance = problem.method, problem.tolerance, problem.max_distance
    registration = _open3d_registration()
    if method == "point_to_point":
        estimation = registration.TransformationEstimationPointToPoint(False)
        register = registration.registration_icp
    elif method == "point_to_plane":
        estimation = registration.TransformationEstimationPointToPlane()
        register = registration.registration_icp
    else:
        estimation = registration.TransformationEstimationForGeneralizedICP(problem.epsilon)
        register = registration.registration_generalized_icp
    one_step = registration.ICPConvergenceCriteria(
        relative_fitness=tolerance, relative_rmse=tolerance, max_iteration=1
    )
    batch = problem.source.shape[0]
    transforms = np.zeros((batch, 4, 4))
    metrics = np.zeros((batch, 2))
    iterations = np.zeros(batch, dtype=np.int64)
    converged = np.zeros(batch, dtype=bool)
    for b in range(batch):
        clouds = []
        for points, valid, normals in (
            (problem.source, problem.source_valid, problem.source_normals),
            (problem.target, problem.target_valid, problem.target_normals),
        ):
            keep = valid[b].cpu().numpy()
            clouds.append(
                _open3d_cloud(
                    _float64_numpy(points[b])[keep],
                    None if normals is None else _float64_numpy(normals[b])[keep],
                )
            )
        source_cloud, target_cloud = clouds
        transform = _float64_numpy(problem.init[b])
        result = registration.evaluate_registration(
            source_cloud, target_cloud, max_distance, transform
        )
        # open3d reports neither the iteration count nor convergence, so it runs one iteration
        # per call (each call re-pairs from the transform, so the sequence is open3d's own).
        for _ in range(problem.max_iterations):
            if len(result.correspondence_set) < _MIN_POINTS[method]:
                break
            stepped = register(
                source_cloud, target_cloud, max_distance, transform, estimation, one_step
            )
            iterations[b] += 1
            done = (
                abs(stepped.fitness - result.fitness) < tolerance
                and abs(stepped.inlier_rmse - result.inlier_rmse) < tolerance
            )
            result, transform = stepped, np.asarray(stepped.transformation)
            if done:
                converged[b] = True
                break
        transforms[b] = transform
        metrics[b] = result.inlier_rmse, result.fitness
    outputs = (transforms, metrics[:, 0], metrics[:, 1], iterations, converged)
    return tuple(torch.from_numpy(value).to(problem.source.device) for value in outputs)


def icp(
    source: CloudInput,
    target: CloudInput,
    init: Tensor | np.ndarray | None = None,
    method: str = "point_to_point",
    max_iterations: int = 30,
    max_correspondence_distance: float = 0.05,
    tolerance: float = 1e-6,
    source_normals: CloudInput | None = None,
    target_normals: CloudInput | None = None,
    backend: str = "torch",
    *,
    source_mask: Tensor | None = None,
    target_mask: Tensor | None = None,
    num_neighbors: int = 20,
    epsilon: float = 1e-3,
    neighbor_search: str = "auto",
    chunk_elements: int = DEFAULT_CHUNK_ELEMENTS,
) -> IcpResult:
    """Refine the rigid transform mapping ``source`` onto ``target`` by ICP.

    Args:
        source: source clouds, shape (..., N, 3), or a sequence of (N_i, 3) clouds of different
            sizes (padded internally). Tensors or numpy arrays, metres.
        target: target clouds, shape (..., M, 3), or a sequence of (M_i, 3) clouds. Leading
            dimensions broadcast against those of ``source`` and ``init``.
        init: initial transforms, shape (..., 4, 4), rigid; None means the identity.
        method: ``"point_to_point"``, ``"point_to_plane"`` or ``"plane_to_plane"``.
        max_iterations: the most updates per cloud pair.
        max_correspondence_distance: pairs farther apart than this (metres) are rejected. The
            default of 5 cm suits tabletop objects with initial errors of a few centimetres.
        tolerance: stop once fitness and rmse both change by less than this in one iteration.
        source_normals: normals of the source, shaped like ``source``; used by
            ``plane_to_plane`` and estimated when missing.
        target_normals: normals of the target, shaped like ``target``; used by
            ``point_to_plane`` and ``plane_to_plane`` and estimated when missing.
        backend: ``"torch"`` (batched, any device) or ``"open3d"`` (open3d's registration on the
            CPU in float64, one pair at a time, one open3d call per iteration so that iterations
            and convergence can be reported; time open3d itself by calling it directly).
        source_mask: valid source points, shape (..., N), bool; padding is False.
        target_mask: valid target points, shape (..., M), bool.
        num_neighbors: neighbourhood size for estimating normals (open3d's default 20).
        epsilon: plane covariance eigenvalue along the normal for ``plane_to_plane``.
        neighbor_search: ``"auto"`` (KD-tree on the CPU, brute force elsewhere), ``"kdtree"`` or
            ``"brute_force"``.
        chunk_elements: the most distances the brute-force search holds at once.

    Returns:
        :class:`IcpResult` with leading shape ``(...)`` (``(B,)`` for sequences); transform, rmse
        and fitness in the floating dtype of the inputs, on the device of ``source``.

    Raises:
        ValueError: on wrong shapes, NaN or infinite values, clouds with too few valid points
            (3; 6 for point_to_plane), an init that is not rigid, unknown method, backend or
            neighbour search, or out-of-range parameters.

    Convention:
        ``transform`` maps source onto target (``x_target ~ R x_source + t``). The update is
        applied on the left, ``T <- exp(twist) T``, with the twist linearised around the current
        moved source points. Directions of the normal equations that the data does not constrain
        (the axis of a rotationally symmetric object) are not moved. Not differentiable.

    Example:
        >>> target = torch.rand(500, 3) * 0.1
        >>> shift = torch.eye(4)
        >>> shift[:3, 3] = torch.tensor([0.002, 0.0, 0.0])
        >>> result = icp(target - shift[:3, 3], target)
        >>> bool(torch.allclose(result.transform, shift, atol=1e-5))
        True
    """
    if method not in ICP_METHODS:
        raise ValueError(f"method: expected one of {', '.join(ICP_METHODS)}, got {method!r}")
    if backend not in ICP_BACKENDS:
        raise ValueError(f"backend: expected one of {', '.join(ICP_BACKENDS)}, got {backend!r}")
    if (
        isinstance(max_iterations, bool)
        or int(max_iterations) != max_iterations
        or max_iterations < 0
    ):
        raise ValueError(f"max_iterations: expected a non-negative integer, got {max_iterations!r}")
    if not float(max_correspondence_distance) > 0.0:
        raise ValueError(
            "max_correspondence_distance: expected a positive distance in metres, "
            f"got {max_correspondence_distance!r}"
        )
    if not (math.isfinite(float(tolerance)) and tolerance >= 0.0):
        raise ValueError(f"tolerance: expected a finite non-negative number, got {tolerance!r}")
    if not 0.0 < float(epsilon) <= 1.0:
        raise ValueError(f"epsilon: expected a value in (0, 1], got {epsilon!r}")
    if int(num_neighbors) < 3:
        raise ValueError(f"num_neighbors: expected at least 3, got {num_neighbors!r}")

    source, source_valid = _batch_clouds("source", source, source_mask, None)
    target, target_valid = _batch_clouds("target", target, target_mask, source.device)
    _check_floating("source", source)
    _check_floating("target", target)
    dtype = torch.promote_types(source.dtype, target.dtype)
    device = source.device
    resolve_neighbor_search(neighbor_search, device)
    _check_finite("source", source, source_valid)
    _check_finite("target", target, target_valid)
    minimum = _MIN_POINTS[method]
    _check_counts("source", source_valid, minimum, method)
    _check_counts("target", target_valid, minimum, method)
    # Padding may hold anything; zeros keep it out of every product.
    source = torch.where(source_valid.unsqueeze(-1), source.to(dtype), 0.0)
    target = torch.where(target_valid.unsqueeze(-1), target.to(dtype), 0.0)
    normals = []
    for name, given, needed, points, valid in (
        ("source_normals", source_normals, method == "plane_to_plane", source, source_valid),
        ("target_normals", target_normals, method != "point_to_point", target, target_valid),
    ):
        given = _check_normals(name, given, points, valid, dtype)
        if needed and given is None:
            given = estimate_normals(points, num_neighbors, valid, neighbor_search)
        normals.append(given if needed else None)
    if init is None:
        init = torch.eye(4, dtype=dtype, device=device)
    else:
        init = _to_tensor("init", init, device)
        _check_floating("init", init)
        _check_init(init)

    lead = torch.broadcast_shapes(source.shape[:-2], target.shape[:-2], init.shape[:-2])

    def flatten(value: Tensor | None, tail: int) -> Tensor | None:
        if value is None:
            return None
        shape = value.shape[value.ndim - tail :]
        return value.expand(*lead, *shape).reshape(-1, *shape)

    problem = _Problem(
        source=flatten(source, 2),
        source_valid=flatten(source_valid, 1),
        target=flatten(target, 2),
        target_valid=flatten(target_valid, 1),
        init=flatten(init.to(dtype), 2),
        source_normals=flatten(normals[0], 2),
        target_normals=flatten(normals[1], 2),
        method=method,
        max_iterations=int(max_iterations),
        max_distance=float(max_correspondence_distance),
        tolerance=float(tolerance),
        epsilon=float(epsilon),
    )
    with torch.no_grad():
        if backend == "torch":
            outputs = _icp_torch(problem, neighbor_search, chunk_elements)
        else:
            outputs = _icp_open3d(problem)
    transform, rmse, fitness, iterations, converged = outputs
    return IcpResult(
        transform=transform.to(dtype).reshape(*lead, 4, 4),
        rmse=rmse.to(dtype).reshape(lead),
        fitness=fitness.to(dtype).reshape(lead),
        iterations=iterations.reshape(lead),
        converged=converged.reshape(lead),
    )
