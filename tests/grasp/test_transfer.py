import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from posenet.assets.model import ObjectModel
from posenet.grasp.evaluation import relabel_executed_grasps
from posenet.grasp.synthesis import synthesize_grasps
from posenet.grasp.transfer import (
    category_grasps_to_camera,
    grasps_to_base,
    grasps_to_camera,
    pose_matrix,
)


@pytest.fixture(scope="module")
def shape_and_grasps(asymmetric_mesh):
    shape = ObjectModel(
        name="shape", obj_id=1, mesh=asymmetric_mesh.copy().apply_translation([0.01, -0.02, 0.005])
    )
    return shape, synthesize_grasps(shape, 150, seed=0, plane=None)


def test_grasps_to_camera_applies_x_equals_R_p_plus_t(shape_and_grasps):
    _, grasps = shape_and_grasps
    rotation = Rotation.from_euler("zyx", [0.4, -0.9, 2.1])
    R, t = rotation.as_matrix(), np.array([0.05, -0.03, 0.7])
    cam = grasps_to_camera(grasps, R, t)
    np.testing.assert_allclose(cam.centers, rotation.apply(grasps.centers) + t, atol=1e-12)
    composed = (rotation * Rotation.from_matrix(grasps.poses[:, :3, :3])).as_matrix()
    np.testing.assert_allclose(cam.poses[:, :3, :3], composed, atol=1e-12)
    found = np.isfinite(grasps.mu_min)
    np.testing.assert_allclose(
        cam.contacts[found],
        rotation.apply(grasps.contacts[found].reshape(-1, 3)).reshape(-1, 2, 3) + t,
        atol=1e-12,
    )
    np.testing.assert_array_equal(cam.mu_min, grasps.mu_min)
    np.testing.assert_array_equal(cam.success(), grasps.success())
    np.testing.assert_array_equal(cam.widths, grasps.widths)


def test_grasps_to_base_composes_with_the_extrinsics(shape_and_grasps, random_pose):
    _, grasps = shape_and_grasps
    T_cam_obj, T_base_cam = random_pose(1), random_pose(2, distance=1.0)
    base = grasps_to_base(grasps_to_camera(grasps, T_cam_obj[:3, :3], T_cam_obj[:3, 3]), T_base_cam)
    np.testing.assert_allclose(base.poses, T_base_cam @ T_cam_obj @ grasps.poses, atol=1e-12)


def test_category_transfer_scales_positions_and_widths_not_the_gripper(
    shape_and_grasps, random_pose
):
    shape, grasps = shape_and_grasps
    for k in (0.8, 1.3):
        # The instance is the category shape scaled by k about its box centre, then shifted.
        instance_mesh = (
            shape.mesh.copy()
            .apply_translation(-shape.center)
            .apply_scale(k)
            .apply_translation([0.02, 0.0, -0.01])
        )
        instance = ObjectModel(name="instance", obj_id=2, mesh=instance_mesh)
        T = random_pose(3)
        scale, R, t_nocs = instance.nocs_pose(T[:3, :3], T[:3, 3])
        assert scale == pytest.approx(k * shape.diagonal)
        cam, fits = category_grasps_to_camera(grasps, shape, scale, R, t_nocs)
        # The centre of each grasp is the corresponding instance point, posed.
        instance_points = k * (grasps.centers - shape.center) + instance.center
        np.testing.assert_allclose(
            cam.centers, instance_points @ T[:3, :3].T + T[:3, 3], atol=1e-12
        )
        np.testing.assert_allclose(
            cam.poses[:, :3, :3], T[:3, :3] @ grasps.poses[:, :3, :3], atol=1e-12
        )
        np.testing.assert_allclose(cam.widths, k * grasps.widths)
        np.testing.assert_array_equal(cam.depths, grasps.depths)
        np.testing.assert_array_equal(fits, k * grasps.widths <= grasps.gripper.max_width)
        assert not cam.labelled
        # Friction angles survive a uniform scaling: re-cast on the instance, mu_min is kept.
        relabelled = relabel_executed_grasps(instance, cam, T, collision="fast")
        same = np.isclose(relabelled.mu_min, grasps.mu_min, rtol=1e-6) | (
            np.isinf(relabelled.mu_min) & np.isinf(grasps.mu_min)
        )
        assert same.all()
    assert not fits.all()


def test_bad_inputs(shape_and_grasps):
    shape, grasps = shape_and_grasps
    with pytest.raises(ValueError, match="R, t: the upper-left 3x3 block is not a rotation"):
        grasps_to_camera(grasps, np.diag([1.0, 1.0, -1.0]), np.zeros(3))
    with pytest.raises(ValueError, match=r"t: expected shape \(3,\)"):
        pose_matrix(np.eye(3), np.zeros(2))
    with pytest.raises(ValueError, match="scale: expected a positive"):
        category_grasps_to_camera(grasps, shape, 0.0, np.eye(3), np.zeros(3))
    with pytest.raises(ValueError, match="shape: expected an ObjectModel"):
        category_grasps_to_camera(grasps, trimesh.creation.box(), 1.0, np.eye(3), np.zeros(3))
