"""Contact sheet: one row of four tiles per sample, written by the command line."""

from __future__ import annotations

import cv2
import numpy as np

from posenet.data import SceneDataset
from posenet.data.contact_sheet import contact_sheet, main


def test_sheet_shows_rgb_depth_mask_and_nocs(tiny_dataset):
    dataset = SceneDataset(tiny_dataset)
    sheet = contact_sheet(dataset, num=3)
    height = round(96 * 320 / 128)
    assert sheet.shape == (3 * height, 4 * 320, 3)
    item = dataset[0]
    nocs_tile = cv2.resize(
        np.clip(item["nocs"] * 255 + 0.5, 0, 255).astype(np.uint8),
        (320, height),
        interpolation=cv2.INTER_AREA,
    )
    assert np.array_equal(
        sheet[height // 2 : height, 960:], nocs_tile[height // 2 :]
    )  # below the caption


def test_command_line_writes_a_png(tiny_dataset, tmp_path):
    out = tmp_path / "sheet.png"
    main([str(tiny_dataset), "--num", "2", "--out", str(out), "--split", "train"])
    image = cv2.imread(str(out))
    assert image.shape == (2 * round(96 * 320 / 128), 1280, 3)
