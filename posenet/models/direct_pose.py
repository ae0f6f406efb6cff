"""DirectPose: a crop to a rotation (any representation) and a scale-invariant translation.

The network is an image encoder, a pooling of its coarsest map (the spatial mean, or the whole
map flattened, which keeps where on the object each feature lies) and two MLP heads: a
:class:`~posenet.models.rotation_head.RotationHead` that outputs the raw vector of the configured
representation, mapped to a matrix by :func:`posenet.geometry.rotations.to_matrix`, and a
translation head that outputs CDPN / GDR-Net's scale-invariant translation
(:mod:`posenet.models.crop_pose`), mapped back to the camera frame with the crop's box and the
camera intrinsics. The rotation is allocentric by default (what the crop shows), converted to the
egocentric camera-frame rotation with the predicted translation.

Every representation is trained with the same network, loss and schedule; the rotation loss
(chordal, geodesic or point matching) is a config choice and uses the closest symmetric ground
truth for symmetric objects.

Batches (:class:`posenet.data.crop_dataset.ObjectCropDataset`) are dicts with ``rgb``
(B, 3, S, S) in [0, 1], ``R`` (B, 3, 3), ``t`` (B, 3), ``K`` (B, 3, 3), ``box_center`` (B, 2),
``box_size`` (B,), ``class_index`` (B,), ``model_points`` (B, N, 3), ``symmetry_axis`` (B, 3)
and ``symmetry_rotations`` (B, K, 3, 3); with ``inputs="rgbd"`` also ``points`` (B, 3, L, L)
and ``K_crop`` (B, 3, 3).
"""

from __future__ import annotations

import math
import os
from collections.abc import Mapping, Sequence
from typing import Any

import lightning.pytorch as pl
import torch
import torch.nn.functional as F
from torch import Tensor

from posenet.geometry.rotations import rotation_angle
from posenet.metrics.pose import symmetric_rotation_error, translation_error
from posenet.metrics.pose_accuracy import PoseAccuracy
from posenet.models.backbones import build_encoder
from posenet.models.crop_pose import (
    allocentric_to_egocentric,
    egocentric_to_allocentric,
    site_to_ray,
    site_to_translation,
    translation_to_site,
)
from posenet.models.geometric_input import input_channels, network_input
from posenet.models.image_normalization import ImageNormalization
from posenet.models.losses import ROTATION_LOSSES, rotation_loss
from posenet.models.metric_logging import log_pose_accuracy
from posenet.models.mlp import MLP
from posenet.models.optimization import configure_optimization, optimization_options
from posenet.models.rotation_head import RotationHead

__all__ = ["POOLINGS", "DirectPose"]

POOLINGS = ("mean", "flatten")


class DirectPose(pl.LightningModule):
    """Direct rotation and translation regression from object crops.

    Args:
        rotation: rotation representation of the head's output.
        loss: rotation loss, one of :data:`posenet.models.losses.ROTATION_LOSSES`.
        encoder: "resnet18", "resnet34" or "small" (:func:`posenet.models.backbones.build_encoder`).
        weights_path: a local ResNet state_dict to start from; None for random weights.
        base_channels: first-level channels of the small encoder.
        head_hidden: hidden widths of the rotation and translation heads.
        num_classes: objects or categories told apart by a one-hot input to the heads (0: none).
        crop_size: side of the input crops, pixels (the zoom size of the translation).
        allocentric: predict the allocentric rotation (converted with the predicted translation).
        rotation_weight: weight of the rotation loss.
        translation_weight: weight of the L1 loss on the scale-invariant translation.
        optimization: optimiser and schedule
            (:func:`posenet.models.optimization.optimization_options`).
        inputs: "rgb", or "rgbd" to add the crop's depth (:mod:`posenet.models.geometric_input`).
        pooling: "mean" (global average of the coarsest map) or "flatten" (the whole coarsest
            map, ``crop_size / stride`` squared cells, as one vector).
    """

    pose_kind = "direct"
    """What the estimator does with the outputs: nothing, they are a pose
    (:func:`posenet.inference.estimator.model_kind`)."""

    def __init__(
        self,
        rotation: str = "rot6d",
        loss: str = "point_matching",
        encoder: str = "resnet18",
        weights_path: str | os.PathLike | None = None,
        base_channels: int = 16,
        head_hidden: Sequence[int] = (256,),
        num_classes: int = 0,
        crop_size: int = 64,
        allocentric: bool = True,
        rotation_weight: float = 1.0,
        translation_weight: float = 1.0,
        optimization: Mapping[str, Any] | None = None,
        inputs: str = "rgb",
        pooling: str = "mean",
    ) -> None:
        super().__init__()
        if pooling not in POOLINGS:
            raise ValueError(f"pooling: unknown kind {pooling!r}; expected one of {list(POOLINGS)}")
        if loss not in ROTATION_LOSSES:
            raise ValueError(
                f"loss: unknown rotation loss {loss!r}; expected one of {list(ROTATION_LOSSES)}"
            )
        if num_classes < 0 or crop_size < 8:
            raise ValueError(
                f"num_classes, crop_size: expected >= 0 and >= 8, got {num_classes} and {crop_size}"
            )
        optimization_options(optimization)
        self.save_hyperparameters()
        self.normalize = ImageNormalization()
        self.encoder = build_encoder(
            encoder, weights_path, base_channels=base_channels, in_channels=input_channels(inputs)
        )
        cells = 1
        if pooling == "flatten":
            cells = math.ceil(crop_size / self.encoder.strides[-1]) ** 2
        features = self.encoder.channels[-1] * cells + num_classes
        self.rotation_head = RotationHead(features, rotation, hidden=tuple(head_hidden))
        self.translation_head = MLP(features, head_hidden, 3)
        self.val_accuracy = PoseAccuracy()
        self.test_accuracy = PoseAccuracy()

    def forward(
        self,
        rgb: Tensor,
        class_index: Tensor | None = None,
        points: Tensor | None = None,
        K_crop: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Raw rotation vectors (B, D) and scale-invariant translations (B, 3) of crops.

        Args:
            rgb: crops in [0, 1], shape (B, 3, S, S).
            class_index: class of each crop, (B,) int, needed when ``num_classes`` > 0.
            points: camera points of the crops, (B, 3, L, L), for ``inputs="rgbd"``.
            K_crop: intrinsics of the label-resolution crops, (B, 3, 3), for ``inputs="rgbd"``.
        """
        if rgb.shape[-1] != self.hparams.crop_size and self.hparams.pooling == "flatten":
            raise ValueError(
                f"rgb: a flatten-pooling model takes {self.hparams.crop_size} px crops, "
                f"got shape {tuple(rgb.shape)}"
            )
        coarsest = self.encoder(
            network_input(self.normalize(rgb), self.hparams.inputs, points, K_crop)
        )[-1]
        features = (
            coarsest.flatten(1)
            if self.hparams.pooling == "flatten"
            else coarsest.mean(dim=(-1, -2))
        )
        if self.hparams.num_classes:
            if class_index is None:
                raise ValueError(
                    "class_index: this model has num_classes > 0 and needs the class of each crop"
                )
            features = torch.cat(
                [features, F.one_hot(class_index, self.hparams.num_classes).to(features)], dim=-1
            )
        return self.rotation_head(features), self.translation_head(features)

    def predict_pose(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """``(R, t, R_network, site)``: camera-frame rotation (B, 3, 3) and translation (B, 3),
        the rotation the network predicts (allocentric or not) and the raw translation output."""
        raw_rotation, site = self(
            batch["rgb"], batch.get("class_index"), batch.get("points"), batch.get("K_crop")
        )
        R_network = self.rotation_head.to_matrix(raw_rotation)
        t = site_to_translation(
            site, batch["K"], batch["box_center"], batch["box_size"], self.hparams.crop_size
        )
        R = R_network
        if self.hparams.allocentric:
            R = allocentric_to_egocentric(
                R_network, site_to_ray(site, batch["K"], batch["box_center"], batch["box_size"])
            )
        return R, t, R_network, site

    def _loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        _, _, R_network, site = self.predict_pose(batch)
        R_target = batch["R"]
        if self.hparams.allocentric:
            R_target = egocentric_to_allocentric(R_target, batch["t"])
        rot = rotation_loss(
            self.hparams.loss,
            R_network,
            R_target,
            points=batch.get("model_points"),
            axis=batch.get("symmetry_axis"),
            rotations=batch.get("symmetry_rotations"),
        )
        site_target = translation_to_site(
            batch["t"], batch["K"], batch["box_center"], batch["box_size"], self.hparams.crop_size
        )
        trans = (site - site_target).abs().mean()
        total = self.hparams.rotation_weight * rot + self.hparams.translation_weight * trans
        return total, rot, trans

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        total, rot, trans = self._loss(batch)
        size = batch["rgb"].shape[0]
        self.log("train/loss", total, prog_bar=True, batch_size=size)
        self.log("train/rotation_loss", rot, batch_size=size)
        self.log("train/translation_loss", trans, batch_size=size)
        return total

    def _predict_and_errors(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        R, t, _, _ = self.predict_pose(batch)
        errors = symmetric_rotation_error(
            R, batch["R"], batch.get("symmetry_axis"), batch.get("symmetry_rotations")
        )
        return R, t, errors

    def pose_errors(self, batch: dict[str, Tensor], seed: int = 0) -> tuple[Tensor, Tensor]:
        """Rotation errors (B,) in radians (symmetry aware) and translation errors (B,) in metres
        of the predicted poses of a batch; ``seed`` is unused (the prediction is deterministic)."""
        _, t, rotation = self._predict_and_errors(batch)
        return rotation, translation_error(t, batch["t"])

    def _evaluate(self, batch: dict[str, Tensor], metric: PoseAccuracy) -> Tensor:
        R, t, errors = self._predict_and_errors(batch)
        metric.update(R, t, batch["R"], batch["t"], rotation_errors=errors)
        return errors

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        total, _, _ = self._loss(batch)
        self.log("val/loss", total, batch_size=batch["rgb"].shape[0], sync_dist=True)
        self._evaluate(batch, self.val_accuracy)

    def on_validation_epoch_end(self) -> None:
        log_pose_accuracy(self, "val", self.val_accuracy)

    def test_step(self, batch: dict[str, Tensor], batch_idx: int) -> dict[str, Tensor]:
        errors = self._evaluate(batch, self.test_accuracy)
        return {"rotation_error": errors, "gt_angle": rotation_angle(batch["R"])}

    def on_test_epoch_end(self) -> None:
        log_pose_accuracy(self, "test", self.test_accuracy)

    def configure_optimizers(self) -> dict:
        return configure_optimization(self, self.hparams.optimization)
