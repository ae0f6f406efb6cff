"""Mesh import and export: single files, folders of meshes, and BOP ``models/`` folders.

Supported formats (read with trimesh): ``.obj``, ``.ply``, ``.stl``, ``.glb``, ``.gltf`` and
``.off``. A file that holds a scene (glTF, multi-object OBJ) becomes one mesh: every triangle
geometry placed by its scene transform, concatenated. Vertices that no face uses are dropped,
so the bounding box (and NOCS normalisation) describes the surface.

Errors: every unusable input raises :class:`MeshFileError` (a ValueError) naming the path: an
unreadable or corrupt file, an unsupported format, a file without triangles (empty, a point
cloud, lines), non-finite or degenerate geometry (coincident vertices, zero surface area, a flat
mesh whose bounding box has no volume), a size implausible for a tabletop object in the declared
unit (the message names the unit that would fit), an inconsistent models_info.json. A path that
does not exist raises :class:`MissingMeshFileError`, which is both a MeshFileError and a
FileNotFoundError, so callers may catch either.

Convention:
    Inside posenet lengths are metres. ``unit`` gives the metres per file unit (or ``"m"``,
    ``"cm"``, ``"mm"``); BOP folders are in millimetres by their format and are converted here,
    at the file boundary, in both directions. An imported object's bounding-box diagonal must
    lie in :data:`PLAUSIBLE_DIAGONAL` (5 mm to 3 m) once converted: a millimetre file read as
    metres (a 170 m mug) or a metre file declared in millimetres (a 0.17 mm mug) is refused
    when it is loaded, before a dataset is written, instead of never showing in a scene.
"""

from __future__ import annotations

import json
import math
import os
import re
from collections.abc import Iterable, Mapping
from pathlib import Path

import numpy as np
import trimesh

from posenet.assets.categories import category_id
from posenet.assets.model import ObjectModel
from posenet.atomic_io import write_atomic
from posenet.geometry.symmetry import Symmetry

__all__ = [
    "BOP_INFO_FILE",
    "MESH_SUFFIXES",
    "PLAUSIBLE_DIAGONAL",
    "UNITS",
    "MeshFileError",
    "MissingMeshFileError",
    "bop_info_entry",
    "load_bop_models",
    "load_mesh",
    "load_mesh_folder",
    "metres_per_unit",
    "read_triangle_mesh",
    "write_bop_models",
]

MESH_SUFFIXES: tuple[str, ...] = (".glb", ".gltf", ".obj", ".off", ".ply", ".stl")
UNITS: dict[str, float] = {"m": 1.0, "cm": 0.01, "mm": 0.001}
BOP_INFO_FILE = "models_info.json"

PLAUSIBLE_DIAGONAL: tuple[float, float] = (0.005, 3.0)
"""Bounding-box diagonals, metres, of the objects posenet imports (a 5 mm screw to a 3 m shelf):
wide enough for tabletop and warehouse objects, and a factor 1000 (a unit mistake) from a mug
(0.17 m) always lands outside."""

_BOP_NAME = re.compile(r"obj_(\d{6})")
_MM = 0.001
# Relative to the bounding-box diagonal: below this a mesh has no area, or no thickness.
_DEGENERATE = 1e-9
# A typical tabletop object's diagonal, metres: the unit named in a refusal is the one that
# brings the mesh closest to it.
_TYPICAL_DIAGONAL = 0.25
# models_info.json sizes and the mesh's bounding box must agree to this share of the largest
# size: rounding passes, a mesh in the wrong unit or the wrong file does not.
_BOP_SIZE_TOLERANCE = 0.05


class MeshFileError(ValueError):
    """A mesh file or models folder that cannot be used.

    Attributes:
        path: the offending file or folder.
    """

    def __init__(self, path: str | os.PathLike, problem: str) -> None:
        self.path = Path(path)
        super().__init__(f"{self.path}: {problem}")


class MissingMeshFileError(MeshFileError, FileNotFoundError):
    """A mesh file or models folder that does not exist."""


def metres_per_unit(unit: float | str) -> float:
    """Metres per file unit: a positive number, or one of the names in :data:`UNITS`."""
    if isinstance(unit, str):
        if unit not in UNITS:
            raise ValueError(
                f"unit: unknown name {unit!r}; expected a number or one of {list(UNITS)}"
            )
        return UNITS[unit]
    if isinstance(unit, bool) or not isinstance(unit, (int, float)):
        raise ValueError(
            f"unit: expected metres per file unit or one of {list(UNITS)}, got {unit!r}"
        )
    if not (math.isfinite(unit) and unit > 0):
        raise ValueError(f"unit: expected a positive number of metres per file unit, got {unit}")
    return float(unit)


def _bop_id(stem: str) -> int | None:
    match = _BOP_NAME.fullmatch(stem)
    return int(match.group(1)) if match else None


def _scene_triangles(scene: trimesh.Scene, path: Path) -> trimesh.Trimesh:
    parts = []
    kinds = set()
    for node in scene.graph.nodes_geometry:
        transform, geometry_name = scene.graph[node]
        geometry = scene.geometry[geometry_name]
        kinds.add(type(geometry).__name__)
        if isinstance(geometry, trimesh.Trimesh) and len(geometry.faces):
            parts.append(geometry.copy().apply_transform(transform))
    if not parts:
        found = f" (it holds {', '.join(sorted(kinds))})" if kinds else ""
        raise MeshFileError(path, f"contains no triangles{found}")
    return parts[0] if len(parts) == 1 else trimesh.util.concatenate(parts)


def read_triangle_mesh(path: str | os.PathLike) -> trimesh.Trimesh:
    """Read the triangles of a mesh file, in file units.

    Args:
        path: a file with one of the :data:`MESH_SUFFIXES`.

    Returns:
        one triangle mesh (scenes concatenated in their scene transforms), without unused
        vertices.

    Raises:
        MissingMeshFileError: the file does not exist.
        MeshFileError: the file is unreadable or corrupt, of another format, without triangles,
            with non-finite vertices, all its vertices coincident, triangles of zero total area,
            or flat (all vertices in one plane).
    """
    path = Path(path)
    if not path.exists():
        raise MissingMeshFileError(path, "no such file")
    if not path.is_file():
        raise MeshFileError(path, "is not a file")
    suffix = path.suffix.lower()
    if suffix not in MESH_SUFFIXES:
        raise MeshFileError(
            path, f"unsupported format {suffix!r}; expected one of {list(MESH_SUFFIXES)}"
        )
    try:
        loaded = trimesh.load(str(path), file_type=suffix[1:])
    except Exception as error:  # noqa: BLE001 - trimesh's parsers raise many types on bad bytes
        raise MeshFileError(path, f"cannot be read as {suffix[1:]}: {error!r}") from error
    if isinstance(loaded, trimesh.Scene):
        mesh = _scene_triangles(loaded, path)
    elif isinstance(loaded, trimesh.Trimesh):
        mesh = loaded
    else:
        raise MeshFileError(path, f"contains no triangles (it holds a {type(loaded).__name__})")
    if len(mesh.faces) == 0:
        raise MeshFileError(path, "contains no triangles")
    vertices = np.asarray(mesh.vertices)
    if not np.all(np.isfinite(vertices)):
        raise MeshFileError(path, "has NaN or infinite vertex coordinates")
    mesh.remove_unreferenced_vertices()
    vertices = np.asarray(mesh.vertices, dtype=np.float64)
    diagonal = float(np.linalg.norm(np.ptp(vertices, axis=0)))
    if diagonal <= 0:
        raise MeshFileError(path, "is degenerate: all vertices coincide")
    if float(mesh.area) <= _DEGENERATE * diagonal**2:
        raise MeshFileError(path, "is degenerate: its triangles have zero area")
    # The thickness along the vertices' least principal direction: zero for a flat mesh in any
    # orientation, whose bounding box (and NOCS box, and 3D IoU) then has no volume.
    centred = vertices - vertices.mean(axis=0)
    normal = np.linalg.svd(centred, full_matrices=False)[2][-1]
    if float(np.ptp(centred @ normal)) <= _DEGENERATE * diagonal:
        raise MeshFileError(
            path, "is degenerate: it is flat (all vertices in one plane), its box has no volume"
        )
    return mesh


def _check_plausible_size(
    path: Path, file_diagonal: float, scale: float, declared: str | None
) -> None:
    """Refuse a mesh whose size at ``scale`` metres per file unit is not an object's.

    Args:
        path: the file, named in the refusal.
        file_diagonal: the bounding-box diagonal in file units.
        scale: metres per file unit.
        declared: how the unit was given, for the message; None for BOP's millimetres, which
            a user cannot change.
    """
    low, high = PLAUSIBLE_DIAGONAL
    diagonal = file_diagonal * scale
    if low <= diagonal <= high:
        return
    fitting = [name for name, metres in UNITS.items() if low <= file_diagonal * metres <= high]
    fitting.sort(key=lambda name: abs(math.log(file_diagonal * UNITS[name] / _TYPICAL_DIAGONAL)))
    words = {"m": "metres", "cm": "centimetres", "mm": "millimetres"}
    if not fitting:
        hint = "no unit of m, cm, mm makes it an object of that size"
    elif declared is None:
        hint = f"looks like {words[fitting[0]]}: re-export it in millimetres, BOP's unit"
    else:
        best = fitting[0]
        hint = (
            f"looks like {words[best]} ({file_diagonal * UNITS[best]:.3g} m): set the unit to "
            f"{best} (dataset.models.unit={best})"
        )
    unit = "BOP's millimetres" if declared is None else declared
    raise MeshFileError(
        path,
        f"bounding-box diagonal {diagonal:.3g} m at {unit} is outside the {low:g} to {high:g} m "
        f"of an object; {hint}",
    )


def load_mesh(
    path: str | os.PathLike,
    unit: float | str = 1.0,
    name: str | None = None,
    obj_id: int | None = None,
    symmetry: Symmetry | None = None,
    category: str | None = None,
) -> ObjectModel:
    """Load one mesh file as an object model in metres.

    Args:
        path: the mesh file (see :data:`MESH_SUFFIXES`).
        unit: metres per file unit, or ``"m"``, ``"cm"``, ``"mm"``.
        name: the model's name; default the file name without its suffix.
        obj_id: positive id; default the number of a BOP-like name ``obj_000007``, else 1.
        symmetry: the object's symmetry; default none.
        category: a NOCS category name, or None for an instance-level object.

    Returns:
        the model, its frame the file's frame scaled to metres, split ``"all"``, with
        ``params = {"source": path, "unit": metres per file unit}``.

    Raises:
        MeshFileError: see :func:`read_triangle_mesh`; or a bounding-box diagonal outside
            :data:`PLAUSIBLE_DIAGONAL` in metres (the message names the unit that would fit).
        ValueError: an unknown unit or category, or a symmetry that is not a Symmetry.
    """
    scale = metres_per_unit(unit)
    if category is not None:
        category_id(category)
    if symmetry is not None and not isinstance(symmetry, Symmetry):
        raise ValueError(f"symmetry: expected a Symmetry or None, got {type(symmetry).__name__}")
    path = Path(path)
    mesh = read_triangle_mesh(path)
    file_diagonal = float(np.linalg.norm(np.ptp(np.asarray(mesh.vertices), axis=0)))
    _check_plausible_size(path, file_diagonal, scale, f"unit={unit!r}")
    mesh.apply_scale(scale)
    if obj_id is None:
        obj_id = _bop_id(path.stem) or 1
    return ObjectModel(
        name=path.stem if name is None else name,
        obj_id=int(obj_id),
        mesh=mesh,
        symmetry=Symmetry.none() if symmetry is None else symmetry,
        category=category,
        split="all",
        params={"source": str(path), "unit": scale},
    )


def _check_folder(folder: str | os.PathLike) -> Path:
    folder = Path(folder)
    if not folder.exists():
        raise MissingMeshFileError(folder, "no such folder")
    if not folder.is_dir():
        raise MeshFileError(folder, "is not a folder")
    return folder


def load_mesh_folder(
    folder: str | os.PathLike,
    unit: float | str = 1.0,
    symmetries: Mapping[str, Symmetry] | None = None,
) -> list[ObjectModel]:
    """Load every mesh file of a folder (not its subfolders) as instance-level object models.

    Args:
        folder: the folder; files with a suffix in :data:`MESH_SUFFIXES` are loaded, other
            files (textures, .mtl, glTF buffers) and hidden files are ignored.
        unit: metres per file unit, or ``"m"``, ``"cm"``, ``"mm"``, for every file.
        symmetries: model name (file name without suffix) -> symmetry; others get none.

    Returns:
        the models sorted by file name. Their ids are the numbers of the names when all names
        are BOP-like (``obj_000001``), else 1..N in that order.

    Raises:
        MissingMeshFileError: the folder does not exist.
        MeshFileError: it holds no mesh file, two files give the same name, or a file cannot be
            used (see :func:`read_triangle_mesh`).
        ValueError: ``symmetries`` names a model that is not in the folder.
    """
    folder = _check_folder(folder)
    files = sorted(
        (
            p
            for p in folder.iterdir()
            if p.is_file() and not p.name.startswith(".") and p.suffix.lower() in MESH_SUFFIXES
        ),
        key=lambda p: p.name,
    )
    if not files:
        raise MeshFileError(
            folder, f"contains no mesh files (expected suffixes {list(MESH_SUFFIXES)})"
        )
    stems = [p.stem for p in files]
    repeated = sorted({s for s in stems if stems.count(s) > 1})
    if repeated:
        clashes = [p.name for p in files if p.stem in repeated]
        raise MeshFileError(folder, f"several files give the same model name: {clashes}")
    symmetries = dict(symmetries or {})
    unknown = sorted(set(symmetries) - set(stems))
    if unknown:
        raise ValueError(f"symmetries: no mesh named {unknown} in {folder}; the names are {stems}")
    ids = [_bop_id(s) for s in stems]
    if any(i is None for i in ids):
        ids = list(range(1, len(files) + 1))
    return [
        load_mesh(path, unit=unit, name=path.stem, obj_id=oid, symmetry=symmetries.get(path.stem))
        for path, oid in zip(files, ids, strict=True)
    ]


def _read_bop_info(path: Path) -> dict[int, dict]:
    try:
        raw = json.loads(path.read_text(encoding="utf-8"))
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as error:
        raise MeshFileError(path, f"is not a readable JSON file: {error}") from error
    if not isinstance(raw, dict):
        raise MeshFileError(
            path, f"expected an object mapping obj_id to model info, got {type(raw).__name__}"
        )
    entries = {}
    for key, entry in raw.items():
        if not re.fullmatch(r"\d+", str(key)) or int(key) < 1:
            raise MeshFileError(path, f"key {key!r} is not a positive integer obj_id")
        if not isinstance(entry, dict):
            raise MeshFileError(
                path, f"obj_id {key}: expected an object, got {type(entry).__name__}"
            )
        entries[int(key)] = entry
    return entries


def _length(entry: Mapping, key: str, oid: int, info_path: Path) -> float | None:
    """The finite length ``entry[key]`` (millimetres) in metres, or None when absent."""
    if key not in entry:
        return None
    value = entry[key]
    if isinstance(value, bool) or not isinstance(value, (int, float)) or not math.isfinite(value):
        raise MeshFileError(
            info_path, f"obj_id {oid}: {key} expected a finite number, got {value!r}"
        )
    return float(value) * _MM


def _bop_model(folder: Path, oid: int, entry: Mapping, info_path: Path) -> ObjectModel:
    path = folder / f"obj_{oid:06d}.ply"
    if not path.exists():
        raise MissingMeshFileError(
            path, f"no such file (obj_id {oid} is listed in {info_path.name})"
        )
    try:
        symmetry = Symmetry.from_bop(entry)
    except ValueError as error:
        raise MeshFileError(info_path, f"obj_id {oid}: {error}") from error
    diameter = _length(entry, "diameter", oid, info_path)
    if diameter is not None and diameter <= 0:
        raise MeshFileError(
            info_path, f"obj_id {oid}: diameter expected > 0, got {entry['diameter']}"
        )
    mesh = read_triangle_mesh(path)
    mesh.apply_scale(_MM)
    model = ObjectModel(
        name=path.stem,
        obj_id=oid,
        mesh=mesh,
        symmetry=symmetry,
        split="all",
        params={"source": str(path), "unit": _MM},
        known_diameter=diameter,
    )
    stated = [_length(entry, f"size_{axis}", oid, info_path) for axis in "xyz"]
    if all(size is not None for size in stated):
        largest = float(model.extents.max())
        if np.max(np.abs(np.array(stated) - model.extents)) > _BOP_SIZE_TOLERANCE * largest:
            measured = [round(float(v) / _MM, 3) for v in model.extents]
            given = [entry[f"size_{axis}"] for axis in "xyz"]
            raise MeshFileError(
                info_path,
                f"obj_id {oid}: size {given} mm disagrees with {path.name}, which measures "
                f"{measured} mm; is the mesh in millimetres?",
            )
    # After the size check against models_info.json, whose message is the more specific one.
    _check_plausible_size(path, float(np.linalg.norm(model.extents)) / _MM, _MM, None)
    return model


def load_bop_models(models_dir: str | os.PathLike) -> list[ObjectModel]:
    """Load a BOP ``models/`` folder: ``obj_{id:06d}.ply`` meshes in millimetres and
    ``models_info.json``.

    Args:
        models_dir: the folder.

    Returns:
        the models in metres, ascending in obj_id, named ``obj_{id:06d}``. Symmetries come from
        ``symmetries_discrete`` / ``symmetries_continuous`` (none when absent), the diameter from
        ``diameter`` (computed from the vertices when absent); the bounding box is always the
        mesh's and must agree with a stated ``size_x/y/z``. Without models_info.json, every
        ``obj_XXXXXX.ply`` is loaded with computed info; a mesh without an entry likewise.

    Raises:
        MissingMeshFileError: the folder, or a mesh listed in models_info.json, does not exist.
        MeshFileError: no models, a corrupt or inconsistent models_info.json, or an unusable
            mesh.
    """
    folder = _check_folder(models_dir)
    info_path = folder / BOP_INFO_FILE
    entries = _read_bop_info(info_path) if info_path.exists() else {}
    meshes = {_bop_id(p.stem) for p in folder.glob("obj_*.ply")} - {None}
    ids = sorted(set(entries) | meshes)
    if not ids:
        raise MeshFileError(
            folder, f"contains no BOP models: no {BOP_INFO_FILE} entries and no obj_XXXXXX.ply"
        )
    return [_bop_model(folder, oid, entries.get(oid, {}), info_path) for oid in ids]


def bop_info_entry(model: ObjectModel) -> dict:
    """The models_info.json entry of ``model`` in BOP's millimetres."""
    info = model.info()
    lengths = ("diameter", "min_x", "min_y", "min_z", "size_x", "size_y", "size_z")
    entry = {key: float(info[key]) / _MM for key in lengths}
    entry.update(model.symmetry.to_bop())
    return entry


def write_bop_models(models: Iterable[ObjectModel], models_dir: str | os.PathLike) -> None:
    """Write models as a BOP ``models/`` folder: ``obj_{id:06d}.ply`` in millimetres (binary,
    with vertex normals) and ``models_info.json`` (diameter, min/size, symmetries in mm).

    Every file is written atomically (temporary name in the folder, then renamed); the folder
    is created when missing. Files of other obj_ids already in the folder are left alone, but
    models_info.json then lists only ``models``.

    Args:
        models: the models; their obj_ids must be unique.
        models_dir: the destination folder.
    """
    models = list(models)
    if not models:
        raise ValueError("models: expected at least one ObjectModel, got none")
    for k, model in enumerate(models):
        if not isinstance(model, ObjectModel):
            raise ValueError(f"models[{k}]: expected an ObjectModel, got {type(model).__name__}")
    ids = [model.obj_id for model in models]
    repeated = sorted({i for i in ids if ids.count(i) > 1})
    if repeated:
        raise ValueError(f"models: obj_id must be unique, repeated {repeated}")
    folder = Path(models_dir)
    folder.mkdir(parents=True, exist_ok=True)
    info = {}
    for model in sorted(models, key=lambda m: m.obj_id):
        mesh = model.mesh.copy()
        mesh.apply_scale(1.0 / _MM)
        payload = trimesh.exchange.ply.export_ply(mesh, encoding="binary", vertex_normal=True)
        write_atomic(folder / f"obj_{model.obj_id:06d}.ply", payload)
        info[str(model.obj_id)] = bop_info_entry(model)
    write_atomic(folder / BOP_INFO_FILE, json.dumps(info, indent=2))
