"""Estimates to and from the benchmarks' results files, addressed to a dataset's images.

- Instance level: a BOP results CSV (:mod:`posenet.metrics.bop`), one row per successful
  estimate; a native scene's ``(scene_id, im_id)`` is ``(k // 1000, k % 1000)`` for the k-th
  scene of the evaluated split (:data:`posenet.evaluation.scoring.IMAGES_PER_BOP_SCENE`), a BOP
  scene's are its own.
- Category level: a NOCS results JSON (:mod:`posenet.metrics.nocs_map`) keyed by image id, failed
  fits included (they are false positives of their class).

Reading checks every row against the evaluated images and the dataset's models, and names the
file and line of a row that does not belong.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from posenet.evaluation.scoring import EvaluationImage
from posenet.inference.estimate import PoseEstimate
from posenet.metrics.bop import BopResult, read_bop_results, write_bop_results
from posenet.metrics.nocs_map import NocsPrediction, read_nocs_results, write_nocs_results

__all__ = ["RESULTS_LEVELS", "read_results", "results_level", "write_results"]

RESULTS_LEVELS = {".csv": "instance", ".json": "category"}
"""The benchmark level of each results-file suffix (BOP CSV, NOCS JSON)."""


def results_level(path: str | os.PathLike) -> str:
    """``"instance"`` for a BOP ``.csv``, ``"category"`` for a NOCS ``.json``.

    Raises:
        ValueError: naming ``predictions`` for any other suffix.
    """
    level = RESULTS_LEVELS.get(Path(path).suffix.lower())
    if level is None:
        raise ValueError(
            f"predictions: expected a BOP .csv or a NOCS .json results file, got {path}"
        )
    return level


def write_results(
    directory: str | os.PathLike,
    level: str,
    images: Sequence[EvaluationImage],
    estimates: Sequence[PoseEstimate],
) -> Path:
    """Write claimed estimates as ``predictions.csv`` (instance) or ``predictions.json``
    (category) in ``directory``; returns the path."""
    directory = Path(directory)
    if level == "category":
        predictions: dict[str, list[NocsPrediction]] = {image.image_id: [] for image in images}
        for estimate in estimates:
            predictions[estimate.image_id].append(NocsPrediction.from_estimate(estimate))
        return write_nocs_results(directory / "predictions.json", predictions=predictions)
    by_id = {image.image_id: image for image in images}
    rows = [
        BopResult.from_estimate(e, by_id[e.image_id].scene_id, by_id[e.image_id].im_id)
        for e in estimates
        if e.success
    ]
    return write_bop_results(directory / "predictions.csv", rows)


def read_results(
    path: str | os.PathLike,
    images: Sequence[EvaluationImage],
    models: Mapping[int, Any],
    split: str,
) -> tuple[str, list[PoseEstimate]]:
    """Read a results file as claimed estimates of ``images``.

    Args:
        path: a BOP ``.csv`` or a NOCS ``.json`` results file.
        images: the evaluated images.
        models: the dataset's models (BOP rows must name one).
        split: the evaluated split's name (for the messages).

    Returns:
        ``(level, estimates)``.

    Raises:
        ValueError: naming ``predictions`` (and the file and line): an unknown suffix, a
            malformed file, or a row for an image or object the dataset does not have.
    """
    path = Path(path)
    level = results_level(path)
    if level == "instance":
        by_ids = {(image.scene_id, image.im_id): image for image in images}
        estimates = []
        for number, row in enumerate(read_bop_results(path), start=2):
            image = by_ids.get((row.scene_id, row.im_id))
            if image is None:
                raise ValueError(
                    f"predictions: {path}:{number} names scene_id {row.scene_id}, im_id "
                    f"{row.im_id}, which is not an evaluated image of the {split!r} split "
                    f"({len(images)} images)"
                )
            if row.obj_id not in models:
                raise ValueError(
                    f"predictions: {path}:{number} names obj_id {row.obj_id}, which is not in "
                    f"the dataset's models {sorted(models)}"
                )
            estimates.append(row.to_estimate(image.image_id))
        return level, estimates
    predictions, _ = read_nocs_results(path)
    known = {image.image_id for image in images}
    unknown = sorted(set(predictions) - known)
    if unknown:
        raise ValueError(
            f"predictions: {path} has image ids that are not evaluated images of the {split!r} "
            f"split, for example {unknown[:5]}"
        )
    return level, [
        prediction.to_estimate(image_id)
        for image_id, entries in predictions.items()
        for prediction in entries
    ]
