"""PointPose: the object's depth point cloud to a rotation (any representation) and a translation.

The input is the object's back-projected depth inside its visible mask, from the same crops the
image models use (``points`` and ``mask`` of :class:`posenet.data.crop_dataset.ObjectCropDataset`,
so ``data.crop.labels`` must be true): :func:`posenet.models.point_input.crop_point_cloud`
samples a fixed number of points, centres them on their centroid and divides by a robust radius.
A :class:`~posenet.models.point_encoder.PointNetEncoder` (with the class as a one-hot input)
gives a global feature and two MLP heads read it:

- rotation: a :class:`~posenet.models.rotation_head.RotationHead` in any of the five
  representations, the camera-frame (egocentric) rotation itself. Centring removes the
  translation, and points, unlike an image, show no perspective change with the position in the
  image, so no allocentric correction applies.
- translation: an offset ``o`` from the centroid in units of the radius,
  ``t = centroid + radius * o`` (the centroid of the visible surface is not the object's origin).

The losses are those of :class:`~posenet.models.direct_pose.DirectPose`: the configured rotation
loss (chordal, geodesic or point matching, with the closest symmetric ground truth) plus an L1
loss on the offset. It has the same public contract (``pose_kind = "direct"``, ``predict_pose``,
``pose_errors``, the ``val/`` and ``test/`` metrics, ``test_step``'s ``rotation_error`` and
``gt_angle``), so the estimator, eval.py and the ablation report treat it like a direct model.

A crop with too few valid points (``min_points``) has no estimate: its rotation and translation
are NaN, the estimator reports it as failed and the metrics count it as a miss; the training
losses leave it out. The recorded test error of such a crop (``test_errors.npz``) is pi, the
largest rotation error.

Sampling is random in training (torch's global generator, seeded by the run's seed) and fixed in
evaluation (seeded with ``eval_seed``, the same draw for every crop), so a checkpoint gives the
same prediction for a crop whatever the batch it is in, and the same predictions
for the same crops.
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import lightning.pytorch as pl
import torch
from torch import Tensor

from posenet.geometry.rotations import rotation_angle
from posenet.metrics.pose import symmetric_rotation_error, translation_error
from posenet.metrics.pose_accuracy import PoseAccuracy
from posenet.models.losses import ROTATION_LOSSES, rotation_loss
from posenet.models.metric_logging import log_pose_accuracy
from posenet.models.mlp import MLP
from posenet.models.optimization import configure_optimization, optimization_options
from posenet.models.point_encoder import PointNetEncoder
from posenet.models.point_input import (
    PointCloudSample,
    check_sampling_options,
    crop_point_cloud,
)
from posenet.models.rotation_head import RotationHead

__all__ = ["PointPose"]


class PointPose(pl.LightningModule):
    """Direct rotation and translation regression from the object's depth points.

    Args:
        rotation: rotation representation of the head's output.
        loss: rotation loss, one of :data:`posenet.models.losses.ROTATION_LOSSES`.
        widths: channels of the PointNet's shared MLP.
        head_hidden: hidden widths of the rotation and translation heads.
        num_classes: objects or categories told apart by a one-hot input (0: none).
        num_points: points sampled from each crop.
        min_points: crops with fewer valid points get no estimate.
        radius_percentile: percentile of the point distances from the centroid taken as the
            normalising radius.
        eval_seed: seed of the point sampling in evaluation (eval mode).
        rotation_weight: weight of the rotation loss.
        translation_weight: weight of the L1 loss on the translation offset (radius units).
        optimization: optimiser and schedule
            (:func:`posenet.models.optimization.optimization_options`).
    """

    pose_kind = "direct"
    """What the estimator does with the outputs: nothing, they are a pose
    (:func:`posenet.inference.estimator.model_kind`)."""

    crop_inputs = ("points", "mask")
    """The crop entries the model reads (evaluation crops must carry them:
    :func:`posenet.evaluation.pipeline.evaluation_crops`)."""

    def __init__(
        self,
        rotation: str = "rot6d",
        loss: str = "chordal",
        widths: Sequence[int] = (64, 128, 1024),
        head_hidden: Sequence[int] = (256,),
        num_classes: int = 0,
        num_points: int = 1024,
        min_points: int = 16,
        radius_percentile: float = 90.0,
        eval_seed: int = 0,
        rotation_weight: float = 1.0,
        translation_weight: float = 1.0,
        optimization: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if loss not in ROTATION_LOSSES:
            raise ValueError(
                f"loss: unknown rotation loss {loss!r}; expected one of {list(ROTATION_LOSSES)}"
            )
        check_sampling_options(num_points, min_points, radius_percentile)
        optimization_options(optimization)
        self.save_hyperparameters()
        self.encoder = PointNetEncoder(tuple(widths), num_classes)
        features = self.encoder.out_features
        self.rotation_head = RotationHead(features, rotation, hidden=tuple(head_hidden))
        self.translation_head = MLP(features, head_hidden, 3)
        self.val_accuracy = PoseAccuracy()
        self.test_accuracy = PoseAccuracy()

    def sample_points(
        self, batch: Mapping[str, Tensor], seed: int | None = None
    ) -> PointCloudSample:
        """The point clouds of a batch of crops
        (:func:`~posenet.models.point_input.crop_point_cloud`).

        Args:
            batch: crops with ``points`` (B, 3, L, L) and ``mask`` (B, L, L).
            seed: seed of the draw; None: random in training, ``eval_seed`` in eval mode.
        """
        for key in ("points", "mask"):
            if key not in batch:
                raise ValueError(
                    f"batch: PointPose needs the crops' {key!r} (set data.crop.labels: true), "
                    f"got keys {sorted(batch)}"
                )
        if seed is None and not self.training:
            seed = self.hparams.eval_seed
        return crop_point_cloud(
            batch["points"],
            batch["mask"],
            self.hparams.num_points,
            seed=seed,
            min_points=self.hparams.min_points,
            radius_percentile=self.hparams.radius_percentile,
        )

    def forward(self, points: Tensor, class_index: Tensor | None = None) -> tuple[Tensor, Tensor]:
        """Raw rotation vectors (B, D) and translation offsets (B, 3, radius units) of centred,
        scaled point clouds (B, N, 3)."""
        features = self.encoder(points, class_index)
        return self.rotation_head(features), self.translation_head(features)

    def predict_pose(
        self, batch: Mapping[str, Tensor], seed: int | None = None
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(R, t, R_network, offset)``: camera-frame rotation (B, 3, 3) and translation (B, 3,
        metres), NaN for crops without enough points, and the network's rotation and offset
        (B, 3), finite for every crop."""
        sample = self.sample_points(batch, seed)
        raw_rotation, offset = self(sample.points, batch.get("class_index"))
        R_network = self.rotation_head.to_matrix(raw_rotation)
        t = sample.centroid + sample.radius[:, None] * offset
        nan = torch.full_like(t, float("nan"))
        R = torch.where(sample.valid[:, None, None], R_network, nan[..., None])
        t = torch.where(sample.valid[:, None], t, nan)
        return R, t, R_network, offset

    def predict(self, batch: Mapping[str, Tensor]) -> tuple[Tensor, Tensor]:
        """``(R, t)`` of a batch of crops, (B, 3, 3) and (B, 3) metres, NaN for crops without
        enough points (:meth:`predict_pose`'s first two outputs)."""
        R, t, _, _ = self.predict_pose(batch)
        return R, t

    def _loss(self, batch: Mapping[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        sample = self.sample_points(batch)
        keep = sample.valid
        if not bool(keep.any()):
            # Zero, yet connected to the parameters, so that every process of a DDP run
            # still takes part in the gradient reduction.
            raw_rotation, offset = self(sample.points, batch.get("class_index"))
            zero = 0.0 * (raw_rotation.sum() + offset.sum())
            return zero, zero, zero

        def selected(key: str) -> Tensor | None:
            value = batch.get(key)
            return None if value is None else value[keep]

        # Only the usable crops enter the network: the zeros of a flagged one would shift the
        # BatchNorm statistics of the others.
        raw_rotation, offset = self(sample.points[keep], selected("class_index"))
        rot = rotation_loss(
            self.hparams.loss,
            self.rotation_head.to_matrix(raw_rotation),
            batch["R"][keep],
            points=selected("model_points"),
            axis=selected("symmetry_axis"),
            rotations=selected("symmetry_rotations"),
        )
        offset_target = (batch["t"][keep] - sample.centroid[keep]) / sample.radius[keep, None]
        trans = (offset - offset_target).abs().mean()
        total = self.hparams.rotation_weight * rot + self.hparams.translation_weight * trans
        return total, rot, trans

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        total, rot, trans = self._loss(batch)
        size = batch["points"].shape[0]
        self.log("train/loss", total, prog_bar=True, batch_size=size)
        self.log("train/rotation_loss", rot, batch_size=size)
        self.log("train/translation_loss", trans, batch_size=size)
        return total

    def _predict_and_errors(
        self, batch: Mapping[str, Tensor], seed: int | None = None
    ) -> tuple[Tensor, Tensor, Tensor]:
        R, t, _, _ = self.predict_pose(batch, seed)
        errors = symmetric_rotation_error(
            R, batch["R"], batch.get("symmetry_axis"), batch.get("symmetry_rotations")
        )
        return R, t, errors

    def pose_errors(self, batch: dict[str, Tensor], seed: int = 0) -> tuple[Tensor, Tensor]:
        """Rotation errors (B,) in radians (symmetry aware) and translation errors (B,) in metres
        of the predicted poses of a batch, infinite for crops without an estimate; ``seed`` seeds
        the point sampling."""
        _, t, rotation = self._predict_and_errors(batch, seed)
        return rotation, translation_error(t, batch["t"])

    def _evaluate(self, batch: Mapping[str, Tensor], metric: PoseAccuracy) -> Tensor:
        R, t, errors = self._predict_and_errors(batch)
        metric.update(R, t, batch["R"], batch["t"], rotation_errors=errors)
        return errors

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        total, _, _ = self._loss(batch)
        self.log("val/loss", total, batch_size=batch["points"].shape[0], sync_dist=True)
        self._evaluate(batch, self.val_accuracy)

    def on_validation_epoch_end(self) -> None:
        log_pose_accuracy(self, "val", self.val_accuracy)

    def test_step(self, batch: dict[str, Tensor], batch_idx: int) -> dict[str, Tensor]:
        errors = self._evaluate(batch, self.test_accuracy)
        # A crop without an estimate is a miss: the largest error, so the recorded file stays
        # finite and the ablation's median counts it against the run.
        errors = torch.where(torch.isfinite(errors), errors, torch.full_like(errors, math.pi))
        return {"rotation_error": errors, "gt_angle": rotation_angle(batch["R"])}

    def on_test_epoch_end(self) -> None:
        log_pose_accuracy(self, "test", self.test_accuracy)

    def configure_optimizers(self) -> dict:
        return configure_optimization(self, self.hparams.optimization)
