"""Export to the NOCS CAMERA layout (Wang et al. 2019), and its 8-bit coordinate encoding.

Files per scene, in ``out/{split}/``::

    {id}_color.png   8-bit RGB
    {id}_depth.png   uint16 depth in millimetres (0 = none)
    {id}_mask.png    uint8 instance ids from 1, background (table, distractors, nothing) 255
    {id}_coord.png   8-bit NOCS map: R = 255 x, G = 255 y, B = 255 (1 - z), background 0
    {id}_meta.txt    one line per instance: "inst_id class_id name"

``{id}`` is the native scene id, six digits. ``class_id`` is the NOCS category id (1 bottle ...
6 mug), 0 for objects without a category.

Convention:
    The coordinate map rounds each channel to the nearest of 256 levels, so decoding it
    (:func:`decode_coord_png`) recovers the float NOCS labels within 0.5 / 255.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np

from posenet.assets.categories import CATEGORY_IDS
from posenet.atomic_io import write_atomic
from posenet.data.dataset import SceneDataset
from posenet.data.scene_format import write_png

__all__ = ["MASK_BACKGROUND", "decode_coord_png", "encode_coord_png", "export_nocs"]

MASK_BACKGROUND = 255


def encode_coord_png(nocs: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """NOCS's 8-bit coordinate map.

    Args:
        nocs: (H, W, 3) NOCS coordinates in [0, 1].
        mask: (H, W) instance ids, 0 = background.

    Returns:
        (H, W, 3) uint8 RGB with R = round(255 x), G = round(255 y), B = round(255 (1 - z)) on
        the instances and 0 elsewhere.
    """
    nocs = np.asarray(nocs, dtype=np.float64)
    if nocs.ndim != 3 or nocs.shape[2] != 3 or nocs.shape[:2] != np.shape(mask):
        raise ValueError(
            f"nocs, mask: expected (H, W, 3) and (H, W), got {nocs.shape} and {np.shape(mask)}"
        )
    fg = np.asarray(mask) > 0
    if np.any(~np.isfinite(nocs[fg])) or np.any((nocs[fg] < -1e-6) | (nocs[fg] > 1 + 1e-6)):
        raise ValueError("nocs: expected finite values in [0, 1] on the instances")
    channels = np.stack([nocs[..., 0], nocs[..., 1], 1.0 - nocs[..., 2]], axis=-1)
    out = np.clip(np.rint(channels * 255.0), 0, 255).astype(np.uint8)
    out[~fg] = 0
    return out


def decode_coord_png(image: np.ndarray, mask: np.ndarray) -> np.ndarray:
    """Inverse of :func:`encode_coord_png`: (H, W, 3) float32 NOCS, 0 where ``mask == 0``."""
    image = np.asarray(image, dtype=np.float32) / 255.0
    out = np.stack([image[..., 0], image[..., 1], 1.0 - image[..., 2]], axis=-1)
    out[np.asarray(mask) == 0] = 0
    return out.astype(np.float32)


def export_nocs(root: str | Path, output_dir: str | Path) -> Path:
    """Write a native dataset in the NOCS CAMERA layout (see the module docstring).

    Args:
        root: native dataset root.
        output_dir: target root (created); one subfolder per split.

    Returns:
        the target root.
    """
    dataset = SceneDataset(root)
    if dataset.layout != "native":
        raise ValueError(f"root: {str(root)!r} is not a native posenet dataset (no dataset.json)")
    out = Path(output_dir)
    for index in range(len(dataset)):
        item = dataset[index]
        folder = out / item["split"]
        folder.mkdir(parents=True, exist_ok=True)
        stem = f"{item['scene_id']:06d}"
        mask = item["mask"]
        if mask.max(initial=0) >= MASK_BACKGROUND:
            raise ValueError(
                f"root: scene {stem} has instance id {mask.max()}, beyond NOCS's 8-bit mask"
            )
        write_png(folder / f"{stem}_color.png", cv2.cvtColor(item["rgb"], cv2.COLOR_RGB2BGR))
        depth_mm = np.clip(np.rint(item["depth"] * 1000.0), 0, 65535).astype(np.uint16)
        write_png(folder / f"{stem}_depth.png", depth_mm)
        write_png(
            folder / f"{stem}_mask.png", np.where(mask > 0, mask, MASK_BACKGROUND).astype(np.uint8)
        )
        coord = encode_coord_png(item["nocs"], mask)
        write_png(folder / f"{stem}_coord.png", cv2.cvtColor(coord, cv2.COLOR_RGB2BGR))
        lines = [
            f"{o['instance_id']} {CATEGORY_IDS.get(o['category'], 0)} {o['name']}"
            for o in item["objects"]
        ]
        write_atomic(folder / f"{stem}_meta.txt", "\n".join(lines) + "\n")
    return out
