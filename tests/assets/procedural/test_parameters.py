"""Parameter spaces: seeded sampling, ranges and validation."""

from __future__ import annotations

import numpy as np
import pytest

from posenet.assets.procedural.parameters import ParameterSpace

SPACE = ParameterSpace(ranges={"a": (0.0, 1.0), "b": (-2.0, -1.0)}, features={"c": 0.5})


def test_same_seed_same_values_and_within_ranges():
    first = SPACE.sample(np.random.default_rng(3))
    assert first == SPACE.sample(np.random.default_rng(3))
    assert list(first) == ["a", "b", "c"]
    assert 0.0 <= first["a"] <= 1.0 and -2.0 <= first["b"] <= -1.0 and first["c"] in (0.0, 1.0)
    assert first != SPACE.sample(np.random.default_rng(4))


def test_feature_probability():
    values = [SPACE.sample(np.random.default_rng(seed))["c"] for seed in range(400)]
    # Binomial(400, 0.5): the mean lies within 0.5 +- 0.1 with overwhelming probability.
    assert abs(np.mean(values) - 0.5) < 0.1


def test_check_accepts_samples_and_names_problems():
    SPACE.check({**SPACE.sample(np.random.default_rng(0)), "extra": 1.0}, "toy")
    with pytest.raises(ValueError, match=r"params of toy: missing \['b'\]"):
        SPACE.check({"a": 0.5, "c": 1.0}, "toy")
    with pytest.raises(ValueError, match=r"a expected a number in \[0.0, 1.0\], got 1.5"):
        SPACE.check({"a": 1.5, "b": -1.5, "c": 1.0}, "toy")
    with pytest.raises(ValueError, match="b expected a number"):
        SPACE.check({"a": 0.5, "b": float("nan"), "c": 1.0}, "toy")
    with pytest.raises(ValueError, match="c expected 0 or 1"):
        SPACE.check({"a": 0.5, "b": -1.5, "c": 0.3}, "toy")


@pytest.mark.parametrize(
    ("ranges", "features", "message"),
    [
        ({"a": (1.0, 0.0)}, {}, "low <= high"),
        ({"a": (0.0, float("inf"))}, {}, "finite"),
        ({"a": (0.0, 1.0)}, {"f": 1.5}, "probability"),
        ({"a": (0.0, 1.0)}, {"a": 0.5}, "used twice"),
    ],
)
def test_invalid_spaces(ranges, features, message):
    with pytest.raises(ValueError, match=message):
        ParameterSpace(ranges=ranges, features=features)


def test_sample_needs_a_generator():
    with pytest.raises(ValueError, match="rng"):
        SPACE.sample(0)
