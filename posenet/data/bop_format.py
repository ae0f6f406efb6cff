"""The BOP layout (https://bop.felk.cvut.cz/datasets/): export of a native dataset, and reading.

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
from typing import Any

import cv2
import numpy as np

from posenet.assets.model import ObjectModel
from posenet.data.dataset import SceneDataset, nocs_from_coords
from posenet.data.labels import bounding_box, object_coordinates
from posenet.data.scene_format import (
    SPLIT_NAMES,
    SceneFormatError,
    read_json,
    read_rgb,
    write_json,
    write_png,
)

__all__ = ["IMAGES_PER_SCENE", "BopScenes", "export_bop"]

IMAGES_PER_SCENE = 1000
_MM = 1000.0


def _depth_scale(depth: np.ndarray) -> float:
    return 0.1 if float(depth.max(initial=0.0)) * _MM / 0.1 < 65535 else 1.0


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
        depth = np.clip(np.rint(item["depth"] * _MM / scale), 0, 65535).astype(np.uint16)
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
                    "cam_t_m2c": (obj["t"] * _MM).tolist(),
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


def _read_png(path: Path, flags: int) -> np.ndarray:
    if not path.is_file():
        raise SceneFormatError(f"{path}: file is missing")
    image = cv2.imread(str(path), flags)
    if image is None:
        raise SceneFormatError(f"{path}: not a readable image")
    return image


class BopScenes:
    """Images of a BOP dataset, as posenet items (see ``posenet.data.dataset``).

    Object coordinates are computed from the depth, the ground-truth pose and the visible mask
    (0 where the depth is missing); NOCS coordinates from the models' bounding boxes.
    Instance ids are ``gt_id + 1``.

    Args:
        root: a BOP dataset root (with split folders), a split folder, or one scene folder.
        split: with a dataset root, the split folder to read (``None``: all split folders).
    """

    def __init__(self, root: str | Path, split: str | None = None) -> None:
        root = Path(root)
        if (root / "scene_gt.json").is_file():
            scenes = [root]
        else:
            bases = [root / split] if split is not None else [root]
            scenes = sorted(p.parent for base in bases for p in base.glob("*/scene_gt.json"))
            if not scenes and split is None:
                scenes = sorted(p.parent for p in root.glob("*/*/scene_gt.json"))
        if not scenes:
            raise ValueError(
                f"root: {str(root)!r} is neither a posenet dataset (no dataset.json) nor a BOP "
                f"dataset (no scene_gt.json{' in split ' + repr(split) if split else ''})"
            )
        self.root = root
        self.models_dir = next(
            (
                base / "models"
                for base in (root, root.parent, root.parent.parent)
                if (base / "models").is_dir()
            ),
            None,
        )
        self._scene_files: dict[Path, tuple[dict, dict, dict | None]] = {}
        self.items: list[tuple[Path, int]] = []
        for scene in scenes:
            gt = self._files(scene)[0]
            self.items += [(scene, int(im_id)) for im_id in sorted(gt, key=int)]
        self._models: dict[int, ObjectModel] | None = None

    def _files(self, scene: Path) -> tuple[dict, dict, dict | None]:
        if scene not in self._scene_files:
            info_path = scene / "scene_gt_info.json"
            self._scene_files[scene] = (
                read_json(scene / "scene_gt.json"),
                read_json(scene / "scene_camera.json"),
                read_json(info_path) if info_path.is_file() else None,
            )
        return self._scene_files[scene]

    def __len__(self) -> int:
        return len(self.items)

    @property
    def models(self) -> dict[int, ObjectModel]:
        """obj_id -> ObjectModel from the dataset's ``models/`` folder (millimetres converted)."""
        if self._models is None:
            if self.models_dir is None:
                raise SceneFormatError(
                    f"{self.root}: no models/ folder found beside the BOP scenes"
                )
            from posenet.assets.mesh_import import load_bop_models

            self._models = {m.obj_id: m for m in load_bop_models(self.models_dir)}
        return self._models

    def item(self, k: int) -> dict[str, Any]:
        """The k-th image as a posenet item."""
        scene, im_id = self.items[k]
        gts, cameras, infos = self._files(scene)
        camera = cameras[str(im_id)]
        K = np.asarray(camera["cam_K"], dtype=np.float64).reshape(3, 3)
        rgb_path = next(
            (
                scene / "rgb" / f"{im_id:06d}{ext}"
                for ext in (".png", ".jpg")
                if (scene / "rgb" / f"{im_id:06d}{ext}").is_file()
            ),
            scene / "rgb" / f"{im_id:06d}.png",
        )
        rgb = read_rgb(rgb_path)
        H, W = rgb.shape[:2]
        depth_path = scene / "depth" / f"{im_id:06d}.png"
        raw = _read_png(depth_path, cv2.IMREAD_UNCHANGED)
        depth = (raw.astype(np.float32) * np.float32(camera.get("depth_scale", 1.0) / _MM)).astype(
            np.float32
        )
        mask = np.zeros((H, W), dtype=np.int64)
        objects, amodal, rotations, translations = [], [], [], []
        models = self.models
        for gt_id, gt in enumerate(gts[str(im_id)]):
            name = f"{im_id:06d}_{gt_id:06d}.png"
            visible = _read_png(scene / "mask_visib" / name, cv2.IMREAD_GRAYSCALE) > 0
            full_path = scene / "mask" / name
            full = (
                _read_png(full_path, cv2.IMREAD_GRAYSCALE) > 0 if full_path.is_file() else visible
            )
            mask[visible] = gt_id + 1
            amodal.append(full)
            obj_id = int(gt["obj_id"])
            if obj_id not in models:
                raise SceneFormatError(
                    f"{scene / 'scene_gt.json'}: obj_id {obj_id} is not in {self.models_dir}"
                )
            model = models[obj_id]
            R = np.asarray(gt["cam_R_m2c"], dtype=np.float64).reshape(3, 3)
            t = np.asarray(gt["cam_t_m2c"], dtype=np.float64) / _MM
            rotations.append(R)
            translations.append(t)
            info = infos[str(im_id)][gt_id] if infos is not None else {}
            objects.append(
                {
                    "instance_id": gt_id + 1,
                    "category": model.category,
                    "obj_id": obj_id,
                    "name": model.name,
                    "R": R,
                    "t": t,
                    "scale": model.diagonal,
                    "size": model.extents,
                    "center": model.center,
                    "symmetry": model.symmetry,
                    "handle_visible": None,
                    "visib_fract": float(
                        info.get("visib_fract", visible.sum() / max(full.sum(), 1))
                    ),
                    "bbox_visib": list(info.get("bbox_visib", bounding_box(visible))),
                    "bbox_obj": list(info.get("bbox_obj", bounding_box(full))),
                }
            )
        measured = np.where(depth > 0, mask, 0)
        coords = object_coordinates(
            depth,
            measured,
            K,
            np.array(rotations).reshape(-1, 3, 3),
            np.array(translations).reshape(-1, 3),
        )
        return {
            "rgb": rgb,
            "depth": depth,
            "depth_clean": depth,
            "mask": mask,
            "coords": coords,
            "nocs": nocs_from_coords(coords, measured, objects),
            "amodal": np.array(amodal, dtype=bool).reshape(-1, H, W),
            "K": K,
            "objects": objects,
            "scene_id": int(scene.name) if scene.name.isdigit() else 0,
            "im_id": im_id,
            "split": scene.parent.name,
        }
