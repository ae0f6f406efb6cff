"""Meshes in the wrong unit and degenerate meshes are refused when imported, naming the file.

Issue 18, item 4: a millimetre mesh read as metres (a 100 m object) or a metre mesh declared in
millimetres used to be accepted and never show in a scene; a zero-area mesh likewise.
"""

from __future__ import annotations

import json

import numpy as np
import pytest
import trimesh

from posenet.assets.mesh_import import (
    PLAUSIBLE_DIAGONAL,
    MeshFileError,
    load_bop_models,
    load_mesh,
    load_mesh_folder,
    write_bop_models,
)
from posenet.assets.model import ObjectModel
from posenet.geometry.symmetry import Symmetry

# A mug-sized box, 60 x 80 x 120 mm: diagonal sqrt(60^2 + 80^2 + 120^2) = 156.2 mm.
MUG_BOX_MM = (60.0, 80.0, 120.0)
MUG_DIAGONAL_M = float(np.sqrt(60.0**2 + 80.0**2 + 120.0**2)) / 1000.0


def _mug_box(path, scale_to_file_unit: float):
    trimesh.creation.box(extents=np.array(MUG_BOX_MM) / 1000.0 * scale_to_file_unit).export(path)
    return path


def test_a_millimetre_mesh_read_as_metres_names_the_file_and_the_unit(tmp_path):
    path = _mug_box(tmp_path / "mug_mm.ply", 1000.0)
    with pytest.raises(MeshFileError) as info:
        load_mesh(path, unit="m")
    message = str(info.value)
    assert str(path) in message and "156 m" in message
    assert "looks like millimetres" in message and "dataset.models.unit=mm" in message
    # The unit it names is the one that loads it at its true size.
    model = load_mesh(path, unit="mm")
    np.testing.assert_allclose(np.linalg.norm(model.extents), MUG_DIAGONAL_M, rtol=1e-6)


def test_a_metre_mesh_declared_in_millimetres_is_refused(tmp_path):
    path = _mug_box(tmp_path / "mug_m.obj", 1.0)
    with pytest.raises(MeshFileError, match=r"mug_m.obj.*0\.000156 m.*looks like metres.*unit=m\)"):
        load_mesh(path, unit="mm")
    with pytest.raises(MeshFileError, match="mug_m.obj.*looks like metres"):
        load_mesh(path, unit=0.001)


def test_bounds_of_plausible_sizes(tmp_path):
    low, high = PLAUSIBLE_DIAGONAL
    assert (low, high) == (0.005, 3.0)
    # A cube of edge a has diagonal a * sqrt(3): just inside and just outside each bound.
    for diagonal, accepted in [(0.0051, True), (0.0049, False), (2.99, True), (3.01, False)]:
        path = tmp_path / f"cube_{diagonal}.stl"
        trimesh.creation.box(extents=[diagonal / np.sqrt(3.0)] * 3).export(path)
        if accepted:
            assert np.linalg.norm(load_mesh(path).extents) == pytest.approx(diagonal, rel=1e-5)
        else:
            with pytest.raises(MeshFileError, match="outside the 0.005 to 3 m"):
                load_mesh(path)
    # Too large in every unit: no unit is suggested.
    trimesh.creation.box(extents=[1e7] * 3).export(tmp_path / "huge.ply")
    with pytest.raises(MeshFileError, match="no unit of m, cm, mm"):
        load_mesh(tmp_path / "huge.ply")


def test_a_folder_names_the_file_in_the_wrong_unit(tmp_path):
    _mug_box(tmp_path / "a_good.ply", 1.0)
    _mug_box(tmp_path / "b_millimetres.ply", 1000.0)
    with pytest.raises(MeshFileError, match="b_millimetres.ply.*looks like millimetres"):
        load_mesh_folder(tmp_path)


@pytest.mark.parametrize(
    ("text", "problem"),
    [
        # Three collinear vertices: a triangle of zero area.
        ("v 0 0 0\nv 0.1 0 0\nv 0.2 0 0\nf 1 2 3\n", "zero area"),
        # A square tilted about x: flat in no axis-aligned direction, still flat.
        (
            "v 0 0 0\nv 0.1 0 0\nv 0.1 0.07 0.07\nv 0 0.07 0.07\nf 1 2 3\nf 1 3 4\n",
            "flat",
        ),
    ],
)
def test_zero_area_and_flat_meshes_are_refused(tmp_path, text, problem):
    path = tmp_path / "degenerate.obj"
    path.write_text(text)
    with pytest.raises(MeshFileError, match=f"degenerate.obj: is degenerate: .*{problem}"):
        load_mesh(path)


def test_a_bop_folder_in_metres_is_refused(tmp_path):
    # models_info.json without sizes: only the plausibility check can see the unit mistake.
    model = ObjectModel(
        "obj_000001", 1, trimesh.creation.box(extents=(0.06, 0.08, 0.12)), Symmetry.none()
    )
    write_bop_models([model], tmp_path)
    trimesh.creation.box(extents=(0.06, 0.08, 0.12)).export(tmp_path / "obj_000001.ply")
    (tmp_path / "models_info.json").write_text(json.dumps({"1": {}}))
    with pytest.raises(MeshFileError, match="obj_000001.ply.*looks like metres.*millimetres"):
        load_bop_models(tmp_path)


def test_generation_refuses_before_writing_and_the_corrected_rerun_works(tmp_path):
    from posenet.data.generate import generate_dataset, load_dataset_config

    folder = tmp_path / "meshes"
    folder.mkdir()
    _mug_box(folder / "box.ply", 1000.0)  # millimetres
    trimesh.creation.capsule(height=60.0, radius=30.0).export(folder / "capsule.obj")
    config = load_dataset_config("meshes", mesh_dir=str(folder))
    config.update(
        image_size=[48, 64],
        camera={"fx": 57.75, "fy": 57.75, "cx": 31.5, "cy": 23.5},
        scene={**config["scene"], "min_visible_pixels": 5, "num_objects": [1, 2]},
    )
    out = tmp_path / "dataset"
    with pytest.raises(ValueError, match="box.ply.*dataset.models.unit=mm"):
        generate_dataset(config, out, num_scenes=1, progress=False)
    # Nothing of a dataset was written, so the rerun with the right unit is not blocked.
    assert not out.exists() or not any(out.iterdir())
    config["models"]["unit"] = "mm"
    root = generate_dataset(config, out, num_scenes=1, progress=False)
    models = json.loads((root / "models" / "models.json").read_text())["models"]
    assert [m["name"] for m in models] == ["box", "capsule"]
