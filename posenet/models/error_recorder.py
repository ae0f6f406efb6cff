"""A callback that saves the per-sample rotation errors of the test loop for the ablation report.

The LightningModule's ``test_step`` returns a dict with ``rotation_error`` (radians, (B,)) and
``gt_angle`` (radians, (B,)); the callback gathers them over batches and processes and writes
``test_errors.npz`` (:func:`posenet.run_files.save_test_errors`) from rank zero.
"""

from __future__ import annotations

import os
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import Callback

from posenet.run_files import save_test_errors

__all__ = ["TestErrorRecorder"]


class TestErrorRecorder(Callback):
    """Collect ``rotation_error`` and ``gt_angle`` from test steps; write them to ``path``.

    Args:
        path: the npz file to write, normally ``<run dir>/test_errors.npz``.

    Convention:
        Under DDP the distributed sampler pads the test set to a multiple of the process count,
        so a few samples may appear twice; run the test on one device for exact counts.
    """

    def __init__(self, path: str | os.PathLike) -> None:
        self.path = Path(path)
        self._errors: list[torch.Tensor] = []
        self._angles: list[torch.Tensor] = []

    def on_test_epoch_start(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        self._errors, self._angles = [], []

    def on_test_batch_end(
        self,
        trainer: pl.Trainer,
        pl_module: pl.LightningModule,
        outputs: Any,
        batch: Any,
        batch_idx: int,
        dataloader_idx: int = 0,
    ) -> None:
        if (
            not isinstance(outputs, dict)
            or "rotation_error" not in outputs
            or "gt_angle" not in outputs
        ):
            raise ValueError(
                f"outputs: {type(pl_module).__name__}.test_step must return a dict with "
                "'rotation_error' and 'gt_angle' for TestErrorRecorder, "
                f"got {type(outputs).__name__}"
            )
        self._errors.append(outputs["rotation_error"].detach().reshape(-1))
        self._angles.append(outputs["gt_angle"].detach().reshape(-1))

    def on_test_epoch_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        if not self._errors:
            return
        errors = torch.cat(self._errors)
        angles = torch.cat(self._angles)
        if trainer.world_size > 1:
            errors = pl_module.all_gather(errors).reshape(-1)
            angles = pl_module.all_gather(angles).reshape(-1)
        if trainer.is_global_zero:
            save_test_errors(
                self.path, errors.double().cpu().numpy(), angles.double().cpu().numpy()
            )
