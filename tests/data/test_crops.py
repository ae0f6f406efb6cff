import cv2
import numpy as np
import pytest

from posenet.data.crops import CropBox, jitter_crop_box, object_crop_box, warp_crop

K = np.array([[500.0, 0.0, 160.0], [0.0, 480.0, 120.0], [0.0, 0.0, 1.0]])


def _pixel_image(height: int = 240, width: int = 320) -> np.ndarray:
    """Each pixel stores its own (u, v): OpenCV pixel centres."""
    v, u = np.mgrid[0:height, 0:width].astype(np.float32)
    return np.dstack([u, v])


def test_object_crop_box_hand_values():
    box = object_crop_box((10, 20, 40, 30), padding=1.5)
    # Columns 10..49 span [9.5, 49.5]: centre 29.5; rows 20..49: centre 34.5.
    assert box.center == (29.5, 34.5)
    assert box.size == 60.0
    np.testing.assert_allclose(box.corners, [-0.5, 4.5, 59.5, 64.5])
    assert object_crop_box((0, 0, 2, 1), padding=1.0, min_size=8).size == 8.0
    with pytest.raises(ValueError, match="bbox"):
        object_crop_box((0, 0, 0, 5))


def test_nearest_crop_samples_the_source_pixel_under_each_crop_pixel():
    image = _pixel_image()
    box = CropBox(center=(100.3, 80.7), size=57.0)
    crop = warp_crop(image, box, 32, nearest=True)
    x0, y0, _, _ = box.corners
    i, j = np.mgrid[0:32, 0:32]  # row i, column j
    # Centre of crop pixel (i, j) in the source: x0 + (i + 0.5) * size / 32.
    u = x0 + (j + 0.5) * box.size / 32
    v = y0 + (i + 0.5) * box.size / 32
    assert np.abs(crop[..., 0] - u).max() <= 0.5 + 1e-4
    assert np.abs(crop[..., 1] - v).max() <= 0.5 + 1e-4
    # Nearest sampling returns exact source values.
    assert np.all(crop == np.round(crop))


def test_crop_intrinsics_agree_with_the_warped_pixels():
    """A 3D point projected with K_crop lands on the crop pixel whose source pixel it hit."""
    rng = np.random.default_rng(0)
    points = np.column_stack(
        [rng.uniform(-0.05, 0.05, 200), rng.uniform(-0.05, 0.05, 200), rng.uniform(0.5, 0.7, 200)]
    )
    pixels, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K, None)
    pixels = pixels.reshape(-1, 2)
    box = CropBox(center=(161.2, 118.9), size=110.0)
    size = 64
    K_crop = box.intrinsics(K, size)
    crop_pixels, _ = cv2.projectPoints(points, np.zeros(3), np.zeros(3), K_crop, None)
    crop_pixels = crop_pixels.reshape(-1, 2)
    crop = warp_crop(_pixel_image(), box, size, nearest=False)
    col, row = np.round(crop_pixels).astype(int).T
    inside = (col >= 0) & (col < size) & (row >= 0) & (row < size)
    assert inside.sum() > 150
    sampled = crop[row[inside], col[inside]]
    # Bilinear sampling of the (u, v) image at the rounded crop pixel: within half a crop pixel.
    tolerance = 0.5 * box.size / size + 1e-3
    assert np.abs(sampled - pixels[inside]).max() <= tolerance * np.sqrt(2)


def test_jitter_is_seeded_and_bounded():
    base = object_crop_box((50, 60, 40, 20))
    boxes = [
        jitter_crop_box(base, (50, 60, 40, 20), np.random.default_rng(s), 0.25, 0.25)
        for s in range(200)
    ]
    again = jitter_crop_box(base, (50, 60, 40, 20), np.random.default_rng(7), 0.25, 0.25)
    assert again == boxes[7]
    shifts = np.array([b.center for b in boxes]) - np.array(base.center)
    assert np.abs(shifts[:, 0]).max() <= 0.25 * 40 and np.abs(shifts[:, 1]).max() <= 0.25 * 20
    assert np.abs(shifts[:, 0]).max() > 0.2 * 40  # the range is used, not a constant
    factors = np.array([b.size for b in boxes]) / base.size
    assert factors.min() >= 0.75 and factors.max() <= 1.25
    with pytest.raises(ValueError, match="scale_jitter"):
        jitter_crop_box(base, (50, 60, 40, 20), np.random.default_rng(0), 1.0, 0.1)


def test_crop_of_a_region_matches_the_direct_crop():
    image = _pixel_image()
    region = CropBox(center=(150.0, 110.0), size=140.0)
    region_image = warp_crop(image, region, 200, nearest=True)
    box = CropBox(center=(160.0, 100.0), size=80.0)
    direct = warp_crop(image, box, 40, nearest=True)
    via_region = warp_crop(region_image, box, 40, nearest=True, source_box=region)
    # Two nearest samplings land on the same or a neighbouring source pixel.
    assert np.abs(direct - via_region).max() <= 1.0
    assert np.mean(direct == via_region) > 0.5


def test_outside_pixels_are_zero_and_channels_are_kept():
    mask = np.ones((10, 10), dtype=np.uint8)
    crop = warp_crop(mask, CropBox(center=(0.0, 0.0), size=10.0), 10, nearest=True)
    assert crop.shape == (10, 10)
    assert crop[:4, :4].sum() == 0 and crop[6:, 6:].min() == 1
    single = warp_crop(
        np.ones((10, 10, 1), dtype=np.float32), CropBox((5.0, 5.0), 4.0), 6, nearest=False
    )
    assert single.shape == (6, 6, 1)
    with pytest.raises(ValueError, match="source_box"):
        warp_crop(
            np.zeros((10, 12), dtype=np.uint8),
            CropBox((5.0, 5.0), 4.0),
            6,
            True,
            source_box=CropBox((5.0, 5.0), 4.0),
        )


def test_crop_maps_are_the_camera_modules():
    from posenet.geometry.camera import crop_intrinsics, crop_transform

    box = CropBox(center=(123.4, 77.7), size=91.3)
    for size in (32, 64):
        np.testing.assert_allclose(
            box.transform(size), crop_transform(box.corners, (size, size)), atol=1e-12
        )
        np.testing.assert_allclose(
            box.intrinsics(K, size), crop_intrinsics(K, box.corners, (size, size)), atol=1e-9
        )
