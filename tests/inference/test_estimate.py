import math

import numpy as np
import pytest

from posenet.inference.estimate import PoseEstimate, StageTimings


def test_a_failed_estimate_carries_no_pose_never_an_identity():
    estimate = PoseEstimate(
        R=np.eye(3),
        t=np.zeros(3),
        scale=1.0,
        size=np.ones(3),
        success=False,
        failure_reason="no inliers",
        score=0.7,
    )
    assert (
        np.isnan(estimate.R).all() and np.isnan(estimate.t).all() and np.isnan(estimate.size).all()
    )
    assert math.isnan(estimate.scale) and not estimate.refined
    assert np.isnan(estimate.transform[:3]).all()
    # The score stays: a failed detection is ranked by it as a false positive (NOCS mAP).
    assert estimate.score == 0.7 and PoseEstimate.failure("no inliers").score == 0.0


def test_a_successful_estimate_keeps_its_similarity_transform():
    R = np.array([[0.0, -1.0, 0.0], [1.0, 0.0, 0.0], [0.0, 0.0, 1.0]])
    estimate = PoseEstimate(
        R=R, t=[0.1, 0.2, 0.9], scale=0.25, size=[0.1, 0.2, 0.1], success=True, score=0.9
    )
    point = np.array([0.2, -0.4, 0.1, 1.0])
    expected = 0.25 * R @ point[:3] + np.array([0.1, 0.2, 0.9])
    np.testing.assert_allclose((estimate.transform @ point)[:3], expected)


@pytest.mark.parametrize(
    "kwargs, message",
    [
        (
            {
                "success": True,
                "R": np.full((3, 3), np.nan),
                "scale": 1.0,
                "size": np.ones(3),
                "t": np.zeros(3),
            },
            "finite",
        ),
        (
            {"success": True, "R": np.eye(3), "scale": 0.0, "size": np.ones(3), "t": np.zeros(3)},
            "positive",
        ),
        ({"success": False}, "must say why"),
        (
            {
                "success": True,
                "failure_reason": "x",
                "R": np.eye(3),
                "scale": 1.0,
                "size": np.ones(3),
                "t": np.zeros(3),
            },
            "has none",
        ),
        ({"success": False, "failure_reason": "x", "R": np.eye(4)}, r"R: expected shape \(3, 3\)"),
    ],
)
def test_inconsistent_estimates_are_refused(kwargs, message):
    with pytest.raises(ValueError, match=message):
        PoseEstimate(**kwargs)


def test_stage_timings_sum_and_refuse_negative_times():
    timings = StageTimings(network=0.01, fitting=0.002, refinement=0.003)
    assert timings.total == pytest.approx(0.015)
    assert timings.to_dict()["total"] == pytest.approx(0.015)
    with pytest.raises(ValueError, match="fitting"):
        StageTimings(fitting=-1.0)
