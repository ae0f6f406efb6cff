"""Argument checks shared by the metric modules (shapes, finiteness, failed estimates).

Convention:
    Ground truths and model points must be finite: a non-finite value there is a bug in the
    caller and raises ValueError. Estimates may be non-finite: that is how a failed fit is
    passed, and the metrics give it an infinite error.
"""

from __future__ import annotations

import torch
from torch import Tensor

__all__ = ["check_finite", "check_pose_arguments", "check_shape"]


def check_shape(x: Tensor, name: str, tail: tuple[int, ...]) -> None:
    """Raise ValueError naming ``name`` unless ``x`` is a tensor of shape (..., *tail)."""
    if not isinstance(x, Tensor):
        raise ValueError(f"{name}: expected a torch.Tensor, got {type(x).__name__}")
    if x.dim() < len(tail) or tuple(x.shape[x.dim() - len(tail) :]) != tail:
        expected = ", ".join(["..."] + [str(n) for n in tail])
        raise ValueError(f"{name}: expected shape ({expected}), got {tuple(x.shape)}")


def check_finite(x: Tensor, name: str) -> None:
    """Raise ValueError naming ``name`` if ``x`` holds NaN or inf."""
    if not bool(x.isfinite().all()):
        raise ValueError(f"{name}: expected finite values, got NaN or inf")


def check_pose_arguments(
    R_est: Tensor, t_est: Tensor, R_gt: Tensor, t_gt: Tensor, points: Tensor
) -> tuple[Tensor, Tensor, Tensor]:
    """Check the arguments of a point-based pose error and set failed estimates aside.

    Args:
        R_est: estimated rotations, shape (..., 3, 3), possibly non-finite (failed fits).
        t_est: estimated translations, shape (..., 3), possibly non-finite.
        R_gt: ground-truth rotations, shape (..., 3, 3), finite.
        t_gt: ground-truth translations, shape (..., 3), finite.
        points: model points, shape (..., N, 3) with N >= 1, finite.

    Returns:
        ``finite`` (bool, the broadcast batch shape (...)) marking the usable estimates, and the
        estimate with each failed entry replaced by the ground truth (``R_safe`` (..., 3, 3),
        ``t_safe`` (..., 3)), so that the computation stays finite; the caller sets the error of
        those entries to inf.
    """
    check_shape(R_est, "R_est", (3, 3))
    check_shape(t_est, "t_est", (3,))
    check_shape(R_gt, "R_gt", (3, 3))
    check_shape(t_gt, "t_gt", (3,))
    check_shape(points, "points", (3,))
    if points.dim() < 2 or points.shape[-2] < 1:
        raise ValueError(
            f"points: expected shape (..., N, 3) with N >= 1, got {tuple(points.shape)}"
        )
    for x, name in ((R_gt, "R_gt"), (t_gt, "t_gt"), (points, "points")):
        check_finite(x, name)
    finite = R_est.isfinite().flatten(-2).all(-1) & t_est.isfinite().all(-1)
    batch = (
        R_est.shape[:-2],
        t_est.shape[:-1],
        R_gt.shape[:-2],
        t_gt.shape[:-1],
        points.shape[:-2],
    )
    finite = finite.expand(torch.broadcast_shapes(*batch))
    R_safe = torch.where(finite[..., None, None], R_est, R_gt)
    t_safe = torch.where(finite[..., None], t_est, t_gt)
    return finite, R_safe, t_safe
