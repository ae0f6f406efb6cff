"""Training throughput per experiment: images per second (forward, backward and optimiser step) at
the model's default resolution, and the share of a step's time spent waiting for data.

    python -m benchmarks.bench_training
        [--experiments nocs coords direct rotation_pose rotation_sanity]
        [--scenes 40] [--steps 30] [--repeats 5] [--threads 1] [--workers 1] [--devices cpu cuda]

Each experiment's default configuration (configs/experiment/*.yaml) is composed as train.py
composes it; its dataset is generated with ``--scenes`` scenes under data/bench/ on first use
(the full-size defaults need minutes). Two figures per experiment:

- compute: the median over ``--repeats`` of one optimisation step on a fixed batch, as
  images (crops, or rotations) per second;
- data wait: ``--steps`` steps through the real training DataLoader (``--workers`` worker
  processes, the experiment's augmentation), timing how long each ``next(loader)`` blocks; the
  share is that time over the total. A share near 0 means the loader keeps up with the model.

- framework: the same ``--steps`` through Lightning's ``Trainer.fit`` with the experiment's
  trainer settings (logger, checkpoints, progress bar and validation off), the median time
  between the ends of successive steps, beside the bare loop's time per step (data wait
  included): their ratio is what the framework around the step costs.

Each figure is measured on every device of ``--devices`` the machine has (CUDA when present,
the CPU rows in the same run); on a GPU the batch is copied to the device inside the timed step.
"""

from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import torch
from hydra import compose, initialize_config_dir
from hydra.utils import instantiate
from lightning.pytorch.callbacks import Callback

from benchmarks.harness import (
    add_run_options,
    synchronizer,
    time_call,
    torch_devices,
    use_threads,
    write_report,
)

REPO_ROOT = Path(__file__).resolve().parents[1]
EXPERIMENTS = ("nocs", "coords", "direct", "rotation_pose", "rotation_sanity")
QUICK_ARGS = ("--experiments", "rotation_sanity", "--steps", "3", "--repeats", "1")
"""Options of the smoke configuration that ``python -m benchmarks.run --quick`` uses."""


def _config(experiment: str, scenes: int, workers: int):
    overrides = [
        f"experiment={experiment}",
        f"paths.root_dir={REPO_ROOT}",
        f"paths.output_dir={REPO_ROOT / 'benchmarks' / 'results' / 'training_run'}",
    ]
    if experiment != "rotation_sanity":
        overrides += [
            f"data.sources.synthetic.root={REPO_ROOT / 'data' / 'bench' / experiment}",
            f"data.sources.synthetic.generate.num_scenes={scenes}",
            f"data.num_workers={workers}",
        ]
    with initialize_config_dir(config_dir=str(REPO_ROOT / "configs"), version_base="1.3"):
        return compose("train", overrides=overrides)


def _to_device(batch: dict, device: torch.device) -> dict:
    return {
        key: value.to(device) if torch.is_tensor(value) else value for key, value in batch.items()
    }


def _step_function(model: torch.nn.Module, batch: dict, device: torch.device) -> tuple:
    optimizer = torch.optim.Adam(model.parameters(), lr=1e-4)

    def step() -> None:
        loss = model.training_step(_to_device(batch, device), 0)
        optimizer.zero_grad()
        loss.backward()
        optimizer.step()

    return step, optimizer


class _StepClock(Callback):
    """The time at the end of every training step; stops the fit after ``steps`` steps (the
    experiment's own ``max_steps`` stays, so its learning-rate schedule is the real one)."""

    def __init__(self, steps: int) -> None:
        self.steps = steps
        self.ends: list[float] = []

    def on_train_batch_end(self, trainer, *args, **kwargs) -> None:
        self.ends.append(time.perf_counter())
        if len(self.ends) >= self.steps:
            trainer.should_stop = True


def _lightning_step_seconds(cfg, steps: int, device) -> float:
    """Median seconds per step of ``steps`` steps of ``Trainer.fit`` (the first two skipped:
    loader start-up and lazy initialisation)."""
    torch.manual_seed(0)
    clock = _StepClock(steps + 2)
    trainer = instantiate(
        cfg.trainer,
        accelerator="gpu" if device.type == "cuda" else "cpu",
        devices=1,
        logger=False,
        callbacks=[clock],
        enable_checkpointing=False,
        enable_progress_bar=False,
        enable_model_summary=False,
        limit_val_batches=0,
        num_sanity_val_steps=0,
        plugins=None,
    )
    trainer.fit(instantiate(cfg.model), datamodule=instantiate(cfg.data))
    return statistics.median(b - a for a, b in zip(clock.ends[2:], clock.ends[3:]))


def _batch_size(batch: dict) -> int:
    return int(batch["rgb"].shape[0] if "rgb" in batch else batch["R"].shape[0])


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--experiments", nargs="+", default=list(EXPERIMENTS), choices=EXPERIMENTS)
    parser.add_argument(
        "--scenes", type=int, default=40, help="scenes of each generated benchmark dataset"
    )
    parser.add_argument("--steps", type=int, default=30, help="steps through the DataLoader")
    parser.add_argument(
        "--workers", type=int, default=1, help="DataLoader workers (data.num_workers)"
    )
    add_run_options(parser)
    args = parser.parse_args()
    os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
    settings = {**vars(args), **use_threads(args.threads)}

    rows = []
    for experiment in args.experiments:
        cfg = _config(experiment, args.scenes, args.workers)
        datamodule = instantiate(cfg.data)
        datamodule.prepare_data()
        datamodule.setup("fit")
        loader = datamodule.train_dataloader()
        for device in torch_devices(args.devices):
            torch.manual_seed(0)
            model = instantiate(cfg.model).to(device)
            # training_step logs through a trainer; outside one, logging is a no-op.
            model.log = lambda *a, **k: None
            model.train()
            iterator = iter(loader)
            batch = next(iterator)
            size = _batch_size(batch)
            step, _ = _step_function(model, batch, device)
            sync = synchronizer(device)
            seconds = time_call(step, repeats=args.repeats, warmup=1, sync=sync)

            waited = total = 0.0
            for _ in range(args.steps):
                start = time.perf_counter()
                try:
                    data = next(iterator)
                except StopIteration:
                    iterator = iter(loader)
                    data = next(iterator)
                fetched = time.perf_counter()
                step_for, _ = _step_function(model, data, device)
                step_for()
                if sync is not None:
                    sync()
                waited += fetched - start
                total += time.perf_counter() - start
            bare = total / args.steps
            framework = _lightning_step_seconds(cfg, args.steps, device)
            encoder = cfg.model.get("encoder", "mlp")
            crop = cfg.data.get("crop", {}).get("crop_size", "-")
            rows.append(
                [
                    experiment,
                    cfg.model._target_.rsplit(".", 1)[-1],
                    encoder,
                    crop,
                    size,
                    str(device),
                    size / seconds,
                    1000.0 * seconds,
                    100.0 * waited / total,
                    1000.0 * bare,
                    1000.0 * framework,
                    framework / bare,
                    args.workers,
                    args.threads,
                ]
            )
    write_report(
        "training_throughput",
        [
            "experiment",
            "model",
            "encoder",
            "input px",
            "batch",
            "device",
            "images/s",
            "step ms",
            "data wait %",
            "bare loop ms/step",
            "Lightning ms/step",
            "Lightning / bare",
            "workers",
            "threads",
        ],
        rows,
        settings=settings,
        notes="images/s: forward + backward + Adam step on a fixed batch (median); data wait: "
        "share of wall time blocked on the DataLoader over --steps real training steps; bare "
        "loop: those steps' mean wall time; Lightning: the median step of Trainer.fit on the "
        "same data, model and optimiser settings",
    )


if __name__ == "__main__":
    main()
