"""Dataset config: validation messages, normalised round trip, deterministic balanced splits."""

from __future__ import annotations

import numpy as np
import pytest

from posenet.data.dataset_config import DatasetConfig, scene_split
from posenet.data.generate import load_dataset_config


@pytest.mark.parametrize("name", ["nocs", "instance"])
def test_normalised_config_reads_back_the_same(name):
    config = DatasetConfig.from_mapping(load_dataset_config(name))
    again = DatasetConfig.from_mapping(config.to_dict())
    assert again.to_dict() == config.to_dict()
    np.testing.assert_array_equal(again.K, config.K)


def test_errors_name_the_key_and_list_valid_ones():
    base = {"models": {"source": "procedural"}}
    cases = [
        ({"colour": 1}, r"config: unknown keys \['colour'\]"),
        ({"image_size": [480]}, "image_size"),
        ({"camera": {"f": 1}}, r"camera: unknown keys \['f'\]"),
        ({"models": {"source": "shapenet"}}, r"models.source.*'procedural', 'mesh_folder', 'bop'"),
        ({"models": {"source": "procedural", "indices": [1, 1]}}, "models.indices"),
        ({"scene": {"num_objects": [0, 2]}}, r"scene.num_objects"),
        ({"randomization": {"texture_kinds": ["wood"]}}, r"randomization.texture_kinds.*stripes"),
        ({"depth_sensor": {"enabled": True, "edge_dropout": 3}}, "depth_sensor.edge_dropout"),
        ({"splits": {"train": 0.5, "val": 0.1, "test": 0.1}}, "summing to 1"),
        ({"splits": {"holdout": 1.0}}, "splits: unknown keys"),
        ({"storage": {"png_compression": 12}}, "storage.png_compression"),
    ]
    for change, message in cases:
        with pytest.raises(ValueError, match=message):
            DatasetConfig.from_mapping({**base, **change})


def test_depth_sensor_is_off_unless_enabled():
    assert DatasetConfig.from_mapping({"models": {"source": "procedural"}}).depth_sensor is None
    on = DatasetConfig.from_mapping(
        {"models": {"source": "procedural"}, "depth_sensor": {"enabled": True}}
    )
    assert on.depth_sensor is not None and on.depth_sensor.sigma_constant == pytest.approx(0.0012)


def test_scene_splits_are_deterministic_balanced_and_independent_of_the_count():
    fractions = {"train": 0.8, "val": 0.1, "test": 0.1}
    splits = [scene_split(i, 0, fractions) for i in range(1000)]
    assert splits == [scene_split(i, 0, fractions) for i in range(1000)]
    for n in (10, 50, 1000):
        counts = {s: splits[:n].count(s) for s in fractions}
        for name, fraction in fractions.items():
            assert abs(counts[name] - fraction * n) <= 2  # every prefix is close to the fractions
    other = [scene_split(i, 1, fractions) for i in range(1000)]
    assert other != splits
