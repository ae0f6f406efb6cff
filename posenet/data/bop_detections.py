"""BOP detection files: the default detections of the BOP challenge, and any detector's output in
the same format.

The file is a JSON list of records, one per detection (COCO's results format)::

    [{"scene_id": 48, "image_id": 1, "category_id": 5, "bbox": [x, y, w, h], "score": 0.97,
      "time": 0.12, "segmentation": {"size": [480, 640], "counts": [...] or "..."}}, ...]

- ``scene_id``, ``image_id``: the image. For a BOP dataset the scene folder's number and the
  image's ``im_id``; for a native posenet dataset the native scene id and ``image_id`` 0 (each
  native scene is one image).
- ``category_id``: what was detected: the BOP ``obj_id`` for instance-level models, the NOCS
  class id (1 bottle .. 6 mug) for category-level ones.
- ``bbox``: the box in pixels, ``[x, y, width, height]`` from the top-left image corner.
- ``score``: the detector's confidence.
- ``time``: optional, the detector's seconds for the whole image (the same in each of the
  image's records); -1 when absent.
- ``segmentation``: optional, the visible mask as a COCO RLE of the image's size
  (:mod:`posenet.data.coco_rle`, either form).

:func:`read_bop_detections` checks every record and names the file and the record's index (from
0) in any error; masks are decoded only when asked for (:meth:`Detection.mask`).
:func:`write_bop_detections` writes the format.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from posenet.atomic_io import write_atomic
from posenet.data.coco_rle import mask_to_rle, rle_counts, rle_to_mask
from posenet.data.labels import bounding_box

__all__ = ["Detection", "read_bop_detections", "write_bop_detections"]

_REQUIRED = ("scene_id", "image_id", "category_id", "bbox", "score")


@dataclass(frozen=True, eq=False)
class Detection:
    """One detection of a detections file.

    Attributes:
        index: the record's position in its file, from 0.
        scene_id: the image's scene (module docstring).
        image_id: the image within the scene (0 for native posenet scenes).
        category_id: BOP obj_id (instance level) or NOCS class id (category level).
        bbox: ``(x, y, w, h)``, pixels, w and h > 0.
        score: the detector's confidence.
        time: the detector's seconds for the image, -1 when unknown.
        segmentation: the record's COCO RLE (checked when read), or None.
    """

    index: int
    scene_id: int
    image_id: int
    category_id: int
    bbox: tuple[float, float, float, float]
    score: float
    time: float = -1.0
    segmentation: Mapping[str, Any] | None = None

    @property
    def mask_size(self) -> tuple[int, int] | None:
        """``(h, w)`` of the segmentation, or None without one."""
        if self.segmentation is None:
            return None
        height, width = self.segmentation["size"]
        return int(height), int(width)

    @property
    def image_key(self) -> tuple[int, int]:
        """``(scene_id, image_id)``."""
        return self.scene_id, self.image_id

    def mask(self) -> np.ndarray | None:
        """The decoded segmentation, (h, w) bool, or None without one."""
        if self.segmentation is None:
            return None
        return rle_to_mask(self.segmentation, "segmentation")

    def visible_box(self, mask: np.ndarray | None = None) -> tuple[float, float, float, float]:
        """``(x, y, w, h)`` of the object's visible part: the tight box of the segmentation
        when there is a non-empty one, else ``bbox``.

        BOP's ``bbox`` is the amodal box (the whole object, occluded parts included) while
        posenet's crops are made around visible boxes, as in training; the segmentation is
        the modal (visible) mask, so its box is the one to crop around.

        Args:
            mask: the decoded segmentation, when the caller has it (else decoded here).
        """
        if mask is None:
            mask = self.mask()
        if mask is None or not mask.any():
            return self.bbox
        return tuple(float(v) for v in bounding_box(mask))

    def to_json(self) -> dict[str, Any]:
        """The record as the file holds it."""
        record: dict[str, Any] = {
            "scene_id": self.scene_id,
            "image_id": self.image_id,
            "category_id": self.category_id,
            "bbox": list(self.bbox),
            "score": self.score,
            "time": self.time,
        }
        if self.segmentation is not None:
            record["segmentation"] = dict(self.segmentation)
        return record


def _integer(record: Mapping[str, Any], key: str, where: str) -> int:
    value = record[key]
    if isinstance(value, bool) or not isinstance(value, int) or value < 0:
        raise ValueError(f"{where}: {key}: expected an integer >= 0, got {value!r}")
    return int(value)


def _finite(value: Any, key: str, where: str) -> float:
    if isinstance(value, bool) or not isinstance(value, int | float) or not math.isfinite(value):
        raise ValueError(f"{where}: {key}: expected a finite number, got {value!r}")
    return float(value)


def _detection(record: Any, index: int, where: str) -> Detection:
    if not isinstance(record, Mapping):
        raise ValueError(f"{where}: expected a JSON object, got {type(record).__name__}")
    missing = [key for key in _REQUIRED if key not in record]
    if missing:
        raise ValueError(f"{where}: missing {missing}; a detection has {list(_REQUIRED)}")
    bbox = record["bbox"]
    if not isinstance(bbox, list) or len(bbox) != 4:
        raise ValueError(f"{where}: bbox: expected [x, y, width, height], got {bbox!r}")
    box = tuple(_finite(v, "bbox", where) for v in bbox)
    if not (box[2] > 0 and box[3] > 0):
        raise ValueError(f"{where}: bbox: expected a positive width and height, got {bbox!r}")
    time = record.get("time", -1.0)
    time = -1.0 if time is None else _finite(time, "time", where)
    segmentation = record.get("segmentation")
    if segmentation is not None:
        try:
            rle_counts(segmentation, "segmentation")
        except ValueError as error:
            raise ValueError(f"{where}: {error}") from None
    return Detection(
        index=index,
        scene_id=_integer(record, "scene_id", where),
        image_id=_integer(record, "image_id", where),
        category_id=_integer(record, "category_id", where),
        bbox=box,
        score=_finite(record["score"], "score", where),
        time=time,
        segmentation=segmentation,
    )


def read_bop_detections(path: str | os.PathLike) -> list[Detection]:
    """Read and check a detections file (module docstring).

    Args:
        path: the JSON file.

    Returns:
        the detections, in file order.

    Raises:
        ValueError: naming ``detections`` and the path: a missing file, invalid JSON, a file
            that is not a list, or (with the record's index) a malformed record: a missing or
            non-integer id, a bbox that is not four finite numbers with a positive size, a
            non-finite score or time, a malformed segmentation.
    """
    path = Path(path)
    if not path.is_file():
        raise ValueError(f"detections: no detections file at {path}")
    try:
        records = json.loads(path.read_text())
    except (UnicodeDecodeError, json.JSONDecodeError) as error:
        raise ValueError(f"detections: {path} is not valid JSON ({error})") from None
    if not isinstance(records, list):
        raise ValueError(
            f"detections: {path}: expected a JSON list of detection records (BOP's default "
            f"detections format), got a {type(records).__name__}"
        )
    return [
        _detection(record, index, f"detections: {path} record {index}")
        for index, record in enumerate(records)
    ]


def write_bop_detections(
    path: str | os.PathLike,
    detections: Iterable[Detection | Mapping[str, Any]],
    *,
    compressed: bool = False,
) -> Path:
    """Write detections as a BOP detections file (atomically).

    Args:
        path: the JSON file.
        detections: :class:`Detection` objects, or records with the file's keys where
            ``segmentation`` may also be a binary mask (H, W), encoded here.
        compressed: encode mask arrays with COCO's compressed counts.

    Returns:
        the path.

    Raises:
        ValueError: a record that :func:`read_bop_detections` would refuse (naming its index).
    """
    path = Path(path)
    records = []
    for index, detection in enumerate(detections):
        record = detection.to_json() if isinstance(detection, Detection) else dict(detection)
        if isinstance(record.get("segmentation"), np.ndarray):
            record["segmentation"] = mask_to_rle(record["segmentation"], compressed)
        _detection(record, index, f"detections: record {index}")
        records.append(record)
    return write_atomic(path, json.dumps(records) + "\n")
