"""Native format: deterministic npz bytes, numpy-readable files, models round trip, errors."""

from __future__ import annotations

import json
import zipfile

import numpy as np
import pytest

from posenet.assets.procedural import make_instance
from posenet.data.scene_format import (
    SceneFormatError,
    read_dataset_info,
    read_models,
    read_npz,
    read_rgb,
    write_json,
    write_models,
    write_npz,
)
from posenet.geometry.symmetry import Symmetry


def test_npz_bytes_are_deterministic_and_numpy_reads_them(tmp_path):
    arrays = {
        "depth": np.random.default_rng(0).random((7, 9)).astype(np.float32),
        "mask": np.arange(63, dtype=np.uint8).reshape(7, 9),
    }
    write_npz(tmp_path / "a.npz", arrays, compress=("mask",))
    write_npz(tmp_path / "b.npz", arrays, compress=("mask",))
    assert (tmp_path / "a.npz").read_bytes() == (tmp_path / "b.npz").read_bytes()
    with np.load(tmp_path / "a.npz") as data:
        for name, array in arrays.items():
            assert np.array_equal(data[name], array) and data[name].dtype == array.dtype
    with zipfile.ZipFile(tmp_path / "a.npz") as archive:
        info = {i.filename: i for i in archive.infolist()}
    assert info["mask.npy"].compress_type == zipfile.ZIP_DEFLATED
    assert info["depth.npy"].compress_type == zipfile.ZIP_STORED
    assert info["depth.npy"].date_time == (1980, 1, 1, 0, 0, 0)
    assert sorted(p.name for p in tmp_path.iterdir()) == ["a.npz", "b.npz"]  # no temporaries


def test_models_round_trip(tmp_path):
    models = [make_instance("mug", 0), make_instance("bottle", 4)]
    write_models(tmp_path / "models", models)
    loaded = read_models(tmp_path / "models")
    assert sorted(loaded) == [1001 + 4, 6001]
    for model in models:
        back = loaded[model.obj_id]
        assert (
            back.name == model.name
            and back.category == model.category
            and back.split == model.split
        )
        assert back.params == model.params
        # binary PLY stores float32 vertices: 0.01 micrometre steps at these sizes
        np.testing.assert_allclose(back.mesh.vertices, model.mesh.vertices, atol=1e-8)
        np.testing.assert_array_equal(back.mesh.faces, model.mesh.faces)
        assert back.symmetry == model.symmetry
    assert loaded[1005].symmetry == Symmetry.about_axis((0.0, 1.0, 0.0))
    index = json.loads((tmp_path / "models" / "models.json").read_text())
    entry = index["models"][0]
    assert entry["diagonal"] == pytest.approx(models[0].diagonal)
    assert entry["diameter"] == pytest.approx(models[0].diameter)


def test_bad_files_name_their_path(tmp_path):
    (tmp_path / "broken.npz").write_bytes(b"not a zip")
    with pytest.raises(SceneFormatError, match="broken.npz"):
        read_npz(tmp_path / "broken.npz")
    with pytest.raises(SceneFormatError, match="missing"):
        read_npz(tmp_path / "absent.npz")
    (tmp_path / "bad.png").write_bytes(b"\x89PNG garbage")
    with pytest.raises(SceneFormatError, match="bad.png"):
        read_rgb(tmp_path / "bad.png")
    (tmp_path / "dataset.json").write_text("{ not json")
    with pytest.raises(SceneFormatError, match="dataset.json"):
        read_dataset_info(tmp_path)
    write_json(tmp_path / "dataset.json", {"format": "something-else"})
    with pytest.raises(SceneFormatError, match="not a posenet-scenes dataset"):
        read_dataset_info(tmp_path)
    with pytest.raises(SceneFormatError, match="models.json"):
        read_models(tmp_path)
    with pytest.raises(ValueError, match="unique"):
        write_models(tmp_path / "m", [make_instance("mug", 0), make_instance("mug", 0)])
