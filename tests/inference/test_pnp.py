import cv2
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from posenet.geometry.camera import DEFAULT_K, project_points
from posenet.inference.pnp import fit_pnp


def _correspondences(seed=0, count=300):
    points, _ = trimesh.sample.sample_surface(
        trimesh.creation.box((0.1, 0.08, 0.05)), count, seed=seed
    )
    R = Rotation.random(random_state=seed).as_matrix()
    t = np.array([0.05, -0.03, 0.8])
    pixels = np.asarray(project_points(points @ R.T + t, DEFAULT_K))
    return points, pixels, R, t


@pytest.mark.parametrize("method", ["epnp", "iterative"])
def test_pnp_on_a_perfect_set_matches_the_pose_and_cv2_solvepnp(method):
    points, pixels, R, t = _correspondences()
    fit = fit_pnp(points, pixels, DEFAULT_K, method=method, seed=0)
    assert fit.success and fit.inlier_ratio == 1.0
    np.testing.assert_allclose(fit.R, R, atol=1e-8)
    np.testing.assert_allclose(fit.t, t, atol=1e-8)
    ok, rvec, tvec = cv2.solvePnP(points, pixels, DEFAULT_K, None, flags=cv2.SOLVEPNP_ITERATIVE)
    assert ok
    np.testing.assert_allclose(fit.R, cv2.Rodrigues(rvec)[0], atol=1e-8)
    np.testing.assert_allclose(fit.t, tvec.reshape(3), atol=1e-8)


def test_pnp_ransac_rejects_outliers_and_is_reproducible_for_a_seed():
    points, pixels, R, t = _correspondences(seed=1)
    rng = np.random.default_rng(0)
    wrong = rng.choice(len(pixels), 90, replace=False)
    pixels = pixels.copy()
    pixels[wrong] += rng.uniform(-40, 40, (90, 2))
    first = fit_pnp(points, pixels, DEFAULT_K, seed=3)
    second = fit_pnp(points, pixels, DEFAULT_K, seed=3)
    assert first.success and not first.inliers[wrong].all()
    np.testing.assert_allclose(first.R, R, atol=1e-6)
    np.testing.assert_allclose(first.t, t, atol=1e-6)
    np.testing.assert_array_equal(first.R, second.R)


def test_pnp_failures_say_why_and_carry_no_pose():
    points, pixels, _, _ = _correspondences()
    valid = np.zeros(len(points), bool)
    valid[:5] = True
    fit = fit_pnp(points, pixels, DEFAULT_K, valid)
    assert (
        not fit.success
        and "too few valid correspondences (5 < 6)" in fit.reason
        and np.isnan(fit.R).all()
    )
    estimate = fit.estimate(np.ones(3))
    assert not estimate.success and estimate.failure_reason == fit.reason
    rng = np.random.default_rng(0)
    noise = fit_pnp(points, rng.uniform(0, 640, pixels.shape), DEFAULT_K)
    assert not noise.success and np.isnan(noise.t).all()
    mostly_wrong = pixels.copy()
    mostly_wrong[: int(0.7 * len(pixels))] += rng.uniform(-80, 80, (int(0.7 * len(pixels)), 2))
    few = fit_pnp(points, mostly_wrong, DEFAULT_K, min_inlier_ratio=0.5, seed=0)
    assert not few.success and "inlier ratio" in few.reason and "min_inlier_ratio 0.5" in few.reason


def test_pnp_bad_arguments_are_named():
    points, pixels, _, _ = _correspondences()
    with pytest.raises(ValueError, match="method"):
        fit_pnp(points, pixels, DEFAULT_K, method="p3p_magic")
    with pytest.raises(ValueError, match="image_points"):
        fit_pnp(points, pixels[:-1], DEFAULT_K)
    with pytest.raises(ValueError, match="K"):
        fit_pnp(points, pixels, np.zeros((3, 3)))
