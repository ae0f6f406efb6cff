"""The NOCS benchmark: per-class average precision of 3D IoU and of n deg m cm pose accuracy.

This is the category-level evaluation of Wang et al. (CVPR 2019) as its benchmark code
describes it, without the published defects of the original code unless asked for:

- Per image and class, predictions in descending score order are greedily matched to ground
  truths; for each threshold separately a prediction takes the best unmatched ground truth
  that passes the criterion (highest IoU for 3D IoU; smallest degrees + centimetres for pose,
  as the original code orders them), and a ground truth is matched once.
- 3D IoU is the exact IoU of the oriented boxes (:func:`posenet.geometry.boxes.box3d_iou`). For
  symmetric ground truths (bottle, bowl, can, and a mug whose handle is not visible) the
  prediction may turn about its own y axis and the best IoU counts (:func:`symmetric_box_iou`).
  IoU must exceed the threshold; pose errors must not exceed theirs (as the original code).
- Rotation error: the geodesic angle, or for symmetric ground truths the angle between the two
  y axes, computed stably (never an unclipped arccos). Translation error: distance of the
  box centres.
- AP is VOC's all-points area under the monotonised precision-recall curve, pooled over all
  images per class; the recall denominator is every ground truth of the class, so missed
  objects count. The mean is unweighted over the classes that have ground truths (the original
  code averages all six classes; the NOCS test sets contain all six).
- A failed fit (``success=False``, ``"failed": true`` in a results file, or a non-finite pose)
  keeps its place in the ranking as a false positive and is never matched.

``legacy=True`` reproduces two defects of the original code to compare with published numbers,
and the result says ``mode == "legacy"``: (1) the 3D IoU of :func:`legacy_nocs_iou`, which takes
its extrema over the wrong array axis and so over 8 corner-wise pseudo dimensions (and turns
symmetric predictions in 20 steps); (2) pose AP computed only on the predictions and ground
truths matched at that IoU above 0.1, so missed objects do not lower it. A class with ground
truths none of which is matched there has no pose ground truth left; the original's
``compute_degree_cm_mAP`` then gives it pose AP 0 (VOC AP of an empty ranking) and keeps it in the
mean over classes, and so does legacy mode. The unclipped arccos and the scoring of failed fits
as identity poses are never reproduced.

Data model and file format (:func:`write_nocs_results`, :func:`read_nocs_results`), a JSON
object::

    {"format": "posenet-nocs-results", "version": 1,
     "images": {
       "<image id>": {
         "predictions": [
           {"class_id": 5, "score": 0.93, "R": [[...], [...], [...]], "t": [x, y, z],
            "size": [sx, sy, sz], "failed": false},
           {"class_id": 1, "score": 0.8, "RT": [[4 rows of 4]], "scales": [ex, ey, ez]},
           {"class_id": 6, "score": 0.4, "failed": true}
         ],
         "ground_truths": [
           {"class_id": 6, "R": [...], "t": [...], "size": [...], "handle_visible": false}
         ]
       }
     }}

``class_id`` is the NOCS id (1 bottle, 2 bowl, 3 camera, 4 can, 5 laptop, 6 mug). A pose is
either ``R`` (rotation, rows), ``t`` (box centre in the camera frame, metres) and ``size`` (full
box side lengths along the object axes, metres), or the original code's ``RT`` (4x4 similarity
``[s R t; 0 1]``, rows) with ``scales`` (NOCS-normalised box extents, so ``size = s * scales``).
A failed fit needs no pose. ``ground_truths`` is optional: ``python eval.py predictions=<file>``
reads them from the dataset instead. Image ids are the dataset's; predictions for an image that
has no ground-truth entry are an error.

Convention:
    Metres and radians inside; thresholds are named in degrees and centimetres as the benchmark
    quotes them. Poses map the object (NOCS) frame to the camera frame, with y the symmetry axis.
"""

from __future__ import annotations

import json
import math
import os
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import torch

from posenet.assets.categories import CATEGORIES, SYMMETRIC_CATEGORIES
from posenet.atomic_io import write_atomic
from posenet.geometry.boxes import box3d_iou, box_corners
from posenet.geometry.checks import (
    RESULTS_ROTATION_TOLERANCE,
    is_rotation_matrix,
    nearest_rotation,
    orthogonality_error,
)
from posenet.inference.estimate import PoseEstimate
from posenet.metrics.pose import symmetric_rotation_error

__all__ = [
    "DEFAULT_IOU_THRESHOLDS",
    "DEFAULT_POSE_THRESHOLDS",
    "NOCS_RESULTS_FORMAT",
    "NocsGroundTruth",
    "NocsMapResult",
    "NocsPrediction",
    "NocsResultsError",
    "PrecisionRecall",
    "ThresholdSweep",
    "compute_nocs_map",
    "legacy_nocs_iou",
    "read_nocs_results",
    "symmetric_box_iou",
    "write_nocs_results",
]

DEFAULT_IOU_THRESHOLDS: tuple[float, ...] = (0.25, 0.5, 0.75)
DEFAULT_POSE_THRESHOLDS: tuple[tuple[float, float], ...] = (
    (5.0, 2.0),
    (5.0, 5.0),
    (10.0, 2.0),
    (10.0, 5.0),
    (10.0, 10.0),
)
NOCS_RESULTS_FORMAT = "posenet-nocs-results"
_VERSION = 1
_CLASS_IDS = tuple(sorted(CATEGORIES))
_LEGACY_POSE_IOU = 0.1
_LEGACY_SYMMETRY_STEPS = 20
# A box is unchanged by a half turn about y, so 18 steps over [0, pi) are a 10-degree grid.
_SYMMETRY_GRID_STEPS = 18
_REFINE_ITERATIONS = 25
_GOLDEN = (math.sqrt(5.0) - 1.0) / 2.0


def _nearest_rotation(R: np.ndarray, name: str) -> np.ndarray:
    if not is_rotation_matrix(R, RESULTS_ROTATION_TOLERANCE):
        raise ValueError(
            f"{name}: expected a rotation matrix (orthonormal, determinant +1), got orthogonality "
            f"error {orthogonality_error(R):.3g}; a similarity [s R t] goes through from_similarity"
        )
    return nearest_rotation(R)


def _class_id(value: Any) -> int:
    if (
        isinstance(value, bool)
        or not isinstance(value, int | np.integer)
        or value not in CATEGORIES
    ):
        raise ValueError(
            f"class_id: expected one of {dict(sorted(CATEGORIES.items()))}, got {value!r}"
        )
    return int(value)


def _vector(value: Any, name: str, shape: tuple[int, ...]) -> np.ndarray:
    if value is None:
        return np.full(shape, np.nan)
    array = np.asarray(value, dtype=np.float64)
    if array.shape != shape:
        raise ValueError(f"{name}: expected shape {shape}, got {array.shape}")
    return array


def _split_similarity(RT: Any, scales: Any) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    RT = _vector(RT, "RT", (4, 4))
    scales = _vector(scales, "scales", (3,))
    if not np.all(np.isfinite(RT)) or not np.all(np.isfinite(scales)):
        raise ValueError(
            "RT, scales: expected finite values (mark a failed fit with success=False)"
        )
    det = np.linalg.det(RT[:3, :3])
    if det <= 0:
        raise ValueError(
            f"RT: expected a similarity with positive scale, got determinant {det:.3g}"
        )
    scale = float(np.cbrt(det))
    return RT[:3, :3] / scale, RT[:3, 3].copy(), scale * scales


@dataclass(frozen=True, eq=False)
class NocsPrediction:
    """One detection with its fitted category-level pose and box.

    Attributes:
        class_id: NOCS class id (1 bottle, 2 bowl, 3 camera, 4 can, 5 laptop, 6 mug).
        score: detection confidence; ranks the predictions.
        R: rotation of the object (NOCS) frame, shape (3, 3); NaN for a failed fit.
        t: box centre in the camera frame, metres, shape (3,).
        size: full box side lengths along the object axes, metres, shape (3,).
        success: False when the pose fit failed; the detection is then a false positive.
    """

    class_id: int
    score: float
    R: np.ndarray = field(default_factory=lambda: np.full((3, 3), np.nan))
    t: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    size: np.ndarray = field(default_factory=lambda: np.full(3, np.nan))
    success: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "class_id", _class_id(self.class_id))
        if not math.isfinite(float(self.score)):
            raise ValueError(f"score: expected a finite confidence, got {self.score!r}")
        object.__setattr__(self, "score", float(self.score))
        R = _vector(self.R, "R", (3, 3))
        t = _vector(self.t, "t", (3,))
        size = _vector(self.size, "size", (3,))
        usable = self.success and all(np.all(np.isfinite(x)) for x in (R, t, size))
        if usable:
            R = _nearest_rotation(R, "R")
            if np.any(size <= 0):
                raise ValueError(
                    f"size: expected positive side lengths in metres, got {size.tolist()}"
                )
        object.__setattr__(self, "R", R)
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "success", bool(usable))

    @classmethod
    def from_similarity(
        cls, class_id: int, score: float, RT: np.ndarray, scales: np.ndarray
    ) -> NocsPrediction:
        """From the original code's ``pred_RTs`` (4x4 ``[s R t; 0 1]``) and ``pred_scales``
        (NOCS-normalised extents); the box size in metres is ``s * scales``."""
        R, t, size = _split_similarity(RT, scales)
        return cls(class_id=class_id, score=score, R=R, t=t, size=size)

    @classmethod
    def failure(cls, class_id: int, score: float) -> NocsPrediction:
        """A detection whose pose fit failed."""
        return cls(class_id=class_id, score=score, success=False)

    @classmethod
    def from_estimate(cls, estimate: PoseEstimate) -> NocsPrediction:
        """The prediction of a category-level estimate (``key`` = class id, ``t`` the box
        centre)."""
        if estimate.key is None:
            raise ValueError("estimate: expected a category-level estimate with a class id (key)")
        if not estimate.success:
            return cls.failure(estimate.key, estimate.score)
        return cls(estimate.key, estimate.score, estimate.R, estimate.t, estimate.size)

    def to_estimate(self, image_id: str) -> PoseEstimate:
        """The prediction as an estimate of image ``image_id``; its scale is the box diagonal
        (the NOCS normalisation), the only scale a results file carries."""
        if not self.success:
            return PoseEstimate.failure("failed in the results file", score=self.score).claim(
                image_id, self.class_id
            )
        return PoseEstimate(
            R=self.R,
            t=self.t,
            scale=float(np.linalg.norm(self.size)),
            size=self.size,
            success=True,
            score=self.score,
        ).claim(image_id, self.class_id)


@dataclass(frozen=True, eq=False)
class NocsGroundTruth:
    """One annotated object instance.

    Attributes:
        class_id: NOCS class id.
        R: rotation of the object (NOCS) frame, shape (3, 3).
        t: box centre in the camera frame, metres, shape (3,).
        size: full box side lengths along the object axes, metres, shape (3,).
        handle_visible: for mugs, whether the handle is visible; a mug without a visible handle
            is evaluated as symmetric about y. Ignored for other classes.
    """

    class_id: int
    R: np.ndarray
    t: np.ndarray
    size: np.ndarray
    handle_visible: bool = True

    def __post_init__(self) -> None:
        object.__setattr__(self, "class_id", _class_id(self.class_id))
        R = _vector(self.R, "R", (3, 3))
        t = _vector(self.t, "t", (3,))
        size = _vector(self.size, "size", (3,))
        for x, name in ((R, "R"), (t, "t"), (size, "size")):
            if not np.all(np.isfinite(x)):
                raise ValueError(f"{name}: expected finite ground-truth values, got NaN or inf")
        if np.any(size <= 0):
            raise ValueError(f"size: expected positive side lengths in metres, got {size.tolist()}")
        object.__setattr__(self, "R", _nearest_rotation(R, "R"))
        object.__setattr__(self, "t", t)
        object.__setattr__(self, "size", size)
        object.__setattr__(self, "handle_visible", bool(self.handle_visible))

    @classmethod
    def from_similarity(
        cls, class_id: int, RT: np.ndarray, scales: np.ndarray, handle_visible: bool = True
    ) -> NocsGroundTruth:
        """From the original code's ``gt_RTs`` and ``gt_scales`` (see NocsPrediction)."""
        R, t, size = _split_similarity(RT, scales)
        return cls(class_id=class_id, R=R, t=t, size=size, handle_visible=handle_visible)

    @property
    def symmetric(self) -> bool:
        """Evaluated as symmetric about y: bottle, bowl, can, or a mug with a hidden handle."""
        name = CATEGORIES[self.class_id]
        return name in SYMMETRIC_CATEGORIES or (name == "mug" and not self.handle_visible)


# ----------------------------------------------------------------------------- box overlaps


def _poses(R: np.ndarray, t: np.ndarray) -> np.ndarray:
    pose = np.zeros((*R.shape[:-2], 4, 4))
    pose[..., :3, :3] = R
    pose[..., :3, 3] = t
    pose[..., 3, 3] = 1.0
    return pose


def _y_rotations(angle: np.ndarray) -> np.ndarray:
    c, s = np.cos(angle), np.sin(angle)
    R = np.zeros((*np.shape(angle), 3, 3))
    R[..., 0, 0], R[..., 0, 2] = c, s
    R[..., 1, 1] = 1.0
    R[..., 2, 0], R[..., 2, 2] = -s, c
    return R


def symmetric_box_iou(
    pose_pred: np.ndarray, size_pred: np.ndarray, pose_gt: np.ndarray, size_gt: np.ndarray
) -> np.ndarray:
    """Exact 3D IoU maximised over rotations of the predicted box about its own y axis.

    The IoU is evaluated on a 10-degree grid over a half turn (a box is unchanged by a half turn)
    and at the two angles that align the predicted x axis with the projections of the
    ground-truth x and z axes onto the plane normal to the predicted y axis (so a prediction
    that differs from the ground truth only by a turn about the shared y axis scores exactly 1).
    The two highest local maxima of the grid are refined by golden-section searches over
    +-10 degrees to about 1e-6 rad. The value returned is the largest IoU evaluated; it can miss
    a narrow peak that lies between grid points and below the two refined ones. Cost: about 75
    box IoUs per pair, all pairs batched.

    Args:
        pose_pred: rigid poses of the predicted boxes, shape (N, 4, 4).
        size_pred: their full side lengths, metres, shape (N, 3).
        pose_gt: rigid poses of the ground-truth boxes, shape (N, 4, 4).
        size_gt: their full side lengths, metres, shape (N, 3).

    Returns:
        the IoU per pair, shape (N,).
    """
    pose_pred, pose_gt = np.asarray(pose_pred, np.float64), np.asarray(pose_gt, np.float64)
    size_pred, size_gt = np.asarray(size_pred, np.float64), np.asarray(size_gt, np.float64)
    if pose_pred.ndim != 3 or pose_pred.shape[1:] != (4, 4) or pose_gt.shape != pose_pred.shape:
        raise ValueError(
            "pose_pred, pose_gt: expected shape (N, 4, 4) each, "
            f"got {pose_pred.shape} and {pose_gt.shape}"
        )
    count = pose_pred.shape[0]
    if count == 0:
        return np.zeros(0)

    def iou(angle: np.ndarray) -> np.ndarray:  # angle (N, M) -> IoU (N, M)
        turned = pose_pred[:, None].copy().repeat(angle.shape[1], axis=1)
        turned[..., :3, :3] = pose_pred[:, None, :3, :3] @ _y_rotations(angle)
        return box3d_iou(turned, size_pred[:, None], pose_gt[:, None], size_gt[:, None])

    grid = np.broadcast_to(
        np.pi * np.arange(_SYMMETRY_GRID_STEPS) / _SYMMETRY_GRID_STEPS,
        (count, _SYMMETRY_GRID_STEPS),
    )
    # The ground-truth x and z axes in the prediction's frame; R_y(a) e_x = (cos a, 0, -sin a).
    axes = np.swapaxes(pose_pred[:, :3, :3], -1, -2) @ pose_gt[:, :3, :3]
    align = np.stack([np.arctan2(-axes[:, 2, k], axes[:, 0, k]) for k in (0, 2)], axis=1)
    grid_values = iou(grid)
    best = np.maximum(grid_values.max(axis=1), iou(align).max(axis=1))
    # Two peaks of nearly the same height are common (the box is nearly symmetric under a
    # quarter turn), so the two highest local maxima of the circular grid are both refined.
    peak = (grid_values >= np.roll(grid_values, 1, axis=1)) & (
        grid_values >= np.roll(grid_values, -1, axis=1)
    )
    ranked = np.argsort(-np.where(peak, grid_values, -np.inf), axis=1, kind="stable")[:, :2]
    second_is_peak = np.take_along_axis(peak, ranked[:, 1:], axis=1)[:, 0]
    ranked[:, 1] = np.where(second_is_peak, ranked[:, 1], ranked[:, 0])
    step = np.pi / _SYMMETRY_GRID_STEPS
    centre = np.take_along_axis(grid, ranked, axis=1)  # (N, 2)
    low, high = centre - step, centre + step
    c, d = high - _GOLDEN * (high - low), low + _GOLDEN * (high - low)
    fc, fd = iou(c), iou(d)
    for _ in range(_REFINE_ITERATIONS):
        keep_low = fc >= fd  # the maximum lies in [low, d]
        high = np.where(keep_low, d, high)
        low = np.where(keep_low, low, c)
        new = np.where(keep_low, high - _GOLDEN * (high - low), low + _GOLDEN * (high - low))
        f_new = iou(new)
        c, d, fc, fd = (
            np.where(keep_low, new, d),
            np.where(keep_low, c, new),
            np.where(keep_low, f_new, fd),
            np.where(keep_low, fc, f_new),
        )
        best = np.maximum(best, f_new.max(axis=1))
    return np.maximum(best, np.maximum(fc, fd).max(axis=1))


def legacy_nocs_iou(
    pose_pred: np.ndarray,
    size_pred: np.ndarray,
    pose_gt: np.ndarray,
    size_gt: np.ndarray,
    symmetric: np.ndarray | bool = False,
) -> np.ndarray:
    """The 3D IoU of the original NOCS evaluation code, defect included.

    The original stacks the 8 box corners as a (3, 8) array and takes the maximum and minimum
    over axis 0, that is over the x, y, z coordinates of each corner, instead of over the
    corners. The "box" it then intersects has 8 pseudo dimensions (per corner, the largest minus
    the smallest coordinate), which depends on where the box sits in the camera frame and is far
    too lenient: a 10 cm cube at (0.07, 0, 0.49) m shifted 5 cm along x scores 0.875 (at
    (0, 0, 0.5) m: 0.825), where the true IoU is 1/3. For symmetric ground truths the prediction
    turns about its y axis in 20 steps of 18 degrees and the best value is kept. A 0 / 0 (both
    pseudo volumes empty) gives 0 here, as the original's comparisons treat its NaN. Use it only
    to compare with published numbers.

    Args:
        pose_pred: poses of the predicted boxes, shape (N, 4, 4).
        size_pred: full side lengths, metres, shape (N, 3).
        pose_gt: poses of the ground-truth boxes, shape (N, 4, 4).
        size_gt: full side lengths, metres, shape (N, 3).
        symmetric: per pair (shape (N,)) or for all, whether to turn the prediction about y.

    Returns:
        the legacy IoU per pair, shape (N,).
    """
    pose_pred, pose_gt = np.asarray(pose_pred, np.float64), np.asarray(pose_gt, np.float64)
    size_pred, size_gt = np.asarray(size_pred, np.float64), np.asarray(size_gt, np.float64)
    symmetric = np.broadcast_to(np.asarray(symmetric, dtype=bool), pose_pred.shape[:1])

    def pseudo_extents(size: np.ndarray, pose: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        corners = box_corners(size, pose)  # (..., 8, 3)
        return corners.max(axis=-1), corners.min(axis=-1)

    def overlap(pose: np.ndarray) -> np.ndarray:
        high_a, low_a = pseudo_extents(size_pred, pose)
        high_b, low_b = pseudo_extents(size_gt, pose_gt)
        extent = np.minimum(high_a, high_b) - np.maximum(low_a, low_b)
        intersection = np.where(extent.min(-1) < 0, 0.0, np.prod(extent, axis=-1))
        union = np.prod(high_a - low_a, -1) + np.prod(high_b - low_b, -1) - intersection
        with np.errstate(invalid="ignore", divide="ignore"):
            value = intersection / union
        return np.nan_to_num(value, nan=0.0)

    best = overlap(pose_pred)
    if symmetric.any():
        turned_best = np.zeros_like(best)
        for k in range(_LEGACY_SYMMETRY_STEPS):
            turned = pose_pred.copy()
            turned[:, :3, :3] = pose_pred[:, :3, :3] @ _y_rotations(
                np.array(2.0 * math.pi * k / _LEGACY_SYMMETRY_STEPS)
            )
            turned_best = np.maximum(turned_best, overlap(turned))
        best = np.where(symmetric, turned_best, best)
    return best


def _pairwise_ious(
    groups: Sequence[tuple[Sequence[NocsPrediction], Sequence[NocsGroundTruth]]], legacy: bool
) -> list[np.ndarray]:
    """IoU of every prediction (rows) with every ground truth (columns) of each group; 0 for
    failed fits. All groups go through the box IoU together, which amortises its fixed cost."""
    ious = [np.zeros((len(preds), len(gts))) for preds, gts in groups]
    pairs = [
        (n, i, j)
        for n, (preds, gts) in enumerate(groups)
        for i, p in enumerate(preds)
        if p.success
        for j, g in enumerate(gts)
        # Boxes whose bounding spheres do not meet have no overlap (the legacy IoU can be
        # positive for them, so it sees every pair).
        if legacy
        or np.linalg.norm(p.t - g.t) < 0.5 * (np.linalg.norm(p.size) + np.linalg.norm(g.size))
    ]
    if not pairs:
        return ious
    preds = [groups[n][0][i] for n, i, _ in pairs]
    gts = [groups[n][1][j] for n, _, j in pairs]
    pose_p = _poses(np.stack([p.R for p in preds]), np.stack([p.t for p in preds]))
    pose_g = _poses(np.stack([g.R for g in gts]), np.stack([g.t for g in gts]))
    size_p = np.stack([p.size for p in preds])
    size_g = np.stack([g.size for g in gts])
    symmetric = np.array([g.symmetric for g in gts])
    if legacy:
        values = legacy_nocs_iou(pose_p, size_p, pose_g, size_g, symmetric)
    else:
        values = np.zeros(len(pairs))
        plain = ~symmetric
        if plain.any():
            values[plain] = box3d_iou(pose_p[plain], size_p[plain], pose_g[plain], size_g[plain])
        if symmetric.any():
            s = symmetric
            values[s] = symmetric_box_iou(pose_p[s], size_p[s], pose_g[s], size_g[s])
    for (n, i, j), value in zip(pairs, values):
        ious[n][i, j] = value
    return ious


def _pairwise_pose_errors(
    preds: Sequence[NocsPrediction], gts: Sequence[NocsGroundTruth]
) -> tuple[np.ndarray, np.ndarray]:
    """Rotation error in degrees and translation error in centimetres, shape (P, G) each; inf
    for failed fits."""
    R_p = torch.tensor(np.stack([p.R for p in preds]))[:, None]
    R_g = torch.tensor(np.stack([g.R for g in gts]))[None]
    axis = torch.tensor([[0.0, 1.0, 0.0] if g.symmetric else [0.0, 0.0, 0.0] for g in gts])
    degrees = torch.rad2deg(symmetric_rotation_error(R_p, R_g, axis[None])).numpy()
    t_p = np.stack([p.t for p in preds])[:, None]
    t_g = np.stack([g.t for g in gts])[None]
    with np.errstate(invalid="ignore"):
        centimetres = 100.0 * np.linalg.norm(t_p - t_g, axis=-1)
    failed = np.array([not p.success for p in preds])[:, None]
    degrees = np.where(failed, np.inf, degrees)
    centimetres = np.where(failed, np.inf, centimetres)
    return degrees, centimetres


def _greedy_match(allowed: np.ndarray, priority: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """NOCS matching for several thresholds at once.

    Args:
        allowed: whether prediction i may match ground truth j at threshold k, (K, P, G).
        priority: lower is preferred, per prediction over the ground truths, (P, G); ties go
            to the lower index.

    Returns:
        whether each prediction (in the given, score-sorted order) is matched, (K, P), and
        whether each ground truth is, (K, G).
    """
    thresholds, count, _ = allowed.shape
    taken = np.zeros((thresholds, allowed.shape[2]), dtype=bool)
    matched = np.zeros((thresholds, count), dtype=bool)
    if allowed.shape[2] == 0:
        return matched, taken
    for i in range(count):
        order = np.argsort(priority[i], kind="stable")
        candidates = allowed[:, i, order] & ~taken[:, order]
        found = candidates.any(axis=1)
        rows = np.nonzero(found)[0]
        taken[rows, order[candidates[rows].argmax(axis=1)]] = True
        matched[rows, i] = True
    return matched, taken


# ------------------------------------------------------------------------------- AP and result


@dataclass(frozen=True)
class PrecisionRecall:
    """The precision-recall curve of one class and criterion, one point per ranked prediction.

    Attributes:
        scores: prediction scores in descending order, shape (n,).
        precision: precision after each prediction (not monotonised), shape (n,).
        recall: recall after each prediction, shape (n,).
    """

    scores: np.ndarray
    precision: np.ndarray
    recall: np.ndarray


@dataclass(frozen=True)
class ThresholdSweep:
    """AP as a function of one threshold, for plots.

    Attributes:
        thresholds: the threshold values (IoU, degrees or centimetres), shape (T,).
        ap: AP per class (rows in class-id order, NaN without ground truth), shape (6, T).
        mean: mean AP over the classes with ground truth, shape (T,).
    """

    thresholds: np.ndarray
    ap: np.ndarray
    mean: np.ndarray


def _average_precision(
    scores: np.ndarray, matched: np.ndarray, num_gt: int
) -> tuple[float, PrecisionRecall]:
    order = np.argsort(-scores, kind="stable")
    hits = np.cumsum(matched[order])
    precision = hits / np.arange(1, len(order) + 1)
    recall = hits / num_gt if num_gt else np.full(len(order), np.nan)
    curve = PrecisionRecall(scores=scores[order], precision=precision, recall=recall)
    if num_gt == 0:
        return math.nan, curve
    # VOC all points: precision made non-increasing from the right, summed over recall steps.
    mpre = np.concatenate([[0.0], precision, [0.0]])
    mrec = np.concatenate([[0.0], recall, [1.0]])
    mpre = np.maximum.accumulate(mpre[::-1])[::-1]
    steps = np.nonzero(mrec[1:] != mrec[:-1])[0] + 1
    return float(np.sum((mrec[steps] - mrec[steps - 1]) * mpre[steps])), curve


def _class_mean(ap: np.ndarray, has_gt: np.ndarray) -> np.ndarray:
    return ap[has_gt].mean(axis=0) if has_gt.any() else np.full(ap.shape[1:], np.nan)


def _iou_name(threshold: float) -> str:
    return f"3D{100.0 * threshold:g}"


def _pose_name(degrees: float, centimetres: float) -> str:
    return f"{degrees:g}deg{centimetres:g}cm"


@dataclass(frozen=True)
class NocsMapResult:
    """Per-class AP and mAP of the NOCS benchmark.

    Attributes:
        mode: ``"exact"`` or ``"legacy"`` (see the module docstring).
        class_names: the six classes in id order; rows of the AP arrays.
        num_ground_truths: ground truths per class (legacy pose AP uses only those matched at
            IoU 0.1: see ``num_pose_ground_truths``).
        num_pose_ground_truths: the recall denominator of the pose AP per class (in legacy
            mode 0 for a class whose ground truths are all missed at IoU 0.1; its pose AP is 0).
        num_predictions: predictions per class, failed fits included.
        iou_thresholds: the 3D IoU thresholds.
        pose_thresholds: the (degrees, centimetres) thresholds.
        iou_ap: AP per class and IoU threshold, NaN for classes without ground truth, (6, T).
        pose_ap: AP per class and pose threshold, NaN for classes without ground truth, (6, Q).
        pr_curves: criterion name (``"3D50"``, ``"5deg2cm"``, ...) -> class name -> curve.
        iou_sweep: AP against IoU thresholds 0, 0.01, .., 1 (when computed).
        rotation_sweep: AP against 0, 1, .., 60 degrees without translation limit.
        translation_sweep: AP against 0, 0.5, .., 10 cm without rotation limit.
    """

    mode: str
    class_names: tuple[str, ...]
    num_ground_truths: dict[str, int]
    num_pose_ground_truths: dict[str, int]
    num_predictions: dict[str, int]
    iou_thresholds: tuple[float, ...]
    pose_thresholds: tuple[tuple[float, float], ...]
    iou_ap: np.ndarray
    pose_ap: np.ndarray
    pr_curves: dict[str, dict[str, PrecisionRecall]]
    iou_sweep: ThresholdSweep | None = None
    rotation_sweep: ThresholdSweep | None = None
    translation_sweep: ThresholdSweep | None = None

    @property
    def iou_map(self) -> np.ndarray:
        """Mean IoU AP over the classes with ground truth, shape (T,)."""
        has_gt = np.array([self.num_ground_truths[n] > 0 for n in self.class_names])
        return _class_mean(self.iou_ap, has_gt)

    @property
    def pose_map(self) -> np.ndarray:
        """Mean pose AP over the classes with ground truth, shape (Q,); in legacy mode a class
        none of whose ground truths is matched at IoU 0.1 counts with AP 0."""
        has_gt = np.array([self.num_ground_truths[n] > 0 for n in self.class_names])
        return _class_mean(self.pose_ap, has_gt)

    @property
    def metric_names(self) -> list[str]:
        """Names of the criteria, IoU first: ``["3D25", "3D50", "3D75", "5deg2cm", ...]``."""
        return [_iou_name(v) for v in self.iou_thresholds] + [
            _pose_name(d, c) for d, c in self.pose_thresholds
        ]

    def summary(self) -> dict[str, float]:
        """mAP per criterion name, as fractions in [0, 1]."""
        values = np.concatenate([self.iou_map, self.pose_map])
        return {name: float(v) for name, v in zip(self.metric_names, values)}

    def per_class(self) -> dict[str, dict[str, float]]:
        """AP per class name and criterion name (NaN for classes without ground truth)."""
        table = np.concatenate([self.iou_ap, self.pose_ap], axis=1)
        return {
            name: {m: float(v) for m, v in zip(self.metric_names, row)}
            for name, row in zip(self.class_names, table)
        }

    def to_dict(self) -> dict[str, Any]:
        """A JSON-serialisable summary (NaN replaced by None), for metrics.json."""

        def clean(value: float) -> float | None:
            return None if math.isnan(value) else value

        payload: dict[str, Any] = {
            "mode": self.mode,
            "mAP": {k: clean(v) for k, v in self.summary().items()},
            "per_class": {
                name: {k: clean(v) for k, v in row.items()}
                for name, row in self.per_class().items()
            },
            "num_ground_truths": dict(self.num_ground_truths),
            "num_pose_ground_truths": dict(self.num_pose_ground_truths),
            "num_predictions": dict(self.num_predictions),
        }
        for key in ("iou_sweep", "rotation_sweep", "translation_sweep"):
            sweep = getattr(self, key)
            if sweep is not None:
                payload[key] = {
                    "thresholds": sweep.thresholds.tolist(),
                    "mean": [clean(float(v)) for v in sweep.mean],
                }
        return payload


@dataclass
class _ClassPool:
    """Everything gathered for one class over the images."""

    iou_scores: list[np.ndarray] = field(default_factory=list)
    iou_matched: list[np.ndarray] = field(default_factory=list)  # (T, p) per image
    pose_scores: list[np.ndarray] = field(default_factory=list)
    pose_matched: list[np.ndarray] = field(default_factory=list)  # (Q, p) per image
    num_gt: int = 0
    num_pose_gt: int = 0
    num_pred: int = 0


def _check_items(mapping: Any, name: str, kind: type) -> dict[str, list]:
    if not isinstance(mapping, Mapping):
        raise ValueError(
            f"{name}: expected a mapping image id -> list, got {type(mapping).__name__}"
        )
    checked = {}
    for image_id, items in mapping.items():
        if not isinstance(items, Sequence) or isinstance(items, str):
            raise ValueError(f"{name}[{image_id!r}]: expected a list, got {type(items).__name__}")
        for k, item in enumerate(items):
            if not isinstance(item, kind):
                raise ValueError(
                    f"{name}[{image_id!r}][{k}]: expected a {kind.__name__}, "
                    f"got {type(item).__name__}"
                )
        checked[image_id] = list(items)
    return checked


def compute_nocs_map(
    predictions: Mapping[str, Sequence[NocsPrediction]],
    ground_truths: Mapping[str, Sequence[NocsGroundTruth]],
    *,
    legacy: bool = False,
    iou_thresholds: Iterable[float] = DEFAULT_IOU_THRESHOLDS,
    pose_thresholds: Iterable[tuple[float, float]] = DEFAULT_POSE_THRESHOLDS,
    sweeps: bool = False,
) -> NocsMapResult:
    """Evaluate category-level predictions the NOCS way (see the module docstring).

    Args:
        predictions: image id -> the image's predictions. Images without an entry have none.
        ground_truths: image id -> the image's ground truths, for every evaluated image.
        legacy: reproduce the original code's IoU and matched-only pose AP (a class with
            ground truths but none matched at IoU 0.1 has pose AP 0, kept in the mean).
        iou_thresholds: 3D IoU thresholds in [0, 1].
        pose_thresholds: (degrees, centimetres) pairs.
        sweeps: also compute AP against finer thresholds for plots (IoU 0..1 step 0.01,
            0..60 degrees step 1, 0..10 cm step 0.5).

    Returns:
        the per-class AP, mAP and precision-recall curves.

    Raises:
        ValueError: bad items, thresholds out of range, predictions for images without
            ground-truth entries, or no ground truth at all.

    Example:
        >>> gt = NocsGroundTruth(5, np.eye(3), np.array([0.0, 0.0, 1.0]), np.full(3, 0.3))
        >>> pred = NocsPrediction(5, 0.9, gt.R, gt.t, gt.size)
        >>> compute_nocs_map({"a": [pred]}, {"a": [gt]}).summary()["5deg5cm"]
        1.0
    """
    predictions = _check_items(predictions, "predictions", NocsPrediction)
    ground_truths = _check_items(ground_truths, "ground_truths", NocsGroundTruth)
    unknown = sorted(set(predictions) - set(ground_truths))
    if unknown:
        raise ValueError(
            f"predictions: {len(unknown)} image ids have no ground-truth entry, for example "
            f"{unknown[:5]}; every predicted image must be in the dataset"
        )
    iou_list = tuple(float(v) for v in iou_thresholds)
    pose_list = tuple((float(d), float(c)) for d, c in pose_thresholds)
    if not iou_list or any(not 0.0 <= v <= 1.0 for v in iou_list):
        raise ValueError(f"iou_thresholds: expected values in [0, 1], got {list(iou_list)}")
    if not pose_list or any(not (d >= 0 and c >= 0) for d, c in pose_list):
        raise ValueError(
            f"pose_thresholds: expected non-negative (degrees, cm), got {list(pose_list)}"
        )

    iou_sweep = np.round(np.linspace(0.0, 1.0, 101), 2) if sweeps else np.zeros(0)
    degree_sweep = np.arange(0.0, 61.0) if sweeps else np.zeros(0)
    cm_sweep = np.arange(0.0, 10.01, 0.5) if sweeps else np.zeros(0)
    all_iou = np.concatenate([iou_list, iou_sweep])
    all_pose = np.concatenate(
        [
            np.array(pose_list).reshape(-1, 2),
            np.stack([degree_sweep, np.full_like(degree_sweep, np.inf)], axis=1),
            np.stack([np.full_like(cm_sweep, np.inf), cm_sweep], axis=1),
        ]
    )

    pools = {cid: _ClassPool() for cid in _CLASS_IDS}
    groups = []  # (class id, score-sorted predictions, ground truths) per image and class
    for image_id, gts_all in ground_truths.items():
        preds_all = predictions.get(image_id, [])
        for cid in _CLASS_IDS:
            gts = [g for g in gts_all if g.class_id == cid]
            preds = sorted((p for p in preds_all if p.class_id == cid), key=lambda p: -p.score)
            pools[cid].num_gt += len(gts)
            pools[cid].num_pred += len(preds)
            if preds:
                groups.append((cid, preds, gts))
            elif not legacy:
                pools[cid].num_pose_gt += len(gts)

    ious = _pairwise_ious([(preds, gts) for _, preds, gts in groups], legacy)
    for (cid, preds, gts), iou in zip(groups, ious):
        pool = pools[cid]
        scores = np.array([p.score for p in preds])
        pool.iou_scores.append(scores)
        pool.iou_matched.append(_greedy_match(iou[None] > all_iou[:, None, None], -iou)[0])
        if legacy:
            # Defect 2: pose is scored only on the predictions and ground truths matched at
            # IoU 0.1, so a missed object does not count.
            kept = _greedy_match(iou[None] > _LEGACY_POSE_IOU, -iou)
            pred_kept, gt_kept = kept[0][0], kept[1][0]
            preds = [p for p, keep in zip(preds, pred_kept) if keep]
            gts = [g for g, keep in zip(gts, gt_kept) if keep]
            scores = scores[pred_kept]
        pool.num_pose_gt += len(gts)
        if not preds:
            continue
        pool.pose_scores.append(scores)
        if not gts:
            pool.pose_matched.append(np.zeros((len(all_pose), len(preds)), dtype=bool))
            continue
        degrees, centimetres = _pairwise_pose_errors(preds, gts)
        usable = np.array([p.success for p in preds])[None, :, None]
        pose_allowed = (
            (degrees[None] <= all_pose[:, 0, None, None])
            & (centimetres[None] <= all_pose[:, 1, None, None])
            & usable
        )
        pool.pose_matched.append(_greedy_match(pose_allowed, degrees + centimetres)[0])

    if not any(pool.num_gt for pool in pools.values()):
        raise ValueError("ground_truths: expected at least one ground-truth object, got none")

    names = tuple(CATEGORIES[cid] for cid in _CLASS_IDS)
    iou_ap = np.full((len(_CLASS_IDS), len(all_iou)), np.nan)
    pose_ap = np.full((len(_CLASS_IDS), len(all_pose)), np.nan)
    curves: dict[str, dict[str, PrecisionRecall]] = {}
    for row, cid in enumerate(_CLASS_IDS):
        pool = pools[cid]
        for ap, scores, matched, num_gt, criteria in (
            (
                iou_ap,
                pool.iou_scores,
                pool.iou_matched,
                pool.num_gt,
                [_iou_name(v) for v in iou_list],
            ),
            (
                pose_ap,
                pool.pose_scores,
                pool.pose_matched,
                pool.num_pose_gt,
                [_pose_name(d, c) for d, c in pose_list],
            ),
        ):
            flat_scores = np.concatenate(scores) if scores else np.zeros(0)
            flat_matched = (
                np.concatenate(matched, axis=1) if matched else np.zeros((ap.shape[1], 0), bool)
            )
            for k in range(ap.shape[1]):
                ap[row, k], curve = _average_precision(flat_scores, flat_matched[k], num_gt)
                if k < len(criteria):  # curves for the named criteria, not the sweeps
                    curves.setdefault(criteria[k], {})[names[row]] = curve

    counts = {names[r]: pools[cid].num_gt for r, cid in enumerate(_CLASS_IDS)}
    pose_counts = {names[r]: pools[cid].num_pose_gt for r, cid in enumerate(_CLASS_IDS)}
    has_gt = np.array([counts[n] > 0 for n in names])
    if legacy:
        # A class whose ground truths were all missed at IoU 0.1 has no pose ground truth left:
        # the original code's AP of that empty ranking is 0, and the class stays in the mean.
        missed = has_gt & np.array([pose_counts[n] == 0 for n in names])
        pose_ap[missed] = 0.0

    def sweep(ap: np.ndarray, thresholds: np.ndarray, mask: np.ndarray) -> ThresholdSweep | None:
        if not sweeps:
            return None
        return ThresholdSweep(thresholds=thresholds, ap=ap, mean=_class_mean(ap, mask))

    main_pose = len(pose_list)
    return NocsMapResult(
        mode="legacy" if legacy else "exact",
        class_names=names,
        num_ground_truths=counts,
        num_pose_ground_truths=pose_counts,
        num_predictions={names[r]: pools[cid].num_pred for r, cid in enumerate(_CLASS_IDS)},
        iou_thresholds=iou_list,
        pose_thresholds=pose_list,
        iou_ap=iou_ap[:, : len(iou_list)],
        pose_ap=pose_ap[:, :main_pose],
        pr_curves=curves,
        iou_sweep=sweep(iou_ap[:, len(iou_list) :], iou_sweep, has_gt),
        rotation_sweep=sweep(
            pose_ap[:, main_pose : main_pose + len(degree_sweep)], degree_sweep, has_gt
        ),
        translation_sweep=sweep(pose_ap[:, main_pose + len(degree_sweep) :], cm_sweep, has_gt),
    )


# ------------------------------------------------------------------------------------- files


class NocsResultsError(ValueError):
    """A NOCS results JSON file is missing or malformed; the message names the file."""


def _prediction_to_json(p: NocsPrediction) -> dict[str, Any]:
    entry: dict[str, Any] = {"class_id": p.class_id, "score": p.score}
    if not p.success:
        entry["failed"] = True
        return entry
    entry.update(R=p.R.tolist(), t=p.t.tolist(), size=p.size.tolist())
    return entry


def _ground_truth_to_json(g: NocsGroundTruth) -> dict[str, Any]:
    return {
        "class_id": g.class_id,
        "R": g.R.tolist(),
        "t": g.t.tolist(),
        "size": g.size.tolist(),
        "handle_visible": g.handle_visible,
    }


def write_nocs_results(
    path: str | os.PathLike,
    predictions: Mapping[str, Sequence[NocsPrediction]] | None = None,
    ground_truths: Mapping[str, Sequence[NocsGroundTruth]] | None = None,
) -> Path:
    """Write predictions and/or ground truths as the NOCS results JSON (module docstring).

    Args:
        path: destination file, written atomically.
        predictions: image id -> predictions; failed fits are written without a pose.
        ground_truths: image id -> ground truths. When given, every image of ``predictions``
            must have an entry here.

    Returns:
        the path written.
    """
    if predictions is None and ground_truths is None:
        raise ValueError("predictions, ground_truths: expected at least one of them, got neither")
    preds = _check_items(predictions or {}, "predictions", NocsPrediction)
    gts = (
        None
        if ground_truths is None
        else _check_items(ground_truths, "ground_truths", NocsGroundTruth)
    )
    if gts is not None:
        unknown = sorted(set(preds) - set(gts))
        if unknown:
            raise ValueError(f"predictions: image ids without ground truths, e.g. {unknown[:5]}")
    images: dict[str, dict[str, Any]] = {}
    for image_id in list(gts or {}) + [i for i in preds if gts is None or i not in gts]:
        entry: dict[str, Any] = {}
        if predictions is not None:
            entry["predictions"] = [_prediction_to_json(p) for p in preds.get(image_id, [])]
        if gts is not None:
            entry["ground_truths"] = [_ground_truth_to_json(g) for g in gts[image_id]]
        images[str(image_id)] = entry
    payload = {"format": NOCS_RESULTS_FORMAT, "version": _VERSION, "images": images}
    return write_atomic(path, json.dumps(payload, allow_nan=False) + "\n")


def _pose_fields(entry: Mapping[str, Any]) -> dict[str, Any]:
    if "RT" in entry:
        R, t, size = _split_similarity(entry["RT"], entry.get("scales"))
        return {"R": R, "t": t, "size": size}
    missing = [key for key in ("R", "t", "size") if key not in entry]
    if missing:
        raise ValueError(f"missing keys {missing} (or 'RT' with 'scales')")
    return {"R": entry["R"], "t": entry["t"], "size": entry["size"]}


def _prediction_from_json(entry: Any) -> NocsPrediction:
    if not isinstance(entry, Mapping):
        raise ValueError(f"expected an object, got {type(entry).__name__}")
    for key in ("class_id", "score"):
        if key not in entry:
            raise ValueError(f"missing key {key!r}")
    _class_id(entry["class_id"])
    if entry.get("failed", False):
        return NocsPrediction.failure(entry["class_id"], entry["score"])
    pose = _pose_fields(entry)
    for key, value in pose.items():
        values = np.asarray(value, dtype=np.float64)
        if not np.all(np.isfinite(values)):
            # As the BOP reader: a file states a failure, it does not imply one by a NaN.
            raise ValueError(
                f'{key!r} is not finite; mark a failed fit with "failed": true instead'
            )
    return NocsPrediction(class_id=entry["class_id"], score=entry["score"], **pose)


def _ground_truth_from_json(entry: Any) -> NocsGroundTruth:
    if not isinstance(entry, Mapping):
        raise ValueError(f"expected an object, got {type(entry).__name__}")
    if "class_id" not in entry:
        raise ValueError("missing key 'class_id'")
    _class_id(entry["class_id"])
    return NocsGroundTruth(
        class_id=entry["class_id"],
        handle_visible=bool(entry.get("handle_visible", True)),
        **_pose_fields(entry),
    )


def read_nocs_results(
    path: str | os.PathLike,
) -> tuple[dict[str, list[NocsPrediction]], dict[str, list[NocsGroundTruth]] | None]:
    """Read a NOCS results JSON (module docstring).

    Args:
        path: the JSON file.

    Returns:
        ``(predictions, ground_truths)``: image id -> predictions (empty lists where the file
        has none), and image id -> ground truths, or None when the file has no ground truths.

    Raises:
        NocsResultsError: missing file, invalid JSON, wrong format, or a malformed entry (the
            message names the file, the image id and the entry).
    """
    path = Path(path)
    if not path.is_file():
        raise NocsResultsError(f"path: no NOCS results file at {path}")
    try:
        payload = json.loads(path.read_text(encoding="utf-8"))
    except json.JSONDecodeError as error:
        raise NocsResultsError(f"{path}:{error.lineno}: invalid JSON: {error.msg}") from error
    except (OSError, UnicodeDecodeError) as error:
        raise NocsResultsError(f"path: cannot read {path}: {error}") from error
    if not isinstance(payload, dict) or payload.get("format") != NOCS_RESULTS_FORMAT:
        found = payload.get("format") if isinstance(payload, dict) else type(payload).__name__
        raise NocsResultsError(f"{path}: expected format {NOCS_RESULTS_FORMAT!r}, got {found!r}")
    if payload.get("version") != _VERSION:
        raise NocsResultsError(
            f"{path}: expected version {_VERSION}, got {payload.get('version')!r}"
        )
    images = payload.get("images")
    if not isinstance(images, dict):
        raise NocsResultsError(f"{path}: expected 'images' to be an object of image id -> entry")
    with_gt = {
        image_id for image_id, e in images.items() if isinstance(e, dict) and "ground_truths" in e
    }
    if with_gt and len(with_gt) != len(images):
        missing = sorted(set(images) - with_gt)[:5]
        raise NocsResultsError(
            f"{path}: images without 'ground_truths' in a file that has them: {missing}"
        )
    predictions: dict[str, list[NocsPrediction]] = {}
    ground_truths: dict[str, list[NocsGroundTruth]] | None = {} if with_gt else None
    for image_id, entry in images.items():
        if not isinstance(entry, dict):
            raise NocsResultsError(f"{path}: images[{image_id!r}]: expected an object")
        for key, parse, target in (
            ("predictions", _prediction_from_json, predictions),
            ("ground_truths", _ground_truth_from_json, ground_truths),
        ):
            if target is None:
                continue
            items = entry.get(key, [])
            if not isinstance(items, list):
                raise NocsResultsError(f"{path}: images[{image_id!r}].{key}: expected a list")
            parsed = []
            for k, item in enumerate(items):
                try:
                    parsed.append(parse(item))
                except ValueError as error:
                    raise NocsResultsError(
                        f"{path}: images[{image_id!r}].{key}[{k}]: {error}"
                    ) from error
            target[image_id] = parsed
    return predictions, ground_truths
