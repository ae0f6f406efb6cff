"""In-memory rotation data for the rotation auto-encoder (the sanity test of Zhou et al. 2019).

Training batches are sampled uniformly on SO(3), each from its own seed derived from the run's
seed and the batch index, so a batch is the same whatever the worker count. The training stream
is indexed by the run's batch count (batch ``g`` of the run is item ``g % train_batches``), and
that count is part of every checkpoint (:meth:`RotationDataModule.state_dict`): a run resumed
from ``last.ckpt`` draws the batches the uninterrupted run would have drawn. The validation and
test sets are fixed sets of uniform rotations drawn from ``test_seed``, which is
independent of the run's seed: every run of an ablation is scored on the same rotations.
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any

import lightning.pytorch as pl
import numpy as np
import torch
from torch import Tensor
from torch.utils.data import DataLoader, Dataset, Sampler

from posenet.data.datamodule import batches_done
from posenet.geometry.rotations import random_rotations

__all__ = ["UniformRotationBatches", "RotationSet", "RotationDataModule"]


def _seeded_generator(*keys: int) -> torch.Generator:
    # SeedSequence mixes the keys so nearby (seed, index) pairs give unrelated streams.
    state = np.random.SeedSequence([int(k) for k in keys]).generate_state(2, dtype=np.uint32)
    return torch.Generator().manual_seed(int(state[0]) << 32 | int(state[1]))


class UniformRotationBatches(Dataset):
    """``num_batches`` batches of ``batch_size`` rotations uniform on SO(3).

    Args:
        num_batches: number of batches (the length of the dataset).
        batch_size: rotations per batch.
        seed: seed of the stream; batch ``i`` depends only on ``(seed, i)``.

    Items are dicts with ``R`` of shape (batch_size, 3, 3); use ``DataLoader(batch_size=None)``.
    """

    def __init__(self, num_batches: int, batch_size: int, seed: int = 0) -> None:
        if num_batches < 1:
            raise ValueError(f"num_batches: expected >= 1, got {num_batches}")
        if batch_size < 1:
            raise ValueError(f"batch_size: expected >= 1, got {batch_size}")
        self.num_batches = int(num_batches)
        self.batch_size = int(batch_size)
        self.seed = int(seed)

    def __len__(self) -> int:
        return self.num_batches

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        if not 0 <= index < self.num_batches:
            raise IndexError(f"index: expected 0 <= index < {self.num_batches}, got {index}")
        generator = _seeded_generator(self.seed, index)
        return {"R": random_rotations(self.batch_size, generator=generator)}


class RotationSet(Dataset):
    """A fixed set of ``size`` rotations uniform on SO(3), drawn from ``seed``.

    Items are dicts with ``R`` of shape (3, 3).
    """

    def __init__(self, size: int, seed: int) -> None:
        if size < 1:
            raise ValueError(f"size: expected >= 1, got {size}")
        self.seed = int(seed)
        self.rotations = random_rotations(int(size), generator=_seeded_generator(self.seed))

    def __len__(self) -> int:
        return self.rotations.shape[0]

    def __getitem__(self, index: int) -> dict[str, Tensor]:
        return {"R": self.rotations[index]}


class _BatchStream(Sampler):
    """Indices of :class:`UniformRotationBatches` for the run's batches ``start, start + 1, ...``:
    batch ``g`` of the run is item ``g % num_batches``, and a pass yields the rest of the epoch
    that batch ``start`` falls in (all of it when ``start`` begins one).

    Args:
        num_batches: items of the dataset (batches per epoch).
        start: the run's batches already drawn.
    """

    def __init__(self, num_batches: int, start: int = 0) -> None:
        self.num_batches = int(num_batches)
        self.start = int(start)

    def __len__(self) -> int:
        return self.num_batches

    def __iter__(self) -> Iterator[int]:
        # start counts the batches handed out, so the next pass continues the run's count.
        while True:
            index = self.start % self.num_batches
            self.start += 1
            yield index
            if index == self.num_batches - 1:
                return


class RotationDataModule(pl.LightningDataModule):
    """Uniform random rotations for training, fixed uniform sets for validation and test.

    Args:
        batch_size: training rotations per step (256 in Zhou et al.'s test).
        train_batches: training batches per epoch.
        val_size: rotations in the validation set.
        test_size: rotations in the test set (50,000 in the reference test).
        seed: seed of the training stream (the run's seed).
        test_seed: seed of the validation and test sets, shared by all runs of an ablation.
        eval_batch_size: rotations per validation or test batch.
    """

    def __init__(
        self,
        batch_size: int = 256,
        train_batches: int = 5000,
        val_size: int = 2048,
        test_size: int = 50_000,
        seed: int = 0,
        test_seed: int = 2019,
        eval_batch_size: int = 10_000,
    ) -> None:
        super().__init__()
        if eval_batch_size < 1:
            raise ValueError(f"eval_batch_size: expected >= 1, got {eval_batch_size}")
        self.train_set = UniformRotationBatches(train_batches, batch_size, seed)
        self.val_size = int(val_size)
        self.test_size = int(test_size)
        self.test_seed = int(test_seed)
        self.eval_batch_size = int(eval_batch_size)
        self.val_set: RotationSet | None = None
        self.test_set: RotationSet | None = None
        self._stream: _BatchStream | None = None
        self._restored_start = 0

    def setup(self, stage: str | None = None) -> None:
        # Validation and test sets come from different streams of test_seed so they never share
        # rotations.
        if stage in (None, "fit", "validate") and self.val_set is None:
            self.val_set = RotationSet(self.val_size, seed=self.test_seed + 1)
        if stage in (None, "test") and self.test_set is None:
            self.test_set = RotationSet(self.test_size, seed=self.test_seed)

    def train_dataloader(self) -> DataLoader:
        self._stream = _BatchStream(self.train_set.num_batches, self._restored_start)
        self._restored_start = 0
        return DataLoader(self.train_set, batch_size=None, sampler=self._stream)

    def state_dict(self) -> dict[str, Any]:
        """The training stream's position, saved in every checkpoint: ``{"seed", "batches"}``,
        the run's batches drawn (empty before training)."""
        if self._stream is None or self.trainer is None:
            return {}
        return {"seed": self.train_set.seed, "batches": batches_done(self.trainer)[1]}

    def load_state_dict(self, state_dict: dict[str, Any]) -> None:
        """Restore :meth:`state_dict`: the next training loader continues the saved stream (its
        seed included, whatever ``seed`` says now)."""
        if not state_dict:
            return
        self.train_set.seed = int(state_dict["seed"])
        self._restored_start = int(state_dict["batches"])

    def val_dataloader(self) -> DataLoader:
        return DataLoader(self.val_set, batch_size=self.eval_batch_size)

    def test_dataloader(self) -> DataLoader:
        return DataLoader(self.test_set, batch_size=self.eval_batch_size)
