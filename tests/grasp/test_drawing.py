import cv2
import numpy as np
import pytest
import torch

from posenet.grasp.drawing import draw_grasps, gripper_wireframes
from posenet.grasp.grasps import Grasps, grasp_frames
from posenet.grasp.gripper import ParallelJawGripper

K = np.array([[577.5, 0.0, 319.5], [0.0, 577.5, 239.5], [0.0, 0.0, 1.0]])


def _grasps(centers, closing=(1.0, 0.0, 0.0)) -> Grasps:
    centers = np.asarray(centers, dtype=np.float64)
    count = len(centers)
    # Approach along the optical axis, away from the camera.
    poses = grasp_frames(centers, [[0.0, 0.0, 1.0]] * count, [closing] * count)
    return Grasps(
        poses=poses,
        widths=np.full(count, 0.06),
        depths=np.full(count, 0.02),
        gripper=ParallelJawGripper(),
    )


def _projected_corners(grasps: Grasps) -> np.ndarray:
    gripper = grasps.gripper
    lower, upper = gripper.box_bounds(
        torch.as_tensor(grasps.widths), torch.as_tensor(grasps.depths)
    )
    corners = []
    for g in range(len(grasps)):
        for lo, hi in zip(lower[g].numpy(), upper[g].numpy()):
            for k in range(8):
                local = np.where([(k >> a) & 1 for a in range(3)], hi, lo)
                corners.append(grasps.poses[g, :3, :3] @ local + grasps.poses[g, :3, 3])
    pixels, _ = cv2.projectPoints(np.array(corners), np.zeros(3), np.zeros(3), K, None)
    return pixels.reshape(len(grasps), -1, 2)


def test_outline_is_drawn_where_opencv_projects_the_gripper():
    image = np.zeros((480, 640, 3), np.uint8)
    grasps = _grasps([[0.02, -0.01, 0.5]])
    drawn = draw_grasps(image, grasps, K, thickness=1)
    assert not image.any(), "the input image must not be modified"
    corners = _projected_corners(grasps)[0]
    ys, xs = np.nonzero(drawn[..., 1])
    assert len(xs) > 100
    # Every projected corner is a drawn end point, and the drawing spans exactly the corners.
    for u, v in corners:
        near = (np.abs(xs - u) <= 1.5) & (np.abs(ys - v) <= 1.5)
        assert near.any()
    np.testing.assert_allclose(
        [xs.min(), xs.max()], [corners[:, 0].min(), corners[:, 0].max()], atol=1.5
    )
    np.testing.assert_allclose(
        [ys.min(), ys.max()], [corners[:, 1].min(), corners[:, 1].max()], atol=1.5
    )


def test_colours_per_grasp_and_grasps_behind_the_camera_are_skipped():
    image = np.zeros((480, 640, 3), np.uint8)
    # The 20 cm palm spans x +- 0.1 m about each centre, 1 m in front of the camera.
    grasps = _grasps([[-0.15, 0.0, 1.0], [0.15, 0.0, 1.0], [0.0, 0.0, -0.5]])
    drawn = draw_grasps(image, grasps, K, colors=[[255, 0, 0], [0, 0, 255], [0, 255, 0]])
    left, right = drawn[:, :320], drawn[:, 320:]
    assert left[..., 0].any() and not left[..., 2].any()
    assert right[..., 2].any() and not right[..., 0].any()
    assert not drawn[..., 1].any()
    unchanged = draw_grasps(image, grasps[np.array([False, False, True])], K)
    assert not unchanged.any()


def test_wireframes_have_twelve_edges_per_box_of_unit_axis_steps():
    grasps = _grasps([[0.0, 0.0, 0.5]])
    segments = gripper_wireframes(grasps)
    assert segments.shape == (1, 36, 2, 3)
    local = (segments - grasps.poses[0, :3, 3]) @ grasps.poses[0, :3, :3]
    steps = np.abs(local[:, :, 1] - local[:, :, 0])
    assert np.all(np.count_nonzero(steps > 1e-12, axis=-1) == 1)


def test_bad_inputs():
    grasps = _grasps([[0.0, 0.0, 0.5]])
    with pytest.raises(ValueError, match="image: expected an"):
        draw_grasps(np.zeros((480, 640, 3), np.float32), grasps, K)
    with pytest.raises(ValueError, match="K: expected"):
        draw_grasps(np.zeros((480, 640, 3), np.uint8), grasps, np.eye(4))
    with pytest.raises(ValueError, match="colors"):
        draw_grasps(np.zeros((480, 640, 3), np.uint8), grasps, K, colors=[[0, 0, 0], [1, 1, 1]])
