"""NOCS file encodings, and the exported files checked by decoding them independently."""

from __future__ import annotations

import cv2
import numpy as np
import pytest

from posenet.assets.categories import CATEGORY_IDS
from posenet.data import SceneDataset, export_nocs
from posenet.data.nocs_format import (
    CAMERA_NO_DEPTH,
    decode_coord_png,
    decode_depth_png,
    encode_camera_depth,
    encode_coord_png,
)


@pytest.fixture(scope="module")
def nocs_root(tiny_dataset, tmp_path_factory):
    return export_nocs(tiny_dataset, tmp_path_factory.mktemp("nocs") / "real")


def test_files_decode_to_the_float_labels(nocs_root, tiny_dataset):
    for split in ("train", "val", "test"):
        dataset = SceneDataset(tiny_dataset, split=split)
        for rank in range(len(dataset)):
            item = dataset[rank]
            # REAL layout: the k-th scene of a split is image k of scene_1 (1,000 per folder).
            stem = nocs_root / split / "scene_1" / f"{rank:04d}"
            color = cv2.imread(f"{stem}_color.png")[..., ::-1]
            assert np.array_equal(color, item["rgb"])
            depth = cv2.imread(f"{stem}_depth.png", cv2.IMREAD_UNCHANGED)
            assert depth.dtype == np.uint16
            assert np.abs(depth / 1000.0 - item["depth"]).max() <= 0.0005 + 1e-7
            mask = cv2.imread(f"{stem}_mask.png", cv2.IMREAD_UNCHANGED)
            fg = item["mask"] > 0
            assert np.all(mask[~fg] == 255) and np.array_equal(mask[fg], item["mask"][fg])
            # NOCS's own reading: BGR file -> RGB, /255, z = 1 - B
            coord = cv2.imread(f"{stem}_coord.png")[:, :, (2, 1, 0)].astype(np.float32) / 255
            coord[:, :, 2] = 1 - coord[:, :, 2]
            assert np.abs(coord[fg] - item["nocs"][fg]).max() <= 0.5 / 255 + 1e-6
            assert np.all(cv2.imread(f"{stem}_coord.png")[~fg] == 0)
            text = (stem.parent / f"{stem.name}_meta.txt").read_text()
            assert text.endswith("\n")
            assert text.split("\n")[:-1] == [
                f"{o['instance_id']} {CATEGORY_IDS[o['category']]} {o['name']}"
                for o in item["objects"]
            ]


def test_coord_encoding_round_trip_and_errors():
    rng = np.random.default_rng(0)
    nocs = rng.uniform(0, 1, size=(10, 12, 3))
    mask = (rng.uniform(size=(10, 12)) > 0.3).astype(np.int64)
    image = encode_coord_png(nocs, mask)
    assert image[0, 0].tolist() in (
        [0, 0, 0],
        [round(255 * nocs[0, 0, 0]), round(255 * nocs[0, 0, 1]), round(255 * (1 - nocs[0, 0, 2]))],
    )
    decoded = decode_coord_png(image, mask)
    assert np.abs(decoded - nocs)[mask > 0].max() <= 0.5 / 255 + 1e-7
    assert np.all(decoded[mask == 0] == 0)
    with pytest.raises(ValueError, match="nocs"):
        encode_coord_png(nocs * 2, mask)


def test_camera_depth_encoding(tmp_path):
    depth = np.array([[0, 1, 255, 256], [775, 32000, CAMERA_NO_DEPTH, 65535]], dtype=np.uint16)
    image = encode_camera_depth(depth)
    # cv2's BGR order: channel 1 (green) the high byte, channel 2 (red) the low byte.
    assert image[1, 0].tolist() == [0, 3, 7]
    assert cv2.imwrite(str(tmp_path / "d.png"), image)
    read = cv2.imread(str(tmp_path / "d.png"), -1)
    authors = read[:, :, 1].astype(np.uint16) * 256 + read[:, :, 2]
    expected = depth.copy()
    expected[1, 2] = CAMERA_NO_DEPTH - 1  # 32001 would read as "no depth"
    np.testing.assert_array_equal(authors, expected)
    np.testing.assert_array_equal(decode_depth_png(read), expected)
    np.testing.assert_array_equal(decode_depth_png(depth), depth)
    marked = np.zeros((1, 1, 3), np.uint8)
    marked[0, 0, 1:] = (125, 1)
    assert decode_depth_png(marked).tolist() == [[0]]
    with pytest.raises(ValueError, match="depth: expected a uint16"):
        decode_depth_png(np.zeros((2, 2), np.uint8))
    with pytest.raises(ValueError, match="depth_mm"):
        encode_camera_depth(depth.astype(np.int32))
