"""The parameter space of a procedural shape family: uniform ranges and on/off features."""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np

__all__ = ["ParameterSpace"]


@dataclass(frozen=True)
class ParameterSpace:
    """Independent parameters of one shape family.

    Attributes:
        ranges: name -> ``(low, high)``; sampled uniformly in [low, high].
        features: name -> probability that the feature is present; sampled as 1.0 or 0.0.

    Convention:
        Sampling draws the ranges in their order, then the features in theirs, from one
        ``numpy.random.Generator``, so a seed fixes every value. All values are Python floats,
        so a parameter dict is JSON-serialisable as it is.
    """

    ranges: Mapping[str, tuple[float, float]]
    features: Mapping[str, float] = field(default_factory=dict)

    def __post_init__(self) -> None:
        for name, (low, high) in self.ranges.items():
            if not (math.isfinite(low) and math.isfinite(high) and low <= high):
                raise ValueError(
                    f"ranges[{name!r}]: expected finite low <= high, got ({low}, {high})"
                )
        for name, probability in self.features.items():
            if not 0.0 <= probability <= 1.0:
                raise ValueError(f"features[{name!r}]: expected a probability, got {probability}")
        overlap = set(self.ranges) & set(self.features)
        if overlap:
            raise ValueError(f"ranges, features: names used twice: {sorted(overlap)}")

    @property
    def names(self) -> tuple[str, ...]:
        """All parameter names, ranges first."""
        return (*self.ranges, *self.features)

    def sample(self, rng: np.random.Generator) -> dict[str, float]:
        """Draw one parameter set.

        Args:
            rng: the generator to draw from.

        Returns:
            name -> value, in the order of :attr:`names`.
        """
        if not isinstance(rng, np.random.Generator):
            raise ValueError(f"rng: expected a numpy.random.Generator, got {type(rng).__name__}")
        params = {name: float(rng.uniform(low, high)) for name, (low, high) in self.ranges.items()}
        for name, probability in self.features.items():
            params[name] = 1.0 if rng.random() < probability else 0.0
        return params

    def check(self, params: Mapping[str, float], family: str) -> None:
        """Raise ValueError unless ``params`` holds every parameter as a finite number within its
        range (features as 0 or 1).

        Args:
            params: the values to check; extra keys are allowed (derived values).
            family: the shape family named in the error message.
        """
        missing = [name for name in self.names if name not in params]
        if missing:
            raise ValueError(f"params of {family}: missing {missing}; expected {list(self.names)}")
        for name, (low, high) in self.ranges.items():
            value = params[name]
            if not (
                isinstance(value, (int, float)) and math.isfinite(value) and low <= value <= high
            ):
                raise ValueError(
                    f"params of {family}: {name} expected a number in [{low}, {high}], "
                    f"got {value!r}"
                )
        for name in self.features:
            if params[name] not in (0.0, 1.0):
                raise ValueError(
                    f"params of {family}: {name} expected 0 or 1, got {params[name]!r}"
                )
