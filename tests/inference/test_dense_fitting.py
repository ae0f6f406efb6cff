import numpy as np
import pytest
import torch
import trimesh
from scipy.spatial.transform import Rotation

from posenet.inference.dense_fitting import (
    fit_nocs_similarity,
    fit_rigid,
    flatten_crop_grid,
    nocs_box_size,
)

EXTENTS = np.array([0.12, 0.07, 0.05])


def _surface(count, seed):
    points, _ = trimesh.sample.sample_surface(trimesh.creation.box(EXTENTS), count, seed=seed)
    return points


def _poses(count, seed):
    rotations = Rotation.random(count, random_state=seed).as_matrix()
    translations = np.random.default_rng(seed).uniform(
        [-0.2, -0.1, 0.5], [0.2, 0.1, 1.0], (count, 3)
    )
    return rotations, translations


def _angle(R1, R2):
    return np.degrees(Rotation.from_matrix(R1.T @ R2).magnitude())


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_nocs_similarity_recovers_scale_pose_and_box_size_from_perfect_predictions(dtype):
    diagonal = np.linalg.norm(EXTENTS)
    R, t = _poses(3, seed=0)
    nocs = np.stack([_surface(600, seed=b) / diagonal + 0.5 for b in range(3)])
    scales = diagonal * np.array([1.0, 1.5, 0.7])  # unseen instances of other sizes
    points = np.einsum("bij,bnj->bni", R, scales[:, None, None] * (nocs - 0.5)) + t[:, None]
    valid = torch.ones(3, 600, dtype=torch.bool)
    valid[1, 300:] = False  # objects may have different numbers of valid points
    fit = fit_nocs_similarity(
        torch.tensor(nocs, dtype=dtype), torch.tensor(points, dtype=dtype), valid, seed=0
    )
    tol = 1e-5 if dtype == torch.float64 else 1e-4
    assert fit.success.all() and fit.reasons == (None, None, None)
    np.testing.assert_allclose(fit.scale.numpy(), scales, rtol=tol)
    np.testing.assert_allclose(fit.R.numpy(), R, atol=tol)
    np.testing.assert_allclose(
        fit.t.numpy(), t, atol=tol
    )  # t is the box centre (the mesh is centred)
    # Surface samples of a box reach its faces, so the 98th percentile of |nocs - 0.5| is the
    # half-extent: the size is the instance's box, scaled.
    expected_size = scales[:, None] * EXTENTS / diagonal
    np.testing.assert_allclose(fit.size.numpy(), expected_size, rtol=2e-3)
    assert fit.inlier_ratio.min() == 1.0


def test_robust_fit_and_box_size_resist_outliers_where_legacy_does_not():
    diagonal = np.linalg.norm(EXTENTS)
    R, t = _poses(1, seed=3)
    nocs = _surface(1000, seed=3) / diagonal + 0.5
    points = (diagonal * (nocs - 0.5)) @ R[0].T + t[0]
    rng = np.random.default_rng(0)
    wrong = rng.choice(1000, 300, replace=False)
    points[wrong] += rng.normal(0.0, 0.05, (300, 3))  # 30% depth outliers
    nocs[wrong[:5]] = rng.uniform(0.0, 1.0, (5, 3))  # a few wild NOCS predictions
    args = torch.tensor(nocs)[None], torch.tensor(points)[None]
    robust = fit_nocs_similarity(*args, seed=1)
    legacy = fit_nocs_similarity(*args, box_size="legacy", legacy_ransac=True)
    assert (
        _angle(robust.R[0].numpy(), R[0]) < 0.1
        and np.linalg.norm(robust.t[0].numpy() - t[0]) < 1e-3
    )
    assert _angle(legacy.R[0].numpy(), R[0]) > 0.5
    true_size = EXTENTS
    assert np.abs(robust.size[0].numpy() - true_size).max() < 0.05 * true_size.max()
    # One wild NOCS value sets the legacy box (2 * max |nocs - 0.5|).
    expected_legacy = 2 * np.abs(nocs - 0.5).max(0) * float(legacy.scale[0])
    np.testing.assert_allclose(legacy.size[0].numpy(), expected_legacy, rtol=1e-9)


def test_box_size_percentile_matches_numpy_and_legacy_is_the_max():
    rng = np.random.default_rng(0)
    nocs = rng.uniform(0, 1, (2, 50, 3))
    mask = rng.random((2, 50)) > 0.3
    scale = torch.tensor([0.2, 0.5], dtype=torch.float64)
    size = nocs_box_size(torch.tensor(nocs), torch.tensor(mask), scale, "percentile", 90.0).numpy()
    legacy = nocs_box_size(torch.tensor(nocs), torch.tensor(mask), scale, "legacy").numpy()
    for b in range(2):
        deviation = np.abs(nocs[b][mask[b]] - 0.5)
        np.testing.assert_allclose(
            size[b], 2 * np.percentile(deviation, 90, axis=0) * scale[b].item()
        )
        np.testing.assert_allclose(legacy[b], 2 * deviation.max(0) * scale[b].item())
    with pytest.raises(ValueError, match="box_size"):
        nocs_box_size(torch.tensor(nocs), torch.tensor(mask), scale, "max")


def test_rigid_fit_recovers_the_pose_with_the_known_model_size():
    R, t = _poses(2, seed=5)
    coords = np.stack([_surface(400, seed=10 + b) for b in range(2)])
    points = np.einsum("bij,bnj->bni", R, coords) + t[:, None]
    extents = torch.tensor(np.stack([EXTENTS, EXTENTS]))
    fit = fit_rigid(
        torch.tensor(coords), torch.tensor(points), extents=extents, diameter=0.15, seed=0
    )
    assert fit.success.all()
    np.testing.assert_allclose(fit.scale.numpy(), 1.0)
    np.testing.assert_allclose(fit.R.numpy(), R, atol=1e-9)
    np.testing.assert_allclose(fit.t.numpy(), t, atol=1e-9)
    np.testing.assert_allclose(fit.size.numpy(), extents.numpy())
    estimates = fit.estimates()
    assert [e.success for e in estimates] == [True, True] and estimates[0].score == 1.0


def test_failed_fits_say_why_and_carry_no_pose():
    rng = np.random.default_rng(0)
    nocs = torch.tensor(rng.uniform(0, 1, (3, 200, 3)))
    points = torch.tensor(rng.uniform(-1, 1, (3, 200, 3)))  # no consistent pose at all
    valid = torch.ones(3, 200, dtype=torch.bool)
    valid[0, 4:] = False  # too few points
    points[2] = 0.3 * (nocs[2] - 0.5)
    points[2, :, 2] += 1.0
    fit = fit_nocs_similarity(nocs, points, valid, min_inlier_ratio=0.5, seed=0)
    assert fit.success.tolist() == [False, False, True]
    assert "too few valid correspondences (4 < 5)" in fit.reasons[0]
    assert "inlier ratio" in fit.reasons[1] and "min_inlier_ratio 0.5" in fit.reasons[1]
    assert (
        torch.isnan(fit.R[:2]).all()
        and torch.isnan(fit.t[:2]).all()
        and torch.isnan(fit.scale[:2]).all()
    )
    estimates = fit.estimates()
    assert not estimates[0].success and estimates[0].failure_reason == fit.reasons[0]
    assert np.isnan(estimates[1].R).all()


def test_non_finite_predictions_are_unusable_points_and_bad_shapes_are_named():
    nocs = torch.rand(1, 100, 3, dtype=torch.float64)
    points = 0.2 * (nocs - 0.5) + torch.tensor([0.0, 0.0, 1.0], dtype=torch.float64)
    nocs[0, :10] = float("nan")
    fit = fit_nocs_similarity(nocs, points, seed=0)
    assert fit.success.all() and not fit.inliers[0, :10].any()
    with pytest.raises(ValueError, match=r"points: expected shape \(B, N, 3\)"):
        fit_nocs_similarity(nocs, points[0], seed=0)
    with pytest.raises(ValueError, match="valid"):
        fit_nocs_similarity(nocs, points, torch.ones(1, 99, dtype=torch.bool))
    with pytest.raises(ValueError, match="extents"):
        fit_rigid(nocs, points, extents=torch.ones(2, 3))


def test_flatten_crop_grid_keeps_row_major_pixel_order():
    grid = torch.arange(2 * 3 * 4 * 4, dtype=torch.float32).reshape(2, 3, 4, 4)
    rows = flatten_crop_grid(grid)
    assert rows.shape == (2, 16, 3)
    torch.testing.assert_close(rows[1, 4 * 2 + 3], grid[1, :, 2, 3])
