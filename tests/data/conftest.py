"""A tiny rendered dataset shared by the data tests of one process (generated once)."""

from __future__ import annotations

import copy

import pytest

TINY_CONFIG = {
    "name": "tiny",
    "image_size": [96, 128],
    # The NOCS camera scaled by 0.2 (pixel centres: cx = (W - 1) / 2).
    "camera": {"fx": 115.5, "fy": 115.5, "cx": 63.5, "cy": 47.5},
    "models": {"source": "procedural", "train_instances": 1, "test_instances": 1},
    "scene": {
        "num_objects": [3, 4],
        "num_distractors": [1, 1],
        "min_visible_pixels": 10,
        "camera_distance": [0.5, 0.8],
    },
    "splits": {"train": 0.5, "val": 0.25, "test": 0.25},
}


def _tiny_config(**changes) -> dict:
    config = copy.deepcopy(TINY_CONFIG)
    for key, value in changes.items():
        if isinstance(value, dict) and isinstance(config.get(key), dict) and key != "models":
            config[key].update(value)
        else:
            config[key] = value
    return config


@pytest.fixture
def tiny_config():
    """A factory: a deep copy of TINY_CONFIG with top-level groups updated by keyword values
    (mappings are merged into the group; ``models`` and other values replace it)."""
    return _tiny_config


@pytest.fixture(scope="session")
def tiny_dataset(tmp_path_factory):
    """Root of an 8-scene tiny tabletop dataset (six categories, one train and one held-out
    instance each)."""
    from posenet.data.generate import generate_dataset

    root = tmp_path_factory.mktemp("tiny") / "dataset"
    return generate_dataset(TINY_CONFIG, root, num_scenes=8, seed=0, workers=1, progress=False)
