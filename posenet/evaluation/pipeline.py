"""From a trained model and a scene dataset to one claimed estimate per evaluated object, or per
detection.

Per image, the crops of its evaluated objects (the targets: labelled objects at least
``min_visible_fraction`` visible) go through the network, the pose fitting and the optional ICP
refinement (:class:`posenet.inference.PoseEstimator`). By default crops are taken around the
ground-truth visible boxes (posenet has no detector), so this measures pose estimation given a
perfect 2D detection, as the NOCS and BOP evaluations with given masks do. Crops are made as
training made them (:meth:`posenet.data.crop_dataset.ObjectCropDataset.scene_crops`, the run's
crop options, no jitter), with the class mapping the checkpoint records.

With external detections (:class:`posenet.evaluation.detections.EvaluationDetections`), the
crops come from the image's detections instead
(:meth:`~posenet.data.crop_dataset.ObjectCropDataset.detection_crops`, the same options): around
the tight box of a detection's segmentation when it has one, since BOP's ``bbox`` is the amodal
box and posenet's crops are made around visible boxes, with the segmentation as the mask. Every
detection gives one estimate, which claims the detection's ``category_id`` and carries its
score, whether or not it matches any target. A detection whose visible box is smaller than the
crops' ``min_box_size`` gets no crop and a failed estimate, as a fit that fails.

Timing: the first image is run twice and timed the second time, so that lazy initialisation
(imports, allocator, kernels) is no image's cost; an image's time is the sum of its objects'
stage timings.
"""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

import numpy as np

from posenet.data.bop_detections import Detection
from posenet.data.crop_dataset import ObjectCropDataset, collate_crops
from posenet.evaluation.detections import EvaluationDetections
from posenet.evaluation.scoring import EvaluationImage, evaluation_image
from posenet.inference.estimate import STAGES, PoseEstimate
from posenet.inference.estimator import PoseEstimator

__all__ = ["LEVELS", "EstimatedImages", "estimate_images", "evaluation_crops", "timing_summary"]

LEVELS = {"nocs": "category", "coords": "instance", "direct": "instance"}
"""The benchmark level of each kind of model (:data:`posenet.inference.MODEL_KINDS`)."""
_CROP_OPTIONS = ("crop_size", "label_stride", "padding", "min_box_size")


@dataclass(frozen=True)
class EstimatedImages:
    """What a model run over a dataset produced.

    Attributes:
        images: the evaluated images with their targets.
        estimates: one claimed estimate per target that had a crop, or per detection
            (:meth:`~posenet.inference.PoseEstimate.claim`: image id, and obj_id or NOCS class
            id), failures included.
        records: one JSON-ready record per estimate (ids, success, failure reason, score,
            pose, stage timings in milliseconds), as ``estimates.json`` holds them; with
            detections also the record's ``detection_index`` in its file (``instance_id`` is
            then -1).
        rgb: image index -> RGB image, for the images asked for in ``keep_rgb``.
    """

    images: list[EvaluationImage]
    estimates: list[PoseEstimate]
    records: list[dict[str, Any]]
    rgb: dict[int, np.ndarray]


def evaluation_crops(
    scenes: Any,
    crop: Mapping[str, Any],
    *,
    classes: str,
    object_ids: Sequence[int] | None,
    min_visible_fraction: float,
    min_box_size: float | None = None,
    points: bool = False,
    mask: bool = False,
) -> ObjectCropDataset:
    """The crop maker of an evaluation: the run's crop options without jitter or labels.

    Args:
        scenes: the evaluated scene dataset.
        crop: the run's ``data.crop`` options (``crop_size``, ``label_stride``, ``padding``,
            ``min_box_size``).
        classes: ``"category"`` or ``"object"``, as the checkpoint records.
        object_ids: for ``"object"``, the obj_id of each class.
        min_visible_fraction: objects less visible are not evaluated.
        min_box_size: smaller visible boxes are not cropped; None takes the run's.
        points: crops carry the camera points of the depth (models with depth input).
        mask: crops carry the object's visible mask and the camera points (models that read
            the object's points inside it, :class:`~posenet.models.point_pose.PointPose`).
            The mask is the ground truth's, as the crop box is (a perfect detection and
            segmentation), or with detections the detection's segmentation.
    """
    # The run's crop options as they are; what the run did not set keeps the crop dataset's
    # defaults, as in training.
    options = {key: crop[key] for key in _CROP_OPTIONS if key in crop}
    if min_box_size is not None:
        options["min_box_size"] = min_box_size
    return ObjectCropDataset(
        scenes,
        **options,
        scale_jitter=0.0,
        shift_jitter=0.0,
        classes=classes,
        object_ids=object_ids,
        min_visible_fraction=min_visible_fraction,
        model_points=1,
        # The mask comes with the labels; no model reads the labelled coordinates at test time.
        labels=mask,
        cache=False,
        points=points or mask,
    )


def _record(
    image: EvaluationImage,
    instance_id: int,
    obj_id: int,
    result: PoseEstimate,
    detection: Detection | None = None,
) -> dict:
    extra = {} if detection is None else {"detection_index": detection.index}
    return {
        "image_id": image.image_id,
        "instance_id": instance_id,
        "obj_id": obj_id,
        **extra,
        "success": result.success,
        "failure_reason": result.failure_reason,
        "score": result.score,
        "inlier_ratio": result.inlier_ratio,
        "refined": result.refined,
        "refinement_note": result.refinement_note,
        "scale": result.scale,
        "R": result.R.tolist(),
        "t": result.t.tolist(),
        "size": result.size.tolist(),
        "timings_ms": {k: 1000.0 * v for k, v in result.timings.to_dict().items()},
    }


def estimate_images(
    estimator: PoseEstimator,
    scenes: Any,
    crops: ObjectCropDataset,
    count: int,
    *,
    min_visible_fraction: float,
    seed: int = 0,
    keep_rgb: Sequence[int] = (),
    progress: bool = False,
    detections: EvaluationDetections | None = None,
) -> EstimatedImages:
    """Estimate every target, or every detection, of the first ``count`` scenes (module
    docstring).

    Args:
        estimator: the model with its fitting and refinement.
        scenes: the evaluated scene dataset.
        crops: its crop maker (:func:`evaluation_crops`).
        count: how many scenes, from the first.
        min_visible_fraction: the targets' visibility threshold (the crops' too).
        seed: RANSAC's seed of image k is ``seed + k``.
        keep_rgb: image indices whose RGB is kept (qualitative figures).
        progress: show a progress bar.
        detections: crop around these detections instead of the ground-truth boxes; their
            ``category_id`` is the obj_id (instance level) or NOCS class id (category level).

    Raises:
        ValueError: naming the detections file, a detection that cannot be cropped as the
            model needs (a segmentation of another size than its image).
    """
    from tqdm import tqdm

    level = LEVELS[estimator.kind]
    keep = set(int(k) for k in keep_rgb)
    images, estimates, records, rgb = [], [], [], {}
    warm = False

    def run(items: list[dict], item: dict, index: int) -> tuple[list[PoseEstimate], float]:
        nonlocal warm
        if not items:
            return [], 0.0
        batch = collate_crops(items)
        if not warm:
            estimator.estimate(batch, depth=item["depth"], seed=seed + index)
            warm = True
        results = estimator.estimate(batch, depth=item["depth"], seed=seed + index)
        return results, sum(result.timings.total for result in results)

    for index in tqdm(range(count), desc="evaluating", unit="image", disable=not progress):
        item = scenes[index]
        image = evaluation_image(item, index, min_visible_fraction)
        images.append(image)
        if index in keep:
            rgb[index] = item["rgb"]
        if detections is not None:
            found = detections.for_image(item)
            # Decoding a segmentation is the costly part of a visible box: once per detection.
            sides = {id(d): d.visible_box()[2:] for d in found}
            kept = [d for d in found if max(sides[id(d)]) >= crops.min_box_size]
            try:
                items = crops.detection_crops(
                    item, index, kept, "category" if level == "category" else "object"
                )
            except ValueError as error:
                raise ValueError(f"detections: {detections.path}: {error}") from None
            results, seconds = run(items, item, index)
            fitted = {id(d): result for d, result in zip(kept, results)}
            for detection in found:
                result = fitted.get(id(detection))
                if result is None:
                    result = PoseEstimate.failure(
                        "the detection's visible box ({:g} x {:g} px) is smaller than "
                        "min_box_size {:g}".format(*sides[id(detection)], crops.min_box_size)
                    )
                # The detector's confidence ranks the estimate, as NOCS's pred_scores.
                result = replace(result, score=detection.score)
                estimates.append(result.claim(image.image_id, detection.category_id, seconds))
                obj_id = detection.category_id if level == "instance" else 0
                records.append(_record(image, -1, obj_id, result, detection))
            continue
        # Category level claims the target's NOCS class, whatever class indices the model was
        # trained with; instance level its obj_id.
        targets = {
            target.instance_id: target.class_id if level == "category" else target.obj_id
            for target in image.targets
        }
        items = [c for c in crops.scene_crops(item, index) if int(c["instance_id"]) in targets]
        results, seconds = run(items, item, index)
        for crop_item, result in zip(items, results):
            key = targets[int(crop_item["instance_id"])]
            estimates.append(result.claim(image.image_id, key, seconds))
            records.append(
                _record(image, int(crop_item["instance_id"]), int(crop_item["obj_id"]), result)
            )
    return EstimatedImages(images, estimates, records, rgb)


def timing_summary(
    records: Sequence[Mapping[str, Any]], images: Sequence[EvaluationImage], device: str
) -> dict[str, Any]:
    """Milliseconds per image and stage (mean over the images), and per image."""
    stages = (*STAGES, "total")
    per_image = {image.image_id: dict.fromkeys(stages, 0.0) for image in images}
    for record in records:
        for stage, ms in record["timings_ms"].items():
            per_image[record["image_id"]][stage] += ms
    return {
        "images": len(images),
        "device": device,
        "ms_per_image": {
            stage: float(np.mean([v[stage] for v in per_image.values()])) for stage in stages
        },
        "per_image_ms": per_image,
    }
