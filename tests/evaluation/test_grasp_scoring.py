import numpy as np
import pytest
from claimed import claimed
from scipy.spatial.transform import Rotation

from posenet.assets.procedural import make_instance
from posenet.evaluation.grasp_scoring import score_grasps
from posenet.evaluation.scoring import (
    EvaluationImage,
    TargetObject,
    associate,
)
from posenet.inference.grasp_planning import GraspLibrary, top_grasps

K = np.array([[500.0, 0.0, 319.5], [0.0, 500.0, 239.5], [0.0, 0.0, 1.0]])


@pytest.fixture(scope="module")
def scene(tmp_path_factory):
    """A mug standing on a table seen from above, and a grasp library."""
    model = make_instance("mug", 0)
    R = Rotation.from_euler("x", 120, degrees=True).as_matrix()
    t = np.array([0.0, 0.05, 0.6])
    target = TargetObject(
        1, model.obj_id, 6, R, t, model.center, model.extents, model.symmetry, True, 1.0
    )
    other = TargetObject(
        2,
        model.obj_id,
        6,
        R,
        t + [0.25, 0.0, 0.0],
        model.center,
        model.extents,
        model.symmetry,
        True,
        1.0,
    )
    image = EvaluationImage(
        0, "000000", 0, 0, K, (480, 640), (target, other), table_normal=R @ [0.0, 1.0, 0.0]
    )
    library = GraspLibrary(tmp_path_factory.mktemp("grasps"), count=150, seed=0, collision="exact")
    return model, image, library


def _score(scene, estimates, top_k=5, **kwargs):
    model, image, library = scene
    matches, _ = associate([image], estimates, "instance")
    errors = {"rotation": np.zeros(2), "translation": np.zeros(2), "add_s": np.zeros(2)}
    return score_grasps(
        [image], estimates, matches, errors, {model.obj_id: model}, library, top_k=top_k, **kwargs
    )


def test_exact_poses_keep_every_top_grasp_and_misses_count_as_failures(scene):
    model, image, library = scene
    target = image.targets[0]
    result = _score(
        scene,
        [claimed("000000", model.obj_id, 1.0, target.R, target.t)],
        draw_images=["000000"],
    )
    top = top_grasps(library.grasps(model), 5, use_plane=True)
    assert result.executed.tolist() == [len(top), 0]
    # On the true pose every top grasp keeps its CAD-frame label (holding at mu = 1.2).
    assert result.success[0, : len(top), -1].all()
    summary = result.summary()
    assert summary["success_rate"][-1] == pytest.approx(1.0)
    assert summary["precision_at_k"][-1] == pytest.approx(
        0.5 * len(top) / 5
    )  # the missed mug scores 0
    assert summary["percent_cleared"][-1] == pytest.approx(0.5)
    assert summary["grasp_sources"] == {model.name: "synthesized"}
    assert len(result.drawn["000000"]) == 1 and summary["transfer_ms_per_image"] > 0


def test_a_twenty_degree_rotation_error_lowers_grasp_success(scene):
    model, image, _ = scene
    target = image.targets[0]
    exact = _score(scene, [claimed("000000", model.obj_id, 1.0, target.R, target.t)]).summary()
    tilted = target.R @ Rotation.from_euler("z", 20, degrees=True).as_matrix()
    wrong = _score(scene, [claimed("000000", model.obj_id, 1.0, tilted, target.t)]).summary()
    assert wrong["success_rate"][-1] < exact["success_rate"][-1]


def test_grasp_scoring_refuses_bad_options(scene):
    with pytest.raises(ValueError, match="top_k"):
        _score(scene, [], top_k=0)
    with pytest.raises(ValueError, match="level"):
        _score(scene, [], level="scene")
