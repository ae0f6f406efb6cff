"""Fixtures of the training tests: the train() entry of train.py, scene items built from arrays,
and tiny rendered datasets generated once per test session and shared by the xdist workers
through the session's base temporary directory (helpers in tests/training_setup.py)."""

from __future__ import annotations

import importlib.util
import os
from pathlib import Path
from types import ModuleType

import pytest
import torch
from training_setup import REPO_ROOT, TINY_DATASETS, FakeScenes, smoke_generate_config

os.environ.setdefault("WANDB_MODE", "offline")
os.environ.setdefault("PYOPENGL_PLATFORM", "egl")
# pytest -n 2 runs one worker per core: a second torch thread per worker only makes the threads
# of the two workers wait on each other.
torch.set_num_threads(1)


@pytest.fixture(scope="session")
def train_module() -> ModuleType:
    """train.py, imported from the repository root."""
    spec = importlib.util.spec_from_file_location("posenet_train_entry", REPO_ROOT / "train.py")
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


@pytest.fixture
def fake_scenes() -> FakeScenes:
    return FakeScenes()


@pytest.fixture(scope="session")
def tiny_datasets(tmp_path_factory) -> dict[str, Path]:
    """Tiny rendered datasets ("nocs": category level, "instance": instance level), generated once
    per session: xdist workers share them through the session's base temporary directory and a
    file lock, and reuse them when they exist."""
    from filelock import FileLock

    from posenet.data import SceneDataset, generate_dataset

    base = tmp_path_factory.getbasetemp()
    shared = base.parent if os.environ.get("PYTEST_XDIST_WORKER") else base
    root = shared / "posenet_tiny_datasets"
    root.mkdir(exist_ok=True)
    paths = {}
    with FileLock(str(root / ".lock")):
        for name, experiment in TINY_DATASETS.items():
            path = root / name
            try:
                SceneDataset(path)
            except ValueError:  # missing or unfinished: the generator creates or completes it
                generate = smoke_generate_config(experiment)
                generate_dataset(
                    generate.dataset,
                    path,
                    int(generate.num_scenes),
                    seed=0,
                    workers=1,
                    progress=False,
                )
            paths[name] = path
    return paths
