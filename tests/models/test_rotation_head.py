import pytest
import torch

from posenet.geometry.rotations import REPRESENTATIONS, check_representation
from posenet.models.rotation_head import RotationHead


@pytest.mark.parametrize("representation", sorted(REPRESENTATIONS))
def test_head_outputs_the_raw_vector_and_maps_it_to_rotations(representation):
    torch.manual_seed(0)
    head = RotationHead(16, representation, hidden=(32,)).double()
    raw = head(torch.randn(5, 7, 16, dtype=torch.float64))
    assert raw.shape == (5, 7, REPRESENTATIONS[representation])
    R = head.to_matrix(raw)
    assert R.shape == (5, 7, 3, 3)
    eye = torch.eye(3, dtype=torch.float64).expand_as(R)
    torch.testing.assert_close(R.transpose(-1, -2) @ R, eye, atol=1e-9, rtol=0)
    torch.testing.assert_close(torch.linalg.det(R), torch.ones(5, 7, dtype=torch.float64))


def test_head_layers():
    head = RotationHead(9, "rot6d", hidden=(128, 128, 128))
    linear = [m for m in head.mlp if isinstance(m, torch.nn.Linear)]
    assert [(m.in_features, m.out_features) for m in linear] == [
        (9, 128),
        (128, 128),
        (128, 128),
        (128, 6),
    ]
    assert sum(isinstance(m, torch.nn.LeakyReLU) for m in head.mlp) == 3
    assert len(RotationHead(4, "quaternion", hidden=()).mlp) == 1


def test_unknown_representation_lists_the_valid_names():
    with pytest.raises(ValueError, match="quat.*axis_angle.*euler.*quaternion.*rot6d.*rot9d"):
        RotationHead(9, "quat")
    assert check_representation("rot9d") == 9
    with pytest.raises(ValueError, match="in_features"):
        RotationHead(0, "rot6d")
