"""Depth sensor model: noise growing with depth squared, dropout near discontinuities."""

from __future__ import annotations

import numpy as np
import pytest

from posenet.render.depth_sensor import DepthSensorModel


def test_noise_standard_deviation_follows_the_quadratic_model():
    sensor = DepthSensorModel(edge_dropout=0.0)
    for z in (0.5, 1.5, 3.0):
        depth = np.full((200, 200), z, np.float32)
        noisy = sensor.apply(depth, np.random.default_rng(0))
        expected = 0.0012 + 0.0019 * (z - 0.4) ** 2
        assert np.std(noisy - depth) == pytest.approx(expected, rel=0.05)
        assert abs(np.mean(noisy - depth)) < 0.05 * expected


def test_missing_depth_stays_missing_and_dropout_happens_only_at_edges():
    depth = np.zeros((60, 80), np.float32)
    depth[:, :40] = 1.0
    depth[:, 40:60] = 1.5  # a 0.5 m step at column 40, nothing beyond column 60
    sensor = DepthSensorModel(edge_width=2, edge_dropout=1.0)
    noisy = sensor.apply(depth, np.random.default_rng(1))
    assert np.all(noisy[:, 60:] == 0)
    dropped = (noisy == 0) & (depth > 0)
    cols = np.unique(np.nonzero(dropped)[1])
    assert set(cols) == {38, 39, 40, 41, 58, 59}
    assert np.all(noisy[:, 5:35] > 0)


def test_same_seed_same_noise_and_bad_input():
    depth = np.full((10, 10), 1.0, np.float32)
    sensor = DepthSensorModel()
    assert np.array_equal(
        sensor.apply(depth, np.random.default_rng(3)), sensor.apply(depth, np.random.default_rng(3))
    )
    with pytest.raises(ValueError, match="depth"):
        sensor.apply(np.full((4, 4), np.nan, np.float32), np.random.default_rng(0))
    with pytest.raises(ValueError, match="edge_dropout"):
        DepthSensorModel(edge_dropout=2.0)
