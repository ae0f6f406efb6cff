import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from posenet.inference.refinement import model_surface_samples, refine_with_icp

BOX = trimesh.creation.box((0.12, 0.08, 0.06))


def _visible_view(R, t, count=3000, seed=0):
    """Surface points facing the camera (a partial view, as depth sees the object)."""
    points, faces = trimesh.sample.sample_surface(BOX, count, seed=seed)
    normals = BOX.face_normals[faces] @ R.T
    camera = points @ R.T + t
    facing = np.einsum("ij,ij->i", normals, camera) < 0
    return camera[facing]


def _errors(R, t, R_gt, t_gt):
    return np.degrees(Rotation.from_matrix(R.T @ R_gt).magnitude()), np.linalg.norm(t - t_gt)


def test_model_samples_lie_on_the_surface_with_unit_face_normals():
    points, normals = model_surface_samples(BOX, 500, seed=2)
    assert points.shape == normals.shape == (500, 3)
    np.testing.assert_allclose(np.abs(points).max(0), [0.06, 0.04, 0.03], atol=1e-12)
    np.testing.assert_allclose(np.linalg.norm(normals, axis=1), 1.0)
    on_face = np.isclose(np.abs(points), [0.06, 0.04, 0.03], atol=1e-9)
    np.testing.assert_array_equal(on_face, np.abs(normals) > 0.5)
    np.testing.assert_array_equal(points, model_surface_samples(BOX, 500, seed=2)[0])


@pytest.mark.parametrize("method", ["point_to_plane", "point_to_point"])
def test_icp_improves_perturbed_poses_of_a_batch(method):
    rng = np.random.default_rng(0)
    R_gt = Rotation.random(3, random_state=1).as_matrix()
    t_gt = np.array([[0.0, 0.0, 0.7], [0.1, -0.05, 0.9], [-0.1, 0.05, 0.6]])
    R0 = Rotation.from_rotvec(rng.normal(0, 0.04, (3, 3))).as_matrix() @ R_gt
    t0 = t_gt + rng.normal(0, 0.005, (3, 3))
    observed = [_visible_view(R_gt[b], t_gt[b], seed=b) for b in range(3)]
    surface, normals = model_surface_samples(BOX, 4000, seed=0)
    result = refine_with_icp(R0, t0, observed, [surface] * 3, [normals] * 3, method=method)
    assert result.accepted.all() and result.notes == (None, None, None)
    for b in range(3):
        before = _errors(R0[b], t0[b], R_gt[b], t_gt[b])
        after = _errors(result.R[b], result.t[b], R_gt[b], t_gt[b])
        assert after[0] < 0.25 * before[0] and after[1] < 0.25 * before[1]
        assert after[0] < 0.5 and after[1] < 1e-3
    assert result.fitness.min() > 0.95


def test_refinements_without_support_keep_the_initial_pose_and_say_why():
    R_gt, t_gt = np.eye(3), np.array([0.0, 0.0, 0.7])
    surface, normals = model_surface_samples(BOX, 2000, seed=0)
    far = _visible_view(R_gt, t_gt) + np.array([0.0, 0.0, 0.3])  # the depth shows something else
    R0, t0 = np.stack([R_gt, R_gt]), np.stack([t_gt, t_gt])
    result = refine_with_icp(R0, t0, [far, far[:3]], [surface] * 2, [normals] * 2)
    assert not result.accepted.any()
    assert (
        "below min_fitness" in result.notes[0]
        and "too few observed depth points" in result.notes[1]
    )
    np.testing.assert_array_equal(result.R, R0)
    np.testing.assert_array_equal(result.t, t0)


def test_refinement_refuses_failed_initial_poses_and_bad_options():
    surface, normals = model_surface_samples(BOX, 100)
    with pytest.raises(ValueError, match="finite initial poses"):
        refine_with_icp(
            np.full((1, 3, 3), np.nan), np.zeros((1, 3)), [surface], [surface], [normals]
        )
    with pytest.raises(ValueError, match="method"):
        refine_with_icp(
            np.eye(3)[None], np.zeros((1, 3)), [surface], [surface], [normals], method="magic"
        )
    with pytest.raises(ValueError, match="observed: expected 1 clouds"):
        refine_with_icp(np.eye(3)[None], np.zeros((1, 3)), [], [surface], [normals])
