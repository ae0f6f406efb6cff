"""NOCS CAMERA and REAL275 datasets read as posenet scene items (the keys of
:mod:`posenet.data.dataset`).

The files are those of :mod:`posenet.data.nocs_format`, read as the authors' loader
(hughw19/NOCS_CVPR2019 ``dataset.py``) and SPD's preprocessing (mentian/object-deformnet
``preprocess/pose_data.py``) read them:

- Roots: a CAMERA or REAL dataset root (split folders ``train``, ``val``, ``test``,
  ``real_train``, ``real_val``, ``real_test``), one split folder, or one image folder. A folder's
  split is its name without ``real_``: CAMERA train/val give "train"/"val", REAL train/test give
  "train"/"test"; an image folder's split is its parent's ("test" when the parent's name is no
  split). CAMERA image folders are named by a number, REAL ones ``scene_<k>``; a root holding
  both is refused (point it at one of them).
- Images: every ``{image}_color.png`` of every image folder, folders and images in numeric
  order. ``scene_id`` is the folder's number (CAMERA's folder, REAL's k), ``im_id`` the image's.
- Instances: the mask ids that a meta line names with a class id 1..6. As in the authors'
  loader, mask ids without a meta line and class-0 (background) objects become background (0),
  and meta lines without pixels are dropped. Meta lines are parsed by words, with or without a
  final newline.
- Poses: from the image's ``_label.pkl`` (SPD) for the instances it lists, else aligned from
  the NOCS map to the depth (:func:`align_nocs_to_depth`). SPD re-centres mugs on their body's
  axis; their labels are carried back to the NOCS box through ``obj_models/mug_meta.pkl``, and a
  mug label without it is aligned instead. An instance with fewer than
  :data:`MIN_ALIGNMENT_POINTS` depth points, or whose fit fails, stays in the mask and the NOCS
  map but not in ``objects`` (SPD leaves such instances out of its labels too).
- Intrinsics: :data:`~posenet.data.nocs_format.CAMERA_K` or
  :data:`~posenet.data.nocs_format.REAL_K`, or ``camera.json`` (``fx fy cx cy width height``,
  which posenet's exporter writes) beside ``obj_models/`` when it exists.
- Models: ``obj_models/`` in the root or up to three folders above it (required: the box
  extents come from it). obj_ids number the model names of every subset of the dataset's kind in
  sorted order, so they do not depend on the split read. :attr:`NocsScenes.models` loads a mesh
  when it is first asked for.

Item keys as in :mod:`posenet.data.dataset`, plus ``im_id``; NOCS has no amodal masks, so
``amodal`` holds the visible masks, ``visib_fract`` is 1 and ``bbox_obj`` is ``bbox_visib``;
``handle_visible`` is SPD's ``handle_visibility`` for mugs, None where unknown; ``symmetry`` is
the category's (continuous about y for bottle, bowl and can); ``depth_clean`` is the depth.

Convention:
    NOCS poses are similarities ``x = s R (nocs - 0.5) + T`` from NOCS coordinates to the camera
    frame, metres, with ``s`` the diagonal of the object's tight box (NOCS normalises every model
    to a unit box diagonal). An item's object frame is that box frame in metres (origin at the
    box centre, NOCS axes), so that with posenet's ``nocs = (coords - center) / scale + 0.5`` and
    ``x = scale R (nocs - 0.5) + R center + t``: ``center = 0``, ``scale = s``, ``R = R``,
    ``t = T``, ``coords = s (nocs - 0.5)`` and ``size = s e / |e|`` with ``e`` the model's
    extents (``bbox.txt`` row 0 minus row 1, or REAL's ``<name>.txt``). SPD's mug labels
    ``(s', T') = (s / s0, T - s R shift)`` (``mug_meta.pkl``: name -> ``[shift, s0]``) are read
    back as ``s = s' s0``, ``T = T' + s R shift``. A model of ``models`` is in the same frame:
    REAL's in metres; CAMERA's at a unit box diagonal, since CAMERA draws each instance at its
    own scale (an object's ``scale``): code that needs a CAMERA mesh in metres scales it by
    ``scale`` first.
"""

from __future__ import annotations

import re
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np
import torch

from posenet.assets.categories import CATEGORIES, category_symmetry
from posenet.assets.model import ObjectModel
from posenet.data.labels import bounding_box
from posenet.data.nocs_format import (
    CAMERA_K,
    MASK_BACKGROUND,
    REAL_K,
    SYNSETS,
    decode_coord_png,
    decode_depth_png,
)
from posenet.data.scene_format import SceneFormatError, read_image, read_json, read_rgb

# At import, not in the fit: roma (imported by the RANSAC module) crashes when it is first
# imported after an in-process EGL render; SceneDataset imports this module only for roots that
# are not native.
from posenet.geometry.camera import backproject_depth
from posenet.geometry.ransac import ransac_umeyama
from posenet.safe_pickle import RefusedPickleError, load_numpy_pickle

__all__ = [
    "ALIGNMENT_SEED",
    "MIN_ALIGNMENT_POINTS",
    "NocsLayout",
    "NocsScenes",
    "align_nocs_to_depth",
    "find_nocs_layout",
]

MIN_ALIGNMENT_POINTS = 64
"""Fewest pixels with depth for aligning an instance (SPD's bound for a usable instance)."""

ALIGNMENT_SEED = 0
"""Seed of the RANSAC samples of :func:`align_nocs_to_depth` in :class:`NocsScenes`."""

_MILLIMETRES = 1000.0  # per metre: NOCS depth files are in millimetres

SPLIT_FOLDERS: dict[str, str] = {
    "train": "train",
    "val": "val",
    "test": "test",
    "real_train": "train",
    "real_val": "val",
    "real_test": "test",
}
"""Split folder name -> split."""

_COLOR = "_color.png"
_SCENE_NAME = re.compile(r"scene_(\d+)")
_NUMBER = re.compile(r"(\d+)$")
_CATEGORY_OF_SYNSET = {synset: name for name, synset in SYNSETS.items()}
# Children of a folder looked at to tell a split folder: a released split folder has no empty
# image folders, so the first few decide.
_PROBED_FOLDERS = 3


def _kind_of_folder(name: str) -> str | None:
    if _SCENE_NAME.fullmatch(name):
        return "real"
    return "camera" if name.isdigit() else None


def _has_images(folder: Path) -> bool:
    return next(folder.glob(f"*{_COLOR}"), None) is not None


def _image_folder_children(folder: Path) -> list[Path]:
    """The subfolders named like NOCS image folders, in numeric order."""
    try:
        children = [p for p in folder.iterdir() if _kind_of_folder(p.name) and p.is_dir()]
    except OSError:
        return []
    return sorted(children, key=_numbered)


def _numbered(path: Path) -> tuple[int, str]:
    match = _NUMBER.search(path.name)
    return (int(match.group(1)) if match else -1, path.name)


def _is_split_folder(folder: Path) -> bool:
    return any(_has_images(p) for p in _image_folder_children(folder)[:_PROBED_FOLDERS])


@dataclass(frozen=True)
class NocsLayout:
    """Where the images of a NOCS root are.

    Attributes:
        kind: ``"camera"`` or ``"real"``.
        splits: ``(split, folder)`` pairs: split folders, or the root itself when it is one
            image folder.
        image_folder: True when the root is one image folder.
    """

    kind: str
    splits: tuple[tuple[str, Path], ...]
    image_folder: bool

    @property
    def split_names(self) -> list[str]:
        """The splits present, in order."""
        return list(dict.fromkeys(split for split, _ in self.splits))


def _kind(folders: list[Path], root: Path) -> str:
    kinds = {_kind_of_folder(p.name) for p in folders}
    if len(kinds) != 1:
        raise ValueError(
            f"root: {str(root)!r} holds both CAMERA image folders (numbered) and REAL ones "
            "(scene_<k>); point root at the CAMERA or the REAL folders alone"
        )
    return kinds.pop()


def find_nocs_layout(root: str | Path) -> NocsLayout | None:
    """The NOCS layout of ``root``, or None when it is not a NOCS dataset.

    Args:
        root: a CAMERA or REAL root, one of its split folders or one image folder.

    Raises:
        ValueError: a root with both CAMERA and REAL image folders.
    """
    root = Path(root)
    if not root.is_dir():
        return None
    if _has_images(root):
        kind = _kind_of_folder(root.name) or (
            "real" if root.parent.name.startswith("real") else "camera"
        )
        return NocsLayout(kind, ((SPLIT_FOLDERS.get(root.parent.name, "test"), root),), True)
    if _is_split_folder(root):
        kind = _kind(_image_folder_children(root)[:_PROBED_FOLDERS], root)
        return NocsLayout(kind, ((SPLIT_FOLDERS.get(root.name, "test"), root),), False)
    splits = [
        (SPLIT_FOLDERS[name], root / name)
        for name in sorted(SPLIT_FOLDERS)
        if (root / name).is_dir() and _is_split_folder(root / name)
    ]
    if not splits:
        return None
    probes = [p for _, folder in splits for p in _image_folder_children(folder)[:_PROBED_FOLDERS]]
    return NocsLayout(_kind(probes, root), tuple(splits), False)


def align_nocs_to_depth(
    nocs: np.ndarray,
    depth: np.ndarray,
    K: np.ndarray,
    mask: np.ndarray,
    instance_ids: list[int],
    seed: int = ALIGNMENT_SEED,
    min_points: int = MIN_ALIGNMENT_POINTS,
) -> list[tuple[float, np.ndarray, np.ndarray] | None]:
    """Similarity poses of instances from their NOCS map and depth, fitted robustly.

    Each instance's pixels with depth pair ``nocs - 0.5`` with the back-projected camera point;
    :func:`posenet.geometry.ransac.ransac_umeyama` (SPD's corrected RANSAC: 5-point samples,
    inlier threshold 0.1 of the NOCS diameter times the hypothesis scale, Umeyama refit on the
    inliers) fits ``x = s R (nocs - 0.5) + T`` for all instances at once.

    Args:
        nocs: (H, W, 3) NOCS coordinates in [0, 1].
        depth: (H, W) depth, metres, 0 = none.
        K: (3, 3) intrinsics.
        mask: (H, W) instance ids.
        instance_ids: the instances to fit.
        seed: seed of the RANSAC samples.
        min_points: an instance with fewer pixels with depth is not fitted.

    Returns:
        per instance ``(s, R, T)`` (float, (3, 3), (3,) float64), or None where it has too few
        points or the fit failed.
    """
    results: list[tuple[float, np.ndarray, np.ndarray] | None] = [None] * len(instance_ids)
    depth = np.asarray(depth, dtype=np.float64)
    pairs = []
    for k, instance_id in enumerate(instance_ids):
        valid = (np.asarray(mask) == instance_id) & (depth > 0)
        if np.count_nonzero(valid) >= min_points:
            points = backproject_depth(depth, np.asarray(K, dtype=np.float64), valid)
            pairs.append((k, np.asarray(nocs, dtype=np.float64)[valid] - 0.5, points))
    if not pairs:
        return results
    count = max(len(src) for _, src, _ in pairs)
    src = torch.zeros((len(pairs), count, 3), dtype=torch.float64)
    dst = torch.zeros_like(src)
    valid = torch.zeros((len(pairs), count), dtype=torch.bool)
    for row, (_, s, d) in enumerate(pairs):
        src[row, : len(s)] = torch.from_numpy(s)
        dst[row, : len(d)] = torch.from_numpy(d)
        valid[row, : len(s)] = True
    fit = ransac_umeyama(src, dst, valid, seed=seed)
    for row, (k, _, _) in enumerate(pairs):
        if bool(fit.success[row]):
            results[k] = (
                float(fit.scale[row]),
                fit.R[row].numpy().astype(np.float64),
                fit.t[row].numpy().astype(np.float64),
            )
    return results


@dataclass(frozen=True)
class _MetaLine:
    instance_id: int
    class_id: int
    words: tuple[str, ...]  # (name,) for REAL, (synset, model_id) for CAMERA

    @property
    def name(self) -> str:
        return self.words[-1]


def _read_meta(path: Path) -> dict[int, _MetaLine]:
    """instance id -> meta line; the file's lines parsed by words (final newline optional)."""
    if not path.is_file():
        raise SceneFormatError(f"{path}: file is missing")
    try:
        text = path.read_text()
    except (OSError, UnicodeDecodeError) as err:
        raise SceneFormatError(f"{path}: not a readable text file ({err})") from None
    lines: dict[int, _MetaLine] = {}
    for number, line in enumerate(text.splitlines(), start=1):
        words = line.split()
        if not words:
            continue
        try:
            if len(words) not in (3, 4):
                raise ValueError
            instance_id, class_id = int(words[0]), int(words[1])
        except ValueError:
            raise SceneFormatError(
                f"{path}: line {number}: expected 'inst_id class_id name' (REAL) or "
                f"'inst_id class_id synset_id model_id' (CAMERA), got {line!r}"
            ) from None
        if class_id not in CATEGORIES and class_id != 0:
            raise SceneFormatError(
                f"{path}: line {number}: class id {class_id} is not a NOCS class (0 for a "
                f"background object, or one of {sorted(CATEGORIES)})"
            )
        if instance_id in lines:
            raise SceneFormatError(f"{path}: line {number}: instance {instance_id} listed twice")
        lines[instance_id] = _MetaLine(instance_id, class_id, tuple(words[2:]))
    return lines


def _read_pickle(path: Path) -> Any:
    """A pickle through posenet's restricted unpickler; errors as SceneFormatError."""
    try:
        return load_numpy_pickle(path)
    except RefusedPickleError as err:
        raise SceneFormatError(f"{path}: not a usable label pickle: {err}") from None


def _array(data: Mapping, key: str, shape: tuple[int, ...], path: Path) -> np.ndarray:
    try:
        array = np.asarray(data[key], dtype=np.float64)
    except KeyError:
        raise SceneFormatError(f"{path}: missing key {key!r}") from None
    except (TypeError, ValueError):
        raise SceneFormatError(f"{path}: {key!r} is not an array of numbers") from None
    if array.shape[1:] != shape or array.ndim != len(shape) + 1:
        expected = "(n" + "".join(f", {d}" for d in shape) + ")"
        raise SceneFormatError(f"{path}: {key!r} has shape {array.shape}, expected {expected}")
    if not np.all(np.isfinite(array)):
        raise SceneFormatError(f"{path}: {key!r} holds NaN or infinite values")
    return array


def _read_label(path: Path) -> dict[int, tuple[float, np.ndarray, np.ndarray, float | None]]:
    """instance id -> (s, R, T, handle visibility or None) of an SPD ``_label.pkl``."""
    data = _read_pickle(path)
    if not isinstance(data, Mapping):
        raise SceneFormatError(f"{path}: expected a dict of SPD labels, got {type(data).__name__}")
    ids = _array(data, "instance_ids", (), path)
    scales = _array(data, "scales", (), path)
    rotations = _array(data, "rotations", (3, 3), path)
    translations = _array(data, "translations", (3,), path)
    handles = _array(data, "handle_visibility", (), path) if "handle_visibility" in data else None
    for key, array in (
        ("scales", scales),
        ("rotations", rotations),
        ("translations", translations),
        ("handle_visibility", handles),
    ):
        if array is not None and len(array) != len(ids):
            raise SceneFormatError(
                f"{path}: {key!r} has {len(array)} entries for {len(ids)} instance_ids"
            )
    if np.any(scales <= 0):
        raise SceneFormatError(f"{path}: 'scales' must be positive, got {scales.tolist()}")
    errors = np.abs(np.einsum("kji,kjl->kil", rotations, rotations) - np.eye(3)).max(initial=0)
    if errors > 1e-3 or np.any(np.linalg.det(rotations) < 0):
        raise SceneFormatError(f"{path}: 'rotations' are not rotation matrices")
    return {
        int(i): (float(s), R, t, None if handles is None else float(h))
        for i, s, R, t, h in zip(
            ids, scales, rotations, translations, handles if handles is not None else ids
        )
    }


class _LazyModels(Mapping):
    """obj_id -> ObjectModel, each mesh read when first asked for."""

    def __init__(self, scenes: NocsScenes) -> None:
        self._scenes = scenes
        self._loaded: dict[int, ObjectModel] = {}

    def _paths(self) -> dict[int, tuple[str, Path, str | None]]:
        return self._scenes._model_index()[1]

    def __getitem__(self, obj_id: int) -> ObjectModel:
        if obj_id not in self._loaded:
            try:
                name, path, category = self._paths()[int(obj_id)]
            except (KeyError, TypeError, ValueError):
                raise KeyError(obj_id) from None
            self._loaded[obj_id] = self._scenes._load_model(int(obj_id), name, path, category)
        return self._loaded[obj_id]

    def __contains__(self, obj_id: object) -> bool:
        return obj_id in self._paths()

    def __iter__(self) -> Iterator[int]:
        return iter(self._paths())

    def __len__(self) -> int:
        return len(self._paths())


class NocsScenes:
    """Images of a NOCS CAMERA or REAL dataset, as posenet items (see the module docstring).

    Args:
        root: a CAMERA or REAL root, one of its split folders, or one image folder.
        split: ``None`` (every split) or one of ``"train"``, ``"val"``, ``"test"``.

    Attributes:
        root: the root.
        kind: ``"camera"`` or ``"real"``.
        splits: the splits the root holds.
        items: ``(split, image folder, image stem)`` of every image, in order.

    Raises:
        ValueError: a root that is no NOCS dataset, holds both kinds, or lacks ``split``.
    """

    def __init__(self, root: str | Path, split: str | None = None) -> None:
        root = Path(root)
        layout = find_nocs_layout(root)
        if layout is None:
            raise ValueError(
                f"root: {str(root)!r} is not a NOCS CAMERA or REAL dataset (no image folders "
                f"with *{_COLOR} files in it, in its split folders or as itself)"
            )
        self.root = root
        self.kind = layout.kind
        self.splits = layout.split_names
        if split is not None and split not in self.splits:
            raise ValueError(
                f"root: {str(root)!r} is a NOCS {self.kind.upper()} dataset with the splits "
                f"{self.splits}, not {split!r}"
            )
        self.items: list[tuple[str, Path, str]] = []
        for name, folder in layout.splits:
            if split is not None and name != split:
                continue
            image_folders = [folder] if layout.image_folder else _image_folder_children(folder)
            for image_folder in image_folders:
                stems = [p.name[: -len(_COLOR)] for p in image_folder.glob(f"*{_COLOR}")]
                self.items += [(name, image_folder, s) for s in sorted(stems, key=_stem_order)]
        self.base = next(
            (base for base in (root, *list(root.parents)[:3]) if (base / "obj_models").is_dir()),
            None,
        )
        self._index: tuple[dict[str, int], dict[int, tuple[str, Path, str | None]]] | None = None
        self._extents: dict[Path, np.ndarray] = {}
        self._mug_meta: dict[str, tuple[np.ndarray, float]] | None = None
        self._K: np.ndarray | None = None
        self._camera: tuple[Path, int, int] | None = None
        self._models = _LazyModels(self)

    def __len__(self) -> int:
        return len(self.items)

    # ------------------------------------------------------------------ models
    @property
    def obj_models(self) -> Path:
        """The ``obj_models/`` folder of the dataset."""
        if self.base is None:
            raise SceneFormatError(
                f"{self.root}: no obj_models/ folder in it or in the 3 folders above it; NOCS's "
                "obj_models archive unpacks beside the CAMERA and REAL folders"
            )
        return self.base / "obj_models"

    def _model_index(self) -> tuple[dict[str, int], dict[int, tuple[str, Path, str | None]]]:
        """name -> obj_id, and obj_id -> (name, mesh file, category), over every subset."""
        if self._index is None:
            files: dict[str, tuple[Path, str | None]] = {}
            for subset in sorted(p for p in self.obj_models.iterdir() if p.is_dir()):
                is_real = subset.name.startswith("real_")
                if is_real != (self.kind == "real"):
                    continue
                if is_real:
                    for path in sorted(subset.glob("*.obj")):
                        # REAL's names start with the category, sometimes with a number
                        # glued on: "bottle_red_stanford_norm", "bottle3_scene5_norm".
                        prefix = re.match(r"[a-z]*", path.stem).group()
                        category = prefix if prefix in SYNSETS else None
                        files.setdefault(path.stem, (path, category))
                    continue
                for synset, category in sorted(_CATEGORY_OF_SYNSET.items()):
                    if (subset / synset).is_dir():
                        for model in sorted(p for p in (subset / synset).iterdir() if p.is_dir()):
                            files.setdefault(model.name, (model / "model.obj", category))
            names = sorted(files)
            self._index = (
                {name: k + 1 for k, name in enumerate(names)},
                {k + 1: (name, *files[name]) for k, name in enumerate(names)},
            )
        return self._index

    @property
    def models(self) -> Mapping[int, ObjectModel]:
        """obj_id -> ObjectModel in the item's object frame (module convention), each mesh
        loaded on first use."""
        return self._models

    def _load_model(self, obj_id: int, name: str, path: Path, category: str | None) -> ObjectModel:
        import trimesh

        from posenet.assets.mesh_import import read_triangle_mesh
        from posenet.geometry.symmetry import Symmetry

        mesh = read_triangle_mesh(path)
        vertices = np.asarray(mesh.vertices, dtype=np.float64)
        faces = np.asarray(mesh.faces)
        if self.kind == "camera":
            # CAMERA's files have z negated; mirroring back also reverses the triangles' winding.
            vertices = vertices * np.array([1.0, 1.0, -1.0])
            faces = faces[:, ::-1]
        low, high = vertices.min(axis=0), vertices.max(axis=0)
        vertices = vertices - 0.5 * (low + high)
        if self.kind == "camera":
            vertices = vertices / np.linalg.norm(high - low)
        try:
            return ObjectModel(
                name=name,
                obj_id=obj_id,
                mesh=trimesh.Trimesh(vertices, faces, process=False),
                symmetry=category_symmetry(category) if category else Symmetry.none(),
                category=category,
                params={"source": str(path)},
            )
        except ValueError as err:
            raise SceneFormatError(f"{path}: {err}") from None

    def _model_files(self, split: str, line: _MetaLine) -> tuple[Path, Path]:
        """(mesh file, extents file) of a meta line, where the authors' loader looks."""
        if len(line.words) == 1:
            folder = self.obj_models / f"real_{split}"
            return folder / f"{line.name}.obj", folder / f"{line.name}.txt"
        folder = self.obj_models / split / line.words[0] / line.words[1]
        return folder / "model.obj", folder / "bbox.txt"

    def _normalized_extents(self, path: Path) -> np.ndarray:
        if path not in self._extents:
            if not path.is_file():
                raise SceneFormatError(f"{path}: file is missing")
            try:
                values = np.loadtxt(path, dtype=np.float64, ndmin=1)
            except ValueError as err:
                raise SceneFormatError(f"{path}: not a table of numbers ({err})") from None
            if path.name == "bbox.txt":
                if values.shape != (2, 3):
                    raise SceneFormatError(
                        f"{path}: expected 2 rows of 3 numbers (max corner, min corner), got "
                        f"shape {values.shape}"
                    )
                values = values[0] - values[1]
            values = values.reshape(-1)
            if values.shape != (3,) or not np.all(np.isfinite(values)) or np.any(values <= 0):
                raise SceneFormatError(
                    f"{path}: expected three positive extents, got {values.tolist()}"
                )
            self._extents[path] = values / np.linalg.norm(values)
        return self._extents[path]

    def _mug_recentring(self, name: str) -> tuple[np.ndarray, float] | None:
        """SPD's ``[shift, s0]`` of a mug model, or None without ``mug_meta.pkl`` or entry."""
        if self._mug_meta is None:
            path = self.obj_models / "mug_meta.pkl"
            self._mug_meta = {}
            if path.is_file():
                data = _read_pickle(path)
                if not isinstance(data, Mapping):
                    raise SceneFormatError(f"{path}: expected a dict name -> [shift, scale]")
                for key, entry in data.items():
                    try:
                        shift = np.asarray(entry[0], dtype=np.float64).reshape(3)
                        s0 = float(entry[1])
                    except (TypeError, ValueError, IndexError, KeyError):
                        raise SceneFormatError(
                            f"{path}: entry {key!r} is not [shift (3 numbers), scale]"
                        ) from None
                    if not (np.all(np.isfinite(shift)) and np.isfinite(s0) and s0 > 0):
                        raise SceneFormatError(f"{path}: entry {key!r} is not finite")
                    self._mug_meta[str(key)] = (shift, s0)
        return self._mug_meta.get(name)

    # ------------------------------------------------------------------ camera
    def _intrinsics(self, shape: tuple[int, int], path: Path) -> np.ndarray:
        if self._K is None:
            K = np.array(CAMERA_K if self.kind == "camera" else REAL_K)
            camera = None if self.base is None else self.base / "camera.json"
            if camera is not None and camera.is_file():
                info = read_json(camera)
                try:
                    K = np.array(
                        [
                            [float(info["fx"]), 0.0, float(info["cx"])],
                            [0.0, float(info["fy"]), float(info["cy"])],
                            [0.0, 0.0, 1.0],
                        ]
                    )
                    self._camera = (camera, int(info["height"]), int(info["width"]))
                except (KeyError, TypeError, ValueError):
                    raise SceneFormatError(
                        f"{camera}: expected numbers fx, fy, cx, cy, width, height"
                    ) from None
            self._K = K
        if self._camera is not None and shape != self._camera[1:]:
            raise SceneFormatError(
                f"{path}: a {shape[0]}x{shape[1]} image, but {self._camera[0]} describes "
                f"{self._camera[1]}x{self._camera[2]}"
            )
        return self._K.copy()

    # ------------------------------------------------------------------ items
    def item(self, k: int) -> dict[str, Any]:
        """The k-th image as a posenet item."""
        split, folder, stem = self.items[k]
        prefix = folder / stem
        color_path = Path(f"{prefix}_color.png")
        rgb = read_rgb(color_path)
        H, W = rgb.shape[:2]

        def same_size(image: np.ndarray, path: Path) -> np.ndarray:
            if image.shape[:2] != (H, W):
                raise SceneFormatError(
                    f"{path}: a {image.shape[0]}x{image.shape[1]} image, but {color_path.name} "
                    f"is {H}x{W}"
                )
            return image

        depth_path = Path(f"{prefix}_depth.png")
        raw_depth = read_image(depth_path, cv2.IMREAD_UNCHANGED)
        try:
            depth_mm = same_size(decode_depth_png(raw_depth), depth_path)
        except ValueError as err:
            raise SceneFormatError(f"{depth_path}: {err}") from None
        depth = depth_mm.astype(np.float32) / np.float32(_MILLIMETRES)
        mask_path = Path(f"{prefix}_mask.png")
        raw_mask = read_image(mask_path, cv2.IMREAD_UNCHANGED)
        if raw_mask.dtype != np.uint8:
            raise SceneFormatError(f"{mask_path}: expected an 8-bit mask, got {raw_mask.dtype}")
        # The authors read channel 2 of the colour image; a grey file is that channel.
        raw_mask = same_size(raw_mask if raw_mask.ndim == 2 else raw_mask[..., 2], mask_path)
        coord_path = Path(f"{prefix}_coord.png")
        coord_rgb = same_size(read_image(coord_path, cv2.IMREAD_COLOR)[..., ::-1], coord_path)
        meta_path = Path(f"{prefix}_meta.txt")
        meta = _read_meta(meta_path)
        K = self._intrinsics((H, W), color_path)

        present = {int(i) for i in np.unique(raw_mask)} - {MASK_BACKGROUND}
        instances = sorted(i for i in present if i in meta and meta[i].class_id != 0)
        mask = np.where(np.isin(raw_mask, instances), raw_mask, 0).astype(np.int64)
        nocs = decode_coord_png(coord_rgb, mask)

        label_path = Path(f"{prefix}_label.pkl")
        labels = _read_label(label_path) if label_path.is_file() else {}
        names, _ = self._model_index()
        poses: dict[int, tuple[float, np.ndarray, np.ndarray]] = {}
        handles: dict[int, bool] = {}
        for instance_id in instances:
            line = meta[instance_id]
            if instance_id not in labels:
                continue
            s, R, T, handle = labels[instance_id]
            if CATEGORIES[line.class_id] == "mug":
                if handle is not None:
                    handles[instance_id] = bool(handle)
                recentring = self._mug_recentring(line.name)
                if recentring is None:
                    continue
                shift, s0 = recentring
                s = s * s0
                T = T + s * R @ shift
            poses[instance_id] = (s, R, T)
        unlabelled = [i for i in instances if i not in poses]
        for instance_id, pose in zip(
            unlabelled, align_nocs_to_depth(nocs, depth, K, mask, unlabelled)
        ):
            if pose is not None:
                poses[instance_id] = pose

        coords = np.zeros((H, W, 3), dtype=np.float32)
        objects, amodal = [], []
        for instance_id in instances:
            if instance_id not in poses:
                continue
            line = meta[instance_id]
            category = CATEGORIES[line.class_id]
            mesh_path, extents_path = self._model_files(split, line)
            if line.name not in names:
                raise SceneFormatError(
                    f"{meta_path}: instance {instance_id}: no model {mesh_path} among the "
                    f"{self.kind.upper()} models of {self.obj_models}"
                )
            extents = self._normalized_extents(extents_path)
            s, R, T = poses[instance_id]
            visible = mask == instance_id
            coords[visible] = (s * (nocs[visible] - 0.5)).astype(np.float32)
            box = bounding_box(visible)
            amodal.append(visible)
            objects.append(
                {
                    "instance_id": instance_id,
                    "category": category,
                    "obj_id": names[line.name],
                    "name": line.name,
                    "R": np.asarray(R, dtype=np.float64),
                    "t": np.asarray(T, dtype=np.float64),
                    "scale": float(s),
                    "size": s * extents,
                    "center": np.zeros(3),
                    "symmetry": category_symmetry(category),
                    "handle_visible": handles.get(instance_id),
                    "visib_fract": 1.0,
                    "bbox_visib": list(box),
                    "bbox_obj": list(box),
                }
            )
        number = _NUMBER.search(folder.name)
        return {
            "rgb": rgb,
            "depth": depth,
            "depth_clean": depth,
            "mask": mask,
            "coords": coords,
            "nocs": nocs,
            "amodal": np.array(amodal, dtype=bool).reshape(-1, H, W),
            "K": K,
            "objects": objects,
            "scene_id": int(number.group(1)) if number else 0,
            "im_id": int(stem) if stem.isdigit() else k,
            "split": split,
            "table_normal": None,
        }


def _stem_order(stem: str) -> tuple[int, str]:
    return (int(stem) if stem.isdigit() else -1, stem)
