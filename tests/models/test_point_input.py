"""The object's point cloud from crops: selection, centroid, robust radius, sampling, flags."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from posenet.models.point_input import crop_point_cloud, valid_crop_points


def _crop(dtype: torch.dtype = torch.float32) -> tuple[torch.Tensor, torch.Tensor]:
    """One 4x4 crop: five valid object points on the line y = 0, z = 2 with x = -4, -1, 0, 2, 3
    (centroid (0, 0, 2), distances 4, 1, 0, 2, 3), a masked hole without depth, a masked NaN and
    an unmasked background point far away."""
    points = torch.zeros(1, 3, 4, 4, dtype=dtype)
    mask = torch.zeros(1, 4, 4, dtype=torch.bool)
    for (row, col), x in zip([(0, 0), (0, 1), (1, 1), (2, 2), (3, 3)], [-4.0, -1.0, 0.0, 2.0, 3.0]):
        points[0, :, row, col] = torch.tensor([x, 0.0, 2.0], dtype=dtype)
        mask[0, row, col] = True
    mask[0, 0, 3] = True  # a hole: on the mask, depth missing (points 0)
    points[0, :, 1, 3] = float("nan")
    mask[0, 1, 3] = True  # non-finite depth
    points[0, :, 2, 0] = torch.tensor([100.0, 0.0, 5.0], dtype=dtype)  # background, off the mask
    return points, mask


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_hand_computed_centroid_radius_and_points(dtype):
    points, mask = _crop(dtype)
    sample = crop_point_cloud(points, mask, num_points=5, min_points=3)
    assert sample.points.shape == (1, 5, 3) and sample.points.dtype == dtype
    assert sample.count.tolist() == [5] and sample.valid.tolist() == [True]
    torch.testing.assert_close(sample.centroid, torch.tensor([[0.0, 0.0, 2.0]], dtype=dtype))
    # Sorted distances 0, 1, 2, 3, 4: the 90th percentile sits at 0.9 * 4 = 3.6.
    torch.testing.assert_close(sample.radius, torch.tensor([3.6], dtype=dtype))
    # Five of five: each valid point exactly once, centred and divided by 3.6.
    xs = sorted(sample.points[0, :, 0].tolist())
    np.testing.assert_allclose(xs, np.array([-4.0, -1.0, 0.0, 2.0, 3.0]) / 3.6, rtol=1e-6)
    assert torch.all(sample.points[0, :, 1:] == 0)


def test_fewer_points_than_asked_repeats_them_all_at_least_once():
    points, mask = _crop()
    sample = crop_point_cloud(points, mask, num_points=12, min_points=3)
    xs = np.round(sample.points[0, :, 0].numpy() * 3.6, 4)
    assert xs.shape == (12,)
    assert set(xs.tolist()) == {-4.0, -1.0, 0.0, 2.0, 3.0}


def test_radius_is_numpys_percentile_of_the_masked_points():
    generator = torch.Generator().manual_seed(3)
    points = torch.randn(3, 3, 16, 16, generator=generator)
    points[:, 2] = points[:, 2].abs() + 0.5
    mask = torch.rand(3, 16, 16, generator=generator) > 0.4
    sample = crop_point_cloud(points, mask, num_points=64, radius_percentile=75.0)
    for b in range(3):
        cloud = points[b].flatten(1).T[mask[b].flatten()].double().numpy()
        centroid = cloud.mean(axis=0)
        radius = np.percentile(np.linalg.norm(cloud - centroid, axis=1), 75.0)
        np.testing.assert_allclose(sample.centroid[b].numpy(), centroid, atol=1e-5)
        np.testing.assert_allclose(float(sample.radius[b]), radius, rtol=1e-5)
        # Without replacement: 64 distinct pixels of this crop's mask.
        restored = sample.points[b].double().numpy() * radius + centroid
        distances = np.linalg.norm(restored[:, None] - cloud[None], axis=-1).min(axis=1)
        assert distances.max() < 1e-4
        assert len(np.unique(np.round(restored, 4), axis=0)) == 64


def test_too_few_points_or_an_empty_mask_are_flagged():
    points, mask = _crop()
    empty = torch.zeros_like(mask)
    sample = crop_point_cloud(
        torch.cat([points, points]), torch.cat([mask, empty]), num_points=8, min_points=6
    )
    # Five valid points < 6, and none at all: neither sample is usable.
    assert sample.count.tolist() == [5, 0] and sample.valid.tolist() == [False, False]
    assert torch.all(sample.points == 0) and torch.all(sample.centroid == 0)
    assert sample.radius.tolist() == [1.0, 1.0]
    assert torch.isfinite(sample.points).all()


def test_coincident_points_are_flagged():
    points = torch.zeros(1, 3, 8, 8)
    points[0, 2] = 1.0  # every pixel at (0, 0, 1): radius 0
    sample = crop_point_cloud(points, torch.ones(1, 8, 8, dtype=torch.bool), num_points=16)
    assert sample.count.tolist() == [64] and sample.valid.tolist() == [False]


def test_a_seeded_generator_gives_the_same_draw():
    points = torch.rand(2, 3, 16, 16) + 0.5
    mask = torch.ones(2, 16, 16, dtype=torch.bool)

    def draw(seed: int) -> torch.Tensor:
        generator = torch.Generator().manual_seed(seed)
        return crop_point_cloud(points, mask, num_points=32, generator=generator).points

    torch.testing.assert_close(draw(0), draw(0))
    assert not torch.equal(draw(0), draw(1))


def test_bad_shapes_and_options_are_refused():
    points, mask = _crop()
    with pytest.raises(ValueError, match="points: expected shape"):
        crop_point_cloud(points[0], mask)
    with pytest.raises(ValueError, match="mask: expected shape"):
        crop_point_cloud(points, mask[:, :3])
    with pytest.raises(ValueError, match="num_points"):
        crop_point_cloud(points, mask, num_points=0)
    with pytest.raises(ValueError, match="radius_percentile"):
        crop_point_cloud(points, mask, radius_percentile=0.0)


def test_index_is_the_pixel_each_sampled_point_came_from():
    points, mask = _crop()
    sample = crop_point_cloud(points, mask, num_points=8, min_points=3, seed=0)
    cloud = points.flatten(2).transpose(1, 2)[0]
    # Five valid pixels, 8 samples: all five, three of them again, each at its own pixel.
    assert set(sample.index[0].tolist()) == {0, 1, 5, 10, 15}
    expected = (cloud[sample.index[0]] - sample.centroid[0]) / sample.radius[0]
    torch.testing.assert_close(sample.points[0], expected)


def test_valid_crop_points_are_on_the_mask_with_a_finite_positive_depth():
    points, mask = _crop()
    cloud, valid = valid_crop_points(points, mask)
    assert valid[0].nonzero()[:, 0].tolist() == [0, 1, 5, 10, 15]
    assert torch.all(cloud[0][~valid[0]] == 0) and torch.isfinite(cloud).all()
    with pytest.raises(ValueError, match="mask"):
        valid_crop_points(points, mask[:, :3])


def test_a_seeded_draw_does_not_depend_on_the_other_crops():
    points, mask = _crop()
    other = torch.randn(1, 3, 4, 4).abs() + 1.0
    both = crop_point_cloud(
        torch.cat([other, points]),
        torch.cat([torch.ones_like(mask), mask]),
        6,
        min_points=3,
        seed=3,
    )
    alone = crop_point_cloud(points, mask, 6, min_points=3, seed=3)
    torch.testing.assert_close(both.points[1], alone.points[0])
    torch.testing.assert_close(both.index[1], alone.index[0])
