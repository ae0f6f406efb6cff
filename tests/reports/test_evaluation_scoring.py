import math

import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from posenet.assets.model import ObjectModel
from posenet.geometry.symmetry import Symmetry
from posenet.metrics.bop import mspd
from posenet.reports.evaluation_scoring import (
    EvaluationImage,
    ObjectEstimate,
    TargetObject,
    associate,
    evaluation_image,
    score_categories,
    score_instances,
)

BOX = ObjectModel("box", 1, trimesh.creation.box((0.1, 0.06, 0.04)))
CAN = ObjectModel(
    "can",
    2,
    trimesh.creation.cylinder(0.03, 0.1, sections=64),
    symmetry=Symmetry.about_axis((0.0, 0.0, 1.0)),
)
MODELS = {1: BOX, 2: CAN}
K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])


def _target(
    obj_id, R, t, class_id=0, extents=(0.1, 0.06, 0.04), instance_id=1, handle_visible=None
):
    model = MODELS.get(obj_id, BOX)
    return TargetObject(
        instance_id=instance_id,
        obj_id=obj_id,
        class_id=class_id,
        R=np.asarray(R, float),
        t=np.asarray(t, float),
        center=np.zeros(3),
        extents=np.asarray(extents, float),
        symmetry=model.symmetry,
        handle_visible=handle_visible,
        visib_fract=1.0,
    )


def _image(targets, image_id="000000"):
    return EvaluationImage(
        index=0,
        image_id=image_id,
        scene_id=0,
        im_id=0,
        K=K,
        image_size=(480, 640),
        targets=tuple(targets),
    )


def test_association_pairs_nearest_targets_keeps_the_top_estimates_and_skips_failures():
    a, b = (
        _target(1, np.eye(3), [0.0, 0.0, 1.0]),
        _target(1, np.eye(3), [0.2, 0.0, 1.0], instance_id=2),
    )
    image = _image([a, b])
    estimates = [
        ObjectEstimate("000000", 1, 0.9, np.eye(3), np.array([0.19, 0.0, 1.0])),  # near b
        ObjectEstimate(
            "000000", 1, 0.2, np.eye(3), np.array([0.0, 0.01, 1.0])
        ),  # third by score: dropped
        ObjectEstimate("000000", 1, 0.95, success=False),  # failed: never matched
        ObjectEstimate(
            "000000", 1, 0.5, np.eye(3), np.array([0.18, 0.0, 1.0])
        ),  # b taken: goes to a
        ObjectEstimate(
            "000000", 2, 0.99, np.eye(3), np.array([0.0, 0.0, 1.0])
        ),  # an object not in the image
    ]
    matches, unmatched = associate([image], estimates, "instance")
    np.testing.assert_array_equal(matches["000000"], [3, 0])
    assert unmatched == [1, 2, 4]


def test_instance_errors_match_hand_computed_values():
    R = Rotation.from_euler("xyz", [0.3, -0.2, 0.5]).as_matrix()
    t = np.array([0.05, -0.02, 0.8])
    shift = np.array([0.01, 0.0, 0.0])
    image = _image([_target(1, R, t)])
    evaluation = score_instances([image], [ObjectEstimate("000000", 1, 0.7, R, t + shift)], MODELS)
    np.testing.assert_allclose(evaluation.translation_error, [0.01])
    np.testing.assert_allclose(evaluation.rotation_error, [0.0], atol=1e-7)
    np.testing.assert_allclose(evaluation.add_s_error, [0.01])  # every point moves by the shift
    np.testing.assert_allclose(evaluation.mssd_error, [0.01])
    points = torch.from_numpy(BOX.sample_points(1000, seed=1))
    expected = mspd(
        torch.tensor(R)[None],
        torch.tensor(t + shift)[None],
        torch.tensor(R)[None],
        torch.tensor(t)[None],
        points,
        BOX.symmetry.transforms(),
        torch.tensor(K)[None],
        640,
    )
    np.testing.assert_allclose(evaluation.mspd_error, expected.numpy())
    summary = evaluation.summary()
    assert summary["add_s_0.1d"] == (0.01 < 0.1 * BOX.diameter)
    assert summary["5deg5cm"] == 1.0 and summary["mean_translation_error_cm"] == pytest.approx(1.0)
    assert summary["add_s_auc"] == pytest.approx(1.0 - 0.01 / 0.1)


def test_a_symmetric_object_turned_about_its_axis_has_no_rotation_error():
    R = Rotation.random(random_state=0).as_matrix()
    t = np.array([0.0, 0.0, 0.7])
    turned = R @ Rotation.from_rotvec([0.0, 0.0, math.radians(40)]).as_matrix()
    evaluation = score_instances(
        [_image([_target(2, R, t)])], [ObjectEstimate("000000", 2, 1.0, turned, t)], MODELS
    )
    assert evaluation.rotation_error[0] < 1e-6
    assert evaluation.symmetric[0] and evaluation.add_s_error[0] < 0.003  # nearest sample point
    assert evaluation.summary()["add_s_0.1d"] == 1.0


def test_misses_count_in_every_recall_and_in_the_precision_recall_curve():
    R, t = np.eye(3), np.array([0.0, 0.0, 1.0])
    image = _image(
        [
            _target(1, R, t),
            _target(1, R, t + [0.3, 0, 0], instance_id=2),
            _target(2, R, t + [0, 0.2, 0], instance_id=3),
        ]
    )
    estimates = [
        ObjectEstimate("000000", 1, 0.9, R, t),  # correct
        ObjectEstimate("000000", 1, 0.4, R, t + [0.35, 0, 0]),  # 5 cm off: wrong
    ]
    evaluation = score_instances([image], estimates, MODELS)
    summary = evaluation.summary()
    assert summary["targets"] == 3 and summary["estimated"] == 2
    assert summary["add_s_0.1d"] == pytest.approx(1 / 3) and summary["ar_mssd"] <= 2 / 3
    assert np.isinf(evaluation.rotation_error[2])
    precision, recall, ap = evaluation.precision_recall()
    np.testing.assert_allclose(precision, [1.0, 0.5])
    np.testing.assert_allclose(recall, [1 / 3, 1 / 3])
    assert ap == pytest.approx(1 / 3)
    per_object = evaluation.per_object()
    assert per_object["box"]["targets"] == 2 and per_object["can"]["add_s_0.1d"] == 0.0


def test_two_laptops_one_perfect_detection_through_the_scoring_path():
    # REFERENCES section 1: 3D50 AP 0.5; 5deg5cm AP 0.5 when misses count, 1.0 in legacy mode.
    R = np.eye(3)
    targets = [
        _target(1, R, [0.0, 0.0, 1.0], class_id=5, extents=(0.3, 0.2, 0.25)),
        _target(1, R, [0.5, 0.0, 1.5], class_id=5, extents=(0.3, 0.2, 0.25), instance_id=2),
    ]
    estimate = ObjectEstimate(
        "000000", 5, 0.9, R, np.array([0.0, 0.0, 1.0]), np.array([0.3, 0.2, 0.25])
    )
    evaluation = score_categories([_image(targets)], [estimate])
    summary = evaluation.summary()
    assert summary["exact"]["3D50"] == pytest.approx(0.5) and summary["exact"][
        "5deg5cm"
    ] == pytest.approx(0.5)
    assert summary["legacy"]["5deg5cm"] == pytest.approx(1.0)
    np.testing.assert_allclose(evaluation.rotation_error[0], 0.0, atol=1e-7)
    assert np.isinf(evaluation.rotation_error[1]) and summary["estimated"] == 1


def test_category_errors_use_the_y_axis_for_symmetric_targets_and_hidden_mug_handles():
    R = np.eye(3)
    about_y = Rotation.from_rotvec([0.0, 1.2, 0.0]).as_matrix()
    targets = [
        _target(1, R, [0, 0, 1.0], class_id=4, instance_id=1),  # can
        _target(
            1, R, [0.3, 0, 1.0], class_id=6, instance_id=2, handle_visible=False
        ),  # mug, handle hidden
        _target(1, R, [0.6, 0, 1.0], class_id=6, instance_id=3, handle_visible=True),
    ]  # mug, handle seen
    estimates = [
        ObjectEstimate("000000", t.class_id, 1.0, about_y, t.box_center, t.extents) for t in targets
    ]
    evaluation = score_categories([_image(targets)], estimates)
    np.testing.assert_allclose(evaluation.rotation_error, [0.0, 0.0, 1.2], atol=1e-7)


def test_evaluation_images_keep_visible_targets_and_bop_ids(fake_scenes):
    item = dict(fake_scenes[0])
    item["objects"] = [dict(item["objects"][0], visib_fract=0.05), item["objects"][1]]
    image = evaluation_image(item, index=1234)
    assert [t.instance_id for t in image.targets] == [2]
    assert (image.scene_id, image.im_id, image.image_id) == (1, 234, "000000")
    assert image.targets[0].class_id == 4  # can
    bop = evaluation_image(dict(item, scene_id=3, im_id=7), index=0)
    assert (bop.scene_id, bop.im_id, bop.image_id) == (3, 7, "000003_000007")


def test_scoring_refuses_what_it_cannot_score():
    with pytest.raises(ValueError, match="at least one evaluated object"):
        score_instances([_image([])], [], MODELS)
    with pytest.raises(ValueError, match=r"models: no model for the targets' obj_ids \[7\]"):
        score_instances([_image([_target(7, np.eye(3), [0, 0, 1.0])])], [], MODELS)
    with pytest.raises(ValueError, match="needs NOCS categories"):
        score_categories([_image([_target(1, np.eye(3), [0, 0, 1.0])])], [])
    with pytest.raises(ValueError, match="level"):
        associate([], [], "scene")


def test_nocs_scale_is_the_fitted_one_or_the_box_diagonal():
    box = np.array([0.3, 0.4, 1.2])
    assert ObjectEstimate("0", 5, 1.0, size=box).nocs_scale == pytest.approx(1.3)
    assert ObjectEstimate("0", 5, 1.0, size=box, scale=1.25).nocs_scale == 1.25
