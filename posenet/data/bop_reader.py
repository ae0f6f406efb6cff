"""BOP datasets (https://bop.felk.cvut.cz/datasets/) read as posenet scene items.

The layout is the one :mod:`posenet.data.bop_export` writes (its docstring lists the files);
:class:`BopScenes` reads it, and the released BOP datasets in the same layout.

Convention:
    BOP files are in millimetres; posenet converts at this boundary.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import cv2
import numpy as np

from posenet.assets.model import ObjectModel
from posenet.data.labels import bounding_box, object_coordinates
from posenet.data.nocs_coordinates import nocs_from_coords
from posenet.data.scene_format import SceneFormatError, read_image, read_json, read_rgb

__all__ = ["MILLIMETRES", "BopScenes"]

MILLIMETRES = 1000.0
"""Millimetres per metre: BOP files are in millimetres."""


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
                f"root: {str(root)!r} is neither a posenet dataset (no dataset.json), a NOCS "
                "dataset (no image folders with *_color.png) nor a BOP dataset (no "
                f"scene_gt.json{' in split ' + repr(split) if split else ''})"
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
        raw = read_image(depth_path, cv2.IMREAD_UNCHANGED)
        depth = (
            raw.astype(np.float32) * np.float32(camera.get("depth_scale", 1.0) / MILLIMETRES)
        ).astype(np.float32)
        mask = np.zeros((H, W), dtype=np.int64)
        objects, amodal, rotations, translations = [], [], [], []
        models = self.models
        for gt_id, gt in enumerate(gts[str(im_id)]):
            name = f"{im_id:06d}_{gt_id:06d}.png"
            visible = read_image(scene / "mask_visib" / name, cv2.IMREAD_GRAYSCALE) > 0
            full_path = scene / "mask" / name
            full = (
                read_image(full_path, cv2.IMREAD_GRAYSCALE) > 0 if full_path.is_file() else visible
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
            t = np.asarray(gt["cam_t_m2c"], dtype=np.float64) / MILLIMETRES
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
