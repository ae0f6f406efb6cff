"""posenet.geometry.checks: one tolerance for rotations and rigid transforms everywhere."""

import math
import subprocess
import sys

import numpy as np
import pytest
import torch
import trimesh

from posenet.assets.model import ObjectModel
from posenet.geometry.boxes import box3d_iou
from posenet.geometry.checks import (
    RESULTS_ROTATION_TOLERANCE,
    RIGID_TOLERANCE,
    as_tensor,
    check_rigid_transform,
    check_rotation_matrix,
    is_rigid_transform,
    is_rotation_matrix,
    last_row_error,
    orthogonality_error,
)
from posenet.geometry.icp import icp
from posenet.geometry.rotations import from_matrix
from posenet.geometry.symmetry import Symmetry
from posenet.grasp.grasps import Grasps
from posenet.grasp.transfer import pose_matrix
from posenet.metrics.bop import BopResult
from posenet.metrics.nocs_map import NocsGroundTruth
from posenet.render.scene import PlacedObject

# Distance from the tolerance of the boundary cases: far above the rounding of the hand-built
# matrices in float64 (about 1e-16), far below the tolerance itself.
MARGIN = 1e-9


def _about_z(angle: float) -> np.ndarray:
    c, s = math.cos(angle), math.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def _stretched(deviation: float) -> np.ndarray:
    """A rotation whose first column is longer by 1 + d: R^T R - I = diag(2 d + d^2, 0, 0)."""
    d = math.sqrt(1.0 + deviation) - 1.0
    return _about_z(0.3) @ np.diag([1.0 + d, 1.0, 1.0])


def _sheared(deviation: float) -> np.ndarray:
    """A rotation times the shear e_0 e_1^T: R^T R - I = [[0, a, 0], [a, a^2, 0], [0, 0, 0]]."""
    shear = np.eye(3)
    shear[0, 1] = deviation
    return _about_z(-1.1) @ shear


def _rigid(R: np.ndarray, last_row=(0.0, 0.0, 0.0, 1.0)) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = R
    T[:3, 3] = [0.1, -0.2, 0.5]
    T[3] = last_row
    return T


BUILDERS = [_stretched, _sheared]
BACKENDS = [np.asarray, lambda a: torch.from_numpy(np.array(a))]


@pytest.mark.parametrize("build", BUILDERS)
@pytest.mark.parametrize("backend", BACKENDS, ids=["numpy", "torch"])
def test_hand_built_matrices_have_the_intended_deviation(build, backend):
    for deviation in (0.0, 3e-5, RIGID_TOLERANCE):
        assert orthogonality_error(backend(build(deviation))) == pytest.approx(deviation, abs=1e-14)


@pytest.mark.parametrize("build", BUILDERS)
@pytest.mark.parametrize("backend", BACKENDS, ids=["numpy", "torch"])
def test_rotation_tolerance_boundary(build, backend):
    inside = backend(build(RIGID_TOLERANCE - MARGIN))
    outside = backend(build(RIGID_TOLERANCE + MARGIN))
    assert is_rotation_matrix(inside)
    check_rotation_matrix(inside, "R")
    assert not is_rotation_matrix(outside)
    message = r"R: expected rotation matrices \(R\^T R = I within 0.0001\), got a deviation"
    with pytest.raises(ValueError, match=message):
        check_rotation_matrix(outside, "R")


@pytest.mark.parametrize("build", BUILDERS)
def test_rigid_transform_boundary(build):
    check_rigid_transform(_rigid(build(RIGID_TOLERANCE - MARGIN)), "T")
    with pytest.raises(ValueError, match="T: the upper-left 3x3 block is not a rotation matrix"):
        check_rigid_transform(_rigid(build(RIGID_TOLERANCE + MARGIN)), "T")


def test_last_row_boundary():
    inside = _rigid(np.eye(3), (RIGID_TOLERANCE - MARGIN, 0.0, 0.0, 1.0))
    outside = _rigid(np.eye(3), (0.0, 0.0, 0.0, 1.0 + RIGID_TOLERANCE + MARGIN))
    assert last_row_error(outside) == pytest.approx(RIGID_TOLERANCE + MARGIN, abs=1e-15)
    check_rigid_transform(inside, "T")
    with pytest.raises(ValueError, match=r"T: the last row must be \[0, 0, 0, 1\]"):
        check_rigid_transform(outside, "T")
    batch = np.stack([inside, outside])
    assert is_rigid_transform(batch[:1]) and not is_rigid_transform(batch)
    assert not is_rigid_transform(torch.from_numpy(batch))


def test_reflections_are_refused_whatever_the_tolerance():
    mirror = np.diag([1.0, 1.0, -1.0])
    assert orthogonality_error(mirror) == 0.0
    assert not is_rotation_matrix(mirror, tolerance=1.0)
    with pytest.raises(ValueError, match=r"R_est: expected rotation matrices, got a reflection"):
        check_rotation_matrix(torch.from_numpy(mirror), "R_est")
    with pytest.raises(ValueError, match="T_est: the upper-left 3x3 block.*determinant -1"):
        check_rigid_transform(_rigid(mirror), "T_est")


@pytest.mark.parametrize("dtype", [torch.float32, torch.float64])
def test_batches_and_dtypes_decide_alike(dtype):
    good = np.stack([_stretched(0.5 * RIGID_TOLERANCE), _sheared(0.9 * RIGID_TOLERANCE)])
    bad = np.stack([good[0], _stretched(2.0 * RIGID_TOLERANCE)])
    assert is_rotation_matrix(torch.from_numpy(good).to(dtype))
    assert not is_rotation_matrix(torch.from_numpy(bad).to(dtype))
    assert is_rotation_matrix(good.astype(np.float32))
    assert not is_rotation_matrix(bad.astype(np.float32))
    empty = np.zeros((0, 3, 3))
    assert orthogonality_error(empty) == 0.0 and is_rotation_matrix(empty)
    assert is_rigid_transform(torch.zeros(0, 4, 4, dtype=dtype))


def test_nan_is_never_a_rotation():
    R = np.eye(3)
    R[1, 1] = np.nan
    assert not is_rotation_matrix(R) and not is_rotation_matrix(torch.from_numpy(R))


def _box_model() -> ObjectModel:
    return ObjectModel("box", 1, trimesh.creation.box((0.1, 0.08, 0.06)))


def _cloud() -> torch.Tensor:
    return torch.from_numpy(np.random.default_rng(0).uniform(-0.05, 0.05, (40, 3)))


# Every public entry point that takes a rotation or a rigid transform, with the argument name that
# its error message starts with.
CALL_SITES = {
    "Symmetry": (lambda T: Symmetry(discrete=T[None]), r"discrete\[0\]"),
    "Grasps.transformed": (
        lambda T: Grasps(poses=np.eye(4)[None], widths=[0.05], depths=[0.02]).transformed(T),
        "T",
    ),
    "pose_matrix": (lambda T: pose_matrix(T[:3, :3], T[:3, 3]), "R, t"),
    "box3d_iou": (lambda T: box3d_iou(T, np.full(3, 0.1), np.eye(4), np.full(3, 0.1)), "pose_a"),
    "icp": (lambda T: icp(_cloud(), _cloud(), init=torch.from_numpy(T), max_iterations=1), "init"),
    "from_matrix": (lambda T: from_matrix(torch.from_numpy(T[:3, :3]), "quaternion"), "R"),
    "PlacedObject": (lambda T: PlacedObject(_box_model(), T[:3, :3], T[:3, 3], 1), "R"),
}


@pytest.mark.parametrize("site", list(CALL_SITES))
def test_every_call_site_accepts_and_refuses_the_same_transforms(site):
    call, name = CALL_SITES[site]
    # Off orthonormal by 5e-5: the symmetry check (1e-4) accepted it while the grasp check (1e-6)
    # refused it, so a symmetric pose could not be turned into grasps.
    call(_rigid(_stretched(0.5 * RIGID_TOLERANCE)))
    call(_rigid(_sheared(RIGID_TOLERANCE - MARGIN)))
    with pytest.raises(ValueError, match=rf"^{name}: "):
        call(_rigid(_sheared(RIGID_TOLERANCE + MARGIN)))
    with pytest.raises(ValueError, match=rf"^{name}: "):
        call(_rigid(np.diag([1.0, -1.0, 1.0])))


def test_symmetry_and_grasps_agree_on_the_borderline_transform():
    borderline = _rigid(_stretched(0.5 * RIGID_TOLERANCE))
    symmetry = Symmetry(discrete=borderline[None])
    assert symmetry.discrete.shape == (1, 4, 4)
    grasps = Grasps(poses=np.eye(4)[None], widths=[0.05], depths=[0.02])
    np.testing.assert_allclose(grasps.transformed(symmetry.discrete[0]).poses[0], borderline)


def test_results_records_use_the_looser_results_tolerance():
    rounded = _stretched(0.5 * RESULTS_ROTATION_TOLERANCE)
    assert not is_rotation_matrix(rounded)
    assert is_rotation_matrix(rounded, RESULTS_ROTATION_TOLERANCE)
    BopResult(scene_id=1, im_id=2, obj_id=3, score=0.5, R=rounded, t=np.zeros(3))
    R = NocsGroundTruth(5, rounded, np.array([0.0, 0.0, 1.0]), np.full(3, 0.2)).R
    assert orthogonality_error(R) < 1e-12
    with pytest.raises(ValueError, match=r"^R: expected a rotation matrix"):
        BopResult(scene_id=1, im_id=2, obj_id=3, score=0.5, R=_stretched(2e-3), t=np.zeros(3))
    with pytest.raises(ValueError, match=r"^R: expected a rotation matrix"):
        NocsGroundTruth(5, _stretched(2e-3), np.array([0.0, 0.0, 1.0]), np.full(3, 0.2))


def test_messages_name_the_argument():
    with pytest.raises(ValueError, match=r"^R_gt: expected shape \(\.\.\., 3, 3\), got \(4, 4\)"):
        check_rotation_matrix(np.eye(4), "R_gt")
    with pytest.raises(ValueError, match="^R_gt: expected finite values"):
        check_rotation_matrix(np.full((3, 3), np.inf), "R_gt")
    with pytest.raises(ValueError, match=r"^T_cam: expected a 4x4 transform, got shape \(3, 3\)"):
        check_rigid_transform(np.eye(3), "T_cam")
    with pytest.raises(ValueError, match="^T_cam: contains NaN or infinite values"):
        check_rigid_transform(np.full((4, 4), np.nan), "T_cam")
    with pytest.raises(ValueError, match=r"^T_cam: .* off the identity by 0\.0002"):
        check_rigid_transform(_rigid(_sheared(2e-4)), "T_cam")
    with pytest.raises(ValueError, match="^points: expected a numpy array or torch tensor, got"):
        as_tensor([[0.0, 0.0, 1.0]], "points")


def test_as_tensor_shares_memory_copies_read_only_and_follows_like():
    array = np.arange(6.0).reshape(2, 3)
    shared = as_tensor(array, "x")
    array[0, 0] = 7.0
    assert float(shared[0, 0]) == 7.0
    read_only = np.arange(3.0)
    read_only.setflags(write=False)
    copied = as_tensor(read_only, "x")
    assert copied.tolist() == [0.0, 1.0, 2.0] and copied.dtype == torch.float64
    tensor = torch.ones(3)
    assert as_tensor(tensor, "x") is tensor
    like = torch.zeros(1, dtype=torch.float16)
    assert as_tensor(array, "x", like=like).dtype == torch.float16


def test_importing_the_checks_does_not_import_torch():
    # The dataset generator's rendering workers import Symmetry and the camera, which import
    # these checks, and start faster without torch.
    code = "import sys, posenet.geometry.checks; assert 'torch' not in sys.modules"
    subprocess.run([sys.executable, "-c", code], check=True)


def test_nearest_rotation_is_scipys_closest_rotation_of_a_rounded_matrix():
    """scipy's from_matrix returns the rotation closest to a non-orthogonal matrix in the
    Frobenius norm (Markley's method): the independent oracle of the SVD projection."""
    from scipy.spatial.transform import Rotation

    from posenet.geometry.checks import nearest_rotation

    rotations = Rotation.random(4, random_state=0).as_matrix()
    rounded = np.round(rotations, 4).reshape(2, 2, 3, 3)
    projected = nearest_rotation(rounded)
    assert projected.shape == (2, 2, 3, 3) and projected.dtype == np.float64
    expected = Rotation.from_matrix(rounded.reshape(4, 3, 3)).as_matrix().reshape(2, 2, 3, 3)
    np.testing.assert_allclose(projected, expected, atol=1e-9)
    np.testing.assert_allclose(
        np.swapaxes(projected, -1, -2) @ projected,
        np.broadcast_to(np.eye(3), (2, 2, 3, 3)),
        atol=1e-12,
    )
