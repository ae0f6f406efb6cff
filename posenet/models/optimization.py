"""Optimiser and learning-rate schedule shared by every posenet LightningModule.

A schedule is stepped once per optimisation step (``interval: step``) so that its length is the
run's ``trainer.max_steps`` and a resumed run continues the same curve from its checkpoint.
"""

from __future__ import annotations

import math
from collections.abc import Iterable, Mapping
from typing import Any

import lightning.pytorch as pl
import torch
from torch import nn

__all__ = [
    "DEFAULT_OPTIMIZATION",
    "OPTIMIZERS",
    "SCHEDULERS",
    "build_optimizer",
    "build_scheduler",
    "configure_optimization",
    "optimization_options",
]

OPTIMIZERS = ("adam", "adamw")
SCHEDULERS = ("cosine", "constant")


def build_optimizer(
    parameters: Iterable[nn.Parameter],
    name: str = "adam",
    lr: float = 1e-3,
    weight_decay: float = 0.0,
    fused: bool = True,
) -> torch.optim.Optimizer:
    """Adam or AdamW over ``parameters``.

    Args:
        parameters: the parameters to optimise.
        name: "adam" or "adamw".
        lr: learning rate.
        weight_decay: L2 penalty (adam) or decoupled weight decay (adamw).
        fused: use torch's fused kernel where every parameter allows it (CPU or CUDA floating
            tensors). Pass False under fp16 mixed precision: a fused optimizer unscales the
            gradients itself, which Lightning's gradient clipping refuses.
    """
    if not lr > 0:
        raise ValueError(f"lr: expected a positive learning rate, got {lr}")
    parameters = list(parameters)
    # The fused kernel updates every tensor in one pass; torch's default on the CPU is a Python
    # loop over tensors, which costs more than the update itself for small models such as the
    # rotation auto-encoder.
    fused = fused and all(
        p.device.type in ("cpu", "cuda") and p.is_floating_point() for p in parameters
    )
    if name == "adam":
        optimizer = torch.optim.Adam(
            parameters, lr=lr, weight_decay=weight_decay, fused=fused or None
        )
    elif name == "adamw":
        optimizer = torch.optim.AdamW(
            parameters, lr=lr, weight_decay=weight_decay, fused=fused or None
        )
    else:
        raise ValueError(f"optimizer: unknown name {name!r}; expected one of {list(OPTIMIZERS)}")
    optimizer.register_load_state_dict_pre_hook(_keep_kernel_choice)
    return optimizer


def _keep_kernel_choice(optimizer: torch.optim.Optimizer, state_dict: dict) -> dict:
    # A state dict carries its param groups' kernel flags: loading one saved by a differently
    # built optimizer (a checkpoint from before fusing, or another precision) would switch this
    # one's kernel, and a fused optimizer that is no longer fused fails under GradScaler.
    state_dict = {
        **state_dict,
        "param_groups": [dict(group) for group in state_dict["param_groups"]],
    }
    for group in state_dict["param_groups"]:
        for key in ("fused", "foreach"):
            group[key] = optimizer.defaults.get(key)
    return state_dict


def build_scheduler(
    optimizer: torch.optim.Optimizer, name: str, total_steps: int, warmup_steps: int = 0
) -> torch.optim.lr_scheduler.LambdaLR:
    """A per-step schedule: linear warm-up, then cosine decay to zero or a constant rate.

    Args:
        optimizer: the optimiser whose learning rate is scheduled.
        name: "cosine" (decay to 0 at ``total_steps``) or "constant".
        total_steps: length of the run in optimisation steps.
        warmup_steps: steps of linear warm-up from 0 (0 for none).

    Returns:
        a LambdaLR to be stepped after every optimisation step.
    """
    if name not in SCHEDULERS:
        raise ValueError(f"scheduler: unknown name {name!r}; expected one of {list(SCHEDULERS)}")
    if total_steps < 1:
        raise ValueError(f"total_steps: expected >= 1, got {total_steps}")
    if not 0 <= warmup_steps < total_steps:
        raise ValueError(
            f"warmup_steps: expected 0 <= warmup_steps < {total_steps}, got {warmup_steps}"
        )

    def factor(step: int) -> float:
        if step < warmup_steps:
            return (step + 1) / warmup_steps
        if name == "constant":
            return 1.0
        progress = min(1.0, (step - warmup_steps) / (total_steps - warmup_steps))
        return 0.5 * (1.0 + math.cos(math.pi * progress))

    return torch.optim.lr_scheduler.LambdaLR(optimizer, factor)


DEFAULT_OPTIMIZATION: dict[str, Any] = {
    "optimizer": "adam",
    "lr": 1e-3,
    "weight_decay": 0.0,
    "scheduler": "cosine",
    "warmup_steps": 0,
}


def optimization_options(options: Mapping[str, Any] | None) -> dict[str, Any]:
    """``options`` completed with :data:`DEFAULT_OPTIMIZATION`; unknown keys raise ValueError.

    Args:
        options: any of ``optimizer``, ``lr``, ``weight_decay``, ``scheduler``,
            ``warmup_steps``; None for the defaults.
    """
    options = dict(options or {})
    unknown = sorted(set(options) - set(DEFAULT_OPTIMIZATION))
    if unknown:
        raise ValueError(
            f"optimization: unknown keys {unknown}; expected some of {list(DEFAULT_OPTIMIZATION)}"
        )
    return {**DEFAULT_OPTIMIZATION, **options}


def configure_optimization(
    module: pl.LightningModule, options: Mapping[str, Any] | None = None
) -> dict:
    """What ``LightningModule.configure_optimizers`` returns: the optimiser over the module's
    parameters and its per-step schedule, as long as the trainer's run.

    Args:
        module: a LightningModule attached to a trainer.
        options: see :func:`optimization_options`.
    """
    o = optimization_options(options)
    trainer = module.trainer
    total_steps = trainer.max_steps if trainer.max_steps and trainer.max_steps > 0 else None
    if total_steps is None:
        total_steps = int(trainer.estimated_stepping_batches)
    # fp16 mixed precision steps through GradScaler, which cannot clip a fused optimizer's
    # gradients; bf16 and full precision have no scaler.
    fused = not str(trainer.precision).startswith("16")
    optim = build_optimizer(
        module.parameters(), o["optimizer"], float(o["lr"]), float(o["weight_decay"]), fused
    )
    schedule = build_scheduler(optim, o["scheduler"], total_steps, int(o["warmup_steps"]))
    return {"optimizer": optim, "lr_scheduler": {"scheduler": schedule, "interval": "step"}}
