import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from posenet.geometry.symmetry import Symmetry, stack_symmetries
from posenet.models.losses import (
    chordal_loss,
    coordinate_loss_candidates,
    geodesic_loss,
    mask_loss,
    point_matching_loss,
    rotation_loss,
    symmetric_coordinate_loss,
    symmetric_coordinate_targets,
)

DTYPES = [torch.float32, torch.float64]


def _scipy_rotations(count: int, seed: int) -> Rotation:
    return Rotation.random(count, random_state=seed)


def _matrices(rotations: Rotation, dtype: torch.dtype) -> torch.Tensor:
    return torch.as_tensor(rotations.as_matrix(), dtype=dtype)


@pytest.mark.parametrize("dtype", DTYPES)
def test_chordal_loss_matches_the_angle_identity(dtype):
    # ||R1 - R2||_F^2 = 4 (1 - cos angle), with the angle from scipy as the oracle.
    a, b = _scipy_rotations(64, 0), _scipy_rotations(64, 1)
    angle = (a.inv() * b).magnitude()
    expected = np.mean(4.0 * (1.0 - np.cos(angle)))
    value = chordal_loss(_matrices(a, dtype), _matrices(b, dtype))
    assert value.dtype == dtype
    assert value.item() == pytest.approx(expected, rel=1e-5)


@pytest.mark.parametrize("dtype", DTYPES)
def test_geodesic_loss_is_the_mean_scipy_angle(dtype):
    a, b = _scipy_rotations(64, 2), _scipy_rotations(64, 3)
    expected = np.mean((a.inv() * b).magnitude())
    value = geodesic_loss(_matrices(a, dtype), _matrices(b, dtype))
    assert value.item() == pytest.approx(expected, rel=1e-5)


def test_point_matching_loss_hand_computed():
    theta = 0.3
    R_est = torch.tensor(Rotation.from_euler("z", theta).as_matrix()).unsqueeze(0)
    R_gt = torch.eye(3, dtype=torch.float64).unsqueeze(0)
    points = torch.tensor([[[1.0, 0.0, 0.0], [0.0, 0.0, 2.0]]], dtype=torch.float64)
    # (1,0,0) -> (cos, sin, 0); (0,0,2) is on the axis and does not move.
    expected = (abs(math.cos(theta) - 1.0) + abs(math.sin(theta))) / 3.0 / 2.0
    assert point_matching_loss(R_est, R_gt, points).item() == pytest.approx(expected, rel=1e-12)


@pytest.mark.parametrize("kind", ["chordal", "geodesic", "point_matching"])
def test_rotation_losses_ignore_a_continuous_symmetry(kind):
    R_gt = _matrices(_scipy_rotations(16, 4), torch.float64)
    spin = torch.as_tensor(Rotation.from_euler("y", np.linspace(0.1, 6.0, 16)[:, None]).as_matrix())
    R_est = R_gt @ spin  # the same pose for an object symmetric about its y axis
    points = torch.randn(16, 50, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(0))
    axis, rotations = stack_symmetries(
        [Symmetry.about_axis((0.0, 1.0, 0.0))] * 16, dtype=torch.float64
    )
    symmetric = rotation_loss(kind, R_est, R_gt, points=points, axis=axis, rotations=rotations)
    plain = rotation_loss(kind, R_est, R_gt, points=points)
    assert symmetric.item() < 1e-6
    assert plain.item() > 1e-2


def test_rotation_loss_uses_the_closest_discrete_symmetry():
    flip = np.eye(4)
    flip[:3, :3] = Rotation.from_euler("z", np.pi).as_matrix()
    symmetry = Symmetry(discrete=flip[None])
    axis, rotations = stack_symmetries([symmetry], dtype=torch.float64)
    R_gt = torch.eye(3, dtype=torch.float64)[None]
    R_est = torch.as_tensor(Rotation.from_euler("z", np.pi - 0.2).as_matrix())[None]
    # The flip is 0.2 rad away from the estimate, the identity pi - 0.2.
    assert geodesic_loss(R_est, R_gt, axis, rotations).item() == pytest.approx(0.2, abs=1e-9)
    assert geodesic_loss(R_est, R_gt).item() == pytest.approx(np.pi - 0.2, abs=1e-9)


def test_rotation_loss_gradients():
    R_gt = _matrices(_scipy_rotations(4, 5), torch.float64)
    R_est = _matrices(_scipy_rotations(4, 6), torch.float64).requires_grad_(True)
    points = torch.randn(4, 10, 3, dtype=torch.float64, generator=torch.Generator().manual_seed(1))
    assert torch.autograd.gradcheck(lambda R: chordal_loss(R, R_gt), (R_est,))
    assert torch.autograd.gradcheck(lambda R: point_matching_loss(R, R_gt, points), (R_est,))
    # The geodesic loss keeps a finite gradient for an estimate 1e-6 rad from the ground truth.
    near = (
        R_gt @ torch.as_tensor(Rotation.from_rotvec([[1e-6, 0, 0]] * 4).as_matrix())
    ).requires_grad_(True)
    geodesic_loss(near, R_gt).backward()
    assert torch.isfinite(near.grad).all()


def test_rotation_loss_bad_input():
    R = torch.eye(3)[None]
    with pytest.raises(ValueError, match="chordal"):
        rotation_loss("frobenius", R, R)
    with pytest.raises(ValueError, match="points"):
        rotation_loss("point_matching", R, R)
    with pytest.raises(ValueError, match="R_est"):
        chordal_loss(torch.eye(3)[None], torch.eye(3)[None, None])


def test_symmetric_coordinate_targets_keep_camera_points():
    """Under the equivalent pose (R S_R, R S_t + t) the returned coordinates map every pixel to
    the same camera point as the ground truth does."""
    generator = torch.Generator().manual_seed(2)
    coords = torch.randn(2, 3, 4, 5, dtype=torch.float64, generator=generator)
    transforms = torch.as_tensor(
        Symmetry.about_axis((0.0, 1.0, 0.0), offset=(0.01, 0.0, -0.02)).transforms(6)
    ).expand(2, 6, 4, 4)
    R = _matrices(_scipy_rotations(2, 7), torch.float64)
    t = torch.tensor([[0.1, -0.2, 0.7], [0.0, 0.1, 0.5]], dtype=torch.float64)
    targets = symmetric_coordinate_targets(coords, transforms)
    assert targets.shape == (2, 6, 3, 4, 5)
    camera = torch.einsum("bij,bjhw->bihw", R, coords) + t[..., None, None]
    for m in range(6):
        S = transforms[:, m]
        R_eq = R @ S[:, :3, :3]
        t_eq = (R @ S[:, :3, 3:]).squeeze(-1) + t
        again = torch.einsum("bij,bjhw->bihw", R_eq, targets[:, m]) + t_eq[..., None, None]
        torch.testing.assert_close(again, camera)
    torch.testing.assert_close(targets[:, 0], coords)  # the identity comes first


@pytest.mark.parametrize("dtype", DTYPES)
def test_coordinate_l1_candidates_hand_computed(dtype):
    prediction = torch.zeros(1, 3, 2, 2, dtype=dtype)
    targets = torch.stack([torch.full((3, 2, 2), 0.5), torch.zeros(3, 2, 2)]).unsqueeze(0).to(dtype)
    mask = torch.tensor([[[True, False], [False, False]]])
    losses = coordinate_loss_candidates(prediction, targets, mask, "l1")
    torch.testing.assert_close(losses, torch.tensor([[0.5, 0.0]], dtype=dtype))
    assert symmetric_coordinate_loss(prediction, targets, mask, "l1").item() == 0.0
    # No labelled pixel: the loss is 0, not NaN.
    assert coordinate_loss_candidates(prediction, targets, torch.zeros_like(mask), "l1").eq(0).all()


def test_coordinate_bin_candidates_match_cross_entropy():
    generator = torch.Generator().manual_seed(3)
    bins = 8
    logits = torch.randn(2, 3, bins, 4, 4, generator=generator, dtype=torch.float64)
    target = torch.rand(2, 1, 3, 4, 4, generator=generator, dtype=torch.float64)
    mask = torch.ones(2, 4, 4, dtype=torch.bool)
    losses = coordinate_loss_candidates(logits, target, mask, "bins")
    index = (target[:, 0] * bins).floor().long()
    expected = torch.nn.functional.cross_entropy(
        logits.transpose(1, 2), index, reduction="none"
    ).mean((1, 2, 3))
    torch.testing.assert_close(losses[:, 0], expected)


def test_coordinate_bin_loss_of_several_candidates_and_its_gradient_match_cross_entropy():
    """Each of M candidate targets is scored as its own cross-entropy (torch's, one candidate at
    a time), and the gradient of the cheapest candidate's loss is that of its cross-entropy."""
    generator = torch.Generator().manual_seed(4)
    bins, candidates = 8, 6
    logits = torch.randn(
        2, 3, bins, 4, 4, generator=generator, dtype=torch.float64, requires_grad=True
    )
    targets = torch.rand(2, candidates, 3, 4, 4, generator=generator, dtype=torch.float64)
    mask = torch.rand(2, 4, 4, generator=generator) > 0.3
    losses = coordinate_loss_candidates(logits, targets, mask, "bins")
    weight = mask.double()
    expected = []
    for m in range(candidates):
        index = (targets[:, m] * bins).floor().long()
        per_pixel = torch.nn.functional.cross_entropy(
            logits.transpose(1, 2), index, reduction="none"
        ).mean(1)
        expected.append((per_pixel * weight).sum((1, 2)) / weight.sum((1, 2)))
    expected = torch.stack(expected, dim=1)
    torch.testing.assert_close(losses, expected)
    (gradient,) = torch.autograd.grad(losses.min(dim=1).values.sum(), logits)
    (oracle,) = torch.autograd.grad(expected.min(dim=1).values.sum(), logits)
    torch.testing.assert_close(gradient, oracle)


def test_coordinate_loss_bad_input():
    with pytest.raises(ValueError, match="l1"):
        coordinate_loss_candidates(
            torch.zeros(1, 3, 2, 2),
            torch.zeros(1, 1, 3, 2, 2),
            torch.ones(1, 2, 2, dtype=torch.bool),
            "l2",
        )
    with pytest.raises(ValueError, match="prediction"):
        coordinate_loss_candidates(
            torch.zeros(1, 3, 3, 3),
            torch.zeros(1, 1, 3, 2, 2),
            torch.ones(1, 2, 2, dtype=torch.bool),
        )
    with pytest.raises(ValueError, match="coords"):
        symmetric_coordinate_targets(torch.zeros(1, 2, 2, 2), torch.eye(4).expand(1, 1, 4, 4))


def test_mask_loss_against_hand_value():
    logits = torch.tensor([[[0.0, 2.0]]])
    mask = torch.tensor([[[True, False]]])
    expected = (math.log(2.0) + math.log(1.0 + math.exp(2.0))) / 2.0
    assert mask_loss(logits, mask).item() == pytest.approx(expected, rel=1e-6)
