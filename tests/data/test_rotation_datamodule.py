import math

import pytest
import torch

from posenet.data.rotation_datamodule import RotationDataModule, RotationSet, UniformRotationBatches
from posenet.geometry.rotations import rotation_angle


def test_batches_depend_only_on_seed_and_index():
    a = UniformRotationBatches(10, 32, seed=3)
    b = UniformRotationBatches(10, 32, seed=3)
    torch.testing.assert_close(a[7]["R"], b[7]["R"])
    assert not torch.allclose(a[7]["R"], a[6]["R"])
    assert not torch.allclose(a[7]["R"], UniformRotationBatches(10, 32, seed=4)[7]["R"])
    assert a[0]["R"].shape == (32, 3, 3)
    with pytest.raises(IndexError):
        a[10]


def test_rotations_are_uniform_on_so3():
    # Haar measure: the angle has density (1 - cos a) / pi, mean pi/2 + 2/pi (126.5 deg), and
    # each column of R is uniform on the sphere.
    R = RotationSet(50_000, seed=0).rotations.double()
    angle = rotation_angle(R)
    assert angle.mean().item() == pytest.approx(math.pi / 2 + 2 / math.pi, abs=0.01)
    share_below_90 = (angle < math.pi / 2).double().mean().item()
    assert share_below_90 == pytest.approx((math.pi / 2 - 1) / math.pi, abs=0.01)
    assert R[:, :, 0].mean(0).abs().max().item() < 0.02


def test_test_set_is_shared_by_runs_of_different_seeds():
    first = RotationDataModule(train_batches=2, val_size=8, test_size=16, seed=0)
    second = RotationDataModule(train_batches=2, val_size=8, test_size=16, seed=1)
    for module in (first, second):
        module.setup()
    torch.testing.assert_close(first.test_set.rotations, second.test_set.rotations)
    assert not torch.allclose(first.train_set[0]["R"], second.train_set[0]["R"])
    # Validation and test sets never share rotations.
    distance = torch.cdist(first.val_set.rotations.flatten(1), first.test_set.rotations.flatten(1))
    assert distance.min().item() > 1e-3
    batch = next(iter(first.test_dataloader()))
    assert batch["R"].shape == (16, 3, 3)


def test_bad_sizes():
    with pytest.raises(ValueError, match="batch_size"):
        UniformRotationBatches(2, 0)
    with pytest.raises(ValueError, match="size"):
        RotationSet(0, seed=0)
    with pytest.raises(ValueError, match="eval_batch_size"):
        RotationDataModule(eval_batch_size=0)
