"""Mesh files, mesh folders and BOP models folders: formats, units, round trips and errors."""

from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np
import pytest
import trimesh
from scipy.spatial.distance import pdist

from posenet.assets.mesh_import import (
    BOP_INFO_FILE,
    MESH_SUFFIXES,
    MeshFileError,
    MissingMeshFileError,
    load_bop_models,
    load_mesh,
    load_mesh_folder,
    metres_per_unit,
    write_bop_models,
)
from posenet.assets.model import ObjectModel
from posenet.assets.procedural import make_instance
from posenet.geometry.symmetry import Symmetry

# An off-centre box in metres: 10 x 20 x 30 cm around (0.05, 0.0, 0.02).
BOX_EXTENTS = np.array([0.1, 0.2, 0.3])
BOX_CENTER = np.array([0.05, 0.0, 0.02])


def _box(scale: float = 1.0) -> trimesh.Trimesh:
    box = trimesh.creation.box(extents=BOX_EXTENTS)
    box.apply_translation(BOX_CENTER)
    box.apply_scale(scale)
    return box


def _write(mesh_or_scene, path: Path) -> Path:
    if path.suffix == ".gltf":
        for name, data in trimesh.exchange.gltf.export_gltf(trimesh.Scene(mesh_or_scene)).items():
            (
                path.parent / (path.stem + "_" + name if name != "model.gltf" else path.name)
            ).write_bytes(data)
        # The exporter names the buffers for model.gltf; point the file at the renamed buffers.
        spec = json.loads(path.read_text())
        for buffer in spec["buffers"]:
            buffer["uri"] = path.stem + "_" + buffer["uri"]
        path.write_text(json.dumps(spec))
    else:
        mesh_or_scene.export(path)
    return path


# ----------------------------------------------------------------------------- formats and units
@pytest.mark.parametrize("suffix", MESH_SUFFIXES)
def test_every_format_loads_back(tmp_path, suffix):
    model = load_mesh(_write(_box(), tmp_path / f"box{suffix}"))
    # STL, PLY and glTF store float32 coordinates.
    np.testing.assert_allclose(model.extents, BOX_EXTENTS, atol=1e-7)
    np.testing.assert_allclose(model.center, BOX_CENTER, atol=1e-7)
    assert model.mesh.is_watertight and len(model.mesh.faces) == 12
    assert model.name == "box" and model.obj_id == 1 and model.split == "all"
    assert model.symmetry.kind == "none" and model.category is None
    assert model.params["source"] == str(tmp_path / f"box{suffix}")


@pytest.mark.parametrize(
    ("unit", "scale"), [("mm", 1000.0), (0.001, 1000.0), ("cm", 100.0), ("m", 1.0)]
)
def test_units_convert_to_metres(tmp_path, unit, scale):
    path = _write(_box(scale), tmp_path / "box.ply")
    model = load_mesh(path, unit=unit)
    np.testing.assert_allclose(model.extents, BOX_EXTENTS, rtol=1e-6)
    np.testing.assert_allclose(model.center, BOX_CENTER, atol=1e-7)
    assert model.params["unit"] == pytest.approx(1.0 / scale)


@pytest.mark.parametrize("unit", ["km", -1.0, 0.0, float("nan"), None, True])
def test_bad_units(unit):
    with pytest.raises(ValueError, match="unit"):
        metres_per_unit(unit)


def test_glb_scene_concatenated_in_scene_transforms(tmp_path):
    scene = trimesh.Scene()
    shift = np.eye(4)
    shift[:3, 3] = [0.5, 0.0, 0.0]
    scene.add_geometry(_box(), node_name="box", geom_name="box", transform=shift)
    # A quarter turn about z maps the box's x extent onto y.
    turn = trimesh.transformations.rotation_matrix(np.pi / 2, (0.0, 0.0, 1.0))
    turn[:3, 3] = [0.0, 1.0, 0.0]
    scene.add_geometry(_box(), node_name="turned", geom_name="box2", transform=turn)
    model = load_mesh(_write(scene, tmp_path / "scene.glb"))
    parts = sorted(model.mesh.split(only_watertight=False), key=lambda m: m.bounds[0, 1])
    assert len(parts) == 2
    np.testing.assert_allclose(
        parts[0].bounds.mean(axis=0), BOX_CENTER + [0.5, 0.0, 0.0], atol=1e-6
    )
    np.testing.assert_allclose(parts[0].extents, BOX_EXTENTS, atol=1e-6)
    np.testing.assert_allclose(parts[1].extents, BOX_EXTENTS[[1, 0, 2]], atol=1e-6)
    turned_centre = turn[:3, :3] @ BOX_CENTER + turn[:3, 3]
    np.testing.assert_allclose(parts[1].bounds.mean(axis=0), turned_centre, atol=1e-6)


def test_load_mesh_options(tmp_path):
    path = _write(_box(), tmp_path / "obj_000042.obj")
    symmetry = Symmetry.about_axis((0.0, 0.0, 1.0))
    model = load_mesh(path, name="part", symmetry=symmetry, category="can")
    assert model.obj_id == 42 and model.name == "part" and model.category == "can"
    assert model.symmetry == symmetry
    assert load_mesh(path, obj_id=7).obj_id == 7
    with pytest.raises(ValueError, match="category"):
        load_mesh(path, category="chair")
    with pytest.raises(ValueError, match="symmetry"):
        load_mesh(path, symmetry="y")


def test_unused_vertices_do_not_widen_the_box(tmp_path):
    box = _box()
    far = np.vstack([box.vertices, [[5.0, 5.0, 5.0]]])
    path = tmp_path / "stray.ply"
    path.write_bytes(trimesh.Trimesh(far, box.faces, process=False).export(file_type="ply"))
    np.testing.assert_allclose(load_mesh(path).extents, BOX_EXTENTS, atol=1e-7)


# ----------------------------------------------------------------------------- bad files
@pytest.mark.parametrize("suffix", MESH_SUFFIXES)
def test_garbage_bytes_name_the_file(tmp_path, suffix):
    path = tmp_path / f"broken{suffix}"
    path.write_bytes(np.random.default_rng(0).bytes(512))
    with pytest.raises(MeshFileError, match=f"broken\\{suffix}") as info:
        load_mesh(path)
    assert info.value.path == path


@pytest.mark.parametrize("suffix", [".obj", ".ply", ".stl", ".off", ".glb"])
def test_empty_mesh_is_rejected(tmp_path, suffix):
    path = _write(trimesh.Trimesh(), tmp_path / f"empty{suffix}")
    with pytest.raises(MeshFileError, match="empty.*no triangles"):
        load_mesh(path)


def test_empty_file_is_rejected(tmp_path):
    path = tmp_path / "zero.obj"
    path.write_bytes(b"")
    with pytest.raises(MeshFileError, match="zero.obj"):
        load_mesh(path)


def test_point_cloud_is_rejected(tmp_path):
    path = tmp_path / "cloud.ply"
    path.write_bytes(
        trimesh.PointCloud(np.random.default_rng(0).random((50, 3))).export(file_type="ply")
    )
    with pytest.raises(MeshFileError, match="cloud.ply: contains no triangles.*PointCloud"):
        load_mesh(path)


def test_degenerate_and_non_finite_meshes_are_rejected(tmp_path):
    flat = tmp_path / "point.obj"
    flat.write_text("v 0 0 0\nv 0 0 0\nv 0 0 0\nf 1 2 3\n")
    with pytest.raises(MeshFileError, match="point.obj"):
        load_mesh(flat)
    nan = tmp_path / "nan.off"
    nan.write_text("OFF\n3 1 0\n0 0 0\n1 0 0\nnan 1 0\n3 0 1 2\n")
    with pytest.raises(MeshFileError, match="nan.off"):
        load_mesh(nan)


def test_missing_and_unsupported_files(tmp_path):
    with pytest.raises(MissingMeshFileError, match="nothing.ply: no such file") as info:
        load_mesh(tmp_path / "nothing.ply")
    # The missing-file error is both a ValueError and a FileNotFoundError.
    assert isinstance(info.value, ValueError) and isinstance(info.value, FileNotFoundError)
    (tmp_path / "cloud.xyz").write_text("0 0 0\n")
    with pytest.raises(MeshFileError, match="unsupported format '.xyz'"):
        load_mesh(tmp_path / "cloud.xyz")
    with pytest.raises(MeshFileError, match="is not a file"):
        load_mesh(tmp_path)


# ----------------------------------------------------------------------------- folders
def test_folder_sorted_by_name_with_ids_in_order(tmp_path):
    for name, scale in [("b_cup.stl", 2.0), ("a_box.obj", 1.0), ("c_part.glb", 3.0)]:
        _write(_box(100.0 * scale), tmp_path / name)  # in centimetres
    (tmp_path / "a_box.mtl").write_text("newmtl none\n")
    (tmp_path / "notes.txt").write_text("not a mesh")
    (tmp_path / "._a_box.obj").write_bytes(b"\x00\x05resource fork")
    (tmp_path / "sub").mkdir()
    _write(_box(), tmp_path / "sub" / "deeper.ply")
    symmetry = Symmetry.about_axis((0.0, 1.0, 0.0))
    models = load_mesh_folder(tmp_path, unit="cm", symmetries={"b_cup": symmetry})
    assert [m.name for m in models] == ["a_box", "b_cup", "c_part"]
    assert [m.obj_id for m in models] == [1, 2, 3]
    for model, scale in zip(models, [1.0, 2.0, 3.0], strict=True):
        np.testing.assert_allclose(model.extents, scale * BOX_EXTENTS, rtol=1e-6)
    assert [m.symmetry.kind for m in models] == ["none", "continuous", "none"]


def test_folder_with_bop_names_keeps_their_ids(tmp_path):
    for oid in (5, 2, 11):
        _write(_box(), tmp_path / f"obj_{oid:06d}.ply")
    assert [m.obj_id for m in load_mesh_folder(tmp_path)] == [2, 5, 11]
    _write(_box(), tmp_path / "extra.ply")
    # One name that is not BOP-like: ids follow the sorted order instead.
    assert [m.obj_id for m in load_mesh_folder(tmp_path)] == [1, 2, 3, 4]


def test_folder_errors(tmp_path):
    with pytest.raises(MissingMeshFileError, match="no such folder"):
        load_mesh_folder(tmp_path / "absent")
    with pytest.raises(MeshFileError, match="contains no mesh files"):
        load_mesh_folder(tmp_path)
    _write(_box(), tmp_path / "part.obj")
    _write(_box(), tmp_path / "part.ply")
    with pytest.raises(MeshFileError, match=r"same model name: \['part.obj', 'part.ply'\]"):
        load_mesh_folder(tmp_path)
    (tmp_path / "part.ply").unlink()
    with pytest.raises(ValueError, match=r"symmetries: no mesh named \['prat'\]"):
        load_mesh_folder(tmp_path, symmetries={"prat": Symmetry.none()})
    with pytest.raises(MeshFileError, match="is not a folder"):
        load_mesh_folder(tmp_path / "part.obj")
    (tmp_path / "broken.stl").write_bytes(b"solid x\nfacet garbage\n")
    with pytest.raises(MeshFileError, match="broken.stl"):
        load_mesh_folder(tmp_path)


# ----------------------------------------------------------------------------- BOP models
def _flip_box() -> ObjectModel:
    # A box symmetric under a half turn about x through (0, 0.01, 0): a discrete symmetry with a
    # translation, to exercise the millimetre conversion of BOP's 4x4 matrices.
    box = trimesh.creation.box(extents=(0.06, 0.02, 0.04))
    box.apply_translation((0.0, 0.01, 0.0))
    flip = np.diag([1.0, -1.0, -1.0, 1.0])
    flip[1, 3] = 0.02
    return ObjectModel("flip_box", 3, box, symmetry=Symmetry(discrete=flip[None]))


def test_bop_round_trip(tmp_path):
    models = [make_instance("mug", 3), make_instance("can", 1), _flip_box()]
    write_bop_models(models, tmp_path / "models")
    folder = tmp_path / "models"
    assert sorted(p.name for p in folder.iterdir()) == [
        BOP_INFO_FILE,
        "obj_000003.ply",
        "obj_004002.ply",
        "obj_006004.ply",
    ]
    loaded = {m.obj_id: m for m in load_bop_models(folder)}
    assert list(loaded) == [3, 4002, 6004]
    for model in models:
        back = loaded[model.obj_id]
        assert back.name == f"obj_{model.obj_id:06d}"
        np.testing.assert_allclose(back.diameter, model.diameter, atol=1e-6)
        np.testing.assert_allclose(back.extents, model.extents, atol=1e-6)
        np.testing.assert_allclose(back.center, model.center, atol=1e-6)
        np.testing.assert_allclose(back.mesh.vertices, model.mesh.vertices, atol=1e-6)
        assert back.symmetry == model.symmetry
        assert back.mesh.is_watertight
    np.testing.assert_allclose(loaded[3].symmetry.discrete[0][:3, 3], [0.0, 0.02, 0.0], atol=1e-12)


def test_bop_files_are_in_millimetres(tmp_path):
    model = _flip_box()
    write_bop_models([model], tmp_path)
    entry = json.loads((tmp_path / BOP_INFO_FILE).read_text())["3"]
    vertices_mm = 1000.0 * np.asarray(model.mesh.vertices)
    np.testing.assert_allclose(entry["diameter"], pdist(vertices_mm).max(), rtol=1e-12)
    np.testing.assert_allclose(
        [entry["size_x"], entry["size_y"], entry["size_z"]], [60.0, 20.0, 40.0]
    )
    np.testing.assert_allclose(
        [entry["min_x"], entry["min_y"], entry["min_z"]], [-30.0, 0.0, -20.0]
    )
    flip = np.asarray(entry["symmetries_discrete"][0]).reshape(4, 4)
    np.testing.assert_allclose(flip[:3, 3], [0.0, 20.0, 0.0])
    assert entry["symmetries_continuous"] == []
    ply = trimesh.load(tmp_path / "obj_000003.ply")
    np.testing.assert_allclose(ply.extents, [60.0, 20.0, 40.0], rtol=1e-6)
    can = make_instance("can", 0)
    write_bop_models([can], tmp_path / "can")
    entry = json.loads((tmp_path / "can" / BOP_INFO_FILE).read_text())[str(can.obj_id)]
    assert entry["symmetries_continuous"] == [{"axis": [0.0, 1.0, 0.0], "offset": [0.0, 0.0, 0.0]}]


def test_bop_info_computed_when_absent(tmp_path):
    write_bop_models([_flip_box(), make_instance("bowl", 0)], tmp_path)
    info_path = tmp_path / BOP_INFO_FILE
    info = json.loads(info_path.read_text())
    # Keep only the symmetries of one entry and drop the other entry entirely.
    info_path.write_text(
        json.dumps({"3": {"symmetries_discrete": info["3"]["symmetries_discrete"]}})
    )
    models = load_bop_models(tmp_path)
    assert [m.obj_id for m in models] == [3, 2001]
    vertices = np.asarray(models[0].mesh.vertices)
    np.testing.assert_allclose(models[0].diameter, pdist(vertices).max(), rtol=1e-12)
    np.testing.assert_allclose(models[0].extents, [0.06, 0.02, 0.04], rtol=1e-6)
    assert models[0].symmetry.kind == "discrete" and models[1].symmetry.kind == "none"
    info_path.unlink()
    assert [m.obj_id for m in load_bop_models(tmp_path)] == [3, 2001]


def test_bop_stated_diameter_is_used(tmp_path):
    write_bop_models([_flip_box()], tmp_path)
    info_path = tmp_path / BOP_INFO_FILE
    info = json.loads(info_path.read_text())
    info["3"]["diameter"] = 80.0
    info_path.write_text(json.dumps(info))
    assert load_bop_models(tmp_path)[0].diameter == pytest.approx(0.08)


def test_bop_errors(tmp_path):
    with pytest.raises(MissingMeshFileError, match="no such folder"):
        load_bop_models(tmp_path / "models")
    with pytest.raises(MeshFileError, match="contains no BOP models"):
        load_bop_models(tmp_path)
    write_bop_models([_flip_box()], tmp_path)
    info_path = tmp_path / BOP_INFO_FILE
    good = info_path.read_text()

    info_path.write_text("{not json")
    with pytest.raises(MeshFileError, match="models_info.json: is not a readable JSON file"):
        load_bop_models(tmp_path)
    info_path.write_text(json.dumps({**json.loads(good), "7": {"diameter": 10.0}}))
    with pytest.raises(MissingMeshFileError, match="obj_000007.ply: no such file"):
        load_bop_models(tmp_path)
    info_path.write_text(json.dumps({"three": {}}))
    with pytest.raises(MeshFileError, match="'three' is not a positive integer obj_id"):
        load_bop_models(tmp_path)
    entry = json.loads(good)["3"]
    info_path.write_text(json.dumps({"3": {**entry, "diameter": -1.0}}))
    with pytest.raises(MeshFileError, match="diameter"):
        load_bop_models(tmp_path)
    info_path.write_text(json.dumps({"3": {**entry, "symmetries_discrete": [[1.0, 0.0]]}}))
    with pytest.raises(MeshFileError, match="obj_id 3: symmetries_discrete"):
        load_bop_models(tmp_path)
    # Sizes stated in millimetres for a mesh written in metres: a unit mistake.
    info_path.write_text(good)
    trimesh.creation.box(extents=(0.06, 0.02, 0.04)).export(tmp_path / "obj_000003.ply")
    with pytest.raises(MeshFileError, match="is the mesh in millimetres"):
        load_bop_models(tmp_path)


def test_write_bop_models_is_atomic_and_checks_input(tmp_path, monkeypatch):
    write_bop_models([_flip_box()], tmp_path)
    before = {p.name: p.read_bytes() for p in tmp_path.iterdir()}
    assert not [name for name in before if name.endswith(".tmp")]

    def fail(src, dst):
        raise OSError("disk full")

    monkeypatch.setattr(os, "replace", fail)
    bigger = ObjectModel("flip_box", 3, _box(), symmetry=Symmetry.none())
    with pytest.raises(OSError, match="disk full"):
        write_bop_models([bigger], tmp_path)
    monkeypatch.undo()
    # The interrupted write left the previous files intact and no temporary file behind.
    assert {p.name: p.read_bytes() for p in tmp_path.iterdir()} == before

    with pytest.raises(ValueError, match="at least one"):
        write_bop_models([], tmp_path)
    with pytest.raises(ValueError, match=r"repeated \[3\]"):
        write_bop_models([_flip_box(), _flip_box()], tmp_path)
    with pytest.raises(ValueError, match=r"models\[0\]"):
        write_bop_models(["mesh.ply"], tmp_path)


def test_known_diameter_is_checked():
    with pytest.raises(ValueError, match="known_diameter"):
        ObjectModel("box", 1, _box(), known_diameter=-0.1)
    assert ObjectModel("box", 1, _box(), known_diameter=0.5).diameter == 0.5
