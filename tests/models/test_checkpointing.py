import os

import pytest
import torch

from posenet.models.checkpointing import AtomicCheckpointIO, LastStepCheckpoint


def test_atomic_checkpoint_io_leaves_no_partial_file(tmp_path):
    io = AtomicCheckpointIO()
    path = tmp_path / "checkpoints" / "last.ckpt"
    io.save_checkpoint({"state_dict": {"w": torch.ones(2)}, "global_step": 3}, path)
    assert torch.load(path, weights_only=True)["global_step"] == 3
    assert os.listdir(path.parent) == ["last.ckpt"]

    class Unpicklable:
        def __reduce__(self):
            raise RuntimeError("cannot pickle")

    with pytest.raises(RuntimeError, match="cannot pickle"):
        io.save_checkpoint({"global_step": 4, "bad": Unpicklable()}, path)
    # The failed write neither replaced the good checkpoint nor left a temporary file.
    assert torch.load(path, weights_only=True)["global_step"] == 3
    assert os.listdir(path.parent) == ["last.ckpt"]


def test_last_step_checkpoint_rejects_negative_intervals():
    with pytest.raises(ValueError, match="last_every_n_train_steps"):
        LastStepCheckpoint(last_every_n_train_steps=-1)
