"""Annotate meshes with labelled grasps: ``python -m posenet.grasp.annotate key=value ...``.

Arguments are ``key=value`` overrides in Hydra's syntax, read with OmegaConf against
:class:`AnnotateConfig` (no config files; an unknown key is an error that lists the valid ones)::

    python -m posenet.grasp.annotate source=procedural out=data/grasps count=4 split=train
    python -m posenet.grasp.annotate source=mesh_dir path=meshes/ unit=mm
    python -m posenet.grasp.annotate source=bop_models path=data/lm/models num_candidates=2000

Sources: ``procedural`` (the first ``count`` instances of each of ``categories`` in ``split``),
``mesh_dir`` (every mesh file of a folder, :func:`posenet.assets.mesh_import.load_mesh_folder`),
``bop_models`` (a BOP models folder, :func:`posenet.assets.mesh_import.load_bop_models`). The
grasps go next to the model info: ``out`` defaults to ``<path>/grasps`` for folder sources. Each
model gets ``<out>/<model name>.npz`` (the format of :class:`posenet.grasp.grasps.Grasps`) and
``<out>/grasps_info.json`` indexes them; every file is written atomically. Model ``obj_id``'s
grasps use the seed ``[seed, obj_id]``, so they do not depend on which other models are
annotated in the same run.
"""

from __future__ import annotations

import json
import os
import sys
from collections.abc import Sequence
from dataclasses import dataclass, field, fields
from pathlib import Path

import numpy as np
from omegaconf import OmegaConf
from omegaconf.errors import OmegaConfBaseException
from tqdm import tqdm

from posenet.assets.categories import CATEGORIES
from posenet.assets.model import ObjectModel
from posenet.atomic_io import write_atomic
from posenet.grasp.grasps import FORMAT_VERSION
from posenet.grasp.gripper import ParallelJawGripper
from posenet.grasp.quality import FRICTION_GRID
from posenet.grasp.synthesis import MODES, synthesize_grasps

__all__ = ["INDEX_FILE", "SOURCES", "AnnotateConfig", "annotate_models", "load_models", "main"]

INDEX_FILE = "grasps_info.json"
SOURCES = ("procedural", "mesh_dir", "bop_models")


@dataclass
class AnnotateConfig:
    """Settings of ``python -m posenet.grasp.annotate``.

    Attributes:
        source: ``procedural``, ``mesh_dir`` or ``bop_models``.
        path: the mesh folder or BOP models folder (folder sources).
        out: output folder; empty means ``<path>/grasps`` (required for ``procedural``).
        num_candidates: labelled candidates per model.
        seed: base seed.
        mode: ``6dof`` or ``topdown``.
        gripper: gripper preset name (``franka``, ``graspnet``).
        collision: ``fast`` or ``exact`` collision labels.
        plane: ``below`` (support plane under the object, normal ``up``) or ``none``.
        up: the models' vertical (posenet's canonical frames: y; many BOP models: z).
        categories: procedural categories to annotate.
        split: procedural split (``train``, ``test``, ``all``).
        count: procedural instances per category.
        unit: metres per file unit of ``mesh_dir`` files (or ``m``, ``cm``, ``mm``).
        progress: show a progress bar.
    """

    source: str = "procedural"
    path: str = ""
    out: str = ""
    num_candidates: int = 1000
    seed: int = 0
    mode: str = "6dof"
    gripper: str = "franka"
    collision: str = "fast"
    plane: str = "below"
    up: list[float] = field(default_factory=lambda: [0.0, 1.0, 0.0])
    categories: list[str] = field(default_factory=lambda: list(CATEGORIES.values()))
    split: str = "train"
    count: int = 1
    unit: str = "m"
    progress: bool = True


def _parse(argv: Sequence[str]) -> AnnotateConfig:
    valid = [f.name for f in fields(AnnotateConfig)]
    for arg in argv:
        if "=" not in arg:
            raise ValueError(f"arguments: expected key=value, got {arg!r}; valid keys are {valid}")
        key = arg.split("=", 1)[0]
        if key not in valid:
            raise ValueError(f"arguments: unknown key {key!r}; valid keys are {valid}")
    try:
        merged = OmegaConf.merge(
            OmegaConf.structured(AnnotateConfig), OmegaConf.from_dotlist(list(argv))
        )
    except OmegaConfBaseException as error:
        raise ValueError(f"arguments: {error}") from error
    config = AnnotateConfig(**OmegaConf.to_container(merged))
    if config.source not in SOURCES:
        raise ValueError(f"source: unknown {config.source!r}; expected one of {list(SOURCES)}")
    if config.mode not in MODES:
        raise ValueError(f"mode: unknown {config.mode!r}; expected one of {list(MODES)}")
    if config.plane not in ("below", "none"):
        raise ValueError(f"plane: unknown {config.plane!r}; expected 'below' or 'none'")
    if config.source != "procedural" and not config.path:
        raise ValueError(f"path: required for source={config.source}")
    if config.source == "procedural" and not config.out:
        raise ValueError("out: required for source=procedural")
    return config


def load_models(config: AnnotateConfig) -> list[ObjectModel]:
    """The models a configuration names."""
    if config.source == "procedural":
        from posenet.assets.procedural import category_models

        return [
            m
            for category in config.categories
            for m in category_models(category, config.split, config.count)
        ]
    from posenet.assets.mesh_import import load_bop_models, load_mesh_folder

    if config.source == "mesh_dir":
        unit: float | str = config.unit
        try:
            unit = float(config.unit)
        except ValueError:
            pass
        return load_mesh_folder(config.path, unit=unit)
    return load_bop_models(config.path)


def annotate_models(
    models: Sequence[ObjectModel],
    out: str | os.PathLike,
    num_candidates: int = 1000,
    seed: int = 0,
    mode: str = "6dof",
    gripper: ParallelJawGripper | str | dict | None = None,
    collision: str = "fast",
    plane: str | None = "below",
    up: Sequence[float] = (0.0, 1.0, 0.0),
    progress: bool = True,
) -> Path:
    """Synthesize and label grasps for each model and write them with an index.

    Args:
        models: the object models (names must be unique).
        out: output folder (created when missing).
        num_candidates: labelled candidates per model.
        seed: base seed; model ``obj_id`` uses ``[seed, obj_id]``.
        mode: ``"6dof"`` or ``"topdown"``.
        gripper: the gripper.
        collision: ``"fast"`` or ``"exact"``.
        plane: ``"below"`` (support plane under each object, normal ``up``) or None.
        up: the models' vertical (top-down approach and support plane).
        progress: show a progress bar.

    Returns:
        the path of the index file ``grasps_info.json``.
    """
    models = list(models)
    if not models:
        raise ValueError("models: expected at least one ObjectModel, got none")
    names = [m.name for m in models]
    repeated = sorted({n for n in names if names.count(n) > 1})
    if repeated:
        raise ValueError(f"models: names must be unique, repeated {repeated}")
    gripper = ParallelJawGripper.from_config(gripper)
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    entries = {}
    for model in tqdm(models, desc="grasps", unit="model", disable=not progress):
        model_seed = int(
            np.random.SeedSequence([int(seed), int(model.obj_id)]).generate_state(1)[0]
        )
        grasps = synthesize_grasps(
            model,
            num_candidates,
            mode=mode,
            gripper=gripper,
            seed=model_seed,
            up=up,
            plane=plane,
            collision=collision,
        )
        file_name = f"{model.name}.npz"
        grasps.save(out / file_name)
        entries[model.name] = {
            "obj_id": int(model.obj_id),
            "category": model.category,
            "file": file_name,
            "count": len(grasps),
            "success_rate": grasps.success(FRICTION_GRID).mean(axis=0).tolist()
            if len(grasps)
            else [0.0] * len(FRICTION_GRID),
        }
    index = {
        "format": FORMAT_VERSION,
        "frame": "object (CAD) frame of each model, metres; grasp x = approach, y = closing",
        "mode": mode,
        "seed": int(seed),
        "num_candidates": int(num_candidates),
        "collision": collision,
        "plane": plane or "none",
        "up": [float(v) for v in up],
        "mu_grid": list(FRICTION_GRID),
        "gripper": gripper.to_dict(),
        "models": entries,
    }
    path = out / INDEX_FILE
    write_atomic(path, json.dumps(index, indent=2))
    return path


def main(argv: Sequence[str] | None = None) -> Path:
    """Command-line entry point; returns the index file's path."""
    config = _parse(sys.argv[1:] if argv is None else argv)
    out = config.out or str(Path(config.path) / "grasps")
    return annotate_models(
        load_models(config),
        out,
        num_candidates=config.num_candidates,
        seed=config.seed,
        mode=config.mode,
        gripper=config.gripper,
        collision=config.collision,
        plane=None if config.plane == "none" else "below",
        up=config.up,
        progress=config.progress,
    )


if __name__ == "__main__":
    print(main())
