import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from posenet.grasp.grasps import FORMAT_VERSION, Grasps, check_rigid_transform, grasp_frames
from posenet.grasp.gripper import GRIPPER_PRESETS


def _labelled(count: int = 5, seed: int = 0) -> Grasps:
    rng = np.random.default_rng(seed)
    centers = rng.uniform(-0.05, 0.05, (count, 3))
    closing = rng.normal(size=(count, 3))
    approach = rng.normal(size=(count, 3))
    contacts = centers[:, None, :] + rng.normal(scale=0.01, size=(count, 2, 3))
    normals = rng.normal(size=(count, 2, 3))
    normals /= np.linalg.norm(normals, axis=-1, keepdims=True)
    return Grasps(
        poses=grasp_frames(centers, approach, closing),
        widths=rng.uniform(0.01, 0.08, count),
        depths=rng.choice([0.01, 0.02], count),
        mu_min=np.array([0.1, 0.5, np.inf, 0.3, 1.5])[:count],
        collision_object=np.array([False, False, False, True, False])[:count],
        collision_plane=np.array([False, True, False, False, False])[:count],
        empty=np.array([False, False, False, False, True])[:count],
        contacts=contacts,
        contact_normals=normals,
        gripper=GRIPPER_PRESETS["graspnet"],
    )


def test_grasp_frames_are_right_handed_with_closing_kept():
    rng = np.random.default_rng(1)
    closing = rng.normal(size=(50, 3))
    approach = rng.normal(size=(50, 3))
    poses = grasp_frames(np.zeros((50, 3)), approach, closing)
    R = poses[:, :3, :3]
    np.testing.assert_allclose(
        R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-12
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-12)
    np.testing.assert_allclose(
        R[:, :, 1], closing / np.linalg.norm(closing, axis=1, keepdims=True), atol=1e-12
    )
    # The approach keeps its direction within the plane orthogonal to the closing axis.
    assert np.all(np.sum(R[:, :, 0] * approach, axis=1) > 0)
    np.testing.assert_allclose(poses[:, 3], np.broadcast_to([0, 0, 0, 1.0], (50, 4)))


def test_grasp_frames_rejects_parallel_axes():
    with pytest.raises(ValueError, match="approach: expected directions not parallel"):
        grasp_frames(np.zeros(3), [0.0, 0.0, 2.0], [0.0, 0.0, 1.0])
    with pytest.raises(ValueError, match="closing: expected non-zero"):
        grasp_frames(np.zeros(3), [1.0, 0.0, 0.0], [0.0, 0.0, 0.0])


def test_success_matrix_follows_friction_collisions_and_emptiness():
    grasps = _labelled()
    success = grasps.success([0.2, 0.6, 2.0])
    # mu_min 0.1 holds everywhere; 0.5 collides with the plane; inf never; 0.3 collides; 1.5 empty.
    assert success.tolist() == [
        [True, True, True],
        [False, False, False],
        [False] * 3,
        [False] * 3,
        [False] * 3,
    ]
    assert grasps.success([0.6], use_plane=False)[:, 0].tolist() == [
        True,
        True,
        False,
        False,
        False,
    ]
    np.testing.assert_allclose(grasps.scores, [1.0, 0.6, 0.0, 0.8, 0.0])
    assert grasps.collision.tolist() == [False, True, False, True, False]


def test_save_load_round_trip_is_exact_and_atomic(tmp_path):
    grasps = _labelled()
    path = grasps.save(tmp_path / "sub" / "obj.npz")
    assert sorted(p.name for p in path.parent.iterdir()) == ["obj.npz"]
    loaded = Grasps.load(path)
    for name, values in _fields(grasps).items():
        np.testing.assert_array_equal(getattr(loaded, name), values)
    assert loaded.gripper == grasps.gripper
    with np.load(path) as data:
        assert str(data["format"]) == FORMAT_VERSION


def test_unlabelled_round_trip(tmp_path):
    grasps = _labelled()
    plain = Grasps(poses=grasps.poses, widths=grasps.widths, depths=grasps.depths)
    loaded = Grasps.load(plain.save(tmp_path / "plain.npz"))
    assert not loaded.labelled and loaded.gripper is None
    np.testing.assert_array_equal(loaded.poses, plain.poses)
    with pytest.raises(ValueError, match="carry no labels"):
        loaded.success()


def test_load_errors_name_the_path(tmp_path):
    missing = tmp_path / "missing.npz"
    with pytest.raises(ValueError, match="missing.npz"):
        Grasps.load(missing)
    corrupt = tmp_path / "corrupt.npz"
    corrupt.write_bytes(b"not a zip file")
    with pytest.raises(ValueError, match="corrupt.npz.*not a readable"):
        Grasps.load(corrupt)
    other = tmp_path / "other.npz"
    np.savez(other, poses=np.zeros((0, 4, 4)))
    with pytest.raises(ValueError, match="other.npz.*format"):
        Grasps.load(other)
    with pytest.raises(ValueError, match="ending in .npz"):
        _labelled().save(tmp_path / "grasps.json")


def test_transformed_moves_poses_and_contacts_and_keeps_labels():
    grasps = _labelled()
    T = np.eye(4)
    T[:3, :3] = Rotation.from_euler("xyz", [0.3, -1.0, 2.0]).as_matrix()
    T[:3, 3] = [0.1, -0.2, 0.7]
    moved = grasps.transformed(T)
    np.testing.assert_allclose(moved.centers, grasps.centers @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(moved.contacts, grasps.contacts @ T[:3, :3].T + T[:3, 3], atol=1e-12)
    np.testing.assert_allclose(
        moved.contact_normals, grasps.contact_normals @ T[:3, :3].T, atol=1e-12
    )
    np.testing.assert_array_equal(moved.success(), grasps.success())
    back = moved.transformed(np.linalg.inv(T))
    np.testing.assert_allclose(back.poses, grasps.poses, atol=1e-12)
    with pytest.raises(ValueError, match="T: the upper-left 3x3 block is not a rotation"):
        grasps.transformed(np.diag([2.0, 1.0, 1.0, 1.0]))


def test_indexing_and_concatenation():
    grasps = _labelled()
    picked = grasps[np.array([True, False, True, False, False])]
    assert len(picked) == 2 and picked.mu_min.tolist() == [0.1, np.inf]
    assert len(grasps[1]) == 1 and len(grasps[1:4]) == 3
    both = Grasps.concatenate([grasps, picked])
    assert len(both) == 7 and both.gripper == grasps.gripper
    assert len(Grasps.empty_batch()) == 0
    with pytest.raises(ValueError, match="boolean mask of shape"):
        grasps[np.array([True, False])]


def test_constructor_validates_shapes_and_labels():
    grasps = _labelled()
    with pytest.raises(ValueError, match=r"poses: expected shape \(G, 4, 4\)"):
        Grasps(poses=np.zeros((3, 3, 3)), widths=np.ones(3), depths=np.ones(3))
    with pytest.raises(ValueError, match=r"widths: expected shape \(5,\)"):
        Grasps(poses=grasps.poses, widths=np.ones(4), depths=grasps.depths)
    with pytest.raises(ValueError, match="widths: expected positive"):
        Grasps(poses=grasps.poses, widths=np.zeros(5), depths=grasps.depths)
    with pytest.raises(ValueError, match="labels: either all.*missing"):
        Grasps(poses=grasps.poses, widths=grasps.widths, depths=grasps.depths, mu_min=grasps.mu_min)
    with pytest.raises(ValueError, match="mu_min"):
        Grasps(**{**_fields(grasps), "mu_min": np.full(5, np.nan)})


def _fields(grasps: Grasps) -> dict:
    names = (
        "poses",
        "widths",
        "depths",
        "mu_min",
        "collision_object",
        "collision_plane",
        "empty",
        "contacts",
        "contact_normals",
    )
    return {name: getattr(grasps, name) for name in names}


def test_check_rigid_transform():
    assert check_rigid_transform(np.eye(4), "T").dtype == np.float64
    bad = np.eye(4)
    bad[3, 0] = 1.0
    with pytest.raises(ValueError, match="T_est: the last row"):
        check_rigid_transform(bad, "T_est")
    with pytest.raises(ValueError, match="T: expected a 4x4"):
        check_rigid_transform(np.eye(3), "T")
