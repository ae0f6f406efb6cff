"""Tests of posenet.metrics.pose_accuracy.PoseAccuracy against numpy and scipy."""

from __future__ import annotations

import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from torchmetrics.utilities.data import dim_zero_cat, dim_zero_sum

from posenet.geometry.symmetry import Symmetry, stack_symmetries
from posenet.metrics.pose_accuracy import PoseAccuracy


def batch(n: int, seed: int, dtype=torch.float64):
    """Ground truths and estimates perturbed by up to ~15 degrees and ~12 cm."""
    rng = np.random.default_rng(seed)
    R_gt = Rotation.random(n, random_state=seed).as_matrix()
    noise = Rotation.from_rotvec(rng.normal(scale=0.12, size=(n, 3)))
    R_est = (noise * Rotation.from_matrix(R_gt)).as_matrix()
    t_gt = rng.normal(size=(n, 3)) * 0.1 + [0, 0, 1]
    t_est = t_gt + rng.normal(scale=0.05, size=(n, 3))
    as_tensor = lambda x: torch.tensor(x, dtype=dtype)  # noqa: E731
    return as_tensor(R_est), as_tensor(t_est), as_tensor(R_gt), as_tensor(t_gt)


def oracle(R_est, t_est, R_gt, t_gt, success):
    rot = np.degrees(
        Rotation.from_matrix(R_est.numpy() @ np.swapaxes(R_gt.numpy(), 1, 2)).magnitude()
    )
    trans = 100.0 * np.linalg.norm(t_est.numpy() - t_gt.numpy(), axis=1)
    ok = success.numpy()
    return {
        "rotation_error_mean": rot[ok].mean(),
        "rotation_error_median": np.median(rot[ok]),
        "translation_error_mean": trans[ok].mean(),
        "translation_error_median": np.median(trans[ok]),
        "acc_5deg5cm": np.mean(ok & (rot < 5) & (trans < 5)),
        "acc_10deg10cm": np.mean(ok & (rot < 10) & (trans < 10)),
        "failure_rate": np.mean(~ok),
    }


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_matches_numpy_oracle_with_failures(dtype):
    R_est, t_est, R_gt, t_gt = batch(64, 0, dtype)
    success = torch.ones(64, dtype=torch.bool)
    success[[3, 10, 11]] = False
    R_est[20, 0, 0] = float("nan")  # a failure that claims success
    metric = PoseAccuracy()
    metric.update(R_est[:40], t_est[:40], R_gt[:40], t_gt[:40], success[:40])
    metric.update(R_est[40:], t_est[40:], R_gt[40:], t_gt[40:], success[40:])
    result = metric.compute()
    expected_success = success.clone()
    expected_success[20] = False
    R_clean = R_est.clone()
    R_clean[20] = R_gt[20]
    expected = oracle(R_clean, t_est, R_gt, t_gt, expected_success)
    tol = 1e-3 if dtype == torch.float32 else 1e-9
    for key, value in expected.items():
        assert float(result[key]) == pytest.approx(value, abs=tol), key
    assert int(result["count"]) == 64
    assert 0.0 < float(result["acc_5deg5cm"]) < float(result["acc_10deg10cm"]) < 1.0


def test_halves_merged_equal_one_pass():
    R_est, t_est, R_gt, t_gt = batch(50, 1)
    success = torch.rand(50, generator=torch.Generator().manual_seed(0)) > 0.2
    whole = PoseAccuracy()
    whole.update(R_est, t_est, R_gt, t_gt, success)
    first, second = PoseAccuracy(), PoseAccuracy()
    first.update(R_est[:23], t_est[:23], R_gt[:23], t_gt[:23], success[:23])
    second.update(R_est[23:], t_est[23:], R_gt[23:], t_gt[23:], success[23:])
    first.merge_state(second)
    expected, merged = whole.compute(), first.compute()
    assert expected.keys() == merged.keys()
    for key in expected:
        torch.testing.assert_close(merged[key], expected[key], check_dtype=False)
    # The same reductions run when torchmetrics synchronises processes.
    for name in ("rotation_errors", "translation_errors"):
        assert first._reductions[name] is dim_zero_cat
    for name in ("within_counts", "total", "failures"):
        assert first._reductions[name] is dim_zero_sum
    first.reset()
    assert int(first.total) == 0 and len(first.rotation_errors) == 0


def test_symmetry_axes_and_precomputed_errors():
    R_gt = torch.tensor(Rotation.random(3, random_state=2).as_matrix())
    turn = torch.tensor(Rotation.from_euler("y", 70, degrees=True).as_matrix())
    R_est = R_gt @ turn
    t = torch.zeros(3, 3, dtype=torch.float64)
    axis, rotations = stack_symmetries(
        [Symmetry.about_axis((0, 1, 0)), Symmetry.none(), Symmetry.about_axis((0, 1, 0))],
        dtype=torch.float64,
    )
    metric = PoseAccuracy(thresholds=[(5, 5)])
    metric.update(R_est, t, R_gt, t, axis=axis, rotations=rotations)
    result = metric.compute()
    assert float(result["acc_5deg5cm"]) == pytest.approx(2 / 3)
    assert float(result["rotation_error_median"]) == pytest.approx(0.0, abs=1e-6)
    assert float(result["rotation_error_mean"]) == pytest.approx(70 / 3, rel=1e-6)

    precomputed = PoseAccuracy(thresholds=[(5, 5)])
    errors = torch.tensor([0.0, math.radians(4.0), math.radians(6.0)], dtype=torch.float64)
    precomputed.update(R_est, t, R_gt, t, rotation_errors=errors)
    assert float(precomputed.compute()["acc_5deg5cm"]) == pytest.approx(2 / 3)


def test_nothing_successful_gives_nan_errors_and_zero_accuracy():
    R_est, t_est, R_gt, t_gt = batch(4, 3)
    metric = PoseAccuracy()
    metric.update(R_est, t_est, R_gt, t_gt, torch.zeros(4, dtype=torch.bool))
    result = metric.compute()
    assert math.isnan(float(result["rotation_error_mean"]))
    assert float(result["acc_10deg10cm"]) == 0.0 and float(result["failure_rate"]) == 1.0


def test_bad_input_raises():
    R_est, t_est, R_gt, t_gt = batch(4, 4)
    metric = PoseAccuracy()
    with pytest.raises(ValueError, match="success"):
        metric.update(R_est, t_est, R_gt, t_gt, torch.ones(3, dtype=torch.bool))
    with pytest.raises(ValueError, match="rotation_errors"):
        metric.update(R_est, t_est, R_gt, t_gt, rotation_errors=torch.zeros(2))
    with pytest.raises(ValueError, match="R_est"):
        metric.update(R_est[0], t_est, R_gt, t_gt)
    with pytest.raises(ValueError, match="thresholds"):
        PoseAccuracy(thresholds=[(0.0, 5.0)])
