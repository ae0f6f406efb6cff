import json
import math

import numpy as np
import pytest
import torch
from scipy.spatial.transform import Rotation

from posenet.geometry.symmetry import (
    ContinuousAxis,
    Symmetry,
    closest_symmetric_rotation,
    stack_symmetries,
)

FLIP_X = np.diag([1.0, -1.0, -1.0, 1.0])  # pi about x: turns a y-axis cylinder upside down


def _rigid(rotvec, t=(0.0, 0.0, 0.0)):
    T = np.eye(4)
    T[:3, :3] = Rotation.from_rotvec(rotvec).as_matrix()
    T[:3, 3] = t
    return T


def _box_group():
    """The 3 half-turns of a box with distinct side lengths (with the identity: a group)."""
    return np.stack([_rigid(np.pi * np.eye(3)[k]) for k in range(3)])


def _member(T, candidates, atol=1e-9):
    return bool(np.min(np.abs(candidates - T).reshape(len(candidates), -1).max(1)) < atol)


# ---------------------------------------------------------------- data and BOP files


def test_bop_round_trip_in_millimetres():
    info = {
        "diameter": 172.1,
        "symmetries_discrete": [list(_rigid([0.0, np.pi, 0.0], [12.5, 0.0, -3.25]).reshape(-1))],
        "symmetries_continuous": [{"axis": [0, 0, 1], "offset": [1.5, -2.0, 0.0]}],
    }
    symmetry = Symmetry.from_bop(info)
    # Metres inside.
    np.testing.assert_allclose(symmetry.discrete[0, :3, 3], [0.0125, 0.0, -0.00325])
    np.testing.assert_allclose(symmetry.continuous[0].offset, [0.0015, -0.002, 0.0])
    out = json.loads(json.dumps(symmetry.to_bop()))  # plain JSON types
    np.testing.assert_allclose(out["symmetries_discrete"], info["symmetries_discrete"], atol=1e-9)
    assert out["symmetries_continuous"][0]["axis"] == [0.0, 0.0, 1.0]
    np.testing.assert_allclose(
        out["symmetries_continuous"][0]["offset"], [1.5, -2.0, 0.0], atol=1e-9
    )
    assert Symmetry.from_bop(out) == symmetry


def test_round_trip_equality_for_arbitrary_offsets():
    # Metres -> millimetres -> metres changes the last bits of most values; equality must hold.
    rng = np.random.default_rng(0)
    for _ in range(100):
        axis, offset = rng.normal(size=3), rng.uniform(-0.1, 0.1, size=3)
        discrete = _rigid(np.pi * axis / np.linalg.norm(axis), rng.uniform(-0.1, 0.1, size=3))[None]
        symmetry = Symmetry.about_axis(axis, offset, discrete=discrete)
        assert Symmetry.from_bop(json.loads(json.dumps(symmetry.to_bop()))) == symmetry
    assert Symmetry.about_axis((0, 1, 0)) != Symmetry.about_axis(
        (0, 1, 0), offset=(0.0, 0.0, 0.001)
    )
    assert Symmetry.about_axis((0, 1, 0)) != Symmetry.none()


def test_kinds_axis_and_identity_removal():
    assert Symmetry.none().kind == "none" and Symmetry.none().axis is None
    box = Symmetry(discrete=np.concatenate([np.eye(4)[None], _box_group()]))
    assert box.kind == "discrete" and len(box.discrete) == 3  # the stored identity is dropped
    can = Symmetry.about_axis((0.0, 2.0, 0.0), discrete=FLIP_X[None])
    assert can.kind == "continuous"
    np.testing.assert_allclose(can.axis, [0.0, 1.0, 0.0])


@pytest.mark.parametrize(
    ("make", "message"),
    [
        (
            lambda: Symmetry.from_bop({"symmetries_discrete": [[1.0] * 15]}),
            r"symmetries_discrete\[0\]: expected 16",
        ),
        (
            lambda: Symmetry.from_bop({"symmetries_continuous": [{"offset": [0, 0, 0]}]}),
            "missing key 'axis'",
        ),
        (
            lambda: Symmetry(discrete=np.diag([2.0, 1.0, 1.0, 1.0])[None]),
            r"discrete\[0\]: the upper-left 3x3 block",
        ),
        (
            lambda: Symmetry(discrete=np.diag([-1.0, 1.0, 1.0, 1.0])[None]),
            r"discrete\[0\]: the upper-left 3x3 block",
        ),
        (lambda: Symmetry(discrete=np.full((1, 4, 4), np.nan)), r"discrete\[0\]: contains NaN"),
        (lambda: ContinuousAxis((0.0, 0.0, 0.0)), "axis: expected a non-zero"),
        (lambda: ContinuousAxis((0.0, 1.0)), "axis: expected 3 finite"),
        (
            lambda: Symmetry(continuous=(ContinuousAxis((0, 1, 0)), ContinuousAxis((1, 0, 0)))),
            "at most one axis",
        ),
        (lambda: Symmetry.none().transforms(0), "continuous_steps"),
        (lambda: stack_symmetries([]), "symmetries: expected at least one"),
    ],
)
def test_bad_symmetry_data_raises(make, message):
    with pytest.raises(ValueError, match=message):
        make()


# ---------------------------------------------------------------- transforms


def test_transforms_counts_and_identity_first():
    assert Symmetry.none().transforms().shape == (1, 4, 4)
    box = Symmetry(discrete=_box_group())
    assert box.transforms().shape == (4, 4, 4)
    assert Symmetry.about_axis().transforms(90).shape == (90, 4, 4)
    can = Symmetry.about_axis(discrete=FLIP_X[None])
    transforms = can.transforms(36)
    assert transforms.shape == (72, 4, 4)
    for symmetry in (box, can, Symmetry.about_axis(offset=(0.1, 0.0, 0.2))):
        np.testing.assert_allclose(symmetry.transforms(12)[0], np.eye(4))
    # Rigid transforms, last row [0, 0, 0, 1].
    R = transforms[:, :3, :3]
    np.testing.assert_allclose(
        R @ R.transpose(0, 2, 1), np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0)
    np.testing.assert_allclose(transforms[:, 3], np.broadcast_to([0, 0, 0, 1.0], (72, 4)))


@pytest.mark.parametrize(
    "symmetry",
    [
        Symmetry(discrete=_box_group()),
        Symmetry.about_axis((0.0, 1.0, 0.0), discrete=FLIP_X[None]),
        Symmetry.about_axis((1.0, 1.0, 0.0), offset=(0.05, -0.05, 0.02)),
    ],
    ids=["box", "closed_cylinder", "offset_axis"],
)
def test_transforms_form_a_group(symmetry):
    transforms = symmetry.transforms(24)
    for a in transforms:
        assert _member(np.linalg.inv(a), transforms)
        for b in transforms:
            assert _member(a @ b, transforms)


def test_continuous_transforms_rotate_about_the_offset_axis():
    offset = np.array([0.03, 0.0, -0.02])
    symmetry = Symmetry.about_axis((0.0, 1.0, 0.0), offset=offset)
    transforms = symmetry.transforms(8)
    # Points on the axis stay put; a ring around it maps onto itself.
    on_axis = np.array([offset + [0.0, h, 0.0] for h in (-0.1, 0.0, 0.2)])
    angles = np.linspace(0.0, 2 * np.pi, 8, endpoint=False)
    ring = offset + 0.05 * np.stack([np.cos(angles), np.full(8, 0.07), np.sin(angles)], axis=1)
    for T in transforms:
        np.testing.assert_allclose(on_axis @ T[:3, :3].T + T[:3, 3], on_axis, atol=1e-12)
        moved = ring @ T[:3, :3].T + T[:3, 3]
        distance = np.linalg.norm(moved[:, None] - ring[None], axis=-1).min(1)
        assert distance.max() < 1e-12
    # The k-th transform turns by 2 pi k / 8 about +y.
    np.testing.assert_allclose(
        transforms[1, :3, :3], Rotation.from_rotvec([0.0, np.pi / 4, 0.0]).as_matrix(), atol=1e-12
    )


# ---------------------------------------------------------------- batching for losses


def test_stack_symmetries_pads_with_identities():
    symmetries = [
        Symmetry.none(),
        Symmetry(discrete=_box_group()),
        Symmetry.about_axis((0.0, 0.0, 3.0), discrete=FLIP_X[None]),
    ]
    axis, rotations = stack_symmetries(symmetries, dtype=torch.float64)
    assert axis.shape == (3, 3) and rotations.shape == (3, 4, 3, 3)
    assert axis.dtype == rotations.dtype == torch.float64
    torch.testing.assert_close(
        axis, torch.tensor([[0.0, 0.0, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0, 1.0]], dtype=torch.float64)
    )
    eye = torch.eye(3, dtype=torch.float64)
    torch.testing.assert_close(rotations[0], eye.expand(4, 3, 3))
    torch.testing.assert_close(rotations[1, 1:], torch.as_tensor(_box_group()[:, :3, :3]))
    torch.testing.assert_close(rotations[2, 1], torch.as_tensor(FLIP_X[:3, :3]))
    torch.testing.assert_close(rotations[2, 2:], eye.expand(2, 3, 3))
    assert stack_symmetries(symmetries)[1].dtype == torch.float32


# ---------------------------------------------------------------- closest symmetric rotation


def _random(n, seed):
    return torch.as_tensor(Rotation.random(n, random_state=seed).as_matrix())


def _brute_force(R_est, R_gt, symmetry, steps=20_000):
    """min over a fine grid of symmetric equivalents R_gt S of the squared chordal distance."""
    candidates = torch.as_tensor(symmetry.transforms(steps)[:, :3, :3])
    distance = ((R_gt[:, None] @ candidates - R_est[:, None]) ** 2).sum((-1, -2))
    best = distance.argmin(1)
    return distance.min(1).values, R_gt @ candidates[best]


@pytest.mark.parametrize(
    "symmetry",
    [
        Symmetry.about_axis((0.0, 1.0, 0.0)),
        Symmetry.about_axis((0.3, -0.5, 0.8)),
        Symmetry.about_axis((0.0, 1.0, 0.0), discrete=FLIP_X[None]),
        Symmetry(discrete=_box_group()),
    ],
    ids=["y_axis", "oblique_axis", "closed_cylinder", "box"],
)
def test_closest_symmetric_rotation_equals_brute_force(symmetry):
    R_est, R_gt = _random(16, seed=1), _random(16, seed=2)
    axis, rotations = stack_symmetries([symmetry] * 16, dtype=torch.float64)
    result = closest_symmetric_rotation(R_est, R_gt, axis, rotations)
    brute_distance, brute = _brute_force(R_est, R_gt, symmetry)
    distance = ((result - R_est) ** 2).sum((-1, -2))
    # Never worse than the grid, and no better than the grid's resolution allows.
    assert bool((distance <= brute_distance + 1e-12).all())
    step = 2 * math.pi / 20_000
    assert bool((distance >= brute_distance - 8 * step).all())
    angle = torch.linalg.matrix_norm(result - brute) / (2 * math.sqrt(2))
    assert float(angle.max()) < step
    # The result is itself a symmetric equivalent of the ground truth.
    relative = (R_gt.transpose(-1, -2) @ result).numpy()
    transforms = symmetry.transforms(4)
    for S in relative:
        if symmetry.axis is None:
            assert _member(np.pad(S, (0, 1)) + np.diag([0, 0, 0, 1.0]), transforms)
        else:
            a = symmetry.axis
            # S = C D with C about a, so S maps a to +-a (D flips or keeps it).
            assert np.allclose(np.abs(S @ a), np.abs(a), atol=1e-9)


def test_closest_symmetric_rotation_mixed_batch_and_no_symmetry():
    R_est, R_gt = _random(3, seed=3), _random(3, seed=4)
    symmetries = [
        Symmetry.none(),
        Symmetry.about_axis((0.0, 1.0, 0.0)),
        Symmetry(discrete=_box_group()),
    ]
    axis, rotations = stack_symmetries(symmetries, dtype=torch.float64)
    result = closest_symmetric_rotation(R_est, R_gt, axis, rotations)
    torch.testing.assert_close(result[0], R_gt[0])
    for b in (1, 2):
        expected = closest_symmetric_rotation(
            R_est[b], R_gt[b], *stack_symmetries([symmetries[b]], dtype=torch.float64)
        )
        torch.testing.assert_close(result[b], expected[0])
    torch.testing.assert_close(closest_symmetric_rotation(R_est, R_gt), R_gt)


def test_a_symmetric_equivalent_of_the_estimate_comes_back_exactly():
    R_est = _random(16, seed=5)
    symmetry = Symmetry.about_axis((0.0, 1.0, 0.0), discrete=FLIP_X[None])
    S = torch.as_tensor(symmetry.transforms(7)[[3, 9]][:, :3, :3])
    R_gt = R_est @ S[torch.arange(16) % 2].transpose(-1, -2)  # R_est = R_gt S
    axis, rotations = stack_symmetries([symmetry] * 16, dtype=torch.float64)
    torch.testing.assert_close(closest_symmetric_rotation(R_est, R_gt, axis, rotations), R_est)


def test_non_unit_axis_is_normalised():
    R_est, R_gt = _random(8, seed=6), _random(8, seed=7)
    unit = torch.tensor([0.0, 1.0, 0.0], dtype=torch.float64).expand(8, 3)
    torch.testing.assert_close(
        closest_symmetric_rotation(R_est, R_gt, 2.5 * unit),
        closest_symmetric_rotation(R_est, R_gt, unit),
    )


def test_closest_symmetric_rotation_gradient_is_finite():
    R_est = _random(8, seed=8).requires_grad_(True)
    R_gt = _random(8, seed=9).requires_grad_(True)
    axis, rotations = stack_symmetries(
        [Symmetry.about_axis(discrete=FLIP_X[None])] * 8, dtype=torch.float64
    )
    target = closest_symmetric_rotation(R_est, R_gt, axis, rotations)
    ((R_est - target) ** 2).sum().backward()
    assert bool(torch.isfinite(R_est.grad).all()) and bool(torch.isfinite(R_gt.grad).all())


def test_closest_symmetric_rotation_bad_shapes():
    with pytest.raises(ValueError, match="R_est, R_gt"):
        closest_symmetric_rotation(torch.eye(3)[None], torch.eye(4)[None])
    with pytest.raises(ValueError, match="axis"):
        closest_symmetric_rotation(torch.eye(3), torch.eye(3), axis=torch.ones(2))
    with pytest.raises(ValueError, match="rotations"):
        closest_symmetric_rotation(torch.eye(3), torch.eye(3), rotations=torch.eye(3))
