import math

import numpy as np
import pytest
import trimesh
from claimed import claimed
from scipy.spatial.transform import Rotation

from posenet.assets.model import ObjectModel
from posenet.evaluation.scoring import (
    EvaluationImage,
    TargetObject,
    associate,
    evaluation_image,
    render_model_depth,
    score_categories,
    score_instances,
)
from posenet.geometry.symmetry import Symmetry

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
        claimed("000000", 1, 0.9, np.eye(3), np.array([0.19, 0.0, 1.0])),  # near b
        claimed("000000", 1, 0.2, np.eye(3), np.array([0.0, 0.01, 1.0])),  # third by score: dropped
        claimed("000000", 1, 0.95, success=False),  # failed: never matched
        claimed("000000", 1, 0.5, np.eye(3), np.array([0.18, 0.0, 1.0])),  # b taken: goes to a
        claimed(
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
    evaluation = score_instances([image], [claimed("000000", 1, 0.7, R, t + shift)], MODELS)
    np.testing.assert_allclose(evaluation.translation_error, [0.01])
    np.testing.assert_allclose(evaluation.rotation_error, [0.0], atol=1e-7)
    np.testing.assert_allclose(evaluation.add_s_error, [0.01])  # every point moves by the shift
    np.testing.assert_allclose(evaluation.mssd_error, [0.01])
    # A shift dx parallel to the image moves a vertex at depth z by fx dx / z pixels (640 px
    # wide: no rescaling); the nearest vertex moves most.
    nearest = (np.asarray(BOX.mesh.vertices) @ R.T + t)[:, 2].min()
    np.testing.assert_allclose(evaluation.mspd_error, [500.0 * 0.01 / nearest])
    summary = evaluation.summary()
    assert summary["add_s_0.1d"] == (0.01 < 0.1 * BOX.diameter)
    assert summary["5deg5cm"] == 1.0 and summary["mean_translation_error_cm"] == pytest.approx(1.0)
    assert summary["add_s_auc"] == pytest.approx(1.0 - 0.01 / 0.1)


def test_a_symmetric_object_turned_about_its_axis_has_no_rotation_error():
    R = Rotation.random(random_state=0).as_matrix()
    t = np.array([0.0, 0.0, 0.7])
    turned = R @ Rotation.from_rotvec([0.0, 0.0, math.radians(40)]).as_matrix()
    evaluation = score_instances(
        [_image([_target(2, R, t)])], [claimed("000000", 2, 1.0, turned, t)], MODELS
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
        claimed("000000", 1, 0.9, R, t),  # correct
        claimed("000000", 1, 0.4, R, t + [0.35, 0, 0]),  # 5 cm off: wrong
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
    estimate = claimed("000000", 5, 0.9, R, np.array([0.0, 0.0, 1.0]), np.array([0.3, 0.2, 0.25]))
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
        claimed("000000", t.class_id, 1.0, about_y, t.box_center, t.extents) for t in targets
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


def test_results_rows_become_claimed_estimates_and_back():
    from posenet.metrics.bop import BopResult
    from posenet.metrics.nocs_map import NocsPrediction

    box = np.array([0.3, 0.4, 1.2])
    nocs = NocsPrediction(5, 0.8, np.eye(3), np.array([0.0, 0.0, 1.0]), box).to_estimate("x")
    # A results file has the box only; its NOCS scale is the box's diagonal, sqrt(1.69) = 1.3.
    assert (nocs.image_id, nocs.key, nocs.success) == ("x", 5, True)
    assert nocs.scale == pytest.approx(1.3)
    back = NocsPrediction.from_estimate(nocs)
    np.testing.assert_array_equal(back.size, box)
    assert back.success
    failed = NocsPrediction.failure(6, 0.4).to_estimate("x")
    assert not failed.success and failed.score == 0.4 and failed.key == 6
    assert not NocsPrediction.from_estimate(failed).success
    row = BopResult(3, 7, 2, 0.5, np.eye(3), np.array([0.0, 0.1, 1.0]), time=0.25)
    estimate = row.to_estimate("000003_000007")
    assert (estimate.key, estimate.image_time, estimate.scale) == (2, 0.25, 1.0)
    assert np.all(np.isnan(estimate.size))
    again = BopResult.from_estimate(estimate, 3, 7)
    assert (again.obj_id, again.time, again.score) == (2, 0.25, 0.5)
    np.testing.assert_array_equal(again.t, row.t)
    with pytest.raises(ValueError, match="failed estimate has no BOP row"):
        BopResult.from_estimate(failed, 0, 0)


def test_association_refuses_estimates_that_name_no_image():
    from posenet.inference.estimate import PoseEstimate

    anonymous = PoseEstimate(R=np.eye(3), t=np.ones(3), scale=1.0, size=np.ones(3), success=True)
    with pytest.raises(ValueError, match="claim"):
        associate([_image([])], [anonymous], "instance")


def _turned(R, angle, axis=(0.0, 0.0, 1.0)):
    """R followed, in the object frame, by a turn of ``angle`` about ``axis``."""
    return R @ Rotation.from_rotvec(angle * np.asarray(axis)).as_matrix()


def test_bop_errors_run_over_the_mesh_vertices_and_add_s_over_the_sampled_points():
    # Turning the box by theta about the axis a = (0, 1, 1) / sqrt(2) through its centre moves
    # a point p by 2 sin(theta / 2) |p - (p.a) a|; most at the corners (x, y, z) = (0.05, 0.03,
    # -0.02) and its mirror images, |.|^2 = 0.05^2 + 0.03^2 + 0.02^2 - 0.01^2 / 2, which the
    # surface samples miss.
    R, t, theta = np.eye(3), np.array([0.0, 0.0, 0.8]), 0.2
    axis = np.array([0.0, 1.0, 1.0]) / math.sqrt(2.0)
    image = _image([_target(1, R, t)])
    estimates = [claimed("000000", 1, 1.0, _turned(R, theta, axis), t)]
    chord = 2.0 * math.sin(theta / 2.0)
    corner = math.sqrt(0.05**2 + 0.03**2 + 0.02**2 - 0.01**2 / 2.0)
    samples = BOX.sample_points(1000, seed=1)
    samples = np.linalg.norm(samples - (samples @ axis)[:, None] * axis, axis=1)
    assert samples.max() < 0.99 * corner  # the two differ

    default = score_instances([image], estimates, MODELS)
    np.testing.assert_allclose(default.mssd_error, [chord * corner], rtol=1e-9)
    vertices = np.asarray(BOX.mesh.vertices)

    def pixels(rotation):
        camera = vertices @ rotation.T + t
        return 500.0 * camera[:, :2] / camera[:, 2:]

    by_vertex = np.linalg.norm(pixels(_turned(R, theta, axis)) - pixels(R), axis=1).max()
    np.testing.assert_allclose(default.mspd_error, [by_vertex], rtol=1e-9)

    sampled = score_instances([image], estimates, MODELS, bop_points="sampled")
    np.testing.assert_allclose(sampled.mssd_error, [chord * samples.max()], rtol=1e-9)
    assert sampled.mspd_error[0] < 0.99 * by_vertex
    # ADD(-S) is not a BOP error: the mean displacement of the samples in both settings.
    for evaluation in (default, sampled):
        np.testing.assert_allclose(evaluation.add_s_error, [chord * samples.mean()], rtol=1e-9)


@pytest.mark.parametrize(("max_sym_disc_step", "steps"), [(None, 315), (0.1, 32)])
def test_continuous_symmetries_are_discretised_by_the_bop_toolkits_step(max_sym_disc_step, steps):
    # The can turned by 0.1 rad about its axis: MSSD is the chord of the rim (radius 0.03) over
    # the angle to the nearest of the ceil(pi / step) rotations (315 for the toolkit's 0.01; the
    # former 360 steps leave 0.0047 rad, 315 leave 0.00027 rad).
    R = Rotation.from_euler("xyz", [0.4, 0.1, -0.3]).as_matrix()
    t = np.array([0.02, 0.0, 0.7])
    image = _image([_target(2, R, t)])
    estimates = [claimed("000000", 2, 1.0, _turned(R, 0.1), t)]
    options = {} if max_sym_disc_step is None else {"max_sym_disc_step": max_sym_disc_step}
    evaluation = score_instances([image], estimates, MODELS, **options)
    step = 2.0 * math.pi / steps
    left = abs(0.1 - step * round(0.1 / step))
    np.testing.assert_allclose(evaluation.mssd_error, [2 * 0.03 * math.sin(left / 2)], rtol=1e-9)
    assert evaluation.rotation_error[0] < 1e-6  # closed form, no discretisation


def _square_depth(model, R, t, K, image_size):
    """A stand-in renderer: a 4 x 4 pixel square at depth t_z around the principal point."""
    depth = np.zeros(image_size, np.float32)
    depth[238:242, 318:322] = t[2]
    return depth


def test_vsd_is_optional_and_turns_ar_into_the_mean_of_three():
    # The estimate is 0.12 diameters too far. MSSD = 0.12 d: correct at 0.15 .. 0.5 d, 8 of 10
    # thresholds. MSPD: the near corners move 500 |p_xy| dz / (z (z + dz)) = 0.70 px < 5 px: 1.
    # VSD over the square (the distance discrepancy is 0.12 d / cos, cos within 1e-5 of 1): no
    # pixel matches for tau 0.05 and 0.10 (error 1), all do from 0.15 on (error 0): 8 of the 10
    # taus pass at every theta, AR_VSD 0.8.
    R, t = np.eye(3), np.array([0.0, 0.0, 0.8])
    dz = 0.12 * BOX.diameter
    image = _image([_target(1, R, t)])
    estimates = [claimed("000000", 1, 1.0, R, t + [0.0, 0.0, dz])]
    observed = _square_depth(BOX, R, t, K, image.image_size)
    seen = []

    def observed_depth(evaluated):
        seen.append(evaluated.image_id)
        return observed

    without = score_instances([image], estimates, MODELS, render_depth=_square_depth)
    with_vsd = score_instances(
        [image], estimates, MODELS, observed_depth=observed_depth, render_depth=_square_depth
    )
    assert seen == ["000000"] and without.vsd_error is None
    np.testing.assert_array_equal(with_vsd.vsd_error, [[1.0, 1.0] + [0.0] * 8])
    off, on = without.summary(), with_vsd.summary()
    assert "ar" not in off and "ar_vsd" not in off
    for summary in (off, on):
        assert summary["ar_mssd"] == pytest.approx(0.8) and summary["ar_mspd"] == 1.0
        assert summary["ar_mssd_mspd"] == pytest.approx((0.8 + 1.0) / 2)
    assert on["ar_vsd"] == pytest.approx(0.8)
    assert on["ar"] == pytest.approx((0.8 + 0.8 + 1.0) / 3)
    assert with_vsd.per_object()["box"]["ar"] == pytest.approx(on["ar"])


def test_vsd_through_the_renderer_counts_a_hidden_target_and_a_miss_as_errors():
    # Three boxes with exact estimates but the third: the first is seen, the second is hidden
    # behind a wall at 0.5 m (no visible pixel: error 1), the third has no estimate (error 1).
    # AR_MSSD = AR_MSPD = 2/3, AR_VSD = 1/3.
    R = Rotation.from_euler("xyz", [0.3, -0.5, 0.2]).as_matrix()
    positions = [np.array([-0.12, 0.0, 0.8]), np.array([0.12, 0.0, 0.8]), np.array([0, 0.12, 0.9])]
    targets = [_target(1, R, p, instance_id=k + 1) for k, p in enumerate(positions)]
    image = _image(targets)
    seen = render_model_depth(BOX, R, positions[0], K, image.image_size)
    observed = np.where(seen > 0, seen, np.float32(0.5))
    estimates = [claimed("000000", 1, 1.0, R, p) for p in positions[:2]]
    evaluation = score_instances(
        [image], estimates, MODELS, observed_depth=lambda evaluated: observed
    )
    np.testing.assert_array_equal(evaluation.vsd_error, [[0.0] * 10, [1.0] * 10, [1.0] * 10])
    summary = evaluation.summary()
    assert summary["ar_vsd"] == pytest.approx(1 / 3)
    assert summary["ar_mssd"] == pytest.approx(2 / 3) and summary["ar_mspd"] == pytest.approx(2 / 3)
    assert summary["ar"] == pytest.approx((1 / 3 + 2 / 3 + 2 / 3) / 3)


def test_the_model_depth_is_the_rendered_front_face():
    # The box's 4 cm side along the optical axis: its front face at 0.8 - 0.02 m covers
    # 500 * 0.1 / 0.78 = 64.1 by 500 * 0.06 / 0.78 = 38.5 pixels.
    depth = render_model_depth(BOX, np.eye(3), np.array([0.0, 0.0, 0.8]), K, (480, 640))
    assert depth.shape == (480, 640) and depth.dtype == np.float32
    assert depth[239, 319] == pytest.approx(0.78, abs=1e-5) and depth[0, 0] == 0.0
    rows, columns = np.nonzero(depth > 0)
    assert np.ptp(columns) + 1 in (64, 65) and np.ptp(rows) + 1 in (38, 39)
    # A rotation written with a few digits renders as its nearest rotation; a reflection does not.
    exact = Rotation.from_euler("xyz", [0.1, 0.2, 0.3]).as_matrix()
    t = np.array([0.0, 0.0, 0.8])
    reference = render_model_depth(BOX, exact, t, K, (480, 640))
    rounded = render_model_depth(BOX, np.round(exact, 5), t, K, (480, 640))
    assert (reference > 0).sum() > 2000
    assert np.mean((reference > 0) != (rounded > 0)) < 1e-4
    with pytest.raises(ValueError, match="R: expected a rotation matrix"):
        render_model_depth(BOX, np.diag([1.0, 1.0, -1.0]), t, K, (480, 640))


def test_bop_options_refuse_bad_values():
    image = _image([_target(1, np.eye(3), [0, 0, 1.0])])
    with pytest.raises(ValueError, match=r"bop_points: expected one of \['vertices', 'sampled'\]"):
        score_instances([image], [], MODELS, bop_points="mesh")
    with pytest.raises(ValueError, match="max_sym_disc_step"):
        score_instances([image], [], MODELS, max_sym_disc_step=0.0)
    estimate = claimed("000000", 1, 1.0, np.eye(3), np.array([0.0, 0.0, 1.0]))
    with pytest.raises(ValueError, match=r"observed_depth: expected a \(480, 640\) depth map"):
        score_instances(
            [image],
            [estimate],
            MODELS,
            observed_depth=lambda evaluated: np.zeros((48, 64)),
            render_depth=_square_depth,
        )
