"""The rotation auto-encoder of Zhou et al. (CVPR 2019): the sanity test of a representation.

An MLP maps a rotation matrix (flattened row-major, 9 values) to the raw vector of one
representation; :func:`posenet.geometry.rotations.to_matrix` maps it back, and the matrix is
compared with the input by the same loss for every representation. A continuous representation
can learn the identity map everywhere; a discontinuous one (3 or 4 numbers) fails near its
discontinuities, which shows in the tail of the test errors.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from typing import Any

import lightning.pytorch as pl
import torch
from torch import Tensor
from torchmetrics import MaxMetric, MeanMetric

from posenet.geometry.rotations import geodesic_distance, rotation_angle
from posenet.models.losses import rotation_loss
from posenet.models.optimization import configure_optimization, optimization_options
from posenet.models.rotation_head import RotationHead

__all__ = ["RotationAutoencoder"]

_MATRIX_LOSSES = ("chordal", "geodesic")


class RotationAutoencoder(pl.LightningModule):
    """Rotation matrix -> raw representation vector -> rotation matrix.

    Args:
        rotation: the representation (see :data:`posenet.geometry.rotations.REPRESENTATIONS`).
        loss: "chordal" (squared Frobenius distance, the matrix MSE of the reference test) or
            "geodesic" (the angle, stable form).
        hidden: widths of the MLP's hidden layers (128, 128, 128 in the reference test).
        negative_slope: slope of the LeakyReLU activations.
        optimization: optimiser and schedule
            (:func:`posenet.models.optimization.optimization_options`).

    Batches are dicts with ``R`` of shape (B, 3, 3). ``test_step`` returns the per-sample
    rotation error and ground-truth angle (radians) for
    :class:`posenet.models.error_recorder.TestErrorRecorder`.
    """

    def __init__(
        self,
        rotation: str = "rot6d",
        loss: str = "chordal",
        hidden: Sequence[int] = (128, 128, 128),
        negative_slope: float = 0.01,
        optimization: Mapping[str, Any] | None = None,
    ) -> None:
        super().__init__()
        if loss not in _MATRIX_LOSSES:
            raise ValueError(f"loss: unknown loss {loss!r}; expected one of {list(_MATRIX_LOSSES)}")
        optimization_options(optimization)
        self.save_hyperparameters()
        self.head = RotationHead(9, rotation, hidden=tuple(hidden), negative_slope=negative_slope)
        self.val_error = MeanMetric()
        self.val_max_error = MaxMetric()

    def forward(self, R: Tensor) -> Tensor:
        """Reconstructed rotations (B, 3, 3) of input rotations (B, 3, 3)."""
        if R.shape[-2:] != (3, 3):
            raise ValueError(f"R: expected shape (..., 3, 3), got {tuple(R.shape)}")
        return self.head.to_matrix(self.head(R.flatten(-2)))

    def training_step(self, batch: dict[str, Tensor], batch_idx: int) -> Tensor:
        R = batch["R"]
        loss = rotation_loss(self.hparams.loss, self(R), R)
        self.log("train/loss", loss, prog_bar=True, batch_size=R.shape[0])
        return loss

    def validation_step(self, batch: dict[str, Tensor], batch_idx: int) -> None:
        R = batch["R"]
        error = torch.rad2deg(geodesic_distance(self(R), R))
        self.val_error.update(error)
        self.val_max_error.update(error)

    def on_validation_epoch_end(self) -> None:
        self.log("val/rotation_error_deg", self.val_error.compute(), prog_bar=True)
        self.log("val/rotation_error_max_deg", self.val_max_error.compute())
        self.val_error.reset()
        self.val_max_error.reset()

    def test_step(self, batch: dict[str, Tensor], batch_idx: int) -> dict[str, Tensor]:
        R = batch["R"]
        error = geodesic_distance(self(R), R)
        self.log("test/rotation_error_deg", torch.rad2deg(error).mean(), batch_size=R.shape[0])
        return {"rotation_error": error, "gt_angle": rotation_angle(R)}

    def configure_optimizers(self) -> dict:
        return configure_optimization(self, self.hparams.optimization)
