"""Detections mode: the file checked against a checkpoint's classes, per-image hand-out and counts,
crops and estimates from detections, and how extra and missing detections score."""

from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest
from claimed import claimed

from posenet.assets.categories import category_id
from posenet.data.bop_detections import Detection, write_bop_detections
from posenet.data.coco_rle import mask_to_rle
from posenet.evaluation.detections import EvaluationDetections, image_key, load_detections
from posenet.evaluation.scoring import (
    EvaluationImage,
    TargetObject,
    evaluation_image,
    score_categories,
    score_instances,
)
from posenet.geometry.symmetry import Symmetry

K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])


def _record(scene_id=0, image_id=0, category=1, score=0.9, **extra):
    return {
        "scene_id": scene_id,
        "image_id": image_id,
        "category_id": category,
        "bbox": [2.0, 3.0, 20.0, 15.0],
        "score": score,
        "time": 0.1,
        **extra,
    }


# ------------------------------------------------------------------ the file against a checkpoint
def test_detections_are_handed_out_per_image_and_counted(tmp_path):
    path = write_bop_detections(
        tmp_path / "d.json",
        [_record(0), _record(1), _record(1, score=0.5), _record(7), _record(2, 1)],
    )
    detections = load_detections(
        path, level="instance", classes="object", object_ids=[1, 2], models={1: None, 2: None}
    )
    assert [d.index for d in detections.for_image({"scene_id": 1})] == [1, 2]
    assert detections.for_image({"scene_id": 3}) == []  # an evaluated image nobody detected in
    # A BOP item: (scene_id, im_id).
    assert [d.index for d in detections.for_image({"scene_id": 2, "im_id": 1})] == [4]
    assert detections.settings() == {
        "crops": f"detections {path}",
        "detections_read": 5,
        "detections_used": 3,
        "detections_ignored": 2,  # scenes 0 and 7 were not evaluated
    }
    with pytest.raises(ValueError, match=r"two evaluated images are \(scene_id, image_id\)"):
        detections.for_image({"scene_id": 1})
    assert image_key({"scene_id": 5}) == (5, 0)


def test_categories_the_checkpoint_does_not_know_are_refused_naming_the_record(tmp_path):
    models = {1: None, 2: None, 9: None}
    path = write_bop_detections(tmp_path / "d.json", [_record(category=1), _record(category=9)])
    with pytest.raises(
        ValueError, match=r"d.json record 1: the checkpoint has no class for obj_id"
    ):
        load_detections(path, level="instance", classes="object", object_ids=[1, 2], models=models)
    with pytest.raises(ValueError, match="record 1: category_id 9 is no obj_id of the dataset"):
        load_detections(path, level="instance", classes="object", object_ids=[1, 9], models={1: 0})
    nocs = write_bop_detections(tmp_path / "n.json", [_record(category=6), _record(category=7)])
    with pytest.raises(ValueError, match="n.json record 1: category_id 7 is no NOCS class id"):
        load_detections(nocs, level="category", classes="category", object_ids=None, models={})
    with pytest.raises(ValueError, match="record 0: category_id 6 is class 5; the model has 3"):
        load_detections(
            nocs, level="category", classes="category", object_ids=None, models={}, num_classes=3
        )
    with pytest.raises(ValueError, match="record 0: the category-level checkpoint maps objects"):
        load_detections(nocs, level="category", classes="object", object_ids=[1], models={})


def test_point_models_need_every_detection_to_carry_a_segmentation(tmp_path):
    mask = mask_to_rle(np.ones((4, 4), bool))
    path = write_bop_detections(
        tmp_path / "d.json", [_record(segmentation=mask), _record(score=0.3)]
    )
    options = {"level": "instance", "classes": "object", "object_ids": [1], "models": {1: None}}
    with pytest.raises(ValueError, match="d.json record 1: has no segmentation; PointPose reads"):
        load_detections(path, needs_mask="PointPose", **options)
    assert load_detections(path, **options).settings()["detections_read"] == 2


# ------------------------------------------------------------------ estimates from detections
def _detections_of(scenes, category: bool, extra: bool):
    """Each object's visible box as a detection (file order = object order), score 1; with
    ``extra``, per image one false positive (score 0.5) in a background corner and one box too
    small to crop (score 0.2)."""
    records = []
    for index in range(len(scenes)):
        item = scenes[index]
        for obj in item["objects"]:
            cid = category_id(obj["category"]) if category else obj["obj_id"]
            records.append(
                Detection(
                    len(records),
                    item["scene_id"],
                    0,
                    cid,
                    tuple(map(float, obj["bbox_visib"])),
                    1.0,
                )
            )
        if extra:
            first = records[-1].category_id
            for box, score in (((0.0, 0.0, 12.0, 12.0), 0.5), ((100.0, 5.0, 3.0, 2.0), 0.2)):
                records.append(Detection(len(records), item["scene_id"], 0, first, box, score))
    return records


@pytest.fixture(scope="module")
def untrained_nocs():
    """A tiny untrained Nocs model with its estimator: whatever it predicts, both crop sources
    must give the same estimates for the same boxes."""
    import torch

    from posenet.inference.estimator import PoseEstimator
    from posenet.models.nocs import Nocs

    torch.manual_seed(0)
    model = Nocs(num_classes=6, coordinates="l1", base_channels=4, levels=2, decoder_width=8)
    # Continuous coordinates and every pixel of the crop, so that the untrained fit succeeds.
    return PoseEstimator(model, ransac_iterations=16, mask_threshold=0.0, min_inlier_ratio=0.0)


def _estimate(estimator, scenes, detections=None, mask=False):
    from posenet.evaluation.pipeline import estimate_images, evaluation_crops

    crops = evaluation_crops(
        scenes,
        {"crop_size": 32, "label_stride": 2, "min_box_size": 8},
        classes="category",
        object_ids=None,
        min_visible_fraction=0.1,
        mask=mask,
    )
    return estimate_images(
        estimator, scenes, crops, len(scenes), min_visible_fraction=0.1, detections=detections
    )


def test_ground_truth_detections_give_the_ground_truth_estimates_with_the_detection_scores(
    fake_scenes, untrained_nocs
):
    truth = _estimate(untrained_nocs, fake_scenes)
    detections = EvaluationDetections("gt.json", _detections_of(fake_scenes, True, False))
    detected = _estimate(untrained_nocs, fake_scenes, detections)
    assert len(detected.estimates) == len(truth.estimates) == 2 * len(fake_scenes)
    assert any(e.success for e in truth.estimates)
    for a, b in zip(detected.estimates, truth.estimates):
        assert (a.image_id, a.key, a.success, a.failure_reason) == (
            b.image_id,
            b.key,
            b.success,
            b.failure_reason,
        )
        np.testing.assert_array_equal(a.R, b.R)
        np.testing.assert_array_equal(a.t, b.t)
        assert a.scale == b.scale or (np.isnan(a.scale) and np.isnan(b.scale))
        assert a.score == 1.0 and a.inlier_ratio == b.inlier_ratio
    assert [r["detection_index"] for r in detected.records] == list(range(len(detected.records)))
    assert all(r["instance_id"] == -1 for r in detected.records)


def test_a_point_model_reads_the_detections_segmentation_as_the_mask(fake_scenes):
    import torch

    from posenet.inference.estimator import PoseEstimator
    from posenet.models.point_correspondence import PointNocs

    torch.manual_seed(0)
    estimator = PoseEstimator(PointNocs(num_classes=6, coordinates="l1"), min_inlier_ratio=0.0)
    truth = _estimate(estimator, fake_scenes, mask=True)
    # The ground truth's visible masks as the detections' segmentations (object order).
    masks = [item["mask"] == obj["instance_id"] for item in fake_scenes for obj in item["objects"]]
    records = [
        replace(detection, segmentation=mask_to_rle(mask, compressed=True))
        for detection, mask in zip(_detections_of(fake_scenes, True, False), masks, strict=True)
    ]
    detected = _estimate(estimator, fake_scenes, EvaluationDetections("d.json", records), True)
    assert any(e.success for e in truth.estimates)
    for a, b in zip(detected.estimates, truth.estimates, strict=True):
        assert a.success == b.success
        np.testing.assert_array_equal(a.t, b.t)
    # Without the segmentations, the crops cannot carry the mask.
    bare = _detections_of(fake_scenes, True, False)
    with pytest.raises(ValueError, match="detections: d.json: detection 0: has no segmentation"):
        _estimate(estimator, fake_scenes, EvaluationDetections("d.json", bare), True)


def test_every_detection_gives_one_estimate_false_positives_and_small_boxes_included(
    fake_scenes, untrained_nocs
):
    records = _detections_of(fake_scenes, True, True)
    detected = _estimate(untrained_nocs, fake_scenes, EvaluationDetections("d.json", records))
    assert len(detected.estimates) == len(records)
    assert [e.score for e in detected.estimates] == [d.score for d in records]
    assert [e.key for e in detected.estimates] == [d.category_id for d in records]
    small = [e for e, d in zip(detected.estimates, records) if d.bbox[2] < 8]
    assert len(small) == len(fake_scenes)
    assert all(not e.success and "smaller than min_box_size 8" in e.failure_reason for e in small)


# ------------------------------------------------------------------ scoring extra and missing ones
def _laptop(t, instance_id=1):
    return TargetObject(
        instance_id=instance_id,
        obj_id=1,
        class_id=5,
        R=np.eye(3),
        t=np.asarray(t, float),
        center=np.zeros(3),
        extents=np.array([0.3, 0.2, 0.25]),
        symmetry=Symmetry.none(),
        handle_visible=None,
        visib_fract=1.0,
    )


def _image(targets):
    return EvaluationImage(0, "000000", 0, 0, K, (480, 640), tuple(targets))


SIZE = np.array([0.3, 0.2, 0.25])


def test_a_false_positive_ranked_first_halves_the_nocs_ap():
    # One laptop; a detection on it (score 0.8, exact) and a false positive on the background
    # (score 0.9, far away). Ranked: FP, TP -> precision 0, 1/2 at recall 0, 1 -> AP 1/2.
    image = _image([_laptop([0.0, 0.0, 1.0])])
    true = claimed("000000", 5, 0.8, np.eye(3), np.array([0.0, 0.0, 1.0]), SIZE)
    false = claimed("000000", 5, 0.9, np.eye(3), np.array([0.6, 0.3, 1.8]), SIZE)
    summary = score_categories([image], [false, true]).summary()
    for mode in ("exact", "legacy"):
        assert summary[mode]["3D50"] == pytest.approx(0.5), mode
    assert summary["exact"]["5deg5cm"] == pytest.approx(0.5)
    # Ranked after the true positive, the false positive costs nothing: precision 1 at recall 1.
    later = claimed("000000", 5, 0.7, np.eye(3), np.array([0.6, 0.3, 1.8]), SIZE)
    assert score_categories([image], [later, true]).summary()["exact"]["3D50"] == 1.0
    # A failed fit of a detection is a false positive at the detection's score, too.
    failed = claimed("000000", 5, 0.9, success=False)
    assert score_categories([image], [failed, true]).summary()["exact"]["3D50"] == 0.5


def test_an_undetected_target_is_a_miss():
    image = _image([_laptop([0.0, 0.0, 1.0]), _laptop([0.5, 0.0, 1.5], instance_id=2)])
    true = claimed("000000", 5, 0.8, np.eye(3), np.array([0.0, 0.0, 1.0]), SIZE)
    evaluation = score_categories([image], [true])
    assert evaluation.summary()["exact"]["3D50"] == pytest.approx(0.5)  # precision 1, recall 1/2
    assert np.isinf(evaluation.rotation_error[1]) and evaluation.summary()["estimated"] == 1


def test_bop_evaluates_the_top_scored_estimates_per_object_and_keeps_the_rest_as_extra(
    fake_scenes,
):
    # Two detections of the image's obj 1 (one instance): BOP evaluates the one with the
    # higher score only, right or wrong; obj 2 has no detection and is a miss.
    image = evaluation_image(fake_scenes[0], 0)
    box = next(t for t in image.targets if t.obj_id == 1)
    right = (box.R, box.t)
    wrong = (box.R, box.t + np.array([0.2, 0.0, 0.0]))

    def recall(first_score, second_score):
        estimates = [
            claimed(image.image_id, 1, first_score, *wrong),
            claimed(image.image_id, 1, second_score, *right),
        ]
        evaluation = score_instances([image], estimates, fake_scenes.models)
        return evaluation, evaluation.summary()

    evaluation, summary = recall(0.9, 0.8)
    assert summary["targets"] == 2 and summary["add_s_0.1d"] == 0.0
    assert evaluation.unmatched_scores.tolist() == [0.8]  # the extra estimate
    evaluation, summary = recall(0.7, 0.8)
    assert summary["add_s_0.1d"] == 0.5 and summary["estimated"] == 1
    assert evaluation.unmatched_scores.tolist() == [0.7]
