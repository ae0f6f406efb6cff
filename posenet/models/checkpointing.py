"""Checkpointing that keeps ``checkpoints/last.ckpt`` at the latest training state, intact.

Lightning's ModelCheckpoint writes ``last.ckpt`` only when it saves a regular checkpoint (at a
validation, for a monitored metric) and at the end of training only if it never wrote one. A run
stopped at ``max_steps`` between two validations, or killed, would resume from the last
validation instead of where it stopped. :class:`LastStepCheckpoint` also writes ``last.ckpt``
every ``last_every_n_train_steps`` steps and at the end of training.

Lightning writes a checkpoint file in place, so a run killed while writing leaves a truncated
file. :class:`AtomicCheckpointIO` (a trainer plugin) writes to a temporary name in the same
directory and renames it, so a checkpoint on disk is always complete.
"""

from __future__ import annotations

import os
from typing import Any

import lightning.pytorch as pl
from lightning.pytorch.callbacks import ModelCheckpoint
from lightning.pytorch.plugins.io import TorchCheckpointIO

from posenet.atomic_io import atomic_destination

__all__ = ["AtomicCheckpointIO", "LastStepCheckpoint"]


class AtomicCheckpointIO(TorchCheckpointIO):
    """TorchCheckpointIO that writes each checkpoint to a temporary file, then renames it."""

    def save_checkpoint(
        self, checkpoint: dict[str, Any], path: str | os.PathLike, storage_options: Any = None
    ) -> None:
        with atomic_destination(path) as tmp:
            super().save_checkpoint(checkpoint, tmp, storage_options)


class LastStepCheckpoint(ModelCheckpoint):
    """ModelCheckpoint whose ``last.ckpt`` is refreshed periodically and at the end of training.

    Args:
        last_every_n_train_steps: refresh ``last.ckpt`` every this many optimisation steps
            (None or 0: only when ModelCheckpoint saves, and at the end).
        args, kwargs: those of :class:`lightning.pytorch.callbacks.ModelCheckpoint`; ``save_last``
            must be true for ``last.ckpt`` to exist.
    """

    def __init__(
        self, *args: Any, last_every_n_train_steps: int | None = None, **kwargs: Any
    ) -> None:
        super().__init__(*args, **kwargs)
        if last_every_n_train_steps is not None and last_every_n_train_steps < 0:
            raise ValueError(
                f"last_every_n_train_steps: expected >= 0 or None, got {last_every_n_train_steps}"
            )
        self.last_every_n_train_steps = last_every_n_train_steps or 0
        self._last_saved_step = -1

    def _save_last_checkpoint(self, trainer: pl.Trainer, monitor_candidates: dict) -> None:
        # ModelCheckpoint's own hook for last.ckpt; every path through it is recorded.
        super()._save_last_checkpoint(trainer, monitor_candidates)
        if self.save_last:
            self._last_saved_step = trainer.global_step

    def _refresh_last(self, trainer: pl.Trainer) -> None:
        if (
            self.save_last
            and self._last_saved_step != trainer.global_step
            and not trainer.sanity_checking
        ):
            self._save_last_checkpoint(trainer, self._monitor_candidates(trainer))

    def on_train_batch_end(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, *args: Any, **kwargs: Any
    ) -> None:
        super().on_train_batch_end(trainer, pl_module, *args, **kwargs)
        every = self.last_every_n_train_steps
        if every and trainer.global_step % every == 0:
            self._refresh_last(trainer)

    def on_train_end(self, trainer: pl.Trainer, pl_module: pl.LightningModule) -> None:
        super().on_train_end(trainer, pl_module)
        self._refresh_last(trainer)
