"""Checkpointing that keeps ``checkpoints/last.ckpt`` at the latest training state, intact.

Lightning's ModelCheckpoint writes ``last.ckpt`` only when it saves a regular checkpoint (at a
validation, for a monitored metric) and at the end of training only if it never wrote one. A run
stopped at ``max_steps`` between two validations, or killed, would resume from the last
validation instead of where it stopped. :class:`LastStepCheckpoint` also writes ``last.ckpt``
every ``last_every_n_train_steps`` steps and at the end of training.

Lightning writes a checkpoint file in place, so a run killed while writing leaves a truncated
file. :class:`AtomicCheckpointIO` (a trainer plugin) writes to a temporary name in the same
directory and renames it, so a checkpoint on disk is always complete.

What a checkpoint holds: Lightning's training state (weights, optimiser, loops, callbacks, the
model's hyperparameters) and, under ``"posenet"`` (:class:`RunRecord`, written by train.py),
what evaluation needs besides the weights: the model's class and how dataset objects map to the
model's classes (``{"classes": "category"}``, or ``{"classes": "object", "object_ids": [...]}``:
class k is the k-th obj_id). :func:`load_checkpoint` is the one reader: it finds the run's
``config.yaml``, checks that the checkpoint is the model that configuration describes, and
returns the model in eval mode with its class mapping, so that evaluation never re-derives it.
"""

from __future__ import annotations

import logging
import os
import pickle
import random
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import torch
from lightning.pytorch.callbacks import Callback, ModelCheckpoint
from lightning.pytorch.plugins.io import TorchCheckpointIO
from omegaconf import DictConfig, OmegaConf

from posenet.atomic_io import atomic_destination
from posenet.run_files import CONFIG_FILE, load_run_config

__all__ = [
    "CHECKPOINT_KEY",
    "AtomicCheckpointIO",
    "LastStepCheckpoint",
    "LoadedCheckpoint",
    "RandomStates",
    "RunRecord",
    "find_run_config",
    "load_checkpoint",
    "read_checkpoint",
]

log = logging.getLogger(__name__)

CHECKPOINT_KEY = "posenet"
"""The checkpoint entry :class:`RunRecord` writes."""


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


class RandomStates(Callback):
    """Keeps the main process's torch (CPU and CUDA), numpy and Python random states in every
    checkpoint and restores them when the resumed run starts training.

    Restored in ``on_train_start``, after the training loader's iterator is made (making one
    draws from torch's generator), so the next batch sees the state the interrupted run had after
    its last saved batch. numpy's state is stored as plain lists: checkpoints load with
    ``torch.load(weights_only=True)``.
    """

    def __init__(self) -> None:
        self._restored: dict[str, Any] | None = None

    def state_dict(self) -> dict[str, Any]:
        import numpy as np
        import torch

        name, keys, position, has_gauss, gauss = np.random.get_state()
        states = {
            "torch": torch.get_rng_state(),
            "numpy": [name, keys.tolist(), int(position), int(has_gauss), float(gauss)],
            "python": random.getstate(),
        }
        if torch.cuda.is_available() and torch.cuda.is_initialized():
            states["cuda"] = torch.cuda.get_rng_state_all()
        return states

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        self._restored = dict(state_dict) if state_dict else None

    def on_train_start(self, trainer: Any, pl_module: Any) -> None:
        import numpy as np
        import torch

        states, self._restored = self._restored, None
        if states is None:
            return
        torch.set_rng_state(states["torch"])
        name, keys, position, has_gauss, gauss = states["numpy"]
        np.random.set_state((name, np.asarray(keys, dtype=np.uint32), position, has_gauss, gauss))
        random.setstate(tuple(v if not isinstance(v, list) else tuple(v) for v in states["python"]))
        if "cuda" in states and torch.cuda.is_available():
            torch.cuda.set_rng_state_all(states["cuda"])


def _class_path(module: Any) -> str:
    return f"{type(module).__module__}.{type(module).__qualname__}"


class RunRecord(Callback):
    """Writes the model's class and the data's class mapping into every checkpoint.

    The mapping comes from the data module's ``class_mapping()``
    (:meth:`posenet.data.datamodule.PoseDataModule.class_mapping`); data modules without classes
    (the rotation experiments) record none.
    """

    def on_save_checkpoint(
        self, trainer: pl.Trainer, pl_module: pl.LightningModule, checkpoint: dict[str, Any]
    ) -> None:
        datamodule = getattr(trainer, "datamodule", None)
        mapping = getattr(datamodule, "class_mapping", None)
        checkpoint[CHECKPOINT_KEY] = {
            "model": _class_path(pl_module),
            "classes": mapping() if callable(mapping) else None,
        }


def find_run_config(
    ckpt_path: str | os.PathLike, run_config: str | os.PathLike | None = None
) -> Path:
    """The run configuration of a checkpoint: ``run_config``, or config.yaml beside it or above
    (train.py writes it in the run directory, the checkpoint in ``checkpoints/``).

    Raises:
        ValueError: naming ``run_config`` when there is none.
    """
    ckpt_path = Path(ckpt_path)
    if run_config:
        path = Path(run_config)
        if not path.is_file():
            raise ValueError(f"run_config: no run configuration at {path}")
        return path
    for directory in (ckpt_path.parent, ckpt_path.parent.parent):
        if (directory / CONFIG_FILE).is_file():
            return directory / CONFIG_FILE
    raise ValueError(
        f"run_config: no {CONFIG_FILE} next to the checkpoint {ckpt_path} or in "
        f"{ckpt_path.parent.parent}; name the run's configuration with run_config=<path>"
    )


def _checkpoint_globals() -> list[Any]:
    # The classes the hyperparameters of a checkpoint written before train.py converted its
    # arguments to plain containers pickle (Hydra handed the models DictConfigs); torch's
    # weights-only unpickler accepts these and nothing else.
    import collections
    import typing

    from omegaconf import ListConfig
    from omegaconf.base import ContainerMetadata, Metadata
    from omegaconf.nodes import AnyNode

    return [
        DictConfig,
        ListConfig,
        ContainerMetadata,
        Metadata,
        AnyNode,
        typing.Any,
        dict,
        list,
        int,
        collections.defaultdict,
    ]


@dataclass(frozen=True)
class LoadedCheckpoint:
    """A trained model ready to evaluate.

    Attributes:
        model: the LightningModule with the checkpoint's weights, in eval mode.
        run: the run's configuration.
        run_config: where it was read.
        classes: ``"category"`` or ``"object"`` (how dataset objects map to model classes), or
            None for models without classes.
        object_ids: for ``"object"``, the obj_id of each class, in class order.
        global_step: the optimisation steps the weights had.
    """

    model: pl.LightningModule
    run: DictConfig
    run_config: Path
    classes: str | None
    object_ids: tuple[int, ...] | None
    global_step: int


def _load_failure(error: BaseException) -> str:
    # The reason in torch's message, without its advice to retry with weights_only=False (unsafe,
    # and no help for a truncated or foreign file) or its pointers to the documentation.
    text = str(error).split("WeightsUnpickler error:")[-1]
    boilerplate = ("Weights only load failed", "Please file an issue", "Check the documentation")
    lines = [line.strip() for line in text.splitlines()]
    reasons = [line for line in lines if line and not line.startswith(boilerplate)]
    return reasons[0] if reasons else type(error).__name__


def read_checkpoint(ckpt_path: str | os.PathLike) -> dict[str, Any]:
    """A Lightning checkpoint's contents, read with torch's weights-only unpickler on the CPU.

    Raises:
        ValueError: naming ``ckpt_path``: a file torch cannot read (truncated, foreign) or that
            is not a Lightning checkpoint.
    """
    try:
        with torch.serialization.safe_globals(_checkpoint_globals()):
            checkpoint = torch.load(ckpt_path, map_location="cpu", weights_only=True)
    except Exception as error:  # noqa: BLE001 - garbage makes torch's unpickler raise anything
        raise ValueError(
            f"ckpt_path: {ckpt_path} is not a readable checkpoint ({_load_failure(error)})"
        ) from None
    if not isinstance(checkpoint, Mapping) or "state_dict" not in checkpoint:
        raise ValueError(f"ckpt_path: {ckpt_path} is not a Lightning checkpoint (no state_dict)")
    return dict(checkpoint)


def _legacy_object_ids(run: DictConfig, ckpt_path: Path) -> tuple[int, ...]:
    # Checkpoints written before RunRecord: the data module's rule over the run's sources, which
    # must still be where the run had them (no other mapping is a substitute).
    from posenet.data import SceneDataset

    ids: set[int] = set()
    for name, source in (OmegaConf.select(run, "data.sources") or {}).items():
        root = Path(str(source["root"]))
        if not root.is_dir():
            raise ValueError(
                f"ckpt_path: {ckpt_path} does not record its object classes (it predates "
                f"posenet's run record) and the run's source {name} is gone from {root}; "
                "restore the dataset there or retrain"
            )
        ids |= {int(i) for i in SceneDataset(root).models}
    return tuple(sorted(ids))


def load_checkpoint(
    ckpt_path: str | os.PathLike,
    run_config: str | os.PathLike | None = None,
    device: str | torch.device = "cpu",
) -> LoadedCheckpoint:
    """Load a posenet checkpoint for evaluation (see the module docstring).

    Args:
        ckpt_path: a checkpoint train.py wrote (``<run>/checkpoints/last.ckpt``).
        run_config: the run's configuration; None looks beside and above the checkpoint.
        device: where the model goes.

    Returns:
        the model, its configuration and its class mapping.

    Raises:
        ValueError: a missing or unreadable checkpoint or configuration, or a checkpoint of
            another model than the configuration's (each message names the argument).
    """
    import hydra

    ckpt_path = Path(ckpt_path)
    if not ckpt_path.is_file():
        raise ValueError(f"ckpt_path: no checkpoint at {ckpt_path}")
    config_path = find_run_config(ckpt_path, run_config)
    run = load_run_config(config_path)
    target = OmegaConf.select(run, "model._target_")
    if not target:
        raise ValueError(f"run_config: {config_path} has no model._target_")
    try:
        model_class = hydra.utils.get_class(str(target))
    except Exception as error:  # noqa: BLE001 - Hydra raises several types for a bad path
        raise ValueError(
            f"run_config: {config_path} names model {target}, which does not import"
        ) from error
    checkpoint = read_checkpoint(ckpt_path)
    record = checkpoint.get(CHECKPOINT_KEY) or {}
    recorded = record.get("model")
    if recorded is not None and recorded != f"{model_class.__module__}.{model_class.__qualname__}":
        raise ValueError(
            f"ckpt_path: {ckpt_path} holds a {recorded} but its run configuration {config_path} "
            f"describes a {target}; name the run's configuration with run_config=<path>"
        )
    if recorded is None:
        log.warning(
            "%s does not record its model class (it predates posenet's run record); loading it as "
            "the %s of %s",
            ckpt_path,
            target,
            config_path,
        )
    classes = record.get("classes") if recorded is not None else None
    if classes is None:
        kind = OmegaConf.select(run, "data.classes")
        classes = {"classes": str(kind)} if kind is not None else None
        if classes is not None and classes["classes"] == "object":
            classes["object_ids"] = list(_legacy_object_ids(run, ckpt_path))
    try:
        with torch.serialization.safe_globals(_checkpoint_globals()):
            model = model_class.load_from_checkpoint(str(ckpt_path), map_location=device)
    except (RuntimeError, KeyError, TypeError, EOFError, pickle.UnpicklingError) as error:
        raise ValueError(
            f"ckpt_path: cannot load {ckpt_path} as a {target} ({_load_failure(error)})"
        ) from None
    object_ids = None
    if classes is not None and classes.get("object_ids") is not None:
        object_ids = tuple(int(i) for i in classes["object_ids"])
    return LoadedCheckpoint(
        model=model.to(device).eval(),
        run=run,
        run_config=config_path,
        classes=None if classes is None else str(classes["classes"]),
        object_ids=object_ids,
        global_step=int(checkpoint.get("global_step", 0)),
    )
