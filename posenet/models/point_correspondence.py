"""Dense correspondences from the object's depth points: per-point NOCS or object coordinates.

The point-cloud counterparts of :class:`~posenet.models.nocs.Nocs` and
:class:`~posenet.models.dense_coords.DenseCoords`. The input is the object's back-projected depth
inside its visible mask (the crops' ``points`` and ``mask``, so ``data.crop.labels`` must be
true), sampled, centred and scaled by :func:`posenet.models.point_input.crop_point_cloud`. A
:class:`~posenet.models.point_encoder.PointNetDense` predicts for each point its normalised
coordinates, regressed (L1) or classified into bins per axis, with the losses of the image
models (the minimum over the symmetry transforms of the ground truth).

The outputs are laid out on the crop's label grid, as the image models' maps, so that the pose
fit (RANSAC-Umeyama on the depth), validation, the estimator, ``eval.py`` and ICP refinement
treat both alike:

- in training the network sees ``num_points`` sampled points and its outputs are written at
  their pixels; the loss is taken there only;
- in evaluation the global feature comes from a sample drawn with ``eval_seed`` (the same draw
  for every crop, so that a crop's outputs do not depend on the other crops of its batch) and
  the outputs are asked for at every valid pixel of the crop (and only there), which all enter
  the fit.

The mask logits are not predicted: they are +20 at the pixels that have outputs and -20
elsewhere, so the fit and the estimator use exactly those pixels. The mask therefore comes from
the crop (the ground-truth visible mask with ground-truth boxes, as SPD and its successors take
a segmentation as given). A crop with fewer than ``min_points`` valid points has no outputs: its
fit fails and counts as a miss.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import torch
from torch import Tensor

from posenet.models.dense_correspondence import CorrespondenceModel
from posenet.models.losses import symmetric_coordinate_loss, symmetric_coordinate_targets
from posenet.models.point_encoder import PointNetDense
from posenet.models.point_input import (
    PointCloudSample,
    check_sampling_options,
    crop_point_cloud,
    valid_crop_points,
)

__all__ = ["PointCorrespondence", "PointNocs", "PointCoords"]

_OBSERVED_LOGIT = 20.0


class PointCorrespondence(CorrespondenceModel):
    """Object's depth points -> per-point normalised coordinates -> a pose fitted to the depth.

    Args:
        num_classes: objects (instance level) or categories (category level) with own outputs.
        coordinates: "l1" (regression) or "bins" (classification into ``bins`` per axis).
        bins: bins per axis for "bins".
        local_widths, global_widths, head_widths: channels of the
            :class:`~posenet.models.point_encoder.PointNetDense`.
        num_points: points sampled from each crop.
        min_points: crops with fewer valid points get no outputs (a failed fit).
        radius_percentile: percentile of the point distances from the centroid taken as the
            normalising radius.
        eval_seed: seed of the point sampling in evaluation (eval mode).
        ransac_threshold: RANSAC inlier threshold, a fraction of the model diameter.
        ransac_iterations: most RANSAC hypotheses per object.
        optimization: optimiser and schedule
            (:func:`posenet.models.optimization.optimization_options`).
    """

    loss_names = ("loss",)

    crop_inputs = ("points", "mask")
    """The crop entries the model reads (evaluation crops must carry them:
    :func:`posenet.evaluation.pipeline.evaluation_crops`)."""

    def __init__(
        self,
        num_classes: int,
        coordinates: str = "l1",
        bins: int = 32,
        local_widths: Sequence[int] = (64, 128),
        global_widths: Sequence[int] = (256,),
        head_widths: Sequence[int] = (128, 64),
        num_points: int = 256,
        min_points: int = 16,
        radius_percentile: float = 90.0,
        eval_seed: int = 0,
        ransac_threshold: float = 0.1,
        ransac_iterations: int = 128,
        optimization: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        self.check_options(num_classes, coordinates, bins, optimization)
        check_sampling_options(num_points, min_points, radius_percentile)
        self.save_hyperparameters()
        outputs = 3 * (bins if coordinates == "bins" else 1)
        self.network = PointNetDense(
            outputs, num_classes, tuple(local_widths), tuple(global_widths), tuple(head_widths)
        )

    def sample_points(self, batch: Mapping[str, Tensor]) -> PointCloudSample:
        """The point clouds of a batch of crops: random in training, drawn with ``eval_seed``
        in eval mode (:func:`~posenet.models.point_input.crop_point_cloud`)."""
        for key in ("points", "mask", "class_index"):
            if key not in batch:
                raise ValueError(
                    f"batch: {type(self).__name__} needs the crops' {key!r} (set "
                    f"data.crop.labels: true), got keys {sorted(batch)}"
                )
        return crop_point_cloud(
            batch["points"],
            batch["mask"],
            self.hparams.num_points,
            # The same draw for every crop: a crop's estimate does not depend on its batch.
            seed=None if self.training else int(self.hparams.eval_seed),
            min_points=self.hparams.min_points,
            radius_percentile=self.hparams.radius_percentile,
        )

    def predict(self, batch: Mapping[str, Tensor]) -> tuple[Tensor, Tensor]:
        """Mask logits (B, L, L) and coordinate outputs on the crops' label grid (see the module
        docstring): for "l1", coordinates in [0, 1] (B, 3, L, L), for "bins", logits
        (B, 3, bins, L, L); zeros where there is no output."""
        points = batch["points"]
        b, _, h, w = points.shape
        sample = self.sample_points(batch)
        class_index = batch["class_index"]
        if self.training:
            index = sample.index
            has_output = torch.ones_like(index, dtype=torch.bool)
            keep = sample.valid
            if bool(keep.all()) or not bool(keep.any()):
                outputs = self.network(sample.points, class_index)
            else:
                # Only the usable crops enter the network: the zeros of a flagged one would
                # shift the BatchNorm statistics of the others.
                kept = self.network(sample.points[keep], class_index[keep])
                outputs = kept.new_zeros(b, kept.shape[1], kept.shape[2])
                outputs = outputs.index_put((keep.nonzero()[:, 0],), kept)
        else:
            # Outputs at every valid pixel: the valid pixels first (a stable sort keeps their
            # order), as many columns as the crop with the most, so that the network does not
            # run on the background.
            cloud, valid = valid_crop_points(points, batch["mask"])
            columns = max(int(valid.sum(dim=1).max()), 1)
            index = (~valid).to(torch.uint8).argsort(dim=1, stable=True)[:, :columns]
            has_output = valid.gather(1, index)
            query = cloud.gather(1, index[..., None].expand(-1, -1, 3))
            query = (query - sample.centroid[:, None]) / sample.radius[:, None, None]
            outputs = self.network(sample.points, class_index, query)
        observed = torch.zeros(b, h * w, dtype=torch.bool, device=points.device)
        observed.scatter_(1, index, has_output)
        grid = outputs.new_zeros(b, outputs.shape[1], h * w)
        grid = grid.scatter(2, index[:, None].expand_as(outputs), outputs)
        observed &= sample.valid[:, None]
        grid = torch.where(observed[:, None], grid, torch.zeros_like(grid))
        mask_logits = torch.where(observed, _OBSERVED_LOGIT, -_OBSERVED_LOGIT).to(grid.dtype)
        mask_logits = mask_logits.view(b, h, w)
        if self.hparams.coordinates == "bins":
            return mask_logits, grid.view(b, 3, self.hparams.bins, h, w)
        return mask_logits, torch.sigmoid(grid).view(b, 3, h, w)

    def _loss(self, batch: dict[str, Tensor]) -> tuple[Tensor]:
        mask_logits, prediction = self.predict(batch)
        # The sampled pixels lie on the mask; the loss is taken at them only.
        labelled = (mask_logits > 0) & batch["mask"].bool()
        if not bool(labelled.any()):
            # Zero, yet connected to the parameters, so that every process of a DDP run
            # still takes part in the gradient reduction.
            return (0.0 * prediction.sum(),)
        candidates = symmetric_coordinate_targets(batch["coords"], batch["symmetry_transforms"])
        targets = self.normalize(candidates, batch).clamp(0.0, 1.0)
        keep = labelled.flatten(1).any(dim=1)
        loss = symmetric_coordinate_loss(
            prediction[keep], targets[keep], labelled[keep], self.hparams.coordinates
        )
        return (loss,)


class PointNocs(PointCorrespondence):
    """Category level: per-point NOCS coordinates and a similarity fit (scale, R, t), as
    :class:`~posenet.models.nocs.Nocs`; ``num_classes`` is 6 for the NOCS categories."""

    frame = "nocs"

    def __init__(
        self, num_classes: int = 6, coordinates: str = "bins", bins: int = 32, **kwargs
    ) -> None:
        super().__init__(num_classes=num_classes, coordinates=coordinates, bins=bins, **kwargs)


class PointCoords(PointCorrespondence):
    """Instance level: per-point object coordinates normalised by the model's box extents and
    a rigid fit, as :class:`~posenet.models.dense_coords.DenseCoords`."""

    frame = "extent"
