"""Synthetic dataset generation: the Python API and the command line.

Command line (Hydra, configs/generate.yaml)::

    python -m posenet.data.generate dataset=nocs num_scenes=1000 output_dir=data/nocs seed=0 \
        workers=2
    python -m posenet.data.generate dataset=meshes mesh_dir=/path/to/meshes output_dir=data/mine
    python -m posenet.data.generate dataset=nocs num_scenes=20000 shard=0/4 ...  # one machine's
        # quarter; posenet.data.shards merges the shards into the dataset one run would write

Python::

    from posenet.data.generate import generate_dataset, load_dataset_config
    root = generate_dataset(load_dataset_config("nocs"), "data/nocs", num_scenes=100, workers=2)

Guarantees:

- **Deterministic**: scene ``i`` is drawn from ``numpy.random.SeedSequence([seed, i])`` alone and
  written with deterministic encoders, so the same config and seed give the same bytes whatever
  the number of workers and whatever order the workers finish in.
- **Resumable**: a scene is written into a temporary directory and renamed when complete. A
  restart with the same config and seed removes unfinished temporary directories and renders
  only the scenes that are missing; a larger ``num_scenes`` extends the dataset.
- **Sharded**: ``shard="i/n"`` renders only the ``i``-th of ``n`` contiguous ranges of scene
  indices (:mod:`posenet.data.shards`), with the full dataset's ``dataset.json`` and models;
  merging the shards gives the bytes of one run.
- **Parallel**: ``workers > 1`` renders in processes of the ``spawn`` context, each with its
  own pyrender OffscreenRenderer. Unless the user set it, ``LP_NUM_THREADS`` (Mesa llvmpipe's
  rasteriser threads) is ``cpu_count // workers`` in each worker, or 0 (rasterise in the
  calling thread) when that is 1: a single rasteriser thread only adds hand-off costs, about a
  tenth of the CPU time per image.
"""

from __future__ import annotations

import multiprocessing
import os
import shutil
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import hydra
import numpy as np
from omegaconf import DictConfig, OmegaConf
from tqdm import tqdm

from posenet.data.dataset_config import DatasetConfig, scene_split, to_plain
from posenet.data.model_sources import build_models, held_out_instances
from posenet.data.scene_format import (
    complete_scenes,
    read_dataset_info,
    read_models,
    remove_partial_scenes,
    scene_dir,
    write_dataset_info,
    write_models,
    write_scene,
)
from posenet.data.shards import shard_range
from posenet.data.synthesis import synthesize_sample
from posenet.render.randomization import BackgroundImages

__all__ = ["CONFIG_DIR", "dataset_mismatch", "generate_dataset", "load_dataset_config", "main"]

CONFIG_DIR = Path(__file__).resolve().parents[2] / "configs"


def load_dataset_config(name: str, **overrides: Any) -> dict[str, Any]:
    """A dataset config of ``configs/dataset/<name>.yaml`` as a plain dict.

    Args:
        name: config name (``nocs``, ``instance``, ``meshes``, ...).
        overrides: top-level values the config may interpolate, e.g. ``mesh_dir="..."`` for
            ``meshes``.
    """
    path = CONFIG_DIR / "dataset" / f"{name}.yaml"
    if not path.is_file():
        available = sorted(p.stem for p in (CONFIG_DIR / "dataset").glob("*.yaml"))
        raise ValueError(f"name: no dataset config {str(path)!r}; available: {available}")
    root = OmegaConf.create({"dataset": OmegaConf.load(path), **overrides})
    return to_plain(root.dataset)


def _dataset_info(config: DatasetConfig, seed: int, num_scenes: int) -> dict[str, Any]:
    return {
        "name": config.name,
        "seed": int(seed),
        "num_scenes": int(num_scenes),
        "image_size": list(config.image_size),
        "K": config.K.tolist(),
        "held_out_instances": held_out_instances(config.models),
        "splits": {
            "fractions": config.splits,
            "scenes": [scene_split(i, seed, config.splits) for i in range(num_scenes)],
        },
        "config": config.to_dict(),
    }


def _differences(stored: Any, wanted: Any, key: str) -> list[str]:
    # Dotted keys of the leaves in which two JSON-like values differ.
    if isinstance(stored, Mapping) and isinstance(wanted, Mapping):
        keys = sorted(set(stored) | set(wanted))
        return [
            difference
            for name in keys
            for difference in _differences(stored.get(name), wanted.get(name), f"{key}.{name}")
        ]
    return [] if stored == wanted else [key]


def dataset_mismatch(root: str | os.PathLike, config: Mapping, seed: int) -> list[str]:
    """The settings in which the native dataset at ``root`` is not the one ``config`` and
    ``seed`` generate: the generator's own test before it resumes or extends a dataset.

    Args:
        root: a dataset root holding ``dataset.json``.
        config: a dataset config (a mapping or DictConfig; see posenet.data.dataset_config).
        seed: the dataset seed.

    Returns:
        dotted keys of the normalised config (``"dataset.image_size"``,
        ``"dataset.models.train_instances"``, ...) and ``"seed"`` where the stored dataset
        differs; empty when it is this dataset (``num_scenes`` may differ: a dataset extends).

    Raises:
        ValueError: ``config`` is not a valid dataset config, or ``dataset.json`` is unreadable
            (naming the file).
    """
    stored = read_dataset_info(Path(root))
    wanted = DatasetConfig.from_mapping(config).to_dict()
    keys = _differences(stored.get("config"), wanted, "dataset")
    return keys + ([] if stored.get("seed") == int(seed) else ["seed"])


def _prepare(root: Path, config: DatasetConfig, seed: int, num_scenes: int) -> None:
    """Write models and dataset.json, or check that the existing ones are this dataset's."""
    info = _dataset_info(config, seed, num_scenes)
    if (root / "dataset.json").exists():
        existing = read_dataset_info(root)
        differing = dataset_mismatch(root, info["config"], seed)
        if differing:
            raise ValueError(
                f"output_dir: {str(root)!r} holds a dataset generated with another config or seed "
                f"(differing: {', '.join(differing)}); choose another output_dir or delete it to "
                "start over"
            )
        if existing.get("num_scenes") != num_scenes:
            write_dataset_info(root, info)
        return
    # models.json is written last inside models/, and dataset.json after it: dataset.json
    # therefore marks a complete models folder.
    write_models(root / "models", build_models(config.models))
    write_dataset_info(root, info)


class _SceneJob:
    """Renders and writes scenes of one dataset; one per process."""

    def __init__(self, root: str | Path) -> None:
        self.root = Path(root)
        info = read_dataset_info(self.root)
        self.seed = int(info["seed"])
        self.config = DatasetConfig.from_mapping(info["config"])
        models = list(read_models(self.root / "models").values())
        if info["held_out_instances"]:
            held_out = [m for m in models if m.split == "test"]
            self.pools = {
                "train": [m for m in models if m.split == "train"],
                "val": held_out,
                "test": held_out,
            }
        else:
            self.pools = {split: models for split in ("train", "val", "test")}
        self.backgrounds = None
        if self.config.randomization.background_dir:
            self.backgrounds = BackgroundImages(self.config.randomization.background_dir)

    def __call__(self, index: int) -> int:
        split = scene_split(index, self.seed, self.config.splits)
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, int(index)]))
        sample = synthesize_sample(
            self.pools[split], self.config, rng, backgrounds=self.backgrounds
        )
        write_scene(
            self.root,
            index,
            sample.rgb,
            sample.labels,
            split,
            self.config.png_compression,
            self.config.depth_compression,
        )
        return index


_JOB: _SceneJob | Exception | None = None


def _init_worker(root: str, rasteriser_threads: int) -> None:
    global _JOB
    # Read by Mesa when the worker's EGL context is created, on its first render.
    os.environ.setdefault("LP_NUM_THREADS", str(rasteriser_threads))
    try:
        _JOB = _SceneJob(root)
    except Exception as error:  # noqa: BLE001 - re-raised by the first task, see below
        # A pool whose initializer raises restarts its workers forever; the first task raises
        # the error instead, and the pool stops.
        _JOB = error


def _render_in_worker(index: int) -> int:
    if isinstance(_JOB, Exception):
        raise _JOB
    return _JOB(index)


def generate_dataset(
    config: Mapping,
    output_dir: str | os.PathLike,
    num_scenes: int,
    seed: int = 0,
    workers: int = 1,
    progress: bool = True,
    shard: str | tuple[int, int] | None = None,
) -> Path:
    """Generate (or finish) a synthetic dataset in posenet's native format.

    Args:
        config: a dataset config (a mapping or DictConfig; see posenet.data.dataset_config).
        output_dir: the dataset root (created).
        num_scenes: number of scenes, >= 1.
        seed: dataset seed.
        workers: rendering processes; 1 renders in this process.
        progress: show a progress bar with samples per second.
        shard: ``"i/n"`` or ``(i, n)``: render only the scenes of shard ``i`` of ``n``
            (:func:`posenet.data.shards.shard_range`); None renders every scene.

    Returns:
        the dataset root (for a shard, a root that holds only its scenes).

    Raises:
        ValueError: bad arguments or config (naming them), or an ``output_dir`` holding a dataset
            of another config or seed.
    """
    if (
        isinstance(num_scenes, bool)
        or not isinstance(num_scenes, (int, np.integer))
        or num_scenes < 1
    ):
        raise ValueError(f"num_scenes: expected an integer >= 1, got {num_scenes!r}")
    if isinstance(workers, bool) or not isinstance(workers, (int, np.integer)) or workers < 1:
        raise ValueError(f"workers: expected an integer >= 1, got {workers!r}")
    if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
        raise ValueError(f"seed: expected an integer >= 0, got {seed!r}")
    scenes = shard_range(shard, int(num_scenes))
    dataset_config = DatasetConfig.from_mapping(config)
    root = Path(output_dir)
    root.mkdir(parents=True, exist_ok=True)
    _prepare(root, dataset_config, int(seed), int(num_scenes))
    # Only this run's range: shards sharing an output_dir must not delete each other's scenes
    # in progress.
    remove_partial_scenes(root, scenes)
    done = complete_scenes(root)
    pending = [i for i in scenes if i not in done]
    for index in pending:
        # A scene folder that lost a file: write_scene keeps an existing folder, so it goes first.
        shutil.rmtree(scene_dir(root, index), ignore_errors=True)
    bar = tqdm(
        total=len(scenes),
        initial=len(scenes) - len(pending),
        unit="sample",
        desc=f"generating {root.name}",
        disable=not progress,
        smoothing=0.1,
    )
    try:
        if not pending:
            return root
        if workers == 1:
            job = _SceneJob(root)
            for index in pending:
                job(index)
                bar.update(1)
        else:
            share = (os.cpu_count() or 1) // int(workers)
            threads = share if share > 1 else 0
            context = multiprocessing.get_context("spawn")
            with context.Pool(
                int(workers), initializer=_init_worker, initargs=(str(root), threads)
            ) as pool:
                for _ in pool.imap_unordered(_render_in_worker, pending, chunksize=1):
                    bar.update(1)
    finally:
        bar.close()
    return root


@hydra.main(config_path="../../configs", config_name="generate", version_base="1.3")
def main(cfg: DictConfig) -> None:
    """Command line: generate the dataset that the composed config describes."""
    root = generate_dataset(
        cfg.dataset,
        cfg.output_dir,
        cfg.num_scenes,
        cfg.seed,
        cfg.workers,
        cfg.progress,
        shard=cfg.get("shard"),
    )
    print(f"dataset: {root.resolve()}")


if __name__ == "__main__":
    main()
