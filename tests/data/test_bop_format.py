"""BOP export, then import through SceneDataset: the same poses, masks and images."""

from __future__ import annotations

import json

import numpy as np
import pytest

from posenet.data import SceneDataset, export_bop


@pytest.fixture(scope="module")
def bop_root(tiny_dataset, tmp_path_factory):
    return export_bop(tiny_dataset, tmp_path_factory.mktemp("bop") / "bop")


def test_layout_and_units(bop_root, tiny_dataset):
    scene = bop_root / "train" / "000000"
    for name in ("scene_camera.json", "scene_gt.json", "scene_gt_info.json"):
        assert (scene / name).is_file()
    gt = json.loads((scene / "scene_gt.json").read_text())
    native = SceneDataset(tiny_dataset, split="train")[0]
    first = gt["0"][0]
    np.testing.assert_allclose(
        first["cam_t_m2c"], native["objects"][0]["t"] * 1000.0
    )  # millimetres
    assert (scene / "mask" / "000000_000000.png").is_file() and (
        scene / "mask_visib" / "000000_000000.png"
    ).is_file()
    info = json.loads((bop_root / "models" / "models_info.json").read_text())
    model = SceneDataset(tiny_dataset).models[first["obj_id"]]
    assert info[str(first["obj_id"])]["diameter"] == pytest.approx(model.diameter * 1000.0)


@pytest.mark.parametrize("split", ["train", "val", "test"])
def test_export_then_import_gives_the_same_poses_and_masks(bop_root, tiny_dataset, split):
    native = SceneDataset(tiny_dataset, split=split)
    bop = SceneDataset(bop_root, split=split)
    assert bop.layout == "bop" and len(bop) == len(native) > 0
    for index in range(len(native)):
        a, b = native[index], bop[index]
        assert b["im_id"] == index
        assert np.array_equal(a["rgb"], b["rgb"])
        assert np.array_equal(a["mask"], b["mask"])
        assert np.array_equal(a["amodal"], b["amodal"])
        np.testing.assert_allclose(a["depth"], b["depth"], atol=0.5e-4 + 1e-6)  # 0.1 mm steps
        np.testing.assert_array_equal(a["K"], b["K"])
        assert len(a["objects"]) == len(b["objects"])
        for x, y in zip(a["objects"], b["objects"]):
            assert x["obj_id"] == y["obj_id"]  # BOP keeps ids, not names
            np.testing.assert_allclose(y["R"], x["R"], atol=1e-12)
            np.testing.assert_allclose(y["t"], x["t"], atol=1e-12)
            assert y["bbox_visib"] == x["bbox_visib"] and y["bbox_obj"] == x["bbox_obj"]
            assert y["visib_fract"] == pytest.approx(x["visib_fract"])
            assert y["symmetry"] == x["symmetry"]
        fg = a["mask"] > 0
        # coordinates recomputed from the quantised depth stay within a tenth of a millimetre
        assert np.abs(a["coords"][fg] - b["coords"][fg]).max() < 1e-4


def test_bop_reader_accepts_a_scene_folder_and_reports_missing_files(bop_root, tmp_path):
    scene = SceneDataset(bop_root / "train" / "000000")
    assert len(scene) > 0 and scene[0]["objects"]
    (tmp_path / "000000").mkdir()
    (tmp_path / "000000" / "scene_gt.json").write_text('{"0": []}')
    with pytest.raises(ValueError, match="scene_camera.json"):
        SceneDataset(tmp_path / "000000")
