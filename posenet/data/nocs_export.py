"""Export of a native dataset to the NOCS layouts that the authors' loader (hughw19/NOCS_CVPR2019
``dataset.py``) and SPD's preprocessing walk: REAL275-style (default) or CAMERA-style. The files
are those of :mod:`posenet.data.nocs_format`; :mod:`posenet.data.nocs_reader` reads them back.

Layout ``"real"``::

    out/{split}/scene_<k>/{image:04d}_color.png, _depth.png (uint16 mm), _mask.png,
                          _coord.png, _meta.txt ("inst_id class_id name"), _label.pkl
    out/obj_models/real_{split}/<name>.obj (metres), <name>.txt (extents x y z, metres)

Layout ``"camera"``::

    out/{split}/{folder:05d}/{image:04d}_color.png, _depth.png (three 8-bit channels),
                             _mask.png, _coord.png, _meta.txt ("inst_id class_id synset_id
                             model_id"), _label.pkl
    out/obj_models/{split}/<synset>/<name>/model.obj (unit box diagonal, z negated), bbox.txt

Both: ``out/obj_models/mug_meta.pkl`` (SPD's mug re-centring, with the labels) and
``out/camera.json`` (``fx fy cx cy width height``; not a NOCS file: NOCS's loaders assume the
published intrinsics, posenet's reader uses this file). Set the authors' ``OBJ_MODEL_DIR`` to
``out/obj_models``.

Grouping: the native scenes of a split, in ascending scene id, fill image folders in order: the
k-th scene of a split is image ``k % n`` of folder ``k // n``, with n = 10 for CAMERA (the
authors' CAMERA loader derives folder and image from an index as ``i // 10``, ``i % 10``) and
n = 1,000 for REAL (folders ``scene_1``, ``scene_2``, ...). Every native split gets its folder:
the authors' loaders read CAMERA's train, val and test folders and REAL's train and test ones
(REAL's val folder is read by posenet only).

Contents: one meta line per native object, each ending in a newline, instance ids as in the
scene (from 1); objects without a category get class 0 (a background object to every NOCS
reader) and, for CAMERA, synset ``00000000``. The mask keeps the objects' ids and writes the
rest (table, distractors, nothing) as 255. ``_label.pkl`` (``labels=True``) holds SPD's keys for
the objects with a category and visible pixels: ``class_ids``, ``bboxes`` (y1, x1, y2, x2, ends
exclusive), ``instance_ids``, ``model_list``, ``scales``, ``rotations``, ``translations``,
``size``, ``poses`` (4x4 ``[s R | T]``) and ``handle_visibility``; a mug's pose is SPD's
re-centred one, whose ``mug_meta.pkl`` entry ``[shift, s0]`` is ``shift = center / diagonal``
(the posenet frame's origin, on the body's axis) and ``s0 = diagonal / |2 max |p||``.

Convention:
    An object's NOCS pose is ``s = diagonal``, ``T = R center + t``
    (:meth:`posenet.assets.model.ObjectModel.nocs_pose`); models are written in their NOCS box
    frame (centred on the box). Depth is rounded to millimetres, the coordinate map to 1/255.
"""

from __future__ import annotations

import pickle
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from posenet.assets.categories import CATEGORY_IDS
from posenet.assets.model import ObjectModel
from posenet.atomic_io import write_atomic
from posenet.data.dataset import SceneDataset
from posenet.data.labels import bounding_box
from posenet.data.nocs_format import (
    CAMERA_IMAGES_PER_FOLDER,
    DISTRACTOR_SYNSET,
    MASK_BACKGROUND,
    NOCS_KINDS,
    SYNSETS,
    encode_camera_depth,
    encode_coord_png,
)
from posenet.data.scene_format import write_json, write_png

__all__ = ["REAL_IMAGES_PER_FOLDER", "export_nocs"]

REAL_IMAGES_PER_FOLDER = 1000
"""Images per REAL scene folder the exporter writes (four-digit ids allow up to 10,000)."""

_PICKLE_PROTOCOL = 4


def _check_name(model: ObjectModel) -> str:
    name = model.name
    if not name or any(c.isspace() for c in name) or any(c in name for c in "/\\"):
        raise ValueError(
            f"root: model name {name!r} (obj_id {model.obj_id}) cannot be a NOCS model name "
            "(no whitespace or path separators: meta lines are split by spaces)"
        )
    return name


def _obj_text(vertices: np.ndarray, faces: np.ndarray) -> str:
    lines = [f"v {x:.9g} {y:.9g} {z:.9g}" for x, y, z in vertices]
    lines += [f"f {a + 1} {b + 1} {c + 1}" for a, b, c in faces]
    return "\n".join(lines) + "\n"


def _write_pickle(path: str | Path, payload: Any) -> None:
    # Plain pickling: the reader admits only NumPy arrays and plain containers
    # (posenet.safe_pickle.load_numpy_pickle), which is all that is written here.
    write_atomic(path, pickle.dumps(payload, protocol=_PICKLE_PROTOCOL))


def _numbers(values: np.ndarray) -> str:
    return " ".join(repr(float(v)) for v in values) + "\n"


def _write_model(obj_models: Path, split: str, model: ObjectModel, layout: str) -> None:
    name = _check_name(model)
    vertices = np.asarray(model.mesh.vertices, dtype=np.float64) - model.center
    faces = np.asarray(model.mesh.faces)
    if layout == "real":
        folder = obj_models / f"real_{split}"
        folder.mkdir(parents=True, exist_ok=True)
        write_atomic(folder / f"{name}.obj", _obj_text(vertices, faces))
        write_atomic(folder / f"{name}.txt", _numbers(model.extents))
        return
    synset = SYNSETS.get(model.category, DISTRACTOR_SYNSET)
    folder = obj_models / split / synset / name
    folder.mkdir(parents=True, exist_ok=True)
    # CAMERA's files have z negated (the authors' loader negates it back); the mirror reverses
    # the triangles' winding, which is reversed too to keep the normals outward.
    stored = vertices / model.diagonal * np.array([1.0, 1.0, -1.0])
    write_atomic(folder / "model.obj", _obj_text(stored, faces[:, ::-1]))
    write_atomic(folder / "bbox.txt", _numbers(stored.max(axis=0)) + _numbers(stored.min(axis=0)))


def _mug_recentring(model: ObjectModel) -> tuple[np.ndarray, float]:
    """SPD's ``[shift, s0]`` of a posenet mug, whose origin lies on its body's axis."""
    half = np.abs(np.asarray(model.mesh.vertices, dtype=np.float64)).max(axis=0)
    return model.center / model.diagonal, model.diagonal / float(np.linalg.norm(2.0 * half))


def _label(item: dict[str, Any], models: Mapping[int, ObjectModel]) -> dict[str, Any]:
    """SPD's ``_label.pkl`` dict of one scene."""
    rows = []
    for obj in item["objects"]:
        visible = item["mask"] == obj["instance_id"]
        if obj.get("category") not in CATEGORY_IDS or not visible.any():
            continue
        model = models[int(obj["obj_id"])]
        R = np.asarray(obj["R"], dtype=np.float64)
        s, _, T = model.nocs_pose(R, obj["t"])
        size = model.extents / model.diagonal
        if obj["category"] == "mug":
            shift, s0 = _mug_recentring(model)
            T = T - s * R @ shift
            s = s / s0
            size = 2.0 * np.abs(np.asarray(model.mesh.vertices)).max(axis=0) / model.diagonal * s0
        x, y, w, h = bounding_box(visible)
        handle = obj.get("handle_visible")
        rows.append((obj, s, R, T, size, [y, x, y + h, x + w], 0 if handle is False else 1))
    poses = np.tile(np.eye(4), (len(rows), 1, 1))
    for k, (_, s, R, T, *_) in enumerate(rows):
        poses[k, :3, :3] = s * R
        poses[k, :3, 3] = T
    return {
        "class_ids": np.array([CATEGORY_IDS[r[0]["category"]] for r in rows], dtype=np.int64),
        "bboxes": np.array([r[5] for r in rows], dtype=np.int32).reshape(-1, 4),
        "instance_ids": [int(r[0]["instance_id"]) for r in rows],
        "model_list": [str(r[0]["name"]) for r in rows],
        "size": np.array([r[4] for r in rows], dtype=np.float64).reshape(-1, 3),
        "scales": np.array([r[1] for r in rows], dtype=np.float32),
        "rotations": np.array([r[2] for r in rows], dtype=np.float32).reshape(-1, 3, 3),
        "translations": np.array([r[3] for r in rows], dtype=np.float32).reshape(-1, 3),
        "poses": poses.astype(np.float32),
        "handle_visibility": np.array([r[6] for r in rows], dtype=np.int64),
    }


def export_nocs(
    root: str | Path, output_dir: str | Path, layout: str = "real", labels: bool = True
) -> Path:
    """Write a native dataset in a NOCS layout (see the module docstring).

    Args:
        root: native dataset root.
        output_dir: target root (created); one folder per split, ``obj_models/`` and
            ``camera.json`` in it.
        layout: ``"real"`` (REAL275's scene folders) or ``"camera"`` (CAMERA's folders of 10).
        labels: write SPD's ``_label.pkl`` per image (and ``obj_models/mug_meta.pkl``); False
            writes the files of NOCS's release only.

    Returns:
        the target root.

    Raises:
        ValueError: not a native dataset, an unknown layout, an instance id beyond the 8-bit
            mask, a model name a meta line cannot hold.
    """
    if layout not in NOCS_KINDS:
        raise ValueError(f"layout: expected one of {list(NOCS_KINDS)}, got {layout!r}")
    dataset = SceneDataset(root)
    if dataset.layout != "native":
        raise ValueError(f"root: {str(root)!r} is not a native posenet dataset (no dataset.json)")
    models = dataset.models
    out = Path(output_dir)
    out.mkdir(parents=True, exist_ok=True)
    per_folder = CAMERA_IMAGES_PER_FOLDER if layout == "camera" else REAL_IMAGES_PER_FOLDER
    ranks: dict[str, int] = {}
    used: dict[str, set[int]] = {}
    for index in range(len(dataset)):
        item = dataset[index]
        split = item["split"]
        folder_number, image = divmod(ranks.get(split, 0), per_folder)
        ranks[split] = ranks.get(split, 0) + 1
        name = f"{folder_number:05d}" if layout == "camera" else f"scene_{folder_number + 1}"
        folder = out / split / name
        folder.mkdir(parents=True, exist_ok=True)
        stem = folder / f"{image:04d}"
        mask = item["mask"]
        if mask.max(initial=0) >= MASK_BACKGROUND:
            raise ValueError(
                f"root: scene {item['scene_id']:06d} has instance id {mask.max()}, beyond NOCS's "
                "8-bit mask"
            )
        write_png(f"{stem}_color.png", cv2.cvtColor(item["rgb"], cv2.COLOR_RGB2BGR))
        depth_mm = np.clip(np.rint(item["depth"] * 1000.0), 0, 65535).astype(np.uint16)
        write_png(
            f"{stem}_depth.png", encode_camera_depth(depth_mm) if layout == "camera" else depth_mm
        )
        write_png(f"{stem}_mask.png", np.where(mask > 0, mask, MASK_BACKGROUND).astype(np.uint8))
        coord = encode_coord_png(item["nocs"], mask)
        write_png(f"{stem}_coord.png", cv2.cvtColor(coord, cv2.COLOR_RGB2BGR))
        lines = []
        for obj in item["objects"]:
            model = models[int(obj["obj_id"])]
            used.setdefault(split, set()).add(int(obj["obj_id"]))
            words = [_check_name(model)]
            if layout == "camera":
                words.insert(0, SYNSETS.get(obj.get("category"), DISTRACTOR_SYNSET))
            class_id = CATEGORY_IDS.get(obj.get("category"), 0)
            lines.append(" ".join([str(obj["instance_id"]), str(class_id), *words]) + "\n")
        write_atomic(f"{stem}_meta.txt", "".join(lines))
        if labels:
            _write_pickle(f"{stem}_label.pkl", _label(item, models))
    obj_models = out / "obj_models"
    for split, obj_ids in sorted(used.items()):
        for obj_id in sorted(obj_ids):
            _write_model(obj_models, split, models[obj_id], layout)
    mugs = sorted({i for ids in used.values() for i in ids if models[i].category == "mug"})
    if labels and mugs:
        obj_models.mkdir(parents=True, exist_ok=True)
        _write_pickle(
            obj_models / "mug_meta.pkl",
            {models[i].name: list(_mug_recentring(models[i])) for i in mugs},
        )
    H, W = dataset.info["image_size"]
    K = np.asarray(dataset.info["K"], dtype=np.float64)
    write_json(
        out / "camera.json",
        {"fx": K[0, 0], "fy": K[1, 1], "cx": K[0, 2], "cy": K[1, 2], "width": W, "height": H},
    )
    return out
