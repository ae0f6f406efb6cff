"""Where a dataset's object models come from, as named by the ``models`` group of its config.

Sources (``models.source``):

- ``procedural``: posenet's NOCS category shapes (posenet.assets.procedural).
  ``categories`` (names), and either ``indices`` (instance indices taken from every category:
  a fixed set of known objects) or ``train_instances`` / ``test_instances`` (the first N of
  each split per category; null for all). ``held_out_instances`` (default true): train scenes
  show only 'train' instances and val/test scenes only held-out 'test' instances, as NOCS's
  CAMERA does, so category-level models are tested on unseen shapes.
- ``mesh_folder``: every mesh file of ``mesh_dir`` (.obj/.ply/.stl/.glb/.gltf/.off), in metres
  unless ``unit`` says otherwise (metres per unit, or "m"/"cm"/"mm"); instance level.
- ``bop``: a BOP ``models/`` folder ``models_dir`` (models_info.json, millimetres); instance level.

Instance-level sources never hold instances out: every scene may show every model.
"""

from __future__ import annotations

from collections.abc import Mapping
from pathlib import Path
from typing import Any

from posenet.assets.model import ObjectModel

__all__ = ["SOURCES", "build_models", "held_out_instances", "normalize_models_config"]

SOURCES = ("procedural", "mesh_folder", "bop")
_KEYS = {
    "procedural": {
        "source",
        "categories",
        "indices",
        "train_instances",
        "test_instances",
        "held_out_instances",
    },
    "mesh_folder": {"source", "mesh_dir", "unit"},
    "bop": {"source", "models_dir"},
}


def _count(value, name: str) -> int | None:
    if value is None:
        return None
    if isinstance(value, bool) or not isinstance(value, int) or value < 1:
        raise ValueError(f"{name}: expected a positive integer or null, got {value!r}")
    return value


def normalize_models_config(cfg: Mapping[str, Any]) -> dict[str, Any]:
    """Check a ``models`` mapping and spell out its defaults (paths made absolute).

    Raises:
        ValueError: naming the key: unknown source or keys, unknown category, missing folder.
    """
    source = cfg.get("source")
    if source not in SOURCES:
        raise ValueError(
            f"models.source: unknown source {source!r}; expected one of {list(SOURCES)}"
        )
    unknown = sorted(set(cfg) - _KEYS[source])
    if unknown:
        raise ValueError(
            f"models: unknown keys {unknown} for source {source!r}; "
            f"valid keys are {sorted(_KEYS[source])}"
        )
    if source == "procedural":
        from posenet.assets.categories import CATEGORY_IDS

        categories = list(cfg.get("categories") or CATEGORY_IDS)
        bad = [c for c in categories if c not in CATEGORY_IDS]
        if bad:
            raise ValueError(
                f"models.categories: unknown categories {bad}; "
                f"expected names from {sorted(CATEGORY_IDS)}"
            )
        if len(set(categories)) != len(categories):
            raise ValueError(f"models.categories: repeated names in {categories}")
        indices = cfg.get("indices")
        if indices is not None:
            if (
                not isinstance(indices, list)
                or not indices
                or not all(
                    isinstance(i, int) and not isinstance(i, bool) and i >= 0 for i in indices
                )
            ):
                raise ValueError(
                    "models.indices: expected a non-empty list of instance indices >= 0, "
                    f"got {indices!r}"
                )
            if len(set(indices)) != len(indices):
                raise ValueError(f"models.indices: repeated indices in {indices}")
        return {
            "source": source,
            "categories": categories,
            "indices": indices,
            "train_instances": _count(cfg.get("train_instances"), "models.train_instances"),
            "test_instances": _count(cfg.get("test_instances"), "models.test_instances"),
            "held_out_instances": bool(cfg.get("held_out_instances", True)),
        }
    key = "mesh_dir" if source == "mesh_folder" else "models_dir"
    folder = cfg.get(key)
    if folder in (None, ""):
        hint = " (on the command line: mesh_dir=<folder>)" if source == "mesh_folder" else ""
        raise ValueError(f"models.{key}: required for source {source!r}{hint}")
    folder = Path(str(folder)).expanduser()
    if not folder.is_dir():
        raise ValueError(f"models.{key}: {str(folder)!r} is not an existing folder")
    out = {"source": source, key: str(folder.resolve())}
    if source == "mesh_folder":
        out["unit"] = cfg.get("unit", 1.0)
    return out


def held_out_instances(cfg: Mapping[str, Any]) -> bool:
    """Whether val/test scenes use held-out instances (procedural category-level sources)."""
    return cfg.get("source") == "procedural" and bool(cfg.get("held_out_instances", True))


def build_models(cfg: Mapping[str, Any]) -> list[ObjectModel]:
    """The object models of a ``models`` mapping (see the module docstring).

    Returns:
        models with unique names and obj_ids, in a deterministic order.
    """
    cfg = normalize_models_config(cfg)
    source = cfg["source"]
    if source == "procedural":
        from posenet.assets import procedural

        models = []
        for category in cfg["categories"]:
            if cfg["indices"] is not None:
                models += [procedural.make_instance(category, i) for i in cfg["indices"]]
            else:
                models += procedural.category_models(category, "train", cfg["train_instances"])
                models += procedural.category_models(category, "test", cfg["test_instances"])
        if cfg["held_out_instances"]:
            splits = {m.split for m in models}
            if splits != {"train", "test"}:
                raise ValueError(
                    "models.indices: held_out_instances needs both 'train' and 'test' instances, "
                    f"got only {sorted(splits)}; add held-out indices or set "
                    "held_out_instances: false"
                )
        return models
    if source == "mesh_folder":
        from posenet.assets.mesh_import import load_mesh_folder

        return load_mesh_folder(cfg["mesh_dir"], unit=cfg["unit"])
    from posenet.assets.mesh_import import load_bop_models

    return load_bop_models(cfg["models_dir"])
