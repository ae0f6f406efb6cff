import json

import numpy as np
import pytest
import trimesh

from posenet.assets.mesh_import import write_bop_models
from posenet.assets.model import ObjectModel
from posenet.grasp.annotate import INDEX_FILE, main
from posenet.grasp.grasps import FORMAT_VERSION, Grasps

QUIET = ["num_candidates=40", "progress=false"]


def _mesh_folder(folder, names):
    folder.mkdir()
    shapes = {
        "obj_000003": trimesh.creation.box(extents=(0.04, 0.05, 0.03)),
        "obj_000007": trimesh.creation.capsule(0.04, 0.02),
    }
    for name in names:
        shapes[name].export(folder / f"{name}.obj")
    return folder


def test_mesh_folder_annotations_sit_next_to_the_meshes(tmp_path):
    folder = _mesh_folder(tmp_path / "meshes", ["obj_000003", "obj_000007"])
    index_path = main(["source=mesh_dir", f"path={folder}", "seed=3", *QUIET])
    assert index_path == folder / "grasps" / INDEX_FILE
    index = json.loads(index_path.read_text())
    assert index["format"] == FORMAT_VERSION and index["seed"] == 3 and index["mu_grid"][0] == 0.2
    assert sorted(index["models"]) == ["obj_000003", "obj_000007"]
    for entry in index["models"].values():
        grasps = Grasps.load(index_path.parent / entry["file"])
        assert len(grasps) == entry["count"] == 40 and grasps.labelled
        np.testing.assert_allclose(entry["success_rate"], grasps.success().mean(axis=0))
        assert grasps.gripper.to_dict() == index["gripper"]
    assert not [p for p in index_path.parent.iterdir() if p.name.endswith(".tmp")]
    # A model's grasps depend on the seed and its obj_id, not on the other models of the run.
    alone = _mesh_folder(tmp_path / "alone", ["obj_000007"])
    main(["source=mesh_dir", f"path={alone}", "seed=3", *QUIET])
    np.testing.assert_array_equal(
        Grasps.load(alone / "grasps" / "obj_000007.npz").poses,
        Grasps.load(folder / "grasps" / "obj_000007.npz").poses,
    )


def test_bop_models_folder(tmp_path):
    model = ObjectModel(
        name="obj_000001", obj_id=1, mesh=trimesh.creation.cylinder(radius=0.025, height=0.06)
    )
    write_bop_models([model], tmp_path / "models")
    out = tmp_path / "labels"
    index_path = main(
        [
            "source=bop_models",
            f"path={tmp_path / 'models'}",
            f"out={out}",
            "mode=topdown",
            "up=[0,0,1]",
            *QUIET,
        ]
    )
    index = json.loads(index_path.read_text())
    assert index["models"]["obj_000001"]["obj_id"] == 1 and index["up"] == [0.0, 0.0, 1.0]
    grasps = Grasps.load(out / "obj_000001.npz")
    np.testing.assert_allclose(
        grasps.approach, np.broadcast_to([0.0, 0.0, -1.0], (40, 3)), atol=1e-12
    )


def test_procedural_categories(tmp_path):
    index_path = main(
        ["source=procedural", f"out={tmp_path}", "categories=[can]", "count=1", *QUIET]
    )
    index = json.loads(index_path.read_text())
    assert (
        list(index["models"]) == ["can_0000"] and index["models"]["can_0000"]["category"] == "can"
    )
    assert len(Grasps.load(tmp_path / "can_0000.npz")) == 40


@pytest.mark.parametrize(
    "argv, match",
    [
        (
            ["source=procedural", "out=x", "num_candidate=5"],
            r"unknown key 'num_candidate'.*num_candidates",
        ),
        (["source=shapenet", "path=x"], r"source: unknown 'shapenet'.*procedural"),
        (["source=mesh_dir"], "path: required"),
        (["source=procedural"], "out: required"),
        (["source=procedural", "out=x", "seed=abc"], "arguments"),
        (["verbose"], "expected key=value"),
    ],
)
def test_bad_arguments(argv, match):
    with pytest.raises(ValueError, match=match):
        main(argv)


def test_missing_folder_names_the_path(tmp_path):
    with pytest.raises(ValueError, match="nowhere"):
        main(["source=mesh_dir", f"path={tmp_path / 'nowhere'}", *QUIET])
