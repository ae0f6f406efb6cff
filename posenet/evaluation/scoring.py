"""Scoring pose estimates against a dataset's ground truth: targets, association, benchmark numbers.

The evaluated objects (targets) of an image are its labelled objects visible at least
``min_visible_fraction`` (BOP's 0.1). Estimates are associated with targets per image and per
object (instance level: ``obj_id``; category level: NOCS class): estimates in descending score
order, at most as many as the image has targets of that object (BOP's rule), each take the nearest
unmatched target (translation distance; with one estimate per visible instance this equals BOP's
error-based matching). A failed estimate is never matched, so its target is a miss.

Instance level (:func:`score_instances`): per target the symmetric rotation error, translation
error, ADD(-S) (ADD-S for symmetric models), MSSD and MSPD (BOP), and optionally VSD (BOP);
unmatched targets have infinite errors (VSD: 1). The points differ per metric:

- ADD(-S) (not a BOP metric) runs over a seeded sample of ``MODEL_POINTS`` surface points per
  model (seed = obj_id), its continuous symmetries in closed form.
- MSSD and MSPD run, as the BOP toolkit, over the model's mesh vertices (``bop_points=
  "vertices"``, the default) or over the ADD(-S) sample (``"sampled"``: it misses the extreme
  vertices, so the errors come out lower than BOP's); a continuous symmetry is discretised by the
  toolkit's rule, ``ceil(pi / max_sym_disc_step)`` rotations (315 at its 0.01)
  (:func:`posenet.metrics.bop.bop_symmetry_transforms`).
- VSD (``observed_depth`` given) compares depth renderings of the model alone in the estimated
  and the ground-truth pose (:func:`render_model_depth`, posenet.render's label pass) with the
  image's observed depth, BOP 2019+ visibility, tau 0.05 .. 0.5 x diameter, delta 15 mm.

Benchmark numbers: ADD(-S)@0.1d, the ADD(-S) AUC over 0-10 cm, 5deg5cm and 10deg10cm, AR_MSSD,
AR_MSPD and their mean ``ar_mssd_mspd``; with VSD also AR_VSD and BOP's AR, the mean of AR_VSD,
AR_MSSD and AR_MSPD (``ar``).

Category level (:func:`score_categories`): NOCS mAP
(:func:`posenet.metrics.nocs_map.compute_nocs_map`) in the exact mode and the legacy mode, and per
target the NOCS rotation error (the y axes only for symmetric targets) and the box-centre distance
of its associated estimate, for error curves.

Image ids: a native scene's id is its scene id in six digits (as the NOCS export names files); a
BOP scene's is ``{scene_id:06d}_{im_id:06d}``. BOP results files address native scenes as the BOP
export does: the k-th scene of the evaluated split is ``(scene_id, im_id) = (k // 1000, k % 1000)``.

Convention:
    Metres and radians inside; summaries name thresholds in degrees and centimetres. Instance
    poses map CAD points to the camera (``x = R p + t``); category poses map NOCS coordinates
    (``x = s R (nocs - 0.5) + t``, ``t`` the box centre).
"""

from __future__ import annotations

from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import torch

from posenet.assets.categories import CATEGORY_IDS
from posenet.assets.model import ObjectModel
from posenet.geometry.checks import RESULTS_ROTATION_TOLERANCE, is_rotation_matrix, nearest_rotation
from posenet.geometry.symmetry import Symmetry
from posenet.inference.estimate import PoseEstimate
from posenet.metrics.bop import (
    BOP_MAX_SYM_DISC_STEP,
    BOP_POINT_SOURCES,
    VSD_TAUS,
    bop_average_recall,
    bop_model_points,
    bop_symmetry_transforms,
    mspd,
    mssd,
    vsd,
)
from posenet.metrics.nocs_map import (
    NocsGroundTruth,
    NocsMapResult,
    NocsPrediction,
    compute_nocs_map,
)
from posenet.metrics.pose import (
    add_s,
    add_s_auc,
    add_s_recall,
    rotation_error,
    symmetric_rotation_error,
    translation_error,
    within,
)

__all__ = [
    "IMAGES_PER_BOP_SCENE",
    "MODEL_POINTS",
    "CategoryEvaluation",
    "DepthRenderer",
    "EvaluationImage",
    "InstanceEvaluation",
    "TargetObject",
    "associate",
    "evaluation_image",
    "nocs_predictions",
    "render_model_depth",
    "score_categories",
    "score_instances",
]

MODEL_POINTS = 1000
"""Surface points sampled per model (seed = obj_id) for ADD(-S), and for MSSD and MSPD with
``bop_points="sampled"`` (by default they use the mesh vertices, as BOP)."""
IMAGES_PER_BOP_SCENE = 1000
"""Images per BOP scene in posenet's BOP export (posenet.data.bop_export)."""
_Y_AXIS = np.array([0.0, 1.0, 0.0])


@dataclass(frozen=True)
class TargetObject:
    """One evaluated ground-truth object.

    Attributes:
        instance_id: its id in the image's instance mask.
        obj_id: its model's id.
        class_id: NOCS category id (1..6), or 0 for objects without a category.
        R: rotation, (3, 3).
        t: translation of the CAD frame, metres, (3,).
        center: bounding-box centre in the CAD frame, metres, (3,).
        extents: bounding-box side lengths, metres, (3,).
        symmetry: the model's symmetry.
        handle_visible: for mugs, whether the handle shows (None otherwise).
        visib_fract: visible fraction.
    """

    instance_id: int
    obj_id: int
    class_id: int
    R: np.ndarray
    t: np.ndarray
    center: np.ndarray
    extents: np.ndarray
    symmetry: Symmetry
    handle_visible: bool | None
    visib_fract: float

    @property
    def box_center(self) -> np.ndarray:
        """The bounding-box centre in the camera frame, ``R center + t`` (the NOCS translation)."""
        return self.R @ self.center + self.t

    @property
    def transform(self) -> np.ndarray:
        """The 4x4 CAD pose ``[R t; 0 1]``."""
        T = np.eye(4)
        T[:3, :3], T[:3, 3] = self.R, self.t
        return T

    def nocs_ground_truth(self) -> NocsGroundTruth:
        """The target as the NOCS benchmark sees it."""
        return NocsGroundTruth(
            class_id=self.class_id,
            R=self.R,
            t=self.box_center,
            size=self.extents,
            handle_visible=self.handle_visible is not False,
        )


@dataclass(frozen=True)
class EvaluationImage:
    """One evaluated image and its targets.

    Attributes:
        index: position in the evaluated dataset (split).
        image_id: the dataset's image id (module docstring).
        scene_id: BOP scene id of the image.
        im_id: BOP image id of the image.
        K: intrinsics, (3, 3).
        image_size: ``(H, W)``.
        targets: the evaluated objects.
        table_normal: the support plane's upward normal in the camera frame, or None.
    """

    index: int
    image_id: str
    scene_id: int
    im_id: int
    K: np.ndarray
    image_size: tuple[int, int]
    targets: tuple[TargetObject, ...]
    table_normal: np.ndarray | None = None


def evaluation_image(
    item: Mapping[str, Any], index: int, min_visible_fraction: float = 0.1
) -> EvaluationImage:
    """The evaluated image of a :class:`posenet.data.SceneDataset` item.

    Args:
        item: the dataset item.
        index: the item's position in the evaluated split (native scenes' BOP ids derive from it).
        min_visible_fraction: objects less visible than this are not evaluated.

    Returns:
        the image with its targets.
    """
    targets = []
    for obj in item["objects"]:
        if float(obj.get("visib_fract", 1.0)) < min_visible_fraction:
            continue
        category = obj.get("category")
        targets.append(
            TargetObject(
                instance_id=int(obj["instance_id"]),
                obj_id=int(obj["obj_id"]),
                class_id=CATEGORY_IDS.get(category, 0) if category else 0,
                R=np.asarray(obj["R"], dtype=np.float64).reshape(3, 3),
                t=np.asarray(obj["t"], dtype=np.float64).reshape(3),
                center=np.asarray(obj["center"], dtype=np.float64).reshape(3),
                extents=np.asarray(obj["size"], dtype=np.float64).reshape(3),
                symmetry=obj.get("symmetry") or Symmetry.none(),
                handle_visible=obj.get("handle_visible"),
                visib_fract=float(obj.get("visib_fract", 1.0)),
            )
        )
    if "im_id" in item:
        scene_id, im_id = int(item["scene_id"]), int(item["im_id"])
        image_id = f"{scene_id:06d}_{im_id:06d}"
    else:
        scene_id, im_id = divmod(int(index), IMAGES_PER_BOP_SCENE)
        image_id = f"{int(item['scene_id']):06d}"
    height, width = np.asarray(item["rgb"]).shape[:2]
    normal = item.get("table_normal")
    return EvaluationImage(
        index=int(index),
        image_id=image_id,
        scene_id=scene_id,
        im_id=im_id,
        K=np.asarray(item["K"], dtype=np.float64),
        image_size=(int(height), int(width)),
        targets=tuple(targets),
        table_normal=None if normal is None else np.asarray(normal, dtype=np.float64),
    )


def _target_key(target: TargetObject, level: str) -> int:
    return target.obj_id if level == "instance" else target.class_id


def _target_position(target: TargetObject, level: str) -> np.ndarray:
    return target.t if level == "instance" else target.box_center


def associate(
    images: Sequence[EvaluationImage], estimates: Sequence[PoseEstimate], level: str
) -> tuple[dict[str, np.ndarray], list[int]]:
    """Associate estimates with targets (module docstring).

    Args:
        images: the evaluated images.
        estimates: all estimates, any order.
        level: ``"instance"`` (key = obj_id, distance of CAD origins) or ``"category"`` (key =
            class id, distance of box centres).

    Returns:
        ``(matches, unmatched)``: image id -> index into ``estimates`` per target (-1 for a
        miss), and the indices of the estimates matched to no target.
    """
    if level not in ("instance", "category"):
        raise ValueError(f"level: expected 'instance' or 'category', got {level!r}")
    by_image: dict[str, list[int]] = {}
    for k, estimate in enumerate(estimates):
        if estimate.image_id is None or estimate.key is None:
            raise ValueError(
                f"estimates: estimate {k} names no image or object; name them with "
                "PoseEstimate.claim(image_id, key)"
            )
        by_image.setdefault(estimate.image_id, []).append(k)
    matches: dict[str, np.ndarray] = {}
    matched: set[int] = set()
    for image in images:
        match = np.full(len(image.targets), -1, dtype=np.int64)
        candidates = by_image.get(image.image_id, [])
        for key in sorted({_target_key(target, level) for target in image.targets}):
            rows = [
                i for i, target in enumerate(image.targets) if _target_key(target, level) == key
            ]
            usable = [k for k in candidates if estimates[k].key == key and estimates[k].success]
            usable.sort(key=lambda k: -estimates[k].score)
            free = list(rows)
            for k in usable[: len(rows)]:
                distances = [
                    np.linalg.norm(estimates[k].t - _target_position(image.targets[i], level))
                    for i in free
                ]
                best = free.pop(int(np.argmin(distances)))
                match[best] = k
                matched.add(k)
        matches[image.image_id] = match
    unmatched = [k for k in range(len(estimates)) if k not in matched]
    return matches, unmatched


def _flatten(images: Sequence[EvaluationImage]) -> list[tuple[EvaluationImage, int, TargetObject]]:
    return [(image, i, target) for image in images for i, target in enumerate(image.targets)]


@dataclass(frozen=True)
class InstanceEvaluation:
    """Per-target errors of instance-level estimates and the benchmark numbers.

    Attributes:
        images: the evaluated images.
        image_ids, obj_ids: image and model of each target, (T,).
        estimate_index: the associated estimate of each target, -1 for a miss, (T,).
        scores: the associated estimate's score, 0 for a miss, (T,).
        rotation_error: symmetric rotation error, radians, inf for a miss, (T,).
        translation_error: metres, (T,).
        add_s_error: ADD(-S), metres, (T,).
        mssd_error: MSSD, metres, (T,).
        mspd_error: MSPD, pixels at 640 px width, (T,).
        diameters: model diameters, metres, (T,).
        symmetric: ADD-S used, (T,) bool.
        unmatched_scores: scores of the estimates matched to no target (false positives).
        model_names: obj_id -> model name.
        vsd_error: VSD per target and tau (:data:`~posenet.metrics.bop.VSD_TAUS`), 1 for a
            miss, (T, 10); None when VSD was not computed.
    """

    images: tuple[EvaluationImage, ...]
    image_ids: np.ndarray
    obj_ids: np.ndarray
    estimate_index: np.ndarray
    scores: np.ndarray
    rotation_error: np.ndarray
    translation_error: np.ndarray
    add_s_error: np.ndarray
    mssd_error: np.ndarray
    mspd_error: np.ndarray
    diameters: np.ndarray
    symmetric: np.ndarray
    unmatched_scores: np.ndarray
    model_names: dict[int, str]
    vsd_error: np.ndarray | None = None

    def _numbers(self, rows: np.ndarray) -> dict[str, float]:
        def tensor(x: np.ndarray) -> torch.Tensor:
            return torch.as_tensor(x[rows], dtype=torch.float64)

        rotation, translation = tensor(self.rotation_error), tensor(self.translation_error)
        recall = bop_average_recall(
            tensor(self.mssd_error),
            tensor(self.mspd_error),
            tensor(self.diameters),
            None if self.vsd_error is None else tensor(self.vsd_error),
        )
        found = np.isfinite(self.rotation_error[rows])
        bop = {
            "ar_mssd": recall.ar_mssd,
            "ar_mspd": recall.ar_mspd,
            "ar_mssd_mspd": (recall.ar_mssd + recall.ar_mspd) / 2.0,
        }
        if recall.ar_vsd is not None:
            bop |= {"ar_vsd": recall.ar_vsd, "ar": recall.ar}
        return {
            "targets": int(rows.size),
            "estimated": int(found.sum()),
            "add_s_0.1d": float(add_s_recall(tensor(self.add_s_error), tensor(self.diameters))),
            "add_s_auc": float(add_s_auc(tensor(self.add_s_error), 0.1)),
            "5deg5cm": float(within(rotation, translation, 5.0, 5.0).double().mean()),
            "10deg10cm": float(within(rotation, translation, 10.0, 10.0).double().mean()),
            **bop,
            "mean_rotation_error_deg": _mean_degrees(self.rotation_error[rows][found]),
            "median_rotation_error_deg": _median(np.degrees(self.rotation_error[rows][found])),
            "mean_translation_error_cm": _mean(100.0 * self.translation_error[rows][found]),
            "median_translation_error_cm": _median(100.0 * self.translation_error[rows][found]),
        }

    def summary(self) -> dict[str, float]:
        """Benchmark numbers over all targets: counts, recalls and AUC as fractions in [0, 1],
        mean and median errors (of the estimated targets) in degrees and centimetres.

        ``ar_mssd_mspd`` is the mean of AR_MSSD and AR_MSPD; with VSD the numbers add ``ar_vsd``
        and ``ar``, BOP's AR: the mean of AR_VSD, AR_MSSD and AR_MSPD."""
        return self._numbers(np.arange(self.obj_ids.size))

    def per_object(self) -> dict[str, dict[str, float]]:
        """:meth:`summary` per model, keyed by the model's name."""
        return {
            self.model_names.get(int(obj_id), str(obj_id)): self._numbers(
                np.flatnonzero(self.obj_ids == obj_id)
            )
            for obj_id in np.unique(self.obj_ids)
        }

    def precision_recall(self) -> tuple[np.ndarray, np.ndarray, float]:
        """Precision and recall of ADD(-S)@0.1d correctness with estimates ranked by score.

        Every estimate counts: one matched to a target and correct is a true positive, any other
        a false positive; recall is over all targets.

        Returns:
            ``(precision, recall, ap)``: curves of one point per estimate, (E,), and the VOC
            all-points average precision.
        """
        matched = self.estimate_index >= 0
        correct = self.add_s_error < 0.1 * self.diameters
        scores = np.concatenate([self.scores[matched], self.unmatched_scores])
        hits = np.concatenate([correct[matched], np.zeros(self.unmatched_scores.size, bool)])
        order = np.argsort(-scores, kind="stable")
        true_positives = np.cumsum(hits[order])
        precision = true_positives / np.arange(1, order.size + 1)
        recall = true_positives / max(1, self.obj_ids.size)
        envelope = np.maximum.accumulate(np.concatenate([precision, [0.0]])[::-1])[::-1][:-1]
        steps = np.diff(np.concatenate([[0.0], recall]))
        return precision, recall, float(np.sum(steps * envelope))


def _mean(values: np.ndarray) -> float | None:
    return float(np.mean(values)) if values.size else None


def _median(values: np.ndarray) -> float | None:
    return float(np.median(values)) if values.size else None


def _mean_degrees(radians: np.ndarray) -> float | None:
    return _mean(np.degrees(radians))


def _pose_arrays(
    estimates: Sequence[PoseEstimate], index: np.ndarray
) -> tuple[torch.Tensor, torch.Tensor]:
    R = np.full((index.size, 3, 3), np.nan)
    t = np.full((index.size, 3), np.nan)
    for row, k in enumerate(index):
        if k >= 0:
            R[row], t[row] = estimates[k].R, estimates[k].t
    return torch.from_numpy(R), torch.from_numpy(t)


DepthRenderer = Callable[
    [ObjectModel, np.ndarray, np.ndarray, np.ndarray, tuple[int, int]], np.ndarray
]
"""``(model, R, t, K, (H, W)) -> depth``: the depth of the model alone in a pose (VSD's input)."""


def render_model_depth(
    model: ObjectModel, R: np.ndarray, t: np.ndarray, K: np.ndarray, image_size: tuple[int, int]
) -> np.ndarray:
    """Depth of the model alone at the pose ``x = R p + t``, by posenet.render's label pass.

    The pass is the one that drew the datasets' depth (pyrender, EGL; one sample at each pixel
    centre), so a ground-truth pose renders the dataset's noise-free depth where the object is
    visible. ``R`` is replaced by its nearest rotation (SVD): results files store rotations with
    a few digits, which can be further from orthonormal than the renderer's check accepts
    (:data:`~posenet.geometry.checks.RIGID_TOLERANCE`); a matrix further than
    :data:`~posenet.geometry.checks.RESULTS_ROTATION_TOLERANCE` (1e-3, as the BOP results
    files) from orthonormal is refused.

    Args:
        model: the object model.
        R: rotation, (3, 3).
        t: translation, metres, (3,).
        K: OpenCV intrinsics, (3, 3).
        image_size: ``(H, W)``.

    Returns:
        depth (z) in metres, 0 where the model is not drawn, (H, W) float32.

    Raises:
        ValueError: ``R`` is not a rotation, ``t``, ``K`` or ``image_size`` are malformed.
    """
    from posenet.render.renderer import shared_renderer
    from posenet.render.scene import PlacedObject, SceneDescription

    R = np.asarray(R, dtype=np.float64)
    if R.shape != (3, 3) or not np.all(np.isfinite(R)):
        raise ValueError(f"R: expected a finite (3, 3) rotation, got shape {R.shape}")
    if not is_rotation_matrix(R, RESULTS_ROTATION_TOLERANCE):
        raise ValueError(
            f"R: expected a rotation matrix (orthonormal to {RESULTS_ROTATION_TOLERANCE}, "
            f"determinant +1), got {R.tolist()}"
        )
    placed = PlacedObject(model, nearest_rotation(R), np.asarray(t, dtype=np.float64), 1)
    scene = SceneDescription(K=K, image_size=tuple(image_size), objects=[placed])
    return shared_renderer().render_labels(scene).depth


def _vsd_errors(
    flat: Sequence[tuple[EvaluationImage, int, TargetObject]],
    index: np.ndarray,
    estimates: Sequence[PoseEstimate],
    models: Mapping[int, ObjectModel],
    observed_depth: Callable[[EvaluationImage], np.ndarray],
    render_depth: DepthRenderer,
) -> np.ndarray:
    """VSD per target and tau, (T, 10): 1 for a miss; each image's depth is read once."""
    errors = np.ones((len(flat), len(VSD_TAUS)))
    depth_test, depth_of = None, None
    for row, (image, _, target) in enumerate(flat):
        k = int(index[row])
        if k < 0:
            continue
        estimate = estimates[k]
        if not (np.all(np.isfinite(estimate.R)) and np.all(np.isfinite(estimate.t))):
            continue
        if depth_of != image.image_id:
            depth_test = np.asarray(observed_depth(image), dtype=np.float32)
            depth_of = image.image_id
            if depth_test.shape != image.image_size:
                raise ValueError(
                    f"observed_depth: expected a {image.image_size} depth map for image "
                    f"{image.image_id}, got shape {depth_test.shape}"
                )
        model = models[target.obj_id]
        depth_gt = render_depth(model, target.R, target.t, image.K, image.image_size)
        depth_est = render_depth(model, estimate.R, estimate.t, image.K, image.image_size)
        errors[row] = vsd(depth_est, depth_gt, depth_test, image.K, model.diameter).numpy()
    return errors


def score_instances(
    images: Sequence[EvaluationImage],
    estimates: Sequence[PoseEstimate],
    models: Mapping[int, ObjectModel],
    *,
    bop_points: str = "vertices",
    max_sym_disc_step: float = BOP_MAX_SYM_DISC_STEP,
    observed_depth: Callable[[EvaluationImage], np.ndarray] | None = None,
    render_depth: DepthRenderer = render_model_depth,
) -> InstanceEvaluation:
    """Score instance-level estimates (module docstring).

    Args:
        images: the evaluated images, with at least one target in total.
        estimates: estimates with ``key`` = obj_id and CAD-frame poses.
        models: obj_id -> model, for every target and estimate.
        bop_points: the points of MSSD and MSPD: ``"vertices"`` (the mesh vertices, as the BOP
            toolkit) or ``"sampled"`` (the ``MODEL_POINTS`` surface samples of ADD(-S)).
        max_sym_disc_step: the BOP toolkit's discretisation step of continuous symmetries for
            MSSD and MSPD, a fraction of the diameter (0.01: 315 rotations per turn).
        observed_depth: image -> its observed depth, metres, 0 where nothing was measured,
            ``image.image_size``; given, VSD is computed and enters BOP's AR. None: no VSD.
        render_depth: the depth of a model alone in a pose, for VSD
            (:func:`render_model_depth`).

    Returns:
        the per-target errors and numbers.

    Raises:
        ValueError: no targets, a target or estimate whose obj_id has no model, an unknown
            ``bop_points``, a non-positive ``max_sym_disc_step``, or an observed depth map of
            another size than its image.
    """
    if bop_points not in BOP_POINT_SOURCES:
        raise ValueError(
            f"bop_points: expected one of {list(BOP_POINT_SOURCES)}, got {bop_points!r}"
        )
    flat = _flatten(images)
    if not flat:
        raise ValueError("images: expected at least one evaluated object, got none")
    unknown = sorted({t.obj_id for _, _, t in flat} - set(models))
    if unknown:
        raise ValueError(
            f"models: no model for the targets' obj_ids {unknown}; known {sorted(models)}"
        )
    matches, unmatched = associate(images, estimates, "instance")
    index = np.array([matches[image.image_id][i] for image, i, _ in flat], dtype=np.int64)
    obj_ids = np.array([t.obj_id for _, _, t in flat], dtype=np.int64)
    count = len(flat)
    errors = {
        name: np.full(count, np.inf)
        for name in ("rotation", "translation", "add_s", "mssd", "mspd")
    }
    diameters = np.array([models[t.obj_id].diameter for _, _, t in flat])
    symmetric = np.array([models[t.obj_id].symmetry.kind != "none" for _, _, t in flat])
    for obj_id in np.unique(obj_ids):
        rows = np.flatnonzero(obj_ids == obj_id)
        model = models[int(obj_id)]
        samples = model.sample_points(MODEL_POINTS, seed=int(obj_id))
        points = torch.from_numpy(samples)
        bop = torch.from_numpy(samples if bop_points == "sampled" else bop_model_points(model))
        transforms = bop_symmetry_transforms(model.symmetry, max_sym_disc_step)
        R_est, t_est = _pose_arrays(estimates, index[rows])
        R_gt = torch.from_numpy(np.stack([flat[r][2].R for r in rows]))
        t_gt = torch.from_numpy(np.stack([flat[r][2].t for r in rows]))
        errors["rotation"][rows] = rotation_error(R_est, R_gt, model.symmetry).numpy()
        errors["translation"][rows] = translation_error(t_est, t_gt).numpy()
        errors["add_s"][rows] = add_s(R_est, t_est, R_gt, t_gt, points, model.symmetry).numpy()
        errors["mssd"][rows] = mssd(R_est, t_est, R_gt, t_gt, bop, transforms).numpy()
        K = torch.from_numpy(np.stack([flat[r][0].K for r in rows]))
        widths = np.array([flat[r][0].image_size[1] for r in rows])
        for width in np.unique(widths):
            part = widths == width
            errors["mspd"][rows[part]] = mspd(
                R_est[part],
                t_est[part],
                R_gt[part],
                t_gt[part],
                bop,
                transforms,
                K[part],
                int(width),
            ).numpy()
    vsd_error = None
    if observed_depth is not None:
        vsd_error = _vsd_errors(flat, index, estimates, models, observed_depth, render_depth)
    scores = np.array([estimates[k].score if k >= 0 else 0.0 for k in index])
    return InstanceEvaluation(
        images=tuple(images),
        image_ids=np.array([image.image_id for image, _, _ in flat]),
        obj_ids=obj_ids,
        estimate_index=index,
        scores=scores,
        rotation_error=errors["rotation"],
        translation_error=errors["translation"],
        add_s_error=errors["add_s"],
        mssd_error=errors["mssd"],
        mspd_error=errors["mspd"],
        diameters=diameters,
        symmetric=symmetric,
        unmatched_scores=np.array([estimates[k].score for k in unmatched], dtype=np.float64),
        model_names={int(obj_id): models[int(obj_id)].name for obj_id in np.unique(obj_ids)},
        vsd_error=vsd_error,
    )


@dataclass(frozen=True)
class CategoryEvaluation:
    """NOCS mAP in both modes and per-target errors of category-level estimates.

    Attributes:
        images: the evaluated images.
        exact: NOCS mAP with the exact IoU and misses counted (the default), with sweeps.
        legacy: NOCS mAP as the original code computes it, with sweeps.
        class_ids: class of each target, (T,).
        image_ids: image of each target, (T,).
        estimate_index: the associated estimate of each target, -1 for a miss, (T,).
        rotation_error: NOCS rotation error (y axes only for symmetric targets), radians, inf for
            a miss, (T,).
        translation_error: box-centre distance, metres, (T,).
        scale_error: relative error of the box diagonal, ``|s_est / s_gt - 1|``, (T,).
    """

    images: tuple[EvaluationImage, ...]
    exact: NocsMapResult
    legacy: NocsMapResult
    class_ids: np.ndarray
    image_ids: np.ndarray
    estimate_index: np.ndarray
    rotation_error: np.ndarray
    translation_error: np.ndarray
    scale_error: np.ndarray

    def summary(self) -> dict[str, Any]:
        """mAP per criterion in both modes (fractions) and target counts."""
        found = np.isfinite(self.rotation_error)
        return {
            "targets": int(self.class_ids.size),
            "estimated": int(found.sum()),
            "exact": self.exact.summary(),
            "legacy": self.legacy.summary(),
            "mean_rotation_error_deg": _mean_degrees(self.rotation_error[found]),
            "mean_translation_error_cm": _mean(100.0 * self.translation_error[found]),
            "mean_scale_error": _mean(self.scale_error[found]),
        }


def nocs_predictions(estimates: Sequence[PoseEstimate]) -> dict[str, list[NocsPrediction]]:
    """Category-level estimates as NOCS benchmark predictions per image id."""
    predictions: dict[str, list[NocsPrediction]] = {}
    for estimate in estimates:
        predictions.setdefault(estimate.image_id, []).append(NocsPrediction.from_estimate(estimate))
    return predictions


def score_categories(
    images: Sequence[EvaluationImage], estimates: Sequence[PoseEstimate]
) -> CategoryEvaluation:
    """Score category-level estimates (module docstring).

    Args:
        images: the evaluated images; every target needs a NOCS class.
        estimates: estimates with ``key`` = class id, box-centre translations and box sizes.

    Returns:
        NOCS mAP in both modes and the per-target errors.

    Raises:
        ValueError: no targets, targets without a category, estimates for unknown images.
    """
    flat = _flatten(images)
    if not flat:
        raise ValueError("images: expected at least one evaluated object, got none")
    uncategorised = sorted({t.obj_id for _, _, t in flat if t.class_id == 0})
    if uncategorised:
        raise ValueError(
            f"images: category-level scoring needs NOCS categories; obj_ids {uncategorised} have "
            "none"
        )
    ground_truths = {
        image.image_id: [t.nocs_ground_truth() for t in image.targets] for image in images
    }
    predictions = nocs_predictions(estimates)
    exact = compute_nocs_map(predictions, ground_truths, sweeps=True)
    legacy = compute_nocs_map(predictions, ground_truths, legacy=True, sweeps=True)
    matches, _ = associate(images, estimates, "category")
    index = np.array([matches[image.image_id][i] for image, i, _ in flat], dtype=np.int64)
    R_est, t_est = _pose_arrays(estimates, index)
    R_gt = torch.from_numpy(np.stack([t.R for _, _, t in flat]))
    t_gt = torch.from_numpy(np.stack([t.box_center for _, _, t in flat]))
    symmetric = [t.nocs_ground_truth().symmetric for _, _, t in flat]
    axis = torch.from_numpy(np.stack([_Y_AXIS if s else np.zeros(3) for s in symmetric]))
    rotation = symmetric_rotation_error(R_est, R_gt, axis).numpy()
    translation = translation_error(t_est, t_gt).numpy()
    scale = np.full(len(flat), np.inf)
    for row, ((_, _, target), k) in enumerate(zip(flat, index)):
        if k >= 0:
            scale[row] = abs(
                np.linalg.norm(estimates[k].size) / np.linalg.norm(target.extents) - 1.0
            )
    return CategoryEvaluation(
        images=tuple(images),
        exact=exact,
        legacy=legacy,
        class_ids=np.array([t.class_id for _, _, t in flat]),
        image_ids=np.array([image.image_id for image, _, _ in flat]),
        estimate_index=index,
        rotation_error=rotation,
        translation_error=translation,
        scale_error=scale,
    )
