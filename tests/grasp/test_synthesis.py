import warnings

import numpy as np
import pytest
import trimesh
from trimesh.collision import CollisionManager

from posenet.assets.procedural import make_instance
from posenet.grasp.collision import SupportPlane
from posenet.grasp.labelling import label_grasps
from posenet.grasp.synthesis import synthesize_grasps
from posenet.grasp.target import GraspTarget


@pytest.fixture(scope="module")
def box_grasps(box_target):
    return synthesize_grasps(box_target, 300, seed=0)


def test_same_seed_same_grasps_other_seed_other_grasps(box_target, box_grasps):
    again = synthesize_grasps(box_target, 300, seed=0)
    np.testing.assert_array_equal(again.poses, box_grasps.poses)
    np.testing.assert_array_equal(again.widths, box_grasps.widths)
    np.testing.assert_array_equal(again.mu_min, box_grasps.mu_min)
    other = synthesize_grasps(box_target, 50, seed=1)
    assert not np.allclose(other.poses, box_grasps.poses[:50])


def test_candidates_are_valid_grasps(box_grasps):
    g = box_grasps
    assert len(g) == 300 and g.labelled
    R = g.poses[:, :3, :3]
    np.testing.assert_allclose(
        R.transpose(0, 2, 1) @ R, np.broadcast_to(np.eye(3), R.shape), atol=1e-9
    )
    np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=1e-9)
    assert np.all(g.widths <= g.gripper.max_width + 1e-12) and np.all(g.widths > 0)
    assert set(np.unique(g.depths)) <= {0.01, 0.02, 0.03, 0.04}
    # Re-cast contacts sit on the surface and span at most the opening.
    found = np.isfinite(g.mu_min)
    assert found.mean() > 0.95
    distance = trimesh.proximity.closest_point(
        trimesh.creation.box(extents=(0.04, 0.06, 0.03)), g.contacts[found].reshape(-1, 3)
    )[1]
    assert distance.max() < 1e-6
    assert np.all(
        np.linalg.norm(g.contacts[found, 1] - g.contacts[found, 0], axis=1)
        <= g.widths[found] + 1e-9
    )


def test_box_grasps_across_parallel_faces_need_at_most_the_sampling_friction(box_grasps):
    # A ray leaving a face within the sampling cone (half-angle arctan 0.5) and exiting the
    # parallel face meets both normals at the same angle: mu_min = tan(angle) <= 0.5. Rays that
    # exit through a side face need more.
    normals = box_grasps.contact_normals
    parallel_faces = np.sum(normals[:, 0] * normals[:, 1], axis=1) < -1 + 1e-9
    assert parallel_faces.mean() > 0.5
    assert np.all(box_grasps.mu_min[parallel_faces] <= 0.5 + 1e-9)
    assert np.all(box_grasps.mu_min[~parallel_faces] > 0.5)
    assert np.sum(box_grasps.mu_min < 0.1) > 5
    success = box_grasps.success()
    assert success[:, -1].any()
    # Success is monotone in friction.
    assert np.all(success[:, 1:] >= success[:, :-1])


def test_labels_are_reproduced_by_relabelling(box_target, box_grasps):
    plane = SupportPlane.below(box_target.mesh)
    again = label_grasps(box_target, box_grasps, plane=plane)
    np.testing.assert_array_equal(again.mu_min, box_grasps.mu_min)
    np.testing.assert_array_equal(again.collision_object, box_grasps.collision_object)
    np.testing.assert_array_equal(again.collision_plane, box_grasps.collision_plane)
    np.testing.assert_array_equal(again.empty, box_grasps.empty)


def test_topdown_grasps_approach_along_minus_up(box_target):
    up = np.array([0.0, 0.0, 1.0])
    g = synthesize_grasps(box_target, 200, mode="topdown", up=up, seed=2)
    assert len(g) == 200
    np.testing.assert_allclose(g.approach, np.broadcast_to(-up, (200, 3)), atol=1e-12)
    np.testing.assert_allclose(g.closing @ up, 0.0, atol=1e-12)
    # Tabletop: the support plane touches the box's bottom at z = -1.5 cm; the palm of a top-down
    # grasp never reaches it, a fingertip may.
    assert g.success().any()


def _palm_in_box(box_mesh, grasps, depths) -> np.ndarray:
    # Oracle: python-fcl on the palm box alone (no dense sample), for each grasp at ``depths``.
    manager = CollisionManager()
    manager.add_object("box", box_mesh)
    result = np.zeros(len(grasps), bool)
    for g in range(len(grasps)):
        box, offset = grasps.gripper.boxes(grasps.widths[g], depths[g])[2]
        result[g] = manager.in_collision_single(box, grasps.poses[g] @ offset)
    return result


def test_depth_keeps_the_palm_out_of_the_object_where_some_depth_can(box_mesh, box_target):
    # With 4.5 cm fingers the palm sits 4.5 cm - depth behind the contacts; across the 3 cm side
    # of the box a 4 cm depth puts it 5 mm behind them, inside. Wherever one of the depths keeps
    # the palm outside the box, the drawn depth must be one of those.
    grasps = synthesize_grasps(box_target, 120, seed=3, plane=None)
    depths = (0.01, 0.02, 0.03, 0.04)
    inside = np.stack(
        [_palm_in_box(box_mesh, grasps, np.full(len(grasps), d)) for d in depths], axis=1
    )
    clearable = ~inside.all(axis=1)
    assert 0.3 < clearable.mean() < 1.0
    drawn_inside = _palm_in_box(box_mesh, grasps, grasps.depths)
    assert drawn_inside[clearable].mean() <= 0.02
    # Where a depth clears, the drawn depth is spread over the clearing ones, not always the
    # shallowest.
    assert len(np.unique(grasps.depths[clearable])) >= 2


def test_a_good_share_of_box_candidates_succeeds():
    # Floors for the 4 x 6 x 3 cm box, free-floating (plane=None). About half the 6-DOF
    # candidates are in force closure at mu = 0.4 (the cone of half-angle arctan 0.5 holds 68%
    # of its rays within arctan 0.4 of the normal, and about 64% of them leave by the parallel
    # face; measured 49%). The palm can be kept out of the box for about 60% of them: the
    # fingers reach 4.5 cm - 1 cm = 3.5 cm behind the contacts at the shallowest depth, while
    # the box's cross-sections reach up to 6.7 cm behind off-centre contacts. Expected about
    # 0.3; before depths were drawn with the palm in view, 14%. Top-down candidates are
    # horizontal pinches from above, 66% in force closure, clearable above about 2.5 cm height:
    # expected about 0.37, before 21%.
    box = GraspTarget(trimesh.creation.box(extents=(0.04, 0.06, 0.03)), seed=1)
    six_dof = synthesize_grasps(box, 300, seed=11, plane=None)
    top_down = synthesize_grasps(box, 300, mode="topdown", seed=11, plane=None)
    assert six_dof.success([0.4]).mean() >= 0.25
    assert top_down.success([0.4]).mean() >= 0.3


def test_procedural_mug_topdown_has_successful_grasps():
    mug = make_instance("mug", 0)
    g = synthesize_grasps(mug, 200, mode="topdown", seed=0)
    assert len(g) == 200 and g.success()[:, -1].mean() > 0.05


def test_object_wider_than_the_gripper_gives_no_candidates():
    # Every chord of a 30 cm ball within the sampling cone is longer than 27 cm.
    big = trimesh.creation.icosphere(subdivisions=2, radius=0.15)
    with pytest.warns(UserWarning, match="no antipodal pair"):
        g = synthesize_grasps(big, 50, seed=0, max_rounds=2)
    assert len(g) == 0 and g.labelled


def test_graspnet_gripper_preset_is_accepted(box_target):
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        g = synthesize_grasps(box_target, 50, gripper="graspnet", seed=0, collision="exact")
    assert g.gripper.name == "graspnet" and len(g) == 50


@pytest.mark.parametrize(
    "kwargs, match",
    [
        ({"num_candidates": 0}, "num_candidates"),
        ({"mode": "4dof"}, r"mode: unknown '4dof'.*\['6dof', 'topdown'\]"),
        ({"depths": (0.02, 0.05)}, "depths: expected depths below the finger length"),
        ({"gripper": {"finger_lenght": 0.05}}, "unknown field"),
        ({"cone_friction": 0.0}, "cone_friction"),
        ({"plane": "table"}, "plane: unknown 'table'"),
        (
            {"collision": "approximate"},
            r"collision: unknown method 'approximate'.*\['exact', 'fast'\]",
        ),
    ],
)
def test_bad_arguments(box_target, kwargs, match):
    with pytest.raises(ValueError, match=match):
        synthesize_grasps(box_target, **{"num_candidates": 10, **kwargs})


def test_empty_mesh_is_rejected():
    with pytest.raises(ValueError, match="model: the mesh is empty"):
        synthesize_grasps(trimesh.Trimesh(), 10)
    with pytest.raises(ValueError, match="model: expected an ObjectModel"):
        synthesize_grasps(np.zeros((10, 3)), 10)
    with pytest.raises(ValueError, match="point_spacing"):
        GraspTarget(trimesh.creation.box(), point_spacing=0.0)
