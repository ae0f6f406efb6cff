import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from posenet.assets.model import ObjectModel
from posenet.grasp.annotate import annotate_models
from posenet.grasp.evaluation import _rotation_angles
from posenet.grasp.grasps import Grasps
from posenet.grasp.transfer import category_grasps_to_camera, pose_matrix
from posenet.inference.grasp_planning import GraspLibrary, plan_grasps, top_grasps

BOX = ObjectModel("box", 3, trimesh.creation.box((0.05, 0.07, 0.04)), category="can")


@pytest.fixture(scope="module")
def library(tmp_path_factory):
    return GraspLibrary(tmp_path_factory.mktemp("grasps"), count=80, seed=1, collision="fast")


def test_synthesized_grasps_are_cached_and_read_back_without_synthesis(library, monkeypatch):
    grasps = library.grasps(BOX)
    assert library.cache_path(BOX).is_file() and library.source(BOX) == "synthesized"
    assert grasps.labelled and 0 < len(grasps) <= 80

    def refuse(*args, **kwargs):
        raise AssertionError("synthesized again instead of reading the cache")

    monkeypatch.setattr("posenet.inference.grasp_planning.synthesize_grasps", refuse)
    again = GraspLibrary(library.directory, count=80, seed=1, collision="fast").grasps(BOX)
    np.testing.assert_array_equal(again.poses, grasps.poses)
    np.testing.assert_array_equal(again.mu_min, grasps.mu_min)


def test_annotations_of_the_annotation_tool_are_preferred(tmp_path, monkeypatch):
    annotate_models([BOX], tmp_path, num_candidates=30, seed=5, progress=False)
    monkeypatch.setattr("posenet.inference.grasp_planning.synthesize_grasps", None)
    library = GraspLibrary(tmp_path, count=999)
    assert library.source(BOX) == "annotation"
    np.testing.assert_array_equal(
        library.grasps(BOX).poses, Grasps.load(tmp_path / "box.npz").poses
    )


def test_top_grasps_hold_in_the_cad_frame_are_ranked_and_spread(library):
    grasps = library.grasps(BOX)
    top = top_grasps(grasps, 5)
    assert 0 < len(top) <= 5
    assert top.success([1.2], use_plane=False).all()
    assert np.all(np.diff(top.scores) <= 1e-12)
    for i in range(len(top)):
        near = np.linalg.norm(top.poses[i + 1 :, :3, 3] - top.poses[i, :3, 3], axis=1) < 0.03
        similar = _rotation_angles(top.poses[i, :3, :3], top.poses[i + 1 :, :3, :3]) < np.radians(
            30
        )
        assert not (near & similar).any()  # GraspNet's NMS
    with pytest.raises(ValueError, match="k: expected a positive integer"):
        top_grasps(grasps, 0)


def test_planning_moves_grasps_through_rigid_and_similarity_poses(library):
    grasps = top_grasps(library.grasps(BOX), 4)
    R = Rotation.random(random_state=2).as_matrix()
    t = np.array([0.1, 0.0, 0.7])
    planned, fits = plan_grasps(grasps, R, t)
    np.testing.assert_allclose(planned.poses, pose_matrix(R, t) @ grasps.poses)
    assert fits.all()
    scaled, scaled_fits = plan_grasps(
        grasps, R, t, scale=0.5 * BOX.diagonal, level="category", shape=BOX
    )
    expected, expected_fits = category_grasps_to_camera(grasps, BOX, 0.5 * BOX.diagonal, R, t)
    np.testing.assert_allclose(scaled.poses, expected.poses)
    np.testing.assert_allclose(scaled.widths, 0.5 * grasps.widths)
    np.testing.assert_array_equal(scaled_fits, expected_fits)
    with pytest.raises(ValueError, match="failed estimate"):
        plan_grasps(grasps, np.full((3, 3), np.nan), t)
    with pytest.raises(ValueError, match="shape: category-level planning"):
        plan_grasps(grasps, R, t, level="category")
