"""Oriented box corners and exact 3D IoU against analytic values and independent oracles."""

from __future__ import annotations

import itertools
import math

import numpy as np
import pytest
import torch
from scipy.optimize import linprog
from scipy.spatial import ConvexHull, HalfspaceIntersection
from scipy.spatial.transform import Rotation

from posenet.geometry.boxes import box3d_iou, box_corners

CUBE = np.array([0.1, 0.1, 0.1])


def _pose(rotvec=(0.0, 0.0, 0.0), translation=(0.0, 0.0, 0.0)) -> np.ndarray:
    pose = np.eye(4)
    pose[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    pose[:3, 3] = translation
    return pose


def _random_pairs(count: int, seed: int) -> tuple[np.ndarray, ...]:
    """Overlapping random oriented boxes: centres within a few centimetres, sizes 3-15 cm."""
    rng = np.random.default_rng(seed)
    rotations = Rotation.random(2 * count, random_state=seed).as_matrix()
    poses = np.tile(np.eye(4), (2 * count, 1, 1))
    poses[:, :3, :3] = rotations
    poses[:, :3, 3] = rng.uniform(-0.03, 0.03, size=(2 * count, 3))
    sizes = rng.uniform(0.03, 0.15, size=(2 * count, 3))
    return poses[:count], sizes[:count], poses[count:], sizes[count:]


def _halfspaces(pose: np.ndarray, size: np.ndarray) -> np.ndarray:
    """Rows [n, -d] with n.x - d <= 0 inside the box (scipy's halfspace format)."""
    rows = []
    for axis, side in itertools.product(range(3), (-1.0, 1.0)):
        normal = side * pose[:3, axis]
        rows.append([*normal, -(normal @ pose[:3, 3] + size[axis] / 2)])
    return np.array(rows)


def _halfspace_iou(pose_a, size_a, pose_b, size_b) -> float:
    """Oracle: Qhull's halfspace intersection around the Chebyshev centre found by linprog."""
    halfspaces = np.vstack([_halfspaces(pose_a, size_a), _halfspaces(pose_b, size_b)])
    normals, offsets = halfspaces[:, :3], halfspaces[:, 3]
    norms = np.linalg.norm(normals, axis=1, keepdims=True)
    # Maximise the radius r of a ball around x inside every halfspace: n.x + r |n| <= -d.
    program = linprog(
        c=[0, 0, 0, -1], A_ub=np.hstack([normals, norms]), b_ub=-offsets, bounds=[(None, None)] * 4
    )
    centre, radius = program.x[:3], program.x[3]
    if radius <= 1e-9:
        return 0.0
    vertices = HalfspaceIntersection(halfspaces, centre).intersections
    intersection = ConvexHull(vertices).volume
    return intersection / (np.prod(size_a) + np.prod(size_b) - intersection)


def test_corner_order_convention():
    corners = box_corners(np.array([2.0, 4.0, 6.0]))
    expected = np.array(list(itertools.product((-1.0, 1.0), repeat=3))) * [1.0, 2.0, 3.0]
    np.testing.assert_array_equal(corners, expected)
    # Corners k and k ^ 4 differ along x only, k ^ 2 along y, k ^ 1 along z.
    for k in range(8):
        for bit, axis in ((4, 0), (2, 1), (1, 2)):
            difference = corners[k ^ bit] - corners[k]
            assert np.count_nonzero(difference) == 1 and difference[axis] != 0


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_corners_with_pose_torch_and_numpy_agree(dtype):
    rng = np.random.default_rng(0)
    poses = np.tile(np.eye(4), (2, 3, 1, 1))
    poses[..., :3, :3] = Rotation.random(6, random_state=1).as_matrix().reshape(2, 3, 3, 3)
    poses[..., :3, 3] = rng.normal(size=(2, 3, 3))
    sizes = rng.uniform(0.1, 1.0, size=(2, 3, 3))
    numpy_corners = box_corners(sizes, poses)
    torch_corners = box_corners(
        torch.from_numpy(sizes).to(dtype), torch.from_numpy(poses).to(dtype)
    )
    assert numpy_corners.shape == (2, 3, 8, 3) and torch_corners.dtype == dtype
    np.testing.assert_allclose(torch_corners.double().numpy(), numpy_corners, atol=1e-6)
    # Each corner is the pose applied to the local corner.
    local = box_corners(sizes[1, 2])
    np.testing.assert_allclose(
        numpy_corners[1, 2], local @ poses[1, 2, :3, :3].T + poses[1, 2, :3, 3]
    )


def test_corners_gradcheck():
    size = torch.tensor([0.3, 0.2, 0.1], dtype=torch.float64, requires_grad=True)
    pose = torch.from_numpy(_pose((0.1, 0.2, 0.3), (1.0, 2.0, 3.0))).requires_grad_(True)
    assert torch.autograd.gradcheck(box_corners, (size, pose))


@pytest.mark.parametrize("kind", ["numpy", "float32", "float64"])
def test_identical_boxes(kind):
    pose = _pose((0.3, -0.5, 0.2), (0.1, 0.2, 0.7))
    size = np.array([0.05, 0.1, 0.2])
    if kind != "numpy":
        dtype = getattr(torch, kind)
        pose, size = torch.from_numpy(pose).to(dtype), torch.from_numpy(size).to(dtype)
    iou = box3d_iou(pose, size, pose, size)
    assert type(iou) is (np.ndarray if kind == "numpy" else torch.Tensor)
    if kind != "numpy":
        assert iou.dtype == getattr(torch, kind)
    assert float(iou) == pytest.approx(1.0, abs=1e-12 if kind != "float32" else 1e-7)


def test_cube_shifted_half_its_side_along_x():
    # Intersection 0.5 of a cube, union 1.5: IoU 1/3.
    assert float(box3d_iou(_pose(), CUBE, _pose(translation=(0.05, 0.0, 0.0)), CUBE)) == (
        pytest.approx(1.0 / 3.0, abs=1e-12)
    )


def test_cube_rotated_45_degrees_about_y():
    # The intersection is a prism on a regular octagon: the square of side a minus four corner
    # triangles with legs a (2 - sqrt 2) / 2, area 2 (sqrt 2 - 1) a^2. IoU =
    # 2 (sqrt 2 - 1) / (2 - 2 (sqrt 2 - 1)) = (sqrt 2 - 1) / (2 - sqrt 2) = sqrt(2) / 2.
    a = 0.1
    intersection = 2.0 * (math.sqrt(2.0) - 1.0) * a**3
    expected = intersection / (2.0 * a**3 - intersection)
    assert expected == pytest.approx(math.sqrt(2.0) / 2.0, abs=1e-15)
    rotated = _pose((0.0, math.pi / 4.0, 0.0))
    assert float(box3d_iou(_pose(), CUBE, rotated, CUBE)) == pytest.approx(expected, abs=1e-12)


@pytest.mark.parametrize(
    ("pose_b", "size_b"),
    [
        (_pose(translation=(0.2, 0.0, 0.0)), CUBE),  # apart
        (_pose(translation=(0.1, 0.0, 0.0)), CUBE),  # sharing a face
        (_pose(translation=(0.1, 0.1, 0.0)), CUBE),  # sharing an edge
        (_pose(translation=(0.1, 0.1, 0.1)), CUBE),  # sharing a corner
        # A cube on its edge touching the other's face along a line.
        (_pose((0.0, 0.0, math.pi / 4), (0.05 + 0.05 * math.sqrt(2.0), 0.0, 0.0)), CUBE),
    ],
)
def test_disjoint_and_touching_boxes(pose_b, size_b):
    assert float(box3d_iou(_pose(), CUBE, pose_b, size_b)) == 0.0


def test_containment_is_the_volume_ratio():
    inner = np.array([0.02, 0.03, 0.04])
    pose = _pose((0.4, 0.1, -0.3), (0.01, -0.01, 0.0))
    expected = np.prod(inner) / np.prod(CUBE)
    assert float(box3d_iou(_pose(), CUBE, pose, inner)) == pytest.approx(expected, abs=1e-12)
    assert float(box3d_iou(pose, inner, _pose(), CUBE)) == pytest.approx(expected, abs=1e-12)


def test_axis_aligned_boxes_against_per_axis_overlaps():
    rng = np.random.default_rng(1)
    centres = rng.uniform(-0.05, 0.05, size=(2, 200, 3))
    sizes = rng.uniform(0.02, 0.12, size=(2, 200, 3))
    poses = np.tile(np.eye(4), (2, 200, 1, 1))
    poses[..., :3, 3] = centres
    low, high = centres - sizes / 2, centres + sizes / 2
    overlap = np.clip(np.minimum(high[0], high[1]) - np.maximum(low[0], low[1]), 0.0, None)
    intersection = overlap.prod(-1)
    expected = intersection / (sizes[0].prod(-1) + sizes[1].prod(-1) - intersection)
    iou = box3d_iou(poses[0], sizes[0], poses[1], sizes[1])
    assert iou.shape == (200,)
    np.testing.assert_allclose(iou, expected, atol=1e-12)
    assert np.count_nonzero(expected == 0.0) > 10 and np.count_nonzero(expected > 0.2) > 10


def test_random_oriented_boxes_against_halfspace_intersection():
    pose_a, size_a, pose_b, size_b = _random_pairs(60, seed=2)
    iou = box3d_iou(pose_a, size_a, pose_b, size_b)
    expected = [_halfspace_iou(*pair) for pair in zip(pose_a, size_a, pose_b, size_b)]
    np.testing.assert_allclose(iou, expected, atol=1e-9)
    assert min(expected) < 0.1 and max(expected) > 0.4


def test_random_oriented_boxes_against_monte_carlo():
    samples = 200_000
    rng = np.random.default_rng(3)
    pose_a, size_a, pose_b, size_b = _random_pairs(5, seed=4)
    iou = box3d_iou(pose_a, size_a, pose_b, size_b)
    for i in range(5):
        local = (rng.random((samples, 3)) - 0.5) * size_a[i]
        world = local @ pose_a[i, :3, :3].T + pose_a[i, :3, 3]
        in_b = (world - pose_b[i, :3, 3]) @ pose_b[i, :3, :3]
        share = np.all(np.abs(in_b) <= size_b[i] / 2, axis=-1).mean()
        volume_a, volume_b = np.prod(size_a[i]), np.prod(size_b[i])
        estimate = share * volume_a / (volume_a + volume_b - share * volume_a)
        # Five standard deviations of the share, carried through the IoU (slope <= 1 / share).
        sigma = math.sqrt(share * (1.0 - share) / samples)
        slope = volume_a * (volume_a + volume_b) / (volume_a + volume_b - share * volume_a) ** 2
        assert abs(float(iou[i]) - estimate) < 5.0 * sigma * slope + 1e-12


def test_symmetric_and_invariant_to_a_common_rigid_motion():
    pose_a, size_a, pose_b, size_b = _random_pairs(20, seed=5)
    iou = box3d_iou(pose_a, size_a, pose_b, size_b)
    np.testing.assert_allclose(box3d_iou(pose_b, size_b, pose_a, size_a), iou, atol=1e-12)
    motion = _pose((1.0, -2.0, 0.5), (0.3, 0.4, -1.2))
    moved = box3d_iou(motion @ pose_a, size_a, motion @ pose_b, size_b)
    np.testing.assert_allclose(moved, iou, atol=1e-10)


def test_near_degenerate_cases():
    tiny_rotation = _pose((1e-9, 0.0, 0.0))
    assert float(box3d_iou(_pose(), CUBE, tiny_rotation, CUBE)) == pytest.approx(1.0, abs=1e-7)
    sliver = _pose(translation=(0.1 - 1e-7, 0.0, 0.0))
    assert float(box3d_iou(_pose(), CUBE, sliver, CUBE)) == pytest.approx(1e-7 / 0.2, rel=1e-3)
    thin = np.array([0.1, 0.1, 1e-6])
    assert float(box3d_iou(_pose(), thin, _pose(), thin)) == pytest.approx(1.0, abs=1e-9)
    half = float(box3d_iou(_pose(), thin, _pose(translation=(0.05, 0.0, 0.0)), thin))
    assert half == pytest.approx(1.0 / 3.0, abs=1e-9)
    # Edges crossing exactly: a cube against itself turned 90 degrees is itself.
    quarter = _pose((0.0, 0.0, math.pi / 2))
    assert float(box3d_iou(_pose(), CUBE, quarter, CUBE)) == pytest.approx(1.0, abs=1e-12)


def test_broadcasting_over_leading_dimensions():
    pose_a, size_a, pose_b, size_b = _random_pairs(6, seed=6)
    pairwise = box3d_iou(pose_a[:, None], size_a[:, None], pose_b[None], size_b[None])
    assert pairwise.shape == (6, 6)
    np.testing.assert_allclose(np.diag(pairwise), box3d_iou(pose_a, size_a, pose_b, size_b))
    one_size = box3d_iou(pose_a, CUBE, pose_b, CUBE)
    np.testing.assert_allclose(
        one_size, box3d_iou(pose_a, np.tile(CUBE, (6, 1)), pose_b, np.tile(CUBE, (6, 1)))
    )


@pytest.mark.parametrize(
    ("arguments", "message"),
    [
        ((np.eye(3), CUBE, np.eye(4), CUBE), r"pose_a: expected shape \(\.\.\., 4, 4\)"),
        ((np.eye(4), CUBE[:2], np.eye(4), CUBE), r"size_a: expected shape \(\.\.\., 3\)"),
        ((np.eye(4), CUBE, np.full((4, 4), np.nan), CUBE), "pose_b: contains NaN"),
        ((np.eye(4), CUBE, np.eye(4), [0.1, np.inf, 0.1]), "size_b: contains NaN or infinite"),
        ((2.0 * np.eye(4), CUBE, np.eye(4), CUBE), "pose_a: expected rigid poses"),
        ((np.diag([1.0, 1.0, -1.0, 1.0]), CUBE, np.eye(4), CUBE), "pose_a: expected rigid"),
        ((np.eye(4), CUBE, np.eye(4), [0.1, 0.0, 0.1]), "size_b: expected positive side"),
        ((np.eye(4)[None].repeat(2, 0), CUBE, np.eye(4)[None].repeat(3, 0), CUBE), "broadcast"),
    ],
)
def test_bad_inputs_raise(arguments, message):
    with pytest.raises(ValueError, match=message):
        box3d_iou(*arguments)


def test_box_corners_bad_inputs():
    with pytest.raises(ValueError, match=r"size: expected shape \(\.\.\., 3\)"):
        box_corners(np.ones(2))
    with pytest.raises(ValueError, match=r"pose: expected shape \(\.\.\., 4, 4\)"):
        box_corners(torch.ones(3), torch.eye(3))
