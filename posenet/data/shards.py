"""Generation across machines: shards of a dataset's scenes, and their merge.

Shard ``i/n`` (``0 <= i < n``) of a dataset of ``N`` scenes is the contiguous range of scene
indices ``[i N // n, (i + 1) N // n)``; the ``n`` shards cover every scene once. Each machine
renders its shard with the same config and seed::

    python -m posenet.data.generate dataset=nocs num_scenes=20000 seed=0 shard=0/4 \\
        output_dir=/scratch/nocs_0          # machine 0; shard=1/4 on machine 1, ...
    python -m posenet.data.shards data/nocs /scratch/nocs_0 /scratch/nocs_1 ...   # merge

A scene depends on the config, the seed and its index only (see posenet.data.generate), and
every shard writes the same ``dataset.json`` and models, so the merged folder holds the bytes a
single run would have written. Shards may also write into one shared ``output_dir`` (a network
file system): each resumes, and cleans up after, its own scenes only.
"""

from __future__ import annotations

import argparse
import os
import shutil
import sys
from collections.abc import Sequence
from pathlib import Path

import numpy as np

from posenet.atomic_io import write_atomic
from posenet.data.scene_format import complete_scenes, read_dataset_info, scene_dir

__all__ = ["merge_shards", "missing_scenes", "parse_shard", "shard_range"]


def parse_shard(shard: str | Sequence[int] | None) -> tuple[int, int] | None:
    """``"i/n"`` or ``(i, n)`` as ``(i, n)``, checked; None stays None (every scene).

    Example:
        >>> parse_shard("1/4")
        (1, 4)
    """
    if shard is None:
        return None
    if isinstance(shard, str):
        index, sep, count = shard.partition("/")
        try:
            parts = (int(index), int(count)) if sep else None
        except ValueError:
            parts = None
    elif isinstance(shard, Sequence) and len(shard) == 2:
        parts = tuple(shard)
    else:
        parts = None
    if (
        parts is None
        or any(isinstance(p, bool) or not isinstance(p, (int, np.integer)) for p in parts)
        or not 0 <= parts[0] < parts[1]
    ):
        raise ValueError(f"shard: expected 'i/n' with 0 <= i < n (e.g. '0/4'), got {shard!r}")
    return int(parts[0]), int(parts[1])


def shard_range(shard: str | Sequence[int] | None, num_scenes: int) -> range:
    """The scene indices of a shard of ``num_scenes`` scenes (all of them for None).

    Example:
        >>> [list(shard_range(f"{i}/3", 7)) for i in range(3)]
        [[0, 1], [2, 3], [4, 5, 6]]
    """
    parsed = parse_shard(shard)
    if parsed is None:
        return range(int(num_scenes))
    index, count = parsed
    return range(index * int(num_scenes) // count, (index + 1) * int(num_scenes) // count)


def _copy_tree_atomic(source: Path, target: Path) -> None:
    # Copied under a temporary name and renamed: a merge that is interrupted leaves no
    # half-copied scene under a final name (and the next merge removes the leftover).
    tmp = target.parent / f".merge-{target.name}-{os.getpid()}"
    shutil.rmtree(tmp, ignore_errors=True)
    shutil.copytree(source, tmp)
    os.rename(tmp, target)


def merge_shards(shards: Sequence[str | os.PathLike], output_dir: str | os.PathLike) -> Path:
    """Merge shard folders of one dataset into ``output_dir``.

    The shards (and ``output_dir``, when it already holds the dataset) must come from the same
    config, seed and scene count: their ``dataset.json`` files are equal. Scenes already in
    ``output_dir`` are kept; every complete scene of a shard that is missing there is copied.

    Args:
        shards: the shard roots.
        output_dir: the merged root (created).

    Returns:
        the merged root. It is a complete dataset when the shards cover every scene; call
        :func:`missing_scenes` or open it with :class:`posenet.data.SceneDataset` to check.

    Raises:
        ValueError: no shards, a folder that is not a generated dataset, or shards of different
            datasets (naming the folder).
    """
    if not shards:
        raise ValueError("shards: expected at least one shard folder")
    roots = [Path(s) for s in shards]
    out = Path(output_dir)
    infos = [read_dataset_info(root) for root in roots]
    for root, info in zip(roots[1:], infos[1:]):
        if info != infos[0]:
            raise ValueError(
                f"shards: {str(root)!r} is a shard of another dataset than {str(roots[0])!r} "
                "(their dataset.json differ: use the same dataset config, seed and num_scenes)"
            )
    if (out / "dataset.json").is_file():
        if read_dataset_info(out) != infos[0]:
            raise ValueError(
                f"output_dir: {str(out)!r} holds another dataset than the shards "
                "(dataset.json differs); choose another output_dir"
            )
    else:
        # The models first and dataset.json last, as the generator writes them: dataset.json
        # marks a complete models folder.
        out.mkdir(parents=True, exist_ok=True)
        shutil.rmtree(out / "models", ignore_errors=True)
        shutil.copytree(roots[0] / "models", out / "models")
        write_atomic(out / "dataset.json", (roots[0] / "dataset.json").read_bytes())
    scenes = out / "scenes"
    scenes.mkdir(exist_ok=True)
    for leftover in scenes.glob(".merge-*"):
        shutil.rmtree(leftover, ignore_errors=True)
    have = complete_scenes(out)
    for root in roots:
        for index in sorted(complete_scenes(root) - have):
            target = scene_dir(out, index)
            # A scene folder that lost a file is replaced by the shard's complete one.
            shutil.rmtree(target, ignore_errors=True)
            _copy_tree_atomic(scene_dir(root, index), target)
            have.add(index)
    return out


def missing_scenes(root: str | os.PathLike) -> list[int]:
    """Indices of the scenes of a generated dataset that are not (yet) complete in ``root``."""
    info = read_dataset_info(Path(root))
    done = complete_scenes(root)
    return [i for i in range(int(info["num_scenes"])) if i not in done]


def main(argv: Sequence[str] | None = None) -> int:
    """Command line: ``python -m posenet.data.shards OUTPUT_DIR SHARD [SHARD ...]``."""
    parser = argparse.ArgumentParser(
        prog="python -m posenet.data.shards", description=__doc__.splitlines()[0]
    )
    parser.add_argument("output_dir", type=Path, help="the merged dataset root (created)")
    parser.add_argument("shards", type=Path, nargs="+", help="shard roots of one dataset")
    args = parser.parse_args(argv)
    try:
        root = merge_shards(args.shards, args.output_dir)
    except ValueError as error:
        print(f"error: {error}", file=sys.stderr)
        return 2
    missing = missing_scenes(root)
    total = int(read_dataset_info(root)["num_scenes"])
    if missing:
        print(
            f"{root}: {total - len(missing)} of {total} scenes; missing {len(missing)}, the "
            f"first {missing[0]}: merge the shards that hold them",
            file=sys.stderr,
        )
        return 1
    print(f"dataset: {root.resolve()} ({total} scenes)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
