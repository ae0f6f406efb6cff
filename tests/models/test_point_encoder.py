"""PointNetEncoder: order invariance, shapes, the class input."""

from __future__ import annotations

import pytest
import torch

from posenet.models.point_encoder import PointNetEncoder


def test_shuffling_the_points_gives_the_same_feature():
    torch.manual_seed(0)
    encoder = PointNetEncoder((16, 32, 64), num_classes=3)
    encoder.train()
    encoder(torch.randn(8, 50, 3), torch.zeros(8, dtype=torch.long))  # non-trivial BN statistics
    encoder.eval()
    points = torch.randn(4, 100, 3)
    classes = torch.tensor([0, 1, 2, 1])
    shuffled = points[:, torch.randperm(100)]
    torch.testing.assert_close(encoder(points, classes), encoder(shuffled, classes))
    # ...while moving one point changes it (the feature is not constant).
    moved = points.clone()
    moved[:, 0] += 5.0
    assert not torch.allclose(encoder(points, classes), encoder(moved, classes))


def test_output_shape_and_the_class_one_hot():
    encoder = PointNetEncoder((8, 16), num_classes=4).eval()
    points = torch.randn(2, 30, 3)
    features = encoder(points, torch.tensor([1, 3]))
    assert features.shape == (2, 16 + 4) and encoder.out_features == 20
    torch.testing.assert_close(features[:, 16:], torch.tensor([[0.0, 1, 0, 0], [0, 0, 0, 1]]))
    assert PointNetEncoder((8, 16)).eval()(points).shape == (2, 16)


def test_bad_input_is_refused():
    encoder = PointNetEncoder((8,), num_classes=2)
    with pytest.raises(ValueError, match="points: expected shape"):
        encoder(torch.randn(2, 3, 30))
    with pytest.raises(ValueError, match="class_index"):
        encoder(torch.randn(2, 30, 3))
    with pytest.raises(ValueError, match="widths"):
        PointNetEncoder(())
