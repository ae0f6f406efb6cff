"""Tests of posenet.metrics.nocs_map: the REFERENCES toy cases, hand-computed AP, failures,
legacy mode, an independent loop implementation of the benchmark, and the JSON format."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posenet.assets.categories import CATEGORY_IDS
from posenet.geometry.boxes import box3d_iou, box_corners
from posenet.metrics.nocs_map import (
    NOCS_RESULTS_FORMAT,
    NocsGroundTruth,
    NocsPrediction,
    NocsResultsError,
    compute_nocs_map,
    legacy_nocs_iou,
    read_nocs_results,
    symmetric_box_iou,
    write_nocs_results,
)

CUBE = np.full(3, 0.1)
LAPTOP = CATEGORY_IDS["laptop"]
BOTTLE = CATEGORY_IDS["bottle"]
MUG = CATEGORY_IDS["mug"]
CAMERA = CATEGORY_IDS["camera"]


def pose(R: np.ndarray, t) -> np.ndarray:
    P = np.eye(4)
    P[:3, :3], P[:3, 3] = R, t
    return P


def y_turn(degrees: float) -> np.ndarray:
    return Rotation.from_euler("y", degrees, degrees=True).as_matrix()


def as_prediction(gt: NocsGroundTruth, score: float = 1.0, **changes) -> NocsPrediction:
    fields = {"R": gt.R, "t": gt.t, "size": gt.size} | changes
    return NocsPrediction(gt.class_id, score, **fields)


def random_scene(seed: int, count: int = 6) -> list[NocsGroundTruth]:
    rng = np.random.default_rng(seed)
    objects = []
    for k in range(count):
        class_id = int(rng.integers(1, 7))
        objects.append(
            NocsGroundTruth(
                class_id,
                Rotation.random(random_state=seed * 100 + k).as_matrix(),
                rng.uniform([-0.3, -0.2, 0.6], [0.3, 0.2, 1.2]),
                rng.uniform(0.05, 0.3, 3),
                handle_visible=bool(rng.integers(2)),
            )
        )
    return objects


def test_shifted_box_exact_iou_is_one_third_and_legacy_is_0875():
    gt_pose = pose(np.eye(3), [0.07, 0.0, 0.49])
    pred_pose = pose(np.eye(3), [0.12, 0.0, 0.49])
    assert float(box3d_iou(pred_pose, CUBE, gt_pose, CUBE)) == pytest.approx(1 / 3, abs=1e-12)
    # By hand: per corner, the legacy "extent" is max(x, y, z) - min(x, y, z). Both cubes have
    # z = 0.49 +- 0.05 as their maximum; only the corners with x at the minus side and y at the
    # plus side change their minimum (0.02 -> 0.05), so the IoU is the ratio of those extents:
    # (0.54 - 0.05)(0.44 - 0.05) / ((0.54 - 0.02)(0.44 - 0.02)) = 0.1911 / 0.2184 = 0.875.
    legacy = legacy_nocs_iou(pred_pose[None], CUBE[None], gt_pose[None], CUBE[None])
    assert float(legacy[0]) == pytest.approx(0.875, abs=1e-12)
    # The legacy value depends on where the cube sits: at (0, 0, 0.5), 0.55 / 0.6 * 0.45 / 0.5.
    centred = legacy_nocs_iou(
        pose(np.eye(3), [0.05, 0, 0.5])[None],
        CUBE[None],
        pose(np.eye(3), [0, 0, 0.5])[None],
        CUBE[None],
    )
    assert float(centred[0]) == pytest.approx(0.55 / 0.6 * 0.45 / 0.5, abs=1e-12)

    gt = NocsGroundTruth(LAPTOP, np.eye(3), gt_pose[:3, 3], CUBE)
    pred = NocsPrediction(LAPTOP, 0.9, np.eye(3), pred_pose[:3, 3], CUBE)
    exact = compute_nocs_map({"a": [pred]}, {"a": [gt]}).summary()
    assert (exact["3D25"], exact["3D50"], exact["3D75"]) == (1.0, 0.0, 0.0)
    legacy_map = compute_nocs_map({"a": [pred]}, {"a": [gt]}, legacy=True).summary()
    assert (legacy_map["3D25"], legacy_map["3D50"], legacy_map["3D75"]) == (1.0, 1.0, 1.0)


def test_two_laptops_one_perfect_prediction():
    gts = [
        NocsGroundTruth(LAPTOP, np.eye(3), np.array([-0.2, 0.0, 0.8]), np.array([0.3, 0.2, 0.25])),
        NocsGroundTruth(LAPTOP, y_turn(30), np.array([0.2, 0.0, 0.9]), np.array([0.3, 0.2, 0.25])),
    ]
    predictions = {"img": [as_prediction(gts[0], 0.9)]}
    exact = compute_nocs_map(predictions, {"img": gts})
    legacy = compute_nocs_map(predictions, {"img": gts}, legacy=True)
    assert exact.mode == "exact" and legacy.mode == "legacy"
    assert exact.summary()["3D50"] == pytest.approx(0.5)
    assert exact.summary()["5deg5cm"] == pytest.approx(0.5)
    assert legacy.summary()["3D50"] == pytest.approx(0.5)
    assert legacy.summary()["5deg5cm"] == pytest.approx(1.0)
    assert (
        legacy.num_pose_ground_truths["laptop"] == 1 and exact.num_pose_ground_truths["laptop"] == 2
    )
    assert exact.to_dict()["mode"] == "exact"


@pytest.mark.parametrize("far_prediction", [False, True])
def test_legacy_class_without_any_match_at_iou_01_has_pose_ap_zero(far_prediction):
    """The original ``compute_degree_cm_mAP`` (use_matches_for_pose=True), worked by hand.

    Laptop: one ground truth, one perfect prediction: matched at IoU 0.1, pose error 0, so its
    pose AP is 1 at every threshold. Camera: one ground truth and no prediction (or one far away,
    legacy IoU below 0.1), so nothing is matched at IoU 0.1: the pose stage keeps no prediction
    and no ground truth, and ``compute_ap_from_matches_scores`` of the empty ranking pads
    precisions to [0, 0] and recalls to [0, 1], so AP = (1 - 0) * 0 = 0. The mean over the two
    classes is (1 + 0) / 2 = 0.5 (dropping the camera would give 1.0). IoU mAP: (1 + 0) / 2.
    """
    laptop = NocsGroundTruth(LAPTOP, np.eye(3), np.array([-0.2, 0.0, 0.8]), np.full(3, 0.2))
    camera = NocsGroundTruth(CAMERA, np.eye(3), np.array([0.2, 0.0, 0.9]), CUBE)
    predictions = [as_prediction(laptop, 0.9)]
    if far_prediction:
        far = as_prediction(camera, 0.8, t=np.array([0.2, 0.6, 1.5]))
        legacy_iou = legacy_nocs_iou(
            pose(far.R, far.t)[None], far.size[None], pose(camera.R, camera.t)[None], CUBE[None]
        )
        assert float(legacy_iou[0]) <= 0.1  # the premise: no match at IoU 0.1
        predictions.append(far)
    result = compute_nocs_map({"img": predictions}, {"img": [laptop, camera]}, legacy=True)
    assert result.num_pose_ground_truths["camera"] == 0
    assert np.all(result.pose_ap[CAMERA - 1] == 0.0)
    assert np.all(result.pose_ap[LAPTOP - 1] == 1.0)
    for name, value in result.summary().items():
        assert value == pytest.approx(0.5, abs=1e-12), name
    assert result.to_dict()["per_class"]["camera"]["10deg10cm"] == 0.0
    # Classes without ground truth stay out of the mean, and the exact mode agrees here.
    assert math.isnan(result.per_class()["mug"]["10deg10cm"])
    exact = compute_nocs_map({"img": predictions}, {"img": [laptop, camera]})
    assert all(v == pytest.approx(0.5, abs=1e-12) for v in exact.summary().values())


def test_legacy_one_of_six_classes_never_detected_gives_five_sixths():
    """Five classes predicted perfectly (AP 1), the mug never: legacy pose mAP = 5 / 6, not 1;
    the pose sweeps (rotation and translation thresholds) average the same six classes."""
    gts = [
        NocsGroundTruth(cid, np.eye(3), np.array([0.3 * cid - 1.0, 0.0, 1.0]), CUBE)
        for cid in range(1, 7)
    ]
    predictions = {"img": [as_prediction(g, 0.1 * g.class_id) for g in gts if g.class_id != MUG]}
    result = compute_nocs_map(predictions, {"img": gts}, legacy=True, sweeps=True)
    np.testing.assert_allclose(result.pose_map, 5 / 6, atol=1e-12)
    np.testing.assert_allclose(result.rotation_sweep.mean[1:], 5 / 6, atol=1e-12)
    np.testing.assert_allclose(result.translation_sweep.mean[1:], 5 / 6, atol=1e-12)


def test_ground_truth_as_predictions_scores_one_everywhere():
    ground_truths = {f"img{k}": random_scene(k) for k in range(3)}
    predictions = {
        image: [as_prediction(g, score=0.1 + 0.1 * n) for n, g in enumerate(gts)]
        for image, gts in ground_truths.items()
    }
    for legacy in (False, True):
        result = compute_nocs_map(predictions, ground_truths, legacy=legacy, sweeps=True)
        for name, value in result.summary().items():
            assert value == pytest.approx(1.0, abs=1e-12), (result.mode, name)
        present = [n for n in result.class_names if result.num_ground_truths[n]]
        assert np.allclose(result.iou_ap[[result.class_names.index(n) for n in present]], 1.0)
        # Sweeps: 1 wherever the threshold is not at the degenerate ends (IoU > 1, 0 degrees).
        assert np.allclose(result.iou_sweep.mean[:100], 1.0)
        assert np.allclose(result.rotation_sweep.mean[1:], 1.0)
        assert np.allclose(result.translation_sweep.mean[1:], 1.0)


@pytest.mark.parametrize("angle", [0.0, 17.3, -133.0])
def test_symmetric_bottle_turned_about_y_has_zero_error_and_iou_one(angle):
    R = Rotation.random(random_state=3).as_matrix()
    size = np.array([0.07, 0.2, 0.06])  # not square in x-z: the box itself is not symmetric
    t = np.array([0.05, -0.02, 0.7])
    gt = NocsGroundTruth(BOTTLE, R, t, size)
    pred = NocsPrediction(BOTTLE, 0.8, R @ y_turn(angle), t, size)
    iou = symmetric_box_iou(pose(pred.R, t)[None], size[None], pose(R, t)[None], size[None])
    assert float(iou[0]) == pytest.approx(1.0, abs=1e-9)
    summary = compute_nocs_map({"a": [pred]}, {"a": [gt]}).summary()
    assert all(v == pytest.approx(1.0) for v in summary.values())
    # The same turn of an asymmetric class is a rotation error (unless it is zero).
    camera = compute_nocs_map(
        {"a": [NocsPrediction(CAMERA, 0.8, pred.R, t, size)]},
        {"a": [NocsGroundTruth(CAMERA, R, t, size)]},
    ).summary()
    assert camera["10deg10cm"] == (1.0 if angle == 0.0 else 0.0)


def test_symmetric_iou_matches_dense_search_for_offset_boxes():
    rng = np.random.default_rng(5)
    n = 6
    R_gt = Rotation.random(n, random_state=6).as_matrix()
    tilt = Rotation.from_rotvec(rng.normal(scale=0.15, size=(n, 3))).as_matrix()
    R_pred = R_gt @ tilt
    t_gt = rng.uniform(-0.02, 0.02, (n, 3)) + [0, 0, 0.7]
    t_pred = t_gt + rng.normal(scale=0.015, size=(n, 3))
    size_gt, size_pred = rng.uniform(0.05, 0.2, (2, n, 3))
    pose_gt = np.stack([pose(R, t) for R, t in zip(R_gt, t_gt)])
    pose_pred = np.stack([pose(R, t) for R, t in zip(R_pred, t_pred)])
    got = symmetric_box_iou(pose_pred, size_pred, pose_gt, size_gt)
    angles = np.radians(np.arange(0.0, 180.0, 1.0))
    turned = np.repeat(pose_pred[:, None], len(angles), axis=1)
    turned[..., :3, :3] = pose_pred[:, None, :3, :3] @ np.stack(
        [y_turn(np.degrees(a)) for a in angles]
    )
    dense = box3d_iou(turned, size_pred[:, None], pose_gt[:, None], size_gt[:, None]).max(axis=1)
    # The search may only do better than a 1-degree grid, and by little. (The sixth pair has two
    # peaks 1e-4 apart, 100 degrees from each other: both must be refined.)
    assert np.all(got >= dense - 1e-12)
    np.testing.assert_allclose(got, dense, atol=1e-2)


def test_mug_is_symmetric_only_when_its_handle_is_hidden():
    R = Rotation.random(random_state=7).as_matrix()
    t, size = np.array([0.0, 0.0, 0.8]), np.array([0.12, 0.1, 0.09])
    turned = NocsPrediction(MUG, 0.9, R @ y_turn(90), t, size)
    hidden = compute_nocs_map({"a": [turned]}, {"a": [NocsGroundTruth(MUG, R, t, size, False)]})
    visible = compute_nocs_map({"a": [turned]}, {"a": [NocsGroundTruth(MUG, R, t, size, True)]})
    assert hidden.summary()["5deg2cm"] == 1.0 and hidden.summary()["3D75"] == 1.0
    assert visible.summary()["10deg10cm"] == 0.0


def test_failed_fit_is_a_false_positive_and_lowers_recall():
    gt = NocsGroundTruth(LAPTOP, np.eye(3), np.array([0.0, 0.0, 0.8]), CUBE)
    failed = NocsPrediction.failure(LAPTOP, 0.9)
    nan_pose = NocsPrediction(LAPTOP, 0.95, np.full((3, 3), np.nan), gt.t, gt.size)
    assert not nan_pose.success
    good = as_prediction(gt, 0.5)
    only_failed = compute_nocs_map({"a": [failed]}, {"a": [gt]}).summary()
    assert all(v == 0.0 for v in only_failed.values())
    # Ranked first, the failure costs precision: precision 1/2 at recall 1 -> AP 0.5.
    mixed = compute_nocs_map({"a": [nan_pose, good]}, {"a": [gt]}).summary()
    assert all(v == pytest.approx(0.5) for v in mixed.values())
    # An identity pose at the right place would have scored: failures must never become one.
    identity = compute_nocs_map({"a": [as_prediction(gt, 0.9)]}, {"a": [gt]}).summary()
    assert identity["5deg2cm"] == 1.0
    legacy = compute_nocs_map({"a": [nan_pose, good]}, {"a": [gt]}, legacy=True).summary()
    assert legacy["3D50"] == pytest.approx(0.5) and legacy["5deg2cm"] == pytest.approx(1.0)


def test_hand_computed_ap_over_images_with_misses_and_duplicates():
    gts = {
        "a": [NocsGroundTruth(LAPTOP, np.eye(3), np.array([0.0, 0.0, 0.8]), CUBE)],
        "b": [
            NocsGroundTruth(LAPTOP, np.eye(3), np.array([0.3, 0.0, 0.8]), CUBE),
            NocsGroundTruth(LAPTOP, np.eye(3), np.array([-0.3, 0.0, 0.8]), CUBE),
        ],
    }
    far = np.array([0.0, 0.3, 1.5])
    predictions = {
        # A duplicate of a matched object is a false positive (a ground truth matches once).
        "a": [as_prediction(gts["a"][0], 0.9), as_prediction(gts["a"][0], 0.8)],
        "b": [as_prediction(gts["b"][0], 0.7), NocsPrediction(LAPTOP, 0.6, np.eye(3), far, CUBE)],
    }
    result = compute_nocs_map(predictions, gts)
    # Ranked: TP, FP, TP, FP with 3 ground truths: precision 1, 1/2, 2/3, 1/2 at recall
    # 1/3, 1/3, 2/3, 2/3; monotonised 1, 2/3, 2/3, 1/2: AP = 1/3 * 1 + 1/3 * 2/3 = 5/9.
    assert result.summary()["3D50"] == pytest.approx(5 / 9)
    assert result.summary()["5deg2cm"] == pytest.approx(5 / 9)
    curve = result.pr_curves["3D50"]["laptop"]
    np.testing.assert_allclose(curve.precision, [1, 1 / 2, 2 / 3, 1 / 2])
    np.testing.assert_allclose(curve.recall, [1 / 3, 1 / 3, 2 / 3, 2 / 3])
    np.testing.assert_allclose(curve.scores, [0.9, 0.8, 0.7, 0.6])


def test_mean_is_over_classes_with_ground_truth():
    laptop = NocsGroundTruth(LAPTOP, np.eye(3), np.array([0.0, 0.0, 0.8]), CUBE)
    bottle = NocsGroundTruth(BOTTLE, np.eye(3), np.array([0.3, 0.0, 0.8]), CUBE)
    # A perfect laptop, a missed bottle, and a camera that is not in the ground truth.
    stray = NocsPrediction(CAMERA, 0.5, np.eye(3), np.array([0.0, 0.3, 0.8]), CUBE)
    result = compute_nocs_map({"a": [as_prediction(laptop), stray]}, {"a": [laptop, bottle]})
    assert result.summary()["3D50"] == pytest.approx(0.5)
    per_class = result.per_class()
    assert per_class["laptop"]["3D50"] == 1.0 and per_class["bottle"]["3D50"] == 0.0
    assert math.isnan(per_class["camera"]["3D50"]) and result.num_predictions["camera"] == 1
    assert (
        json.loads(json.dumps(result.to_dict(), allow_nan=False))["per_class"]["camera"]["3D50"]
        is None
    )


def test_pose_thresholds_include_the_boundary_and_sweeps_step():
    gt = NocsGroundTruth(LAPTOP, np.eye(3), np.array([0.0, 0.0, 0.8]), CUBE)
    pred = as_prediction(
        gt, t=gt.t + [0.032, 0.0, 0.0], R=Rotation.from_euler("x", 7.3, degrees=True).as_matrix()
    )
    result = compute_nocs_map({"a": [pred]}, {"a": [gt]}, sweeps=True)
    s = result.summary()
    assert (s["5deg5cm"], s["10deg2cm"], s["10deg5cm"], s["10deg10cm"]) == (0.0, 0.0, 1.0, 1.0)
    np.testing.assert_array_equal(result.rotation_sweep.mean, (np.arange(61) >= 8).astype(float))
    np.testing.assert_array_equal(
        result.translation_sweep.mean, (np.arange(0, 10.01, 0.5) > 3.2).astype(float)
    )
    assert result.iou_sweep.ap.shape == (6, 101)


def test_unknown_images_and_bad_items_raise():
    gt = NocsGroundTruth(LAPTOP, np.eye(3), np.zeros(3) + [0, 0, 1], CUBE)
    with pytest.raises(ValueError, match="no ground-truth entry.*'ghost'"):
        compute_nocs_map({"ghost": [as_prediction(gt)]}, {"a": [gt]})
    with pytest.raises(ValueError, match=r"ground_truths\['a'\]\[0\]: expected a NocsGroundTruth"):
        compute_nocs_map({}, {"a": [as_prediction(gt)]})
    with pytest.raises(ValueError, match="at least one ground-truth"):
        compute_nocs_map({}, {"a": []})
    with pytest.raises(ValueError, match="class_id: expected one of"):
        NocsGroundTruth(7, np.eye(3), np.zeros(3), CUBE)
    with pytest.raises(ValueError, match="from_similarity"):
        NocsPrediction(LAPTOP, 0.5, 2 * np.eye(3), np.zeros(3), CUBE)
    with pytest.raises(ValueError, match="size"):
        NocsGroundTruth(LAPTOP, np.eye(3), np.zeros(3), np.array([0.1, 0.0, 0.1]))
    with pytest.raises(ValueError, match="iou_thresholds"):
        compute_nocs_map({}, {"a": [gt]}, iou_thresholds=[1.5])


def test_similarity_input_splits_scale_like_the_original_code():
    R = Rotation.random(random_state=8).as_matrix()
    RT = pose(0.4 * R, [0.1, 0.2, 0.9])
    pred = NocsPrediction.from_similarity(MUG, 0.7, RT, np.array([0.5, 0.3, 0.4]))
    np.testing.assert_allclose(pred.R, R, atol=1e-12)
    np.testing.assert_allclose(pred.size, [0.2, 0.12, 0.16])
    np.testing.assert_allclose(pred.t, [0.1, 0.2, 0.9])
    gt = NocsGroundTruth.from_similarity(MUG, RT, np.array([0.5, 0.3, 0.4]), handle_visible=False)
    assert gt.symmetric and np.allclose(gt.size, pred.size)


def test_results_json_round_trip_and_formats(tmp_path):
    ground_truths = {"s1/0001": random_scene(11, 4), "s1/0002": random_scene(12, 2)}
    predictions = {
        "s1/0001": [
            as_prediction(g, 0.3 + 0.05 * k) for k, g in enumerate(ground_truths["s1/0001"])
        ]
        + [NocsPrediction.failure(MUG, 0.99)],
    }
    path = write_nocs_results(tmp_path / "predictions.json", predictions, ground_truths)
    payload = json.loads(path.read_text())
    assert payload["format"] == NOCS_RESULTS_FORMAT and set(payload["images"]) == set(ground_truths)
    preds_back, gts_back = read_nocs_results(path)
    assert preds_back["s1/0002"] == [] and not preds_back["s1/0001"][-1].success
    first = preds_back["s1/0001"][0]
    np.testing.assert_allclose(first.R, predictions["s1/0001"][0].R, atol=1e-15)
    assert [g.handle_visible for g in gts_back["s1/0001"]] == [
        g.handle_visible for g in ground_truths["s1/0001"]
    ]
    original = compute_nocs_map(predictions, ground_truths).summary()
    assert compute_nocs_map(preds_back, gts_back).summary() == original

    only = write_nocs_results(tmp_path / "only.json", predictions)
    preds_only, none = read_nocs_results(only)
    assert none is None and len(preds_only["s1/0001"]) == len(predictions["s1/0001"])

    # The original code's similarity form, and a failure without a pose.
    R = Rotation.random(random_state=9).as_matrix()
    (tmp_path / "rt.json").write_text(
        json.dumps(
            {
                "format": NOCS_RESULTS_FORMAT,
                "version": 1,
                "images": {
                    "x": {
                        "predictions": [
                            {
                                "class_id": 2,
                                "score": 0.5,
                                "RT": pose(0.25 * R, [0, 0, 1]).tolist(),
                                "scales": [0.4, 0.2, 0.4],
                            },
                            {"class_id": 2, "score": 0.4, "failed": True, "R": None},
                        ]
                    }
                },
            }
        )
    )
    preds_rt, _ = read_nocs_results(tmp_path / "rt.json")
    rt, failed = preds_rt["x"]
    np.testing.assert_allclose(rt.size, [0.1, 0.05, 0.1])
    assert not failed.success


@pytest.mark.parametrize(
    ("content", "match"),
    [
        ("{not json", r":1: invalid JSON"),
        (json.dumps({"format": "other", "version": 1, "images": {}}), "expected format"),
        (
            json.dumps(
                {
                    "format": NOCS_RESULTS_FORMAT,
                    "version": 1,
                    "images": {"i": {"predictions": [{"class_id": 9, "score": 1}]}},
                }
            ),
            r"images\['i'\]\.predictions\[0\]: class_id",
        ),
        (
            json.dumps(
                {
                    "format": NOCS_RESULTS_FORMAT,
                    "version": 1,
                    "images": {
                        "i": {"predictions": [{"class_id": 1, "score": 1, "R": np.eye(3).tolist()}]}
                    },
                }
            ),
            r"predictions\[0\]: missing keys \['t', 'size'\]",
        ),
        (
            json.dumps(
                {
                    "format": NOCS_RESULTS_FORMAT,
                    "version": 1,
                    "images": {"i": {"ground_truths": []}, "j": {"predictions": []}},
                }
            ),
            "without 'ground_truths'",
        ),
        (
            # A NaN pose not flagged as failed is refused, as the BOP reader refuses one.
            json.dumps(
                {
                    "format": NOCS_RESULTS_FORMAT,
                    "version": 1,
                    "images": {
                        "i": {
                            "predictions": [
                                {
                                    "class_id": 1,
                                    "score": 1,
                                    "R": [[float("nan")] * 3] * 3,
                                    "t": [0.0, 0.0, 1.0],
                                    "size": [0.1, 0.1, 0.1],
                                }
                            ]
                        }
                    },
                }
            ),
            r"predictions\[0\]: 'R' is not finite; mark a failed fit with \"failed\": true",
        ),
    ],
)
def test_corrupt_results_json_names_file_and_entry(tmp_path, content, match):
    path = tmp_path / "bad.json"
    path.write_text(content)
    with pytest.raises(NocsResultsError, match=match) as info:
        read_nocs_results(path)
    assert str(path) in str(info.value)
    with pytest.raises(NocsResultsError, match="no NOCS results file"):
        read_nocs_results(tmp_path / "missing.json")


# ---------------------------------------------------------------- independent loop implementation


def loop_legacy_iou(pred, gt, symmetric):
    """The 8-pseudo-dimension IoU written out from its description, one corner at a time."""

    def one(R):
        a = box_corners(pred.size, pose(R, pred.t))
        b = box_corners(gt.size, pose(gt.R, gt.t))
        inter, vol_a, vol_b, empty = 1.0, 1.0, 1.0, False
        for k in range(8):
            lo = max(a[k].min(), b[k].min())
            hi = min(a[k].max(), b[k].max())
            empty |= hi - lo < 0
            inter *= hi - lo
            vol_a *= a[k].max() - a[k].min()
            vol_b *= b[k].max() - b[k].min()
        inter = 0.0 if empty else inter
        return inter / (vol_a + vol_b - inter)

    if not symmetric:
        return one(pred.R)
    return max([0.0] + [one(pred.R @ y_turn(18.0 * k)) for k in range(20)])


def loop_errors(pred, gt):
    if gt.symmetric:
        cosine = np.clip(pred.R[:, 1] @ gt.R[:, 1], -1.0, 1.0)
        degrees = math.degrees(math.acos(cosine))
    else:
        degrees = math.degrees(Rotation.from_matrix(pred.R.T @ gt.R).magnitude())
    return degrees, 100.0 * np.linalg.norm(pred.t - gt.t)


def loop_voc_ap(records, num_gt):
    records = sorted(records, key=lambda r: -r[0])
    tp = fp = 0
    points = []
    for _, hit in records:
        tp, fp = tp + hit, fp + (not hit)
        points.append((tp / num_gt, tp / (tp + fp)))
    ap, previous_recall = 0.0, 0.0
    for k, (recall, _) in enumerate(points):
        best = max(p for _, p in points[k:])
        ap += (recall - previous_recall) * best
        previous_recall = recall
    return ap


def loop_match_iou(iou, threshold):
    """Each prediction in turn walks the ground truths by decreasing IoU."""
    taken, hits = set(), []
    for i in range(iou.shape[0]):
        hit = False
        for j in sorted(range(iou.shape[1]), key=lambda j: -iou[i, j]):
            if j in taken:
                continue
            if iou[i, j] <= threshold:
                break
            taken.add(j)
            hit = True
            break
        hits.append(hit)
    return hits, taken


def loop_benchmark(predictions, ground_truths, legacy):
    """NOCS evaluation with explicit loops per threshold, in the original code's structure."""
    iou_thresholds = [0.25, 0.5, 0.75]
    pose_thresholds = [(5, 2), (5, 5), (10, 2), (10, 5), (10, 10)]
    aps = {}
    for cid in range(1, 7):
        iou_records = {thr: [] for thr in iou_thresholds}
        pose_records = {thr: [] for thr in pose_thresholds}
        num_gt = num_pose_gt = 0
        for image, gts_all in ground_truths.items():
            gts = [g for g in gts_all if g.class_id == cid]
            preds = sorted(
                [p for p in predictions.get(image, []) if p.class_id == cid], key=lambda p: -p.score
            )
            num_gt += len(gts)

            iou = np.zeros((len(preds), len(gts)))
            for i, p in enumerate(preds):
                for j, g in enumerate(gts):
                    if legacy:
                        iou[i, j] = loop_legacy_iou(p, g, g.symmetric)
                    elif not g.symmetric:
                        iou[i, j] = box3d_iou(pose(p.R, p.t), p.size, pose(g.R, g.t), g.size)
            symmetric = [j for j, g in enumerate(gts) if g.symmetric]
            if preds and symmetric and not legacy:
                # One call for all symmetric pairs: the search has a fixed cost per call.
                rows, cols = np.meshgrid(np.arange(len(preds)), symmetric, indexing="ij")
                iou[rows, cols] = symmetric_box_iou(
                    np.stack([pose(preds[i].R, preds[i].t) for i in rows.ravel()]),
                    np.stack([preds[i].size for i in rows.ravel()]),
                    np.stack([pose(gts[j].R, gts[j].t) for j in cols.ravel()]),
                    np.stack([gts[j].size for j in cols.ravel()]),
                ).reshape(rows.shape)

            for thr in iou_thresholds:
                hits, _ = loop_match_iou(iou, thr)
                iou_records[thr] += [(p.score, h) for p, h in zip(preds, hits)]
            pose_preds, pose_gts = preds, gts
            if legacy:
                hits, taken = loop_match_iou(iou, 0.1)
                pose_preds = [p for p, h in zip(preds, hits) if h]
                pose_gts = [g for j, g in enumerate(gts) if j in taken]
            num_pose_gt += len(pose_gts)
            errors = [[loop_errors(p, g) for g in pose_gts] for p in pose_preds]
            for degrees, cm in pose_thresholds:
                taken = set()
                for i, p in enumerate(pose_preds):
                    hit = False
                    for j in sorted(range(len(pose_gts)), key=lambda j: sum(errors[i][j])):
                        if j in taken or errors[i][j][0] > degrees or errors[i][j][1] > cm:
                            continue
                        taken.add(j)
                        hit = True
                        break
                    pose_records[(degrees, cm)].append((p.score, hit))
        if num_gt:
            aps[cid] = [loop_voc_ap(iou_records[t], num_gt) for t in iou_thresholds] + [
                # The original's AP of an empty ranking (no pose ground truth left) is 0.
                loop_voc_ap(pose_records[t], num_pose_gt) if num_pose_gt else 0.0
                for t in pose_thresholds
            ]
    return aps


@pytest.mark.parametrize("legacy", [False, True])
def test_matches_independent_loop_implementation_on_noisy_scenes(legacy):
    rng = np.random.default_rng(21)
    ground_truths, predictions = {}, {}
    for k in range(3):
        gts = random_scene(30 + k, count=5)
        ground_truths[f"img{k}"] = gts
        preds = []
        for g in gts:
            if rng.random() < 0.2:
                continue  # a missed object
            noise = Rotation.from_rotvec(rng.normal(scale=0.08, size=3)).as_matrix()
            preds.append(
                NocsPrediction(
                    g.class_id,
                    float(rng.random()),
                    g.R @ noise,
                    g.t + rng.normal(scale=0.02, size=3),
                    g.size * rng.uniform(0.8, 1.2, 3),
                )
            )
        preds.append(
            NocsPrediction(
                int(rng.integers(1, 7)),
                float(rng.random()),
                np.eye(3),
                rng.uniform(-0.3, 0.3, 3) + [0, 0, 1],
                rng.uniform(0.05, 0.2, 3),
            )
        )
        predictions[f"img{k}"] = preds
    result = compute_nocs_map(predictions, ground_truths, legacy=legacy)
    expected = loop_benchmark(predictions, ground_truths, legacy)
    for row, name in enumerate(result.class_names):
        cid = row + 1
        got = list(result.iou_ap[row]) + list(result.pose_ap[row])
        if cid not in expected:
            assert all(math.isnan(v) for v in got)
            continue
        np.testing.assert_allclose(
            got, expected[cid], atol=1e-12, err_msg=f"{name} ({result.mode})"
        )
