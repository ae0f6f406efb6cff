"""A contact sheet of a dataset: RGB, depth, instance mask and NOCS map side by side.

Command line::

    python -m posenet.data.contact_sheet data/nocs --num 6 --out sheet.png [--split val]

One row per sample (spread evenly over the dataset); columns: RGB, depth (turbo colour map, near
is blue, far red, black where there is no depth), instance mask (a fixed colour per instance
id, black background) and the NOCS map as colours (R, G, B = x, y, z), black background.
"""

from __future__ import annotations

import argparse
from pathlib import Path

import cv2
import numpy as np

from posenet.data.dataset import SceneDataset
from posenet.data.scene_format import write_png

__all__ = ["contact_sheet", "main", "write_contact_sheet"]

_TILE_WIDTH = 320


def _instance_colors(count: int) -> np.ndarray:
    # Golden-angle hues: neighbouring ids get clearly different colours.
    hues = (np.arange(count) * 137.508) % 360
    hsv = np.stack([hues / 2, np.full(count, 200), np.full(count, 255)], axis=-1).astype(np.uint8)
    return cv2.cvtColor(hsv[None], cv2.COLOR_HSV2RGB)[0]


def _depth_tile(depth: np.ndarray) -> np.ndarray:
    valid = depth > 0
    if not valid.any():
        return np.zeros((*depth.shape, 3), dtype=np.uint8)
    lo, hi = np.percentile(depth[valid], [1, 99])
    scaled = np.clip((depth - lo) / max(hi - lo, 1e-6), 0, 1)
    tile = cv2.applyColorMap((scaled * 255).astype(np.uint8), cv2.COLORMAP_TURBO)[..., ::-1]
    tile[~valid] = 0
    return tile


def contact_sheet(dataset: SceneDataset, num: int = 6) -> np.ndarray:
    """The sheet as an image.

    Args:
        dataset: the scenes.
        num: number of rows (samples), at most the dataset size.

    Returns:
        (rows * h, 4 * 320, 3) uint8 RGB.
    """
    if num < 1:
        raise ValueError(f"num: expected >= 1, got {num}")
    if len(dataset) == 0:
        raise ValueError(f"dataset: {dataset.root} has no scenes in split {dataset.split!r}")
    indices = np.unique(
        np.linspace(0, len(dataset) - 1, min(num, len(dataset))).round().astype(int)
    )
    rows = []
    for index in indices:
        item = dataset[int(index)]
        mask = item["mask"]
        colors = np.vstack([np.zeros((1, 3), np.uint8), _instance_colors(int(mask.max(initial=0)))])
        tiles = [
            item["rgb"],
            _depth_tile(item["depth"]),
            colors[mask],
            np.clip(item["nocs"] * 255 + 0.5, 0, 255).astype(np.uint8),
        ]
        H, W = mask.shape
        height = max(1, round(H * _TILE_WIDTH / W))
        tiles = [
            cv2.resize(np.ascontiguousarray(t), (_TILE_WIDTH, height), interpolation=cv2.INTER_AREA)
            for t in tiles
        ]
        row = np.concatenate(tiles, axis=1)
        cv2.putText(
            row,
            f"scene {item['scene_id']} ({item['split']})",
            (6, 18),
            cv2.FONT_HERSHEY_SIMPLEX,
            0.5,
            (255, 255, 255),
            1,
            cv2.LINE_AA,
        )
        rows.append(row)
    return np.concatenate(rows, axis=0)


def write_contact_sheet(
    root: str | Path, out: str | Path, num: int = 6, split: str | None = None
) -> Path:
    """Write the contact sheet of the dataset at ``root`` as a PNG (atomically); returns its
    path."""
    sheet = contact_sheet(SceneDataset(root, split=split), num)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    write_png(out, cv2.cvtColor(sheet, cv2.COLOR_RGB2BGR), compression=6)
    return out


def main(argv: list[str] | None = None) -> None:
    """Command line; see the module docstring."""
    parser = argparse.ArgumentParser(
        prog="python -m posenet.data.contact_sheet", description=__doc__.splitlines()[0]
    )
    parser.add_argument("root", help="dataset root (native or BOP)")
    parser.add_argument("--num", type=int, default=6, help="number of samples (rows)")
    parser.add_argument("--out", default="sheet.png", help="output PNG")
    parser.add_argument(
        "--split", default=None, choices=["train", "val", "test"], help="only this split"
    )
    args = parser.parse_args(argv)
    path = write_contact_sheet(args.root, args.out, args.num, args.split)
    print(f"contact sheet: {path}")


if __name__ == "__main__":
    main()
