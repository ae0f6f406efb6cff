"""Estimates to and from the benchmarks' results files, addressed to a dataset's images.

- Instance level: a BOP results CSV (:mod:`posenet.metrics.bop`), one row per successful
  estimate; a native scene's ``(scene_id, im_id)`` is ``(k // 1000, k % 1000)`` for the k-th
  scene of the evaluated split (:data:`posenet.evaluation.scoring.IMAGES_PER_BOP_SCENE`), a BOP
  scene's are its own.
- Category level: a NOCS results JSON (:mod:`posenet.metrics.nocs_map`) keyed by image id, failed
  fits included (they are false positives of their class); or the published per-image results
  pickles (:mod:`posenet.metrics.nocs_pickles`, a ``.pkl`` file or a folder of them), which carry
  their own ground truths: :func:`read_pickled_results` builds the evaluated images from them, so
  no dataset is needed. :func:`write_nocs_pickles` writes a checkpoint's estimates in that format,
  one ``results_<split>_<index:04d>.pkl`` per image as NOCS writes them.

Reading checks every row against the evaluated images and the dataset's models, and names the
file and line of a row that does not belong.
"""

from __future__ import annotations

import os
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from posenet.assets.categories import CATEGORIES, category_symmetry
from posenet.evaluation.scoring import (
    IMAGES_PER_BOP_SCENE,
    EvaluationImage,
    TargetObject,
    nocs_predictions,
)
from posenet.geometry.camera import DEFAULT_IMAGE_SIZE, DEFAULT_K
from posenet.inference.estimate import PoseEstimate
from posenet.metrics.bop import BopResult, read_bop_results, write_bop_results
from posenet.metrics.nocs_map import (
    NocsGroundTruth,
    read_nocs_results,
    write_nocs_results,
)
from posenet.metrics.nocs_pickles import (
    NOCS_PICKLE_SUFFIX,
    nocs_pickle_record,
    read_nocs_pickles,
    write_nocs_pickle,
)

__all__ = [
    "RESULTS_LEVELS",
    "carries_ground_truths",
    "read_pickled_results",
    "read_results",
    "results_level",
    "write_nocs_pickles",
    "write_results",
]

RESULTS_LEVELS = {".csv": "instance", ".json": "category", NOCS_PICKLE_SUFFIX: "category"}
"""The benchmark level of each results-file suffix (BOP CSV, NOCS JSON, NOCS results pickle)."""


def carries_ground_truths(path: str | os.PathLike) -> bool:
    """Whether ``path`` is scored against its own ground truths (results pickles: a ``.pkl``
    file or a folder of them) rather than a dataset's."""
    path = Path(path)
    return path.is_dir() or path.suffix.lower() == NOCS_PICKLE_SUFFIX


def results_level(path: str | os.PathLike) -> str:
    """``"instance"`` for a BOP ``.csv``, ``"category"`` for a NOCS ``.json`` or results pickles.

    Raises:
        ValueError: naming ``predictions`` for any other suffix.
    """
    level = "category" if Path(path).is_dir() else RESULTS_LEVELS.get(Path(path).suffix.lower())
    if level is None:
        raise ValueError(
            "predictions: expected a BOP .csv, a NOCS .json results file, or NOCS results "
            f"pickles (a .pkl file or a folder of them), got {path}"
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
        # Every evaluated image is in the file, those without estimates with an empty list.
        predictions = {image.image_id: [] for image in images} | nocs_predictions(estimates)
        return write_nocs_results(directory / "predictions.json", predictions=predictions)
    by_id = {image.image_id: image for image in images}
    rows = [
        BopResult.from_estimate(e, by_id[e.image_id].scene_id, by_id[e.image_id].im_id)
        for e in estimates
        if e.success
    ]
    return write_bop_results(directory / "predictions.csv", rows)


def write_nocs_pickles(
    directory: str | os.PathLike,
    images: Sequence[EvaluationImage],
    estimates: Sequence[PoseEstimate],
    split: str,
) -> Path:
    """Write category-level estimates as the published NOCS results pickles.

    One ``results_<split>_<index:04d>.pkl`` per evaluated image in ``directory`` (created), as
    NOCS's own evaluation writes them, with the image's ground truths, so that
    ``eval.py predictions=<directory>`` (or the authors' scripts) score them without the
    dataset; ``image_path`` is posenet's image id and ``image_id`` the image's index.

    Returns:
        the directory.
    """
    directory = Path(directory)
    directory.mkdir(parents=True, exist_ok=True)
    predictions = nocs_predictions(estimates)
    for image in images:
        record = nocs_pickle_record(
            image.image_id,
            predictions.get(image.image_id, []),
            [target.nocs_ground_truth() for target in image.targets],
            image_id=image.index,
        )
        write_nocs_pickle(directory / f"results_{split}_{image.index:04d}.pkl", record)
    return directory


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
    if carries_ground_truths(path):
        raise ValueError(
            f"predictions: {path} holds results pickles, which carry their own ground truths; "
            "read them with read_pickled_results"
        )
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


def _pickled_target(number: int, truth: NocsGroundTruth) -> TargetObject:
    # A results pickle names no model: obj_id 0; the NOCS pose is the box's, so the box centre is
    # the translation and the CAD-frame centre is zero.
    mug = CATEGORIES[truth.class_id] == "mug"
    return TargetObject(
        instance_id=number,
        obj_id=0,
        class_id=truth.class_id,
        R=truth.R,
        t=truth.t,
        center=np.zeros(3),
        extents=truth.size,
        symmetry=category_symmetry(CATEGORIES[truth.class_id]),
        handle_visible=truth.handle_visible if mug else None,
        visib_fract=1.0,
    )


def read_pickled_results(
    path: str | os.PathLike,
) -> tuple[list[EvaluationImage], list[PoseEstimate]]:
    """The evaluated images and claimed estimates of NOCS results pickles.

    Args:
        path: a results pickle or a folder of them (:mod:`posenet.metrics.nocs_pickles`).

    Returns:
        ``(images, estimates)``: one image per pickled image (in file order, the default NOCS
        camera, its ground truths as targets numbered from 1), and the predictions as
        category-level estimates.

    Raises:
        ValueError: naming ``predictions`` and the file: an unsafe, corrupt or malformed pickle.
    """
    predictions, ground_truths = read_nocs_pickles(path)
    images = []
    for index, (image_id, truths) in enumerate(ground_truths.items()):
        scene_id, im_id = divmod(index, IMAGES_PER_BOP_SCENE)
        images.append(
            EvaluationImage(
                index=index,
                image_id=image_id,
                scene_id=scene_id,
                im_id=im_id,
                K=DEFAULT_K.copy(),
                image_size=DEFAULT_IMAGE_SIZE,
                targets=tuple(_pickled_target(k, g) for k, g in enumerate(truths, start=1)),
            )
        )
    estimates = [
        prediction.to_estimate(image_id)
        for image_id, entries in predictions.items()
        for prediction in entries
    ]
    return images, estimates
