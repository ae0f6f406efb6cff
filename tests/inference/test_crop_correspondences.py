import numpy as np
import pytest

from posenet.data.crops import CropBox, warp_crop
from posenet.geometry.camera import crop_transform
from posenet.inference.crop_correspondences import (
    crop_mask_to_image,
    crop_pixel_centers,
    crop_points,
)


def _corners(center, size):
    return np.array(
        [center[0] - size / 2, center[1] - size / 2, center[0] + size / 2, center[1] + size / 2]
    )


@pytest.mark.parametrize("center, size, grid", [((100.3, 80.7), 57.0, 16), ((10.0, 5.0), 33.3, 7)])
def test_pixel_centres_invert_the_crop_transform(center, size, grid):
    transform = np.asarray(crop_transform(_corners(center, size), (grid, grid)))
    cols, rows = np.meshgrid(np.arange(grid), np.arange(grid))
    output = np.stack([cols, rows, np.ones_like(cols)], axis=-1).astype(np.float64)
    expected = output @ np.linalg.inv(transform).T
    np.testing.assert_allclose(
        crop_pixel_centers(np.array(center), size, grid), expected[..., :2], atol=1e-10
    )


def test_crop_points_are_the_nearest_pixels_as_cv2_samples_them():
    rng = np.random.default_rng(0)
    point_map = rng.uniform(0.1, 1.0, (60, 80, 3)).astype(np.float32)
    point_map[10:20, 30:40, 2] = 0.0  # missing depth
    box = CropBox(center=(35.2, 22.9), size=41.0)
    points, valid = crop_points(point_map, np.array(box.center), box.size, 20)
    oracle = warp_crop(point_map, box, 20, nearest=True)  # cv2.warpAffine, nearest neighbour
    np.testing.assert_allclose(points[valid], oracle[valid], atol=0)
    assert not valid[oracle[..., 2] == 0].any()
    assert valid[oracle[..., 2] > 0].all()


def test_crop_points_outside_the_image_are_invalid():
    point_map = np.ones((30, 30, 3), dtype=np.float32)
    points, valid = crop_points(point_map, np.array([0.0, 0.0]), 20.0, 10)
    assert valid[5:, 5:].all() and not valid[:5].any() and not valid[:, :5].any()
    assert (points[~valid] == 0).all()


def test_mask_round_trips_through_the_full_image():
    rng = np.random.default_rng(1)
    crop_mask = rng.random((16, 16)) > 0.5
    box = CropBox(center=(50.0, 40.0), size=64.0)  # 4 image pixels per crop pixel
    image_mask = crop_mask_to_image(crop_mask, np.array(box.center), box.size, (100, 120))
    assert image_mask.sum() == 16 * crop_mask.sum()
    back = warp_crop(image_mask.astype(np.uint8), box, 16, nearest=True) > 0
    np.testing.assert_array_equal(back, crop_mask)


def test_mask_of_a_box_outside_the_image_is_empty_and_bad_input_is_named():
    assert not crop_mask_to_image(
        np.ones((4, 4), bool), np.array([500.0, 500.0]), 10.0, (50, 50)
    ).any()
    with pytest.raises(ValueError, match="crop_mask"):
        crop_mask_to_image(np.ones((4, 5), bool), np.array([5.0, 5.0]), 10.0, (50, 50))
    with pytest.raises(ValueError, match="box_size"):
        crop_pixel_centers(np.array([5.0, 5.0]), -1.0, 4)
    with pytest.raises(ValueError, match="point_map"):
        crop_points(np.ones((5, 5)), np.array([5.0, 5.0]), 4.0, 4)
