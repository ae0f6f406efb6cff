"""Export of a native dataset to the BOP layout (https://bop.felk.cvut.cz/datasets/).

:mod:`posenet.data.bop_reader` reads this layout (and any BOP dataset) back.

Export layout::

    out/camera.json                     cx, cy, fx, fy, width, height, depth_scale
    out/models/                         obj_{obj_id:06d}.ply (mm) + models_info.json
                                        (write_bop_models)
    out/{split}/{bop_scene:06d}/
        scene_camera.json               {im_id: {cam_K (row-major 9), depth_scale}}
        scene_gt.json                   {im_id: [{obj_id, cam_R_m2c (row-major 9), cam_t_m2c (mm)}]}
        scene_gt_info.json              {im_id: [{bbox_obj, bbox_visib, px_count_all,
                                                  px_count_valid, px_count_visib, visib_fract}]}
        rgb/{im_id:06d}.png
        depth/{im_id:06d}.png           uint16, depth in mm = value * depth_scale
        mask/{im_id:06d}_{gt_id:06d}.png         amodal mask (255 = object)
        mask_visib/{im_id:06d}_{gt_id:06d}.png   visible mask

Native scenes of a split, in ascending scene id, fill BOP scenes of ``IMAGES_PER_SCENE`` images:
the k-th scene of a split is ``bop_scene = k // 1000``, ``im_id = k % 1000``; ``gt_id`` is the
object's index in its meta.json (instance id - 1).

Convention:
    BOP files are in millimetres; posenet converts at this boundary. ``depth_scale`` is 0.1
    (0.1 mm steps, up to 6.5 m) unless an image is deeper, then 1.0.
"""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np

from posenet.data.bop_reader import MILLIMETRES
from posenet.data.dataset import SceneDataset
from posenet.data.scene_format import SPLIT_NAMES, write_json, write_png

__all__ = ["IMAGES_PER_SCENE", "export_bop"]

IMAGES_PER_SCENE = 1000


def _depth_scale(depth: np.ndarray) -> float:
    return 0.1 if float(depth.max(initial=0.0)) * MILLIMETRES / 0.1 < 65535 else 1.0


def export_bop(root: str | Path, output_dir: str | Path) -> Path:
    """Export a native posenet dataset to the BOP layout (see the module docstring).

    Args:
        root: native dataset root.
        output_dir: BOP dataset root (created).

    Returns:
        the BOP root.
    """
    from posenet.assets.mesh_import import write_bop_models

    dataset = SceneDataset(root)
    if dataset.layout != "native":
        raise ValueError(f"root: {str(root)!r} is not a native posenet dataset (no dataset.json)")
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    write_bop_models(list(dataset.models.values()), out / "models")
    H, W = dataset.info["image_size"]
    K = np.asarray(dataset.info["K"])
    write_json(
        out / "camera.json",
        {
            "cx": K[0, 2],
            "cy": K[1, 2],
            "fx": K[0, 0],
            "fy": K[1, 1],
            "width": W,
            "height": H,
            "depth_scale": 0.1,
        },
    )
    splits = dataset.info["splits"]["scenes"]
    for split in SPLIT_NAMES:
        scenes = [i for i in range(len(splits)) if splits[i] == split]
        for start in range(0, len(scenes), IMAGES_PER_SCENE):
            _export_bop_scene(
                dataset,
                scenes[start : start + IMAGES_PER_SCENE],
                out / split / f"{start // IMAGES_PER_SCENE:06d}",
            )
    return out


def _export_bop_scene(dataset, native_ids: Sequence[int], directory: Path) -> None:
    for sub in ("rgb", "depth", "mask", "mask_visib"):
        (directory / sub).mkdir(parents=True, exist_ok=True)
    cameras, gts, infos = {}, {}, {}
    position = {scene: k for k, scene in enumerate(dataset.scene_ids)}
    for im_id, scene in enumerate(native_ids):
        item = dataset[position[scene]]
        scale = _depth_scale(item["depth"])
        write_png(
            directory / "rgb" / f"{im_id:06d}.png", cv2.cvtColor(item["rgb"], cv2.COLOR_RGB2BGR)
        )
        depth = np.clip(np.rint(item["depth"] * MILLIMETRES / scale), 0, 65535).astype(np.uint16)
        write_png(directory / "depth" / f"{im_id:06d}.png", depth)
        cameras[str(im_id)] = {"cam_K": item["K"].reshape(-1).tolist(), "depth_scale": scale}
        gt, info = [], []
        for gt_id, obj in enumerate(item["objects"]):
            visible = item["mask"] == obj["instance_id"]
            amodal = item["amodal"][obj["instance_id"] - 1]
            name = f"{im_id:06d}_{gt_id:06d}.png"
            write_png(directory / "mask" / name, amodal.astype(np.uint8) * 255)
            write_png(directory / "mask_visib" / name, visible.astype(np.uint8) * 255)
            gt.append(
                {
                    "obj_id": int(obj["obj_id"]),
                    "cam_R_m2c": obj["R"].reshape(-1).tolist(),
                    "cam_t_m2c": (obj["t"] * MILLIMETRES).tolist(),
                }
            )
            info.append(
                {
                    "bbox_obj": list(obj["bbox_obj"]),
                    "bbox_visib": list(obj["bbox_visib"]),
                    "px_count_all": int(amodal.sum()),
                    "px_count_valid": int((visible & (item["depth"] > 0)).sum()),
                    "px_count_visib": int(visible.sum()),
                    "visib_fract": float(obj["visib_fract"]),
                }
            )
        gts[str(im_id)] = gt
        infos[str(im_id)] = info
    write_json(directory / "scene_camera.json", cameras)
    write_json(directory / "scene_gt.json", gts)
    write_json(directory / "scene_gt_info.json", infos)
