"""``SceneDataset``: a torch Dataset over generated scenes (native format), NOCS CAMERA / REAL275
scenes or BOP scenes.

Items are dicts of numpy arrays and plain values::

    rgb          (H, W, 3) uint8
    depth        (H, W) float32 metres, 0 = no measurement
    depth_clean  (H, W) float32, the label depth (equals depth without a sensor model)
    mask         (H, W) int64 instance ids, 0 = background
    coords       (H, W, 3) float32 object coordinates (object frame, metres), 0 off the instances
    nocs         (H, W, 3) float32 NOCS coordinates in [0, 1]^3, 0 off the instances
    amodal       (N, H, W) bool amodal masks, instance-id order
    K            (3, 3) float64 OpenCV intrinsics
    objects      list of dicts: instance_id, category, obj_id, name, R (3, 3), t (3,), scale,
                 size (3,), center (3,), symmetry (a Symmetry), handle_visible, visib_fract,
                 bbox_visib, bbox_obj (x, y, w, h)
    scene_id     int (BOP: the BOP scene id, NOCS: the image folder's number, with im_id alongside)
    split        "train" / "val" / "test"
    table_normal (3,) float64 upward normal of the support plane in the camera frame, or None
                 (random layouts, NOCS and BOP scenes)

NOCS datasets (:mod:`posenet.data.nocs_reader`) keep their split names: CAMERA's train/val are
"train"/"val", REAL's train/test "train"/"test". Their objects' frame is the NOCS box (``center``
0) and ``amodal`` holds the visible masks.

Convention:
    ``nocs = (coords - center) / scale + 0.5`` per instance, with ``center`` the object's
    bounding-box centre and ``scale`` its diagonal (NOCS); the category-level pose is
    ``x = scale * R (nocs - 0.5) + R center + t``.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

import numpy as np
from torch.utils.data import Dataset

from posenet.assets.model import ObjectModel
from posenet.data.nocs_coordinates import nocs_points
from posenet.data.scene_format import (
    SPLIT_NAMES,
    SceneFormatError,
    is_complete_scene,
    read_dataset_info,
    read_models,
    read_npz,
    read_rgb,
    read_scene_meta,
    scene_dir,
)
from posenet.geometry.symmetry import Symmetry

__all__ = ["SceneDataset", "default_split"]


def _check_split(split: str | None) -> str | None:
    if split is not None and split not in SPLIT_NAMES:
        raise ValueError(f"split: expected None or one of {list(SPLIT_NAMES)}, got {split!r}")
    return split


def default_split(root: str | Path, stage: str) -> str | None:
    """The split that a data module's stage reads from ``root`` when its source names none.

    The stage's own name, except for NOCS datasets, which lack one of the three splits: CAMERA's
    test stage reads its val split (CAMERA25, the split NOCS papers test on), and a stage whose
    split a NOCS root does not hold (REAL's val) reads nothing (None).

    Args:
        root: a dataset root (it need not exist yet).
        stage: ``"train"``, ``"val"`` or ``"test"``.

    Example:
        >>> default_split("data/nocs", "val")
        'val'
    """
    from posenet.data.nocs_reader import find_nocs_layout

    root = Path(root)
    layout = None if (root / "dataset.json").is_file() else find_nocs_layout(root)
    if layout is None or stage in layout.split_names:
        return stage
    if stage == "test" and layout.kind == "camera" and "val" in layout.split_names:
        return "val"
    return None


class SceneDataset(Dataset):
    """Scenes of a dataset root: native (``dataset.json``), NOCS (CAMERA or REAL275) or BOP
    (``scene_gt.json`` files), detected in that order.

    Args:
        root: the dataset root. A native root holds ``dataset.json``; a NOCS root holds image
            folders with ``{image:04d}_color.png`` files in split folders (CAMERA ``train/``,
            ``val/``; REAL ``real_train/``, ``real_test/`` or ``train/``, ``test/``), or is one
            split folder or one image folder (:mod:`posenet.data.nocs_reader`); a BOP root holds
            scene folders with ``scene_gt.json`` directly, in split folders (``train/``,
            ``val/``, ``test/``), or is itself one scene folder.
        split: ``None`` (all scenes) or ``"train"``, ``"val"``, ``"test"``.

    Attributes:
        root: the root.
        layout: ``"native"``, ``"nocs"`` or ``"bop"``.
        split: the split asked for.
        scene_ids: native layout: the scene index of each item.

    Raises:
        ValueError: a missing root, an unknown layout or split, or an incomplete dataset; file
            errors name the path.
    """

    def __init__(self, root: str | Path, split: str | None = None) -> None:
        self.root = Path(root)
        self.split = _check_split(split)
        if not self.root.is_dir():
            raise ValueError(f"root: {str(self.root)!r} is not an existing directory")
        self._models: Mapping[int, ObjectModel] | None = None
        if (self.root / "dataset.json").is_file():
            self.layout = "native"
            info = read_dataset_info(self.root)
            self.info = info
            splits = info["splits"]["scenes"]
            ids = [i for i in range(int(info["num_scenes"])) if split is None or splits[i] == split]
            # Every file of every scene, not only meta.json: a damaged scene fails here, at once,
            # rather than in a loader process hours into training (about 30 ms more per 1,000
            # scenes than the meta.json test).
            missing = [i for i in ids if not is_complete_scene(scene_dir(self.root, i))]
            if missing:
                raise ValueError(
                    f"root: {str(self.root)!r} is incomplete: {len(missing)} of {len(ids)} "
                    f"scenes are missing or lack a file (first {missing[0]:06d}); run the "
                    "generator again with the same config and seed to finish it"
                )
            self._items: list[Any] = ids
            self.scene_ids: list[int] = ids
        else:
            from posenet.data.bop_reader import BopScenes
            from posenet.data.nocs_reader import NocsScenes, find_nocs_layout

            if find_nocs_layout(self.root) is not None:
                self.layout = "nocs"
                self._reader: BopScenes | NocsScenes = NocsScenes(self.root, split)
            else:
                self.layout = "bop"
                self._reader = BopScenes(self.root, split)
            self._items = list(range(len(self._reader)))

    def __len__(self) -> int:
        return len(self._items)

    @property
    def models(self) -> Mapping[int, ObjectModel]:
        """obj_id -> ObjectModel, loaded once from the dataset's models folder (NOCS: each mesh
        when first asked for)."""
        if self._models is None:
            self._models = (
                read_models(self.root / "models")
                if self.layout == "native"
                else self._reader.models
            )
        return self._models

    def __getitem__(self, index: int) -> dict[str, Any]:
        if not -len(self) <= index < len(self):
            raise IndexError(f"index: {index} out of range for {len(self)} scenes")
        if self.layout != "native":
            return self._reader.item(self._items[index])
        scene = self._items[index]
        directory = scene_dir(self.root, scene)
        meta = read_scene_meta(directory)
        H, W = meta["image_size"]
        arrays = read_npz(directory / "labels.npz")
        path = directory / "labels.npz"
        try:
            depth, mask8, coords_fg, amodal_bits = (
                arrays[k] for k in ("depth", "mask", "coords", "amodal")
            )
        except KeyError as err:
            raise SceneFormatError(f"{path}: missing array {err}") from None
        fg = mask8 > 0
        if depth.shape != (H, W) or mask8.shape != (H, W) or coords_fg.shape != (int(fg.sum()), 3):
            raise SceneFormatError(
                f"{path}: array shapes do not match the image size {H}x{W} and the mask"
            )
        objects = [
            dict(
                o,
                R=np.asarray(o["R"]),
                t=np.asarray(o["t"]),
                size=np.asarray(o["size"]),
                center=np.asarray(o["center"]),
                symmetry=Symmetry.from_dict(o["symmetry"]),
            )
            for o in meta["objects"]
        ]
        # Integer indices scatter twice as fast as the boolean mask.
        pixels = np.flatnonzero(fg)
        coords = np.zeros((H * W, 3), dtype=np.float32)
        coords[pixels] = coords_fg
        nocs = np.zeros((H * W, 3), dtype=np.float32)
        nocs[pixels] = nocs_points(coords_fg, mask8.reshape(-1)[pixels], objects)
        rgb = read_rgb(directory / "rgb.png")
        if rgb.shape != (H, W, 3):
            raise SceneFormatError(
                f"{directory / 'rgb.png'}: expected a {H}x{W} image, got {rgb.shape[:2]}"
            )
        return {
            "rgb": rgb,
            "depth": depth,
            "depth_clean": arrays.get("depth_clean", depth),
            "mask": mask8.astype(np.int64),
            "coords": coords.reshape(H, W, 3),
            "nocs": nocs.reshape(H, W, 3),
            "amodal": np.unpackbits(amodal_bits, axis=-1, count=W).view(bool),
            "K": np.asarray(meta["K"], dtype=np.float64),
            "objects": objects,
            "scene_id": int(meta["scene_id"]),
            "split": meta["split"],
            "table_normal": None
            if meta.get("table_normal") is None
            else np.asarray(meta["table_normal"], dtype=np.float64),
        }
