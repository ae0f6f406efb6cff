"""Dense correspondence models: a crop to a visible mask and a normalised coordinate map.

The shared machinery of :class:`~posenet.models.dense_coords.DenseCoords` (instance level,
coordinates normalised by the object's extent, rigid fit) and :class:`~posenet.models.nocs.Nocs`
(category level, NOCS coordinates, similarity fit), here from the RGB(-D) crop
(:class:`DenseCorrespondence`) and in :mod:`posenet.models.point_correspondence` from the
object's depth points; :class:`CorrespondenceModel` is what they share (coordinate frames, the
pose fit, validation and test). An encoder-decoder predicts, at a reduced
resolution, per class a mask logit and three coordinates, regressed in [0, 1] (L1) or classified
into bins per axis (cross-entropy); the channels of the crop's class are kept. Losses are a mask
BCE and the coordinate loss on visible pixels, the minimum over the ground truth under each
symmetry transform (:func:`posenet.models.losses.symmetric_coordinate_loss`).

Validation and test fit a pose to the predicted correspondences with RANSAC-Umeyama
(:func:`posenet.inference.dense_fitting.fit_nocs_similarity` and
:func:`~posenet.inference.dense_fitting.fit_rigid`, the fits ``eval.py`` uses) against the camera
points of the crop's depth and log rotation and translation errors and 5deg5cm / 10deg10cm
accuracies (:class:`posenet.metrics.pose_accuracy.PoseAccuracy`, which reduces across processes).

Batches (:class:`posenet.data.crop_dataset.ObjectCropDataset`) add to DirectPose's keys:
``mask`` (B, L, L) bool visible mask, ``coords`` (B, 3, L, L) object coordinates in metres,
``points`` (B, 3, L, L) camera points of the depth (0 where missing), ``center`` (B, 3),
``extents`` (B, 3), ``diagonal`` (B,) of the model's bounding box, and ``symmetry_transforms``
(B, M, 4, 4); L is the label resolution, the crop size over the output stride.
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from typing import Any

import lightning.pytorch as pl
import torch
from torch import Tensor, nn

from posenet.inference.dense_fitting import fit_nocs_similarity, fit_rigid, flatten_crop_grid
from posenet.metrics.pose import symmetric_rotation_error, translation_error
from posenet.metrics.pose_accuracy import PoseAccuracy
from posenet.models.backbones import EncoderDecoder
from posenet.models.geometric_input import input_channels, network_input
from posenet.models.image_normalization import ImageNormalization
from posenet.models.losses import (
    COORDINATE_LOSSES,
    mask_loss,
    symmetric_coordinate_loss,
    symmetric_coordinate_targets,
)
from posenet.models.metric_logging import log_pose_accuracy
from posenet.models.optimization import configure_optimization, optimization_options

__all__ = ["CorrespondenceModel", "DenseCorrespondence"]


class CorrespondenceModel(pl.LightningModule):
    """What every dense correspondence model shares: coordinate frames, the pose fit and its
    metrics.

    A subclass builds its network and defines :meth:`predict` (a batch of crops to mask logits
    (B, L, L) and coordinate outputs on the crop's label grid), :meth:`decode_coordinates` and
    :meth:`_loss` (the training loss first, then its terms, named by :attr:`loss_names`).
    Subclasses fix the coordinate frame (:attr:`frame`): "extent" normalises object coordinates
    by the model's bounding box per axis and fits a rigid pose; "nocs" normalises by the box
    diagonal (NOCS) and fits a similarity (scale, rotation, translation).
    """

    frame: str = "extent"

    loss_names: tuple[str, ...] = ("loss",)
    """Names of :meth:`_loss`'s outputs, logged under ``train/``."""

    def __init__(self) -> None:
        super().__init__()
        self.val_accuracy = PoseAccuracy()
        self.test_accuracy = PoseAccuracy()

    @property
    def pose_kind(self) -> str:
        """What the estimator fits to the outputs: ``"nocs"`` (a similarity) or ``"coords"``
        (a rigid pose) (:func:`posenet.inference.estimator.model_kind`)."""
        return "nocs" if self.frame == "nocs" else "coords"

    @staticmethod
    def check_options(
        num_classes: int, coordinates: str, bins: int, optimization: Mapping[str, Any] | None
    ) -> None:
        """Refuse options every correspondence model shares, naming the argument."""
        if coordinates not in COORDINATE_LOSSES:
            raise ValueError(
                f"coordinates: unknown kind {coordinates!r}; "
                f"expected one of {list(COORDINATE_LOSSES)}"
            )
        if num_classes < 1:
            raise ValueError(f"num_classes: expected >= 1, got {num_classes}")
        if coordinates == "bins" and bins < 2:
            raise ValueError(f"bins: expected >= 2 bins per axis, got {bins}")
        optimization_options(optimization)

    def predict(self, batch: Mapping[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Mask logits (B, L, L) and coordinate outputs of the crop's class: for "l1",
        coordinates in [0, 1] (B, 3, L, L), for "bins", logits (B, 3, bins, L, L)."""
        raise NotImplementedError

    def decode_coordinates(self, prediction: Tensor) -> Tensor:
        """Coordinates in [0, 1] (B, 3, L, L) of the network's coordinate output (bin centres
        of the most likely bins for "bins")."""
        if self.hparams.coordinates == "bins":
            return (prediction.argmax(dim=2).to(prediction.dtype) + 0.5) / self.hparams.bins
        return prediction

    def _loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, ...]:
        raise NotImplementedError

    # ----------------------------------------------------------------- coordinate frames
    def normalize(self, coords: Tensor, batch: dict[str, Tensor]) -> Tensor:
        """Object coordinates (B, ..., 3, H, W), metres, to network targets in [0, 1].

        "extent": ``(p - center) / extents + 0.5`` per axis (GDR-Net); "nocs":
        ``(p - center) / diagonal + 0.5`` (NOCS).
        """
        # Broadcast the per-object box (B, 3) over any candidate dimensions and the pixels.
        middle = [1] * (coords.dim() - 4)
        center = batch["center"].view(coords.shape[0], *middle, 3, 1, 1)
        scale = self._frame_scale(batch).view(coords.shape[0], *middle, -1, 1, 1)
        return (coords - center) / scale + 0.5

    def fit_source(self, normalized: Tensor, batch: dict[str, Tensor]) -> Tensor:
        """Predicted coordinates (B, 3, H, W) in [0, 1] to the source points of the fit: object
        points in metres ("extent") or NOCS coordinates minus 0.5 ("nocs")."""
        if self.frame == "nocs":
            return normalized - 0.5
        return (normalized - 0.5) * batch["extents"][..., None, None] + batch["center"][
            ..., None, None
        ]

    def fit_target(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor]:
        """The ground-truth pose the fitted pose is compared with: the CAD pose ``(R, t)``
        ("extent") or the NOCS pose ``(R, R center + t)`` ("nocs")."""
        R, t = batch["R"], batch["t"]
        if self.frame == "nocs":
            return R, (R @ batch["center"].unsqueeze(-1)).squeeze(-1) + t
        return R, t

    def _frame_scale(self, batch: dict[str, Tensor]) -> Tensor:
        if self.frame == "nocs":
            return batch["diagonal"].unsqueeze(-1)  # (B, 1): the same for the three axes
        return batch["extents"]

    # ----------------------------------------------------------------- training
    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        terms = self._loss(batch)
        size = batch["mask"].shape[0]
        for name, value in zip(self.loss_names, terms, strict=True):
            self.log(f"train/{name}", value, prog_bar=name == "loss", batch_size=size)
        return terms[0]

    # ----------------------------------------------------------------- pose fitting
    def fit_pose(
        self, batch: dict[str, Tensor], seed: int = 0
    ) -> tuple[Tensor, Tensor, Tensor, Tensor]:
        """Poses fitted to the predicted correspondences, as evaluation fits them
        (:func:`posenet.inference.dense_fitting.fit_nocs_similarity` or
        :func:`~posenet.inference.dense_fitting.fit_rigid`: SPD's corrected RANSAC-Umeyama).

        Args:
            batch: a batch with the model's inputs (:meth:`predict`), ``points``, ``center``,
                ``extents`` and ``diagonal``.
            seed: seed of the RANSAC samples.

        Returns:
            ``(scale (B,), R (B, 3, 3), t (B, 3), success (B,) bool)``; failed fits (too few
            points, too few inliers) have ``success`` False and NaN poses, and count as misses.
        """
        mask_logits, prediction = self.predict(batch)
        normalized = self.decode_coordinates(prediction)
        points = batch["points"]
        valid = (
            # A model without a predicted mask (PointCorrespondence) has no threshold: its
            # logits are +-20.
            (torch.sigmoid(mask_logits) > self.hparams.get("mask_threshold", 0.5))
            & (points[:, 2] > 0)
        ).flatten(1)
        dst = flatten_crop_grid(points).double()
        options = {
            "threshold": self.hparams.ransac_threshold,
            "max_iterations": self.hparams.ransac_iterations,
            "seed": seed,
        }
        if self.frame == "nocs":
            fit = fit_nocs_similarity(flatten_crop_grid(normalized).double(), dst, valid, **options)
        else:
            src = flatten_crop_grid(self.fit_source(normalized, batch)).double()
            # The box diagonal bounds the model's diameter from above.
            fit = fit_rigid(
                src,
                dst,
                valid,
                extents=batch["extents"].double(),
                diameter=batch["diagonal"].double(),
                **options,
            )
        dtype = points.dtype
        return fit.scale.to(dtype), fit.R.to(dtype), fit.t.to(dtype), fit.success

    def _fit_and_errors(self, batch: dict[str, Tensor], seed: int) -> tuple[Tensor, ...]:
        _, R, t, success = self.fit_pose(batch, seed=seed)
        R_gt, t_gt = self.fit_target(batch)
        # A failed fit may hold NaN; its error is replaced by inf and it counts as a miss.
        R_safe = torch.where(success[:, None, None], R, R_gt)
        errors = symmetric_rotation_error(
            R_safe, R_gt, batch.get("symmetry_axis"), batch.get("symmetry_rotations")
        )
        errors = torch.where(success, errors, torch.full_like(errors, float("inf")))
        return R, t, success, R_gt, t_gt, errors

    def pose_errors(self, batch: dict[str, Tensor], seed: int = 0) -> tuple[Tensor, Tensor]:
        """Errors of the fitted poses of a batch, as validation scores them.

        Args:
            batch: a batch of crops with labels.
            seed: seed of the RANSAC samples.

        Returns:
            rotation errors (B,) in radians (symmetry aware) and translation errors (B,) in
            metres; inf for a failed fit.
        """
        _, t, success, _, t_gt, rotation = self._fit_and_errors(batch, seed)
        translation = translation_error(t, t_gt)
        return rotation, torch.where(
            success, translation, torch.full_like(translation, float("inf"))
        )

    def _evaluate(self, batch: dict[str, Tensor], batch_idx: int, metric: PoseAccuracy) -> None:
        R, t, success, R_gt, t_gt, errors = self._fit_and_errors(batch, batch_idx)
        metric.update(
            torch.nan_to_num(R),
            torch.nan_to_num(t),
            R_gt,
            t_gt,
            success=success,
            rotation_errors=errors,
        )

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        total = self._loss(batch)[0]
        self.log("val/loss", total, batch_size=batch["mask"].shape[0], sync_dist=True)
        self._evaluate(batch, batch_idx, self.val_accuracy)

    def on_validation_epoch_end(self) -> None:
        log_pose_accuracy(self, "val", self.val_accuracy)

    def test_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        self._evaluate(batch, batch_idx, self.test_accuracy)

    def on_test_epoch_end(self) -> None:
        log_pose_accuracy(self, "test", self.test_accuracy)

    def configure_optimizers(self) -> dict:
        return configure_optimization(self, self.hparams.optimization)


class DenseCorrespondence(CorrespondenceModel):
    """Mask and normalised coordinates per pixel, and poses fitted to them.

    Subclasses fix the coordinate frame (:attr:`frame`): "extent" normalises object
    coordinates by the model's bounding box per axis and fits a rigid pose; "nocs" normalises
    by the box diagonal (NOCS) and fits a similarity (scale, rotation, translation).

    Args:
        num_classes: objects (instance level) or categories (category level) with own outputs.
        coordinates: "l1" (regression) or "bins" (classification into ``bins`` per axis).
        bins: bins per axis for "bins".
        encoder: "small", "resnet18" or "resnet34".
        weights_path: a local ResNet state_dict; None for random weights.
        base_channels: first-level channels of the small encoder.
        levels: levels of the small encoder.
        output_stride: input pixels per output pixel (2: 64 px crops give 32 px maps).
        decoder_width: channels of the decoder's coarsest step.
        inputs: "rgb", or "rgbd" to add the crop's depth as normalised camera points
            (:func:`posenet.models.geometric_input.depth_input`); "rgbd" batches need
            ``points`` and ``K_crop``.
        stem_stride: stride of the small encoder's first level (2 skips the full-resolution
            level, which a stride-2 output does not use).
        global_context: give the decoder the crop's mean feature at every pixel
            (:class:`posenet.models.backbones.UNetDecoder`).
        mask_weight: weight of the mask loss.
        coordinate_weight: weight of the coordinate loss.
        mask_threshold: probability above which a pixel is used for the fit.
        ransac_threshold: RANSAC inlier threshold, a fraction of the model diameter.
        ransac_iterations: most RANSAC hypotheses per object.
        optimization: optimiser and schedule
            (:func:`posenet.models.optimization.optimization_options`).
    """

    loss_names = ("loss", "mask_loss", "coordinate_loss")

    def __init__(
        self,
        num_classes: int,
        coordinates: str = "l1",
        bins: int = 32,
        encoder: str = "small",
        weights_path: str | os.PathLike | None = None,
        base_channels: int = 16,
        levels: int = 5,
        output_stride: int = 2,
        decoder_width: int = 128,
        inputs: str = "rgb",
        stem_stride: int = 1,
        global_context: bool = False,
        mask_weight: float = 1.0,
        coordinate_weight: float = 1.0,
        mask_threshold: float = 0.5,
        ransac_threshold: float = 0.1,
        ransac_iterations: int = 128,
        optimization: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.check_options(num_classes, coordinates, bins, optimization)
        channels = input_channels(inputs)
        self.save_hyperparameters()
        self.normalize_image = ImageNormalization()
        self.network = EncoderDecoder(
            encoder,
            output_stride,
            weights_path,
            base_channels,
            levels,
            decoder_width,
            in_channels=channels,
            stem_stride=stem_stride,
            global_context=global_context,
        )
        self.per_class = 1 + 3 * (bins if coordinates == "bins" else 1)
        width = self.network.out_channels
        self.head = nn.Sequential(nn.Conv2d(width, width, 3, padding=1), nn.ReLU(inplace=True))
        # The last 1x1 convolution of every class, applied only for the crop's class.
        self.class_weight = nn.Parameter(torch.empty(num_classes, self.per_class, width))
        self.class_bias = nn.Parameter(torch.zeros(num_classes, self.per_class))
        nn.init.kaiming_uniform_(self.class_weight.view(-1, width), a=5**0.5)

    # ----------------------------------------------------------------- network
    def forward(
        self,
        rgb: Tensor,
        class_index: Tensor,
        points: Tensor | None = None,
        K_crop: Tensor | None = None,
    ) -> tuple[Tensor, Tensor]:
        """Mask logits and coordinate outputs of the crop's class.

        Args:
            rgb: crops in [0, 1], shape (B, 3, S, S).
            class_index: class of each crop, (B,) int64 in [0, num_classes).
            points: camera points of the crop's depth, (B, 3, L, L), for ``inputs="rgbd"``.
            K_crop: intrinsics of the label-resolution crop, (B, 3, 3), for ``inputs="rgbd"``.

        Returns:
            mask logits (B, L, L) and, for "l1", coordinates in [0, 1] (B, 3, L, L), for
            "bins", logits (B, 3, bins, L, L).
        """
        if class_index.shape != rgb.shape[:1]:
            raise ValueError(
                f"class_index: expected shape ({rgb.shape[0]},), got {tuple(class_index.shape)}"
            )
        if bool((class_index < 0).any() or (class_index >= self.hparams.num_classes).any()):
            raise ValueError(
                f"class_index: expected values in [0, {self.hparams.num_classes}), "
                f"got {class_index.tolist()}"
            )
        image = network_input(self.normalize_image(rgb), self.hparams.inputs, points, K_crop)
        features = self.head(self.network(image))
        b, _, h, w = features.shape
        weight, bias = self.class_weight[class_index], self.class_bias[class_index]
        out = torch.einsum("bpf,bfhw->bphw", weight, features) + bias[..., None, None]
        mask_logits = out[:, 0]
        if self.hparams.coordinates == "bins":
            return mask_logits, out[:, 1:].reshape(b, 3, self.hparams.bins, h, w)
        return mask_logits, torch.sigmoid(out[:, 1:])

    def predict(self, batch: Mapping[str, Tensor]) -> tuple[Tensor, Tensor]:
        """:meth:`forward` on a batch of crops: the inputs it needs are read from the batch."""
        return self(batch["rgb"], batch["class_index"], batch.get("points"), batch.get("K_crop"))

    # ----------------------------------------------------------------- losses
    def _loss(self, batch: dict[str, Tensor]) -> tuple[Tensor, Tensor, Tensor]:
        mask_logits, prediction = self.predict(batch)
        mask = batch["mask"]
        candidates = symmetric_coordinate_targets(batch["coords"], batch["symmetry_transforms"])
        targets = self.normalize(candidates, batch).clamp(0.0, 1.0)
        coordinate = symmetric_coordinate_loss(prediction, targets, mask, self.hparams.coordinates)
        mask_term = mask_loss(mask_logits, mask)
        total = self.hparams.mask_weight * mask_term + self.hparams.coordinate_weight * coordinate
        return total, mask_term, coordinate
