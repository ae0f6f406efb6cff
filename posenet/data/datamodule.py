"""The LightningDataModule of the pose models: object crops of one or several scene datasets.

A data config (configs/data/*.yaml) names its sources; each is a dataset root with a sampling
ratio, the splits it contributes, and optionally how to generate it::

    sources:
      synthetic:
        root: data/nocs
        ratio: 1.0                  share of the training samples drawn from this source
        splits: {train: train, val: val, test: test}   null skips a stage; a stage left out
                                    reads its own split, except from NOCS datasets: CAMERA's
                                    test stage reads val (CAMERA25), REAL's val stage nothing
                                    (posenet.data.dataset.default_split)
        format: nocs                optional: native, nocs or bop; a root of another layout is
                                    refused (without it the layout is detected)
        generate:                   optional: create the dataset when root is missing
          dataset: {...}            a configs/dataset/*.yaml config of the data engine
          num_scenes: 1000
          seed: 0
          workers: 2

Several sources are co-trained: each training sample comes from a source drawn with
probability ``ratio / sum(ratios)`` (the usual answer to the synthetic-to-real gap, e.g. a
synthetic set and a BOP-format real set). Validation and test crops come from every source that
has the split, in order.

``prepare_data`` (run once per node by Lightning) generates a missing source that has a
``generate`` entry, saying so in one log line, finishes an interrupted generation the same way,
reuses a complete one, and raises a ValueError naming the path for a missing source it cannot
generate. A dataset that a ``generate`` entry describes must be the one it generates (its config,
seed and number of scenes, as dataset.json records them): another one is refused, naming the
differing keys, and never trained on. A source without ``generate`` is used as it is.

Resuming: the training sampler's state (seed, epoch, samples of the epoch already drawn) is part
of every checkpoint (:meth:`PoseDataModule.state_dict`), so a run resumed from ``last.ckpt``
draws exactly the samples the uninterrupted run would have drawn next.
"""

from __future__ import annotations

import logging
from collections.abc import Iterator, Mapping, Sequence
from pathlib import Path
from typing import Any

import lightning.pytorch as pl
import numpy as np
from torch.utils.data import DataLoader, Dataset, Sampler

from posenet.data.augmentation import ColorAugmentation
from posenet.data.crop_dataset import ObjectCropDataset, collate_crops

__all__ = ["SOURCE_FORMATS", "CropConcat", "MixtureSampler", "PoseDataModule", "batches_done"]

log = logging.getLogger(__name__)

_STAGES = ("train", "val", "test")
SOURCE_FORMATS = ("native", "nocs", "bop")
"""The layouts a source's optional ``format`` entry may name (:class:`posenet.data.SceneDataset`
detects the layout; the entry makes a source refuse a root of another one)."""


def _check_format(name: str, source: Mapping[str, Any], layout: str) -> None:
    expected = source.get("format")
    if expected is not None and expected != layout:
        raise ValueError(
            f"sources.{name}.format: expected a {expected} dataset at {source['root']}, found "
            f"the {layout} layout"
        )


def batches_done(trainer: pl.Trainer) -> tuple[int, int]:
    """The training batches that a run resumed from a checkpoint written now counts as done.

    Lightning restores its batch counters from the checkpoint and continues from them; a
    checkpoint written inside ``on_train_batch_end`` (periodic ``last.ckpt``, ModelCheckpoint)
    counts its batch as done, one written elsewhere (the end of training, an exception) only the
    batches it completed (``_TrainingEpochLoop.reset``).

    Returns:
        ``(in_epoch, in_total)``: batches of the current epoch, and of the whole run.
    """
    progress = trainer.fit_loop.epoch_loop.batch_progress
    current, total = progress.current, progress.total
    in_batch_end = current.ready == current.started == current.processed == current.completed + 1
    return current.completed + in_batch_end, total.completed + in_batch_end


class MixtureSampler(Sampler):
    """Seeded sampling from several concatenated datasets with given ratios.

    Each epoch yields ``num_samples`` pairs ``(index, seed)``: ``index`` into the concatenation,
    from a source drawn with probability proportional to its ratio and, within the source, from
    a fresh random permutation (so every item of a source is seen before any repeats); ``seed``
    is the sample's own seed for its jitter and augmentation. Lightning calls :meth:`set_epoch`,
    so epochs differ and a given (seed, epoch) is always the same sequence.

    Args:
        sizes: number of items of each source.
        ratios: sampling ratio of each source (non-negative, not all zero).
        num_samples: samples per epoch.
        seed: seed of the sampler.
    """

    def __init__(
        self, sizes: Sequence[int], ratios: Sequence[float], num_samples: int, seed: int = 0
    ) -> None:
        if len(sizes) != len(ratios) or not sizes:
            raise ValueError(
                "sizes, ratios: expected one ratio per source, "
                f"got {len(sizes)} sizes and {len(ratios)} ratios"
            )
        ratios = np.asarray(ratios, dtype=np.float64)
        if np.any(ratios < 0) or not np.isfinite(ratios).all() or ratios.sum() <= 0:
            raise ValueError(
                f"ratios: expected non-negative ratios with a positive sum, got {ratios.tolist()}"
            )
        for size, ratio in zip(sizes, ratios):
            if ratio > 0 and size < 1:
                raise ValueError(f"sizes: a source with ratio {ratio} has no items")
        if num_samples < 1:
            raise ValueError(f"num_samples: expected >= 1, got {num_samples}")
        self.sizes = [int(s) for s in sizes]
        self.probabilities = ratios / ratios.sum()
        self.offsets = np.concatenate([[0], np.cumsum(self.sizes)[:-1]]).astype(np.int64)
        self.num_samples = int(num_samples)
        self.seed = int(seed)
        self.epoch = 0
        self._resume: tuple[int, int] | None = None

    def set_epoch(self, epoch: int) -> None:
        self.epoch = int(epoch)

    def resume(self, epoch: int, position: int) -> None:
        """Make the next pass over ``epoch`` start at sample ``position`` of its sequence (the
        samples before it were drawn by the interrupted run); a pass over another epoch clears
        it. ``position >= num_samples`` is the start of ``epoch + 1``."""
        epoch, position = int(epoch), int(position)
        if epoch < 0 or position < 0:
            raise ValueError(f"epoch, position: expected >= 0, got {epoch}, {position}")
        epoch, position = epoch + position // self.num_samples, position % self.num_samples
        self.epoch = epoch
        self._resume = (epoch, position)

    def __len__(self) -> int:
        return self.num_samples

    def __iter__(self) -> Iterator[tuple[int, int]]:
        start = self._resume[1] if self._resume and self._resume[0] == self.epoch else 0
        self._resume = None
        rng = np.random.default_rng(np.random.SeedSequence([self.seed, self.epoch]))
        sources = rng.choice(len(self.sizes), size=self.num_samples, p=self.probabilities)
        indices = np.empty(self.num_samples, dtype=np.int64)
        for source, size in enumerate(self.sizes):
            picks = np.flatnonzero(sources == source)
            if picks.size == 0:
                continue
            rounds = -(-picks.size // size)
            order = np.concatenate([rng.permutation(size) for _ in range(rounds)])[: picks.size]
            indices[picks] = self.offsets[source] + order
        seeds = rng.integers(0, 2**63 - 1, size=self.num_samples)
        return iter([(int(i), int(s)) for i, s in zip(indices[start:], seeds[start:])])


class CropConcat(Dataset):
    """Several crop datasets as one, indexed by int or by the ``(index, seed)`` pairs of
    :class:`MixtureSampler` (torch's ConcatDataset accepts ints only)."""

    def __init__(self, datasets: Sequence[Dataset]) -> None:
        self.datasets = list(datasets)
        self.offsets = np.cumsum([0] + [len(d) for d in self.datasets])

    def __len__(self) -> int:
        return int(self.offsets[-1])

    def __getitem__(self, key: int | tuple[int, int]) -> Any:
        index = key if isinstance(key, (int, np.integer)) else key[0]
        if not 0 <= index < len(self):
            raise IndexError(f"index: expected 0 <= index < {len(self)}, got {index}")
        source = int(np.searchsorted(self.offsets, index, side="right")) - 1
        local = int(index - self.offsets[source])
        return self.datasets[source][
            local if isinstance(key, (int, np.integer)) else (local, key[1])
        ]


def _check_generated(name: str, root: Path, generate: Mapping[str, Any]) -> None:
    """Refuse a dataset at ``root`` that the source's ``generate`` entry does not describe.

    The generator's own test (:func:`posenet.data.generate.dataset_mismatch`: the normalised
    dataset config and the seed) plus the number of scenes: a run trains on what its
    configuration says or not at all.
    """
    from posenet.data.generate import dataset_mismatch
    from posenet.data.scene_format import read_dataset_info

    differing = dataset_mismatch(root, generate["dataset"], int(generate.get("seed", 0)))
    stored = int(read_dataset_info(root).get("num_scenes", -1))
    if stored != int(generate["num_scenes"]):
        differing.append(f"num_scenes ({stored} on disk, {int(generate['num_scenes'])} asked for)")
    if differing:
        raise ValueError(
            f"sources.{name}: the dataset at {root} differs from sources.{name}.generate in "
            f"{', '.join(differing)}; point sources.{name}.root at another folder or delete "
            f"{root} to generate it anew"
        )


class PoseDataModule(pl.LightningDataModule):
    """Object crops of one or several scene datasets, for DirectPose, DenseCoords and Nocs.

    Args:
        sources: name -> ``{root, ratio, splits, generate}`` (see the module docstring).
        crop: options of :class:`~posenet.data.crop_dataset.ObjectCropDataset` (crop_size,
            label_stride, padding, scale_jitter, shift_jitter, min_visible_fraction,
            min_box_size, model_points, symmetry_steps, labels).
        augmentation: options of :class:`~posenet.data.augmentation.ColorAugmentation`; None
            turns colour augmentation off.
        classes: "category" or "object" (see ObjectCropDataset).
        num_classes: the model's number of classes; more classes in the data is an error.
        batch_size: training crops per step.
        eval_batch_size: crops per validation or test batch.
        epoch_size: training samples per epoch; None for the total of the training sources.
        num_workers: DataLoader worker processes (0 loads in the training process).
        seed: seed of the training sampler (jitter, augmentation, order).
    """

    def __init__(
        self,
        sources: Mapping[str, Mapping[str, Any]],
        crop: Mapping[str, Any] | None = None,
        augmentation: Mapping[str, Any] | None = None,
        classes: str = "category",
        num_classes: int = 6,
        batch_size: int = 64,
        eval_batch_size: int = 128,
        epoch_size: int | None = None,
        num_workers: int = 0,
        seed: int = 0,
    ) -> None:
        super().__init__()
        if not sources:
            raise ValueError("sources: expected at least one dataset source, got none")
        self.sources = {str(name): dict(source) for name, source in sources.items()}
        for name, source in self.sources.items():
            if "root" not in source:
                raise ValueError(f"sources.{name}: missing key 'root'")
            source.setdefault("ratio", 1.0)
            layout = source.get("format")
            if layout is not None and layout not in SOURCE_FORMATS:
                raise ValueError(
                    f"sources.{name}.format: expected one of {list(SOURCE_FORMATS)} (or no "
                    f"entry: the layout is detected), got {layout!r}"
                )
            # The stages a source names a split for; the others follow default_split.
            source["splits"] = dict(source.get("splits") or {})
        self.crop = dict(crop or {})
        self.augmentation = ColorAugmentation(**augmentation) if augmentation is not None else None
        self.classes = classes
        self.num_classes = int(num_classes)
        self.batch_size = int(batch_size)
        self.eval_batch_size = int(eval_batch_size)
        self.epoch_size = epoch_size
        self.num_workers = int(num_workers)
        self.seed = int(seed)
        self.datasets: dict[str, list[ObjectCropDataset]] = {}
        self._object_id_list: list[int] | None = None
        self._sampler: MixtureSampler | None = None
        self._restored: dict[str, int] | None = None

    # ------------------------------------------------------------------ data on disk
    def prepare_data(self) -> None:
        """Generate every missing source that says how; refuse a missing one that does not."""
        from posenet.data import SceneDataset

        for name, source in self.sources.items():
            root = Path(source["root"])
            generate = source.get("generate")
            if generate and (root / "dataset.json").is_file():
                _check_generated(name, root, generate)
            if root.exists():
                try:
                    SceneDataset(root)
                    continue
                except ValueError:
                    # An interrupted generation is finished by the generator; anything else that
                    # is not a dataset is reported as it is.
                    if not generate or not (root / "dataset.json").is_file():
                        raise
                state = "is unfinished, finishing"
            elif not generate:
                raise ValueError(
                    f"sources.{name}.root: no dataset at {root}, and the source has no 'generate' "
                    "entry to create it; generate it (python -m posenet.data.generate) or fix the "
                    "path"
                )
            else:
                state = "is missing, generating"
            from posenet.data.generate import generate_dataset

            log.info(
                "dataset %s: %s %s %d scenes (seed %d, %d workers)",
                name,
                root,
                state,
                int(generate["num_scenes"]),
                int(generate.get("seed", 0)),
                int(generate.get("workers", 1)),
            )
            generate_dataset(
                generate["dataset"],
                output_dir=root,
                num_scenes=int(generate["num_scenes"]),
                seed=int(generate.get("seed", 0)),
                workers=int(generate.get("workers", 1)),
                progress=bool(generate.get("progress", True)),
            )

    def _object_ids(self) -> list[int] | None:
        # classes="object": class k is the k-th obj_id over every source's models.
        # Computed once: it loads every source's models (meshes included), and every checkpoint
        # records it (class_mapping).
        if self.classes != "object":
            return None
        if self._object_id_list is None:
            object_ids = sorted({int(i) for name in self.sources for i in self._models(name)})
            if len(object_ids) > self.num_classes:
                raise ValueError(
                    f"num_classes: the data has {len(object_ids)} objects {object_ids}, "
                    f"more than the model's {self.num_classes} classes"
                )
            self._object_id_list = object_ids
        return list(self._object_id_list)

    def class_mapping(self) -> dict[str, Any]:
        """How dataset objects map to the model's classes, as checkpoints record it
        (:class:`posenet.models.checkpointing.RunRecord`): ``{"classes": "category"}`` (class =
        NOCS category id - 1) or ``{"classes": "object", "object_ids": [...]}`` (class k = the
        k-th obj_id)."""
        mapping: dict[str, Any] = {"classes": self.classes}
        object_ids = self._object_ids()
        if object_ids is not None:
            mapping["object_ids"] = object_ids
        return mapping

    def _split(self, name: str, stage: str) -> str | None:
        """The split that source ``name`` contributes to ``stage`` (None: none)."""
        source = self.sources[name]
        if stage in source["splits"]:
            return source["splits"][stage]
        from posenet.data.dataset import default_split

        split = default_split(source["root"], stage)
        if split != stage:
            log.info(
                "sources.%s: the NOCS dataset at %s has no %s split; the %s stage reads %s",
                name,
                source["root"],
                stage,
                stage,
                "nothing from it" if split is None else f"its {split} split",
            )
        return split

    def _crops(self, stage: str) -> list[ObjectCropDataset]:
        from posenet.data import SceneDataset

        datasets = []
        object_ids = self._object_ids()
        for name, source in self.sources.items():
            split = self._split(name, stage)
            if split is None or (stage == "train" and float(source["ratio"]) == 0):
                continue
            scenes = SceneDataset(source["root"], split=split)
            _check_format(name, source, scenes.layout)
            options = dict(self.crop)
            if stage != "train":
                # Evaluation crops are never jittered: keep no margin for jitter around them.
                options.update(scale_jitter=0.0, shift_jitter=0.0)
            datasets.append(
                ObjectCropDataset(
                    scenes,
                    augmentation=self.augmentation if stage == "train" else None,
                    classes=self.classes,
                    object_ids=object_ids,
                    **options,
                )
            )
        return datasets

    def _models(self, name: str) -> Mapping[int, Any]:
        from posenet.data import SceneDataset

        return SceneDataset(self.sources[name]["root"]).models

    def setup(self, stage: str | None = None) -> None:
        wanted = {
            "fit": ("train", "val"),
            "validate": ("val",),
            "test": ("test",),
            None: _STAGES,
        }.get(stage, ())
        for split in wanted:
            if split not in self.datasets:
                self.datasets[split] = self._crops(split)

    # ------------------------------------------------------------------ loaders
    def _loader(
        self, datasets: list[ObjectCropDataset], batch_size: int, sampler: Sampler | None
    ) -> DataLoader:
        return DataLoader(
            CropConcat(datasets),
            batch_size=batch_size,
            sampler=sampler,
            shuffle=False,
            collate_fn=collate_crops,
            num_workers=self.num_workers,
            persistent_workers=self.num_workers > 0,
        )

    def train_dataloader(self) -> DataLoader:
        datasets = self.datasets["train"]
        if not datasets:
            raise ValueError("sources: no source has a training split with a positive ratio")
        sizes = [len(d) for d in datasets]
        ratios = [
            float(s["ratio"])
            for name, s in self.sources.items()
            if self._split(name, "train") is not None and float(s["ratio"]) > 0
        ]
        num_samples = int(self.epoch_size) if self.epoch_size else sum(sizes)
        seed = self.seed if self._restored is None else self._restored["seed"]
        self._sampler = MixtureSampler(sizes, ratios, num_samples, seed)
        if self._restored is not None:
            trainer = self.trainer
            if trainer is not None and trainer.world_size > 1:
                # Lightning shards the sampler's full sequence across the processes; a shortened
                # sequence would break its indexing, and the saved position counts one rank's
                # batches. A distributed run resumes at the start of the saved epoch instead.
                log.warning(
                    "resuming a %d-process run at the start of epoch %d: the position within "
                    "the epoch is restored on one process only",
                    trainer.world_size,
                    self._restored["epoch"],
                )
                self._sampler.resume(self._restored["epoch"], 0)
            else:
                self._sampler.resume(self._restored["epoch"], self._restored["position"])
            self._restored = None
        return self._loader(datasets, self.batch_size, self._sampler)

    # ------------------------------------------------------------------ resuming
    def state_dict(self) -> dict[str, Any]:
        """The training sampler's state, saved in every checkpoint: ``{"seed", "epoch",
        "position"}``, position in samples of the epoch's sequence (empty before training)."""
        trainer = self.trainer
        if self._sampler is None or trainer is None:
            return {}
        in_epoch, _ = batches_done(trainer)
        return {
            "seed": self._sampler.seed,
            "epoch": self._sampler.epoch,
            "position": in_epoch * self.batch_size,
        }

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`: the next training loader continues the saved sequence (its
        seed included, whatever ``seed`` says now)."""
        if not state_dict:
            return
        if int(state_dict["seed"]) != self.seed:
            log.warning(
                "resuming the training sampler of seed %d (the checkpoint's), not data.seed=%d",
                int(state_dict["seed"]),
                self.seed,
            )
        self._restored = {key: int(state_dict[key]) for key in ("seed", "epoch", "position")}

    def _evaluation_loader(self, stage: str) -> DataLoader:
        datasets = self.datasets[stage]
        if not datasets or sum(len(d) for d in datasets) == 0:
            raise ValueError(f"sources: no source has {stage} crops (splits.{stage})")
        return self._loader(datasets, self.eval_batch_size, None)

    def val_dataloader(self) -> DataLoader:
        return self._evaluation_loader("val")

    def test_dataloader(self) -> DataLoader:
        return self._evaluation_loader("test")
