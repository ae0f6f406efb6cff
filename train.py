"""Train a posenet model.

    python train.py experiment=<name> [debug=smoke]
    python train.py experiment=nocs ckpt_path=outputs/nocs/<run>/checkpoints/last.ckpt
    python train.py -m experiment=rotation_sanity model.rotation=euler,rot6d seed=0,1,2

The experiments (configs/experiment): nocs, coords, direct, rotation_sanity, rotation_pose and
rotation_points, and their GPU variants.

Each run writes to its own directory (configs/hydra): ``config.yaml`` (the resolved
configuration), the logs, ``checkpoints/last.ckpt`` and, for the rotation experiments,
``test_errors.npz``. A configured dataset that is missing is generated first by the data module's
``prepare_data`` (configs/data); ``ckpt_path`` resumes a run where it stopped, exactly: the
training sampler's position and the random states are in the checkpoint, so the resumed run
gives the losses and weights the uninterrupted run gives.

Exit status of ``python train.py``: 0 when the run finished; 2 for a refused option or file (one
line on stderr naming it, checked before anything is written or generated); 143 when stopped by
SIGTERM and 130 when stopped by SIGINT (Ctrl-C), after ``checkpoints/last.ckpt`` was written.
"""

from __future__ import annotations

import logging
import signal
import sys
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import hydra
from hydra.errors import InstantiationException
from lightning.pytorch.utilities import rank_zero_only
from omegaconf import DictConfig, OmegaConf

log = logging.getLogger(__name__)


class TrainingInterrupted(Exception):
    """The run was stopped by a signal; Lightning wrote ``last.ckpt`` before it stopped.

    Attributes:
        signal: ``signal.SIGTERM`` or ``signal.SIGINT``.
        step: the optimisation steps done.
        checkpoint: the run's ``last.ckpt`` ("" when none was written).
    """

    def __init__(self, signum: signal.Signals, step: int, checkpoint: str) -> None:
        resume = f"; resume with ckpt_path={checkpoint}" if checkpoint else ""
        super().__init__(f"stopped by {signum.name} at step {step}{resume}")
        self.signal = signum
        self.step = step
        self.checkpoint = checkpoint


_ABSENT = object()


def _check_integer(cfg: DictConfig, key: str, minimum: int, allowed: tuple = ()) -> None:
    """Refuse option ``key`` unless it is an integer >= ``minimum`` or one of ``allowed``
    (None is null); a configuration without the key (another data module) passes."""
    value = OmegaConf.select(cfg, key, default=_ABSENT)
    if value is _ABSENT:
        return
    integer = isinstance(value, int) and not isinstance(value, bool)
    if (integer and value >= minimum) or any(
        value is a if a is None else integer and value == a for a in allowed
    ):
        return
    wanted = [f"an integer >= {minimum}", *("null" if a is None else str(a) for a in allowed)]
    raise ValueError(f"{key}: expected {' or '.join(wanted)}, got {value!r}")


def _check_options(cfg: DictConfig) -> None:
    """Refuse bad options before anything is written or generated, naming the option.

    Checks the numbers that torch and Lightning would otherwise refuse late, or with messages that
    name none of our options, and that ``ckpt_path`` is a readable Lightning checkpoint.
    """
    from posenet.models.checkpointing import read_checkpoint

    _check_integer(cfg, "seed", 0)
    if cfg.seed > 2**32 - 1:
        # The range of the seeds of numpy and Lightning's seed_everything.
        raise ValueError(f"seed: expected an integer < 2**32, got {cfg.seed}")
    _check_integer(cfg, "torch_threads", 1, allowed=(None, 0))
    # max_steps=-1 is Lightning's "no step limit" (the run then ends at trainer.max_epochs).
    _check_integer(cfg, "trainer.max_steps", 1, allowed=(-1,))
    _check_integer(cfg, "data.batch_size", 1)
    _check_integer(cfg, "data.eval_batch_size", 1)
    _check_integer(cfg, "data.num_workers", 0)
    _check_integer(cfg, "data.epoch_size", 1, allowed=(None,))
    ckpt_path = cfg.get("ckpt_path")
    if ckpt_path is not None:
        if not Path(ckpt_path).is_file():
            raise ValueError(f"ckpt_path: no checkpoint at {ckpt_path}")
        read_checkpoint(ckpt_path)


def _run_stage(trainer: Any, stage: str, **kwargs: Any) -> None:
    """``trainer.fit`` or ``trainer.test``; a stop by a signal raises TrainingInterrupted."""
    from lightning.pytorch.utilities.exceptions import SIGTERMException

    try:
        getattr(trainer, stage)(**kwargs)
    except SystemExit as stop:
        # Lightning ends a run on SIGTERM with SIGTERMException, a SystemExit of status 0, and on
        # Ctrl-C with sys.exit(1) in its KeyboardInterrupt handler, each after its exception
        # hooks wrote last.ckpt: a script chaining runs would take the first for a success.
        if isinstance(stop, SIGTERMException):
            signum = signal.SIGTERM
        elif isinstance(stop.__context__, KeyboardInterrupt):
            signum = signal.SIGINT
        else:
            raise
        raise _interrupted(trainer, signum) from None
    if trainer.received_sigterm:
        # A SIGTERM during validation, the last step or testing lets Lightning finish the stage.
        raise _interrupted(trainer, signal.SIGTERM)


def _interrupted(trainer: Any, signum: signal.Signals) -> TrainingInterrupted:
    callback = trainer.checkpoint_callback
    checkpoint = callback.last_model_path if callback is not None else ""
    return TrainingInterrupted(signum, trainer.global_step, checkpoint or "")


def _instantiate(node: DictConfig, **kwargs: Any) -> Any:
    # Hydra wraps errors raised by constructors; a ValueError of ours already names the argument,
    # what was expected and what was given, so it is raised as it is. Arguments are converted to
    # plain lists and dicts: checkpoints then hold no OmegaConf objects and load with
    # torch.load(weights_only=True).
    try:
        return hydra.utils.instantiate(node, _convert_="all", **kwargs)
    except InstantiationException as error:
        if isinstance(error.__cause__, ValueError):
            raise error.__cause__ from None
        raise


def _instantiate_group(group: DictConfig | None) -> list[Any]:
    """Instantiate every entry of a group of named objects (callbacks, loggers); None is off."""
    if group is None:
        return []
    return [_instantiate(node) for node in group.values() if node is not None]


@rank_zero_only
def _save_config(cfg: DictConfig, output_dir: Path) -> None:
    """Claim the run directory: write config.yaml there, refusing a directory that holds
    another run's files unless this run resumes that run (``ckpt_path`` inside it)."""
    from posenet.run_files import claim_run_directory

    ckpt_path = cfg.get("ckpt_path")
    resuming = ckpt_path is not None and Path(ckpt_path).resolve().is_relative_to(
        output_dir.resolve()
    )
    claim_run_directory(cfg, output_dir, resuming=resuming)


def train(cfg: DictConfig, extra_callbacks: Sequence[Any] = ()) -> dict[str, Any]:
    """Fit (and test) the configured model; the body of ``python train.py``.

    Args:
        cfg: the composed configuration of configs/train.yaml.
        extra_callbacks: Lightning callbacks added to the configured ones (a benchmark's
            probes, for example :class:`benchmarks.bench_learning.LearningCurve`).

    Returns:
        ``{"metrics": {name: float}, "checkpoint": path of last.ckpt or None,
        "output_dir": the run directory, "global_step": steps done, "model", "datamodule",
        "trainer"}``.
    """
    import lightning.pytorch as pl
    import torch
    from lightning.pytorch.callbacks import LearningRateMonitor

    from posenet.models.checkpointing import RandomStates, RunRecord

    _check_options(cfg)
    ckpt_path = cfg.get("ckpt_path")
    pl.seed_everything(cfg.seed, workers=True)
    if cfg.get("torch_threads"):
        torch.set_num_threads(int(cfg.torch_threads))
    output_dir = Path(cfg.paths.output_dir)
    output_dir.mkdir(parents=True, exist_ok=True)
    _save_config(cfg, output_dir)

    # The model first: a wrong representation or loss fails before any data is generated.
    model = _instantiate(cfg.model)
    datamodule = _instantiate(cfg.data)
    # RunRecord is not optional: evaluation reads the model class and class mapping it writes.
    callbacks = [
        *_instantiate_group(cfg.get("callbacks")),
        RunRecord(),
        RandomStates(),
        *extra_callbacks,
    ]
    loggers = _instantiate_group(cfg.get("logger"))
    if not loggers:
        # Lightning refuses a learning-rate monitor without a logger to write to.
        callbacks = [c for c in callbacks if not isinstance(c, LearningRateMonitor)]
    options = {}
    if cfg.trainer.get("sync_batchnorm") and cfg.trainer.get("accelerator") == "cpu":
        # torch's SyncBatchNorm runs on GPUs only: DDP on CPUs (gloo) keeps each process's
        # BatchNorm statistics, as a single process would.
        log.info("trainer.sync_batchnorm: off on the CPU (SyncBatchNorm needs GPU modules)")
        options["sync_batchnorm"] = False
    trainer = _instantiate(cfg.trainer, callbacks=callbacks, logger=loggers or False, **options)

    metrics: dict[str, float] = {}
    if cfg.train:
        _run_stage(trainer, "fit", model=model, datamodule=datamodule, ckpt_path=ckpt_path)
        metrics.update({name: float(value) for name, value in trainer.callback_metrics.items()})
    if cfg.test:
        _run_stage(trainer, "test", model=model, datamodule=datamodule)
        metrics.update({name: float(value) for name, value in trainer.callback_metrics.items()})
    checkpoint = trainer.checkpoint_callback.last_model_path if trainer.checkpoint_callback else ""
    if checkpoint:
        # Printed, not logged: scripts read it from stdout whatever the logging settings.
        rank_zero_only(print)(f"checkpoint: {checkpoint}")
    return {
        "metrics": metrics,
        "checkpoint": checkpoint or None,
        "output_dir": output_dir,
        "global_step": trainer.global_step,
        "model": model,
        "datamodule": datamodule,
        "trainer": trainer,
    }


@hydra.main(config_path="configs", config_name="train", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """Hydra entry point: exit status 2 for a refusal, 128 + the signal for a stop by one."""
    try:
        train(cfg)
    except ValueError as error:
        from posenet.run_files import exit_refused

        exit_refused("train.py", error)
    except TrainingInterrupted as stop:
        log.error("train.py: %s", stop)
        sys.exit(128 + int(stop.signal))


if __name__ == "__main__":
    from posenet.run_files import register_run_name_resolver

    # Before Hydra names the run directory: configs/hydra/default.yaml uses ${pid:}.
    register_run_name_resolver()
    main()
