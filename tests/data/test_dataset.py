"""SceneDataset: the item contract, NOCS, conventions in the data, splits, errors."""

from __future__ import annotations

import json
import shutil

import numpy as np
import pytest

from posenet.data import SceneDataset
from posenet.data.generate import generate_dataset, load_dataset_config
from posenet.geometry.camera import DEFAULT_K
from posenet.geometry.symmetry import Symmetry


def test_items_follow_the_contract(tiny_dataset):
    dataset = SceneDataset(tiny_dataset)
    assert len(dataset) == 8
    item = dataset[0]
    H, W = 96, 128
    assert item["rgb"].shape == (H, W, 3) and item["rgb"].dtype == np.uint8
    assert item["depth"].shape == (H, W) and item["depth"].dtype == np.float32
    assert item["mask"].shape == (H, W) and np.issubdtype(item["mask"].dtype, np.integer)
    assert item["coords"].shape == (H, W, 3) and item["coords"].dtype == np.float32
    assert item["nocs"].shape == (H, W, 3) and item["nocs"].dtype == np.float32
    assert item["K"].shape == (3, 3)
    assert item["amodal"].shape == (len(item["objects"]), H, W)
    ids = sorted(np.unique(item["mask"][item["mask"] > 0]).tolist())
    assert ids == [o["instance_id"] for o in item["objects"]]
    for obj in item["objects"]:
        assert {
            "instance_id",
            "category",
            "obj_id",
            "name",
            "R",
            "t",
            "scale",
            "size",
            "center",
            "symmetry",
            "handle_visible",
            "visib_fract",
            "bbox_visib",
            "bbox_obj",
        } <= set(obj)
        assert isinstance(obj["symmetry"], Symmetry)
        assert obj["R"].shape == (3, 3) and obj["t"].shape == (3,)
        assert 0.1 <= obj["visib_fract"] <= 1.0
        assert (obj["handle_visible"] is None) == (obj["category"] != "mug")
        model = dataset.models[obj["obj_id"]]
        assert obj["scale"] == pytest.approx(model.diagonal)
        np.testing.assert_allclose(obj["size"], model.extents)


def test_nocs_is_in_the_unit_cube_and_follows_the_models_normalisation(tiny_dataset):
    dataset = SceneDataset(tiny_dataset)
    for index in range(len(dataset)):
        item = dataset[index]
        fg = item["mask"] > 0
        assert np.all(item["nocs"][~fg] == 0)
        assert item["nocs"][fg].min() >= -1e-6 and item["nocs"][fg].max() <= 1 + 1e-6
        for obj in item["objects"]:
            sel = item["mask"] == obj["instance_id"]
            expected = dataset.models[obj["obj_id"]].to_nocs(item["coords"][sel].astype(np.float64))
            np.testing.assert_allclose(item["nocs"][sel], expected, atol=1e-6)
            # the category-level pose maps NOCS back to the camera-frame surface
            s, R, t = dataset.models[obj["obj_id"]].nocs_pose(obj["R"], obj["t"])
            camera = (s * (item["nocs"][sel] - 0.5)) @ R.T + t
            direct = item["coords"][sel] @ obj["R"].T + obj["t"]
            np.testing.assert_allclose(camera, direct, atol=1e-5)


def test_mask_coords_and_depth_agree_on_the_foreground(tiny_dataset):
    for item in SceneDataset(tiny_dataset):
        fg = item["mask"] > 0
        assert np.all(item["depth"][fg] > 0)
        assert np.all(np.linalg.norm(item["coords"][fg], axis=1) > 0)
        assert np.all(item["coords"][~fg] == 0)
        for k, obj in enumerate(item["objects"]):
            assert not np.any((item["mask"] == obj["instance_id"]) & ~item["amodal"][k])


def test_category_conventions_show_in_the_data(tiny_dataset):
    dataset = SceneDataset(tiny_dataset)
    handles = 0
    for index in range(len(dataset)):
        item = dataset[index]
        meta = json.loads(
            (tiny_dataset / "scenes" / f"{item['scene_id']:06d}" / "meta.json").read_text()
        )
        normal = np.asarray(meta["table_normal"])
        for obj in item["objects"]:
            np.testing.assert_allclose(obj["R"] @ [0.0, 1.0, 0.0], normal, atol=1e-9)  # y up
            if obj["category"] == "mug":
                sel = item["mask"] == obj["instance_id"]
                coords = item["coords"][sel]
                radius = dataset.models[obj["obj_id"]].params["body_outer_radius"]
                handle = np.hypot(coords[:, 0], coords[:, 2]) > radius + 1e-3
                assert np.all(coords[handle, 0] < 0)  # the handle is toward -x
                handles += int(handle.any())
    assert handles >= 1


def test_default_intrinsics_are_recorded(tmp_path):
    config = load_dataset_config("nocs")
    config["models"].update(categories=["can"], train_instances=1, test_instances=1)
    config["scene"].update(num_objects=[1, 1], num_distractors=[0, 0])
    root = generate_dataset(config, tmp_path / "nocs", num_scenes=1, progress=False)
    meta = json.loads((root / "scenes" / "000000" / "meta.json").read_text())
    np.testing.assert_array_equal(meta["K"], DEFAULT_K)
    np.testing.assert_array_equal(DEFAULT_K, [[577.5, 0, 319.5], [0, 577.5, 239.5], [0, 0, 1]])
    assert meta["image_size"] == [480, 640]
    assert SceneDataset(root)[0]["rgb"].shape == (480, 640, 3)


def test_splits_use_held_out_instances(tiny_dataset):
    info = json.loads((tiny_dataset / "dataset.json").read_text())
    total = 0
    for split in ("train", "val", "test"):
        dataset = SceneDataset(tiny_dataset, split=split)
        assert len(dataset) == info["splits"]["scenes"].count(split) > 0
        total += len(dataset)
        for item in dataset:
            assert item["split"] == split
            for obj in item["objects"]:
                assert dataset.models[obj["obj_id"]].split == (
                    "train" if split == "train" else "test"
                )
    assert total == 8


def test_errors_name_the_path(tiny_dataset, tmp_path):
    with pytest.raises(ValueError, match="missing"):
        SceneDataset(tmp_path / "missing")
    with pytest.raises(ValueError, match="split"):
        SceneDataset(tiny_dataset, split="dev")
    with pytest.raises(ValueError, match="neither"):
        SceneDataset(tmp_path)
    broken = tmp_path / "broken"
    shutil.copytree(tiny_dataset, broken)
    (broken / "scenes" / "000002" / "labels.npz").write_bytes(b"truncated")
    dataset = SceneDataset(broken)
    with pytest.raises(ValueError, match="000002/labels.npz"):
        dataset[2]
    shutil.rmtree(broken / "scenes" / "000003")
    with pytest.raises(ValueError, match="incomplete"):
        SceneDataset(broken)


def test_reading_a_dataset_loads_no_renderer(tiny_dataset):
    import subprocess
    import sys

    code = (
        "import sys\nfrom posenet.data import SceneDataset\nimport posenet.data.bop_reader\n"
        f"SceneDataset({str(tiny_dataset)!r})[0]\n"
        "assert 'pyrender' not in sys.modules and 'OpenGL' not in sys.modules, 'renderer loaded'\n"
    )
    subprocess.run([sys.executable, "-c", code], check=True, capture_output=True, timeout=120)
