import cv2
import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation
from torchvision.ops import roi_align

from posenet.geometry.camera import (
    DEFAULT_IMAGE_SIZE,
    DEFAULT_K,
    backproject_depth,
    crop_intrinsics,
    crop_transform,
    depth_to_point_map,
    project_points,
)

SKEWED_K = np.array([[600.0, 2.5, 300.2], [0.0, 590.0, 250.7], [0.0, 0.0, 1.0]])
OTHER_K = np.array([[600.0, 0.0, 300.2], [0.0, 590.0, 250.7], [0.0, 0.0, 1.0]])


def _depth(seed, height=48, width=64):
    rng = np.random.default_rng(seed)
    depth = rng.uniform(0.4, 2.0, size=(height, width))
    depth[rng.random((height, width)) < 0.2] = 0.0
    depth[rng.random((height, width)) < 0.05] = np.nan
    return depth


def _coordinate_image(height, width):
    """A 2-channel float image whose value at each pixel is its own (u, v)."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    return np.stack([u, v], axis=-1)


def test_default_camera_is_nocs_camera():
    np.testing.assert_array_equal(
        DEFAULT_K, [[577.5, 0.0, 319.5], [0.0, 577.5, 239.5], [0.0, 0.0, 1.0]]
    )
    assert DEFAULT_K.dtype == np.float64
    assert DEFAULT_IMAGE_SIZE == (480, 640)
    # The principal point is the image centre in OpenCV pixel coordinates.
    assert (
        DEFAULT_K[0, 2] == (DEFAULT_IMAGE_SIZE[1] - 1) / 2
        and DEFAULT_K[1, 2] == (DEFAULT_IMAGE_SIZE[0] - 1) / 2
    )


@pytest.mark.parametrize("K", [DEFAULT_K, OTHER_K])
def test_project_points_equals_cv2(K):
    rng = np.random.default_rng(0)
    obj = rng.uniform(-0.2, 0.2, size=(500, 3))
    rotvec = np.array([0.3, -0.2, 0.9])
    tvec = np.array([0.05, -0.1, 0.8])
    expected, _ = cv2.projectPoints(obj, rotvec, tvec, K, None)
    camera = obj @ Rotation.from_rotvec(rotvec).as_matrix().T + tvec
    np.testing.assert_allclose(project_points(camera, K), expected[:, 0, :], atol=1e-9)
    torch.testing.assert_close(
        project_points(torch.as_tensor(camera, dtype=torch.float32), K),
        torch.as_tensor(expected[:, 0, :], dtype=torch.float32),
        atol=1e-3,
        rtol=0,
    )


def test_skew_enters_u_only():
    # cv2.projectPoints ignores K[0, 1]; the pinhole model with skew is u = (fx x + s y) / z + cx.
    x, y, z = 0.12, -0.07, 0.9
    ((u, v),) = project_points(np.array([[x, y, z]]), SKEWED_K)
    assert u == pytest.approx((600.0 * x + 2.5 * y) / z + 300.2, abs=1e-12)
    assert v == pytest.approx(590.0 * y / z + 250.7, abs=1e-12)


def test_convention_pixel_centre_and_axes():
    # The optical axis hits (cx, cy); +x goes right (+u) and +y goes down (+v).
    points = np.array([[0.0, 0.0, 1.0], [0.1, 0.0, 1.0], [0.0, 0.1, 1.0]])
    pixels = project_points(points, DEFAULT_K)
    np.testing.assert_allclose(
        pixels, [[319.5, 239.5], [319.5 + 57.75, 239.5], [319.5, 239.5 + 57.75]]
    )
    # Back-projection puts the pixel in column i, row j at (u, v) = (i, j).
    depth = np.zeros((480, 640))
    depth[239, 319] = 1.0
    (point,) = backproject_depth(depth, DEFAULT_K)
    np.testing.assert_allclose(point, [-0.5 / 577.5, -0.5 / 577.5, 1.0])


def test_points_behind_the_camera_project_to_nan():
    points = torch.tensor([[0.0, 0.0, 1.0], [0.1, 0.2, 0.0], [0.1, 0.2, -1.0]], dtype=torch.float64)
    pixels = project_points(points, DEFAULT_K)
    assert bool(torch.isfinite(pixels[0]).all()) and bool(torch.isnan(pixels[1:]).all())


@pytest.mark.parametrize("K", [DEFAULT_K, SKEWED_K])
def test_backproject_then_project_returns_the_pixels(K):
    depth = _depth(1)
    points = backproject_depth(depth, K)
    rows, cols = np.nonzero(np.isfinite(depth) & (depth > 0))
    np.testing.assert_allclose(points[:, 2], depth[rows, cols])
    np.testing.assert_allclose(
        project_points(points, K), np.stack([cols, rows], axis=-1), atol=1e-9
    )


def test_backproject_equals_open3d():
    o3d = pytest.importorskip("open3d")
    depth = np.nan_to_num(_depth(2), nan=0.0).astype(np.float32)
    height, width = depth.shape
    fx, fy, cx, cy = 57.75, 58.5, 31.2, 23.9
    K = np.array([[fx, 0.0, cx], [0.0, fy, cy], [0.0, 0.0, 1.0]])
    intrinsic = o3d.camera.PinholeCameraIntrinsic(width, height, fx, fy, cx, cy)
    cloud = o3d.geometry.PointCloud.create_from_depth_image(
        o3d.geometry.Image(depth), intrinsic, depth_scale=1.0, depth_trunc=100.0
    )
    expected = np.asarray(cloud.points)
    points = backproject_depth(depth, K)
    assert points.dtype == np.float32 and points.shape == expected.shape
    # Both enumerate valid pixels row by row.
    np.testing.assert_allclose(points, expected, atol=1e-5)


def test_backproject_mask_and_pairing_order():
    depth = _depth(3)
    mask = np.zeros(depth.shape, dtype=bool)
    mask[10:30, 5:40] = True
    nocs = np.random.default_rng(4).random(depth.shape + (3,))
    points = backproject_depth(depth, DEFAULT_K, mask=mask)
    valid = mask & np.isfinite(depth) & (depth > 0)
    assert points.shape == (valid.sum(), 3)
    # Row-major order: pairs with nocs[valid].
    np.testing.assert_allclose(points, backproject_depth(np.where(valid, depth, 0.0), DEFAULT_K))
    rows, cols = np.nonzero(valid)
    assert nocs[valid].shape == points.shape
    np.testing.assert_allclose(
        project_points(points, DEFAULT_K), np.stack([cols, rows], -1), atol=1e-9
    )


def test_array_types_follow_the_input():
    depth = _depth(5).astype(np.float32)
    assert isinstance(backproject_depth(depth, DEFAULT_K), np.ndarray)
    result = backproject_depth(torch.from_numpy(depth), DEFAULT_K)
    assert isinstance(result, torch.Tensor) and result.dtype == torch.float32
    np.testing.assert_allclose(result.numpy(), backproject_depth(depth, DEFAULT_K))
    dense = depth_to_point_map(torch.from_numpy(depth).double(), torch.tensor(DEFAULT_K))
    assert isinstance(dense, torch.Tensor) and dense.dtype == torch.float64
    box = torch.tensor([10.0, 20.0, 110.0, 70.0])
    assert isinstance(crop_intrinsics(torch.tensor(DEFAULT_K), box.numpy(), (64, 64)), torch.Tensor)
    assert isinstance(crop_intrinsics(DEFAULT_K, box, (64, 64)), np.ndarray)
    assert isinstance(crop_transform(box, (64, 64)), torch.Tensor)


def test_dense_point_map_is_batched_and_agrees_with_backprojection():
    depths = np.stack([_depth(6), _depth(7)])
    Ks = np.stack([DEFAULT_K, SKEWED_K])
    dense = depth_to_point_map(depths, Ks)
    assert dense.shape == (2, 48, 64, 3)
    for b in range(2):
        valid = np.isfinite(depths[b]) & (depths[b] > 0)
        np.testing.assert_allclose(dense[b][valid], backproject_depth(depths[b], Ks[b]))
        assert np.all(dense[b][depths[b] == 0] == 0.0) and np.all(
            np.isnan(dense[b][np.isnan(depths[b])])
        )
    # One K for a batch of depth maps broadcasts.
    np.testing.assert_allclose(
        depth_to_point_map(depths, DEFAULT_K)[1], depth_to_point_map(depths[1], DEFAULT_K)
    )


def test_project_points_is_batched_over_cameras():
    points = np.random.default_rng(8).uniform(-0.1, 0.1, size=(2, 3, 10, 3)) + [0.0, 0.0, 1.0]
    Ks = np.stack([DEFAULT_K, SKEWED_K])[:, None]  # (2, 1, 3, 3)
    pixels = project_points(points, Ks)
    assert pixels.shape == (2, 3, 10, 2)
    np.testing.assert_allclose(pixels[1, 2], project_points(points[1, 2], SKEWED_K))


def _sample_bilinear(image, pixels):
    """Bilinear interpolation of an (H, W, C) image at (u, v) pixel-centre coordinates."""
    u, v = pixels[:, 0], pixels[:, 1]
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    a, b = (u - u0)[:, None], (v - v0)[:, None]
    return (
        (1 - a) * (1 - b) * image[v0, u0]
        + a * (1 - b) * image[v0, u0 + 1]
        + (1 - a) * b * image[v0 + 1, u0]
        + a * b * image[v0 + 1, u0 + 1]
    )


@pytest.mark.parametrize(
    ("slice_", "size"),
    [
        ((40, 200, 100, 260), (128, 96)),
        ((0, 0, 480, 640), (240, 320)),
        ((33, 71, 97, 131), (64, 64)),
    ],
)
def test_crop_of_an_integer_slice_matches_cv2_resize(slice_, size):
    r0, c0, r1, c1 = slice_
    height, width = size
    source = _coordinate_image(480, 640)
    resized = cv2.resize(source[r0:r1, c0:c1], (width, height), interpolation=cv2.INTER_LINEAR)
    box = np.array([c0 - 0.5, r0 - 0.5, c1 - 0.5, r1 - 0.5])
    K_crop = crop_intrinsics(DEFAULT_K, box, size)
    # Each output pixel holds the source position it was sampled from, which must be where the
    # crop's intrinsics put it; borders are left out (cv2 clamps there, breaking linearity).
    v, u = np.mgrid[2 : height - 2, 2 : width - 2]
    output = np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    source_position = (DEFAULT_K @ np.linalg.inv(K_crop) @ output)[:2].T
    np.testing.assert_allclose(resized[2:-2, 2:-2].reshape(-1, 2), source_position, atol=2e-3)
    # The same as projections: a 3D point lands in the resized crop where the crop's K says.
    rng = np.random.default_rng(9)
    depth = np.zeros((480, 640))
    rows, cols = rng.integers(r0, r1, 100), rng.integers(c0, c1, 100)
    depth[rows, cols] = rng.uniform(0.5, 2.0, 100)
    points = backproject_depth(depth, DEFAULT_K) + rng.uniform(
        -1e-3, 1e-3, (np.count_nonzero(depth), 3)
    )
    in_crop = project_points(points, K_crop)
    keep = np.all((in_crop > 2) & (in_crop < np.array([width, height]) - 3), axis=1)
    assert keep.sum() > 50
    np.testing.assert_allclose(
        _sample_bilinear(resized, in_crop[keep]), project_points(points, DEFAULT_K)[keep], atol=2e-3
    )


@pytest.mark.parametrize("box", [(101.3, 57.8, 233.9, 161.1), (300.25, 200.75, 310.5, 215.0)])
def test_crop_of_a_fractional_box_matches_roi_align_and_warp_affine(box):
    height, width = 48, 64
    source = _coordinate_image(480, 640)
    image = torch.from_numpy(source).permute(2, 0, 1)[None].double()
    # roi_align(aligned=True) puts pixel centres at i + 0.5: shift the box by +0.5.
    rois = torch.tensor([[0.0, *(c + 0.5 for c in box)]], dtype=torch.float64)
    aligned = (
        roi_align(image, rois, (height, width), sampling_ratio=1, aligned=True)[0]
        .permute(1, 2, 0)
        .numpy()
    )
    K_crop = crop_intrinsics(SKEWED_K, np.array(box), (height, width))
    v, u = np.mgrid[0:height, 0:width]
    output = np.stack([u.ravel(), v.ravel(), np.ones(u.size)])
    source_position = (SKEWED_K @ np.linalg.inv(K_crop) @ output)[:2].T
    np.testing.assert_allclose(aligned.reshape(-1, 2), source_position, atol=1e-9)
    M = crop_transform(np.array(box), (height, width))
    warped = cv2.warpAffine(source, M[:2], (width, height), flags=cv2.INTER_LINEAR)
    # warpAffine quantises interpolation weights to 1/32 pixel.
    np.testing.assert_allclose(warped[1:-1, 1:-1], aligned[1:-1, 1:-1], atol=1 / 32)


def test_crop_of_the_full_image_is_identity_and_half_size_halves():
    full = np.array([-0.5, -0.5, 639.5, 479.5])
    np.testing.assert_allclose(crop_intrinsics(DEFAULT_K, full, (480, 640)), DEFAULT_K)
    half = crop_intrinsics(DEFAULT_K, full, (240, 320))
    # cv2.resize's half-pixel rule: c' = (c + 0.5) / 2 - 0.5.
    np.testing.assert_allclose(half, [[288.75, 0, 159.5], [0, 288.75, 119.5], [0, 0, 1]])


def test_crop_is_batched():
    boxes = torch.tensor([[10.0, 20.0, 110.0, 70.0], [0.0, 0.0, 64.0, 64.0]], dtype=torch.float64)
    Ks = torch.from_numpy(np.stack([DEFAULT_K, SKEWED_K]))
    K_crop = crop_intrinsics(Ks, boxes, (32, 32))
    assert K_crop.shape == (2, 3, 3)
    torch.testing.assert_close(
        K_crop[1], torch.from_numpy(crop_intrinsics(SKEWED_K, boxes[1].numpy(), (32, 32)))
    )


@pytest.mark.parametrize(
    ("call", "message"),
    [
        (
            lambda: backproject_depth(np.ones((4, 4, 1)), DEFAULT_K),
            r"depth: expected shape \(H, W\)",
        ),
        (
            lambda: backproject_depth(np.ones((4, 4), dtype=np.uint16), DEFAULT_K),
            "depth: expected a floating-point array of metres",
        ),
        (
            lambda: backproject_depth(-np.ones((4, 4)), DEFAULT_K),
            "depth: expected z in metres >= 0",
        ),
        (
            lambda: backproject_depth(np.ones((4, 4)), DEFAULT_K, np.ones((4, 5), bool)),
            "mask: expected a bool array of shape",
        ),
        (
            lambda: backproject_depth(np.ones((4, 4)), np.stack([DEFAULT_K] * 2)),
            r"K: expected shape \(3, 3\)",
        ),
        (
            lambda: backproject_depth([[1.0]], DEFAULT_K),
            "depth: expected a numpy array or torch tensor",
        ),
        (
            lambda: depth_to_point_map(np.ones((3, 4, 4)), np.stack([DEFAULT_K] * 2)),
            "K: expected leading dims",
        ),
        (
            lambda: project_points(np.ones((4, 2)), DEFAULT_K),
            r"points: expected shape \(\.\.\., N, 3\)",
        ),
        (lambda: project_points(np.ones((4, 3)), np.eye(4)), r"K: expected shape \(\.\.\., 3, 3\)"),
        (
            lambda: project_points(np.ones((4, 3)), np.diag([577.5, -577.5, 1.0])),
            "K: expected positive focal",
        ),
        (lambda: project_points(np.ones((4, 3)), np.full((3, 3), np.nan)), "K: expected finite"),
        (lambda: project_points(np.ones((4, 3)), DEFAULT_K * 2), "K: expected an upper-triangular"),
        (
            lambda: crop_intrinsics(DEFAULT_K, np.array([5.0, 5.0, 5.0, 9.0]), (8, 8)),
            "box: expected x1 > x0",
        ),
        (
            lambda: crop_intrinsics(DEFAULT_K, np.array([5.0, 5.0, 9.0]), (8, 8)),
            r"box: expected shape \(\.\.\., 4\)",
        ),
        (
            lambda: crop_intrinsics(DEFAULT_K, np.array([0.0, 0.0, np.inf, 9.0]), (8, 8)),
            "box: expected finite",
        ),
        (lambda: crop_intrinsics(DEFAULT_K, np.array([0.0, 0.0, 9.0, 9.0]), (8, 0)), "output_size"),
        (
            lambda: crop_intrinsics(DEFAULT_K, np.array([0.0, 0.0, 9.0, 9.0]), (8.0, 8)),
            "output_size",
        ),
    ],
)
def test_bad_inputs_raise(call, message):
    with pytest.raises(ValueError, match=message):
        call()
