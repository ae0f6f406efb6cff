"""Logging of the pose accuracy metric at the end of a validation or test epoch."""

from __future__ import annotations

import lightning.pytorch as pl

from posenet.metrics.pose_accuracy import PoseAccuracy

__all__ = ["log_pose_accuracy"]


def log_pose_accuracy(
    module: pl.LightningModule, stage: str, metric: PoseAccuracy
) -> dict[str, float]:
    """Log every value of ``metric.compute()`` as ``<stage>/<name>`` (``count``: the samples
    scored, over every process) and reset the metric.

    The metric synchronises its states across processes in ``compute``, so every rank logs the
    same values.

    Args:
        module: the LightningModule that logs.
        stage: "val" or "test".
        metric: the accumulated metric.

    Returns:
        the logged values by name.
    """
    values = {name: float(value) for name, value in metric.compute().items()}
    for name, value in values.items():
        # The values are already those of every process (torchmetrics reduced its states);
        # averaging equal values changes nothing, and tells Lightning they are global.
        module.log(f"{stage}/{name}", value, prog_bar=name == "acc_10deg10cm", sync_dist=True)
    metric.reset()
    return values
