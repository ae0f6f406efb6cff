"""The per-image NOCS results pickles that NOCS, SPD, SGPA, DualPoseNet, GPV-Pose and HS-Pose
publish, read safely and written in the same format.

Format: a pickle holds one image's dict (NOCS writes one ``results_*.pkl`` per image) or a list
of them (several later works pickle the whole list). The fields read, per image with G ground
truths and N predictions:

- ``gt_class_ids`` (G,) NOCS class ids (1 bottle, 2 bowl, 3 camera, 4 can, 5 laptop, 6 mug);
- ``gt_RTs`` (G, 4, 4) similarities ``[s R | t; 0 1]`` mapping NOCS coordinates - 0.5 to the
  camera frame (metres), the scale ``s`` folded into the rotation block;
- ``gt_scales`` (G, 3) NOCS-normalised box extents, so the box size in metres is ``s * scales``;
- ``gt_handle_visibility`` (G,) 1 where a mug's handle is visible (a mug whose handle is hidden
  is evaluated as symmetric about y); ignored for other classes; absent: all visible;
- ``pred_class_ids`` (N,), ``pred_RTs`` (N, 4, 4), ``pred_scales`` (N, 3), ``pred_scores`` (N,)
  as the ground truths; ``pred_bboxes`` (N, 4) 2D boxes are not needed by the 3D metrics and
  are not read;
- ``image_path`` names the image; ``image_id`` (a numpy integer) is the authors' dataset index.

A prediction whose ``pred_RTs`` or ``pred_scales`` entry is not finite, or whose rotation block is
all zeros, is a failed fit (a false positive of its class, :mod:`posenet.metrics.nocs_map`); the
writer writes a failed fit as NaN. Other fields are ignored.

Safety: unpickling runs code named by the file. :func:`load_nocs_pickle` admits only what these
files need (:mod:`posenet.safe_pickle`): NumPy arrays, dtypes and scalars, under the NumPy 1
and NumPy 2 module names, and plain containers; any other class or function is refused with a
ValueError naming the file and the class, before anything of it runs.

Convention:
    Metres inside, as the published files. Image ids: ``image_path`` where the file has it,
    else ``image_id``, else the file's stem (with ``#<k>`` for the k-th image of a list).
"""

from __future__ import annotations

import os
import pickle
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

from posenet.atomic_io import write_atomic
from posenet.metrics.nocs_map import NocsGroundTruth, NocsPrediction, NocsResultsError
from posenet.safe_pickle import RefusedPickleError, load_numpy_pickle

__all__ = [
    "NOCS_PICKLE_SUFFIX",
    "load_nocs_pickle",
    "nocs_pickle_record",
    "read_nocs_pickles",
    "write_nocs_pickle",
]

NOCS_PICKLE_SUFFIX = ".pkl"
_PROTOCOL = 4


def load_nocs_pickle(path: str | os.PathLike) -> Any:
    """A results pickle through :func:`posenet.safe_pickle.load_numpy_pickle` (NumPy arrays,
    dtypes, scalars and plain containers only); a missing, unreadable, corrupt or refused file
    raises :class:`NocsResultsError` (a ValueError) naming ``predictions`` and the file."""
    path = Path(path)
    if not path.is_file():
        raise NocsResultsError(f"predictions: no results pickle at {path}")
    try:
        return load_numpy_pickle(path)
    except RefusedPickleError as error:
        raise NocsResultsError(f"predictions: {error} (a results pickle)") from None


def _field(record: Mapping[str, Any], key: str, shape: tuple[int, ...], where: str) -> np.ndarray:
    # shape: trailing dimensions after the leading count; an empty or None field is (0, *shape).
    value = record.get(key)
    if value is None or (np.ndim(value) >= 1 and len(value) == 0):
        return np.zeros((0, *shape))
    try:
        array = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError):
        raise ValueError(f"{where}.{key}: expected numbers, got {type(value).__name__}") from None
    if array.ndim != 1 + len(shape) or array.shape[1:] != shape:
        expected = "(n" + "".join(f", {d}" for d in shape) + ")"
        raise ValueError(f"{where}.{key}: expected shape {expected}, got {array.shape}")
    return array


def _class_ids(record: Mapping[str, Any], key: str, where: str) -> np.ndarray:
    ids = _field(record, key, (), where)
    if not np.all(ids == np.round(ids)):
        raise ValueError(f"{where}.{key}: expected integer class ids, got {ids.tolist()}")
    return ids.astype(np.int64)


def _counted(arrays: Mapping[str, np.ndarray], count: int, where: str) -> None:
    for key, array in arrays.items():
        if len(array) != count:
            raise ValueError(f"{where}.{key}: expected {count} entries, got {len(array)}")


def _predictions(record: Mapping[str, Any], where: str) -> list[NocsPrediction]:
    class_ids = _class_ids(record, "pred_class_ids", where)
    fields = {
        "pred_RTs": _field(record, "pred_RTs", (4, 4), where),
        "pred_scales": _field(record, "pred_scales", (3,), where),
        "pred_scores": _field(record, "pred_scores", (), where),
    }
    _counted(fields, len(class_ids), where)
    predictions = []
    for k, class_id in enumerate(class_ids):
        RT, scales, score = (fields[key][k] for key in fields)
        try:
            failed = (
                not np.all(np.isfinite(RT))
                or not np.all(np.isfinite(scales))
                or not np.any(RT[:3, :3])
            )
            if failed:
                predictions.append(NocsPrediction.failure(int(class_id), float(score)))
            else:
                predictions.append(
                    NocsPrediction.from_similarity(int(class_id), float(score), RT, scales)
                )
        except ValueError as error:
            raise ValueError(f"{where}: prediction {k}: {error}") from None
    return predictions


def _ground_truths(record: Mapping[str, Any], where: str) -> list[NocsGroundTruth]:
    class_ids = _class_ids(record, "gt_class_ids", where)
    fields = {
        "gt_RTs": _field(record, "gt_RTs", (4, 4), where),
        "gt_scales": _field(record, "gt_scales", (3,), where),
    }
    visible = (
        np.ones(len(class_ids))
        if record.get("gt_handle_visibility") is None
        else _field(record, "gt_handle_visibility", (), where)
    )
    _counted({**fields, "gt_handle_visibility": visible}, len(class_ids), where)
    ground_truths = []
    for k, class_id in enumerate(class_ids):
        try:
            ground_truths.append(
                NocsGroundTruth.from_similarity(
                    int(class_id),
                    fields["gt_RTs"][k],
                    fields["gt_scales"][k],
                    handle_visible=bool(visible[k]),
                )
            )
        except ValueError as error:
            raise ValueError(f"{where}: ground truth {k}: {error}") from None
    return ground_truths


def _image_id(record: Mapping[str, Any], path: Path, index: int | None) -> str:
    if record.get("image_path") is not None:
        return str(record["image_path"])
    if record.get("image_id") is not None:
        return str(int(record["image_id"]))
    return path.stem if index is None else f"{path.stem}#{index}"


def _pickle_files(path: Path) -> list[Path]:
    if path.is_dir():
        files = sorted(p for p in path.iterdir() if p.suffix.lower() == NOCS_PICKLE_SUFFIX)
        if not files:
            raise NocsResultsError(f"predictions: no {NOCS_PICKLE_SUFFIX} results files in {path}")
        return files
    if not path.is_file():
        raise NocsResultsError(f"predictions: no results pickle or folder at {path}")
    return [path]


def read_nocs_pickles(
    path: str | os.PathLike,
) -> tuple[dict[str, list[NocsPrediction]], dict[str, list[NocsGroundTruth]]]:
    """Read a results pickle, or every ``*.pkl`` of a folder (module docstring).

    Args:
        path: a results pickle or a folder of them.

    Returns:
        ``(predictions, ground_truths)``: image id -> predictions, and image id -> ground truths
        (the same image ids, in file order).

    Raises:
        NocsResultsError: (a ValueError) a missing path, an unsafe or corrupt pickle, a pickle that
            is not an image's dict or a list of them, a malformed field, or an image id that
            occurs twice (the message names the file, the image and the field).
    """
    predictions: dict[str, list[NocsPrediction]] = {}
    ground_truths: dict[str, list[NocsGroundTruth]] = {}
    for file in _pickle_files(Path(path)):
        payload = load_nocs_pickle(file)
        records = [payload] if isinstance(payload, Mapping) else payload
        if not isinstance(records, list | tuple) or not all(
            isinstance(r, Mapping) for r in records
        ):
            raise NocsResultsError(
                f"predictions: {file}: expected an image's results dict or a list of them, got "
                f"{type(payload).__name__}"
            )
        for k, record in enumerate(records):
            image_id = _image_id(record, file, None if payload is record else k)
            where = f"predictions: {file}: image {image_id!r}"
            if image_id in predictions:
                raise NocsResultsError(f"{where}: the image occurs twice")
            try:
                ground_truths[image_id] = _ground_truths(record, where)
                predictions[image_id] = _predictions(record, where)
            except ValueError as error:
                raise NocsResultsError(str(error)) from None
    return predictions, ground_truths


def _similarity(R: np.ndarray, t: np.ndarray, size: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    # The NOCS normalisation: s is the box diagonal, so the scales have a unit diagonal.
    scale = float(np.linalg.norm(size))
    RT = np.eye(4)
    RT[:3, :3], RT[:3, 3] = scale * R, t
    return RT, size / scale


def nocs_pickle_record(
    image_path: str,
    predictions: Sequence[NocsPrediction],
    ground_truths: Sequence[NocsGroundTruth],
    image_id: int | None = None,
) -> dict[str, Any]:
    """One image's results dict in the published format (module docstring).

    Args:
        image_path: the image's name; it is the image id when read back.
        predictions: the image's predictions; failed fits get NaN ``pred_RTs`` and
            ``pred_scales``.
        ground_truths: the image's ground truths.
        image_id: the dataset index to store as ``image_id`` (a numpy int64), or None.

    Returns:
        the dict, with float64 arrays ``gt_RTs`` (G, 4, 4), ``gt_scales`` (G, 3), ``pred_RTs``
        (N, 4, 4), ``pred_scales`` (N, 3), ``pred_scores`` (N,), int32 ``gt_class_ids``,
        ``gt_handle_visibility``, ``pred_class_ids`` and zero ``pred_bboxes`` (N, 4).
    """
    gt = [_similarity(g.R, g.t, g.size) for g in ground_truths]
    pred = [
        _similarity(p.R, p.t, p.size)
        if p.success
        else (np.full((4, 4), np.nan), np.full(3, np.nan))
        for p in predictions
    ]
    record: dict[str, Any] = {
        "image_path": str(image_path),
        "gt_class_ids": np.array([g.class_id for g in ground_truths], dtype=np.int32),
        "gt_RTs": np.array([RT for RT, _ in gt], dtype=np.float64).reshape(-1, 4, 4),
        "gt_scales": np.array([s for _, s in gt], dtype=np.float64).reshape(-1, 3),
        "gt_handle_visibility": np.array(
            [int(g.handle_visible) for g in ground_truths], dtype=np.int32
        ),
        "pred_class_ids": np.array([p.class_id for p in predictions], dtype=np.int32),
        "pred_bboxes": np.zeros((len(predictions), 4), dtype=np.int32),
        "pred_RTs": np.array([RT for RT, _ in pred], dtype=np.float64).reshape(-1, 4, 4),
        "pred_scales": np.array([s for _, s in pred], dtype=np.float64).reshape(-1, 3),
        "pred_scores": np.array([p.score for p in predictions], dtype=np.float64),
    }
    if image_id is not None:
        record["image_id"] = np.int64(image_id)
    return record


def write_nocs_pickle(
    path: str | os.PathLike, records: Mapping[str, Any] | Sequence[Mapping[str, Any]]
) -> Path:
    """Write one image's results dict (as NOCS) or a list of them as a pickle, atomically.

    Args:
        path: destination file.
        records: dicts of :func:`nocs_pickle_record`.

    Returns:
        the path written.
    """
    payload = dict(records) if isinstance(records, Mapping) else [dict(r) for r in records]
    return write_atomic(path, pickle.dumps(payload, protocol=_PROTOCOL))
