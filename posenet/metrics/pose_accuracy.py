"""Pose accuracy as a torchmetrics metric, for validation during training.

Accumulates rotation and translation errors over batches (and over processes: the error lists
are concatenated and the counts summed when torchmetrics synchronises), and reports mean and
median errors and the share of estimates within n degrees and m centimetres.

Convention:
    Inputs in metres and radians (rotation matrices); the reported errors are in degrees and
    centimetres, as results tables quote them. A failed estimate (``success`` False, or a
    non-finite pose) counts as a miss in every accuracy and is left out of the mean and median
    errors, whose share is reported as ``failure_rate``.
"""

from __future__ import annotations

import math
from collections.abc import Iterable

import torch
from torch import Tensor
from torchmetrics import Metric
from torchmetrics.utilities import dim_zero_cat

from posenet.metrics.pose import symmetric_rotation_error, translation_error, within

__all__ = ["PoseAccuracy"]


class PoseAccuracy(Metric):
    """Mean and median pose errors and n deg m cm accuracies over a validation set.

    Args:
        thresholds: (degrees, centimetres) pairs; each gives an ``acc_{d}deg{c}cm`` entry.
        kwargs: passed to :class:`torchmetrics.Metric`.

    Example:
        >>> metric = PoseAccuracy()
        >>> R, t = torch.eye(3).expand(4, 3, 3), torch.zeros(4, 3)
        >>> metric.update(R, t + 0.03, R, t)
        >>> float(metric.compute()["acc_10deg10cm"])
        1.0
    """

    is_differentiable = False
    higher_is_better = None
    full_state_update = False

    rotation_errors: list[Tensor]
    translation_errors: list[Tensor]
    within_counts: Tensor
    total: Tensor
    failures: Tensor

    def __init__(
        self, thresholds: Iterable[tuple[float, float]] = ((5.0, 5.0), (10.0, 10.0)), **kwargs
    ) -> None:
        super().__init__(**kwargs)
        self.thresholds = tuple((float(d), float(c)) for d, c in thresholds)
        if not self.thresholds:
            raise ValueError("thresholds: expected at least one (degrees, centimetres) pair")
        for d, c in self.thresholds:
            if not (d > 0 and c > 0 and math.isfinite(d) and math.isfinite(c)):
                raise ValueError(f"thresholds: expected positive finite pairs, got {(d, c)}")
        self.add_state("rotation_errors", default=[], dist_reduce_fx="cat")
        self.add_state("translation_errors", default=[], dist_reduce_fx="cat")
        self.add_state(
            "within_counts",
            default=torch.zeros(len(self.thresholds), dtype=torch.long),
            dist_reduce_fx="sum",
        )
        self.add_state("total", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")
        self.add_state("failures", default=torch.tensor(0, dtype=torch.long), dist_reduce_fx="sum")

    def update(
        self,
        R_est: Tensor,
        t_est: Tensor,
        R_gt: Tensor,
        t_gt: Tensor,
        success: Tensor | None = None,
        axis: Tensor | None = None,
        rotations: Tensor | None = None,
        rotation_errors: Tensor | None = None,
    ) -> None:
        """Add a batch of estimates.

        Args:
            R_est: estimated rotations, shape (B, 3, 3).
            t_est: estimated translations, metres, shape (B, 3).
            R_gt: ground-truth rotations, shape (B, 3, 3).
            t_gt: ground-truth translations, metres, shape (B, 3).
            success: whether each estimate exists, bool (B,); None means all do.
            axis: continuous symmetry axis per object, (B, 3), zero rows for none (see
                :func:`posenet.metrics.pose.symmetric_rotation_error`).
            rotations: discrete symmetry rotations including the identity, (B, K, 3, 3).
            rotation_errors: precomputed rotation errors in radians, (B,); replaces the
                computation from ``R_est``, ``R_gt``, ``axis`` and ``rotations``.
        """
        if R_est.dim() != 3 or t_est.dim() != 2:
            raise ValueError(
                f"R_est, t_est: expected shapes (B, 3, 3) and (B, 3), got {tuple(R_est.shape)} "
                f"and {tuple(t_est.shape)}"
            )
        batch = R_est.shape[0]
        if success is None:
            success = torch.ones(batch, dtype=torch.bool, device=R_est.device)
        if success.shape != (batch,) or success.dtype != torch.bool:
            raise ValueError(
                f"success: expected a bool tensor of shape ({batch},), got {success.dtype} "
                f"{tuple(success.shape)}"
            )
        if rotation_errors is None:
            rotation_errors = symmetric_rotation_error(R_est, R_gt, axis, rotations)
        elif rotation_errors.shape != (batch,):
            raise ValueError(
                f"rotation_errors: expected shape ({batch},), got {tuple(rotation_errors.shape)}"
            )
        trans = translation_error(t_est, t_gt)
        if trans.shape != (batch,):
            raise ValueError(f"t_est, t_gt: expected shape ({batch}, 3), got {tuple(t_est.shape)}")
        ok = success & torch.isfinite(rotation_errors) & torch.isfinite(trans)
        rotation_errors = rotation_errors.detach()
        trans = trans.detach()
        for k, (degrees, centimetres) in enumerate(self.thresholds):
            hits = within(rotation_errors, trans, degrees, centimetres) & ok
            self.within_counts[k] += hits.sum()
        self.rotation_errors.append(torch.rad2deg(rotation_errors[ok]))
        self.translation_errors.append(100.0 * trans[ok])
        self.total += batch
        self.failures += (~ok).sum()

    def compute(self) -> dict[str, Tensor]:
        """Errors and accuracies.

        Returns:
            ``rotation_error_mean`` / ``rotation_error_median`` (degrees),
            ``translation_error_mean`` / ``translation_error_median`` (centimetres), over the
            successful estimates (NaN if none); ``acc_{d}deg{c}cm`` per threshold, over all
            estimates; ``failure_rate``; ``count``.
        """
        total = self.total.clamp_min(1).to(torch.float64)

        def stats(state: list[Tensor] | Tensor) -> tuple[Tensor, Tensor]:
            # After a distributed sync a "cat" state is one tensor rather than a list.
            x = dim_zero_cat(state) if isinstance(state, Tensor) or len(state) else None
            if x is None or x.numel() == 0:
                nan = torch.tensor(math.nan, device=self.total.device)
                return nan, nan
            return x.mean(), torch.quantile(x.to(torch.float64), 0.5).to(x.dtype)

        rot_mean, rot_median = stats(self.rotation_errors)
        trans_mean, trans_median = stats(self.translation_errors)
        result = {
            "rotation_error_mean": rot_mean,
            "rotation_error_median": rot_median,
            "translation_error_mean": trans_mean,
            "translation_error_median": trans_median,
            "failure_rate": self.failures / total,
            "count": self.total.clone(),
        }
        for k, (degrees, centimetres) in enumerate(self.thresholds):
            result[f"acc_{degrees:g}deg{centimetres:g}cm"] = self.within_counts[k] / total
        return result
