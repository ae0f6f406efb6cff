"""posenet's native dataset format on disk: writing and reading, atomically and byte-for-byte
deterministically. data/README.md documents the layout for readers without posenet.

Layout::

    root/dataset.json                 format name and version, generator config, seed,
                                      num_scenes, camera, per-scene split list
    root/models/models.json           one entry per object (name, obj_id, category, split, params,
                                      symmetry, center, extents, diagonal, diameter, file)
    root/models/<name>.ply            binary PLY mesh (float32 vertices) in metres, object frame
    root/scenes/{scene:06d}/rgb.png   8-bit RGB
    root/scenes/{scene:06d}/labels.npz
    root/scenes/{scene:06d}/meta.json K, image size, split, per-object labels

``labels.npz`` is a zip of ``.npy`` files (``numpy.load`` reads it):

    depth       (H, W) float32 metres, 0 = no surface (noisy when a sensor model is on)
    depth_clean (H, W) float32, only with a sensor model: the label-pass depth
    mask        (H, W) uint8 instance ids, 0 = background, table and distractors, deflate
    coords      (F, 3) float32 object coordinates of the F pixels with mask > 0, row-major
                pixel order, stored (incompressible floats); scatter with
                ``img[mask > 0] = coords``
    amodal      (N, H, ceil(W / 8)) uint8, amodal masks bit-packed along x
                (``numpy.unpackbits(a, axis=-1, count=W)``), instance-id order, deflate

Depth maps are stored uncompressed by default: deflate (level 1) shrinks their float32 noise
bits only by a third and costs about 30 ms per 640x480 map, more than rendering the scene;
``depth_compression=True`` (config ``storage.depth_compression``) trades that time for size. The
other arrays are deflated at level 1 (they shrink 50-100x in about a millisecond).

Determinism: zip entries carry a fixed timestamp (1980-01-01) and permissions, JSON is written
with sorted keys, and PNG/PLY encoders are deterministic, so the same seed gives the same bytes.
Atomicity: every file is written to a temporary name in its directory and renamed; a scene is
written into ``scenes/.tmp-{scene:06d}-<pid>`` and renamed to its final name as a whole, so a scene
directory exists only when it is complete.
"""

from __future__ import annotations

import io
import json
import os
import shutil
import zipfile
import zlib
from collections.abc import Collection, Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import trimesh

from posenet.assets.model import ObjectModel
from posenet.atomic_io import atomic_destination, write_atomic
from posenet.data.labels import SceneLabels
from posenet.geometry.symmetry import Symmetry

__all__ = [
    "FORMAT_NAME",
    "FORMAT_VERSION",
    "SCENE_FILES",
    "SPLIT_NAMES",
    "SceneFormatError",
    "complete_scenes",
    "is_complete_scene",
    "is_native_dataset",
    "read_dataset_info",
    "read_image",
    "read_json",
    "read_models",
    "read_npz",
    "read_rgb",
    "read_scene_meta",
    "remove_partial_scenes",
    "scene_dir",
    "write_dataset_info",
    "write_json",
    "write_models",
    "write_png",
    "write_npz",
    "write_scene",
]

FORMAT_NAME = "posenet-scenes"
FORMAT_VERSION = 1
SPLIT_NAMES = ("train", "val", "test")
SCENE_FILES = ("rgb.png", "labels.npz", "meta.json")
"""The files of every scene directory."""
_ZIP_DATE = (1980, 1, 1, 0, 0, 0)
_DEFLATE_LEVEL = 1
_TMP_PREFIX = ".tmp-"


class SceneFormatError(ValueError):
    """A dataset file is missing, unreadable or inconsistent; the message names the path."""


# ---------------------------------------------------------------------------------------- files
def write_json(path: str | Path, payload: Any) -> None:
    """Write ``payload`` as JSON (sorted keys, 1-space indent) atomically."""
    write_atomic(path, json.dumps(payload, indent=1, sort_keys=True, allow_nan=False) + "\n")


def read_json(path: str | Path) -> Any:
    """A JSON file; raises :class:`SceneFormatError` naming a missing or unreadable file."""
    path = Path(path)
    try:
        return json.loads(path.read_text())
    except FileNotFoundError:
        raise SceneFormatError(f"{path}: file is missing") from None
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as err:
        raise SceneFormatError(f"{path}: not a readable JSON file ({err})") from None


def write_npz(
    path: str | Path, arrays: Mapping[str, np.ndarray], compress: Collection[str] = ()
) -> None:
    """Write arrays into an ``.npz`` readable by ``numpy.load``, with deterministic bytes.

    Args:
        path: target file; written to a temporary name and renamed.
        arrays: name -> array; stored as ``<name>.npy`` entries in this order.
        compress: names of arrays to deflate (level 1); the others are stored.
    """
    with atomic_destination(path) as tmp, zipfile.ZipFile(tmp, "w", allowZip64=True) as archive:
        for name, array in arrays.items():
            buffer = io.BytesIO()
            np.lib.format.write_array(buffer, np.ascontiguousarray(array), allow_pickle=False)
            info = zipfile.ZipInfo(f"{name}.npy", date_time=_ZIP_DATE)
            info.external_attr = 0o644 << 16
            if name in compress:
                info.compress_type = zipfile.ZIP_DEFLATED
                archive.writestr(info, buffer.getbuffer(), compresslevel=_DEFLATE_LEVEL)
            else:
                info.compress_type = zipfile.ZIP_STORED
                archive.writestr(info, buffer.getbuffer())


def read_npz(path: str | Path) -> dict[str, np.ndarray]:
    """All arrays of an ``.npz`` file; raises :class:`SceneFormatError` naming a bad file."""
    path = Path(path)
    try:
        with np.load(path, allow_pickle=False) as data:
            return {name: data[name] for name in data.files}
    except FileNotFoundError:
        raise SceneFormatError(f"{path}: file is missing") from None
    except (OSError, ValueError, zipfile.BadZipFile, EOFError, zlib.error) as err:
        raise SceneFormatError(f"{path}: not a readable .npz file ({err})") from None


def read_image(path: str | Path, flags: int = cv2.IMREAD_UNCHANGED) -> np.ndarray:
    """An image as ``cv2.imread(path, flags)`` reads it (BGR channel order); raises
    :class:`SceneFormatError` naming a missing or unreadable file."""
    path = Path(path)
    if not path.is_file():
        raise SceneFormatError(f"{path}: file is missing")
    image = cv2.imread(str(path), flags)
    if image is None:
        raise SceneFormatError(f"{path}: not a readable image")
    return image


def read_rgb(path: str | Path) -> np.ndarray:
    """(H, W, 3) uint8 RGB image; raises :class:`SceneFormatError` naming a bad file."""
    return cv2.cvtColor(read_image(path, cv2.IMREAD_COLOR), cv2.COLOR_BGR2RGB)


def write_png(path: str | Path, image: np.ndarray, compression: int = 1) -> None:
    """Write an image as PNG atomically (8-bit gray/BGR or 16-bit gray, as ``cv2.imwrite``).

    Args:
        path: target file.
        image: (H, W) or (H, W, 3) array, channels in OpenCV's BGR order.
        compression: zlib level 0-9.
    """
    path = Path(path)
    # The "sub" filter with run-length matching encodes rendered images about twice as fast as
    # libpng's adaptive default, and smaller.
    params = [
        cv2.IMWRITE_PNG_COMPRESSION,
        int(compression),
        cv2.IMWRITE_PNG_FILTER,
        cv2.IMWRITE_PNG_FILTER_SUB,
        cv2.IMWRITE_PNG_STRATEGY,
        cv2.IMWRITE_PNG_STRATEGY_RLE,
    ]
    ok, data = cv2.imencode(".png", np.ascontiguousarray(image), params)
    if not ok:
        raise SceneFormatError(f"{path}: PNG encoding failed")
    write_atomic(path, data.tobytes())


# ---------------------------------------------------------------------------------------- models
def write_models(models_dir: str | Path, models: Sequence[ObjectModel]) -> None:
    """Write meshes (binary PLY, float32 vertices, metres) and ``models.json``, which is written
    last. The generator renders the meshes read back from these files, so labels and
    ``models.json`` describe exactly the stored geometry.

    Args:
        models_dir: target folder (created).
        models: objects with unique names and obj_ids.
    """
    models_dir = Path(models_dir)
    names = [m.name for m in models]
    ids = [int(m.obj_id) for m in models]
    if len(set(names)) != len(names) or len(set(ids)) != len(ids):
        raise ValueError("models: names and obj_ids must be unique")
    for name in names:
        if not name or any(c in name for c in "/\\") or name.startswith("."):
            raise ValueError(f"models: name {name!r} cannot be used as a file name")
    models_dir.mkdir(parents=True, exist_ok=True)
    entries = []
    for model in models:
        file_name = f"{model.name}.ply"
        write_atomic(
            models_dir / file_name,
            trimesh.exchange.ply.export_ply(
                model.mesh, encoding="binary", include_attributes=False
            ),
        )
        entries.append(
            {
                "name": model.name,
                "obj_id": int(model.obj_id),
                "category": model.category,
                "split": model.split,
                "params": model.params,
                "symmetry": model.symmetry.to_dict(),
                "center": [float(v) for v in model.center],
                "extents": [float(v) for v in model.extents],
                "diagonal": model.diagonal,
                "diameter": model.diameter,
                "file": file_name,
            }
        )
    write_json(models_dir / "models.json", {"unit": "m", "models": entries})


def read_models(models_dir: str | Path) -> dict[int, ObjectModel]:
    """Load ``models.json`` and the meshes it names: obj_id -> :class:`ObjectModel`."""
    models_dir = Path(models_dir)
    index = read_json(models_dir / "models.json")
    models: dict[int, ObjectModel] = {}
    try:
        entries = index["models"]
    except (KeyError, TypeError):
        raise SceneFormatError(f"{models_dir / 'models.json'}: missing key 'models'") from None
    for entry in entries:
        path = models_dir / entry["file"]
        if not path.is_file():
            raise SceneFormatError(f"{path}: mesh file named in models.json is missing")
        try:
            mesh = trimesh.load(path, file_type="ply", process=False, force="mesh")
        except Exception as err:  # noqa: BLE001 - trimesh raises many types for bad files
            raise SceneFormatError(f"{path}: not a readable PLY mesh ({err})") from None
        try:
            model = ObjectModel(
                name=entry["name"],
                obj_id=int(entry["obj_id"]),
                mesh=mesh,
                symmetry=Symmetry.from_dict(entry.get("symmetry", {})),
                category=entry.get("category"),
                split=entry.get("split", "all"),
                params=entry.get("params", {}),
            )
        except ValueError as err:
            raise SceneFormatError(f"{path}: {err}") from None
        models[model.obj_id] = model
    return models


# ---------------------------------------------------------------------------------------- dataset
def write_dataset_info(root: str | Path, info: Mapping[str, Any]) -> None:
    """Write ``root/dataset.json`` (adds the format name and version)."""
    write_json(
        Path(root) / "dataset.json", {"format": FORMAT_NAME, "version": FORMAT_VERSION, **info}
    )


def is_native_dataset(root: str | Path) -> bool:
    """Whether ``root`` holds a ``dataset.json``."""
    return (Path(root) / "dataset.json").is_file()


def read_dataset_info(root: str | Path) -> dict[str, Any]:
    """``root/dataset.json``, checked for the format name and a supported version."""
    path = Path(root) / "dataset.json"
    info = read_json(path)
    if not isinstance(info, dict) or info.get("format") != FORMAT_NAME:
        raise SceneFormatError(
            f"{path}: not a {FORMAT_NAME} dataset (format {info.get('format')!r})"
        )
    if int(info.get("version", -1)) > FORMAT_VERSION:
        raise SceneFormatError(
            f"{path}: format version {info.get('version')} is newer than this posenet reads "
            f"({FORMAT_VERSION})"
        )
    return info


def scene_dir(root: str | Path, index: int) -> Path:
    """``root/scenes/{index:06d}``."""
    return Path(root) / "scenes" / f"{int(index):06d}"


def is_complete_scene(directory: str | Path) -> bool:
    """Whether a scene directory holds every file of :data:`SCENE_FILES`.

    A scene is renamed into place only when complete, so a file missing from a scene directory
    means damage after the fact (a deleted or lost file); the stat calls cost about 50 ms per
    1,000 scenes.
    """
    directory = Path(directory)
    return all((directory / name).is_file() for name in SCENE_FILES)


def complete_scenes(root: str | Path) -> set[int]:
    """Indices of the scenes whose directory exists under its final name with all its files."""
    scenes = Path(root) / "scenes"
    if not scenes.is_dir():
        return set()
    return {int(p.name) for p in scenes.iterdir() if p.name.isdigit() and is_complete_scene(p)}


def remove_partial_scenes(root: str | Path, indices: Iterable[int] | None = None) -> int:
    """Delete temporary scene directories left by an interrupted run; returns how many.

    Args:
        root: dataset root.
        indices: only the temporary directories of these scenes (a shard's); None: all.
    """
    scenes = Path(root) / "scenes"
    if not scenes.is_dir():
        return 0
    wanted = None if indices is None else {int(i) for i in indices}
    partial = [
        p
        for p in scenes.iterdir()
        if p.name.startswith(_TMP_PREFIX)
        and (wanted is None or _temporary_scene_index(p.name) in wanted)
    ]
    for path in partial:
        shutil.rmtree(path, ignore_errors=True)
    return len(partial)


def _temporary_scene_index(name: str) -> int | None:
    # write_scene's temporary names: ".tmp-{index:06d}-{pid}".
    index = name[len(_TMP_PREFIX) :].split("-", 1)[0]
    return int(index) if index.isdigit() else None


# ---------------------------------------------------------------------------------------- scenes
def write_scene(
    root: str | Path,
    index: int,
    rgb: np.ndarray,
    labels: SceneLabels,
    split: str,
    png_compression: int = 0,
    depth_compression: bool = False,
) -> Path:
    """Write one scene atomically.

    Args:
        root: dataset root.
        index: scene index.
        rgb: (H, W, 3) uint8 RGB image.
        labels: the scene's labels.
        split: ``"train"``, ``"val"`` or ``"test"``.
        png_compression: zlib level of the PNG (0-9): 0 stores (about 2 ms and 900 KB at
            640x480), 1 compresses about 4x for about 9 ms more.
        depth_compression: deflate the depth maps (slower, about a third smaller).

    Returns:
        the scene directory.
    """
    final = scene_dir(root, index)
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = final.parent / f"{_TMP_PREFIX}{final.name}-{os.getpid()}"
    if tmp.exists():
        shutil.rmtree(tmp)
    tmp.mkdir()
    H, W = labels.mask.shape
    write_png(tmp / "rgb.png", cv2.cvtColor(rgb, cv2.COLOR_RGB2BGR), png_compression)
    arrays = {"depth": labels.depth.astype(np.float32)}
    noisy = labels.depth_clean is not labels.depth
    if noisy:
        arrays["depth_clean"] = labels.depth_clean.astype(np.float32)
    arrays["mask"] = labels.mask.astype(np.uint8)
    arrays["coords"] = labels.coords.astype(np.float32)
    arrays["amodal"] = np.packbits(labels.amodal.reshape(-1, H, W), axis=-1)
    compress = ("mask", "amodal") + (("depth", "depth_clean") if depth_compression else ())
    write_npz(tmp / "labels.npz", arrays, compress=compress)
    meta = {
        "scene_id": int(index),
        "split": split,
        "image_size": [int(H), int(W)],
        "K": [[float(v) for v in row] for row in labels.K],
        "depth_noise": noisy,
        "table_normal": None
        if labels.table_normal is None
        else [float(v) for v in labels.table_normal],
        "objects": [o.to_json() for o in labels.objects],
    }
    write_json(tmp / "meta.json", meta)
    if final.exists():
        # Another run finished the same scene (same seed, same bytes): keep the finished one.
        shutil.rmtree(tmp)
    else:
        os.rename(tmp, final)
    return final


def read_scene_meta(directory: str | Path) -> dict[str, Any]:
    """A scene's ``meta.json``."""
    return read_json(Path(directory) / "meta.json")
