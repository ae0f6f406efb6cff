"""External detections as the source of an evaluation's crops (``eval.py detections=<file>``).

A BOP detections file (:mod:`posenet.data.bop_detections`: BOP's default detections, or any
detector's output in that format) replaces the ground-truth boxes: each detection of an
evaluated image becomes one crop and one estimate, which carries the detection's score (NOCS
ranks its ``pred_scores``, the detector's, and BOP methods built on the default detections
report theirs; the fit's inlier ratio stays in ``inlier_ratio``).

- Images: a record's ``(scene_id, image_id)`` is the image of a BOP dataset with that scene
  and ``im_id``, or the native posenet scene with ``scene_id`` and ``image_id`` 0
  (:func:`image_key`). Records of images that are not evaluated (another split, or beyond
  ``data.limit``) are ignored and counted.
- Classes: ``category_id`` is the BOP obj_id at instance level and the NOCS class id (1..6) at
  category level, mapped through the checkpoint's class mapping as the ground-truth crops are.
  A record whose category the checkpoint or the dataset does not know is refused, naming it:
  the file and the checkpoint do not belong together (every record is checked, also those of
  images that are not evaluated).
- Masks: models that read the crop's visible mask (PointPose, PointNocs, PointCoords) take the
  detection's segmentation; a record without one is refused for them.

:class:`EvaluationDetections` hands each evaluated image its detections
(:meth:`~EvaluationDetections.for_image`) and counts what was read, used and ignored for the
report (:meth:`~EvaluationDetections.settings`).
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from posenet.assets.categories import CATEGORIES
from posenet.data.bop_detections import Detection, read_bop_detections
from posenet.data.crop_dataset import class_index

__all__ = [
    "GROUND_TRUTH_CROPS",
    "EvaluationDetections",
    "image_key",
    "load_detections",
]

GROUND_TRUTH_CROPS = "ground-truth boxes"
"""The ``crops`` setting of an evaluation without detections."""


def image_key(item: Mapping[str, Any]) -> tuple[int, int]:
    """``(scene_id, image_id)`` of a scene item as a detections file names it: a BOP item's
    ``(scene_id, im_id)``, a native item's ``(scene_id, 0)``.

    Example:
        >>> image_key({"scene_id": 7}), image_key({"scene_id": 48, "im_id": 3})
        ((7, 0), (48, 3))
    """
    image_id = int(item["im_id"]) if "im_id" in item else 0
    return int(item["scene_id"]), image_id


class EvaluationDetections:
    """The detections of one evaluation, handed out per evaluated image.

    Args:
        path: the detections file (for messages and the report).
        detections: its records, in file order.
    """

    def __init__(self, path: str | Path, detections: Sequence[Detection]) -> None:
        self.path = Path(path)
        self.detections = list(detections)
        self._by_key: dict[tuple[int, int], list[Detection]] = {}
        for detection in self.detections:
            self._by_key.setdefault(detection.image_key, []).append(detection)
        self._taken: set[tuple[int, int]] = set()

    def for_image(self, item: Mapping[str, Any]) -> list[Detection]:
        """The detections of an evaluated scene item, in file order (none: an empty list).

        Raises:
            ValueError: a second evaluated image with the same ``(scene_id, image_id)``.
        """
        key = image_key(item)
        if key in self._taken:
            raise ValueError(
                f"detections: two evaluated images are (scene_id, image_id) = {key}; the "
                f"records of {self.path} cannot tell them apart"
            )
        self._taken.add(key)
        return list(self._by_key.get(key, []))

    @property
    def used(self) -> int:
        """Records of the images handed out so far (each became one estimate)."""
        return sum(len(self._by_key.get(key, [])) for key in self._taken)

    def settings(self) -> dict[str, Any]:
        """The report's account: ``crops``, and the counts of records read, used (of the
        evaluated images) and ignored (of images that were not evaluated)."""
        return {
            "crops": f"detections {self.path}",
            "detections_read": len(self.detections),
            "detections_used": self.used,
            "detections_ignored": len(self.detections) - self.used,
        }


def _check_class(
    detection: Detection,
    level: str,
    classes: str,
    object_ids: Sequence[int] | None,
    models: Mapping[int, Any],
    num_classes: int | None,
) -> str | None:
    """Why the checkpoint cannot take this detection's category, or None."""
    cid = detection.category_id
    if level == "category":
        if classes != "category":
            return (
                f"the category-level checkpoint maps objects to classes by obj_id "
                f"(classes={classes!r}), so NOCS class ids cannot be mapped"
            )
        if cid not in CATEGORIES:
            return (
                f"category_id {cid} is no NOCS class id; category level expects "
                f"{', '.join(f'{k} {v}' for k, v in CATEGORIES.items())}"
            )
        index = class_index(classes, None, CATEGORIES[cid], object_ids)
    else:
        if cid not in models:
            return f"category_id {cid} is no obj_id of the dataset; known {sorted(models)}"
        try:
            index = class_index(classes, cid, getattr(models[cid], "category", None), object_ids)
        except ValueError:
            if classes == "object":
                known = list(object_ids or ())
                return f"the checkpoint has no class for obj_id {cid}; its obj_ids are {known}"
            return f"obj_id {cid} has no NOCS category, and the checkpoint's classes are categories"
    if num_classes is not None and index >= num_classes:
        return f"category_id {cid} is class {index}; the model has {num_classes} classes"
    return None


def load_detections(
    path: str | Path,
    *,
    level: str,
    classes: str,
    object_ids: Sequence[int] | None,
    models: Mapping[int, Any],
    num_classes: int | None = None,
    needs_mask: str | None = None,
) -> EvaluationDetections:
    """Read a detections file and check it against the checkpoint (module docstring).

    Args:
        path: the BOP detections JSON.
        level: ``"instance"`` (``category_id`` = obj_id) or ``"category"`` (NOCS class id).
        classes: the checkpoint's class mapping, ``"object"`` or ``"category"``.
        object_ids: for ``"object"``, the obj_id of each class.
        models: the evaluated dataset's models (obj_id -> model).
        num_classes: the model's number of classes, when known.
        needs_mask: the name of a model that reads the crop's mask (every record then needs a
            segmentation), or None.

    Returns:
        the detections, ready to hand out per image.

    Raises:
        ValueError: naming ``detections``, the file and the record: a malformed file or
            record (:func:`~posenet.data.bop_detections.read_bop_detections`), a category the
            checkpoint or the dataset does not know, or a missing segmentation for a point
            model.
    """
    if level not in ("instance", "category"):
        raise ValueError(f"level: expected 'instance' or 'category', got {level!r}")
    detections = read_bop_detections(path)
    for detection in detections:
        where = f"detections: {path} record {detection.index}"
        reason = _check_class(detection, level, classes, object_ids, models, num_classes)
        if reason is not None:
            raise ValueError(f"{where}: {reason}")
        if needs_mask and detection.segmentation is None:
            raise ValueError(
                f"{where}: has no segmentation; {needs_mask} reads the object's visible mask "
                "in its crop, which detections mode takes from the detection's segmentation "
                "(image models need none)"
            )
    return EvaluationDetections(path, detections)
