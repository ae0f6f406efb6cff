import math

import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from posenet.assets.procedural import make_instance
from posenet.grasp.collision import SupportPlane
from posenet.grasp.evaluation import (
    grasp_nms,
    grasp_success,
    graspnet_ap,
    percent_cleared,
    precision_at_k,
    select_top_grasps,
    success_rate_by_error,
)
from posenet.grasp.grasps import grasp_frames
from posenet.grasp.synthesis import synthesize_grasps
from posenet.grasp.target import GraspTarget


@pytest.fixture(scope="module")
def mug():
    model = make_instance("mug", 0)
    return model, GraspTarget(model.mesh)


@pytest.fixture(scope="module")
def mug_grasps(mug):
    _, target = mug
    return synthesize_grasps(target, 200, mode="topdown", seed=0, collision="exact")


def _rotated(T: np.ndarray, axis, degrees: float) -> np.ndarray:
    # Rotation error in the object frame: R_est = R_true R_err.
    out = T.copy()
    out[:3, :3] = (
        T[:3, :3] @ Rotation.from_rotvec(np.radians(degrees) * np.asarray(axis, float)).as_matrix()
    )
    return out


def test_exact_pose_keeps_every_label(mug, mug_grasps, random_pose):
    model, target = mug
    T = random_pose(0)
    plane_cam = SupportPlane.below(model.mesh).transformed(T)
    success = grasp_success(target, mug_grasps, T, T, plane=plane_cam, collision="exact")
    np.testing.assert_array_equal(success, mug_grasps.success())
    assert success[:, -1].sum() >= 10
    fast_labels = synthesize_grasps(target, 150, seed=1)
    fast = grasp_success(target, fast_labels, T, T, plane=plane_cam, collision="fast")
    np.testing.assert_array_equal(fast, fast_labels.success())


def test_twenty_degree_rotation_error_lowers_success_on_an_asymmetric_object(
    mug, mug_grasps, random_pose
):
    model, target = mug
    good = mug_grasps[mug_grasps.success()[:, -1]]
    T = random_pose(1)
    plane_cam = SupportPlane.below(model.mesh).transformed(T)
    exact = grasp_success(target, good, T, T, plane=plane_cam)
    np.testing.assert_array_equal(exact, good.success())
    wrong = grasp_success(target, good, _rotated(T, [1.0, 0.0, 0.0], 20.0), T, plane=plane_cam)
    assert wrong[:, -1].mean() <= 0.7
    assert np.all(wrong.mean(axis=0) <= exact.mean(axis=0))
    small = grasp_success(target, good, _rotated(T, [1.0, 0.0, 0.0], 2.0), T, plane=plane_cam)
    assert small[:, -1].mean() >= wrong[:, -1].mean()


def test_error_along_a_symmetry_axis_costs_nothing():
    # A can-like cylinder (axis y) rotated about its axis is the same object: grasps still hold.
    mesh = trimesh.creation.cylinder(radius=0.03, height=0.1, sections=256)
    mesh.apply_transform(trimesh.transformations.rotation_matrix(math.pi / 2, [1, 0, 0]))
    target = GraspTarget(mesh)
    grasps = synthesize_grasps(target, 200, mode="topdown", seed=2, plane=None)
    good = grasps[grasps.success(use_plane=False)[:, -1]]
    assert len(good) >= 10
    T = np.eye(4)
    T[2, 3] = 0.5
    about_axis = grasp_success(target, good, _rotated(T, [0.0, 1.0, 0.0], 40.0), T)[:, -1]
    assert about_axis.mean() >= 0.95


def test_nms_keeps_the_best_of_near_duplicates():
    base = grasp_frames(np.zeros(3), [1.0, 0.0, 0.0], [0.0, 1.0, 0.0])
    tilt = Rotation.from_euler("z", 40, degrees=True).as_matrix()
    flip = Rotation.from_euler("x", 180, degrees=True).as_matrix()  # finger swap
    poses = np.stack([base] * 5)
    poses[1, :3, 3] = [0.01, 0.0, 0.0]  # 1 cm away, same orientation: duplicate
    poses[2, :3, 3] = [0.05, 0.0, 0.0]  # 5 cm away: kept
    poses[3, :3, :3] = tilt  # 40 deg away: kept
    poses[4, :3, :3] = flip  # the same grasp with the fingers swapped: duplicate
    scores = np.array([0.5, 0.9, 0.3, 0.2, 0.1])
    kept = grasp_nms(poses, scores)
    assert kept.tolist() == [1, 2, 3]
    assert grasp_nms(poses, scores, translation_threshold=0.0).tolist() == [1, 0, 2, 3, 4]


def test_select_top_grasps_caps_per_object_and_in_total():
    rng = np.random.default_rng(0)
    count = 60
    poses = np.tile(np.eye(4), (count, 1, 1))
    poses[:, :3, 3] = np.arange(count)[:, None] * [0.1, 0.0, 0.0]  # far apart: NMS keeps all
    scores = rng.uniform(size=count)
    ids = np.repeat([1, 2, 3], 20)
    chosen = select_top_grasps(poses, scores, ids, per_object=10, total=25)
    assert len(chosen) == 25
    assert np.all(np.diff(scores[chosen]) <= 0)
    assert max(np.bincount(ids[chosen])) <= 10
    one = select_top_grasps(poses, scores)
    assert one.tolist() == np.argsort(-scores)[:10].tolist()


def test_precision_at_k_and_graspnet_ap_by_hand():
    ranked = np.array([True, False, True])
    assert precision_at_k(ranked, 1) == 1.0
    assert precision_at_k(ranked, 2) == 0.5
    # Missing grasps count as failures: 2 successes among a top 4 of 3 grasps.
    assert precision_at_k(ranked, 4) == 0.5
    two_frictions = np.array([[True, True], [False, True], [True, True]])
    np.testing.assert_allclose(precision_at_k(two_frictions, 2), [0.5, 1.0])
    ap_mu, ap = graspnet_ap(two_frictions, k_max=4)
    np.testing.assert_allclose(ap_mu, [(1 + 1 / 2 + 2 / 3 + 2 / 4) / 4, (1 + 1 + 1 + 3 / 4) / 4])
    assert ap == pytest.approx(ap_mu.mean())
    assert graspnet_ap(np.zeros((0, 6), bool))[1] == 0.0
    with pytest.raises(ValueError, match="success_ranked: expected a bool"):
        precision_at_k(np.array([1.0, 0.0]), 1)


def test_percent_cleared_by_hand():
    scenes, cleared = percent_cleared(
        np.array([3, 1, 1, 3, 3]), np.array([True, False, True, False, False])
    )
    assert scenes.tolist() == [1, 3]
    np.testing.assert_allclose(cleared, [0.5, 1 / 3])


def test_success_rate_by_error_bins():
    errors = np.array([0.0, 0.5, 1.0, 1.5, 2.0, 3.5])
    success = np.array([True, True, False, True, False, True])
    # Bins [0, 1), [1, 2), [2, 3), [3, 3.2]; 3.5 lies outside.
    edges = [0.0, 1.0, 2.0, 3.0, 3.2]
    rates, counts = success_rate_by_error(errors, success, edges)
    assert counts.tolist() == [2, 2, 1, 0]
    np.testing.assert_allclose(rates[:3], [1.0, 0.5, 0.0])
    assert np.isnan(rates[3])
    per_mu, _ = success_rate_by_error(errors, np.stack([success, ~success], axis=1), edges)
    assert per_mu.shape == (4, 2)
    np.testing.assert_allclose(per_mu[:3, 1], [0.0, 0.5, 1.0])
    _, last = success_rate_by_error(np.array([3.0]), np.array([True]), [0.0, 3.0])
    assert last.tolist() == [1]
    with pytest.raises(ValueError, match="bin_edges"):
        success_rate_by_error(errors, success, [1.0, 0.0])


def test_bad_poses_are_rejected(mug, mug_grasps):
    _, target = mug
    with pytest.raises(ValueError, match="T_est: the upper-left 3x3 block is not a rotation"):
        grasp_success(target, mug_grasps, np.diag([1.0, 1.0, -1.0, 1.0]), np.eye(4))
    with pytest.raises(ValueError, match="T_true: contains NaN"):
        grasp_success(target, mug_grasps, np.eye(4), np.full((4, 4), np.nan))
    with pytest.raises(ValueError, match=r"scores: expected shape \(1,\)"):
        grasp_nms(np.eye(4)[None], np.zeros(2))
