"""Pose errors: rotation and translation errors with symmetry, ADD, ADD-S and their accuracies.

The definitions are those of the BOP toolkit and of PoseCNN / YCB-Video.
Every error takes any number of leading batch dimensions and returns them.

Convention:
    - Units are metres and radians; thresholds that are usually quoted in degrees and centimetres
      (:func:`within`) take those units explicitly in their argument names.
    - A pose maps an object-frame point ``p`` to the camera frame as ``R p + t``.
    - Symmetries act in the object frame: the pose ``(R, t)`` is indistinguishable from
      ``(R S_R, R S_t + t)`` for each symmetry transform ``S`` (see
      :mod:`posenet.geometry.symmetry`).
    - A failed fit is passed as a non-finite estimate (NaN or inf anywhere in ``R_est`` or
      ``t_est``); its error is ``inf``, so that every accuracy and recall counts it as a miss.
      Ground truths and model points must be finite.
"""

from __future__ import annotations

import math

import torch
from torch import Tensor

from posenet.geometry.rotations import geodesic_distance
from posenet.geometry.symmetry import Symmetry, stack_symmetries
from posenet.metrics.validation import check_finite, check_pose_arguments, check_shape

__all__ = [
    "add",
    "add_s",
    "add_s_auc",
    "add_s_recall",
    "adds",
    "rotation_error",
    "symmetric_rotation_error",
    "translation_error",
    "within",
]

# Bound on the number of pairwise distances held at once by the nearest-neighbour search of ADD-S
# (2**24 float32 values are 64 MiB).
_MAX_PAIRWISE = 2**24


def _mark_failed(error: Tensor, finite: Tensor) -> Tensor:
    """``error`` where the estimate is finite, inf (a miss) where it failed."""
    return torch.where(finite, error, torch.full_like(error, math.inf))


def _vector_angle(u: Tensor, v: Tensor) -> Tensor:
    # atan2 of the sine and cosine is accurate at 0 and pi, where acos of the dot product is not.
    return torch.atan2(torch.linalg.vector_norm(torch.linalg.cross(u, v), dim=-1), (u * v).sum(-1))


def symmetric_rotation_error(
    R_est: Tensor,
    R_gt: Tensor,
    axis: Tensor | None = None,
    rotations: Tensor | None = None,
) -> Tensor:
    """Rotation error in radians under per-element symmetries given as tensors.

    The error is the smallest geodesic angle between ``R_est`` and a symmetric equivalent
    ``R_gt @ C @ D`` of the ground truth, with ``D`` one of ``rotations`` and ``C`` any rotation
    about ``axis``. Over a continuous axis this minimum has a closed form: the angle between the
    rotated axes ``R_gt a`` and ``R_est D^T a`` (for ``rotations`` the identity only, the angle
    between the symmetry axes of the two poses, as the NOCS benchmark defines it).

    Args:
        R_est: estimated rotations, shape (..., 3, 3).
        R_gt: ground-truth rotations, shape (..., 3, 3).
        axis: unit continuous symmetry axis in the object frame per element, shape (..., 3);
            zero rows (or None) mean no continuous symmetry.
        rotations: discrete symmetry rotations including the identity, shape (..., K, 3, 3);
            None means the identity only. :func:`posenet.geometry.symmetry.stack_symmetries`
            builds ``axis`` and ``rotations`` from a list of :class:`Symmetry`.

    Returns:
        the rotation error in radians, in [0, pi], shape (...); ``inf`` where ``R_est`` is not
        finite.
    """
    check_shape(R_est, "R_est", (3, 3))
    check_shape(R_gt, "R_gt", (3, 3))
    check_finite(R_gt, "R_gt")
    if rotations is None:
        rotations = torch.eye(3, dtype=R_gt.dtype, device=R_gt.device).expand(1, 3, 3)
    check_shape(rotations, "rotations", (3, 3))
    if rotations.dim() < 3:
        raise ValueError(f"rotations: expected shape (..., K, 3, 3), got {tuple(rotations.shape)}")
    check_finite(rotations, "rotations")
    rotations = rotations.to(R_gt)
    finite = R_est.isfinite().flatten(-2).all(-1)
    est = torch.where(finite[..., None, None], R_est, torch.eye(3).to(R_est))
    est_k, gt_k = est.unsqueeze(-3), R_gt.unsqueeze(-3)
    error = geodesic_distance(est_k, gt_k @ rotations).amin(-1)
    if axis is not None:
        check_shape(axis, "axis", (3,))
        check_finite(axis, "axis")
        norm = torch.linalg.vector_norm(axis, dim=-1, keepdim=True)
        a = (axis / norm.clamp_min(1e-12)).to(R_gt)
        a_gt = (R_gt @ a.unsqueeze(-1)).squeeze(-1).unsqueeze(-2)  # (..., 1, 3)
        # R_est D^T a for every discrete rotation D: (..., K, 3)
        a_est = (est_k @ rotations.transpose(-1, -2) @ a[..., None, :, None]).squeeze(-1)
        axis_error = _vector_angle(a_gt, a_est).amin(-1)
        error = torch.where(norm.squeeze(-1) > 0.5, axis_error, error)
    return _mark_failed(*torch.broadcast_tensors(error, finite))


def rotation_error(R_est: Tensor, R_gt: Tensor, symmetry: Symmetry | None = None) -> Tensor:
    """Rotation error in radians, the smallest over the object's symmetries.

    Without symmetry this is the geodesic angle of ``R_est R_gt^T`` (BOP's ``re``, computed in a
    form that is stable near 0 and pi instead of an unclipped arccos). With a continuous axis it
    is the angle between the axis as rotated by each pose; with discrete symmetries the minimum
    over the symmetry's rotations. See :func:`symmetric_rotation_error`.

    Args:
        R_est: estimated rotations, shape (..., 3, 3).
        R_gt: ground-truth rotations, shape (..., 3, 3).
        symmetry: the object's symmetry, shared by the whole batch; None means none.

    Returns:
        the rotation error in radians, in [0, pi], shape (...); ``inf`` where ``R_est`` is not
        finite.

    Example:
        >>> R = torch.eye(3, dtype=torch.float64)
        >>> float(rotation_error(R, R))
        0.0
    """
    if symmetry is not None and not isinstance(symmetry, Symmetry):
        raise ValueError(f"symmetry: expected a Symmetry or None, got {type(symmetry).__name__}")
    if symmetry is None or symmetry.kind == "none":
        return symmetric_rotation_error(R_est, R_gt)
    axis, rotations = stack_symmetries([symmetry], dtype=R_gt.dtype, device=R_gt.device)
    axis = axis[0] if symmetry.axis is not None else None
    return symmetric_rotation_error(R_est, R_gt, axis, rotations[0])


def translation_error(t_est: Tensor, t_gt: Tensor) -> Tensor:
    """Euclidean distance between translations, metres (BOP's ``te``).

    Args:
        t_est: estimated translations, shape (..., 3).
        t_gt: ground-truth translations, shape (..., 3).

    Returns:
        the distance, shape (...); ``inf`` where ``t_est`` is not finite.
    """
    check_shape(t_est, "t_est", (3,))
    check_shape(t_gt, "t_gt", (3,))
    check_finite(t_gt, "t_gt")
    error = torch.linalg.vector_norm(torch.nan_to_num(t_est) - t_gt, dim=-1)
    return _mark_failed(error, t_est.isfinite().all(-1).expand_as(error))


def add(R_est: Tensor, t_est: Tensor, R_gt: Tensor, t_gt: Tensor, points: Tensor) -> Tensor:
    """Average distance of model points (ADD, Hinterstoisser et al. 2012).

    ``mean_x || (R_est x + t_est) - (R_gt x + t_gt) ||``.

    Args:
        R_est: estimated rotations, shape (..., 3, 3).
        t_est: estimated translations, metres, shape (..., 3).
        R_gt: ground-truth rotations, shape (..., 3, 3).
        t_gt: ground-truth translations, metres, shape (..., 3).
        points: model points in the object frame, metres, shape (..., N, 3) (for example
            ``(N, 3)`` shared by the batch).

    Returns:
        the error in metres, shape (...); ``inf`` where the estimate is not finite.
    """
    finite, R_safe, t_safe = check_pose_arguments(R_est, t_est, R_gt, t_gt, points)
    offset = points @ (R_safe - R_gt).transpose(-1, -2) + (t_safe - t_gt).unsqueeze(-2)
    return _mark_failed(torch.linalg.vector_norm(offset, dim=-1).mean(-1), finite)


def _nearest_distance(queries: Tensor, points: Tensor) -> Tensor:
    """Exact distance from each query (..., Q, 3) to its nearest point (..., N, 3), chunked so
    that at most ``_MAX_PAIRWISE`` distances exist at once; returns (..., Q)."""
    batch = torch.broadcast_shapes(queries.shape[:-2], points.shape[:-2])
    queries = queries.expand(*batch, *queries.shape[-2:])
    points = points.expand(*batch, *points.shape[-2:])
    per_query = max(1, math.prod(batch) * points.shape[-2])
    chunk = max(1, _MAX_PAIRWISE // per_query)
    nearest = []
    for start in range(0, queries.shape[-2], chunk):
        # The matrix-product form of cdist loses about sqrt(eps) * |x| to cancellation; the direct
        # form keeps ADD-S of a perfect estimate at zero.
        d = torch.cdist(
            queries[..., start : start + chunk, :],
            points,
            compute_mode="donot_use_mm_for_euclid_dist",
        )
        nearest.append(d.amin(-1))
    return torch.cat(nearest, dim=-1)


def adds(R_est: Tensor, t_est: Tensor, R_gt: Tensor, t_gt: Tensor, points: Tensor) -> Tensor:
    """Average distance to the closest model point (ADD-S, also called ADI).

    ``mean_x min_y || (R_gt x + t_gt) - (R_est y + t_est) ||``: for every ground-truth-posed
    point, the distance to the nearest estimate-posed point. The search is exact (brute force in
    bounded chunks); as distances are invariant to rigid motion it runs in the estimate's object
    frame, between ``R_est^T (R_gt x + t_gt - t_est)`` and the model points.

    Args:
        R_est: estimated rotations, shape (..., 3, 3).
        t_est: estimated translations, metres, shape (..., 3).
        R_gt: ground-truth rotations, shape (..., 3, 3).
        t_gt: ground-truth translations, metres, shape (..., 3).
        points: model points in the object frame, metres, shape (..., N, 3).

    Returns:
        the error in metres, shape (...); ``inf`` where the estimate is not finite.
    """
    finite, R_safe, t_safe = check_pose_arguments(R_est, t_est, R_gt, t_gt, points)
    relative = R_safe.transpose(-1, -2) @ R_gt
    offset = (R_safe.transpose(-1, -2) @ (t_gt - t_safe).unsqueeze(-1)).squeeze(-1)
    queries = points @ relative.transpose(-1, -2) + offset.unsqueeze(-2)
    return _mark_failed(_nearest_distance(queries, points).mean(-1), finite)


def add_s(
    R_est: Tensor,
    t_est: Tensor,
    R_gt: Tensor,
    t_gt: Tensor,
    points: Tensor,
    symmetry: Symmetry | bool | Tensor,
) -> Tensor:
    """ADD(-S): ADD-S for symmetric objects, ADD otherwise.

    Args:
        R_est: estimated rotations, shape (..., 3, 3).
        t_est: estimated translations, metres, shape (..., 3).
        R_gt: ground-truth rotations, shape (..., 3, 3).
        t_gt: ground-truth translations, metres, shape (..., 3).
        points: model points in the object frame, metres, shape (..., N, 3).
        symmetry: the object's :class:`Symmetry` (symmetric unless its kind is ``"none"``), a
            bool for the whole batch, or a bool tensor broadcastable to (...) per element.

    Returns:
        the error in metres, shape (...); ``inf`` where the estimate is not finite.
    """
    if isinstance(symmetry, Symmetry):
        symmetric: bool | Tensor = symmetry.kind != "none"
    elif isinstance(symmetry, bool | Tensor):
        symmetric = symmetry
    else:
        raise ValueError(
            f"symmetry: expected a Symmetry, a bool or a bool tensor, got {type(symmetry).__name__}"
        )
    if isinstance(symmetric, bool):
        metric = adds if symmetric else add
        return metric(R_est, t_est, R_gt, t_gt, points)
    if symmetric.dtype != torch.bool:
        raise ValueError(f"symmetry: expected a bool tensor, got dtype {symmetric.dtype}")
    return torch.where(
        symmetric.to(R_gt.device),
        adds(R_est, t_est, R_gt, t_gt, points),
        add(R_est, t_est, R_gt, t_gt, points),
    )


def within(
    rotation_errors: Tensor,
    translation_errors: Tensor,
    degrees: float,
    centimetres: float,
) -> Tensor:
    """Whether poses are within ``degrees`` and ``centimetres`` (the "n deg, m cm" criterion).

    Args:
        rotation_errors: rotation errors in radians, shape (...).
        translation_errors: translation errors in metres, shape broadcastable with (...).
        degrees: rotation threshold in degrees.
        centimetres: translation threshold in centimetres.

    Returns:
        bool tensor, shape (...): ``rotation_error < degrees`` and
        ``translation_error < centimetres`` (strict, as BOP); NaN and inf errors are False.

    Example:
        >>> within(torch.tensor([0.01, 0.2]), torch.tensor([0.01, 0.01]), 5.0, 5.0)
        tensor([ True, False])
    """
    for value, name in ((degrees, "degrees"), (centimetres, "centimetres")):
        if not math.isfinite(value) or value <= 0:
            raise ValueError(f"{name}: expected a positive finite threshold, got {value}")
    return (rotation_errors < math.radians(degrees)) & (translation_errors < centimetres / 100.0)


def add_s_recall(errors: Tensor, diameters: Tensor | float, fraction: float = 0.1) -> Tensor:
    """Share of ADD(-S) errors below ``fraction`` times the object diameter (ADD(-S)@0.1d).

    Args:
        errors: ADD(-S) errors in metres, one per ground-truth object, shape (...). Objects
            without an estimate, or with a failed one, enter as ``inf``.
        diameters: object diameters in metres, broadcastable to ``errors``.
        fraction: the threshold as a fraction of the diameter.

    Returns:
        the recall in [0, 1], a scalar tensor.
    """
    if errors.numel() == 0:
        raise ValueError("errors: expected at least one error, got an empty tensor")
    if not 0 < fraction:
        raise ValueError(f"fraction: expected a positive fraction of the diameter, got {fraction}")
    diameters = torch.as_tensor(diameters, dtype=errors.dtype, device=errors.device)
    if not bool((diameters > 0).all()) or not bool(torch.isfinite(diameters).all()):
        raise ValueError("diameters: expected positive finite diameters")
    correct = errors < fraction * diameters
    return correct.to(errors.dtype).mean()


def add_s_auc(errors: Tensor, max_threshold: float = 0.1) -> Tensor:
    """Area under the ADD(-S) accuracy-threshold curve from 0 to ``max_threshold``, normalised.

    PoseCNN / YCB-Video's AUC: the accuracy ``acc(d)`` (share of errors below ``d``) integrated
    over ``d`` in [0, max_threshold] and divided by ``max_threshold``. For a step curve the
    integral is exact: ``mean_i max(0, 1 - e_i / max_threshold)``. (The YCB-Video toolbox sums
    the curve with right end points, which adds ``e_max / (n max_threshold)`` with ``e_max`` the
    largest error below the threshold, at most ``1 / n``.)

    Args:
        errors: ADD(-S) errors in metres, one per ground-truth object, shape (N,) or any shape.
            Failed or missing estimates enter as ``inf`` (or NaN) and contribute 0.
        max_threshold: the largest threshold, metres (10 cm by default).

    Returns:
        the AUC in [0, 1], a scalar tensor.
    """
    if errors.numel() == 0:
        raise ValueError("errors: expected at least one error, got an empty tensor")
    if not math.isfinite(max_threshold) or max_threshold <= 0:
        raise ValueError(f"max_threshold: expected a positive distance, got {max_threshold}")
    if bool((errors < 0).any()):
        raise ValueError("errors: expected non-negative distances, got negative values")
    area = (1.0 - errors / max_threshold).clamp(min=0.0)
    return torch.nan_to_num(area, nan=0.0).mean()
