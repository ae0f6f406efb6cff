import pytest
import torch

from posenet.geometry.camera import depth_to_point_map
from posenet.models.geometric_input import DEPTH_CHANNELS, INPUTS, depth_input, input_channels

SIZE = 16


def _intrinsics(focal: float = 20.0, batch: int = 1, dtype=torch.float64) -> torch.Tensor:
    K = torch.tensor(
        [[focal, 0.0, (SIZE - 1) / 2], [0.0, focal, (SIZE - 1) / 2], [0.0, 0.0, 1.0]], dtype=dtype
    )
    return K.expand(batch, 3, 3).clone()


def _points(depth: torch.Tensor, K: torch.Tensor) -> torch.Tensor:
    return torch.as_tensor(depth_to_point_map(depth.numpy(), K[0].numpy())).permute(2, 0, 1)[None]


def test_a_fronto_parallel_plane_gives_its_pixel_offsets_over_the_crop_side():
    """Hand-computed: a plane at z = 0.8 seen by f = 20 over 16 pixels. The crop side at 0.8 m
    is 16 * 0.8 / 20 = 0.64 m; pixel (row 0, column 0) lies at x = y = -7.5 * 0.8 / 20 = -0.3 m
    from the centre, so its input is -0.3 / 0.64 = -0.46875, its z input 0 and its validity 1."""
    K = _intrinsics()
    x = depth_input(_points(torch.full((SIZE, SIZE), 0.8, dtype=torch.float64), K), K)
    assert x.shape == (1, DEPTH_CHANNELS, SIZE, SIZE)
    assert float(x[0, 0, 0, 0]) == pytest.approx(-0.46875)
    assert float(x[0, 1, 0, 0]) == pytest.approx(-0.46875)
    assert float(x[0, 0, 0, -1]) == pytest.approx(0.46875)
    assert float(x[0, 2].abs().max()) == pytest.approx(0.0, abs=1e-12)
    assert float(x[0, 3].min()) == 1.0


def test_an_object_twice_as_large_twice_as_far_gives_the_same_input():
    generator = torch.Generator().manual_seed(0)
    depth = 0.7 + 0.05 * torch.rand(SIZE, SIZE, generator=generator, dtype=torch.float64)
    depth[:3] = 0.0  # missing depth stays missing
    K = _intrinsics()
    near = depth_input(_points(depth, K), K)
    far = depth_input(_points(2.0 * depth, K), K)
    torch.testing.assert_close(near, far)
    assert float(near[0, 3, :3].max()) == 0.0 and float(near[0, :3, :3].abs().max()) == 0.0


def test_the_input_moves_with_the_object_in_depth_not_with_its_distance():
    K = _intrinsics()
    flat = torch.full((SIZE, SIZE), 0.8, dtype=torch.float64)
    step = flat.clone()
    step[:, : SIZE // 2] = 0.8 + 0.064  # a tenth of the 0.64 m crop side nearer the background
    x = depth_input(_points(step, K), K)
    # The central half has as many pixels on each side: the median is one of the two depths.
    assert set(torch.unique(x[0, 2].round(decimals=6)).tolist()) <= {0.0, 0.1, -0.1}
    assert float((x[0, 2, :, : SIZE // 2] - x[0, 2, :, SIZE // 2 :]).mean()) == pytest.approx(0.1)


def test_a_crop_without_central_depth_gives_zeros():
    K = _intrinsics()
    x = depth_input(torch.zeros(1, 3, SIZE, SIZE, dtype=torch.float64), K)
    assert float(x.abs().max()) == 0.0 and torch.isfinite(x).all()


def test_far_background_is_clamped():
    K = _intrinsics()
    depth = torch.full((SIZE, SIZE), 0.8, dtype=torch.float64)
    depth[0, 0] = 50.0
    x = depth_input(_points(depth, K), K)
    assert float(x[0, :3].abs().max()) <= 2.0


def test_bad_shapes_and_names_are_refused():
    with pytest.raises(ValueError, match="points"):
        depth_input(torch.zeros(1, 4, SIZE, SIZE), _intrinsics(dtype=torch.float32))
    with pytest.raises(ValueError, match="K_crop"):
        depth_input(torch.zeros(2, 3, SIZE, SIZE), _intrinsics(dtype=torch.float32))
    with pytest.raises(ValueError, match="rgbd"):
        input_channels("depth")
    assert [input_channels(name) for name in INPUTS] == [3, 3 + DEPTH_CHANNELS]
