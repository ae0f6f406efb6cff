import itertools

import numpy as np
import pytest
import torch

from posenet.grasp.gripper import BOX_NAMES, GRIPPER_PRESETS, ParallelJawGripper, box_corners


def test_default_is_a_franka_like_hand():
    g = ParallelJawGripper()
    assert g.max_width == pytest.approx(0.08)
    assert 0.04 <= g.finger_length <= 0.05
    assert g.finger_width == pytest.approx(0.02)
    assert g.finger_thickness == pytest.approx(0.01)
    assert GRIPPER_PRESETS["franka"] == g


def test_grasp_frame_convention_fingers_on_y_tips_at_depth():
    g = ParallelJawGripper()
    width, depth = 0.05, 0.02
    lower, upper = g.box_bounds(
        torch.tensor(width, dtype=torch.float64), torch.tensor(depth, dtype=torch.float64)
    )
    left, right, palm = (
        BOX_NAMES.index("left_finger"),
        BOX_NAMES.index("right_finger"),
        BOX_NAMES.index("palm"),
    )
    # Fingers close along y: inner faces at -/+ width / 2, outer faces a finger thickness beyond.
    assert upper[left, 1] == pytest.approx(-width / 2)
    assert lower[left, 1] == pytest.approx(-width / 2 - g.finger_thickness)
    assert lower[right, 1] == pytest.approx(width / 2)
    # Fingertips at x = depth, fingers of fixed length, palm behind them.
    assert upper[left, 0] == pytest.approx(depth) and upper[right, 0] == pytest.approx(depth)
    assert lower[left, 0] == pytest.approx(depth - g.finger_length)
    assert upper[palm, 0] == pytest.approx(depth - g.finger_length)
    assert lower[palm, 0] == pytest.approx(depth - g.finger_length - g.palm_thickness)
    # Finger width along z, centred.
    assert lower[left, 2] == pytest.approx(-g.finger_width / 2) and upper[left, 2] == pytest.approx(
        g.finger_width / 2
    )


def test_graspnet_preset_keeps_the_palm_two_centimetres_behind_the_centre():
    g = GRIPPER_PRESETS["graspnet"]
    assert (g.finger_width, g.finger_thickness, g.palm_depth) == (0.02, 0.01, 0.02)
    depths = torch.tensor([0.01, 0.02, 0.03, 0.04], dtype=torch.float64)
    widths = torch.full_like(depths, 0.06)
    lower, upper = g.box_bounds(widths, depths)
    assert torch.allclose(upper[:, 2, 0], torch.full_like(depths, -0.02))
    assert torch.allclose(upper[:, 0, 0], depths)
    # Palm spans the fingers at the current opening (GraspNet's box gripper).
    assert torch.allclose(upper[:, 2, 1], widths / 2 + 0.01)


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_box_bounds_batched_shapes_and_dtype(dtype):
    g = ParallelJawGripper()
    widths = torch.rand(4, 5, dtype=dtype) * 0.08 + 0.001
    depths = torch.full((4, 5), 0.02, dtype=dtype)
    lower, upper = g.box_bounds(widths, depths)
    assert lower.shape == upper.shape == (4, 5, 3, 3)
    assert lower.dtype == dtype
    assert torch.all(upper > lower)
    region_lower, region_upper = g.closing_region(widths, depths)
    assert region_lower.shape == (4, 5, 3)
    # The closing region lies between the fingers' inner faces.
    assert torch.allclose(region_upper[..., 1], lower[..., 1, 1])
    assert torch.allclose(region_lower[..., 1], upper[..., 0, 1])


def test_trimesh_boxes_match_the_torch_bounds():
    g = ParallelJawGripper()
    lower, upper = g.box_bounds(
        torch.tensor(0.03, dtype=torch.float64), torch.tensor(0.01, dtype=torch.float64)
    )
    for k, (box, transform) in enumerate(g.boxes(0.03, 0.01)):
        placed = box.copy().apply_transform(transform)
        np.testing.assert_allclose(placed.bounds[0], lower[k].numpy(), atol=1e-12)
        np.testing.assert_allclose(placed.bounds[1], upper[k].numpy(), atol=1e-12)
    mesh = g.mesh(0.03, 0.01)
    assert len(mesh.faces) == 3 * 12
    np.testing.assert_allclose(
        mesh.bounds, [lower.min(0).values.numpy(), upper.max(0).values.numpy()], atol=1e-12
    )


def test_box_corners_are_all_combinations_of_bounds():
    lower, upper = np.array([0.0, 1.0, 2.0]), np.array([3.0, 4.0, 5.0])
    corners = box_corners(lower, upper)
    expected = {tuple(c) for c in itertools.product(*zip(lower, upper))}
    assert {tuple(c) for c in corners} == expected
    # Corner k and k | 2**a differ only along axis a.
    for k, axis in itertools.product(range(8), range(3)):
        other = k | (1 << axis)
        if other != k:
            diff = corners[other] - corners[k]
            assert np.count_nonzero(diff) == 1 and diff[axis] > 0


def test_from_config_presets_mappings_and_overrides():
    assert ParallelJawGripper.from_config(None) == ParallelJawGripper()
    assert ParallelJawGripper.from_config("graspnet") is GRIPPER_PRESETS["graspnet"]
    custom = ParallelJawGripper.from_config({"preset": "graspnet", "max_width": 0.12})
    assert custom.max_width == 0.12 and custom.palm_depth == 0.02
    assert ParallelJawGripper.from_config(custom.to_dict()) == custom


def test_unknown_field_lists_the_valid_ones():
    with pytest.raises(
        ValueError, match="unknown field.*finger_lenght.*valid fields.*finger_length"
    ):
        ParallelJawGripper.from_config({"finger_lenght": 0.05})
    with pytest.raises(ValueError, match="unknown preset 'robotiq'.*franka"):
        ParallelJawGripper.from_config("robotiq")


@pytest.mark.parametrize(
    "field, value",
    [
        ("max_width", -0.01),
        ("finger_length", 0.0),
        ("finger_width", float("nan")),
        ("palm_thickness", "thin"),
    ],
)
def test_invalid_dimensions_name_the_field(field, value):
    with pytest.raises(ValueError, match=field):
        ParallelJawGripper(**{field: value})


def test_palm_must_carry_both_fingers():
    with pytest.raises(ValueError, match="palm_width"):
        ParallelJawGripper(max_width=0.08, palm_width=0.05)
